//! [`Td3Agent`]: TD3's networks, targets and optimisers, and its update as public functions
//! over explicit batches, independent of any environment loop or replay buffer.
//!
//! The networks read *features*: a row of `feat_dim` floats that the caller builds. For plain
//! TD3 the features are the observation; a context-conditioned learner (Meta-Q-Learning) passes
//! `[observation, context]` rows and gets `dLoss/d(features)` back
//! ([`UpdateOptions::input_grads`]) to train whatever produced the context. Per-sample loss
//! weights and a proximal term `coef * ||theta - anchor||^2` are options of the same update.
//!
//! Actions are in the environment's units: the actor is `tanh` scaled to the action box
//! (`a = scale * tanh(.) + bias`, scale and bias the half-range and centre of the box) and
//! the critics read `[features, action]` with the action unscaled, as CleanRL does.

use super::Td3Config;
use crate::replay::Batch;
use crate::{check_finite, non_finite};
use metarl_core::validate::Validate;
use metarl_core::{Error, Result, Rng, Space, derive_seed, rng_from};
use metarl_nn::checkpoint::Checkpoint;
use metarl_nn::optim::{Adam, AdamConfig, global_norm};
use metarl_nn::{Activation, Mlp, MlpWorkspace, params};
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// One minibatch for [`Td3Agent::update`], borrowed from the caller (row-major, `B` rows).
#[derive(Clone, Copy, Debug)]
pub struct Td3Batch<'a> {
    /// `B x feat_dim` features of the states the actions were taken in, as the critics read
    /// them (and the actor too unless [`Td3Batch::actor_obs`] is given).
    pub obs: &'a [f32],
    /// `B x act_dim` actions taken, in the environment's units.
    pub actions: &'a [f32],
    /// `B` rewards.
    pub rewards: &'a [f32],
    /// `B x feat_dim` features of the next states, as the target critics read them (and the
    /// target actor unless [`Td3Batch::actor_next_obs`] is given).
    pub next_obs: &'a [f32],
    /// `B` flags, 1.0 where the step terminated the MDP (no bootstrap), 0.0 otherwise
    /// (including truncated steps).
    pub terminated: &'a [f32],
    /// The actor's own features of the states, if they differ from the critics' (separate
    /// context encoders); `None` uses `obs`.
    pub actor_obs: Option<&'a [f32]>,
    /// The target actor's features of the next states; `None` uses `next_obs`.
    pub actor_next_obs: Option<&'a [f32]>,
}

impl<'a> Td3Batch<'a> {
    /// The batch of a replay sample, features = observations.
    pub fn from_replay(b: &'a Batch) -> Self {
        Td3Batch {
            obs: &b.obs,
            actions: &b.actions_continuous,
            rewards: &b.rewards[..b.size],
            next_obs: &b.next_obs,
            terminated: &b.terminated[..b.size],
            actor_obs: None,
            actor_next_obs: None,
        }
    }

    /// Rows in the batch.
    pub fn size(&self) -> usize {
        self.rewards.len()
    }
}

/// A proximal term `coef * ||theta - anchor||^2`, added to the critic loss with `critics` as
/// the anchor and to the actor loss with `actor` as the anchor (MQL's adaptation step).
#[derive(Clone, Copy, Debug)]
pub struct Proximal<'a> {
    /// The coefficient (MQL's lambda).
    pub coef: f64,
    /// Anchor of the actor's parameters (length [`Td3Agent::actor_params`]).
    pub actor: &'a [f32],
    /// Anchor of both critics' parameters (length [`Td3Agent::critic_params`]).
    pub critics: &'a [f32],
}

/// Variations of an update step; the default is plain TD3.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateOptions<'a> {
    /// Per-sample weights `w` (length `B`, finite, non-negative): the critic loss becomes
    /// `mean_i w_i ((Q1_i - y_i)^2 + (Q2_i - y_i)^2)` and the actor loss
    /// `-mean_i w_i Q1(s_i, pi(s_i))`. `None` means all ones.
    pub weights: Option<&'a [f32]>,
    /// A proximal term on both losses.
    pub proximal: Option<Proximal<'a>>,
    /// Also compute the gradients of the losses with respect to the input features
    /// ([`Td3Agent::critic_feature_grad`], [`Td3Agent::actor_feature_grad`]).
    pub input_grads: bool,
    /// The step reported in [`Error::NonFinite`] (the learner's global step).
    pub step: u64,
}

