//! Proximal Policy Optimisation (Schulman et al. 2017) as CleanRL's `ppo_continuous_action.py`
//! runs it: clipped surrogate, GAE(lambda), optionally clipped value loss, entropy bonus,
//! per-minibatch advantage normalisation, several epochs of shuffled minibatches, optional KL
//! early stop, global gradient-norm clipping, linear learning-rate annealing, observation
//! normalisation and reward scaling kept by the learner.
//!
//! Separate policy and value MLPs, each one flat parameter vector ([`PpoParams`]); the
//! Gaussian policy's state-independent log-std are the last `act_dim` entries of the policy
//! vector. Box action spaces get a diagonal Gaussian (samples clipped into the box before they
//! reach the environment, the log-probability is of the unclipped sample, as CleanRL's
//! `ClipAction` wrapper does), discrete ones a categorical.
//!
//! The learner is a value a meta-learner can drive: [`Ppo::collect`] a rollout from a
//! [`VecEnv`], [`Ppo::update`] on it, or take [`Ppo::gradient`] without applying it (first-order
//! MAML), and move parameters in and out with [`Ppo::params`] / [`Ppo::set_params`].
//!
//! Determinism: the action noise of rollout `k` comes from `derive_seed(seed, [0, k])` and the
//! minibatch shuffle of update `k` from `derive_seed(seed, [1, k])`; everything else is
//! arithmetic on the calling thread in a fixed order, so the same seed gives the same bits
//! whatever the VecEnv's thread count, and a checkpoint (which stores the counters, not RNG
//! states) resumes exactly.
//!
//! Non-finite observations, rewards, network outputs, losses, gradients or parameters stop
//! with [`Error::NonFinite`] naming the quantity and the global step; nothing is applied from
//! the step that produced them.

mod buffer;
mod config;
mod learner;

pub use buffer::RolloutBuffer;
pub use config::PpoConfig;

use crate::eval::EvalStats;
use crate::non_finite;
use metarl_core::rng::below;
use metarl_core::stats::RunningStats;
use metarl_core::validate::Validate;
use metarl_core::vec_env::{ActionBatch, Actions, VecEnv};
use metarl_core::{Env, Error, Result, Rng, Space, derive_seed, rng_from};
use metarl_nn::checkpoint::Checkpoint;
use metarl_nn::init::{GAIN_HIDDEN, GAIN_POLICY_OUTPUT, GAIN_VALUE_OUTPUT};
use metarl_nn::optim::{Adam, AdamConfig, LrSchedule, clip_grad_norm};
use metarl_nn::{Activation, Categorical, DiagGaussian, Mlp, MlpWorkspace};
use serde::{Deserialize, Serialize};

/// Random-stream coordinates under the learner's seed.
const STREAM_ACTIONS: u64 = 0;
const STREAM_SHUFFLE: u64 = 1;
const STREAM_INIT: u64 = 2;
const STREAM_ENV_RESET: u64 = 3;

/// The two parameter vectors of a PPO agent.
#[derive(Clone, Debug, PartialEq)]
pub struct PpoParams {
    /// Policy MLP parameters, followed by the log-std for Gaussian policies.
    pub policy: Vec<f32>,
    /// Value MLP parameters.
    pub value: Vec<f32>,
}

impl PpoParams {
    /// The parameter fingerprint ([`metarl_nn::params::fingerprint`]) of policy then value.
    pub fn fingerprint(&self) -> u64 {
        metarl_nn::params::fingerprint(&[&self.policy, &self.value])
    }
}

/// What kind of action distribution the policy has.
#[derive(Clone, Debug, PartialEq)]
pub enum PolicyHead {
    /// Diagonal Gaussian over a box; samples are clipped into `[low, high]` (where finite)
    /// before they are sent to the environment.
    Gaussian {
        /// The distribution.
        head: DiagGaussian,
        /// Lower bounds of the action box.
        low: Vec<f32>,
        /// Upper bounds of the action box.
        high: Vec<f32>,
    },
    /// Categorical over `n` actions.
    Categorical(Categorical),
}

/// Statistics of one [`Ppo::update`], named as CleanRL logs them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// `losses/policy_loss`: mean clipped surrogate loss.
    pub policy_loss: f64,
    /// `losses/value_loss`: mean value loss (`0.5 * squared error`, clipped if configured).
    pub value_loss: f64,
    /// `losses/entropy`: mean policy entropy.
    pub entropy: f64,
    /// `losses/old_approx_kl`: mean of `-log ratio`.
    pub old_approx_kl: f64,
    /// `losses/approx_kl`: mean of `(ratio - 1) - log ratio` (Schulman's low-variance estimator).
    pub approx_kl: f64,
    /// `losses/clipfrac`: fraction of samples whose ratio left `[1 - clip, 1 + clip]`.
    pub clipfrac: f64,
    /// `losses/explained_variance`: `1 - Var(returns - values) / Var(returns)`.
    pub explained_variance: f64,
    /// `charts/learning_rate`: the rate used for this update.
    pub learning_rate: f64,
    /// Mean global gradient norm before clipping.
    pub grad_norm: f64,
    /// Epochs actually run (fewer than configured after a KL early stop).
    pub epochs: usize,
    /// Minibatch gradient steps taken.
    pub minibatches: usize,
}

/// A gradient of the PPO loss, not applied (see [`Ppo::gradient`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PpoGradient {
    /// d loss / d policy parameters.
    pub policy: Vec<f32>,
    /// d loss / d value parameters.
    pub value: Vec<f32>,
    /// The loss terms at the point of the gradient.
    pub stats: UpdateStats,
}

