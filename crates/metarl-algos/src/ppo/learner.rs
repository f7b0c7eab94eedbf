//! PPO as a `metarl train` [`Learner`]: an iteration is one rollout of `num_steps` steps per
//! copy and one update.

use super::Ppo;
use crate::eval::EvalStats;
use crate::learner::{Algo, FinishedEpisode, Iteration, Learner, episode_means};
use metarl_core::vec_env::ActionBatch;
use metarl_core::vec_env::VecEnv;
use metarl_core::{Env, Result, Rng};
use metarl_nn::ActionHead;
use metarl_nn::Checkpoint;

/// `metrics.csv` columns of PPO runs.
const COLUMNS: [&str; 15] = [
    "global_step",
    "iteration",
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/success_rate",
    "charts/learning_rate",
    "charts/SPS",
    "losses/policy_loss",
    "losses/value_loss",
    "losses/entropy",
    "losses/old_approx_kl",
    "losses/approx_kl",
    "losses/clipfrac",
    "losses/explained_variance",
    "losses/grad_norm",
];

impl Learner for Ppo {
    fn algo(&self) -> Algo {
        Algo::Ppo
    }

    fn columns(&self) -> &'static [&'static str] {
        &COLUMNS
    }

    fn iterate(&mut self, vec: &mut VecEnv, _steps: u64) -> Result<Iteration> {
        let num_steps = self.config().num_steps;
        let buf = self.collect(vec, num_steps)?;
        let st = self.update(&buf)?;
        let episodes: Vec<FinishedEpisode> = buf
            .episodes
            .iter()
            .map(|e| FinishedEpisode {
                episode_return: e.episode_return,
                length: e.length as u64,
                success: e.success,
            })
            .collect();
        let mut values = episode_means(&episodes);
        values.extend([
            st.learning_rate,
            f64::NAN,
            st.policy_loss,
            st.value_loss,
            st.entropy,
            st.old_approx_kl,
            st.approx_kl,
            st.clipfrac,
            st.explained_variance,
            st.grad_norm,
        ]);
        Ok(Iteration { episodes, values })
    }

    fn act(&mut self, obs: &[f32]) -> Result<ActionBatch> {
        self.act_deterministic(obs)
    }

    fn act_sampled(&mut self, obs: &[f32], rng: &mut Rng) -> Result<ActionBatch> {
        // The deterministic path checks the batch's length and values.
        self.act_deterministic(obs)?;
        let mut o = vec![0.0f32; obs.len()];
        self.normalize_into(obs, &mut o);
        let net = self.policy.net();
        let (net_params, log_std) = self.params.policy.split_at(net.num_params());
        let out = net.forward(net_params, &o, &mut self.scratch.ws_p);
        Ok(match self.policy.head() {
            ActionHead::Gaussian(g) => {
                let mut a = vec![0.0; out.len()];
                g.sample(out, log_std, rng, &mut a);
                let mut clipped = vec![0.0; a.len()];
                self.bounds.clip_into(&a, &mut clipped);
                ActionBatch::Continuous(clipped)
            }
            ActionHead::Categorical(c) => {
                let mut a = vec![0; out.len() / c.classes()];
                c.sample(out, rng, &mut a);
                ActionBatch::Discrete(a)
            }
        })
    }

    fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        Ppo::evaluate(self, env, episodes, seed, max_steps)
    }

    fn set_horizon(&mut self, iterations: u64) {
        self.anneal_over(iterations);
    }

    fn save(&self, ck: &mut Checkpoint) -> Result<()> {
        Ppo::save(self, ck, Algo::Ppo.name())
    }

    fn steps_done(&self) -> u64 {
        self.counters().global_step
    }

    fn fingerprint(&self) -> u64 {
        self.params().fingerprint()
    }
}
