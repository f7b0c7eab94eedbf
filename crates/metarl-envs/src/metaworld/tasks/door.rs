//! `door-open-v3` and `door-close-v3`: swing a hinged door open by its handle, or push an
//! open door shut. Both use one scene (`sawyer_door_pull.xml`, Meta-World's
//! `SawyerDoorEnvV3` and `SawyerDoorCloseEnvV3`): the task parameters place the door, the
//! goal is a fixed offset from it, and the observation's object is the handle.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Sawyer, norm2, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, any_vector};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;
use std::f64::consts::PI;

pub(super) fn open_spec() -> &'static TaskSpec {
    &OPEN
}

pub(super) fn close_spec() -> &'static TaskSpec {
    &CLOSE
}

static OPEN: TaskSpec = TaskSpec {
    name: "door-open",
    scene: "sawyer_door_pull.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // The door's position (its body `door`).
    rand: (&[0.0, 0.85, 0.15], &[0.1, 0.95, 0.15]),
    goal: ([-0.3, 0.4, 0.1499], [-0.2, 0.5, 0.1501]),
    accepts: any_vector,
};

static CLOSE: TaskSpec = TaskSpec {
    name: "door-close",
    scene: "sawyer_door_pull.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    // Meta-World's `init_config` holds this one in float32: the hand is held at the rounded
    // values, and the reward's hand margin measures from them.
    hand_init_pos: [-0.5, 0.6f32 as f64, 0.2f32 as f64],
    rand: (&[0.0, 0.85, 0.15], &[0.1, 0.95, 0.15]),
    goal: ([0.2, 0.65, 0.1499], [0.3, 0.75, 0.1501]),
    accepts: any_vector,
};

/// Which of the two door tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Goal {
    Open,
    Close,
}

impl Goal {
    fn spec(self) -> &'static TaskSpec {
        match self {
            Goal::Open => &OPEN,
            Goal::Close => &CLOSE,
        }
    }

    /// The goal's offset from the door's position.
    fn target_offset(self) -> [f64; 3] {
        match self {
            Goal::Open => [-0.3, -0.45, 0.0],
            Goal::Close => [0.2, -0.2, 0.0],
        }
    }

    /// The hinge angle the episode starts at (`_set_obj_xyz` in `reset_model`): closed, or
    /// swung open by a quarter turn. Meta-World writes the rounded -1.5708, not -pi/2.
    #[allow(clippy::approx_constant)]
    fn start_angle(self) -> f64 {
        match self {
            Goal::Open => 0.0,
            Goal::Close => -1.5708,
        }
    }
}

/// A door task's per-episode state.
pub struct Door {
    goal: Goal,
    door: usize,
    handle: usize,
    goal_site: usize,
    hinge_qpos: usize,
    hinge_dof: usize,
    target: [f64; 3],
    door_pos: [f64; 3],
}

impl Door {
    /// `door-open` on a loaded scene.
    pub fn open(sim: &Sawyer) -> Result<Self> {
        Self::new(sim, Goal::Open)
    }

    /// `door-close` on a loaded scene.
    pub fn close(sim: &Sawyer) -> Result<Self> {
        Self::new(sim, Goal::Close)
    }

    fn new(sim: &Sawyer, goal: Goal) -> Result<Self> {
        let hinge = sim.id(MjtObj::mjOBJ_JOINT, "doorjoint")?;
        Ok(Door {
            goal,
            door: sim.id(MjtObj::mjOBJ_BODY, "door")?,
            handle: sim.id(MjtObj::mjOBJ_GEOM, "handle")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            hinge_qpos: sim.model().jnt_qposadr()[hinge] as usize,
            hinge_dof: sim.model().jnt_dofadr()[hinge] as usize,
            target: [0.0; 3],
            door_pos: [0.0; 3],
        })
    }

    /// The door body and the goal site where this episode has them.
    fn place(&self, sim: &mut Sawyer) {
        let model = sim.model_mut();
        model.body_pos_mut()[self.door] = self.door_pos;
        model.site_pos_mut()[self.goal_site] = self.target;
    }