/// Learner counters (stored in checkpoints).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Environment steps collected, over all copies.
    pub global_step: u64,
    /// Rollouts collected.
    pub rollouts: u64,
    /// Updates applied.
    pub updates: u64,
}

/// Scratch buffers for a minibatch (not part of the learner's state).
#[derive(Default)]
struct Scratch {
    ws_p: MlpWorkspace,
    ws_v: MlpWorkspace,
    obs: Vec<f32>,
    act_f: Vec<f32>,
    act_d: Vec<usize>,
    old_logp: Vec<f32>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    old_v: Vec<f32>,
    logp: Vec<f32>,
    dlogp: Vec<f32>,
    dout: Vec<f32>,
    dv: Vec<f32>,
    ent: Vec<f32>,
    dent: Vec<f32>,
}

/// The PPO learner: networks, parameters, optimiser and normaliser state, counters.
pub struct Ppo {
    config: PpoConfig,
    seed: u64,
    obs_dim: usize,
    head: PolicyHead,
    policy_net: Mlp,
    value_net: Mlp,
    params: PpoParams,
    adam_policy: Adam,
    adam_value: Adam,
    lr_schedule: LrSchedule,
    obs_stats: RunningStats,
    ret_stats: RunningStats,
    /// Discounted return of the episode in progress of each copy (for reward scaling).
    disc_returns: Vec<f64>,
    counters: Counters,
    scratch: Scratch,
}

/// The part of the learner's state that is not a tensor, as stored in checkpoints (floats as
/// bit patterns so the JSON round trip is exact).
#[derive(Serialize, Deserialize)]
struct SavedState {
    config: PpoConfig,
    seed: u64,
    counters: Counters,
    lr_schedule: LrSchedule,
    obs_stats: (Vec<u64>, Vec<u64>, u64),
    ret_stats: (Vec<u64>, Vec<u64>, u64),
    disc_returns: Vec<u64>,
}

fn stats_bits(s: &RunningStats) -> (Vec<u64>, Vec<u64>, u64) {
    (
        s.mean.iter().map(|x| x.to_bits()).collect(),
        s.var.iter().map(|x| x.to_bits()).collect(),
        s.count.to_bits(),
    )
}

fn stats_from_bits(b: &(Vec<u64>, Vec<u64>, u64), dim: usize) -> Result<RunningStats> {
    let s = RunningStats {
        mean: b.0.iter().map(|x| f64::from_bits(*x)).collect(),
        var: b.1.iter().map(|x| f64::from_bits(*x)).collect(),
        count: f64::from_bits(b.2),
    };
    s.check(dim)?;
    Ok(s)
}

/// Checks that `params` has `policy` and `value` entries, all finite.
fn check_params(params: &PpoParams, policy: usize, value: usize) -> Result<()> {
    for (what, new, len) in [
        ("policy", &params.policy, policy),
        ("value", &params.value, value),
    ] {
        if new.len() != len {
            return Err(Error::invalid(
                format!("{what} parameters"),
                format!("{} values", new.len()),
                format!("{len} values"),
            ));
        }
        if let Some(i) = new.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid(
                format!("{what} parameters[{i}]"),
                new[i],
                "finite",
            ));
        }
    }
    Ok(())
}

impl Ppo {
    /// A learner for the given spaces, networks initialised as CleanRL does (orthogonal,
    /// gains sqrt(2) / 0.01 policy output / 1 value output, zero biases, log-std
    /// `init_log_std`) from `seed`. The learning rate is constant until
    /// [`Ppo::set_lr_schedule`] (the training loop sets the annealing horizon).
    pub fn new(
        config: PpoConfig,
        observation_space: &Space,
        action_space: &Space,
        seed: u64,
    ) -> Result<Self> {
        Self::build(config, observation_space, action_space, seed, None)
    }

    /// A learner like [`Ppo::new`] but starting from `params` instead of a fresh orthogonal
    /// initialisation (lengths must match the networks and values be finite, as for
    /// [`Ppo::set_params`]). The result is the same learner, bit for bit, as `Ppo::new`
    /// followed by `set_params(&params)`: the initialisation's random stream is used by
    /// nothing else. It skips drawing an initialisation that would be overwritten at once:
    /// a meta-learner's inner loop builds one learner per task per iteration for one short
    /// adaptation, and the draw was ~7-9 % of such a run.
    pub fn with_params(
        config: PpoConfig,
        observation_space: &Space,
        action_space: &Space,
        seed: u64,
        params: PpoParams,
    ) -> Result<Self> {
        Self::build(config, observation_space, action_space, seed, Some(params))
    }

