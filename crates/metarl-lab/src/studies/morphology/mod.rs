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
//! evaluation point), `return_vs_steps.png` and `.svg`, `summary.json` ([`MorphologySummary`]) and
//! `report.md`. While the study runs, `tb/<method>-seed<seed>/` holds one TensorBoard run per
//! curve (`tensorboard --logdir DIR/tb`): every evaluation as it happens (`eval/return`, per
//! task `eval/return_task<k>`, `train/episode_return`, and for adapted MQL `adapt/ess`,
//! `adapt/lambda`, `adapt/propensity_accuracy`).
//!
//! **Resuming.** Every (method, seed) cell checkpoints itself into `cells/` of the run folder
//! after every `checkpoint_every`-th evaluation ([`MorphologyOptions::checkpoint_every`]):
//! `cells/<family>-seed<seed>.safetensors` holds the learner (networks, targets, Adam states,
//! replay buffers, episodes in progress), its training environments' saved states and the
//! curve so far, written atomically; a finished cell writes `cells/<family>-seed<seed>.json`
//! (its curves) and drops its checkpoint. `metarl study morphology --resume DIR` (lab:
//! [`MorphologyOptions::resume`]) skips finished cells, continues the others from their last
//! checkpoint (work after it is redone, bit for bit) and writes the study's files from all
//! cells: every file is then the one an uninterrupted run writes, except the wall times.
//! Streams derive from seeds and counters, so there are no generator states to save.
//!
//! The core ([`run_with`]) takes any environment factory and task lists, so it is tested on a
//! fast environment; [`run`] binds it to the MuJoCo bodies (feature `mujoco`).
//!
//! Where things live: this file holds the config and presets, the result types and the driver
//! that schedules the cells; `cells` runs one (method, seed) cell with its checkpoints and
//! TensorBoard runs and reads where cells stand ([`status`]); `policy` loads a cell's policy
//! back ([`load_cell_policy`]); `report` turns curves into the CSVs, the figures and
//! `report.md`; `bench` times MQL ([`bench_mql`]).

