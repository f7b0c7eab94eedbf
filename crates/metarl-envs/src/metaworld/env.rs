//! [`MetaWorld`]: one Sawyer task as a metarl [`Env`], step for step Meta-World's
//! `SawyerXYZEnv` (reset, step, the 39-D observation, truncation at `max_path_length`, the
//! `info` values as reward terms), and its task (`Task::MetaWorld`: task name and `rand_vec`)
//! switchable between episodes, to another task's scene too.

use super::benchmarks::ml1_variations;
use super::sawyer::{FRAME_SKIP, HAND_SPACE, Sawyer};
use super::task::{Evaluation, SawyerTask, TaskSpec};
use super::{assets, tasks};
use metarl_core::env::{check_action, state};
use metarl_core::{ActionRef, Env, Error, Result, Space, StepInfo, Task, TimeLimit};
use mujoco_rs::prelude::MjtState;
use serde::{Deserialize, Serialize};

/// Meta-World's episode length (`max_path_length`).
pub const MAX_PATH_LENGTH: usize = 500;
/// Observation size: two frames of 18 values and the goal.
pub const OBS_DIM: usize = 39;

/// `[env]` options of `metaworld`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetaWorldConfig {
    /// The task (`push`, `door-open`, ...; `push-v3` also accepted).
    #[serde(default = "default_task")]
    pub task: String,
    /// Whether the observation's last three values show the goal (Meta-World's
    /// goal-observable mode, as in its MT benchmarks) or are zeros (goal hidden, its ML
    /// benchmarks and its classes' default).
    #[serde(default)]
    pub goal_observable: bool,
    /// Which of ML1's 50 training variations of the task to start with (0 to 49).
    #[serde(default)]
    pub variation: usize,
    /// The benchmark seed those variations come from (`metaworld.ML1(task, seed=...)`).
    #[serde(default)]
    pub benchmark_seed: u32,
    /// An explicit parameter vector instead of a variation (the task's `rand_vec`).
    #[serde(default)]
    pub rand_vec: Option<Vec<f64>>,
    /// Episode length (Meta-World's 500 by default).
    #[serde(default = "default_steps")]
    pub max_episode_steps: usize,
}

fn default_task() -> String {
    "push".into()
}

fn default_steps() -> usize {
    MAX_PATH_LENGTH
}

impl Default for MetaWorldConfig {
    fn default() -> Self {
        Self {
            task: default_task(),
            goal_observable: false,
            variation: 0,
            benchmark_seed: 0,
            rand_vec: None,
            max_episode_steps: MAX_PATH_LENGTH,
        }
    }
}

impl MetaWorldConfig {
    /// The task the options name, checked.
    pub fn initial_task(&self) -> Result<Task> {
        let name = tasks::canonical(&self.task)?;
        if self.max_episode_steps == 0 {
            return Err(Error::invalid(
                "env.max_episode_steps",
                0,
                "an integer >= 1 (Meta-World's is 500)",
            ));
        }
        let rand_vec = match &self.rand_vec {
            Some(v) => v.clone(),
            None => {
                if self.variation >= super::benchmarks::N_GOALS {
                    return Err(Error::invalid(
                        "env.variation",
                        self.variation,
                        "an integer from 0 to 49 (ML1's 50 training variations)",
                    ));
                }
                ml1_variations(name, self.benchmark_seed)?.swap_remove(self.variation)
            }
        };
        Ok(Task::MetaWorld {
            task: name.into(),
            rand_vec,
        })
    }
}

/// One Meta-World task on MuJoCo.
pub struct MetaWorld {
    sim: Sawyer,
    task: Box<dyn SawyerTask>,
    rand_vec: Vec<f64>,
    goal_observable: bool,
    max_steps: usize,
    obs_space: Space,
    act_space: Space,
    /// The episode's clock (the steps since reset); `None` before the first reset and after a
    /// task change, when Meta-World requires a reset.
    clock: Option<TimeLimit>,
    /// The unclipped first 18 values of the last observation (`_prev_obs`).
    prev_frame: [f64; 18],
    /// The last observation (float64, as Meta-World returns it).
    last_obs: [f64; OBS_DIM],
    last_eval: Evaluation,
}

