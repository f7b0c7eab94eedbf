//! Layered configuration.
//!
//! A config is a serde struct with defaults. Layers are applied on top in order (a TOML file,
//! then `--set key=value` overrides, then named flags); every key of every layer must exist in
//! the defaults and have a compatible type, and the result must pass [`Validate`], all before
//! any work starts. Errors name the dotted key, the value and what is allowed.

use metarl_core::validate::Validate;
use metarl_core::{Error, Result};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::Path;
use toml::{Table, Value};

/// One source of settings, with a label for error messages.
#[derive(Clone, Debug, Default)]
pub struct Layer {
    /// Where the settings came from (`configs/x.toml`, `--set`, `flags`).
    pub source: String,
    /// The settings, nested as in TOML.
    pub table: Table,
}

impl Layer {
    /// An empty layer.
    pub fn new(source: impl Into<String>) -> Self {
        Layer {
            source: source.into(),
            table: Table::new(),
        }
    }

    /// Loads a TOML file as a layer.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text =
            metarl_core::io::read_input_text(path, "config", metarl_core::limits::MAX_INPUT_BYTES)?;
        let table: Table = text.parse().map_err(|e: toml::de::Error| Error::Parse {
            path: path.to_path_buf(),
            what: format!("not valid TOML: {}", e.message()),
        })?;
        Ok(Layer {
            source: path.display().to_string(),
            table,
        })
    }

    /// Sets a dotted key to a value.
    pub fn set(&mut self, key: &str, value: Value) -> Result<()> {
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(Error::Usage(format!(
                "malformed key `{key}`: expected names joined by dots"
            )));
        }
        let mut t = &mut self.table;
        for p in &parts[..parts.len() - 1] {
            let entry = t
                .entry(p.to_string())
                .or_insert_with(|| Value::Table(Table::new()));
            t = match entry {
                Value::Table(inner) => inner,
                _ => return Err(Error::Usage(format!("`{key}`: `{p}` is not a table"))),
            };
        }
        t.insert(parts[parts.len() - 1].to_string(), value);
        Ok(())
    }

    /// Applies one `key=value` expression: the value is read as a TOML literal (number,
    /// boolean, quoted string, array) and, failing that, as a bare string.
    pub fn set_expr(&mut self, expr: &str) -> Result<()> {
        let (k, v) = expr.split_once('=').ok_or_else(|| {
            Error::Usage(format!(
                "`--set {expr}`: expected key=value, e.g. --set env.gamma=0.5"
            ))
        })?;
        self.set(k.trim(), parse_value(v.trim()))
    }

    /// Looks up a dotted key.
    pub fn get(&self, key: &str) -> Option<&Value> {
        let mut cur: Option<&Value> = None;
        let mut t = &self.table;
        for p in key.split('.') {
            let v = t.get(p)?;
            cur = Some(v);
            if let Value::Table(inner) = v {
                t = inner;
            }
        }
        cur
    }
}

/// Reads a value as TOML, falling back to a string (so `--set algo=sarsa` works unquoted).
pub fn parse_value(text: &str) -> Value {
    let doc = format!("v = {text}");
    match doc.parse::<Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(Value::String(text.to_string())),
        Err(_) => Value::String(text.to_string()),
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a number",
        Value::Boolean(_) => "true or false",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

fn show(v: &Value) -> String {
    match v {
        Value::Table(_) => "a table".into(),
        // As a user writes it (`1e30`), not as thirty-one digits.
        Value::Float(f) if f.abs() >= 1e16 => format!("{f:e}"),
        other => other.to_string(),
    }
}

/// Whether a key the defaults do not show is an optional field the config type takes (`Ok(true)`),
/// an unknown key (`Ok(false)`), or a known one whose value does not fit (`Err`).
type TakesKey<'a> = dyn Fn(&str, &Value) -> Result<bool> + 'a;

fn merge(
    base: &mut Table,
    over: &Table,
    prefix: &str,
    source: &str,
    takes: &TakesKey,
) -> Result<()> {
    for (k, v) in over {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let Some(slot) = base.get_mut(k) else {
            // An `Option` value that is `None` in the defaults serialises to nothing, so it is
            // missing here without being unknown: ask the type. Missing tables stay unknown:
            // an absent section (another algorithm's, say) is not filled in by a stray key.
            if !v.is_table() && takes(&key, v)? {
                base.insert(k.clone(), v.clone());
                continue;
            }
            let mut known: Vec<&str> = base.keys().map(|s| s.as_str()).collect();
            known.sort_unstable();
            return Err(Error::UnknownKey {
                key: format!("{key} (in {source})"),
                known: known.join(", "),
            });
        };
        match (&mut *slot, v) {
            (Value::Table(b), Value::Table(o)) => merge(b, o, &key, source, takes)?,
            (Value::Float(_), Value::Integer(i)) => *slot = Value::Float(*i as f64),
            (Value::Integer(_), Value::Integer(_))
            | (Value::Float(_), Value::Float(_))
            | (Value::String(_), Value::String(_))
            | (Value::Boolean(_), Value::Boolean(_))
            | (Value::Array(_), Value::Array(_)) => *slot = v.clone(),
            // `1e6` for an integer key is a million; `1e30` or `1.5` is refused, never
            // saturated or rounded (an `as` cast would turn 1e30 into i64::MAX silently).
            (Value::Integer(_), Value::Float(f)) => match whole_i64(*f) {
                Some(i) => *slot = Value::Integer(i),
                None => {
                    return Err(Error::invalid(
                        format!("{key} (in {source})"),
                        show(v),
                        if f.is_finite() && f.fract() == 0.0 {
                            "an integer from -2^63 to 2^63 - 1"
                        } else {
                            "an integer"
                        },
                    ));
                }
            },
            (b, o) => {
                return Err(Error::invalid(
                    format!("{key} (in {source})"),
                    show(o),
                    kind(b).to_string(),
                ));
            }
        }
    }
    Ok(())
}

/// `f` as an `i64` when it is a whole number inside `i64`'s range (2^63 itself is not).
fn whole_i64(f: f64) -> Option<i64> {
    const LIMIT: f64 = 9_223_372_036_854_775_808.0; // 2^63, exactly representable
    (f.is_finite() && f.fract() == 0.0 && (-LIMIT..LIMIT).contains(&f)).then_some(f as i64)
}

fn leaves(t: &Table, prefix: &str, out: &mut Vec<(String, Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Table(inner) => leaves(inner, &key, out),
            other => out.push((key, other.clone())),
        }
    }
}

