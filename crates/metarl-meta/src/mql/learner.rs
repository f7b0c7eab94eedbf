//! The MQL learner: TD3 whose actor and critics read `[observation, context]`, trained on
//! several tasks at once from per-task buffers, and MQL's adaptation to a new task.
//!
//! **Meta-training.** One environment per training task is stepped in turn; each step goes
//! to its task's [`ContextReplay`]. The actor and the critics each own a GRU
//! [`ContextEncoder`] (as in MQL's code): the critics' TD loss trains the critics' encoder
//! through [`Td3Agent::critic_feature_grad`], the actor loss the actor's encoder through
//! [`Td3Agent::actor_feature_grad`]; both have Polyak-averaged targets that the target
//! networks read. Minibatches are spread evenly over the tasks. With `context = false` the
//! same learner is plain multi-task TD3 on observations (the ablation the context must beat).
//!
//! **Adaptation** ([`Mql::adapt`]) to a new task, on a copy of the networks, as the paper
//! does it (every step switchable in [`AdaptConfig`]):
//! 1. reset Adam; keep `θ_meta` (actor, critics and both encoders) as the anchor;
//! 2. collect a small buffer on the new task with the meta-policy (and exploration noise);
//! 3. fit the propensity model (logistic regression, meta-training context features +1,
//!    new-task ones -1) and weigh meta-training samples by `β = exp(-logit)` (clipped, cut);
//!    the normalised ESS of those weights gives `λ = 1 - ESS`;
//! 4. `new_task_updates` TD3 steps on the new-task buffer with the proximal term
//!    `λ ||θ - θ_meta||²`;
//! 5. `meta_updates` TD3 steps on meta-training batches weighted by `β`, with the proximal
//!    term.
//!
//! "TD3-context" is the meta-trained learner evaluated without step 2-5.
//!
//! Determinism: the exploration of global step `t` comes from `derive_seed(seed, [0, t])`,
//! update `k`'s minibatch and smoothing noise from `[1, k]`, the networks from `[2, ..]`, the
//! reset of task `k`'s `e`-th episode from `[3, k, e]`; adaptation streams from the seed the
//! caller passes. Everything runs on the calling thread.

use super::context::{ContextEncoder, ContextShape, ContextWorkspace, History};
use super::propensity::{
    LogisticConfig, LogisticRegression, WeightConfig, effective_sample_size, propensity_weights,
    proximal_coefficient,
};
use super::replay::{ContextReplay, MqlBatch, sample_tasks};
use metarl_algos::eval::EvalStats;
use metarl_algos::td3::{Proximal, Td3Agent, Td3Batch, Td3Config, UpdateOptions, UpdateStats};
use metarl_core::rng::unit_f64;
use metarl_core::validate::{Validate, at_least, non_negative};
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, derive_seed, rng_from};
use metarl_nn::optim::{Adam, AdamConfig};
use metarl_nn::{Checkpoint, params};
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Seed streams of meta-training, each `derive_seed(learner seed, [stream, ...])`.
mod stream {
    /// Exploration of global step t: `[ACTION, t]`.
    pub const ACTION: u64 = 0;
    /// Minibatches and target noise of update k: `[UPDATE, k]`.
    pub const UPDATE: u64 = 1;
    /// Initial parameters: the TD3 agent's `[NETWORKS]`, the context encoders' under it.
    pub const NETWORKS: u64 = 2;
    /// Episode resets of training task k: `[RESET, k, episode]`.
    pub const RESET: u64 = 3;
    /// The actor's context encoder: `[NETWORKS, ENCODER_ACTOR]`.
    pub const ENCODER_ACTOR: u64 = 3;
    /// The critics' context encoder: `[NETWORKS, ENCODER_CRITIC]`.
    pub const ENCODER_CRITIC: u64 = 4;
}

/// Seed streams of one adaptation, each `derive_seed(adaptation seed, [stream, ...])`.
mod adapt_stream {
    /// Resets of the new task's episodes: `[RESET, episode]`.
    pub const RESET: u64 = 0;
    /// Exploration of new-task step t: `[EXPLORE, t]`.
    pub const EXPLORE: u64 = 1;
    /// The propensity model's fit: `[PROPENSITY]`.
    pub const PROPENSITY: u64 = 2;
    /// TD3 update u on the new-task data: `[NEW_TASK_UPDATE, u]`.
    pub const NEW_TASK_UPDATE: u64 = 3;
    /// Weighted proximal update u on the meta-training buffers: `[META_UPDATE, u]`.
    pub const META_UPDATE: u64 = 4;
}

/// How MQL adapts to a new task; every piece can be switched off for ablations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptConfig {
    /// Env steps collected on the new task (the small new-task buffer).
    pub new_task_steps: usize,
    /// TD3 steps on the new-task buffer.
    pub new_task_updates: usize,
    /// Weighted proximal TD3 steps on the meta-training buffers (MQL: 15-400).
    pub meta_updates: usize,
    /// Weigh meta-training samples by the propensity model (off: every weight 1).
    pub propensity: bool,
    /// Add the proximal term (off: none).
    pub proximal: bool,
    /// Use this `λ` instead of `1 - ESS`.
    pub fixed_lambda: Option<f64>,
    /// `λ` when the ESS cannot be computed (MQL: 0.1).
    pub lambda_fallback: f64,
    /// Reset both Adam optimisers before adapting (MQL does).
    pub reset_optimizer: bool,
    /// Meta-training samples the propensity model is fitted on (new-task samples: all of
    /// its buffer).
    pub propensity_samples: usize,
    /// The logistic regression.
    pub logistic: LogisticConfig,
    /// Clipping and cutting of the weights.
    pub weights: WeightConfig,
}

impl Default for AdaptConfig {
    fn default() -> Self {
        AdaptConfig {
            new_task_steps: 400,
            new_task_updates: 100,
            meta_updates: 200,
            propensity: true,
            proximal: true,
            fixed_lambda: None,
            lambda_fallback: 0.1,
            reset_optimizer: true,
            propensity_samples: 2000,
            logistic: LogisticConfig::default(),
            weights: WeightConfig::default(),
        }
    }
}

