//! The environment table: every environment metarl knows, by name, with what the command line,
//! Python, the renderer and `bench env` need to know of it. `make("nav2d", &options)` builds
//! one.
//!
//! Options come from a config's `[env]` section (without its `name` key) and are read into
//! the environment's own config struct, so unknown keys and bad values are rejected with the
//! key named. `reach` and `point3d` also take `target = [x, y, z]` (world frame, m), the fixed
//! target of single-task training (default: the first training target). `gridworld` takes
//! `scenario` (classic, cliff, two-rooms, ...), `encoding` (`one-hot` or `coords`) and
//! optional `slip`, `living_reward`, `max_episode_steps`, `gamma` ([`GridworldConfig`]).
//! `metaworld` (feature `mujoco`) takes `task` (`push`, `reach`, ...), `variation` (one of
//! ML1's 50 training variations of `benchmark_seed`) or an explicit `rand_vec`,
//! `goal_observable` and `max_episode_steps` (`metaworld::MetaWorldConfig`).
//!
//! Adding an environment is one module plus one row of [`TABLE`]; the CLI, the Python
//! package (Gymnasium ids, `render_fps`), the renderer (by [`Picture`]) and `bench env` read
//! the table.

use crate::cartpole::{CartPole, CartPoleConfig};
use crate::gridworld::GridworldConfig;
use crate::nav2d::{Nav2d, Nav2dConfig};
use crate::pendulum::{Pendulum, PendulumConfig};
use crate::reach::{Point3dEnv, ReachConfig, ReachEnv, tasks};
use metarl_core::{Env, Error, Result};
use serde::de::DeserializeOwned;
use std::sync::LazyLock;

/// How an environment is drawn: which of `metarl-draw`'s pictures shows it. Several
/// environments share a picture (every MuJoCo body is [`Picture::Locomotion`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Picture {
    /// The Panda arm's stick figure from two views ([`ReachEnv`]).
    Reach,
    /// The reach task's point mass in the same views ([`Point3dEnv`]).
    Point3d,
    /// The plane with the point and its goal ([`Nav2d`]).
    Nav2d,
    /// The pendulum ([`Pendulum`]).
    Pendulum,
    /// The cart and pole ([`CartPole`]).
    CartPole,
    /// The map with the agent ([`crate::gridworld::GridworldEnv`]).
    Gridworld,
    /// Projected capsules of a MuJoCo body with a follow camera (`mujoco::Locomotion`).
    Locomotion,
    /// Meta-World's Sawyer arm, its table, objects and goal from the front and from above
    /// (`metaworld::MetaWorld`).
    Sawyer,
}

