//! Range checks for configuration values, producing errors that name the key, the value and
//! what is allowed. Every config struct implements [`Validate`] and is checked before any work
//! starts.

use crate::{Error, Result};

/// A configuration that can check its own values.
pub trait Validate {
    /// Returns the first invalid value found, if any.
    fn validate(&self) -> Result<()>;
}

/// `lo <= v <= hi`, finite.
pub fn in_closed(key: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            v,
            format!("{lo} <= {key_short} <= {hi}", key_short = short(key)),
        ))
    }
}

/// `v > 0`, finite.
pub fn positive(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(key, v, "a finite number > 0"))
    }
}

/// `v >= 0`, finite.
pub fn non_negative(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(key, v, "a finite number >= 0"))
    }
}

/// Any finite number.
pub fn finite(key: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(key, v, "a finite number"))
    }
}

/// An integer of at least `min`.
pub fn at_least(key: &str, v: u64, min: u64) -> Result<()> {
    if v >= min {
        Ok(())
    } else {
        Err(Error::invalid(key, v, format!("an integer >= {min}")))
    }
}

/// One of a fixed list of names.
pub fn one_of(key: &str, v: &str, allowed: &[&str]) -> Result<()> {
    if allowed.contains(&v) {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            format!("\"{v}\""),
            format!("one of {}", allowed.join(", ")),
        ))
    }
}

/// A list without repeats; `what` names its items in the plural ("methods").
pub fn distinct<T: Ord + std::fmt::Debug>(key: &str, items: &[T], what: &str) -> Result<()> {
    let mut sorted: Vec<&T> = items.iter().collect();
    sorted.sort_unstable();
    sorted.dedup();
    if sorted.len() == items.len() {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            format!("{items:?}"),
            format!("distinct {what}"),
        ))
    }
}

/// A study's seeds: at least one, none repeated (a repeat would count one run twice in the
/// spread over seeds).
pub fn seeds(key: &str, seeds: &[u64]) -> Result<()> {
    if seeds.is_empty() {
        return Err(Error::invalid(key, "(none)", "at least one seed"));
    }
    distinct(key, seeds, "seeds")
}

fn short(key: &str) -> &str {
    key.rsplit('.').next().unwrap_or(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_key_value_and_range() {
        let e = in_closed("env.gamma", 1.5, 0.0, 1.0)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "invalid value for `env.gamma`: 1.5 (allowed: 0 <= gamma <= 1)"
        );
        assert!(
            positive("lr", -0.1)
                .unwrap_err()
                .to_string()
                .contains("-0.1")
        );
        assert!(
            at_least("episodes", 0, 1)
                .unwrap_err()
                .to_string()
                .contains(">= 1")
        );
        assert!(in_closed("x", f64::NAN, 0.0, 1.0).is_err());
    }

    #[test]
    fn seeds_must_be_given_and_distinct() {
        assert!(seeds("--seeds", &[3, 1, 2]).is_ok());
        assert_eq!(
            seeds("--seeds", &[]).unwrap_err().to_string(),
            "invalid value for `--seeds`: (none) (allowed: at least one seed)"
        );
        assert_eq!(
            seeds("--seed", &[1, 2, 1]).unwrap_err().to_string(),
            "invalid value for `--seed`: [1, 2, 1] (allowed: distinct seeds)"
        );
        assert!(distinct("methods", &["mql", "mtppo"], "methods").is_ok());
        assert!(distinct("methods", &["mql", "mql"], "methods").is_err());
    }
}