impl Validate for AdaptConfig {
    fn validate(&self) -> Result<()> {
        at_least("mql.adapt.new_task_steps", self.new_task_steps as u64, 1)?;
        at_least(
            "mql.adapt.propensity_samples",
            self.propensity_samples as u64,
            1,
        )?;
        non_negative("mql.adapt.lambda_fallback", self.lambda_fallback)?;
        if let Some(l) = self.fixed_lambda {
            non_negative("mql.adapt.fixed_lambda", l)?;
        }
        self.logistic.validate()?;
        self.weights.validate()
    }
}

/// MQL's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MqlConfig {
    /// TD3 (networks, learning rate, batch, noise, burn-in `learning_starts` over all tasks,
    /// `buffer_size` per task).
    pub td3: Td3Config,
    /// Feed the GRU context to actor and critics (off: multi-task TD3 on observations).
    pub context: bool,
    /// Tuples in a history (MQL: cheetah 20, ant 25).
    pub history: usize,
    /// Context width (MQL: cheetah 15-20, ant 30).
    pub context_dim: usize,
    /// Adaptation to a new task.
    pub adapt: AdaptConfig,
}

impl Default for MqlConfig {
    fn default() -> Self {
        MqlConfig {
            td3: Td3Config {
                hidden: vec![300, 300],
                exploration_noise: 0.2,
                policy_noise: 0.3,
                learning_starts: 10_000,
                ..Td3Config::default()
            },
            context: true,
            history: 20,
            context_dim: 20,
            adapt: AdaptConfig::default(),
        }
    }
}

impl Validate for MqlConfig {
    fn validate(&self) -> Result<()> {
        self.td3.validate()?;
        at_least("mql.history", self.history as u64, 1)?;
        at_least("mql.context_dim", self.context_dim as u64, 1)?;
        self.adapt.validate()
    }
}

/// The two context encoders, their targets and optimisers.
#[derive(Clone, Debug)]
struct Encoders {
    net: ContextEncoder,
    actor: Vec<f32>,
    critic: Vec<f32>,
    actor_t: Vec<f32>,
    critic_t: Vec<f32>,
    adam_actor: Adam,
    adam_critic: Adam,
    ws_a: ContextWorkspace,
    ws_c: ContextWorkspace,
    ws_t: ContextWorkspace,
    grad: Vec<f32>,
    gctx: Vec<f32>,
}

/// Parameters an adaptation is anchored to.
#[derive(Clone, Debug)]
struct Anchor {
    actor: Vec<f32>,
    critics: Vec<f32>,
    enc_actor: Vec<f32>,
    enc_critic: Vec<f32>,
}

/// MQL's networks: the TD3 agent and (with context) the encoders. What adaptation copies.
pub struct MqlNets {
    agent: Td3Agent,
    enc: Option<Encoders>,
    shape: ContextShape,
    tau: f32,
    feats: [Vec<f32>; 4],
}

impl MqlNets {
    fn try_clone(&self) -> Result<Self> {
        let mut ck = Checkpoint::new();
        self.agent.save(&mut ck, "a")?;
        Ok(MqlNets {
            agent: Td3Agent::load(&ck, "a")?,
            enc: self.enc.clone(),
            shape: self.shape,
            tau: self.tau,
            feats: Default::default(),
        })
    }

    /// The TD3 agent.
    pub fn agent(&self) -> &Td3Agent {
        &self.agent
    }

    /// Replaces the agent by the one saved under `{prefix}.agent`, which must have the
    /// input and action widths of this one (the learner's config).
    fn load_agent(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        let agent = Td3Agent::load(ck, &format!("{prefix}.agent"))?;
        let (ours, theirs) = (&self.agent, &agent);
        if theirs.feat_dim() != ours.feat_dim() || theirs.act_dim() != ours.act_dim() {
            return Err(corrupt(
                ck,
                format!(
                    "MQL agent `{prefix}` has {} inputs and {} actions, its config {} and {}",
                    theirs.feat_dim(),
                    theirs.act_dim(),
                    ours.feat_dim(),
                    ours.act_dim()
                ),
            ));
        }
        self.agent = agent;
        Ok(())
    }

    /// All parameters as one vector: actor, critics, then the actor's and critics' encoders.
    pub fn flat_params(&self) -> Vec<f32> {
        let mut v = self.agent.actor_params().to_vec();
        v.extend_from_slice(self.agent.critic_params());
        if let Some(e) = &self.enc {
            v.extend_from_slice(&e.actor);
            v.extend_from_slice(&e.critic);
        }
        v
    }

    fn anchor(&self) -> Anchor {
        Anchor {
            actor: self.agent.actor_params().to_vec(),
            critics: self.agent.critic_params().to_vec(),
            enc_actor: self.enc.as_ref().map_or(Vec::new(), |e| e.actor.clone()),
            enc_critic: self.enc.as_ref().map_or(Vec::new(), |e| e.critic.clone()),
        }
    }

    fn reset_optimizers(&mut self) {
        self.agent.reset_optimizers();
        if let Some(e) = &mut self.enc {
            e.adam_actor.reset();
            e.adam_critic.reset();
        }
    }

    /// The actor's context of every history (`rows x history x tuple`), with the online
    /// encoder.
    fn actor_context(&mut self, histories: &[f32]) -> Vec<f32> {
        match &mut self.enc {
            Some(e) => e.net.forward(&e.actor, histories, &mut e.ws_a).to_vec(),
            None => Vec::new(),
        }
    }

    /// Deterministic actions for observations and their histories (one row each).
    fn act(&mut self, obs: &[f32], histories: &[f32]) -> Result<Vec<f32>> {
        match &mut self.enc {
            None => Ok(self.agent.act(obs)?.to_vec()),
            Some(e) => {
                let ctx = e.net.forward(&e.actor, histories, &mut e.ws_t);
                let mut f = Vec::new();
                ContextEncoder::concat(obs, self.shape.obs_dim, ctx, self.shape.context, &mut f);
                Ok(self.agent.act(&f)?.to_vec())
            }
        }
    }

