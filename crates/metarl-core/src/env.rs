//! The environment interface, shaped like Gymnasium's: `reset` gives an observation, `step`
//! gives a reward and the `terminated` / `truncated` flags.
//!
//! The required methods write observations into caller-owned buffers so vectorised rollouts
//! never allocate per step; [`Env::reset_owned`] and [`Env::step_owned`] are the convenient
//! forms for everything else.

use crate::{Error, Result, Space, Task};

/// An action, borrowed: an index for discrete spaces, a slice for boxes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActionRef<'a> {
    /// An index into a [`Space::Discrete`].
    Discrete(usize),
    /// A point of a [`Space::Box`].
    Continuous(&'a [f32]),
}

/// What one step returned besides the observation (Gymnasium's reward, flags and `info`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// The reward for this transition.
    pub reward: f64,
    /// The MDP reached a terminal state: do not bootstrap from the next observation.
    pub terminated: bool,
    /// The episode was cut short (time limit, instability). At a time limit it may be set
    /// together with `terminated` ([`TimeLimit`]); bootstrap from the next observation only
    /// when `terminated` is not.
    pub truncated: bool,
    /// The task's success criterion holds after this step (false for tasks without one).
    pub success: bool,
    /// The simulation became numerically unstable; the episode was truncated because of it.
    pub unstable: bool,
}

impl StepInfo {
    /// Whether the episode is over for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// The one time limit every environment uses, Gymnasium's `TimeLimit` as a value the
/// environment owns: it counts the steps since reset and truncates the step that reaches the
/// limit.
///
/// As in Gymnasium, that step reports `truncated` even when it also terminated; learners
/// bootstrap only from steps that are `truncated && !terminated`, and episode statistics count
/// an episode as truncated only when it did not terminate. The limit itself is not stored here:
/// it stays in the environment's config, the one place it is set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TimeLimit {
    elapsed: usize,
}

impl TimeLimit {
    /// A clock at `elapsed` steps (as restored from a saved state).
    pub const fn at(elapsed: usize) -> Self {
        Self { elapsed }
    }

    /// Steps taken since the last reset.
    pub const fn elapsed(&self) -> usize {
        self.elapsed
    }

    /// Back to zero steps (on reset).
    pub fn reset(&mut self) {
        self.elapsed = 0;
    }

    /// Counts one step and says whether it is truncated: `max` steps have now been taken.
    pub fn tick(&mut self, max: usize) -> bool {
        self.elapsed += 1;
        self.elapsed >= max
    }
}

/// One step with an owned observation, for code that does not care about allocation.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: Vec<f32>,
    /// Reward, flags and info.
    pub info: StepInfo,
}

/// An environment: a value that holds its current [`Task`] and state. (`Any`, so code that
/// built one by name, such as the renderer, can reach its concrete type.)
pub trait Env: std::any::Any + Send {
    /// Stable name, as used on the command line (`nav2d`, `reach`, `classic`, ...).
    fn name(&self) -> &str;

    /// Legal observations; always a [`Space::Box`] (discrete worlds encode their state).
    fn observation_space(&self) -> &Space;

    /// Legal actions.
    fn action_space(&self) -> &Space;

    /// Starts an episode. `Some(seed)` reseeds the environment's own random stream, `None`
    /// continues it (Gymnasium's `reset(seed=None)`). Writes the first observation into `obs`.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()>;

    /// Advances one step and writes the next observation into `obs`. An action outside the
    /// action space's shape or with non-finite values is an [`Error::InvalidAction`].
    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo>;

    /// Switches the MDP to `task`. Environments without tasks accept only [`Task::Default`].
    fn set_task(&mut self, task: &Task) -> Result<()> {
        match task {
            Task::Default => Ok(()),
            other => Err(Error::Usage(format!(
                "environment `{}` has no tasks; got {}",
                self.name(),
                other.describe()
            ))),
        }
    }

    /// The task in force.
    fn task(&self) -> Task {
        Task::Default
    }

    /// Episode length limit enforced by the environment itself (it then reports `truncated`).
    fn max_episode_steps(&self) -> Option<usize> {
        None
    }

