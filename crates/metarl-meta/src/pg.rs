//! Vanilla policy gradient as an inner learner, and the second-order MAML gradient through it
//! (Finn et al. 2017, MAML-RL).
//!
//! **Inner step.** From the policy parameters `θ_k`, sample `episodes` full episodes on the
//! task, and take one plain gradient step on the REINFORCE surrogate with a baseline,
//! `L(θ) = -(1/N) sum_t A_t log π_θ(a_t | s_t)` over the batch's `N` steps:
//! `θ_{k+1} = θ_k - α ∇L(θ_k)`. `A_t = R_t - b(s_t, t)` with `R_t` the discounted return to go
//! and `b` a linear feature baseline fitted per batch (rllab's `LinearFeatureBaseline`, which
//! Finn et al. used: features `[o, o², t/100, (t/100)², (t/100)³, 1]` of the raw observation,
//! ridge regression on the batch's own returns, regulariser 1e-5, raised tenfold while the
//! solution is not finite); the advantages are then standardised if
//! [`PgInner::normalize_advantages`] (rllab's `center_adv`). Advantages are data: they are
//! fixed when the batch is sampled, so `L` depends on θ only through the log-likelihoods.
//!
//! **Outer gradient.** After `K` inner steps a further batch is sampled with `θ_K` and its
//! surrogate `L_out` is differentiated: at `θ_K` for first-order MAML
//! ([`JobOutput::GradientAfter`]), and back through the inner steps for second-order MAML
//! ([`JobOutput::SecondOrderGradient`]): with `θ_{k+1} = θ_k - α ∇L_k(θ_k)`,
//! `dL_out/dθ_0 = (I - α H_0)(I - α H_1) ... (I - α H_{K-1}) ∇L_out(θ_K)`, `H_k` the exact
//! Hessian of `L_k` at `θ_k`, applied right to left as Hessian-vector products
//! ([`metarl_nn::MlpPolicy::weighted_log_prob_hvp`]). As in Finn et al.'s implementation, the
//! batches are treated as fixed samples: the dependence of the sampling distribution of the
//! inner batches on θ (the extra score-function term that DiCE and ProMP add) is not
//! differentiated.
//!
//! **Parameters.** The policy has PPO's layout (MLP then Gaussian log-std; the value vector of
//! [`MetaParams`] is carried along untouched), and `initial_params` (of [`crate::inner_loop::InnerLearner`]) is PPO's
//! initialisation, so a MAML theta can be fine-tuned by PPO and compared with the other
//! methods from the same start. Observations are normalised with theta's statistics, which
//! the inner loop keeps frozen (an update of the statistics would be a non-differentiable
//! function of the samples).
//!
//! **Where the pieces are.** Second-order MAML ([`crate::maml`]) sends this learner jobs
//! with [`JobOutput::SecondOrderGradient`] through [`crate::job`]; `InnerLearner::run` below
//! runs one: the inner path (`PgInner::inner_path`: sample, [`inner_step`], repeat), then the
//! outer gradient (`PgInner::outer_gradient`: a batch at the adapted point, its
//! [`surrogate_gradient`], [`backprop_through_steps`]). A batch is [`PgInner::sample`]: the
//! episodes stepped in lockstep (`Lockstep`), then the baseline and the surrogate weights
//! (`PgInner::surrogate_weights`, with the baseline's ridge regression `fit_ridge`).
//! [`maml_gradient`] is the same computation on batches sampled beforehand (what the
//! gradient tests check against finite differences).
//!
//! Determinism: batch `k` of a job (`k = K` for the outer batch) uses action noise from
//! `derive_seed(seed, [0, k])` and resets episode `e` with `derive_seed(seed, [1, k, e])`.
//! Everything else is arithmetic in a fixed order on the job's thread.

use crate::inner_loop::{
    Counts, EnvSpec, Gradient, InnerLearner, IterationStats, JobOutput, JobResult, Work,
};
use crate::params::MetaParams;
use metarl_algos::ppo::{Ppo, PpoConfig};
use metarl_core::stats::RunningStats;
use metarl_core::validate::{Validate, at_least, in_closed, positive};
use metarl_core::vec_env::{ActionBatch, Actions};
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, Task, derive_seed, rng_from};
use metarl_nn::{
    ActionHead, Activation, Categorical, DiagGaussian, Mlp, MlpPolicy, MlpWorkspace,
    PolicyWorkspace,
};
use serde::{Deserialize, Serialize};

