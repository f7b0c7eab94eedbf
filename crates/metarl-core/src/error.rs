//! The one error type of metarl. Every variant names what was wrong, the offending value and,
//! where there is one, what would have been accepted.

use std::path::PathBuf;

/// Result alias used throughout metarl.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in metarl, grouped by who has to act on it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is out of range or of the wrong type.
    #[error("invalid value for `{key}`: {value} (allowed: {allowed})")]
    InvalidValue {
        /// Dotted key path, e.g. `env.gamma`.
        key: String,
        /// The offending value as the user wrote it.
        value: String,
        /// What would be accepted.
        allowed: String,
    },
    /// A configuration key that no option has.
    #[error("unknown key `{key}` (known keys here: {known})")]
    UnknownKey {
        /// Dotted key path as written.
        key: String,
        /// Comma-separated list of keys accepted at that level.
        known: String,
    },
    /// Malformed user input: a config file, a map file, a command-line argument.
    #[error("{0}")]
    Usage(String),
    /// A file could not be parsed; `what` says which format was expected.
    #[error("{path}: {what}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What was wrong, with line numbers where there are any.
        what: String,
    },
    /// An action handed to an environment does not belong to its action space.
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// A NaN or infinity appeared where training cannot continue.
    #[error("non-finite {quantity} at step {step}: training stopped (last good checkpoint kept)")]
    NonFinite {
        /// Which quantity, e.g. `policy loss` or `observation[3]`.
        quantity: String,
        /// The global step at which it appeared.
        step: u64,
    },
    /// A file on disk does not hold what it claims to (bad checksum, wrong shapes, truncated).
    #[error("{path}: {what}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// An operating-system error on a named path.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Anything else, with a message that says what happened.
    #[error("{0}")]
    Other(String),
}

impl Error {
    /// The process exit code for this error: 2 for usage errors (bad flags, configs, maps,
    /// actions), 1 for failures while working.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::InvalidValue { .. }
            | Error::UnknownKey { .. }
            | Error::Usage(_)
            | Error::Parse { .. }
            | Error::InvalidAction(_) => 2,
            _ => 1,
        }
    }

    /// Shorthand for [`Error::InvalidValue`].
    pub fn invalid(
        key: impl Into<String>,
        value: impl ToString,
        allowed: impl Into<String>,
    ) -> Self {
        Error::InvalidValue {
            key: key.into(),
            value: clip(value.to_string()),
            allowed: allowed.into(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// The most characters of a user's input an error message repeats.
pub const ECHO_LIMIT: usize = 200;

/// `text` cut to [`ECHO_LIMIT`] characters, saying how long it was: an error about a
/// ten-million-element action must not itself be 50 MB.
pub fn clip(text: String) -> String {
    let total = text.chars().count();
    if total <= ECHO_LIMIT {
        return text;
    }
    let head: String = text.chars().take(ECHO_LIMIT).collect();
    format!("{head}... ({total} characters in all)")
}

/// The first few of `values` as `[a, b, c, ... (n values)]`, for messages about long inputs.
pub fn preview<T: std::fmt::Debug>(values: &[T]) -> String {
    const SHOWN: usize = 8;
    if values.len() <= SHOWN {
        return format!("{values:?}");
    }
    let head: Vec<String> = values[..SHOWN].iter().map(|v| format!("{v:?}")).collect();
    format!("[{}, ... ({} values)]", head.join(", "), values.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_inputs_are_not_echoed_whole() {
        let e = Error::invalid("x", "7".repeat(10_000_000), "short");
        let msg = e.to_string();
        assert!(msg.len() < 400, "{} bytes", msg.len());
        assert!(msg.contains("(10000000 characters in all)"), "{msg}");
        assert_eq!(
            Error::invalid("x", "short", "y").to_string(),
            "invalid value for `x`: short (allowed: y)"
        );
        assert_eq!(preview(&[1, 2]), "[1, 2]");
        let long: Vec<f32> = vec![0.5; 10_000_000];
        let p = preview(&long);
        assert!(
            p.ends_with("... (10000000 values)]") && p.len() < 100,
            "{p}"
        );
    }
}
