//! Meta-World from Python (feature `mujoco`): the task names, the benchmarks' task sets as
//! `metarl_core::Task` JSON (the same variations as `metaworld.ML1(...)` and friends for the
//! same seed), and the float64 observation and `info` values of a `metaworld` env, which
//! the Gymnasium wrapper in `python/metarl/metaworld.py` returns as Meta-World does.

use crate::convert::{PyRes, f64_bytes};
use crate::envs::PyEnv;
use metarl_core::Task;
use metarl_envs::metaworld::{MetaWorld, benchmarks, tasks};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

/// The Meta-World tasks of this build (names without `-v3`).
#[pyfunction]
pub fn metaworld_tasks() -> Vec<&'static str> {
    tasks::NAMES.to_vec()
}

fn to_json(tasks: &[Task]) -> PyResult<Vec<String>> {
    tasks
        .iter()
        .map(|t| serde_json::to_string(t).map_err(|e| PyValueError::new_err(format!("{e}"))))
        .collect()
}

/// `(train, test)` task JSON of benchmark `name` (`ml1`, `ml10`, `mt10`, `grasp-push`) for
/// `seed`; `task` names ML1's task.
#[pyfunction]
#[pyo3(signature = (name, seed, task=None))]
pub fn metaworld_benchmark(
    name: &str,
    seed: u32,
    task: Option<&str>,
) -> PyResult<(Vec<String>, Vec<String>)> {
    let sets = match (name, task) {
        ("ml1", Some(t)) => benchmarks::ml1(t, seed),
        ("ml1", None) => {
            return Err(PyValueError::new_err(
                "invalid benchmark: ml1 needs a task (e.g. task='push')",
            ));
        }
        ("ml10", _) => benchmarks::ml10(seed),
        ("mt10", _) => benchmarks::mt10(seed),
        ("grasp-push", _) => benchmarks::grasp_push(seed),
        (other, _) => {
            return Err(PyValueError::new_err(format!(
                "invalid benchmark: {other:?} (allowed: ml1, ml10, mt10, grasp-push)"
            )));
        }
    }
    .py()?;
    Ok((to_json(&sets.train)?, to_json(&sets.test)?))
}

/// The last observation of a `metaworld` env in float64 (little-endian bytes) and its last
/// step's `info` values by Meta-World's names.
#[pyfunction]
pub fn metaworld_last<'py>(
    py: Python<'py>,
    env: &PyEnv,
) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyDict>)> {
    env.with_env(|e| {
        let any: &dyn std::any::Any = e;
        let mw = any.downcast_ref::<MetaWorld>().ok_or_else(|| {
            PyValueError::new_err(format!("environment `{}` is not metaworld", e.name()))
        })?;
        let d = PyDict::new(py);
        for (k, v) in mw.evaluation().terms() {
            d.set_item(k, v)?;
        }
        Ok((PyBytes::new(py, &f64_bytes(mw.observation_f64())), d))
    })
}
