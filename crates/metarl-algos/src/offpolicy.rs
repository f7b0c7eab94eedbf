//! What the single-environment off-policy learners ([`crate::dqn`], [`crate::td3`]) share
//! around their updates: the episode in progress (started, advanced, finished, and kept in
//! checkpoints so a resumed run continues it mid-episode), the statistics of a finished
//! episode, and the finite-value checks that stop training with a message.

use crate::check_finite;
use crate::replay::ReplayBuffer;
use metarl_core::{Env, Error, Result, StepInfo, derive_seed};

/// Stream of the first environment reset (as PPO's).
const STREAM_ENV_RESET: u64 = 3;
use metarl_nn::checkpoint::Checkpoint;
use serde::{Deserialize, Serialize};

/// A finished episode of training.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Undiscounted return.
    pub ret: f64,
    /// Steps.
    pub length: u64,
    /// Whether the task's success criterion held at some step.
    pub success: bool,
    /// The global step at which it ended.
    pub global_step: u64,
}

/// The episode in progress (part of a learner's state).
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Episode {
    pub(crate) active: bool,
    /// The current observation.
    pub(crate) obs: Vec<f32>,
    ret: f64,
    length: u64,
    success: bool,
}

impl Episode {
    /// Resets `env` into a new episode unless one is in progress: the learner's very first
    /// episode (no step and no episode yet) with `derive_seed(seed, [3])`, later ones
    /// continuing the env's own stream.
    pub(crate) fn start_if_idle(
        &mut self,
        env: &mut dyn Env,
        obs_dim: usize,
        seed: u64,
        global_step: u64,
        episodes: u64,
    ) -> Result<()> {
        if self.active {
            return Ok(());
        }
        self.obs.resize(obs_dim, 0.0);
        let first = global_step == 0 && episodes == 0;
        env.reset(
            first.then(|| derive_seed(seed, &[STREAM_ENV_RESET])),
            &mut self.obs,
        )?;
        check_finite(&self.obs, "observation", global_step)?;
        *self = Episode {
            active: true,
            obs: std::mem::take(&mut self.obs),
            ..Episode::default()
        };
        Ok(())
    }

    /// Adds a step's reward and success; when the step ended the episode, counts it in
    /// `episodes` and returns its statistics (the episode is then idle).
    pub(crate) fn advance(
        &mut self,
        info: &StepInfo,
        episodes: &mut u64,
        global_step: u64,
    ) -> Option<EpisodeStats> {
        self.ret += info.reward;
        self.length += 1;
        self.success |= info.success;
        if !info.done() {
            return None;
        }
        self.active = false;
        *episodes += 1;
        Some(EpisodeStats {
            ret: self.ret,
            length: self.length,
            success: self.success,
            global_step,
        })
    }

    /// The checkpoint form.
    pub(crate) fn saved(&self) -> SavedEpisode {
        SavedEpisode {
            episode_active: self.active,
            episode_obs: self.obs.iter().map(|x| x.to_bits()).collect(),
            episode_ret: self.ret.to_bits(),
            episode_length: self.length,
            episode_success: self.success,
        }
    }

    /// Back from [`Episode::saved`], checking the observation length of an active episode.
    pub(crate) fn restore(
        s: &SavedEpisode,
        obs_dim: usize,
        ck: &Checkpoint,
        prefix: &str,
    ) -> Result<Episode> {
        let obs: Vec<f32> = s.episode_obs.iter().map(|b| f32::from_bits(*b)).collect();
        if s.episode_active && obs.len() != obs_dim {
            return Err(Error::Corrupt {
                path: ck.source().to_path_buf(),
                what: format!(
                    "episode observation of `{prefix}` has {} values, expected {obs_dim}",
                    obs.len()
                ),
            });
        }
        Ok(Episode {
            active: s.episode_active,
            obs,
            ret: f64::from_bits(s.episode_ret),
            length: s.episode_length,
            success: s.episode_success,
        })
    }
}

/// The episode in progress as a learner's checkpoint metadata holds it (flattened into the
/// learner's own record; floats as bit patterns so the JSON round trip is exact).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct SavedEpisode {
    episode_active: bool,
    episode_obs: Vec<u32>,
    episode_ret: u64,
    episode_length: u64,
    episode_success: bool,
}

/// A replay buffer read from a checkpoint, accepted only if it has the shape of `fresh` (the
/// buffer the learner's config builds).
pub(crate) fn matching_replay(
    ck: &Checkpoint,
    prefix: &str,
    fresh: &ReplayBuffer,
) -> Result<ReplayBuffer> {
    let replay = ReplayBuffer::load(ck, &format!("{prefix}.replay"))?;
    if replay.capacity() != fresh.capacity()
        || replay.obs_dim() != fresh.obs_dim()
        || replay.action_kind() != fresh.action_kind()
    {
        return Err(Error::Corrupt {
            path: ck.source().to_path_buf(),
            what: format!("replay buffer of `{prefix}` does not match its config"),
        });
    }
    Ok(replay)
}

/// `steps` environment steps of a single-environment learner as one `metarl train` iteration:
/// `step` takes one and says which episode it finished and which update it made, if any;
/// returns the finished episodes and the updates, in order.
pub(crate) fn collect_steps<U>(
    steps: u64,
    mut step: impl FnMut() -> Result<(Option<EpisodeStats>, Option<U>)>,
) -> Result<(Vec<EpisodeStats>, Vec<U>)> {
    let (mut episodes, mut updates) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let (episode, update) = step()?;
        episodes.extend(episode);
        updates.extend(update);
    }
    Ok((episodes, updates))
}
