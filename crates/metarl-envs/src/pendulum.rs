//! The classic pendulum swing-up, with exactly the dynamics, reward, reset distribution and
//! time limit of Gymnasium's `Pendulum-v1`.
//!
//! State `(theta, thetadot)`, theta = 0 upright. Per step with torque `u` clipped to
//! `[-2, 2]`: reward `-(norm(theta)^2 + 0.1 thetadot^2 + 0.001 u^2)` from the state before
//! the step, then `thetadot += (3g / 2l sin(theta) + 3 / (m l^2) u) dt`, clipped to `[-8, 8]`,
//! and `theta += thetadot dt` (semi-implicit Euler, g = 10, m = l = 1, dt = 0.05). Observation
//! `[cos theta, sin theta, thetadot]`. Episodes never terminate; they are truncated after 200
//! steps; stepping past the limit or before a reset is an error.

use metarl_core::env::{check_action, state};
use metarl_core::rng::unit_f64;
use metarl_core::validate::{Validate, at_least, positive};
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, StepInfo, TimeLimit, rng_from};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Maximum angular speed (rad/s).
pub const MAX_SPEED: f64 = 8.0;
/// Maximum torque; larger actions are clipped, as in Gymnasium.
pub const MAX_TORQUE: f64 = 2.0;
/// Time step (s).
pub const DT: f64 = 0.05;
/// Pole mass.
pub const MASS: f64 = 1.0;
/// Pole length.
pub const LENGTH: f64 = 1.0;

/// Settings of [`Pendulum`]; the defaults are `Pendulum-v1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PendulumConfig {
    /// Gravity (Gymnasium's `g` argument).
    pub g: f64,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: usize,
    /// Integration substeps per step, each of `dt / substeps`. 1 (the default) is exactly
    /// Gymnasium; more make a step cost more, which the throughput benchmark uses to stand in
    /// for an expensive simulator.
    pub substeps: usize,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        PendulumConfig {
            g: 10.0,
            max_episode_steps: 200,
            substeps: 1,
        }
    }
}

impl Validate for PendulumConfig {
    fn validate(&self) -> Result<()> {
        positive("env.g", self.g)?;
        at_least("env.max_episode_steps", self.max_episode_steps as u64, 1)?;
        at_least("env.substeps", self.substeps as u64, 1)?;
        if self.substeps > 1_000_000 {
            return Err(Error::invalid(
                "env.substeps",
                self.substeps,
                "1 <= substeps <= 1000000",
            ));
        }
        Ok(())
    }
}

/// Gymnasium's `Pendulum-v1`.
#[derive(Clone, Debug)]
pub struct Pendulum {
    config: PendulumConfig,
    obs_space: Space,
    act_space: Space,
    rng: Rng,
    theta: f64,
    theta_dot: f64,
    clock: TimeLimit,
    // False before the first reset and after truncation: stepping then is an error rather
    // than a silent continuation past the time limit.
    running: bool,
}

/// An angle mapped into `[-pi, pi)`, as Gymnasium's `angle_normalize` (Python's modulo is
/// Euclidean for a positive divisor).
pub fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// A pendulum with the given settings (validated). Its random stream starts from seed 0
    /// until the first seeded reset.
    pub fn new(config: PendulumConfig) -> Result<Self> {
        config.validate()?;
        let hi = MAX_SPEED as f32;
        Ok(Pendulum {
            config,
            obs_space: Space::Box {
                low: vec![-1.0, -1.0, -hi],
                high: vec![1.0, 1.0, hi],
            },
            act_space: Space::uniform_box(1, -MAX_TORQUE as f32, MAX_TORQUE as f32),
            rng: rng_from(0),
            theta: 0.0,
            theta_dot: 0.0,
            clock: TimeLimit::default(),
            running: false,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PendulumConfig {
        &self.config
    }

    /// The state `(theta, thetadot)`.
    pub fn state(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }

    /// Sets the state of the running episode (for tests and demonstrations; call after
    /// [`Env::reset`]) and writes its observation.
    pub fn set_state(&mut self, theta: f64, theta_dot: f64, obs: &mut [f32]) {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.write_obs(obs);
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.theta.cos() as f32;
        obs[1] = self.theta.sin() as f32;
        obs[2] = self.theta_dot as f32;
    }
}

impl Env for Pendulum {
    fn name(&self) -> &str {
        "pendulum"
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

    fn save_state(&self) -> Result<Vec<u8>> {
        let s = (
            &self.rng,
            self.theta.to_bits(),
            self.theta_dot.to_bits(),
            self.clock.elapsed(),
            self.running,
        );
        state::encode("pendulum", &s)
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (rng, theta, theta_dot, elapsed, running): (Rng, u64, u64, usize, bool) =
            state::decode("pendulum", bytes)?;
        self.rng = rng;
        self.theta = f64::from_bits(theta);
        self.theta_dot = f64::from_bits(theta_dot);
        self.clock = TimeLimit::at(elapsed);
        self.running = running;
        Ok(())
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        if let Some(s) = seed {
            self.rng = rng_from(s);
        }
        self.theta = -PI + 2.0 * PI * unit_f64(&mut self.rng);
        self.theta_dot = -1.0 + 2.0 * unit_f64(&mut self.rng);
        self.clock.reset();
        self.running = true;
        self.write_obs(obs);
        Ok(())
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        check_action(&self.act_space, action)?;
        let ActionRef::Continuous(a) = action else {
            return Err(Error::InvalidAction(
                "pendulum takes a torque vector".into(),
            ));
        };
        if !self.running {
            return Err(Error::Usage(
                "pendulum: step called before reset or after the episode ended".into(),
            ));
        }
        let u = f64::from(a[0]).clamp(-MAX_TORQUE, MAX_TORQUE);
        let th = angle_normalize(self.theta);
        let cost = th * th + 0.1 * (self.theta_dot * self.theta_dot) + 0.001 * (u * u);

        let g = self.config.g;
        let h = DT / self.config.substeps as f64;
        for _ in 0..self.config.substeps {
            let acc =
                3.0 * g / (2.0 * LENGTH) * self.theta.sin() + 3.0 / (MASS * LENGTH * LENGTH) * u;
            self.theta_dot = (self.theta_dot + acc * h).clamp(-MAX_SPEED, MAX_SPEED);
            self.theta += self.theta_dot * h;
        }
        let truncated = self.clock.tick(self.config.max_episode_steps);
        self.write_obs(obs);
        if truncated {
            self.running = false;
        }
        Ok(StepInfo {
            reward: -cost,
            terminated: false,
            truncated,
            success: false,
            unstable: false,
        })
    }
}