/// The defaults of a config as a TOML table.
pub fn to_table<T: Serialize>(value: &T) -> Result<Table> {
    match Value::try_from(value) {
        Ok(Value::Table(t)) => Ok(t),
        Ok(_) => Err(Error::Other("a config must serialise to a table".into())),
        Err(e) => Err(Error::Other(format!(
            "config does not serialise to TOML: {e}"
        ))),
    }
}

/// Applies `layers` over `defaults`, checks keys and types, deserialises and validates.
pub fn resolve<T>(defaults: &T, layers: &[Layer]) -> Result<T>
where
    T: Serialize + DeserializeOwned + Validate,
{
    let base = to_table(defaults)?;
    // Probes a key absent from the defaults on its own: the type takes it if it deserialises
    // and serialises back (a field that ignored it would drop it).
    let takes = |key: &str, v: &Value| -> Result<bool> {
        let mut probe = Layer {
            source: "probe".into(),
            table: base.clone(),
        };
        probe.set(key, v.clone())?;
        match Value::Table(probe.table).try_into::<T>() {
            Ok(t) => {
                let back = Layer {
                    source: "probe".into(),
                    table: to_table(&t)?,
                };
                Ok(back.get(key).is_some())
            }
            Err(e) if e.to_string().contains("unknown field") => Ok(false),
            Err(e) => Err(Error::invalid(key, show(v), clean(&e.to_string()))),
        }
    };
    let mut merged = base.clone();
    for layer in layers {
        merge(&mut merged, &layer.table, "", &layer.source, &takes)?;
    }
    let value: T = match Value::Table(merged.clone()).try_into() {
        Ok(v) => v,
        Err(e) => {
            // Find the user-set key whose value does not deserialise (an unknown enum variant,
            // say), so the message can name it.
            let mut user = Vec::new();
            for layer in layers {
                leaves(&layer.table, "", &mut user);
            }
            for (key, v) in user.iter().rev() {
                let mut probe = base.clone();
                let mut single = Layer::new("probe");
                single.set(key, v.clone())?;
                merge(&mut probe, &single.table, "", "probe", &takes)?;
                if let Err(e1) = Value::Table(probe).try_into::<T>() {
                    return Err(Error::invalid(key.clone(), show(v), clean(&e1.to_string())));
                }
            }
            return Err(Error::Usage(format!(
                "invalid configuration: {}",
                clean(&e.to_string())
            )));
        }
    };
    value.validate()?;
    Ok(value)
}

/// The first line of a deserialiser's message, with serde's Rust type names ("expected
/// usize") said as a user would read them ("an integer >= 0").
fn clean(msg: &str) -> String {
    let line = msg.lines().next().unwrap_or(msg).trim();
    let Some((_, expected)) = line.rsplit_once("expected ") else {
        return line.to_string();
    };
    match expected.trim() {
        "usize" | "u64" => "an integer >= 0".to_string(),
        "u32" => format!("an integer from 0 to {}", u32::MAX),
        "u16" => format!("an integer from 0 to {}", u16::MAX),
        "u8" => format!("an integer from 0 to {}", u8::MAX),
        "i32" => format!("an integer from {} to {}", i32::MIN, i32::MAX),
        _ => line.to_string(),
    }
}

