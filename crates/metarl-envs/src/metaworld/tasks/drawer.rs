//! `drawer-open-v3` and `drawer-close-v3`: pull a nightstand's drawer out by its handle, or
//! push an open one back in. Both use one scene (`sawyer_drawer.xml`, Meta-World's
//! `SawyerDrawerOpenEnvV3` and `SawyerDrawerCloseEnvV3`): the task parameters place the
//! nightstand, the goal is a fixed offset from it, and the observation's object is the
//! handle (the drawer's body shifted to it).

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

static OPEN: TaskSpec = TaskSpec {
    name: "drawer-open",
    scene: "sawyer_drawer.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    // float32 in Meta-World's `init_config`: the hand is held at the rounded values.
    hand_init_pos: [0.0, 0.6f32 as f64, 0.2f32 as f64],
    // The nightstand's position (its body `drawer`); only x varies.
    rand: (&[-0.1, 0.9, 0.0], &[0.1, 0.9, 0.0]),
    // The goal box is the hand's.
    goal: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    accepts: any_vector,
};

static CLOSE: TaskSpec = TaskSpec {
    name: "drawer-close",
    ..OPEN
};

/// How far the drawer opens, as drawer-open's reward counts it (`maxDist`).
const OPEN_DIST: f64 = 0.2;
/// How far drawer-close pulls the drawer out at reset (`maxDist`).
const CLOSE_DIST: f64 = 0.15;
/// drawer-close's target radius: the base class's `TARGET_RADIUS`, which is what its reward
/// reads (the class's own `_TARGET_RADIUS = 0.04` is never used).
const CLOSE_RADIUS: f64 = 0.05;

/// Which of the two drawer tasks.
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

    /// The goal's offset from the nightstand's position: the handle pulled out, or the
    /// handle of the closed drawer.
    fn target_offset(self) -> [f64; 3] {
        match self {
            Goal::Open => [0.0, -0.16 - OPEN_DIST, 0.09],
            Goal::Close => [0.0, -0.16, 0.09],
        }
    }

    /// The handle's offset from the drawer body in the observation (`_get_pos_objects`).
    fn handle_offset(self) -> [f64; 3] {
        match self {
            Goal::Open => [0.0, -0.16, 0.0],
            Goal::Close => [0.0, -0.16, 0.05],
        }
    }
}

/// A drawer task's per-episode state.
pub struct Drawer {
    goal: Goal,
    nightstand: usize,
    drawer: usize,
    goal_site: usize,
    slide_qpos: usize,
    target: [f64; 3],
    nightstand_pos: [f64; 3],
    /// drawer-close: where the handle starts (pulled out).
    handle_init: [f64; 3],
}

impl Drawer {
    /// `drawer-open` on a loaded scene.
    pub fn open(sim: &Sawyer) -> Result<Self> {
        Self::new(sim, Goal::Open)
    }

    /// `drawer-close` on a loaded scene.
    pub fn close(sim: &Sawyer) -> Result<Self> {
        Self::new(sim, Goal::Close)
    }

    fn new(sim: &Sawyer, goal: Goal) -> Result<Self> {
        let slide = sim.id(MjtObj::mjOBJ_JOINT, "goal_slidey")?;
        Ok(Drawer {
            goal,
            nightstand: sim.id(MjtObj::mjOBJ_BODY, "drawer")?,
            drawer: sim.id(MjtObj::mjOBJ_BODY, "drawer_link")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            slide_qpos: sim.model().jnt_qposadr()[slide] as usize,
            target: [0.0; 3],
            nightstand_pos: [0.0; 3],
            handle_init: [0.0; 3],
        })
    }

    /// The nightstand body and the goal site where this episode has them.
    fn place(&self, sim: &mut Sawyer) {
        let model = sim.model_mut();
        model.body_pos_mut()[self.nightstand] = self.nightstand_pos;
        model.site_pos_mut()[self.goal_site] = self.target;
    }

