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

/// A PPO run on nav2d of `iterations` x 512 steps, checkpointed every iteration.
fn ppo_args(out: &std::path::Path, seed: u32, iterations: u32) -> Vec<String> {
    let total = (iterations * 512).to_string();
    let seed = seed.to_string();
    let out = out.display().to_string();
    [
        "train",
        "ppo",
        "--env",
        "nav2d",
        "--total-steps",
        &total,
        "--envs",
        "2",
        "--seed",
        &seed,
        "--set",
        "ppo.num_steps=256",
        "--set",
        "ppo.update_epochs=2",
        "--set",
        "checkpoint_every=1",
        "--set",
        "eval_episodes=2",
        "--quiet",
        "--format",
        "json",
        "--out",
        &out,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Every file in `dir` (recursively, but not the lock file, which holds the last writer's
/// pid) with a hash of its bytes, sorted by path.
fn snapshot(dir: &std::path::Path) -> Vec<(PathBuf, u64)> {
    use std::hash::{Hash, Hasher};
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p.clone());
                out.push((p, 0));
            } else if p.file_name().is_some_and(|n| n != ".lock") {
                let mut h = std::collections::hash_map::DefaultHasher::new();
                std::fs::read(&p).unwrap().hash(&mut h);
                out.push((p, h.finish()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn two_writers_of_one_run_folder_cannot_both_run() {
    let dir = tmp("writers");
    let out = dir.join("run");
    // Started together with different seeds: once both exited 0 about half the time and left
    // a folder with seed 2's config and seed 1's checkpoint.
    let mut a = metarl().args(ppo_args(&out, 1, 40)).spawn().unwrap();
    let b = metarl()
        .args(ppo_args(&out, 2, 40))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (sa, sb) = (a.wait().unwrap(), b.wait_with_output().unwrap());
    let ok = [sa.success(), sb.status.success()];
    assert_eq!(
        ok.iter().filter(|&&x| x).count(),
        1,
        "exactly one writer: {ok:?}"
    );
    let loser_err = if ok[0] {
        String::from_utf8_lossy(&sb.stderr).to_string()
    } else {
        "the first process lost".to_string()
    };
    if ok[0] {
        assert_eq!(sb.status.code(), Some(2), "{loser_err}");
        assert!(
            loser_err.contains("in use by another metarl process")
                || loser_err.contains("already holds a run"),
            "{loser_err}"
        );
    }
    // The folder is one run's, whole: its config, summary and checkpoint agree and it resumes.
    let winner_seed = if ok[0] { 1 } else { 2 };
    let s = summary(&out);
    assert_eq!(s["seed"], winner_seed);
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(
        config.contains(&format!("seed = {winner_seed}")),
        "{config}"
    );
    let r = run(&[
        "train",
        "--resume",
        out.to_str().unwrap(),
        "--quiet",
        "--format",
        "json",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    // A resume while the run is still going is refused, and the run carries on.
    let out2 = dir.join("running");
    let mut c = metarl().args(ppo_args(&out2, 3, 400)).spawn().unwrap();
    let t0 = std::time::Instant::now();
    while !out2.join("checkpoint.safetensors").exists() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let r = run(&["train", "--resume", out2.to_str().unwrap(), "--quiet"]);
    usage_error(&r, &["in use by another metarl process", "pid"]);
    c.kill().unwrap();
    c.wait().unwrap();
    // Killed: the kernel dropped its lock, so the resume now goes ahead.
    let r = run(&["train", "--resume", out2.to_str().unwrap(), "--quiet"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn resuming_a_finished_run_changes_nothing() {
    let dir = tmp("finished");
    let out = dir.join("run");
    let r = metarl().args(ppo_args(&out, 4, 6)).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let before = snapshot(&out);
    let first = summary(&out);
    let r = run(&[
        "train",
        "--resume",
        out.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("finished already"));
    let printed: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(printed, first, "the stored summary, not a new one");
    assert_eq!(
        snapshot(&out),
        before,
        "a finished run's folder is left byte for byte"
    );

    // Without its checkpoint: refused (once it retrained from step 0 over the summary)...
    std::fs::remove_file(out.join("checkpoint.safetensors")).unwrap();
    let before = snapshot(&out);
    let r = run(&["train", "--resume", out.to_str().unwrap(), "--quiet"]);
    usage_error(&r, &["finished run", "--restart"]);
    assert_eq!(snapshot(&out), before);
    // ...unless asked: the same seeds then recompute the same parameters.
    let r = run(&[
        "train",
        "--resume",
        out.to_str().unwrap(),
        "--restart",
        "--quiet",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(
        summary(&out)["params_fingerprint"],
        first["params_fingerprint"]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_resumed_runs_wall_time_covers_every_sitting() {
    let dir = tmp("wall");
    let out = dir.join("run");
    let mut c = metarl().args(ppo_args(&out, 5, 60)).spawn().unwrap();
    let t0 = std::time::Instant::now();
    let rows = |p: &std::path::Path| {
        std::fs::read_to_string(p.join("metrics.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    while rows(&out) < 20 {
        assert!(t0.elapsed().as_secs() < 120, "the run made no progress");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    c.kill().unwrap();
    c.wait().unwrap();
    let first_sitting = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let r = run(&["train", "--resume", out.to_str().unwrap(), "--quiet"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let second_sitting = t1.elapsed().as_secs_f64();
    let s = summary(&out);
    let wall = s["wall_seconds"].as_f64().unwrap();
    let sps = s["sps"].as_f64().unwrap();
    let steps = s["global_step"].as_f64().unwrap();
    assert!(
        wall > 0.3 * first_sitting && wall < first_sitting + second_sitting,
        "{wall} s"
    );
    assert!(
        (sps * wall - steps).abs() < 1e-6 * steps,
        "sps {sps} over {wall} s for {steps} steps"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn output_paths_are_checked_before_the_work() {
    let dir = tmp("outputs");
    let out = dir.join("run");
    // Once trained and wrote the run folder, then failed on the GIF.
    let r = run(&[
        "gridworld",
        "learn",
        "--scenario",
        "two-rooms",
        "--episodes",
        "2000",
        "--gif",
        "/proc/x/a.gif",
        "--out",
        out.to_str().unwrap(),
    ]);
    usage_error(&r, &["--gif /proc/x/a.gif", "cannot write there"]);
    assert!(
        !out.exists(),
        "no run folder for a run that could not finish"
    );
    // Evaluation episodes are bounded before anything is allocated.
    let run_dir = dir.join("ppo");
    let r = metarl().args(ppo_args(&run_dir, 6, 1)).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = run(&[
        "eval",
        "--run",
        run_dir.to_str().unwrap(),
        "--episodes",
        "100000000000",
    ]);
    usage_error(&r, &["episodes", "100000000000"]);
    std::fs::remove_dir_all(&dir).unwrap();
}