use metarl_algos::mtppo::MtPpoConfig;
use metarl_algos::ppo::PpoConfig;
use metarl_algos::td3::Td3Config;
use metarl_core::validate::{self, Validate, at_least, one_of};
use metarl_core::{Env, Error, Result, Task};
use metarl_meta::mql::{AdaptConfig, AdaptStats, MqlConfig};
use metarl_records::run::{RunDir, RunOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

mod bench;
mod cells;
mod policy;
mod report;

pub use bench::{MqlBench, bench_mql, bench_mql_mujoco};
use cells::Cells;
pub use cells::{CellStatus, POLICY_SUFFIX, run_job, status};
pub use metarl_records::run::BOARD;
pub use policy::{CellPolicy, CellSource, LoadedCell, load_cell_policy, load_cell_policy_with};
pub use report::{
    FIGURE, aggregate, chart, figure, interim_plot, method_label, plot, running_chart, seed_claim,
};
use report::{method_result, report, write_curve, write_metrics};

/// Bodies the study runs on.
pub const ENVS: [&str; 2] = ["half-cheetah", "ant"];
/// The two experiments.
pub const EXPERIMENTS: [&str; 2] = ["multitask", "zeroshot"];
/// Presets. The smallest is `smoke`, as in every other study.
pub const PRESETS: [&str; 3] = ["quick", "paper", "smoke"];
/// The smallest preset's name before it was `smoke` everywhere; still accepted (configs,
/// scripts and Python calls written then), and read as `smoke`.
pub const OLD_SMOKE: &str = "tiny";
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
    /// for the effect; see docs/mql.md for wall times) or `smoke` (seconds, for tests; also
    /// accepted as `tiny`, its old name).
    pub fn preset(name: &str, env: &str, experiment: &str) -> Result<Self> {
        let name = if name == OLD_SMOKE { "smoke" } else { name };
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
            "smoke" => (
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
    layers: &[metarl_records::config::Layer],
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
    metarl_records::config::resolve(&base, layers)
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
        validate::distinct("methods", &self.methods, "methods")?;
        validate::seeds("--seeds", &self.seeds)?;
        at_least("total_steps", self.total_steps, 1)?;
        at_least("eval_every", self.eval_every, 1)?;
        metarl_core::limits::in_range(
            "eval_episodes",
            self.eval_episodes as u64,
            1,
            metarl_core::limits::MAX_EPISODES,
        )?;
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
/// sizes for `smoke`.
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
        "smoke" => MqlConfig {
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

/// How the study is driven (not part of its results): the options of every run, plus
/// resuming and how often cells checkpoint.
#[derive(Clone, Debug)]
pub struct MorphologyOptions {
    /// Folder, threads, quietness; `stop_after` stops every cell (as if the process were
    /// killed) once it has taken this many training env steps, writing nothing more, so the
    /// study fails (for tests of resuming).
    pub run: RunOptions,
    /// Continue the study in `run.out` (which must hold it, with the same config): finished
    /// cells are kept, the others continue from their checkpoints.
    pub resume: bool,
    /// Checkpoint every cell after every this many evaluations (at least 1).
    pub checkpoint_every: usize,
}

impl MorphologyOptions {
    /// Options for a new study, every evaluation checkpointed.
    pub fn new(run: RunOptions) -> Self {
        MorphologyOptions {
            run,
            resume: false,
            checkpoint_every: 1,
        }
    }
}

/// `metarl study morphology` as a [`Study`](crate::studies::Study): a new study (resuming and
/// the checkpoint interval are [`run`]'s, through [`MorphologyOptions`]).
pub struct Morphology;

impl crate::studies::Study for Morphology {
    const NAME: &'static str = "morphology";
    type Config = MorphologyConfig;
    type Summary = MorphologySummary;

    /// `preset`, `env` and `experiment` pick the defaults (as the CLI's flags do).
    fn resolve(layers: &[metarl_records::config::Layer]) -> Result<MorphologyConfig> {
        resolve_config(layers, None, None, None)
    }

    fn run(config: &MorphologyConfig, opts: &RunOptions) -> Result<MorphologySummary> {
        run(config, &MorphologyOptions::new(opts.clone()))
    }

    fn run_dir(summary: &MorphologySummary) -> &Path {
        &summary.run_dir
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
pub fn run(config: &MorphologyConfig, opts: &MorphologyOptions) -> Result<MorphologySummary> {
    config.validate()?;
    let split = split_for(config)?;
    let make = body_env(config);
    run_with(config, &split, &make, opts)
}

/// Without MuJoCo the study cannot run; says how to build it.
#[cfg(not(feature = "mujoco"))]
pub fn run(config: &MorphologyConfig, _opts: &MorphologyOptions) -> Result<MorphologySummary> {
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
    opts: &MorphologyOptions,
) -> Result<MorphologySummary> {
    check_inputs(config, split, make, opts)?;
    let run = open_run(config, opts)?;
    let cells = Cells::open(&run, config, opts)?;
    let jobs: Vec<(String, u64)> = families(config)
        .iter()
        .flat_map(|m| config.seeds.iter().map(move |&s| (m.to_string(), s)))
        .collect();
    let threads = opts.run.threads.min(jobs.len());
    if !opts.run.quiet {
        announce(config, &cells, &run, threads);
    }
    let started = Instant::now();
    let curves = run_cells(config, split, make, &cells, &jobs, threads, opts.run.quiet)?;
    let wall = started.elapsed().as_secs_f64();
    write_study(&run, config, split, curves, wall, threads)
}

/// Checks what the study is given before any work: the config, a usable task split, the
/// options, and every task's environment (one built per task, so a bad task fails now).
fn check_inputs(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    opts: &MorphologyOptions,
) -> Result<()> {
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
    at_least("--threads", opts.run.threads as u64, 1)?;
    at_least("--checkpoint-every", opts.checkpoint_every as u64, 1)?;
    for t in split.train.iter().chain(&split.eval) {
        make(t)?;
    }
    Ok(())
}

/// The lines a study starts with at a terminal: what runs, and where to watch it.
fn announce(config: &MorphologyConfig, cells: &Cells, run: &RunDir, threads: usize) {
    eprintln!(
        "morphology {} on {} ({} preset): {} methods x {} seeds, {} training env steps each, \
         on {} threads",
        config.experiment,
        config.env,
        config.preset,
        config.methods.len(),
        config.seeds.len(),
        config.total_steps,
        threads
    );
    eprintln!(
        "  live curves: tensorboard --logdir {}; progress: metarl study morphology \
         --status {}",
        cells.board_root().display(),
        run.path.display()
    );
}

/// Runs the (family, seed) cells `jobs` on `threads` workers, each taking the next cell not
/// yet taken; returns their curves in the order of `jobs` (each cell writes only its own
/// slot, so the order does not depend on which worker ran what). A failed cell fails the
/// study (the first in `jobs` order), after every cell has run.
fn run_cells(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    cells: &Cells,
    jobs: &[(String, u64)],
    threads: usize,
    quiet: bool,
) -> Result<Vec<JobCurve>> {
    let results: Vec<Mutex<Option<Result<Vec<JobCurve>>>>> =
        jobs.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    // A bar over the (method, seed) cells for a person at a terminal; the lines below are
    // printed above it.
    let bar = metarl_records::progress::bar(jobs.len() as u64, "cells", quiet);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::SeqCst);
                    let Some((method, seed)) = jobs.get(j) else {
                        break;
                    };
                    let r = cells.run(config, split, make, method, *seed);
                    bar.inc(1);
                    if !quiet {
                        bar.suspend(|| say_cell(method, *seed, &r));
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
    for (slot, (m, s)) in results.into_iter().zip(jobs) {
        let r = slot
            .into_inner()
            .map_err(|_| Error::Other(format!("job {m} seed {s}: a worker panicked")))?
            .ok_or_else(|| Error::Other(format!("job {m} seed {s} did not run")))?;
        curves.extend(r?);
    }
    Ok(curves)
}

/// The line of a cell that has run: each curve's final evaluation, or the cell's error.
fn say_cell(method: &str, seed: u64, r: &Result<Vec<JobCurve>>) {
    match r {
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
    }
}

/// The study's files from all cells' curves (`metrics.csv`, `curve.csv`, the figure,
/// `summary.json`, `report.md`); returns the summary.
fn write_study(
    run: &RunDir,
    config: &MorphologyConfig,
    split: &TaskSplit,
    curves: Vec<JobCurve>,
    wall_seconds: f64,
    threads: usize,
) -> Result<MorphologySummary> {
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
    write_metrics(run, &curves)?;
    write_curve(run, &agg)?;
    // Drawn from the curve.csv just written, exactly as `metarl plot` redraws it.
    crate::figures::save(&[chart(&run.path)?], None, &run.path.join(FIGURE))?;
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
        wall_seconds,
        threads,
        run_dir: run.path.clone(),
    };
    run.write_summary(&summary)?;
    metarl_core::io::write_atomic_str(&run.file("report.md"), &report(config, &summary))?;
    Ok(summary)
}

/// Subfolder of a run folder with the cells' checkpoints and finished curves.
pub const CELLS: &str = "cells";

/// Opens the run folder: a new one, or (`opts.resume`) the existing one holding this study.
fn open_run(config: &MorphologyConfig, opts: &MorphologyOptions) -> Result<RunDir> {
    if opts.resume {
        let dir = opts.run.out.as_deref().ok_or_else(|| {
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
        return RunDir::open_exclusive(dir);
    }
    if let Some(dir) = opts.run.out.as_deref()
        && dir.join("config.toml").exists()
    {
        return Err(Error::Usage(format!(
            "{} already holds a study (config.toml exists); continue it with `metarl study \
             morphology --resume {}`, or choose another --out",
            dir.display(),
            dir.display()
        )));
    }
    let run = RunDir::create(&opts.run.runs_root, "morphology", opts.run.out.as_deref())?;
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

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}
