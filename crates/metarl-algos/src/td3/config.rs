//! [`Td3Config`]: every hyper-parameter of TD3 in one struct, with the defaults of CleanRL's
//! `td3_continuous_action.py` (which are those of Fujimoto et al. 2018 except for the 256-256
//! networks, CleanRL's 25k burn-in steps and its 3e-4 step size).

use metarl_core::limits;
use metarl_core::validate::{Validate, at_least, in_closed, non_negative, positive};
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// TD3 hyper-parameters. Names follow CleanRL's command-line arguments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Adam step size of the actor and of the critics (CleanRL: 3e-4).
    pub learning_rate: f64,
    /// Replay capacity in transitions (CleanRL: 1e6).
    pub buffer_size: usize,
    /// Discount (CleanRL: 0.99).
    pub gamma: f64,
    /// Polyak weight of the target updates, `target += tau * (online - target)` (CleanRL:
    /// 0.005).
    pub tau: f64,
    /// Transitions per gradient step (CleanRL: 256).
    pub batch_size: usize,
    /// Standard deviation of the target policy smoothing noise, in units of the action
    /// half-range (CleanRL: 0.2).
    pub policy_noise: f64,
    /// Clip of the smoothing noise, in units of the action half-range (CleanRL: 0.5).
    pub noise_clip: f64,
    /// Standard deviation of the Gaussian exploration noise added to the actor's action, in
    /// units of the action half-range (CleanRL: 0.1).
    pub exploration_noise: f64,
    /// Steps of uniformly random actions before the actor acts; gradient steps start after
    /// this many steps (CleanRL: 25e3).
    pub learning_starts: u64,
    /// Critic updates per actor update; the targets are updated with the actor (CleanRL: 2).
    pub policy_frequency: u64,
    /// Hidden widths of the actor and of each critic (CleanRL: [256, 256]).
    pub hidden: Vec<usize>,
    /// Hidden activation: `relu` (CleanRL) or `tanh`.
    pub activation: String,
    /// Adam epsilon (PyTorch's default 1e-8, which CleanRL keeps).
    pub adam_eps: f64,
}

impl Default for Td3Config {
    fn default() -> Self {
        Td3Config {
            learning_rate: 3e-4,
            buffer_size: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            policy_noise: 0.2,
            noise_clip: 0.5,
            exploration_noise: 0.1,
            learning_starts: 25_000,
            policy_frequency: 2,
            hidden: vec![256, 256],
            activation: "relu".into(),
            adam_eps: 1e-8,
        }
    }
}

impl Validate for Td3Config {
    fn validate(&self) -> Result<()> {
        non_negative("td3.learning_rate", self.learning_rate)?;
        limits::in_range("td3.buffer_size", self.buffer_size, 1, limits::MAX_REPLAY)?;
        in_closed("td3.gamma", self.gamma, 0.0, 1.0)?;
        in_closed("td3.tau", self.tau, 0.0, 1.0)?;
        at_least("td3.batch_size", self.batch_size as u64, 1)?;
        non_negative("td3.policy_noise", self.policy_noise)?;
        non_negative("td3.noise_clip", self.noise_clip)?;
        non_negative("td3.exploration_noise", self.exploration_noise)?;
        at_least("td3.policy_frequency", self.policy_frequency, 1)?;
        limits::hidden("td3.hidden", &self.hidden, true, "[256, 256]")?;
        if !matches!(self.activation.as_str(), "tanh" | "relu") {
            return Err(Error::invalid(
                "td3.activation",
                &self.activation,
                "tanh, relu",
            ));
        }
        positive("td3.adam_eps", self.adam_eps)
    }
}