    fn handle(&self, sim: &Sawyer) -> [f64; 3] {
        let p = sim.body_xpos(self.drawer);
        let d = self.goal.handle_offset();
        std::array::from_fn(|i| p[i] + d[i])
    }

    /// `SawyerDrawerOpenEnvV3.compute_reward` (v2) and `evaluate_state`.
    fn evaluate_open(&self, sim: &Sawyer, obs: &[f64; 39]) -> Evaluation {
        let gripper = [obs[0], obs[1], obs[2]];
        let handle = [obs[4], obs[5], obs[6]];
        let handle_error = norm3(sub3(handle, self.target));
        let opening = tolerance(handle_error, (0.0, 0.02), OPEN_DIST, Sigmoid::LongTail);
        let handle_init = [self.target[0], self.target[1] + OPEN_DIST, self.target[2]];
        // x-y errors count three times, so the hand can come down onto the handle from above.
        let scaled = |d: [f64; 3]| [d[0] * 3.0, d[1] * 3.0, d[2]];
        let caging = tolerance(
            norm3(scaled(sub3(handle, gripper))),
            (0.0, 0.01),
            norm3(scaled(sub3(handle_init, sim.init_tcp))),
            Sigmoid::LongTail,
        );
        let reward = (caging + opening) * 5.0;
        Evaluation {
            reward,
            success: handle_error <= 0.03,
            near_object: f64::from(u8::from(norm3(sub3(handle, gripper)) <= 0.03)),
            grasp_success: f64::from(u8::from(obs[3] > 0.0)),
            grasp_reward: caging,
            in_place_reward: opening,
            obj_to_target: handle_error,
            unscaled_reward: reward,
        }
    }

    /// `SawyerDrawerCloseEnvV3.compute_reward` (v2) and `evaluate_state`.
    fn evaluate_close(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        const REACH_RADIUS: f64 = 0.005;
        let obj = [obs[4], obs[5], obs[6]];
        let tcp = sim.tcp_center();
        let target_to_obj = norm3(sub3(obj, self.target));
        let target_to_obj_init = norm3(sub3(self.handle_init, self.target));
        let in_place = tolerance(
            target_to_obj,
            (0.0, CLOSE_RADIUS),
            (target_to_obj_init - CLOSE_RADIUS).abs(),
            Sigmoid::LongTail,
        );
        let tcp_to_obj = norm3(sub3(obj, tcp));
        let tcp_to_obj_init = norm3(sub3(self.handle_init, sim.init_tcp));
        let reach = tolerance(
            tcp_to_obj,
            (0.0, REACH_RADIUS),
            (tcp_to_obj_init - REACH_RADIUS).abs(),
            Sigmoid::Gaussian,
        );
        // `min(max(0, a), 1)`. With `a` a positive float32, NumPy 2 computes this Hamacher
        // product (and so the grasp reward and the reward) in float32; metarl keeps float64,
        // which differs from Meta-World by about 1e-7 relative.
        let a = f64::from(action[3]);
        let closed = if a > 0.0 { a.min(1.0) } else { 0.0 };
        let grasped = hamacher_product(reach, closed);
        let success = target_to_obj <= CLOSE_RADIUS + 0.015;
        let reward = if success {
            10.0
        } else {
            hamacher_product(grasped, in_place) * 10.0
        };
        Evaluation {
            reward,
            success,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.01)),
            grasp_success: 1.0,
            grasp_reward: grasped,
            in_place_reward: in_place,
            obj_to_target: target_to_obj,
            unscaled_reward: reward,
        }
    }
}

