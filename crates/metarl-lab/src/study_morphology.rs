//! `metarl study morphology`: the robust-RL seed's two experiments on MuJoCo bodies whose legs
//! are scaled by a factor from U[0.5, 2] (seed 003, Figures 2 and 3).
//!
//! - `multitask`: the 3 leg-scale variants of `study_variants(body)` (fixed seed); train on all
//!   3, evaluate on the same 3 (mean of the three evaluations).
//! - `zeroshot`: the same 3 variants with one held out at random (fixed seed,
//!   `zero_shot_split(body)`); train on the other 2, evaluate on the held-out one during
//!   training.
//!
//! Every method runs on the same variants with the same budget of training env steps
//! (evaluation episodes are extra and not counted), once per seed. Each (method, seed) pair is
//! an independent job; jobs run on a few worker threads and each writes only its own result
//! slot, so every file but the wall times is the same whatever the thread count.
//!
//! The run folder holds `config.toml` ([`MorphologyConfig`]), `metrics.csv` (one row per
//! method, seed and evaluation), `curve.csv` (mean, min, max and std over seeds per method and
//! evaluation point), `return_vs_steps.png`, `summary.json` ([`MorphologySummary`]) and
//! `report.md`. While the study runs, `tb/<method>-seed<seed>/` holds one TensorBoard run per
//! curve (`tensorboard --logdir DIR/tb`): every evaluation as it happens (`eval/return`, per
//! task `eval/return_task<k>`, `train/episode_return`, and for adapted MQL `adapt/ess`,
//! `adapt/lambda`, `adapt/propensity_accuracy`).
//!
//! **Resuming.** Every (method, seed) cell checkpoints itself into `cells/` of the run folder
//! after every `checkpoint_every`-th evaluation ([`StudyOptions::checkpoint_every`]):
//! `cells/<family>-seed<seed>.safetensors` holds the learner (networks, targets, Adam states,
//! replay buffers, episodes in progress), its training environments' saved states and the
//! curve so far, written atomically; a finished cell writes `cells/<family>-seed<seed>.json`
//! (its curves) and drops its checkpoint. `metarl study morphology --resume DIR` (lab:
//! [`StudyOptions::resume`]) skips finished cells, continues the others from their last
//! checkpoint (work after it is redone, bit for bit) and writes the study's files from all
//! cells: every file is then the one an uninterrupted run writes, except the wall times.
//! Streams derive from seeds and counters, so there are no generator states to save.
//!
//! The core ([`run_with`]) takes any environment factory and task lists, so it is tested on a
//! fast environment; [`run`] binds it to the MuJoCo bodies (feature `mujoco`).

use crate::draw::Canvas;
use crate::plot::{LineChart, Series};
use crate::run::RunDir;
use crate::tensorboard::EventWriter;
use metarl_algos::mtppo::{MtPpo, MtPpoConfig};
use metarl_algos::ppo::ActionBatch;
use metarl_algos::ppo::{Ppo, PpoConfig};
use metarl_algos::td3::Td3Config;
use metarl_core::validate::{Validate, at_least, one_of};
use metarl_core::vec_env::VecEnvSnapshot;
use metarl_core::{Env, Error, Result, Task, derive_seed};
use metarl_meta::mql::{AdaptConfig, AdaptStats, ContextPolicy, Mql, MqlConfig};
use metarl_nn::Checkpoint;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Bodies the study runs on.
pub const ENVS: [&str; 2] = ["half-cheetah", "ant"];
/// The two experiments.
pub const EXPERIMENTS: [&str; 2] = ["multitask", "zeroshot"];
/// Presets.
pub const PRESETS: [&str; 3] = ["quick", "paper", "tiny"];
/// Methods the study knows: MT-PPO, MQL (with adaptation to the held-out task in
/// `zeroshot`; on seen tasks in `multitask` it is evaluated as trained) and TD3-context (the
/// meta-trained MQL learner evaluated without adaptation).
pub const METHODS: [&str; 3] = ["mtppo", "mql", "td3-context"];
/// Default seeds (3, as the seed's figures).
pub const DEFAULT_SEEDS: [u64; 3] = [1, 2, 3];

/// What the study runs; `config.toml` of its run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MorphologyConfig {
    /// Preset it was built from.
    pub preset: String,
    /// Body: `half-cheetah` or `ant`.
    pub env: String,
    /// `multitask` or `zeroshot`.
    pub experiment: String,
    /// Methods to compare.
    pub methods: Vec<String>,
    /// Seeds; the job (method, seed) derives all its streams from `seed`.
    pub seeds: Vec<u64>,
    /// Training env steps per method and seed (over all training tasks).
    pub total_steps: u64,
    /// Evaluate after every this many training env steps (and before training).
    pub eval_every: u64,
    /// Deterministic evaluation episodes per evaluation task and point.
    pub eval_episodes: usize,
    /// Episode length (training and evaluation).
    pub max_episode_steps: usize,
    /// MT-PPO settings (`envs_per_task` copies of each training task).
    pub mtppo: MtPpoConfig,
    /// MQL settings (one environment per training task; `td3.learning_starts` counts env
    /// steps over all tasks).
    pub mql: MqlConfig,
}

impl MorphologyConfig {
    /// A preset for `env` and `experiment`: `quick` (minutes on 2 cores), `paper` (the sizes
    /// for the effect; see docs/mql.md for wall times) or `tiny` (seconds, for tests).
    pub fn preset(name: &str, env: &str, experiment: &str) -> Result<Self> {
        one_of("--env", env, &ENVS)?;
        one_of("--experiment", experiment, &EXPERIMENTS)?;
        let base = PpoConfig::default();
        let ant = env == "ant";
        let mql = mql_preset(name, ant);
        let (total_steps, eval_every, eval_episodes, max_episode_steps, ppo) = match name {
            // MQL's path length (200); CleanRL's PPO with a third of the rollout per copy, so a
            // 3-task batch is about CleanRL's 2048 samples.
            "quick" => (
                40_000,
                4_000,
                1,
                200,
                PpoConfig {
                    num_steps: 512,
                    num_minibatches: 16,
                    ..base
                },
            ),
            // Gymnasium's 1000-step episodes and CleanRL's PPO per copy (2048 steps, 32
            // minibatches per batch), a million steps per method and seed.
            "paper" => (
                1_000_000,
                25_000,
                3,
                1000,
                PpoConfig {
                    num_steps: 2048,
                    num_minibatches: 32,
                    ..base
                },
            ),
            "tiny" => (
                768,
                384,
                1,
                50,
                PpoConfig {
                    num_steps: 64,
                    num_minibatches: 2,
                    update_epochs: 1,
                    hidden: vec![16, 16],
                    ..base
                },
            ),
            other => {
                return Err(Error::invalid(
                    "--preset",
                    format!("\"{other}\""),
                    PRESETS.join(", "),
                ));
            }
        };
        Ok(MorphologyConfig {
            preset: name.into(),
            env: env.into(),
            experiment: experiment.into(),
            methods: if experiment == "zeroshot" {
                METHODS.iter().map(|m| m.to_string()).collect()
            } else {
                // On seen tasks MQL is evaluated without adaptation, i.e. it is TD3-context.
                vec!["mtppo".into(), "mql".into()]
            },
            seeds: DEFAULT_SEEDS.to_vec(),
            total_steps,
            eval_every,
            eval_episodes,
            max_episode_steps,
            mtppo: MtPpoConfig {
                ppo,
                envs_per_task: 1,
                task_id: false,
            },
            mql: mql?,
        })
    }

    /// Whether any method of the MQL family (trained once per seed) is requested.
    pub fn runs_mql(&self) -> bool {
        self.methods
            .iter()
            .any(|m| m == "mql" || m == "td3-context")
    }

    /// Whether the experiment evaluates on a held-out task.
    pub fn zero_shot(&self) -> bool {
        self.experiment == "zeroshot"
    }
}

/// A study's config from layers (a config file, then `--set` overrides, ...) over the preset
/// that the body, experiment and budget pick. Each of those three comes from its flag (`env`,
/// `experiment`, `preset`: `None` when not given) or else from the key of that name in the last
/// layer that has one (`preset` defaults to `quick`); a flag that disagrees with a layer is
/// refused rather than silently overriding it. Keys, types and values are checked before any
/// work starts.
pub fn resolve_config(
    layers: &[crate::config::Layer],
    env: Option<&str>,
    experiment: Option<&str>,
    preset: Option<&str>,
) -> Result<MorphologyConfig> {
    let pick = |key: &str, flag: Option<&str>| -> Result<Option<String>> {
        let mut chosen: Option<(String, String)> = None;
        for l in layers {
            match l.get(key) {
                None => {}
                Some(toml::Value::String(v)) => chosen = Some((v.clone(), l.source.clone())),
                Some(other) => {
                    return Err(Error::invalid(
                        format!("{key} (in {})", l.source),
                        other,
                        "a string",
                    ));
                }
            }
        }
        match (flag, chosen) {
            (Some(f), Some((v, source))) if f != v => Err(Error::Usage(format!(
                "--{key} {f} disagrees with {key} = \"{v}\" in {source}; give one of them"
            ))),
            (Some(f), _) => Ok(Some(f.to_string())),
            (None, c) => Ok(c.map(|(v, _)| v)),
        }
    };
    let env = pick("env", env)?;
    let experiment = pick("experiment", experiment)?;
    let preset = pick("preset", preset)?.unwrap_or_else(|| "quick".into());
    let (Some(env), Some(experiment)) = (env, experiment) else {
        return Err(Error::Usage(
            "the morphology study needs `env` (half-cheetah or ant) and `experiment` (multitask \
             or zeroshot), e.g. `metarl study morphology --env half-cheetah --experiment \
             multitask` (or --resume RUN_DIR)"
                .into(),
        ));
    };
    let base = MorphologyConfig::preset(&preset, &env, &experiment)?;
    crate::config::resolve(&base, layers)
}