    /// One TD3 update on `b` (weights and proximal term optional), training the encoders
    /// from the input gradients.
    fn update(
        &mut self,
        b: &MqlBatch,
        weights: Option<&[f32]>,
        prox: Option<(&Anchor, f64)>,
        rng: &mut Rng,
        step: u64,
    ) -> Result<UpdateStats> {
        let proximal = prox.map(|(a, coef)| Proximal {
            coef,
            actor: &a.actor,
            critics: &a.critics,
        });
        let opts = UpdateOptions {
            weights,
            proximal,
            input_grads: self.enc.is_some(),
            step,
        };
        let Some(e) = &mut self.enc else {
            let batch = Td3Batch {
                obs: &b.obs,
                actions: &b.actions,
                rewards: &b.rewards,
                next_obs: &b.next_obs,
                terminated: &b.terminated,
                actor_obs: None,
                actor_next_obs: None,
            };
            return self.agent.update(&batch, &opts, rng);
        };
        // The actor's context of the states is read only by the delayed actor step (a GRU
        // pass of the batch's histories saved on every other update).
        let actor_due = self.agent.actor_update_due();
        e.features(b, self.shape, actor_due, &mut self.feats);
        let [fc, fa, fnc, fna] = &self.feats;
        let batch = Td3Batch {
            obs: fc,
            actions: &b.actions,
            rewards: &b.rewards,
            next_obs: fnc,
            terminated: &b.terminated,
            actor_obs: actor_due.then_some(fa.as_slice()),
            actor_next_obs: Some(fna),
        };
        let st = self.agent.update(&batch, &opts, rng)?;
        debug_assert_eq!(st.actor.is_some(), actor_due);
        // The critics' TD loss trains the critics' encoder, the actor loss (when the actor
        // stepped) the actor's; the targets follow the actor's delayed schedule, as TD3's.
        let critic_anchor = prox.map(|(a, coef)| (a.enc_critic.as_slice(), coef));
        let critic_grad = self.agent.critic_feature_grad();
        e.step(Side::Critic, critic_grad, self.shape, critic_anchor, step)?;
        if st.actor.is_some() {
            let actor_anchor = prox.map(|(a, coef)| (a.enc_actor.as_slice(), coef));
            let actor_grad = self.agent.actor_feature_grad();
            e.step(Side::Actor, actor_grad, self.shape, actor_anchor, step)?;
            params::lerp(&mut e.actor_t, &e.actor, self.tau);
            params::lerp(&mut e.critic_t, &e.critic, self.tau);
        }
        check(&e.actor, "actor context parameters", step)?;
        check(&e.critic, "critic context parameters", step)?;
        Ok(st)
    }
}

impl Encoders {
    /// The two encoders of a learner with context: random initialisations from the
    /// learner's seed streams, targets equal to them, Adam with TD3's learning rate.
    fn new(config: &MqlConfig, shape: ContextShape, seed: u64) -> Result<Self> {
        let net = ContextEncoder::new(shape)?;
        let actor = net.init(&mut rng_from(derive_seed(
            seed,
            &[stream::NETWORKS, stream::ENCODER_ACTOR],
        )));
        let critic = net.init(&mut rng_from(derive_seed(
            seed,
            &[stream::NETWORKS, stream::ENCODER_CRITIC],
        )));
        let adam = AdamConfig {
            lr: config.td3.learning_rate as f32,
            eps: config.td3.adam_eps as f32,
            ..AdamConfig::default()
        };
        Ok(Encoders {
            adam_actor: Adam::new(actor.len(), adam),
            adam_critic: Adam::new(critic.len(), adam),
            actor_t: actor.clone(),
            critic_t: critic.clone(),
            actor,
            critic,
            net,
            ws_a: ContextWorkspace::default(),
            ws_c: ContextWorkspace::default(),
            ws_t: ContextWorkspace::default(),
            grad: Vec::new(),
            gctx: Vec::new(),
        })
    }

    /// Stores both encoders, their targets and Adam states under `{prefix}.enc.*`.
    fn save(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        ck.insert_vector(&format!("{prefix}.enc.actor"), &self.actor)?;
        ck.insert_vector(&format!("{prefix}.enc.critic"), &self.critic)?;
        ck.insert_vector(&format!("{prefix}.enc.actor_target"), &self.actor_t)?;
        ck.insert_vector(&format!("{prefix}.enc.critic_target"), &self.critic_t)?;
        ck.insert_adam(&format!("{prefix}.enc.actor_adam"), &self.adam_actor)?;
        ck.insert_adam(&format!("{prefix}.enc.critic_adam"), &self.adam_critic)
    }

    /// Reads back what [`Encoders::save`] stored (into encoders of the same shape).
    fn restore(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        ck.read_vector(&format!("{prefix}.enc.actor"), &mut self.actor)?;
        ck.read_vector(&format!("{prefix}.enc.critic"), &mut self.critic)?;
        ck.read_vector(&format!("{prefix}.enc.actor_target"), &mut self.actor_t)?;
        ck.read_vector(&format!("{prefix}.enc.critic_target"), &mut self.critic_t)?;
        ck.restore_adam(&format!("{prefix}.enc.actor_adam"), &mut self.adam_actor)?;
        ck.restore_adam(&format!("{prefix}.enc.critic_adam"), &mut self.adam_critic)
    }

