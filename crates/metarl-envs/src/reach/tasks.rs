//! Reach tasks: a task is a target position, [`Task::Goal`] with three world coordinates.
//!
//! Built-in sets: `train` (the report's 10 targets), `test` (its 5 fixed targets plus 5 sampled
//! through forward kinematics from [`TEST_SAMPLE_SEED`]) and `random` ([`RandomGoals`]). A
//! custom set comes from a TOML or JSON file ([`load_targets`]); check it with
//! [`check_all_reachable`] before training, so an unreachable target is reported up front.

use super::config::ReachConfig;
use super::kinematics::{
    self, DOF, IkOptions, JOINT_LOWER, JOINT_UPPER, Joints, Mat3, READY_POSE, Vec3,
};
use metarl_core::rng::{rng_from, unit_f64};
use metarl_core::task::{TaskDistribution, TaskSet};
use metarl_core::{Error, Result, Rng, Task};
use std::path::Path;

/// The report's 10 training targets (Team-Grasp/idl-project, world frame, m).
pub const TRAIN_TARGETS: [Vec3; 10] = [
    [0.41070282, -0.03492617, 1.0488075],
    [0.41892517, -0.22750987, 1.061908],
    [0.14243242, -0.06317406, 0.8563684],
    [0.38756776, -0.13891503, 1.0362707],
    [0.33909896, 0.15469943, 1.0564715],
    [0.15442285, -0.28426912, 1.1886301],
    [0.42248863, 0.02023844, 1.0861320],
    [0.14930376, 0.00653961, 0.7940585],
    [0.15692492, 0.24195677, 1.1235185],
    [0.14727633, -0.21228942, 1.0185342],
];

/// The report's 5 fixed test targets: (0.3, y, 1.0) for y in -0.2..=0.2.
pub const TEST_FIXED_TARGETS: [Vec3; 5] = [
    [0.3, -0.2, 1.0],
    [0.3, -0.1, 1.0],
    [0.3, 0.0, 1.0],
    [0.3, 0.1, 1.0],
    [0.3, 0.2, 1.0],
];

/// Seed of the 5 FK-sampled test targets that make the report's 10 test tasks.
pub const TEST_SAMPLE_SEED: u64 = 12345;

/// Number of FK-sampled test targets.
pub const TEST_SAMPLED: usize = 5;

/// Lower corner of the box random goals (and distractors) are spawned in: the region the
/// report's targets come from (x 0.14-0.42, y -0.28-0.24, z 0.79-1.19), slightly padded.
pub const SPAWN_MIN: Vec3 = [0.1, -0.3, 0.78];
/// Upper corner of the spawn box.
pub const SPAWN_MAX: Vec3 = [0.45, 0.3, 1.2];

/// A goal task at `p`.
pub fn goal_task(p: Vec3) -> Task {
    Task::Goal {
        position: p.to_vec(),
    }
}

/// The target of a goal task with three finite coordinates; anything else is an error that
/// says what was given.
pub fn target_of(task: &Task, env: &str) -> Result<Vec3> {
    match task {
        Task::Goal { position }
            if position.len() == 3 && position.iter().all(|v| v.is_finite()) =>
        {
            Ok([position[0], position[1], position[2]])
        }
        Task::Goal { position } => Err(Error::Usage(format!(
            "environment `{env}` takes goals with 3 finite coordinates (x, y, z in m); got {position:?}"
        ))),
        other => Err(Error::Usage(format!(
            "environment `{env}` takes goal tasks (kind = \"goal\", position = [x, y, z]); got {}",
            other.describe()
        ))),
    }
}

/// A fixed task set from a list of targets.
pub fn task_set(targets: &[Vec3]) -> TaskSet {
    TaskSet {
        tasks: targets.iter().map(|p| goal_task(*p)).collect(),
    }
}

