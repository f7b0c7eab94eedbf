//! Registry environments as Python handles: one copy ([`PyEnv`]) and N copies stepped in
//! Rust without the GIL ([`PyVecEnv`]).

use crate::convert::{PyRes, f32_bytes, f32_from, f64_bytes, options};
use metarl_core::vec_env::{Actions, VecEnv};
use metarl_core::{ActionRef, Env, Error, Space, Task};
use metarl_draw::render::Renderer;
use metarl_envs::registry;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::sync::{Mutex, MutexGuard};

/// The registry's environment names.
#[pyfunction]
pub fn env_names() -> Vec<&'static str> {
    registry::names().to_vec()
}

/// The environment table, one `(name, gym_id, render_fps, summary)` per environment of this
/// build (what `metarl.envs` registers with Gymnasium).
#[pyfunction]
pub fn env_table() -> Vec<(&'static str, &'static str, u32, &'static str)> {
    registry::TABLE
        .iter()
        .map(|e| (e.name, e.gym_id, e.render_fps, e.summary))
        .collect()
}

fn space_json(s: &Space) -> PyResult<String> {
    serde_json::to_string(s).map_err(|e| PyValueError::new_err(format!("space JSON: {e}")))
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic inside a step poisons the lock; the data is still the env, and the next call
    // reports whatever state it is in, so recover the guard rather than abort.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// An action from Python: an index for discrete spaces, little-endian float32 bytes for
/// boxes (the Python side converts arrays with `np.asarray(a, "<f4").tobytes()`).
enum OwnedAction {
    Discrete(usize),
    Continuous(Vec<f32>),
}

fn action_from(space: &Space, a: &Bound<'_, PyAny>) -> PyResult<OwnedAction> {
    match space {
        Space::Discrete { n } => {
            let i: i64 = a.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "invalid action: expected an integer index in 0..{n}, got {}",
                    a.get_type()
                        .name()
                        .map(|s| s.to_string())
                        .unwrap_or_default()
                ))
            })?;
            if i < 0 {
                return Err(PyValueError::new_err(format!(
                    "invalid action: index {i} out of range (allowed: 0..{n})"
                )));
            }
            Ok(OwnedAction::Discrete(i as usize))
        }
        Space::Box { .. } => {
            let b = a.cast::<PyBytes>().map_err(|_| {
                PyTypeError::new_err("invalid action: expected float32 bytes from metarl's wrapper")
            })?;
            Ok(OwnedAction::Continuous(f32_from(b.as_bytes(), "action")?))
        }
    }
}

/// `(height, width, RGB bytes)` of a frame; Python reshapes it to `(height, width, 3)`.
type Frame<'py> = (usize, usize, Bound<'py, PyBytes>);

/// Draws `env` with the renderer in `slot`, built on first use from the env's registry name
/// and options (so environments that are never drawn pay nothing).
fn draw<'py>(
    py: Python<'py>,
    slot: &Mutex<Option<Renderer>>,
    name: &str,
    options: &toml::Table,
    env: &dyn Env,
) -> PyResult<Frame<'py>> {
    let mut r = lock(slot);
    if r.is_none() {
        *r = Some(Renderer::new(name, options).py()?);
    }
    let canvas = r
        .as_mut()
        .map(|r| r.frame(env))
        .unwrap_or_else(|| Err(Error::Other("no renderer".into())))
        .py()?;
    Ok((
        canvas.height,
        canvas.width,
        PyBytes::new(py, &canvas.to_rgb()),
    ))
}

/// `(obs bytes, reward, terminated, truncated, info)` of one step.
type StepOut<'py> = (Bound<'py, PyBytes>, f64, bool, bool, Bound<'py, PyDict>);

/// One environment of the registry (`metarl._core.Env(name, options)`).
#[pyclass(module = "metarl._core", name = "Env")]
pub struct PyEnv {
    env: Mutex<Box<dyn Env>>,
    obs_dim: usize,
    /// Registry name and options, for the renderer.
    kind: String,
    options: toml::Table,
    renderer: Mutex<Option<Renderer>>,
}

impl PyEnv {
    /// Runs `f` on the environment (for the Meta-World extras in `metaworld.rs`).
    #[cfg_attr(not(feature = "mujoco"), allow(dead_code))]
    pub(crate) fn with_env<R>(&self, f: impl FnOnce(&dyn Env) -> R) -> R {
        f(lock(&self.env).as_ref())
    }
}

