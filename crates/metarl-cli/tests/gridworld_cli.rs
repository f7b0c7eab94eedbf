//! The gridworld commands as a user runs them: output formats, run folders, pictures, config
//! errors with exit code 2 before any work, determinism.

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
    let d = std::env::temp_dir().join(format!("metarl-cli-{name}-{}", std::process::id()));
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

/// The `Commands:` section of a help text: (name, description) per line.
fn commands_of(help: &str) -> Vec<(String, String)> {
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .map(|l| {
            let l = l.trim_start();
            let (name, rest) = l.split_once(' ').unwrap_or((l, ""));
            (name.to_string(), rest.trim().to_string())
        })
        .collect()
}

#[test]
fn help_lists_every_command_with_one_line() {
    let d = tmp("help");
    // Every command, and every subcommand of the command groups, has exactly one line in the
    // listing: its name and a description that fits a 100-column terminal.
    let groups: &[(&[&str], &[&str])] = &[
        (
            &[],
            &[
                "gridworld",
                "env",
                "train",
                "eval",
                "demo",
                "bench",
                "meta-train",
                "study",
                "completions",
                "plot",
                "help",
            ],
        ),
        (
            &["gridworld"],
            &["solve", "learn", "show", "compare", "help"],
        ),
        (&["env", "reach"], &["fk", "info", "render", "help"]),
        (
            &["study"],
            &["reach-ppo", "morphology", "grasp-reach", "help"],
        ),
    ];
    for (path, expected) in groups {
        let mut args = path.to_vec();
        args.push("--help");
        let o = metarl(&args, &d);
        assert!(o.status.success(), "{args:?}");
        let text = stdout(&o);
        let listed = commands_of(&text);
        let names: Vec<&str> = listed.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(&names, expected, "{args:?} lists:\n{text}");
        for line in text
            .lines()
            .skip_while(|l| !l.starts_with("Commands:"))
            .skip(1)
            .take_while(|l| !l.trim().is_empty())
        {
            assert!(
                line.len() <= 100,
                "{args:?}: line longer than 100 columns: {line}"
            );
        }
        for (name, about) in &listed {
            assert!(
                about.split_whitespace().count() >= 3,
                "{args:?}: no description for {name}: {about:?}"
            );
        }
    }
}

