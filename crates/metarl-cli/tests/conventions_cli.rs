//! The command line's conventions (issue 20): shell completion scripts that know every
//! subcommand and every fixed set of flag values, enumerated flags whose bad values are clap's
//! errors listing the accepted ones, the old spellings still accepted, `--format json` as one
//! JSON document on stdout, and `--executor ray` finding its Python from any folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn metarl(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args(args)
        .current_dir(cwd)
        .env_remove("METARL_PYTHON")
        .env_remove("VIRTUAL_ENV")
        .output()
        .unwrap()
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-conv-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn completion_scripts_offer_the_subcommands_and_the_flag_values() {
    let d = tmp("completions");
    let o = metarl(&["completions", "bash"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let bash = stdout(&o);
    for word in [
        "meta-train",
        "gridworld",
        "grasp-reach",
        "morphology",
        "completions",
        // --method, --executor, --preset, --workload, --exploration, train's learner and
        // --env: the values themselves, so that TAB completes them.
        "mh-reptile",
        "maml-fo",
        "local ray",
        "quick paper smoke",
        "td3-update",
        "epsilon-greedy",
        "robbins-monro",
        "ppo dqn td3",
        "cartpole",
        "two-rooms",
        "--num-envs",
    ] {
        assert!(bash.contains(word), "bash completion lacks {word:?}");
    }
    for shell in ["zsh", "fish"] {
        let o = metarl(&["completions", shell], &d);
        assert!(o.status.success(), "{}", stderr(&o));
        let s = stdout(&o);
        assert!(
            s.contains("meta-train") && s.contains("mh-reptile"),
            "{shell}"
        );
    }
    let o = metarl(&["completions", "tcsh"], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("[possible values: bash"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn enumerated_flags_list_their_values_and_reject_others() {
    let d = tmp("enums");
    let help = stdout(&metarl(&["meta-train", "--help"], &d));
    for v in [
        "reptile",
        "mh-reptile",
        "maml-fo",
        "local",
        "ray",
        "smoke",
        "quick",
    ] {
        assert!(help.contains(v), "meta-train --help lacks {v}: {help}");
    }
    for (args, bad, accepted) in [
        (
            &["meta-train", "--method", "maml"][..],
            "maml",
            "reptile, mh-reptile, maml-fo",
        ),
        (
            &["meta-train", "--executor", "dask"][..],
            "dask",
            "local, ray",
        ),
        (
            &["bench", "nn", "--workload", "gemm"][..],
            "gemm",
            "ppo, td3, td3-update, infer",
        ),
        (
            &["study", "reach-ppo", "--preset", "huge"][..],
            "huge",
            "quick, paper, smoke",
        ),
        (
            &["gridworld", "learn", "--exploration", "greedy"][..],
            "greedy",
            "epsilon-greedy, boltzmann, ucb",
        ),
        (
            &["gridworld", "show", "--scenario", "maze"][..],
            "maze",
            "classic, cliff",
        ),
        (&["train", "ppo", "--env", "mars"][..], "mars", "cartpole"),
    ] {
        let o = metarl(args, &d);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = stderr(&o);
        assert!(
            e.contains(&format!("invalid value '{bad}'")) && e.contains(accepted),
            "{args:?}: {e}"
        );
    }
}

#[test]
fn old_spellings_still_work() {
    let d = tmp("aliases");
    // `tiny`, the morphology study's old name for `smoke`, parses (the run is then refused
    // for another reason: --status takes no preset).
    let o = metarl(
        &["study", "morphology", "--preset", "tiny", "--status", "x"],
        &d,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--status only reads"), "{}", stderr(&o));
    // `--envs` for `--num-envs`.
    let o = metarl(
        &[
            "bench", "env", "--env", "cartpole", "--envs", "3", "--steps", "10", "--format", "json",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["envs"], 3);
    let compare = |flag: &str, value: &str| {
        let o = metarl(
            &[
                "gridworld",
                "compare",
                "--scenario",
                "cliff",
                "--episodes",
                "20",
                flag,
                value,
                "--format",
                "json",
            ],
            &d,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        (stdout(&o), stderr(&o))
    };
    // `--seeds` is a list; one integer alone keeps its old meaning, a count, and says so.
    let (count, quiet) = compare("--num-seeds", "2");
    let (old, note) = compare("--seeds", "2");
    let (list, _) = compare("--seeds", "0,1");
    assert_eq!(old, count);
    assert_eq!(list, count);
    assert!(!quiet.contains("note:"), "{quiet}");
    assert!(note.contains("--num-seeds 2"), "{note}");
    let (named, _) = compare("--seeds", "1,4");
    let v: serde_json::Value = serde_json::from_str(&named).unwrap();
    assert_eq!(v[0]["seed_list"], serde_json::json!([1, 4]));
    assert_ne!(named.replace("[1,4]", ""), count.replace("[0,1]", ""));
}

#[test]
fn env_list_is_one_json_document() {
    let d = tmp("list");
    let o = metarl(&["env", "list", "--format", "json"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v.as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names, metarl_envs::registry::names());
    let reach = rows.iter().find(|r| r["name"] == "reach").unwrap();
    assert_eq!(
        reach["gym_id"],
        metarl_envs::registry::entry("reach").unwrap().gym_id
    );
    let text = stdout(&metarl(&["env", "list"], &d));
    assert_eq!(text.lines().count(), names.len());
}

/// A stand-in for Python: answers the probe for the `metarl` package with `answer` (0: has
/// it) and records the driver's arguments in `args.txt` beside it.
#[cfg(unix)]
fn fake_python(dir: &Path, answer: i32) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let py = bin.join("python");
    let log = dir.join("args.txt");
    let script = format!(
        "#!/bin/sh\nif [ \"$1\" = \"-c\" ]; then exit {answer}; fi\necho \"$@\" > '{}'\n",
        log.display()
    );
    std::fs::write(&py, script).unwrap();
    std::fs::set_permissions(&py, std::fs::Permissions::from_mode(0o755)).unwrap();
    py
}

#[cfg(unix)]
#[test]
fn ray_finds_the_active_virtualenv_from_any_folder_and_names_what_it_tried() {
    let d = tmp("ray-python");
    let venv = d.join("venv");
    fake_python(&venv, 0);
    let args = ["meta-train", "--executor", "ray", "--preset", "smoke", "-q"];
    let o = Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args(args)
        .args(["--quiet-workers"])
        .current_dir(&d)
        .env_remove("METARL_PYTHON")
        .env("VIRTUAL_ENV", &venv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let handed = std::fs::read_to_string(venv.join("args.txt")).unwrap();
    assert!(
        handed.starts_with("-m metarl.meta --preset smoke ")
            && handed.contains("--executor ray")
            && handed.contains("--quiet-workers"),
        "{handed}"
    );
    // $METARL_PYTHON wins over the virtualenv, and is the only one tried: here it lacks
    // the package, which the error says, naming the interpreter.
    let other = d.join("other");
    let py = fake_python(&other, 3);
    let o = Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args(args)
        .current_dir(&d)
        .env("METARL_PYTHON", &py)
        .env("VIRTUAL_ENV", &venv)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains(&format!(
            "tried {} ($METARL_PYTHON): has no `metarl` package",
            py.display()
        )) && e.contains("set METARL_PYTHON"),
        "{e}"
    );
    assert!(!other.join("args.txt").exists());
    let o = Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args(args)
        .current_dir(&d)
        .env("METARL_PYTHON", d.join("missing"))
        .output()
        .unwrap();
    assert!(
        stderr(&o).contains("missing ($METARL_PYTHON): not found"),
        "{}",
        stderr(&o)
    );
}
