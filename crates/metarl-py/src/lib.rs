//! `metarl._core`: the Rust half of the `metarl` Python package (sources in `python/metarl`).
//!
//! The Python package builds its Gymnasium classes, `train`, `load` and the Ray executor on
//! the few handles and functions here:
//!
//! - [`envs::PyEnv`] / [`envs::PyVecEnv`]: registry environments; observations and actions
//!   cross as little-endian byte strings that the Python side views as numpy arrays, and
//!   [`envs::PyVecEnv`] steps all copies with the GIL released; `render()` draws a frame
//!   with `metarl_draw::render` (RGB bytes for Gymnasium's `rgb_array` mode);
//! - [`jobs::run_job`]: one meta-learning inner loop, JSON bytes in, JSON bytes out (the Ray
//!   task's body), and [`jobs::PyExecutor`], an [`metarl_meta::Executor`] that hands a batch
//!   of jobs to a Python callable (the Ray executor);
//! - [`runs`]: `train` for every learner and study the CLI offers, dispatched by name,
//!   resuming meta-training runs (`resume_meta`), and loading run folders back;
//! - [`model`]: the SB3-style models' `learn` (new runs and more steps of old ones, with a
//!   per-iteration callback), saved model files and untrained learners; [`pyenv::PythonEnv`]
//!   steps a Gymnasium environment written in Python from Rust.
//!
//! - [`metaworld`] (feature `mujoco`): Meta-World's task names, benchmarks as task sets, and
//!   a `metaworld` env's float64 observation and `info`.
//!
//! Errors keep the CLI's messages: usage errors (bad values, unknown keys, invalid actions)
//! become `ValueError`, wrong Python types `TypeError`, anything else `RuntimeError`; a Rust
//! panic never reaches the interpreter as an abort (PyO3 turns it into an exception).

use pyo3::prelude::*;

mod convert;
mod envs;
mod jobs;
#[cfg(feature = "mujoco")]
mod metaworld;
mod model;
mod pyenv;
mod runs;

/// The module object `metarl._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MUJOCO", cfg!(feature = "mujoco"))?;
    m.add("MAX_ENV_COPIES", metarl_core::limits::MAX_ENV_COPIES)?;
    m.add("MAX_THREADS", metarl_core::limits::MAX_THREADS)?;
    m.add_class::<envs::PyEnv>()?;
    m.add_class::<envs::PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(envs::env_names, m)?)?;
    m.add_function(wrap_pyfunction!(envs::env_table, m)?)?;
    #[cfg(feature = "mujoco")]
    {
        m.add_function(wrap_pyfunction!(metaworld::metaworld_tasks, m)?)?;
        m.add_function(wrap_pyfunction!(metaworld::metaworld_benchmark, m)?)?;
        m.add_function(wrap_pyfunction!(metaworld::metaworld_last, m)?)?;
    }
    m.add_function(wrap_pyfunction!(jobs::run_job, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::describe_job, m)?)?;
    m.add_function(wrap_pyfunction!(runs::train, m)?)?;
    m.add_function(wrap_pyfunction!(runs::resolve_meta_config, m)?)?;
    m.add_function(wrap_pyfunction!(runs::resume_meta_config, m)?)?;
    m.add_function(wrap_pyfunction!(runs::resume_meta, m)?)?;
    m.add_function(wrap_pyfunction!(runs::load_run, m)?)?;
    m.add_function(wrap_pyfunction!(runs::study_names, m)?)?;
    m.add_class::<runs::PyPolicy>()?;
    m.add_class::<runs::PyCellPolicy>()?;
    m.add_function(wrap_pyfunction!(runs::load_cell, m)?)?;
    m.add_function(wrap_pyfunction!(runs::study_status, m)?)?;
    m.add_function(wrap_pyfunction!(runs::study_figure, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_kind, m)?)?;
    m.add_function(wrap_pyfunction!(runs::resume, m)?)?;
    m.add_function(wrap_pyfunction!(runs::derive_seed, m)?)?;
    m.add_function(wrap_pyfunction!(model::learn, m)?)?;
    m.add_function(wrap_pyfunction!(model::adopt_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::model_policy, m)?)?;
    m.add_function(wrap_pyfunction!(model::fresh_policy, m)?)?;
    Ok(())
}
