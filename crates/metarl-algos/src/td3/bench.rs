//! The `td3-update` workload of `metarl bench nn` and `cargo bench -p metarl-algos --bench
//! td3`: one full TD3 update as [`Td3Agent::update`] runs it in training — target actor and
//! both target critics on the next states (clipped double-Q target with smoothing noise),
//! both critics forward and backward, one Adam step over both, and on every second call
//! (`policy_frequency = 2`) the actor step through the first critic plus the Polyak updates
//! of all three targets. 256-256 ReLU networks, batch 256, 17-D observations and 6-D actions
//! (HalfCheetah's sizes), a synthetic batch; single thread.

use super::{Td3Agent, Td3Batch, Td3Config, UpdateOptions};
use metarl_core::{Rng, Space, derive_seed, rng_from};
use rand::Rng as _;
use rand_distr::StandardNormal;

/// Observation width of the workload.
pub const OBS: usize = 17;
/// Action width of the workload.
pub const ACT: usize = 6;
/// Batch size of the workload.
pub const BATCH: usize = 256;

/// State of the full-update workload.
pub struct Td3UpdateBench {
    agent: Td3Agent,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
    rng: Rng,
}

impl Td3UpdateBench {
    /// CleanRL's TD3 networks and a synthetic batch, from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut rng = rng_from(derive_seed(seed, &[0]));
        let mut normals = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| rng.sample::<f32, _>(StandardNormal))
                .collect()
        };
        let obs = normals(BATCH * OBS);
        let actions = normals(BATCH * ACT)
            .iter()
            .map(|a| a.clamp(-1.0, 1.0))
            .collect();
        let rewards = normals(BATCH);
        let next_obs = normals(BATCH * OBS);
        let terminated = (0..BATCH)
            .map(|i| f32::from(u8::from(i % 50 == 0)))
            .collect();
        let agent = Td3Agent::new(
            Td3Config::default(),
            OBS,
            &Space::uniform_box(ACT, -1.0, 1.0),
            seed,
        )
        .expect("valid TD3 settings");
        Td3UpdateBench {
            agent,
            obs,
            actions,
            rewards,
            next_obs,
            terminated,
            rng: rng_from(derive_seed(seed, &[1])),
        }
    }

    /// One update; returns the first critic's loss (so the work cannot be optimised away).
    pub fn step(&mut self) -> f32 {
        let batch = Td3Batch {
            obs: &self.obs,
            actions: &self.actions,
            rewards: &self.rewards,
            next_obs: &self.next_obs,
            terminated: &self.terminated,
            actor_obs: None,
            actor_next_obs: None,
        };
        let st = self
            .agent
            .update(&batch, &UpdateOptions::default(), &mut self.rng)
            .expect("a finite synthetic update");
        st.critic.qf1_loss as f32
    }

    /// The agent (for tests).
    pub fn agent(&self) -> &Td3Agent {
        &self.agent
    }
}

/// Full TD3 updates per second on the calling thread, measured for at least `min_seconds`
/// after a short warm-up.
pub fn updates_per_second(min_seconds: f64) -> f64 {
    let mut w = Td3UpdateBench::new(1);
    metarl_nn::bench::rate(|| w.step(), min_seconds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn workload_updates_critics_actor_and_targets() {
        let mut w = Td3UpdateBench::new(2);
        let first = w.step();
        for _ in 0..40 {
            w.step();
        }
        let c = w.agent().counters();
        assert_eq!(
            (c.critic_updates, c.actor_updates, c.target_updates),
            (41, 21, 21)
        );
        assert!(w.step() < first, "the critics fit the fixed batch");
        assert!(updates_per_second(0.0) > 0.0);
    }
}
