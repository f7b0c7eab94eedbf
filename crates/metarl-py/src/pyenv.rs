//! A Gymnasium environment written in Python as a [`metarl_core::Env`]: the learner calls
//! back into Python (taking the GIL) for every `reset` and `step`.
//!
//! Spaces are Box (any shape, flattened; float observations) and Discrete (actions, with
//! Gymnasium's `start` offset); anything else is refused up front with the space named. An
//! exception raised inside the environment is kept in an [`ErrorSlot`] and re-raised to the
//! caller of `learn` as itself, not as a metarl error. The environment's mid-episode state is
//! `pickle.dumps(env)`, so runs on environments that pickle resume exactly; one that does not
//! pickle still trains and checkpoints its learner, and only resuming it is refused.

use metarl_core::{ActionRef, Env, Error, Result, Space, StepInfo};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::sync::{Arc, Mutex};

/// Where a Python exception raised during a Rust run waits until the run returns.
pub type ErrorSlot = Arc<Mutex<Option<PyErr>>>;

/// Keeps `e` (the first one wins: later errors are consequences) and returns the metarl error
/// that stops the run.
pub fn park(slot: &ErrorSlot, what: &str, e: PyErr) -> Error {
    let msg = format!("{what} raised {e}");
    let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
    if s.is_none() {
        *s = Some(e);
    }
    Error::Other(msg)
}

