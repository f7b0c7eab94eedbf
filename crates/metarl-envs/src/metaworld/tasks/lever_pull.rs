//! `lever-pull-v3`: swing a lever up from horizontal to vertical with the arm's shoulder.
//!
//! The lever is a model body placed at `rand_vec`. Meta-World writes its position after
//! `_reset_hand` and reads the lever's site without a fresh `mj_forward`; its `reset` runs
//! `reset_model` twice, so in the run that counts the hand was held (and the site computed)
//! with the lever already in place. Writing the position first here is that run.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, any_vector};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;
use std::f64::consts::PI;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

const HAND: ([f64; 3], [f64; 3]) = ([-0.5, 0.40, -0.15], [0.5, 1.0, 0.5]);

static SPEC: TaskSpec = TaskSpec {
    name: "lever-pull",
    scene: "sawyer_lever_pull.xml",
    hand: HAND,
    mocap: None,
    // Meta-World stores this one as float32.
    hand_init_pos: [0.0, 0.4_f32 as f64, 0.2_f32 as f64],
    // The lever base's position.
    rand: (&[-0.1, 0.7, 0.0], &[0.1, 0.8, 0.0]),
    goal: HAND,
    accepts: any_vector,
};

/// `LEVER_RADIUS`: from the axis to the lever's tip.
const LEVER_RADIUS: f64 = 0.2;
/// From the hand to the arm's shoulder, the part that pushes the lever up.
const SHOULDER_OFFSET: [f64; 3] = [0.0, 0.055, 0.07];
/// De-emphasises the y error so the shoulder gets under the lever before pushing.
const SHOULDER_SCALE: [f64; 3] = [4.0, 1.0, 4.0];

/// The lever-pull task's per-episode state.
pub struct LeverPull {
    lever: usize,
    lever_start: usize,
    obj_geom: usize,
    goal_site: usize,
    /// `qpos` address of the lever's hinge `LeverAxis`.
    axis: usize,
    target: [f64; 3],
    /// Where the lever's tip is at rest (`_lever_pos_init`).
    lever_pos_init: [f64; 3],
}

impl LeverPull {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        let joint = sim.id(MjtObj::mjOBJ_JOINT, "LeverAxis")?;
        Ok(LeverPull {
            lever: sim.id(MjtObj::mjOBJ_BODY, "lever")?,
            lever_start: sim.id(MjtObj::mjOBJ_SITE, "leverStart")?,
            obj_geom: sim.id(MjtObj::mjOBJ_GEOM, "objGeom")?,
            goal_site: sim.id(MjtObj::mjOBJ_SITE, "goal")?,
            axis: sim.model().jnt_qposadr()[joint] as usize,
            target: [0.0; 3],
            lever_pos_init: [0.0; 3],
        })
    }
}

/// `(gripper + offset - lever) * scale`, element by element.
fn shoulder_to(gripper: [f64; 3], lever: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| (gripper[i] + SHOULDER_OFFSET[i] - lever[i]) * SHOULDER_SCALE[i])
}

impl SawyerTask for LeverPull {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        let base = [v[0], v[1], v[2]];
        sim.model_mut().body_pos_mut()[self.lever] = base;
        sim.reset_hand(SPEC.hand_init_pos, 50);
        let tip = [0.12, -LEVER_RADIUS, 0.25];
        let up = [0.12, 0.0, 0.25 + LEVER_RADIUS];
        self.lever_pos_init = std::array::from_fn(|i| base[i] + tip[i]);
        self.target = std::array::from_fn(|i| base[i] + up[i]);
        sim.model_mut().site_pos_mut()[self.goal_site] = self.target;
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&sim.site_xpos(self.lever_start));
        out[3..7].copy_from_slice(&sim.geom_quat(self.obj_geom));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], _action: &[f32; 4]) -> Evaluation {
        let gripper = [obs[0], obs[1], obs[2]];
        let lever = [obs[4], obs[5], obs[6]];
        let shoulder_to_lever = norm3(shoulder_to(gripper, lever));
        let shoulder_to_lever_init = norm3(shoulder_to(sim.init_tcp, self.lever_pos_init));
        // A hint only: measured against lifting the lever itself it is worth little.
        let ready_to_lift = tolerance(
            shoulder_to_lever,
            (0.0, 0.02),
            shoulder_to_lever_init,
            Sigmoid::LongTail,
        );
        let lever_angle = -sim.data().qpos()[self.axis];
        let lever_error = (lever_angle - PI / 2.0).abs();
        // The margin: 15 degrees above horizontal, below which movement is likely accidental.
        let lever_engagement = tolerance(
            lever_error,
            (0.0, PI / 48.0),
            PI / 2.0 - PI / 12.0,
            Sigmoid::LongTail,
        );
        let obj_to_target = norm3(sub3(lever, self.target));
        let in_place_margin = norm3(sub3(self.lever_pos_init, self.target));
        let in_place = tolerance(
            obj_to_target,
            (0.0, 0.04),
            in_place_margin,
            Sigmoid::LongTail,
        );
        let reward = 10.0 * hamacher_product(ready_to_lift, in_place);
        Evaluation {
            reward,
            success: lever_error <= PI / 24.0,
            near_object: f64::from(u8::from(shoulder_to_lever < 0.03)),
            grasp_success: f64::from(u8::from(ready_to_lift > 0.9)),
            grasp_reward: ready_to_lift,
            in_place_reward: lever_engagement,
            obj_to_target: shoulder_to_lever,
            unscaled_reward: reward,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::tasks::reset_at;

    #[test]
    fn the_goal_is_above_the_axis_and_the_tip_starts_level_with_it() {
        let v = [0.03, 0.75, 0.0];
        let (env, obs) = reset_at("lever-pull", &v);
        assert_eq!(env.goal(), [v[0] + 0.12, v[1], v[2] + 0.45]);
        // The tip rests pointing at the arm, 0.2 m from the axis at 0.25 m height.
        let tip = [v[0] + 0.12, v[1] - LEVER_RADIUS, v[2] + 0.25];
        assert!(norm3(sub3([obs[4], obs[5], obs[6]], tip)) < 1e-3, "{obs:?}");
    }
}
