//! A cell's trained policy, loaded back to be played (`metarl env half-cheetah rollout
//! --study DIR --cell CELL`, `metarl.load_cell`).

use super::cells::{Cells, POLICY_SUFFIX};
#[cfg(not(feature = "mujoco"))]
use super::needs_mujoco;
use super::{CELLS, MakeEnv, MorphologyConfig, TaskSplit, families, load_config};
#[cfg(feature = "mujoco")]
use super::{body_env, split_for};
use metarl_algos::mtppo::MtPpo;
use metarl_algos::ppo::Ppo;
use metarl_core::vec_env::ActionBatch;
use metarl_core::{Env, Error, Result, Task};
use metarl_meta::mql::{ContextPolicy, Mql};
use metarl_nn::Checkpoint;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A cell's trained policy (the one a finished cell kept, or a running cell's learner at its
/// last checkpoint), stepped by hand (to draw or inspect an episode):
/// [`CellPolicy::reset`] at an episode's start, [`CellPolicy::act`] per observation,
/// [`CellPolicy::record`] after each step. It plays the episodes the study's evaluation
/// played.
pub enum CellPolicy {
    /// MT-PPO's deterministic policy (mean action, clipped into the box) with its
    /// normalisation statistics frozen; `task_id` is the one-hot id appended to each
    /// observation when the policy was trained with ids.
    MtPpo {
        /// The learner.
        ppo: Box<Ppo>,
        /// The task's one-hot id, if the policy observes ids.
        task_id: Option<Vec<f32>>,
    },
    /// MQL's meta-trained actor with its context encoder (TD3-context: without adaptation,
    /// which needs the meta-training buffers a finished cell does not keep).
    Mql(Box<ContextPolicy>),
}

impl CellPolicy {
    /// `mtppo` or `mql`.
    pub fn family(&self) -> &'static str {
        match self {
            CellPolicy::MtPpo { .. } => "mtppo",
            CellPolicy::Mql(_) => "mql",
        }
    }

    /// Starts an episode (MQL's history is all zeros again).
    pub fn reset(&mut self) {
        if let CellPolicy::Mql(p) = self {
            p.reset();
        }
    }

    /// The deterministic action for the environment's observation `obs`.
    pub fn act(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        match self {
            CellPolicy::MtPpo { ppo, task_id } => {
                let batch = match task_id {
                    None => ppo.act_deterministic(obs)?,
                    Some(id) => {
                        let mut x = obs.to_vec();
                        x.extend_from_slice(id);
                        ppo.act_deterministic(&x)?
                    }
                };
                match batch {
                    ActionBatch::Continuous(a) => Ok(a),
                    ActionBatch::Discrete(_) => Err(Error::Other(
                        "an MT-PPO policy of the morphology study acts continuously".into(),
                    )),
                }
            }
            CellPolicy::Mql(p) => p.act(obs),
        }
    }

    /// Records the step just taken (`action` from `obs`, earning `reward`).
    pub fn record(&mut self, action: &[f32], reward: f64, obs: &[f32]) {
        if let CellPolicy::Mql(p) = self {
            p.record(action, reward, obs);
        }
    }
}

/// Loads the policy of cell `cell` (`mtppo-seed1`, `mql-seed2`, ... as `--status` lists them)
/// of the study in run folder `dir`, to act on evaluation task `task` (an index into
/// `split.eval`; `make` builds the environments as the study did): the policy a finished cell
/// kept, or a running cell's learner at its last checkpoint. Errors say which cells exist and,
/// for a cell without either, why.
pub fn load_cell_policy_with(
    dir: &Path,
    cell: &str,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    task: usize,
) -> Result<(MorphologyConfig, CellPolicy, CellSource)> {
    let config = load_config(dir)?;
    let cells: Vec<String> = families(&config)
        .iter()
        .flat_map(|f| config.seeds.iter().map(move |&s| Cells::stem(f, s)))
        .collect();
    if !cells.iter().any(|c| c == cell) {
        return Err(Error::invalid("--cell", cell, cells.join(", ")));
    }
    if task >= split.eval.len() {
        return Err(Error::invalid(
            "--task",
            task,
            format!("an evaluation task index below {}", split.eval.len()),
        ));
    }
    let (path, finished) = policy_file(dir, cell)?;
    let ck = Checkpoint::load(&path)?;
    if ck.require_meta("config")? != metarl_records::config::to_toml_string(&config)? {
        return Err(Error::Corrupt {
            path: path.clone(),
            what: "written by a study with another configuration than this run folder's".into(),
        });
    }
    let env0 = make(&split.train[0])?;
    let (policy, env_steps) = if cell.starts_with("mql-") {
        let mql = Mql::load(&ck, "mql", env0.observation_space(), env0.action_space())?;
        (
            CellPolicy::Mql(Box::new(mql.policy()?)),
            mql.counters().global_step,
        )
    } else {
        load_mtppo(&ck, &config, split, make, env0.as_ref(), task)?
    };
    Ok((
        config,
        policy,
        CellSource {
            env_steps,
            finished,
        },
    ))
}