/// One row of the environment table.
#[derive(Clone, Copy, Debug)]
pub struct EnvEntry {
    /// The name in configs and on the command line.
    pub name: &'static str,
    /// One line on what it is.
    pub summary: &'static str,
    /// The Gymnasium id the Python package registers it under.
    pub gym_id: &'static str,
    /// `metadata["render_fps"]`: the environment's own time step where it has one.
    pub render_fps: u32,
    /// How it is drawn.
    pub picture: Picture,
    make: fn(&'static str, &toml::Table) -> Result<Box<dyn Env>>,
}

impl EnvEntry {
    /// Builds the environment with `options` (a config's `[env]` table without `name`).
    pub fn make(&self, options: &toml::Table) -> Result<Box<dyn Env>> {
        (self.make)(self.name, options)
    }
}

/// Every environment of this build, sorted by name (the MuJoCo bodies with feature `mujoco`).
pub static TABLE: &[EnvEntry] = &[
    #[cfg(feature = "mujoco")]
    loco(
        "ant",
        "MuJoCo Ant-v5 with scalable legs",
        "metarl/AntMorph-v0",
    ),
    #[cfg(feature = "mujoco")]
    loco(
        "ant-dir",
        "the ant rewarded for moving in a direction",
        "metarl/AntDir-v0",
    ),
    #[cfg(feature = "mujoco")]
    loco(
        "ant-goal",
        "the ant rewarded for reaching a goal position",
        "metarl/AntGoal-v0",
    ),
    EnvEntry {
        name: "cartpole",
        summary: "Gymnasium's CartPole-v1",
        gym_id: "metarl/CartPole-v0",
        // Its time step is 0.02 s.
        render_fps: 50,
        picture: Picture::CartPole,
        make: |name, o| Ok(Box::new(CartPole::new(read::<CartPoleConfig>(name, o)?)?)),
    },
    EnvEntry {
        name: "gridworld",
        summary: "gridworlds of the RL-fundamentals seed (classic 3x4, cliff, two rooms, ...)",
        gym_id: "metarl/Gridworld-v0",
        render_fps: DEFAULT_FPS,
        picture: Picture::Gridworld,
        make: |name, o| Ok(Box::new(read::<GridworldConfig>(name, o)?.build()?)),
    },
    #[cfg(feature = "mujoco")]
    loco(
        "half-cheetah",
        "MuJoCo HalfCheetah-v5 with scalable legs",
        "metarl/HalfCheetahMorph-v0",
    ),
    #[cfg(feature = "mujoco")]
    loco(
        "half-cheetah-dir",
        "the cheetah rewarded for running forward or backward",
        "metarl/HalfCheetahDir-v0",
    ),
    #[cfg(feature = "mujoco")]
    loco(
        "half-cheetah-vel",
        "the cheetah rewarded for holding a target velocity",
        "metarl/HalfCheetahVel-v0",
    ),
    #[cfg(feature = "mujoco")]
    EnvEntry {
        name: "metaworld",
        summary: "Meta-World's Sawyer manipulation tasks on MuJoCo (env.task: push, reach, ...)",
        gym_id: "metarl/MetaWorld-v3",
        // Meta-World's step: frame skip 5 of 0.0025 s.
        render_fps: 80,
        picture: Picture::Sawyer,
        make: |_, o| crate::metaworld::make(o),
    },
    EnvEntry {
        name: "nav2d",
        summary: "2-D point navigation to a goal (the MAML paper's task family)",
        gym_id: "metarl/Nav2d-v0",
        render_fps: DEFAULT_FPS,
        picture: Picture::Nav2d,
        make: |name, o| Ok(Box::new(Nav2d::new(read::<Nav2dConfig>(name, o)?)?)),
    },
    EnvEntry {
        name: "pendulum",
        summary: "Gymnasium's Pendulum-v1",
        gym_id: "metarl/Pendulum-v0",
        // Gymnasium's own render_fps for it.
        render_fps: 30,
        picture: Picture::Pendulum,
        make: |name, o| Ok(Box::new(Pendulum::new(read::<PendulumConfig>(name, o)?)?)),
    },
    EnvEntry {
        name: "point3d",
        summary: "the reach task's point-mass twin (same workspace and targets)",
        gym_id: "metarl/Point3d-v0",
        render_fps: DEFAULT_FPS,
        picture: Picture::Point3d,
        make: make_reach,
    },
    EnvEntry {
        name: "reach",
        summary: "the 7-DoF Franka Panda reaching a target (kinematic arm)",
        gym_id: "metarl/Reach-v0",
        render_fps: DEFAULT_FPS,
        picture: Picture::Reach,
        make: make_reach,
    },
];

/// `render_fps` of environments without a time step of their own.
const DEFAULT_FPS: u32 = 20;

/// A MuJoCo row: every body steps 0.05 s (frame skip 5 of 0.01 s), so 20 frames per second.
#[cfg(feature = "mujoco")]
const fn loco(name: &'static str, summary: &'static str, gym_id: &'static str) -> EnvEntry {
    EnvEntry {
        name,
        summary,
        gym_id,
        render_fps: 20,
        picture: Picture::Locomotion,
        make: |name, o| crate::mujoco::make(name, o),
    }
}

/// Names of every environment of this build, sorted.
pub fn names() -> &'static [&'static str] {
    static NAMES: LazyLock<Vec<&'static str>> =
        LazyLock::new(|| TABLE.iter().map(|e| e.name).collect());
    &NAMES
}

/// The table row of `name`; an unknown name is an error listing the known ones.
pub fn entry(name: &str) -> Result<&'static EnvEntry> {
    TABLE
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| Error::invalid("env.name", name, names().join(", ")))
}

/// Builds the environment `name` with `options`; an unknown name is an error listing the known
/// ones.
pub fn make(name: &str, options: &toml::Table) -> Result<Box<dyn Env>> {
    entry(name)?.make(options)
}

/// Reads `options` into an environment config struct, naming the env and the offending key.
fn read<T: DeserializeOwned>(env: &str, options: &toml::Table) -> Result<T> {
    toml::Value::Table(options.clone())
        .try_into()
        .map_err(|e: toml::de::Error| {
            let msg = e.message().trim().to_string();
            Error::Usage(format!("[env] options of `{env}`: {msg}"))
        })
}

/// `reach` or `point3d` (same config), with the optional fixed `target` as its task.
fn make_reach(name: &'static str, options: &toml::Table) -> Result<Box<dyn Env>> {
    let mut opts = options.clone();
    let target = match opts.remove("target") {
        None => None,
        Some(v) => Some(read_target(name, &v)?),
    };
    let cfg: ReachConfig = read(name, &opts)?;
    let mut env: Box<dyn Env> = if name == "reach" {
        Box::new(ReachEnv::new(cfg.clone())?)
    } else {
        Box::new(Point3dEnv::new(cfg.clone())?)
    };
    if let Some(t) = target {
        tasks::check_all_reachable(&[t], &cfg)?;
        env.set_task(&tasks::goal_task(t))?;
    }
    Ok(env)
}

