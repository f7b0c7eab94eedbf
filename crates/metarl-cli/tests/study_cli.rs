//! `metarl study reach-ppo` and `metarl study grasp-reach` (smoke presets) and `metarl env
//! reach render` end to end: the files exist and decode, the summaries have their fields (work
//! counted per method, fairness rules), results do not depend on the thread count, the GIF has
//! one frame per step plus the start.

use std::path::{Path, PathBuf};
use std::process::Command;

fn metarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-study-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok_json(out: std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

/// Width and height from a PNG's signature and IHDR chunk.
/// The one event file of the TensorBoard run `dir`.
fn board(dir: &Path) -> metarl_records::tensorboard::EventFile {
    let ev = metarl_records::tensorboard::find_event_file(dir)
        .unwrap_or_else(|| panic!("no event file in {}", dir.display()));
    metarl_records::tensorboard::read_events(&ev).unwrap()
}

/// curve.csv's per-seed columns (after `skip` leading columns and the 5 aggregate ones) of the
/// rows whose first field is `method` (all rows when `None`), as TensorBoard's `(step, value)`.
fn seed_columns(curve: &str, method: Option<&str>, seeds: usize) -> Vec<Vec<(i64, f32)>> {
    let mut out = vec![Vec::new(); seeds];
    for line in curve.lines().skip(1) {
        let mut f: Vec<&str> = line.split(',').collect();
        if let Some(m) = method {
            if f[0] != m {
                continue;
            }
            f.remove(0);
        }
        let it: f64 = f[0].parse().unwrap();
        for (j, col) in out.iter_mut().enumerate() {
            col.push((it as i64, f[5 + j].parse::<f64>().unwrap() as f32));
        }
    }
    out
}

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&b[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

/// Counts the image descriptors of a GIF by walking its block structure.
fn gif_frames(path: &Path) -> (usize, (u16, u16)) {
    let b = std::fs::read(path).unwrap();
    assert!(
        &b[..6] == b"GIF89a" || &b[..6] == b"GIF87a",
        "GIF signature"
    );
    let size = (
        u16::from_le_bytes([b[6], b[7]]),
        u16::from_le_bytes([b[8], b[9]]),
    );
    let mut i = 13;
    if b[10] & 0x80 != 0 {
        i += 3 << ((b[10] & 7) + 1);
    }
    let skip_sub_blocks = |mut i: usize| {
        while b[i] != 0 {
            i += b[i] as usize + 1;
        }
        i + 1
    };
    let mut frames = 0;
    loop {
        match b[i] {
            0x21 => i = skip_sub_blocks(i + 2),
            0x2C => {
                frames += 1;
                let packed = b[i + 9];
                i += 10;
                if packed & 0x80 != 0 {
                    i += 3 << ((packed & 7) + 1);
                }
                i = skip_sub_blocks(i + 1);
            }
            0x3B => break,
            other => panic!("unexpected GIF block 0x{other:02x} at {i}"),
        }
    }
    (frames, size)
}

#[test]
fn reach_ppo_smoke_study_writes_its_run_folder() {
    let out = tmp("reach-ppo");
    let summary = ok_json(
        metarl()
            .args([
                "study",
                "reach-ppo",
                "--preset",
                "smoke",
                "--seeds",
                "12345,320,420",
                "--threads",
                "2",
                "--quiet",
                "--format",
                "json",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap(),
    );
    for f in [
        "config.toml",
        "metrics.csv",
        "curve.csv",
        "summary.json",
        "report.md",
        "success_vs_iteration.png",
        "success_vs_iteration.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // An 800x500 figure at twice the resolution, for screens.
    let (w, h) = png_size(&out.join("success_vs_iteration.png"));
    assert_eq!((w, h), (1600, 1000));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s, summary);
    for k in [
        "iterations_to_80",
        "final_success",
        "wall_seconds",
        "env_steps",
        "success_measure",
    ] {
        assert!(s.get(k).is_some(), "summary.json lacks {k}");
    }
    assert_eq!(s["targets"], 10);
    assert_eq!(s["runs"].as_array().unwrap().len(), 30);
    // smoke: 2 iterations of 1 x 32 samples for each of the 30 runs.
    assert_eq!(s["env_steps"], 30 * 2 * 32);
    let fs = s["final_success"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&fs));
    // One CSV row per run and evaluation point (before training and after each iteration).
    let rows = std::fs::read_to_string(out.join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows, 30 * 3);
    // The plotted curve: success vs PPO iteration, the mean over targets and seeds with the
    // spread over the three seeds (each seed's mean over targets).
    let curve = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    let mut lines = curve.lines();
    assert_eq!(
        lines.next().unwrap(),
        "iteration,mean,seed_min,seed_max,seed_std,seed_12345,seed_320,seed_420"
    );
    let points: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(
        points.len(),
        3,
        "before training and after each of 2 iterations"
    );
    for (i, p) in points.iter().enumerate() {
        let per = &p[5..];
        let mean = per.iter().sum::<f64>() / 3.0;
        let (lo, hi) = per
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        assert_eq!(p[0], i as f64);
        assert!((p[1] - mean).abs() < 1e-12, "row {i}: {p:?}");
        assert_eq!((p[2], p[3]), (lo, hi), "row {i}: {p:?}");
        assert!(p[4] >= 0.0 && per.iter().all(|v| (0.0..=1.0).contains(v)));
    }
    // TensorBoard: one run per seed with that seed's curve.
    for (seed, col) in ["12345", "320", "420"]
        .iter()
        .zip(seed_columns(&curve, None, 3))
    {
        let b = board(&out.join(format!("tb/ppo-seed{seed}")));
        assert_eq!(b.series("eval/success"), col, "seed {seed}");
    }
    // The same study on one thread gives the same numbers (and, without --seeds, the same
    // default seeds: the curve's header names them).
    let one = tmp("reach-ppo-1");
    let again = metarl()
        .args([
            "study",
            "reach-ppo",
            "--preset",
            "smoke",
            "--threads",
            "1",
            "--quiet",
        ])
        .arg("--out")
        .arg(&one)
        .output()
        .unwrap();
    assert!(again.status.success());
    for f in ["metrics.csv", "curve.csv"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(one.join(f)).unwrap(),
            "{f} depends on the thread count"
        );
    }
    std::fs::remove_dir_all(&one).unwrap();
    // Bad input is refused before any work.
    let bad = metarl()
        .args(["study", "reach-ppo", "--preset", "huge", "--quiet", "--out"])
        .arg(out.join("x"))
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("quick"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn reach_ppo_takes_config_overrides_and_custom_target_files() {
    let dir = tmp("reach-ppo-set");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("two.toml"),
        "targets = [[0.3, 0.0, 1.0], [0.35, 0.1, 0.95]]\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("far.toml"),
        "targets = [[0.3, 0.0, 1.0], [2.0, 0.0, 1.0]]\n",
    )
    .unwrap();
    let study = |extra: &[&str], out: &str| {
        metarl()
            .args([
                "study",
                "reach-ppo",
                "--preset",
                "smoke",
                "--threads",
                "2",
                "--quiet",
            ])
            .args(["--format", "json", "--out", out])
            .args(extra)
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    // A custom target set and an overridden budget: 2 targets x 3 seeds, 1 iteration each.
    let s = ok_json(study(
        &["--set", "tasks=two.toml", "--set", "iterations=1"],
        "ok",
    ));
    assert_eq!(s["targets"], 2);
    assert_eq!(s["iterations"], 1);
    assert_eq!(s["runs"].as_array().unwrap().len(), 6);
    assert_eq!(s["env_steps"], 6 * 32);
    let cfg = std::fs::read_to_string(dir.join("ok/config.toml")).unwrap();
    assert!(
        cfg.contains("tasks = \"two.toml\"") && cfg.contains("iterations = 1"),
        "{cfg}"
    );
    // Bad values and unreachable targets stop the study before any work: exit code 2, the key
    // or target named, no run folder.
    for (set, needle) in [
        (
            "tasks=far.toml",
            "1 of 2 reach targets cannot be reached: target 1 at (2.0000",
        ),
        ("iterations=0", "invalid value for `iterations`: 0"),
        ("ppo.learning_rate=-1", "learning_rate"),
        ("itterations=5", "unknown key `itterations"),
    ] {
        let o = study(&["--set", set], "bad");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(needle), "{set}: {err}");
        assert!(!dir.join("bad").exists(), "{set}: a run folder was created");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn grasp(out: &Path, threads: &str, extra: &[&str]) -> std::process::Output {
    metarl()
        .args(["study", "grasp-reach", "--preset", "smoke", "--quiet"])
        .args(["--format", "json", "--threads", threads])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn grasp_reach_smoke_study_compares_four_methods_fairly() {
    let out = tmp("grasp");
    let summary = ok_json(grasp(&out, "2", &[]));
    for f in [
        "config.toml",
        "pretrain.csv",
        "metrics.csv",
        "curve.csv",
        "summary.json",
        "report.md",
        "success_vs_iteration.png",
        "success_vs_iteration.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert_eq!(
        png_size(&out.join("success_vs_iteration.png")),
        (1600, 1000)
    );
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s, summary);
    assert_eq!(s["study"], "grasp-reach");
    assert_eq!(s["test_targets"], 10);
    assert_eq!(s["train_targets"], 10);
    let names: Vec<&str> = s["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["maml", "reptile", "mh-reptile", "random"]);
    // Smoke: 3 seeds x 3 meta-iterations of 64-sample PPO iterations with 2 minibatches each;
    // MAML a task batch of 3 (adaptation + post-adaptation rollout each), Reptile 1 task,
    // multi-headed Reptile 3 heads; fine-tuning 30 runs x 2 iterations.
    let expect = |m: &str| -> [u64; 4] {
        match m {
            "maml" => [3 * 3 * 3 * 128, 3 * 3 * 3 * 2, 3 * 3 * 3, 9],
            "reptile" => [3 * 3 * 64, 3 * 3 * 2, 0, 9],
            "mh-reptile" => [3 * 3 * 3 * 64, 3 * 3 * 3 * 2, 0, 9],
            _ => [0, 0, 0, 0],
        }
    };
    let mut fingerprints = Vec::new();
    for m in s["methods"].as_array().unwrap() {
        let name = m["method"].as_str().unwrap();
        let pc = &m["pretrain_counts"];
        let got = [
            pc["env_steps"].as_u64().unwrap(),
            pc["inner_gradient_steps"].as_u64().unwrap(),
            pc["gradient_evaluations"].as_u64().unwrap(),
            pc["outer_steps"].as_u64().unwrap(),
        ];
        assert_eq!(got, expect(name), "{name} pre-training counts");
        let fc = &m["finetune_counts"];
        assert_eq!(fc["env_steps"], 30 * 2 * 64, "{name}");
        assert_eq!(fc["inner_gradient_steps"], 30 * 2 * 2, "{name}");
        assert_eq!(m["total_env_steps"].as_u64().unwrap(), got[0] + 30 * 2 * 64);
        let seeds = if name == "random" { 0 } else { 3 };
        assert_eq!(
            m["pretrain_seconds_per_seed"].as_array().unwrap().len(),
            seeds
        );
        for k in ["success_at_0", "success_at_1", "final_success"] {
            let v = m[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&v), "{name} {k} = {v}");
        }
        fingerprints.push(m["theta_fingerprints"].clone());
    }
    // The random baseline fine-tunes the seed's random theta, the meta-learners what they
    // learned from it.
    assert_eq!(fingerprints[3], s["fairness"]["initial_fingerprints"]);
    for f in &fingerprints[..3] {
        assert_ne!(*f, fingerprints[3]);
    }
    let rules: Vec<&str> = s["fairness"]["rules"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            assert_eq!(r["holds"], true);
            r["rule"].as_str().unwrap()
        })
        .collect();
    assert_eq!(
        rules,
        [
            "same goals",
            "same initial parameters",
            "same PPO hyper-parameters",
            "same fine-tuning work"
        ]
    );
    // Table 2 and the iterations table carry the report's numbers beside ours.
    let t2: Vec<f64> = s["pretrain_time_table"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["report_minutes"].as_f64().unwrap())
        .collect();
    assert_eq!(t2, [13.5, 2.1, 2.6]);
    let it80: Vec<u64> = s["iterations_to_80_table"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["report"].as_u64().unwrap())
        .collect();
    assert_eq!(it80, [100, 100, 150, 225]);
    assert!(!s["claims"].as_array().unwrap().is_empty());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "13.5 min",
        "Table 2",
        "disagree",
        "same initial parameters",
        "| 225 |",
    ] {
        assert!(report.contains(needle), "report.md lacks {needle}");
    }
    // Rows: pre-training per method, seed and meta-iteration; fine-tuning per method, target,
    // seed and evaluation point (before and after each of 2 iterations).
    let rows = |f: &str| {
        std::fs::read_to_string(out.join(f))
            .unwrap()
            .lines()
            .count()
            - 1
    };
    assert_eq!(rows("pretrain.csv"), 3 * 3 * 3);
    assert_eq!(rows("metrics.csv"), 4 * 30 * 3);
    assert_eq!(rows("curve.csv"), 4 * 3);
    // TensorBoard: a run per method and seed with its fine-tuning curve (curve.csv's seed
    // column) and, for the meta-learners, the 3 pre-training meta-iterations.
    let curve = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    let seeds = s["seeds"].as_array().unwrap();
    for name in ["maml", "reptile", "mh-reptile", "random"] {
        let cols = seed_columns(&curve, Some(name), seeds.len());
        for (seed, col) in seeds.iter().zip(cols) {
            let b = board(&out.join(format!("tb/{name}-seed{seed}")));
            assert_eq!(b.series("eval/success"), col, "{name} seed {seed}");
            let steps: Vec<i64> = b
                .series("pretrain/theta_step")
                .iter()
                .map(|p| p.0)
                .collect();
            let want: &[i64] = if name == "random" { &[] } else { &[0, 1, 2] };
            assert_eq!(steps, want, "{name} seed {seed}");
        }
    }

    // One thread: the same bits everywhere but the wall times.
    let one = tmp("grasp-1");
    let again = ok_json(grasp(&one, "1", &[]));
    for f in ["pretrain.csv", "metrics.csv", "curve.csv", "config.toml"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(one.join(f)).unwrap(),
            "{f} depends on the thread count"
        );
    }
    for k in ["iterations_to_80_table", "fairness"] {
        assert_eq!(again[k], s[k], "{k}");
    }
    for (a, b) in again["methods"]
        .as_array()
        .unwrap()
        .iter()
        .zip(s["methods"].as_array().unwrap())
    {
        for k in [
            "pretrain_counts",
            "finetune_counts",
            "theta_fingerprints",
            "final_success",
        ] {
            assert_eq!(a[k], b[k], "{k}");
        }
    }
    std::fs::remove_dir_all(&one).unwrap();

    // --set reaches any key; bad input is refused with exit code 2 before any work.
    let set = tmp("grasp-set");
    let r = ok_json(grasp(
        &set,
        "2",
        &["--set", "pretrain.iterations=1", "--seed", "5"],
    ));
    assert_eq!(r["pretrain_iterations"], 1);
    assert_eq!(r["seeds"], serde_json::json!([5]));
    std::fs::remove_dir_all(&set).unwrap();
    for (args, needle) in [
        (vec!["--preset", "huge"], "quick, paper, smoke"),
        (
            vec!["--set", "pretrain.iterations=0"],
            "pretrain.iterations",
        ),
        (vec!["--set", "ppo.target_kl=0.01"], "target_kl"),
        (vec!["--set", "pretrain.mh_reptile.betaa=1"], "betaa"),
        (vec!["--seed", "7,8,7"], "distinct seeds"),
    ] {
        let bad = metarl()
            .args(["study", "grasp-reach", "--quiet"])
            .args(&args)
            .arg("--out")
            .arg(out.join("x"))
            .output()
            .unwrap();
        assert_eq!(bad.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!out.join("x").exists(), "{args:?} started work");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bench_meta_times_pretraining_alone() {
    let run = |threads: &str| {
        ok_json(
            metarl()
                .args([
                    "bench",
                    "meta",
                    "--method",
                    "mh-reptile",
                    "--preset",
                    "smoke",
                ])
                .args(["--threads", threads, "--format", "json"])
                .output()
                .unwrap(),
        )
    };
    let (a, b) = (run("1"), run("2"));
    assert_eq!(a["method"], "mh-reptile");
    assert_eq!(a["iterations"], 3);
    assert_eq!(a["counts"]["env_steps"], 3 * 3 * 64);
    assert_eq!(a["report_seconds"].as_f64().unwrap(), 2.6 * 60.0);
    assert!(a["wall_seconds"].as_f64().unwrap() > 0.0);
    // Threads change the time, never the result.
    assert_eq!(a["theta_fingerprint"], b["theta_fingerprint"]);
    assert_eq!(a["counts"], b["counts"]);
    let bad = metarl()
        .args(["bench", "meta", "--method", "random"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("maml, reptile, mh-reptile"));
}

#[test]
fn render_draws_one_frame_per_step_of_the_evaluated_episode() {
    let run = tmp("render-run");
    let trained = metarl()
        .args([
            "train",
            "ppo",
            "--env",
            "reach",
            "--total-steps",
            "128",
            "--set",
            "ppo.num_steps=64",
            "--set",
            "ppo.update_epochs=1",
            "--set",
            "eval_episodes=0",
            "--quiet",
            "--out",
        ])
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        trained.status.success(),
        "{}",
        String::from_utf8_lossy(&trained.stderr)
    );
    let gif = run.join("ep.gif");
    let r = ok_json(
        metarl()
            .args(["env", "reach", "render", "--episode", "2", "--seed", "4"])
            .args(["--max-steps", "12", "--format", "json", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&gif)
            .output()
            .unwrap(),
    );
    let steps = r["steps"].as_u64().unwrap() as usize;
    assert!((1..=12).contains(&steps));
    let (frames, size) = gif_frames(&gif);
    assert_eq!(frames, steps + 1);
    assert_eq!(r["frames"].as_u64().unwrap() as usize, frames);
    assert_eq!(size, (720, 400));
    // Not a reach run: refused with a message.
    let e = metarl()
        .args(["env", "reach", "render", "--run"])
        .arg(run.join("nope"))
        .arg("--out")
        .arg(&gif)
        .output()
        .unwrap();
    assert!(!e.status.success());
    std::fs::remove_dir_all(&run).unwrap();
}

#[test]
fn morphology_config_layers_are_checked_before_work_starts() {
    let dir = tmp("morph-config");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("study.toml");
    std::fs::write(&file, "preset = \"paper\"\n[mql.adapt]\nmeta_updates = 0\n").unwrap();
    let f = file.to_str().unwrap();
    let out = dir.join("never");
    let o = out.to_str().unwrap();
    let base = [
        "study",
        "morphology",
        "--env",
        "ant",
        "--experiment",
        "zeroshot",
        "--out",
        o,
    ];
    for (extra, needles) in [
        (
            &["--set", "mql.adapt.propensty=false"][..],
            &["mql.adapt.propensty (in --set)", "propensity"][..],
        ),
        (
            &["--set", "mql.adapt.fixed_lambda=-1"][..],
            &["mql.adapt.fixed_lambda", "-1"][..],
        ),
        (
            &["--set", "mql.adapt.fixed_lambda=some"][..],
            &["mql.adapt.fixed_lambda", "some"][..],
        ),
        (
            &["--preset", "quick", "--config", f][..],
            &[
                "--preset quick disagrees with preset = \"paper\"",
                "study.toml",
            ][..],
        ),
        (
            &["--config", f, "--set", "mql.adapt.meta_updates=-3"][..],
            &["`mql.adapt.meta_updates`", "-3"][..],
        ),
        (
            &["--set", "seeds=[1, 2, 1]"][..],
            &["`--seeds`: [1, 2, 1]", "distinct seeds"][..],
        ),
        (
            &["--set", "methods=[\"mql\", \"mql\"]"][..],
            &["`methods`", "distinct methods"][..],
        ),
    ] {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        let r = metarl().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{extra:?}: {err}");
        for n in needles {
            assert!(err.contains(n), "{extra:?}: `{n}` not in {err}");
        }
        assert!(!out.exists(), "{extra:?} created the run folder");
    }
    // A resumed study keeps its saved config: layers are refused with --resume.
    let r = metarl()
        .args(["study", "morphology", "--resume", o, "--set", "seeds=[4]"])
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("only --threads"));
    let _ = std::fs::remove_dir_all(&dir);
}
