//! [`PpoConfig`]: every hyper-parameter of PPO in one struct, with CleanRL's continuous-PPO
//! defaults (`ppo_continuous_action.py`).

use metarl_core::limits;
use metarl_core::validate::{Validate, at_least, in_closed, non_negative, positive};
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// PPO hyper-parameters. Names follow CleanRL's command-line arguments where there is one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Adam step size at the first update.
    pub learning_rate: f64,
    /// Anneal the learning rate linearly to 0 over the run (needs the run's iteration count,
    /// see [`super::Ppo::set_lr_schedule`]).
    pub anneal_lr: bool,
    /// Steps per environment copy per rollout (the batch is `num_steps * num_envs`).
    pub num_steps: usize,
    /// Passes over each batch.
    pub update_epochs: usize,
    /// Minibatches per pass (minibatch size = batch / num_minibatches, at least 1).
    pub num_minibatches: usize,
    /// Discount.
    pub gamma: f64,
    /// GAE lambda.
    pub gae_lambda: f64,
    /// Surrogate clipping epsilon.
    pub clip_coef: f64,
    /// Clip the value loss around the rollout's values (by `clip_coef`), as CleanRL does.
    pub clip_vloss: bool,
    /// Entropy bonus coefficient.
    pub ent_coef: f64,
    /// Value loss coefficient.
    pub vf_coef: f64,
    /// Global gradient-norm clip over both networks.
    pub max_grad_norm: f64,
    /// Stop an update's epochs once the epoch's mean approximate KL exceeds this; 0 disables.
    pub target_kl: f64,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Normalise observations by running statistics kept by the learner.
    pub norm_obs: bool,
    /// Clip normalised observations to `[-obs_clip, obs_clip]`.
    pub obs_clip: f64,
    /// Divide rewards by the running std of the discounted return (Gymnasium's
    /// `NormalizeReward`), kept by the learner.
    pub norm_reward: bool,
    /// Clip scaled rewards to `[-reward_clip, reward_clip]`.
    pub reward_clip: f64,
    /// Hidden widths of the policy and value MLPs.
    pub hidden: Vec<usize>,
    /// Hidden activation: `tanh` or `relu`.
    pub activation: String,
    /// Initial log standard deviation of the Gaussian policy.
    pub init_log_std: f64,
    /// Adam epsilon (CleanRL's PPO: 1e-5).
    pub adam_eps: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            learning_rate: 3e-4,
            anneal_lr: true,
            num_steps: 2048,
            update_epochs: 10,
            num_minibatches: 32,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: 0.0,
            norm_adv: true,
            norm_obs: true,
            obs_clip: 10.0,
            norm_reward: true,
            reward_clip: 10.0,
            hidden: vec![64, 64],
            activation: "tanh".into(),
            init_log_std: 0.0,
            adam_eps: 1e-5,
        }
    }
}

impl Validate for PpoConfig {
    fn validate(&self) -> Result<()> {
        non_negative("ppo.learning_rate", self.learning_rate)?;
        limits::in_range("ppo.num_steps", self.num_steps, 1, limits::MAX_REPLAY)?;
        at_least("ppo.update_epochs", self.update_epochs as u64, 1)?;
        at_least("ppo.num_minibatches", self.num_minibatches as u64, 1)?;
        in_closed("ppo.gamma", self.gamma, 0.0, 1.0)?;
        in_closed("ppo.gae_lambda", self.gae_lambda, 0.0, 1.0)?;
        positive("ppo.clip_coef", self.clip_coef)?;
        non_negative("ppo.ent_coef", self.ent_coef)?;
        non_negative("ppo.vf_coef", self.vf_coef)?;
        positive("ppo.max_grad_norm", self.max_grad_norm)?;
        non_negative("ppo.target_kl", self.target_kl)?;
        positive("ppo.obs_clip", self.obs_clip)?;
        positive("ppo.reward_clip", self.reward_clip)?;
        limits::hidden("ppo.hidden", &self.hidden, false, "[64, 64]")?;
        if !matches!(self.activation.as_str(), "tanh" | "relu") {
            return Err(Error::invalid(
                "ppo.activation",
                &self.activation,
                "tanh, relu",
            ));
        }
        in_closed("ppo.init_log_std", self.init_log_std, -20.0, 2.0)?;
        positive("ppo.adam_eps", self.adam_eps)
    }
}
