//! `metarl study reach-ppo`: PPO from a random initialisation on each `test` reach target,
//! success rate vs PPO iteration over the seeds 12345, 320 and 420 (the Team Grasp report's
//! "random init" curve of its Figure 2).
//!
//! Every (target, seed) pair is one [`Job`](metarl_meta::Job) with
//! [`JobOutput::Curve`](metarl_meta::JobOutput::Curve): a fresh PPO learner
//! starts from the seed's random initialisation (the same for all targets of that seed) and
//! trains on the target alone; the deterministic policy is evaluated before training and after
//! every iteration. The success rate plotted is that **deterministic evaluation**, not the
//! training episodes' success (which `metrics.csv` also records). Jobs run on a
//! [`LocalExecutor`]; a job is a pure function of its description, so the results (and every
//! file but the wall times) do not depend on the number of threads.
//!
//! The run folder holds `config.toml` (the [`StudyConfig`]), `metrics.csv` (one row per target,
//! seed and iteration), `curve.csv` (the aggregated curve), `success_vs_iteration.png` and `.svg`,
//! `summary.json` ([`StudySummary`]), `report.md` and `tb/ppo-seed<seed>/` (TensorBoard: the
//! seed's success per PPO iteration, `eval/success`).

use crate::figures::{self, XAxis};
use crate::studies::finetune::{self, fmt_iter};
pub use crate::studies::finetune::{
    Aggregate, REPORT_SEEDS, RunCurve, SUCCESS_THRESHOLD, aggregate, first_reaching,
};
use metarl_algos::ppo::PpoConfig;
use metarl_core::validate::{self, Validate, at_least};
use metarl_core::{Error, Result};
use metarl_draw::plot::{LineChart, Series};
use metarl_envs::reach::kinematics::Vec3;
use metarl_meta::{EnvSpec, InnerLearner, JobResult, LocalExecutor, PpoInner};
use metarl_records::config::Layer;
use metarl_records::run::{RunDir, RunOptions};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The study's own figure, in its folder (its SVG beside it).
pub const FIGURE: &str = "success_vs_iteration.png";
/// Names of the presets.
pub const PRESETS: [&str; 3] = ["quick", "paper", "smoke"];

/// What the study runs; `config.toml` of its run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    /// Preset it was built from.
    pub preset: String,
    /// Seeds: seed `s` draws the random initialisation; job (target `t`, seed `s`) is seeded
    /// with `derive_seed(s, [t])`.
    pub seeds: Vec<u64>,
    /// Task set of the targets (`test`: the report's 10 test targets).
    pub tasks: String,
    /// PPO iterations per (target, seed).
    pub iterations: usize,
    /// Environment copies per learner (samples per iteration = `num_envs * ppo.num_steps`).
    pub num_envs: usize,
    /// Deterministic evaluation episodes per point of a curve.
    pub eval_episodes: usize,
    /// The environment (`reach`) and its options.
    pub env: EnvSpec,
    /// PPO hyper-parameters.
    pub ppo: PpoConfig,
}

impl StudyConfig {
    /// A preset: `quick` (minutes on two cores), `paper` (the report's Table 1 budget:
    /// 1000 samples per iteration, 400 iterations, 2 epochs, minibatch 64, entropy 0.01) or
    /// `smoke` (a few iterations, for tests). Every preset runs all 10 test targets.
    pub fn preset(name: &str) -> Result<Self> {
        let base = PpoConfig::default();
        let (iterations, num_envs, ppo) = match name {
            // The budget that learns a single fixed target in `ppo_learning.rs`, shortened:
            // 4 x 256 samples per iteration (about the report's 1000), 10 epochs of 64-sample
            // minibatches.
            "quick" => (
                40,
                4,
                PpoConfig {
                    num_steps: 256,
                    update_epochs: 10,
                    num_minibatches: 16,
                    ..base
                },
            ),
            // Report Table 1 and the original code's SB3 settings; SB3 keeps the learning rate
            // constant, as the inner learner does.
            "paper" => (
                400,
                1,
                PpoConfig {
                    num_steps: 1000,
                    update_epochs: 2,
                    num_minibatches: 16,
                    ent_coef: 0.01,
                    vf_coef: 0.5,
                    learning_rate: 3e-4,
                    hidden: vec![64, 64],
                    ..base
                },
            ),
            "smoke" => (
                2,
                1,
                PpoConfig {
                    num_steps: 32,
                    update_epochs: 1,
                    num_minibatches: 1,
                    ..base
                },
            ),
            other => {
                return Err(Error::invalid(
                    "--preset",
                    format!("\"{other}\""),
                    PRESETS.join(", "),
                ));
            }
        };
        Ok(StudyConfig {
            preset: name.into(),
            seeds: REPORT_SEEDS.to_vec(),
            tasks: "test".into(),
            iterations,
            num_envs,
            // With the default reach options the start pose is fixed and distractors are not
            // observed, so every evaluation episode of a deterministic policy is the same
            // episode: one is exact. Raise it with `init_noise > 0`.
            eval_episodes: 1,
            env: EnvSpec::named("reach"),
            ppo,
        })
    }

