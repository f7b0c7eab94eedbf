//! `metarl meta-train` (and `metarl.train({"study": "meta-train", ...})` from Python):
//! Reptile, multi-headed Reptile or first-order MAML on the reach training targets, with the
//! inner loops run by any [`Executor`]: local threads by default, Ray through the Python
//! driver (`executor = "ray"`, `python -m metarl.meta`).
//!
//! The run folder holds `config.toml`, `metrics.csv` (one row per meta-iteration),
//! `theta.json` (the meta-parameters after the last completed iteration, bit-exact JSON),
//! `checkpoint.safetensors` (everything the run's future depends on: theta, the outer Adam
//! moments and step count, the iteration, the work counts and the rows so far; task batches
//! and inner seeds derive from the seed and the iteration, so there is no generator state),
//! both written atomically after every iteration, and, at the end, `summary.json`. When an
//! iteration fails (a job keeps failing on Ray, a NaN), the completed iterations are already
//! checkpointed, `summary.json` records the error, and the error is returned.
//!
//! [`resume`] (`metarl meta-train --resume RUN_DIR`) continues a run from its checkpoint and
//! ends with theta bit-identical to an uninterrupted run's, whichever executor and thread
//! count run the rest: `metrics.csv` is rewritten from the checkpoint's rows first, and
//! TensorBoard events after a resume go to `resume-<k>/`.

use metarl_algos::ppo::PpoConfig;
use metarl_core::validate::{Validate, at_least, one_of};
use metarl_core::{Error, Result, Task};
use metarl_envs::reach::tasks;
use metarl_meta::{
    EnvSpec, Executor, FoMamlConfig, HeadSchedule, InnerConfig, InnerLearner, LocalExecutor, Maml,
    MetaLearner, MetaParams, PpoInner, Reptile, ReptileConfig, ReptileStep,
};
use metarl_nn::Checkpoint;
use metarl_records::config::{Layer, resolve};
use metarl_records::metrics::MetricsLogger;
use metarl_records::run::{RunDir, RunOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Meta-learning methods `meta-train` runs.
pub const METHODS: [&str; 3] = ["reptile", "mh-reptile", "maml-fo"];
/// Executors a config may name.
pub const EXECUTORS: [&str; 2] = ["local", "ray"];
/// Environments whose tasks are the reach training targets.
pub const ENVS: [&str; 2] = ["point3d", "reach"];
/// File name of the meta-parameter checkpoint in a run folder.
pub const THETA: &str = "theta.json";
/// File name of the full checkpoint (what [`resume`] continues from).
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// Prefix of the meta-learner's entries in [`CHECKPOINT`].
const PREFIX: &str = "meta";

/// Everything a meta-training run is made of; `config.toml` of its run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetaTrainConfig {
    /// `reptile`, `mh-reptile` or `maml-fo`.
    pub method: String,
    /// Run seed: theta's initialisation, task batches and inner seeds derive from it.
    pub seed: u64,
    /// Meta-iterations.
    pub iterations: u64,
    /// Inner PPO iterations per task (k).
    pub inner_iterations: usize,
    /// Tasks per meta-iteration: multi-headed Reptile's N, MAML's task batch (Reptile: 1).
    pub tasks_per_iteration: usize,
    /// Outer step size: Adam's learning rate on the (pseudo-)gradient.
    pub meta_lr: f64,
    /// Environment copies per inner loop.
    pub num_envs: usize,
    /// Who runs the inner loops: `local` (threads) or `ray` (the Python driver).
    pub executor: String,
    /// Local worker threads (0: one per core); results do not depend on it.
    pub threads: usize,
    /// Ray cluster address for `executor = "ray"` (empty: start a local cluster).
    pub ray_address: String,
    /// Ray retries of a job whose worker died or raised (Ray's `max_retries`).
    pub max_retries: u32,
    /// The environment family: `name` (point3d or reach) plus its options.
    pub env: toml::Table,
    /// PPO hyper-parameters of the inner loop.
    pub ppo: PpoConfig,
}

