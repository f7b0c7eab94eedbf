//! The Rust half of the SB3-style models (`python/metarl/algorithms.py`): `learn` (a new run
//! or more steps of an existing one, with a per-iteration callback and optionally a Python
//! environment), `adopt_model` (a saved model file back into a run folder), `model_policy`
//! (the policy in a checkpoint file) and `fresh_policy` (an untrained learner).
//!
//! All of it is `metarl_lab::runs::train` and `metarl_lab::runs::model`: the run folders are
//! the CLI's, and the learned bits are the learner's own.

use crate::convert::{PyRes, to_py};
use crate::pyenv::{ErrorSlot, PythonEnv, park, take};
use crate::runs::{PyPolicy, layers};
use metarl_core::{Env, Error, Result};
use metarl_lab::runs::model;
use metarl_lab::runs::train::{
    Flow, IterationReport, PYTHON_ENV, TrainConfig, resolve_config, train_observed,
};
use metarl_records::config::Layer;
use metarl_records::run::RunOptions;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// The environment factory of a run: registry environments from the config, or the one
/// Python object `env` (a single copy: one object cannot be two environments).
fn factory<'a>(
    config: &'a TrainConfig,
    env: Option<&'a Py<PyAny>>,
    errors: &'a ErrorSlot,
) -> impl Fn(usize) -> Result<Box<dyn Env>> + 'a {
    move |i| match env {
        None => config.make_env(),
        Some(_) if i > 0 => Err(Error::invalid(
            "num_envs",
            i + 1,
            "1 with a Python environment instance (one object is one environment)",
        )),
        Some(obj) => Python::attach(|py| {
            let name = config.env_name().unwrap_or("python").to_string();
            PythonEnv::new(obj.bind(py), name, errors.clone())
                .map(|e| Box::new(e) as Box<dyn Env>)
                .map_err(|e| park(errors, "the environment", e))
        }),
    }
}

/// The config of a new run: the dict's keys, `total_steps`, and for a Python environment its
/// spaces in `[env]` (the run's record of what it trained on).
fn new_config(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    total_steps: u64,
    env: Option<&Py<PyAny>>,
    errors: &ErrorSlot,
) -> PyResult<TrainConfig> {
    let mut layers = layers(config, Vec::new())?;
    let mut extra = Layer::new("learn");
    extra
        .set(
            "total_steps",
            toml::Value::Integer(total_steps.min(i64::MAX as u64) as i64),
        )
        .py()?;
    if let Some(obj) = env {
        let probe = PythonEnv::new(obj.bind(py), "python".into(), errors.clone())?;
        let space = |s: &metarl_core::Space| {
            toml::Value::try_from(s).map_err(|e| PyValueError::new_err(format!("space: {e}")))
        };
        extra
            .set("env.observation_space", space(probe.observation_space())?)
            .py()?;
        extra
            .set("env.action_space", space(probe.action_space())?)
            .py()?;
        extra
            .set(&format!("env.{PYTHON_ENV}"), toml::Value::Boolean(true))
            .py()?;
    }
    layers.push(extra);
    resolve_config(&layers).py()
}

/// The metrics of one iteration as the callback's dict: `steps`, `iteration`, `iterations`,
/// `run_dir`, the episode means under short names, and every `metrics.csv` column.
fn report_dict<'py>(py: Python<'py>, r: &IterationReport<'_>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("steps", r.row[0] as u64)?;
    d.set_item("iteration", r.row[1] as u64)?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("run_dir", r.run_dir)?;
    for (short, i) in [
        ("episode_return", 2),
        ("episode_length", 3),
        ("success_rate", 4),
    ] {
        d.set_item(short, r.row[i])?;
    }
    for (name, v) in r.columns.iter().zip(r.row).skip(2) {
        d.set_item(*name, *v)?;
    }
    Ok(d)
}