/// Serialises a config as TOML (for the run folder's `config.toml`).
pub fn to_toml_string<T: Serialize>(value: &T) -> Result<String> {
    toml::to_string_pretty(value)
        .map_err(|e| Error::Other(format!("cannot write config as TOML: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use metarl_core::validate;
    use serde::Deserialize;

    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields, rename_all = "snake_case")]
    struct Inner {
        gamma: f64,
        mode: Mode,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clip: Option<f64>,
    }
    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    #[serde(rename_all = "kebab-case")]
    enum Mode {
        Fast,
        Slow,
    }
    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        episodes: u64,
        name: String,
        env: Inner,
    }
    impl Validate for Cfg {
        fn validate(&self) -> Result<()> {
            validate::in_closed("env.gamma", self.env.gamma, 0.0, 1.0)?;
            validate::at_least("episodes", self.episodes, 1)
        }
    }
    fn defaults() -> Cfg {
        Cfg {
            episodes: 10,
            name: "x".into(),
            env: Inner {
                gamma: 0.9,
                mode: Mode::Fast,
                clip: None,
            },
        }
    }
    fn with(exprs: &[&str]) -> Result<Cfg> {
        let mut l = Layer::new("--set");
        for e in exprs {
            l.set_expr(e)?;
        }
        resolve(&defaults(), &[l])
    }

    #[test]
    fn overrides_apply_in_order_with_integer_to_float() {
        let c = with(&["env.gamma=1", "name=hello", "env.mode=slow", "episodes=3"]).unwrap();
        assert_eq!(
            c,
            Cfg {
                episodes: 3,
                name: "hello".into(),
                env: Inner {
                    gamma: 1.0,
                    mode: Mode::Slow,
                    clip: None,
                }
            }
        );
    }

    #[test]
    fn an_optional_key_unset_in_the_defaults_can_be_set() {
        // `clip` is `None` in the defaults, so their table has no `env.clip` key.
        assert!(to_table(&defaults()).unwrap()["env"].get("clip").is_none());
        assert_eq!(with(&["env.clip=0.25"]).unwrap().env.clip, Some(0.25));
        assert_eq!(with(&["env.clip=2"]).unwrap().env.clip, Some(2.0));
        let e = with(&["env.clip=wide"]).unwrap_err().to_string();
        assert!(e.contains("`env.clip`") && e.contains("wide"), "{e}");
        let e = with(&["env.clap=1"]).unwrap_err().to_string();
        assert!(e.contains("unknown key `env.clap (in --set)`"), "{e}");
    }

    #[test]
    fn errors_name_key_value_and_allowed() {
        let e = with(&["env.gama=0.5"]).unwrap_err().to_string();
        assert!(
            e.contains("unknown key `env.gama (in --set)`") && e.contains("gamma, mode"),
            "{e}"
        );
        let e = with(&["env.gamma=1.5"]).unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid value for `env.gamma`: 1.5 (allowed: 0 <= gamma <= 1)"
        );
        let e = with(&["episodes=0"]).unwrap_err();
        assert!(e.to_string().contains("`episodes`: 0"), "{e}");
        assert_eq!(e.exit_code(), 2);
        let e = with(&["episodes=many"]).unwrap_err().to_string();
        assert!(
            e.contains("episodes (in --set)") && e.contains("\"many\"") && e.contains("an integer"),
            "{e}"
        );
        let e = with(&["env.mode=medium"]).unwrap_err().to_string();
        assert!(
            e.contains("`env.mode`") && e.contains("medium") && e.contains("fast"),
            "{e}"
        );
        // Out of an unsigned field's range: said as a range, not as serde's type name.
        let e = with(&["episodes=-1"]).unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid value for `episodes`: -1 (allowed: an integer >= 0)"
        );
        assert!(with(&["novalue"]).is_err());
    }

    #[test]
    fn a_float_for_an_integer_key_must_be_a_whole_number_in_range() {
        assert_eq!(with(&["episodes=1e6"]).unwrap().episodes, 1_000_000);
        assert_eq!(with(&["episodes=3.0"]).unwrap().episodes, 3);
        // Once saturated to i64::MAX (a run that never ends); now refused like 2**70 is.
        for (expr, value, allowed) in [
            ("episodes=1e30", "1e30", "an integer from"),
            ("episodes=9.3e18", "9.3e18", "an integer from"),
            ("episodes=1.5", "1.5", "an integer"),
            ("episodes=nan", "nan", "an integer"),
            ("episodes=inf", "inf", "an integer"),
        ] {
            let e = with(&[expr]).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains("episodes (in --set)") && msg.contains(value) && msg.contains(allowed),
                "{expr}: {msg}"
            );
            assert_eq!(e.exit_code(), 2, "{expr}");
        }
        // The same in a TOML layer.
        let table: Table = "episodes = 1e30".parse().unwrap();
        let layer = Layer {
            source: "cfg.toml".into(),
            table,
        };
        let msg = resolve(&defaults(), &[layer]).unwrap_err().to_string();
        assert!(msg.contains("episodes (in cfg.toml)"), "{msg}");
    }
}