impl Default for MetaTrainConfig {
    fn default() -> Self {
        MetaTrainConfig::preset("quick").unwrap_or_else(|_| unreachable!("quick is a preset"))
    }
}

impl MetaTrainConfig {
    /// A named budget: `quick` (seconds to a minute: 5 cm point-mass steps, 50-step
    /// episodes) or `smoke` (tests).
    pub fn preset(name: &str) -> Result<Self> {
        let mut env = toml::Table::new();
        env.insert("name".into(), "point3d".into());
        env.insert("action_divisor".into(), 20.0.into());
        env.insert("max_episode_steps".into(), 50.into());
        env.insert("distractors".into(), 0.into());
        let ppo = PpoConfig {
            num_steps: 128,
            update_epochs: 2,
            num_minibatches: 8,
            learning_rate: 1e-3,
            anneal_lr: false,
            ..PpoConfig::default()
        };
        let quick = MetaTrainConfig {
            method: "mh-reptile".into(),
            seed: 1,
            iterations: 10,
            inner_iterations: 3,
            tasks_per_iteration: 4,
            meta_lr: 1e-3,
            num_envs: 4,
            executor: "local".into(),
            threads: 0,
            ray_address: String::new(),
            max_retries: 3,
            env,
            ppo,
        };
        match name {
            "quick" => Ok(quick),
            "smoke" => Ok(MetaTrainConfig {
                iterations: 2,
                inner_iterations: 1,
                tasks_per_iteration: 2,
                num_envs: 2,
                ppo: PpoConfig {
                    num_steps: 64,
                    num_minibatches: 4,
                    ..quick.ppo.clone()
                },
                ..quick
            }),
            other => Err(Error::invalid("preset", other, "quick, smoke")),
        }
    }

    /// The environment's name (`env.name`).
    pub fn env_name(&self) -> Result<&str> {
        match self.env.get("name") {
            Some(toml::Value::String(s)) => Ok(s),
            other => Err(Error::invalid(
                "env.name",
                other.map_or_else(|| "(missing)".to_string(), |v| v.to_string()),
                ENVS.join(", "),
            )),
        }
    }

    /// The inner learner this config describes.
    pub fn inner(&self) -> Result<PpoInner> {
        let mut options = self.env.clone();
        options.remove("name");
        Ok(PpoInner {
            env: EnvSpec {
                name: self.env_name()?.to_string(),
                options,
            },
            ppo: self.ppo.clone(),
            num_envs: self.num_envs,
        })
    }

    /// The meta-training tasks: the reach training targets.
    pub fn tasks(&self) -> Vec<Task> {
        tasks::TRAIN_TARGETS
            .iter()
            .map(|p| tasks::goal_task(*p))
            .collect()
    }

    /// Builds the meta-learner, starting from the inner learner's initialisation drawn from
    /// the run seed.
    pub fn learner(&self) -> Result<Box<dyn MetaLearner>> {
        let inner = self.inner()?;
        let theta = inner.initial_params(self.seed)?;
        self.learner_from(theta)
    }

    /// Builds the meta-learner starting from `theta`.
    pub fn learner_from(&self, theta: MetaParams) -> Result<Box<dyn MetaLearner>> {
        let inner = InnerConfig::Ppo(self.inner()?);
        let tasks = self.tasks();
        Ok(match self.method.as_str() {
            "reptile" | "mh-reptile" => {
                let n = if self.method == "reptile" {
                    1
                } else {
                    self.tasks_per_iteration
                };
                Box::new(Reptile::new(
                    ReptileConfig {
                        inner,
                        inner_iterations: self.inner_iterations,
                        heads: HeadSchedule::fixed(n),
                        step: ReptileStep::Adam { lr: self.meta_lr },
                        seed: self.seed,
                    },
                    tasks,
                    theta,
                )?)
            }
            "maml-fo" => Box::new(Maml::first_order(
                FoMamlConfig {
                    inner,
                    inner_iterations: self.inner_iterations,
                    task_batch: self.tasks_per_iteration,
                    meta_lr: self.meta_lr,
                    seed: self.seed,
                },
                tasks,
                theta,
            )?),
            other => return Err(Error::invalid("method", other, METHODS.join(", "))),
        })
    }

