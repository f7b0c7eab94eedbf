//! Inner loops as pure jobs: everything an inner loop needs is in a serialisable [`Job`], and
//! [`Job::run`] is a function of it alone, so the same job gives the same [`JobResult`] bytes
//! on any thread, in any process, on any machine running the same build.
//!
//! A job names its inner learner ([`InnerConfig`]); the learners implement
//! [`InnerLearner`] over the vocabulary of
//! [`crate::inner_loop`].

use crate::inner::PpoInner;
use crate::inner_loop::{InnerLearner, JobOutput, JobResult, Work};
use crate::params::MetaParams;
use crate::pg::PgInner;
use metarl_core::{Result, Task};
use serde::{Deserialize, Serialize};

/// The inner learner and its settings. One variant per inner learner; a new learner is a new
/// variant plus an [`InnerLearner`] implementation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "learner", rename_all = "kebab-case")]
pub enum InnerConfig {
    /// PPO from `metarl-algos`.
    Ppo(PpoInner),
    /// Vanilla policy gradient ([`crate::pg`]), the inner learner of second-order MAML.
    Pg(PgInner),
}

impl InnerConfig {
    /// The learner as a trait object.
    pub fn learner(&self) -> &dyn InnerLearner {
        match self {
            InnerConfig::Ppo(p) => p,
            InnerConfig::Pg(p) => p,
        }
    }
}

/// One inner loop: adapt `params` to `task` for `budget` iterations of the inner learner, with
/// every random stream derived from `seed`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Theta, the starting point.
    pub params: MetaParams,
    /// The task to adapt to.
    pub task: Task,
    /// Inner learner and environment.
    pub config: InnerConfig,
    /// Inner iterations (for PPO: rollouts, each followed by one update).
    pub budget: usize,
    /// What to return.
    pub output: JobOutput,
    /// Seed of every random stream in the job.
    pub seed: u64,
}

impl Job {
    /// Runs the inner loop on the calling thread.
    pub fn run(&self) -> Result<JobResult> {
        self.config.learner().run(&Work {
            params: &self.params,
            task: &self.task,
            budget: self.budget,
            output: self.output,
            seed: self.seed,
        })
    }
}

/// Adapts `params` to `task` with `budget` iterations of the inner learner `config`, seeded
/// by `seed`: the meta-learner's basic operation, as a plain function.
pub fn adapt(
    config: &InnerConfig,
    params: &MetaParams,
    task: &Task,
    budget: usize,
    seed: u64,
) -> Result<JobResult> {
    Job {
        params: params.clone(),
        task: task.clone(),
        config: config.clone(),
        budget,
        output: JobOutput::Params,
        seed,
    }
    .run()
}