/// Seed coordinates under a job's seed.
const STREAM_NOISE: u64 = 0;
const STREAM_RESET: u64 = 1;
const STREAM_EVAL: u64 = 2;

/// Vanilla policy gradient (REINFORCE with a linear feature baseline) as the inner learner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PgInner {
    /// The environment family.
    pub env: EnvSpec,
    /// Hidden widths of the policy MLP (as [`PpoConfig::hidden`]).
    pub hidden: Vec<usize>,
    /// Hidden activation, `tanh` or `relu`.
    pub activation: String,
    /// Initial log-std of the Gaussian (used by `initial_params` (of [`crate::inner_loop::InnerLearner`]) only).
    pub init_log_std: f64,
    /// Whether observations are normalised with theta's (frozen) statistics, as PPO would.
    pub norm_obs: bool,
    /// Clip of normalised observations.
    pub obs_clip: f64,
    /// Episodes per batch (Finn et al.: 20 trajectories per task).
    pub episodes: usize,
    /// Longest episode (steps) when the environment sets no limit of its own.
    pub max_episode_steps: usize,
    /// Inner step size alpha (> 0).
    pub lr: f64,
    /// Discount of the returns to go.
    pub gamma: f64,
    /// Standardise the advantages of each batch.
    pub normalize_advantages: bool,
}

impl Default for PgInner {
    /// Finn et al.'s 2-D navigation settings: nav2d, two hidden layers of 100 ReLU units, 20
    /// trajectories per task, alpha = 0.1, gamma = 0.99.
    fn default() -> Self {
        PgInner {
            env: EnvSpec::named("nav2d"),
            hidden: vec![100, 100],
            activation: "relu".into(),
            init_log_std: 0.0,
            norm_obs: false,
            obs_clip: 10.0,
            episodes: 20,
            max_episode_steps: 1000,
            lr: 0.1,
            gamma: 0.99,
            normalize_advantages: true,
        }
    }
}

impl Validate for PgInner {
    fn validate(&self) -> Result<()> {
        positive("pg.lr (alpha)", self.lr)?;
        at_least("pg.episodes", self.episodes as u64, 1)?;
        at_least("pg.max_episode_steps", self.max_episode_steps as u64, 1)?;
        in_closed("pg.gamma", self.gamma, 0.0, 1.0)?;
        positive("pg.obs_clip", self.obs_clip)?;
        // Network settings are PPO's, validated by PPO's rules.
        self.ppo_config().validate()
    }
}

/// One batch of episodes sampled on a task: what a policy-gradient surrogate needs, frozen.
#[derive(Clone, Debug, PartialEq)]
pub struct PgBatch {
    /// Normalised observations the policy saw (`steps x obs_dim`), episode after episode.
    pub obs: Vec<f32>,
    /// The sampled actions (unclipped Gaussian samples, or class indices).
    pub actions: ActionBatch,
    /// `-A_t / N`: the surrogate is `L(θ) = sum_t weights[t] log π_θ(a_t | s_t)`.
    pub weights: Vec<f32>,
    /// Episode statistics of the batch.
    pub stats: IterationStats,
}

impl PgBatch {
    /// Steps in the batch.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Whether the batch holds no step.
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }

    fn actions(&self) -> Actions<'_> {
        self.actions.as_actions()
    }
}

/// Value and gradient of a batch's surrogate `L` at `theta`.
pub fn surrogate_gradient(
    policy: &MlpPolicy,
    theta: &[f32],
    batch: &PgBatch,
    ws: &mut PolicyWorkspace,
) -> (f64, Vec<f32>) {
    let mut g = vec![0.0f32; theta.len()];
    let l = policy.weighted_log_prob(
        theta,
        &batch.obs,
        batch.actions(),
        &batch.weights,
        ws,
        &mut g,
    );
    (l, g)
}

/// One inner step `theta - alpha ∇L(theta)` on `batch`.
pub fn inner_step(
    policy: &MlpPolicy,
    theta: &[f32],
    batch: &PgBatch,
    alpha: f32,
    ws: &mut PolicyWorkspace,
) -> Vec<f32> {
    let (_, g) = surrogate_gradient(policy, theta, batch, ws);
    let mut next = theta.to_vec();
    metarl_nn::params::axpy(-alpha, &g, &mut next);
    next
}

