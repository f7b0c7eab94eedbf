//! `train` for every learner and study the CLI offers, dispatched by name, and loading run
//! folders back.
//!
//! A config is a dict or a TOML file. Without a `study` key it is a learner run (`metarl
//! train`: `algo` picks the learner, so learners added to `metarl_lab::runs::train` come along);
//! with one, `study` names the entry of [`STUDIES`]. A new study is a new arm of [`dispatch`]
//! and a name in [`STUDIES`].

use crate::convert::{PyRes, dict_to_table, f32_bytes, f32_from};
use crate::jobs::PyExecutor;
use metarl_core::vec_env::ActionBatch;
use metarl_core::{Error, Result};
use metarl_lab::runs::train::RunPolicy;
use metarl_lab::runs::{gridworld, meta_train, train as lab_train};
use metarl_lab::studies::Study;
use metarl_lab::studies::grasp::GraspReach;
use metarl_lab::studies::morphology::{self, Morphology};
use metarl_lab::studies::reach::ReachPpo;
use metarl_meta::Executor;
use metarl_records::config::Layer;
use metarl_records::run::{RunDir, RunOptions};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Values of a config's `study` key (no key: a learner run, `metarl train`).
pub const STUDIES: [&str; 5] = [
    "gridworld",
    "reach-ppo",
    "grasp-reach",
    "morphology",
    "meta-train",
];

/// The names `study` accepts.
#[pyfunction]
pub fn study_names() -> Vec<&'static str> {
    STUDIES.to_vec()
}

/// Config layers from a dict or a TOML path, then `set` (`key=value`) on top.
pub(crate) fn layers(config: &Bound<'_, PyAny>, set: Vec<String>) -> PyResult<Vec<Layer>> {
    let mut out = Vec::new();
    if let Ok(d) = config.cast::<PyDict>() {
        out.push(Layer {
            source: "config dict".into(),
            table: dict_to_table("", d)?,
        });
    } else if let Ok(p) = config.extract::<PathBuf>() {
        out.push(Layer::from_file(&p).py()?);
    } else {
        return Err(PyTypeError::new_err(format!(
            "config: expected a dict or the path of a TOML file, got {}",
            config.get_type().name()?
        )));
    }
    let mut sets = Layer::new("--set");
    for s in &set {
        sets.set_expr(s).py()?;
    }
    out.push(sets);
    Ok(out)
}

/// The `threads` key (at least 1; default: every core), removed from every layer.
fn take_threads(layers: &mut [Layer]) -> Result<usize> {
    let mut threads = None;
    for l in layers.iter_mut() {
        match l.table.remove("threads") {
            None => {}
            Some(toml::Value::Integer(i)) if i >= 1 => threads = Some(i as usize),
            Some(other) => {
                return Err(Error::invalid(
                    format!("threads (in {})", l.source),
                    other.to_string(),
                    "at least 1",
                ));
            }
        }
    }
    Ok(threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())))
}

/// The `study` a layer stack names (last wins), removed from every layer.
fn take_study(layers: &mut [Layer]) -> Result<Option<String>> {
    let mut study = None;
    for l in layers.iter_mut() {
        match l.table.remove("study") {
            None => {}
            Some(toml::Value::String(s)) => study = Some(s),
            Some(other) => {
                return Err(Error::invalid(
                    "study",
                    other.to_string(),
                    STUDIES.join(", "),
                ));
            }
        }
    }
    Ok(study)
}

fn json<T: Serialize>(v: &T) -> Result<String> {
    serde_json::to_string(v).map_err(|e| Error::Other(format!("summary JSON: {e}")))
}

/// `at` with `threads` workers (each study decides its own thread count).
fn with_threads(at: &RunOptions, threads: usize) -> RunOptions {
    RunOptions {
        threads,
        ..at.clone()
    }
}