    /// The targets of [`StudyConfig::tasks`] (a fixed set; `random` is refused).
    pub fn targets(&self) -> Result<Vec<Vec3>> {
        finetune::fixed_targets(&self.env, &self.tasks, "tasks")
    }

    fn inner(&self) -> PpoInner {
        PpoInner {
            env: self.env.clone(),
            ppo: self.ppo.clone(),
            num_envs: self.num_envs,
        }
    }
}

impl Validate for StudyConfig {
    fn validate(&self) -> Result<()> {
        if !matches!(self.env.name.as_str(), "reach" | "point3d") {
            return Err(Error::invalid("env.name", &self.env.name, "reach, point3d"));
        }
        validate::seeds("--seeds", &self.seeds)?;
        at_least("iterations", self.iterations as u64, 1)?;
        at_least("num_envs", self.num_envs as u64, 1)?;
        at_least("eval_episodes", self.eval_episodes as u64, 1)?;
        self.ppo.validate()?;
        self.env.make()?;
        self.targets().map(|_| ())
    }
}

/// `summary.json` of a study run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudySummary {
    /// `reach-ppo`.
    pub study: String,
    /// Preset.
    pub preset: String,
    /// What "success rate" means in the curve.
    pub success_measure: String,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Number of targets.
    pub targets: usize,
    /// PPO iterations per run.
    pub iterations: usize,
    /// Env steps collected per PPO iteration and run.
    pub samples_per_iteration: u64,
    /// Threshold of `iterations_to_80`.
    pub threshold: f64,
    /// First iteration at which the mean curve (over targets and seeds) reaches the threshold.
    pub iterations_to_80: Option<usize>,
    /// The same for each seed's curve (mean over targets), in seed order.
    pub iterations_to_80_per_seed: Vec<Option<usize>>,
    /// Mean evaluated success at the last iteration over targets and seeds.
    pub final_success: f64,
    /// Lowest and highest per-seed final success.
    pub final_success_seed_range: (f64, f64),
    /// Mean evaluated success before training.
    pub initial_success: f64,
    /// Training env steps over all runs (evaluation episodes not included).
    pub env_steps: u64,
    /// PPO minibatch updates over all runs.
    pub gradient_steps: u64,
    /// Wall-clock seconds of the training and evaluation.
    pub wall_seconds: f64,
    /// Worker threads used.
    pub threads: usize,
    /// Per-run figures.
    pub runs: Vec<RunCurve>,
    /// The run folder.
    pub run_dir: PathBuf,
}