impl Validate for MorphologyConfig {
    fn validate(&self) -> Result<()> {
        one_of("env", &self.env, &ENVS)?;
        one_of("experiment", &self.experiment, &EXPERIMENTS)?;
        if self.methods.is_empty() {
            return Err(Error::invalid("methods", "(none)", METHODS.join(", ")));
        }
        for m in &self.methods {
            one_of("methods", m, &METHODS)?;
        }
        let mut sorted = self.methods.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != self.methods.len() {
            return Err(Error::invalid(
                "methods",
                format!("{:?}", self.methods),
                "distinct methods",
            ));
        }
        if self.seeds.is_empty() {
            return Err(Error::invalid("--seeds", "(none)", "at least one seed"));
        }
        let mut s = self.seeds.clone();
        s.sort_unstable();
        s.dedup();
        if s.len() != self.seeds.len() {
            return Err(Error::invalid(
                "--seeds",
                format!("{:?}", self.seeds),
                "distinct seeds",
            ));
        }
        at_least("total_steps", self.total_steps, 1)?;
        at_least("eval_every", self.eval_every, 1)?;
        at_least("eval_episodes", self.eval_episodes as u64, 1)?;
        at_least("max_episode_steps", self.max_episode_steps as u64, 1)?;
        if self.zero_shot() && self.mtppo.task_id {
            return Err(Error::invalid(
                "mtppo.task_id",
                "true",
                "false for the zeroshot experiment (the held-out task has no id)",
            ));
        }
        self.mtppo.validate()?;
        self.mql.validate()
    }
}

/// MQL's settings for a preset: REFERENCE.md's public-code defaults for `paper` (TD3 300x300,
/// batch 256, lr 3e-4, exploration 0.2, policy noise 0.3, burn-in 1e4; history 20 and context
/// 20 for the cheetah, 25 and 30 for the ant), smaller networks and histories for `quick`, toy
/// sizes for `tiny`.
fn mql_preset(name: &str, ant: bool) -> Result<MqlConfig> {
    let paper = MqlConfig::default();
    Ok(match name {
        "paper" => MqlConfig {
            history: if ant { 25 } else { 20 },
            context_dim: if ant { 30 } else { 20 },
            adapt: AdaptConfig {
                new_task_steps: 2000,
                new_task_updates: 200,
                meta_updates: 200,
                ..AdaptConfig::default()
            },
            ..paper
        },
        // Sized so a seed's 40k steps take minutes on one core (measured: docs/mql.md).
        "quick" => MqlConfig {
            td3: Td3Config {
                hidden: vec![64, 64],
                batch_size: 64,
                learning_starts: 2_000,
                buffer_size: 100_000,
                ..paper.td3.clone()
            },
            history: 8,
            context_dim: 8,
            adapt: AdaptConfig {
                new_task_steps: 400,
                new_task_updates: 50,
                meta_updates: 100,
                propensity_samples: 1000,
                ..AdaptConfig::default()
            },
            ..paper
        },
        "tiny" => MqlConfig {
            td3: Td3Config {
                hidden: vec![16, 16],
                batch_size: 32,
                learning_starts: 200,
                buffer_size: 2_000,
                ..paper.td3.clone()
            },
            history: 4,
            context_dim: 4,
            adapt: AdaptConfig {
                new_task_steps: 60,
                new_task_updates: 5,
                meta_updates: 10,
                propensity_samples: 100,
                ..AdaptConfig::default()
            },
            ..paper
        },
        other => {
            return Err(Error::invalid(
                "--preset",
                format!("\"{other}\""),
                PRESETS.join(", "),
            ));
        }
    })
}

/// How the study is driven (not part of its results).
#[derive(Clone, Debug)]
pub struct StudyOptions {
    /// Root of run folders (`runs/`).
    pub runs_root: PathBuf,
    /// Explicit run folder.
    pub out: Option<PathBuf>,
    /// Worker threads (results do not depend on it).
    pub threads: usize,
    /// No progress messages.
    pub quiet: bool,
    /// Continue the study in `out` (which must hold it, with the same config): finished
    /// cells are kept, the others continue from their checkpoints.
    pub resume: bool,
    /// Checkpoint every cell after every this many evaluations (at least 1).
    pub checkpoint_every: usize,
    /// Stop every cell (as if the process were killed) once it has taken this many training
    /// env steps, writing nothing more; the study then fails. For tests of resuming.
    pub stop_after: Option<u64>,
}

impl StudyOptions {
    /// Options for a new study in `out` (or a stamped folder under `runs_root`), every
    /// evaluation checkpointed.
    pub fn new(runs_root: PathBuf, out: Option<PathBuf>, threads: usize, quiet: bool) -> Self {
        StudyOptions {
            runs_root,
            out,
            threads,
            quiet,
            resume: false,
            checkpoint_every: 1,
            stop_after: None,
        }
    }
}

/// The training and evaluation tasks of an experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSplit {
    /// Tasks trained on.
    pub train: Vec<Task>,
    /// Tasks evaluated on.
    pub eval: Vec<Task>,
    /// For each evaluation task, its index among the training tasks (None: held out).
    pub eval_ids: Vec<Option<usize>>,
}

impl TaskSplit {
    /// Multi-task: train and evaluate on `tasks`.
    pub fn multitask(tasks: Vec<Task>) -> Self {
        TaskSplit {
            eval_ids: (0..tasks.len()).map(Some).collect(),
            eval: tasks.clone(),
            train: tasks,
        }
    }

    /// Zero-shot: train on `train`, evaluate on `held_out`.
    pub fn zeroshot(train: Vec<Task>, held_out: Task) -> Self {
        TaskSplit {
            train,
            eval: vec![held_out],
            eval_ids: vec![None],
        }
    }
}

/// One evaluation point of one (method, seed) job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    /// Training env steps so far.
    pub env_steps: u64,
    /// Mean over evaluation tasks of the mean deterministic return.
    pub eval_return: f64,
    /// Mean deterministic return per evaluation task.
    pub per_task: Vec<f64>,
    /// Mean return of the training episodes finished since the previous point (NaN: none).
    pub train_return: f64,
}

/// The curve of one (method, seed) job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobCurve {
    /// Method.
    pub method: String,
    /// Seed.
    pub seed: u64,
    /// Evaluation points, the first before training.
    pub points: Vec<EvalPoint>,
    /// Gradient steps taken (PPO minibatches, TD3 critic updates).
    pub gradient_steps: u64,
    /// Wall-clock seconds of the job.
    pub wall_seconds: f64,
    /// MQL's adaptation at every evaluation point and task (empty for other methods).
    pub adaptation: Vec<AdaptStats>,
}

/// Mean and spread over seeds of one method's curves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodCurve {
    /// Method.
    pub method: String,
    /// Env steps of each point.
    pub env_steps: Vec<u64>,
    /// Mean over seeds.
    pub mean: Vec<f64>,
    /// Lowest seed.
    pub min: Vec<f64>,
    /// Highest seed.
    pub max: Vec<f64>,
    /// Standard deviation over seeds.
    pub std: Vec<f64>,
}

/// A method's headline figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// Method.
    pub method: String,
    /// Mean over seeds of the return at the last evaluation.
    pub final_return: f64,
    /// Lowest and highest seed's final return.
    pub final_range: (f64, f64),
    /// Mean over seeds of the mean return over the evaluations in the last quarter of
    /// training (less noisy than the last point alone).
    pub late_return: f64,
    /// Mean over seeds of the return before training.
    pub initial_return: f64,
    /// Mean over the curve's points (area under the curve per point: learning speed).
    pub mean_over_curve: f64,
    /// Wall-clock seconds summed over seeds.
    pub wall_seconds: f64,
    /// Training env steps per second (over the seeds' jobs).
    pub steps_per_second: f64,
}

/// `summary.json` of the study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MorphologySummary {
    /// `morphology`.
    pub study: String,
    /// Preset.
    pub preset: String,
    /// Body.
    pub env: String,
    /// Experiment.
    pub experiment: String,
    /// The tasks.
    pub split: TaskSplit,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Training env steps per method and seed.
    pub total_steps: u64,
    /// Per-method figures.
    pub results: Vec<MethodResult>,
    /// Aggregated curves.
    pub curves: Vec<MethodCurve>,
    /// Every job's curve.
    pub jobs: Vec<JobCurve>,
    /// Wall-clock seconds of the study.
    pub wall_seconds: f64,
    /// Worker threads.
    pub threads: usize,
    /// The run folder.
    pub run_dir: PathBuf,
}

/// Builds one environment running `task`.
pub type MakeEnv<'a> = dyn Fn(&Task) -> Result<Box<dyn Env>> + Sync + 'a;

