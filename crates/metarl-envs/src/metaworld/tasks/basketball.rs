//! `basketball-v3`: pick a ball up and drop it through a hoop.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Caging, Density, Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, object_far_from_goal};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "basketball",
    scene: "sawyer_basketball.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    // Meta-World keeps this one as float32.
    hand_init_pos: [0.0, 0.6_f32 as f64, 0.2_f32 as f64],
    // Ball position (its height is not used), then the hoop stand's position.
    rand: (
        &[-0.1, 0.6, 0.0299, -0.1, 0.85, 0.0],
        &[0.1, 0.7, 0.0301, 0.1, 0.9 + 1e-7, 0.0],
    ),
    // The stand's range moved to the hoop (0.083 m in front of it, 0.25 m up).
    goal: (
        [-0.1 + 0.0, 0.85 - 0.083, 0.0 + 0.2499],
        [0.1 + 0.0, 0.9 + 1e-7 - 0.083, 0.0 + 0.2501],
    ),
    accepts: object_far_from_goal,
};

/// The class attribute `TARGET_RADIUS` (the shared default is 0.05).
const TARGET_RADIUS: f64 = 0.08;
/// The ball's starting height: `init_config["obj_init_pos"][2]`, a float32 0.03.
const BALL_Z: f64 = 0.03_f32 as f64;

/// The basketball task's per-episode state.
pub struct Basketball {
    ball: usize,
    hoop_stand: usize,
    goal_site: usize,
    target: [f64; 3],
    obj_init_pos: [f64; 3],
}

impl Basketball {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(Basketball {
            ball: sim.id(MjtObj::mjOBJ_BODY, "bsktball")?,
            hoop_stand: sim.id(MjtObj::mjOBJ_BODY, "basket_goal")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
        })
    }
}

impl SawyerTask for Basketball {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        let stand = [v[3], v[4], v[5]];
        // Meta-World's first `reset_model` (before `mj_resetData`) already moved the hoop,
        // so the hand reset of the second one runs with the hoop in place.
        sim.model_mut().body_pos_mut()[self.hoop_stand] = stand;
        sim.reset_hand(SPEC.hand_init_pos, 50);
        self.obj_init_pos = [v[0], v[1], BALL_Z];
        sim.model_mut().body_pos_mut()[self.hoop_stand] = stand;
        sim.set_obj_xyz(self.obj_init_pos);
        // `_target_pos` is a live view of the goal site's `site_xpos`; the hoop is static,
        // so after this `mj_forward` it no longer changes. Meta-World then writes it into
        // the site's local position, which moves nothing: the site was compiled in its
        // body's frame (`site_sameframe`), so MuJoCo places it at the body regardless.
        self.target = sim.site_xpos(self.goal_site);
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    /// The ball's position and its body quaternion, in MuJoCo's (w, x, y, z) order as
    /// Meta-World's `_get_quat_objects` hands it over.
    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&sim.body_xpos(self.ball));
        out[3..7].copy_from_slice(&sim.body_xquat(self.ball));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], action: &[f32; 4]) -> Evaluation {
        let obj = [obs[4], obs[5], obs[6]];
        // Just above the rim, z weighing double.
        let target = [self.target[0], self.target[1], 0.3];
        let scaled = |a: [f64; 3]| {
            let d = sub3(a, target);
            norm3([d[0], d[1], d[2] * 2.0])
        };
        let target_to_obj = scaled(obj);
        let in_place = tolerance(
            target_to_obj,
            (0.0, TARGET_RADIUS),
            scaled(self.obj_init_pos),
            Sigmoid::LongTail,
        );
        let tcp_opened = obs[3];
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        // Float32 in Meta-World when 0 < gripper action <= 1 and the ball is caged (see
        // pick-place); float64 here.
        let mut grasped = sim.caging_reward(
            action,
            obj,
            &Caging {
                obj_init_pos: self.obj_init_pos,
                obj_radius: 0.025,
                pad_success_thresh: 0.06,
                object_reach_radius: 0.01,
                xz_thresh: 0.005,
                desired_gripper_effort: 1.0,
                density: Density::High,
            },
        );
        let held = tcp_to_obj < 0.035 && tcp_opened > 0.0 && obj[2] - 0.01 > self.obj_init_pos[2];
        if held {
            grasped = 1.0;
        }
        let mut reward = hamacher_product(grasped, in_place);
        if held {
            reward += 1.0 + 5.0 * in_place;
        }
        if target_to_obj < TARGET_RADIUS {
            reward = 10.0;
        }
        Evaluation {
            reward,
            success: target_to_obj <= TARGET_RADIUS,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.05)),
            grasp_success: f64::from(u8::from(
                tcp_opened > 0.0 && obj[2] - 0.03 > self.obj_init_pos[2],
            )),
            grasp_reward: grasped,
            in_place_reward: in_place,
            obj_to_target: target_to_obj,
            unscaled_reward: reward,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::tasks::testing::reset_obs;

    #[test]
    fn the_goal_box_is_the_stand_range_moved_to_the_hoop() {
        let (lo, hi) = SPEC.rand;
        let hoop = [0.0, -0.083, 0.25];
        for i in 0..3 {
            assert!((SPEC.goal.0[i] - (lo[3 + i] + hoop[i])).abs() < 2e-4);
            assert!((SPEC.goal.1[i] - (hi[3 + i] + hoop[i])).abs() < 2e-4);
        }
        assert_eq!(SPEC.hand_init_pos[1], f64::from(0.6_f32));
    }
    #[test]
    fn reset_puts_the_ball_and_the_hoop_where_rand_vec_says() {
        let v = [0.05, 0.65, 0.03, -0.05, 0.88, 0.0];
        let obs = reset_obs("basketball", &v);
        assert_eq!(&obs[4..7], &[v[0], v[1], BALL_Z]);
        let hoop = [v[3], v[4] - 0.083, 0.25];
        for i in 0..3 {
            assert!((obs[36 + i] - hoop[i]).abs() < 1e-12, "{obs:?}");
        }
    }
}
