//! Meta-Q-Learning (Fakoor et al., ICLR 2020), the pieces that do not depend on the
//! off-policy learner:
//!
//! - [`context`]: the GRU context encoder over the recent (action, reward, observation)
//!   history and the running [`context::History`] of an episode;
//! - [`propensity`]: the regularised logistic regression that separates new-task from
//!   meta-training context features, the clipped importance weights it gives the
//!   meta-training data, their effective sample size and the proximal coefficient
//!   `λ = 1 - ESS`;
//! - the proximal term `λ ||θ - θ_meta||²` and its gradient are
//!   [`metarl_nn::params::add_proximal`], shared with TD3;
//! - [`replay`]: per-task buffers that rebuild histories from neighbouring rows;
//! - [`learner`]: [`Mql`], TD3 with context over per-task buffers, and its adaptation.

pub mod context;
pub mod learner;
pub mod propensity;
pub mod replay;

pub use context::{ContextEncoder, ContextShape, ContextWorkspace, History};
pub use learner::{AdaptConfig, AdaptStats, ContextPolicy, Mql, MqlConfig, MqlCounters, MqlNets};
pub use propensity::{
    LogisticConfig, LogisticRegression, WeightConfig, effective_sample_size, propensity_weights,
    proximal_coefficient,
};
pub use replay::{ContextReplay, MqlBatch};
