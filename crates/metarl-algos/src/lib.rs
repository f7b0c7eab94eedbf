//! metarl learners.
//!
//! - [`ppo`]: Proximal Policy Optimisation (CleanRL's continuous PPO) on a [`VecEnv`], with
//!   exact checkpoint/resume and an interface a meta-learner can drive.
//! - [`dqn`]: Deep Q-Networks (CleanRL's `dqn.py`) with optional Double DQN, on one [`Env`].
//! - [`mtppo`]: multi-task PPO (one PPO over a batch whose copies carry different tasks).
//! - [`td3`]: Twin Delayed DDPG (CleanRL's `td3_continuous_action.py`) on one [`Env`], and its
//!   update as public functions over explicit batches ([`td3::Td3Agent`]) for MQL.
//! - [`learner`]: the [`Learner`] trait every `metarl train` learner implements and the
//!   [`Algo`] enum that names them.
//! - [`eval`]: seeded evaluation of a fixed policy, shared by every learner.
//! - [`replay`]: uniform ring replay buffers, single- and multi-task, with exact checkpoints.
//! - [`tabular`]: exact solvers (value and policy iteration) and tabular learners (Q-learning,
//!   SARSA) with epsilon-greedy, Boltzmann and UCB exploration, for any [`TabularMdp`].
//!
//! [`TabularMdp`]: metarl_core::tabular::TabularMdp
//! [`Env`]: metarl_core::Env
//! [`VecEnv`]: metarl_core::vec_env::VecEnv

pub mod dqn;
pub mod eval;
pub mod learner;
pub mod mtppo;
mod offpolicy;
pub mod ppo;
pub mod replay;
pub mod tabular;
pub mod td3;

pub use learner::{Algo, Learner};

/// The error that stops training: a non-finite `quantity` at global step `step`.
pub(crate) fn non_finite(quantity: impl Into<String>, step: u64) -> metarl_core::Error {
    metarl_core::Error::NonFinite {
        quantity: quantity.into(),
        step,
    }
}

/// `Ok` if every value of `xs` is finite; otherwise the [`non_finite`] error naming the first
/// bad one (`what[i] (value x)`).
pub(crate) fn check_finite(xs: &[f32], what: &str, step: u64) -> metarl_core::Result<()> {
    check_finite_as(xs, step, |i, x| format!("{what}[{i}] (value {x})"))
}

/// Like [`check_finite`] for `f32` or `f64` values, with the quantity named by `name(i, x)`
/// from the index and value of the first bad entry: for batches whose entries are best named
/// by what they belong to (an environment copy, a row of a rollout) rather than by a flat
/// index. (Widening to `f64` keeps every value finite or not as it was.)
pub(crate) fn check_finite_as<T: Copy + Into<f64>>(
    xs: &[T],
    step: u64,
    name: impl FnOnce(usize, T) -> String,
) -> metarl_core::Result<()> {
    match xs.iter().position(|&x| !x.into().is_finite()) {
        None => Ok(()),
        Some(i) => Err(non_finite(name(i, xs[i]), step)),
    }
}