/// Runs the study into a new run folder.
pub fn run(config: &StudyConfig, opts: &RunOptions) -> Result<StudySummary> {
    config.validate()?;
    let targets = config.targets()?;
    let executor = LocalExecutor::new(opts.threads)?;
    let run = RunDir::create(&opts.runs_root, "reach-ppo", opts.out.as_deref())?;
    run.write_config(config)?;
    let inner = config.inner();
    let thetas = config
        .seeds
        .iter()
        .map(|&seed| inner.initial_params(seed))
        .collect::<Result<Vec<_>>>()?;
    let jobs = finetune::jobs(
        &inner,
        &thetas.iter().collect::<Vec<_>>(),
        &config.seeds,
        &targets,
        config.iterations,
        config.eval_episodes,
    );
    if !opts.quiet {
        eprintln!(
            "reach-ppo ({}): {} targets x {} seeds, {} PPO iterations of {} samples each, on {} threads",
            config.preset,
            targets.len(),
            config.seeds.len(),
            config.iterations,
            inner.samples_per_iteration(),
            executor.threads()
        );
    }
    let started = Instant::now();
    let results =
        crate::studies::run_jobs(&executor, executor.threads(), &jobs, "runs", opts.quiet)?;
    let wall = started.elapsed().as_secs_f64();

    // results[s * T + t] belongs to seed s, target t.
    let nt = targets.len();
    let agg = aggregate(&finetune::curves(&results, config.seeds.len(), nt));
    write_outputs(&run, config, &targets, &results, &agg)?;

    let counts = finetune::total_counts(&results);
    let (env_steps, gradient_steps) = (counts.env_steps, counts.inner_gradient_steps);
    let last = |v: &[f64]| v.last().copied().unwrap_or(f64::NAN);
    let summary = StudySummary {
        study: "reach-ppo".into(),
        preset: config.preset.clone(),
        success_measure: format!(
            "deterministic policy evaluated before training and after every PPO iteration, \
             {} episode(s) per point; curve = mean over {} targets and {} seeds, band = min-max over seeds",
            config.eval_episodes,
            nt,
            config.seeds.len()
        ),
        seeds: config.seeds.clone(),
        targets: nt,
        iterations: config.iterations,
        samples_per_iteration: inner.samples_per_iteration(),
        threshold: SUCCESS_THRESHOLD,
        iterations_to_80: agg.iterations_to_80(),
        iterations_to_80_per_seed: agg.iterations_to_80_per_seed(),
        final_success: last(&agg.mean),
        final_success_seed_range: agg.final_seed_range(),
        initial_success: agg.mean.first().copied().unwrap_or(f64::NAN),
        env_steps,
        gradient_steps,
        wall_seconds: wall,
        threads: executor.threads(),
        runs: finetune::run_curves(&results, &config.seeds, &targets),
        run_dir: run.path.clone(),
    };
    run.write_summary(&summary)?;
    metarl_core::io::write_atomic_str(&run.file("report.md"), &report(config, &summary))?;
    Ok(summary)
}

/// The study's files from its results: `metrics.csv`, `curve.csv`, one TensorBoard run per
/// seed, and the figure, drawn from the `curve.csv` just written exactly as `metarl plot`
/// redraws it.
fn write_outputs(
    run: &RunDir,
    config: &StudyConfig,
    targets: &[Vec3],
    results: &[JobResult],
    agg: &Aggregate,
) -> Result<()> {
    write_metrics(run, config, targets, results)?;
    write_curve(run, agg, &config.seeds)?;
    for (&seed, success) in config.seeds.iter().zip(&agg.per_seed) {
        finetune::seed_board(run, "ppo", seed, success)?.flush()?;
    }
    let chart = chart(&run.path, XAxis::Iterations)?;
    figures::save(&[chart], None, &run.path.join(FIGURE))?;
    Ok(())
}

fn write_metrics(
    run: &RunDir,
    config: &StudyConfig,
    targets: &[Vec3],
    results: &[JobResult],
) -> Result<()> {
    let mut s = format!("{}\n", finetune::METRICS_HEADER);
    finetune::metrics_rows(&mut s, "", &config.seeds, targets, results);
    finetune::write_text(run, "metrics.csv", &s)
}

fn write_curve(run: &RunDir, agg: &Aggregate, seeds: &[u64]) -> Result<()> {
    let mut s = finetune::curve_header(seeds) + "\n";
    finetune::curve_rows(&mut s, "", agg);
    finetune::write_text(run, "curve.csv", &s)
}

/// The study's figure: mean success over targets and seeds with the min-max band over seeds,
/// from the curve of `curve.csv` ([`crate::figures`] reads it back).
pub fn plot(curve: &figures::Curve, config: &StudyConfig) -> LineChart {
    LineChart {
        title: "Reach: PPO from random init, test targets".into(),
        x_label: "PPO iteration".into(),
        y_label: "success rate".into(),
        caption: format!(
            "Success rate of the deterministic policy, mean over the test targets and {} seeds; \
             band: min-max over seeds. Dashed: the 80 % success threshold.",
            config.seeds.len()
        ),
        series: vec![Series {
            name: "random init".into(),
            x: curve.x.clone(),
            mean: curve.mean.clone(),
            lo: curve.lo.clone(),
            hi: curve.hi.clone(),
        }],
        x_range: Some((0.0, config.iterations as f64)),
        y_range: Some((0.0, 1.0)),
        h_lines: vec![(SUCCESS_THRESHOLD, "80 %".into())],
        ..LineChart::default()
    }
}

