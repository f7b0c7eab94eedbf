//! Helpers for the task modules' tests.

use crate::metaworld::{MetaWorld, MetaWorldConfig};
use metarl_core::Env;

/// The reset observation (goal visible, float64) of `task` for parameters `v`.
pub(super) fn reset_obs(task: &str, v: &[f64]) -> [f64; 39] {
    let mut env = MetaWorld::new(&MetaWorldConfig {
        task: task.into(),
        goal_observable: true,
        rand_vec: Some(v.to_vec()),
        ..Default::default()
    })
    .expect("the scene loads");
    env.reset(None, &mut [0.0; 39]).expect("reset");
    *env.observation_f64()
}
