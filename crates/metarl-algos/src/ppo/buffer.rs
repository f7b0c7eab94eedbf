//! [`RolloutBuffer`]: one PPO rollout, time-major (`[step][env]`), with GAE advantages.

use metarl_core::vec_env::{ActionBatch, EpisodeStats};

/// One rollout of `num_steps` steps of `num_envs` copies. Row `t * num_envs + i` is step `t`
/// of copy `i`.
///
/// `obs` are the observations the policy saw (normalised if the learner normalises);
/// `rewards` are the rewards it learns from (scaled if it scales, plus `gamma * V(final obs)`
/// on truncated steps: bootstrapping a cut-short episode instead of treating it as terminal);
/// `dones[r]` says the episode ended at that step (terminated or truncated), so no value flows
/// back across it.
#[derive(Clone, Debug)]
pub struct RolloutBuffer {
    /// Steps per copy.
    pub num_steps: usize,
    /// Environment copies.
    pub num_envs: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Observations, `rows * obs_dim`.
    pub obs: Vec<f32>,
    /// Actions taken.
    pub actions: ActionBatch,
    /// Log-probabilities of the actions under the collecting policy.
    pub logprobs: Vec<f32>,
    /// Learning rewards (see above).
    pub rewards: Vec<f32>,
    /// Whether the episode ended at this step.
    pub dones: Vec<bool>,
    /// Value estimates of `obs` under the collecting value function.
    pub values: Vec<f32>,
    /// GAE(lambda) advantages.
    pub advantages: Vec<f32>,
    /// Value targets: `advantages + values`.
    pub returns: Vec<f32>,
    /// Episodes that finished during the rollout (undiscounted, unscaled returns).
    pub episodes: Vec<EpisodeStats>,
    /// Global step count (all copies) at the end of the rollout.
    pub global_step: u64,
}

impl RolloutBuffer {
    /// Number of rows (`num_steps * num_envs`).
    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }

    /// True for an empty buffer.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Computes GAE(lambda) advantages and returns from `rewards`, `dones`, `values` and the
    /// values of the observations after the last step (`next_values`, one per copy):
    /// `delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t)`,
    /// `A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}`. Sums run in `f64`.
    pub fn compute_gae(&mut self, next_values: &[f32], gamma: f64, lambda: f64) {
        let (n, t_max) = (self.num_envs, self.num_steps);
        self.advantages = vec![0.0; n * t_max];
        self.returns = vec![0.0; n * t_max];
        for (i, &next_value) in next_values.iter().enumerate().take(n) {
            let mut last = 0.0f64;
            for t in (0..t_max).rev() {
                let r = t * n + i;
                let next_v = if t + 1 == t_max {
                    f64::from(next_value)
                } else {
                    f64::from(self.values[r + n])
                };
                let live = if self.dones[r] { 0.0 } else { 1.0 };
                let v = f64::from(self.values[r]);
                let delta = f64::from(self.rewards[r]) + gamma * next_v * live - v;
                last = delta + gamma * lambda * live * last;
                self.advantages[r] = last as f32;
                self.returns[r] = (last + v) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buffer(rewards: Vec<f32>, dones: Vec<bool>, values: Vec<f32>, n: usize) -> RolloutBuffer {
        let rows = rewards.len();
        RolloutBuffer {
            num_steps: rows / n,
            num_envs: n,
            obs_dim: 1,
            obs: vec![0.0; rows],
            actions: ActionBatch::Discrete(vec![0; rows]),
            logprobs: vec![0.0; rows],
            rewards,
            dones,
            values,
            advantages: Vec::new(),
            returns: Vec::new(),
            episodes: Vec::new(),
            global_step: 0,
        }
    }

    #[test]
    fn gae_matches_hand_computation() {
        // One copy, three steps, the episode ends after step 1.
        let mut b = buffer(
            vec![1.0, 2.0, 3.0],
            vec![false, true, false],
            vec![0.5, 1.0, 2.0],
            1,
        );
        let (g, l) = (0.9, 0.8);
        b.compute_gae(&[4.0], g, l);
        let d2 = 3.0 + g * 4.0 - 2.0;
        let d1 = 2.0 - 1.0; // done: no bootstrap
        let d0 = 1.0 + g * 1.0 - 0.5;
        let a1 = d1;
        let a0 = d0 + g * l * a1;
        let want = [a0, a1, d2];
        for (a, w) in b.advantages.iter().zip(want) {
            assert!(
                (f64::from(*a) - w).abs() < 1e-6,
                "{:?} vs {want:?}",
                b.advantages
            );
        }
        assert!((b.returns[0] - (a0 as f32 + 0.5)).abs() < 1e-6);
    }

    #[test]
    fn gae_keeps_copies_apart() {
        // Two copies interleaved row-wise; each must equal its own single-copy computation.
        let mut both = buffer(
            vec![1.0, -1.0, 0.5, 2.0],
            vec![false, false, false, true],
            vec![0.1, 0.2, 0.3, 0.4],
            2,
        );
        both.compute_gae(&[1.0, 5.0], 0.99, 0.95);
        let mut a = buffer(vec![1.0, 0.5], vec![false, false], vec![0.1, 0.3], 1);
        a.compute_gae(&[1.0], 0.99, 0.95);
        let mut b = buffer(vec![-1.0, 2.0], vec![false, true], vec![0.2, 0.4], 1);
        b.compute_gae(&[5.0], 0.99, 0.95);
        assert_eq!(
            both.advantages,
            vec![
                a.advantages[0],
                b.advantages[0],
                a.advantages[1],
                b.advantages[1]
            ]
        );
    }
}
