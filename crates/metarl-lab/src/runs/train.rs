//! `metarl train ppo|dqn|td3` and `metarl eval`: a learner run as a run folder.
//!
//! A run folder holds `config.toml` (the resolved [`TrainConfig`]), `metrics.csv` (one row
//! per iteration, CleanRL's names), TensorBoard events, `checkpoint.safetensors` (the latest
//! checkpoint, written atomically every `checkpoint_every` iterations and at the end) and,
//! once the run is complete, `summary.json`.
//!
//! An iteration is one PPO rollout and update, or `steps_per_iteration` environment steps of
//! DQN or TD3 (which step one environment and update as they go). `config.toml` holds only
//! the chosen learner's section (`[ppo]`, `[dqn]` or `[td3]`); another learner's keys are
//! unknown keys.
//!
//! The checkpoint holds everything the run's future depends on: parameters, targets, Adam
//! moments, normaliser statistics, replay buffers, counters (random streams are derived from
//! the seed and the counters, so no generator state is needed for the learner) and the
//! environments' mid-episode states ([`VecEnv::snapshot`]). Resuming from it therefore ends with exactly
//! the parameters of an uninterrupted run, even after `kill -9`: whatever happened after the
//! last checkpoint is recomputed, and `metrics.csv` is cut back to the checkpoint first.
//! TensorBoard events written after a resume go to `resume-<k>/` inside the run folder (an
//! event file cannot be cut back; rows logged between the last checkpoint and a kill appear
//! twice there, never in the CSV).

use metarl_algos::dqn::{Dqn, DqnConfig};
use metarl_algos::eval::EvalStats;
use metarl_algos::learner::{Algo, Learner};
use metarl_algos::ppo::{Ppo, PpoConfig};
use metarl_algos::td3::{Td3, Td3Config};
use metarl_core::validate::{Validate, at_least};
use metarl_core::vec_env::ActionBatch;
use metarl_core::vec_env::{VecEnv, VecEnvSnapshot};
use metarl_core::{Env, Error, Result, Space, derive_seed};
use metarl_envs::registry;
use metarl_nn::Checkpoint;
use metarl_records::config::{Layer, resolve};
use metarl_records::progress;
use metarl_records::run::{RunDir, RunOptions};
use metarl_records::tensorboard::EventWriter;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File name of the latest checkpoint in a run folder.
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// Training episodes over which the summary's recent return and success rate are taken.
pub const RECENT_WINDOW: usize = 20;
/// Seed stream of the final evaluation: `derive_seed(seed, [STREAM_EVAL])`.
const STREAM_EVAL: u64 = 7;
/// The `[env]` key that marks a Python environment (see [`TrainConfig::is_python_env`]).
pub const PYTHON_ENV: &str = "python";
/// Default `steps_per_iteration` of DQN and TD3.
pub const OFF_POLICY_STEPS_PER_ITERATION: u64 = 1_000;

/// Everything a training run is made of; `config.toml` of a run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// The learner: `ppo`, `dqn` or `td3`.
    pub algo: Algo,
    /// Seed of every random stream (networks, actions, shuffles, environments).
    pub seed: u64,
    /// Environment steps over all copies; a PPO run has `total_steps / (num_steps *
    /// num_envs)` iterations, a DQN or TD3 run `total_steps / steps_per_iteration` (at
    /// least 1).
    pub total_steps: u64,
    /// Environment copies stepped together (1 for DQN and TD3).
    pub num_envs: usize,
    /// Worker threads for the environments (results do not depend on it).
    pub threads: usize,
    /// Write `checkpoint.safetensors` every this many iterations (and at the end).
    pub checkpoint_every: u64,
    /// Episodes of the deterministic policy evaluated at the end (0: none).
    pub eval_episodes: usize,
    /// DQN and TD3 only: environment steps per iteration (one `metrics.csv` row).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps_per_iteration: Option<u64>,
    /// The environment: `name` plus the options of its config struct.
    pub env: toml::Table,
    /// PPO hyper-parameters (present when `algo = "ppo"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ppo: Option<PpoConfig>,
    /// DQN hyper-parameters (present when `algo = "dqn"`). Its `total_timesteps` (the
    /// exploration schedule's length) is the run's `total_steps`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dqn: Option<DqnConfig>,
    /// TD3 hyper-parameters (present when `algo = "td3"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub td3: Option<Td3Config>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        let mut env = toml::Table::new();
        env.insert("name".into(), "nav2d".into());
        TrainConfig {
            algo: Algo::Ppo,
            seed: 1,
            total_steps: 1_000_000,
            num_envs: 1,
            threads: 1,
            checkpoint_every: 10,
            eval_episodes: 10,
            steps_per_iteration: None,
            env,
            ppo: Some(PpoConfig::default()),
            dqn: None,
            td3: None,
        }
    }
}

impl Validate for TrainConfig {
    fn validate(&self) -> Result<()> {
        if self.seed > i64::MAX as u64 {
            return Err(Error::invalid(
                "seed",
                self.seed,
                format!("0 <= seed <= {}", i64::MAX),
            ));
        }
        at_least("total_steps", self.total_steps, 1)?;
        at_least("num_envs", self.num_envs as u64, 1)?;
        at_least("threads", self.threads as u64, 1)?;
        at_least("checkpoint_every", self.checkpoint_every, 1)?;
        let name = self.env_name()?;
        let (_, actions) = self.spaces()?;
        self.validate_algo()?;
        if self.algo.steps_one_env() {
            if self.num_envs != 1 {
                return Err(Error::invalid(
                    "num_envs",
                    self.num_envs,
                    format!("1 ({} steps one environment)", self.algo),
                ));
            }
            at_least(
                "steps_per_iteration",
                self.steps_per_iteration.unwrap_or(0),
                1,
            )?;
        }
        if !self.algo.fits(&actions) {
            return Err(Error::invalid(
                "env.name",
                name,
                format!(
                    "an environment with {} actions for {} (`{name}` has {actions:?})",
                    if self.algo == Algo::Dqn {
                        "discrete"
                    } else {
                        "continuous"
                    },
                    self.algo
                ),
            ));
        }
        Ok(())
    }
}

