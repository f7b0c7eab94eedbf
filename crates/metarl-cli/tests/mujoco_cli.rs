//! MuJoCo from the command line (feature `mujoco`): PPO learns to run on half-cheetah within
//! a short budget, far beyond a random policy, and `env half-cheetah rollout` draws it running;
//! `env half-cheetah render` writes a picture and rejects a bad scale with exit code 2.
#![cfg(feature = "mujoco")]

use metarl_core::{ActionRef, Env, rng_from};
use metarl_envs::mujoco::{Locomotion, LocomotionConfig};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn metarl(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_metarl"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-mujoco-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Mean return of uniformly random actions over full 1000-step episodes.
fn random_return(episodes: u64) -> f64 {
    let mut env = Locomotion::by_name("half-cheetah", LocomotionConfig::default()).unwrap();
    let mut rng = rng_from(99);
    let mut total = 0.0;
    for ep in 0..episodes {
        env.reset_owned(Some(ep)).unwrap();
        loop {
            let a: Vec<f32> = (0..6)
                .map(|_| (2.0 * metarl_core::rng::unit_f64(&mut rng) - 1.0) as f32)
                .collect();
            let s = env.step_owned(ActionRef::Continuous(&a)).unwrap();
            total += s.info.reward;
            if s.info.done() {
                break;
            }
        }
    }
    total / episodes as f64
}

#[test]
fn ppo_runs_far_beyond_a_random_policy_on_half_cheetah() {
    let random = random_return(5);
    // A random policy pays ~0.2 per step in control cost and goes nowhere.
    assert!(random < -100.0, "random return {random}");
    let dir = tmp("ppo");
    let out = dir.join("run");
    let o = metarl(
        &[
            "train",
            "ppo",
            "--env",
            "half-cheetah",
            "--total-steps",
            "100000",
            "--seed",
            "2",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let eval = summary["eval"]["mean_return"].as_f64().unwrap();
    // About 50 PPO iterations: the deterministic policy runs forward, ~700 better than random.
    assert!(
        eval > random + 400.0,
        "PPO eval return {eval} vs random {random}"
    );

    // A GIF of the trained policy: one frame for the start and one per 2 of 100 steps, read
    // back by the `gif` decoder; the cheetah really moves forward.
    let gif = dir.join("run.gif");
    let o = metarl(
        &[
            "env",
            "half-cheetah",
            "rollout",
            "--run",
            out.to_str().unwrap(),
            "--max-steps",
            "100",
            "--every",
            "2",
            "--format",
            "json",
            "--out",
            gif.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["frames"], 51);
    assert_eq!(r["steps"], 100);
    let moved = r["distance"].as_f64().unwrap();
    assert!(moved > 1.0, "the trained cheetah moved {moved} m in 5 s");
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(std::fs::File::open(&gif).unwrap()).unwrap();
    assert_eq!((dec.width(), dec.height()), (640, 360));
    let mut frames = 0;
    while dec.read_next_frame().unwrap().is_some() {
        frames += 1;
    }
    assert_eq!(frames, 51);

    // The ant command refuses a cheetah run, naming what to use.
    let o = metarl(
        &[
            "env",
            "ant",
            "rollout",
            "--run",
            out.to_str().unwrap(),
            "--out",
            gif.to_str().unwrap(),
        ],
        &dir,
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("half-cheetah rollout"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_writes_a_png_and_rejects_a_bad_scale() {
    let dir = tmp("render");
    let png = dir.join("cheetah.png");
    let o = metarl(
        &[
            "env",
            "half-cheetah",
            "render",
            "--scale",
            "1.5",
            "--out",
            png.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(String::from_utf8_lossy(&o.stderr).contains("stick figure"));
    let o = metarl(
        &[
            "env",
            "ant",
            "render",
            "--scale",
            "2.5",
            "--out",
            png.to_str().unwrap(),
        ],
        &dir,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("task.scales"));
    // `--output` (the file flag's name everywhere) with `--format json`: one JSON document on
    // stdout describing the picture written; the note about the renderer stays on stderr.
    let other = dir.join("ant.png");
    let o = metarl(
        &[
            "env",
            "ant",
            "render",
            "--scale",
            "1.2",
            "--output",
            other.to_str().unwrap(),
            "--format",
            "json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["out"], other.to_str().unwrap());
    assert_eq!(
        (v["env"].as_str(), v["leg_scale"].as_f64()),
        (Some("ant"), Some(1.2))
    );
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(640), Some(420))
    );
    assert!(
        v["lift"].as_f64().unwrap() > 0.0,
        "longer legs lift the body: {v}"
    );
    assert_eq!(&std::fs::read(&other).unwrap()[1..4], b"PNG");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_td3_run_rolls_out_like_its_evaluation() {
    // A tiny TD3 run (its actor barely trained): what matters is that the rollout plays the
    // run's own deterministic actor, so its return equals `metarl eval`'s for the same episode.
    let dir = tmp("td3");
    let out = dir.join("run");
    let o = metarl(
        &[
            "train",
            "td3",
            "--env",
            "half-cheetah",
            "--total-steps",
            "600",
            "--seed",
            "4",
            "--set",
            "steps_per_iteration=200",
            "--set",
            "eval_episodes=0",
            "--set",
            "td3.learning_starts=400",
            "--set",
            "td3.batch_size=32",
            "--set",
            "td3.buffer_size=1000",
            "--set",
            "td3.hidden=[32]",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let gif = dir.join("td3.gif");
    let o = metarl(
        &[
            "env",
            "half-cheetah",
            "rollout",
            "--run",
            out.to_str().unwrap(),
            "--seed",
            "7",
            "--max-steps",
            "1000",
            "--every",
            "50",
            "--format",
            "json",
            "--out",
            gif.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["steps"], 1000);
    assert_eq!(r["frames"], 21);
    let o = metarl(
        &[
            "eval",
            "--run",
            out.to_str().unwrap(),
            "--episodes",
            "1",
            "--seed",
            "7",
            "--format",
            "json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["episode_return"], e["mean_return"], "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs a finished `tiny` zero-shot study of seed 1 on `env` into `out` (`extra` flags after
/// the standard ones) and asserts it succeeded.
fn tiny_study(env: &str, out: &Path, extra: &[&str], cwd: &Path) {
    let mut args = vec![
        "study",
        "morphology",
        "--env",
        env,
        "--experiment",
        "zeroshot",
        "--preset",
        "smoke",
        "--seeds",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = metarl(&args, cwd);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn study_status_lists_every_cell() {
    let dir = tmp("status");
    let out = dir.join("study");
    tiny_study("half-cheetah", &out, &[], &dir);
    let o = metarl(
        &[
            "study",
            "morphology",
            "--status",
            out.to_str().unwrap(),
            "--format",
            "json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cells: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<&str> = cells
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["cell"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["mtppo-seed1", "mql-seed1"]);
    for c in cells.as_array().unwrap() {
        assert_eq!(c["state"], "done", "{c}");
        assert!(c["eval_return"].is_f64(), "{c}");
    }
    // As text: the table, and where the live curves are.
    let o = metarl(
        &["study", "morphology", "--status", out.to_str().unwrap()],
        &dir,
    );
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.starts_with("cell "), "{text}");
    assert!(
        text.contains("mql-seed1") && text.contains("done"),
        "{text}"
    );
    let board = out.join("tb");
    assert!(
        text.contains(&format!("tensorboard --logdir {}", board.display())),
        "{text}"
    );
    // It only reads: run flags with it are refused.
    let o = metarl(
        &[
            "study",
            "morphology",
            "--status",
            out.to_str().unwrap(),
            "--threads",
            "2",
        ],
        &dir,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("only --format"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_mql_ablation_is_one_set_flag_and_a_saved_config_repeats_the_study() {
    let dir = tmp("ablation");
    let a = dir.join("a");
    let b = dir.join("b");
    let summary = |out: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
    };
    let ablation = [
        "--methods",
        "mql",
        "--set",
        "mql.adapt.propensity=false",
        "--set",
        "mql.adapt.fixed_lambda=0.25",
    ];
    tiny_study("half-cheetah", &a, &ablation, &dir);
    let sa = summary(&a);
    let job = &sa["jobs"][0];
    let adaptations = job["adaptation"].as_array().unwrap();
    assert!(adaptations.len() >= 2, "{job}");
    let mut with_meta_steps = 0;
    for ad in adaptations {
        // No propensity model: no ESS and no accuracy even where the meta buffers were
        // stepped on (with it, those adaptations report both), and the fixed lambda.
        assert!(
            ad["ess"].is_null() && ad["propensity_accuracy"].is_null(),
            "{ad}"
        );
        assert_eq!(ad["lambda"], 0.25, "{ad}");
        if ad["updates"][1].as_u64().unwrap() > 0 {
            with_meta_steps += 1;
        }
    }
    assert!(with_meta_steps >= 1, "{job}");
    // The run folder's config.toml, given back with --config, is the same study, bit for bit.
    let cfg = a.join("config.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(text.contains("propensity = false") && text.contains("fixed_lambda = 0.25"));
    let o = metarl(
        &[
            "study",
            "morphology",
            "--quiet",
            "--out",
            b.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sb = summary(&b);
    assert_eq!(sb["jobs"][0]["points"], job["points"]);
    assert_eq!(sb["jobs"][0]["adaptation"], job["adaptation"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "PNG signature of {}",
        path.display()
    );
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn a_figure_puts_finished_studies_of_one_experiment_side_by_side() {
    let dir = tmp("figure");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    for (env, out) in [("half-cheetah", "hc"), ("ant", "ant")] {
        tiny_study(env, &dir.join(out), &[], &dir);
    }
    let fig = dir.join("fig3.png");
    let studies = format!("{},{}", s(&dir.join("hc")), s(&dir.join("ant")));
    let o = metarl(
        &[
            "study",
            "morphology",
            "--figure",
            &s(&fig),
            "--studies",
            &studies,
            "--format",
            "json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["panels"], 2);
    // Two panels of the studies' own figure size, side by side.
    let (w, h) = png_size(&dir.join("hc/return_vs_steps.png"));
    assert_eq!(png_size(&dir.join("ant/return_vs_steps.png")), (w, h));
    assert_eq!(png_size(&fig), (2 * w, h));
    assert_eq!(
        (r["width"].as_u64(), r["height"].as_u64()),
        (Some(2 * w as u64), Some(h as u64))
    );

    // Refused: a study of the other experiment, and one with no curve yet.
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    let cfg = std::fs::read_to_string(dir.join("hc/config.toml")).unwrap();
    std::fs::write(
        other.join("config.toml"),
        cfg.replace("experiment = \"zeroshot\"", "experiment = \"multitask\""),
    )
    .unwrap();
    let o = metarl(
        &[
            "study",
            "morphology",
            "--figure",
            &s(&fig),
            "--studies",
            &format!("{studies},{}", s(&other)),
        ],
        &dir,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing to draw"));
    std::fs::copy(dir.join("hc/curve.csv"), other.join("curve.csv")).unwrap();
    let o = metarl(
        &[
            "study",
            "morphology",
            "--figure",
            &s(&fig),
            "--studies",
            &format!("{studies},{}", s(&other)),
        ],
        &dir,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("multitask") && err.contains("studies of one experiment"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_study_cell_rolls_out_its_last_evaluation_on_the_held_out_body() {
    let dir = tmp("cell-rollout");
    let study = dir.join("study");
    let st = study.to_str().unwrap();
    tiny_study("half-cheetah", &study, &[], &dir);
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(study.join("summary.json")).unwrap()).unwrap();
    let gif = dir.join("cell.gif");
    for (cell, method) in [("mql-seed1", "td3-context"), ("mtppo-seed1", "mtppo")] {
        let job = s["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|j| j["method"] == method)
            .unwrap();
        let points = job["points"].as_array().unwrap();
        // The study evaluated point p on held-out task 0 with seed derive_seed(seed, [9, p, 0])
        // and its episode e with derive_seed(that, [e]), as `--seed` and `--episode` do.
        let seed = metarl_core::derive_seed(1, &[9, points.len() as u64 - 1, 0]);
        let o = metarl(
            &[
                "env",
                "half-cheetah",
                "rollout",
                "--study",
                st,
                "--cell",
                cell,
                "--seed",
                &seed.to_string(),
                "--max-steps",
                "1000",
                "--out",
                gif.to_str().unwrap(),
                "--format",
                "json",
            ],
            &dir,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(r["steps"], 50, "{r}");
        assert_eq!(
            r["episode_return"],
            points.last().unwrap()["per_task"][0],
            "{cell}: {r}"
        );
        assert!(std::fs::read(&gif).unwrap().starts_with(b"GIF89a"));
    }
    // Unknown cells list the study's; a cell without a policy says why.
    let rollout = |cell: &str| {
        metarl(
            &[
                "env",
                "half-cheetah",
                "rollout",
                "--study",
                st,
                "--cell",
                cell,
                "--out",
                gif.to_str().unwrap(),
            ],
            &dir,
        )
    };
    let o = rollout("mql-seed4");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("mtppo-seed1, mql-seed1"));
    std::fs::remove_file(study.join("cells/mtppo-seed1.policy.safetensors")).unwrap();
    let o = rollout("mtppo-seed1");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mtppo-seed1.json") && err.contains("--resume"),
        "{err}"
    );
    let o = metarl(
        &[
            "env",
            "ant",
            "rollout",
            "--study",
            st,
            "--cell",
            "mql-seed1",
            "--out",
            "x.gif",
        ],
        &dir,
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("metarl env half-cheetah rollout"));
    let _ = std::fs::remove_dir_all(&dir);
}
