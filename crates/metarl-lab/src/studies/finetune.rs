//! The fine-tuning stage the reach studies share: PPO from a given initialisation on each target
//! of a fixed task set, for each seed, with the deterministic policy evaluated before training
//! and after every iteration; the curves aggregated over targets and seeds; and the CSV files
//! that record them.
//!
//! Job (seed `s`, target `t`) is seeded with `derive_seed(s, [t])` whatever initialisation it
//! starts from, so two methods fine-tuned on the same seeds face the same rollout noise streams
//! and minibatch orders: only their starting parameters differ.

use metarl_core::{Error, Result, derive_seed};
use metarl_envs::reach::tasks::{self, ReachTasks};
use metarl_envs::reach::{ReachConfig, kinematics::Vec3};
use metarl_meta::{Counts, EnvSpec, InnerConfig, Job, JobOutput, JobResult, MetaParams, PpoInner};
use metarl_records::run::{BOARD, RunDir};
use metarl_records::tensorboard::EventWriter;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The report's evaluation seeds.
pub const REPORT_SEEDS: [u64; 3] = [12345, 320, 420];
/// Success rate a curve must reach for "iterations to 80 %".
pub const SUCCESS_THRESHOLD: f64 = 0.8;

/// The reach options of `env` without `target` (each job sets its own).
pub fn reach_config(env: &EnvSpec) -> Result<ReachConfig> {
    let mut opts = env.options.clone();
    opts.remove("target");
    toml::Value::Table(opts)
        .try_into()
        .map_err(|e: toml::de::Error| Error::Usage(format!("[env] options of `reach`: {e}")))
}

/// The targets of a fixed reach task set (`train`, `test` or a target file; `random` is
/// refused: a study compares methods on the same goals). `key` names the setting in errors.
pub fn fixed_targets(env: &EnvSpec, spec: &str, key: &str) -> Result<Vec<Vec3>> {
    let cfg = reach_config(env)?;
    match ReachTasks::resolve(spec, &cfg)? {
        ReachTasks::Fixed { targets, .. } => Ok(targets),
        ReachTasks::Random(_) => Err(Error::invalid(
            key,
            "\"random\"",
            "a fixed task set (train, test or a target file)",
        )),
    }
}

/// The fine-tuning jobs of one initialisation per seed: `thetas[s]` fine-tuned on every target
/// for `iterations` PPO iterations. Order: seed-major, target-minor (`s * targets.len() + t`).
pub fn jobs(
    inner: &PpoInner,
    thetas: &[&MetaParams],
    seeds: &[u64],
    targets: &[Vec3],
    iterations: usize,
    eval_episodes: usize,
) -> Vec<Job> {
    let mut jobs = Vec::with_capacity(seeds.len() * targets.len());
    for (&seed, theta) in seeds.iter().zip(thetas) {
        for (t, target) in targets.iter().enumerate() {
            jobs.push(Job {
                params: (*theta).clone(),
                task: tasks::goal_task(*target),
                config: InnerConfig::Ppo(inner.clone()),
                budget: iterations,
                output: JobOutput::Curve {
                    episodes: eval_episodes,
                },
                seed: derive_seed(seed, &[t as u64]),
            });
        }
    }
    jobs
}

/// The evaluation curves of seed-major results, `[seed][target][point]`.
pub fn curves(results: &[JobResult], seeds: usize, targets: usize) -> Vec<Vec<Vec<f64>>> {
    (0..seeds)
        .map(|s| {
            (0..targets)
                .map(|t| results[s * targets + t].eval_success.clone())
                .collect()
        })
        .collect()
}

/// Work of a set of jobs.
pub fn total_counts(results: &[JobResult]) -> Counts {
    let mut c = Counts::default();
    for r in results {
        c.add(&r.counts);
    }
    c
}

/// One (target, seed) learning curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunCurve {
    /// Index into the task set.
    pub target_index: usize,
    /// The target (m).
    pub target: Vec3,
    /// Seed.
    pub seed: u64,
    /// First iteration whose evaluation reaches [`SUCCESS_THRESHOLD`] (0: before training).
    pub iterations_to_80: Option<usize>,
    /// Evaluated success at the last iteration.
    pub final_success: f64,
}

