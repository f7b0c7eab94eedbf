//! The cart-pole balancing task with exactly the dynamics, reward, reset distribution and
//! limits of Gymnasium's `CartPole-v1`.
//!
//! State `(x, x_dot, theta, theta_dot)`; action 0 pushes the cart left, 1 right, with a force
//! of 10 N, integrated with explicit Euler over tau = 0.02 s. Reward 1 for every step, the
//! terminating one included. The episode terminates when |x| > 2.4 or |theta| > 12 degrees
//! and is truncated after 500 steps. Reset draws every state variable from U[-0.05, 0.05].
//! Stepping before a reset or after the episode ended is an error (Gymnasium only warns).

use metarl_core::env::{check_action, state};
use metarl_core::rng::unit_f64;
use metarl_core::validate::{Validate, at_least};
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, StepInfo, TimeLimit, rng_from};
use serde::{Deserialize, Serialize};

/// Gravity (m/s^2).
pub const GRAVITY: f64 = 9.8;
/// Cart mass (kg).
pub const MASS_CART: f64 = 1.0;
/// Pole mass (kg).
pub const MASS_POLE: f64 = 0.1;
/// Half the pole's length (m), as Gymnasium's `length`.
pub const HALF_LENGTH: f64 = 0.5;
/// Magnitude of the push (N).
pub const FORCE: f64 = 10.0;
/// Time step (s).
pub const TAU: f64 = 0.02;
/// Pole angle beyond which the episode terminates: 12 degrees, in radians.
pub const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
/// Cart position beyond which the episode terminates (m).
pub const X_THRESHOLD: f64 = 2.4;

/// Settings of [`CartPole`]; the defaults are `CartPole-v1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartPoleConfig {
    /// Steps after which an episode is truncated (500 for v1, 200 for v0).
    pub max_episode_steps: usize,
}

impl Default for CartPoleConfig {
    fn default() -> Self {
        CartPoleConfig {
            max_episode_steps: 500,
        }
    }
}

impl Validate for CartPoleConfig {
    fn validate(&self) -> Result<()> {
        at_least("env.max_episode_steps", self.max_episode_steps as u64, 1)
    }
}

/// Gymnasium's `CartPole-v1`.
#[derive(Clone, Debug)]
pub struct CartPole {
    config: CartPoleConfig,
    obs_space: Space,
    act_space: Space,
    rng: Rng,
    state: [f64; 4],
    clock: TimeLimit,
    running: bool,
}

impl CartPole {
    /// A cart-pole with the given settings (validated). Its random stream starts from seed 0
    /// until the first seeded reset.
    pub fn new(config: CartPoleConfig) -> Result<Self> {
        config.validate()?;
        // Gymnasium's bounds: twice the termination thresholds, velocities unbounded.
        let high = [
            (X_THRESHOLD * 2.0) as f32,
            f32::INFINITY,
            (THETA_THRESHOLD * 2.0) as f32,
            f32::INFINITY,
        ];
        Ok(CartPole {
            config,
            obs_space: Space::Box {
                low: high.iter().map(|h| -h).collect(),
                high: high.to_vec(),
            },
            act_space: Space::Discrete { n: 2 },
            rng: rng_from(0),
            state: [0.0; 4],
            clock: TimeLimit::default(),
            running: false,
        })
    }

    /// The settings.
    pub fn config(&self) -> &CartPoleConfig {
        &self.config
    }

    /// The state `(x, x_dot, theta, theta_dot)`.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Sets the state of the running episode (for tests and demonstrations; call after
    /// [`Env::reset`]) and writes its observation.
    pub fn set_state(&mut self, state: [f64; 4], obs: &mut [f32]) {
        self.state = state;
        self.write_obs(obs);
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for (o, s) in obs.iter_mut().zip(&self.state) {
            *o = *s as f32;
        }
    }
}

impl Env for CartPole {
    fn name(&self) -> &str {
        "cartpole"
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
            state::bits(&self.state),
            self.clock.elapsed(),
            self.running,
        );
        state::encode("cartpole", &s)
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (rng, st, elapsed, running): (Rng, Vec<u64>, usize, bool) =
            state::decode("cartpole", bytes)?;
        self.state = state::from_bits("cartpole", "state", &st)?;
        self.rng = rng;
        self.clock = TimeLimit::at(elapsed);
        self.running = running;
        Ok(())
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        if let Some(s) = seed {
            self.rng = rng_from(s);
        }
        for s in &mut self.state {
            *s = -0.05 + 0.1 * unit_f64(&mut self.rng);
        }
        self.clock.reset();
        self.running = true;
        self.write_obs(obs);
        Ok(())
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        check_action(&self.act_space, action)?;
        let ActionRef::Discrete(a) = action else {
            return Err(Error::InvalidAction(
                "cartpole takes a discrete action".into(),
            ));
        };
        if !self.running {
            return Err(Error::Usage(
                "cartpole: step called before reset or after the episode ended".into(),
            ));
        }
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if a == 1 { FORCE } else { -FORCE };
        let (sin, cos) = theta.sin_cos();
        let total_mass = MASS_POLE + MASS_CART;
        let pole_mass_length = MASS_POLE * HALF_LENGTH;
        // Grouped as Gymnasium groups them, so results agree to the last bit.
        let temp = (force + pole_mass_length * (theta_dot * theta_dot) * sin) / total_mass;
        let theta_acc = (GRAVITY * sin - cos * temp)
            / (HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * (cos * cos) / total_mass));
        let x_acc = temp - pole_mass_length * theta_acc * cos / total_mass;
        // Explicit Euler: positions move with the old velocities.
        self.state = [
            x + TAU * x_dot,
            x_dot + TAU * x_acc,
            theta + TAU * theta_dot,
            theta_dot + TAU * theta_acc,
        ];
        let truncated = self.clock.tick(self.config.max_episode_steps);
        self.write_obs(obs);
        let [x, _, theta, _] = self.state;
        let terminated = !(-X_THRESHOLD..=X_THRESHOLD).contains(&x)
            || !(-THETA_THRESHOLD..=THETA_THRESHOLD).contains(&theta);
        if terminated || truncated {
            self.running = false;
        }
        Ok(StepInfo {
            reward: 1.0,
            terminated,
            truncated,
            success: false,
            unstable: false,
        })
    }
}