/// The tasks of the configured body and experiment (feature `mujoco`).
#[cfg(feature = "mujoco")]
pub fn split_for(config: &MorphologyConfig) -> Result<TaskSplit> {
    use metarl_envs::mujoco::BodyKind;
    use metarl_envs::mujoco::tasks::{study_variants, zero_shot_split};
    let body = match config.env.as_str() {
        "half-cheetah" => BodyKind::HalfCheetah,
        "ant" => BodyKind::Ant,
        other => return Err(Error::invalid("env", other, ENVS.join(", "))),
    };
    Ok(if config.zero_shot() {
        let (train, held) = zero_shot_split(body);
        TaskSplit::zeroshot(train, held)
    } else {
        TaskSplit::multitask(study_variants(body))
    })
}

/// The factory of `config`'s MuJoCo body: an environment running the given task, episodes at
/// most `config.max_episode_steps` long.
#[cfg(feature = "mujoco")]
fn body_env(config: &MorphologyConfig) -> impl Fn(&Task) -> Result<Box<dyn Env>> + Sync + '_ {
    let mut env_opts = toml::Table::new();
    env_opts.insert(
        "max_episode_steps".into(),
        toml::Value::Integer(config.max_episode_steps as i64),
    );
    move |task: &Task| {
        let mut e = metarl_envs::registry::make(&config.env, &env_opts)?;
        e.set_task(task)?;
        Ok(e)
    }
}

/// Runs the study on the MuJoCo body of `config` into a new run folder.
#[cfg(feature = "mujoco")]
pub fn run(config: &MorphologyConfig, opts: &StudyOptions) -> Result<MorphologySummary> {
    config.validate()?;
    let split = split_for(config)?;
    let make = body_env(config);
    run_with(config, &split, &make, opts)
}

/// Without MuJoCo the study cannot run; says how to build it.
#[cfg(not(feature = "mujoco"))]
pub fn run(config: &MorphologyConfig, _opts: &StudyOptions) -> Result<MorphologySummary> {
    config.validate()?;
    Err(needs_mujoco(&config.env))
}

/// The error of a MuJoCo study in a build without MuJoCo: how to build it.
#[cfg(not(feature = "mujoco"))]
fn needs_mujoco(env: &str) -> Error {
    Error::Usage(format!(
        "`metarl study morphology --env {env}` needs the MuJoCo environments: build with \
         `--features mujoco` (cargo build -p metarl-cli --features mujoco) after scripts/setup.sh"
    ))
}

/// Runs the study with any environment factory (`make(task)` builds an environment already
/// running `task`, episodes at most `config.max_episode_steps` long).
pub fn run_with(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    opts: &StudyOptions,
) -> Result<MorphologySummary> {
    config.validate()?;
    if split.train.is_empty() || split.eval.is_empty() || split.eval.len() != split.eval_ids.len() {
        return Err(Error::invalid(
            "task split",
            format!(
                "{} training, {} evaluation tasks",
                split.train.len(),
                split.eval.len()
            ),
            "at least one of each, with an id (or none) per evaluation task",
        ));
    }
    at_least("--threads", opts.threads as u64, 1)?;
    at_least("--checkpoint-every", opts.checkpoint_every as u64, 1)?;
    // Build one environment per task up front, so a bad task fails before any work.
    for t in split.train.iter().chain(&split.eval) {
        make(t)?;
    }
    let run = open_run(config, opts)?;
    let cells = Cells {
        dir: run.file(CELLS),
        every: opts.checkpoint_every,
        stop_after: opts.stop_after,
        config: crate::config::to_toml_string(config)?,
        board: run.file(BOARD),
    };
    std::fs::create_dir_all(&cells.dir).map_err(|e| Error::io(&cells.dir, e))?;
    let jobs: Vec<(String, u64)> = families(config)
        .iter()
        .flat_map(|m| config.seeds.iter().map(move |&s| (m.to_string(), s)))
        .collect();
    if !opts.quiet {
        eprintln!(
            "morphology {} on {} ({} preset): {} methods x {} seeds, {} training env steps each, \
             on {} threads",
            config.experiment,
            config.env,
            config.preset,
            config.methods.len(),
            config.seeds.len(),
            config.total_steps,
            opts.threads.min(jobs.len())
        );
        eprintln!(
            "  live curves: tensorboard --logdir {}; progress: metarl study morphology \
             --status {}",
            cells.board.display(),
            run.path.display()
        );
    }
    let started = Instant::now();
    let results: Vec<Mutex<Option<Result<Vec<JobCurve>>>>> =
        jobs.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    // A bar over the (method, seed) cells for a person at a terminal; the lines below are
    // printed above it.
    let bar = crate::progress::bar(jobs.len() as u64, "cells", opts.quiet);
    std::thread::scope(|scope| {
        for _ in 0..opts.threads.min(jobs.len()) {
            scope.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::SeqCst);
                    let Some((method, seed)) = jobs.get(j) else {
                        break;
                    };
                    let r = cells.run(config, split, make, method, *seed);
                    bar.inc(1);
                    if !opts.quiet {
                        bar.suspend(|| match &r {
                            Ok(cs) => {
                                for c in cs {
                                    eprintln!(
                                        "  {} seed {seed}: final eval return {:.1} ({:.0} s)",
                                        c.method,
                                        c.points.last().map_or(f64::NAN, |p| p.eval_return),
                                        c.wall_seconds
                                    );
                                }
                            }
                            Err(e) => eprintln!("  {method} seed {seed}: {e}"),
                        });
                    }
                    if let Ok(mut slot) = results[j].lock() {
                        *slot = Some(r);
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    let mut curves = Vec::with_capacity(jobs.len());
    for (slot, (m, s)) in results.into_iter().zip(&jobs) {
        let r = slot
            .into_inner()
            .map_err(|_| Error::Other(format!("job {m} seed {s}: a worker panicked")))?
            .ok_or_else(|| Error::Other(format!("job {m} seed {s} did not run")))?;
        curves.extend(r?);
    }
    let wall = started.elapsed().as_secs_f64();
    let agg: Vec<MethodCurve> = config
        .methods
        .iter()
        .map(|m| aggregate(m, &curves))
        .collect();
    let results: Vec<MethodResult> = config
        .methods
        .iter()
        .zip(&agg)
        .map(|(m, a)| method_result(m, a, &curves, config.total_steps))
        .collect();
    write_metrics(&run, &curves)?;
    write_curve(&run, &agg)?;
    plot(config, &agg).save_png(&run.file("return_vs_steps.png"))?;
    let summary = MorphologySummary {
        study: "morphology".into(),
        preset: config.preset.clone(),
        env: config.env.clone(),
        experiment: config.experiment.clone(),
        split: split.clone(),
        seeds: config.seeds.clone(),
        total_steps: config.total_steps,
        results,
        curves: agg,
        jobs: curves,
        wall_seconds: wall,
        threads: opts.threads.min(jobs.len()),
        run_dir: run.path.clone(),
    };
    run.write_summary(&summary)?;
    metarl_core::io::write_atomic_str(&run.file("report.md"), &report(config, &summary))?;
    Ok(summary)
}

/// Runs one job: `mtppo`, or `mql` (the curves of whichever of MQL and TD3-context the
/// config asks for, from one training run).
/// Subfolder of a run folder with the cells' checkpoints and finished curves.
pub const CELLS: &str = "cells";

/// Opens the run folder: a new one, or (`opts.resume`) the existing one holding this study.
fn open_run(config: &MorphologyConfig, opts: &StudyOptions) -> Result<RunDir> {
    if opts.resume {
        let dir = opts.out.as_deref().ok_or_else(|| {
            Error::Usage("resuming a study needs its run folder (--resume DIR)".into())
        })?;
        let saved = load_config(dir)?;
        if &saved != config {
            return Err(Error::Usage(format!(
                "{}: the study there was started with another configuration; a resumed study \
                 keeps its config.toml (only --threads may change)",
                dir.display()
            )));
        }
        return RunDir::open(dir);
    }
    if let Some(dir) = opts.out.as_deref()
        && dir.join("config.toml").exists()
    {
        return Err(Error::Usage(format!(
            "{} already holds a study (config.toml exists); continue it with `metarl study \
             morphology --resume {}`, or choose another --out",
            dir.display(),
            dir.display()
        )));
    }
    let run = RunDir::create(&opts.runs_root, "morphology", opts.out.as_deref())?;
    run.write_config(config)?;
    Ok(run)
}

/// The config of the study in run folder `dir` (its `config.toml`), validated.
pub fn load_config(dir: &Path) -> Result<MorphologyConfig> {
    let path = RunDir::open(dir)?.file("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let config: MorphologyConfig = toml::from_str(&text).map_err(|e| Error::Corrupt {
        path: path.clone(),
        what: format!("not a morphology study config: {e}"),
    })?;
    config.validate()?;
    Ok(config)
}

/// The study's learners, one (family, seed) cell each: MT-PPO, and MQL (whose one training
/// run gives both the MQL and the TD3-context curves).
fn families(config: &MorphologyConfig) -> Vec<&'static str> {
    let mut out = Vec::new();
    if config.methods.iter().any(|m| m == "mtppo") {
        out.push("mtppo");
    }
    if config.runs_mql() {
        out.push("mql");
    }
    out
}

/// Where one (family, seed) cell of a study stands (`metarl study morphology --status`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CellStatus {
    /// `mtppo-seed1`, `mql-seed2`, ...: the cell's file stem in `cells/`.
    pub cell: String,
    /// `done`, `running` (a checkpoint, the cell unfinished) or `not started`.
    pub state: String,
    /// Training env steps of the cell's latest evaluation.
    pub env_steps: u64,
    /// The cell's budget (the study's `total_steps`).
    pub total_steps: u64,
    /// Mean evaluation return at that point (MQL cells: TD3-context's, unadapted), if any.
    pub eval_return: Option<f64>,
    /// MQL cells: the adapted copy's return at that point.
    pub adapted_return: Option<f64>,
    /// Wall time spent on the cell so far, over all sittings.
    pub wall_seconds: f64,
    /// A running cell's time to finish at the rate it has had so far (its sittings' wall time
    /// per env step; the steps after its last checkpoint are redone after a kill).
    pub eta_seconds: Option<f64>,
}

