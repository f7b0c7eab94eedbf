//! Shared foundations of metarl: the [`Env`] trait and its [`Space`]s, [`Task`]s that switch an
//! environment's MDP, deterministic seeding, validation helpers and the [`Error`] type.
//!
//! Every other metarl crate depends on this one and nothing here depends on them, so an
//! environment or learner written against these traits works with every other piece.

pub mod bench;
pub mod checksum;
pub mod env;
pub mod error;
pub mod io;
pub mod limits;
pub mod rng;
pub mod space;
pub mod stats;
pub mod tabular;
pub mod task;
pub mod validate;
pub mod vec_env;

pub use env::{ActionRef, Env, Step, StepInfo, TimeLimit};
pub use error::{Error, Result};
pub use rng::{Rng, derive_seed, rng_from};
pub use space::Space;
pub use task::Task;