/// Back-propagates an outer gradient through inner steps: given `thetas[k]` (the point of
/// step `k`, `θ_0` first), the batches of those steps and `outer = ∇L_out(θ_K)`, returns
/// `(I - α H_0) ... (I - α H_{K-1}) outer` with exact Hessian-vector products (`K` of them).
pub fn backprop_through_steps(
    policy: &MlpPolicy,
    thetas: &[&[f32]],
    batches: &[&PgBatch],
    alpha: f32,
    outer: Vec<f32>,
    ws: &mut PolicyWorkspace,
) -> Vec<f32> {
    assert_eq!(thetas.len(), batches.len(), "one batch per inner step");
    let mut v = outer;
    let mut hv = vec![0.0f32; v.len()];
    // The Jacobian of step k is I - α H_k (symmetric), so the chain is applied last step first.
    for (theta, batch) in thetas.iter().zip(batches).rev() {
        hv.fill(0.0);
        policy.weighted_log_prob_hvp(
            theta,
            &batch.obs,
            batch.actions(),
            &batch.weights,
            &v,
            ws,
            &mut hv,
            None,
        );
        metarl_nn::params::axpy(-alpha, &hv, &mut v);
    }
    v
}

/// The second-order MAML gradient on frozen batches: the inner steps from `theta0` on
/// `inner[0], inner[1], ...`, the outer surrogate's gradient on `outer` at the adapted point,
/// and its back-propagation through the steps. Returns (adapted parameters, outer loss,
/// meta-gradient `d L_out(θ_K(θ_0)) / d θ_0`). A job computes exactly this, with each batch
/// sampled at the point it is used.
pub fn maml_gradient(
    policy: &MlpPolicy,
    theta0: &[f32],
    inner: &[PgBatch],
    outer: &PgBatch,
    alpha: f32,
) -> (Vec<f32>, f64, Vec<f32>) {
    let mut ws = policy.workspace();
    let mut thetas = vec![theta0.to_vec()];
    for b in inner {
        let next = inner_step(
            policy,
            thetas.last().map_or(theta0, |t| t),
            b,
            alpha,
            &mut ws,
        );
        thetas.push(next);
    }
    let adapted = thetas.pop().unwrap_or_else(|| theta0.to_vec());
    let (loss, g) = surrogate_gradient(policy, &adapted, outer, &mut ws);
    let points: Vec<&[f32]> = thetas.iter().map(|t| t.as_slice()).collect();
    let batches: Vec<&PgBatch> = inner.iter().collect();
    let meta = backprop_through_steps(policy, &points, &batches, alpha, g, &mut ws);
    (adapted, loss, meta)
}

/// The seed of batch `k` of a job seeded with `seed` (its noise and resets derive from it).
pub fn batch_seed(seed: u64, k: usize) -> u64 {
    derive_seed(seed, &[STREAM_NOISE, k as u64])
}

impl PgInner {
    /// PPO settings with this learner's network: `initial_params` (of [`crate::inner_loop::InnerLearner`]) is PPO's
    /// initialisation, so every method of a comparison can start from the same theta.
    pub fn ppo_config(&self) -> PpoConfig {
        PpoConfig {
            hidden: self.hidden.clone(),
            activation: self.activation.clone(),
            init_log_std: self.init_log_std,
            norm_obs: self.norm_obs,
            obs_clip: self.obs_clip,
            ..PpoConfig::default()
        }
    }

    /// The policy (network and head) for the environment's spaces.
    pub fn policy(&self, env: &dyn Env) -> Result<MlpPolicy> {
        let obs_dim = env.observation_space().flat_dim();
        let (out, head) = match env.action_space() {
            Space::Box { low, .. } => (
                low.len(),
                ActionHead::Gaussian(DiagGaussian::new(low.len())),
            ),
            Space::Discrete { n } => (*n, ActionHead::Categorical(Categorical::new((*n).max(1)))),
        };
        let mut widths = vec![obs_dim];
        widths.extend_from_slice(&self.hidden);
        widths.push(out);
        let act: Activation = self.activation.parse()?;
        MlpPolicy::new(Mlp::new(&widths, act)?, head)
    }

    fn start(&self, params: &MetaParams) -> Result<(Box<dyn Env>, MlpPolicy)> {
        self.validate()?;
        let env = self.env.make()?;
        let policy = self.policy(env.as_ref())?;
        if params.policy.len() != policy.num_params() {
            return Err(Error::invalid(
                "theta's policy parameters",
                format!("{} values", params.policy.len()),
                format!(
                    "{} values (the pg learner's network for {})",
                    policy.num_params(),
                    self.env.name
                ),
            ));
        }
        params.obs_stats.check(env.observation_space().flat_dim())?;
        Ok((env, policy))
    }

