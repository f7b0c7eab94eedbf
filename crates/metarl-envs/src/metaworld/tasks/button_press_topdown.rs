//! `button-press-topdown-v3`: press a button down from above.
//!
//! The box holding the button is a model body placed at `rand_vec`. Meta-World writes its
//! position after `_reset_hand`, but its `reset` runs `reset_model` twice, so the run that
//! counts holds the hand with the box already where `rand_vec` puts it; writing it first
//! here is that run.

use crate::metaworld::reward::{Sigmoid, hamacher_product, tolerance};
use crate::metaworld::sawyer::{Sawyer, norm3, sub3};
use crate::metaworld::task::{Evaluation, SawyerTask, TaskSpec, any_vector};
use metarl_core::Result;
use mujoco_rs::prelude::MjtObj;

pub(super) fn spec() -> &'static TaskSpec {
    &SPEC
}

const HAND: ([f64; 3], [f64; 3]) = ([-0.5, 0.40, 0.05], [0.5, 1.0, 0.5]);

static SPEC: TaskSpec = TaskSpec {
    name: "button-press-topdown",
    scene: "sawyer_button_press_topdown.xml",
    hand: HAND,
    mocap: None,
    // Meta-World stores this one as float32.
    hand_init_pos: [0.0, 0.4_f32 as f64, 0.2_f32 as f64],
    // The box's position.
    rand: (&[-0.1, 0.8, 0.115], &[0.1, 0.9, 0.115]),
    goal: HAND,
    accepts: any_vector,
};

/// The observed button position is the button body's origin raised to its top.
const BUTTON_TOP: f64 = 0.193;

/// The button-press-topdown task's per-episode state.
pub struct ButtonPressTopdown {
    box_body: usize,
    button: usize,
    hole: usize,
    button_start: usize,
    target: [f64; 3],
    /// Height from the unpressed button to the target (`_obj_to_target_init`).
    obj_to_target_init: f64,
}

impl ButtonPressTopdown {
    /// The task on a loaded scene.
    pub fn new(sim: &Sawyer) -> Result<Self> {
        Ok(ButtonPressTopdown {
            box_body: sim.id(MjtObj::mjOBJ_BODY, "box")?,
            button: sim.id(MjtObj::mjOBJ_BODY, "button")?,
            hole: sim.id(MjtObj::mjOBJ_SITE, "hole")?,
            button_start: sim.id(MjtObj::mjOBJ_SITE, "buttonStart")?,
            target: [0.0; 3],
            obj_to_target_init: 0.0,
        })
    }
}

impl SawyerTask for ButtonPressTopdown {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn reset(&mut self, sim: &mut Sawyer, v: &[f64]) -> Result<()> {
        sim.model_mut().body_pos_mut()[self.box_body] = [v[0], v[1], v[2]];
        sim.reset_hand(SPEC.hand_init_pos, 50);
        sim.forward();
        self.target = sim.site_xpos(self.hole);
        self.obj_to_target_init = (self.target[2] - sim.site_xpos(self.button_start)[2]).abs();
        Ok(())
    }

    fn objects(&self, sim: &Sawyer) -> [f64; 14] {
        let p = sim.body_xpos(self.button);
        let mut out = [0.0; 14];
        out[..3].copy_from_slice(&[p[0] + 0.0, p[1] + 0.0, p[2] + BUTTON_TOP]);
        // This task shows the body's quaternion as MuJoCo stores it (w, x, y, z).
        out[3..7].copy_from_slice(&sim.body_xquat(self.button));
        out
    }

    fn target(&self) -> [f64; 3] {
        self.target
    }

    fn evaluate(&self, sim: &Sawyer, obs: &[f64; 39], _action: &[f32; 4]) -> Evaluation {
        let obj = [obs[4], obs[5], obs[6]];
        let tcp_to_obj = norm3(sub3(obj, sim.tcp_center()));
        // Meta-World measures the margin from the button's current position.
        let tcp_to_obj_init = norm3(sub3(obj, sim.init_tcp));
        let obj_to_target = (self.target[2] - obj[2]).abs();
        let tcp_closed = 1.0 - obs[3];
        let near_button = tolerance(tcp_to_obj, (0.0, 0.01), tcp_to_obj_init, Sigmoid::LongTail);
        let button_pressed = tolerance(
            obj_to_target,
            (0.0, 0.005),
            self.obj_to_target_init,
            Sigmoid::LongTail,
        );
        let mut reward = 5.0 * hamacher_product(tcp_closed, near_button);
        if tcp_to_obj <= 0.03 {
            reward += 5.0 * button_pressed;
        }
        Evaluation {
            reward,
            success: obj_to_target <= 0.024,
            near_object: f64::from(u8::from(tcp_to_obj <= 0.05)),
            grasp_success: f64::from(u8::from(obs[3] > 0.0)),
            grasp_reward: near_button,
            in_place_reward: button_pressed,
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
    fn the_button_and_its_target_move_with_the_box() {
        let (lo, hi) = SPEC.rand;
        assert!((0..3).all(|i| SPEC.goal.0[i] <= lo[i] && hi[i] <= SPEC.goal.1[i]));
        let mut offsets = Vec::new();
        for v in [[-0.05, 0.82, 0.115], [0.07, 0.88, 0.115]] {
            let (env, obs) = reset_at("button-press-topdown", &v);
            // The button sits over the box's origin, its top 0.193 m above the box.
            assert_eq!(obs[4], v[0]);
            assert!((obs[5] - v[1]).abs() < 1e-5 && (obs[6] - v[2] - 0.193).abs() < 1e-3);
            offsets.push(sub3(env.goal(), v));
        }
        assert!((0..3).all(|i| (offsets[0][i] - offsets[1][i]).abs() < 1e-12));
        // The hole is 0.1 m above the box, where the pressed button's top ends up.
        assert!((offsets[0][2] - 0.1).abs() < 1e-5, "{offsets:?}");
    }
}