/// A study from config layers: `threads` says how it runs, every other key is the study's
/// (its `preset` first), as the CLI's `--set` gives them.
fn run_study<S: Study>(layers: &mut [Layer], at: &RunOptions) -> Result<(String, String, PathBuf)> {
    let threads = take_threads(layers)?;
    let cfg = S::resolve(layers)?;
    let s = S::run(&cfg, &with_threads(at, threads))?;
    Ok((S::NAME.into(), json(&s)?, S::run_dir(&s).to_path_buf()))
}

/// Runs the config; returns (kind, summary JSON, run folder).
fn dispatch(
    mut layers: Vec<Layer>,
    at: &RunOptions,
    exec: Option<&dyn Executor>,
) -> Result<(String, String, PathBuf)> {
    let study = take_study(&mut layers)?;
    match study.as_deref() {
        None => {
            let cfg = lab_train::resolve_config(&layers)?;
            let s = lab_train::train(&cfg, &with_threads(at, 1))?;
            Ok(("train".into(), json(&s)?, s.run_dir))
        }
        Some("gridworld") => {
            let r = gridworld::resolve_config(&layers)?;
            let s = gridworld::learn(
                &r,
                &gridworld::LearnOptions {
                    run: with_threads(at, 1),
                    gif: None,
                    png: None,
                },
            )?;
            let dir = PathBuf::from(&s.run_dir);
            Ok(("gridworld".into(), json(&s)?, dir))
        }
        Some(ReachPpo::NAME) => run_study::<ReachPpo>(&mut layers, at),
        Some(GraspReach::NAME) => run_study::<GraspReach>(&mut layers, at),
        Some(Morphology::NAME) => run_study::<Morphology>(&mut layers, at),
        Some("meta-train") => {
            let base = meta_train::preset_of(&layers)?;
            let cfg = meta_train::resolve_config(&base, &layers)?;
            let opts = with_threads(at, 1);
            let s = match (cfg.executor.as_str(), exec) {
                (_, Some(e)) => meta_train::run(&cfg, e, &opts)?,
                ("local", None) => meta_train::run(&cfg, &cfg.local_executor()?, &opts)?,
                (other, None) => {
                    return Err(Error::Usage(format!(
                        "executor = \"{other}\" needs the Python driver's executor \
                         (metarl.train does this; from the extension, pass executor=...)"
                    )));
                }
            };
            Ok(("meta-train".into(), json(&s)?, s.run_dir))
        }
        Some(other) => Err(Error::invalid(
            "study",
            other,
            format!(
                "{} (or no `study` key for a learner run: algo = \"ppo\")",
                STUDIES.join(", ")
            ),
        )),
    }
}

/// Runs a learner or a study from a config dict or TOML path; returns `(kind, summary JSON,
/// run folder)`. `executor` (a callable `list[bytes] -> list[bytes]`) runs meta-training's
/// inner loops instead of local threads. `stop_after` stops as if interrupted, for tests of
/// resuming: after that many iterations (learner runs, meta-training) or training env steps
/// per cell (morphology). The GIL is released while Rust works.
#[pyfunction]
#[pyo3(signature = (config, runs="runs".into(), out=None, quiet=true, set=Vec::new(), executor=None, executor_name="python".to_string(), stop_after=None))]
#[allow(clippy::too_many_arguments)]
pub fn train(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    runs: PathBuf,
    out: Option<PathBuf>,
    quiet: bool,
    set: Vec<String>,
    executor: Option<Py<PyAny>>,
    executor_name: String,
    stop_after: Option<u64>,
) -> PyResult<(String, String, PathBuf)> {
    let layers = layers(config, set)?;
    let at = RunOptions {
        stop_after,
        ..RunOptions::new(runs, out, 1, quiet)
    };
    let exec = executor.map(|run| PyExecutor {
        run,
        name: executor_name,
    });
    py.detach(|| dispatch(layers, &at, exec.as_ref().map(|e| e as &dyn Executor)))
        .py()
}