    fn normalize_into(&self, stats: &RunningStats, raw: &[f32], out: &mut [f32]) {
        if !self.norm_obs {
            out.copy_from_slice(raw);
            return;
        }
        let d = stats.dim();
        for (row_o, row_r) in out.chunks_exact_mut(d).zip(raw.chunks_exact(d)) {
            for (k, (o, &x)) in row_o.iter_mut().zip(row_r).enumerate() {
                let z = (f64::from(x) - stats.mean[k]) / (stats.var[k] + 1e-8).sqrt();
                *o = z.clamp(-self.obs_clip, self.obs_clip) as f32;
            }
        }
    }

    /// Samples one batch of [`PgInner::episodes`] episodes on `task` with the stochastic policy
    /// `theta` (observations normalised with `stats`), all episodes stepped in lockstep, and
    /// computes its surrogate weights. `seed` is the batch seed ([`batch_seed`]).
    pub fn sample(
        &self,
        policy: &MlpPolicy,
        theta: &[f32],
        stats: &RunningStats,
        task: &Task,
        seed: u64,
    ) -> Result<PgBatch> {
        self.validate()?;
        let mut run = Lockstep::start(self, policy.net(), task, seed)?;
        // One stream for the whole batch: each step draws the actions of all active
        // episodes at once, in episode order.
        let mut rng = rng_from(seed);
        for _ in 0..run.limit {
            if run.active.is_empty() {
                break;
            }
            let actions = run.act(self, policy, theta, stats, &mut rng)?;
            run.advance(&actions)?;
        }
        let weights = self.surrogate_weights(&run.traces, run.obs_dim)?;
        Ok(run.into_batch(policy.head(), weights))
    }

    /// The surrogate weights `-A_t / N` of a batch's episodes (in order): the discounted
    /// returns to go, rllab's linear feature baseline fitted to them by ridge regression, the
    /// advantages `R_t - b(s_t, t)`, standardised if [`PgInner::normalize_advantages`].
    fn surrogate_weights(&self, traces: &[Trace], d: usize) -> Result<Vec<f32>> {
        let mut returns = Vec::new();
        let mut feats = Vec::new();
        let nf = 2 * d + 4;
        for t in traces {
            if let Some(i) = t.rewards.iter().position(|r| !r.is_finite()) {
                return Err(Error::NonFinite {
                    quantity: format!("reward at episode step {i}"),
                    step: 0,
                });
            }
            let mut acc = 0.0;
            let mut rtg = vec![0.0; t.rewards.len()];
            for (i, r) in t.rewards.iter().enumerate().rev() {
                acc = r + self.gamma * acc;
                rtg[i] = acc;
            }
            returns.extend(rtg);
            for (i, row) in t.raw.chunks_exact(d).enumerate() {
                feats.extend(baseline_features(row, i));
            }
        }
        let beta = fit_ridge(&feats, &returns, nf)?;
        let mut adv: Vec<f64> = feats
            .chunks_exact(nf)
            .zip(&returns)
            .map(|(f, r)| r - f.iter().zip(&beta).map(|(a, b)| a * b).sum::<f64>())
            .collect();
        let n = adv.len() as f64;
        if self.normalize_advantages && adv.len() > 1 {
            let mean = adv.iter().sum::<f64>() / n;
            let std = (adv.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n).sqrt();
            for a in &mut adv {
                *a = (*a - mean) / (std + 1e-8);
            }
        }
        Ok(adv.iter().map(|a| (-a / n) as f32).collect())
    }

    /// Deterministic evaluation of `theta` (the Gaussian's mean clipped into the box, or the
    /// most likely class) with the shared `metarl_algos::eval` loop.
    fn evaluate(
        &self,
        policy: &MlpPolicy,
        theta: &[f32],
        stats: &RunningStats,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
    ) -> Result<metarl_algos::eval::EvalStats> {
        let max = env.max_episode_steps().unwrap_or(self.max_episode_steps);
        let space = env.action_space().clone();
        let net = policy.net();
        let np = net.num_params();
        let mut ws = net.workspace();
        let mut x = Vec::new();
        metarl_algos::eval::evaluate_policy(env, episodes, seed, max, |obs| {
            x.clear();
            x.resize(obs.len(), 0.0);
            self.normalize_into(stats, obs, &mut x);
            let out = net.forward(&theta[..np], &x, &mut ws);
            Ok(match &space {
                Space::Box { low, high } => ActionBatch::Continuous(
                    out.iter()
                        .zip(low.iter().zip(high))
                        .map(|(&m, (&lo, &hi))| m.max(lo).min(hi))
                        .collect(),
                ),
                Space::Discrete { .. } => ActionBatch::Discrete(vec![
                    out.iter()
                        .enumerate()
                        .fold((0, f32::NEG_INFINITY), |(bi, bv), (i, &v)| {
                            if v > bv { (i, v) } else { (bi, bv) }
                        })
                        .0,
                ]),
            })
        })
    }
}

