//! 2-D point navigation, the task family of the MAML paper (Finn et al. 2017, section 5.3).
//!
//! A point starts at the origin; the action is a velocity, clipped to `[-0.1, 0.1]` per axis,
//! added to the position each step; the reward is minus the Euclidean distance to the goal
//! after the move; the observation is the position only, so the goal (the [`Task::Goal`]) has
//! to be inferred from rewards. Goals are drawn from `U[-0.5, 0.5]^2` ([`GoalDistribution`]).
//! As in the paper, an episode terminates when the point is within 0.01 of the goal and is
//! truncated after 100 steps. (The paper's released code tests `|dx| < 0.01 and |dy| < 0.01`,
//! a box; here it is a disc of the configured radius.)

use metarl_core::env::{check_action, state};
use metarl_core::rng::unit_f64;
use metarl_core::task::TaskDistribution;
use metarl_core::validate::{Validate, at_least, finite, non_negative, positive};
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, StepInfo, Task, TimeLimit};
use serde::{Deserialize, Serialize};

/// Settings of [`Nav2d`]; the defaults are the MAML paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Nav2dConfig {
    /// Goal used until a task is set (single-task training and quick checks).
    pub goal: [f64; 2],
    /// Largest speed per axis per step; actions are clipped to `[-max_speed, max_speed]`.
    pub max_speed: f64,
    /// Steps after which an episode is truncated (the paper's horizon).
    pub max_episode_steps: usize,
    /// Distance to the goal within which a step counts as a success.
    pub success_radius: f64,
    /// Whether reaching the goal ends the episode (terminated).
    pub terminate_at_goal: bool,
}

impl Default for Nav2dConfig {
    fn default() -> Self {
        Nav2dConfig {
            goal: [0.5, 0.5],
            max_speed: 0.1,
            max_episode_steps: 100,
            success_radius: 0.01,
            terminate_at_goal: true,
        }
    }
}

impl Validate for Nav2dConfig {
    fn validate(&self) -> Result<()> {
        finite("env.goal[0]", self.goal[0])?;
        finite("env.goal[1]", self.goal[1])?;
        positive("env.max_speed", self.max_speed)?;
        at_least("env.max_episode_steps", self.max_episode_steps as u64, 1)?;
        non_negative("env.success_radius", self.success_radius)
    }
}

/// Goals drawn uniformly from the square `[low, high]^2` (the paper: `[-0.5, 0.5]^2`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalDistribution {
    /// Lower bound of each coordinate.
    pub low: f64,
    /// Upper bound of each coordinate.
    pub high: f64,
}

impl Default for GoalDistribution {
    fn default() -> Self {
        GoalDistribution {
            low: -0.5,
            high: 0.5,
        }
    }
}

impl Validate for GoalDistribution {
    fn validate(&self) -> Result<()> {
        finite("tasks.low", self.low)?;
        finite("tasks.high", self.high)?;
        if self.low > self.high {
            return Err(Error::invalid(
                "tasks.high",
                self.high,
                format!("a number >= tasks.low ({})", self.low),
            ));
        }
        Ok(())
    }
}

impl TaskDistribution for GoalDistribution {
    fn sample(&self, rng: &mut Rng) -> Task {
        let w = self.high - self.low;
        let x = self.low + w * unit_f64(rng);
        let y = self.low + w * unit_f64(rng);
        Task::Goal {
            position: vec![x, y],
        }
    }
}

/// The MAML paper's 2-D point navigation.
#[derive(Clone, Debug)]
pub struct Nav2d {
    config: Nav2dConfig,
    obs_space: Space,
    act_space: Space,
    goal: [f64; 2],
    pos: [f64; 2],
    clock: TimeLimit,
    running: bool,
}

impl Nav2d {
    /// A navigation env with the given settings (validated).
    pub fn new(config: Nav2dConfig) -> Result<Self> {
        config.validate()?;
        let s = config.max_speed as f32;
        Ok(Nav2d {
            goal: config.goal,
            obs_space: Space::uniform_box(2, f32::NEG_INFINITY, f32::INFINITY),
            act_space: Space::uniform_box(2, -s, s),
            config,
            pos: [0.0; 2],
            clock: TimeLimit::default(),
            running: false,
        })
    }

    /// The settings.
    pub fn config(&self) -> &Nav2dConfig {
        &self.config
    }

    /// The current goal.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// The point's position.
    pub fn position(&self) -> [f64; 2] {
        self.pos
    }

    fn distance(&self) -> f64 {
        (self.pos[0] - self.goal[0]).hypot(self.pos[1] - self.goal[1])
    }
}

impl Env for Nav2d {
    fn name(&self) -> &str {
        "nav2d"
    }

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.act_space
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.config.max_episode_steps)
    }

    fn set_task(&mut self, task: &Task) -> Result<()> {
        match task {
            Task::Goal { position }
                if position.len() == 2 && position.iter().all(|v| v.is_finite()) =>
            {
                self.goal = [position[0], position[1]];
                Ok(())
            }
            Task::Default => {
                self.goal = self.config.goal;
                Ok(())
            }
            other => Err(Error::invalid(
                "task",
                other.describe(),
                "a goal with 2 finite coordinates, or the default task",
            )),
        }
    }

    fn task(&self) -> Task {
        Task::Goal {
            position: self.goal.to_vec(),
        }
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        let s = (
            state::bits(&self.goal),
            state::bits(&self.pos),
            self.clock.elapsed(),
            self.running,
        );
        state::encode("nav2d", &s)
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (goal, pos, elapsed, running): (Vec<u64>, Vec<u64>, usize, bool) =
            state::decode("nav2d", bytes)?;
        self.goal = state::from_bits("nav2d", "goal", &goal)?;
        self.pos = state::from_bits("nav2d", "pos", &pos)?;
        self.clock = TimeLimit::at(elapsed);
        self.running = running;
        Ok(())
    }

    // The start is deterministic (the origin), so the seed has nothing to choose.
    fn reset(&mut self, _seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.pos = [0.0; 2];
        self.clock.reset();
        self.running = true;
        obs[0] = 0.0;
        obs[1] = 0.0;
        Ok(())
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        check_action(&self.act_space, action)?;
        let ActionRef::Continuous(a) = action else {
            return Err(Error::InvalidAction("nav2d takes a velocity vector".into()));
        };
        if !self.running {
            return Err(Error::Usage(
                "nav2d: step called before reset or after the episode ended".into(),
            ));
        }
        let s = self.config.max_speed;
        for (p, &v) in self.pos.iter_mut().zip(a) {
            *p += f64::from(v).clamp(-s, s);
        }
        let truncated = self.clock.tick(self.config.max_episode_steps);
        obs[0] = self.pos[0] as f32;
        obs[1] = self.pos[1] as f32;
        let dist = self.distance();
        let success = dist <= self.config.success_radius;
        let terminated = success && self.config.terminate_at_goal;
        if terminated || truncated {
            self.running = false;
        }
        Ok(StepInfo {
            reward: -dist,
            terminated,
            truncated,
            success,
            unstable: false,
        })
    }
}
