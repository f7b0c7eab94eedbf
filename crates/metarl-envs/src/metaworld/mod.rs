//! Meta-World (feature `mujoco`): Farama's Sawyer manipulation tasks written natively, step
//! for step the same as `metaworld` 3.1.1 on the same MuJoCo, with its benchmarks as task
//! sets and its evaluation protocol.
//!
//! Where the pieces are:
//! - `assets`: finding the scene files of the installed `metaworld` package (nothing is
//!   copied into this repository);
//! - `sawyer`: the arm every task shares (mocap-driven hand, gripper, frame skip, the
//!   18-value frame, the gripper-caging reward);
//! - `task`: what one task is ([`TaskSpec`], [`SawyerTask`]); `tasks/`: one module per task;
//! - `env`: [`MetaWorld`], a task as a metarl `Env` (the 39-D observation, truncation at 500
//!   steps, `info` as reward terms, `Task::MetaWorld` to switch variations and tasks);
//! - `benchmarks`: ML1, ML10, MT10 and the Team Grasp report's push protocol, the same
//!   variations as Meta-World's for the same seed (`numpy_rng` is NumPy's legacy stream they
//!   are drawn from); `reward`: Meta-World's reward shaping helpers;
//! - `evaluation`: Meta-World's meta-learning evaluation protocol (adaptation episodes, then
//!   evaluation episodes that end at the first success; success rate per task);
//! - `scene`: the scene in plain numbers (table, arm segments, gripper, objects, goal) for
//!   `metarl-draw`'s picture.
//!
//! `docs/metaworld.md` has the definitions, the parity tests and the deviations.

pub mod assets;
pub mod benchmarks;
mod env;
pub mod evaluation;
pub mod numpy_rng;
pub mod reward;
pub mod sawyer;
pub mod scene;
pub mod task;
pub mod tasks;

pub use env::{MAX_PATH_LENGTH, MetaWorld, MetaWorldConfig, OBS_DIM};
pub use task::{Evaluation, SawyerTask, TaskSpec};

use metarl_core::{Env, Error, Result};

/// Builds `metaworld` with options from a config's `[env]` section.
pub fn make(options: &toml::Table) -> Result<Box<dyn Env>> {
    let config: MetaWorldConfig =
        toml::Value::Table(options.clone())
            .try_into()
            .map_err(|e: toml::de::Error| {
                Error::Usage(format!(
                    "[env] options of `metaworld`: {}",
                    e.message().trim()
                ))
            })?;
    Ok(Box::new(MetaWorld::new(&config)?))
}