impl SawyerTask for Drawer {
    fn spec(&self) -> &'static TaskSpec {
        self.goal.spec()
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        self.nightstand_pos = [v[0], v[1], v[2]];
        let offset = self.goal.target_offset();
        self.target = std::array::from_fn(|i| self.nightstand_pos[i] + offset[i]);
        // Meta-World's first `reset_model` (the one before `mj_resetData`) has already moved
        // the nightstand when the hand reset of the second runs: so here too.
        self.place(sim);
        sim.reset_hand(self.goal.spec().hand_init_pos, 50);
        self.place(sim);
        if self.goal == Goal::Close {
            // Pulled out all the way; Meta-World keeps the velocities as they are.
            let mut qpos = sim.data().qpos().to_vec();
            let qvel = sim.data().qvel().to_vec();
            qpos[self.slide_qpos] = -CLOSE_DIST;
            sim.set_state(&qpos, &qvel);
            self.handle_init = self.handle(sim);
        }
        // drawer-open calls no `mj_forward` after moving the nightstand: its first
        // observation shows the body positions of the hand reset's last step, as here.
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&self.handle(sim));
        if self.goal == Goal::Open {
            // The body's `xquat` as MuJoCo keeps it (w, x, y, z); drawer-close shows zeros.
            out[3..7].copy_from_slice(&sim.body_xquat(self.drawer));
        }
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        match self.goal {
            Goal::Open => self.evaluate_open(sim, obs),
            Goal::Close => self.evaluate_close(sim, obs, action),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::assets;

    #[test]
    fn every_nightstand_position_puts_the_goal_inside_the_goal_box() {
        for goal in [Goal::Open, Goal::Close] {
            let spec = goal.spec();
            let (lo, hi) = spec.goal;
            for v in [spec.rand.0, spec.rand.1] {
                for i in 0..3 {
                    let t = v[i] + goal.target_offset()[i];
                    assert!(lo[i] <= t && t <= hi[i], "{}: {t} outside", spec.name);
                }
            }
        }
    }

    #[test]
    fn reset_moves_the_nightstand_and_opens_the_drawer_to_close() {
        for goal in [Goal::Open, Goal::Close] {
            let spec = goal.spec();
            let scene = assets::scene(spec.scene).unwrap();
            let mut sim = Sawyer::load(&scene, spec.mocap_bounds()).unwrap();
            let mut task = Drawer::new(&sim, goal).unwrap();
            let v = [0.07, 0.9, 0.0];
            sim.reset_data();
            task.reset(&mut sim, &v).unwrap();
            assert_eq!(sim.body_xpos(task.nightstand), v);
            let out = sim.data().qpos()[task.slide_qpos];
            let handle = task.objects(&sim);
            match goal {
                Goal::Open => {
                    // Closed, up to what the hand reset's steps nudge it.
                    assert!(out.abs() < 1e-9, "{out}");
                    // The closed drawer's handle is the pulled-out goal moved back by 0.2.
                    let dy = handle[1] - task.target[1];
                    assert!((dy - OPEN_DIST).abs() < 0.02, "{dy}");
                }
                Goal::Close => {
                    assert_eq!(out, -CLOSE_DIST);
                    let dy = task.target[1] - handle[1];
                    assert!((dy - CLOSE_DIST).abs() < 0.02, "{dy}");
                }
            }
        }
    }

    #[test]
    fn a_reset_does_not_depend_on_the_episode_before() {
        // Meta-World's first `reset_model` moves the nightstand before the hand reset. Without
        // that here, drawer-open's first observation (no `mj_forward` after the move) would
        // show the previous episode's nightstand.
        for goal in [Goal::Open, Goal::Close] {
            let spec = goal.spec();
            let scene = assets::scene(spec.scene).unwrap();
            let mut after = Sawyer::load(&scene, spec.mocap_bounds()).unwrap();
            let mut fresh = Sawyer::load(&scene, spec.mocap_bounds()).unwrap();
            let mut a = Drawer::new(&after, goal).unwrap();
            let mut b = Drawer::new(&fresh, goal).unwrap();
            let v = [0.09, 0.9, 0.0];
            after.reset_data();
            a.reset(&mut after, &[-0.1, 0.9, 0.0]).unwrap();
            after.reset_data();
            a.reset(&mut after, &v).unwrap();
            fresh.reset_data();
            b.reset(&mut fresh, &v).unwrap();
            assert_eq!(after.data().qpos(), fresh.data().qpos(), "{}", spec.name);
            assert_eq!(a.objects(&after), b.objects(&fresh), "{}", spec.name);
        }
    }
}
