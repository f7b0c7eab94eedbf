//! The one interface every `metarl train` learner implements ([`Learner`]), and the closed list
//! of them ([`Algo`]) that configs, the command line and checkpoints name.
//!
//! A learner owns everything its future depends on (parameters, optimiser moments, normaliser
//! statistics, replay, counters), so [`Learner::save`] into a checkpoint and [`Algo::load`] from
//! it continue a run bit for bit. The run layer (`metarl_lab::runs::train`) drives any learner
//! through this trait: iterate, log [`Iteration::values`] under [`Learner::columns`],
//! checkpoint, evaluate.

use crate::eval::EvalStats;
use metarl_core::vec_env::ActionBatch;
use metarl_core::vec_env::VecEnv;
use metarl_core::{Env, Error, Result, Rng, Space};
use metarl_nn::Checkpoint;
use serde::{Deserialize, Serialize};

/// The learners `metarl train` runs, by the name configs and the command line use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Proximal Policy Optimisation (CleanRL's continuous PPO) on copies of an environment.
    Ppo,
    /// Deep Q-Networks (CleanRL's `dqn.py`) on one environment with discrete actions.
    Dqn,
    /// Twin Delayed DDPG (CleanRL's `td3_continuous_action.py`) on one environment with
    /// continuous actions.
    Td3,
}

impl Algo {
    /// Every learner, in the order `--help` lists them.
    pub const ALL: [Algo; 3] = [Algo::Ppo, Algo::Dqn, Algo::Td3];

    /// The name in configs, on the command line and as the checkpoint prefix.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ppo => "ppo",
            Algo::Dqn => "dqn",
            Algo::Td3 => "td3",
        }
    }

    /// The learner called `name`; an unknown name is an error listing the known ones.
    pub fn parse(name: &str) -> Result<Algo> {
        Algo::ALL
            .into_iter()
            .find(|a| a.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
                Error::invalid(
                    "algo",
                    format!("\"{name}\""),
                    format!("one of {}", names.join(", ")),
                )
            })
    }

    /// Whether the learner steps a single environment and updates as it goes (DQN, TD3), as
    /// opposed to collecting rollouts from several copies (PPO).
    pub fn steps_one_env(self) -> bool {
        !matches!(self, Algo::Ppo)
    }

    /// Whether the learner can act in `actions` (DQN needs discrete actions, TD3 continuous
    /// ones, PPO takes both).
    pub fn fits(self, actions: &Space) -> bool {
        match self {
            Algo::Ppo => true,
            Algo::Dqn => actions.n().is_some(),
            Algo::Td3 => actions.n().is_none(),
        }
    }

    /// The learner saved in `ck` by [`Learner::save`], for environments with these spaces.
    pub fn load(self, ck: &Checkpoint, obs: &Space, act: &Space) -> Result<Box<dyn Learner>> {
        let prefix = self.name();
        Ok(match self {
            Algo::Ppo => Box::new(crate::ppo::Ppo::load(ck, prefix, obs, act)?),
            Algo::Dqn => Box::new(crate::dqn::Dqn::load(ck, prefix, obs, act)?),
            Algo::Td3 => Box::new(crate::td3::Td3::load(ck, prefix, obs, act)?),
        })
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An episode that finished during an iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FinishedEpisode {
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps.
    pub length: u64,
    /// Whether the task's success criterion held at some step.
    pub success: bool,
}

impl From<&crate::offpolicy::EpisodeStats> for FinishedEpisode {
    fn from(e: &crate::offpolicy::EpisodeStats) -> Self {
        FinishedEpisode {
            episode_return: e.ret,
            length: e.length,
            success: e.success,
        }
    }
}

/// What one iteration did: the episodes it finished and one `metrics.csv` row without its
/// first two columns (`global_step`, `iteration`), in the order of [`Learner::columns`].
#[derive(Clone, Debug)]
pub struct Iteration {
    /// Episodes that finished during the iteration.
    pub episodes: Vec<FinishedEpisode>,
    /// The row's values from column 2 on; the `charts/SPS` slot (column 6) is `NaN` for the
    /// caller to fill, since wall time is not the learner's to measure.
    pub values: Vec<f64>,
}

/// A learner that `metarl train` can run, checkpoint, resume and evaluate.
pub trait Learner: std::any::Any + Send {
    /// Which learner this is.
    fn algo(&self) -> Algo;

    /// The `metrics.csv` columns of its runs (CleanRL's names), starting with `global_step`
    /// and `iteration`, then the episode means, then its own figures; column 6 is
    /// `charts/SPS` for every learner.
    fn columns(&self) -> &'static [&'static str];

    /// One iteration: a rollout and update (PPO), or `steps` environment steps with their
    /// updates (learners that [step one env](Algo::steps_one_env), on `vec`'s first copy).
    fn iterate(&mut self, vec: &mut VecEnv, steps: u64) -> Result<Iteration>;

    /// Deterministic actions for `obs` (`rows * obs_dim`, raw observations as the env gives
    /// them; a learner that normalises applies its statistics without updating them).
    fn act(&mut self, obs: &[f32]) -> Result<ActionBatch>;

    /// Exploring actions for `obs` (as [`Learner::act`] takes them), drawn from `rng` as the
    /// learner explores in training at its current step: PPO samples its policy, DQN is
    /// epsilon-greedy at its current epsilon, TD3 adds its exploration noise to the actor
    /// (uniform in the box before `learning_starts`). Python's `predict(deterministic=False)`.
    fn act_sampled(&mut self, obs: &[f32], rng: &mut Rng) -> Result<ActionBatch>;

    /// Evaluates the deterministic policy for `episodes` episodes (episode `e` reset with
    /// `derive_seed(seed, [e])`), each cut at `max_steps`.
    fn evaluate(
        &mut self,
        env: &mut dyn Env,
        episodes: usize,
        seed: u64,
        max_steps: usize,
    ) -> Result<EvalStats>;

    /// Makes the learner's schedules span a run of `iterations` iterations (PPO's
    /// learning-rate annealing, from the update counter where it stands); learners whose
    /// schedules do not depend on the run's length keep them. What a run extended beyond its
    /// planned length calls (Python's `learn` called again).
    fn set_horizon(&mut self, iterations: u64) {
        let _ = iterations;
    }

    /// Writes the learner's whole state into `ck` under its [`Algo::name`].
    fn save(&self, ck: &mut Checkpoint) -> Result<()>;

    /// Environment steps taken so far, over all copies.
    fn steps_done(&self) -> u64;

    /// FNV-1a hash of the learner's parameter bits (equal for bit-identical learners; what run
    /// summaries print).
    fn fingerprint(&self) -> u64;
}

/// Mean of the finite values, `NaN` if there are none.
pub(crate) fn mean_of(xs: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in xs {
        s += x;
        n += 1;
    }
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// The first three values of every learner's row: mean return, length and success rate of the
/// iteration's finished episodes (`NaN` when none finished).
pub(crate) fn episode_means(eps: &[FinishedEpisode]) -> Vec<f64> {
    vec![
        mean_of(eps.iter().map(|e| e.episode_return)),
        mean_of(eps.iter().map(|e| e.length as f64)),
        mean_of(eps.iter().map(|e| f64::from(u8::from(e.success)))),
    ]
}