/// The exception parked in `slot`, if any.
pub fn take(slot: &ErrorSlot) -> Option<PyErr> {
    slot.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// Tag of a saved state: the pickled environment, or the reason it could not be pickled.
const PICKLED: u8 = 1;
const UNPICKLABLE: u8 = 0;

/// A Python `gymnasium.Env` stepped from Rust.
pub struct PythonEnv {
    env: Py<PyAny>,
    name: String,
    observation_space: Space,
    action_space: Space,
    /// Shape and dtype of Box actions, as the environment expects them.
    action_shape: Vec<usize>,
    action_dtype: Option<Py<PyAny>>,
    /// Gymnasium's `Discrete(n, start)`: index `i` is the action `start + i`.
    discrete_start: i64,
    max_episode_steps: Option<usize>,
    errors: ErrorSlot,
}

/// A Gymnasium space read for metarl: the space, and what Box actions must be turned back
/// into (shape, dtype) or Discrete actions offset by (`start`).
struct PySpace {
    space: Space,
    shape: Vec<usize>,
    dtype: Option<Py<PyAny>>,
    start: i64,
}

/// A Gymnasium space as a metarl space.
fn space_of(space: &Bound<'_, PyAny>, what: &str) -> PyResult<PySpace> {
    let py = space.py();
    let spaces = py.import("gymnasium.spaces")?;
    if space.is_instance(&spaces.getattr("Box")?)? {
        let flat = |attr: &str| -> PyResult<Vec<f32>> {
            space
                .getattr(attr)?
                .call_method1("astype", ("float32",))?
                .call_method0("ravel")?
                .call_method0("tolist")?
                .extract()
        };
        let shape: Vec<usize> = space.getattr("shape")?.extract()?;
        let dtype = space.getattr("dtype")?.unbind();
        let s = Space::Box {
            low: flat("low")?,
            high: flat("high")?,
        };
        return Ok(PySpace {
            space: s,
            shape,
            dtype: Some(dtype),
            start: 0,
        });
    }
    if what == "action_space" && space.is_instance(&spaces.getattr("Discrete")?)? {
        let n: usize = space.getattr("n")?.call_method0("__int__")?.extract()?;
        let start: i64 = space.getattr("start")?.call_method0("__int__")?.extract()?;
        return Ok(PySpace {
            space: Space::Discrete { n },
            shape: Vec::new(),
            dtype: None,
            start,
        });
    }
    let allowed = if what == "action_space" {
        "Box or Discrete"
    } else {
        "Box (metarl's learners read flat float observations)"
    };
    Err(PyTypeError::new_err(format!(
        "the environment's {what} is {} (allowed: {allowed})",
        space.repr()?
    )))
}

impl PythonEnv {
    /// Wraps `env`, reading its spaces and its episode limit (`env.spec.max_episode_steps`);
    /// `name` labels it in errors. Unsupported spaces are a `TypeError` naming them.
    pub fn new(env: &Bound<'_, PyAny>, name: String, errors: ErrorSlot) -> PyResult<Self> {
        let observations = space_of(&env.getattr("observation_space")?, "observation_space")?;
        let actions = space_of(&env.getattr("action_space")?, "action_space")?;
        let spec = env.getattr("spec")?;
        let max_episode_steps = if spec.is_none() {
            None
        } else {
            spec.getattr("max_episode_steps")?.extract()?
        };
        Ok(PythonEnv {
            env: env.clone().unbind(),
            name,
            observation_space: observations.space,
            action_space: actions.space,
            action_shape: actions.shape,
            action_dtype: actions.dtype,
            discrete_start: actions.start,
            max_episode_steps,
            errors,
        })
    }

    /// This process and the Python object's address: what an unpicklable environment's
    /// saved state records, so only the same live object continues from it.
    fn identity(&self) -> [u8; 12] {
        let mut out = [0u8; 12];
        out[..4].copy_from_slice(&std::process::id().to_le_bytes());
        out[4..].copy_from_slice(&(self.env.as_ptr() as usize as u64).to_le_bytes());
        out
    }

    /// Copies a Python observation into `obs` (flattened float32), checking its size.
    fn write_obs(&self, o: &Bound<'_, PyAny>, obs: &mut [f32]) -> PyResult<()> {
        let np = o.py().import("numpy")?;
        let arr = np
            .call_method1("asarray", (o, "<f4"))?
            .call_method0("ravel")?;
        let bytes = arr.call_method0("tobytes")?;
        let b = bytes.cast::<PyBytes>()?.as_bytes();
        if b.len() != obs.len() * 4 {
            return Err(PyTypeError::new_err(format!(
                "environment `{}` returned an observation of {} values; its observation_space \
                 has {}",
                self.name,
                b.len() / 4,
                obs.len()
            )));
        }
        for (x, c) in obs.iter_mut().zip(b.chunks_exact(4)) {
            *x = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }

    /// The action as the Python environment takes it.
    fn py_action<'py>(&self, py: Python<'py>, a: ActionRef<'_>) -> PyResult<Bound<'py, PyAny>> {
        match a {
            ActionRef::Discrete(i) => Ok((self.discrete_start + i as i64)
                .into_pyobject(py)?
                .into_any()),
            ActionRef::Continuous(v) => {
                let np = py.import("numpy")?;
                let arr = np.call_method1("array", (v.to_vec(), "float32"))?;
                let arr = arr.call_method1("reshape", (self.action_shape.clone(),))?;
                match &self.action_dtype {
                    Some(d) => arr.call_method1("astype", (d.bind(py),)),
                    None => Ok(arr),
                }
            }
        }
    }

    fn step_py(&self, py: Python<'_>, a: ActionRef<'_>, obs: &mut [f32]) -> PyResult<StepInfo> {
        let out = self
            .env
            .bind(py)
            .call_method1("step", (self.py_action(py, a)?,))?;
        let (o, reward, terminated, truncated, info): (
            Bound<'_, PyAny>,
            f64,
            bool,
            bool,
            Bound<'_, PyAny>,
        ) = out.extract()?;
        self.write_obs(&o, obs)?;
        let success = match info.cast::<PyDict>() {
            Ok(d) => match d.get_item("is_success")? {
                Some(v) => v.is_truthy()?,
                None => false,
            },
            Err(_) => false,
        };
        Ok(StepInfo {
            reward,
            terminated,
            truncated,
            success,
            unstable: false,
        })
    }
}

impl Env for PythonEnv {
    fn name(&self) -> &str {
        &self.name
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn max_episode_steps(&self) -> Option<usize> {
        self.max_episode_steps
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        Python::attach(|py| -> PyResult<()> {
            let kw = PyDict::new(py);
            kw.set_item("seed", seed)?;
            let out = self.env.bind(py).call_method("reset", (), Some(&kw))?;
            let (o, _info): (Bound<'_, PyAny>, Bound<'_, PyAny>) = out.extract()?;
            self.write_obs(&o, obs)
        })
        .map_err(|e| {
            park(
                &self.errors,
                &format!("environment `{}`: reset", self.name),
                e,
            )
        })
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        metarl_core::env::check_action(&self.action_space, action)?;
        Python::attach(|py| self.step_py(py, action, obs)).map_err(|e| {
            park(
                &self.errors,
                &format!("environment `{}`: step", self.name),
                e,
            )
        })
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        Ok(Python::attach(|py| {
            let pickled = py
                .import("pickle")
                .and_then(|m| m.call_method1("dumps", (self.env.bind(py),)))
                .and_then(|b| Ok(b.cast::<PyBytes>()?.as_bytes().to_vec()));
            match pickled {
                Ok(b) => [vec![PICKLED], b].concat(),
                Err(e) => [
                    vec![UNPICKLABLE],
                    self.identity().to_vec(),
                    e.to_string().into_bytes(),
                ]
                .concat(),
            }
        }))
    }

    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        match state.split_first() {
            Some((&PICKLED, bytes)) => Python::attach(|py| -> PyResult<()> {
                let env = py
                    .import("pickle")?
                    .call_method1("loads", (PyBytes::new(py, bytes),))?;
                self.env = env.unbind();
                Ok(())
            })
            .map_err(|e| {
                park(
                    &self.errors,
                    &format!("environment `{}`: unpickling", self.name),
                    e,
                )
            }),
            // Not picklable: the very object that was checkpointed, still alive in this
            // process, is where the checkpoint left it (a model's `learn` called again).
            Some((&UNPICKLABLE, rest)) if rest.starts_with(&self.identity()) => Ok(()),
            Some((&UNPICKLABLE, rest)) => Err(Error::Usage(format!(
                "environment `{}` could not be pickled when the checkpoint was written ({}), so \
                 only the same object in the same process can continue the run",
                self.name,
                String::from_utf8_lossy(rest.get(12..).unwrap_or_default())
            ))),
            _ => Err(Error::Usage(format!(
                "environment `{}`: the checkpoint holds no Python environment state",
                self.name
            ))),
        }
    }
}