/// The 10 test targets: the 5 fixed ones, then 5 drawn by [`RandomGoals`] from
/// [`TEST_SAMPLE_SEED`].
pub fn test_targets() -> Vec<Vec3> {
    let mut v = TEST_FIXED_TARGETS.to_vec();
    let mut rng = rng_from(TEST_SAMPLE_SEED);
    let goals = RandomGoals::default();
    v.extend((0..TEST_SAMPLED).map(|_| goals.sample_target(&mut rng)));
    v
}

/// Random goals as the report drew them: joint angles uniform within the limits, pushed through
/// forward kinematics; a draw is kept when the fingertip lands in the spawn box, the arm is
/// collision-free there, and the arm can reach the point from the ready pose with the gripper
/// held pointing down (so every goal is reachable in the environment's sense).
#[derive(Clone, Debug, PartialEq)]
pub struct RandomGoals {
    min: Vec3,
    max: Vec3,
}

impl Default for RandomGoals {
    fn default() -> Self {
        RandomGoals {
            min: SPAWN_MIN,
            max: SPAWN_MAX,
        }
    }
}

/// Draws per sample before [`RandomGoals`] gives up on its box.
const MAX_DRAWS: usize = 200_000;

impl RandomGoals {
    /// Goals in the box `[min, max]` (world frame); the box must contain reachable points.
    pub fn new(min: Vec3, max: Vec3) -> Result<Self> {
        for i in 0..3 {
            if !(min[i].is_finite() && max[i].is_finite() && min[i] < max[i]) {
                return Err(Error::invalid(
                    format!("goal_box[{i}]"),
                    format!("{} .. {}", min[i], max[i]),
                    "finite bounds with min < max",
                ));
            }
        }
        let g = RandomGoals { min, max };
        if g.try_sample(&mut rng_from(0)).is_none() {
            return Err(Error::invalid(
                "goal_box",
                format!("{min:?} .. {max:?}"),
                "a box that contains reachable points",
            ));
        }
        Ok(g)
    }

    /// The box goals are drawn from.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (self.min, self.max)
    }

    /// Draws one target. Deterministic in `rng`.
    pub fn sample_target(&self, rng: &mut Rng) -> Vec3 {
        // `new` checked that the box holds reachable points, so this fallback is never taken in
        // practice; it keeps sampling total rather than panicking.
        self.try_sample(rng)
            .unwrap_or_else(|| kinematics::tip_pose(&READY_POSE).position)
    }

    fn try_sample(&self, rng: &mut Rng) -> Option<Vec3> {
        let hold = ready_orientation();
        for _ in 0..MAX_DRAWS {
            let q = uniform_joints(rng);
            let frames = kinematics::forward(&q);
            let p = frames.tip.position;
            let inside = (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i]);
            if inside
                && kinematics::collision(&frames).is_none()
                && reach_from(&READY_POSE, &p, &hold).is_ok()
            {
                return Some(p);
            }
        }
        None
    }
}

impl TaskDistribution for RandomGoals {
    fn sample(&self, rng: &mut Rng) -> Task {
        goal_task(self.sample_target(rng))
    }
}

/// Joint angles uniform within the limits.
pub fn uniform_joints(rng: &mut Rng) -> Joints {
    let mut q = [0.0; DOF];
    for (i, qi) in q.iter_mut().enumerate() {
        *qi = JOINT_LOWER[i] + unit_f64(rng) * (JOINT_UPPER[i] - JOINT_LOWER[i]);
    }
    q
}

/// The fingertip orientation of the ready pose (gripper pointing straight down), which the
/// environment holds while it moves.
pub fn ready_orientation() -> Mat3 {
    kinematics::tip_pose(&READY_POSE).rotation
}

/// Why a target cannot be reached.
#[derive(Clone, Debug, PartialEq)]
pub enum Unreachable {
    /// Outside the workspace box.
    OutsideWorkspace,
    /// No IK start converged to it with the gripper pointing down within the joint limits and
    /// without collision.
    NoSolution {
        /// Smallest remaining position error over the starts that did not converge (m);
        /// infinite when every start converged to an illegal configuration.
        closest: f64,
    },
}