    /// The inputs of a TD3 update with context, `[obs, context]` rows into `feats`: the
    /// critics' of the states (online critic encoder), the actor's of the states (online
    /// actor encoder; only when the actor steps this update), and the target critics' and
    /// target actor's of the next states (target encoders).
    fn features(
        &mut self,
        b: &MqlBatch,
        shape: ContextShape,
        actor_due: bool,
        feats: &mut [Vec<f32>; 4],
    ) {
        let (d, c) = (shape.obs_dim, shape.context);
        let [fc, fa, fnc, fna] = feats;
        let ctx = self.net.forward(&self.critic, &b.history, &mut self.ws_c);
        ContextEncoder::concat(&b.obs, d, ctx, c, fc);
        if actor_due {
            let ctx = self.net.forward(&self.actor, &b.history, &mut self.ws_a);
            ContextEncoder::concat(&b.obs, d, ctx, c, fa);
        }
        let ctx = self
            .net
            .forward(&self.critic_t, &b.next_history, &mut self.ws_t);
        ContextEncoder::concat(&b.next_obs, d, ctx, c, fnc);
        let ctx = self
            .net
            .forward(&self.actor_t, &b.next_history, &mut self.ws_t);
        ContextEncoder::concat(&b.next_obs, d, ctx, c, fna);
    }

    /// One Adam step of one encoder (`side`) from its network's gradient w.r.t. the input
    /// features (`feature_grad`: the critics' TD loss for the critics' encoder, the actor
    /// loss for the actor's), whose context columns it back-propagates through that
    /// encoder's GRU pass in [`Encoders::features`]; with the proximal term to `anchor` if
    /// given.
    fn step(
        &mut self,
        side: Side,
        feature_grad: &[f32],
        shape: ContextShape,
        anchor: Option<(&[f32], f64)>,
        step: u64,
    ) -> Result<()> {
        let (theta, ws, adam, what) = match side {
            Side::Critic => (
                &mut self.critic,
                &mut self.ws_c,
                &mut self.adam_critic,
                "critic context gradient",
            ),
            Side::Actor => (
                &mut self.actor,
                &mut self.ws_a,
                &mut self.adam_actor,
                "actor context gradient",
            ),
        };
        ContextEncoder::split_input_grad(
            feature_grad,
            shape.obs_dim,
            shape.context,
            &mut self.gctx,
        );
        self.grad.clear();
        self.grad.resize(self.net.num_params(), 0.0);
        self.net.backward(theta, ws, &self.gctx, &mut self.grad);
        if let Some((a, coef)) = anchor {
            params::add_proximal(theta, a, coef, &mut self.grad);
        }
        check(&self.grad, what, step)?;
        adam.step(theta, &self.grad);
        Ok(())
    }
}

/// Which of the two context encoders.
#[derive(Clone, Copy, Debug)]
enum Side {
    Actor,
    Critic,
}

fn check(xs: &[f32], what: &str, step: u64) -> Result<()> {
    match xs.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            quantity: format!("{what}[{i}]"),
            step,
        }),
    }
}

/// The episode in progress in one task's environment.
#[derive(Clone, Debug, PartialEq)]
struct Episode {
    active: bool,
    obs: Vec<f32>,
    history: History,
    pos: u32,
    ret: f64,
    count: u64,
}

impl Episode {
    /// An episode not yet begun: the first step resets the environment.
    fn idle(shape: ContextShape) -> Self {
        Episode {
            active: false,
            obs: vec![0.0; shape.obs_dim],
            history: History::new(shape),
            pos: 0,
            ret: 0.0,
            count: 0,
        }
    }
}

/// The bounds of a box of actions (MQL is TD3-based: nothing else will do).
fn action_box(action_space: &Space) -> Result<(Vec<f32>, Vec<f32>)> {
    match action_space {
        Space::Box { low, high } => Ok((low.clone(), high.clone())),
        other => Err(Error::invalid(
            "action space",
            format!("{other:?}"),
            "a bounded box (MQL is TD3-based)",
        )),
    }
}

/// Figures of one adaptation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AdaptStats {
    /// Env steps collected on the new task.
    pub new_task_steps: usize,
    /// Normalised effective sample size of the meta-training weights (NaN without the
    /// propensity model).
    pub ess: f64,
    /// The proximal coefficient used (0 without the proximal term).
    pub lambda: f64,
    /// Training accuracy of the propensity model (NaN without it).
    pub propensity_accuracy: f64,
    /// Mean weight of the fitting samples of each meta-training task (empty without it).
    pub mean_weight_per_task: Vec<f64>,
    /// TD3 steps taken (new-task, then meta-training).
    pub updates: (usize, usize),
}

/// Meta-training counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MqlCounters {
    /// Env steps over all tasks.
    pub global_step: u64,
    /// TD3 updates.
    pub updates: u64,
    /// Episodes finished over all tasks.
    pub episodes: u64,
}

/// An episode in progress as saved in a checkpoint (floats as bit patterns, so a resume is
/// bit-exact).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedEpisode {
    active: bool,
    obs: Vec<u32>,
    history: Vec<u32>,
    pos: u32,
    ret: u64,
    count: u64,
}

/// Metadata `{prefix}.state` of a saved [`Mql`].
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedMql {
    config: MqlConfig,
    seed: u64,
    tasks: usize,
    /// Observation length and the action box (bit patterns), checked against the spaces a
    /// load is given.
    obs_dim: usize,
    low: Vec<u32>,
    high: Vec<u32>,
    counters: MqlCounters,
    episodes: Vec<SavedEpisode>,
    /// Finished training episodes not yet drained: (task, return bits).
    finished: Vec<(usize, u64)>,
    /// Whether the replay buffers were saved ([`Mql::save`]) or left out
    /// ([`Mql::save_policy`]); checkpoints from before the field have them.
    #[serde(default = "saved_with_replay")]
    replay: bool,
}

fn saved_with_replay() -> bool {
    true
}

/// A damaged or mismatched checkpoint, naming its file.
fn corrupt(ck: &Checkpoint, what: String) -> Error {
    Error::Corrupt {
        path: ck.source().to_path_buf(),
        what,
    }
}

fn bits32(xs: &[f32]) -> Vec<u32> {
    xs.iter().map(|x| x.to_bits()).collect()
}

