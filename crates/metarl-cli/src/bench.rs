//! `metarl bench ...`: throughput figures anyone can compare against other libraries on their
//! own machine.

use crate::choices::{self, Body, GraspMeta, Preset, name};
use crate::{Format, print_json};
use clap::Subcommand;
use metarl_core::bench::{EnvBenchConfig, bench_env};
use metarl_core::{Error, Result};
use metarl_nn::bench::{Workload, run_workload};
use serde::Serialize;

#[derive(Subcommand, Debug)]
pub enum BenchCmd {
    /// Environment steps per second with random actions, N copies over T threads.
    Env {
        /// Environment name.
        #[arg(long, value_parser = crate::choices::env_names())]
        env: String,
        /// Number of environment copies.
        #[arg(long = "num-envs", alias = "envs", default_value_t = 8)]
        num_envs: usize,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Lock-step steps to time (each steps every copy once).
        #[arg(long, default_value_t = 2_000)]
        steps: usize,
        /// Environment option, as in a config's [env] table: --set substeps=100 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// MQL meta-training steps per second (env step + TD3 update with GRU contexts) with the
    /// morphology study's settings on a MuJoCo body (needs `--features mujoco`).
    Mql {
        /// The body.
        #[arg(long, value_enum, default_value = "half-cheetah")]
        env: Body,
        /// Morphology preset whose MQL settings to use.
        #[arg(long, value_enum, default_value = "quick")]
        preset: Preset,
        /// Training steps to time after the burn-in.
        #[arg(long, default_value_t = 2_000)]
        steps: u64,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Pre-training wall time of one meta-learner with a grasp-reach preset (one seed), to set
    /// beside the report's Table 2; run with --threads 1 and 2 for the parallel speed-up.
    Meta {
        /// The meta-learner.
        #[arg(long, value_enum)]
        method: GraspMeta,
        /// grasp-reach preset.
        #[arg(long, value_enum, default_value = "paper")]
        preset: Preset,
        /// Executor threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Study seed whose random initialisation meta-training starts from.
        #[arg(long, default_value_t = 12345)]
        seed: u64,
        /// Any grasp-reach config key: --set pretrain.iterations=50 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Meta-World's meta-learning evaluation of a fixed policy on ML10's held-out tasks with
    /// its default counts (10 rounds, 10 adaptation and 3 evaluation episodes, 4 slots per
    /// task), timed; scripts/bench_metaworld.py sets it beside Meta-World's own.
    #[cfg(feature = "mujoco")]
    MetaworldEval {
        /// Rounds (`num_evals`).
        #[arg(long, default_value_t = 10)]
        num_evals: usize,
        /// Benchmark seed of ML10's variations.
        #[arg(long, default_value_t = 0)]
        seed: u32,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Small-network updates per second: ppo (17-64-64-6 + value, batch 64), td3 (23-256-256-1
    /// critic, batch 256), td3-update (a full TD3 update: both critics, the delayed actor and
    /// the targets, 256-256, batch 256, 17-D obs, 6-D actions) or infer (policy on 8
    /// observations), single thread.
    Nn {
        /// The workload.
        #[arg(long, value_enum)]
        workload: choices::Workload,
        /// Minimum measuring time in seconds.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
}

/// Name of the full TD3 update workload.
const TD3_UPDATE: &str = "td3-update";
/// 1.2x an *estimate* of PyTorch's single-thread full TD3 update: the reference machine
/// measured PyTorch's critic-only update (23-256-256-1, batch 256) at 472/s, and a full update
/// does about 3.8 critic updates' arithmetic (3 target-network passes, two critics forward and
/// backward, every second update the actor forward/backward through a critic), so PyTorch
/// would manage about 472 / 3.8 = 124 full updates/s. A measured PyTorch full-update figure
/// should replace this estimate.
const TD3_UPDATE_TARGET: f64 = 1.2 * 472.0 / 3.8;

#[derive(Serialize)]
struct NnReport {
    workload: &'static str,
    per_second: f64,
    target_per_second: f64,
    seconds: f64,
}

#[derive(Serialize)]
struct MetaReport {
    method: &'static str,
    preset: String,
    seed: u64,
    threads: usize,
    iterations: u64,
    wall_seconds: f64,
    seconds_per_iteration: f64,
    report_seconds: Option<f64>,
    times_faster_than_report: Option<f64>,
    counts: metarl_meta::Counts,
    env_steps_per_second: f64,
    theta_fingerprint: String,
    /// Wall time outside the executor's runs (outer updates, job set-up): Amdahl's serial
    /// part.
    serial_seconds: f64,
    /// CPU time the hypervisor gave to others while this VM's CPUs wanted to run, summed over
    /// CPUs during the run (Linux `/proc/stat` steal; `None` elsewhere): non-zero means the
    /// machine was not the benchmark's to use.
    vm_steal_seconds: Option<f64>,
    /// Where the executor's workers spent their time.
    executor: metarl_meta::ExecutorProfile,
}

/// Steal time of all CPUs so far (the 8th figure of `/proc/stat`'s `cpu` line, in USER_HZ
/// ticks, which Linux fixes at 100 per second).
fn steal_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let line = stat.lines().find(|l| l.starts_with("cpu "))?;
    let ticks: u64 = line.split_whitespace().nth(8)?.parse().ok()?;
    Some(ticks as f64 / 100.0)
}

fn bench_meta(
    method: GraspMeta,
    preset: Preset,
    threads: usize,
    seed: u64,
    set: &[String],
) -> Result<MetaReport> {
    use metarl_lab::studies::grasp::{Method, pretrain};
    let m = Method::parse_meta(&name(&method))?;
    let config = crate::study::grasp_config(preset, set, Some(vec![seed]))?;
    let exec = metarl_meta::LocalExecutor::new(threads)
        .map_err(|_| Error::invalid("--threads", threads, "at least 1"))?;
    let steal0 = steal_seconds();
    let p = pretrain(&config, m, seed, &exec, &mut |_| {})?;
    let profile = exec.profile();
    let steal = steal0.zip(steal_seconds()).map(|(a, b)| (b - a).max(0.0));
    let report_seconds = m.report().pretrain_minutes.map(|x| x * 60.0);
    Ok(MetaReport {
        method: m.name(),
        preset: config.preset.clone(),
        seed,
        threads,
        iterations: config.pretrain.iterations,
        wall_seconds: p.wall_seconds,
        seconds_per_iteration: p.wall_seconds / config.pretrain.iterations as f64,
        report_seconds,
        times_faster_than_report: report_seconds.map(|r| r / p.wall_seconds),
        counts: p.counts,
        env_steps_per_second: p.counts.env_steps as f64 / p.wall_seconds,
        theta_fingerprint: format!("{:016x}", p.theta.fingerprint()),
        serial_seconds: (p.wall_seconds - profile.run_seconds).max(0.0),
        vm_steal_seconds: steal,
        executor: profile,
    })
}

/// Runs `metarl bench ...`: one function per kind of benchmark.
pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd {
        BenchCmd::Meta {
            method,
            preset,
            threads,
            seed,
            set,
            format,
        } => {
            let r = bench_meta(method, preset, threads, seed, &set)?;
            print_meta(&r, format)
        }
        BenchCmd::Env {
            env,
            num_envs,
            threads,
            steps,
            set,
            seed,
            format,
        } => {
            let cfg = EnvBenchConfig {
                envs: num_envs,
                threads,
                steps,
                seed,
                ..EnvBenchConfig::default()
            };
            env_steps(&env, &cfg, &set, format)
        }
        BenchCmd::Mql {
            env,
            preset,
            steps,
            format,
        } => crate::morphology::bench(env, preset, steps, format),
        BenchCmd::Nn {
            workload,
            seconds,
            format,
        } => nn_updates(workload, seconds, format),
        #[cfg(feature = "mujoco")]
        BenchCmd::MetaworldEval {
            num_evals,
            seed,
            format,
        } => metaworld_eval(num_evals, seed, format),
    }
}

/// The fixed policy of `bench metaworld-eval` (and of scripts/bench_metaworld.py's
/// Meta-World side): the hand drifts forward, the gripper stays open, nothing adapts.
#[cfg(feature = "mujoco")]
struct Drift;

#[cfg(feature = "mujoco")]
impl metarl_envs::metaworld::evaluation::MetaAgent for Drift {
    fn init(&mut self, _: usize) {}
    fn adapt_action(&mut self, slot: usize, obs: &[f32], a: &mut [f32]) {
        self.eval_action(slot, obs, a);
    }
    fn observe(&mut self, _: usize, _: metarl_envs::metaworld::evaluation::Transition<'_>) {}
    fn adapt(&mut self) {}
    fn eval_action(&mut self, _: usize, _: &[f32], a: &mut [f32]) {
        a.copy_from_slice(&[0.0, 0.3, 0.0, -1.0]);
    }
}

/// `bench metaworld-eval`'s report.
#[cfg(feature = "mujoco")]
#[derive(Serialize)]
struct EvalBench {
    num_evals: usize,
    seconds: f64,
    steps: u64,
    steps_per_sec: f64,
    success_rate: f64,
    per_task: Vec<(String, f64)>,
}

#[cfg(feature = "mujoco")]
fn metaworld_eval(num_evals: usize, seed: u32, format: Format) -> Result<()> {
    use metarl_envs::metaworld::{benchmarks, evaluation};
    let tasks = benchmarks::ml10(seed)?.test;
    let protocol = evaluation::Protocol {
        num_evals,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let r = evaluation::evaluate(&mut Drift, &tasks, &protocol, u64::from(seed))?;
    let seconds = t0.elapsed().as_secs_f64();
    let report = EvalBench {
        num_evals,
        seconds,
        steps: r.steps,
        steps_per_sec: r.steps as f64 / seconds,
        success_rate: r.success_rate,
        per_task: r.per_task,
    };
    match format {
        Format::Json => print_json(&report),
        Format::Text => {
            println!(
                "ML10 test evaluation, {num_evals} rounds: {:.1} s, {} env steps ({:.0}/s), success {:.3}",
                report.seconds, report.steps, report.steps_per_sec, report.success_rate
            );
            Ok(())
        }
    }
}

/// Prints `bench meta`'s report: the headline, where the time went, then one line per
/// executor worker (the figures that explain a parallel speed-up below the thread count).
fn print_meta(r: &MetaReport, format: Format) -> Result<()> {
    match format {
        Format::Json => print_json(r),
        Format::Text => {
            println!(
                "{} ({} preset, seed {}): {} meta-iterations in {:.2} s on {} threads ({:.0} env steps/s){}",
                r.method,
                r.preset,
                r.seed,
                r.iterations,
                r.wall_seconds,
                r.threads,
                r.env_steps_per_second,
                r.times_faster_than_report
                    .map_or_else(String::new, |x| format!(
                        ", {x:.0}x below the report's Table 2"
                    ))
            );
            println!(
                "  theta {}; serial (outside executor runs) {:.3} s; workers busy {:.0} % \
                 of the runs' wall time; VM steal {}",
                r.theta_fingerprint,
                r.serial_seconds,
                100.0 * r.executor.utilisation(),
                r.vm_steal_seconds
                    .map_or("-".into(), |s| format!("{s:.2} s"))
            );
            for (w, p) in r.executor.workers.iter().enumerate() {
                let opt = |x: Option<f64>| x.map_or("-".into(), |v| format!("{v:.2} s"));
                println!(
                    "  worker {w}: {} jobs, busy {:.2} s, start-up {:.3} s, waiting for \
                     the others {:.2} s, on CPU {}, waiting for a CPU {}",
                    p.jobs,
                    p.busy_seconds,
                    p.start_seconds,
                    p.tail_seconds,
                    opt(p.cpu_seconds),
                    opt(p.runqueue_seconds)
                );
            }
            Ok(())
        }
    }
}

/// `bench env`: random-action steps per second of `env` built with the `--set` options.
fn env_steps(env: &str, cfg: &EnvBenchConfig, set: &[String], format: Format) -> Result<()> {
    let mut layer = metarl_records::config::Layer::new("--set");
    for s in set {
        layer.set_expr(s)?;
    }
    let options = layer.table;
    let report = bench_env(cfg, |_| metarl_envs::registry::make(env, &options))?;
    match format {
        Format::Json => print_json(&report),
        Format::Text => {
            println!(
                "{}: {:.0} env steps/s ({} envs, {} threads, {} env steps in {:.3} s, {} episodes)",
                report.env,
                report.env_steps_per_sec,
                report.envs,
                report.threads,
                report.env_steps,
                report.seconds,
                report.episodes
            );
            Ok(())
        }
    }
}

/// `bench nn`: network updates per second of one workload, beside its target.
fn nn_updates(workload: choices::Workload, seconds: f64, format: Format) -> Result<()> {
    // td3-update lives with the learner (metarl-algos), the others with the networks.
    let w = match workload {
        choices::Workload::Ppo => Some(Workload::Ppo),
        choices::Workload::Td3 => Some(Workload::Td3),
        choices::Workload::Infer => Some(Workload::Infer),
        choices::Workload::Td3Update => None,
    };
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(Error::invalid("--seconds", seconds, "a number > 0"));
    }
    let report = match w {
        Some(w) => NnReport {
            workload: w.name(),
            per_second: run_workload(w, seconds),
            target_per_second: w.target_per_second(),
            seconds,
        },
        None => NnReport {
            workload: TD3_UPDATE,
            per_second: metarl_algos::td3::bench::updates_per_second(seconds),
            target_per_second: TD3_UPDATE_TARGET,
            seconds,
        },
    };
    match format {
        Format::Json => print_json(&report),
        Format::Text => {
            println!(
                "{}: {:.0} updates/s (target {:.0})",
                report.workload, report.per_second, report.target_per_second
            );
            Ok(())
        }
    }
}
