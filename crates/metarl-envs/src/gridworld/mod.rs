//! Gridworlds: small discrete MDPs for exact solvers and tabular learners.
//!
//! - [`map`]: the text map format and the parsed grid;
//! - [`world`]: a grid plus parameters compiled into a tabular MDP ([`Gridworld`]);
//! - [`scenarios`]: the built-in worlds (`classic`, `cliff`, `two-rooms`, `detour`, `lagoon`,
//!   `lagoon-fixed`);
//! - [`GridworldEnv`]: the same MDP behind the [`Env`] trait, for function-approximation learners.

pub mod map;
pub mod scenarios;
pub mod world;

pub use map::{Cell, GridMap, MapFile, load_map_file, parse_map};
pub use scenarios::{SCENARIOS, Scenario, scenario};
pub use world::{ACTION_ARROWS, ACTION_NAMES, BonusMode, GridParams, Gridworld, N_ACTIONS};

use metarl_core::env::{check_action, state};
use metarl_core::rng::{Rng, rng_from, unit_f64};
use metarl_core::tabular::TabularMdp;
use metarl_core::{ActionRef, Env, Error, Result, Space, StepInfo, TimeLimit};
use serde::{Deserialize, Serialize};

/// How [`GridworldEnv`] encodes its state as an observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Encoding {
    /// A one-hot vector over states.
    OneHot,
    /// (row, col) scaled to [0, 1].
    Coords,
}

/// A gridworld behind the [`Env`] trait: discrete actions, encoded observations, episodes
/// truncated at `max_steps`, `success` when a goal is entered.
pub struct GridworldEnv {
    world: Gridworld,
    encoding: Encoding,
    obs_space: Space,
    act_space: Space,
    state: usize,
    clock: TimeLimit,
    rng: Rng,
}

impl GridworldEnv {
    /// Wraps a compiled world.
    pub fn new(world: Gridworld, encoding: Encoding) -> Self {
        let dim = match encoding {
            Encoding::OneHot => world.n_states(),
            Encoding::Coords => 2,
        };
        GridworldEnv {
            obs_space: Space::uniform_box(dim, 0.0, 1.0),
            act_space: Space::Discrete { n: N_ACTIONS },
            state: world.start(),
            world,
            encoding,
            clock: TimeLimit::default(),
            rng: rng_from(0),
        }
    }

    /// The underlying MDP.
    pub fn world(&self) -> &Gridworld {
        &self.world
    }

    /// The current state index.
    pub fn state(&self) -> usize {
        self.state
    }

    /// Writes the observation of state `s`.
    pub fn encode(&self, s: usize, obs: &mut [f32]) {
        match self.encoding {
            Encoding::OneHot => {
                obs.fill(0.0);
                obs[s] = 1.0;
            }
            Encoding::Coords => {
                let (r, c) = self.world.cell_of(s);
                obs[0] = r as f32 / (self.world.map.height.max(2) - 1) as f32;
                obs[1] = c as f32 / (self.world.map.width.max(2) - 1) as f32;
            }
        }
    }
}

impl Env for GridworldEnv {
    fn name(&self) -> &str {
        &self.world.name
    }
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        if let Some(s) = seed {
            self.rng = rng_from(s);
        }
        self.state = self.world.start();
        self.clock.reset();
        self.encode(self.state, obs);
        Ok(())
    }
    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        check_action(&self.act_space, action)?;
        let ActionRef::Discrete(a) = action else {
            return Err(Error::InvalidAction("expected a discrete action".into()));
        };
        if self.world.is_terminal(self.state) {
            return Err(Error::Usage(
                "step called after the episode terminated; call reset".into(),
            ));
        }
        let o = *self.world.sample(self.state, a, unit_f64(&mut self.rng));
        self.state = o.next as usize;
        let truncated = self.clock.tick(self.world.params.max_steps as usize);
        self.encode(self.state, obs);
        let terminated = self.world.is_terminal(self.state);
        Ok(StepInfo {
            reward: o.reward,
            terminated,
            truncated,
            success: self.world.cell_type(self.state) == Cell::Goal,
            unstable: false,
        })
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.world.params.max_steps as usize)
    }
    fn save_state(&self) -> Result<Vec<u8>> {
        state::encode(
            &self.world.name,
            &(&self.rng, self.state, self.clock.elapsed() as u64),
        )
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (rng, s, steps): (Rng, usize, u64) = state::decode(&self.world.name, bytes)?;
        if s >= self.world.n_states() {
            return Err(Error::Usage(format!(
                "gridworld `{}`: saved state {s} is not one of its {} states",
                self.world.name,
                self.world.n_states()
            )));
        }
        self.rng = rng;
        self.state = s;
        self.clock = TimeLimit::at(steps as usize);
        Ok(())
    }
}

/// Settings of the registry's `gridworld` environment (`[env] name = "gridworld"`): a
/// built-in scenario, its observation encoding and optional overrides of its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridworldConfig {
    /// One of [`SCENARIOS`].
    pub scenario: String,
    /// `one-hot` (a vector over states) or `coords` ((row, col) scaled to [0, 1]).
    pub encoding: Encoding,
    /// Probability of slipping sideways (default: the scenario's).
    pub slip: Option<f64>,
    /// Reward of every non-terminal step (default: the scenario's).
    pub living_reward: Option<f64>,
    /// Steps after which an episode is truncated (default: the scenario's).
    pub max_episode_steps: Option<u64>,
    /// Discount of the MDP, used by its exact solution (learners have their own; default:
    /// the scenario's).
    pub gamma: Option<f64>,
}