/// The config a meta-training run folder resumes with (its `config.toml` with `threads`,
/// `executor` and `ray_address` overridden where given), as JSON; bad folders raise
/// `ValueError` with the CLI's message.
#[pyfunction]
#[pyo3(signature = (run_dir, threads=None, executor=None, ray_address=None))]
pub fn resume_meta_config(
    run_dir: PathBuf,
    threads: Option<usize>,
    executor: Option<String>,
    ray_address: Option<String>,
) -> PyResult<String> {
    let cfg = meta_train::resume_config(
        &run_dir,
        threads,
        executor.as_deref(),
        ray_address.as_deref(),
    )
    .py()?;
    serde_json::to_string(&cfg).map_err(|e| PyValueError::new_err(format!("config JSON: {e}")))
}

/// Continues the meta-training run in `run_dir` from its checkpoint (`metarl meta-train
/// --resume`); `executor` as for [`train`] (needed when the resolved executor is `ray`).
/// Returns `("meta-train", summary JSON, run folder)`.
#[pyfunction]
#[pyo3(signature = (run_dir, threads=None, executor_kind=None, ray_address=None, quiet=true, executor=None, executor_name="python".to_string(), stop_after=None))]
#[allow(clippy::too_many_arguments)]
pub fn resume_meta(
    py: Python<'_>,
    run_dir: PathBuf,
    threads: Option<usize>,
    executor_kind: Option<String>,
    ray_address: Option<String>,
    quiet: bool,
    executor: Option<Py<PyAny>>,
    executor_name: String,
    stop_after: Option<u64>,
) -> PyResult<(String, String, PathBuf)> {
    let exec = executor.map(|run| PyExecutor {
        run,
        name: executor_name,
    });
    py.detach(|| -> Result<(String, String, PathBuf)> {
        let cfg = meta_train::resume_config(
            &run_dir,
            threads,
            executor_kind.as_deref(),
            ray_address.as_deref(),
        )?;
        let opts = RunOptions {
            quiet,
            stop_after,
            ..RunOptions::default()
        };
        let s = match (cfg.executor.as_str(), exec.as_ref()) {
            (_, Some(e)) => meta_train::resume(&run_dir, &cfg, e, &opts)?,
            ("local", None) => meta_train::resume(&run_dir, &cfg, &cfg.local_executor()?, &opts)?,
            (other, None) => {
                return Err(Error::Usage(format!(
                    "executor = \"{other}\" needs the Python driver's executor \
                     (metarl.meta.resume does this; from the extension, pass executor=...)"
                )));
            }
        };
        Ok(("meta-train".into(), json(&s)?, s.run_dir))
    })
    .py()
}

/// The resolved meta-training config of a dict or TOML path, as JSON (the Python driver
/// reads `executor`, `ray_address` and `max_retries` from it before starting).
#[pyfunction]
#[pyo3(signature = (config, set=Vec::new()))]
pub fn resolve_meta_config(config: &Bound<'_, PyAny>, set: Vec<String>) -> PyResult<String> {
    let mut layers = layers(config, set)?;
    let study = take_study(&mut layers).py()?;
    if let Some(s) = study
        && s != "meta-train"
    {
        return Err(PyValueError::new_err(format!(
            "invalid value for `study`: {s} (allowed: meta-train)"
        )));
    }
    let base = meta_train::preset_of(&layers).py()?;
    let cfg = meta_train::resolve_config(&base, &layers).py()?;
    json(&cfg).py()
}

/// A trained policy loaded from a run folder's checkpoint.
#[pyclass(module = "metarl._core", name = "Policy")]
pub struct PyPolicy {
    policy: Mutex<RunPolicy>,
    run_dir: PathBuf,
    config_json: String,
    /// Observation and action spaces as `metarl_core::Space` JSON.
    spaces_json: (String, String),
}

impl PyPolicy {
    /// The policy of a run of `config` whose folder is `run_dir`.
    pub(crate) fn from_parts(
        policy: RunPolicy,
        run_dir: PathBuf,
        config: &lab_train::TrainConfig,
    ) -> PyResult<Self> {
        let (obs, act) = config.spaces().py()?;
        Ok(PyPolicy {
            policy: Mutex::new(policy),
            run_dir,
            config_json: json(config).py()?,
            spaces_json: (json(&obs).py()?, json(&act).py()?),
        })
    }
}