/// The state of every cell of the study in run folder `dir`, from the finished cells' curves
/// and the checkpoints' headers (nothing is loaded into a learner, so this is quick even with
/// replay buffers of hundreds of megabytes, and safe while the study runs).
pub fn status(dir: &Path) -> Result<Vec<CellStatus>> {
    let config = load_config(dir)?;
    let cells = RunDir::open(dir)?.file(CELLS);
    let last = |points: &[SavedPoint]| {
        points
            .last()
            .map(|p| (p.env_steps, f64::from_bits(p.eval_return)))
    };
    let mut out = Vec::new();
    for family in families(&config) {
        for &seed in &config.seeds {
            let stem = Cells::stem(family, seed);
            let done = cells.join(format!("{stem}.json"));
            let checkpoint = cells.join(format!("{stem}.safetensors"));
            let mut st = CellStatus {
                cell: stem.clone(),
                state: "not started".into(),
                env_steps: 0,
                total_steps: config.total_steps,
                eval_return: None,
                adapted_return: None,
                wall_seconds: 0.0,
                eta_seconds: None,
            };
            if done.is_file() {
                let text = std::fs::read_to_string(&done).map_err(|e| Error::io(&done, e))?;
                let curves: Vec<SavedCurve> =
                    serde_json::from_str(&text).map_err(|e| Error::Corrupt {
                        path: done.clone(),
                        what: format!("not a finished cell: {e}"),
                    })?;
                st.state = "done".into();
                for c in &curves {
                    let (steps, ret) = last(&c.points).unwrap_or((0, f64::NAN));
                    st.env_steps = st.env_steps.max(steps);
                    st.wall_seconds = f64::from_bits(c.wall_seconds);
                    match c.method.as_str() {
                        "mql" => st.adapted_return = Some(ret),
                        _ => st.eval_return = Some(ret),
                    }
                }
            } else if checkpoint.is_file() {
                let meta = Checkpoint::read_metadata(&checkpoint)?;
                let progress = meta.get("progress").ok_or_else(|| Error::Corrupt {
                    path: checkpoint.clone(),
                    what: "no `progress` metadata: not a study cell".into(),
                })?;
                let bad = |e: serde_json::Error| Error::Corrupt {
                    path: checkpoint.clone(),
                    what: format!("unreadable progress: {e}"),
                };
                st.state = "running".into();
                let (steps, ret, adapted, wall) = if family == "mql" {
                    let p: MqlProgress = serde_json::from_str(progress).map_err(bad)?;
                    let (steps, ret) = last(&p.plain).unwrap_or((0, f64::NAN));
                    let adapted = last(&p.adapted).map(|a| a.1);
                    (steps, Some(ret), adapted, p.wall_seconds)
                } else {
                    let p: PpoProgress = serde_json::from_str(progress).map_err(bad)?;
                    let (steps, ret) = last(&p.points).unwrap_or((0, f64::NAN));
                    (steps, Some(ret), None, p.wall_seconds)
                };
                st.env_steps = steps;
                st.eval_return = ret;
                st.adapted_return = adapted;
                st.wall_seconds = f64::from_bits(wall);
                if steps > 0 {
                    let left = config.total_steps.saturating_sub(steps) as f64;
                    st.eta_seconds = Some(st.wall_seconds / steps as f64 * left);
                }
            }
            out.push(st);
        }
    }
    Ok(out)
}

/// Runs one job without checkpoints: `mtppo`, or `mql` (the curves of whichever of MQL and
/// TD3-context the config asks for, from one training run).
pub fn run_job(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    family: &str,
    seed: u64,
) -> Result<Vec<JobCurve>> {
    match family {
        "mtppo" => Ok(vec![run_mtppo(config, split, make, seed, None)?]),
        "mql" => run_mql(config, split, make, seed, None),
        other => Err(Error::invalid("job", other, "mtppo, mql")),
    }
}

/// File name ending of a finished cell's policy: `cells/<family>-seed<seed>.policy.safetensors`.
pub const POLICY_SUFFIX: &str = ".policy.safetensors";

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
    let cells_dir = dir.join(CELLS);
    // A finished cell's policy, else a running cell's last checkpoint (the learner as it was
    // then, to watch a long run's progress).
    let policy_file = cells_dir.join(format!("{cell}{POLICY_SUFFIX}"));
    let checkpoint = cells_dir.join(format!("{cell}.safetensors"));
    let (path, finished) = if policy_file.is_file() {
        (policy_file, true)
    } else if checkpoint.is_file() {
        (checkpoint, false)
    } else {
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
        return Err(Error::Usage(format!(
            "cell {cell} of {} has no trained policy: {why}",
            dir.display()
        )));
    };
    let ck = Checkpoint::load(&path)?;
    if ck.require_meta("config")? != crate::config::to_toml_string(&config)? {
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
        let ppo = Ppo::load(&ck, "ppo", seen.observation_space(), seen.action_space())?;
        let steps = ppo.counters().global_step;
        (
            CellPolicy::MtPpo {
                ppo: Box::new(ppo),
                task_id,
            },
            steps,
        )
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

/// Where and how often the cells of a study checkpoint.
struct Cells {
    dir: PathBuf,
    every: usize,
    stop_after: Option<u64>,
    /// The study's config as TOML, stored with every checkpoint and compared on load.
    config: String,
    /// Root of the curves' TensorBoard runs (`tb/`).
    board: PathBuf,
}

/// One cell's checkpoint file and progress.
struct Cell<'a> {
    cells: &'a Cells,
    checkpoint: PathBuf,
    /// Where the finished cell keeps its trained policy ([`load_cell_policy`]).
    policy: PathBuf,
}

impl Cells {
    fn stem(family: &str, seed: u64) -> String {
        format!("{family}-seed{seed}")
    }

    /// Runs (or continues, or skips when finished) cell (`family`, `seed`).
    fn run(
        &self,
        config: &MorphologyConfig,
        split: &TaskSplit,
        make: &MakeEnv<'_>,
        family: &str,
        seed: u64,
    ) -> Result<Vec<JobCurve>> {
        let stem = Self::stem(family, seed);
        let done = self.dir.join(format!("{stem}.json"));
        if done.is_file() {
            let text = std::fs::read_to_string(&done).map_err(|e| Error::io(&done, e))?;
            let saved: Vec<SavedCurve> =
                serde_json::from_str(&text).map_err(|e| Error::Corrupt {
                    path: done.clone(),
                    what: format!("not a finished cell: {e}"),
                })?;
            let curves: Vec<JobCurve> = saved.iter().map(SavedCurve::restore).collect();
            // Cells finished by a version without boards get theirs now.
            for c in &curves {
                let run = Self::stem(&c.method, c.seed);
                if !self.board.join(&run).is_dir() {
                    Board::start(&self.board, &run, &c.points, &c.adaptation)?;
                }
            }
            return Ok(curves);
        }
        let cell = Cell {
            cells: self,
            checkpoint: self.dir.join(format!("{stem}.safetensors")),
            policy: self.dir.join(format!("{stem}{POLICY_SUFFIX}")),
        };
        let curves = match family {
            "mtppo" => vec![run_mtppo(config, split, make, seed, Some(&cell))?],
            "mql" => run_mql(config, split, make, seed, Some(&cell))?,
            other => return Err(Error::invalid("job", other, "mtppo, mql")),
        };
        let saved: Vec<SavedCurve> = curves.iter().map(SavedCurve::of).collect();
        let text =
            serde_json::to_string(&saved).map_err(|e| Error::Other(format!("cell {stem}: {e}")))?;
        metarl_core::io::write_atomic_str(&done, &text)?;
        // The finished curves replace the checkpoint (replay buffers make it large).
        if cell.checkpoint.exists() {
            std::fs::remove_file(&cell.checkpoint).map_err(|e| Error::io(&cell.checkpoint, e))?;
        }
        Ok(curves)
    }
}

impl Cell<'_> {
    /// The cell's last checkpoint, if it has one (written with this study's config).
    fn load(&self) -> Result<Option<Checkpoint>> {
        if !self.checkpoint.is_file() {
            return Ok(None);
        }
        let ck = Checkpoint::load(&self.checkpoint)?;
        crate::run::warn_if_other_kernels(&ck);
        if ck.require_meta("config")? != self.cells.config {
            return Err(Error::Usage(format!(
                "{} was written by a study with another configuration",
                self.checkpoint.display()
            )));
        }
        Ok(Some(ck))
    }

    /// Whether to checkpoint once `points` evaluations (counting the one before training)
    /// are done; the caller skips the last one (a finished cell writes its curves instead).
    fn due(&self, points: usize) -> bool {
        points % self.cells.every == 0
    }

    fn save(&self, mut ck: Checkpoint) -> Result<()> {
        ck.set_meta("config", self.cells.config.clone());
        ck.save(&self.checkpoint)
    }

    /// Keeps the trained policy of the finished cell (written before the curves that mark
    /// the cell finished, so a finished cell always has it).
    fn save_policy(&self, mut ck: Checkpoint) -> Result<()> {
        ck.set_meta("config", self.cells.config.clone());
        ck.save(&self.policy)
    }

    /// The step at which this cell stops as if killed, if before `target`.
    fn stop_before(&self, target: u64) -> Option<u64> {
        self.cells.stop_after.filter(|&s| s < target)
    }
}