/// Per-run figures of seed-major results.
pub fn run_curves(results: &[JobResult], seeds: &[u64], targets: &[Vec3]) -> Vec<RunCurve> {
    let nt = targets.len();
    (0..seeds.len())
        .flat_map(|s| (0..nt).map(move |t| (s, t)))
        .map(|(s, t)| {
            let c = &results[s * nt + t].eval_success;
            RunCurve {
                target_index: t,
                target: targets[t],
                seed: seeds[s],
                iterations_to_80: first_reaching(c, SUCCESS_THRESHOLD),
                final_success: c.last().copied().unwrap_or(f64::NAN),
            }
        })
        .collect()
}

/// The curve of mean success per iteration with its spread over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Aggregate {
    /// Iterations 0..=N.
    pub iteration: Vec<f64>,
    /// Mean over targets and seeds.
    pub mean: Vec<f64>,
    /// Lowest per-seed mean (over targets).
    pub seed_min: Vec<f64>,
    /// Highest per-seed mean.
    pub seed_max: Vec<f64>,
    /// Standard deviation of the per-seed means.
    pub seed_std: Vec<f64>,
    /// Each seed's mean over targets, `[seed][iteration]`.
    pub per_seed: Vec<Vec<f64>>,
}

impl Aggregate {
    /// The mean curve's value at `iteration` (NaN past its end).
    pub fn at(&self, iteration: usize) -> f64 {
        self.mean.get(iteration).copied().unwrap_or(f64::NAN)
    }

    /// First iteration at which the mean curve reaches [`SUCCESS_THRESHOLD`].
    pub fn iterations_to_80(&self) -> Option<usize> {
        first_reaching(&self.mean, SUCCESS_THRESHOLD)
    }

    /// The same for each seed's curve, in seed order.
    pub fn iterations_to_80_per_seed(&self) -> Vec<Option<usize>> {
        self.per_seed
            .iter()
            .map(|s| first_reaching(s, SUCCESS_THRESHOLD))
            .collect()
    }

    /// Each seed's last value.
    pub fn final_per_seed(&self) -> Vec<f64> {
        self.per_seed
            .iter()
            .map(|s| s.last().copied().unwrap_or(f64::NAN))
            .collect()
    }

