//! `push-v3`: push a puck across the table to a goal.

use crate::metaworld::reward::{Sigmoid, tolerance};
use crate::metaworld::sawyer::{Caging, Density, Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, object_far_from_goal, one_object};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "push",
    scene: "sawyer_push_v3.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // Puck position, then goal position.
    rand: (
        &[-0.1, 0.6, 0.02, -0.1, 0.8, 0.01],
        &[0.1, 0.7, 0.02, 0.1, 0.9, 0.02],
    ),
    goal: ([-0.1, 0.8, 0.01], [0.1, 0.9, 0.02]),
    accepts: object_far_from_goal,
};

const TARGET_RADIUS: f64 = 0.05;

/// The push task's per-episode state.
pub struct Push {
    obj: usize,
    obj_geom: usize,
    goal_site: usize,
    target: [f64; 3],
    obj_init_pos: [f64; 3],
}

impl Push {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(Push {
            obj: sim.id(MjtObj::mjOBJ_BODY, "obj")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
        })
    }
}

impl SawyerTask for Push {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        sim.reset_hand(SPEC.hand_init_pos, 50);
        // The puck keeps the height it rests at; the goal takes it too.
        let z = sim.body_xpos(self.obj)[2];
        self.target = [v[3], v[4], z];
        self.obj_init_pos = [v[0], v[1], z];
        sim.set_obj_xyz(self.obj_init_pos);
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        one_object(sim, self.obj, self.obj_geom)
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        let obj = [obs[4], obs[5], obs[6]];
        let tcp_opened = obs[3];
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        let target_to_obj = norm3(sub3(obj, self.target));
        let target_to_obj_init = norm3(sub3(self.obj_init_pos, self.target));
        let in_place = tolerance(
            target_to_obj,
            (0.0, TARGET_RADIUS),
            target_to_obj_init,
            Sigmoid::LongTail,
        );
        let grasped = sim.caging_reward(
            action,
            obj,
            &Caging {
                obj_init_pos: self.obj_init_pos,
                obj_radius: 0.015,
                pad_success_thresh: 0.05,
                object_reach_radius: 0.01,
                xz_thresh: 0.005,
                desired_gripper_effort: 1.0,
                density: Density::High,
            },
        );
        let mut reward = 2.0 * grasped;
        if tcp_to_obj < 0.02 && tcp_opened > 0.0 {
            reward += 1.0 + reward + 5.0 * in_place;
        }
        if target_to_obj < TARGET_RADIUS {
            reward = 10.0;
        }
        Evaluation {
            reward,
            success: target_to_obj <= TARGET_RADIUS,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.03)),
            grasp_success: f64::from(u8::from(
                sim.touching(self.obj_geom)
                    && tcp_opened > 0.0
                    && obj[2] - 0.02 > self.obj_init_pos[2],
            )),
            grasp_reward: grasped,
            in_place_reward: in_place,
            obj_to_target: target_to_obj,
            unscaled_reward: reward,
        }
    }
}
