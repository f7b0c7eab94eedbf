//! `study morphology`: the study core on a fast task family (nav2d goals) learns, writes its
//! files and gives the same results whatever the thread count; on the MuJoCo bodies (feature
//! `mujoco`) the tiny preset runs end to end on the seed's variants. A study interrupted
//! mid-cell and resumed writes the files of an uninterrupted one.

use metarl_core::{ActionRef, Env, Result, Task, derive_seed};
use metarl_lab::studies::morphology::{self, MorphologyConfig, MorphologyOptions, TaskSplit};
use metarl_records::run::RunOptions;
use std::path::{Path, PathBuf};

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metarl-morph-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(dir: &Path, threads: usize) -> MorphologyOptions {
    MorphologyOptions::new(RunOptions::new(
        dir.to_path_buf(),
        Some(dir.to_path_buf()),
        threads,
        true,
    ))
}

fn nav(task: &Task) -> Result<Box<dyn Env>> {
    let mut e = metarl_envs::registry::make("nav2d", &toml::Table::new())?;
    e.set_task(task)?;
    Ok(e)
}

fn goal(x: f64, y: f64) -> Task {
    Task::Goal {
        position: vec![x, y],
    }
}

#[test]
fn mtppo_learns_in_the_study_and_results_do_not_depend_on_threads() {
    let mut c = MorphologyConfig::preset("smoke", "half-cheetah", "multitask").unwrap();
    c.seeds = vec![1, 2];
    c.methods = vec!["mtppo".into()];
    c.total_steps = 24576;
    c.eval_every = 8192;
    c.max_episode_steps = 100;
    c.mtppo.ppo.num_steps = 256;
    c.mtppo.ppo.num_minibatches = 4;
    c.mtppo.ppo.update_epochs = 4;
    c.mtppo.ppo.hidden = vec![32, 32];
    c.mtppo.envs_per_task = 2;
    c.mtppo.task_id = true;
    let split = TaskSplit::multitask(vec![goal(0.4, 0.3), goal(-0.3, 0.4)]);
    let a = tmp("a");
    let s1 = morphology::run_with(&c, &split, &nav, &opts(&a, 1)).unwrap();
    let b = tmp("b");
    let s2 = morphology::run_with(&c, &split, &nav, &opts(&b, 2)).unwrap();
    for (x, y) in s1.jobs.iter().zip(&s2.jobs) {
        // Compared as JSON: the first point's training return is NaN (no episodes yet).
        assert_eq!(
            serde_json::to_string(&x.points).unwrap(),
            serde_json::to_string(&y.points).unwrap()
        );
    }
    assert_eq!(
        std::fs::read_to_string(a.join("metrics.csv")).unwrap(),
        std::fs::read_to_string(b.join("metrics.csv")).unwrap()
    );
    for f in [
        "config.toml",
        "metrics.csv",
        "curve.csv",
        "return_vs_steps.png",
        "return_vs_steps.svg",
        "summary.json",
        "report.md",
    ] {
        assert!(a.join(f).exists(), "{f}");
    }
    let r = &s1.results[0];
    let steps: Vec<u64> = s1.curves[0].env_steps.clone();
    assert_eq!(steps, vec![0, 8192, 16384, 24576]);
    println!("{r:?}");
    assert!(
        r.final_return > r.initial_return + 10.0,
        "MT-PPO did not learn: {r:?}"
    );
    let report = std::fs::read_to_string(a.join("report.md")).unwrap();
    assert!(
        report.contains("MT-PPO") && report.contains("does not include both"),
        "{report}"
    );
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

/// `summary.json` without what depends on the clock, the thread count or the folder.
fn summary_without_wall_times(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let o = v.as_object_mut().unwrap();
    for k in ["wall_seconds", "threads", "run_dir"] {
        o.remove(k).unwrap();
    }
    for r in o["results"].as_array_mut().unwrap() {
        let r = r.as_object_mut().unwrap();
        r.remove("wall_seconds").unwrap();
        r.remove("steps_per_second").unwrap();
    }
    for j in o["jobs"].as_array_mut().unwrap() {
        j.as_object_mut().unwrap().remove("wall_seconds").unwrap();
    }
    v
}

/// `report.md` without the wall-time and steps/s columns of its results table.
fn report_without_wall_times(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("report.md"))
        .unwrap()
        .lines()
        .map(|l| {
            if l.starts_with("| ") && l.matches('|').count() == 8 {
                l.split('|').take(6).collect::<Vec<_>>().join("|")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn assert_same_study(a: &Path, b: &Path) {
    for f in [
        "config.toml",
        "metrics.csv",
        "curve.csv",
        "return_vs_steps.png",
        "return_vs_steps.svg",
    ] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
    assert_eq!(summary_without_wall_times(a), summary_without_wall_times(b));
    assert_eq!(report_without_wall_times(a), report_without_wall_times(b));
}

#[test]
fn a_cell_killed_before_its_first_checkpoint_shows_as_started_and_starts_over() {
    let mut c = MorphologyConfig::preset("smoke", "half-cheetah", "zeroshot").unwrap();
    c.seeds = vec![1];
    c.total_steps = 768;
    let split = TaskSplit::zeroshot(vec![goal(0.4, 0.3), goal(-0.3, 0.4)], goal(0.1, 0.5));
    let full = tmp("first-full");
    morphology::run_with(&c, &split, &nav, &opts(&full, 1)).unwrap();
    // The first checkpoint comes at 384 steps: stop both cells well before it.
    let cut = tmp("first-cut");
    let mut o = opts(&cut, 1);
    o.run.stop_after = Some(100);
    morphology::run_with(&c, &split, &nav, &o).unwrap_err();
    assert!(!cut.join("cells/mql-seed1.safetensors").exists());
    let st = morphology::status(&cut).unwrap();
    assert_eq!(st.len(), 2);
    for c in &st {
        assert_eq!(c.state, "started", "{c:?}");
        assert_eq!(
            (c.env_steps, c.eval_return, c.eta_seconds),
            (0, None, None),
            "{c:?}"
        );
    }
    o.resume = true;
    o.run.stop_after = None;
    morphology::run_with(&c, &split, &nav, &o).unwrap();
    assert_same_study(&full, &cut);
    assert!(
        morphology::status(&cut)
            .unwrap()
            .iter()
            .all(|c| c.state == "done")
    );
}

#[test]
fn a_study_killed_mid_cell_resumes_to_the_same_files() {
    let mut c = MorphologyConfig::preset("smoke", "half-cheetah", "zeroshot").unwrap();
    c.seeds = vec![1, 2];
    c.total_steps = 1152;
    let split = TaskSplit::zeroshot(vec![goal(0.4, 0.3), goal(-0.3, 0.4)], goal(0.1, 0.5));
    let full = tmp("full");
    let full_summary = morphology::run_with(&c, &split, &nav, &opts(&full, 2)).unwrap();
    // Cells checkpoint at 384 and 768 steps: stop (as if killed) between checkpoints, twice.
    let cut = tmp("cut");
    let mut o = opts(&cut, 2);
    o.run.stop_after = Some(500);
    let e = morphology::run_with(&c, &split, &nav, &o).unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");
    assert!(cut.join("cells/mql-seed1.safetensors").is_file());
    assert!(!cut.join("summary.json").exists());
    // A running cell plays its learner as of its last checkpoint (384 steps).
    for cell in ["mtppo-seed1", "mql-seed1"] {
        let (_, mut policy, source) =
            morphology::load_cell_policy_with(&cut, cell, &split, &nav, 0).unwrap();
        assert_eq!((source.finished, source.env_steps), (false, 384), "{cell}");
        assert_eq!(policy.act(&[0.0; 2]).unwrap().len(), 2, "{cell}");
    }
    // `--status` reads where the cells stand from their checkpoints' headers.
    let st = morphology::status(&cut).unwrap();
    let cells: Vec<&str> = st.iter().map(|c| c.cell.as_str()).collect();
    assert_eq!(
        cells,
        ["mtppo-seed1", "mtppo-seed2", "mql-seed1", "mql-seed2"]
    );
    for c in &st {
        assert_eq!(c.state, "running", "{c:?}");
        assert!(c.env_steps > 0 && c.env_steps <= 500, "{c:?}");
        assert_eq!(c.total_steps, 1152);
        assert!(c.eval_return.is_some_and(f64::is_finite), "{c:?}");
        assert_eq!(
            c.adapted_return.is_some(),
            c.cell.starts_with("mql"),
            "{c:?}"
        );
        let eta = c.eta_seconds.unwrap();
        let per_step = c.wall_seconds / c.env_steps as f64;
        assert!(
            (eta - per_step * (1152 - c.env_steps) as f64).abs() < 1e-9,
            "{c:?}"
        );
    }
    // The figure of the running study draws its cells' curves as far as their checkpoints:
    // exactly the uninterrupted study's curves up to 384 steps, both seeds of every method.
    let so_far: Vec<morphology::JobCurve> = full_summary
        .jobs
        .iter()
        .map(|j| {
            let mut j = j.clone();
            j.points.retain(|p| p.env_steps <= 384);
            j
        })
        .collect();
    let chart = morphology::interim_plot(&c, &so_far);
    assert_eq!(chart.series.len(), 3);
    for s in &chart.series {
        assert_eq!(s.x, [0.0, 384.0], "{}", s.name);
    }
    assert!(chart.title.ends_with("in progress"), "{}", chart.title);
    // How far each method is goes in the caption under the chart.
    assert!(
        chart.caption.ends_with(
            "So far: MT-PPO 2/2 seeds to 384, MQL 2/2 seeds to 384, TD3-context 2/2 seeds to 384."
        ),
        "{}",
        chart.caption
    );
    let want = metarl_draw::plot::render_svg(std::slice::from_ref(&chart)).unwrap();
    let fig = morphology::figure(std::slice::from_ref(&cut)).unwrap();
    assert!(
        metarl_draw::plot::render_svg(&fig).unwrap() == want,
        "the running study's figure differs"
    );
    // Starting it again instead of resuming is refused with the way out.
    let e = morphology::run_with(&c, &split, &nav, &opts(&cut, 1)).unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");
    o.resume = true;
    o.run.stop_after = Some(900);
    morphology::run_with(&c, &split, &nav, &o).unwrap_err();
    // A resumed study keeps its config.
    let mut other = c.clone();
    other.total_steps = 2000;
    let e = morphology::run_with(&other, &split, &nav, &o).unwrap_err();
    assert!(e.to_string().contains("another configuration"), "{e}");
    // The rest on another thread count.
    o.run.stop_after = None;
    o.run.threads = 1;
    let summary = morphology::run_with(&c, &split, &nav, &o).unwrap();
    assert_same_study(&full, &cut);
    // Finished, every cell reports its curves' last evaluation.
    let st = morphology::status(&cut).unwrap();
    for job in &summary.jobs {
        let family = if job.method == "mtppo" {
            "mtppo"
        } else {
            "mql"
        };
        let cell = format!("{family}-seed{}", job.seed);
        let c = st.iter().find(|c| c.cell == cell).unwrap();
        let last = job.points.last().unwrap();
        assert_eq!(c.state, "done");
        assert_eq!(c.env_steps, last.env_steps);
        assert_eq!(c.eta_seconds, None);
        let shown = if job.method == "mql" {
            c.adapted_return
        } else {
            c.eval_return
        };
        assert_eq!(shown, Some(last.eval_return), "{}", job.method);
    }
    // Finished cells keep their curves and drop their checkpoints; resuming a finished study
    // only rewrites its files.
    assert!(cut.join("cells/mtppo-seed2.json").is_file());
    assert!(!cut.join("cells/mql-seed1.safetensors").exists());
    morphology::run_with(&c, &split, &nav, &o).unwrap();
    assert_same_study(&full, &cut);
    // Every finished cell kept its trained policy, and it plays the episode of the study's
    // last evaluation to the same return, whether the cell was killed twice or not.
    for job in summary.jobs.iter().filter(|j| j.method != "mql") {
        let family = if job.method == "mtppo" {
            "mtppo"
        } else {
            "mql"
        };
        let cell = format!("{family}-seed{}", job.seed);
        for dir in [&full, &cut] {
            let (_, mut policy, source) =
                morphology::load_cell_policy_with(dir, &cell, &split, &nav, 0).unwrap();
            assert_eq!(policy.family(), family);
            assert!(source.finished);
            assert_eq!(source.env_steps, job.points.last().unwrap().env_steps);
            let point = job.points.len() as u64 - 1;
            let seed = derive_seed(derive_seed(job.seed, &[9, point, 0]), &[0]);
            let mut env = nav(&split.eval[0]).unwrap();
            let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
            let mut next = obs.clone();
            env.reset(Some(seed), &mut obs).unwrap();
            policy.reset();
            let mut ret = 0.0;
            for _ in 0..c.max_episode_steps {
                let a = policy.act(&obs).unwrap();
                let info = env.step(ActionRef::Continuous(&a), &mut next).unwrap();
                ret += info.reward;
                policy.record(&a, info.reward, &obs);
                std::mem::swap(&mut obs, &mut next);
                if info.done() {
                    break;
                }
            }
            // TD3-context is the MQL cell's meta-trained policy, evaluated unadapted.
            let want = job.points.last().unwrap().per_task[0];
            assert_eq!(ret, want, "{} in {}", job.method, dir.display());
        }
    }
    let e = morphology::load_cell_policy_with(&cut, "mql-seed9", &split, &nav, 0)
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("mtppo-seed1, mtppo-seed2, mql-seed1"),
        "{e}"
    );
    let e = morphology::load_cell_policy_with(&cut, "mql-seed1", &split, &nav, 1)
        .err()
        .unwrap();
    assert!(e.to_string().contains("--task"), "{e}");
    assert_eq!(
        morphology::load_config(&cut).unwrap(),
        c,
        "config.toml round trip"
    );
    std::fs::remove_dir_all(&full).unwrap();
    std::fs::remove_dir_all(&cut).unwrap();
}

/// The one event file in `dir/tb/<run>`.
fn board(dir: &Path, run: &str) -> metarl_records::tensorboard::EventFile {
    let d = dir.join("tb").join(run);
    let files: Vec<PathBuf> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let ev = metarl_records::tensorboard::read_events(&files[0]).unwrap();
    assert_eq!(ev.file_version.as_deref(), Some("brain.Event:2"));
    ev
}

/// Every scalar but its wall time.
fn values(ev: &metarl_records::tensorboard::EventFile) -> Vec<(String, i64, f32)> {
    ev.scalars
        .iter()
        .map(|s| (s.tag.clone(), s.step, s.value))
        .collect()
}

#[test]
fn tensorboard_runs_follow_the_curves_through_kills_and_resumes() {
    let mut c = MorphologyConfig::preset("smoke", "half-cheetah", "zeroshot").unwrap();
    c.seeds = vec![1];
    c.total_steps = 1152;
    let split = TaskSplit::zeroshot(vec![goal(0.4, 0.3), goal(-0.3, 0.4)], goal(0.1, 0.5));
    let runs = ["mtppo-seed1", "mql-seed1", "td3-context-seed1"];
    let full = tmp("tb-full");
    let s = morphology::run_with(&c, &split, &nav, &opts(&full, 2)).unwrap();
    assert_eq!(s.jobs.len(), runs.len());
    for job in &s.jobs {
        let run = format!("{}-seed{}", job.method, job.seed);
        let b = board(&full, &run);
        let at = |f: fn(&morphology::EvalPoint) -> f64| -> Vec<(i64, f32)> {
            job.points
                .iter()
                .filter(|p| f(p).is_finite())
                .map(|p| (p.env_steps as i64, f(p) as f32))
                .collect()
        };
        assert_eq!(b.series("eval/return"), at(|p| p.eval_return), "{run}");
        assert_eq!(
            b.series("eval/return_task0"),
            at(|p| p.per_task[0]),
            "{run}"
        );
        // No training episode has finished at the first point: that NaN is left out.
        let train = b.series("train/episode_return");
        assert_eq!(train, at(|p| p.train_return), "{run}");
        assert!(train.len() < job.points.len(), "{run}");
        // Only the adapted curve has adaptation figures, one per evaluation.
        let lambda = b.series("adapt/lambda");
        if job.method == "mql" {
            let want: Vec<(i64, f32)> = job
                .points
                .iter()
                .zip(&job.adaptation)
                .map(|(p, a)| (p.env_steps as i64, a.lambda as f32))
                .collect();
            assert_eq!(lambda, want);
            // Before training there is no meta-training data to weigh: no ESS (NaN) then.
            let ess = job.adaptation.iter().filter(|a| a.ess.is_finite()).count();
            assert!(ess + 1 >= job.points.len(), "{:?}", job.adaptation);
            assert_eq!(b.series("adapt/ess").len(), ess);
        } else {
            assert!(lambda.is_empty(), "{run}");
        }
    }
    // Killed after an evaluation it had not checkpointed (cells checkpoint every second
    // evaluation: at 384 steps, not at 768), then resumed: the boards show every evaluation
    // once, as an uninterrupted study's do.
    let cut = tmp("tb-cut");
    let mut o = opts(&cut, 2);
    o.checkpoint_every = 2;
    o.run.stop_after = Some(900);
    morphology::run_with(&c, &split, &nav, &o).unwrap_err();
    for run in runs {
        let steps: Vec<i64> = board(&cut, run)
            .series("eval/return")
            .iter()
            .map(|p| p.0)
            .collect();
        assert_eq!(
            steps,
            [0, 384, 768],
            "{run}: the boards show work past the checkpoint"
        );
    }
    o.resume = true;
    o.run.stop_after = None;
    morphology::run_with(&c, &split, &nav, &o).unwrap();
    for run in runs {
        assert_eq!(
            values(&board(&cut, run)),
            values(&board(&full, run)),
            "{run}"
        );
    }
    // A finished study without boards (from a version before them) gets them on resume.
    std::fs::remove_dir_all(full.join("tb")).unwrap();
    let mut o = opts(&full, 1);
    o.resume = true;
    morphology::run_with(&c, &split, &nav, &o).unwrap();
    for run in runs {
        assert_eq!(
            values(&board(&full, run)),
            values(&board(&cut, run)),
            "{run}"
        );
    }
    std::fs::remove_dir_all(&full).unwrap();
    std::fs::remove_dir_all(&cut).unwrap();
}

#[test]
fn configs_are_checked_before_work() {
    let e = MorphologyConfig::preset("quick", "hopper", "multitask").unwrap_err();
    assert!(e.to_string().contains("hopper"), "{e}");
    let e = MorphologyConfig::preset("quick", "ant", "fewshot").unwrap_err();
    assert!(e.to_string().contains("fewshot"), "{e}");
    let e = MorphologyConfig::preset("huge", "ant", "zeroshot").unwrap_err();
    assert!(e.to_string().contains("quick, paper, smoke"), "{e}");
    let mut c = MorphologyConfig::preset("smoke", "ant", "zeroshot").unwrap();
    c.mtppo.task_id = true;
    let d = tmp("bad");
    let e = morphology::run_with(
        &c,
        &TaskSplit::zeroshot(vec![goal(0.1, 0.1)], goal(0.2, 0.2)),
        &nav,
        &opts(&d, 1),
    )
    .unwrap_err();
    assert!(e.to_string().contains("mtppo.task_id"), "{e}");
    assert!(!d.exists());
    let mut c = MorphologyConfig::preset("smoke", "ant", "zeroshot").unwrap();
    c.methods = vec!["sac".into()];
    use metarl_core::validate::Validate;
    assert!(c.validate().unwrap_err().to_string().contains("sac"));
    for p in morphology::PRESETS {
        for env in morphology::ENVS {
            for x in morphology::EXPERIMENTS {
                MorphologyConfig::preset(p, env, x)
                    .unwrap()
                    .validate()
                    .unwrap();
            }
        }
    }
}

#[cfg(feature = "mujoco")]
#[test]
fn tiny_zeroshot_on_the_cheetah_runs_on_the_seed_variants() {
    use metarl_envs::mujoco::{BodyKind, tasks::zero_shot_split};
    let c = MorphologyConfig::preset("smoke", "half-cheetah", "zeroshot").unwrap();
    let d = tmp("cheetah");
    let s = morphology::run(&c, &opts(&d, 2)).unwrap();
    let (train, held) = zero_shot_split(BodyKind::HalfCheetah);
    assert_eq!(s.split.train, train);
    assert_eq!(s.split.eval, vec![held]);
    assert_eq!(s.jobs.len(), c.methods.len() * 3);
    assert_eq!(c.methods, vec!["mtppo", "mql", "td3-context"]);
    let names: Vec<&str> = s.results.iter().map(|r| r.method.as_str()).collect();
    assert_eq!(names, c.methods);
    for j in s.jobs.iter().filter(|j| j.method == "mql") {
        // One adaptation per evaluation point (one held-out task).
        assert_eq!(j.adaptation.len(), j.points.len());
        // Before training there is no meta-training data: lambda falls back to 0.1.
        assert!(j.adaptation[0].ess.is_nan() && j.adaptation[0].lambda == 0.1);
        assert!(
            j.adaptation[1..]
                .iter()
                .all(|a| a.ess > 0.0 && a.ess <= 1.0),
            "{:?}",
            j.adaptation
        );
    }
    let report = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(report.contains("Agreement"), "{report}");
    for j in &s.jobs {
        assert_eq!(j.points.first().unwrap().env_steps, 0);
        assert!(j.points.iter().all(|p| p.eval_return.is_finite()));
    }
    assert!(d.join("return_vs_steps.png").exists());
    assert!(d.join("return_vs_steps.svg").exists());
    // The combined figure redraws each study's panel from its curve.csv: the same drawing as
    // the study's own figure from its summary's curves, once per study, side by side.
    let panel = morphology::plot(&c, &s.curves);
    let fig = morphology::figure(&[d.clone(), d.clone()]).unwrap();
    let svg =
        |charts: &[metarl_draw::plot::LineChart]| metarl_draw::plot::render_svg(charts).unwrap();
    assert!(
        svg(&fig) == svg(&[panel.clone(), panel.clone()]),
        "the combined figure differs"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("return_vs_steps.svg")).unwrap(),
        svg(&[panel])
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_mql_bench_counts_its_steps_and_fingerprints_the_result() {
    let c = MorphologyConfig::preset("smoke", "half-cheetah", "multitask").unwrap();
    let split = TaskSplit::multitask(vec![goal(0.4, 0.3), goal(-0.3, 0.4), goal(0.1, 0.5)]);
    let a = morphology::bench_mql(&c, &split, &nav, 60).unwrap();
    assert_eq!(a.steps, 60);
    assert!(a.steps_per_second > 0.0 && a.updates_per_second > 0.0);
    assert_eq!(a.params_fingerprint.len(), 16);
    // Same settings, same bits: what a faster kernel is checked against.
    let b = morphology::bench_mql(&c, &split, &nav, 60).unwrap();
    assert_eq!(a.params_fingerprint, b.params_fingerprint);
    let longer = morphology::bench_mql(&c, &split, &nav, 61).unwrap();
    assert_ne!(a.params_fingerprint, longer.params_fingerprint);
}
