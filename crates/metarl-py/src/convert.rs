//! Python values to TOML values (configs and env options), and metarl errors to Python
//! exceptions.

use metarl_core::Error;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// A metarl error as the Python exception a user can act on: what the CLI reports with exit
/// code 2 (bad values, unknown keys, invalid actions, unreadable files) is a `ValueError`,
/// failures while working are `RuntimeError`s. The message is the CLI's.
pub fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    if e.exit_code() == 2 {
        PyValueError::new_err(msg)
    } else {
        PyRuntimeError::new_err(msg)
    }
}

/// `Result` with the error turned into a Python exception.
pub trait PyRes<T> {
    /// Converts the error with [`to_py`].
    fn py(self) -> PyResult<T>;
}

impl<T> PyRes<T> for metarl_core::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

fn type_error(key: &str, obj: &Bound<'_, PyAny>) -> PyErr {
    let ty = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    PyTypeError::new_err(format!(
        "invalid type for `{key}`: {ty} (allowed: bool, int, float, str, and lists or dicts of \
         them)"
    ))
}

/// Converts a Python value to TOML; `key` names it in errors. `None` is `Ok(None)` (the key
/// is left unset). numpy scalars and arrays go through `.item()` / `.tolist()`.
pub fn to_toml(key: &str, obj: &Bound<'_, PyAny>) -> PyResult<Option<toml::Value>> {
    if obj.is_none() {
        return Ok(None);
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(Some(toml::Value::Boolean(obj.extract::<bool>()?)));
    }
    if obj.is_instance_of::<PyInt>() {
        let v: i64 = obj.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "invalid value for `{key}`: {obj} (allowed: an integer that fits in 64 bits)"
            ))
        })?;
        return Ok(Some(toml::Value::Integer(v)));
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(Some(toml::Value::Float(obj.extract::<f64>()?)));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(Some(toml::Value::String(obj.extract::<String>()?)));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(Some(toml::Value::Table(dict_to_table(key, d)?)));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            let item = item?;
            match to_toml(&format!("{key}[{i}]"), &item)? {
                Some(v) => out.push(v),
                None => return Err(type_error(&format!("{key}[{i}]"), &item)),
            }
        }
        return Ok(Some(toml::Value::Array(out)));
    }
    // numpy values without importing numpy: scalars have `item`, arrays `tolist`.
    let module = obj
        .get_type()
        .module()
        .map(|m| m.to_string())
        .unwrap_or_default();
    if module == "numpy" {
        let plain = if obj.hasattr("tolist")? && obj.hasattr("ndim")? {
            obj.call_method0("tolist")?
        } else {
            obj.call_method0("item")?
        };
        if plain
            .get_type()
            .module()
            .map(|m| m.to_string())
            .unwrap_or_default()
            != "numpy"
        {
            return to_toml(key, &plain);
        }
    }
    Err(type_error(key, obj))
}

/// Converts a dict with string keys to a TOML table (`prefix` names nested keys in errors).
pub fn dict_to_table(prefix: &str, d: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let Ok(k) = k.extract::<String>() else {
            return Err(PyTypeError::new_err(format!(
                "invalid key in `{}`: {k} (keys must be strings)",
                if prefix.is_empty() { "config" } else { prefix }
            )));
        };
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if let Some(v) = to_toml(&key, &v)? {
            t.insert(k, v);
        }
    }
    Ok(t)
}

/// Options for an environment from an optional dict.
pub fn options(d: Option<&Bound<'_, PyDict>>) -> PyResult<toml::Table> {
    match d {
        None => Ok(toml::Table::new()),
        Some(d) => dict_to_table("env", d).map(|mut t| {
            // The options are the `[env]` section without its name; names in errors stay
            // `env.<key>` as on the CLI, so strip the prefix added for nested tables only.
            t.remove("name");
            t
        }),
    }
}

/// Little-endian bytes of `f32`s.
pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Little-endian bytes of `f64`s.
pub fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// `f32`s from little-endian bytes; `what` names the value in errors.
pub fn f32_from(b: &[u8], what: &str) -> PyResult<Vec<f32>> {
    if !b.len().is_multiple_of(4) {
        return Err(PyValueError::new_err(format!(
            "{what}: {} bytes is not a whole number of float32 values",
            b.len()
        )));
    }
    Ok(b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}