impl Default for GridworldConfig {
    fn default() -> Self {
        GridworldConfig {
            scenario: "classic".into(),
            encoding: Encoding::OneHot,
            slip: None,
            living_reward: None,
            max_episode_steps: None,
            gamma: None,
        }
    }
}

impl GridworldConfig {
    /// The compiled world (scenario and overrides validated, errors naming `env.<key>`).
    pub fn world(&self) -> Result<Gridworld> {
        if !SCENARIOS.contains(&self.scenario.as_str()) {
            return Err(Error::invalid(
                "env.scenario",
                format!("\"{}\"", self.scenario),
                SCENARIOS.join(", "),
            ));
        }
        let sc = scenario(&self.scenario)?;
        let mut p = sc.params;
        if let Some(v) = self.slip {
            p.slip = v;
        }
        if let Some(v) = self.living_reward {
            p.living_reward = v;
        }
        if let Some(v) = self.max_episode_steps {
            p.max_steps = v;
        }
        if let Some(v) = self.gamma {
            p.gamma = v;
        }
        Gridworld::new(self.scenario.clone(), sc.map, p)
    }

    /// The environment.
    pub fn build(&self) -> Result<GridworldEnv> {
        Ok(GridworldEnv::new(self.world()?, self.encoding))
    }
}

/// Draws a world for the terminal: one character per cell, plus an optional greedy policy.
pub fn show(world: &Gridworld, policy: Option<&[usize]>) -> String {
    let mut out = String::new();
    for r in 0..world.map.height {
        for c in 0..world.map.width {
            let cell = world.map.at(r, c);
            let ch = match (cell, policy, world.state_at(r, c)) {
                (Cell::Wall, _, _) => '█',
                (Cell::Empty, Some(p), Some(s)) => ACTION_ARROWS[p[s]],
                _ => cell.symbol(),
            };
            out.push(ch);
            out.push(' ');
        }
        out.pop();
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_steps_and_terminates() {
        let sc = scenario("classic").unwrap();
        let mut params = sc.params.clone();
        params.slip = 0.0;
        let world = Gridworld::new("classic", sc.map, params).unwrap();
        let mut env = GridworldEnv::new(world, Encoding::Coords);
        let mut obs = vec![0.0; 2];
        env.reset(Some(1), &mut obs).unwrap();
        assert_eq!(obs, vec![1.0, 0.0]);
        // up, up, right, right, right: reaches G at the top right.
        let mut last = StepInfo::default();
        for a in [0, 0, 1, 1, 1] {
            last = env.step(ActionRef::Discrete(a), &mut obs).unwrap();
        }
        assert!(last.terminated && last.success && last.reward == 1.0);
        assert!(env.step(ActionRef::Discrete(0), &mut obs).is_err());
        assert!(env.step(ActionRef::Discrete(7), &mut obs).is_err());
    }

    #[test]
    fn reaching_the_goal_on_the_last_allowed_step_is_terminated_and_truncated() {
        // Gymnasium's TimeLimit convention: both flags, and the episode counts as terminated.
        let sc = scenario("classic").unwrap();
        let mut params = sc.params.clone();
        params.slip = 0.0;
        params.max_steps = 5;
        let world = Gridworld::new("classic", sc.map, params).unwrap();
        let mut env = GridworldEnv::new(world, Encoding::Coords);
        let mut obs = vec![0.0; 2];
        env.reset(Some(1), &mut obs).unwrap();
        let mut flags = Vec::new();
        for a in [0, 0, 1, 1, 1] {
            let info = env.step(ActionRef::Discrete(a), &mut obs).unwrap();
            flags.push((info.terminated, info.truncated));
        }
        assert_eq!(flags.last(), Some(&(true, true)));
        assert!(flags[..4].iter().all(|&f| f == (false, false)));
    }

    #[test]
    fn state_round_trips_mid_episode() {
        let cfg = GridworldConfig {
            scenario: "cliff".into(),
            ..GridworldConfig::default()
        };
        let mut a = cfg.build().unwrap();
        let mut obs = vec![0.0; a.observation_space().flat_dim()];
        a.reset(Some(4), &mut obs).unwrap();
        for t in 0..7 {
            a.step(ActionRef::Discrete(t % 2), &mut obs).unwrap();
        }
        let saved = a.save_state().unwrap();
        let mut b = cfg.build().unwrap();
        b.load_state(&saved).unwrap();
        let (mut oa, mut ob) = (obs.clone(), obs.clone());
        for t in 0..30 {
            let (ia, ib) = match (
                a.world().is_terminal(a.state()),
                b.world().is_terminal(b.state()),
            ) {
                (false, false) => (
                    a.step(ActionRef::Discrete(t % 4), &mut oa).unwrap(),
                    b.step(ActionRef::Discrete(t % 4), &mut ob).unwrap(),
                ),
                _ => break,
            };
            assert_eq!((ia, &oa), (ib, &ob));
        }
        let other = GridworldConfig::default().build().unwrap();
        let mut other = other;
        assert!(
            other.load_state(&saved).is_err(),
            "a cliff state is not a classic state"
        );
        let bad = GridworldConfig {
            scenario: "maze".into(),
            ..GridworldConfig::default()
        };
        let e = bad.build().err().unwrap().to_string();
        assert!(
            e.contains("env.scenario") && e.contains("classic, cliff"),
            "{e}"
        );
    }

    #[test]
    fn every_scenario_compiles() {
        for name in SCENARIOS {
            let sc = scenario(name).unwrap();
            Gridworld::new(name, sc.map, sc.params).unwrap();
        }
        assert!(
            scenario("nope")
                .unwrap_err()
                .to_string()
                .contains("one of classic")
        );
    }
}