impl TrainConfig {
    /// The defaults of a run of `algo` (its section only).
    pub fn defaults_for(algo: Algo) -> Self {
        let mut c = TrainConfig {
            algo,
            ppo: None,
            ..TrainConfig::default()
        };
        let default_env = match algo {
            Algo::Ppo => {
                c.ppo = Some(PpoConfig::default());
                None
            }
            Algo::Dqn => {
                c.dqn = Some(DqnConfig::default());
                Some("cartpole")
            }
            Algo::Td3 => {
                c.td3 = Some(Td3Config::default());
                Some("pendulum")
            }
        };
        if let Some(env) = default_env {
            c.steps_per_iteration = Some(OFF_POLICY_STEPS_PER_ITERATION);
            c.env.insert("name".into(), env.into());
        }
        c
    }

    /// Drops the sections of learners other than `algo` (serde's struct default fills every
    /// missing field, including other learners' sections).
    fn retain_algo(&mut self) {
        let a = self.algo;
        if a != Algo::Ppo {
            self.ppo = None;
        }
        if a != Algo::Dqn {
            self.dqn = None;
        }
        if a != Algo::Td3 {
            self.td3 = None;
        }
        if a == Algo::Ppo {
            self.steps_per_iteration = None;
        }
    }

    /// Validates the chosen learner's section (which must be present).
    fn validate_algo(&self) -> Result<()> {
        let missing = || Error::Usage(format!("the config has no [{}] section", self.algo));
        match self.algo {
            Algo::Ppo => self.ppo.as_ref().ok_or_else(missing)?.validate(),
            Algo::Dqn => self.dqn.as_ref().ok_or_else(missing)?.validate(),
            Algo::Td3 => self.td3.as_ref().ok_or_else(missing)?.validate(),
        }
    }

    /// The PPO section (an error for runs of other learners).
    pub fn ppo_config(&self) -> Result<&PpoConfig> {
        self.ppo
            .as_ref()
            .ok_or_else(|| Error::Usage(format!("this run trains `{}`, not ppo", self.algo)))
    }

    /// The environment's registry name (`env.name`).
    pub fn env_name(&self) -> Result<&str> {
        match self.env.get("name") {
            Some(toml::Value::String(s)) => Ok(s),
            Some(other) => Err(Error::invalid(
                "env.name",
                other.to_string(),
                registry::names().join(", "),
            )),
            None => Err(Error::invalid(
                "env.name",
                "(missing)",
                registry::names().join(", "),
            )),
        }
    }

    /// The `[env]` options without `name`.
    pub fn env_options(&self) -> toml::Table {
        let mut t = self.env.clone();
        t.remove("name");
        t
    }

    /// Environment steps of one iteration over all copies.
    pub fn steps_per_iteration(&self) -> u64 {
        match (&self.ppo, self.steps_per_iteration) {
            (Some(p), _) => p.num_steps as u64 * self.num_envs as u64,
            (None, Some(s)) => s.max(1),
            (None, None) => OFF_POLICY_STEPS_PER_ITERATION,
        }
    }

    /// Iterations of the run.
    pub fn iterations(&self) -> u64 {
        (self.total_steps / self.steps_per_iteration()).max(1)
    }

    /// Builds one copy of the environment. A run on a Python environment (`env.python`)
    /// steps only where that object lives: its error says so.
    pub fn make_env(&self) -> Result<Box<dyn Env>> {
        if self.is_python_env() {
            return Err(Error::Usage(format!(
                "this run trained on the Python environment `{}`, which only Python can step: \
                 continue or evaluate it from Python (metarl.{}.load(path, env=...))",
                self.env_name()?,
                self.algo.name().to_uppercase()
            )));
        }
        registry::make(self.env_name()?, &self.env_options())
    }

    /// Whether the run's environment is a Python object (`env.python = true`: a Gymnasium
    /// environment the learner steps by calling back into Python), whose spaces the `[env]`
    /// table records as `observation_space` and `action_space`.
    pub fn is_python_env(&self) -> bool {
        self.env.get(PYTHON_ENV) == Some(&toml::Value::Boolean(true))
    }

    /// The observation and action spaces of the run's environment: a registry environment's
    /// own, or those a Python environment's `[env]` table records.
    pub fn spaces(&self) -> Result<(Space, Space)> {
        if !self.is_python_env() {
            let env = registry::make(self.env_name()?, &self.env_options())?;
            return Ok((env.observation_space().clone(), env.action_space().clone()));
        }
        let space = |key: &str| -> Result<Space> {
            let v = self.env.get(key).cloned().ok_or_else(|| {
                Error::invalid(
                    format!("env.{key}"),
                    "(missing)",
                    "the Python environment's space",
                )
            })?;
            v.try_into()
                .map_err(|e| Error::invalid(format!("env.{key}"), e, "a Box or Discrete space"))
        };
        Ok((space("observation_space")?, space("action_space")?))
    }
}

/// Resolves a training config from layers (file, `--set`, flags). The learner (`algo`, the
/// last layer that sets it, `ppo` by default) is read first and picks the defaults, so only
/// its own section's keys are known. The `[env]` section is merged separately (its keys
/// belong to the chosen environment's own config struct, which checks them), everything else
/// must be a key of [`TrainConfig`].
pub fn resolve_config(layers: &[Layer]) -> Result<TrainConfig> {
    let mut algo = Algo::Ppo;
    for layer in layers {
        match layer.get("algo") {
            None => {}
            Some(toml::Value::String(a)) => algo = Algo::parse(a)?,
            Some(other) => {
                let names: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
                return Err(Error::invalid(
                    format!("algo (in {})", layer.source),
                    other.to_string(),
                    names.join(", "),
                ));
            }
        }
    }
    let defaults = TrainConfig::defaults_for(algo);
    let mut env = defaults.env.clone();
    let mut rest = Vec::with_capacity(layers.len());
    for layer in layers {
        let mut l = layer.clone();
        match l.table.remove("env") {
            None => {}
            Some(toml::Value::Table(t)) => {
                if let Some(name) = t.get("name") {
                    // A new environment starts from its own defaults, not the old one's options.
                    if Some(name) != env.get("name") {
                        env = toml::Table::new();
                    }
                }
                env.extend(t);
            }
            Some(other) => {
                return Err(Error::invalid(
                    format!("env (in {})", layer.source),
                    other.to_string(),
                    "a table, e.g. [env] name = \"nav2d\"",
                ));
            }
        }
        rest.push(l);
    }
    // Resolve without `env` (its keys are not known here), then put it back and validate all.
    let mut base = defaults;
    base.env = toml::Table::new();
    let mut cfg: TrainConfig = resolve_no_validate(&base, &rest)?;
    if let (Some(n), Algo::Ppo) = (cfg.steps_per_iteration, cfg.algo) {
        return Err(Error::invalid(
            "steps_per_iteration",
            n,
            "no value for PPO (an iteration is one rollout of num_steps x num_envs); \
             DQN and TD3 only",
        ));
    }
    cfg.retain_algo();
    if let Some(d) = &mut cfg.dqn {
        // The exploration schedule spans the run; a different explicit value is a conflict,
        // not something to silently override.
        for layer in layers {
            if let Some(v) = layer.get("dqn.total_timesteps")
                && v.as_integer() != Some(cfg.total_steps as i64)
            {
                return Err(Error::invalid(
                    format!("dqn.total_timesteps (in {})", layer.source),
                    v.to_string(),
                    format!(
                        "the run's total_steps ({}); set total_steps instead",
                        cfg.total_steps
                    ),
                ));
            }
        }
        d.total_timesteps = cfg.total_steps;
    }
    cfg.env = env;
    cfg.validate()?;
    Ok(cfg)
}