#[pymethods]
impl PyEnv {
    /// Builds `name` with `options` (the `[env]` keys of a config file).
    #[new]
    #[pyo3(signature = (name, options=None))]
    fn new(name: &str, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let opts = self::options(options)?;
        let env = registry::make(name, &opts).py()?;
        let obs_dim = env.observation_space().flat_dim();
        Ok(PyEnv {
            env: Mutex::new(env),
            obs_dim,
            kind: name.to_string(),
            options: opts,
            renderer: Mutex::new(None),
        })
    }

    /// Registry name.
    #[getter]
    fn name(&self) -> String {
        lock(&self.env).name().to_string()
    }

    /// The observation space as JSON (`{"kind": "box", "low": [...], "high": [...]}`).
    fn observation_space(&self) -> PyResult<String> {
        space_json(lock(&self.env).observation_space())
    }

    /// The action space as JSON.
    fn action_space(&self) -> PyResult<String> {
        space_json(lock(&self.env).action_space())
    }

    /// The environment's own episode limit, if it has one.
    fn max_episode_steps(&self) -> Option<usize> {
        lock(&self.env).max_episode_steps()
    }

    /// Starts an episode; returns the observation as float32 bytes.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyBytes>> {
        let mut obs = vec![0.0f32; self.obs_dim];
        lock(&self.env).reset(seed, &mut obs).py()?;
        Ok(PyBytes::new(py, &f32_bytes(&obs)))
    }

    /// One step: `(obs bytes, reward, terminated, truncated, info)`, with `info` holding
    /// `success`, `unstable` and the named reward terms (`reward_<term>`).
    fn step<'py>(&self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<StepOut<'py>> {
        let mut env = lock(&self.env);
        let a = action_from(env.action_space(), action)?;
        let mut obs = vec![0.0f32; self.obs_dim];
        let r = match &a {
            OwnedAction::Discrete(i) => env.step(ActionRef::Discrete(*i), &mut obs),
            OwnedAction::Continuous(v) => env.step(ActionRef::Continuous(v), &mut obs),
        };
        let info = r.py()?;
        let d = PyDict::new(py);
        d.set_item("success", info.success)?;
        d.set_item("unstable", info.unstable)?;
        for (k, v) in env.reward_terms() {
            d.set_item(format!("reward_{k}"), v)?;
        }
        Ok((
            PyBytes::new(py, &f32_bytes(&obs)),
            info.reward,
            info.terminated,
            info.truncated,
            d,
        ))
    }

    /// Switches the MDP to a task given as JSON (`{"kind": "goal", "position": [...]}`, ...).
    fn set_task(&self, task_json: &str) -> PyResult<()> {
        let task = parse_task(task_json)?;
        lock(&self.env).set_task(&task).py()
    }

    /// The task in force, as JSON.
    fn task(&self) -> PyResult<String> {
        serde_json::to_string(&lock(&self.env).task())
            .map_err(|e| PyValueError::new_err(format!("task JSON: {e}")))
    }

    /// The environment's mid-episode state as bytes (for copies and pickling).
    fn save_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let s = lock(&self.env).save_state().py()?;
        Ok(PyBytes::new(py, &s))
    }

    /// Restores a state from [`PyEnv::save_state`].
    fn load_state(&self, state: &[u8]) -> PyResult<()> {
        lock(&self.env).load_state(state).py()
    }

    /// A picture of the current state (metarl_draw::render): `(height, width, RGB bytes)`.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Frame<'py>> {
        let env = lock(&self.env);
        draw(py, &self.renderer, &self.kind, &self.options, env.as_ref())
    }
}

/// What one vectorised step returns, before it becomes Python objects.
struct VecOut {
    obs: Vec<u8>,
    rewards: Vec<u8>,
    terminated: Vec<u8>,
    truncated: Vec<u8>,
    success: Vec<u8>,
    has_final: Vec<u8>,
    final_obs: Vec<u8>,
}

fn flags(v: impl Iterator<Item = bool>) -> Vec<u8> {
    v.map(u8::from).collect()
}