/// One episode of a batch as [`PgInner::sample`] records it.
#[derive(Default)]
struct Trace {
    /// Normalised observations, what the policy saw (a row per step).
    obs: Vec<f32>,
    /// Raw observations, what the baseline's features read.
    raw: Vec<f32>,
    /// Continuous actions as sampled (unclipped: the surrogate's log-likelihood reads these).
    cont: Vec<f32>,
    /// Discrete actions.
    disc: Vec<usize>,
    rewards: Vec<f64>,
    success: bool,
}

/// The actions of one lockstep step, a row per active episode.
enum StepActions {
    /// Gaussian samples (`dim` per row) and, per row, the sample clipped into the action box
    /// (what the environment is given).
    Continuous {
        sampled: Vec<f32>,
        dim: usize,
        clipped: Vec<Vec<f32>>,
    },
    /// Class indices.
    Discrete(Vec<usize>),
}

/// The episodes of one batch in progress: one environment per episode, all stepped in
/// lockstep so that each step is one forward pass of the policy over the episodes still
/// running ([`Lockstep::act`]), then one environment step each ([`Lockstep::advance`]).
struct Lockstep {
    envs: Vec<Box<dyn Env>>,
    space: Space,
    obs_dim: usize,
    /// Steps at most: the environment's own limit, else [`PgInner::max_episode_steps`].
    limit: usize,
    /// The current raw observation of every episode (`episodes x obs_dim`).
    raw: Vec<f32>,
    traces: Vec<Trace>,
    /// The episodes still running, in episode order: the rows of the policy's batch.
    active: Vec<usize>,
    /// The active episodes' normalised observations (the policy's input).
    x: Vec<f32>,
    ws: MlpWorkspace,
    step_obs: Vec<f32>,
}

impl Lockstep {
    /// [`PgInner::episodes`] environments on `task`, episode `e` reset with
    /// `derive_seed(seed, [STREAM_RESET, e])`.
    fn start(pg: &PgInner, net: &Mlp, task: &Task, seed: u64) -> Result<Self> {
        let n_ep = pg.episodes;
        let mut envs = (0..n_ep)
            .map(|_| {
                let mut e = pg.env.make()?;
                e.set_task(task)?;
                Ok(e)
            })
            .collect::<Result<Vec<_>>>()?;
        let d = envs[0].observation_space().flat_dim();
        let space = envs[0].action_space().clone();
        let limit = envs[0].max_episode_steps().unwrap_or(pg.max_episode_steps);
        let mut raw = vec![0.0f32; n_ep * d];
        for (e, env) in envs.iter_mut().enumerate() {
            env.reset(
                Some(derive_seed(seed, &[STREAM_RESET, e as u64])),
                &mut raw[e * d..(e + 1) * d],
            )?;
        }
        Ok(Lockstep {
            envs,
            space,
            obs_dim: d,
            limit,
            raw,
            traces: (0..n_ep).map(|_| Trace::default()).collect(),
            active: (0..n_ep).collect(),
            x: Vec::new(),
            ws: net.workspace(),
            step_obs: vec![0.0f32; d],
        })
    }

