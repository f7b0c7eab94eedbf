//! Evaluation of a fixed policy, shared by every learner: seeded episodes, undiscounted
//! returns, success and length statistics.

use metarl_core::vec_env::ActionBatch;
use metarl_core::{ActionRef, Env, Result, derive_seed};
use serde::{Deserialize, Serialize};

/// Results of evaluating a fixed policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    /// Episodes run.
    pub episodes: usize,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Standard deviation of the returns.
    pub std_return: f64,
    /// Fraction of episodes in which the task's success criterion held at some step.
    pub success_rate: f64,
    /// Mean episode length.
    pub mean_length: f64,
    /// Every episode's return, in order.
    pub returns: Vec<f64>,
}

impl EvalStats {
    /// The statistics of finished episodes: their returns in order, how many succeeded and
    /// their total length in steps (`returns` must not be empty).
    pub fn from_episodes(returns: Vec<f64>, successes: usize, total_length: usize) -> Self {
        let episodes = returns.len();
        assert!(episodes > 0, "statistics of no episodes");
        let k = episodes as f64;
        let mean = returns.iter().sum::<f64>() / k;
        let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / k;
        EvalStats {
            episodes,
            mean_return: mean,
            std_return: var.sqrt(),
            success_rate: successes as f64 / k,
            mean_length: total_length as f64 / k,
            returns,
        }
    }
}

/// Runs `episodes` episodes on `env` (episode e reset with `derive_seed(seed, [e])`), at most
/// `max_steps` steps each, taking the first row of whatever `act` returns for an observation.
pub fn evaluate_policy(
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
    max_steps: usize,
    mut act: impl FnMut(&[f32]) -> Result<ActionBatch>,
) -> Result<EvalStats> {
    metarl_core::limits::in_range(
        "episodes",
        episodes as u64,
        1,
        metarl_core::limits::MAX_EPISODES,
    )?;
    let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
    let mut returns = Vec::with_capacity(episodes);
    let (mut successes, mut lengths) = (0usize, 0usize);
    for e in 0..episodes {
        env.reset(Some(derive_seed(seed, &[e as u64])), &mut obs)?;
        let (mut ret, mut success) = (0.0, false);
        for t in 0..max_steps {
            let info = match act(&obs)? {
                ActionBatch::Continuous(a) => env.step(ActionRef::Continuous(&a), &mut obs)?,
                ActionBatch::Discrete(a) => env.step(ActionRef::Discrete(a[0]), &mut obs)?,
            };
            ret += info.reward;
            success |= info.success;
            lengths += 1;
            if info.done() || t + 1 == max_steps {
                break;
            }
        }
        successes += usize::from(success);
        returns.push(ret);
    }
    Ok(EvalStats::from_episodes(returns, successes, lengths))
}