    /// The named terms that add up to the last step's reward (e.g. `forward`, `ctrl_cost`), for
    /// environments whose reward has parts.
    fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }

    /// The environment's mid-episode state (dynamics, random stream, counters, task) as
    /// bytes, so a run can be checkpointed and resumed exactly where it stopped. The default
    /// is an error naming the environment: an environment that cannot save its state cannot
    /// be resumed bit for bit, and saying so beats resuming it approximately.
    fn save_state(&self) -> Result<Vec<u8>> {
        Err(Error::Usage(format!(
            "environment `{}` cannot save its state (Env::save_state is not implemented), \
             so runs on it cannot be checkpointed for exact resume",
            self.name()
        )))
    }

    /// Restores a state written by [`Env::save_state`] of an environment built with the same
    /// configuration. Bytes from another environment or a damaged file are an error.
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let _ = state;
        Err(Error::Usage(format!(
            "environment `{}` cannot restore a state (Env::load_state is not implemented)",
            self.name()
        )))
    }

    /// [`Env::reset`] returning an owned observation.
    fn reset_owned(&mut self, seed: Option<u64>) -> Result<Vec<f32>> {
        let mut obs = vec![0.0; self.observation_space().flat_dim()];
        self.reset(seed, &mut obs)?;
        Ok(obs)
    }

    /// [`Env::step`] returning an owned observation.
    fn step_owned(&mut self, action: ActionRef<'_>) -> Result<Step> {
        let mut obs = vec![0.0; self.observation_space().flat_dim()];
        let info = self.step(action, &mut obs)?;
        Ok(Step { obs, info })
    }
}

/// Checks an action against a space: the right kind, the right length, finite values, an index
/// in range. Box bounds are not enforced here; each environment documents what it does with
/// out-of-range values.
pub fn check_action(space: &Space, action: ActionRef<'_>) -> Result<()> {
    match (space, action) {
        (Space::Discrete { n }, ActionRef::Discrete(a)) => {
            if a < *n {
                Ok(())
            } else {
                Err(Error::InvalidAction(format!(
                    "index {a} out of range (allowed: 0..{n})"
                )))
            }
        }
        (Space::Box { low, .. }, ActionRef::Continuous(x)) => {
            if x.len() != low.len() {
                return Err(Error::InvalidAction(format!(
                    "length {} (expected {}): {}",
                    x.len(),
                    low.len(),
                    crate::error::preview(x)
                )));
            }
            if let Some(i) = x.iter().position(|v| !v.is_finite()) {
                return Err(Error::InvalidAction(format!(
                    "component {i} is {} (actions must be finite)",
                    x[i]
                )));
            }
            Ok(())
        }
        (Space::Discrete { n }, ActionRef::Continuous(x)) => Err(Error::InvalidAction(format!(
            "expected a discrete index in 0..{n}, got a vector of length {}",
            x.len()
        ))),
        (Space::Box { low, .. }, ActionRef::Discrete(a)) => Err(Error::InvalidAction(format!(
            "expected a vector of length {}, got the discrete index {a}",
            low.len()
        ))),
    }
}

/// Helpers for [`Env::save_state`] / [`Env::load_state`] implementations.
///
/// States are JSON documents tagged with the environment's name. Floating-point values are
/// stored as their IEEE bit patterns ([`state::bits`], [`state::from_bits`]) because a
/// decimal round trip through a JSON parser is not guaranteed to give back the same bits,
/// and exact resume needs the same bits.
pub mod state {
    use crate::{Error, Result};
    use serde::Serialize;
    use serde::de::DeserializeOwned;

    #[derive(serde::Serialize, serde::Deserialize)]
    struct Tagged<T> {
        env: String,
        state: T,
    }

    /// Encodes `state` as JSON tagged with the environment `name`.
    pub fn encode<T: Serialize>(name: &str, state: &T) -> Result<Vec<u8>> {
        serde_json::to_vec(&Tagged {
            env: name.to_string(),
            state,
        })
        .map_err(|e| Error::Other(format!("cannot encode the state of `{name}`: {e}")))
    }