/// [`resolve`] needs a validating type; this wrapper defers validation to the caller (the env
/// table is filled in afterwards).
fn resolve_no_validate(base: &TrainConfig, layers: &[Layer]) -> Result<TrainConfig> {
    #[derive(Serialize, Deserialize)]
    #[serde(transparent)]
    struct Deferred(TrainConfig);
    impl Validate for Deferred {
        fn validate(&self) -> Result<()> {
            let mut c = self.0.clone();
            c.retain_algo();
            c.validate_algo()
        }
    }
    Ok(resolve(&Deferred(base.clone()), layers)?.0)
}

/// The final evaluation and training figures of a run (`summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Learner.
    pub algo: Algo,
    /// Environment name.
    pub env: String,
    /// Run seed.
    pub seed: u64,
    /// Iterations completed.
    pub iterations: u64,
    /// Environment steps collected.
    pub global_step: u64,
    /// Whether all configured iterations ran.
    pub complete: bool,
    /// Episodes finished during training.
    pub train_episodes: u64,
    /// Mean return of the last (up to) 20 training episodes.
    pub recent_return: f64,
    /// Success rate of the last (up to) 20 training episodes.
    pub recent_success_rate: f64,
    /// Deterministic-policy evaluation at the end, if configured.
    pub eval: Option<EvalStats>,
    /// FNV-1a hash of the final parameters' bits, as 16 hex digits (equal for bit-identical
    /// parameters).
    pub params_fingerprint: String,
    /// Wall-clock seconds of the whole run over all its sittings (what an interrupted sitting
    /// computed after its last checkpoint is not counted: the resume computed it again).
    pub wall_seconds: f64,
    /// Environment steps per second over the whole run.
    pub sps: f64,
    /// The run folder.
    pub run_dir: PathBuf,
}

/// `metrics.csv` that can be cut back to a checkpoint and appended to, plus TensorBoard.
struct Metrics {
    columns: Vec<&'static str>,
    path: PathBuf,
    csv: BufWriter<File>,
    tb: EventWriter,
}

impl Metrics {
    fn open(dir: &Path, columns: Vec<&'static str>, resume_at: Option<u64>) -> Result<Self> {
        let path = dir.join("metrics.csv");
        let header = columns.join(",");
        let tb_dir = match resume_at {
            None => {
                metarl_core::io::write_atomic_str(&path, &(header + "\n"))?;
                dir.to_path_buf()
            }
            Some(iteration) => {
                // Keep the header and the rows up to the checkpoint's iteration; rows after it
                // were computed by the interrupted process and are about to be recomputed.
                let text = std::fs::read_to_string(&path).unwrap_or_default();
                let mut kept = String::new();
                for (i, line) in text.lines().enumerate() {
                    let it = line.split(',').nth(1).and_then(|s| s.parse::<u64>().ok());
                    if i == 0 || it.is_some_and(|it| it <= iteration) {
                        if i == 0 && line != header {
                            return Err(Error::Corrupt {
                                path: path.clone(),
                                what: "metrics.csv has an unexpected header".into(),
                            });
                        }
                        kept.push_str(line);
                        kept.push('\n');
                    }
                }
                if kept.is_empty() {
                    kept = header + "\n";
                }
                metarl_core::io::write_atomic_str(&path, &kept)?;
                let mut k = 1;
                while dir.join(format!("resume-{k}")).exists() {
                    k += 1;
                }
                let d = dir.join(format!("resume-{k}"));
                std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
                d
            }
        };
        let file = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        Ok(Metrics {
            columns,
            path,
            csv: BufWriter::new(file),
            tb: EventWriter::create(&tb_dir)?,
        })
    }

    fn log(&mut self, values: &[f64]) -> Result<()> {
        debug_assert_eq!(values.len(), self.columns.len());
        let mut line = String::new();
        for (i, v) in values.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            if i < 2 {
                line.push_str(&(*v as u64).to_string());
            } else {
                // NaN (no episode finished, no SPS yet) is written `NaN`, as in every CSV.
                line.push_str(&metarl_records::metrics::csv_number(*v));
            }
        }
        line.push('\n');
        self.csv
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))?;
        // A whole row per flush, so a crash leaves a readable prefix.
        self.csv.flush().map_err(|e| Error::io(&self.path, e))?;
        let step = values[0] as i64;
        for (name, v) in self.columns.iter().zip(values).skip(2) {
            if v.is_finite() {
                self.tb.add_scalar(name, step, *v as f32)?;
            }
        }
        self.tb.flush()
    }
}

/// Progress kept with the checkpoint besides the learner and the environments.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub(crate) struct RunState {
    pub(crate) iteration: u64,
    train_episodes: u64,
    /// Recent episodes: (return bits, success).
    recent: Vec<(u64, bool)>,
    /// Wall-clock seconds of the earlier sittings up to this checkpoint, so a resumed run's
    /// `wall_seconds` and `sps` cover all of it (absent in checkpoints of older builds).
    #[serde(default)]
    wall_seconds: f64,
}

/// Starts a new run of `config` in a new run folder.
pub fn train(config: &TrainConfig, opts: &RunOptions) -> Result<TrainSummary> {
    config.validate()?;
    let make = |_: usize| config.make_env();
    train_with_envs(config, opts, &make)
}

/// [`train`] with a custom environment factory (`make(i)` builds copy `i`), for environments
/// outside the registry (tests, user code).
pub fn train_with_envs(
    config: &TrainConfig,
    opts: &RunOptions,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
) -> Result<TrainSummary> {
    train_observed(config, opts, make, None)
}