impl std::fmt::Display for Unreachable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unreachable::OutsideWorkspace => write!(f, "outside the workspace box"),
            Unreachable::NoSolution { closest } if closest.is_finite() => write!(
                f,
                "no collision-free IK solution within the joint limits with the gripper pointing down \
                 (closest approach {:.1} mm)",
                closest * 1000.0
            ),
            Unreachable::NoSolution { .. } => write!(
                f,
                "IK reaches it only outside the joint limits or in collision with the table or base"
            ),
        }
    }
}

/// Number of IK starts tried by [`check_reachable`]: the ready pose, then perturbations of it.
pub const REACH_STARTS: usize = 8;

/// Whether the arm can hold its fingertip at `target` with the gripper pointing down, within
/// the joint limits, collision-free and inside the workspace of `config`. Tries IK from the
/// ready pose and from [`REACH_STARTS`]` - 1` fixed perturbations of it; returns the joint
/// solution.
pub fn check_reachable(
    target: &Vec3,
    config: &ReachConfig,
) -> std::result::Result<Joints, Unreachable> {
    if !config.in_workspace(target) {
        return Err(Unreachable::OutsideWorkspace);
    }
    let hold = ready_orientation();
    let mut closest = f64::INFINITY;
    // A fixed stream: the answer for a target must not depend on anything but the target.
    let mut rng = rng_from(0x0052_4541_4348);
    for start in 0..REACH_STARTS {
        let mut q0 = READY_POSE;
        if start > 0 {
            for (i, qi) in q0.iter_mut().enumerate() {
                *qi = (*qi + (unit_f64(&mut rng) - 0.5)).clamp(JOINT_LOWER[i], JOINT_UPPER[i]);
            }
        }
        match reach_from(&q0, target, &hold) {
            Ok(q) => return Ok(q),
            Err(Some(e)) => closest = closest.min(e),
            Err(None) => {}
        }
    }
    Err(Unreachable::NoSolution { closest })
}

/// One IK attempt; `Err` carries the remaining position error, or `None` when IK converged to
/// a configuration outside the limits or in collision.
fn reach_from(q0: &Joints, target: &Vec3, hold: &Mat3) -> std::result::Result<Joints, Option<f64>> {
    let s = kinematics::solve_ik(q0, target, Some(hold), &IkOptions::far());
    let legal =
        kinematics::limit_violation(&s.q).is_none() && kinematics::collision(&s.frames).is_none();
    match (s.converged, legal) {
        (true, true) => Ok(s.q),
        (true, false) => Err(None),
        (false, _) => Err(Some(s.position_error)),
    }
}

/// Checks every target of a set; the error names each unreachable one by index and coordinates.
pub fn check_all_reachable(targets: &[Vec3], config: &ReachConfig) -> Result<()> {
    let bad: Vec<String> = targets
        .iter()
        .enumerate()
        .filter_map(|(i, t)| {
            check_reachable(t, config).err().map(|why| {
                format!(
                    "target {i} at ({:.4}, {:.4}, {:.4}): {why}",
                    t[0], t[1], t[2]
                )
            })
        })
        .collect();
    if bad.is_empty() {
        Ok(())
    } else {
        Err(Error::Usage(format!(
            "{} of {} reach targets cannot be reached: {}",
            bad.len(),
            targets.len(),
            bad.join("; ")
        )))
    }
}

/// Reads a list of targets from a file: `.toml` holds `targets = [[x, y, z], ...]`, `.json`
/// holds `[[x, y, z], ...]` or `{"targets": [[x, y, z], ...]}` (world frame, m).
pub fn load_targets(path: &Path) -> Result<Vec<Vec3>> {
    let text =
        metarl_core::io::read_input_text(path, "task file", metarl_core::limits::MAX_INPUT_BYTES)?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let value: serde_json::Value = match ext.as_str() {
        "toml" => {
            let v: toml::Value = toml::from_str(&text).map_err(|e| Error::Parse {
                path: path.into(),
                what: format!("TOML: {e}"),
            })?;
            serde_json::to_value(v).map_err(|e| Error::Parse {
                path: path.into(),
                what: e.to_string(),
            })?
        }
        "json" => serde_json::from_str(&text).map_err(|e| Error::Parse {
            path: path.into(),
            what: format!("JSON: {e}"),
        })?,
        _ => {
            return Err(Error::Usage(format!(
                "{}: unknown target file type `{ext}` (expected .toml or .json)",
                path.display()
            )));
        }
    };
    parse_target_list(&value).map_err(|what| Error::Parse {
        path: path.into(),
        what,
    })
}

