//! The Meta-World tasks, one module each: its [`TaskSpec`] and its [`SawyerTask`]
//! implementation, written from the installed `metaworld` package's
//! `envs/sawyer_<name>_v3.py`. Adding one of the remaining ML45 / MT50 tasks is one module
//! here plus one arm in [`make`].

mod door;
mod drawer;
mod push;
mod reach;
mod sweep;

use super::sawyer::Sawyer;
use super::task::{SawyerTask, TaskSpec};
use metarl_core::{Error, Result};

/// Every task this build has, in Meta-World's alphabetical order of `ALL_V3_ENVIRONMENTS`.
pub const NAMES: &[&str] = &[
    "door-close",
    "door-open",
    "drawer-close",
    "drawer-open",
    "push",
    "reach",
    "sweep",
];

/// The scene and constants of task `name` (without `-v3`).
pub fn spec(name: &str) -> Result<&'static TaskSpec> {
    Ok(match canonical(name)? {
        "door-close" => door::close_spec(),
        "door-open" => door::open_spec(),
        "drawer-close" => drawer::close_spec(),
        "drawer-open" => drawer::open_spec(),
        "push" => push::spec(),
        "reach" => reach::spec(),
        "sweep" => sweep::spec(),
        _ => unreachable!("canonical only returns known names"),
    })
}

/// Task `name` on its loaded scene `sim`.
pub fn make(name: &str, sim: &Sawyer) -> Result<Box<dyn SawyerTask>> {
    Ok(match canonical(name)? {
        "door-close" => Box::new(door::Door::close(sim)?),
        "door-open" => Box::new(door::Door::open(sim)?),
        "drawer-close" => Box::new(drawer::Drawer::close(sim)?),
        "drawer-open" => Box::new(drawer::Drawer::open(sim)?),
        "push" => Box::new(push::Push::new(sim)?),
        "reach" => Box::new(reach::Reach::new(sim)?),
        "sweep" => Box::new(sweep::Sweep::new(sim)?),
        _ => unreachable!("canonical only returns known names"),
    })
}

/// The known spelling of `name`: Meta-World's (`push-v3`) or metarl's (`push`).
pub fn canonical(name: &str) -> Result<&'static str> {
    let bare = name.strip_suffix("-v3").unwrap_or(name);
    NAMES.iter().copied().find(|n| *n == bare).ok_or_else(|| {
        Error::invalid(
            "task",
            name,
            format!("one of the Meta-World tasks {}", NAMES.join(", ")),
        )
    })
}