    /// The local executor of this config.
    pub fn local_executor(&self) -> Result<LocalExecutor> {
        if self.threads == 0 {
            Ok(LocalExecutor::available())
        } else {
            LocalExecutor::new(self.threads)
        }
    }
}

impl Validate for MetaTrainConfig {
    fn validate(&self) -> Result<()> {
        one_of("method", &self.method, &METHODS)?;
        one_of("executor", &self.executor, &EXECUTORS)?;
        if self.seed > i64::MAX as u64 {
            return Err(Error::invalid(
                "seed",
                self.seed,
                format!("0 <= seed <= {}", i64::MAX),
            ));
        }
        at_least("iterations", self.iterations, 1)?;
        at_least("inner_iterations", self.inner_iterations as u64, 1)?;
        at_least("tasks_per_iteration", self.tasks_per_iteration as u64, 1)?;
        at_least("num_envs", self.num_envs as u64, 1)?;
        if !(self.meta_lr.is_finite() && self.meta_lr > 0.0) {
            return Err(Error::invalid(
                "meta_lr",
                self.meta_lr,
                "a finite number > 0",
            ));
        }
        one_of("env.name", self.env_name()?, &ENVS)?;
        self.ppo.validate()?;
        // Building the env and theta checks the env options and the network shapes.
        self.inner()?.initial_params(self.seed)?;
        Ok(())
    }
}

/// Resolves a meta-training config from layers over `base` (a preset). As for `metarl
/// train`, the `[env]` section is merged on its own (its keys belong to the environment's
/// config struct, which checks them).
pub fn resolve_config(base: &MetaTrainConfig, layers: &[Layer]) -> Result<MetaTrainConfig> {
    let mut env = base.env.clone();
    let mut rest = Vec::with_capacity(layers.len());
    for layer in layers {
        let mut l = layer.clone();
        match l.table.remove("env") {
            None => {}
            Some(toml::Value::Table(t)) => {
                if let Some(name) = t.get("name")
                    && Some(name) != env.get("name")
                {
                    env = toml::Table::new();
                }
                env.extend(t);
            }
            Some(other) => {
                return Err(Error::invalid(
                    format!("env (in {})", layer.source),
                    other.to_string(),
                    "a table, e.g. [env] name = \"point3d\"",
                ));
            }
        }
        // `preset` chose the base; it is not a key of the config itself.
        l.table.remove("preset");
        rest.push(l);
    }
    #[derive(Serialize, Deserialize)]
    #[serde(transparent)]
    struct Deferred(MetaTrainConfig);
    impl Validate for Deferred {
        fn validate(&self) -> Result<()> {
            Ok(())
        }
    }
    let mut b = base.clone();
    b.env = toml::Table::new();
    let mut cfg = resolve(&Deferred(b), &rest)?.0;
    cfg.env = env;
    cfg.validate()?;
    Ok(cfg)
}

/// The preset a layer stack names (`preset = "..."`, last wins; default `quick`).
pub fn preset_of(layers: &[Layer]) -> Result<MetaTrainConfig> {
    let name = layers
        .iter()
        .rev()
        .find_map(|l| l.get("preset").cloned())
        .map(|v| match v {
            toml::Value::String(s) => Ok(s),
            other => Err(Error::invalid("preset", other.to_string(), "quick, smoke")),
        })
        .transpose()?;
    MetaTrainConfig::preset(name.as_deref().unwrap_or("quick"))
}