    /// The policy's actions for the active episodes: their observations normalised with
    /// `stats`, one forward pass, then one draw from the head for all rows.
    fn act(
        &mut self,
        pg: &PgInner,
        policy: &MlpPolicy,
        theta: &[f32],
        stats: &RunningStats,
        rng: &mut Rng,
    ) -> Result<StepActions> {
        let d = self.obs_dim;
        let net = policy.net();
        let np = net.num_params();
        self.x.clear();
        self.x.resize(self.active.len() * d, 0.0);
        for (r, &e) in self.active.iter().enumerate() {
            let src = &self.raw[e * d..(e + 1) * d];
            pg.normalize_into(stats, src, &mut self.x[r * d..(r + 1) * d]);
        }
        let out = net.forward(&theta[..np], &self.x, &mut self.ws);
        if let Some(i) = out.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                quantity: format!("policy output[{i}]"),
                step: 0,
            });
        }
        match (policy.head(), &self.space) {
            (ActionHead::Gaussian(g), Space::Box { low, high }) => {
                let ad = g.dim();
                let mut sampled = vec![0.0f32; out.len()];
                g.sample(out, &theta[np..], rng, &mut sampled);
                let clipped = (0..self.active.len())
                    .map(|r| {
                        sampled[r * ad..(r + 1) * ad]
                            .iter()
                            .zip(low.iter().zip(high))
                            .map(|(&v, (&lo, &hi))| v.max(lo).min(hi))
                            .collect()
                    })
                    .collect();
                Ok(StepActions::Continuous {
                    sampled,
                    dim: ad,
                    clipped,
                })
            }
            (ActionHead::Categorical(c), Space::Discrete { .. }) => {
                let mut a = vec![0usize; self.active.len()];
                c.sample(out, rng, &mut a);
                Ok(StepActions::Discrete(a))
            }
            _ => Err(Error::Other(
                "the pg policy's head does not match the action space".into(),
            )),
        }
    }

    /// Steps every active episode with its row of `actions`, records the step in the
    /// episode's trace, and keeps the episodes that go on.
    fn advance(&mut self, actions: &StepActions) -> Result<()> {
        let d = self.obs_dim;
        let mut still = Vec::with_capacity(self.active.len());
        for (r, &e) in self.active.iter().enumerate() {
            let t = &mut self.traces[e];
            t.obs.extend_from_slice(&self.x[r * d..(r + 1) * d]);
            t.raw.extend_from_slice(&self.raw[e * d..(e + 1) * d]);
            let action = match actions {
                StepActions::Continuous {
                    sampled,
                    dim,
                    clipped,
                } => {
                    t.cont.extend_from_slice(&sampled[r * dim..(r + 1) * dim]);
                    ActionRef::Continuous(&clipped[r])
                }
                StepActions::Discrete(a) => {
                    t.disc.push(a[r]);
                    ActionRef::Discrete(a[r])
                }
            };
            let info = self.envs[e].step(action, &mut self.step_obs)?;
            t.rewards.push(info.reward);
            t.success |= info.success;
            self.raw[e * d..(e + 1) * d].copy_from_slice(&self.step_obs);
            if !info.done() {
                still.push(e);
            }
        }
        self.active = still;
        Ok(())
    }

    /// The batch: the episodes concatenated in order, their statistics, and `weights`.
    fn into_batch(self, head: ActionHead, weights: Vec<f32>) -> PgBatch {
        let traces = self.traces;
        let k = traces.len() as f64;
        let stats = IterationStats {
            mean_return: Some(
                traces
                    .iter()
                    .map(|t| t.rewards.iter().sum::<f64>())
                    .sum::<f64>()
                    / k,
            ),
            success_rate: Some(traces.iter().filter(|t| t.success).count() as f64 / k),
            episodes: traces.len(),
        };
        let obs = traces.iter().flat_map(|t| t.obs.iter().copied()).collect();
        let actions = match head {
            ActionHead::Gaussian(_) => ActionBatch::Continuous(
                traces.iter().flat_map(|t| t.cont.iter().copied()).collect(),
            ),
            ActionHead::Categorical(_) => {
                ActionBatch::Discrete(traces.iter().flat_map(|t| t.disc.iter().copied()).collect())
            }
        };
        PgBatch {
            obs,
            actions,
            weights,
            stats,
        }
    }
}

/// rllab's linear feature baseline features of one step: `[o, o², t/100, (t/100)²,
/// (t/100)³, 1]`, observations clipped to ±10.
fn baseline_features(obs: &[f32], t: usize) -> Vec<f64> {
    let o: Vec<f64> = obs
        .iter()
        .map(|&x| f64::from(x).clamp(-10.0, 10.0))
        .collect();
    let al = t as f64 / 100.0;
    let mut f = o.clone();
    f.extend(o.iter().map(|x| x * x));
    f.extend([al, al * al, al * al * al, 1.0]);
    f
}

/// Ridge regression `(XᵀX + reg I) β = Xᵀ y`, `reg` from 1e-5 raised tenfold (up to 5 times)
/// while the solution is not finite, as rllab's baseline does.
fn fit_ridge(x: &[f64], y: &[f64], nf: usize) -> Result<Vec<f64>> {
    let mut xtx = vec![0.0; nf * nf];
    let mut xty = vec![0.0; nf];
    for (row, &t) in x.chunks_exact(nf).zip(y) {
        for i in 0..nf {
            xty[i] += row[i] * t;
            for j in 0..nf {
                xtx[i * nf + j] += row[i] * row[j];
            }
        }
    }
    let mut reg = 1e-5;
    for _ in 0..5 {
        let mut a = xtx.clone();
        for i in 0..nf {
            a[i * nf + i] += reg;
        }
        if let Some(b) = solve(a, xty.clone(), nf)
            && b.iter().all(|v| v.is_finite())
        {
            return Ok(b);
        }
        reg *= 10.0;
    }
    Err(Error::NonFinite {
        quantity: "linear baseline coefficients".into(),
        step: 0,
    })
}