fn report(config: &StudyConfig, s: &StudySummary) -> String {
    let mut r = String::new();
    let _ = writeln!(r, "# reach-ppo ({} preset)\n", s.preset);
    let _ = writeln!(
        r,
        "PPO from a random initialisation on each of the {} `{}` reach targets, seeds {:?}; \
         {} iterations of {} samples ({} env copies x {} steps), {} epochs, {} minibatches, \
         learning rate {}, entropy coefficient {}.\n",
        s.targets,
        config.tasks,
        s.seeds,
        s.iterations,
        s.samples_per_iteration,
        config.num_envs,
        config.ppo.num_steps,
        config.ppo.update_epochs,
        config.ppo.num_minibatches,
        config.ppo.learning_rate,
        config.ppo.ent_coef
    );
    let _ = writeln!(r, "Success rate: {}.\n", s.success_measure);
    let _ = writeln!(
        r,
        "![success vs iteration](success_vs_iteration.png) ([SVG](success_vs_iteration.svg))\n"
    );
    let _ = writeln!(r, "| figure | value |\n| --- | --- |");
    let _ = writeln!(
        r,
        "| success before training | {:.0} % |",
        100.0 * s.initial_success
    );
    let _ = writeln!(
        r,
        "| iterations to 80 % (mean curve) | {} |",
        fmt_iter(s.iterations_to_80)
    );
    let per: Vec<String> = s
        .seeds
        .iter()
        .zip(&s.iterations_to_80_per_seed)
        .map(|(seed, v)| format!("{seed}: {}", fmt_iter(*v)))
        .collect();
    let _ = writeln!(r, "| iterations to 80 % per seed | {} |", per.join(", "));
    let _ = writeln!(
        r,
        "| final success (mean; seed range) | {:.0} % ({:.0}-{:.0} %) |",
        100.0 * s.final_success,
        100.0 * s.final_success_seed_range.0,
        100.0 * s.final_success_seed_range.1
    );
    let solved = s.runs.iter().filter(|c| c.final_success >= 0.5).count();
    let _ = writeln!(
        r,
        "| runs successful at the end | {solved} of {} |",
        s.runs.len()
    );
    let _ = writeln!(r, "| training env steps | {} |", s.env_steps);
    let _ = writeln!(
        r,
        "| wall time | {:.1} s on {} threads |\n",
        s.wall_seconds, s.threads
    );
    let _ = writeln!(
        r,
        "The report (Figure 2) has random initialisation reach 80 % after about 225 PPO iterations \
         of 1000 samples; compare with the `paper` preset. Per-run figures are in `summary.json`, \
         every point in `metrics.csv`, the aggregated curve in `curve.csv`."
    );
    r
}

/// `metarl study reach-ppo` as a [`Study`](crate::studies::Study).
pub struct ReachPpo;

impl crate::studies::Study for ReachPpo {
    const NAME: &'static str = "reach-ppo";
    type Config = StudyConfig;
    type Summary = StudySummary;

    fn resolve(layers: &[Layer]) -> Result<StudyConfig> {
        let (preset, rest) = crate::studies::split_preset(layers)?;
        metarl_records::config::resolve(&StudyConfig::preset(&preset)?, &rest)
    }

    fn run(config: &StudyConfig, opts: &RunOptions) -> Result<StudySummary> {
        run(config, opts)
    }

    fn run_dir(summary: &StudySummary) -> &Path {
        &summary.run_dir
    }
}

/// The study's figure from its folder's `config.toml` and `curve.csv` (x in iterations, or
/// env steps per target): what the study draws when it finishes and what `metarl plot`
/// redraws.
pub fn chart(dir: &Path, x: XAxis) -> Result<LineChart> {
    let config: StudyConfig = figures::load(dir, "reach-ppo study")?;
    let mut curves =
        figures::read_curves(&dir.join("curve.csv"), "iteration", "seed_min", "seed_max")?;
    let curve = curves.first_mut().ok_or_else(|| Error::Parse {
        path: dir.join("curve.csv"),
        what: "no rows".into(),
    })?;
    let mut chart = plot(curve, &config);
    if x == XAxis::Steps {
        let per = (config.num_envs * config.ppo.num_steps) as f64;
        figures::to_steps(std::slice::from_mut(curve), per);
        chart = plot(curve, &config);
        chart.x_label = "env steps (per target)".into();
        chart.x_range = Some((0.0, config.iterations as f64 * per));
    }
    Ok(chart)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_cover_all_test_targets_and_the_report_seeds() {
        for p in PRESETS {
            let c = StudyConfig::preset(p).unwrap();
            c.validate().unwrap();
            assert_eq!(c.targets().unwrap().len(), 10);
            assert_eq!(c.seeds, REPORT_SEEDS);
        }
        let paper = StudyConfig::preset("paper").unwrap();
        assert_eq!(paper.inner().samples_per_iteration(), 1000);
        assert_eq!(paper.iterations, 400);
        assert!(StudyConfig::preset("huge").is_err());
    }
}