impl MetaWorld {
    /// The environment with `config`'s task, not yet reset.
    pub fn new(config: &MetaWorldConfig) -> Result<Self> {
        let task = config.initial_task()?;
        let Task::MetaWorld {
            task: name,
            rand_vec,
        } = &task
        else {
            unreachable!("initial_task builds a Meta-World task")
        };
        let (sim, behaviour) = load(name)?;
        let mut env = MetaWorld {
            sim,
            task: behaviour,
            rand_vec: Vec::new(),
            goal_observable: config.goal_observable,
            max_steps: config.max_episode_steps,
            obs_space: Space::uniform_box(OBS_DIM, f32::NEG_INFINITY, f32::INFINITY),
            act_space: Space::uniform_box(4, -1.0, 1.0),
            clock: None,
            prev_frame: [0.0; 18],
            last_obs: [0.0; OBS_DIM],
            last_eval: Evaluation::default(),
        };
        env.set_rand_vec(rand_vec.clone())?;
        Ok(env)
    }

    /// The task's constants.
    pub fn spec(&self) -> &'static TaskSpec {
        self.task.spec()
    }

    /// The last observation in float64, as Meta-World returns it (the `Env` interface
    /// hands out float32).
    pub fn observation_f64(&self) -> &[f64; OBS_DIM] {
        &self.last_obs
    }

    /// The last step's reward and `info` values.
    pub fn evaluation(&self) -> &Evaluation {
        &self.last_eval
    }

    /// The simulation (for pictures and tests).
    pub fn sim(&self) -> &Sawyer {
        &self.sim
    }

    /// The goal position.
    pub fn goal(&self) -> [f64; 3] {
        self.task.target()
    }

    fn set_rand_vec(&mut self, rand_vec: Vec<f64>) -> Result<()> {
        let spec = self.task.spec();
        if !spec.admits(&rand_vec) {
            let (lo, hi) = spec.rand;
            return Err(Error::invalid(
                "rand_vec",
                format!("{rand_vec:?}"),
                format!(
                    "{} values within {lo:?} to {hi:?} that {}'s reset accepts",
                    lo.len(),
                    spec.name
                ),
            ));
        }
        self.rand_vec = rand_vec;
        // Meta-World requires a reset after `set_task`.
        self.clock = None;
        Ok(())
    }

    /// The observation from the current frame: this frame, the previous one, the goal
    /// (zeros when hidden). Updates the previous frame, as `_get_obs` does.
    fn observe(&mut self) -> [f64; OBS_DIM] {
        let frame = self.sim.frame(&self.task.objects(&self.sim));
        let mut obs = [0.0; OBS_DIM];
        obs[..18].copy_from_slice(&frame);
        obs[18..36].copy_from_slice(&self.prev_frame);
        if self.goal_observable {
            obs[36..].copy_from_slice(&self.task.target());
        }
        self.prev_frame = frame;
        obs
    }

    /// Clips to the observation space as `step` does: the hands to `_HAND_SPACE`, the
    /// gripper to [-1, 1], the goal to the goal space (zeros when hidden).
    fn clip(&self, obs: &mut [f64; OBS_DIM]) {
        let (lo, hi) = HAND_SPACE;
        for base in [0, 18] {
            for i in 0..3 {
                obs[base + i] = obs[base + i].clamp(lo[i], hi[i]);
            }
            obs[base + 3] = obs[base + 3].clamp(-1.0, 1.0);
        }
        if self.goal_observable {
            let (glo, ghi) = self.task.spec().goal;
            for i in 0..3 {
                obs[36 + i] = obs[36 + i].clamp(glo[i], ghi[i]);
            }
        }
    }

    /// The scene as it is now, for pictures ([`super::scene`]).
    pub fn scene(&self) -> Result<super::scene::Scene> {
        super::scene::describe(&self.sim, self.task.target())
    }

    /// Steps since the last reset; `None` before the first reset and after a task change.
    pub fn steps(&self) -> Option<usize> {
        self.clock.map(|c| c.elapsed())
    }

    fn write(&self, out: &mut [f32]) {
        for (o, &v) in out.iter_mut().zip(&self.last_obs) {
            *o = v as f32;
        }
    }
}