/// Gaussian elimination with partial pivoting; `None` for a singular matrix.
fn solve(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))?;
        if a[p * n + c].abs() < 1e-300 {
            return None;
        }
        if p != c {
            for k in 0..n {
                a.swap(c * n + k, p * n + k);
            }
            b.swap(c, p);
        }
        for r in c + 1..n {
            let f = a[r * n + c] / a[c * n + c];
            for k in c..n {
                a[r * n + k] -= f * a[c * n + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| a[c * n + k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c * n + c];
    }
    Some(x)
}

/// The evaluations of a fine-tuning curve ([`JobOutput::Curve`]): the deterministic policy on
/// the job's task before the first inner step and after each, every time with the same seed.
/// Inert for the other outputs.
struct Curve {
    /// Evaluation episodes per point; `None` when the job wants no curve.
    episodes: Option<usize>,
    seed: u64,
    success: Vec<f64>,
    returns: Vec<f64>,
}

impl Curve {
    fn of(job: &Work<'_>) -> Result<Self> {
        let episodes = match job.output {
            JobOutput::Curve { episodes: 0 } => {
                return Err(Error::invalid("evaluation episodes", 0, "at least 1"));
            }
            JobOutput::Curve { episodes } => Some(episodes),
            _ => None,
        };
        Ok(Curve {
            episodes,
            seed: derive_seed(job.seed, &[STREAM_EVAL]),
            success: Vec::new(),
            returns: Vec::new(),
        })
    }

    /// Evaluates `theta` as the curve's next point (nothing without a curve).
    fn record(
        &mut self,
        pg: &PgInner,
        policy: &MlpPolicy,
        theta: &[f32],
        stats: &RunningStats,
        env: &mut dyn Env,
        task: &Task,
    ) -> Result<()> {
        if let Some(episodes) = self.episodes {
            env.set_task(task)?;
            let s = pg.evaluate(policy, theta, stats, env, episodes, self.seed)?;
            self.success.push(s.success_rate);
            self.returns.push(s.mean_return);
        }
        Ok(())
    }
}

/// What a job's inner steps leave: the points `θ_0 .. θ_K` (θ_0 theta's policy, `θ_K` the
/// adapted one) and the batch each step `k` sampled at `θ_k`, which second-order MAML
/// differentiates through.
struct InnerPath {
    thetas: Vec<Vec<f32>>,
    batches: Vec<PgBatch>,
    iterations: Vec<IterationStats>,
}

impl PgInner {
    /// The job's [`Work::budget`] inner steps from theta: step `k` samples batch `k` at `θ_k`
    /// ([`batch_seed`]`(seed, k)`) and steps to `θ_{k+1} = θ_k - α ∇L_k(θ_k)`.
    fn inner_path(
        &self,
        job: &Work<'_>,
        policy: &MlpPolicy,
        ws: &mut PolicyWorkspace,
        counts: &mut Counts,
        curve: &mut Curve,
        env: &mut dyn Env,
    ) -> Result<InnerPath> {
        let stats = &job.params.obs_stats;
        let alpha = self.lr as f32;
        let mut thetas = vec![job.params.policy.clone()];
        let mut batches = Vec::with_capacity(job.budget);
        let mut iterations = Vec::with_capacity(job.budget);
        curve.record(self, policy, &thetas[0], stats, env, job.task)?;
        for k in 0..job.budget {
            let theta = &thetas[k];
            let b = self.sample(policy, theta, stats, job.task, batch_seed(job.seed, k))?;
            counts.env_steps += b.len() as u64;
            let next = inner_step(policy, theta, &b, alpha, ws);
            if !metarl_nn::params::all_finite(&next) {
                return Err(Error::NonFinite {
                    quantity: format!("policy parameters after inner step {k}"),
                    step: counts.env_steps,
                });
            }
            counts.inner_gradient_steps += 1;
            iterations.push(b.stats.clone());
            batches.push(b);
            curve.record(self, policy, &next, stats, env, job.task)?;
            thetas.push(next);
        }
        Ok(InnerPath {
            thetas,
            batches,
            iterations,
        })
    }

    /// MAML's outer gradient of a job: the surrogate's gradient on a fresh batch sampled at
    /// the adapted point `adapted` ([`batch_seed`]`(seed, K)`), taken there for first-order
    /// MAML and carried back through the inner steps `points` / `batches` (`θ_0 .. θ_{K-1}`
    /// and theirs) for second-order MAML. Returns the gradient and the outer batch's
    /// statistics.
    #[allow(clippy::too_many_arguments)]
    fn outer_gradient(
        &self,
        job: &Work<'_>,
        policy: &MlpPolicy,
        adapted: &[f32],
        points: &[Vec<f32>],
        batches: &[PgBatch],
        ws: &mut PolicyWorkspace,
        counts: &mut Counts,
    ) -> Result<(Gradient, IterationStats)> {
        let stats = &job.params.obs_stats;
        let outer_seed = batch_seed(job.seed, job.budget);
        let outer = self.sample(policy, adapted, stats, job.task, outer_seed)?;
        counts.env_steps += outer.len() as u64;
        counts.gradient_evaluations += 1;
        let (_, g) = surrogate_gradient(policy, adapted, &outer, ws);
        let g = if job.output == JobOutput::SecondOrderGradient {
            let points: Vec<&[f32]> = points.iter().map(|t| t.as_slice()).collect();
            let refs: Vec<&PgBatch> = batches.iter().collect();
            counts.hessian_vector_products += refs.len() as u64;
            backprop_through_steps(policy, &points, &refs, self.lr as f32, g, ws)
        } else {
            g
        };
        if !metarl_nn::params::all_finite(&g) {
            return Err(Error::NonFinite {
                quantity: "MAML outer gradient".into(),
                step: counts.env_steps,
            });
        }
        let gradient = Gradient {
            policy: g,
            value: vec![0.0; job.params.value.len()],
        };
        Ok((gradient, outer.stats))
    }
}

impl InnerLearner for PgInner {
    fn run(&self, job: &Work<'_>) -> Result<JobResult> {
        let (mut env, policy) = self.start(job.params)?;
        let mut ws = policy.workspace();
        let mut counts = Counts {
            jobs: 1,
            ..Counts::default()
        };
        let mut curve = Curve::of(job)?;
        let path = self.inner_path(job, &policy, &mut ws, &mut counts, &mut curve, env.as_mut())?;
        let InnerPath {
            mut thetas,
            batches,
            iterations,
        } = path;
        let adapted = thetas.pop().unwrap_or_else(|| job.params.policy.clone());
        let (gradient, after) = match job.output {
            JobOutput::GradientAfter | JobOutput::SecondOrderGradient => {
                let (g, after) = self.outer_gradient(
                    job,
                    &policy,
                    &adapted,
                    &thetas,
                    &batches,
                    &mut ws,
                    &mut counts,
                )?;
                (Some(g), Some(after))
            }
            _ => (None, None),
        };
        Ok(JobResult {
            params: MetaParams {
                policy: adapted,
                value: job.params.value.clone(),
                obs_stats: job.params.obs_stats.clone(),
            },
            gradient,
            iterations,
            after,
            eval_success: curve.success,
            eval_return: curve.returns,
            counts,
        })
    }

    fn initial_params(&self, seed: u64) -> Result<MetaParams> {
        self.validate()?;
        let env = self.env.make()?;
        let ppo = Ppo::new(
            self.ppo_config(),
            env.observation_space(),
            env.action_space(),
            seed,
        )?;
        Ok(MetaParams::from_ppo(&ppo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ridge_recovers_a_linear_function_of_the_features() {
        // Returns that are exactly linear in rllab's features are fitted exactly (up to the
        // 1e-5 ridge), so the advantages of such a batch vanish.
        let beta_true: Vec<f64> = (0..8).map(|i| 0.3 * i as f64 - 1.0).collect();
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for t in 0..40 {
            let obs = [(t as f32 * 0.37).sin(), (t as f32 * 0.11).cos()];
            let f = baseline_features(&obs, t % 20);
            y.push(f.iter().zip(&beta_true).map(|(a, b)| a * b).sum());
            x.extend(f);
        }
        let beta = fit_ridge(&x, &y, 8).unwrap();
        for (row, &t) in x.chunks_exact(8).zip(&y) {
            let p: f64 = row.iter().zip(&beta).map(|(a, b)| a * b).sum();
            assert!((p - t).abs() < 1e-3, "{p} vs {t}");
        }
        assert!(solve(vec![1.0, 2.0, 2.0, 4.0], vec![1.0, 2.0], 2).is_none());
    }
}
