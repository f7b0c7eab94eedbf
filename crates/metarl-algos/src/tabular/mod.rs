//! Tabular reinforcement learning on a [`TabularMdp`](metarl_core::tabular::TabularMdp): exact
//! dynamic programming ([`solve`](mod@solve)), model-free learners ([`learn`]), and the
//! [`Judge`] that compares a learned table with the exact one.

pub mod judge;
pub mod learn;
pub mod solve;

pub use judge::Judge;
pub use learn::{
    Decay, EpisodeEnd, EpisodeStats, Exploration, ExplorationConfig, LearnerConfig, StepSize,
    TabularAlgo, TabularLearner, Update,
};
pub use solve::{
    Solution, SolveMethod, expected_return, greedy_policy, optimal_action_mask, policy_agreement,
    policy_iteration, solve, value_iteration,
};
