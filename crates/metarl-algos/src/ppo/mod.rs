//! Proximal Policy Optimisation (Schulman et al. 2017) as CleanRL's `ppo_continuous_action.py`
//! runs it: clipped surrogate, GAE(lambda), optionally clipped value loss, entropy bonus,
//! per-minibatch advantage normalisation, several epochs of shuffled minibatches, optional KL
//! early stop, global gradient-norm clipping, linear learning-rate annealing, observation
//! normalisation and reward scaling kept by the learner.
//!
//! Separate policy and value MLPs, each one flat parameter vector ([`PpoParams`]). The policy
//! is a [`metarl_nn::MlpPolicy`] (network and action head, in its parameter layout: the
//! Gaussian policy's state-independent log-std are the last `act_dim` entries of the policy
//! vector). Box action spaces get a diagonal Gaussian (samples clipped into the box,
//! [`ActionBounds`], before they reach the environment, the log-probability is of the
//! unclipped sample, as CleanRL's `ClipAction` wrapper does), discrete ones a categorical.
//!
//! The code is in three parts: this module holds the learner's state, its construction, the
//! update loop and checkpoints; `rollout` collects ([`Ppo::collect`]), `loss` computes one
//! minibatch's loss and gradient.
//!
//! The learner is a value a meta-learner can drive: [`Ppo::collect`] a rollout from a
//! [`VecEnv`](metarl_core::vec_env::VecEnv), [`Ppo::update`] on it, or take [`Ppo::gradient`]
//! without applying it (first-order MAML), and move parameters in and out with
//! [`Ppo::params`] / [`Ppo::set_params`].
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
mod loss;
mod rollout;

pub use buffer::RolloutBuffer;
pub use config::PpoConfig;

use crate::eval::EvalStats;
use crate::{check_finite_as, non_finite};
use loss::{MbStats, Scratch};
use metarl_core::rng::below;
use metarl_core::stats::RunningStats;
use metarl_core::validate::Validate;
use metarl_core::vec_env::ActionBatch;
use metarl_core::{Env, Error, Result, Rng, Space, derive_seed, rng_from};
use metarl_nn::checkpoint::Checkpoint;
use metarl_nn::init::{GAIN_HIDDEN, GAIN_POLICY_OUTPUT, GAIN_VALUE_OUTPUT};
use metarl_nn::optim::{Adam, AdamConfig, LrSchedule, clip_grad_norm};
use metarl_nn::{ActionHead, Activation, Categorical, DiagGaussian, Mlp, MlpPolicy};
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

/// The action box a Gaussian policy's samples are clipped into before they reach the
/// environment (the policy itself, [`MlpPolicy`], knows nothing of the box: the
/// log-probability is of the unclipped sample).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActionBounds {
    /// Lower bounds of the action box.
    pub low: Vec<f32>,
    /// Upper bounds of the action box.
    pub high: Vec<f32>,
}

