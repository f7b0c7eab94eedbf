//! TD3 as a `metarl train` [`Learner`]: an iteration is `steps` environment steps of the first
//! copy, with the updates they trigger.

use super::{CriticStats, Td3};
use crate::eval::EvalStats;
use crate::learner::{Algo, FinishedEpisode, Iteration, Learner, episode_means, mean_of};
use crate::offpolicy::collect_steps;
use metarl_core::rng::unit_f64;
use metarl_core::vec_env::ActionBatch;
use metarl_core::vec_env::VecEnv;
use metarl_core::{Env, Result, Rng};
use metarl_nn::Checkpoint;
use rand::Rng as _;
use rand_distr::StandardNormal;

/// `metrics.csv` columns of TD3 runs (means over the iteration's updates; `actor_loss` over
/// its actor updates; empty before learning starts).
const COLUMNS: [&str; 13] = [
    "global_step",
    "iteration",
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/success_rate",
    "charts/learning_rate",
    "charts/SPS",
    "losses/qf1_loss",
    "losses/qf2_loss",
    "losses/qf_loss",
    "losses/qf1_values",
    "losses/qf2_values",
    "losses/actor_loss",
];

impl Learner for Td3 {
    fn algo(&self) -> Algo {
        Algo::Td3
    }

    fn columns(&self) -> &'static [&'static str] {
        &COLUMNS
    }

    fn iterate(&mut self, vec: &mut VecEnv, steps: u64) -> Result<Iteration> {
        let env = vec.envs_mut()[0].as_mut();
        let (finished, updates) = collect_steps(steps, || {
            let out = self.step(env)?;
            Ok((out.episode, out.update))
        })?;
        let episodes: Vec<FinishedEpisode> = finished.iter().map(FinishedEpisode::from).collect();
        let c = |f: &dyn Fn(&CriticStats) -> f64| mean_of(updates.iter().map(|u| f(&u.critic)));
        let mut values = episode_means(&episodes);
        values.extend([
            self.config().learning_rate,
            f64::NAN,
            c(&|s| s.qf1_loss),
            c(&|s| s.qf2_loss),
            // CleanRL logs qf_loss / 2, the mean of the two critics' losses.
            c(&|s| (s.qf1_loss + s.qf2_loss) / 2.0),
            c(&|s| s.qf1_values),
            c(&|s| s.qf2_values),
            mean_of(updates.iter().filter_map(|u| u.actor.map(|a| a.actor_loss))),
        ]);
        Ok(Iteration { episodes, values })
    }

    fn act(&mut self, obs: &[f32]) -> Result<ActionBatch> {
        Ok(ActionBatch::Continuous(self.act_deterministic(obs)?))
    }

    fn act_sampled(&mut self, obs: &[f32], rng: &mut Rng) -> Result<ActionBatch> {
        let mut a = self.act_deterministic(obs)?;
        let warm = self.counters().global_step < self.config().learning_starts;
        let sigma = self.config().exploration_noise as f32;
        let (low, high, scale) = (
            self.agent.action_low(),
            self.agent.action_high(),
            self.agent.action_scale(),
        );
        for row in a.chunks_exact_mut(low.len()) {
            for (j, x) in row.iter_mut().enumerate() {
                *x = if warm {
                    low[j] + (high[j] - low[j]) * unit_f64(rng) as f32
                } else {
                    let eps: f32 = rng.sample(StandardNormal);
                    (*x + eps * sigma * scale[j]).clamp(low[j], high[j])
                };
            }
        }
        Ok(ActionBatch::Continuous(a))
    }

    fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        Td3::evaluate(self, env, episodes, seed, max_steps)
    }

    fn save(&self, ck: &mut Checkpoint) -> Result<()> {
        Td3::save(self, ck, Algo::Td3.name())
    }

    fn steps_done(&self) -> u64 {
        self.counters().global_step
    }

    fn fingerprint(&self) -> u64 {
        Td3::fingerprint(self)
    }
}
