//! `metarl train ppo|dqn|td3 ...` and `metarl eval --run ...`.

use crate::{Format, print_json};
use clap::Args;
use metarl_algos::Algo;
use metarl_core::{Error, Result};
use metarl_lab::runs::train::{self as lab, TrainSummary};
use metarl_records::config::Layer;
use metarl_records::run::RunOptions;
use std::path::PathBuf;

/// Arguments of `metarl train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Learner. Not needed with --resume.
    #[arg(value_enum)]
    algo: Option<Algo>,
    /// Environment (env.name): nav2d, pendulum, cartpole, reach, point3d, gridworld. DQN needs
    /// discrete actions (cartpole, gridworld), TD3 continuous ones.
    #[arg(long, value_parser = crate::choices::env_names())]
    env: Option<String>,
    /// Config file (TOML); see configs/ppo.toml, configs/dqn.toml, configs/td3.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override any config key: --set ppo.learning_rate=1e-3 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Seed of every random stream.
    #[arg(long)]
    seed: Option<u64>,
    /// Environment steps over all copies.
    #[arg(long)]
    total_steps: Option<u64>,
    /// Environment copies stepped together (num_envs; PPO only, DQN and TD3 step one).
    #[arg(long = "num-envs", alias = "envs")]
    num_envs: Option<u64>,
    /// Worker threads for the environments (results do not depend on it).
    #[arg(long)]
    threads: Option<u64>,
    /// Run folder to create (default: runs/<algo>-<env>/<stamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Root folder of run folders.
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Continue the run in this folder from its last checkpoint (only --threads may be given
    /// with it).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
    /// With --resume: start a finished run whose checkpoint is gone over from step 0,
    /// replacing its metrics and summary (refused without this flag).
    #[arg(long, requires = "resume")]
    restart: bool,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
    /// Output format of the summary.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

/// Arguments of `metarl eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Run folder with a checkpoint.
    #[arg(long, value_name = "RUN_DIR")]
    run: PathBuf,
    /// Episodes of the deterministic policy.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the evaluation episodes (episode e is reset with derive_seed(seed, [e])).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

fn int(v: u64, flag: &str) -> Result<toml::Value> {
    i64::try_from(v)
        .map(toml::Value::Integer)
        .map_err(|_| Error::invalid(flag, v, format!("at most {}", i64::MAX)))
}

fn layers(a: &TrainArgs) -> Result<Vec<Layer>> {
    let mut out = Vec::new();
    if let Some(path) = &a.config {
        out.push(Layer::from_file(path)?);
    }
    // `--env` goes before `--set`: a layer that changes `env.name` starts the env's options
    // afresh (the old env's options do not fit the new one), so `--env reach --set
    // env.target=[...]` must name the env first, or the target would be dropped with the old
    // env's options.
    if let Some(v) = &a.env {
        let mut env = Layer::new("--env");
        env.set("env.name", v.clone().into())?;
        out.push(env);
    }
    let mut sets = Layer::new("--set");
    for s in &a.set {
        sets.set_expr(s)?;
    }
    out.push(sets);
    let mut flags = Layer::new("flags");
    if let Some(v) = &a.algo {
        flags.set("algo", v.name().into())?;
    }
    if let Some(v) = a.seed {
        flags.set("seed", int(v, "--seed")?)?;
    }
    if let Some(v) = a.total_steps {
        flags.set("total_steps", int(v, "--total-steps")?)?;
    }
    if let Some(v) = a.num_envs {
        flags.set("num_envs", int(v, "--num-envs")?)?;
    }
    if let Some(v) = a.threads {
        flags.set("threads", int(v, "--threads")?)?;
    }
    out.push(flags);
    Ok(out)
}

/// Runs `metarl train`.
pub fn run(a: TrainArgs) -> Result<()> {
    let mut opts = RunOptions::new(a.runs.clone(), a.out.clone(), 1, a.quiet);
    opts.restart = a.restart;
    let summary = match &a.resume {
        Some(dir) => {
            let conflicting = a.algo.is_some()
                || a.env.is_some()
                || a.config.is_some()
                || !a.set.is_empty()
                || a.seed.is_some()
                || a.total_steps.is_some()
                || a.num_envs.is_some()
                || a.out.is_some();
            if conflicting {
                return Err(Error::Usage(
                    "--resume continues a run with its saved config; only --threads, --quiet \
                     and --format may be given with it"
                        .into(),
                ));
            }
            let threads = a.threads.map(|t| t as usize);
            lab::resume(dir, threads, &opts)?
        }
        None => {
            if a.algo.is_none() {
                return Err(Error::Usage(
                    "which learner? e.g. `metarl train ppo --env nav2d`, `metarl train td3 --env \
                     pendulum` (or --resume RUN_DIR)"
                        .into(),
                ));
            }
            let config = lab::resolve_config(&layers(&a)?)?;
            lab::train(&config, &opts)?
        }
    };
    match a.format {
        Format::Json => print_json(&summary),
        Format::Text => {
            print_summary(&summary);
            Ok(())
        }
    }
}

fn print_summary(s: &TrainSummary) {
    println!("run folder:     {}", s.run_dir.display());
    println!(
        "{} on {} (seed {}): {} iterations, {} env steps, {:.1} s ({:.0} steps/s)",
        s.algo, s.env, s.seed, s.iterations, s.global_step, s.wall_seconds, s.sps
    );
    println!(
        "training:       recent return {:.3}, success {:.0} % (last {} episodes)",
        s.recent_return,
        100.0 * s.recent_success_rate,
        lab::RECENT_WINDOW
    );
    if let Some(e) = &s.eval {
        println!(
            "evaluation:     mean return {:.3} +- {:.3}, success {:.0} % over {} episodes (deterministic policy)",
            e.mean_return,
            e.std_return,
            100.0 * e.success_rate,
            e.episodes
        );
    }
    println!("parameters:     fingerprint {}", s.params_fingerprint);
}

/// Runs `metarl eval`.
pub fn eval(a: EvalArgs) -> Result<()> {
    let stats = lab::eval_run(&a.run, a.episodes, a.seed)?;
    match a.format {
        Format::Json => print_json(&stats),
        Format::Text => {
            println!(
                "mean return {:.3} +- {:.3}, success rate {:.0} %, mean length {:.1} over {} episodes",
                stats.mean_return,
                stats.std_return,
                100.0 * stats.success_rate,
                stats.mean_length,
                stats.episodes
            );
            Ok(())
        }
    }
}