    fn build(
        config: PpoConfig,
        observation_space: &Space,
        action_space: &Space,
        seed: u64,
        init: Option<PpoParams>,
    ) -> Result<Self> {
        config.validate()?;
        let obs_dim = observation_space.flat_dim();
        if obs_dim == 0 {
            return Err(Error::invalid(
                "observation space",
                "0 dimensions",
                "at least 1",
            ));
        }
        let (head, out_dim, extra) = match action_space {
            Space::Box { low, high } => {
                let d = low.len();
                if d == 0 {
                    return Err(Error::invalid(
                        "action space",
                        "an empty box",
                        "at least 1 dimension",
                    ));
                }
                (
                    PolicyHead::Gaussian {
                        head: DiagGaussian::new(d),
                        low: low.clone(),
                        high: high.clone(),
                    },
                    d,
                    d,
                )
            }
            Space::Discrete { n } => (
                PolicyHead::Categorical(Categorical::new((*n).max(1))),
                *n,
                0,
            ),
        };
        let act: Activation = config.activation.parse()?;
        let widths = |out: usize| {
            let mut w = vec![obs_dim];
            w.extend_from_slice(&config.hidden);
            w.push(out);
            w
        };
        let policy_net = Mlp::new(&widths(out_dim), act)?;
        let value_net = Mlp::new(&widths(1), act)?;
        let np = policy_net.num_params();
        let (policy, value) = match init {
            Some(p) => {
                check_params(&p, np + extra, value_net.num_params())?;
                (p.policy, p.value)
            }
            None => {
                let mut rng = rng_from(derive_seed(seed, &[STREAM_INIT]));
                let mut policy = vec![0.0; np + extra];
                policy_net.init_orthogonal(
                    &mut policy[..np],
                    GAIN_HIDDEN,
                    GAIN_POLICY_OUTPUT,
                    &mut rng,
                );
                policy[np..].fill(config.init_log_std as f32);
                let mut value = value_net.zeros();
                value_net.init_orthogonal(&mut value, GAIN_HIDDEN, GAIN_VALUE_OUTPUT, &mut rng);
                (policy, value)
            }
        };
        let adam_cfg = AdamConfig {
            lr: config.learning_rate as f32,
            eps: config.adam_eps as f32,
            ..AdamConfig::default()
        };
        Ok(Ppo {
            adam_policy: Adam::new(policy.len(), adam_cfg),
            adam_value: Adam::new(value.len(), adam_cfg),
            lr_schedule: LrSchedule::Constant {
                lr: config.learning_rate as f32,
            },
            obs_stats: RunningStats::new(obs_dim),
            ret_stats: RunningStats::new(1),
            disc_returns: Vec::new(),
            counters: Counters::default(),
            scratch: Scratch::default(),
            params: PpoParams { policy, value },
            config,
            seed,
            obs_dim,
            head,
            policy_net,
            value_net,
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The seed every random stream of this learner derives from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Counters: steps collected, rollouts, updates.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The policy's action distribution.
    pub fn head(&self) -> &PolicyHead {
        &self.head
    }

    /// The policy MLP's shape (its parameters are the first `num_params` of
    /// [`PpoParams::policy`]).
    pub fn policy_net(&self) -> &Mlp {
        &self.policy_net
    }

    /// The value MLP's shape.
    pub fn value_net(&self) -> &Mlp {
        &self.value_net
    }

    /// The current parameters.
    pub fn params(&self) -> &PpoParams {
        &self.params
    }

    /// Replaces the parameters (e.g. a meta-learner's theta); lengths must match and values be
    /// finite. Optimiser and normaliser state are kept.
    pub fn set_params(&mut self, params: &PpoParams) -> Result<()> {
        check_params(params, self.params.policy.len(), self.params.value.len())?;
        self.params.policy.copy_from_slice(&params.policy);
        self.params.value.copy_from_slice(&params.value);
        Ok(())
    }

    /// Sets the learning-rate schedule, indexed by the update counter. [`Ppo::anneal_over`]
    /// is the usual choice.
    pub fn set_lr_schedule(&mut self, schedule: LrSchedule) {
        self.lr_schedule = schedule;
    }

    /// CleanRL's schedule for a run of `iterations` updates: linear to 0 if `anneal_lr`,
    /// constant otherwise.
    pub fn anneal_over(&mut self, iterations: u64) {
        let lr = self.config.learning_rate as f32;
        self.lr_schedule = if self.config.anneal_lr {
            LrSchedule::Linear {
                lr,
                total: iterations,
            }
        } else {
            LrSchedule::Constant { lr }
        };
    }

    /// The schedule in force.
    pub fn lr_schedule(&self) -> LrSchedule {
        self.lr_schedule
    }

    /// Resets both Adam optimisers (e.g. before adapting to a new task).
    pub fn reset_optimizer(&mut self) {
        self.adam_policy.reset();
        self.adam_value.reset();
    }

    /// The observation normaliser's statistics.
    pub fn obs_stats(&self) -> &RunningStats {
        &self.obs_stats
    }

    /// Replaces the observation statistics (e.g. shared from a meta-learner).
    pub fn set_obs_stats(&mut self, stats: RunningStats) -> Result<()> {
        stats.check(self.obs_dim)?;
        self.obs_stats = stats;
        Ok(())
    }

    fn normalize_into(&self, raw: &[f32], out: &mut [f32]) {
        if !self.config.norm_obs {
            out.copy_from_slice(raw);
            return;
        }
        let clip = self.config.obs_clip;
        let d = self.obs_dim;
        for (row_o, row_r) in out.chunks_exact_mut(d).zip(raw.chunks_exact(d)) {
            for (k, (o, &x)) in row_o.iter_mut().zip(row_r).enumerate() {
                let z =
                    (f64::from(x) - self.obs_stats.mean[k]) / (self.obs_stats.var[k] + 1e-8).sqrt();
                *o = z.clamp(-clip, clip) as f32;
            }
        }
    }

    fn check_obs(raw: &[f32], d: usize, step: u64, what: &str) -> Result<()> {
        match raw.iter().position(|x| !x.is_finite()) {
            None => Ok(()),
            Some(p) => Err(non_finite(
                format!(
                    "{what}[{}] of environment copy {} (value {})",
                    p % d,
                    p / d,
                    raw[p]
                ),
                step,
            )),
        }
    }

    /// Collects `steps` steps from every copy of `env` with the current (stochastic) policy,
    /// then computes GAE. The first call resets `env` with `derive_seed(seed, [3])`; later calls
    /// continue its episodes (call [`VecEnv::reset`] yourself to start fresh ones, e.g. after
    /// switching tasks). Observation and return statistics are updated as the rollout goes.
    pub fn collect<E: Env>(&mut self, env: &mut VecEnv<E>, steps: usize) -> Result<RolloutBuffer> {
        if steps == 0 {
            return Err(Error::invalid("rollout steps", 0, "at least 1"));
        }
        if env.obs_dim() != self.obs_dim || !self.action_space_matches(env.action_space()) {
            return Err(Error::Usage(format!(
                "the VecEnv's spaces ({}-D observations, {:?}) differ from the ones this PPO \
                 learner was built for ({}-D observations)",
                env.obs_dim(),
                env.action_space(),
                self.obs_dim
            )));
        }
        let n = env.num_envs();
        if self.disc_returns.len() != n {
            self.disc_returns = vec![0.0; n];
        }
        if self.counters.rollouts == 0
            && self.counters.global_step == 0
            && env.pending_episodes() == 0
        {
            // A fresh learner on a fresh batch: nothing to continue. Resetting here (rather
            // than asking the caller) keeps "same seed, same run" true by default.
            env.reset(derive_seed(self.seed, &[STREAM_ENV_RESET]))?;
        }
        let d = self.obs_dim;
        let rows = steps * n;
        let mut rng = rng_from(derive_seed(
            self.seed,
            &[STREAM_ACTIONS, self.counters.rollouts],
        ));
        let continuous = matches!(self.head, PolicyHead::Gaussian { .. });
        let ad = match &self.head {
            PolicyHead::Gaussian { head, .. } => head.dim(),
            PolicyHead::Categorical(_) => 1,
        };
        let mut obs = vec![0.0f32; rows * d];
        let mut act_f = if continuous {
            vec![0.0f32; rows * ad]
        } else {
            Vec::new()
        };
        let mut act_d = if continuous {
            Vec::new()
        } else {
            vec![0usize; rows]
        };
        let mut logprobs = vec![0.0f32; rows];
        let mut rewards = vec![0.0f32; rows];
        let mut dones = vec![false; rows];
        let mut values = vec![0.0f32; rows];
        let mut env_act = vec![0.0f32; n * ad];
        let mut idx_act = vec![0usize; n];
        let mut final_rows: Vec<usize> = Vec::new();
        let mut final_obs: Vec<f32> = Vec::new();
        let mut episodes = Vec::new();
        let np = self.policy_net.num_params();
        let mut step = self.counters.global_step;
        // Per-step buffers, allocated once per rollout rather than once per step.
        let mut o = vec![0.0f32; n * d];
        let mut scaled: Vec<f64> = Vec::with_capacity(n);
        for t in 0..steps {
            let r0 = t * n;
            let raw = env.obs();
            Self::check_obs(raw, d, step, "observation")?;
            if self.config.norm_obs {
                self.obs_stats.update_batch(raw);
            }
            self.normalize_into(raw, &mut o);
            obs[r0 * d..(r0 + n) * d].copy_from_slice(&o);
            let out =
                self.policy_net
                    .forward(&self.params.policy[..np], &o, &mut self.scratch.ws_p);
            if let Some(p) = out.iter().position(|x| !x.is_finite()) {
                return Err(non_finite(format!("policy output[{p}]"), step));
            }
            let lp = &mut logprobs[r0..r0 + n];
            match &self.head {
                PolicyHead::Gaussian { head, low, high } => {
                    let log_std = &self.params.policy[np..];
                    let a = &mut act_f[r0 * ad..(r0 + n) * ad];
                    head.sample(out, log_std, &mut rng, a);
                    head.log_prob(out, log_std, a, lp);
                    for (row_e, row_a) in env_act.chunks_exact_mut(ad).zip(a.chunks_exact(ad)) {
                        for (k, (e, &x)) in row_e.iter_mut().zip(row_a).enumerate() {
                            *e = x.max(low[k]).min(high[k]);
                        }
                    }
                }
                PolicyHead::Categorical(c) => {
                    let a = &mut idx_act[..];
                    c.sample(out, &mut rng, a);
                    c.log_prob(out, a, lp);
                    act_d[r0..r0 + n].copy_from_slice(a);
                }
            }
            // A finite network output can still give an infinite sample (a huge log-std).
            if continuous {
                let a = &act_f[r0 * ad..(r0 + n) * ad];
                if let Some(p) = a.iter().position(|x| !x.is_finite()) {
                    return Err(non_finite(
                        format!("sampled action[{}] of environment copy {}", p % ad, p / ad),
                        step,
                    ));
                }
            }
            if let Some(i) = logprobs[r0..r0 + n].iter().position(|x| !x.is_finite()) {
                return Err(non_finite(
                    format!("action log-probability of environment copy {i}"),
                    step,
                ));
            }
            let v = self
                .value_net
                .forward(&self.params.value, &o, &mut self.scratch.ws_v);
            if let Some(p) = v.iter().position(|x| !x.is_finite()) {
                return Err(non_finite(
                    format!("value estimate of environment copy {p}"),
                    step,
                ));
            }
            values[r0..r0 + n].copy_from_slice(v);
            if continuous {
                env.step(Actions::Continuous(&env_act))?;
            } else {
                env.step(Actions::Discrete(&idx_act))?;
            }
            step += n as u64;
            self.counters.global_step = step;
            // Rewards: check, scale (running std of the discounted return), bootstrap
            // truncated episodes from the value of their final observation.
            let raw_r = env.rewards();
            if let Some(i) = raw_r.iter().position(|x| !x.is_finite()) {
                return Err(non_finite(
                    format!("reward of environment copy {i} ({})", raw_r[i]),
                    step,
                ));
            }
            scaled.clear();
            scaled.extend_from_slice(raw_r);
            if self.config.norm_reward {
                let g = self.config.gamma;
                for (dr, &r) in self.disc_returns.iter_mut().zip(raw_r) {
                    *dr = *dr * g + r;
                }
                self.ret_stats.update_batch(&self.disc_returns);
                let s = (self.ret_stats.var[0] + 1e-8).sqrt();
                let c = self.config.reward_clip;
                for r in &mut scaled {
                    *r = (*r / s).clamp(-c, c);
                }
            }
            final_rows.clear();
            final_obs.clear();
            let (term, trunc) = (env.terminated(), env.truncated());
            for i in 0..n {
                let done = term[i] || trunc[i];
                dones[r0 + i] = done;
                if done {
                    self.disc_returns[i] = 0.0;
                }
                if trunc[i] && !term[i] {
                    if let Some(f) = env.final_obs(i) {
                        final_rows.push(i);
                        final_obs.extend_from_slice(f);
                    }
                }
            }
            if !final_rows.is_empty() {
                Self::check_obs(&final_obs, d, step, "final observation")?;
                let mut fo = vec![0.0f32; final_obs.len()];
                self.normalize_into(&final_obs, &mut fo);
                let fv = self
                    .value_net
                    .forward(&self.params.value, &fo, &mut self.scratch.ws_v);
                if let Some(p) = fv.iter().position(|x| !x.is_finite()) {
                    return Err(non_finite(
                        format!("value of the final observation of copy {}", final_rows[p]),
                        step,
                    ));
                }
                let g = self.config.gamma;
                for (&i, &v) in final_rows.iter().zip(fv) {
                    scaled[i] += g * f64::from(v);
                }
            }
            for (dst, &r) in rewards[r0..r0 + n].iter_mut().zip(&scaled) {
                *dst = r as f32;
            }
            episodes.extend(env.drain_episodes());
        }
        let raw = env.obs();
        Self::check_obs(raw, d, step, "observation")?;
        self.normalize_into(raw, &mut o);
        let next_values = self
            .value_net
            .forward(&self.params.value, &o, &mut self.scratch.ws_v)
            .to_vec();
        if next_values.iter().any(|x| !x.is_finite()) {
            return Err(non_finite("value estimate of the next observation", step));
        }
        self.counters.rollouts += 1;
        let mut buf = RolloutBuffer {
            num_steps: steps,
            num_envs: n,
            obs_dim: d,
            obs,
            actions: if continuous {
                ActionBatch::Continuous(act_f)
            } else {
                ActionBatch::Discrete(act_d)
            },
            logprobs,
            rewards,
            dones,
            values,
            advantages: Vec::new(),
            returns: Vec::new(),
            episodes,
            global_step: step,
        };
        buf.compute_gae(&next_values, self.config.gamma, self.config.gae_lambda);
        Ok(buf)
    }

    fn action_space_matches(&self, space: &Space) -> bool {
        match (&self.head, space) {
            (PolicyHead::Gaussian { low, high, .. }, Space::Box { low: l, high: h }) => {
                low == l && high == h
            }
            (PolicyHead::Categorical(c), Space::Discrete { n }) => c.classes() == (*n).max(1),
            _ => false,
        }
    }

    fn check_buffer(&self, buf: &RolloutBuffer) -> Result<()> {
        let rows = buf.len();
        let ok_actions = match (&buf.actions, &self.head) {
            (ActionBatch::Continuous(a), PolicyHead::Gaussian { head, .. }) => {
                a.len() == rows * head.dim()
            }
            (ActionBatch::Discrete(a), PolicyHead::Categorical(_)) => a.len() == rows,
            _ => false,
        };
        if rows == 0
            || buf.obs_dim != self.obs_dim
            || buf.obs.len() != rows * self.obs_dim
            || !ok_actions
            || [
                buf.logprobs.len(),
                buf.values.len(),
                buf.advantages.len(),
                buf.returns.len(),
            ]
            .iter()
            .any(|&l| l != rows)
        {
            return Err(Error::Usage(
                "rollout buffer does not fit this PPO learner (shapes differ or GAE was not computed)".into(),
            ));
        }
        Ok(())
    }

    /// Accumulates the gradient of the PPO loss over the rows `idx` of `buf` into `gp`/`gv`
    /// (which must be zeroed by the caller) and returns the loss terms (per-minibatch means).
    fn minibatch_grad(
        &mut self,
        buf: &RolloutBuffer,
        idx: &[usize],
        gp: &mut [f32],
        gv: &mut [f32],
    ) -> MbStats {
        let m = idx.len();
        let mf = m as f32;
        let d = self.obs_dim;
        let cfg = &self.config;
        let clip = cfg.clip_coef as f32;
        let s = &mut self.scratch;
        s.obs.clear();
        s.old_logp.clear();
        s.adv.clear();
        s.ret.clear();
        s.old_v.clear();
        for &r in idx {
            s.obs.extend_from_slice(&buf.obs[r * d..(r + 1) * d]);
            s.old_logp.push(buf.logprobs[r]);
            s.adv.push(buf.advantages[r]);
            s.ret.push(buf.returns[r]);
            s.old_v.push(buf.values[r]);
        }
        if cfg.norm_adv && m > 1 {
            let mean = s.adv.iter().map(|&a| f64::from(a)).sum::<f64>() / m as f64;
            let var = s
                .adv
                .iter()
                .map(|&a| (f64::from(a) - mean).powi(2))
                .sum::<f64>()
                / (m - 1) as f64;
            let sd = var.sqrt() + 1e-8;
            for a in &mut s.adv {
                *a = ((f64::from(*a) - mean) / sd) as f32;
            }
        }
        let np = self.policy_net.num_params();
        let (pp, extra) = self.params.policy.split_at(np);
        let (gpm, gextra) = gp.split_at_mut(np);
        let out = self.policy_net.forward(pp, &s.obs, &mut s.ws_p);
        s.logp.resize(m, 0.0);
        s.dlogp.resize(m, 0.0);
        s.dout.clear();
        s.dout.resize(out.len(), 0.0);
        let entropy = match &self.head {
            PolicyHead::Gaussian { head, .. } => {
                let ad = head.dim();
                s.act_f.clear();
                if let ActionBatch::Continuous(a) = &buf.actions {
                    for &r in idx {
                        s.act_f.extend_from_slice(&a[r * ad..(r + 1) * ad]);
                    }
                }
                head.log_prob(out, extra, &s.act_f, &mut s.logp);
                f64::from(head.entropy(extra))
            }
            PolicyHead::Categorical(c) => {
                s.act_d.clear();
                if let ActionBatch::Discrete(a) = &buf.actions {
                    s.act_d.extend(idx.iter().map(|&r| a[r]));
                }
                c.log_prob(out, &s.act_d, &mut s.logp);
                s.ent.resize(m, 0.0);
                c.entropy(out, &mut s.ent);
                s.ent.iter().map(|&e| f64::from(e)).sum::<f64>() / m as f64
            }
        };
        let mut st = MbStats {
            entropy,
            ..MbStats::default()
        };
        for i in 0..m {
            let logratio = s.logp[i] - s.old_logp[i];
            let ratio = logratio.exp();
            let a = s.adv[i];
            let l1 = -a * ratio;
            let l2 = -a * ratio.clamp(1.0 - clip, 1.0 + clip);
            st.pg_loss += f64::from(l1.max(l2));
            // The max picks the unclipped term unless clipping made the loss larger; only
            // then does the sample stop contributing gradient.
            s.dlogp[i] = if l1 >= l2 { -a * ratio / mf } else { 0.0 };
            st.old_kl += f64::from(-logratio);
            st.kl += f64::from((ratio - 1.0) - logratio);
            if (ratio - 1.0).abs() > clip {
                st.clipfrac += 1.0;
            }
        }
        let ent = cfg.ent_coef as f32;
        match &self.head {
            PolicyHead::Gaussian { head, .. } => {
                head.log_prob_backward(out, extra, &s.act_f, &s.dlogp, &mut s.dout, gextra);
                head.entropy_backward(-ent, gextra);
            }
            PolicyHead::Categorical(c) => {
                c.log_prob_backward(out, &s.act_d, &s.dlogp, &mut s.dout);
                if ent != 0.0 {
                    s.dent.clear();
                    s.dent.resize(m, -ent / mf);
                    c.entropy_backward(out, &s.dent, &mut s.dout);
                }
            }
        }
        self.policy_net
            .backward(pp, &mut s.ws_p, &s.dout, gpm, None);

        let v = self
            .value_net
            .forward(&self.params.value, &s.obs, &mut s.ws_v);
        s.dv.resize(m, 0.0);
        let vf = cfg.vf_coef as f32;
        for (i, &vi) in v.iter().enumerate().take(m) {
            let (r, ov) = (s.ret[i], s.old_v[i]);
            let e1 = vi - r;
            let l1 = e1 * e1;
            let (loss, grad) = if cfg.clip_vloss {
                let dvi = vi - ov;
                let vc = ov + dvi.clamp(-clip, clip);
                let e2 = vc - r;
                let l2 = e2 * e2;
                if l1 >= l2 {
                    (l1, e1)
                } else if dvi.abs() < clip {
                    (l2, e2)
                } else {
                    (l2, 0.0)
                }
            } else {
                (l1, e1)
            };
            st.v_loss += 0.5 * f64::from(loss);
            s.dv[i] = vf * grad / mf;
        }
        self.value_net
            .backward(&self.params.value, &mut s.ws_v, &s.dv, gv, None);
        let mfd = m as f64;
        st.pg_loss /= mfd;
        st.v_loss /= mfd;
        st.old_kl /= mfd;
        st.kl /= mfd;
        st.clipfrac /= mfd;
        st.loss = st.pg_loss - cfg.ent_coef * st.entropy + cfg.vf_coef * st.v_loss;
        st
    }

    /// Several epochs of shuffled minibatch steps on `buf` (collected by this learner with the
    /// current parameters). Stops early when `target_kl > 0` and an epoch's mean approximate KL
    /// exceeds it. A non-finite loss, gradient norm or parameter is an [`Error::NonFinite`];
    /// the step that produced it is not applied.
    pub fn update(&mut self, buf: &RolloutBuffer) -> Result<UpdateStats> {
        self.check_buffer(buf)?;
        let rows = buf.len();
        let mb = (rows / self.config.num_minibatches).max(1);
        let lr = self.lr_schedule.at(self.counters.updates);
        let mut rng: Rng = rng_from(derive_seed(
            self.seed,
            &[STREAM_SHUFFLE, self.counters.updates],
        ));
        let mut perm: Vec<usize> = (0..rows).collect();
        let mut gp = vec![0.0f32; self.params.policy.len()];
        let mut gv = vec![0.0f32; self.params.value.len()];
        let mut out = UpdateStats {
            learning_rate: f64::from(lr),
            ..UpdateStats::default()
        };
        let mut sums = MbStats::default();
        let mut grad_norm = 0.0;
        let step = buf.global_step;
        let max_norm = self.config.max_grad_norm as f32;
        for _epoch in 0..self.config.update_epochs {
            for i in (1..rows).rev() {
                perm.swap(i, below(&mut rng, i + 1));
            }
            let mut epoch_kl = 0.0;
            let mut epoch_mbs = 0usize;
            for chunk in perm.chunks(mb) {
                gp.fill(0.0);
                gv.fill(0.0);
                let st = self.minibatch_grad(buf, chunk, &mut gp, &mut gv);
                if !st.loss.is_finite() {
                    let which = [
                        ("policy loss", st.pg_loss),
                        ("value loss", st.v_loss),
                        ("entropy", st.entropy),
                    ]
                    .into_iter()
                    .find(|(_, v)| !v.is_finite())
                    .map_or("loss", |(k, _)| k);
                    return Err(non_finite(which, step));
                }
                let norm = clip_grad_norm(&mut [&mut gp, &mut gv], max_norm);
                if !norm.is_finite() {
                    return Err(non_finite("gradient norm", step));
                }
                self.adam_policy.step_lr(&mut self.params.policy, &gp, lr);
                self.adam_value.step_lr(&mut self.params.value, &gv, lr);
                grad_norm += f64::from(norm);
                epoch_kl += st.kl;
                epoch_mbs += 1;
                sums.add(&st);
                out.minibatches += 1;
            }
            out.epochs += 1;
            if self.config.target_kl > 0.0 && epoch_kl / epoch_mbs as f64 > self.config.target_kl {
                break;
            }
        }
        for (what, p) in [
            ("policy parameters", &self.params.policy),
            ("value parameters", &self.params.value),
        ] {
            if p.iter().any(|x| !x.is_finite()) {
                return Err(non_finite(what, step));
            }
        }
        let k = out.minibatches.max(1) as f64;
        out.policy_loss = sums.pg_loss / k;
        out.value_loss = sums.v_loss / k;
        out.entropy = sums.entropy / k;
        out.old_approx_kl = sums.old_kl / k;
        out.approx_kl = sums.kl / k;
        out.clipfrac = sums.clipfrac / k;
        out.grad_norm = grad_norm / k;
        out.explained_variance = explained_variance(&buf.values, &buf.returns);
        self.counters.updates += 1;
        Ok(out)
    }

    /// The gradient of the PPO loss over the whole of `buf` as one batch (advantages
    /// normalised over the batch if configured), at the current parameters, without clipping
    /// or applying it. At the collecting parameters the ratio is 1, so the policy part is the
    /// advantage-weighted policy gradient: what first-order MAML averages over tasks.
    pub fn gradient(&mut self, buf: &RolloutBuffer) -> Result<PpoGradient> {
        self.check_buffer(buf)?;
        let idx: Vec<usize> = (0..buf.len()).collect();
        let mut gp = vec![0.0f32; self.params.policy.len()];
        let mut gv = vec![0.0f32; self.params.value.len()];
        let st = self.minibatch_grad(buf, &idx, &mut gp, &mut gv);
        let step = buf.global_step;
        if !st.loss.is_finite() {
            return Err(non_finite("loss", step));
        }
        if gp.iter().chain(&gv).any(|x| !x.is_finite()) {
            return Err(non_finite("gradient", step));
        }
        let stats = UpdateStats {
            policy_loss: st.pg_loss,
            value_loss: st.v_loss,
            entropy: st.entropy,
            old_approx_kl: st.old_kl,
            approx_kl: st.kl,
            clipfrac: st.clipfrac,
            explained_variance: explained_variance(&buf.values, &buf.returns),
            learning_rate: f64::from(self.lr_schedule.at(self.counters.updates)),
            grad_norm: metarl_nn::optim::global_norm(&[&gp, &gv]) as f64,
            epochs: 0,
            minibatches: 0,
        };
        Ok(PpoGradient {
            policy: gp,
            value: gv,
            stats,
        })
    }

    /// The policy part of [`Ppo::gradient`].
    pub fn policy_gradient(&mut self, buf: &RolloutBuffer) -> Result<Vec<f32>> {
        Ok(self.gradient(buf)?.policy)
    }

    /// Deterministic actions (the Gaussian's mean clipped into the box, or the categorical's
    /// most likely class) for `raw_obs` (`rows * obs_dim`, unnormalised; the learner's
    /// statistics are applied but not updated).
    pub fn act_deterministic(&mut self, raw_obs: &[f32]) -> Result<ActionBatch> {
        let d = self.obs_dim;
        if raw_obs.is_empty() || raw_obs.len() % d != 0 {
            return Err(Error::invalid(
                "observations",
                format!("{} values", raw_obs.len()),
                format!("a positive multiple of {d}"),
            ));
        }
        Self::check_obs(raw_obs, d, self.counters.global_step, "observation")?;
        let mut o = vec![0.0f32; raw_obs.len()];
        self.normalize_into(raw_obs, &mut o);
        let np = self.policy_net.num_params();
        let out = self
            .policy_net
            .forward(&self.params.policy[..np], &o, &mut self.scratch.ws_p);
        Ok(match &self.head {
            PolicyHead::Gaussian { head, low, high } => {
                let ad = head.dim();
                ActionBatch::Continuous(
                    out.iter()
                        .enumerate()
                        .map(|(j, &m)| m.max(low[j % ad]).min(high[j % ad]))
                        .collect(),
                )
            }
            PolicyHead::Categorical(c) => ActionBatch::Discrete(
                out.chunks_exact(c.classes())
                    .map(|row| {
                        row.iter()
                            .enumerate()
                            .fold((0, f32::NEG_INFINITY), |(bi, bv), (i, &v)| {
                                if v > bv { (i, v) } else { (bi, bv) }
                            })
                            .0
                    })
                    .collect(),
            ),
        })
    }

    /// Runs `episodes` episodes of the deterministic policy on `env` (reset with
    /// `derive_seed(seed, [episode])`), at most `max_steps` steps each.
    pub fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        crate::eval::evaluate_policy(env, episodes, seed, max_steps, |obs| {
            self.act_deterministic(obs)
        })
    }

    /// Stores the whole learner state in `ck` under `prefix` (tensors `{prefix}.policy`,
    /// `{prefix}.value`, `{prefix}.adam.policy.*`, `{prefix}.adam.value.*`; metadata
    /// `{prefix}.state`: config, seed, counters, schedule, normaliser statistics).
    pub fn save(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        ck.insert_vector(&format!("{prefix}.policy"), &self.params.policy)?;
        ck.insert_vector(&format!("{prefix}.value"), &self.params.value)?;
        ck.insert_adam(&format!("{prefix}.adam.policy"), &self.adam_policy)?;
        ck.insert_adam(&format!("{prefix}.adam.value"), &self.adam_value)?;
        let st = SavedState {
            config: self.config.clone(),
            seed: self.seed,
            counters: self.counters,
            lr_schedule: self.lr_schedule,
            obs_stats: stats_bits(&self.obs_stats),
            ret_stats: stats_bits(&self.ret_stats),
            disc_returns: self.disc_returns.iter().map(|x| x.to_bits()).collect(),
        };
        ck.set_json(&format!("{prefix}.state"), &st)
    }

    /// Rebuilds a learner saved by [`Ppo::save`] for the given spaces.
    pub fn load(
        ck: &Checkpoint,
        prefix: &str,
        observation_space: &Space,
        action_space: &Space,
    ) -> Result<Self> {
        let st: SavedState = ck.json(&format!("{prefix}.state"))?;
        let mut ppo = Ppo::new(st.config, observation_space, action_space, st.seed)?;
        ck.read_vector(&format!("{prefix}.policy"), &mut ppo.params.policy)?;
        ck.read_vector(&format!("{prefix}.value"), &mut ppo.params.value)?;
        ck.restore_adam(&format!("{prefix}.adam.policy"), &mut ppo.adam_policy)?;
        ck.restore_adam(&format!("{prefix}.adam.value"), &mut ppo.adam_value)?;
        ppo.counters = st.counters;
        ppo.lr_schedule = st.lr_schedule;
        ppo.obs_stats = stats_from_bits(&st.obs_stats, ppo.obs_dim)?;
        ppo.ret_stats = stats_from_bits(&st.ret_stats, 1)?;
        ppo.disc_returns = st.disc_returns.iter().map(|b| f64::from_bits(*b)).collect();
        Ok(ppo)
    }
}

/// Per-minibatch loss terms.
#[derive(Clone, Copy, Debug, Default)]
struct MbStats {
    loss: f64,
    pg_loss: f64,
    v_loss: f64,
    entropy: f64,
    old_kl: f64,
    kl: f64,
    clipfrac: f64,
}

impl MbStats {
    fn add(&mut self, o: &MbStats) {
        self.loss += o.loss;
        self.pg_loss += o.pg_loss;
        self.v_loss += o.v_loss;
        self.entropy += o.entropy;
        self.old_kl += o.old_kl;
        self.kl += o.kl;
        self.clipfrac += o.clipfrac;
    }
}

/// `1 - Var(y - y_pred) / Var(y)`; NaN when `Var(y)` is 0 (as CleanRL reports it).
pub fn explained_variance(y_pred: &[f32], y: &[f32]) -> f64 {
    let n = y.len() as f64;
    if y.is_empty() {
        return f64::NAN;
    }
    let mean = |it: &mut dyn Iterator<Item = f64>| it.sum::<f64>() / n;
    let my = mean(&mut y.iter().map(|&v| f64::from(v)));
    let vy = mean(&mut y.iter().map(|&v| (f64::from(v) - my).powi(2)));
    let diff: Vec<f64> = y
        .iter()
        .zip(y_pred)
        .map(|(&a, &b)| f64::from(a) - f64::from(b))
        .collect();
    let md = diff.iter().sum::<f64>() / n;
    let vd = diff.iter().map(|d| (d - md).powi(2)).sum::<f64>() / n;
    if vy == 0.0 { f64::NAN } else { 1.0 - vd / vy }
}