    /// Decodes a state written by [`encode`] for the environment `name`; a state of another
    /// environment or damaged bytes give an error naming both.
    pub fn decode<T: DeserializeOwned>(name: &str, bytes: &[u8]) -> Result<T> {
        #[derive(serde::Deserialize)]
        struct Header {
            env: String,
        }
        let header: Header = serde_json::from_slice(bytes)
            .map_err(|e| Error::Usage(format!("not a saved state of environment `{name}`: {e}")))?;
        if header.env != name {
            return Err(Error::Usage(format!(
                "saved state belongs to environment `{}`, not `{name}`",
                header.env
            )));
        }
        let t: Tagged<T> = serde_json::from_slice(bytes).map_err(|e| {
            Error::Usage(format!(
                "saved state of `{name}` does not match this version: {e}"
            ))
        })?;
        Ok(t.state)
    }

    /// Bit patterns of `xs`.
    pub fn bits(xs: &[f64]) -> Vec<u64> {
        xs.iter().map(|x| x.to_bits()).collect()
    }

    /// Values from bit patterns, checking the count.
    pub fn from_bits<const N: usize>(name: &str, what: &str, bits: &[u64]) -> Result<[f64; N]> {
        if bits.len() != N {
            return Err(Error::Usage(format!(
                "saved state of `{name}`: `{what}` has {} values, expected {N}",
                bits.len()
            )));
        }
        Ok(std::array::from_fn(|i| f64::from_bits(bits[i])))
    }

    /// Joins a wrapper's own state and its inner environment's state into one byte string
    /// (length-prefixed, so neither part needs escaping).
    pub fn pack(own: &[u8], inner: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(8 + own.len() + inner.len());
        out.extend_from_slice(&(own.len() as u64).to_le_bytes());
        out.extend_from_slice(own);
        out.extend_from_slice(inner);
        out
    }

    /// Splits what [`pack`] joined.
    pub fn unpack<'a>(name: &str, bytes: &'a [u8]) -> Result<(&'a [u8], &'a [u8])> {
        let bad = || Error::Usage(format!("saved state of wrapper `{name}` is truncated"));
        let head: [u8; 8] = bytes
            .get(..8)
            .ok_or_else(bad)?
            .try_into()
            .map_err(|_| bad())?;
        let n = usize::try_from(u64::from_le_bytes(head)).map_err(|_| bad())?;
        let end = 8usize.checked_add(n).ok_or_else(bad)?;
        let own = bytes.get(8..end).ok_or_else(bad)?;
        Ok((own, &bytes[end..]))
    }
}

/// A boxed environment is an environment, so vectorised envs and learners accept trait objects.
impl<E: Env + ?Sized> Env for Box<E> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn observation_space(&self) -> &Space {
        (**self).observation_space()
    }
    fn action_space(&self) -> &Space {
        (**self).action_space()
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        (**self).reset(seed, obs)
    }
    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        (**self).step(action, obs)
    }
    fn set_task(&mut self, task: &Task) -> Result<()> {
        (**self).set_task(task)
    }
    fn task(&self) -> Task {
        (**self).task()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        (**self).max_episode_steps()
    }
    fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        (**self).reward_terms()
    }
    fn save_state(&self) -> Result<Vec<u8>> {
        (**self).save_state()
    }
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        (**self).load_state(state)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn time_limit_truncates_the_step_that_reaches_it() {
        let mut clock = TimeLimit::default();
        let flags: Vec<bool> = (0..4).map(|_| clock.tick(3)).collect();
        assert_eq!(flags, [false, false, true, true]);
        assert_eq!(clock.elapsed(), 4);
        clock.reset();
        assert_eq!((clock.elapsed(), clock.tick(1)), (0, true));
        assert!(TimeLimit::at(2).tick(3));
    }

    use super::*;

    #[test]
    fn check_action_names_the_problem() {
        let b = Space::uniform_box(2, -1.0, 1.0);
        assert!(check_action(&b, ActionRef::Continuous(&[0.0, 0.5])).is_ok());
        let e = check_action(&b, ActionRef::Continuous(&[0.0]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("length 1 (expected 2)"), "{e}");
        let e = check_action(&b, ActionRef::Continuous(&[0.0, f32::NAN]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("component 1 is NaN"), "{e}");
        let d = Space::Discrete { n: 4 };
        let e = check_action(&d, ActionRef::Discrete(4))
            .unwrap_err()
            .to_string();
        assert!(e.contains("0..4"), "{e}");
    }
}