#[pymethods]
impl PyPolicy {
    /// Deterministic actions for `rows` observations (float32 bytes): float32 bytes for
    /// boxes, a list of indices for discrete spaces.
    fn act<'py>(&self, py: Python<'py>, obs: &[u8]) -> PyResult<Bound<'py, PyAny>> {
        let o = f32_from(obs, "observations")?;
        let mut policy = self.policy.lock().unwrap_or_else(|p| p.into_inner());
        Ok(match policy.act(&o).py()? {
            ActionBatch::Continuous(v) => PyBytes::new(py, &f32_bytes(&v)).into_any(),
            ActionBatch::Discrete(v) => v.into_pyobject(py)?.into_any(),
        })
    }

    /// Exploring actions for `rows` observations (as `act` returns them), drawn from the
    /// stream `seed` as the learner explores in training (SB3's `deterministic=False`).
    fn act_sampled<'py>(
        &self,
        py: Python<'py>,
        obs: &[u8],
        seed: u64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let o = f32_from(obs, "observations")?;
        let mut rng = metarl_core::rng_from(seed);
        let mut policy = self.policy.lock().unwrap_or_else(|p| p.into_inner());
        Ok(match policy.act_sampled(&o, &mut rng).py()? {
            ActionBatch::Continuous(v) => PyBytes::new(py, &f32_bytes(&v)).into_any(),
            ActionBatch::Discrete(v) => v.into_pyobject(py)?.into_any(),
        })
    }

    /// The run's resolved config, as JSON.
    #[getter]
    fn config(&self) -> String {
        self.config_json.clone()
    }

    /// The observation and action spaces, as `metarl_core::Space` JSON.
    fn spaces(&self) -> (String, String) {
        self.spaces_json.clone()
    }

    /// Environment steps the learner has trained on.
    #[getter]
    fn steps_done(&self) -> u64 {
        self.policy
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .steps_done()
    }

    /// Evaluates the deterministic policy as `metarl eval` does; returns the statistics as
    /// JSON.
    #[pyo3(signature = (episodes=10, seed=0))]
    fn evaluate(&self, py: Python<'_>, episodes: usize, seed: u64) -> PyResult<String> {
        let dir = self.run_dir.clone();
        py.detach(|| lab_train::eval_run(&dir, episodes, seed).and_then(|s| json(&s)))
            .py()
    }

    /// The learner that trained the run: `ppo`, `dqn` or `td3`.
    #[getter]
    fn algo(&self) -> &'static str {
        self.policy.lock().unwrap_or_else(|p| p.into_inner()).algo()
    }

    /// The policy and value parameters as float32 bytes, and the fingerprint (16 hex digits);
    /// PPO runs only (DQN and TD3 have no policy/value pair).
    fn params<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyBytes>, String)> {
        let policy = self.policy.lock().unwrap_or_else(|p| p.into_inner());
        let ppo = policy.ppo().ok_or_else(|| {
            PyValueError::new_err(format!(
                "params() returns PPO's policy and value parameters; this run trained {}",
                policy.algo()
            ))
        })?;
        let p = ppo.params();
        Ok((
            PyBytes::new(py, &f32_bytes(&p.policy)),
            PyBytes::new(py, &f32_bytes(&p.value)),
            format!("{:016x}", p.fingerprint()),
        ))
    }
}

/// Loads a run folder: `("train", Policy)` for learner runs with a checkpoint,
/// `("meta-train", theta JSON)` for meta-training runs, `("summary", summary JSON)` for the
/// rest (studies whose result is their summary).
#[pyfunction]
pub fn load_run<'py>(py: Python<'py>, run_dir: PathBuf) -> PyResult<(String, Bound<'py, PyAny>)> {
    let dir: &Path = &run_dir;
    if dir.join(meta_train::THETA).is_file() {
        let theta = meta_train::load_theta(dir).py()?;
        let s = json(&theta).py()?;
        return Ok(("meta-train".into(), s.into_pyobject(py)?.into_any()));
    }
    if dir.join(lab_train::CHECKPOINT).is_file() {
        let (cfg, policy) = py.detach(|| lab_train::load_policy(dir)).py()?;
        let policy = PyPolicy::from_parts(policy, dir.to_path_buf(), &cfg)?;
        return Ok((
            "train".into(),
            Py::new(py, policy)?.into_bound(py).into_any(),
        ));
    }
    let summary = dir.join("summary.json");
    if summary.is_file() {
        let text = metarl_core::io::read_to_string(&summary).py()?;
        return Ok(("summary".into(), text.into_pyobject(py)?.into_any()));
    }
    Err(crate::convert::to_py(Error::Usage(format!(
        "{} is not a finished run folder (no checkpoint.safetensors, theta.json or summary.json)",
        dir.display()
    ))))
}