/// Statistics of one critic update, named as CleanRL logs them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CriticStats {
    /// `losses/qf1_loss`: weighted MSE of the first critic.
    pub qf1_loss: f64,
    /// `losses/qf2_loss`: weighted MSE of the second critic.
    pub qf2_loss: f64,
    /// `losses/qf1_values`: mean Q1 of the batch's actions.
    pub qf1_values: f64,
    /// `losses/qf2_values`: mean Q2 of the batch's actions.
    pub qf2_values: f64,
    /// Mean TD target `y`.
    pub target_mean: f64,
    /// The proximal term added to the critic loss (0 without one).
    pub proximal: f64,
    /// Global gradient norm of both critics' gradient.
    pub grad_norm: f64,
}

/// Statistics of one actor update.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ActorStats {
    /// `losses/actor_loss`: `-mean w_i Q1(s_i, pi(s_i))`.
    pub actor_loss: f64,
    /// The proximal term added to the actor loss (0 without one).
    pub proximal: f64,
    /// Global gradient norm of the actor's gradient.
    pub grad_norm: f64,
}

/// What [`Td3Agent::update`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// The critic step (always taken).
    pub critic: CriticStats,
    /// The delayed actor step, taken with the target updates every `policy_frequency`
    /// critic updates.
    pub actor: Option<ActorStats>,
}

/// Update counters of an agent (stored in checkpoints).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgentCounters {
    /// Critic updates made.
    pub critic_updates: u64,
    /// Actor updates made.
    pub actor_updates: u64,
    /// Target (Polyak) updates made.
    pub target_updates: u64,
}

/// Scratch buffers (not part of the agent's state).
#[derive(Default)]
struct Scratch {
    ws_actor: MlpWorkspace,
    ws_actor_t: MlpWorkspace,
    ws_q1: MlpWorkspace,
    ws_q2: MlpWorkspace,
    ws_q1t: MlpWorkspace,
    ws_q2t: MlpWorkspace,
    critic_in: Vec<f32>,
    next_in: Vec<f32>,
    actions: Vec<f32>,
    y: Vec<f32>,
    dq1: Vec<f32>,
    dq2: Vec<f32>,
    grad_critics: Vec<f32>,
    grad_actor: Vec<f32>,
    dcritic_in: Vec<f32>,
    dactor_out: Vec<f32>,
    critic_feat_grad: Vec<f32>,
    actor_feat_grad: Vec<f32>,
}

/// The non-tensor part of an agent's state in checkpoints (floats as bit patterns).
#[derive(Serialize, Deserialize)]
struct SavedAgent {
    config: Td3Config,
    feat_dim: usize,
    low: Vec<u32>,
    high: Vec<u32>,
    counters: AgentCounters,
}

/// Writes the rows `[a_i, b_i]` of two row-major matrices with `da` and `db` columns.
fn concat_rows(a: &[f32], da: usize, b: &[f32], db: usize, out: &mut Vec<f32>) {
    let rows = a.len() / da;
    out.resize(rows * (da + db), 0.0);
    for (r, row) in out.chunks_exact_mut(da + db).enumerate() {
        row[..da].copy_from_slice(&a[r * da..(r + 1) * da]);
        row[da..].copy_from_slice(&b[r * db..(r + 1) * db]);
    }
}

/// The action box of a TD3 agent: bounds, half-range and centre.
fn action_box(space: &Space) -> Result<(Vec<f32>, Vec<f32>)> {
    match space {
        Space::Box { low, high }
            if !low.is_empty()
                && low
                    .iter()
                    .zip(high)
                    .all(|(l, h)| l.is_finite() && h.is_finite() && l < h) =>
        {
            Ok((low.clone(), high.clone()))
        }
        other => Err(Error::invalid(
            "action space",
            format!("{other:?}"),
            "a box with finite bounds, low < high in every dimension (TD3 squashes the actor \
             into it; use DQN for discrete actions)",
        )),
    }
}

/// TD3's networks, targets, optimisers and update; see the [module docs](super).
pub struct Td3Agent {
    config: Td3Config,
    feat_dim: usize,
    act_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    scale: Vec<f32>,
    bias: Vec<f32>,
    actor_net: Mlp,
    critic_net: Mlp,
    actor: Vec<f32>,
    actor_target: Vec<f32>,
    /// Both critics, the first's parameters then the second's (one Adam over both, as
    /// CleanRL's single optimiser over `qf1` and `qf2`).
    critics: Vec<f32>,
    critics_target: Vec<f32>,
    actor_adam: Adam,
    critic_adam: Adam,
    counters: AgentCounters,
    s: Scratch,
}

