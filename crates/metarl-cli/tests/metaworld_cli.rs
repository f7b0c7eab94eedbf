//! Meta-World from the command line (feature `mujoco`): `env metaworld info` lists the tasks
//! and spaces, `render` writes a PNG or a GIF of an episode with `--set env.task=...`,
//! `train ppo --env metaworld` runs into a run folder whose policy `rollout` plays; unknown
//! task names list the known ones with exit code 2.
#![cfg(feature = "mujoco")]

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
    let d = std::env::temp_dir().join(format!("metarl-mw-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[1..4], b"PNG");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

/// Size and frame count of a GIF, read back by the `gif` decoder.
fn gif_frames(path: &Path) -> ((u16, u16), usize) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let size = (dec.width(), dec.height());
    let mut frames = 0;
    while dec.read_next_frame().unwrap().is_some() {
        frames += 1;
    }
    (size, frames)
}

#[test]
fn info_lists_the_tasks_and_spaces_and_takes_env_options() {
    let d = tmp("info");
    let v = json(&metarl(
        &["env", "metaworld", "info", "--format", "json"],
        &d,
    ));
    let names: Vec<&str> = v["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, metarl_envs::metaworld::tasks::NAMES);
    assert_eq!(v["task"], "push");
    let rand_vec: Vec<f64> = v["rand_vec"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(rand_vec.len(), 6);
    // Push's goal is the variation's goal x-y at the puck's resting height.
    assert_eq!(v["goal"][0].as_f64(), Some(rand_vec[3]));
    assert_eq!(v["goal"][1].as_f64(), Some(rand_vec[4]));
    assert_eq!(v["max_episode_steps"], 500);
    assert_eq!(
        (v["frame_skip"].as_u64(), v["timestep"].as_f64()),
        (Some(5), Some(0.0025))
    );
    assert_eq!(v["render_fps"], 80);
    assert_eq!(v["observation"].as_array().unwrap().len(), 7);
    let v = json(&metarl(
        &[
            "env",
            "metaworld",
            "info",
            "--set",
            "env.task=reach-v3",
            "--set",
            "env.variation=3",
            "--format",
            "json",
        ],
        &d,
    ));
    assert_eq!(v["task"], "reach");
    let text = String::from_utf8(metarl(&["env", "metaworld", "info"], &d).stdout).unwrap();
    assert!(
        text.contains("39 floats") && text.contains("push"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn help_lists_the_three_commands_on_one_line_each() {
    let d = tmp("help");
    let o = metarl(&["env", "metaworld", "--help"], &d);
    let text = String::from_utf8(o.stdout).unwrap();
    let listed: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .collect();
    let names: Vec<&str> = listed
        .iter()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(names, ["info", "render", "rollout", "help"], "{text}");
    assert!(listed.iter().all(|l| l.len() <= 100), "{text}");
    let env = String::from_utf8(metarl(&["env", "--help"], &d).stdout).unwrap();
    assert!(
        env.lines()
            .any(|l| l.trim_start().starts_with("metaworld ") && l.len() <= 100),
        "{env}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn unknown_tasks_and_options_are_usage_errors_naming_what_is_accepted() {
    let d = tmp("bad");
    for args in [
        &["env", "metaworld", "info", "--set", "env.task=juggle"][..],
        &[
            "env",
            "metaworld",
            "render",
            "--set",
            "env.task=juggle",
            "--output",
            "a.png",
        ],
        &[
            "train",
            "ppo",
            "--env",
            "metaworld",
            "--set",
            "env.task=juggle",
            "--total-steps",
            "64",
        ],
    ] {
        let o = metarl(args, &d);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains("juggle"), "{e}");
        for known in metarl_envs::metaworld::tasks::NAMES {
            assert!(e.contains(known), "{args:?}: {e}");
        }
    }
    let o = metarl(&["env", "metaworld", "info", "--set", "env.varation=2"], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("varation"), "{}", stderr(&o));
    let o = metarl(&["env", "metaworld", "info", "--set", "ppo.gamma=0.5"], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("env.KEY=VALUE"), "{}", stderr(&o));
    let o = metarl(&["env", "metaworld", "render", "--output", "a.jpg"], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(".png or .gif"), "{}", stderr(&o));
    let o = metarl(
        &[
            "env",
            "metaworld",
            "render",
            "--every",
            "0",
            "--steps",
            "3",
            "--output",
            "a.gif",
        ],
        &d,
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--every"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn render_writes_a_png_of_the_last_step_and_a_gif_of_the_episode() {
    let d = tmp("render");
    let png = d.join("push.png");
    let p = png.to_str().unwrap();
    let args = [
        "env",
        "metaworld",
        "render",
        "--set",
        "env.task=push",
        "--steps",
        "10",
        "--output",
        p,
        "--format",
        "json",
    ];
    let v = json(&metarl(&args, &d));
    assert_eq!(
        (
            v["task"].as_str(),
            v["frames"].as_u64(),
            v["steps"].as_u64()
        ),
        (Some("push"), Some(1), Some(10))
    );
    assert_eq!(png_size(&png), (720, 400));
    // Random actions from one seed are the same episode: the same picture.
    let first = std::fs::read(&png).unwrap();
    json(&metarl(&args, &d));
    assert_eq!(std::fs::read(&png).unwrap(), first);
    // A GIF: the start, then every 4th of 12 steps; the episode limit caps the steps.
    let gif = d.join("reach.gif");
    let g = gif.to_str().unwrap();
    let v = json(&metarl(
        &[
            "env",
            "metaworld",
            "render",
            "--set",
            "env.task=reach",
            "--set",
            "env.max_episode_steps=12",
            "--steps",
            "40",
            "--every",
            "4",
            "--output",
            g,
            "--format",
            "json",
        ],
        &d,
    ));
    assert_eq!(
        (v["steps"].as_u64(), v["frames"].as_u64()),
        (Some(12), Some(4))
    );
    assert_eq!(gif_frames(&gif), ((720, 400), 4));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn ppo_trains_on_push_and_rollout_plays_the_run() {
    let d = tmp("ppo");
    let run = d.join("run");
    let r = run.to_str().unwrap();
    let o = metarl(
        &[
            "train",
            "ppo",
            "--env",
            "metaworld",
            "--set",
            "env.task=push",
            "--total-steps",
            "512",
            "--set",
            "ppo.num_steps=256",
            "--set",
            "eval_episodes=1",
            "--seed",
            "3",
            "--quiet",
            "--format",
            "json",
            "--out",
            r,
        ],
        &d,
    );
    let summary = json(&o);
    assert_eq!(summary["iterations"], 2, "{summary}");
    let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name}: {header:?}"))
    };
    assert_eq!(rows[1][col("global_step")], "512", "{csv}");
    // The first 500-step episode ended (truncated) in the second rollout; its return is a
    // sum of rewards in [0, 10].
    let ret: f64 = rows[1][col("charts/episodic_return")].parse().unwrap();
    assert!((0.0..=5000.0).contains(&ret), "{csv}");
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("task = \"push\""), "{config}");

    let gif = d.join("rollout.gif");
    let v = json(&metarl(
        &[
            "env",
            "metaworld",
            "rollout",
            "--run",
            r,
            "--max-steps",
            "20",
            "--every",
            "5",
            "--output",
            gif.to_str().unwrap(),
            "--format",
            "json",
        ],
        &d,
    ));
    assert_eq!(
        (v["steps"].as_u64(), v["frames"].as_u64()),
        (Some(20), Some(5))
    );
    assert_eq!(gif_frames(&gif).1, 5);
    let _ = std::fs::remove_dir_all(&d);
}