/// One row of `metrics.csv` / `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRow {
    /// Iteration (0-based).
    pub iteration: u64,
    /// Tasks adapted.
    pub tasks: usize,
    /// Mean training return of the last inner iteration (over tasks that finished episodes).
    pub mean_return: Option<f64>,
    /// Mean training success rate of the same episodes.
    pub success_rate: Option<f64>,
    /// L2 norm of theta's change.
    pub theta_step: f64,
    /// Env steps so far.
    pub env_steps: u64,
    /// Wall-clock seconds of this iteration (inner loops plus outer step).
    pub seconds: f64,
}

/// `summary.json` of a meta-training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetaTrainSummary {
    /// Method (`reptile`, `mh-reptile`, `maml-fo`).
    pub method: String,
    /// The executor that ran the inner loops (`local-2`, `ray`, ...).
    pub executor: String,
    /// Run seed.
    pub seed: u64,
    /// Iterations completed.
    pub iterations: u64,
    /// Whether all configured iterations ran.
    pub complete: bool,
    /// The error that stopped the run, if one did.
    pub error: Option<String>,
    /// FNV-1a hash of theta's bits (16 hex digits): equal for bit-identical meta-parameters.
    pub theta_fingerprint: String,
    /// Env steps over all inner loops.
    pub env_steps: u64,
    /// Inner loops run.
    pub jobs: u64,
    /// Wall-clock seconds of the whole run.
    pub wall_seconds: f64,
    /// Mean seconds per meta-iteration.
    pub seconds_per_iteration: f64,
    /// Per-iteration figures.
    pub history: Vec<IterationRow>,
    /// The run folder.
    pub run_dir: PathBuf,
}

const COLUMNS: [&str; 7] = [
    "iteration",
    "tasks",
    "mean_return",
    "success_rate",
    "theta_step",
    "env_steps",
    "seconds",
];

/// Runs meta-training of `config` with `exec` running the inner loops, into a new run folder.
pub fn run(
    config: &MetaTrainConfig,
    exec: &dyn Executor,
    opts: &RunOptions,
) -> Result<MetaTrainSummary> {
    config.validate()?;
    let learner = config.learner()?;
    let run = RunDir::create(
        &opts.runs_root,
        &format!("meta-train-{}", config.method),
        opts.out.as_deref(),
    )?;
    run.write_config(config)?;
    let metrics = MetricsLogger::create(&run.path, &COLUMNS, true)?;
    save_theta(&run.path, learner.theta())?;
    drive(&run, config, learner, Vec::new(), 0.0, metrics, exec, opts)
}

