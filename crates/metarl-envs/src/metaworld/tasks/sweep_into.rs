//! `sweep-into-v3`: sweep a puck across the table into a hole.
//!
//! The goal is fixed (`self.goal`): the goal half of `rand_vec` is drawn but unused, and
//! the redraw loop keeps the puck at least 0.15 m (in x-y) from that fixed goal.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{PadCaging, Sawyer, norm2, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, one_object};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "sweep-into",
    scene: "sawyer_table_with_hole.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // Puck position, then a goal position that reset ignores.
    rand: (
        &[-0.1, 0.6, 0.02, -0.001, 0.8399, 0.0199],
        &[0.1, 0.7, 0.02, 0.001, 0.8401, 0.0201],
    ),
    goal: ([-0.001, 0.8399, 0.0199], [0.001, 0.8401, 0.0201]),
    accepts: puck_far_from_hole,
};

/// The hole (`self.goal`), the goal whatever `rand_vec` says.
const GOAL: [f64; 3] = [0.0, 0.84, 0.02];
const TARGET_RADIUS: f64 = 0.05;
const OBJ_RADIUS: f64 = 0.02;

/// The redraw loop of `reset_model`: the puck's x-y at least 0.15 m from the hole's.
fn puck_far_from_hole(v: &[f64]) -> bool {
    norm2([v[0] - GOAL[0], v[1] - GOAL[1], 0.0]) >= 0.15
}

/// The sweep-into task's per-episode state.
pub struct SweepInto {
    obj: usize,
    obj_geom: usize,
    goal_site: usize,
    obj_init_pos: [f64; 3],
}

impl SweepInto {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(SweepInto {
            obj: sim.id(MjtObj::mjOBJ_BODY, "obj")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            obj_init_pos: [0.0; 3],
        })
    }
}

impl SawyerTask for SweepInto {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        sim.reset_hand(SPEC.hand_init_pos, 50);
        // The puck keeps the height it rests at after the hand reset.
        let z = sim.body_xpos(self.obj)[2];
        self.obj_init_pos = [v[0], v[1], z];
        sim.set_obj_xyz(self.obj_init_pos);
        sim.model_mut().site_pos_mut()[self.goal_site] = GOAL;
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        one_object(sim, self.obj, self.obj_geom)
    }

    fn target(&self) -> [f64; 3] {
        GOAL
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], _action: &[f32; 4]) -> Evaluation {
        let obj = [obs[4], obs[5], obs[6]];
        let tcp_opened = obs[3];
        // The target follows the puck's height, so only x-y distance counts.
        let target = [GOAL[0], GOAL[1], obj[2]];
        let obj_to_target = norm3(sub3(obj, target));
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        let in_place_margin = norm3(sub3(self.obj_init_pos, target));
        let in_place = tolerance(
            obj_to_target,
            (0.0, TARGET_RADIUS),
            in_place_margin,
            Sigmoid::LongTail,
        );
        let grasped = sim.pad_caging_reward(
            obj,
            &PadCaging {
                obj_init_pos: self.obj_init_pos,
                obj_radius: OBJ_RADIUS,
                grip_margin: OBJ_RADIUS + 0.005,
                xz_margin: 0.01,
            },
        );
        let mut reward = 2.0 * grasped + 6.0 * hamacher_product(grasped, in_place);
        if obj_to_target < TARGET_RADIUS {
            reward = 10.0;
        }
        Evaluation {
            reward,
            success: obj_to_target <= TARGET_RADIUS,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.03)),
            grasp_success: f64::from(u8::from(sim.touching(self.obj_geom) && tcp_opened > 0.0)),
            grasp_reward: grasped,
            in_place_reward: in_place,
            obj_to_target,
            unscaled_reward: reward,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::tasks::reset_at;

    #[test]
    fn the_puck_goes_where_rand_vec_says_and_the_goal_is_the_hole() {
        assert!(!puck_far_from_hole(&[0.0, 0.7, 0.02, 0.0, 0.84, 0.02]));
        assert!(puck_far_from_hole(&[0.1, 0.6, 0.02, 0.0, 0.84, 0.02]));
        let v = [-0.08, 0.62, 0.02, 0.001, 0.8401, 0.0201];
        let (_, obs) = reset_at("sweep-into", &v);
        assert_eq!([obs[4], obs[5]], [v[0], v[1]]);
        // Whatever the goal half of rand_vec says.
        assert_eq!([obs[36], obs[37], obs[38]], GOAL);
    }
}
