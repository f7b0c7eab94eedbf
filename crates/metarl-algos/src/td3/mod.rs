//! Twin Delayed DDPG (Fujimoto et al. 2018) as CleanRL's `td3_continuous_action.py` runs it:
//! one environment, a uniform replay buffer, a deterministic tanh actor and two critics with
//! Polyak-averaged targets; clipped double-Q targets with target policy smoothing (clipped
//! Gaussian noise on the target action), an actor and target update every `policy_frequency`
//! critic updates, Gaussian exploration noise, and `learning_starts` steps of uniformly random
//! actions before the actor acts and learning starts.
//!
//! Two layers:
//! - [`Td3Agent`] (networks, targets, Adam states and the update as public functions over
//!   explicit [`Td3Batch`]es, with per-sample weights, a proximal term and input-feature
//!   gradients as options), for learners that bring their own data and features (MQL);
//! - [`Td3`], the learner on one [`Env`]: exploration, replay, one update per step.
//!
//! Truncation is not termination: a time-limited step is stored with `terminated = false`
//! and its true final observation, so the target bootstraps from it.
//!
//! Determinism: the action of step `t` (random during burn-in, noise after) comes from
//! `derive_seed(seed, [0, t])`, the minibatch and smoothing noise of update `k` from
//! `derive_seed(seed, [1, k])`, the networks from `derive_seed(seed, [2])` and the first
//! environment reset from `derive_seed(seed, [3])`. The random state of a run is therefore
//! its counters; a checkpoint holds them with the networks, targets, Adam states, the replay
//! buffer and the episode in progress, so (with the environment's own saved state) a resumed
//! run continues bit for bit.
//!
//! Non-finite observations, rewards, targets, losses, gradients or parameters stop with
//! [`Error::NonFinite`] naming the quantity and the global step.

mod agent;
pub mod bench;
mod config;
mod learner;

pub use agent::{
    ActorStats, AgentCounters, CriticStats, Proximal, Td3Agent, Td3Batch, UpdateOptions,
    UpdateStats,
};
pub use config::Td3Config;

use crate::check_finite;
use crate::eval::EvalStats;
pub use crate::offpolicy::EpisodeStats;
use crate::offpolicy::{Episode, SavedEpisode, matching_replay};
use crate::replay::{ActionKind, Batch, ReplayBuffer, Transition};
use metarl_core::rng::unit_f64;
use metarl_core::validate::Validate;
use metarl_core::vec_env::ActionBatch;
use metarl_core::{ActionRef, Env, Error, Result, Space, derive_seed, rng_from};
use metarl_nn::checkpoint::Checkpoint;
use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Random-stream coordinates under the learner's seed.
const STREAM_EXPLORE: u64 = 0;
const STREAM_UPDATE: u64 = 1;
const STREAM_INIT: u64 = 2;

/// Learner counters (stored in checkpoints).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// Environment steps taken.
    pub global_step: u64,
    /// Episodes finished (terminated or truncated).
    pub episodes: u64,
}

/// What one call of [`Td3::step`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// The episode that this step finished, if any.
    pub episode: Option<EpisodeStats>,
    /// The update made after this environment step, if any.
    pub update: Option<UpdateStats>,
}

/// The learner's own state in checkpoints (floats as bit patterns).
#[derive(Serialize, Deserialize)]
struct SavedState {
    seed: u64,
    obs_dim: usize,
    counters: Counters,
    #[serde(flatten)]
    episode: SavedEpisode,
}

/// The TD3 learner on one environment; see the [module docs](self).
pub struct Td3 {
    seed: u64,
    obs_dim: usize,
    agent: Td3Agent,
    replay: ReplayBuffer,
    counters: Counters,
    episode: Episode,
    batch: Batch,
    next_obs: Vec<f32>,
}