    /// Lowest and highest per-seed final value.
    pub fn final_seed_range(&self) -> (f64, f64) {
        let f = self.final_per_seed();
        (
            f.iter().copied().fold(f64::INFINITY, f64::min),
            f.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    }
}

/// Aggregates evaluation curves `curves[seed][target][iteration]`. The spread is over seeds
/// of the mean over targets: each (target, seed) point is a 0/1 success with the default
/// options, so a spread over single runs would always span 0 to 1 and say nothing.
pub fn aggregate(curves: &[Vec<Vec<f64>>]) -> Aggregate {
    let len = curves.iter().flatten().map(Vec::len).min().unwrap_or(0);
    let per_seed: Vec<Vec<f64>> = curves
        .iter()
        .map(|targets| {
            (0..len)
                .map(|i| targets.iter().map(|c| c[i]).sum::<f64>() / targets.len().max(1) as f64)
                .collect()
        })
        .collect();
    let k = per_seed.len().max(1) as f64;
    let col = |i: usize| per_seed.iter().map(move |s| s[i]);
    let mean: Vec<f64> = (0..len).map(|i| col(i).sum::<f64>() / k).collect();
    Aggregate {
        iteration: (0..len).map(|i| i as f64).collect(),
        seed_min: (0..len)
            .map(|i| col(i).fold(f64::INFINITY, f64::min))
            .collect(),
        seed_max: (0..len)
            .map(|i| col(i).fold(f64::NEG_INFINITY, f64::max))
            .collect(),
        seed_std: (0..len)
            .map(|i| (col(i).map(|v| (v - mean[i]).powi(2)).sum::<f64>() / k).sqrt())
            .collect(),
        mean,
        per_seed,
    }
}

/// First index whose value reaches `threshold`.
pub fn first_reaching(curve: &[f64], threshold: f64) -> Option<usize> {
    curve.iter().position(|v| *v >= threshold - 1e-12)
}

/// Header of the per-point metrics rows written by [`metrics_rows`].
pub const METRICS_HEADER: &str = "target_index,target_x,target_y,target_z,seed,iteration,eval_success,eval_return,train_success,train_return,train_episodes";

/// Starts the TensorBoard run `tb/<name>-seed<seed>` of a study (replacing one left there)
/// with the seed's fine-tuning curve `success` (mean over targets per PPO iteration) as
/// `eval/success`; the caller may add more scalars before dropping it.
pub fn seed_board(run: &RunDir, name: &str, seed: u64, success: &[f64]) -> Result<EventWriter> {
    let mut w = EventWriter::replace(&run.file(BOARD).join(format!("{name}-seed{seed}")))?;
    for (i, v) in success.iter().enumerate() {
        w.add_scalar("eval/success", i as i64, *v as f32)?;
    }
    Ok(w)
}

/// Appends one row per seed-major result and evaluation point to `out`, each starting with
/// `prefix` (e.g. `"maml,"` for a method column, or empty).
pub fn metrics_rows(
    out: &mut String,
    prefix: &str,
    seeds: &[u64],
    targets: &[Vec3],
    results: &[JobResult],
) {
    let nt = targets.len();
    let opt = metarl_records::metrics::csv_opt;
    for (j, r) in results.iter().enumerate() {
        let (si, t) = (j / nt, j % nt);
        let p = targets[t];
        for (i, (succ, ret)) in r.eval_success.iter().zip(&r.eval_return).enumerate() {
            // Iteration 0 is the evaluation before training: no training episodes yet.
            let tr = i.checked_sub(1).and_then(|k| r.iterations.get(k));
            let _ = writeln!(
                out,
                "{prefix}{t},{},{},{},{},{i},{succ},{ret},{},{},{}",
                p[0],
                p[1],
                p[2],
                seeds[si],
                opt(tr.and_then(|x| x.success_rate)),
                opt(tr.and_then(|x| x.mean_return)),
                opt(tr.map(|x| x.episodes as f64))
            );
        }
    }
}

/// Header of the aggregated-curve rows written by [`curve_rows`].
pub fn curve_header(seeds: &[u64]) -> String {
    let mut s = String::from("iteration,mean,seed_min,seed_max,seed_std");
    for seed in seeds {
        let _ = write!(s, ",seed_{seed}");
    }
    s
}

/// Appends the aggregated curve, one row per iteration, each starting with `prefix`.
pub fn curve_rows(out: &mut String, prefix: &str, agg: &Aggregate) {
    let num = metarl_records::metrics::csv_number;
    for i in 0..agg.mean.len() {
        let _ = write!(
            out,
            "{prefix}{i},{},{},{},{}",
            num(agg.mean[i]),
            num(agg.seed_min[i]),
            num(agg.seed_max[i]),
            num(agg.seed_std[i])
        );
        for per in &agg.per_seed {
            let _ = write!(out, ",{}", num(per[i]));
        }
        out.push('\n');
    }
}

/// Writes `text` to `name` in the run folder (atomically).
pub fn write_text(run: &RunDir, name: &str, text: &str) -> Result<()> {
    metarl_core::io::write_atomic_str(&run.file(name), text)
}

/// "not reached" or the iteration.
pub fn fmt_iter(v: Option<usize>) -> String {
    v.map_or_else(|| "not reached".into(), |i| i.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aggregate_spreads_over_seeds_of_target_means() {
        // Two seeds, two targets, three points.
        let curves = vec![
            vec![vec![0.0, 1.0, 1.0], vec![0.0, 0.0, 1.0]],
            vec![vec![0.0, 0.0, 1.0], vec![0.0, 0.0, 0.0]],
        ];
        let a = aggregate(&curves);
        assert_eq!(a.per_seed, vec![vec![0.0, 0.5, 1.0], vec![0.0, 0.0, 0.5]]);
        assert_eq!(a.mean, vec![0.0, 0.25, 0.75]);
        assert_eq!(a.seed_min, vec![0.0, 0.0, 0.5]);
        assert_eq!(a.seed_max, vec![0.0, 0.5, 1.0]);
        assert_eq!(a.seed_std[1], 0.25);
        assert_eq!(first_reaching(&a.mean, 0.75), Some(2));
        assert_eq!(first_reaching(&a.mean, 0.8), None);
        assert_eq!(a.iterations_to_80_per_seed(), vec![Some(2), None]);
        assert_eq!(a.final_seed_range(), (0.5, 1.0));
    }
}
