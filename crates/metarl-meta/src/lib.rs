//! Meta-learners over an ordinary inner learner (PPO): first-order MAML as the Team Grasp
//! report ran it, Reptile, the report's multi-headed Reptile, and second-order MAML (Finn et
//! al. 2017) over a vanilla policy-gradient inner learner ([`pg`]).
//!
//! - [`params::MetaParams`]: theta, the PPO agent's flat parameters plus its observation
//!   normaliser, with exact averaging and Reptile's step.
//! - [`job`]: an inner loop as a pure, serialisable [`Job`] -> [`JobResult`], and [`adapt`];
//!   [`inner_loop`]: what every inner learner is given and gives back ([`InnerLearner`]);
//!   [`inner`] and [`pg`]: the inner learners ([`inner::PpoInner`], [`pg::PgInner`]).
//! - [`executor`]: the [`Executor`] trait and [`LocalExecutor`] (threads); results never
//!   depend on the number of workers.
//! - [`reptile::Reptile`] (N heads, optionally growing), [`maml::Maml`] of
//!   first or second order ([`maml::MamlOrder`]), all [`MetaLearner`]s that count env steps, gradient steps and
//!   Hessian-vector products ([`inner_loop::Counts`]).
//!
//! - [`mql`]: Meta-Q-Learning's pieces: GRU context encoder, propensity model, importance
//!   weights, effective sample size, proximal term.
//!
//! **First-order MAML, from its outer step down to PPO.** One [`MetaLearner::iterate`] of
//! [`Maml::first_order`], in the order it runs:
//!
//! 1. [`maml`]: `Maml::iterate` draws the task batch and the inner seeds
//!    ([`outer::sample_batch`], [`outer::inner_seed`]) and [`Maml::step`] hands them on;
//! 2. [`outer`]: `run_batch` makes one [`Job`] per task (theta, task, seed,
//!    [`JobOutput::GradientAfter`]) and runs them all on the [`Executor`] ([`executor`]);
//! 3. [`job`]: [`Job::run`] takes the inner learner its [`InnerConfig`] names and calls its
//!    [`InnerLearner::run`] with a [`Work`] ([`inner_loop`] holds that vocabulary);
//! 4. [`inner`]: [`PpoInner`]'s `run` loads theta into a fresh PPO learner, runs `budget`
//!    iterations of [`Ppo::collect`](metarl_algos::ppo::Ppo::collect) and
//!    [`Ppo::update`](metarl_algos::ppo::Ppo::update), collects one more rollout at the
//!    adapted parameters phi and returns [`Ppo::gradient`](metarl_algos::ppo::Ppo::gradient)
//!    there;
//! 5. [`maml`] again: `gradient_step` averages the tasks' gradients (f64, in slot order),
//!    takes the Adam step on theta (`outer::OuterAdam`) and gives theta the mean of the
//!    adapted normalisers.
//!
//! Second-order MAML takes the same path with [`pg`] in place of [`inner`]
//! ([`JobOutput::SecondOrderGradient`]); Reptile ([`reptile`]) too, with
//! [`JobOutput::Params`] and its own outer step.
//!
//! Determinism: task batches come from `derive_seed(seed, [0, iteration])`, the inner loop of
//! slot `s` is seeded with `derive_seed(seed, [1, iteration, s])`, and outer arithmetic runs
//! on the caller in slot order.

#![warn(missing_docs)]

pub mod executor;
pub mod inner;
pub mod inner_loop;
pub mod job;
pub mod maml;
pub mod mql;
pub mod outer;
pub mod params;
pub mod pg;
pub mod reptile;

pub use executor::{Executor, ExecutorProfile, LocalExecutor, WorkerProfile};
pub use inner::PpoInner;
pub use inner_loop::{Counts, EnvSpec, InnerLearner, IterationStats, JobOutput, JobResult, Work};
pub use job::{InnerConfig, Job, adapt};
pub use maml::{FoMamlConfig, Maml, MamlConfig, MamlOrder};
pub use outer::{MetaIterationStats, MetaLearner};
pub use params::MetaParams;
pub use pg::PgInner;
pub use reptile::{HeadSchedule, Reptile, ReptileConfig, ReptileStep};
