//! Meta-World's benchmarks as task sets: ML1 (one task, 50 training and 50 test
//! variations), ML10 (10 training tasks, 5 held out), MT10, and the Team Grasp report's ML1
//! push protocol (five fixed training goals, freshly sampled test goals).
//!
//! The variations are Meta-World's own for the same benchmark seed: `_make_tasks` seeds
//! NumPy's global stream with it, then for each task resets a fresh environment 50 times and
//! keeps each reset's parameter vector. Every reset runs `reset_model` twice (once before
//! `mj_resetData`, once after), so two vectors are drawn per reset and the second is kept;
//! [`variations`] draws the same way without simulating anything.
//!
//! ML1's test variations come from seed + 1, as in `metaworld.ML1`. (In metaworld 3.1.1 the
//! Gymnasium ids `Meta-World/ML1-train` and `Meta-World/ML1-test` are registered by a lambda
//! in a loop that reads the loop variable late, so both build the *test* split; the
//! `metaworld.ML1` class itself is right, and its train split is what is followed here.)

use super::numpy_rng::LegacyRandomState;
use super::task::draw;
use super::tasks;
use metarl_core::{Error, Result, Task};

/// Variations per task (`_N_GOALS`).
pub const N_GOALS: usize = 50;

/// ML10's training tasks, in Meta-World's order.
pub const ML10_TRAIN: [&str; 10] = [
    "reach",
    "push",
    "pick-place",
    "door-open",
    "drawer-close",
    "button-press-topdown",
    "peg-insert-side",
    "window-open",
    "sweep",
    "basketball",
];

/// ML10's held-out test tasks.
pub const ML10_TEST: [&str; 5] = [
    "drawer-open",
    "door-close",
    "shelf-place",
    "sweep-into",
    "lever-pull",
];

/// MT10's tasks, in Meta-World's order.
pub const MT10: [&str; 10] = [
    "reach",
    "push",
    "pick-place",
    "door-open",
    "drawer-open",
    "drawer-close",
    "button-press-topdown",
    "peg-insert-side",
    "window-open",
    "window-close",
];

/// A benchmark's tasks: what to train on and what to test on.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskSets {
    /// Training variations, task by task in the benchmark's order.
    pub train: Vec<Task>,
    /// Test variations (empty for the MT benchmarks).
    pub test: Vec<Task>,
}

/// `N_GOALS` parameter vectors of each of `names`, drawn in order from one stream seeded
/// with `seed`, as `_make_tasks` draws them.
pub fn variations(names: &[&str], seed: u32) -> Result<Vec<Task>> {
    let mut rng = LegacyRandomState::new(seed);
    let mut out = Vec::with_capacity(names.len() * N_GOALS);
    for &name in names {
        let name = tasks::canonical(name)?;
        let spec = tasks::spec(name)?;
        let mut seen: Vec<Vec<f64>> = Vec::with_capacity(N_GOALS);
        for _ in 0..N_GOALS {
            // reset_model before mj_resetData, then after it: the second draw is kept.
            let _ = draw(spec, &mut rng);
            let v = draw(spec, &mut rng);
            seen.push(v);
        }
        let mut sorted = seen.clone();
        sorted.sort_by(|a, b| a.partial_cmp(b).expect("draws are finite"));
        sorted.dedup();
        if sorted.len() != N_GOALS {
            return Err(Error::Usage(format!(
                "Meta-World {name}: only {} of {N_GOALS} variations are distinct for seed {seed}",
                sorted.len()
            )));
        }
        out.extend(seen.into_iter().map(|rand_vec| Task::MetaWorld {
            task: name.into(),
            rand_vec,
        }));
    }
    Ok(out)
}

/// The parameter vectors of ML1's 50 training variations of `task` for `seed`.
pub fn ml1_variations(task: &str, seed: u32) -> Result<Vec<Vec<f64>>> {
    Ok(variations(&[task], seed)?
        .into_iter()
        .map(|t| match t {
            Task::MetaWorld { rand_vec, .. } => rand_vec,
            _ => unreachable!("variations builds Meta-World tasks"),
        })
        .collect())
}

/// `metaworld.ML1(task, seed)`: training variations from `seed`, test ones from `seed + 1`.
pub fn ml1(task: &str, seed: u32) -> Result<TaskSets> {
    Ok(TaskSets {
        train: variations(&[task], seed)?,
        test: variations(&[task], seed.wrapping_add(1))?,
    })
}

/// `metaworld.ML10(seed)`: both splits drawn from `seed`, each from a fresh stream.
pub fn ml10(seed: u32) -> Result<TaskSets> {
    Ok(TaskSets {
        train: variations(&ML10_TRAIN, seed)?,
        test: variations(&ML10_TEST, seed)?,
    })
}

/// `metaworld.MT10(seed)` (its tasks show the goal: build the envs with `goal_observable`).
pub fn mt10(seed: u32) -> Result<TaskSets> {
    Ok(TaskSets {
        train: variations(&MT10, seed)?,
        test: Vec::new(),
    })
}

/// The Team Grasp report's protocol on ML1 push: the first five of ML1's training goals
/// for meta-training, ML1's 50 test goals (freshly sampled, never trained on) for
/// fine-tuning and evaluation.
pub fn grasp_push(seed: u32) -> Result<TaskSets> {
    let mut sets = ml1("push", seed)?;
    sets.train.truncate(5);
    Ok(sets)
}