/// Subfolder of a run folder with one TensorBoard run per curve (`tb/<method>-seed<seed>`).
pub const BOARD: &str = "tb";

/// The TensorBoard run of one curve. It is rebuilt from the curve's points whenever its cell
/// starts, fresh or resumed: an event file cannot be cut back to a checkpoint, and a cell
/// killed after an evaluation it had not checkpointed would otherwise show that evaluation
/// twice. (The rebuilt points carry the wall time of the rebuild; steps and values are the
/// curve's.)
struct Board {
    events: EventWriter,
    /// Adaptations per evaluation point (one per evaluation task; 0 without adaptation).
    adaptations: usize,
}

impl Board {
    /// Replaces `root/run`'s event files by one holding `points` (and their `adaptation`,
    /// evaluation-task-major within a point).
    fn start(
        root: &Path,
        run: &str,
        points: &[EvalPoint],
        adaptation: &[AdaptStats],
    ) -> Result<Board> {
        let mut board = Board {
            events: EventWriter::replace(&root.join(run))?,
            adaptations: adaptation.len().checked_div(points.len()).unwrap_or(0),
        };
        let n = board.adaptations;
        for (i, p) in points.iter().enumerate() {
            let a = adaptation.get(i * n..(i + 1) * n).unwrap_or_default();
            board.write(p, a)?;
        }
        board.events.flush()?;
        Ok(board)
    }

    /// Adds the curve's newest point: the last of `points`, with the adaptations of it at the
    /// end of `adaptation`.
    fn push(&mut self, points: &[EvalPoint], adaptation: &[AdaptStats]) -> Result<()> {
        let Some(p) = points.last() else {
            return Ok(());
        };
        let n = self.adaptations.min(adaptation.len());
        self.write(p, &adaptation[adaptation.len() - n..])?;
        // Flushed per point, so TensorBoard shows a running study's evaluations as they come.
        self.events.flush()
    }

    fn write(&mut self, p: &EvalPoint, adaptation: &[AdaptStats]) -> Result<()> {
        let step = p.env_steps as i64;
        let mut scalar = |tag: &str, v: f64| -> Result<()> {
            // NaN marks "none" (no training episode finished yet, no propensity model).
            if v.is_finite() {
                self.events.add_scalar(tag, step, v as f32)?;
            }
            Ok(())
        };
        scalar("eval/return", p.eval_return)?;
        for (k, v) in p.per_task.iter().enumerate() {
            scalar(&format!("eval/return_task{k}"), *v)?;
        }
        scalar("train/episode_return", p.train_return)?;
        if !adaptation.is_empty() {
            let avg =
                |f: fn(&AdaptStats) -> f64| mean(&adaptation.iter().map(f).collect::<Vec<_>>());
            scalar("adapt/ess", avg(|a| a.ess))?;
            scalar("adapt/lambda", avg(|a| a.lambda))?;
            scalar("adapt/propensity_accuracy", avg(|a| a.propensity_accuracy))?;
        }
        Ok(())
    }
}

impl Cell<'_> {
    /// The board of this cell's curve `method`, rebuilt from its points so far.
    fn board(
        &self,
        method: &str,
        seed: u64,
        points: &[EvalPoint],
        adaptation: &[AdaptStats],
    ) -> Result<Board> {
        Board::start(
            &self.cells.board,
            &Cells::stem(method, seed),
            points,
            adaptation,
        )
    }
}

fn stopped(steps: u64) -> Error {
    Error::Other(format!(
        "stopped after {steps} training env steps as asked (stop_after); continue with --resume"
    ))
}

fn bits(xs: &[f64]) -> Vec<u64> {
    xs.iter().map(|x| x.to_bits()).collect()
}

fn from_bits(xs: &[u64]) -> Vec<f64> {
    xs.iter().map(|&b| f64::from_bits(b)).collect()
}

/// An [`EvalPoint`] with its floats as bit patterns (JSON has no NaN; resumes are exact).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedPoint {
    env_steps: u64,
    eval_return: u64,
    per_task: Vec<u64>,
    train_return: u64,
}

impl SavedPoint {
    fn of(p: &EvalPoint) -> Self {
        SavedPoint {
            env_steps: p.env_steps,
            eval_return: p.eval_return.to_bits(),
            per_task: bits(&p.per_task),
            train_return: p.train_return.to_bits(),
        }
    }

    fn restore(&self) -> EvalPoint {
        EvalPoint {
            env_steps: self.env_steps,
            eval_return: f64::from_bits(self.eval_return),
            per_task: from_bits(&self.per_task),
            train_return: f64::from_bits(self.train_return),
        }
    }
}

/// [`AdaptStats`] with its floats as bit patterns.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedAdapt {
    new_task_steps: usize,
    ess: u64,
    lambda: u64,
    propensity_accuracy: u64,
    mean_weight_per_task: Vec<u64>,
    updates: (usize, usize),
}

impl SavedAdapt {
    fn of(a: &AdaptStats) -> Self {
        SavedAdapt {
            new_task_steps: a.new_task_steps,
            ess: a.ess.to_bits(),
            lambda: a.lambda.to_bits(),
            propensity_accuracy: a.propensity_accuracy.to_bits(),
            mean_weight_per_task: bits(&a.mean_weight_per_task),
            updates: a.updates,
        }
    }

    fn restore(&self) -> AdaptStats {
        AdaptStats {
            new_task_steps: self.new_task_steps,
            ess: f64::from_bits(self.ess),
            lambda: f64::from_bits(self.lambda),
            propensity_accuracy: f64::from_bits(self.propensity_accuracy),
            mean_weight_per_task: from_bits(&self.mean_weight_per_task),
            updates: self.updates,
        }
    }
}

/// A finished [`JobCurve`] (`cells/<cell>.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedCurve {
    method: String,
    seed: u64,
    points: Vec<SavedPoint>,
    gradient_steps: u64,
    wall_seconds: u64,
    adaptation: Vec<SavedAdapt>,
}

impl SavedCurve {
    fn of(c: &JobCurve) -> Self {
        SavedCurve {
            method: c.method.clone(),
            seed: c.seed,
            points: c.points.iter().map(SavedPoint::of).collect(),
            gradient_steps: c.gradient_steps,
            wall_seconds: c.wall_seconds.to_bits(),
            adaptation: c.adaptation.iter().map(SavedAdapt::of).collect(),
        }
    }

    fn restore(&self) -> JobCurve {
        JobCurve {
            method: self.method.clone(),
            seed: self.seed,
            points: self.points.iter().map(SavedPoint::restore).collect(),
            gradient_steps: self.gradient_steps,
            wall_seconds: f64::from_bits(self.wall_seconds),
            adaptation: self.adaptation.iter().map(SavedAdapt::restore).collect(),
        }
    }
}

/// The environments' saved states (metadata `envs` of a cell checkpoint).
fn save_envs(envs: &[Box<dyn Env>]) -> Result<Vec<Vec<u8>>> {
    envs.iter().map(|e| e.save_state()).collect()
}

fn load_envs(envs: &mut [Box<dyn Env>], states: &[Vec<u8>], ck: &Checkpoint) -> Result<()> {
    if states.len() != envs.len() {
        return Err(Error::Corrupt {
            path: ck.source().to_path_buf(),
            what: format!(
                "{} environment states for {} environments",
                states.len(),
                envs.len()
            ),
        });
    }
    for (e, s) in envs.iter_mut().zip(states) {
        e.load_state(s)?;
    }
    Ok(())
}

/// Progress of an MQL cell besides the learner (metadata `progress`).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct MqlProgress {
    plain: Vec<SavedPoint>,
    adapted: Vec<SavedPoint>,
    adaptation: Vec<SavedAdapt>,
    next_eval: u64,
    wall_seconds: u64,
}

/// Progress of an MT-PPO cell besides the learner and its batch (metadata `progress`).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct PpoProgress {
    points: Vec<SavedPoint>,
    iteration: u64,
    done: u64,
    next_eval: u64,
    gradient_steps: u64,
    wall_seconds: u64,
}