fn read_target(env: &str, v: &toml::Value) -> Result<[f64; 3]> {
    let bad = || {
        Error::invalid(
            "env.target",
            v.to_string(),
            format!("three numbers [x, y, z] in metres (for `{env}`)"),
        )
    };
    let arr = v.as_array().ok_or_else(bad)?;
    if arr.len() != 3 {
        return Err(bad());
    }
    let mut t = [0.0; 3];
    for (dst, x) in t.iter_mut().zip(arr) {
        *dst = x
            .as_float()
            .or_else(|| x.as_integer().map(|i| i as f64))
            .filter(|f| f.is_finite())
            .ok_or_else(bad)?;
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_builds_with_default_options() {
        for n in names() {
            let e = make(n, &toml::Table::new()).unwrap();
            // A gridworld is named after its scenario.
            let want = if *n == "gridworld" { "classic" } else { *n };
            assert_eq!(e.name(), want);
            // Every registered env can be checkpointed mid-episode.
            let mut e = e;
            e.reset_owned(Some(1)).unwrap();
            let s = e.save_state().unwrap();
            e.load_state(&s).unwrap();
        }
    }

    #[test]
    fn unknown_names_and_keys_are_named() {
        let e = make("hopper", &toml::Table::new())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("hopper") && e.contains("nav2d, pendulum"), "{e}");
        for (opts, key) in [
            ("encoding = \"pixels\"", "pixels"),
            ("scenario = \"maze\"", "env.scenario"),
            ("slip = 1.5", "env.slip"),
            ("scenari = \"cliff\"", "scenari"),
        ] {
            let e = make("gridworld", &opts.parse().unwrap())
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(e.contains(key), "{opts}: {e}");
        }
        let opts: toml::Table = "max_sped = 0.2".parse().unwrap();
        let e = make("nav2d", &opts)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("max_sped"), "{e}");
        let opts: toml::Table = "max_speed = -1.0".parse().unwrap();
        let e = make("nav2d", &opts)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("env.max_speed"), "{e}");
        let opts: toml::Table = "target = [0.3, 0.0]".parse().unwrap();
        let e = make("reach", &opts)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("env.target"), "{e}");
    }

    #[cfg(feature = "mujoco")]
    #[test]
    fn metaworld_options_reach_the_env_and_unknown_tasks_list_the_known_ones() {
        let opts: toml::Table = "task = \"reach-v3\"\nmax_episode_steps = 30"
            .parse()
            .unwrap();
        let e = make("metaworld", &opts).unwrap();
        assert_eq!(e.max_episode_steps(), Some(30));
        let metarl_core::Task::MetaWorld { task, rand_vec } = e.task() else {
            panic!("{:?}", e.task())
        };
        assert_eq!((task.as_str(), rand_vec.len()), ("reach", 6));
        assert_eq!(e.observation_space().flat_dim(), 39);
        assert_eq!(e.action_space().flat_dim(), 4);
        let opts: toml::Table = "task = \"juggle\"".parse().unwrap();
        let err = make("metaworld", &opts).err().unwrap();
        let msg = err.to_string();
        assert!(msg.contains("juggle"), "{msg}");
        for known in crate::metaworld::tasks::NAMES {
            assert!(msg.contains(known), "{msg}");
        }
        assert_eq!(err.exit_code(), 2);
        let opts: toml::Table = "tsk = \"push\"".parse().unwrap();
        let msg = make("metaworld", &opts).err().unwrap().to_string();
        assert!(msg.contains("tsk") && msg.contains("metaworld"), "{msg}");
    }

    #[test]
    fn options_reach_the_env() {
        let opts: toml::Table = "target = [0.3, 0.1, 1.0]\nmax_episode_steps = 50"
            .parse()
            .unwrap();
        let e = make("point3d", &opts).unwrap();
        assert_eq!(e.max_episode_steps(), Some(50));
        assert_eq!(e.task(), tasks::goal_task([0.3, 0.1, 1.0]));
        let opts: toml::Table =
            "scenario = \"cliff\"\nencoding = \"coords\"\nmax_episode_steps = 40"
                .parse()
                .unwrap();
        let e = make("gridworld", &opts).unwrap();
        assert_eq!((e.name(), e.max_episode_steps()), ("cliff", Some(40)));
        assert_eq!(e.observation_space().flat_dim(), 2);
        assert_eq!(e.action_space().n(), Some(4));
    }
}
