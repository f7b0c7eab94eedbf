//! metarl environments: gridworlds for tabular learning, classic control (`pendulum`,
//! `cartpole`), 2-D point navigation (`nav2d`) and the Franka Panda reach arm (`reach`,
//! `point3d`).

pub mod cartpole;
pub mod gridworld;
#[cfg(feature = "mujoco")]
pub mod metaworld;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod nav2d;
pub mod pendulum;
pub mod reach;
pub mod registry;