/// Loads `name`'s scene and builds its behaviour on it.
fn load(name: &str) -> Result<(Sawyer, Box<dyn SawyerTask>)> {
    let spec = tasks::spec(name)?;
    let sim = Sawyer::load(&assets::scene(spec.scene)?, spec.mocap_bounds())?;
    let task = tasks::make(name, &sim)?;
    Ok((sim, task))
}

impl Env for MetaWorld {
    fn name(&self) -> &str {
        "metaworld"
    }

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.act_space
    }

    /// Meta-World's `reset`: `mj_resetData`, the task's `reset_model` for its fixed
    /// `rand_vec`, and the first observation with the current frame in both frame slots.
    /// (Meta-World runs `reset_model` once more before `mj_resetData`; `mj_resetData`
    /// erases that run's effect on the simulation, and what it leaves on the model the
    /// second run writes again, so it is skipped.) The seed is unused: a variation has no
    /// randomness of its own.
    fn reset(&mut self, _seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.sim.reset_data();
        let rand_vec = self.rand_vec.clone();
        self.task.reset(&mut self.sim, &rand_vec)?;
        let mut first = self.observe();
        first.copy_within(0..18, 18);
        self.prev_frame.copy_from_slice(&first[..18]);
        self.last_obs = first;
        self.clock = Some(TimeLimit::default());
        self.write(obs);
        Ok(())
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        check_action(&self.act_space, action)?;
        let ActionRef::Continuous(a) = action else {
            unreachable!("check_action accepts only continuous actions for a box")
        };
        let a: [f32; 4] = [a[0], a[1], a[2], a[3]];
        let Some(steps) = self.steps() else {
            return Err(Error::Usage(
                "metaworld: step before reset (call reset first, and after every set_task)".into(),
            ));
        };
        if steps >= self.max_steps {
            return Err(Error::Usage(format!(
                "metaworld: the episode was truncated at {} steps; reset before stepping again",
                self.max_steps
            )));
        }
        self.sim.set_xyz_action(&a[..3]);
        self.sim
            .do_simulation([f64::from(a[3]), -f64::from(a[3])], FRAME_SKIP);
        let truncated = self.clock.as_mut().is_some_and(|c| c.tick(self.max_steps));
        self.sim.forward();
        let mut o = self.observe();
        self.clip(&mut o);
        let eval = self.task.evaluate(&self.sim, &o, &a);
        self.last_obs = o;
        self.last_eval = eval;
        self.write(obs);
        Ok(StepInfo {
            reward: eval.reward,
            terminated: false,
            truncated,
            success: eval.success,
            unstable: false,
        })
    }

    fn set_task(&mut self, task: &Task) -> Result<()> {
        let Task::MetaWorld {
            task: name,
            rand_vec,
        } = task
        else {
            return Err(Error::Usage(format!(
                "environment `metaworld` takes Meta-World tasks; got {}",
                task.describe()
            )));
        };
        let name = tasks::canonical(name)?;
        if name != self.task.spec().name {
            let (sim, behaviour) = load(name)?;
            self.sim = sim;
            self.task = behaviour;
        }
        self.set_rand_vec(rand_vec.clone())
    }

    fn task(&self) -> Task {
        Task::MetaWorld {
            task: self.task.spec().name.into(),
            rand_vec: self.rand_vec.clone(),
        }
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.max_steps)
    }

    fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        self.last_eval.terms()[1..].to_vec()
    }

    /// The task, and mid-episode the MuJoCo integration state (`mj_getState` with
    /// `mjSTATE_INTEGRATION`: time, positions, velocities, warm start, controls, mocap pose)
    /// with the step count and the last two frames and evaluation, all as IEEE bits.
    fn save_state(&self) -> Result<Vec<u8>> {
        let episode = self.steps().map(|path_length| Episode {
            path_length,
            physics: self
                .sim
                .data()
                .state(MjtState::mjSTATE_INTEGRATION as u32)
                .iter()
                .map(|x| x.to_bits())
                .collect(),
            prev_frame: state::bits(&self.prev_frame),
            last_obs: state::bits(&self.last_obs),
            last_eval: state::bits(&eval_values(&self.last_eval)),
        });
        let saved = Saved {
            task: self.task.spec().name.to_string(),
            rand_vec: state::bits(&self.rand_vec),
            episode,
        };
        state::encode(self.name(), &saved)
    }

    /// Restores a [`Env::save_state`]: the task first (its scene if it differs), then, for a
    /// state saved mid-episode, the task's `reset` for the saved `rand_vec` again (it
    /// recomputes the episode's constants: goal site, initial positions, margins, the initial
    /// tool centre point) before the saved physics overwrites the simulation and
    /// `mj_forward` recomputes what is derived from it.
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let s: Saved = state::decode(self.name(), bytes)?;
        let rand_vec = s.rand_vec.iter().map(|&b| f64::from_bits(b)).collect();
        self.set_task(&Task::MetaWorld {
            task: s.task,
            rand_vec,
        })?;
        let Some(e) = s.episode else {
            return Ok(());
        };
        let prev_frame = state::from_bits::<18>(self.name(), "prev_frame", &e.prev_frame)?;
        let last_obs = state::from_bits::<OBS_DIM>(self.name(), "last_obs", &e.last_obs)?;
        let last_eval = state::from_bits::<8>(self.name(), "last_eval", &e.last_eval)?;
        if e.path_length > self.max_steps {
            return Err(Error::Usage(format!(
                "saved state of `metaworld` is at step {}, beyond this env's limit of {} steps",
                e.path_length, self.max_steps
            )));
        }
        self.sim.reset_data();
        let rand_vec = self.rand_vec.clone();
        self.task.reset(&mut self.sim, &rand_vec)?;
        let physics: Vec<f64> = e.physics.iter().map(|&b| f64::from_bits(b)).collect();
        let want = self
            .sim
            .model()
            .state_size(MjtState::mjSTATE_INTEGRATION as u32);
        if physics.len() != want {
            return Err(Error::Usage(format!(
                "saved state of `metaworld` has {} physics values, the {} scene needs {want}",
                physics.len(),
                self.task.spec().scene
            )));
        }
        self.sim
            .data_mut()
            .set_state(&physics, MjtState::mjSTATE_INTEGRATION as u32)
            .map_err(|err| Error::Usage(format!("saved state of `metaworld`: {err}")))?;
        self.sim.forward();
        self.prev_frame = prev_frame;
        self.last_obs = last_obs;
        self.last_eval = eval_from(&last_eval);
        self.clock = Some(TimeLimit::at(e.path_length));
        Ok(())
    }
}