/// Continues the run in `run_dir` from its checkpoint (from the start if it has none yet)
/// with `config`: the run's `config.toml` as [`load_config`] reads it, where only `threads`,
/// `executor`, `ray_address` and `max_retries` may differ (they do not change the results).
/// A run that is already complete is left as it is and its summary returned.
pub fn resume(
    run_dir: &Path,
    config: &MetaTrainConfig,
    exec: &dyn Executor,
    opts: &RunOptions,
) -> Result<MetaTrainSummary> {
    if !run_dir.is_dir() {
        return Err(Error::Usage(format!(
            "--resume {}: no such run folder",
            run_dir.display()
        )));
    }
    let run = RunDir::open_exclusive(run_dir)?;
    config.validate()?;
    let on_disk = load_config(run_dir)?;
    if strip_driving(&on_disk) != strip_driving(config) {
        return Err(Error::Usage(format!(
            "{}: a resumed run keeps its config (only threads, executor, ray_address and \
             max_retries may change)",
            run.file("config.toml").display()
        )));
    }
    let mut learner = config.learner()?;
    let ck_path = run.file(CHECKPOINT);
    let (history, wall) = if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        metarl_records::run::warn_if_other_kernels(&ck);
        let saved = ck.require_meta("config")?;
        if saved != metarl_records::config::to_toml_string(&strip_driving(config))? {
            return Err(Error::Usage(format!(
                "{}: the checkpoint was written with a different configuration than {}; a \
                 resumed run must keep its config (only threads, executor, ray_address and \
                 max_retries may change)",
                ck_path.display(),
                run.file("config.toml").display()
            )));
        }
        learner.restore(&ck, PREFIX)?;
        let history: Vec<IterationRow> = ck.json("history")?;
        if history.len() as u64 != learner.iteration() {
            return Err(Error::Corrupt {
                path: ck_path.clone(),
                what: format!(
                    "{} rows of history for {} iterations",
                    history.len(),
                    learner.iteration()
                ),
            });
        }
        let wall: f64 = ck.json("wall_seconds")?;
        (history, wall)
    } else {
        (Vec::new(), 0.0)
    };
    // metrics.csv again from the checkpoint's rows: rows the interrupted process wrote after
    // its last checkpoint are about to be recomputed.
    {
        let mut m = MetricsLogger::create(&run.path, &COLUMNS, false)?;
        for row in &history {
            m.log(row.iteration, &row_values(row))?;
        }
        m.flush()?;
    }
    let mut k = 1;
    while run.file(&format!("resume-{k}")).exists() {
        k += 1;
    }
    let tb = run.file(&format!("resume-{k}"));
    let metrics = MetricsLogger::reopen(&run.path, &COLUMNS, Some(&tb))?;
    save_theta(&run.path, learner.theta())?;
    drive(&run, config, learner, history, wall, metrics, exec, opts)
}

/// The config to [`resume`] the run in `run_dir` with: its `config.toml`, with the keys that
/// only say how it is driven overridden where given. A missing folder or one that is not a
/// run folder is a usage error naming it.
pub fn resume_config(
    run_dir: &Path,
    threads: Option<usize>,
    executor: Option<&str>,
    ray_address: Option<&str>,
) -> Result<MetaTrainConfig> {
    if !run_dir.is_dir() {
        return Err(Error::Usage(format!(
            "--resume {}: no such run folder",
            run_dir.display()
        )));
    }
    RunDir::open(run_dir)?;
    let mut c = load_config(run_dir)?;
    if let Some(t) = threads {
        c.threads = t;
    }
    if let Some(e) = executor {
        c.executor = e.to_string();
    }
    if let Some(a) = ray_address {
        c.ray_address = a.to_string();
    }
    c.validate()?;
    Ok(c)
}

/// The config without the keys that only say how a run is driven (not what it computes), as
/// compared and stored for resuming.
fn strip_driving(c: &MetaTrainConfig) -> MetaTrainConfig {
    let d = MetaTrainConfig::preset("quick").unwrap_or_else(|_| c.clone());
    MetaTrainConfig {
        threads: d.threads,
        executor: d.executor,
        ray_address: d.ray_address,
        max_retries: d.max_retries,
        ..c.clone()
    }
}

fn row_values(row: &IterationRow) -> [f64; 6] {
    [
        row.tasks as f64,
        row.mean_return.unwrap_or(f64::NAN),
        row.success_rate.unwrap_or(f64::NAN),
        row.theta_step,
        row.env_steps as f64,
        row.seconds,
    ]
}

fn save_checkpoint(
    run: &RunDir,
    config: &MetaTrainConfig,
    learner: &dyn MetaLearner,
    history: &[IterationRow],
    wall: f64,
) -> Result<()> {
    let mut ck = Checkpoint::new();
    learner.checkpoint(&mut ck, PREFIX)?;
    ck.set_meta(
        "config",
        metarl_records::config::to_toml_string(&strip_driving(config))?,
    );
    ck.set_json("history", &history)?;
    ck.set_json("wall_seconds", &wall)?;
    ck.save(&run.file(CHECKPOINT))
}