fn run_mql(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    seed: u64,
    cell: Option<&Cell<'_>>,
) -> Result<Vec<JobCurve>> {
    let started = Instant::now();
    let env0 = make(&split.train[0])?;
    let mut envs: Vec<Box<dyn Env>> = split.train.iter().map(make).collect::<Result<_>>()?;
    let want = |m: &str| config.methods.iter().any(|x| x == m);
    // On seen tasks (multitask) MQL is the meta-trained policy itself; adaptation is for a
    // new task.
    let adapt = want("mql") && config.zero_shot();
    let (episodes, max_steps) = (config.eval_episodes, config.max_episode_steps);
    let ck = match cell {
        Some(c) => c.load()?,
        None => None,
    };
    let mut plain_points = Vec::new();
    let mut adapted_points = Vec::new();
    let mut adapt_stats = Vec::new();
    let mut next_eval = config.eval_every;
    let mut wall_before = 0.0;
    let mut mql = match &ck {
        None => Mql::new(
            config.mql.clone(),
            split.train.len(),
            env0.observation_space(),
            env0.action_space(),
            derive_seed(seed, &[1]),
        )?,
        Some(ck) => {
            let mql = Mql::load(ck, "mql", env0.observation_space(), env0.action_space())?;
            load_envs(&mut envs, &ck.json::<Vec<Vec<u8>>>("envs")?, ck)?;
            let p: MqlProgress = ck.json("progress")?;
            plain_points = p.plain.iter().map(SavedPoint::restore).collect();
            adapted_points = p.adapted.iter().map(SavedPoint::restore).collect();
            adapt_stats = p.adaptation.iter().map(SavedAdapt::restore).collect();
            next_eval = p.next_eval;
            wall_before = f64::from_bits(p.wall_seconds);
            mql
        }
    };
    let mut recent = Vec::new();
    let evaluate = |mql: &mut Mql,
                    done: u64,
                    recent: &mut Vec<f64>,
                    plain_points: &mut Vec<EvalPoint>,
                    adapted_points: &mut Vec<EvalPoint>,
                    adapt_stats: &mut Vec<AdaptStats>|
     -> Result<()> {
        let point = plain_points.len() as u64;
        let plain = evaluate_all(split, make, seed, point, |mut env, _, s| {
            Ok(mql
                .evaluate(env.as_mut(), episodes, s, max_steps)?
                .mean_return)
        })?;
        let train_return = mean(recent);
        recent.clear();
        if adapt {
            let adapted = evaluate_all(split, make, seed, point, |mut env, _, s| {
                let (mut nets, st) = mql.adapt(env.as_mut(), derive_seed(s, &[1]))?;
                adapt_stats.push(st);
                Ok(mql
                    .evaluate_adapted(&mut nets, env.as_mut(), episodes, s, max_steps)?
                    .mean_return)
            })?;
            adapted_points.push(EvalPoint {
                env_steps: done,
                eval_return: mean(&adapted),
                per_task: adapted,
                train_return,
            });
        }
        plain_points.push(EvalPoint {
            env_steps: done,
            eval_return: mean(&plain),
            per_task: plain,
            train_return,
        });
        Ok(())
    };
    if ck.is_none() {
        evaluate(
            &mut mql,
            0,
            &mut recent,
            &mut plain_points,
            &mut adapted_points,
            &mut adapt_stats,
        )?;
    }
    // A board per curve of the cell, with whether it is the adapted one.
    let mut boards = Vec::new();
    if let Some(c) = cell {
        if want("mql") {
            let b = if adapt {
                c.board("mql", seed, &adapted_points, &adapt_stats)?
            } else {
                c.board("mql", seed, &plain_points, &[])?
            };
            boards.push((adapt, b));
        }
        if want("td3-context") {
            boards.push((false, c.board("td3-context", seed, &plain_points, &[])?));
        }
    }
    while mql.counters().global_step < config.total_steps {
        let target = next_eval.min(config.total_steps);
        if let Some(s) = cell.and_then(|c| c.stop_before(target)) {
            mql.train_until(&mut envs, s)?;
            return Err(stopped(mql.counters().global_step));
        }
        mql.train_until(&mut envs, target)?;
        recent.extend(mql.drain_episodes().into_iter().map(|(_, r)| r));
        let done = mql.counters().global_step;
        while next_eval <= done {
            next_eval += config.eval_every;
        }
        evaluate(
            &mut mql,
            done,
            &mut recent,
            &mut plain_points,
            &mut adapted_points,
            &mut adapt_stats,
        )?;
        for (adapted, b) in &mut boards {
            if *adapted {
                b.push(&adapted_points, &adapt_stats)?;
            } else {
                b.push(&plain_points, &[])?;
            }
        }
        if let Some(c) = cell
            && done < config.total_steps
            && c.due(plain_points.len())
        {
            // Episodes are drained and `recent` is empty right after an evaluation.
            let mut ck = Checkpoint::new();
            mql.save(&mut ck, "mql")?;
            ck.set_json("envs", &save_envs(&envs)?)?;
            ck.set_json(
                "progress",
                &MqlProgress {
                    plain: plain_points.iter().map(SavedPoint::of).collect(),
                    adapted: adapted_points.iter().map(SavedPoint::of).collect(),
                    adaptation: adapt_stats.iter().map(SavedAdapt::of).collect(),
                    next_eval,
                    wall_seconds: (wall_before + started.elapsed().as_secs_f64()).to_bits(),
                },
            )?;
            c.save(ck)?;
        }
    }
    if let Some(c) = cell {
        let mut ck = Checkpoint::new();
        mql.save_policy(&mut ck, "mql")?;
        c.save_policy(ck)?;
    }
    let gradient_steps = mql.counters().updates;
    let wall = wall_before + started.elapsed().as_secs_f64();
    let mut out = Vec::new();
    if want("mql") {
        out.push(JobCurve {
            method: "mql".into(),
            seed,
            points: if adapt {
                adapted_points
            } else {
                plain_points.clone()
            },
            gradient_steps,
            wall_seconds: wall,
            adaptation: adapt_stats.clone(),
        });
    }
    if want("td3-context") {
        out.push(JobCurve {
            method: "td3-context".into(),
            seed,
            points: plain_points,
            gradient_steps,
            wall_seconds: wall,
            adaptation: Vec::new(),
        });
    }
    Ok(out)
}