/// [`train_with_envs`] that reports every iteration to `observer`, which may stop the run
/// (see [`Observer`]).
pub fn train_observed(
    config: &TrainConfig,
    opts: &RunOptions,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
    observer: Option<&mut Observer<'_>>,
) -> Result<TrainSummary> {
    let study = format!("{}-{}", config.algo, config.env_name().unwrap_or("env"));
    let run = RunDir::create(&opts.runs_root, &study, opts.out.as_deref())?;
    run.write_config(config)?;
    run_loop(&run, config, None, opts, make, observer)
}

/// What a run shows whoever drives it after each iteration: the iteration's `metrics.csv`
/// row under its column names.
#[derive(Clone, Copy, Debug)]
pub struct IterationReport<'a> {
    /// The `metrics.csv` columns ([`Learner::columns`]).
    pub columns: &'a [&'static str],
    /// The row just logged (`global_step` and `iteration` first).
    pub row: &'a [f64],
    /// Iterations of the whole run.
    pub iterations: u64,
    /// The run folder.
    pub run_dir: &'a Path,
}

/// Whether a run goes on after an iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    /// Go on.
    Continue,
    /// Stop here: the run writes a checkpoint at this iteration (so it continues from
    /// exactly here) and ends incomplete, as an interrupted run does.
    Stop,
}

/// Called after each iteration, once its row is logged and any scheduled checkpoint is
/// written (Python's `learn(callback=...)`). An error ends the run at once and is returned;
/// the folder then resumes from its last checkpoint, as after a kill. Watching never changes
/// what is learned.
pub type Observer<'a> = dyn FnMut(&IterationReport<'_>) -> Result<Flow> + 'a;

/// Continues the run in `run_dir` from its checkpoint (or from the start if it has none yet).
/// `threads` may differ from the original run's; nothing else may.
pub fn resume(run_dir: &Path, threads: Option<usize>, opts: &RunOptions) -> Result<TrainSummary> {
    let mut config = load_config(run_dir)?;
    if let Some(t) = threads {
        config.threads = t;
    }
    config.validate()?;
    let make = |_: usize| config.make_env();
    resume_with_envs(run_dir, &config, opts, &make)
}

/// [`resume`] with a custom environment factory.
pub fn resume_with_envs(
    run_dir: &Path,
    config: &TrainConfig,
    opts: &RunOptions,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
) -> Result<TrainSummary> {
    resume_observed(run_dir, config, opts, make, None)
}

/// [`resume_with_envs`] that reports every iteration to `observer` (see [`Observer`]).
pub fn resume_observed(
    run_dir: &Path,
    config: &TrainConfig,
    opts: &RunOptions,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
    observer: Option<&mut Observer<'_>>,
) -> Result<TrainSummary> {
    let run = RunDir::open_exclusive(run_dir)?;
    let ck_path = run.file(CHECKPOINT);
    let ck = if ck_path.exists() {
        let ck = Checkpoint::load(&ck_path)?;
        check_saved_config(&run, config, &ck)?;
        Some(ck)
    } else {
        None
    };
    let finished = match ck {
        Some(_) => finished_summary(&run)?,
        None => None,
    };
    if let Some(done) = finished {
        // A finished run stays as it is: no new TensorBoard folder, no rewritten summary.
        if !opts.quiet {
            eprintln!(
                "{}: the run finished already ({} iterations, {} steps); nothing to resume",
                run_dir.display(),
                done.iterations,
                done.global_step
            );
        }
        return Ok(done);
    }
    if let Some(ck) = &ck {
        metarl_records::run::warn_if_other_kernels(ck);
    } else if run.file("summary.json").exists() && !opts.restart {
        // Finished once, then its checkpoint went: resuming would silently retrain from step 0
        // over the finished run's metrics and summary.
        return Err(Error::Usage(format!(
            "{} holds a finished run whose {CHECKPOINT} is gone: it cannot continue; start it \
             over from step 0 with --restart (its metrics.csv and summary.json are replaced), or \
             train a new run with --config {}",
            run_dir.display(),
            run.file("config.toml").display()
        )));
    }
    // Without a checkpoint the run was interrupted before its first one: starting over loses
    // nothing, because the same seeds recompute the same steps.
    run_loop(&run, config, ck, opts, make, observer)
}