/// `derive_seed(seed, path)`: the seed of a sub-stream, as metarl derives every stream (an
/// episode `e` of an evaluation seeded `s` resets with `derive_seed(s, [e])`).
#[pyfunction]
pub fn derive_seed(seed: u64, path: Vec<u64>) -> u64 {
    metarl_core::derive_seed(seed, &path)
}

/// The trained policy of a morphology-study cell (finished, or running: its last
/// checkpoint), stepped by hand: `reset` at an
/// episode's start, `act` per observation, `record` after each step (MQL keeps the episode's
/// history for its context).
#[pyclass(module = "metarl._core", name = "CellPolicy")]
pub struct PyCellPolicy {
    policy: Mutex<morphology::CellPolicy>,
    env_name: String,
    task_json: String,
    max_episode_steps: usize,
    source: morphology::CellSource,
}

#[pymethods]
impl PyCellPolicy {
    /// Training env steps behind the policy.
    #[getter]
    fn env_steps(&self) -> u64 {
        self.source.env_steps
    }

    /// Whether the cell had finished (else: a running cell's last checkpoint).
    #[getter]
    fn finished(&self) -> bool {
        self.source.finished
    }

    /// Starts an episode.
    fn reset(&self) {
        self.policy
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .reset();
    }

    /// The deterministic action (float32 bytes) for one observation (float32 bytes).
    fn act<'py>(&self, py: Python<'py>, obs: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let o = f32_from(obs, "observation")?;
        let mut policy = self.policy.lock().unwrap_or_else(|p| p.into_inner());
        let a = policy.act(&o).py()?;
        Ok(PyBytes::new(py, &f32_bytes(&a)))
    }

    /// Records the step just taken: `action` (float32 bytes) from `obs` (float32 bytes),
    /// which earned `reward`.
    fn record(&self, action: &[u8], reward: f64, obs: &[u8]) -> PyResult<()> {
        let a = f32_from(action, "action")?;
        let o = f32_from(obs, "observation")?;
        self.policy
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .record(&a, reward, &o);
        Ok(())
    }

    /// `mtppo` or `mql`.
    #[getter]
    fn family(&self) -> &'static str {
        self.policy
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .family()
    }

    /// The study's body (`half-cheetah` or `ant`).
    #[getter]
    fn env_name(&self) -> String {
        self.env_name.clone()
    }

    /// The evaluation task it was loaded for, as `metarl_core::Task` JSON.
    #[getter]
    fn task(&self) -> String {
        self.task_json.clone()
    }

    /// The study's episode limit.
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }
}

/// What kind of resumable run `run_dir` holds, from its `config.toml`: `"morphology"` (a
/// morphology study), `"meta-train"` or `"train"` (a learner run).
fn kind_of(run_dir: &Path) -> Result<&'static str> {
    RunDir::open(run_dir)?;
    if morphology::load_config(run_dir).is_ok() {
        return Ok("morphology");
    }
    if meta_train::load_config(run_dir).is_ok() {
        return Ok("meta-train");
    }
    match lab_train::load_config(run_dir) {
        Ok(_) => Ok("train"),
        Err(e) => Err(Error::Usage(format!(
            "{}: not a run that resumes (learner runs, morphology studies and meta-training \
             runs do): {e}",
            run_dir.display()
        ))),
    }
}