impl Td3 {
    /// A learner for a box observation space and a bounded box action space, its networks
    /// initialised from `derive_seed(seed, [2])`.
    pub fn new(
        config: Td3Config,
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
        let replay = ReplayBuffer::new(config.buffer_size, obs_dim, ActionKind::of(action_space))?;
        let agent = Td3Agent::new(
            config,
            obs_dim,
            action_space,
            derive_seed(seed, &[STREAM_INIT]),
        )?;
        Ok(Td3 {
            seed,
            obs_dim,
            agent,
            replay,
            counters: Counters::default(),
            episode: Episode::default(),
            batch: Batch::default(),
            next_obs: Vec::new(),
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &Td3Config {
        self.agent.config()
    }

    /// The seed every random stream derives from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// The networks, targets and optimisers.
    pub fn agent(&self) -> &Td3Agent {
        &self.agent
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// FNV-1a hash of every network's and target's parameter bits.
    pub fn fingerprint(&self) -> u64 {
        self.agent.fingerprint()
    }

    /// The deterministic action of every row of `obs` (`B x obs_dim`), `B x act_dim`.
    pub fn act_deterministic(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        check_finite(obs, "observation", self.counters.global_step)?;
        let a = self.agent.act(obs)?.to_vec();
        check_finite(&a, "action", self.counters.global_step)?;
        Ok(a)
    }

    /// The training action for one observation at the current global step: uniform in the
    /// action box during the first `learning_starts` steps, then the actor's action plus
    /// `N(0, (scale * exploration_noise)^2)` noise, clipped to the box. The draw is the step's
    /// own stream, so it does not depend on what ran before.
    pub fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        if obs.len() != self.obs_dim {
            return Err(Error::invalid(
                "observation",
                format!("{} values", obs.len()),
                format!("{} values", self.obs_dim),
            ));
        }
        let t = self.counters.global_step;
        let mut rng = rng_from(derive_seed(self.seed, &[STREAM_EXPLORE, t]));
        let (low, high) = (self.agent.action_low(), self.agent.action_high());
        if t < self.config().learning_starts {
            return Ok(low
                .iter()
                .zip(high)
                .map(|(&l, &h)| l + (h - l) * unit_f64(&mut rng) as f32)
                .collect());
        }
        let sigma = self.config().exploration_noise as f32;
        let mut a = self.act_deterministic(obs)?;
        let (low, high, scale) = (
            self.agent.action_low(),
            self.agent.action_high(),
            self.agent.action_scale(),
        );
        for (j, x) in a.iter_mut().enumerate() {
            let eps: f32 = rng.sample(StandardNormal);
            *x = (*x + eps * sigma * scale[j]).clamp(low[j], high[j]);
        }
        Ok(a)
    }

    /// Records one environment step: stores the transition and, once more than
    /// `learning_starts` steps were taken (CleanRL's `global_step > learning_starts`), makes
    /// one update on a minibatch drawn from replay. Advances the global step.
    pub fn observe(&mut self, t: &Transition<'_>) -> Result<Option<UpdateStats>> {
        let step = self.counters.global_step;
        check_finite(t.obs, "observation", step)?;
        check_finite(t.next_obs, "next observation", step)?;
        if !t.reward.is_finite() {
            return Err(Error::NonFinite {
                quantity: format!("reward (value {})", t.reward),
                step,
            });
        }
        self.replay.push(t)?;
        let stats = if step > self.config().learning_starts {
            Some(self.update()?)
        } else {
            None
        };
        self.counters.global_step += 1;
        Ok(stats)
    }

    /// One update on a minibatch drawn from replay with the stream of update `k`
    /// (`derive_seed(seed, [1, k])`, `k` the critic updates so far), which also draws the
    /// smoothing noise. Normally called by [`Td3::observe`].
    pub fn update(&mut self) -> Result<UpdateStats> {
        let k = self.agent.counters().critic_updates;
        let mut rng = rng_from(derive_seed(self.seed, &[STREAM_UPDATE, k]));
        let b = self.config().batch_size;
        self.replay.sample(&mut rng, b, &mut self.batch)?;
        let opts = UpdateOptions {
            step: self.counters.global_step,
            ..UpdateOptions::default()
        };
        self.agent
            .update(&Td3Batch::from_replay(&self.batch), &opts, &mut rng)
    }

    /// One environment step of training: resets `env` if no episode is in progress (with
    /// `derive_seed(seed, [3])` the very first time, continuing its stream afterwards), acts
    /// (see [`Td3::act`]), stores the transition and learns (see [`Td3::observe`]).
    pub fn step(&mut self, env: &mut dyn Env) -> Result<StepOutcome> {
        self.check_env(env)?;
        let (d, c) = (self.obs_dim, self.counters);
        self.episode
            .start_if_idle(env, d, self.seed, c.global_step, c.episodes)?;
        let obs = std::mem::take(&mut self.episode.obs);
        let action = self.act(&obs)?;
        let mut next = std::mem::take(&mut self.next_obs);
        next.resize(d, 0.0);
        let info = env.step(ActionRef::Continuous(&action), &mut next)?;
        let update = self.observe(&Transition {
            obs: &obs,
            action: ActionRef::Continuous(&action),
            reward: info.reward,
            next_obs: &next,
            terminated: info.terminated,
            task: None,
        });
        // The next observation becomes the current one; the old buffer is reused.
        self.episode.obs = next;
        self.next_obs = obs;
        let update = update?;
        let episode = self.episode.advance(
            &info,
            &mut self.counters.episodes,
            self.counters.global_step,
        );
        Ok(StepOutcome { episode, update })
    }

    /// Runs [`Td3::step`] `steps` times and returns the episodes finished meanwhile.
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
        let a = env.action_space();
        let ok = env.observation_space().flat_dim() == self.obs_dim
            && matches!(a, Space::Box { low, high }
                if low[..] == *self.agent.action_low() && high[..] == *self.agent.action_high());
        if ok {
            Ok(())
        } else {
            Err(Error::Usage(format!(
                "environment `{}` ({}-D observations, {a:?}) differs from the spaces this TD3 \
                 learner was built for ({}-D observations, actions in {:?} .. {:?})",
                env.name(),
                env.observation_space().flat_dim(),
                self.obs_dim,
                self.agent.action_low(),
                self.agent.action_high(),
            )))
        }
    }

    /// Runs `episodes` episodes of the deterministic actor on `env` (reset with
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
            Ok(ActionBatch::Continuous(self.act_deterministic(obs)?))
        })
    }

    /// Stores the whole learner state in `ck` under `prefix`: the agent (see
    /// [`Td3Agent::save`]) under `{prefix}`, the replay buffer under `{prefix}.replay` and
    /// metadata `{prefix}.state` (seed, counters, the episode in progress).
    pub fn save(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        self.agent.save(ck, prefix)?;
        self.replay.save(ck, &format!("{prefix}.replay"))?;
        ck.set_json(
            &format!("{prefix}.state"),
            &SavedState {
                seed: self.seed,
                obs_dim: self.obs_dim,
                counters: self.counters,
                episode: self.episode.saved(),
            },
        )
    }

    /// Rebuilds a learner saved by [`Td3::save`] for the given spaces (which must be those it
    /// was built for).
    pub fn load(
        ck: &Checkpoint,
        prefix: &str,
        observation_space: &Space,
        action_space: &Space,
    ) -> Result<Self> {
        let st: SavedState = ck.json(&format!("{prefix}.state"))?;
        let agent = Td3Agent::load(ck, prefix)?;
        let mut td3 = Td3::new(
            agent.config().clone(),
            observation_space,
            action_space,
            st.seed,
        )?;
        let corrupt = |what: String| Error::Corrupt {
            path: ck.source().to_path_buf(),
            what,
        };
        if agent.action_low() != td3.agent.action_low()
            || agent.action_high() != td3.agent.action_high()
            || st.obs_dim != td3.obs_dim
        {
            return Err(corrupt(format!(
                "TD3 learner `{prefix}` was saved for other spaces ({}-D observations, actions \
                 in {:?} .. {:?})",
                st.obs_dim,
                agent.action_low(),
                agent.action_high()
            )));
        }
        td3.replay = matching_replay(ck, prefix, &td3.replay)?;
        td3.episode = Episode::restore(&st.episode, td3.obs_dim, ck, prefix)?;
        td3.agent = agent;
        td3.counters = st.counters;
        Ok(td3)
    }
}
