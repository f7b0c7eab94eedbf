//! What an inner loop is given and gives back, whichever learner runs it: the
//! [`InnerLearner`] trait, its input ([`Work`]: a job without the choice of learner), what to
//! return ([`JobOutput`]) and what comes back ([`JobResult`] with its [`Gradient`],
//! [`IterationStats`] and [`Counts`]). The inner learners ([`crate::inner::PpoInner`],
//! [`crate::pg::PgInner`]) build on this module; [`crate::job`] puts them together. The
//! meta-learners ([`crate::maml`], [`crate::reptile`]) make the jobs and hand them to an
//! [`Executor`](crate::Executor) (`outer::run_batch`), which calls [`InnerLearner::run`] through
//! [`Job::run`](crate::job::Job::run); the crate docs trace the whole path.

use crate::params::MetaParams;
use metarl_core::{Result, Task};
use serde::{Deserialize, Serialize};

/// An inner learner: runs one inner loop to completion.
pub trait InnerLearner: Send + Sync {
    /// Runs the inner loop of `job` (the [`Job`](crate::job::Job) whose `config` selected this
    /// learner).
    fn run(&self, job: &Work<'_>) -> Result<JobResult>;

    /// A random initialisation drawn from `seed`: the common starting theta of every method in
    /// a fair comparison.
    fn initial_params(&self, seed: u64) -> Result<MetaParams>;
}

/// What an inner learner is given: a [`Job`](crate::job::Job) without the choice of
/// learner (which is the learner itself).
#[derive(Clone, Copy, Debug)]
pub struct Work<'a> {
    /// Theta, the starting point.
    pub params: &'a MetaParams,
    /// The task to adapt to.
    pub task: &'a Task,
    /// Inner iterations (for PPO: rollouts, each followed by one update).
    pub budget: usize,
    /// What to return.
    pub output: JobOutput,
    /// Seed of every random stream in the job.
    pub seed: u64,
}

/// An environment by registry name and options (`metarl_envs::registry::make`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// Registry name (`point3d`, `reach`, `nav2d`, ...).
    pub name: String,
    /// The `[env]` options, without `name`.
    #[serde(default)]
    pub options: toml::Table,
}

impl EnvSpec {
    /// An environment with default options.
    pub fn named(name: &str) -> Self {
        EnvSpec {
            name: name.into(),
            options: toml::Table::new(),
        }
    }

    /// Builds one copy of the environment.
    pub fn make(&self) -> Result<Box<dyn metarl_core::Env>> {
        metarl_envs::registry::make(&self.name, &self.options)
    }
}

/// What a job returns besides its statistics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JobOutput {
    /// The adapted parameters phi (Reptile).
    Params,
    /// The inner learner's loss gradient on fresh data collected at phi (first-order MAML).
    GradientAfter,
    /// The gradient of the loss on fresh data collected at phi with respect to *theta*, through
    /// the inner steps with exact Hessian-vector products (second-order MAML; the `pg` inner
    /// learner only).
    SecondOrderGradient,
    /// Only statistics, with the deterministic policy evaluated before training and after
    /// every iteration (fine-tuning curves).
    Curve {
        /// Evaluation episodes per point of the curve.
        episodes: usize,
    },
}

/// A gradient with the same layout as [`MetaParams`]' parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gradient {
    /// Policy part.
    pub policy: Vec<f32>,
    /// Value part.
    pub value: Vec<f32>,
}

/// Per-iteration figures of an inner loop.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationStats {
    /// Mean return of the training episodes that finished during this iteration's rollout
    /// (`None` when none did).
    pub mean_return: Option<f64>,
    /// Fraction of those episodes that succeeded.
    pub success_rate: Option<f64>,
    /// Episodes finished.
    pub episodes: usize,
}

/// Counts of work done, kept per method so comparisons are fair (the report's rule).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Environment steps (transitions collected).
    pub env_steps: u64,
    /// Optimiser steps of inner learners (PPO minibatch updates).
    pub inner_gradient_steps: u64,
    /// Gradients computed without an inner optimiser step (MAML's outer gradients).
    pub gradient_evaluations: u64,
    /// Hessian-vector products (second-order MAML: one per inner step per task).
    #[serde(default)]
    pub hessian_vector_products: u64,
    /// Outer (meta) updates of theta.
    pub outer_steps: u64,
    /// Inner loops run.
    pub jobs: u64,
}

impl Counts {
    /// Adds `other` to `self`.
    pub fn add(&mut self, other: &Counts) {
        self.env_steps += other.env_steps;
        self.inner_gradient_steps += other.inner_gradient_steps;
        self.gradient_evaluations += other.gradient_evaluations;
        self.hessian_vector_products += other.hessian_vector_products;
        self.outer_steps += other.outer_steps;
        self.jobs += other.jobs;
    }
}

/// What a job produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// Phi, with the normaliser statistics after adaptation (always set; Reptile reads the
    /// parameters, MAML the statistics).
    pub params: MetaParams,
    /// The outer gradient, for [`JobOutput::GradientAfter`] and
    /// [`JobOutput::SecondOrderGradient`].
    pub gradient: Option<Gradient>,
    /// One entry per inner iteration.
    pub iterations: Vec<IterationStats>,
    /// The episodes of the outer rollout at phi, for the gradient outputs (MAML's
    /// post-adaptation return).
    #[serde(default)]
    pub after: Option<IterationStats>,
    /// Evaluated success rate before training and after each iteration, for
    /// [`JobOutput::Curve`].
    pub eval_success: Vec<f64>,
    /// Evaluated mean return at the same points.
    pub eval_return: Vec<f64>,
    /// Work done.
    pub counts: Counts,
}
