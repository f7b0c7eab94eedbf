//! What one Meta-World task is: [`TaskSpec`] (its scene, hand and mocap bounds, where the hand
//! starts, the ranges of its task parameters `rand_vec` and of its goal) and [`SawyerTask`]
//! (how it resets the scene for a `rand_vec`, which objects the observation shows, and its v2
//! reward and success rule). Each task is one module in `tasks/` implementing both.

use super::numpy_rng::LegacyRandomState;
use super::sawyer::Sawyer;
use metarl_core::Result;

/// The constants of a task (`__init__` of its Meta-World class).
#[derive(Clone, Copy, Debug)]
pub struct TaskSpec {
    /// The name without the `-v3` suffix (`push`, `door-open`, ...).
    pub name: &'static str,
    /// The scene file in `metaworld/assets/sawyer_xyz/`.
    pub scene: &'static str,
    /// Where the hand may go (`hand_low` / `hand_high`); also the mocap bounds unless
    /// [`TaskSpec::mocap`] is set.
    pub hand: ([f64; 3], [f64; 3]),
    /// Mocap bounds when they differ from the hand's.
    pub mocap: Option<([f64; 3], [f64; 3])>,
    /// Where `_reset_hand` holds the hand (`init_config["hand_init_pos"]`).
    pub hand_init_pos: [f64; 3],
    /// The task parameters' box (`_random_reset_space`); its dimension is `rand_vec`'s.
    pub rand: (&'static [f64], &'static [f64]),
    /// The goal's box (`goal_space`): the observation's goal is clipped to it when visible.
    pub goal: ([f64; 3], [f64; 3]),
    /// Whether `reset_model` keeps a parameter vector or draws again (the condition of the
    /// redraw loop several tasks have, e.g. push's puck at least 0.15 m from its goal);
    /// [`any_vector`] for tasks without one.
    pub accepts: fn(&[f64]) -> bool,
}

/// [`TaskSpec::accepts`] of tasks that keep every draw.
pub fn any_vector(_: &[f64]) -> bool {
    true
}

/// [`TaskSpec::accepts`] of tasks that redraw while the object's and the goal's x-y
/// positions (`rand_vec[0..2]`, `rand_vec[3..5]`) are closer than 0.15 m.
pub fn object_far_from_goal(v: &[f64]) -> bool {
    super::sawyer::norm2([v[0] - v[3], v[1] - v[4], 0.0]) >= 0.15
}

/// [`TaskSpec::accepts`] of tasks that redraw while the object's and the goal's x-y
/// positions (`rand_vec[0..2]`, `rand_vec[3..5]`) are closer than 0.1 m (peg-insert-side,
/// shelf-place).
pub fn object_10cm_from_goal(v: &[f64]) -> bool {
    super::sawyer::norm2([v[0] - v[3], v[1] - v[4], 0.0]) >= 0.1
}

impl TaskSpec {
    /// The mocap bounds.
    pub fn mocap_bounds(&self) -> ([f64; 3], [f64; 3]) {
        self.mocap.unwrap_or(self.hand)
    }

    /// Whether `rand_vec` has the parameter box's dimension, lies inside it and is one the
    /// task's reset keeps.
    pub fn admits(&self, rand_vec: &[f64]) -> bool {
        self.contains(rand_vec) && (self.accepts)(rand_vec)
    }

    /// Whether `rand_vec` has the parameter box's dimension and lies inside it.
    pub fn contains(&self, rand_vec: &[f64]) -> bool {
        let (lo, hi) = self.rand;
        rand_vec.len() == lo.len()
            && rand_vec
                .iter()
                .zip(lo.iter().zip(hi))
                .all(|(&v, (&l, &h))| l <= v && v <= h)
    }
}

/// What a task's `evaluate_state` returns: the reward and Meta-World's `info` values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Evaluation {
    /// The reward (0 to 10).
    pub reward: f64,
    /// `info["success"]`.
    pub success: bool,
    /// `info["near_object"]`.
    pub near_object: f64,
    /// `info["grasp_success"]`.
    pub grasp_success: f64,
    /// `info["grasp_reward"]`.
    pub grasp_reward: f64,
    /// `info["in_place_reward"]`.
    pub in_place_reward: f64,
    /// `info["obj_to_target"]`.
    pub obj_to_target: f64,
    /// `info["unscaled_reward"]`.
    pub unscaled_reward: f64,
}

impl Evaluation {
    /// The `info` values by Meta-World's names (success as 0 or 1), in its order.
    pub fn terms(&self) -> [(&'static str, f64); 7] {
        [
            ("success", f64::from(u8::from(self.success))),
            ("near_object", self.near_object),
            ("grasp_success", self.grasp_success),
            ("grasp_reward", self.grasp_reward),
            ("in_place_reward", self.in_place_reward),
            ("obj_to_target", self.obj_to_target),
            ("unscaled_reward", self.unscaled_reward),
        ]
    }
}

/// A task's behaviour on the shared [`Sawyer`].
pub trait SawyerTask: Send {
    /// Its constants.
    fn spec(&self) -> &'static TaskSpec;

    /// `reset_model` for a fixed `rand_vec`, on a freshly reset simulation (after
    /// `mj_resetData`): places the hand, the objects and the goal and records what the reward
    /// measures from (initial positions, margins).
    fn reset(&mut self, sim: &mut Sawyer, rand_vec: &[f64]) -> Result<()>;

    /// Positions and quaternions (x, y, z, w) of the objects the observation shows, object
    /// by object, zero-padded to 14 values.
    fn objects(&self, sim: &Sawyer) -> [f64; 14];

    /// The goal position (`_target_pos`).
    fn target(&self) -> [f64; 3];

    /// `evaluate_state(obs, action)` with the v2 reward: `obs` is the clipped observation
    /// the step returns.
    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation;
}

/// One `reset_model`'s draws of task parameters from NumPy's global stream: draw, and draw
/// again while the task refuses the vector.
pub fn draw(spec: &TaskSpec, rng: &mut LegacyRandomState) -> Vec<f64> {
    let (lo, hi) = spec.rand;
    loop {
        let v = rng.uniform(lo, hi);
        if (spec.accepts)(&v) {
            return v;
        }
    }
}

/// A task's object slots from one body position and one geom orientation, the layout of
/// most single-object tasks (`get_body_com(obj)`, `Rotation.from_matrix(geom xmat)`).
pub fn one_object(sim: &Sawyer, body: usize, geom: usize) -> [f64; 14] {
    let mut out = [0.0; 14];
    out[..3].copy_from_slice(&sim.body_xpos(body));
    out[3..7].copy_from_slice(&sim.geom_quat(geom));
    out
}
