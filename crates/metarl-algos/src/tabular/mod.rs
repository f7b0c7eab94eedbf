//! Tabular reinforcement learning: exact dynamic programming ([`solve`](mod@solve)) and model-free
//! learners ([`learn`]) on a [`TabularMdp`](metarl_core::tabular::TabularMdp).

pub mod learn;
pub mod solve;

pub use learn::{
    Decay, EpisodeEnd, EpisodeStats, Exploration, ExplorationConfig, LearnerConfig, StepSize,
    TabularAlgo, TabularLearner, Update,
};
pub use solve::{
    Solution, SolveMethod, expected_return, greedy_policy, optimal_action_mask, policy_agreement,
    policy_iteration, solve, value_iteration,
};
