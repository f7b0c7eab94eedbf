//! `sweep-v3`: sweep a block sideways off the table's edge (Meta-World's
//! `SawyerSweepEnvV3`). The task parameters place the block; the goal is beyond the edge at
//! the block's y.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{PadCaging, Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, any_vector};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

static SPEC: TaskSpec = TaskSpec {
    name: "sweep",
    scene: "sawyer_sweep_v3.xml",
    hand: ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]),
    mocap: None,
    hand_init_pos: [0.0, 0.6, 0.2],
    // The block's position; its height is replaced by `OBJ_Z`.
    rand: (&[-0.1, 0.6, 0.02], &[0.1, 0.7, 0.02]),
    goal: ([0.49, 0.6, 0.0], [0.51, 0.7, 0.02]),
    accepts: any_vector,
};

/// The goal (`self.goal`); its y becomes the block's.
const GOAL: [f64; 3] = [0.5, 0.65, 0.01];
/// The block's height at reset (`init_config["obj_init_pos"][-1]`).
const OBJ_Z: f64 = 0.02;
/// `OBJ_RADIUS`.
const OBJ_RADIUS: f64 = 0.02;
const TARGET_RADIUS: f64 = 0.05;

/// The sweep task's per-episode state.
pub struct Sweep {
    obj: usize,
    obj_geom: usize,
    goal_site: usize,
    target: [f64; 3],
    obj_init_pos: [f64; 3],
}

impl Sweep {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(Sweep {
            obj: sim.id(MjtObj::mjOBJ_BODY, "obj")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            target: [0.0; 3],
            obj_init_pos: [0.0; 3],
        })
    }

    /// Sweep's own `_gripper_caging_reward`: the pad-pair caging several tasks share, with
    /// sweep's margins.
    fn caging(&self, sim: &Sawyer, obj: [f64; 3]) -> f64 {
        sim.pad_caging_reward(
            obj,
            &PadCaging {
                obj_init_pos: self.obj_init_pos,
                obj_radius: OBJ_RADIUS,
                grip_margin: OBJ_RADIUS + 0.01,
                xz_margin: 0.005,
            },
        )
    }
}

impl SawyerTask for Sweep {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        sim.reset_hand(SPEC.hand_init_pos, 50);
        self.target = [GOAL[0], v[1], GOAL[2]];
        self.obj_init_pos = [v[0], v[1], OBJ_Z];
        sim.set_obj_xyz(self.obj_init_pos);
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&sim.body_xpos(self.obj));
        // The body's `xquat` as MuJoCo keeps it (w, x, y, z), as `_get_quat_objects` gives it.
        out[3..7].copy_from_slice(&sim.body_xquat(self.obj));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], _action: &[f32; 4]) -> Evaluation {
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
        // Sweep's caging reward ignores the gripper action, so no float32 enters here.
        let grasped = self.caging(sim, obj);
        let reward = if obj_to_target < TARGET_RADIUS {
            10.0
        } else {
            2.0 * grasped + 6.0 * hamacher_product(grasped, in_place)
        };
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
    use crate::metaworld::assets;

    #[test]
    fn the_goal_box_holds_every_goal() {
        let (lo, hi) = SPEC.goal;
        for y in [SPEC.rand.0[1], SPEC.rand.1[1]] {
            let t = [GOAL[0], y, GOAL[2]];
            assert!((0..3).all(|i| lo[i] <= t[i] && t[i] <= hi[i]), "{t:?}");
        }
    }

    #[test]
    fn reset_puts_the_block_where_the_parameters_say() {
        let scene = assets::scene(SPEC.scene).unwrap();
        let mut sim = Sawyer::load(&scene, SPEC.mocap_bounds()).unwrap();
        let mut task = Sweep::new(&sim).unwrap();
        let v = [0.03, 0.66, 0.02];
        sim.reset_data();
        task.reset(&mut sim, &v).unwrap();
        assert_eq!(&task.objects(&sim)[..3], &[v[0], v[1], OBJ_Z]);
        assert_eq!(task.target(), [0.5, v[1], 0.01]);
    }
}
