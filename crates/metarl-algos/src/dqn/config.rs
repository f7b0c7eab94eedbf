//! [`DqnConfig`]: every hyper-parameter of DQN in one struct, with CleanRL's `dqn.py` defaults
//! except where the issue asks otherwise (`end_e` 0.01 instead of 0.05, Huber instead of
//! squared loss; both are settings).

use metarl_core::limits;
use metarl_core::validate::{Validate, at_least, in_closed, non_negative, positive};
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// The TD-error loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TdLoss {
    /// Huber loss with threshold `huber_delta` (PyTorch's `smooth_l1_loss` for delta 1):
    /// quadratic for small errors, linear for large ones, so one surprising target cannot
    /// produce a huge gradient.
    Huber,
    /// Mean squared error (CleanRL's `dqn.py`).
    Mse,
}

/// DQN hyper-parameters. Names follow CleanRL's command-line arguments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Environment steps of the run: the exploration schedule is a fraction of it.
    pub total_timesteps: u64,
    /// Adam step size.
    pub learning_rate: f64,
    /// Decay the step size linearly to 0 over `total_timesteps` (not in CleanRL's DQN). A
    /// constant step size leaves the Q-values jittering around their fixed point by an amount
    /// that grows with it; decaying it (Robbins-Monro) lets the fit settle, which matters
    /// when near-tied actions must be told apart (the gridworld policy tests).
    pub anneal_lr: bool,
    /// Replay capacity (transitions).
    pub buffer_size: usize,
    /// Discount.
    pub gamma: f64,
    /// Target update weight: 1 copies the online network (hard update), smaller values
    /// average (Polyak: `target += tau * (online - target)`).
    pub tau: f64,
    /// Steps between target updates.
    pub target_network_frequency: u64,
    /// Transitions per gradient step.
    pub batch_size: usize,
    /// Exploration rate at the start.
    pub start_e: f64,
    /// Exploration rate at the end of the schedule and after it.
    pub end_e: f64,
    /// Fraction of `total_timesteps` over which epsilon decays linearly.
    pub exploration_fraction: f64,
    /// Steps of pure data collection before the first gradient step.
    pub learning_starts: u64,
    /// Steps between gradient steps.
    pub train_frequency: u64,
    /// Hidden widths of the Q-network.
    pub hidden: Vec<usize>,
    /// Hidden activation: `relu` or `tanh`.
    pub activation: String,
    /// The TD loss.
    pub loss: TdLoss,
    /// Threshold of the Huber loss.
    pub huber_delta: f64,
    /// Double DQN (van Hasselt et al. 2016): the online network picks the next action, the
    /// target network values it.
    pub double_q: bool,
    /// Global gradient-norm clip; 0 disables it (CleanRL does not clip).
    pub max_grad_norm: f64,
    /// Adam epsilon (PyTorch's default 1e-8).
    pub adam_eps: f64,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            total_timesteps: 500_000,
            learning_rate: 2.5e-4,
            anneal_lr: false,
            buffer_size: 10_000,
            gamma: 0.99,
            tau: 1.0,
            target_network_frequency: 500,
            batch_size: 128,
            start_e: 1.0,
            end_e: 0.01,
            exploration_fraction: 0.5,
            learning_starts: 10_000,
            train_frequency: 10,
            hidden: vec![120, 84],
            activation: "relu".into(),
            loss: TdLoss::Mse,
            huber_delta: 1.0,
            double_q: false,
            max_grad_norm: 0.0,
            adam_eps: 1e-8,
        }
    }
}

impl Validate for DqnConfig {
    fn validate(&self) -> Result<()> {
        at_least("dqn.total_timesteps", self.total_timesteps, 1)?;
        non_negative("dqn.learning_rate", self.learning_rate)?;
        limits::in_range("dqn.buffer_size", self.buffer_size, 1, limits::MAX_REPLAY)?;
        in_closed("dqn.gamma", self.gamma, 0.0, 1.0)?;
        in_closed("dqn.tau", self.tau, 0.0, 1.0)?;
        at_least(
            "dqn.target_network_frequency",
            self.target_network_frequency,
            1,
        )?;
        at_least("dqn.batch_size", self.batch_size as u64, 1)?;
        in_closed("dqn.start_e", self.start_e, 0.0, 1.0)?;
        in_closed("dqn.end_e", self.end_e, 0.0, 1.0)?;
        in_closed(
            "dqn.exploration_fraction",
            self.exploration_fraction,
            0.0,
            1.0,
        )?;
        at_least("dqn.train_frequency", self.train_frequency, 1)?;
        // Empty is a linear Q-function.
        limits::hidden("dqn.hidden", &self.hidden, true, "[120, 84]")?;
        if !matches!(self.activation.as_str(), "tanh" | "relu") {
            return Err(Error::invalid(
                "dqn.activation",
                &self.activation,
                "tanh, relu",
            ));
        }
        positive("dqn.huber_delta", self.huber_delta)?;
        non_negative("dqn.max_grad_norm", self.max_grad_norm)?;
        positive("dqn.adam_eps", self.adam_eps)
    }
}