/// What [`MetaWorld::save_state`] writes. Every float is stored as its bits (`rand_vec`
/// too, rather than inside a [`Task`]): a decimal round trip through JSON may change the
/// last bit, and the goal and object positions must come back exactly.
#[derive(Serialize, Deserialize)]
struct Saved {
    task: String,
    rand_vec: Vec<u64>,
    /// `None` before the first reset (or after a task change): nothing to resume.
    episode: Option<Episode>,
}

/// The mid-episode part of [`Saved`].
#[derive(Serialize, Deserialize)]
struct Episode {
    path_length: usize,
    physics: Vec<u64>,
    prev_frame: Vec<u64>,
    last_obs: Vec<u64>,
    last_eval: Vec<u64>,
}

/// The reward followed by the `info` values, success as 0 or 1.
fn eval_values(e: &Evaluation) -> [f64; 8] {
    let mut out = [e.reward; 8];
    for (o, (_, v)) in out[1..].iter_mut().zip(e.terms()) {
        *o = v;
    }
    out
}

/// The inverse of [`eval_values`].
fn eval_from(v: &[f64; 8]) -> Evaluation {
    Evaluation {
        reward: v[0],
        success: v[1] == 1.0,
        near_object: v[2],
        grasp_success: v[3],
        grasp_reward: v[4],
        in_place_reward: v[5],
        obj_to_target: v[6],
        unscaled_reward: v[7],
    }
}