/// The summary of a run that completed, if `summary.json` says so (asked only of a run that
/// still has its checkpoint).
fn finished_summary(run: &RunDir) -> Result<Option<TrainSummary>> {
    let path = run.file("summary.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = metarl_core::io::read_to_string(&path)?;
    let summary: TrainSummary = serde_json::from_str(&text).map_err(|e| Error::Corrupt {
        path: path.clone(),
        what: format!("not a run summary: {e}"),
    })?;
    Ok(summary.complete.then_some(summary))
}

/// Reads a run folder's `config.toml` (validated).
pub fn load_config(run_dir: &Path) -> Result<TrainConfig> {
    let run = RunDir::open(run_dir)?;
    let layer = Layer::from_file(&run.file("config.toml"))?;
    resolve_config(&[layer])
}

fn build_vec(config: &TrainConfig, make: &dyn Fn(usize) -> Result<Box<dyn Env>>) -> Result<VecEnv> {
    VecEnv::from_fn(config.num_envs, config.threads, make)
}

fn hex(x: u64) -> String {
    format!("{x:016x}")
}

/// A new learner for `config`'s run on environments with these spaces (PPO anneals its
/// learning rate over `iterations`).
pub(crate) fn new_learner(
    config: &TrainConfig,
    (obs, act): (&Space, &Space),
    iterations: u64,
) -> Result<Box<dyn Learner>> {
    let missing = || Error::Usage(format!("no [{}] section", config.algo));
    Ok(match config.algo {
        Algo::Ppo => {
            let mut ppo = Ppo::new(config.ppo_config()?.clone(), obs, act, config.seed)?;
            ppo.anneal_over(iterations);
            Box::new(ppo)
        }
        Algo::Dqn => {
            let cfg = config.dqn.clone().ok_or_else(missing)?;
            Box::new(Dqn::new(cfg, obs, act, config.seed)?)
        }
        Algo::Td3 => {
            let cfg = config.td3.clone().ok_or_else(missing)?;
            Box::new(Td3::new(cfg, obs, act, config.seed)?)
        }
    })
}

fn save_checkpoint(
    run: &RunDir,
    learner: &dyn Learner,
    vec: &VecEnv,
    state: &RunState,
    config: &TrainConfig,
) -> Result<()> {
    checkpoint_of(learner, &vec.snapshot()?, state, config)?.save(&run.file(CHECKPOINT))
}

/// The checkpoint of a run: the learner, its environments' snapshot, the run's progress and
/// its config (but for `threads`).
pub(crate) fn checkpoint_of(
    learner: &dyn Learner,
    envs: &VecEnvSnapshot,
    state: &RunState,
    config: &TrainConfig,
) -> Result<Checkpoint> {
    let mut ck = Checkpoint::new();
    learner.save(&mut ck)?;
    ck.set_json("vec_env", envs)?;
    ck.set_json("run", state)?;
    ck.set_meta(
        "config",
        metarl_records::config::to_toml_string(&strip_threads(config))?,
    );
    Ok(ck)
}

/// The config with `threads` fixed, for comparing a checkpoint's config with a resumed one
/// (threads may change between processes).
fn strip_threads(c: &TrainConfig) -> TrainConfig {
    TrainConfig {
        threads: 1,
        ..c.clone()
    }
}

/// A checkpoint continues only the config it was written with (but for `threads`).
fn check_saved_config(run: &RunDir, config: &TrainConfig, ck: &Checkpoint) -> Result<()> {
    let saved = ck.require_meta("config")?;
    if saved != metarl_records::config::to_toml_string(&strip_threads(config))? {
        return Err(Error::Usage(format!(
            "{}: the checkpoint was written with a different configuration than {}; \
             a resumed run must keep its config (only --threads may change)",
            ck.source().display(),
            run.file("config.toml").display()
        )));
    }
    Ok(())
}

/// The learner and progress a checkpoint holds (its batch of environments restored into
/// `vec`); the checkpoint must have been written with this config but for `threads`.
fn resume_learner(
    run: &RunDir,
    config: &TrainConfig,
    ck: &Checkpoint,
    vec: &mut VecEnv,
) -> Result<(Box<dyn Learner>, RunState)> {
    check_saved_config(run, config, ck)?;
    let learner = config
        .algo
        .load(ck, vec.observation_space(), vec.action_space())?;
    let snap: VecEnvSnapshot = ck.json("vec_env")?;
    vec.restore(&snap)?;
    Ok((learner, ck.json::<RunState>("run")?))
}

/// The last (up to) [`RECENT_WINDOW`] training episodes: (return, success).
struct Recent(VecDeque<(f64, bool)>);

impl Recent {
    /// The window a checkpoint kept (returns as bit patterns).
    fn restore(state: &RunState) -> Self {
        Recent(
            state
                .recent
                .iter()
                .map(|&(r, s)| (f64::from_bits(r), s))
                .collect(),
        )
    }

    /// The window as a checkpoint keeps it.
    fn saved(&self) -> Vec<(u64, bool)> {
        self.0.iter().map(|&(r, s)| (r.to_bits(), s)).collect()
    }

    fn push(&mut self, ret: f64, success: bool) {
        self.0.push_back((ret, success));
        if self.0.len() > RECENT_WINDOW {
            self.0.pop_front();
        }
    }

    /// Mean return (NaN without episodes).
    fn mean_return(&self) -> f64 {
        if self.0.is_empty() {
            f64::NAN
        } else {
            self.0.iter().map(|r| r.0).sum::<f64>() / self.0.len() as f64
        }
    }

    /// Share of successful episodes (0 without episodes).
    fn success_rate(&self) -> f64 {
        self.0.iter().filter(|r| r.1).count() as f64 / self.0.len().max(1) as f64
    }
}

/// One iteration of the learner on `vec`, counted in `state` and `recent`; returns its
/// `metrics.csv` row with the iteration's env steps per second in `charts/SPS`.
fn iterate(
    learner: &mut dyn Learner,
    vec: &mut VecEnv,
    config: &TrainConfig,
    state: &mut RunState,
    recent: &mut Recent,
) -> Result<Vec<f64>> {
    let t0 = Instant::now();
    let before = learner.steps_done();
    let log = learner.iterate(vec, config.steps_per_iteration())?;
    state.iteration += 1;
    state.train_episodes += log.episodes.len() as u64;
    for e in &log.episodes {
        recent.push(e.episode_return, e.success);
    }
    let after = learner.steps_done();
    let sps = (after - before) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
    let mut row = vec![after as f64, state.iteration as f64];
    row.extend(log.values);
    // Column 6 is charts/SPS for every learner.
    row[6] = sps;
    Ok(row)
}

/// The deterministic policy's evaluation at the end of a complete run, on a fresh copy of
/// the environment (episodes seeded from the run's evaluation stream).
fn final_eval(
    learner: &mut dyn Learner,
    config: &TrainConfig,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
) -> Result<EvalStats> {
    let mut env = make(0)?;
    let max_steps = env.max_episode_steps().unwrap_or(1000);
    learner.evaluate(
        env.as_mut(),
        config.eval_episodes,
        derive_seed(config.seed, &[STREAM_EVAL]),
        max_steps,
    )
}

fn run_loop(
    run: &RunDir,
    config: &TrainConfig,
    ck: Option<Checkpoint>,
    opts: &RunOptions,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
    mut observer: Option<&mut Observer<'_>>,
) -> Result<TrainSummary> {
    let mut vec = build_vec(config, make)?;
    let iterations = config.iterations();
    let (mut learner, mut state) = match &ck {
        None => {
            let spaces = (vec.observation_space(), vec.action_space());
            (
                new_learner(config, spaces, iterations)?,
                RunState::default(),
            )
        }
        Some(ck) => resume_learner(run, config, ck, &mut vec)?,
    };
    let mut metrics = Metrics::open(
        &run.path,
        learner.columns().to_vec(),
        ck.as_ref().map(|_| state.iteration),
    )?;
    let mut recent = Recent::restore(&state);
    let bar = progress::bar(iterations, config.algo.name(), opts.quiet);
    bar.set_position(state.iteration);
    let clock = Clock {
        started: Instant::now(),
        before: state.wall_seconds,
    };
    while state.iteration < iterations {
        if opts.stop_after.is_some_and(|s| state.iteration >= s) {
            break;
        }
        let row = iterate(learner.as_mut(), &mut vec, config, &mut state, &mut recent)?;
        metrics.log(&row)?;
        bar.set_position(state.iteration);
        let due = state.iteration % config.checkpoint_every == 0 || state.iteration == iterations;
        let sitting = Sitting {
            run,
            config,
            learner: learner.as_ref(),
            vec: &vec,
            recent: &recent,
            clock: &clock,
        };
        if due {
            sitting.checkpoint(&mut state)?;
        }
        if let Some(obs) = observer.as_deref_mut() {
            let report = IterationReport {
                columns: learner.columns(),
                row: &row,
                iterations,
                run_dir: &run.path,
            };
            if obs(&report)? == Flow::Stop {
                if !due {
                    sitting.checkpoint(&mut state)?;
                }
                break;
            }
        }
    }
    bar.finish_and_clear();
    finish(run, config, learner.as_mut(), &state, &recent, &clock, make)
}

/// When this sitting of a run started, and the wall time of the sittings before it.
struct Clock {
    started: Instant,
    before: f64,
}

impl Clock {
    fn wall_seconds(&self) -> f64 {
        self.before + self.started.elapsed().as_secs_f64()
    }
}

/// What a checkpoint written mid-run is made of.
struct Sitting<'a> {
    run: &'a RunDir,
    config: &'a TrainConfig,
    learner: &'a dyn Learner,
    vec: &'a VecEnv,
    recent: &'a Recent,
    clock: &'a Clock,
}

