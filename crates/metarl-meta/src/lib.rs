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
