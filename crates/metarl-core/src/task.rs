//! Tasks: plain, serialisable data that selects one MDP out of a family (a goal position, a set
//! of leg scales, a target velocity). Meta-learners pass them around without knowing what they
//! mean; only the environment interprets them.

use crate::Rng;
use serde::{Deserialize, Serialize};

/// One member of a task family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Task {
    /// The environment's only (or default) MDP.
    #[default]
    Default,
    /// Reach or navigate to a goal position.
    Goal {
        /// Goal coordinates (2-D or 3-D, in the environment's frame).
        position: Vec<f64>,
    },
    /// Morphology: scale factors for the legs (one for all, or one per leg).
    LegScale {
        /// Scale factors.
        scales: Vec<f64>,
    },
    /// Run at a target velocity.
    Velocity {
        /// Target forward velocity.
        target: f64,
    },
    /// Run in a direction: +1 forward, -1 backward, or an angle in radians for planar bodies.
    Direction {
        /// The direction.
        value: f64,
    },
    /// A Meta-World task variation: which task (`push`, `door-open`, ...) and its parameter
    /// vector (Meta-World's `rand_vec`: object and goal positions).
    MetaWorld {
        /// The task's name.
        task: String,
        /// Its parameters.
        rand_vec: Vec<f64>,
    },
}

impl Task {
    /// A short human-readable description, for error messages and logs.
    pub fn describe(&self) -> String {
        match self {
            Task::Default => "the default task".into(),
            Task::Goal { position } => format!("goal {position:?}"),
            Task::LegScale { scales } => format!("leg scales {scales:?}"),
            Task::Velocity { target } => format!("target velocity {target}"),
            Task::Direction { value } => format!("direction {value}"),
            Task::MetaWorld { task, rand_vec } => format!("Meta-World {task} {rand_vec:?}"),
        }
    }
}

/// A distribution over tasks that can be sampled with a seeded stream.
pub trait TaskDistribution: Send + Sync {
    /// Draws one task.
    fn sample(&self, rng: &mut Rng) -> Task;

    /// Draws `n` tasks.
    fn sample_n(&self, rng: &mut Rng, n: usize) -> Vec<Task> {
        (0..n).map(|_| self.sample(rng)).collect()
    }
}

/// A fixed, finite set of tasks; sampling picks one uniformly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSet {
    /// The tasks, in a stable order (the index is the task id).
    pub tasks: Vec<Task>,
}

impl TaskDistribution for TaskSet {
    fn sample(&self, rng: &mut Rng) -> Task {
        self.tasks[crate::rng::below(rng, self.tasks.len())].clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_round_trip_through_json() {
        let t = Task::Goal {
            position: vec![0.3, -0.1, 1.0],
        };
        let s = serde_json::to_string(&t).unwrap();
        assert_eq!(s, r#"{"kind":"goal","position":[0.3,-0.1,1.0]}"#);
        assert_eq!(serde_json::from_str::<Task>(&s).unwrap(), t);
    }
}