#[test]
fn solve_json_has_rows_top_first_with_null_walls() {
    let d = tmp("solve");
    let o = metarl(
        &[
            "gridworld",
            "solve",
            "--scenario",
            "classic",
            "--gamma",
            "1",
            "--format",
            "json",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let rows = v["values"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows[1][1].is_null(), "the wall at (2,2) is null");
    // Top-left (1,3) in the textbook is 0.812 (+0.04 because our rewards are paid on entry).
    let tl = rows[0][0].as_f64().unwrap();
    assert!((tl - 0.852).abs() < 1e-3, "{tl}");
    assert_eq!(v["policy"][2][0], "up");
    assert!(v["policy"][0][3].is_null(), "terminal has no action");
    assert_eq!(v["q"][0][0].as_array().unwrap().len(), 4);
    let o = metarl(
        &[
            "gridworld",
            "solve",
            "--scenario",
            "cliff",
            "--method",
            "policy-iteration",
        ],
        &d,
    );
    assert!(o.status.success());
    assert!(stdout(&o).contains("cliff: V* and greedy policy"));
}

#[test]
fn learn_writes_a_complete_run_folder_and_pictures() {
    let d = tmp("learn");
    let o = metarl(
        &[
            "gridworld",
            "learn",
            "--scenario",
            "classic",
            "--episodes",
            "3000",
            "--seed",
            "3",
            "--out",
            "run",
            "--gif",
            "q.gif",
            "--png",
            "q.png",
            "--format",
            "json",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(summary["episodes"], 3000);
    assert!(summary["policy_agreement"].as_f64().unwrap() > 0.7);
    let run = d.join("run");
    for f in ["config.toml", "metrics.csv", "summary.json"] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(on_disk, summary);
    let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "episode,steps,return,length,exploration,success,max_q_error,policy_agreement"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 1000, "3000 episodes log every 3rd");
    assert!(rows.last().unwrap().starts_with("3000,"));
    // The resolved config is a valid config that reproduces the run.
    let cfg = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        cfg.contains("episodes = 3000") && cfg.contains("seed = 3") && cfg.contains("[env]"),
        "{cfg}"
    );
    let ev = metarl_records::tensorboard::find_event_file(&run).expect("event file");
    let events = metarl_records::tensorboard::read_events(&ev).unwrap();
    let returns: Vec<_> = events
        .scalars
        .iter()
        .filter(|s| s.tag == "return")
        .collect();
    assert_eq!(returns.len(), 1000);
    assert_eq!(returns.last().unwrap().step, 3000);
    let gif = std::fs::read(d.join("q.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    // One image descriptor (0x2C after a graphic control extension) per frame: 60 by default.
    let frames = gif
        .windows(3)
        .filter(|w| w[0] == 0x00 && w[1] == 0x2C)
        .count();
    assert!(frames >= 30, "only {frames} frames");
    let png = std::fs::read(d.join("q.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // Re-running into the same folder is refused rather than mixing two runs.
    let o = metarl(
        &[
            "gridworld",
            "learn",
            "--scenario",
            "classic",
            "--out",
            "run",
            "-q",
        ],
        &d,
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// Every frame of a GIF as palette indices (metarl writes full-size indexed frames).
fn gif_frames(path: &Path) -> (usize, Vec<Vec<u8>>) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let width = dec.width() as usize;
    let mut frames = Vec::new();
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!((f.left, f.top, f.width as usize), (0, 0, width));
        frames.push(f.buffer.to_vec());
    }
    (width, frames)
}

#[test]
fn the_gif_shows_q_triangles_greedy_arrows_and_the_episode_counter() {
    let d = tmp("gif");
    let o = metarl(
        &[
            "gridworld",
            "learn",
            "--scenario",
            "classic",
            "--episodes",
            "3000",
            "--seed",
            "3",
            "--out",
            "run",
            "--gif",
            "q.gif",
            "-q",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let (width, frames) = gif_frames(&d.join("q.gif"));
    assert!(frames.len() >= 30, "{} frames", frames.len());
    let (first, last) = (&frames[0], frames.last().unwrap());
    // Layout of metarl_lab::runs::gridworld::draw_q_table: 64-pixel cells under a 26-pixel header,
    // centred; palette indices are metarl_draw::canvas's (0..=200 the diverging scale, 100 zero).
    let (cell, header) = (64usize, 26usize);
    let x_off = (width - 4 * cell) / 2;
    let px = |f: &[u8], r: usize, c: usize, dx: usize, dy: usize| {
        f[(header + r * cell + dy) * width + x_off + c * cell + dx]
    };
    // A point inside each action's triangle: up, right, down, left.
    let inside = [(32, 6), (58, 32), (32, 58), (6, 32)];
    let open = [
        (0, 0),
        (0, 1),
        (0, 2),
        (1, 0),
        (1, 2),
        (2, 0),
        (2, 1),
        (2, 2),
        (2, 3),
    ];
    use metarl_draw::canvas::{GOAL, INK, PIT, SCALE_MID, WALL};
    for &(r, c) in &open {
        for (a, &(dx, dy)) in inside.iter().enumerate() {
            assert_eq!(
                px(first, r, c, dx, dy),
                SCALE_MID,
                "episode 0: Q = 0 at ({r},{c}) {a}"
            );
        }
    }
    // Learned: moving right into the +1 goal is blue (positive), right into the -1 pit red.
    assert!(
        px(last, 0, 2, 58, 32) > SCALE_MID + 20,
        "{}",
        px(last, 0, 2, 58, 32)
    );
    assert!(
        px(last, 1, 2, 58, 32) < SCALE_MID,
        "{}",
        px(last, 1, 2, 58, 32)
    );
    assert_eq!(px(last, 0, 3, 10, 10), GOAL);
    assert_eq!(px(last, 1, 3, 10, 10), PIT);
    assert_eq!(px(last, 1, 1, 32, 32), WALL);
    // Greedy arrows (ink near the cell centre): none while every Q is tied, one per open cell
    // once learned.
    let ink_near_centre = |f: &[u8], r: usize, c: usize| {
        (16..48)
            .flat_map(|dy| (16..48).map(move |dx| (dx, dy)))
            .filter(|&(dx, dy)| px(f, r, c, dx, dy) == INK)
            .count()
    };
    for &(r, c) in &open {
        assert_eq!(
            ink_near_centre(first, r, c),
            0,
            "arrow at ({r},{c}) in episode 0"
        );
        assert!(ink_near_centre(last, r, c) > 20, "no arrow at ({r},{c})");
    }
    // The episode counter in the footer changes from frame to frame.
    let footer = (header + 3 * cell + 4) * width;
    assert_ne!(&first[footer..], &last[footer..]);
    assert_ne!(&frames[1][footer..], &frames[2][footer..]);
}

#[test]
fn bad_configs_exit_2_before_any_work() {
    let d = tmp("bad");
    let cases: &[(&[&str], &str)] = &[
        (
            &["--set", "env.gamma=1.5"],
            "invalid value for `env.gamma`: 1.5 (allowed: 0 <= gamma <= 1)",
        ),
        (&["--gamma", "-0.1"], "env.gamma"),
        (&["--set", "env.gama=0.5"], "unknown key `env.gama"),
        (&["--episodes", "0"], "invalid value for `episodes`: 0"),
        (&["--alpha", "-0.5"], "learner.alpha"),
        (&["--epsilon-start", "1.5"], "exploration.epsilon_start"),
        (&["--set", "episodes=lots"], "an integer"),
        (&["--algo", "td-lambda"], "td-lambda"),
        // Clap's own error for an enumerated flag: the value and every accepted one.
        (
            &["--scenario", "maze"],
            "invalid value 'maze' for '--scenario <SCENARIO>'\n  [possible values: classic",
        ),
        (&["--set", "nokey"], "expected key=value"),
    ];
    for (args, needle) in cases {
        let mut all = vec!["gridworld", "learn", "--runs", "runs"];
        all.extend_from_slice(args);
        let o = metarl(&all, &d);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    assert!(
        !d.join("runs").exists(),
        "a run folder was created for an invalid config"
    );
    let o = metarl(&["gridworld", "learn", "--bogus-flag"], &d);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn config_files_and_map_files_work_and_fail_clearly() {
    let d = tmp("files");
    std::fs::write(
        d.join("c.toml"),
        "episodes = 200\nseed = 1\n[env]\ngamma = 0.9\n",
    )
    .unwrap();
    std::fs::write(
        d.join("m.txt"),
        "; a corridor\nslip = 0\nliving_reward = -0.1\nS..G\n.#.P\n",
    )
    .unwrap();
    let o = metarl(
        &[
            "gridworld",
            "learn",
            "--config",
            "c.toml",
            "--map",
            "m.txt",
            "--out",
            "r",
            "--format",
            "json",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let cfg = std::fs::read_to_string(d.join("r/config.toml")).unwrap();
    assert!(
        cfg.contains("slip = 0.0")
            && cfg.contains("living_reward = -0.1")
            && cfg.contains("gamma = 0.9"),
        "{cfg}"
    );
    let summary: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(summary["scenario"], "m");
    assert_eq!(summary["policy_agreement"], 1.0);
    std::fs::write(d.join("bad.toml"), "episodes = [1, 2\n").unwrap();
    let o = metarl(&["gridworld", "learn", "--config", "bad.toml"], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("bad.toml: not valid TOML"),
        "{}",
        stderr(&o)
    );
    for (map, needle) in [
        ("S..\n.G\n", "ragged row"),
        ("...\n..G\n", "0 start cells"),
        ("S.x\n", "unknown symbol 'x'"),
        ("gama = 1\nS.G\n", "unknown key `env.gama"),
    ] {
        std::fs::write(d.join("bad.txt"), map).unwrap();
        let o = metarl(&["gridworld", "show", "--map", "bad.txt"], &d);
        assert_eq!(o.status.code(), Some(2), "{map}");
        assert!(stderr(&o).contains(needle), "{map}: {}", stderr(&o));
    }
    let o = metarl(&["gridworld", "show", "--map", "missing.txt"], &d);
    assert_ne!(o.status.code(), Some(0));
    assert!(stderr(&o).contains("missing.txt"));
}

#[test]
fn show_draws_the_world() {
    let d = tmp("show");
    let o = metarl(&["gridworld", "show", "--scenario", "two-rooms"], &d);
    assert!(o.status.success());
    let text = stdout(&o);
    assert!(text.lines().next().unwrap().contains('█'));
    assert!(text.contains('S') && text.contains('G') && text.contains("gamma 0.95"));
}

#[test]
fn same_seed_same_metrics_bit_for_bit() {
    let d = tmp("det");
    for out in ["a", "b", "c"] {
        let seed = if out == "c" { "2" } else { "1" };
        let o = metarl(
            &[
                "gridworld",
                "learn",
                "--scenario",
                "cliff",
                "--episodes",
                "2000",
                "--seed",
                seed,
                "--out",
                out,
                "-q",
            ],
            &d,
        );
        assert!(o.status.success());
    }
    let read = |r: &str| std::fs::read_to_string(d.join(r).join("metrics.csv")).unwrap();
    assert_eq!(read("a"), read("b"));
    assert_ne!(read("a"), read("c"));
}

#[test]
fn compare_runs_every_strategy_and_ucb_finds_the_doorway_first() {
    let d = tmp("compare");
    let compare = |scenario: &str, seeds: &str| {
        let o = metarl(
            &[
                "gridworld",
                "compare",
                "--scenario",
                scenario,
                "--episodes",
                "300",
                "--num-seeds",
                seeds,
                "--format",
                "json",
            ],
            &d,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
        v.as_array().unwrap().clone()
    };
    let v = compare("two-rooms", "10");
    let names: Vec<_> = v
        .iter()
        .map(|x| x["strategy"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["epsilon-greedy", "boltzmann", "ucb"]);
    let f = |x: &serde_json::Value, k: &str| {
        x[k].as_f64()
            .unwrap_or_else(|| panic!("{k} missing in {x}"))
    };
    let (eps, ucb) = (&v[0], &v[2]);
    for x in &v {
        assert_eq!(x["never_found_doorway"], 0, "{x}");
        assert_eq!(x["never_succeeded"], 0, "{x}");
        assert!(
            f(x, "mean_first_doorway") <= f(x, "mean_first_success"),
            "{x}"
        );
    }
    // The seed's point: a count bonus explores systematically, so it reaches the doorway (in
    // steps and episodes) and the goal sooner than uninformed epsilon-greedy.
    assert!(
        f(ucb, "mean_steps_to_doorway") < 0.8 * f(eps, "mean_steps_to_doorway"),
        "{ucb} vs {eps}"
    );
    assert!(f(ucb, "mean_first_doorway") <= f(eps, "mean_first_doorway"));
    assert!(f(ucb, "mean_first_success") < f(eps, "mean_first_success"));
    assert!(f(ucb, "mean_episodes_to_optimal") < f(eps, "mean_episodes_to_optimal"));
    // Classic has no doorway: the doorway figures are null, not made up.
    for x in compare("classic", "1") {
        assert!(
            x["mean_first_doorway"].is_null() && x["never_found_doorway"].is_null(),
            "{x}"
        );
    }
}

#[test]
fn reach_fk_and_info() {
    let d = tmp("reach");
    let o = metarl(
        &[
            "env",
            "reach",
            "fk",
            "--joints",
            "0,-0.785398,0,-2.356194,0,1.570796,0.785398",
            "--format",
            "json",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(
        v.to_string().contains("1.23"),
        "ready-pose tip height about 1.239 m: {v}"
    );
    let o = metarl(&["env", "reach", "fk", "--joints", "0,0,0"], &d);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = metarl(&["env", "reach", "info"], &d);
    assert!(o.status.success());
}
