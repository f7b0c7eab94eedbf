//! `peg-insert-side-v3`: pick a peg up and push its head sideways into a hole in a box.

use crate::metaworld::reward::{Sigmoid, hamacher_product, rect_prism_tolerance, tolerance};
use crate::metaworld::sawyer::{Caging, Density, Sawyer, norm3, quat_from_matrix, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, object_10cm_from_goal};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

/// Where the goal lies from the box's origin (the hole's mouth).
const GOAL_OFFSET: [f64; 3] = [0.03, 0.0, 0.13];

static SPEC: TaskSpec = TaskSpec {
    name: "peg-insert-side",
    scene: "sawyer_peg_insertion_side.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // Peg position, then box position.
    rand: (
        &[0.0, 0.5, 0.02, -0.35, 0.4, -0.001],
        &[0.2, 0.7, 0.02, -0.25, 0.7, 0.001],
    ),
    // The box's range shifted by GOAL_OFFSET.
    goal: (
        [-0.35 + 0.03, 0.4 + 0.0, -0.001 + 0.13],
        [-0.25 + 0.03, 0.7 + 0.0, 0.001 + 0.13],
    ),
    accepts: object_10cm_from_goal,
};

/// The class attribute `TARGET_RADIUS` (the shared default is 0.05).
const TARGET_RADIUS: f64 = 0.07;
/// The head-to-goal distance weighs y and z double: the peg must be lifted and aligned.
const SCALE: [f64; 3] = [1.0, 2.0, 2.0];

/// The peg-insert-side task's per-episode state.
pub struct PegInsertSide {
    box_body: usize,
    goal_site: usize,
    peg_grasp: usize,
    peg_head: usize,
    /// The two boxes (bottom-right and top-left corner sites) below and above the hole.
    collision_boxes: [(usize, usize); 2],
    target: [f64; 3],
    obj_init_pos: [f64; 3],
    peg_head_init: [f64; 3],
}

impl PegInsertSide {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        let site = |n: &str| sim.id(MjtObj::mjOBJ_SITE, n);
        Ok(PegInsertSide {
            box_body: sim.id(MjtObj::mjOBJ_BODY, "box")?,
            goal_site: site("goal")?,
            peg_grasp: site("pegGrasp")?,
            peg_head: site("pegHead")?,
            collision_boxes: [
                (
                    site("bottom_right_corner_collision_box_1")?,
                    site("top_left_corner_collision_box_1")?,
                ),
                (
                    site("bottom_right_corner_collision_box_2")?,
                    site("top_left_corner_collision_box_2")?,
                ),
            ],
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
            peg_head_init: [0.0; 3],
        })
    }
}

impl SawyerTask for PegInsertSide {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        let pos_box = [v[3], v[4], v[5]];
        // Meta-World's first `reset_model` (before `mj_resetData`) already moved the box, so
        // the hand reset of the second one, the one that counts, runs with the box in place.
        sim.model_mut().body_pos_mut()[self.box_body] = pos_box;
        sim.reset_hand(SPEC.hand_init_pos, 50);
        self.obj_init_pos = [v[0], v[1], v[2]];
        // Read before the peg moves: where the hand reset left its head.
        self.peg_head_init = sim.site_xpos(self.peg_head);
        sim.set_obj_xyz(self.obj_init_pos);
        sim.model_mut().body_pos_mut()[self.box_body] = pos_box;
        self.target = std::array::from_fn(|i| pos_box[i] + GOAL_OFFSET[i]);
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    /// The grasp site on the peg and its orientation.
    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&sim.site_xpos(self.peg_grasp));
        out[3..7].copy_from_slice(&quat_from_matrix(&sim.data().site_xmat()[self.peg_grasp]));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        let obj = [obs[4], obs[5], obs[6]];
        let tcp_opened = obs[3];
        let head = sim.site_xpos(self.peg_head);
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        let scaled =
            |a: [f64; 3]| norm3(std::array::from_fn(|i| (a[i] - self.target[i]) * SCALE[i]));
        let obj_to_target = scaled(head);
        let in_place = tolerance(
            obj_to_target,
            (0.0, TARGET_RADIUS),
            scaled(self.peg_head_init),
            Sigmoid::LongTail,
        );
        // Below 1 when the head is inside one of the boxes around the hole (it came in
        // from above or below rather than from the side).
        let [b1, b2] = self.collision_boxes.map(|(bottom_right, top_left)| {
            rect_prism_tolerance(head, sim.site_xpos(bottom_right), sim.site_xpos(top_left))
        });
        let in_place = hamacher_product(in_place, hamacher_product(b2, b1));
        // Float32 in Meta-World when 0 < gripper action <= 1 and the peg is caged (see
        // pick-place); float64 here.
        let mut grasped = sim.caging_reward(
            action,
            obj,
            &Caging {
                obj_init_pos: self.obj_init_pos,
                obj_radius: 0.0075,
                pad_success_thresh: 0.03,
                object_reach_radius: 0.01,
                xz_thresh: 0.005,
                desired_gripper_effort: 1.0,
                density: Density::High,
            },
        );
        let lifted = tcp_opened > 0.0 && obj[2] - 0.01 > self.obj_init_pos[2];
        if tcp_to_obj < 0.08 && lifted {
            grasped = 1.0;
        }
        let mut reward = hamacher_product(grasped, in_place);
        if tcp_to_obj < 0.08 && lifted {
            reward += 1.0 + 5.0 * in_place;
        }
        if obj_to_target <= 0.07 {
            reward = 10.0;
        }
        Evaluation {
            reward,
            success: obj_to_target <= 0.07,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.03)),
            grasp_success: f64::from(u8::from(tcp_to_obj < 0.02 && lifted)),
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
    use crate::metaworld::tasks::testing::reset_obs;

    #[test]
    fn the_goal_box_is_the_box_range_shifted_to_the_hole() {
        let (lo, hi) = SPEC.rand;
        for i in 0..3 {
            assert_eq!(SPEC.goal.0[i], lo[3 + i] + GOAL_OFFSET[i]);
            assert_eq!(SPEC.goal.1[i], hi[3 + i] + GOAL_OFFSET[i]);
        }
        // 0.1 m apart is enough here (push and pick-place want 0.15 m).
        assert!(object_10cm_from_goal(&[0.0, 0.5, 0.02, -0.1, 0.5, 0.0]));
        assert!(!object_10cm_from_goal(&[0.0, 0.5, 0.02, -0.09, 0.5, 0.0]));
    }
    #[test]
    fn reset_puts_the_peg_and_the_box_where_rand_vec_says() {
        let v = [0.1, 0.6, 0.02, -0.3, 0.5, 0.0];
        let obs = reset_obs("peg-insert-side", &v);
        // The observation shows the grasp site, 3 cm along the peg and 1 cm above it.
        let grasp = [v[0] + 0.03, v[1], v[2] + 0.01];
        for i in 0..3 {
            assert!((obs[4 + i] - grasp[i]).abs() < 1e-3, "{obs:?}");
            assert_eq!(obs[36 + i], v[3 + i] + GOAL_OFFSET[i]);
        }
    }
}
