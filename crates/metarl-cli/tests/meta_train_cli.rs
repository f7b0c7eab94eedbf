//! `metarl meta-train --resume` end to end: resuming a finished run reproduces its theta and
//! summary, the checkpoint is a safetensors file, and bad resume input (missing folder, other
//! flags, an edited config, a damaged checkpoint) exits with a message naming the problem.
//! (Interrupted runs resuming to bit-identical theta: metarl_lab::runs::meta_train's tests.)

use std::path::PathBuf;
use std::process::Command;

fn metarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-meta-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json_of(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn failure(out: &std::process::Output, code: i32) -> String {
    assert_eq!(out.status.code(), Some(code), "{out:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn resume_continues_a_run_and_refuses_bad_input() {
    let root = tmp("resume");
    let run = root.join("run");
    let out = metarl()
        .args(["meta-train", "--preset", "smoke", "--threads", "2", "-q"])
        .args(["--format", "json", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    let first = json_of(&out);
    assert_eq!(first["iterations"], 2);
    let ck = std::fs::read(run.join("checkpoint.safetensors")).unwrap();
    // safetensors: an 8-byte little-endian header length, then a JSON header.
    let n = u64::from_le_bytes(ck[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&ck[8..8 + n]).unwrap();
    for k in [
        "meta.theta.policy",
        "meta.adam.policy.m",
        "meta.adam.value.v",
    ] {
        assert_eq!(header[k]["dtype"], "F32", "{k}");
    }
    assert_eq!(header["__metadata__"]["meta.iteration"], "2");
    // A complete run resumes to itself, on another thread count.
    let out = metarl()
        .args([
            "meta-train",
            "--threads",
            "1",
            "-q",
            "--format",
            "json",
            "--resume",
        ])
        .arg(&run)
        .output()
        .unwrap();
    let again = json_of(&out);
    assert_eq!(again["theta_fingerprint"], first["theta_fingerprint"]);
    assert_eq!(again["jobs"], first["jobs"]);

    let missing = root.join("missing");
    let out = metarl()
        .args(["meta-train", "--resume"])
        .arg(&missing)
        .output()
        .unwrap();
    let e = failure(&out, 2);
    assert!(
        e.contains("missing") && e.contains("no such run folder"),
        "{e}"
    );
    let out = metarl()
        .args(["meta-train", "--seed", "3", "--resume"])
        .arg(&run)
        .output()
        .unwrap();
    let e = failure(&out, 2);
    assert!(
        e.contains("--resume continues a run with its saved config"),
        "{e}"
    );
    let config = run.join("config.toml");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, text.replace("meta_lr = 0.001", "meta_lr = 0.002")).unwrap();
    let out = metarl()
        .args(["meta-train", "--resume"])
        .arg(&run)
        .output()
        .unwrap();
    let e = failure(&out, 2);
    assert!(e.contains("different configuration"), "{e}");
    std::fs::write(&config, &text).unwrap();
    std::fs::write(run.join("checkpoint.safetensors"), &ck[..ck.len() / 2]).unwrap();
    let out = metarl()
        .args(["meta-train", "--resume"])
        .arg(&run)
        .output()
        .unwrap();
    let e = failure(&out, 1);
    assert!(e.contains("checkpoint.safetensors"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}