impl Td3Agent {
    /// An agent for `feat_dim` input features and actions in `action_space` (a bounded box),
    /// every network initialised as PyTorch initialises `nn.Linear` (what CleanRL's TD3
    /// uses) from streams derived from `seed` (actor `[0]`, critics `[1]`, `[2]`), the targets
    /// copies of the online networks.
    pub fn new(
        config: Td3Config,
        feat_dim: usize,
        action_space: &Space,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        if feat_dim == 0 {
            return Err(Error::invalid("td3 feature width", 0, "at least 1"));
        }
        let (low, high) = action_box(action_space)?;
        let act_dim = low.len();
        let act: Activation = config.activation.parse()?;
        let mut aw = vec![feat_dim];
        aw.extend_from_slice(&config.hidden);
        aw.push(act_dim);
        let actor_net = Mlp::with_output(&aw, act, Activation::Tanh)?;
        let mut cw = vec![feat_dim + act_dim];
        cw.extend_from_slice(&config.hidden);
        cw.push(1);
        let critic_net = Mlp::new(&cw, act)?;
        let mut actor = actor_net.zeros();
        actor_net.init_fan_in_uniform(&mut actor, &mut rng_from(derive_seed(seed, &[0])));
        let nq = critic_net.num_params();
        let mut critics = vec![0.0; 2 * nq];
        for (k, c) in critics.chunks_exact_mut(nq).enumerate() {
            critic_net.init_fan_in_uniform(c, &mut rng_from(derive_seed(seed, &[1 + k as u64])));
        }
        let adam_cfg = AdamConfig {
            lr: config.learning_rate as f32,
            eps: config.adam_eps as f32,
            ..AdamConfig::default()
        };
        let scale = low.iter().zip(&high).map(|(l, h)| (h - l) / 2.0).collect();
        let bias = low.iter().zip(&high).map(|(l, h)| (h + l) / 2.0).collect();
        Ok(Td3Agent {
            actor_adam: Adam::new(actor.len(), adam_cfg),
            critic_adam: Adam::new(critics.len(), adam_cfg),
            actor_target: actor.clone(),
            critics_target: critics.clone(),
            config,
            feat_dim,
            act_dim,
            low,
            high,
            scale,
            bias,
            actor_net,
            critic_net,
            actor,
            critics,
            counters: AgentCounters::default(),
            s: Scratch::default(),
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &Td3Config {
        &self.config
    }

    /// Input feature width of the actor and of the critics (before the action).
    pub fn feat_dim(&self) -> usize {
        self.feat_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Lower bounds of the action box.
    pub fn action_low(&self) -> &[f32] {
        &self.low
    }

    /// Upper bounds of the action box.
    pub fn action_high(&self) -> &[f32] {
        &self.high
    }

    /// Half-range of the action box (the actor's `tanh` is multiplied by it).
    pub fn action_scale(&self) -> &[f32] {
        &self.scale
    }

    /// The update counters.
    pub fn counters(&self) -> AgentCounters {
        self.counters
    }

    /// The actor's shape (`feat_dim -> hidden -> act_dim`, tanh output).
    pub fn actor_network(&self) -> &Mlp {
        &self.actor_net
    }

    /// One critic's shape (`feat_dim + act_dim -> hidden -> 1`).
    pub fn critic_network(&self) -> &Mlp {
        &self.critic_net
    }

    /// Actor parameters.
    pub fn actor_params(&self) -> &[f32] {
        &self.actor
    }

    /// Both critics' parameters, the first critic's then the second's.
    pub fn critic_params(&self) -> &[f32] {
        &self.critics
    }

    /// Target actor parameters.
    pub fn actor_target_params(&self) -> &[f32] {
        &self.actor_target
    }

    /// Target critics' parameters (same layout as [`Td3Agent::critic_params`]).
    pub fn critic_target_params(&self) -> &[f32] {
        &self.critics_target
    }

    /// Mutable actor parameters (e.g. to load meta-trained ones).
    pub fn actor_params_mut(&mut self) -> &mut [f32] {
        &mut self.actor
    }

    /// Mutable critic parameters.
    pub fn critic_params_mut(&mut self) -> &mut [f32] {
        &mut self.critics
    }

    /// Mutable target actor parameters.
    pub fn actor_target_params_mut(&mut self) -> &mut [f32] {
        &mut self.actor_target
    }

    /// Mutable target critic parameters.
    pub fn critic_target_params_mut(&mut self) -> &mut [f32] {
        &mut self.critics_target
    }

    /// Forgets both Adam states (moments and step counts), as MQL does before adapting.
    pub fn reset_optimizers(&mut self) {
        self.actor_adam.reset();
        self.critic_adam.reset();
    }

    /// FNV-1a hash of the bit patterns of every network and target (equal for bit-identical
    /// agents).
    pub fn fingerprint(&self) -> u64 {
        metarl_nn::params::fingerprint(&[
            &self.actor,
            &self.critics,
            &self.actor_target,
            &self.critics_target,
        ])
    }

    fn rows(&self, xs: &[f32], width: usize, what: &str) -> Result<usize> {
        if xs.is_empty() || !xs.len().is_multiple_of(width) {
            return Err(Error::invalid(
                what,
                format!("{} values", xs.len()),
                format!("a positive multiple of {width}"),
            ));
        }
        Ok(xs.len() / width)
    }

    /// The deterministic actions `scale * tanh(actor(features)) + bias` for every row of
    /// `features` (`B x feat_dim`), `B x act_dim`.
    pub fn act(&mut self, features: &[f32]) -> Result<&[f32]> {
        self.rows(features, self.feat_dim, "actor features")?;
        let Td3Agent {
            actor_net,
            actor,
            scale,
            bias,
            s,
            ..
        } = self;
        actor_forward(
            actor_net,
            actor,
            features,
            &mut s.ws_actor,
            scale,
            bias,
            &mut s.actions,
        );
        Ok(&s.actions)
    }

    /// Q1 and Q2 of `(features, actions)` rows, each `B` values.
    pub fn q_values(&mut self, features: &[f32], actions: &[f32]) -> Result<(Vec<f32>, Vec<f32>)> {
        let b = self.rows(features, self.feat_dim, "critic features")?;
        if actions.len() != b * self.act_dim {
            return Err(Error::invalid(
                "critic actions",
                format!("{} values", actions.len()),
                format!("{} values ({b} rows of {})", b * self.act_dim, self.act_dim),
            ));
        }
        let nq = self.critic_net.num_params();
        let s = &mut self.s;
        concat_rows(
            features,
            self.feat_dim,
            actions,
            self.act_dim,
            &mut s.critic_in,
        );
        let q1 = self
            .critic_net
            .forward(&self.critics[..nq], &s.critic_in, &mut s.ws_q1)
            .to_vec();
        let q2 = self
            .critic_net
            .forward(&self.critics[nq..], &s.critic_in, &mut s.ws_q2)
            .to_vec();
        Ok((q1, q2))
    }

    fn check_batch(&self, b: &Td3Batch<'_>, opts: &UpdateOptions<'_>) -> Result<usize> {
        let n = b.size();
        if n == 0 {
            return Err(Error::invalid("td3 batch", "0 rows", "at least 1 row"));
        }
        let (fd, ad) = (self.feat_dim, self.act_dim);
        let shapes: [(&str, usize, Option<usize>); 7] = [
            ("batch obs", n * fd, Some(b.obs.len())),
            ("batch actions", n * ad, Some(b.actions.len())),
            ("batch next_obs", n * fd, Some(b.next_obs.len())),
            ("batch terminated", n, Some(b.terminated.len())),
            ("batch actor_obs", n * fd, b.actor_obs.map(<[f32]>::len)),
            (
                "batch actor_next_obs",
                n * fd,
                b.actor_next_obs.map(<[f32]>::len),
            ),
            ("update weights", n, opts.weights.map(<[f32]>::len)),
        ];
        for (what, want, got) in shapes {
            if let Some(got) = got
                && got != want
            {
                return Err(Error::invalid(
                    what,
                    format!("{got} values"),
                    format!("{want} values for a batch of {n} rows"),
                ));
            }
        }
        if let Some(w) = opts.weights
            && let Some(i) = w.iter().position(|x| !(x.is_finite() && *x >= 0.0))
        {
            return Err(Error::invalid(
                format!("update weight[{i}]"),
                w[i],
                "a finite number >= 0",
            ));
        }
        if let Some(p) = &opts.proximal {
            if !(p.coef.is_finite() && p.coef >= 0.0) {
                return Err(Error::invalid(
                    "proximal coef",
                    p.coef,
                    "a finite number >= 0",
                ));
            }
            if p.actor.len() != self.actor.len() || p.critics.len() != self.critics.len() {
                return Err(Error::invalid(
                    "proximal anchors",
                    format!(
                        "{} actor and {} critic values",
                        p.actor.len(),
                        p.critics.len()
                    ),
                    format!(
                        "{} actor and {} critic values",
                        self.actor.len(),
                        self.critics.len()
                    ),
                ));
            }
        }
        Ok(n)
    }

    /// The clipped double-Q targets `y_i = r_i + gamma (1 - terminated_i) min_k Q'_k(s'_i,
    /// a'_i)` with the smoothed target action `a'_i = clip(pi'(s'_i) + clip(scale * N(0,
    /// policy_noise^2), -scale * noise_clip, scale * noise_clip), low, high)`. The noise is
    /// drawn from `rng` (`B x act_dim` standard normals, row-major), always, even when
    /// `policy_noise` is 0, so the stream's use does not depend on the setting.
    pub fn targets(&mut self, batch: &Td3Batch<'_>, rng: &mut Rng) -> Result<&[f32]> {
        self.check_batch(batch, &UpdateOptions::default())?;
        self.compute_targets(batch, rng, 0)?;
        Ok(&self.s.y)
    }

    fn compute_targets(&mut self, batch: &Td3Batch<'_>, rng: &mut Rng, step: u64) -> Result<()> {
        let n = batch.size();
        let (fd, ad) = (self.feat_dim, self.act_dim);
        let nq = self.critic_net.num_params();
        let Td3Agent {
            config,
            actor_net,
            critic_net,
            actor_target,
            critics_target,
            scale,
            bias,
            low,
            high,
            s,
            ..
        } = self;
        let next_actor_in = batch.actor_next_obs.unwrap_or(batch.next_obs);
        actor_forward(
            actor_net,
            actor_target,
            next_actor_in,
            &mut s.ws_actor_t,
            scale,
            bias,
            &mut s.actions,
        );
        let (sigma, clip) = (config.policy_noise as f32, config.noise_clip as f32);
        for row in s.actions.chunks_exact_mut(ad) {
            for (j, a) in row.iter_mut().enumerate() {
                let eps: f32 = rng.sample(StandardNormal);
                let noise = (eps * sigma).clamp(-clip, clip) * scale[j];
                *a = (*a + noise).clamp(low[j], high[j]);
            }
        }
        concat_rows(batch.next_obs, fd, &s.actions, ad, &mut s.next_in);
        let q1t = critic_net.forward(&critics_target[..nq], &s.next_in, &mut s.ws_q1t);
        let q2t = critic_net.forward(&critics_target[nq..], &s.next_in, &mut s.ws_q2t);
        let gamma = config.gamma as f32;
        s.y.resize(n, 0.0);
        for i in 0..n {
            let next = q1t[i].min(q2t[i]);
            s.y[i] = batch.rewards[i] + gamma * (1.0 - batch.terminated[i]) * next;
        }
        check_finite(&s.y, "TD3 target", step)
    }

    /// One gradient step of both critics towards the clipped double-Q targets (see
    /// [`Td3Agent::targets`]; the smoothing noise comes from `rng`), with the options'
    /// weights and proximal term. With `opts.input_grads`, `dL/d(batch.obs)` (both critics'
    /// feature gradients summed) is left in [`Td3Agent::critic_feature_grad`].
    pub fn update_critics(
        &mut self,
        batch: &Td3Batch<'_>,
        opts: &UpdateOptions<'_>,
        rng: &mut Rng,
    ) -> Result<CriticStats> {
        let n = self.check_batch(batch, opts)?;
        let step = opts.step;
        self.compute_targets(batch, rng, step)?;
        let mut st = self.critic_losses(batch, opts.weights);
        if !(st.qf1_loss + st.qf2_loss).is_finite() {
            return Err(non_finite("critic loss", step));
        }
        self.critic_grads(n, opts.input_grads);
        let Td3Agent {
            critics,
            critic_adam,
            s,
            ..
        } = self;
        let proximal = opts.proximal.map(|p| (p.critics, p.coef));
        (st.proximal, st.grad_norm) = apply_step(
            critics,
            &mut s.grad_critics,
            critic_adam,
            proximal,
            "critic",
            step,
        )?;
        self.counters.critic_updates += 1;
        Ok(st)
    }

    /// Both critics' losses on `(batch.obs, batch.actions)` against the targets `s.y`: the
    /// weighted squared errors, the Q-values and targets, as batch means; `dL/dQ_k` of every
    /// row into `s.dq1` / `s.dq2`. The forward passes stay in the critics' workspaces for
    /// [`Td3Agent::critic_grads`].
    fn critic_losses(&mut self, batch: &Td3Batch<'_>, weights: Option<&[f32]>) -> CriticStats {
        let n = batch.size();
        let (fd, ad) = (self.feat_dim, self.act_dim);
        let nq = self.critic_net.num_params();
        let Td3Agent {
            critic_net,
            critics,
            s,
            ..
        } = self;
        concat_rows(batch.obs, fd, batch.actions, ad, &mut s.critic_in);
        let (p1, p2) = critics.split_at(nq);
        let q1 = critic_net.forward(p1, &s.critic_in, &mut s.ws_q1);
        let q2 = critic_net.forward(p2, &s.critic_in, &mut s.ws_q2);
        s.dq1.resize(n, 0.0);
        s.dq2.resize(n, 0.0);
        let inv = 1.0 / n as f32;
        let mut st = CriticStats::default();
        for i in 0..n {
            let w = weights.map_or(1.0, |w| w[i]);
            let (d1, d2) = (q1[i] - s.y[i], q2[i] - s.y[i]);
            st.qf1_loss += f64::from(w * d1 * d1);
            st.qf2_loss += f64::from(w * d2 * d2);
            st.qf1_values += f64::from(q1[i]);
            st.qf2_values += f64::from(q2[i]);
            st.target_mean += f64::from(s.y[i]);
            s.dq1[i] = 2.0 * w * d1 * inv;
            s.dq2[i] = 2.0 * w * d2 * inv;
        }
        let nf = n as f64;
        st.qf1_loss /= nf;
        st.qf2_loss /= nf;
        st.qf1_values /= nf;
        st.qf2_values /= nf;
        st.target_mean /= nf;
        st
    }

    /// Both critics' parameter gradients of the loss of [`Td3Agent::critic_losses`] (`n`
    /// rows) into `s.grad_critics`, the first's then the second's; with `input_grads` also
    /// `dL/d(features)`, both critics' summed (the action columns dropped), into
    /// `s.critic_feat_grad`.
    fn critic_grads(&mut self, n: usize, input_grads: bool) {
        let (fd, ad) = (self.feat_dim, self.act_dim);
        let nq = self.critic_net.num_params();
        let Td3Agent {
            critic_net,
            critics,
            s,
            ..
        } = self;
        let (p1, p2) = critics.split_at(nq);
        s.grad_critics.clear();
        s.grad_critics.resize(critics.len(), 0.0);
        let (g1, g2) = s.grad_critics.split_at_mut(nq);
        let mut grad_in = if input_grads {
            s.dcritic_in.clear();
            s.dcritic_in.resize(n * (fd + ad), 0.0);
            Some(&mut s.dcritic_in[..])
        } else {
            None
        };
        critic_net.backward(p1, &mut s.ws_q1, &s.dq1, g1, grad_in.as_deref_mut());
        critic_net.backward(p2, &mut s.ws_q2, &s.dq2, g2, grad_in);
        if input_grads {
            s.critic_feat_grad.resize(n * fd, 0.0);
            for (dst, row) in s
                .critic_feat_grad
                .chunks_exact_mut(fd)
                .zip(s.dcritic_in.chunks_exact(fd + ad))
            {
                dst.copy_from_slice(&row[..fd]);
            }
        }
    }

    /// One gradient step of the actor on `-mean_i w_i Q1(critic_features_i,
    /// pi(actor_features_i))` (`actor_features` `None`: the critic's), plus the options'
    /// proximal term. Only the actor's parameters move. With `opts.input_grads`,
    /// `dL/d(actor features)` through the actor is left in [`Td3Agent::actor_feature_grad`]
    /// (the critic's features are treated as constants, as in MQL where the actor's
    /// optimiser owns only the actor's context encoder).
    pub fn update_actor(
        &mut self,
        critic_features: &[f32],
        actor_features: Option<&[f32]>,
        opts: &UpdateOptions<'_>,
    ) -> Result<ActorStats> {
        let n = self.rows(critic_features, self.feat_dim, "critic features")?;
        let actor_in = actor_features.unwrap_or(critic_features);
        self.check_actor_inputs(n, critic_features, actor_in, opts.weights)?;
        let step = opts.step;
        let mut st = ActorStats {
            actor_loss: self.actor_loss(critic_features, actor_in, opts.weights),
            ..ActorStats::default()
        };
        if !st.actor_loss.is_finite() {
            return Err(non_finite("actor loss", step));
        }
        self.actor_grad(n, opts.input_grads);
        let Td3Agent {
            actor,
            actor_adam,
            s,
            ..
        } = self;
        let proximal = opts.proximal.map(|p| (p.actor, p.coef));
        (st.proximal, st.grad_norm) = apply_step(
            actor,
            &mut s.grad_actor,
            actor_adam,
            proximal,
            "actor",
            step,
        )?;
        self.counters.actor_updates += 1;
        Ok(st)
    }

    /// The actor's features must have the critic's shape (`n` rows), the weights one per row.
    fn check_actor_inputs(
        &self,
        n: usize,
        critic_features: &[f32],
        actor_in: &[f32],
        weights: Option<&[f32]>,
    ) -> Result<()> {
        if actor_in.len() != critic_features.len() {
            return Err(Error::invalid(
                "actor features",
                format!("{} values", actor_in.len()),
                format!("{} values, as the critic features", critic_features.len()),
            ));
        }
        if let Some(w) = weights
            && w.len() != n
        {
            return Err(Error::invalid(
                "update weights",
                format!("{} values", w.len()),
                format!("{n} values for a batch of {n} rows"),
            ));
        }
        Ok(())
    }

    /// The actor's loss `-mean_i w_i Q1(critic_features_i, pi(actor_in_i))`, with `dL/dQ1` of
    /// every row into `s.dq1`. The forward passes of the actor and of the first critic stay in
    /// their workspaces for [`Td3Agent::actor_grad`].
    fn actor_loss(
        &mut self,
        critic_features: &[f32],
        actor_in: &[f32],
        weights: Option<&[f32]>,
    ) -> f64 {
        let (fd, ad) = (self.feat_dim, self.act_dim);
        let n = critic_features.len() / fd;
        let nq = self.critic_net.num_params();
        let Td3Agent {
            actor_net,
            critic_net,
            actor,
            critics,
            scale,
            bias,
            s,
            ..
        } = self;
        actor_forward(
            actor_net,
            actor,
            actor_in,
            &mut s.ws_actor,
            scale,
            bias,
            &mut s.actions,
        );
        concat_rows(critic_features, fd, &s.actions, ad, &mut s.critic_in);
        let q1 = critic_net.forward(&critics[..nq], &s.critic_in, &mut s.ws_q1);
        let inv = 1.0 / n as f32;
        let mut loss = 0.0;
        s.dq1.resize(n, 0.0);
        for i in 0..n {
            let w = weights.map_or(1.0, |w| w[i]);
            loss -= f64::from(w * q1[i]);
            s.dq1[i] = -w * inv;
        }
        loss / n as f64
    }

    /// The actor's parameter gradient of the loss of [`Td3Agent::actor_loss`] (`n` rows) into
    /// `s.grad_actor`, and with `input_grads` `dL/d(actor features)` into
    /// `s.actor_feat_grad`: `dQ1/d(action)` through the first critic, which this loss does
    /// not train (no parameter gradients computed), times the action scale, back through the
    /// actor.
    fn actor_grad(&mut self, n: usize, input_grads: bool) {
        let (fd, ad) = (self.feat_dim, self.act_dim);
        let nq = self.critic_net.num_params();
        let Td3Agent {
            actor_net,
            critic_net,
            actor,
            critics,
            scale,
            s,
            ..
        } = self;
        s.dcritic_in.clear();
        s.dcritic_in.resize(n * (fd + ad), 0.0);
        critic_net.backward_input(&critics[..nq], &mut s.ws_q1, &s.dq1, &mut s.dcritic_in);
        // a = scale * u + bias with u the actor's tanh output: dL/du = scale * dL/da.
        s.dactor_out.resize(n * ad, 0.0);
        for (dst, row) in s
            .dactor_out
            .chunks_exact_mut(ad)
            .zip(s.dcritic_in.chunks_exact(fd + ad))
        {
            for j in 0..ad {
                dst[j] = row[fd + j] * scale[j];
            }
        }
        s.grad_actor.clear();
        s.grad_actor.resize(actor.len(), 0.0);
        let grad_in = if input_grads {
            s.actor_feat_grad.clear();
            s.actor_feat_grad.resize(n * fd, 0.0);
            Some(&mut s.actor_feat_grad[..])
        } else {
            None
        };
        actor_net.backward(
            actor,
            &mut s.ws_actor,
            &s.dactor_out,
            &mut s.grad_actor,
            grad_in,
        );
    }

    /// Polyak-averages every target towards its online network:
    /// `target += tau * (online - target)`.
    pub fn update_targets(&mut self) {
        let tau = self.config.tau as f32;
        params::lerp(&mut self.actor_target, &self.actor, tau);
        params::lerp(&mut self.critics_target, &self.critics, tau);
        self.counters.target_updates += 1;
    }

    /// Whether the next [`Td3Agent::update`] also steps the actor (and the targets): a caller
    /// that computes the actor's own features ([`Td3Batch::actor_obs`]) can skip them
    /// otherwise.
    pub fn actor_update_due(&self) -> bool {
        self.counters
            .critic_updates
            .is_multiple_of(self.config.policy_frequency)
    }

    /// One TD3 update on `batch`: the critic step, then, every `policy_frequency` critic
    /// updates (the first, the `1 + policy_frequency`-th, ...: Fujimoto's `it %
    /// policy_freq == 0` with `it` counted from 0), the actor step on the same batch and the
    /// target updates.
    pub fn update(
        &mut self,
        batch: &Td3Batch<'_>,
        opts: &UpdateOptions<'_>,
        rng: &mut Rng,
    ) -> Result<UpdateStats> {
        let due = self.actor_update_due();
        let critic = self.update_critics(batch, opts, rng)?;
        let actor = if due {
            let st = self.update_actor(batch.obs, batch.actor_obs, opts)?;
            self.update_targets();
            Some(st)
        } else {
            None
        };
        Ok(UpdateStats { critic, actor })
    }

    /// `dL_critic/d(batch.obs)` of the last [`Td3Agent::update_critics`] with
    /// `input_grads` (`B x feat_dim`; empty before).
    pub fn critic_feature_grad(&self) -> &[f32] {
        &self.s.critic_feat_grad
    }

    /// `dL_actor/d(actor features)` of the last [`Td3Agent::update_actor`] with
    /// `input_grads` (`B x feat_dim`; empty before).
    pub fn actor_feature_grad(&self) -> &[f32] {
        &self.s.actor_feat_grad
    }

    /// Stores the agent in `ck` under `prefix`: tensors `{prefix}.actor`,
    /// `{prefix}.actor_target`, `{prefix}.critics`, `{prefix}.critics_target`, Adam states
    /// `{prefix}.actor_adam.*`, `{prefix}.critic_adam.*`, metadata `{prefix}.agent`.
    pub fn save(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        ck.insert_vector(&format!("{prefix}.actor"), &self.actor)?;
        ck.insert_vector(&format!("{prefix}.actor_target"), &self.actor_target)?;
        ck.insert_vector(&format!("{prefix}.critics"), &self.critics)?;
        ck.insert_vector(&format!("{prefix}.critics_target"), &self.critics_target)?;
        ck.insert_adam(&format!("{prefix}.actor_adam"), &self.actor_adam)?;
        ck.insert_adam(&format!("{prefix}.critic_adam"), &self.critic_adam)?;
        ck.set_json(
            &format!("{prefix}.agent"),
            &SavedAgent {
                config: self.config.clone(),
                feat_dim: self.feat_dim,
                low: self.low.iter().map(|x| x.to_bits()).collect(),
                high: self.high.iter().map(|x| x.to_bits()).collect(),
                counters: self.counters,
            },
        )
    }

    /// Rebuilds an agent saved by [`Td3Agent::save`].
    pub fn load(ck: &Checkpoint, prefix: &str) -> Result<Self> {
        let st: SavedAgent = ck.json(&format!("{prefix}.agent"))?;
        let space = Space::Box {
            low: st.low.iter().map(|b| f32::from_bits(*b)).collect(),
            high: st.high.iter().map(|b| f32::from_bits(*b)).collect(),
        };
        let mut a = Td3Agent::new(st.config, st.feat_dim, &space, 0)?;
        ck.read_vector(&format!("{prefix}.actor"), &mut a.actor)?;
        ck.read_vector(&format!("{prefix}.actor_target"), &mut a.actor_target)?;
        ck.read_vector(&format!("{prefix}.critics"), &mut a.critics)?;
        ck.read_vector(&format!("{prefix}.critics_target"), &mut a.critics_target)?;
        ck.restore_adam(&format!("{prefix}.actor_adam"), &mut a.actor_adam)?;
        ck.restore_adam(&format!("{prefix}.critic_adam"), &mut a.critic_adam)?;
        a.counters = st.counters;
        Ok(a)
    }
}

/// `out = scale * tanh-actor(input) + bias`, row by row.
fn actor_forward(
    net: &Mlp,
    params: &[f32],
    input: &[f32],
    ws: &mut MlpWorkspace,
    scale: &[f32],
    bias: &[f32],
    out: &mut Vec<f32>,
) {
    let u = net.forward(params, input, ws);
    out.clear();
    out.extend_from_slice(u);
    let ad = scale.len();
    for row in out.chunks_exact_mut(ad) {
        for j in 0..ad {
            row[j] = row[j] * scale[j] + bias[j];
        }
    }
}

/// The end of every TD3 gradient step, the critics' and the actor's alike: adds the gradient
/// of the proximal term `coef * ||params - anchor||^2` (`proximal = (anchor, coef)`) into
/// `grad`, checks the gradient's norm, takes the Adam step and checks the parameters it made
/// (a finite gradient can still overflow them). `what` names the networks in errors. Returns
/// the proximal term's value (0 without one) and the gradient norm.
fn apply_step(
    params: &mut [f32],
    grad: &mut [f32],
    adam: &mut Adam,
    proximal: Option<(&[f32], f64)>,
    what: &str,
    step: u64,
) -> Result<(f64, f64)> {
    let prox = match proximal {
        Some((anchor, coef)) => params::add_proximal(params, anchor, coef, grad),
        None => 0.0,
    };
    let norm = global_norm(&[&*grad]);
    if !norm.is_finite() {
        return Err(non_finite(format!("{what} gradient norm"), step));
    }
    adam.step(params, grad);
    if let Some(i) = params.iter().position(|x| !x.is_finite()) {
        return Err(non_finite(format!("{what} parameter {i}"), step));
    }
    Ok((prox, f64::from(norm)))
}
