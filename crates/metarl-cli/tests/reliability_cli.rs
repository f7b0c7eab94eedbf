//! Issue 19 through the real binary: inputs that used to abort the process, saturate, or exit
//! with the wrong code, each reproduced and held to a clean usage error (exit 2) that names
//! the offending value and touches nothing. `docs/reliability.md` maps every promise to a test.

use std::path::PathBuf;
use std::process::{Command, Output};

fn metarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-rel-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    metarl().args(args).output().unwrap()
}

/// Asserts a clean usage error: exit 2 (not a signal, not 1), a one-line `error:` naming
/// every word in `says`, and no backtrace or allocator message.
fn usage_error(out: &Output, says: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "exit {:?}: {err}", out.status);
    for w in says {
        assert!(err.contains(w), "`{w}` missing from: {err}");
    }
    assert!(
        !err.contains("memory allocation") && !err.contains("backtrace") && err.len() < 2000,
        "{err}"
    );
    err
}

#[test]
fn oversized_sizes_are_refused_before_anything_is_allocated() {
    let dir = tmp("sizes");
    // 10000 x 1000 cells (10 MB of text): once a SIGABRT in the tabular tables.
    let row = ".".repeat(10_000);
    let mut text = format!("S{}\n", &row[1..]);
    for _ in 0..999 {
        text.push_str(&row);
        text.push('\n');
    }
    let map = dir.join("huge.map");
    std::fs::write(&map, &text).unwrap();
    let m = map.to_str().unwrap();
    usage_error(
        &run(&["gridworld", "show", "--map", m]),
        &["more than 1000000 cells"],
    );
    // Copies: a hundred million once grew until the machine ran out of memory.
    let out = dir.join("envs");
    usage_error(
        &run(&[
            "train",
            "ppo",
            "--env",
            "cartpole",
            "--envs",
            "100000000",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]),
        &["num_envs", "100000000", "4096"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_float_for_an_integer_key_is_refused_not_saturated() {
    let dir = tmp("float");
    for key in ["total_steps", "seed"] {
        let out = dir.join(key);
        let set = format!("{key}=1e30");
        let err = usage_error(
            &run(&[
                "train",
                "ppo",
                "--env",
                "cartpole",
                "--set",
                &set,
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ]),
            &[key, "1e30", "an integer"],
        );
        assert!(!err.contains("9223372036854775807"), "{err}");
        assert!(
            !out.join("config.toml").exists(),
            "{key}: a run folder was written"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unreadable_input_files_are_usage_errors_naming_the_file() {
    let dir = tmp("files");
    let binary = dir.join("binary.toml");
    std::fs::write(&binary, b"algo = \xff\xfe").unwrap();
    let binary_map = dir.join("binary.map");
    std::fs::write(&binary_map, b"S..\xff\n").unwrap();
    let missing = dir.join("missing.toml");
    let d = dir.to_str().unwrap();
    let cases: Vec<(Vec<&str>, Vec<String>)> = vec![
        (
            vec!["train", "ppo", "--config", binary.to_str().unwrap()],
            vec![binary.display().to_string(), "not UTF-8".into()],
        ),
        (
            vec!["train", "ppo", "--config", missing.to_str().unwrap()],
            vec![missing.display().to_string(), "no such file".into()],
        ),
        (
            vec!["train", "ppo", "--config", d],
            vec![dir.display().to_string(), "is a folder".into()],
        ),
        (
            vec!["gridworld", "show", "--map", binary_map.to_str().unwrap()],
            vec![binary_map.display().to_string(), "not UTF-8".into()],
        ),
        (
            vec!["gridworld", "show", "--map", missing.to_str().unwrap()],
            vec!["no such file".into()],
        ),
        (
            vec!["gridworld", "show", "--map", d],
            vec!["is a folder".into()],
        ),
    ];
    for (args, says) in cases {
        let says: Vec<&str> = says.iter().map(|s| s.as_str()).collect();
        usage_error(&run(&args), &says);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn error_messages_do_not_echo_huge_inputs() {
    let dir = tmp("echo");
    // A 200000-layer network in a config file (too long for one argument): refused by its
    // bound, and the message names the key without repeating the 200000 widths.
    let cfg = dir.join("goal.toml");
    std::fs::write(
        &cfg,
        format!("[ppo]\nhidden = [{}]\n", vec!["64"; 200_000].join(",")),
    )
    .unwrap();
    let out = dir.join("r");
    let o = run(&[
        "train",
        "ppo",
        "--env",
        "nav2d",
        "--config",
        cfg.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", &err[..err.len().min(500)]);
    assert!(
        err.len() < 2000 && err.contains("ppo.hidden") && err.contains("(200000 values)"),
        "{} bytes: {}",
        err.len(),
        &err[..err.len().min(500)]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