fn from_bits32(xs: &[u32]) -> Vec<f32> {
    xs.iter().map(|&b| f32::from_bits(b)).collect()
}

/// The MQL learner.
pub struct Mql {
    config: MqlConfig,
    seed: u64,
    act_space: Space,
    low: Vec<f32>,
    high: Vec<f32>,
    nets: MqlNets,
    buffers: Vec<ContextReplay>,
    episodes: Vec<Episode>,
    counters: MqlCounters,
    batch: MqlBatch,
    finished: Vec<(usize, f64)>,
}

impl Mql {
    /// A learner for `tasks` training tasks on environments with these spaces (a box of
    /// observations, a bounded box of actions).
    pub fn new(
        config: MqlConfig,
        tasks: usize,
        observation_space: &Space,
        action_space: &Space,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        at_least("MQL training tasks", tasks as u64, 1)?;
        let obs_dim = observation_space.flat_dim();
        let (low, high) = action_box(action_space)?;
        let shape = ContextShape {
            obs_dim,
            act_dim: low.len(),
            history: config.history,
            context: config.context_dim,
        };
        let feat = obs_dim
            + if config.context {
                config.context_dim
            } else {
                0
            };
        let agent = Td3Agent::new(
            config.td3.clone(),
            feat,
            action_space,
            derive_seed(seed, &[stream::NETWORKS]),
        )?;
        let enc = if config.context {
            Some(Encoders::new(&config, shape, seed)?)
        } else {
            None
        };
        let buffers = (0..tasks)
            .map(|_| ContextReplay::new(shape, config.td3.buffer_size))
            .collect::<Result<Vec<_>>>()?;
        let episodes = (0..tasks).map(|_| Episode::idle(shape)).collect();
        Ok(Mql {
            nets: MqlNets {
                agent,
                enc,
                shape,
                tau: config.td3.tau as f32,
                feats: Default::default(),
            },
            config,
            seed,
            act_space: action_space.clone(),
            low,
            high,
            buffers,
            episodes,
            counters: MqlCounters::default(),
            batch: MqlBatch::default(),
            finished: Vec::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &MqlConfig {
        &self.config
    }

    /// Counters.
    pub fn counters(&self) -> MqlCounters {
        self.counters
    }

    /// The networks.
    pub fn nets(&self) -> &MqlNets {
        &self.nets
    }

    /// The per-task buffers.
    pub fn buffers(&self) -> &[ContextReplay] {
        &self.buffers
    }

    /// Stores the whole learner in `ck` under `prefix`, so that [`Mql::load`] continues
    /// bit for bit (with the environments' own saved states): the TD3 agent (networks,
    /// targets, Adam states) under `{prefix}.agent`, the encoders, their targets and Adam
    /// states under `{prefix}.enc.*`, task `k`'s buffer under `{prefix}.replay.{k}` and
    /// metadata `{prefix}.state` (config, seed, spaces, counters, episodes in progress with
    /// their histories). Every random stream derives from the seed and the counters, so there
    /// is no generator state to save.
    pub fn save(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        self.save_parts(ck, prefix, true)
    }

    /// Stores the learner without its replay buffers (a few MB instead of hundreds): what a
    /// finished run keeps to play or evaluate its policy. [`Mql::load`] reads it back with
    /// empty buffers, so it acts and evaluates exactly as the saved learner; training or
    /// adapting it again starts without the meta-training data.
    pub fn save_policy(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        self.save_parts(ck, prefix, false)
    }

    fn save_parts(&self, ck: &mut Checkpoint, prefix: &str, replay: bool) -> Result<()> {
        self.nets.agent.save(ck, &format!("{prefix}.agent"))?;
        if let Some(e) = &self.nets.enc {
            e.save(ck, prefix)?;
        }
        if replay {
            for (k, b) in self.buffers.iter().enumerate() {
                b.save(ck, &format!("{prefix}.replay.{k}"))?;
            }
        }
        ck.set_json(
            &format!("{prefix}.state"),
            &SavedMql {
                config: self.config.clone(),
                seed: self.seed,
                tasks: self.buffers.len(),
                obs_dim: self.nets.shape.obs_dim,
                low: bits32(&self.low),
                high: bits32(&self.high),
                counters: self.counters,
                episodes: self
                    .episodes
                    .iter()
                    .map(|e| SavedEpisode {
                        active: e.active,
                        obs: bits32(&e.obs),
                        history: bits32(e.history.as_slice()),
                        pos: e.pos,
                        ret: e.ret.to_bits(),
                        count: e.count,
                    })
                    .collect(),
                finished: self
                    .finished
                    .iter()
                    .map(|&(k, r)| (k, r.to_bits()))
                    .collect(),
                replay,
            },
        )
    }

    /// Rebuilds a learner saved by [`Mql::save`] for environments with these spaces (those
    /// it was built for); other spaces or shapes that do not match its config are an error
    /// naming the checkpoint.
    pub fn load(
        ck: &Checkpoint,
        prefix: &str,
        observation_space: &Space,
        action_space: &Space,
    ) -> Result<Self> {
        let st: SavedMql = ck.json(&format!("{prefix}.state"))?;
        let mut m = Mql::new(
            st.config,
            st.tasks,
            observation_space,
            action_space,
            st.seed,
        )?;
        if st.obs_dim != m.nets.shape.obs_dim
            || st.low != bits32(&m.low)
            || st.high != bits32(&m.high)
        {
            return Err(corrupt(
                ck,
                format!(
                    "MQL learner `{prefix}` was saved for other spaces ({}-D observations, \
                     actions in {:?} .. {:?})",
                    st.obs_dim,
                    from_bits32(&st.low),
                    from_bits32(&st.high)
                ),
            ));
        }
        m.nets.load_agent(ck, prefix)?;
        if let Some(e) = &mut m.nets.enc {
            e.restore(ck, prefix)?;
        }
        // A policy checkpoint (`save_policy`) has no buffers: they stay empty.
        if st.replay {
            m.load_buffers(ck, prefix)?;
        }
        m.restore_episodes(ck, prefix, &st.episodes)?;
        m.counters = st.counters;
        m.finished = st
            .finished
            .iter()
            .map(|&(k, r)| (k, f64::from_bits(r)))
            .collect();
        Ok(m)
    }

    /// Replaces the fresh buffers of a learner being loaded by the saved ones, which must
    /// have the shape and capacity its config gives.
    fn load_buffers(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        for (k, slot) in self.buffers.iter_mut().enumerate() {
            let b = ContextReplay::load(ck, &format!("{prefix}.replay.{k}"))?;
            if b.shape() != slot.shape() || b.capacity() != slot.capacity() {
                return Err(corrupt(
                    ck,
                    format!("MQL replay buffer `{prefix}.replay.{k}` does not match its config"),
                ));
            }
            *slot = b;
        }
        Ok(())
    }

    /// Restores the episodes in progress of a learner being loaded (one per task, each with
    /// its observation and history), so that training continues mid-episode.
    fn restore_episodes(
        &mut self,
        ck: &Checkpoint,
        prefix: &str,
        saved: &[SavedEpisode],
    ) -> Result<()> {
        if saved.len() != self.episodes.len() {
            return Err(corrupt(
                ck,
                format!(
                    "MQL learner `{prefix}` has {} episodes in progress for {} tasks",
                    saved.len(),
                    self.episodes.len()
                ),
            ));
        }
        for (dst, e) in self.episodes.iter_mut().zip(saved) {
            if e.obs.len() != dst.obs.len() {
                return Err(corrupt(
                    ck,
                    format!(
                        "MQL episode observation of `{prefix}` has {} values, expected {}",
                        e.obs.len(),
                        dst.obs.len()
                    ),
                ));
            }
            dst.history
                .set(&from_bits32(&e.history))
                .map_err(|err| corrupt(ck, format!("MQL episode history of `{prefix}`: {err}")))?;
            dst.active = e.active;
            dst.obs = from_bits32(&e.obs);
            dst.pos = e.pos;
            dst.ret = f64::from_bits(e.ret);
            dst.count = e.count;
        }
        Ok(())
    }

    /// The deterministic meta-trained policy (TD3-context: the actor on `[obs, context]`),
    /// to step by hand: it keeps the episode's history as [`Mql::evaluate`] does.
    pub fn policy(&self) -> Result<ContextPolicy> {
        Ok(ContextPolicy {
            history: History::new(self.nets.shape),
            nets: self.nets.try_clone()?,
        })
    }

    /// Training episodes finished since the last call: (task, return).
    pub fn drain_episodes(&mut self) -> Vec<(usize, f64)> {
        std::mem::take(&mut self.finished)
    }

    fn check_env(&self, env: &dyn Env) -> Result<()> {
        if env.observation_space().flat_dim() != self.nets.shape.obs_dim
            || env.action_space() != &self.act_space
        {
            return Err(Error::Usage(format!(
                "environment `{}` has other spaces than this MQL learner was built for",
                env.name()
            )));
        }
        Ok(())
    }

    /// Exploration action: uniform during burn-in, else the actor plus clipped Gaussian noise
    /// (`scale * exploration_noise`), as TD3.
    fn explore(
        nets: &mut MqlNets,
        cfg: &Td3Config,
        low: &[f32],
        high: &[f32],
        ep: &Episode,
        random: bool,
        rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        if random {
            return Ok(low
                .iter()
                .zip(high)
                .map(|(l, h)| l + (h - l) * unit_f64(rng) as f32)
                .collect());
        }
        let mut a = nets.act(&ep.obs, ep.history.as_slice())?;
        for (j, x) in a.iter_mut().enumerate() {
            let scale = (high[j] - low[j]) / 2.0;
            let eps: f32 = rng.sample(StandardNormal);
            *x = (*x + eps * scale * cfg.exploration_noise as f32).clamp(low[j], high[j]);
        }
        Ok(a)
    }

    /// One env step on every task's environment (`envs[k]` runs training task `k`), each
    /// followed by one TD3 update once the burn-in is over.
    pub fn step_all(&mut self, envs: &mut [Box<dyn Env>]) -> Result<()> {
        if envs.len() != self.buffers.len() {
            return Err(Error::invalid(
                "MQL environments",
                envs.len(),
                format!("one per training task ({})", self.buffers.len()),
            ));
        }
        for (k, env) in envs.iter_mut().enumerate() {
            self.check_env(env.as_ref())?;
            self.step_task(k, env.as_mut())?;
            if self.counters.global_step > self.config.td3.learning_starts {
                self.update_once()?;
            }
        }
        Ok(())
    }

    fn step_task(&mut self, k: usize, env: &mut dyn Env) -> Result<()> {
        let t = self.counters.global_step;
        let ep = &mut self.episodes[k];
        if !ep.active {
            env.reset(
                Some(derive_seed(self.seed, &[stream::RESET, k as u64, ep.count])),
                &mut ep.obs,
            )?;
            check(&ep.obs, "observation", t)?;
            ep.history.clear();
            ep.pos = 0;
            ep.ret = 0.0;
            ep.active = true;
        }
        let mut rng = rng_from(derive_seed(self.seed, &[stream::ACTION, t]));
        let random = t < self.config.td3.learning_starts;
        let action = Self::explore(
            &mut self.nets,
            &self.config.td3,
            &self.low,
            &self.high,
            &self.episodes[k],
            random,
            &mut rng,
        )?;
        let ep = &mut self.episodes[k];
        let mut next = vec![0.0; ep.obs.len()];
        let info = env.step(ActionRef::Continuous(&action), &mut next)?;
        check(&next, "observation", t)?;
        if !info.reward.is_finite() {
            return Err(Error::NonFinite {
                quantity: format!("reward of task {k}"),
                step: t,
            });
        }
        let r = info.reward as f32;
        self.buffers[k].push(&ep.obs, &action, r, &next, info.terminated, ep.pos)?;
        ep.history.push(&action, r, &ep.obs);
        ep.obs = next;
        ep.pos += 1;
        ep.ret += info.reward;
        if info.done() {
            ep.active = false;
            ep.count += 1;
            self.counters.episodes += 1;
            self.finished.push((k, ep.ret));
        }
        self.counters.global_step += 1;
        Ok(())
    }

    fn update_once(&mut self) -> Result<UpdateStats> {
        let mut rng = rng_from(derive_seed(
            self.seed,
            &[stream::UPDATE, self.counters.updates],
        ));
        self.batch.clear();
        sample_tasks(
            &self.buffers,
            &mut rng,
            self.config.td3.batch_size,
            &mut self.batch,
        );
        let st = self
            .nets
            .update(&self.batch, None, None, &mut rng, self.counters.global_step)?;
        self.counters.updates += 1;
        Ok(st)
    }

    /// Meta-trains until `steps` env steps over all tasks have been taken (rounds of one step
    /// per task; the last round may overshoot by up to `tasks - 1`).
    pub fn train_until(&mut self, envs: &mut [Box<dyn Env>], steps: u64) -> Result<()> {
        while self.counters.global_step < steps {
            self.step_all(envs)?;
        }
        Ok(())
    }

    /// Evaluates the meta-trained policy (no adaptation: "TD3-context") on `env`.
    pub fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        self.check_env(env)?;
        evaluate_nets(&mut self.nets, env, episodes, seed, max_steps)
    }

    /// MQL's adaptation to the task `env` runs (see the module docs), on a copy of the
    /// networks; the learner itself is unchanged. Streams derive from `seed`.
    pub fn adapt(&self, env: &mut dyn Env, seed: u64) -> Result<(MqlNets, AdaptStats)> {
        self.adapt_with(env, seed, &self.config.adapt)
    }

    /// [`Mql::adapt`] with another adaptation config (ablations on one meta-trained learner).
    pub fn adapt_with(
        &self,
        env: &mut dyn Env,
        seed: u64,
        cfg: &AdaptConfig,
    ) -> Result<(MqlNets, AdaptStats)> {
        self.check_env(env)?;
        cfg.validate()?;
        // 1. A copy of the networks; theta_meta, as it is now, is the anchor.
        let mut nets = self.nets.try_clone()?;
        if cfg.reset_optimizer {
            nets.reset_optimizers();
        }
        let anchor = nets.anchor();
        let step = self.counters.global_step;
        // 2. The new-task buffer.
        let new_buf = self.collect_new_task(&mut nets, env, seed, cfg.new_task_steps)?;
        let mut stats = AdaptStats {
            new_task_steps: cfg.new_task_steps,
            ess: f64::NAN,
            propensity_accuracy: f64::NAN,
            ..AdaptStats::default()
        };
        // 3. The propensity model, its weights' ESS and lambda. Before meta-training there
        // is no meta-training data to weigh (or to step on).
        let have_meta = self.buffers.iter().any(|b| !b.is_empty());
        let model = if cfg.propensity && have_meta {
            Some(self.fit_propensity(&mut nets, &new_buf, seed, cfg, &mut stats)?)
        } else {
            None
        };
        let lambda = if !cfg.proximal {
            0.0
        } else if let Some(l) = cfg.fixed_lambda {
            l
        } else {
            proximal_coefficient(stats.ess, cfg.lambda_fallback)
        };
        stats.lambda = lambda;
        let prox = cfg.proximal.then_some((&anchor, lambda));
        // 4. TD3 steps on the new-task data.
        let bs = self.config.td3.batch_size;
        let mut b = MqlBatch::default();
        for u in 0..cfg.new_task_updates {
            let mut rng = rng_from(derive_seed(
                seed,
                &[adapt_stream::NEW_TASK_UPDATE, u as u64],
            ));
            b.clear();
            new_buf.sample_into(&mut rng, bs, 0, &mut b);
            nets.update(&b, None, prox, &mut rng, step)?;
        }
        // 5. Weighted proximal steps on the meta-training buffers.
        let meta_updates = if have_meta { cfg.meta_updates } else { 0 };
        for u in 0..meta_updates {
            let mut rng = rng_from(derive_seed(seed, &[adapt_stream::META_UPDATE, u as u64]));
            b.clear();
            sample_tasks(&self.buffers, &mut rng, bs, &mut b);
            let w: Option<Vec<f32>> = model.as_ref().map(|m| {
                let f = features(&mut nets, &b);
                propensity_weights(&m.logits(&f), &cfg.weights)
                    .into_iter()
                    .map(|x| x as f32)
                    .collect()
            });
            nets.update(&b, w.as_deref(), prox, &mut rng, step)?;
        }
        stats.updates = (cfg.new_task_updates, meta_updates);
        Ok((nets, stats))
    }

    /// Adaptation's step 2: `steps` env steps on the new task with the meta-policy and
    /// TD3's exploration noise (never uniform: the point is to see how the meta-policy
    /// behaves there), into a buffer of their own. Episode `e` is reset with
    /// `[adapt_stream::RESET, e]`, step `t` explores with `[adapt_stream::EXPLORE, t]`.
    fn collect_new_task(
        &self,
        nets: &mut MqlNets,
        env: &mut dyn Env,
        seed: u64,
        steps: usize,
    ) -> Result<ContextReplay> {
        let step = self.counters.global_step;
        let mut new_buf = ContextReplay::new(nets.shape, steps)?;
        let mut ep = Episode::idle(nets.shape);
        for t in 0..steps {
            if !ep.active {
                env.reset(
                    Some(derive_seed(seed, &[adapt_stream::RESET, ep.count])),
                    &mut ep.obs,
                )?;
                ep.history.clear();
                ep.pos = 0;
                ep.active = true;
            }
            let mut rng = rng_from(derive_seed(seed, &[adapt_stream::EXPLORE, t as u64]));
            let a = Self::explore(
                nets,
                &self.config.td3,
                &self.low,
                &self.high,
                &ep,
                false,
                &mut rng,
            )?;
            let mut next = vec![0.0; ep.obs.len()];
            let info = env.step(ActionRef::Continuous(&a), &mut next)?;
            check(&next, "new-task observation", step)?;
            let r = info.reward as f32;
            new_buf.push(&ep.obs, &a, r, &next, info.terminated, ep.pos)?;
            ep.history.push(&a, r, &ep.obs);
            ep.obs = next;
            ep.pos += 1;
            if info.done() {
                ep.active = false;
                ep.count += 1;
            }
        }
        Ok(new_buf)
    }

    /// Adaptation's step 3: the propensity model on the actor's context features of
    /// `cfg.propensity_samples` meta-training rows (label +1) and as many new-task rows as
    /// there are, at most as many (label -1), all drawn from `[adapt_stream::PROPENSITY]`.
    /// Records in `stats` the ESS of the weights it gives the meta-training rows, its
    /// training accuracy and the mean weight per meta-training task.
    fn fit_propensity(
        &self,
        nets: &mut MqlNets,
        new_buf: &ContextReplay,
        seed: u64,
        cfg: &AdaptConfig,
        stats: &mut AdaptStats,
    ) -> Result<LogisticRegression> {
        let mut rng = rng_from(derive_seed(seed, &[adapt_stream::PROPENSITY]));
        let mut meta = MqlBatch::default();
        sample_tasks(&self.buffers, &mut rng, cfg.propensity_samples, &mut meta);
        let mut newb = MqlBatch::default();
        new_buf.sample_into(
            &mut rng,
            cfg.propensity_samples.min(new_buf.len()),
            0,
            &mut newb,
        );
        let fm = features(nets, &meta);
        let fnew = features(nets, &newb);
        let dim = fm.len() / meta.size.max(1);
        let mut x = fm.clone();
        x.extend_from_slice(&fnew);
        let mut y = vec![true; meta.size];
        y.extend(std::iter::repeat_n(false, newb.size));
        let m = LogisticRegression::fit(&x, dim, &y, &cfg.logistic)?;
        let w = propensity_weights(&m.logits(&fm), &cfg.weights);
        stats.ess = effective_sample_size(&w);
        stats.propensity_accuracy = m.accuracy(&x, &y);
        let mut sums = vec![(0.0, 0usize); self.buffers.len()];
        for (wi, &k) in w.iter().zip(&meta.task) {
            sums[k].0 += wi;
            sums[k].1 += 1;
        }
        stats.mean_weight_per_task = sums
            .iter()
            .map(|(s, n)| if *n > 0 { s / *n as f64 } else { f64::NAN })
            .collect();
        Ok(m)
    }

    /// Evaluates adapted networks (from [`Mql::adapt`]) on `env`.
    pub fn evaluate_adapted(
        &self,
        nets: &mut MqlNets,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        self.check_env(env)?;
        evaluate_nets(nets, env, episodes, seed, max_steps)
    }
}

/// The propensity model's features of every row: the actor's context (MQL's
/// `get_conext_feats`), or the observation for a learner without context.
fn features(nets: &mut MqlNets, b: &MqlBatch) -> Vec<f32> {
    if nets.enc.is_some() {
        nets.actor_context(&b.history)
    } else {
        b.obs.clone()
    }
}

/// An MQL actor with its episode's context, stepped by hand ([`Mql::policy`]): call
/// [`ContextPolicy::reset`] at an episode's start, [`ContextPolicy::act`] for each observation
/// and [`ContextPolicy::record`] with the step's outcome. The same actions as
/// [`Mql::evaluate`] for the same episode.
pub struct ContextPolicy {
    nets: MqlNets,
    history: History,
}

impl ContextPolicy {
    /// Starts an episode: the history is all zeros again.
    pub fn reset(&mut self) {
        self.history.clear();
    }

    /// The deterministic action for `obs` given the episode so far.
    pub fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        if obs.len() != self.nets.shape.obs_dim {
            return Err(Error::invalid(
                "observation length",
                obs.len(),
                self.nets.shape.obs_dim.to_string(),
            ));
        }
        self.nets.act(obs, self.history.as_slice())
    }

    /// Records the step just taken: `action` from observation `obs`, which earned `reward`.
    pub fn record(&mut self, action: &[f32], reward: f64, obs: &[f32]) {
        self.history.push(action, reward as f32, obs);
    }
}

/// Seeded deterministic episodes (episode `e` reset with `derive_seed(seed, [e])`, as
/// [`metarl_algos::eval::evaluate_policy`] does), the context built online from the episode's
/// own (action, reward, observation) tuples.
fn evaluate_nets(
    nets: &mut MqlNets,
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
    max_steps: usize,
) -> Result<EvalStats> {
    metarl_core::limits::in_range(
        "episodes",
        episodes as u64,
        1,
        metarl_core::limits::MAX_EPISODES,
    )?;
    let shape = nets.shape;
    let mut history = History::new(shape);
    let mut obs = vec![0.0f32; shape.obs_dim];
    let mut next = vec![0.0f32; shape.obs_dim];
    let mut returns = Vec::with_capacity(episodes);
    let (mut successes, mut lengths) = (0usize, 0usize);
    for e in 0..episodes {
        env.reset(Some(derive_seed(seed, &[e as u64])), &mut obs)?;
        history.clear();
        let (mut ret, mut success) = (0.0, false);
        for t in 0..max_steps {
            let a = nets.act(&obs, history.as_slice())?;
            let info = env.step(ActionRef::Continuous(&a), &mut next)?;
            ret += info.reward;
            success |= info.success;
            lengths += 1;
            history.push(&a, info.reward as f32, &obs);
            std::mem::swap(&mut obs, &mut next);
            if info.done() || t + 1 == max_steps {
                break;
            }
        }
        successes += usize::from(success);
        returns.push(ret);
    }
    Ok(EvalStats::from_episodes(returns, successes, lengths))
}