/// Evaluates a policy (`eval(env, id, seed)`) on every evaluation task; task `k` at point `p`
/// gets the evaluation seed `derive_seed(seed, [9, p, k])` (episodes derive theirs from it).
fn evaluate_all(
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    seed: u64,
    point: u64,
    mut eval: impl FnMut(Box<dyn Env>, Option<usize>, u64) -> Result<f64>,
) -> Result<Vec<f64>> {
    split
        .eval
        .iter()
        .zip(&split.eval_ids)
        .enumerate()
        .map(|(k, (task, id))| eval(make(task)?, *id, derive_seed(seed, &[9, point, k as u64])))
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn run_mtppo(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    seed: u64,
    cell: Option<&Cell<'_>>,
) -> Result<JobCurve> {
    let started = Instant::now();
    let env0 = make(&split.train[0])?;
    let mut mt = MtPpo::new(
        config.mtppo.clone(),
        split.train.clone(),
        env0.observation_space(),
        env0.action_space(),
        derive_seed(seed, &[0]),
    )?;
    let steps = config.mtppo.ppo.num_steps;
    let per_iter = (mt.num_envs() * steps) as u64;
    let iterations = (config.total_steps / per_iter).max(1);
    mt.ppo_mut().anneal_over(iterations);
    let ept = config.mtppo.envs_per_task;
    let train = &split.train;
    let mut vec = mt.make_vec_env(|i| make(&train[i / ept]), 1)?;
    let episodes = config.eval_episodes;
    let max_steps = config.max_episode_steps;
    let eval_at = |mt: &mut MtPpo, point: u64| {
        evaluate_all(split, make, seed, point, |env, id, s| {
            Ok(mt.evaluate(env, id, episodes, s, max_steps)?.mean_return)
        })
    };
    let ck = match cell {
        Some(c) => c.load()?,
        None => None,
    };
    let (mut points, mut start, mut done, mut next_eval, mut gradient_steps, wall_before) =
        match &ck {
            None => {
                let per_task = eval_at(&mut mt, 0)?;
                let first = EvalPoint {
                    env_steps: 0,
                    eval_return: mean(&per_task),
                    per_task,
                    train_return: f64::NAN,
                };
                (vec![first], 0, 0u64, config.eval_every, 0, 0.0)
            }
            Some(ck) => {
                *mt.ppo_mut() = Ppo::load(ck, "ppo", vec.observation_space(), vec.action_space())?;
                vec.restore(&ck.json::<VecEnvSnapshot>("vec_env")?)?;
                let p: PpoProgress = ck.json("progress")?;
                (
                    p.points.iter().map(SavedPoint::restore).collect(),
                    p.iteration,
                    p.done,
                    p.next_eval,
                    p.gradient_steps,
                    f64::from_bits(p.wall_seconds),
                )
            }
        };
    let mut board = match cell {
        Some(c) => Some(c.board("mtppo", seed, &points, &[])?),
        None => None,
    };
    let mut recent = Vec::new();
    while start < iterations {
        let it = start;
        start += 1;
        if let Some(s) = cell.and_then(|c| c.cells.stop_after)
            && done >= s
        {
            return Err(stopped(done));
        }
        let buf = mt.collect(&mut vec, steps)?;
        recent.extend(buf.episodes.iter().map(|e| e.episode_return));
        let st = mt.update(&buf)?;
        gradient_steps += st.minibatches as u64;
        done += per_iter;
        if done >= next_eval || it + 1 == iterations {
            while next_eval <= done {
                next_eval += config.eval_every;
            }
            let per_task = eval_at(&mut mt, points.len() as u64)?;
            points.push(EvalPoint {
                env_steps: done,
                eval_return: mean(&per_task),
                per_task,
                train_return: mean(&recent),
            });
            recent.clear();
            if let Some(b) = &mut board {
                b.push(&points, &[])?;
            }
            if let Some(c) = cell
                && it + 1 < iterations
                && c.due(points.len())
            {
                let mut ck = Checkpoint::new();
                mt.ppo().save(&mut ck, "ppo")?;
                ck.set_json("vec_env", &vec.snapshot()?)?;
                ck.set_json(
                    "progress",
                    &PpoProgress {
                        points: points.iter().map(SavedPoint::of).collect(),
                        iteration: start,
                        done,
                        next_eval,
                        gradient_steps,
                        wall_seconds: (wall_before + started.elapsed().as_secs_f64()).to_bits(),
                    },
                )?;
                c.save(ck)?;
            }
        }
    }
    if let Some(c) = cell {
        let mut ck = Checkpoint::new();
        mt.ppo().save(&mut ck, "ppo")?;
        c.save_policy(ck)?;
    }
    Ok(JobCurve {
        method: "mtppo".into(),
        seed,
        points,
        gradient_steps,
        wall_seconds: wall_before + started.elapsed().as_secs_f64(),
        adaptation: Vec::new(),
    })
}

/// Mean and spread over seeds of `method`'s curves (points matched by index; every seed of a
/// method has the same evaluation steps).
pub fn aggregate(method: &str, curves: &[JobCurve]) -> MethodCurve {
    let mine: Vec<&JobCurve> = curves.iter().filter(|c| c.method == method).collect();
    let len = mine.iter().map(|c| c.points.len()).min().unwrap_or(0);
    let col = |i: usize| -> Vec<f64> { mine.iter().map(|c| c.points[i].eval_return).collect() };
    let mut out = MethodCurve {
        method: method.into(),
        env_steps: Vec::with_capacity(len),
        mean: Vec::with_capacity(len),
        min: Vec::with_capacity(len),
        max: Vec::with_capacity(len),
        std: Vec::with_capacity(len),
    };
    for i in 0..len {
        let v = col(i);
        let m = mean(&v);
        out.env_steps.push(mine[0].points[i].env_steps);
        out.mean.push(m);
        out.min
            .push(v.iter().copied().fold(f64::INFINITY, f64::min));
        out.max
            .push(v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        out.std
            .push((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt());
    }
    out
}

fn method_result(method: &str, agg: &MethodCurve, curves: &[JobCurve], total: u64) -> MethodResult {
    let mine: Vec<&JobCurve> = curves.iter().filter(|c| c.method == method).collect();
    let finals: Vec<f64> = mine
        .iter()
        .map(|c| c.points.last().map_or(f64::NAN, |p| p.eval_return))
        .collect();
    // Points after 3/4 of the budget (at least the last one).
    let late: Vec<f64> = mine
        .iter()
        .map(|c| {
            let v: Vec<f64> = c
                .points
                .iter()
                .filter(|p| p.env_steps * 4 >= total * 3)
                .map(|p| p.eval_return)
                .collect();
            if v.is_empty() {
                c.points.last().map_or(f64::NAN, |p| p.eval_return)
            } else {
                mean(&v)
            }
        })
        .collect();
    let wall: f64 = mine.iter().map(|c| c.wall_seconds).sum();
    let steps: u64 = mine
        .iter()
        .map(|c| c.points.last().map_or(0, |p| p.env_steps))
        .sum();
    MethodResult {
        method: method.into(),
        final_return: mean(&finals),
        final_range: (
            finals.iter().copied().fold(f64::INFINITY, f64::min),
            finals.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        ),
        late_return: mean(&late),
        initial_return: agg.mean.first().copied().unwrap_or(f64::NAN),
        mean_over_curve: mean(&agg.mean),
        wall_seconds: wall,
        steps_per_second: steps as f64 / wall.max(1e-9),
    }
}

fn write_metrics(run: &RunDir, curves: &[JobCurve]) -> Result<()> {
    let tasks = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.per_task.len()))
        .max()
        .unwrap_or(0);
    let mut s = String::from("method,seed,env_steps,eval_return,train_return");
    for k in 0..tasks {
        let _ = write!(s, ",eval_return_task{k}");
    }
    s.push('\n');
    let num = |v: f64| {
        if v.is_finite() {
            v.to_string()
        } else {
            String::new()
        }
    };
    for c in curves {
        for p in &c.points {
            let _ = write!(
                s,
                "{},{},{},{},{}",
                c.method,
                c.seed,
                p.env_steps,
                num(p.eval_return),
                num(p.train_return)
            );
            for v in &p.per_task {
                let _ = write!(s, ",{}", num(*v));
            }
            s.push('\n');
        }
    }
    metarl_core::io::write_atomic_str(&run.file("metrics.csv"), &s)
}

fn write_curve(run: &RunDir, agg: &[MethodCurve]) -> Result<()> {
    let mut s = String::from("method,env_steps,mean,min,max,std\n");
    for a in agg {
        for i in 0..a.mean.len() {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{}",
                a.method, a.env_steps[i], a.mean[i], a.min[i], a.max[i], a.std[i]
            );
        }
    }
    metarl_core::io::write_atomic_str(&run.file("curve.csv"), &s)
}

/// Display name of a method.
pub fn method_label(m: &str) -> &str {
    match m {
        "mtppo" => "MT-PPO",
        "mql" => "MQL",
        "td3-context" => "TD3-context (no adaptation)",
        other => other,
    }
}

/// The figure: evaluation return vs training env steps, mean over seeds with the min-max band.
pub fn plot(config: &MorphologyConfig, agg: &[MethodCurve]) -> LineChart {
    let (what, fig) = if config.zero_shot() {
        ("zero-shot on the held-out variant", 3)
    } else {
        ("multi-task, mean over the 3 variants", 2)
    };
    LineChart {
        title: format!("{}: {what} (seed 003 Fig. {fig})", config.env),
        x_label: "training env steps".into(),
        y_label: format!(
            "eval return (deterministic, {}-step episodes; mean of {} seeds, band min-max)",
            config.max_episode_steps,
            config.seeds.len()
        ),
        series: agg
            .iter()
            .map(|a| Series {
                name: method_label(&a.method).into(),
                x: a.env_steps.iter().map(|&s| s as f64).collect(),
                mean: a.mean.clone(),
                lo: a.min.clone(),
                hi: a.max.clone(),
            })
            .collect(),
        x_range: Some((0.0, config.total_steps as f64)),
        ..LineChart::default()
    }
}

/// The seed's Figure 2 (multitask) or 3 (zeroshot) from finished studies of one experiment,
/// e.g. HalfCheetah's and Ant's: one panel per study, left to right in the order given, each
/// the study's own `return_vs_steps.png` redrawn from its `summary.json`.
pub fn figure(dirs: &[PathBuf]) -> Result<Canvas> {
    if dirs.is_empty() {
        return Err(Error::Usage(
            "a figure needs the run folders of finished studies: --studies DIR,DIR".into(),
        ));
    }
    let mut first: Option<(String, &Path)> = None;
    let mut panels = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let config = load_config(dir)?;
        let path = dir.join("summary.json");
        if !path.exists() {
            return Err(Error::Usage(format!(
                "{}: the study has not finished (no summary.json); see `metarl study morphology \
                 --status {}`",
                dir.display(),
                dir.display()
            )));
        }
        let saved: SummaryCurves = serde_json::from_str(&metarl_core::io::read_to_string(&path)?)
            .map_err(|e| Error::Parse {
            path: path.clone(),
            what: format!("not a morphology study summary: {e}"),
        })?;
        match &first {
            None => first = Some((config.experiment.clone(), dir)),
            Some((experiment, d)) if *experiment != config.experiment => {
                return Err(Error::invalid(
                    format!("--studies {}", dir.display()),
                    &config.experiment,
                    format!(
                        "studies of one experiment (figure of {experiment}, from {})",
                        d.display()
                    ),
                ));
            }
            Some(_) => {}
        }
        let curves: Vec<MethodCurve> = saved
            .curves
            .into_iter()
            .map(SummaryCurve::restore)
            .collect();
        panels.push(plot(&config, &curves).render()?);
    }
    Ok(Canvas::hstack(&panels, crate::draw::BG))
}

/// The aggregated curves of a `summary.json`, read back. JSON has no NaN (`serde_json` writes
/// it as `null`), so values are read as optional and `null` becomes NaN again.
#[derive(Deserialize)]
struct SummaryCurves {
    curves: Vec<SummaryCurve>,
}

#[derive(Deserialize)]
struct SummaryCurve {
    method: String,
    env_steps: Vec<u64>,
    mean: Vec<Option<f64>>,
    min: Vec<Option<f64>>,
    max: Vec<Option<f64>>,
    std: Vec<Option<f64>>,
}

impl SummaryCurve {
    fn restore(self) -> MethodCurve {
        let nan = |v: Vec<Option<f64>>| v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect();
        MethodCurve {
            method: self.method,
            env_steps: self.env_steps,
            mean: nan(self.mean),
            min: nan(self.min),
            max: nan(self.max),
            std: nan(self.std),
        }
    }
}

/// What the seed says for this body and experiment (seed 003, sections 3.2 and 3.3).
pub fn seed_claim(env: &str, experiment: &str) -> &'static str {
    match (env, experiment) {
        ("half-cheetah", "multitask") => {
            "MQL outperformed MT-PPO on HalfCheetah in the multi-task experiment."
        }
        ("ant", "multitask") => {
            "On Ant, MT-PPO performed about as well as MQL but was much slower to reach that level."
        }
        (_, "zeroshot") => {
            "MQL outperformed MT-PPO on the held-out variant (both Ant and HalfCheetah); MT-PPO \
             improved too, but slowly."
        }
        _ => "",
    }
}

