//! `metarl plot` end to end: a study's figure redrawn from its folder is byte for byte the one
//! the study drew (one code path), `--x`, `--smooth` and `--output` restyle it, a `metarl
//! train` run gets a figure of its own, and bad input is a usage error naming the culprit.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn metarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-plot-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok(out: Output) -> String {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn plot(dir: &Path, extra: &[&str]) -> Output {
    metarl().arg("plot").arg(dir).args(extra).output().unwrap()
}

/// The text elements of an SVG, which must parse as XML.
fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text().map(|t| t.trim().to_string()))
        .collect()
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn a_study_figure_is_redrawn_from_its_csv_files() {
    let out = tmp("study");
    ok(metarl()
        .args([
            "study",
            "reach-ppo",
            "--preset",
            "smoke",
            "--threads",
            "2",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap());
    let png = out.join("success_vs_iteration.png");
    let svg = out.join("success_vs_iteration.svg");
    assert_eq!(png_size(&png), (1600, 1000));
    let (png_bytes, svg_bytes) = (std::fs::read(&png).unwrap(), std::fs::read(&svg).unwrap());
    std::fs::remove_file(&png).unwrap();
    std::fs::remove_file(&svg).unwrap();
    // Default output: the study's own figure again, the same bytes.
    let printed = ok(plot(&out, &[]));
    assert!(printed.contains("success_vs_iteration.png"), "{printed}");
    assert!(
        std::fs::read(&png).unwrap() == png_bytes,
        "PNG differs from the study's"
    );
    assert!(
        std::fs::read(&svg).unwrap() == svg_bytes,
        "SVG differs from the study's"
    );
    let texts = svg_texts(&svg);
    for want in [
        "random init",
        "success rate",
        "PPO iteration",
        "0.2",
        "80 %",
    ] {
        assert!(texts.iter().any(|t| t == want), "no `{want}` in {texts:?}");
    }
    // Env steps on x, smoothed, into a file of the user's.
    let other = out.join("restyled.svg");
    ok(plot(
        &out,
        &[
            "--x",
            "steps",
            "--smooth",
            "3",
            "--output",
            other.to_str().unwrap(),
        ],
    ));
    let texts = svg_texts(&other);
    assert!(
        texts.iter().any(|t| t == "env steps (per target)"),
        "{texts:?}"
    );
    let caption = texts.join(" ");
    assert!(caption.contains("moving average over 3"), "{caption}");
    // An extension that is no picture format is refused, naming it and what is accepted.
    let o = plot(&out, &["--output", out.join("fig.jpg").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("fig.jpg") && e.contains(".svg"), "{e}");
    assert!(!out.join("fig.jpg").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_train_run_gets_a_figure_of_its_return() {
    let out = tmp("run");
    ok(metarl()
        .args([
            "train",
            "ppo",
            "--env",
            "cartpole",
            "--total-steps",
            "4096",
            "--envs",
            "2",
        ])
        .args([
            "--set",
            "ppo.num_steps=256",
            "--set",
            "eval_episodes=0",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap());
    let json = ok(plot(&out, &["--format", "json"]));
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["kind"], "run");
    assert_eq!(png_size(&out.join("figure.png")), (1600, 1000));
    let texts = svg_texts(&out.join("figure.svg"));
    assert!(texts.iter().any(|t| t == "env steps"), "{texts:?}");
    assert!(
        texts
            .iter()
            .any(|t| t == "PPO, seed 1" || t.starts_with("PPO, seed")),
        "{texts:?}"
    );
    let by_iter = out.join("by-iteration.svg");
    ok(plot(
        &out,
        &["--x", "iterations", "-o", by_iter.to_str().unwrap()],
    ));
    let texts = svg_texts(&by_iter);
    assert!(texts.iter().any(|t| t == "iteration"), "{texts:?}");
    // 4096 steps / 512 per iteration = 8 iterations: integer ticks, no thousands.
    assert!(texts.iter().any(|t| t == "8" || t == "6"), "{texts:?}");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bad_input_is_a_usage_error_naming_it() {
    let empty = tmp("bad");
    std::fs::create_dir_all(&empty).unwrap();
    let fails = |o: Output, want: &str| {
        assert_eq!(o.status.code(), Some(2), "{o:?}");
        let e = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(e.contains(want), "`{want}` not in: {e}");
    };
    fails(plot(&empty, &[]), "not a run or study folder");
    std::fs::write(empty.join("config.toml"), "answer = 42\n").unwrap();
    fails(plot(&empty, &[]), "no run or study");
    std::fs::write(empty.join("config.toml"), "algo = \"ppo\"\n").unwrap();
    fails(plot(&empty, &["--smooth", "0"]), "--smooth");
    fails(plot(&empty, &["--x", "episodes"]), "episodes");
    std::fs::remove_dir_all(&empty).unwrap();
}
