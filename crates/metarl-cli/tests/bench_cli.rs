//! `metarl bench`: machine-readable throughput reports and clear errors.

use std::process::Command;

fn metarl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bench_env_reports_counted_steps_as_json() {
    let o = metarl(&[
        "bench",
        "env",
        "--env",
        "cartpole",
        "--envs",
        "4",
        "--threads",
        "2",
        "--steps",
        "500",
        "--format",
        "json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["env"], "cartpole");
    assert_eq!(v["env_steps"], 2000);
    assert_eq!(v["threads"], 2);
    assert!(v["env_steps_per_sec"].as_f64().unwrap() > 0.0);
    assert!(
        v["episodes"].as_u64().unwrap() > 0,
        "random cartpole episodes end quickly"
    );
}

#[test]
fn bench_errors_name_the_problem() {
    let o = metarl(&["bench", "env", "--env", "moon-lander"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("moon-lander") && err.contains("pendulum"),
        "{err}"
    );
    let o = metarl(&["bench", "env", "--env", "pendulum", "--threads", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = metarl(&["bench", "nn", "--workload", "resnet"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn bench_nn_reports_a_rate() {
    let o = metarl(&[
        "bench",
        "nn",
        "--workload",
        "infer",
        "--seconds",
        "0.2",
        "--format",
        "json",
    ]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["workload"], "infer");
    assert!(v["per_second"].as_f64().unwrap() > 0.0);
}

#[test]
fn bench_nn_runs_the_full_td3_update() {
    let o = metarl(&[
        "bench",
        "nn",
        "--workload",
        "td3-update",
        "--seconds",
        "0.2",
        "--format",
        "json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["workload"], "td3-update");
    assert!(v["per_second"].as_f64().unwrap() > 0.0);
    let o = metarl(&["bench", "nn", "--workload", "td3-updat"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("td3-update"));
}

/// `metarl bench ... | head -1`: when the reader has gone, the program ends as `cat` does (by
/// SIGPIPE, nothing on stderr) rather than panicking with a backtrace.
#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_the_program_quietly() {
    use std::os::unix::process::ExitStatusExt;
    // A pipe whose only reader is closed before the program starts.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args([
            "bench", "env", "--env", "cartpole", "--envs", "2", "--steps", "50",
        ])
        .args(["--format", "json"])
        .stdout(writer)
        .output()
        .unwrap();
    // 13 is SIGPIPE on Linux and the BSDs.
    assert_eq!(o.status.signal(), Some(13), "{:?}", o.status);
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
