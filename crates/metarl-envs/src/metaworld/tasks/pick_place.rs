//! `pick-place-v3`: pick a puck up and carry it to a goal in the air.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, object_far_from_goal, one_object};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "pick-place",
    scene: "sawyer_pick_place_v3.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // Puck position, then goal position.
    rand: (
        &[-0.1, 0.6, 0.02, -0.1, 0.8, 0.05],
        &[0.1, 0.7, 0.02, 0.1, 0.9, 0.3],
    ),
    goal: ([-0.1, 0.8, 0.05], [0.1, 0.9, 0.3]),
    accepts: object_far_from_goal,
};

const TARGET_RADIUS: f64 = 0.05;

/// The pick-place task's per-episode state.
pub struct PickPlace {
    obj: usize,
    obj_geom: usize,
    goal_site: usize,
    target: [f64; 3],
    obj_init_pos: [f64; 3],
}

impl PickPlace {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(PickPlace {
            obj: sim.id(MjtObj::mjOBJ_BODY, "obj")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
        })
    }
}

impl SawyerTask for PickPlace {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        sim.reset_hand(SPEC.hand_init_pos, 50);
        // `fix_extreme_obj_pos` only reads the scene; its result is overwritten by the draw.
        self.target = [v[3], v[4], v[5]];
        self.obj_init_pos = [v[0], v[1], v[2]];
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
        let obj_to_target = norm3(sub3(obj, self.target));
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        let in_place = tolerance(
            obj_to_target,
            (0.0, TARGET_RADIUS),
            norm3(sub3(self.obj_init_pos, self.target)),
            Sigmoid::LongTail,
        );
        // Meta-World turns this term (and so the reward) into float32 when the gripper
        // action lies in (0, 1] and the hand cages the puck: `min(max(0, a), 1)` is then
        // the float32 `a` itself (even at 1), and NumPy 2 keeps `python float * float32` in
        // float32 inside `hamacher_product`. Here it stays float64; the parity harness
        // measures up to 1.2e-7 relative (4.8e-7 absolute) in those steps, 1e-16 elsewhere.
        let grasped = caging(sim, action, obj, self.obj_init_pos);
        let mut reward = hamacher_product(grasped, in_place);
        if tcp_to_obj < 0.02 && tcp_opened > 0.0 && obj[2] - 0.01 > self.obj_init_pos[2] {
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

/// Pick-place's own `_gripper_caging_reward` (it overrides the shared one, always with the
/// high-density average). Its y margins measure from `init_left_pad` / `init_right_pad`,
/// which Meta-World takes as `get_body_com(...)`: live views of the pads' current
/// positions, not copies. So the margins follow the pads, and that is what is computed
/// here. The pad-to-puck distances are signed (left pad minus puck, puck minus right pad).
pub(super) fn caging(sim: &Sawyer, action: &[f32; 4], obj: [f64; 3], obj_init: [f64; 3]) -> f64 {
    const PAD_SUCCESS_MARGIN: f64 = 0.05;
    const XZ_SUCCESS_MARGIN: f64 = 0.005;
    const OBJ_RADIUS: f64 = 0.015;
    let (left, right) = sim.pads();
    let side = |delta: f64, pad_y: f64| {
        let margin = ((obj[1] - pad_y).abs() - PAD_SUCCESS_MARGIN).abs();
        tolerance(
            delta,
            (OBJ_RADIUS, PAD_SUCCESS_MARGIN),
            margin,
            Sigmoid::LongTail,
        )
    };
    let right_caging = side(obj[1] - right[1], right[1]);
    let left_caging = side(left[1] - obj[1], left[1]);
    let y_caging = hamacher_product(left_caging, right_caging);
    let xz = |p: [f64; 3]| [p[0], 0.0, p[2]];
    let tcp = sim.tcp_center();
    let xz_margin = norm3(sub3(xz(obj_init), xz(sim.init_tcp))) - XZ_SUCCESS_MARGIN;
    let xz_caging = tolerance(
        norm3(sub3(xz(tcp), xz(obj))),
        (0.0, XZ_SUCCESS_MARGIN),
        xz_margin,
        Sigmoid::LongTail,
    );
    // `min(max(0, a), 1)`: the float32 action itself inside (0, 1].
    let closed = f64::from(action[3].clamp(0.0, 1.0));
    let caging = hamacher_product(y_caging, xz_caging);
    let gripping = if caging > 0.97 { closed } else { 0.0 };
    (hamacher_product(caging, gripping) + caging) / 2.0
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
        // The puck starts on the table: its height is not random.
        assert_eq!(lo[2], hi[2]);
    }
    #[test]
    fn reset_puts_the_puck_and_the_goal_where_rand_vec_says() {
        let v = [0.05, 0.65, 0.02, -0.05, 0.85, 0.2];
        let obs = reset_obs("pick-place", &v);
        assert_eq!(&obs[4..7], &v[..3]);
        assert_eq!(&obs[36..], &v[3..]);
    }
}
