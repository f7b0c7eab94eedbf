//! `window-open-v3` and `window-close-v3`: slide a horizontal window open (+x) or shut by
//! its handle. One scene, one reward; the two differ in where the window starts, which
//! handle site is watched, where the goal is, and the reach term's sigmoid.
//!
//! The window frame is a model body placed at `rand_vec`. Meta-World writes it after
//! `_reset_hand` and then reads the handle's site (and builds the first observation)
//! without a fresh `mj_forward`; its `reset` runs `reset_model` twice, so in the run that
//! counts the hand was held with the frame already in place. Writing the frame first here
//! is that run; like Meta-World, the slide joint set afterwards shows only from the first
//! step on (the reset observation still has the handle where the hand reset left it).

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, any_vector};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn open_spec() -> &'static TaskSpec {
    &OPEN
}

pub(super) fn close_spec() -> &'static TaskSpec {
    &CLOSE
}

const HAND: ([f64; 3], [f64; 3]) = ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]);
/// Meta-World stores this one as float32.
const HAND_INIT_POS: [f64; 3] = [0.0, 0.4_f32 as f64, 0.2_f32 as f64];

static OPEN: TaskSpec = TaskSpec {
    name: "window-open",
    scene: "sawyer_window_horizontal.xml",
    hand: HAND,
    mocap: None,
    hand_init_pos: HAND_INIT_POS,
    // The window frame's position.
    rand: (&[-0.1, 0.7, 0.16], &[0.1, 0.9, 0.16]),
    goal: HAND,
    accepts: any_vector,
};

static CLOSE: TaskSpec = TaskSpec {
    name: "window-close",
    scene: "sawyer_window_horizontal.xml",
    hand: HAND,
    mocap: None,
    hand_init_pos: HAND_INIT_POS,
    rand: (&[0.0, 0.75, 0.2], &[0.0, 0.9, 0.2]),
    goal: HAND,
    accepts: any_vector,
};

const TARGET_RADIUS: f64 = 0.05;
const HANDLE_RADIUS: f64 = 0.02;
/// How far the window slides between shut and open.
const TRAVEL: f64 = 0.2;

/// Which way the window goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// `window-open`: from shut (slide 0) to `TRAVEL` along +x.
    Open,
    /// `window-close`: from open (slide `TRAVEL`) back to shut.
    Close,
}

/// The window tasks' per-episode state.
pub struct Window {
    direction: Direction,
    frame: usize,
    handle: usize,
    goal_site: usize,
    /// `qpos` address of the joint `window_slide`.
    slide: usize,
    target: [f64; 3],
    obj_init_pos: [f64; 3],
    /// Where the handle starts (`window_handle_pos_init`).
    handle_init: [f64; 3],
}

impl Window {
    /// The task going `direction` on a loaded scene.
    pub fn new(sim: &Sawyer, direction: Direction) -> Result<Self> {
        let handle = match direction {
            Direction::Open => "handleOpenStart",
            Direction::Close => "handleCloseStart",
        };
        let joint = sim.id(MjtObj::mjOBJ_JOINT, "window_slide")?;
        Ok(Window {
            direction,
            frame: sim.id(MjtObj::mjOBJ_BODY, "window")?,
            handle: sim.id(MjtObj::mjOBJ_SITE, handle)?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            slide: sim.model().jnt_qposadr()[joint] as usize,
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
            handle_init: [0.0; 3],
        })
    }
}

impl SawyerTask for Window {
    fn spec(&self) -> &'static TaskSpec {
        match self.direction {
            Direction::Open => &OPEN,
            Direction::Close => &CLOSE,
        }
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        let pos = [v[0], v[1], v[2]];
        sim.model_mut().body_pos_mut()[self.frame] = pos;
        sim.reset_hand(HAND_INIT_POS, 50);
        self.obj_init_pos = pos;
        let handle = sim.site_xpos(self.handle);
        let slide = match self.direction {
            Direction::Open => {
                self.target = [pos[0] + TRAVEL, pos[1] + 0.0, pos[2] + 0.0];
                self.handle_init = handle;
                0.0
            }
            Direction::Close => {
                self.target = pos;
                // The site is read before the slide moves to open: Meta-World adds the
                // travel by hand.
                self.handle_init = [handle[0] + TRAVEL, handle[1] + 0.0, handle[2] + 0.0];
                TRAVEL
            }
        };
        sim.data_mut().qpos_mut()[self.slide] = slide;
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        // The handle's position with a zero quaternion, as `_get_quat_objects` gives.
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&sim.site_xpos(self.handle));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, _obs: &[f64; 39], _action: &[f32; 4]) -> Evaluation {
        let obj = sim.site_xpos(self.handle);
        let tcp = sim.tcp_center();
        // Only x counts: the window slides along it.
        let target_to_obj = (obj[0] - self.target[0]).abs();
        let start_x = match self.direction {
            Direction::Open => self.obj_init_pos[0],
            Direction::Close => self.handle_init[0],
        };
        let target_to_obj_init = (start_x - self.target[0]).abs();
        let in_place = tolerance(
            target_to_obj,
            (0.0, TARGET_RADIUS),
            (target_to_obj_init - TARGET_RADIUS).abs(),
            Sigmoid::LongTail,
        );
        let tcp_to_obj = norm3(sub3(obj, tcp));
        let tcp_to_obj_init = norm3(sub3(self.handle_init, sim.init_tcp));
        let sigmoid = match self.direction {
            Direction::Open => Sigmoid::LongTail,
            Direction::Close => Sigmoid::Gaussian,
        };
        let reach = tolerance(
            tcp_to_obj,
            (0.0, HANDLE_RADIUS),
            (tcp_to_obj_init - HANDLE_RADIUS).abs(),
            sigmoid,
        );
        let reward = 10.0 * hamacher_product(reach, in_place);
        Evaluation {
            reward,
            success: target_to_obj <= TARGET_RADIUS,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.05)),
            grasp_success: 1.0,
            grasp_reward: reach,
            in_place_reward: in_place,
            obj_to_target: target_to_obj,
            unscaled_reward: reward,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::tasks::reset_at;
    use metarl_core::{ActionRef, Env};

    #[test]
    fn open_aims_one_travel_along_x_and_close_shows_the_open_window_from_the_first_step() {
        let v = [0.05, 0.8, 0.16];
        let (env, obs) = reset_at("window-open", &v);
        assert_eq!(env.goal(), [v[0] + TRAVEL, v[1], v[2]]);
        assert_eq!(obs[7..11], [0.0; 4]);

        let v = [0.0, 0.8, 0.2];
        let (mut env, obs) = reset_at("window-close", &v);
        assert_eq!(env.goal(), v);
        // The reset observation still has the window shut (the slide is set after the
        // hand reset, without mj_forward); the first step shows it open.
        let mut out = [0f32; 39];
        env.step(ActionRef::Continuous(&[0.0; 4]), &mut out)
            .unwrap();
        let moved = env.observation_f64()[4] - obs[4];
        assert!((moved - TRAVEL).abs() < 1e-6, "{moved}");
    }
}