/// N copies of a registry environment (`metarl._core.VecEnv(name, options, n, threads)`),
/// stepped together over Rust worker threads while the GIL is released. Copies whose
/// episode ends are reset in the same step; their last observation is in `final_obs`.
#[pyclass(module = "metarl._core", name = "VecEnv")]
pub struct PyVecEnv {
    env: Mutex<VecEnv>,
    num_envs: usize,
    action_space: Space,
    kind: String,
    options: toml::Table,
    renderer: Mutex<Option<Renderer>>,
}

#[pymethods]
impl PyVecEnv {
    /// `num_envs` copies of `name` with `options`, on `threads` worker threads.
    #[new]
    #[pyo3(signature = (name, num_envs, options=None, threads=1))]
    fn new(
        name: &str,
        num_envs: usize,
        options: Option<&Bound<'_, PyDict>>,
        threads: usize,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(crate::convert::to_py(Error::invalid(
                "num_envs",
                0,
                "at least 1",
            )));
        }
        if threads == 0 {
            return Err(crate::convert::to_py(Error::invalid(
                "threads",
                0,
                "at least 1",
            )));
        }
        let opts = self::options(options)?;
        // Build one copy first so a bad name or option fails with the registry's message.
        registry::make(name, &opts).py()?;
        let env = VecEnv::from_fn(num_envs, threads, |_| registry::make(name, &opts)).py()?;
        let action_space = env.action_space().clone();
        Ok(PyVecEnv {
            env: Mutex::new(env),
            num_envs,
            action_space,
            kind: name.to_string(),
            options: opts,
            renderer: Mutex::new(None),
        })
    }

    /// Number of copies.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// The observation space of one copy, as JSON.
    fn observation_space(&self) -> PyResult<String> {
        space_json(lock(&self.env).observation_space())
    }

    /// The action space of one copy, as JSON.
    fn action_space(&self) -> PyResult<String> {
        space_json(&self.action_space)
    }

    /// Resets every copy (copy `i` with `derive_seed(seed, [i])`); returns all observations.
    fn reset<'py>(&self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyBytes>> {
        let obs = py.detach(|| -> metarl_core::Result<Vec<u8>> {
            let mut env = lock(&self.env);
            env.reset(seed)?;
            Ok(f32_bytes(env.obs()))
        });
        Ok(PyBytes::new(py, &obs.py()?))
    }

    /// Resets copy `i` with `seeds[i]` exactly (`None`: continue its own stream), one seed
    /// per copy (Gymnasium's `reset(seed=[...])`); returns all observations.
    fn reset_each<'py>(
        &self,
        py: Python<'py>,
        seeds: Vec<Option<u64>>,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let obs = py.detach(|| -> metarl_core::Result<Vec<u8>> {
            let mut env = lock(&self.env);
            env.reset_each(&seeds)?;
            Ok(f32_bytes(env.obs()))
        });
        Ok(PyBytes::new(py, &obs.py()?))
    }

    /// Everything needed to continue the batch exactly where it is (every copy's saved state,
    /// observations, running episode totals), as JSON ([`VecEnv::snapshot`]); for pickling.
    fn snapshot(&self) -> PyResult<String> {
        let snap = lock(&self.env).snapshot().py()?;
        serde_json::to_string(&snap)
            .map_err(|e| PyValueError::new_err(format!("VecEnv snapshot JSON: {e}")))
    }

    /// Restores a [`PyVecEnv::snapshot`] into a batch built with the same name, options and
    /// number of copies; returns the observations it holds.
    fn restore<'py>(&self, py: Python<'py>, snapshot: &str) -> PyResult<Bound<'py, PyBytes>> {
        let snap: metarl_core::vec_env::VecEnvSnapshot = serde_json::from_str(snapshot)
            .map_err(|e| PyValueError::new_err(format!("not a metarl VecEnv snapshot: {e}")))?;
        let mut env = lock(&self.env);
        env.restore(&snap).py()?;
        Ok(PyBytes::new(py, &f32_bytes(env.obs())))
    }

    /// Switches copy `i` (or every copy, for `None`) to a task given as JSON.
    #[pyo3(signature = (task_json, index=None))]
    fn set_task(&self, task_json: &str, index: Option<usize>) -> PyResult<()> {
        let task = parse_task(task_json)?;
        let mut env = lock(&self.env);
        match index {
            Some(i) => env.set_task(i, &task).py(),
            None => env.set_tasks(&vec![task; self.num_envs]).py(),
        }
    }

    /// A picture of copy `index`'s current state: `(height, width, RGB bytes)`.
    fn render<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Frame<'py>> {
        let env = lock(&self.env);
        let copy = env.envs().get(index).ok_or_else(|| {
            crate::convert::to_py(Error::invalid(
                "index",
                index,
                format!("0..{} (the copies)", self.num_envs),
            ))
        })?;
        draw(py, &self.renderer, &self.kind, &self.options, copy.as_ref())
    }

    /// Steps every copy. `actions`: float32 bytes (`num_envs * act_dim`) for boxes, a list
    /// of indices for discrete spaces. Returns byte strings: observations (float32), rewards
    /// (float64), terminated, truncated, success and has-final flags (uint8), final
    /// observations (float32, valid where has-final is set).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
        Bound<'py, PyBytes>,
    )> {
        let owned = match &self.action_space {
            Space::Discrete { n } => {
                let v: Vec<i64> = actions.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "invalid action: expected {} integer indices in 0..{n}",
                        self.num_envs
                    ))
                })?;
                if let Some(bad) = v.iter().find(|&&i| i < 0) {
                    return Err(PyValueError::new_err(format!(
                        "invalid action: index {bad} out of range (allowed: 0..{n})"
                    )));
                }
                Owned::Discrete(v.into_iter().map(|i| i as usize).collect())
            }
            Space::Box { .. } => {
                let b = actions.cast::<PyBytes>().map_err(|_| {
                    PyTypeError::new_err(
                        "invalid action: expected float32 bytes from metarl's wrapper",
                    )
                })?;
                Owned::Continuous(f32_from(b.as_bytes(), "actions")?)
            }
        };
        let out = py.detach(|| -> metarl_core::Result<VecOut> {
            let mut env = lock(&self.env);
            match &owned {
                Owned::Discrete(v) => env.step(Actions::Discrete(v))?,
                Owned::Continuous(v) => env.step(Actions::Continuous(v))?,
            }
            let n = env.num_envs();
            let mut final_obs = Vec::with_capacity(env.obs().len() * 4);
            for i in 0..n {
                match env.final_obs(i) {
                    Some(f) => final_obs.extend(f32_bytes(f)),
                    None => final_obs.extend(f32_bytes(env.obs_of(i))),
                }
            }
            Ok(VecOut {
                obs: f32_bytes(env.obs()),
                rewards: f64_bytes(env.rewards()),
                terminated: flags(env.terminated().iter().copied()),
                truncated: flags(env.truncated().iter().copied()),
                success: flags(env.successes().iter().copied()),
                has_final: flags(env.has_final_obs().iter().copied()),
                final_obs,
            })
        });
        let o = out.py()?;
        Ok((
            PyBytes::new(py, &o.obs),
            PyBytes::new(py, &o.rewards),
            PyBytes::new(py, &o.terminated),
            PyBytes::new(py, &o.truncated),
            PyBytes::new(py, &o.success),
            PyBytes::new(py, &o.has_final),
            PyBytes::new(py, &o.final_obs),
        ))
    }
}

/// Owned batch actions.
enum Owned {
    Discrete(Vec<usize>),
    Continuous(Vec<f32>),
}

/// A task from the JSON the Python layer sends, with an error that says which task kinds exist
/// instead of a JSON parser's position ("expected value at line 1 column 34").
fn parse_task(task_json: &str) -> PyResult<Task> {
    serde_json::from_str(task_json).map_err(|e| {
        let why = e.to_string();
        let why = why.rsplit_once(" at line ").map_or(why.as_str(), |(w, _)| w);
        PyValueError::new_err(format!(
            "invalid value for `task`: {} ({why}; allowed: {{\"kind\": \"goal\", \"position\": [...]}}, \
             {{\"kind\": \"leg-scale\", \"scales\": [...]}}, {{\"kind\": \"velocity\", \"target\": v}}, \
             {{\"kind\": \"direction\", \"value\": v}} or {{\"kind\": \"default\"}}, with finite numbers)",
            metarl_core::error::clip(task_json.to_string())
        ))
    })
}