impl Sitting<'_> {
    fn checkpoint(&self, state: &mut RunState) -> Result<()> {
        state.recent = self.recent.saved();
        state.wall_seconds = self.clock.wall_seconds();
        save_checkpoint(self.run, self.learner, self.vec, state, self.config)
    }
}

/// The end of a sitting: the final evaluation and `summary.json` if the run is complete.
fn finish(
    run: &RunDir,
    config: &TrainConfig,
    learner: &mut dyn Learner,
    state: &RunState,
    recent: &Recent,
    clock: &Clock,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
) -> Result<TrainSummary> {
    let complete = state.iteration >= config.iterations();
    let eval = if complete && config.eval_episodes > 0 {
        Some(final_eval(learner, config, make)?)
    } else {
        None
    };
    let wall = clock.wall_seconds();
    let summary = TrainSummary {
        algo: config.algo,
        env: config.env_name()?.to_string(),
        seed: config.seed,
        iterations: state.iteration,
        global_step: learner.steps_done(),
        complete,
        train_episodes: state.train_episodes,
        recent_return: recent.mean_return(),
        recent_success_rate: recent.success_rate(),
        eval,
        params_fingerprint: hex(learner.fingerprint()),
        wall_seconds: wall,
        sps: learner.steps_done() as f64 / wall.max(1e-9),
        run_dir: run.path.clone(),
    };
    if complete {
        run.write_summary(&summary)?;
    }
    Ok(summary)
}

fn open_checkpoint(run_dir: &Path) -> Result<(TrainConfig, Checkpoint)> {
    let config = load_config(run_dir)?;
    let run = RunDir::open(run_dir)?;
    let path = run.file(CHECKPOINT);
    if !path.exists() {
        return Err(Error::Usage(format!(
            "{} has no checkpoint yet ({CHECKPOINT}); train longer or lower checkpoint_every",
            run_dir.display()
        )));
    }
    Ok((config, Checkpoint::load(&path)?))
}

/// The deterministic policy of a run folder's checkpoint, whichever learner trained it: PPO's
/// mean action clipped into the box (or its most likely class), TD3's actor, DQN's greedy
/// action. What `env ... rollout`, `env reach render` and Python's `load_run` play.
pub struct RunPolicy(pub(crate) Box<dyn Learner>);

impl RunPolicy {
    /// The learner that trained it: `ppo`, `dqn` or `td3`.
    pub fn algo(&self) -> &'static str {
        self.0.algo().name()
    }

    /// Deterministic actions for `obs` (`rows * obs_dim`, raw observations as the env gives
    /// them; a PPO learner applies its own normalisation statistics without updating them).
    pub fn act(&mut self, obs: &[f32]) -> Result<ActionBatch> {
        self.0.act(obs)
    }

    /// Exploring actions for `obs`, drawn from `rng` as the learner explores in training
    /// ([`Learner::act_sampled`]: PPO's sampled policy, DQN's epsilon-greedy, TD3's noise).
    pub fn act_sampled(&mut self, obs: &[f32], rng: &mut metarl_core::Rng) -> Result<ActionBatch> {
        self.0.act_sampled(obs, rng)
    }

    /// The PPO learner, if PPO trained the run (its parameters and statistics).
    pub fn ppo(&self) -> Option<&Ppo> {
        let any: &dyn std::any::Any = self.0.as_ref();
        any.downcast_ref::<Ppo>()
    }

    /// Fingerprint of the learner's parameters (as `metarl train` prints it).
    pub fn fingerprint(&self) -> u64 {
        self.0.fingerprint()
    }

    /// Environment steps the learner has trained on.
    pub fn steps_done(&self) -> u64 {
        self.0.steps_done()
    }
}

/// Loads the policy of a run folder's checkpoint, whichever learner trained it.
pub fn load_policy(run_dir: &Path) -> Result<(TrainConfig, RunPolicy)> {
    let (config, ck) = open_checkpoint(run_dir)?;
    let env = config.make_env()?;
    let learner = config
        .algo
        .load(&ck, env.observation_space(), env.action_space())?;
    Ok((config, RunPolicy(learner)))
}