    /// The hinge angle (negative is open).
    fn angle(&self, sim: &Sawyer) -> f64 {
        sim.data().qpos()[self.hinge_qpos]
    }

    /// `SawyerDoorEnvV3.compute_reward` (v2) and `evaluate_state`.
    fn evaluate_open(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        // float32 throughout in NumPy, then widened by `float()`: exact here too.
        let grab = f64::from((action[3].clamp(-1.0, 1.0) + 1.0) / 2.0);
        let (ready, opened) = open_terms(obs, self.angle(sim));
        let success = (obs[4] - self.target[0]).abs() <= 0.08;
        let reward = if success {
            10.0
        } else {
            2.0 * hamacher_product(ready, grab) + 8.0 * opened
        };
        Evaluation {
            reward,
            success,
            near_object: ready,
            grasp_success: f64::from(u8::from(grab >= 0.5)),
            grasp_reward: grab,
            in_place_reward: opened,
            obj_to_target: 0.0,
            unscaled_reward: reward,
        }
    }

    /// `SawyerDoorCloseEnvV3.compute_reward` (v2) and `evaluate_state`.
    fn evaluate_close(&self, sim: &Sawyer, obs: &[f64; 39]) -> Evaluation {
        const TARGET_RADIUS: f64 = 0.05;
        let obj = [obs[4], obs[5], obs[6]];
        let tcp_to_target = norm3(sub3(sim.tcp_center(), self.target));
        let obj_to_target = norm3(sub3(obj, self.target));
        let in_place = tolerance(
            obj_to_target,
            (0.0, TARGET_RADIUS),
            norm3(sub3(self.door_pos, self.target)),
            Sigmoid::Gaussian,
        );
        let hand_margin = norm3(sub3(CLOSE.hand_init_pos, obj)) + 0.1;
        let hand_in_place = tolerance(
            tcp_to_target,
            (0.0, 0.25 * TARGET_RADIUS),
            hand_margin,
            Sigmoid::Gaussian,
        );
        let reward = if obj_to_target < TARGET_RADIUS {
            10.0
        } else {
            3.0 * hand_in_place + 6.0 * in_place
        };
        Evaluation {
            reward,
            success: obj_to_target <= 0.08,
            near_object: 0.0,
            grasp_success: 1.0,
            grasp_reward: 1.0,
            in_place_reward: hand_in_place,
            obj_to_target,
            unscaled_reward: reward,
        }
    }
}

/// `SawyerDoorEnvV3._reward_pos`: how ready the hand is to pull (above a funnel-shaped
/// floor around the handle, and between the handle and the door), and how far the door is
/// open at hinge angle `theta`.
fn open_terms(obs: &[f64; 39], theta: f64) -> (f64, f64) {
    const THRESHOLD: f64 = 0.12;
    let hand = [obs[0], obs[1], obs[2]];
    let door = [obs[4] + -0.05, obs[5], obs[6]];
    let radius = norm2(sub3(hand, door));
    let floor = if radius <= THRESHOLD {
        0.0
    } else {
        0.04 * (radius - THRESHOLD).ln() + 0.4
    };
    let above_floor = if hand[2] >= floor {
        1.0
    } else {
        tolerance(floor - hand[2], (0.0, 0.01), floor / 2.0, Sigmoid::LongTail)
    };
    let in_place = tolerance(
        norm3(sub3(sub3(hand, door), [0.05, 0.03, -0.01])),
        (0.0, THRESHOLD / 2.0),
        0.5,
        Sigmoid::LongTail,
    );
    let ready = hamacher_product(above_floor, in_place);
    let door_angle = -theta;
    let opened = 0.2 * f64::from(u8::from(theta < -PI / 90.0))
        + 0.8
            * tolerance(
                PI / 2.0 + PI / 6.0 - door_angle,
                (0.0, 0.5),
                PI / 3.0,
                Sigmoid::LongTail,
            );
    (ready, opened)
}

