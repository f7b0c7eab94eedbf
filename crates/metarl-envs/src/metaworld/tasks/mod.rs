//! The Meta-World tasks, one module each: its [`TaskSpec`] and its [`SawyerTask`]
//! implementation, written from the installed `metaworld` package's
//! `envs/sawyer_<name>_v3.py`. Adding one of the remaining ML45 / MT50 tasks is one module
//! here plus one arm in [`make`].

mod basketball;
mod peg_insert_side;
mod pick_place;
mod push;
mod reach;
mod shelf_place;
#[cfg(test)]
mod testing;

use super::sawyer::Sawyer;
use super::task::{SawyerTask, TaskSpec};
use metarl_core::{Error, Result};

/// Every task this build has, in Meta-World's alphabetical order of `ALL_V3_ENVIRONMENTS`.
pub const NAMES: &[&str] = &[
    "basketball",
    "peg-insert-side",
    "pick-place",
    "push",
    "reach",
    "shelf-place",
];

/// The scene and constants of task `name` (without `-v3`).
pub fn spec(name: &str) -> Result<&'static TaskSpec> {
    Ok(match canonical(name)? {
        "basketball" => basketball::spec(),
        "peg-insert-side" => peg_insert_side::spec(),
        "pick-place" => pick_place::spec(),
        "push" => push::spec(),
        "reach" => reach::spec(),
        "shelf-place" => shelf_place::spec(),
        _ => unreachable!("canonical only returns known names"),
    })
}

/// Task `name` on its loaded scene `sim`.
pub fn make(name: &str, sim: &Sawyer) -> Result<Box<dyn SawyerTask>> {
    Ok(match canonical(name)? {
        "basketball" => Box::new(basketball::Basketball::new(sim)?),
        "peg-insert-side" => Box::new(peg_insert_side::PegInsertSide::new(sim)?),
        "pick-place" => Box::new(pick_place::PickPlace::new(sim)?),
        "push" => Box::new(push::Push::new(sim)?),
        "reach" => Box::new(reach::Reach::new(sim)?),
        "shelf-place" => Box::new(shelf_place::ShelfPlace::new(sim)?),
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
