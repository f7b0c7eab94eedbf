//! Inner learners: what a meta-learner drives to adapt theta to one task.
//!
//! learn2learn's shape: clone theta, train it the ordinary way, hand back phi. The meta-learners
//! only see [`MetaParams`] and [`JobResult`]s, so a different inner learner is a new
//! [`InnerLearner`] and a new [`crate::job::InnerConfig`] variant, with no change to them.

use crate::inner_loop::{
    Counts, EnvSpec, Gradient, InnerLearner, IterationStats, JobOutput, JobResult, Work,
};
use crate::params::MetaParams;
use metarl_algos::ppo::{Ppo, PpoConfig};
use metarl_core::validate::Validate;
use metarl_core::vec_env::VecEnv;
use metarl_core::{Error, Result, Task, derive_seed};
use serde::{Deserialize, Serialize};

/// Seed coordinates under a job's seed (the PPO learner itself uses the job seed directly).
const STREAM_EVAL: u64 = 100;

/// PPO as the inner learner: `num_envs` copies of `env`, every copy on the job's task.
///
/// Each job starts a fresh learner (seeded with the job seed, so rollout noise and minibatch
/// order follow `metarl_algos::ppo`'s documented streams), loads theta and its normaliser,
/// and keeps a constant learning rate; Adam starts from zero moments and reward-scaling
/// statistics start fresh, as in a new PPO run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoInner {
    /// The environment family.
    pub env: EnvSpec,
    /// PPO hyper-parameters (`num_steps` per copy per iteration).
    pub ppo: PpoConfig,
    /// Environment copies (samples per iteration = `num_envs * ppo.num_steps`).
    pub num_envs: usize,
}

impl PpoInner {
    /// Env steps collected by one inner iteration.
    pub fn samples_per_iteration(&self) -> u64 {
        (self.num_envs * self.ppo.num_steps) as u64
    }

    fn check(&self) -> Result<()> {
        self.ppo.validate()?;
        if self.num_envs == 0 {
            return Err(Error::invalid("inner.num_envs", 0, "at least 1"));
        }
        Ok(())
    }

    /// A learner, environment copies on `task`, and theta loaded.
    fn start(&self, params: &MetaParams, task: &Task, seed: u64) -> Result<(Ppo, VecEnv)> {
        self.check()?;
        // One thread per job: the executor parallelises across jobs.
        let mut env = VecEnv::from_fn(self.num_envs, 1, |_| self.env.make())?;
        env.set_tasks(&vec![task.clone(); self.num_envs])?;
        // Built from theta directly: drawing PPO's orthogonal initialisation only to
        // overwrite it was ~8 % of a multi-headed Reptile run.
        let mut ppo = Ppo::with_params(
            self.ppo.clone(),
            env.observation_space(),
            env.action_space(),
            seed,
            params.ppo_params(),
        )?;
        ppo.set_obs_stats(params.obs_stats.clone())?;
        Ok((ppo, env))
    }
}

fn iteration_stats(buf: &metarl_algos::ppo::RolloutBuffer) -> IterationStats {
    let n = buf.episodes.len();
    if n == 0 {
        return IterationStats::default();
    }
    let k = n as f64;
    IterationStats {
        mean_return: Some(buf.episodes.iter().map(|e| e.episode_return).sum::<f64>() / k),
        success_rate: Some(buf.episodes.iter().filter(|e| e.success).count() as f64 / k),
        episodes: n,
    }
}

impl InnerLearner for PpoInner {
    fn run(&self, job: &Work<'_>) -> Result<JobResult> {
        if job.output == JobOutput::SecondOrderGradient {
            return Err(Error::invalid(
                "job output",
                "second-order-gradient with the ppo inner learner",
                "the pg inner learner for second-order MAML (PPO's clipped multi-epoch update \
                 is not differentiated through); ppo supports params, gradient-after, curve",
            ));
        }
        let (mut ppo, mut env) = self.start(job.params, job.task, job.seed)?;
        let steps = self.ppo.num_steps;
        let mut counts = Counts {
            jobs: 1,
            ..Counts::default()
        };
        let mut iterations = Vec::with_capacity(job.budget);
        let (mut eval_success, mut eval_return) = (Vec::new(), Vec::new());
        let mut eval_env = match job.output {
            JobOutput::Curve { episodes } => {
                if episodes == 0 {
                    return Err(Error::invalid("evaluation episodes", 0, "at least 1"));
                }
                let mut e = self.env.make()?;
                e.set_task(job.task)?;
                Some((e, episodes))
            }
            _ => None,
        };
        let mut evaluate = |ppo: &mut Ppo| -> Result<()> {
            if let Some((e, episodes)) = eval_env.as_mut() {
                let max = e.max_episode_steps().unwrap_or(1000);
                // The same evaluation episodes at every point, so the curve shows learning, not
                // start-state luck.
                let s = ppo.evaluate(
                    e.as_mut(),
                    *episodes,
                    derive_seed(job.seed, &[STREAM_EVAL]),
                    max,
                )?;
                eval_success.push(s.success_rate);
                eval_return.push(s.mean_return);
            }
            Ok(())
        };
        evaluate(&mut ppo)?;
        for _ in 0..job.budget {
            let buf = ppo.collect(&mut env, steps)?;
            iterations.push(iteration_stats(&buf));
            let st = ppo.update(&buf)?;
            counts.env_steps += buf.len() as u64;
            counts.inner_gradient_steps += st.minibatches as u64;
            evaluate(&mut ppo)?;
        }
        let mut after = None;
        let gradient = if job.output == JobOutput::GradientAfter {
            let buf = ppo.collect(&mut env, steps)?;
            after = Some(iteration_stats(&buf));
            counts.env_steps += buf.len() as u64;
            counts.gradient_evaluations += 1;
            let g = ppo.gradient(&buf)?;
            Some(Gradient {
                policy: g.policy,
                value: g.value,
            })
        } else {
            None
        };
        Ok(JobResult {
            params: MetaParams::from_ppo(&ppo),
            gradient,
            iterations,
            after,
            eval_success,
            eval_return,
            counts,
        })
    }

    fn initial_params(&self, seed: u64) -> Result<MetaParams> {
        self.check()?;
        let env = self.env.make()?;
        let ppo = Ppo::new(
            self.ppo.clone(),
            env.observation_space(),
            env.action_space(),
            seed,
        )?;
        Ok(MetaParams::from_ppo(&ppo))
    }
}
