//! MuJoCo locomotion (feature `mujoco`): `half-cheetah` and `ant` as Gymnasium's
//! HalfCheetah-v5 and Ant-v5, their morphology tasks (legs scaled by a factor, the robust-RL
//! seed's U[0.5, 2]) and the classic meta-RL tasks on the same bodies (`half-cheetah-vel`,
//! `half-cheetah-dir`, `ant-dir`, `ant-goal`).
//!
//! The models are metarl's own MJCF files (embedded, nothing is loaded at run time); leg
//! scaling edits the model spec and recompiles, so masses, inertias and collision bounds follow
//! the new lengths. `docs/envs.md` has the definitions and every deviation from Gymnasium.

mod env;
mod sim;
pub mod tasks;

pub use env::{
    BodyKind, Capsule, FRAME_SKIP, Kind, Locomotion, LocomotionConfig, NAMES, Objective,
    SCALE_LIMITS,
};
pub use sim::Leg;
pub(crate) use sim::install_log_handler;

use metarl_core::{Env, Error, Result};
use sim::BodyDef;

/// The cheetah's legs: back and front, each thigh, shin and foot.
pub const CHEETAH_LEGS: [Leg; 2] = [
    Leg {
        name: "back",
        geoms: &["bthigh", "bshin", "bfoot"],
        bodies: &["bshin", "bfoot"],
    },
    Leg {
        name: "front",
        geoms: &["fthigh", "fshin", "ffoot"],
        bodies: &["fshin", "ffoot"],
    },
];

/// The ant's legs in Ant-v5's body order, each hip segment, thigh and ankle.
pub const ANT_LEGS: [Leg; 4] = [
    Leg {
        name: "front_left",
        geoms: &["hip_geom_1", "thigh_geom_1", "ankle_geom_1"],
        bodies: &["thigh_1", "ankle_1"],
    },
    Leg {
        name: "front_right",
        geoms: &["hip_geom_2", "thigh_geom_2", "ankle_geom_2"],
        bodies: &["thigh_2", "ankle_2"],
    },
    Leg {
        name: "back",
        geoms: &["hip_geom_3", "thigh_geom_3", "ankle_geom_3"],
        bodies: &["thigh_3", "ankle_3"],
    },
    Leg {
        name: "right_back",
        geoms: &["hip_geom_4", "thigh_geom_4", "ankle_geom_4"],
        bodies: &["thigh_4", "ankle_4"],
    },
];

pub(crate) const CHEETAH: BodyDef = BodyDef {
    name: "half-cheetah",
    root: "torso",
    legs: &CHEETAH_LEGS,
    nu: 6,
    nq: 9,
};
pub(crate) const ANT: BodyDef = BodyDef {
    name: "ant",
    root: "torso",
    legs: &ANT_LEGS,
    nu: 8,
    nq: 15,
};

/// The MuJoCo version linked (`3.17.0`).
pub fn mujoco_version() -> &'static str {
    mujoco_rs::mujoco_version()
}

/// Builds the environment `name` (one of [`NAMES`]) with options from a config's `[env]`
/// section; unknown keys and bad values are errors naming the key.
pub fn make(name: &str, options: &toml::Table) -> Result<Box<dyn Env>> {
    let kind = Kind::from_name(name)?;
    let config: LocomotionConfig =
        toml::Value::Table(options.clone())
            .try_into()
            .map_err(|e: toml::de::Error| {
                Error::Usage(format!("[env] options of `{name}`: {}", e.message().trim()))
            })?;
    Ok(Box::new(Locomotion::new(kind, config)?))
}