/// The kind of resumable run in `run_dir` (`"train"`, `"morphology"` or `"meta-train"`).
#[pyfunction]
pub fn run_kind(run_dir: PathBuf) -> PyResult<&'static str> {
    kind_of(&run_dir).py()
}

/// Continues the interrupted learner run (`metarl train --resume`) or morphology study
/// (`metarl study morphology --resume`) in `run_dir` from its checkpoints, with its saved
/// config; only how it runs may change (`threads`, `quiet`). Returns `(kind, summary JSON,
/// run folder)` as [`train`] does. `stop_after` stops again as if interrupted (tests).
#[pyfunction]
#[pyo3(signature = (run_dir, threads=None, quiet=true, stop_after=None))]
pub fn resume(
    py: Python<'_>,
    run_dir: PathBuf,
    threads: Option<usize>,
    quiet: bool,
    stop_after: Option<u64>,
) -> PyResult<(String, String, PathBuf)> {
    py.detach(|| -> Result<(String, String, PathBuf)> {
        let dir: &Path = &run_dir;
        match kind_of(dir)? {
            "morphology" => {
                let cfg = morphology::load_config(dir)?;
                let threads = threads
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
                let root = dir.parent().unwrap_or(dir).to_path_buf();
                let opts = morphology::MorphologyOptions {
                    resume: true,
                    ..morphology::MorphologyOptions::new(RunOptions {
                        stop_after,
                        ..RunOptions::new(root, Some(dir.to_path_buf()), threads, quiet)
                    })
                };
                let s = morphology::run(&cfg, &opts)?;
                Ok(("morphology".into(), json(&s)?, s.run_dir.clone()))
            }
            "train" => {
                let opts = RunOptions {
                    stop_after,
                    ..RunOptions::new(dir.parent().unwrap_or(dir).to_path_buf(), None, 1, quiet)
                };
                let s = lab_train::resume(dir, threads, &opts)?;
                Ok(("train".into(), json(&s)?, s.run_dir))
            }
            _ => Err(Error::Usage(format!(
                "{} is a meta-training run: continue it with metarl.meta.resume",
                dir.display()
            ))),
        }
    })
    .py()
}

/// Where every cell of the morphology study in `study_dir` stands (`metarl study morphology
/// --status`), as JSON: a list of `CellStatus` objects. Safe while the study runs.
#[pyfunction]
pub fn study_status(py: Python<'_>, study_dir: PathBuf) -> PyResult<String> {
    let cells = py.detach(|| morphology::status(&study_dir)).py()?;
    json(&cells).py()
}

/// Draws the seed's Figure 2 or 3 from the morphology studies `studies` (one panel each, a
/// running study as far as its cells' checkpoints) into `png` (`metarl study morphology
/// --figure`), as JSON: `figure`, `panels`, `width`, `height`.
#[pyfunction]
pub fn study_figure(py: Python<'_>, png: PathBuf, studies: Vec<PathBuf>) -> PyResult<String> {
    py.detach(|| {
        let charts = morphology::figure(&studies)?;
        let written = metarl_draw::plot::save_with_svg(&charts, &png)?;
        let (width, height) = metarl_draw::plot::png_size(&charts)?;
        json(&serde_json::json!({
            "figure": png,
            "panels": studies.len(),
            "files": written,
            "width": width,
            "height": height,
        }))
    })
    .py()
}

/// Loads the policy of cell `cell` (`mql-seed1`, ...) of the morphology study in `study_dir`
/// (a finished cell's, or a running cell's last checkpoint) for the study's evaluation task
/// `task`.
#[pyfunction]
#[pyo3(signature = (study_dir, cell, task=0))]
pub fn load_cell(
    py: Python<'_>,
    study_dir: PathBuf,
    cell: String,
    task: usize,
) -> PyResult<PyCellPolicy> {
    let (config, t, policy, source) = py
        .detach(|| morphology::load_cell_policy(&study_dir, &cell, task))
        .py()?;
    Ok(PyCellPolicy {
        policy: Mutex::new(policy),
        env_name: config.env.clone(),
        task_json: json(&t).py()?,
        max_episode_steps: config.max_episode_steps,
        source,
    })
}
