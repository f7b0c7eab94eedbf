//! Upper bounds on every size a user can ask for.
//!
//! A size from a flag, a config, a map file or a Python call is checked against these before
//! anything is allocated, so no input can make the process abort on a failed allocation or
//! grow until the machine runs out of memory; a size above its bound is refused with the key,
//! the value and the bound. They are generous: each is far beyond what any study here uses.
//! `docs/reliability.md` lists them.

use crate::{Error, Result};

/// Environment copies stepped together (`num_envs`, `--envs`, `make_vec(num_envs=...)`).
pub const MAX_ENV_COPIES: usize = 4096;

/// Worker threads (`--threads`).
pub const MAX_THREADS: usize = 1024;

/// Cells of a gridworld map (rows x columns): a million, 1000 x 1000.
pub const MAX_MAP_CELLS: usize = 1_000_000;

/// Episodes of one evaluation or one tabular learning run.
pub const MAX_EPISODES: u64 = 100_000_000;

/// Width of one hidden layer of a network.
pub const MAX_HIDDEN_WIDTH: usize = 8192;

/// Layers of a network.
pub const MAX_HIDDEN_LAYERS: usize = 64;

/// Transitions a replay buffer holds.
pub const MAX_REPLAY: usize = 100_000_000;

/// Bytes of a text file the user names (config, map, task list): 16 MiB.
pub const MAX_INPUT_BYTES: u64 = 16 << 20;

/// `v` for `key` must be between `min` and `max` (inclusive).
pub fn in_range<T>(key: &str, v: T, min: T, max: T) -> Result<()>
where
    T: PartialOrd + std::fmt::Display,
{
    if v >= min && v <= max {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            &v,
            format!("an integer from {min} to {max}"),
        ))
    }
}

/// Hidden-layer widths of a network: at most [`MAX_HIDDEN_LAYERS`] layers, each 1 to
/// [`MAX_HIDDEN_WIDTH`] wide; `example` shows a good value in the message.
pub fn hidden(key: &str, widths: &[usize], may_be_empty: bool, example: &str) -> Result<()> {
    let ok = (may_be_empty || !widths.is_empty())
        && widths.len() <= MAX_HIDDEN_LAYERS
        && widths.iter().all(|w| (1..=MAX_HIDDEN_WIDTH).contains(w));
    if ok {
        return Ok(());
    }
    let what = if may_be_empty {
        "a list"
    } else {
        "a non-empty list"
    };
    Err(Error::invalid(
        key,
        crate::error::preview(widths),
        format!(
            "{what} of at most {MAX_HIDDEN_LAYERS} widths from 1 to {MAX_HIDDEN_WIDTH}, e.g. {example}"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_name_the_key_the_value_and_the_bounds() {
        assert!(in_range("num_envs", 4096usize, 1, MAX_ENV_COPIES).is_ok());
        let e = in_range("num_envs", 100_000_000usize, 1, MAX_ENV_COPIES).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid value for `num_envs`: 100000000 (allowed: an integer from 1 to 4096)"
        );
        assert_eq!(e.exit_code(), 2);
        assert!(hidden("h", &[64, 64], false, "[64, 64]").is_ok());
        assert!(hidden("h", &[], true, "[]").is_ok());
        for bad in [
            vec![],
            vec![0],
            vec![MAX_HIDDEN_WIDTH + 1],
            vec![8; MAX_HIDDEN_LAYERS + 1],
        ] {
            let e = hidden("ppo.hidden", &bad, false, "[64, 64]")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("ppo.hidden") && e.contains("at most 64 widths from 1 to 8192"),
                "{e}"
            );
        }
    }
}