/// Trains: a new run of `config` for `total_timesteps` steps, or, with `run_dir`, that run
/// continued for `total_timesteps` more ([`model::extend`]). `callback(metrics) -> bool` is
/// called after every iteration (False stops); `env` is a Python `gymnasium.Env` to step
/// instead of a registry environment. Returns `(summary JSON, run folder)`. An exception
/// raised by the callback or the environment reaches the caller as itself; the run folder
/// resumes from its last checkpoint. Ctrl-C is seen between iterations.
#[pyfunction]
#[pyo3(signature = (config, total_timesteps, runs="runs".into(), quiet=true, callback=None, env=None, run_dir=None))]
#[allow(clippy::too_many_arguments)]
pub fn learn(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    total_timesteps: u64,
    runs: PathBuf,
    quiet: bool,
    callback: Option<Py<PyAny>>,
    env: Option<Py<PyAny>>,
    run_dir: Option<PathBuf>,
) -> PyResult<(String, PathBuf)> {
    let errors: ErrorSlot = Default::default();
    let fresh = match &run_dir {
        None => Some(new_config(
            py,
            config,
            total_timesteps,
            env.as_ref(),
            &errors,
        )?),
        Some(_) => None,
    };
    let opts = RunOptions::new(runs, None, 1, quiet);
    let mut watch = |r: &IterationReport<'_>| -> Result<Flow> {
        Python::attach(|py| -> PyResult<Flow> {
            py.check_signals()?;
            let Some(cb) = &callback else {
                return Ok(Flow::Continue);
            };
            let keep: bool = cb.call1(py, (report_dict(py, r)?,))?.extract(py)?;
            Ok(if keep { Flow::Continue } else { Flow::Stop })
        })
        .map_err(|e| park(&errors, "the callback", e))
    };
    let out = py.detach(|| -> Result<(String, PathBuf)> {
        let s = match (&fresh, &run_dir) {
            (Some(cfg), _) => {
                let make = factory(cfg, env.as_ref(), &errors);
                train_observed(cfg, &opts, &make, Some(&mut watch))?
            }
            (None, Some(dir)) => {
                let cfg = metarl_lab::runs::train::load_config(dir)?;
                let make = factory(&cfg, env.as_ref(), &errors);
                let opts =
                    RunOptions::new(dir.parent().unwrap_or(dir).to_path_buf(), None, 1, quiet);
                model::extend(dir, total_timesteps, &opts, &make, Some(&mut watch))?
            }
            (None, None) => unreachable!("a new run has a config"),
        };
        let json =
            serde_json::to_string(&s).map_err(|e| Error::Other(format!("summary JSON: {e}")))?;
        Ok((json, s.run_dir))
    });
    out.map_err(|e| take(&errors).unwrap_or_else(|| to_py(e)))
}

/// A new run folder under `runs` holding the saved model `path` (config and checkpoint), for
/// `learn(..., run_dir=...)` to continue; returns its path.
#[pyfunction]
#[pyo3(signature = (path, runs="runs".into()))]
pub fn adopt_model(path: PathBuf, runs: PathBuf) -> PyResult<PathBuf> {
    model::adopt(&path, &runs, None).py()
}

/// The policy in a checkpoint file (a run's `checkpoint.safetensors` or a saved model).
#[pyfunction]
pub fn model_policy(py: Python<'_>, path: PathBuf) -> PyResult<PyPolicy> {
    let (config, policy) = py.detach(|| model::policy_file(&path)).py()?;
    let dir = path.parent().map(PathBuf::from).unwrap_or_default();
    PyPolicy::from_parts(policy, dir, &config)
}

/// The untrained learner of `config` (a dict as `learn` takes it), with `env` the Python
/// environment it will train on, if any.
#[pyfunction]
#[pyo3(signature = (config, env=None))]
pub fn fresh_policy(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    env: Option<Py<PyAny>>,
) -> PyResult<PyPolicy> {
    let errors: ErrorSlot = Default::default();
    let cfg = new_config(py, config, 1, env.as_ref(), &errors)?;
    let policy = model::fresh_policy(&cfg).py()?;
    PyPolicy::from_parts(policy, PathBuf::new(), &cfg)
}
