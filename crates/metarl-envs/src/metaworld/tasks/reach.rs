//! `reach-v3`: move the tool centre point to a goal in the air.

use crate::metaworld::reward::{Sigmoid, tolerance};
use crate::metaworld::sawyer::{Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, object_far_from_goal, one_object};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "reach",
    scene: "sawyer_reach_v3.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // Object position, then goal position.
    rand: (
        &[-0.1, 0.6, 0.02, -0.1, 0.8, 0.05],
        &[0.1, 0.7, 0.02, 0.1, 0.9, 0.3],
    ),
    goal: ([-0.1, 0.8, 0.05], [0.1, 0.9, 0.3]),
    accepts: object_far_from_goal,
};

const TARGET_RADIUS: f64 = 0.05;

/// The reach task's per-episode state.
pub struct Reach {
    obj: usize,
    obj_geom: usize,
    goal_site: usize,
    target: [f64; 3],
}

impl Reach {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(Reach {
            obj: sim.id(MjtObj::mjOBJ_BODY, "obj")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            target: [0.0; 3],
        })
    }
}

impl SawyerTask for Reach {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        sim.reset_hand(SPEC.hand_init_pos, 50);
        self.target = [v[3], v[4], v[5]];
        sim.set_obj_xyz([v[0], v[1], v[2]]);
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        one_object(sim, self.obj, self.obj_geom)
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, _obs: &[f64; 39], _action: &[f32; 4]) -> Evaluation {
        let tcp_to_target = norm3(sub3(sim.tcp_center(), self.target));
        let margin = norm3(sub3(SPEC.hand_init_pos, self.target));
        let in_place = tolerance(
            tcp_to_target,
            (0.0, TARGET_RADIUS),
            margin,
            Sigmoid::LongTail,
        );
        let reward = 10.0 * in_place;
        Evaluation {
            reward,
            success: tcp_to_target <= TARGET_RADIUS,
            near_object: tcp_to_target,
            grasp_success: 1.0,
            grasp_reward: tcp_to_target,
            in_place_reward: in_place,
            obj_to_target: tcp_to_target,
            unscaled_reward: reward,
        }
    }
}
