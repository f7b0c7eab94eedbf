//! `shelf-place-v3`: pick a block up and place it on a shelf.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Caging, Density, Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, object_10cm_from_goal, one_object};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "shelf-place",
    scene: "sawyer_shelf_placing.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    // Meta-World keeps this one as float32.
    hand_init_pos: [0.0, 0.6_f32 as f64, 0.2_f32 as f64],
    // Block position (its height is not used), then the goal on the shelf (the shelf
    // itself stands 0.3 m lower).
    rand: (
        &[-0.1, 0.5, 0.019, -0.1, 0.8, 0.299],
        &[0.1, 0.6, 0.021, 0.1, 0.9, 0.301],
    ),
    goal: ([-0.1, 0.8, 0.299], [0.1, 0.9, 0.301]),
    accepts: object_10cm_from_goal,
};

const TARGET_RADIUS: f64 = 0.05;

/// The shelf-place task's per-episode state.
pub struct ShelfPlace {
    obj: usize,
    obj_geom: usize,
    shelf: usize,
    goal_site: usize,
    target: [f64; 3],
    obj_init_pos: [f64; 3],
}

impl ShelfPlace {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(ShelfPlace {
            obj: sim.id(MjtObj::mjOBJ_BODY, "obj")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            shelf: sim.id(MjtObj::mjOBJ_BODY, "shelf")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
        })
    }
}

impl SawyerTask for ShelfPlace {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        let shelf = [v[3], v[4], v[5] - 0.3];
        // Meta-World's first `reset_model` (before `mj_resetData`) already moved the shelf,
        // so the hand reset of the second one runs with the shelf in place.
        sim.model_mut().body_pos_mut()[self.shelf] = shelf;
        sim.reset_hand(SPEC.hand_init_pos, 50);
        // The block keeps the height the hand reset left it at (`adjust_initObjPos`).
        self.obj_init_pos = [v[0], v[1], sim.body_xpos(self.obj)[2]];
        sim.model_mut().body_pos_mut()[self.shelf] = shelf;
        sim.forward();
        // The goal site's offset in the model (never written) plus the shelf's position.
        let local = sim.model().site_pos()[self.goal_site];
        self.target = std::array::from_fn(|i| local[i] + shelf[i]);
        sim.set_obj_xyz(self.obj_init_pos);
        // (Meta-World also writes the goal into `site_xpos`; the next `mj_forward`
        // recomputes it before anything reads it.)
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
        let target = self.target;
        let obj_to_target = norm3(sub3(obj, target));
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        let mut in_place = tolerance(
            obj_to_target,
            (0.0, TARGET_RADIUS),
            norm3(sub3(self.obj_init_pos, target)),
            Sigmoid::LongTail,
        );
        // Float32 in Meta-World when 0 < gripper action <= 1 and the block is caged (see
        // pick-place); float64 here.
        let grasped = sim.caging_reward(
            action,
            obj,
            &Caging {
                obj_init_pos: self.obj_init_pos,
                obj_radius: 0.02,
                pad_success_thresh: 0.05,
                object_reach_radius: 0.01,
                xz_thresh: 0.01,
                desired_gripper_effort: 1.0,
                density: Density::Plain,
            },
        );
        let mut reward = hamacher_product(grasped, in_place);
        // Below the shelf board and in front of or behind the shelf, the placing term
        // shrinks (in front, the closer to the board the less) or vanishes (behind).
        let under = 0.0 < obj[2] && obj[2] < 0.24;
        let across = target[0] - 0.15 < obj[0] && obj[0] < target[0] + 0.15;
        let front = target[1] - 3.0 * TARGET_RADIUS;
        if under && across && front < obj[1] && obj[1] < target[1] {
            let z_scaling = (0.24 - obj[2]) / 0.24;
            let y_scaling = (obj[1] - front) / (3.0 * TARGET_RADIUS);
            let bound_loss = hamacher_product(y_scaling, z_scaling);
            in_place = (in_place - bound_loss).clamp(0.0, 1.0);
        }
        if under && across && obj[1] > target[1] {
            in_place = 0.0;
        }
        if tcp_to_obj < 0.025 && tcp_opened > 0.0 && obj[2] - 0.01 > self.obj_init_pos[2] {
            reward += 1.0 + 5.0 * in_place;
        }
        if obj_to_target < TARGET_RADIUS {
            reward = 10.0;
        }
        Evaluation {
            reward,
            success: obj_to_target <= 0.07,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.03)),
            grasp_success: f64::from(u8::from(
                sim.touching(self.obj_geom)
                    && tcp_opened > 0.0
                    && obj[2] - 0.02 > self.obj_init_pos[2],
            )),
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
    fn the_goal_box_is_the_parameter_boxs_second_half() {
        let (lo, hi) = SPEC.rand;
        assert_eq!(&lo[3..], &SPEC.goal.0[..]);
        assert_eq!(&hi[3..], &SPEC.goal.1[..]);
        assert!(!object_10cm_from_goal(&[0.0, 0.8, 0.02, 0.0, 0.85, 0.3]));
    }
    #[test]
    fn reset_puts_the_block_and_the_goal_where_rand_vec_says() {
        let v = [0.05, 0.55, 0.02, -0.05, 0.85, 0.3];
        let obs = reset_obs("shelf-place", &v);
        assert_eq!(&obs[4..6], &v[..2]);
        // The block rests on the table at the height the hand reset left it.
        assert!((obs[6] - 0.02).abs() < 2e-3, "{obs:?}");
        for i in 0..3 {
            assert!((obs[36 + i] - v[3 + i]).abs() < 1e-12, "{obs:?}");
        }
    }
}
