//! The Meta-World tasks, one module each: its [`TaskSpec`] and its [`SawyerTask`]
//! implementation, written from the installed `metaworld` package's
//! `envs/sawyer_<name>_v3.py`. Adding one of the remaining ML45 / MT50 tasks is one module
//! here plus one arm in [`make`].

mod basketball;
mod button_press_topdown;
mod door;
mod drawer;
mod lever_pull;
mod peg_insert_side;
mod pick_place;
mod push;
mod reach;
mod shelf_place;
mod sweep;
mod sweep_into;
#[cfg(test)]
mod testing;
mod window;

use super::sawyer::Sawyer;
use super::task::{SawyerTask, TaskSpec};
use metarl_core::{Error, Result};

/// Every task this build has, in Meta-World's alphabetical order of `ALL_V3_ENVIRONMENTS`.
pub const NAMES: &[&str] = &[
    "basketball",
    "button-press-topdown",
    "door-close",
    "door-open",
    "drawer-close",
    "drawer-open",
    "lever-pull",
    "peg-insert-side",
    "pick-place",
    "push",
    "reach",
    "shelf-place",
    "sweep",
    "sweep-into",
    "window-close",
    "window-open",
];

/// The scene and constants of task `name` (without `-v3`).
pub fn spec(name: &str) -> Result<&'static TaskSpec> {
    Ok(match canonical(name)? {
        "basketball" => basketball::spec(),
        "button-press-topdown" => button_press_topdown::spec(),
        "door-close" => door::close_spec(),
        "door-open" => door::open_spec(),
        "drawer-close" => drawer::close_spec(),
        "drawer-open" => drawer::open_spec(),
        "lever-pull" => lever_pull::spec(),
        "peg-insert-side" => peg_insert_side::spec(),
        "pick-place" => pick_place::spec(),
        "push" => push::spec(),
        "reach" => reach::spec(),
        "shelf-place" => shelf_place::spec(),
        "sweep" => sweep::spec(),
        "sweep-into" => sweep_into::spec(),
        "window-close" => window::close_spec(),
        "window-open" => window::open_spec(),
        _ => unreachable!("canonical only returns known names"),
    })
}

/// Task `name` on its loaded scene `sim`.
pub fn make(name: &str, sim: &Sawyer) -> Result<Box<dyn SawyerTask>> {
    Ok(match canonical(name)? {
        "basketball" => Box::new(basketball::Basketball::new(sim)?),
        "button-press-topdown" => Box::new(button_press_topdown::ButtonPressTopdown::new(sim)?),
        "door-close" => Box::new(door::Door::close(sim)?),
        "door-open" => Box::new(door::Door::open(sim)?),
        "drawer-close" => Box::new(drawer::Drawer::close(sim)?),
        "drawer-open" => Box::new(drawer::Drawer::open(sim)?),
        "lever-pull" => Box::new(lever_pull::LeverPull::new(sim)?),
        "peg-insert-side" => Box::new(peg_insert_side::PegInsertSide::new(sim)?),
        "pick-place" => Box::new(pick_place::PickPlace::new(sim)?),
        "push" => Box::new(push::Push::new(sim)?),
        "reach" => Box::new(reach::Reach::new(sim)?),
        "shelf-place" => Box::new(shelf_place::ShelfPlace::new(sim)?),
        "sweep" => Box::new(sweep::Sweep::new(sim)?),
        "sweep-into" => Box::new(sweep_into::SweepInto::new(sim)?),
        "window-close" => Box::new(window::Window::new(sim, window::Direction::Close)?),
        "window-open" => Box::new(window::Window::new(sim, window::Direction::Open)?),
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

/// Tests' shortcut: task `name` with parameters `rand_vec` (goal observable), reset; the
/// environment and its first observation.
#[cfg(test)]
pub(crate) fn reset_at(name: &str, rand_vec: &[f64]) -> (super::MetaWorld, [f64; 39]) {
    use metarl_core::Env;
    let config = super::MetaWorldConfig {
        task: name.into(),
        goal_observable: true,
        rand_vec: Some(rand_vec.to_vec()),
        ..Default::default()
    };
    let mut env = super::MetaWorld::new(&config).expect("the task builds");
    let mut obs = [0f32; 39];
    env.reset(None, &mut obs).expect("the task resets");
    let first = *env.observation_f64();
    (env, first)
}
