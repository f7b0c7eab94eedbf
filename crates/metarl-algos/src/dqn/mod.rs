//! Deep Q-Networks (Mnih et al. 2015) as CleanRL's `dqn.py` runs them: one environment, a
//! uniform replay buffer, an online and a target Q-network, epsilon-greedy exploration with a
//! linear decay, a gradient step every `train_frequency` steps once `learning_starts` steps
//! have been collected, and a target update every `target_network_frequency` steps (a copy
//! for `tau = 1`, Polyak averaging otherwise). Optional Double DQN and Huber or squared TD
//! loss.
//!
//! Truncation is not termination: a time-limited step is stored with `terminated = false`
//! and its true final observation, so the target bootstraps from it.
//!
//! Determinism: the exploration draw of step `t` comes from `derive_seed(seed, [0, t])`, the
//! minibatch of update `k` from `derive_seed(seed, [1, k])`, the network initialisation from
//! `derive_seed(seed, [2])` and the first environment reset from `derive_seed(seed, [3])`.
//! A checkpoint holds the counters, the networks, Adam, the replay buffer and the episode in
//! progress, so (together with the environment's own saved state) a resumed run continues
//! bit for bit.
//!
//! Non-finite observations, rewards, Q-values, losses, gradients or parameters stop with
//! [`Error::NonFinite`] naming the quantity and the global step; nothing is applied from the
//! step that produced them.

mod config;
mod learner;

pub use config::{DqnConfig, TdLoss};

use crate::eval::EvalStats;
pub use crate::offpolicy::EpisodeStats;
use crate::offpolicy::{Episode, SavedEpisode, matching_replay};
use crate::{check_finite, non_finite};

use crate::replay::{ActionKind, Batch, ReplayBuffer, Transition};
use metarl_core::rng::{below, unit_f64};
use metarl_core::validate::Validate;
use metarl_core::vec_env::ActionBatch;
use metarl_core::{ActionRef, Env, Error, Result, Space, derive_seed, rng_from};
use metarl_nn::checkpoint::Checkpoint;
use metarl_nn::optim::{Adam, AdamConfig, clip_grad_norm, global_norm};
use metarl_nn::{Activation, Mlp, MlpWorkspace, params};
use serde::{Deserialize, Serialize};

/// Random-stream coordinates under the learner's seed.
const STREAM_EXPLORE: u64 = 0;
const STREAM_SAMPLE: u64 = 1;
const STREAM_INIT: u64 = 2;

/// Learner counters (stored in checkpoints).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Environment steps taken.
    pub global_step: u64,
    /// Gradient steps taken.
    pub updates: u64,
    /// Target-network updates made.
    pub target_updates: u64,
    /// Episodes finished (terminated or truncated).
    pub episodes: u64,
}

/// Statistics of one gradient step, named as CleanRL logs them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// `losses/td_loss`: the mean TD loss of the minibatch.
    pub td_loss: f64,
    /// `losses/q_values`: mean Q(s, a) of the minibatch's actions.
    pub q_values: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
}

/// What one call of [`Dqn::step`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// The episode that this step finished, if any.
    pub episode: Option<EpisodeStats>,
    /// The gradient step taken after this environment step, if any.
    pub update: Option<UpdateStats>,
    /// Epsilon used for this step's action.
    pub epsilon: f64,
}

/// Scratch buffers (not part of the learner's state).
#[derive(Default)]
struct Scratch {
    ws_online: MlpWorkspace,
    ws_target: MlpWorkspace,
    ws_next: MlpWorkspace,
    ws_act: MlpWorkspace,
    batch: Batch,
    targets: Vec<f32>,
    next_actions: Vec<usize>,
    dout: Vec<f32>,
    grad: Vec<f32>,
    next_obs: Vec<f32>,
}

/// The non-tensor part of the learner's state, as stored in checkpoints (floats as bit
/// patterns so the JSON round trip is exact).
#[derive(Serialize, Deserialize)]
struct SavedState {
    config: DqnConfig,
    seed: u64,
    counters: Counters,
    #[serde(flatten)]
    episode: SavedEpisode,
}

/// Index of the largest value, the lowest index among ties (as the exact solvers break them).
fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = i;
        }
    }
    best
}