fn parse_target_list(value: &serde_json::Value) -> std::result::Result<Vec<Vec3>, String> {
    let list = match value {
        serde_json::Value::Array(a) => a,
        serde_json::Value::Object(o) => match o.get("targets") {
            Some(serde_json::Value::Array(a)) => a,
            _ => return Err("expected a list `targets = [[x, y, z], ...]`".into()),
        },
        _ => return Err("expected a list of [x, y, z] targets".into()),
    };
    if list.is_empty() {
        return Err("the target list is empty".into());
    }
    list.iter()
        .enumerate()
        .map(|(i, t)| {
            let xs: Option<Vec<f64>> = t
                .as_array()
                .map(|a| a.iter().filter_map(|v| v.as_f64()).collect());
            match xs {
                Some(xs)
                    if xs.len() == 3
                        && t.as_array().map(|a| a.len()) == Some(3)
                        && xs.iter().all(|v| v.is_finite()) =>
                {
                    Ok([xs[0], xs[1], xs[2]])
                }
                _ => Err(format!(
                    "target {i} is {t}, expected [x, y, z] with three finite numbers"
                )),
            }
        })
        .collect()
}

/// A resolved task family for the reach environments: a fixed set or the random distribution.
#[derive(Clone, Debug, PartialEq)]
pub enum ReachTasks {
    /// A fixed, ordered list of targets (`train`, `test` or a file).
    Fixed {
        /// `train`, `test` or the file path.
        name: String,
        /// The targets; the index is the task id.
        targets: Vec<Vec3>,
    },
    /// Goals drawn by [`RandomGoals`].
    Random(RandomGoals),
}

/// Names of the built-in task sets.
pub const TASK_SET_NAMES: [&str; 3] = ["train", "test", "random"];

impl ReachTasks {
    /// Resolves `train`, `test`, `random` or a path to a `.toml` / `.json` target file. Targets
    /// from a file are checked for reachability here, so a bad one is reported before training.
    pub fn resolve(spec: &str, config: &ReachConfig) -> Result<Self> {
        match spec {
            "train" => Ok(ReachTasks::Fixed {
                name: spec.into(),
                targets: TRAIN_TARGETS.to_vec(),
            }),
            "test" => Ok(ReachTasks::Fixed {
                name: spec.into(),
                targets: test_targets(),
            }),
            "random" => Ok(ReachTasks::Random(RandomGoals::default())),
            path if path.ends_with(".toml") || path.ends_with(".json") => {
                let targets = load_targets(Path::new(path))?;
                check_all_reachable(&targets, config)?;
                Ok(ReachTasks::Fixed {
                    name: spec.into(),
                    targets,
                })
            }
            other => Err(Error::invalid(
                "tasks",
                format!("\"{other}\""),
                "train, test, random or a path to a .toml / .json target file",
            )),
        }
    }

    /// The fixed tasks in order, or `None` for the random distribution.
    pub fn fixed(&self) -> Option<TaskSet> {
        match self {
            ReachTasks::Fixed { targets, .. } => Some(task_set(targets)),
            ReachTasks::Random(_) => None,
        }
    }
}

impl TaskDistribution for ReachTasks {
    fn sample(&self, rng: &mut Rng) -> Task {
        match self {
            ReachTasks::Fixed { targets, .. } => {
                goal_task(targets[metarl_core::rng::below(rng, targets.len())])
            }
            ReachTasks::Random(g) => g.sample(rng),
        }
    }
}
