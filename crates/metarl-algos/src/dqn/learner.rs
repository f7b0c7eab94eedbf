//! DQN as a `metarl train` [`Learner`]: an iteration is `steps` environment steps of the first
//! copy, with the gradient steps they trigger.

use super::Dqn;
use crate::eval::EvalStats;
use crate::learner::{Algo, FinishedEpisode, Iteration, Learner, episode_means, mean_of};
use crate::offpolicy::collect_steps;
use metarl_core::rng::{below, unit_f64};
use metarl_core::vec_env::ActionBatch;
use metarl_core::vec_env::VecEnv;
use metarl_core::{Env, Result, Rng};
use metarl_nn::Checkpoint;

/// `metrics.csv` columns of DQN runs (update statistics are means over the iteration's
/// gradient steps, empty before learning starts).
const COLUMNS: [&str; 10] = [
    "global_step",
    "iteration",
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/success_rate",
    "charts/epsilon",
    "charts/SPS",
    "losses/td_loss",
    "losses/q_values",
    "losses/grad_norm",
];

impl Learner for Dqn {
    fn algo(&self) -> Algo {
        Algo::Dqn
    }

    fn columns(&self) -> &'static [&'static str] {
        &COLUMNS
    }

    fn iterate(&mut self, vec: &mut VecEnv, steps: u64) -> Result<Iteration> {
        let env = vec.envs_mut()[0].as_mut();
        let mut epsilon = f64::NAN;
        let (finished, updates) = collect_steps(steps, || {
            let out = self.step(env)?;
            epsilon = out.epsilon;
            Ok((out.episode, out.update))
        })?;
        let episodes: Vec<FinishedEpisode> = finished.iter().map(FinishedEpisode::from).collect();
        let mut values = episode_means(&episodes);
        values.extend([
            epsilon,
            f64::NAN,
            mean_of(updates.iter().map(|u| u.td_loss)),
            mean_of(updates.iter().map(|u| u.q_values)),
            mean_of(updates.iter().map(|u| u.grad_norm)),
        ]);
        Ok(Iteration { episodes, values })
    }

    fn act(&mut self, obs: &[f32]) -> Result<ActionBatch> {
        Ok(ActionBatch::Discrete(self.greedy_actions(obs)?))
    }

    fn act_sampled(&mut self, obs: &[f32], rng: &mut Rng) -> Result<ActionBatch> {
        let greedy = self.greedy_actions(obs)?;
        let (eps, n) = (self.epsilon(), self.n_actions);
        Ok(ActionBatch::Discrete(
            greedy
                .into_iter()
                .map(|g| {
                    if unit_f64(rng) < eps {
                        below(rng, n)
                    } else {
                        g
                    }
                })
                .collect(),
        ))
    }

    fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        Dqn::evaluate(self, env, episodes, seed, max_steps)
    }

    fn save(&self, ck: &mut Checkpoint) -> Result<()> {
        Dqn::save(self, ck, Algo::Dqn.name())
    }

    fn steps_done(&self) -> u64 {
        self.counters().global_step
    }

    fn fingerprint(&self) -> u64 {
        Dqn::fingerprint(self)
    }
}