impl ActionBounds {
    /// Clips `actions` (rows of the box's dimension) into the box, into `out`:
    /// `max(low)` then `min(high)`, so an infinite bound clips nothing.
    fn clip_into(&self, actions: &[f32], out: &mut [f32]) {
        let d = self.low.len();
        for (row_o, row_a) in out.chunks_exact_mut(d).zip(actions.chunks_exact(d)) {
            for (k, (o, &x)) in row_o.iter_mut().zip(row_a).enumerate() {
                *o = x.max(self.low[k]).min(self.high[k]);
            }
        }
    }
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

/// The PPO learner: networks, parameters, optimiser and normaliser state, counters.
pub struct Ppo {
    config: PpoConfig,
    seed: u64,
    obs_dim: usize,
    /// The policy network and its action head; its parameters are [`PpoParams::policy`].
    policy: MlpPolicy,
    /// The box a Gaussian policy's samples are clipped into (empty for a categorical one).
    bounds: ActionBounds,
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

/// The policy (network, head and the action box) and the value network for these spaces:
/// MLPs `obs_dim -> hidden -> out` with `out` the box's dimension (a diagonal Gaussian) or
/// the number of actions (a categorical), and `1` for the value.
fn networks(
    config: &PpoConfig,
    obs_dim: usize,
    action_space: &Space,
) -> Result<(MlpPolicy, ActionBounds, Mlp)> {
    let (head, out_dim, bounds) = match action_space {
        Space::Box { low, high } => {
            let d = low.len();
            if d == 0 {
                return Err(Error::invalid(
                    "action space",
                    "an empty box",
                    "at least 1 dimension",
                ));
            }
            let bounds = ActionBounds {
                low: low.clone(),
                high: high.clone(),
            };
            (ActionHead::Gaussian(DiagGaussian::new(d)), d, bounds)
        }
        Space::Discrete { n } => (
            ActionHead::Categorical(Categorical::new((*n).max(1))),
            *n,
            ActionBounds::default(),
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
    Ok((MlpPolicy::new(policy_net, head)?, bounds, value_net))
}

/// CleanRL's initialisation, from the stream `derive_seed(seed, [2])`: orthogonal weights
/// (gains sqrt(2) hidden, 0.01 policy output, 1 value output) and zero biases, the policy's
/// drawn before the value's from the one stream, and the log-std `init_log_std`.
fn initial_params(config: &PpoConfig, policy: &MlpPolicy, value_net: &Mlp, seed: u64) -> PpoParams {
    let mut rng = rng_from(derive_seed(seed, &[STREAM_INIT]));
    let net = policy.net();
    let np = net.num_params();
    let mut policy_params = vec![0.0; policy.num_params()];
    net.init_orthogonal(
        &mut policy_params[..np],
        GAIN_HIDDEN,
        GAIN_POLICY_OUTPUT,
        &mut rng,
    );
    policy_params[np..].fill(config.init_log_std as f32);
    let mut value = value_net.zeros();
    value_net.init_orthogonal(&mut value, GAIN_HIDDEN, GAIN_VALUE_OUTPUT, &mut rng);
    PpoParams {
        policy: policy_params,
        value,
    }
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
        let (policy, bounds, value_net) = networks(&config, obs_dim, action_space)?;
        let params = match init {
            Some(p) => {
                check_params(&p, policy.num_params(), value_net.num_params())?;
                p
            }
            None => initial_params(&config, &policy, &value_net, seed),
        };
        let adam_cfg = AdamConfig {
            lr: config.learning_rate as f32,
            eps: config.adam_eps as f32,
            ..AdamConfig::default()
        };
        Ok(Ppo {
            adam_policy: Adam::new(params.policy.len(), adam_cfg),
            adam_value: Adam::new(params.value.len(), adam_cfg),
            lr_schedule: LrSchedule::Constant {
                lr: config.learning_rate as f32,
            },
            obs_stats: RunningStats::new(obs_dim),
            ret_stats: RunningStats::new(1),
            disc_returns: Vec::new(),
            counters: Counters::default(),
            scratch: Scratch::default(),
            params,
            config,
            seed,
            obs_dim,
            policy,
            bounds,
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

    /// The policy: network and action head, its parameters [`PpoParams::policy`].
    pub fn policy(&self) -> &MlpPolicy {
        &self.policy
    }

    /// The policy's action distribution.
    pub fn head(&self) -> ActionHead {
        self.policy.head()
    }

    /// The box a Gaussian policy's samples are clipped into; `None` for a categorical policy.
    pub fn action_bounds(&self) -> Option<&ActionBounds> {
        match self.policy.head() {
            ActionHead::Gaussian(_) => Some(&self.bounds),
            ActionHead::Categorical(_) => None,
        }
    }

    /// The policy MLP's shape (its parameters are the first `num_params` of
    /// [`PpoParams::policy`]).
    pub fn policy_net(&self) -> &Mlp {
        self.policy.net()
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

    /// `Ok` if the observations `raw` (rows of `d`, one per environment copy) are finite;
    /// otherwise the error naming the first bad entry by its copy.
    fn check_obs(raw: &[f32], d: usize, step: u64, what: &str) -> Result<()> {
        check_finite_as(raw, step, |p, x| {
            format!(
                "{what}[{}] of environment copy {} (value {x})",
                p % d,
                p / d
            )
        })
    }

    fn action_space_matches(&self, space: &Space) -> bool {
        match (self.policy.head(), space) {
            (ActionHead::Gaussian(_), Space::Box { low, high }) => {
                self.bounds.low == *low && self.bounds.high == *high
            }
            (ActionHead::Categorical(c), Space::Discrete { n }) => c.classes() == (*n).max(1),
            _ => false,
        }
    }

    fn check_buffer(&self, buf: &RolloutBuffer) -> Result<()> {
        let rows = buf.len();
        let ok_actions = match (&buf.actions, self.policy.head()) {
            (ActionBatch::Continuous(a), ActionHead::Gaussian(g)) => a.len() == rows * g.dim(),
            (ActionBatch::Discrete(a), ActionHead::Categorical(_)) => a.len() == rows,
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
        if raw_obs.is_empty() || !raw_obs.len().is_multiple_of(d) {
            return Err(Error::invalid(
                "observations",
                format!("{} values", raw_obs.len()),
                format!("a positive multiple of {d}"),
            ));
        }
        Self::check_obs(raw_obs, d, self.counters.global_step, "observation")?;
        let mut o = vec![0.0f32; raw_obs.len()];
        self.normalize_into(raw_obs, &mut o);
        let net = self.policy.net();
        let out = net.forward(
            &self.params.policy[..net.num_params()],
            &o,
            &mut self.scratch.ws_p,
        );
        Ok(match self.policy.head() {
            ActionHead::Gaussian(_) => {
                let mut a = vec![0.0; out.len()];
                self.bounds.clip_into(out, &mut a);
                ActionBatch::Continuous(a)
            }
            ActionHead::Categorical(c) => ActionBatch::Discrete(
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