fn report(config: &MorphologyConfig, s: &MorphologySummary) -> String {
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# morphology: {} on {} ({} preset)\n",
        s.experiment, s.env, s.preset
    );
    let scales = |ts: &[Task]| -> String {
        ts.iter()
            .map(|t| match t {
                Task::LegScale { scales } => format!("{:.3}", scales.first().unwrap_or(&f64::NAN)),
                other => other.describe(),
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        r,
        "Training tasks (leg scale): {}; evaluation tasks: {}{}.\n",
        scales(&s.split.train),
        scales(&s.split.eval),
        if config.zero_shot() {
            " (held out)"
        } else {
            " (the training tasks)"
        }
    );
    let _ = writeln!(
        r,
        "{} training env steps per method and seed, seeds {:?}; evaluation every {} steps, {} \
         deterministic episode(s) of at most {} steps per evaluation task. MT-PPO: {} copy per \
         task, {} steps per copy per rollout, task id in the observation: {}.\n",
        s.total_steps,
        s.seeds,
        config.eval_every,
        config.eval_episodes,
        config.max_episode_steps,
        config.mtppo.envs_per_task,
        config.mtppo.ppo.num_steps,
        if config.mtppo.task_id { "yes" } else { "no" }
    );
    let _ = writeln!(r, "![return vs env steps](return_vs_steps.png)\n");
    let _ = writeln!(
        r,
        "| method | before training | final (seed range) | last quarter | mean over curve | wall time | env steps/s |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for m in &s.results {
        let _ = writeln!(
            r,
            "| {} | {:.1} | {:.1} ({:.1} to {:.1}) | {:.1} | {:.1} | {:.0} s | {:.0} |",
            method_label(&m.method),
            m.initial_return,
            m.final_return,
            m.final_range.0,
            m.final_range.1,
            m.late_return,
            m.mean_over_curve,
            m.wall_seconds,
            m.steps_per_second
        );
    }
    r.push('\n');
    let _ = writeln!(r, "## Who wins\n");
    let mut sorted: Vec<&MethodResult> = s.results.iter().collect();
    sorted.sort_by(|a, b| b.late_return.total_cmp(&a.late_return));
    if sorted.len() >= 2 {
        let (a, b) = (sorted[0], sorted[1]);
        let gap = a.late_return - b.late_return;
        // Separated when the seed ranges of the final returns do not overlap.
        let separated = a.final_range.0 > b.final_range.1;
        let _ = writeln!(
            r,
            "{} leads {} by {:.1} in mean return over the last quarter of training ({:.1} vs \
             {:.1}; final {:.1} vs {:.1}); the seeds' final returns {}.\n",
            method_label(&a.method),
            method_label(&b.method),
            gap,
            a.late_return,
            b.late_return,
            a.final_return,
            b.final_return,
            if separated {
                "do not overlap"
            } else {
                "overlap, so the order is not settled by these seeds"
            }
        );
        let fast = s
            .results
            .iter()
            .max_by(|x, y| x.mean_over_curve.total_cmp(&y.mean_over_curve));
        if let Some(f) = fast {
            let _ = writeln!(
                r,
                "Learning speed (mean return over all evaluation points): {} is highest ({:.1}).\n",
                method_label(&f.method),
                f.mean_over_curve
            );
        }
    } else if let Some(a) = sorted.first() {
        let _ = writeln!(
            r,
            "Only {} ran: {:.1} before training, {:.1} over the last quarter ({:+.1}).\n",
            method_label(&a.method),
            a.initial_return,
            a.late_return,
            a.late_return - a.initial_return
        );
    }
    let get = |m: &str| s.results.iter().find(|x| x.method == m);
    if let (Some(a), Some(b)) = (get("mql"), get("td3-context")) {
        if config.zero_shot() {
            let ad: Vec<f64> = s
                .jobs
                .iter()
                .flat_map(|j| j.adaptation.iter().skip(1).map(|a| a.ess))
                .collect();
            let _ = writeln!(
                r,
                "Adaptation: MQL (adapted copy) vs TD3-context (same learner, no adaptation): \
                 {:.1} vs {:.1} over the last quarter ({:+.1}); mean ESS of the meta-training \
                 weights {:.2} (lambda = 1 - ESS). The MQL paper found TD3-context competitive.\n",
                a.late_return,
                b.late_return,
                a.late_return - b.late_return,
                mean(&ad)
            );
        }
    }
    let _ = writeln!(r, "## The seed\n\n{}\n", seed_claim(&s.env, &s.experiment));
    let _ = writeln!(r, "{}\n", agreement(s));
    let _ = writeln!(
        r,
        "Every evaluation is in `metrics.csv`, the aggregated curves in `curve.csv`, per-job \
         figures in `summary.json`."
    );
    r
}

/// Whether this run agrees with the seed's claim, stated from the numbers (never tuned).
fn agreement(s: &MorphologySummary) -> String {
    let get = |m: &str| s.results.iter().find(|r| r.method == m);
    let (Some(mql), Some(ppo)) = (get("mql"), get("mtppo")) else {
        return "This run does not include both MQL and MT-PPO, so it cannot be compared with \
                the seed's claim."
            .into();
    };
    let mql_ahead = mql.late_return > ppo.late_return;
    let faster = mql.mean_over_curve > ppo.mean_over_curve;
    let claim_mql_wins = !(s.env == "ant" && s.experiment == "multitask");
    if claim_mql_wins {
        format!(
            "Agreement: {}. MQL {} MT-PPO over the last quarter ({:.1} vs {:.1}).",
            if mql_ahead { "yes" } else { "no" },
            if mql_ahead { "beats" } else { "does not beat" },
            mql.late_return,
            ppo.late_return
        )
    } else {
        let close = (mql.late_return - ppo.late_return).abs()
            <= 0.1 * mql.late_return.abs().max(ppo.late_return.abs());
        format!(
            "Agreement on \"about as good in the end\": {} (last quarter MQL {:.1}, MT-PPO {:.1}, \
             within 10 %: {}); on \"MT-PPO slower\": {} (mean over the curve MQL {:.1}, MT-PPO {:.1}).",
            if close { "yes" } else { "no" },
            mql.late_return,
            ppo.late_return,
            close,
            if faster { "yes" } else { "no" },
            mql.mean_over_curve,
            ppo.mean_over_curve
        )
    }
}

/// Throughput of MQL meta-training (`metarl bench mql`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MqlBench {
    /// Preset whose MQL settings were used.
    pub preset: String,
    /// Environment.
    pub env: String,
    /// Env steps timed (after the burn-in, each followed by one TD3 update).
    pub steps: u64,
    /// Env steps (with their updates) per second.
    pub steps_per_second: f64,
    /// TD3 updates per second.
    pub updates_per_second: f64,
    /// Fingerprint of every network parameter after the timed steps (16 hex digits): equal
    /// across builds that compute the same bits, so a faster kernel can be checked against
    /// the one it replaces with the same command.
    pub params_fingerprint: String,
}

/// Times `steps` MQL training steps (each an env step and a TD3 update with both context
/// encoders) after the burn-in, with `preset`'s MQL settings, on the 3 training tasks of
/// `make` (single thread).
pub fn bench_mql(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    steps: u64,
) -> Result<MqlBench> {
    config.validate()?;
    at_least("--steps", steps, 1)?;
    let env0 = make(&split.train[0])?;
    let mut mql = Mql::new(
        config.mql.clone(),
        split.train.len(),
        env0.observation_space(),
        env0.action_space(),
        1,
    )?;
    let mut envs: Vec<Box<dyn Env>> = split.train.iter().map(make).collect::<Result<_>>()?;
    let burn = config.mql.td3.learning_starts + 1;
    mql.train_until(&mut envs, burn)?;
    let (s0, u0) = (mql.counters().global_step, mql.counters().updates);
    let t0 = Instant::now();
    mql.train_until(&mut envs, s0 + steps)?;
    let dt = t0.elapsed().as_secs_f64().max(1e-9);
    Ok(MqlBench {
        preset: config.preset.clone(),
        env: config.env.clone(),
        steps: mql.counters().global_step - s0,
        steps_per_second: (mql.counters().global_step - s0) as f64 / dt,
        updates_per_second: (mql.counters().updates - u0) as f64 / dt,
        params_fingerprint: format!(
            "{:016x}",
            metarl_algos::fingerprint(&[&mql.nets().flat_params()])
        ),
    })
}

/// [`bench_mql`] on the MuJoCo body's study variants (feature `mujoco`).
#[cfg(feature = "mujoco")]
pub fn bench_mql_mujoco(config: &MorphologyConfig, steps: u64) -> Result<MqlBench> {
    let split = split_for(config)?;
    let make = body_env(config);
    bench_mql(config, &split, &make, steps)
}

/// Without MuJoCo there is nothing to time; says how to build it.
#[cfg(not(feature = "mujoco"))]
pub fn bench_mql_mujoco(config: &MorphologyConfig, _steps: u64) -> Result<MqlBench> {
    config.validate()?;
    Err(Error::Usage(
        "`metarl bench mql` runs on the MuJoCo bodies: build with `--features mujoco`".into(),
    ))
}