/// The iterations from the learner's current one to the config's end (or `stop_after`).
#[allow(clippy::too_many_arguments)]
fn drive(
    run: &RunDir,
    config: &MetaTrainConfig,
    mut learner: Box<dyn MetaLearner>,
    mut history: Vec<IterationRow>,
    wall_before: f64,
    mut metrics: MetricsLogger,
    exec: &dyn Executor,
    opts: &RunOptions,
) -> Result<MetaTrainSummary> {
    let start = Instant::now();
    let mut error = None;
    // A bar for a person at a terminal; without one (logs, pipes, the Python driver) a line per
    // iteration, unless quiet.
    let bar = metarl_records::progress::bar(config.iterations, learner.name(), opts.quiet);
    bar.set_position(learner.iteration());
    while learner.iteration() < config.iterations {
        if opts.stop_after.is_some_and(|s| learner.iteration() >= s) {
            break;
        }
        let t0 = Instant::now();
        let stats = match learner.iterate(exec) {
            Ok(s) => s,
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        let row = IterationRow {
            iteration: stats.iteration,
            tasks: stats.tasks,
            mean_return: stats.mean_return,
            success_rate: stats.success_rate,
            theta_step: stats.theta_step,
            env_steps: learner.counts().env_steps,
            seconds: t0.elapsed().as_secs_f64(),
        };
        history.push(row.clone());
        // Checkpoint before reporting: a later failure leaves this iteration on disk.
        save_theta(&run.path, learner.theta())?;
        let wall = wall_before + start.elapsed().as_secs_f64();
        save_checkpoint(run, config, learner.as_ref(), &history, wall)?;
        metrics.log(row.iteration, &row_values(&row))?;
        metrics.flush()?;
        bar.inc(1);
        if !opts.quiet && bar.is_hidden() {
            say_iteration(learner.name(), &row, config.iterations);
        }
    }
    bar.finish_and_clear();
    metrics.flush()?;
    let wall = wall_before + start.elapsed().as_secs_f64();
    let summary = summarize(
        run,
        config,
        learner.as_ref(),
        exec,
        history,
        error.as_ref(),
        wall,
    );
    run.write_summary(&summary)?;
    match error {
        Some(e) => Err(stopped_by(run, summary.iterations, e)),
        None => Ok(summary),
    }
}

/// The line an iteration prints when there is no bar (logs, pipes, the Python driver).
fn say_iteration(method: &str, row: &IterationRow, iterations: u64) {
    eprintln!(
        "[meta-train] {} iteration {}/{}: success {}, {:.2} s",
        method,
        row.iteration + 1,
        iterations,
        row.success_rate
            .map_or_else(|| "-".to_string(), |s| format!("{:.0} %", 100.0 * s)),
        row.seconds
    );
}

/// `summary.json` of the run as it stands after [`drive`]: complete, stopped early, or
/// stopped by `error`.
fn summarize(
    run: &RunDir,
    config: &MetaTrainConfig,
    learner: &dyn MetaLearner,
    exec: &dyn Executor,
    history: Vec<IterationRow>,
    error: Option<&Error>,
    wall_seconds: f64,
) -> MetaTrainSummary {
    let done = learner.iteration();
    MetaTrainSummary {
        method: learner.name().to_string(),
        executor: exec.name(),
        seed: config.seed,
        iterations: done,
        complete: done == config.iterations,
        error: error.map(|e| e.to_string()),
        theta_fingerprint: format!("{:016x}", learner.theta().fingerprint()),
        env_steps: learner.counts().env_steps,
        jobs: learner.counts().jobs,
        wall_seconds,
        seconds_per_iteration: if history.is_empty() {
            0.0
        } else {
            history.iter().map(|r| r.seconds).sum::<f64>() / history.len() as f64
        },
        history,
        run_dir: run.path.clone(),
    }
}

/// The error of a run that `e` stopped in iteration `done` (0-based: `done` iterations are
/// complete), saying what is kept and how to continue.
fn stopped_by(run: &RunDir, done: u64, e: Error) -> Error {
    Error::Other(format!(
        "meta-training stopped at iteration {done} ({done} completed iterations are \
         checkpointed in {}; continue with --resume {}): {e}",
        run.file(CHECKPOINT).display(),
        run.path.display()
    ))
}

fn save_theta(dir: &Path, theta: &MetaParams) -> Result<()> {
    let bytes = serde_json::to_vec(theta).map_err(|e| Error::Other(format!("theta JSON: {e}")))?;
    metarl_core::io::write_atomic(&dir.join(THETA), &bytes)
}

/// Loads the meta-parameters of a meta-training run folder.
pub fn load_theta(run_dir: &Path) -> Result<MetaParams> {
    let path = run_dir.join(THETA);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Corrupt {
        path,
        what: format!("not a theta checkpoint: {e}"),
    })
}