/// The file holding cell `cell`'s policy, and whether the cell had finished: a finished
/// cell's kept policy, else a running cell's last checkpoint (the learner as it was then, to
/// watch a long run's progress). Without either, an error saying why.
fn policy_file(dir: &Path, cell: &str) -> Result<(PathBuf, bool)> {
    let cells_dir = dir.join(CELLS);
    let policy_file = cells_dir.join(format!("{cell}{POLICY_SUFFIX}"));
    let checkpoint = cells_dir.join(format!("{cell}.safetensors"));
    if policy_file.is_file() {
        return Ok((policy_file, true));
    }
    if checkpoint.is_file() {
        return Ok((checkpoint, false));
    }
    let why = if cells_dir.join(format!("{cell}.json")).is_file() {
        format!(
            "it finished before metarl kept the policies of finished cells; delete \
             {}/{cell}.json and `metarl study morphology --resume {}` trains it again (the \
             same bits)",
            cells_dir.display(),
            dir.display()
        )
    } else {
        "it has not started (or not reached its first checkpoint)".to_string()
    };
    Err(Error::Usage(format!(
        "cell {cell} of {} has no trained policy: {why}",
        dir.display()
    )))
}

/// An MT-PPO cell's policy from checkpoint `ck` (`env0` runs a training task), with the task
/// id of evaluation task `task` if the policy observes ids; and the training env steps
/// behind it.
fn load_mtppo(
    ck: &Checkpoint,
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    env0: &dyn Env,
    task: usize,
) -> Result<(CellPolicy, u64)> {
    // Only to wrap an environment as the cell's learner saw it (a task id appended when
    // observed), for the spaces `Ppo::load` checks the checkpoint against.
    let mt = MtPpo::new(
        config.mtppo.clone(),
        split.train.clone(),
        env0.observation_space(),
        env0.action_space(),
        0,
    )?;
    let task_id = match (config.mtppo.task_id, split.eval_ids[task]) {
        (false, _) => None,
        (true, Some(id)) => {
            let mut v = vec![0.0; split.train.len()];
            v[id] = 1.0;
            Some(v)
        }
        (true, None) => {
            return Err(Error::Usage(
                "this MT-PPO policy observes task ids; the evaluation task has none".into(),
            ));
        }
    };
    let seen = mt.prepare_env(make(&split.train[0])?, 0)?;
    let ppo = Ppo::load(ck, "ppo", seen.observation_space(), seen.action_space())?;
    let steps = ppo.counters().global_step;
    let policy = CellPolicy::MtPpo {
        ppo: Box::new(ppo),
        task_id,
    };
    Ok((policy, steps))
}

/// Where a loaded cell policy comes from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CellSource {
    /// Training env steps behind the policy.
    pub env_steps: u64,
    /// Whether the cell had finished (its kept policy) or was still running (its last
    /// checkpoint).
    pub finished: bool,
}

/// What [`load_cell_policy`] gives: the study's config, the evaluation task, the policy and
/// where it came from.
pub type LoadedCell = (MorphologyConfig, Task, CellPolicy, CellSource);

/// Without MuJoCo a study's bodies cannot be built; says how to build them.
#[cfg(not(feature = "mujoco"))]
pub fn load_cell_policy(dir: &Path, _cell: &str, _task: usize) -> Result<LoadedCell> {
    Err(needs_mujoco(&load_config(dir)?.env))
}

/// [`load_cell_policy_with`] on the study's MuJoCo body: the config, evaluation task `task`
/// (the held-out variant is task 0 of a zero-shot study), the policy and where it came from.
#[cfg(feature = "mujoco")]
pub fn load_cell_policy(dir: &Path, cell: &str, task: usize) -> Result<LoadedCell> {
    let config = load_config(dir)?;
    let split = split_for(&config)?;
    let make = body_env(&config);
    let (config, policy, source) = load_cell_policy_with(dir, cell, &split, &make, task)?;
    let task = split
        .eval
        .get(task)
        .cloned()
        .ok_or_else(|| Error::invalid("--task", task, format!("below {}", split.eval.len())))?;
    Ok((config, task, policy, source))
}