/// Evaluates the checkpointed policy of a run folder (any learner) deterministically for
/// `episodes` episodes (episode `e` reset with `derive_seed(seed, [e])`; DQN acts greedily).
pub fn eval_run(run_dir: &Path, episodes: usize, seed: u64) -> Result<EvalStats> {
    let (config, ck) = open_checkpoint(run_dir)?;
    let mut env = config.make_env()?;
    let mut learner = config
        .algo
        .load(&ck, env.observation_space(), env.action_space())?;
    let max_steps = env.max_episode_steps().unwrap_or(1000);
    learner.evaluate(env.as_mut(), episodes, seed, max_steps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use metarl_core::{ActionRef, Space, StepInfo};

    fn small(name: &str, dir: &Path) -> (TrainConfig, RunOptions) {
        let mut l = Layer::new("test");
        l.set("env.name", name.into()).unwrap();
        for (k, v) in [
            ("total_steps", 2048i64),
            ("num_envs", 2),
            ("checkpoint_every", 1),
            ("eval_episodes", 2),
            ("ppo.num_steps", 128),
            ("ppo.num_minibatches", 4),
            ("ppo.update_epochs", 2),
        ] {
            l.set(k, v.into()).unwrap();
        }
        let cfg = resolve_config(&[l]).unwrap();
        let opts = RunOptions {
            runs_root: dir.to_path_buf(),
            out: Some(dir.to_path_buf()),
            quiet: true,
            threads: 1,
            stop_after: None,
            restart: false,
        };
        (cfg, opts)
    }

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("metarl-train-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn config_layers_check_keys_and_env_options() {
        let mut l = Layer::new("--set");
        l.set_expr("ppo.learning_rate=1e-3").unwrap();
        l.set_expr("env.name=pendulum").unwrap();
        l.set_expr("env.g=9.81").unwrap();
        let c = resolve_config(&[l]).unwrap();
        assert_eq!(c.ppo.as_ref().unwrap().learning_rate, 1e-3);
        assert_eq!(c.env_name().unwrap(), "pendulum");
        let mut bad = Layer::new("--set");
        bad.set_expr("ppo.learnin_rate=1").unwrap();
        let e = resolve_config(&[bad]).unwrap_err().to_string();
        assert!(e.contains("ppo.learnin_rate"), "{e}");
        let mut bad = Layer::new("--set");
        bad.set_expr("env.gravity=1").unwrap();
        let e = resolve_config(&[bad]).unwrap_err().to_string();
        assert!(e.contains("gravity"), "{e}");
        let mut bad = Layer::new("--set");
        bad.set_expr("env.name=hopper").unwrap();
        let e = resolve_config(&[bad]).unwrap_err().to_string();
        assert!(e.contains("hopper") && e.contains("pendulum"), "{e}");
        let mut bad = Layer::new("--set");
        bad.set_expr("ppo.gamma=2").unwrap();
        assert!(
            resolve_config(&[bad])
                .unwrap_err()
                .to_string()
                .contains("ppo.gamma")
        );
    }

    #[test]
    fn interrupted_run_resumes_to_the_same_parameters_and_metrics() {
        let a = tmp("full");
        let (cfg, opts) = small("pendulum", &a);
        let full = train(&cfg, &opts).unwrap();
        assert!(full.complete && full.iterations == 8);
        assert!(full.eval.is_some());

        let b = tmp("cut");
        let (_, mut opts_b) = small("pendulum", &b);
        opts_b.stop_after = Some(3);
        let part = train(&cfg, &opts_b).unwrap();
        assert!(!part.complete && part.iterations == 3);
        assert!(!b.join("summary.json").exists());
        // Resume in a "new process": everything rebuilt from the folder, other thread count.
        let resumed = resume(
            &b,
            Some(2),
            &RunOptions {
                stop_after: None,
                restart: false,
                ..opts_b.clone()
            },
        )
        .unwrap();
        assert!(resumed.complete);
        assert_eq!(resumed.params_fingerprint, full.params_fingerprint);
        assert_eq!(resumed.eval, full.eval);
        assert_eq!(
            resumed.recent_return.to_bits(),
            full.recent_return.to_bits()
        );
        // The CSVs agree except for the wall-clock column (SPS).
        let strip = |p: &Path| -> Vec<String> {
            std::fs::read_to_string(p.join("metrics.csv"))
                .unwrap()
                .lines()
                .map(|l| {
                    l.split(',')
                        .enumerate()
                        .filter(|(i, _)| *i != 6)
                        .map(|(_, s)| s)
                        .collect::<Vec<_>>()
                        .join(",")
                })
                .collect()
        };
        assert_eq!(strip(&a), strip(&b));
        assert_eq!(strip(&a).len(), 9);
        let ev = eval_run(&a, 3, 5).unwrap();
        assert_eq!(ev.episodes, 3);
        // A resumed run must keep its config.
        let mut changed = cfg.clone();
        changed.ppo.as_mut().unwrap().learning_rate = 1e-3;
        let e = resume_with_envs(&b, &changed, &opts_b, &|_| changed.make_env())
            .unwrap_err()
            .to_string();
        assert!(e.contains("different configuration"), "{e}");
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }

    fn off_policy(algo: &str, env: &str, dir: &Path) -> (TrainConfig, RunOptions) {
        let mut l = Layer::new("test");
        l.set("algo", algo.into()).unwrap();
        l.set("env.name", env.into()).unwrap();
        for (k, v) in [
            ("total_steps", 3000i64),
            ("steps_per_iteration", 250),
            ("checkpoint_every", 2),
            ("eval_episodes", 2),
            (&format!("{algo}.buffer_size"), 1000),
            (&format!("{algo}.learning_starts"), 400),
            (&format!("{algo}.batch_size"), 32),
        ] {
            l.set(k, v.into()).unwrap();
        }
        l.set(
            &format!("{algo}.hidden"),
            toml::Value::Array(vec![32.into()]),
        )
        .unwrap();
        let cfg = resolve_config(&[l]).unwrap();
        let opts = RunOptions {
            runs_root: dir.to_path_buf(),
            out: Some(dir.to_path_buf()),
            quiet: true,
            threads: 1,
            stop_after: None,
            restart: false,
        };
        (cfg, opts)
    }

    #[test]
    fn off_policy_runs_resume_to_the_same_parameters() {
        for (algo, env) in [("dqn", "cartpole"), ("td3", "pendulum")] {
            let a = tmp(&format!("{algo}-full"));
            let (cfg, opts) = off_policy(algo, env, &a);
            assert_eq!(cfg.iterations(), 12);
            assert!(cfg.ppo.is_none());
            let text = std::fs::read_to_string({
                let full = train(&cfg, &opts).unwrap();
                assert!(full.complete && full.eval.is_some());
                assert_eq!(full.global_step, 3000);
                a.join("config.toml")
            })
            .unwrap();
            assert!(
                text.contains(&format!("[{algo}]")) && !text.contains("[ppo]"),
                "{text}"
            );
            let full: TrainSummary =
                serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap())
                    .unwrap();

            // Stopped after iteration 5: the last checkpoint is at 4, so iteration 5 is
            // recomputed after the resume (and its CSV row cut back first).
            let b = tmp(&format!("{algo}-cut"));
            let (_, mut opts_b) = off_policy(algo, env, &b);
            opts_b.stop_after = Some(5);
            let part = train(&cfg, &opts_b).unwrap();
            assert!(!part.complete);
            opts_b.stop_after = None;
            let resumed = resume(&b, None, &opts_b).unwrap();
            assert_eq!(
                resumed.params_fingerprint, full.params_fingerprint,
                "{algo}"
            );
            assert_eq!(resumed.eval, full.eval, "{algo}");
            let rows = |p: &Path| -> Vec<String> {
                std::fs::read_to_string(p.join("metrics.csv"))
                    .unwrap()
                    .lines()
                    .map(|l| {
                        let mut f: Vec<&str> = l.split(',').collect();
                        f.remove(6);
                        f.join(",")
                    })
                    .collect()
            };
            assert_eq!(rows(&a), rows(&b), "{algo}");
            assert_eq!(rows(&a).len(), 13);
            let ev = eval_run(&a, 2, 3).unwrap();
            assert_eq!(ev.episodes, 2);
            // The run's policy, loaded for playing, acts as the evaluation's learner does.
            let (cfg_a, mut policy) = load_policy(&a).unwrap();
            assert_eq!(policy.algo(), algo);
            assert_eq!(hex(policy.fingerprint()), full.params_fingerprint);
            assert!(policy.ppo().is_none());
            let mut env = cfg_a.make_env().unwrap();
            let max = env.max_episode_steps().unwrap_or(1000);
            let replay =
                metarl_algos::eval::evaluate_policy(env.as_mut(), 2, 3, max, |o| policy.act(o))
                    .unwrap();
            assert_eq!(replay, ev, "{algo}");
            std::fs::remove_dir_all(&a).unwrap();
            std::fs::remove_dir_all(&b).unwrap();
        }
    }

    #[test]
    fn shipped_configs_hold_the_defaults() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for algo in Algo::ALL {
            let layer = Layer::from_file(&dir.join(format!("{algo}.toml"))).unwrap();
            let cfg = resolve_config(&[layer]).unwrap();
            let mut want = TrainConfig::defaults_for(algo);
            if let Some(d) = &mut want.dqn {
                d.total_timesteps = want.total_steps;
            }
            assert_eq!(cfg, want, "configs/{algo}.toml");
        }
    }

    #[test]
    fn off_policy_configs_are_checked() {
        let with = |exprs: &[&str]| {
            let mut l = Layer::new("--set");
            for e in exprs {
                l.set_expr(e).unwrap();
            }
            resolve_config(&[l])
        };
        let c = with(&["algo=td3"]).unwrap();
        assert_eq!(c.env_name().unwrap(), "pendulum");
        assert_eq!(c.td3, Some(Td3Config::default()));
        let c = with(&["algo=dqn", "env.name=gridworld", "env.scenario=cliff"]).unwrap();
        assert_eq!(c.make_env().unwrap().name(), "cliff");
        let c = with(&["algo=dqn", "total_steps=5000"]).unwrap();
        assert_eq!(c.dqn.as_ref().unwrap().total_timesteps, 5000);
        for (exprs, needle) in [
            (&["algo=td3", "ppo.learning_rate=1e-3"][..], "ppo"),
            (&["algo=td3", "td3.polcy_noise=0.1"][..], "td3.polcy_noise"),
            (&["algo=td3", "td3.tau=2"][..], "td3.tau"),
            (&["algo=td3", "num_envs=2"][..], "num_envs"),
            (&["algo=dqn", "env.name=pendulum"][..], "discrete"),
            (&["algo=td3", "env.name=cartpole"][..], "continuous"),
            (
                &["algo=dqn", "dqn.total_timesteps=10"][..],
                "dqn.total_timesteps",
            ),
            (&["algo=sac"][..], "ppo, dqn, td3"),
            (
                &["algo=dqn", "env.name=gridworld", "env.encoding=pixels"][..],
                "pixels",
            ),
            (
                &["algo=dqn", "env.name=gridworld", "env.scenario=maze"][..],
                "env.scenario",
            ),
            (&["steps_per_iteration=10"][..], "steps_per_iteration"),
        ] {
            let e = with(exprs).unwrap_err();
            assert!(e.to_string().contains(needle), "{exprs:?}: {e}");
            assert_eq!(e.exit_code(), 2, "{exprs:?}: {e}");
        }
    }

    /// Nav2d-like point that emits a NaN observation after `bad_after` steps.
    struct Poisoned {
        steps: usize,
        bad_after: usize,
        obs_space: Space,
        act_space: Space,
        inner: Box<dyn Env>,
    }

    impl Env for Poisoned {
        fn name(&self) -> &str {
            "poisoned"
        }
        fn observation_space(&self) -> &Space {
            &self.obs_space
        }
        fn action_space(&self) -> &Space {
            &self.act_space
        }
        fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
            self.inner.reset(seed, obs)
        }
        fn step(&mut self, a: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
            let info = self.inner.step(a, obs)?;
            self.steps += 1;
            if self.steps > self.bad_after {
                obs[1] = f32::NAN;
            }
            Ok(info)
        }
        fn save_state(&self) -> Result<Vec<u8>> {
            let inner = self.inner.save_state()?;
            Ok(metarl_core::env::state::pack(
                &self.steps.to_le_bytes(),
                &inner,
            ))
        }
        fn load_state(&mut self, s: &[u8]) -> Result<()> {
            let (own, inner) = metarl_core::env::state::unpack("poisoned", s)?;
            self.steps =
                usize::from_le_bytes(own.try_into().map_err(|_| Error::Other("bad".into()))?);
            self.inner.load_state(inner)
        }
    }

    #[test]
    fn nan_observation_stops_training_and_keeps_the_last_checkpoint() {
        let d = tmp("nan");
        let (cfg, opts) = small("nav2d", &d);
        // 2 copies x 128 steps per iteration: copy 0 goes bad during iteration 4.
        let make = |i: usize| -> Result<Box<dyn Env>> {
            let inner = cfg.make_env()?;
            Ok(Box::new(Poisoned {
                steps: 0,
                bad_after: if i == 0 { 3 * 128 + 10 } else { usize::MAX },
                obs_space: inner.observation_space().clone(),
                act_space: inner.action_space().clone(),
                inner,
            }))
        };
        let err = train_with_envs(&cfg, &opts, &make).unwrap_err();
        match &err {
            Error::NonFinite { quantity, step } => {
                assert!(
                    quantity.contains("observation[1] of environment copy 0"),
                    "{quantity}"
                );
                assert_eq!(*step, (3 * 128 + 11) * 2);
            }
            other => panic!("expected NonFinite, got {other}"),
        }
        assert!(err.to_string().contains("last good checkpoint kept"));
        let ck = Checkpoint::load(&d.join(CHECKPOINT)).unwrap();
        let st: RunState = ck.json("run").unwrap();
        assert_eq!(st.iteration, 3);
        let p = ck
            .tensor("ppo.policy", &[ck.get("ppo.policy").unwrap().shape()[0]])
            .unwrap();
        assert!(p.iter().all(|x| x.is_finite()));
        assert!(!d.join("summary.json").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