impl SawyerTask for Door {
    fn spec(&self) -> &'static TaskSpec {
        self.goal.spec()
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        self.door_pos = [v[0], v[1], v[2]];
        let offset = self.goal.target_offset();
        self.target = std::array::from_fn(|i| self.door_pos[i] + offset[i]);
        // Meta-World's first `reset_model` (the one before `mj_resetData`) has already moved
        // the door when the hand reset of the second runs: so here too.
        self.place(sim);
        sim.reset_hand(self.goal.spec().hand_init_pos, 50);
        self.place(sim);
        let mut qpos = sim.data().qpos().to_vec();
        let mut qvel = sim.data().qvel().to_vec();
        qpos[self.hinge_qpos] = self.goal.start_angle();
        qvel[self.hinge_dof] = 0.0;
        sim.set_state(&qpos, &qvel);
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&sim.geom_xpos(self.handle));
        out[3..7].copy_from_slice(&sim.geom_quat(self.handle));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        match self.goal {
            Goal::Open => self.evaluate_open(sim, obs, action),
            Goal::Close => self.evaluate_close(sim, obs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::assets;

    fn corners(spec: &TaskSpec) -> [Vec<f64>; 2] {
        [spec.rand.0.to_vec(), spec.rand.1.to_vec()]
    }

    #[test]
    fn every_door_position_puts_the_goal_inside_the_goal_box() {
        for goal in [Goal::Open, Goal::Close] {
            let spec = goal.spec();
            let (lo, hi) = spec.goal;
            for v in corners(spec) {
                for i in 0..3 {
                    // Within rounding: 0.85 - 0.45 is 0.39999999999999997, just below the
                    // box, where the visible goal is clipped to it as in Meta-World.
                    let t = v[i] + goal.target_offset()[i];
                    assert!(
                        lo[i] - 1e-12 <= t && t <= hi[i] + 1e-12,
                        "{}: {t} outside",
                        spec.name
                    );
                }
            }
        }
    }

    #[test]
    fn reset_moves_the_door_and_sets_the_hinge() {
        for goal in [Goal::Open, Goal::Close] {
            let spec = goal.spec();
            let scene = assets::scene(spec.scene).unwrap();
            let mut sim = Sawyer::load(&scene, spec.mocap_bounds()).unwrap();
            let mut task = Door::new(&sim, goal).unwrap();
            let v = [0.05, 0.9, 0.15];
            sim.reset_data();
            task.reset(&mut sim, &v).unwrap();
            assert_eq!(sim.body_xpos(task.door), v);
            assert_eq!(task.angle(&sim), goal.start_angle());
            // No episode starts solved.
            let mut obs = [0.0; 39];
            obs[4..18].copy_from_slice(&task.objects(&sim));
            let e = task.evaluate(&sim, &obs, &[0.0; 4]);
            assert!(!e.success, "{}: {e:?}", spec.name);
        }
    }

    #[test]
    fn a_reset_does_not_depend_on_the_episode_before() {
        // Meta-World's first `reset_model` moves the door before the hand reset, as
        // metarl's does; the hinge's reset and `mj_forward` then leave nothing of the
        // previous episode (for drawer-open, which has no such forward, the early move is
        // what keeps the old position out of the first observation).
        for goal in [Goal::Open, Goal::Close] {
            let spec = goal.spec();
            let scene = assets::scene(spec.scene).unwrap();
            let mut after = Sawyer::load(&scene, spec.mocap_bounds()).unwrap();
            let mut fresh = Sawyer::load(&scene, spec.mocap_bounds()).unwrap();
            let mut a = Door::new(&after, goal).unwrap();
            let mut b = Door::new(&fresh, goal).unwrap();
            let v = [0.08, 0.93, 0.15];
            after.reset_data();
            a.reset(&mut after, &[0.0, 0.85, 0.15]).unwrap();
            after.reset_data();
            a.reset(&mut after, &v).unwrap();
            fresh.reset_data();
            b.reset(&mut fresh, &v).unwrap();
            assert_eq!(after.data().qpos(), fresh.data().qpos(), "{}", spec.name);
            assert_eq!(a.objects(&after), b.objects(&fresh), "{}", spec.name);
        }
    }
}