/// Loads the resolved config of a meta-training run folder.
pub fn load_config(run_dir: &Path) -> Result<MetaTrainConfig> {
    let l = Layer::from_file(&run_dir.join("config.toml"))?;
    let base = MetaTrainConfig::preset("quick")?;
    resolve_config(&base, &[l])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_bad_values_are_named() {
        for p in ["quick", "smoke"] {
            MetaTrainConfig::preset(p).unwrap().validate().unwrap();
        }
        let base = MetaTrainConfig::preset("smoke").unwrap();
        let mut l = Layer::new("--set");
        l.set("method", "maml".into()).unwrap();
        let e = resolve_config(&base, &[l]).unwrap_err().to_string();
        assert!(e.contains("method") && e.contains("maml-fo"), "{e}");
        let mut l = Layer::new("--set");
        l.set("executor", "dask".into()).unwrap();
        let e = resolve_config(&base, &[l]).unwrap_err().to_string();
        assert!(e.contains("executor") && e.contains("ray"), "{e}");
        let mut l = Layer::new("--set");
        l.set("env.name", "nav2d".into()).unwrap();
        let e = resolve_config(&base, &[l]).unwrap_err().to_string();
        assert!(e.contains("env.name") && e.contains("point3d"), "{e}");
    }

    #[test]
    fn a_run_checkpoints_theta_that_loads_back() {
        let dir = std::env::temp_dir().join(format!("metarl-meta-train-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = MetaTrainConfig::preset("smoke").unwrap();
        let exec = LocalExecutor::new(2).unwrap();
        let opts = RunOptions {
            runs_root: dir.clone(),
            out: Some(dir.clone()),
            quiet: true,
            threads: 1,
            stop_after: None,
            restart: false,
        };
        let s = run(&cfg, &exec, &opts).unwrap();
        assert!(s.complete && s.iterations == 2 && s.jobs == 4, "{s:?}");
        let theta = load_theta(&dir).unwrap();
        assert_eq!(format!("{:016x}", theta.fingerprint()), s.theta_fingerprint);
        assert_eq!(load_config(&dir).unwrap(), cfg);
        // One thread gives the same bits.
        let dir1 = dir.join("one");
        let opts1 = RunOptions {
            out: Some(dir1.clone()),
            ..opts
        };
        let s1 = run(&cfg, &LocalExecutor::new(1).unwrap(), &opts1).unwrap();
        assert_eq!(s1.theta_fingerprint, s.theta_fingerprint);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_interrupted_run_resumes_to_the_same_theta() {
        let root = std::env::temp_dir().join(format!("metarl-meta-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let exec = LocalExecutor::new(2).unwrap();
        for method in ["mh-reptile", "maml-fo"] {
            let cfg = MetaTrainConfig {
                method: method.into(),
                iterations: 3,
                ..MetaTrainConfig::preset("smoke").unwrap()
            };
            let opts = |dir: &Path, stop_after| RunOptions {
                runs_root: root.clone(),
                out: Some(dir.to_path_buf()),
                quiet: true,
                threads: 1,
                stop_after,
                restart: false,
            };
            let full_dir = root.join(format!("{method}-full"));
            let full = run(&cfg, &exec, &opts(&full_dir, None)).unwrap();
            let dir = root.join(method);
            let part = run(&cfg, &exec, &opts(&dir, Some(1))).unwrap();
            assert!(!part.complete && part.iterations == 1, "{part:?}");
            assert_ne!(part.theta_fingerprint, full.theta_fingerprint);
            // The rest on one thread: threads may change, results may not.
            let cfg1 = MetaTrainConfig {
                threads: 1,
                ..load_config(&dir).unwrap()
            };
            let resumed = resume(
                &dir,
                &cfg1,
                &LocalExecutor::new(1).unwrap(),
                &opts(&dir, None),
            )
            .unwrap();
            assert!(resumed.complete && resumed.iterations == 3, "{resumed:?}");
            assert_eq!(
                resumed.theta_fingerprint, full.theta_fingerprint,
                "{method}"
            );
            assert_eq!(load_theta(&dir).unwrap(), load_theta(&full_dir).unwrap());
            assert_eq!(
                (resumed.jobs, resumed.env_steps),
                (full.jobs, full.env_steps)
            );
            let rows = |s: &MetaTrainSummary| {
                s.history
                    .iter()
                    .map(|r| (r.iteration, r.theta_step.to_bits(), r.env_steps))
                    .collect::<Vec<_>>()
            };
            assert_eq!(rows(&resumed), rows(&full));
            let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
            assert_eq!(csv.lines().count(), 4, "{csv}");
            assert!(dir.join("resume-1").is_dir());
            // Resuming a complete run changes nothing.
            let again = resume(&dir, &cfg1, &exec, &opts(&dir, None)).unwrap();
            assert_eq!(again.theta_fingerprint, full.theta_fingerprint);
        }
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn bad_resume_input_is_named() {
        let root = std::env::temp_dir().join(format!("metarl-meta-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let exec = LocalExecutor::new(1).unwrap();
        let cfg = MetaTrainConfig::preset("smoke").unwrap();
        let dir = root.join("run");
        let opts = RunOptions {
            runs_root: root.clone(),
            out: Some(dir.clone()),
            quiet: true,
            threads: 1,
            stop_after: Some(1),
            restart: false,
        };
        run(&cfg, &exec, &opts).unwrap();
        let err = |d: &Path, c: &MetaTrainConfig| {
            resume(d, c, &exec, &opts)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        let missing = root.join("nope");
        let e = err(&missing, &cfg);
        assert!(
            e.contains("nope") && e.contains("no such run folder"),
            "{e}"
        );
        // A config that differs from the run's (other than how it is driven).
        let other = MetaTrainConfig {
            seed: 7,
            ..cfg.clone()
        };
        let e = err(&dir, &other);
        assert!(
            e.contains("config.toml") && e.contains("keeps its config"),
            "{e}"
        );
        // config.toml edited after the checkpoint was written.
        let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        let edited = text.replace("seed = 1", "seed = 7");
        assert_ne!(edited, text);
        std::fs::write(dir.join("config.toml"), &edited).unwrap();
        let e = err(&dir, &other);
        assert!(
            e.contains(CHECKPOINT) && e.contains("different configuration"),
            "{e}"
        );
        std::fs::write(dir.join("config.toml"), &text).unwrap();
        // A corrupted checkpoint.
        let ck = dir.join(CHECKPOINT);
        let mut bytes = std::fs::read(&ck).unwrap();
        let n = bytes.len();
        bytes[n - 3] ^= 0x40;
        std::fs::write(&ck, &bytes).unwrap();
        let e = err(&dir, &cfg);
        assert!(e.contains(CHECKPOINT), "{e}");
        std::fs::write(&ck, b"not a checkpoint").unwrap();
        let e = err(&dir, &cfg);
        assert!(e.contains(CHECKPOINT), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