/// The learning rate at global step `step`: linear from `learning_rate` to 0 at
/// `total_timesteps` with [`DqnConfig::anneal_lr`], else constant.
fn learning_rate_at(config: &DqnConfig, step: u64) -> f64 {
    if config.anneal_lr {
        let frac = 1.0 - step as f64 / config.total_timesteps as f64;
        config.learning_rate * frac.max(0.0)
    } else {
        config.learning_rate
    }
}

/// The DQN learner: Q-network shape, online and target parameters, Adam, replay, counters.
pub struct Dqn {
    config: DqnConfig,
    seed: u64,
    obs_dim: usize,
    n_actions: usize,
    net: Mlp,
    online: Vec<f32>,
    target: Vec<f32>,
    adam: Adam,
    replay: ReplayBuffer,
    counters: Counters,
    episode: Episode,
    scratch: Scratch,
}

impl Dqn {
    /// A learner for a box observation space and a discrete action space, the Q-network
    /// initialised as PyTorch initialises `nn.Linear` (what CleanRL's DQN uses) from `seed`,
    /// and the target network a copy of it.
    pub fn new(
        config: DqnConfig,
        observation_space: &Space,
        action_space: &Space,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        let obs_dim = observation_space.flat_dim();
        if obs_dim == 0 || observation_space.n().is_some() {
            return Err(Error::invalid(
                "observation space",
                format!("{observation_space:?}"),
                "a box with at least one dimension",
            ));
        }
        let n_actions = match action_space {
            Space::Discrete { n } if *n > 0 => *n,
            other => {
                return Err(Error::invalid(
                    "action space",
                    format!("{other:?}"),
                    "a discrete space (DQN needs one Q-value per action; use TD3 for boxes)",
                ));
            }
        };
        let act: Activation = config.activation.parse()?;
        let mut widths = vec![obs_dim];
        widths.extend_from_slice(&config.hidden);
        widths.push(n_actions);
        let net = Mlp::new(&widths, act)?;
        let mut online = net.zeros();
        net.init_fan_in_uniform(
            &mut online,
            &mut rng_from(derive_seed(seed, &[STREAM_INIT])),
        );
        let target = online.clone();
        let adam = Adam::new(
            online.len(),
            AdamConfig {
                lr: config.learning_rate as f32,
                eps: config.adam_eps as f32,
                ..AdamConfig::default()
            },
        );
        let replay =
            ReplayBuffer::new(config.buffer_size, obs_dim, ActionKind::Discrete(n_actions))?;
        Ok(Dqn {
            config,
            seed,
            obs_dim,
            n_actions,
            net,
            online,
            target,
            adam,
            replay,
            counters: Counters::default(),
            episode: Episode::default(),
            scratch: Scratch::default(),
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// The seed every random stream derives from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The Q-network's shape.
    pub fn network(&self) -> &Mlp {
        &self.net
    }

    /// Online Q-network parameters.
    pub fn params(&self) -> &[f32] {
        &self.online
    }

    /// Target Q-network parameters.
    pub fn target_params(&self) -> &[f32] {
        &self.target
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The parameter fingerprint ([`metarl_nn::params::fingerprint`]) of the online then the
    /// target network.
    pub fn fingerprint(&self) -> u64 {
        metarl_nn::params::fingerprint(&[&self.online, &self.target])
    }

    /// Epsilon at global step `t`: linear from `start_e` to `end_e` over
    /// `exploration_fraction * total_timesteps` steps, `end_e` after (CleanRL's
    /// `linear_schedule`).
    pub fn epsilon_at(&self, t: u64) -> f64 {
        let c = &self.config;
        let duration = c.exploration_fraction * c.total_timesteps as f64;
        if duration <= 0.0 {
            return c.end_e;
        }
        let slope = (c.end_e - c.start_e) / duration;
        (c.start_e + slope * t as f64).max(c.end_e.min(c.start_e))
    }

    /// Epsilon for the next step.
    pub fn epsilon(&self) -> f64 {
        self.epsilon_at(self.counters.global_step)
    }

    fn check_obs_len(&self, obs: &[f32]) -> Result<usize> {
        let d = self.obs_dim;
        if obs.is_empty() || !obs.len().is_multiple_of(d) {
            return Err(Error::invalid(
                "observations",
                format!("{} values", obs.len()),
                format!("a positive multiple of {d}"),
            ));
        }
        Ok(obs.len() / d)
    }

    /// Q-values of the online network for `obs` (`rows * obs_dim`), `rows * n_actions`.
    pub fn q_values(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        self.check_obs_len(obs)?;
        let step = self.counters.global_step;
        check_finite(obs, "observation", step)?;
        let q = self
            .net
            .forward(&self.online, obs, &mut self.scratch.ws_act)
            .to_vec();
        check_finite(&q, "Q-value", step)?;
        Ok(q)
    }

    /// The greedy action of every row of `obs` (lowest index among ties).
    pub fn greedy_actions(&mut self, obs: &[f32]) -> Result<Vec<usize>> {
        let q = self.q_values(obs)?;
        Ok(q.chunks_exact(self.n_actions).map(argmax).collect())
    }

    /// The epsilon-greedy action for one observation at the current global step (the
    /// exploration draw is the step's own stream, so it does not depend on what ran before).
    pub fn act(&mut self, obs: &[f32]) -> Result<usize> {
        if obs.len() != self.obs_dim {
            return Err(Error::invalid(
                "observation",
                format!("{} values", obs.len()),
                format!("{} values", self.obs_dim),
            ));
        }
        let t = self.counters.global_step;
        let mut rng = rng_from(derive_seed(self.seed, &[STREAM_EXPLORE, t]));
        if unit_f64(&mut rng) < self.epsilon_at(t) {
            Ok(below(&mut rng, self.n_actions))
        } else {
            Ok(self.greedy_actions(obs)?[0])
        }
    }

    /// Records one environment step: stores the transition, then, as CleanRL does once more
    /// than `learning_starts` steps were taken, a gradient step every `train_frequency` steps
    /// and a target update every `target_network_frequency` steps. Advances the global step.
    pub fn observe(&mut self, t: &Transition<'_>) -> Result<Option<UpdateStats>> {
        let step = self.counters.global_step;
        check_finite(t.obs, "observation", step)?;
        check_finite(t.next_obs, "next observation", step)?;
        if !t.reward.is_finite() {
            return Err(non_finite(format!("reward (value {})", t.reward), step));
        }
        self.replay.push(t)?;
        let c = &self.config;
        let mut stats = None;
        if step > c.learning_starts {
            if step.is_multiple_of(c.train_frequency) {
                stats = Some(self.update()?);
            }
            if step.is_multiple_of(self.config.target_network_frequency) {
                self.update_target();
            }
        }
        self.counters.global_step += 1;
        Ok(stats)
    }

    /// `target += tau * (online - target)` (a copy for `tau = 1`).
    pub fn update_target(&mut self) {
        if self.config.tau >= 1.0 {
            self.target.copy_from_slice(&self.online);
        } else {
            params::lerp(&mut self.target, &self.online, self.config.tau as f32);
        }
        self.counters.target_updates += 1;
    }

    /// One gradient step on a minibatch drawn from replay (normally called by
    /// [`Dqn::observe`]).
    pub fn update(&mut self) -> Result<UpdateStats> {
        let step = self.counters.global_step;
        let mut rng = rng_from(derive_seed(
            self.seed,
            &[STREAM_SAMPLE, self.counters.updates],
        ));
        let b = self.config.batch_size;
        self.replay.sample(&mut rng, b, &mut self.scratch.batch)?;
        self.td_targets(step)?;
        let (td_loss, q_sum) = self.td_loss();
        if !td_loss.is_finite() {
            return Err(non_finite("TD loss", step));
        }
        let grad_norm = self.gradient_step(step)?;
        self.counters.updates += 1;
        Ok(UpdateStats {
            td_loss,
            q_values: q_sum / b as f64,
            grad_norm: f64::from(grad_norm),
        })
    }

    /// The TD targets `y = r + gamma * (1 - terminated) * Q_target(s', a*)` of the sampled
    /// batch into `s.targets`, with `a*` the target network's own argmax (DQN) or the online
    /// network's (Double DQN).
    fn td_targets(&mut self, step: u64) -> Result<()> {
        let b = self.config.batch_size;
        let na = self.n_actions;
        let Dqn {
            config,
            net,
            online,
            target,
            scratch: s,
            ..
        } = self;
        let gamma = config.gamma as f32;
        s.next_actions.resize(b, 0);
        if config.double_q {
            let qn = net.forward(online, &s.batch.next_obs, &mut s.ws_next);
            for (a, row) in s.next_actions.iter_mut().zip(qn.chunks_exact(na)) {
                *a = argmax(row);
            }
        }
        let qt = net.forward(target, &s.batch.next_obs, &mut s.ws_target);
        check_finite(qt, "target Q-value", step)?;
        s.targets.resize(b, 0.0);
        for i in 0..b {
            let row = &qt[i * na..(i + 1) * na];
            let next = if config.double_q {
                row[s.next_actions[i]]
            } else {
                row[argmax(row)]
            };
            s.targets[i] = s.batch.rewards[i] + gamma * (1.0 - s.batch.terminated[i]) * next;
        }
        Ok(())
    }

    /// The batch's mean TD loss (Huber or squared) of the taken actions' Q-values against
    /// `s.targets`, and the sum of those Q-values; `dL/dQ` into `s.dout` (zero for the actions
    /// not taken). The forward pass stays in the online workspace for
    /// [`Dqn::gradient_step`].
    fn td_loss(&mut self) -> (f64, f64) {
        let b = self.config.batch_size;
        let na = self.n_actions;
        let Dqn {
            config,
            net,
            online,
            scratch: s,
            ..
        } = self;
        let q = net.forward(online, &s.batch.obs, &mut s.ws_online);
        s.dout.clear();
        s.dout.resize(b * na, 0.0);
        let (mut loss, mut q_sum) = (0.0f64, 0.0f64);
        let inv = 1.0 / b as f32;
        let delta = config.huber_delta as f32;
        for i in 0..b {
            let a = s.batch.actions[i];
            let qa = q[i * na + a];
            let td = qa - s.targets[i];
            q_sum += f64::from(qa);
            let (l, g) = match config.loss {
                TdLoss::Huber if td.abs() <= delta => (0.5 * td * td, td),
                TdLoss::Huber => (delta * (td.abs() - 0.5 * delta), delta * td.signum()),
                TdLoss::Mse => (td * td, 2.0 * td),
            };
            loss += f64::from(l);
            s.dout[i * na + a] = g * inv;
        }
        (loss / b as f64, q_sum)
    }

    /// Carries `s.dout` back through the online network, clips the gradient's global norm
    /// (when `max_grad_norm > 0`) and takes the Adam step at the step's learning rate.
    /// Returns the norm before clipping.
    fn gradient_step(&mut self, step: u64) -> Result<f32> {
        let Dqn {
            config,
            net,
            online,
            adam,
            scratch: s,
            ..
        } = self;
        s.grad.clear();
        s.grad.resize(online.len(), 0.0);
        net.backward(online, &mut s.ws_online, &s.dout, &mut s.grad, None);
        let grad_norm = if config.max_grad_norm > 0.0 {
            clip_grad_norm(&mut [&mut s.grad], config.max_grad_norm as f32)
        } else {
            global_norm(&[&s.grad])
        };
        if !grad_norm.is_finite() {
            return Err(non_finite("gradient norm", step));
        }
        // A finite gradient can still overflow the parameters; checking after the step
        // catches that before the target network or replay ever see them.
        adam.step_lr(online, &s.grad, learning_rate_at(config, step) as f32);
        if let Some(i) = online.iter().position(|x| !x.is_finite()) {
            return Err(non_finite(format!("Q-network parameter {i}"), step));
        }
        Ok(grad_norm)
    }

    /// One environment step of training: resets `env` if no episode is in progress (with
    /// `derive_seed(seed, [3])` the very first time, continuing its stream afterwards), acts
    /// epsilon-greedily, stores the transition and learns (see [`Dqn::observe`]).
    pub fn step(&mut self, env: &mut dyn Env) -> Result<StepOutcome> {
        self.check_env(env)?;
        let (d, c) = (self.obs_dim, self.counters);
        self.episode
            .start_if_idle(env, d, self.seed, c.global_step, c.episodes)?;
        let epsilon = self.epsilon();
        let obs = std::mem::take(&mut self.episode.obs);
        let a = self.act(&obs)?;
        let mut next = std::mem::take(&mut self.scratch.next_obs);
        next.resize(d, 0.0);
        let info = env.step(ActionRef::Discrete(a), &mut next)?;
        let update = self.observe(&Transition {
            obs: &obs,
            action: ActionRef::Discrete(a),
            reward: info.reward,
            next_obs: &next,
            terminated: info.terminated,
            task: None,
        });
        // The next observation becomes the current one; the old buffer is reused.
        self.episode.obs = next;
        self.scratch.next_obs = obs;
        let update = update?;
        let episode = self.episode.advance(
            &info,
            &mut self.counters.episodes,
            self.counters.global_step,
        );
        Ok(StepOutcome {
            episode,
            update,
            epsilon,
        })
    }

    /// Runs [`Dqn::step`] `steps` times and returns the episodes finished meanwhile.
    pub fn train(&mut self, env: &mut dyn Env, steps: u64) -> Result<Vec<EpisodeStats>> {
        let mut episodes = Vec::new();
        for _ in 0..steps {
            if let Some(e) = self.step(env)?.episode {
                episodes.push(e);
            }
        }
        Ok(episodes)
    }

    fn check_env(&self, env: &dyn Env) -> Result<()> {
        let ok = env.observation_space().flat_dim() == self.obs_dim
            && env.action_space().n() == Some(self.n_actions);
        if ok {
            Ok(())
        } else {
            Err(Error::Usage(format!(
                "environment `{}` ({}-D observations, {:?}) differs from the spaces this DQN \
                 learner was built for ({}-D observations, {} actions)",
                env.name(),
                env.observation_space().flat_dim(),
                env.action_space(),
                self.obs_dim,
                self.n_actions
            )))
        }
    }

    /// Runs `episodes` episodes of the greedy policy on `env` (reset with
    /// `derive_seed(seed, [episode])`), at most `max_steps` steps each.
    pub fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats> {
        self.check_env(env)?;
        crate::eval::evaluate_policy(env, episodes, seed, max_steps, |obs| {
            Ok(ActionBatch::Discrete(self.greedy_actions(obs)?))
        })
    }

    /// Stores the whole learner state in `ck` under `prefix`: tensors `{prefix}.online`,
    /// `{prefix}.target`, `{prefix}.adam.*`, the replay buffer under `{prefix}.replay`, and
    /// metadata `{prefix}.state` (config, seed, counters, the episode in progress).
    pub fn save(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        ck.insert_vector(&format!("{prefix}.online"), &self.online)?;
        ck.insert_vector(&format!("{prefix}.target"), &self.target)?;
        ck.insert_adam(&format!("{prefix}.adam"), &self.adam)?;
        self.replay.save(ck, &format!("{prefix}.replay"))?;
        let st = SavedState {
            config: self.config.clone(),
            seed: self.seed,
            counters: self.counters,
            episode: self.episode.saved(),
        };
        ck.set_json(&format!("{prefix}.state"), &st)
    }

    /// Rebuilds a learner saved by [`Dqn::save`] for the given spaces.
    pub fn load(
        ck: &Checkpoint,
        prefix: &str,
        observation_space: &Space,
        action_space: &Space,
    ) -> Result<Self> {
        let st: SavedState = ck.json(&format!("{prefix}.state"))?;
        let mut dqn = Dqn::new(st.config, observation_space, action_space, st.seed)?;
        ck.read_vector(&format!("{prefix}.online"), &mut dqn.online)?;
        ck.read_vector(&format!("{prefix}.target"), &mut dqn.target)?;
        ck.restore_adam(&format!("{prefix}.adam"), &mut dqn.adam)?;
        dqn.replay = matching_replay(ck, prefix, &dqn.replay)?;
        dqn.counters = st.counters;
        dqn.episode = Episode::restore(&st.episode, dqn.obs_dim, ck, prefix)?;
        Ok(dqn)
    }
}
