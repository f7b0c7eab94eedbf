//! `metarl gridworld ...`

use crate::choices::value;
use crate::{Format, print_json};
use clap::{Args, Subcommand};
use metarl_algos::tabular::{Decay, Exploration, SolveMethod, StepSize, TabularAlgo};
use metarl_core::{Error, Result};
use metarl_lab::runs::gridworld::{self as lab, LearnOptions, Resolved};
use metarl_records::config::Layer;
use metarl_records::run::RunOptions;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum GridCmd {
    /// Solve a world exactly (value or policy iteration): print V*, Q* and the policy.
    Solve {
        #[command(flatten)]
        world: WorldArgs,
        /// Solver.
        #[arg(long, value_enum, default_value = "value-iteration")]
        method: Method,
        /// Output format (`json`: "values" is a list of rows, top row first, null for walls).
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Train Q-learning or SARSA, write a run folder, optionally a GIF/PNG of the Q-table.
    Learn {
        #[command(flatten)]
        world: WorldArgs,
        #[command(flatten)]
        learn: LearnArgs,
        /// Run folder to create (default: runs/gridworld-<scenario>/<stamp>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Root folder of run folders.
        #[arg(long, default_value = "runs")]
        runs: PathBuf,
        /// Write an animated GIF of the Q-table evolving.
        #[arg(long)]
        gif: Option<PathBuf>,
        /// Write a PNG of the final Q-table.
        #[arg(long)]
        png: Option<PathBuf>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// Output format of the summary.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Draw a world in the terminal.
    Show {
        #[command(flatten)]
        world: WorldArgs,
    },
    /// Compare epsilon-greedy, Boltzmann and UCB exploration on one world over several seeds.
    Compare {
        #[command(flatten)]
        world: WorldArgs,
        #[command(flatten)]
        learn: LearnArgs,
        /// Run seeds 0 to N-1 for every strategy (default 10).
        #[arg(long = "num-seeds", value_name = "N", conflicts_with = "seeds")]
        num_seeds: Option<u64>,
        /// Comma-separated seeds to run for every strategy, e.g. 3,5,8. One integer alone
        /// keeps this flag's old meaning, a count (`--seeds 10` is `--num-seeds 10`), and
        /// says so on stderr.
        #[arg(long, value_delimiter = ',')]
        seeds: Option<Vec<u64>>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum Method {
    ValueIteration,
    PolicyIteration,
}

/// Which world, and its MDP parameters.
#[derive(Args, Debug, Clone)]
pub struct WorldArgs {
    /// Config file (TOML); see configs/gridworld.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override any config key: --set env.gamma=0.5 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Built-in world.
    #[arg(long, value_parser = crate::choices::scenarios())]
    scenario: Option<String>,
    /// Custom map file (see docs/gridworlds.md for the format).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Discount factor (env.gamma).
    #[arg(long, allow_negative_numbers = true)]
    gamma: Option<f64>,
    /// Slip probability (env.slip).
    #[arg(long, allow_negative_numbers = true)]
    slip: Option<f64>,
    /// Reward per step (env.living_reward).
    #[arg(long, allow_negative_numbers = true)]
    living_reward: Option<f64>,
    /// Episode step limit (env.max_steps).
    #[arg(long)]
    max_steps: Option<u64>,
}

/// Learner settings.
#[derive(Args, Debug, Clone)]
pub struct LearnArgs {
    /// The TD target (algo).
    #[arg(long, value_enum)]
    algo: Option<TabularAlgo>,
    /// Training episodes.
    #[arg(long)]
    episodes: Option<u64>,
    /// Seed of every random stream.
    #[arg(long)]
    seed: Option<u64>,
    /// Constant step size (learner.alpha).
    #[arg(long, allow_negative_numbers = true)]
    alpha: Option<f64>,
    /// How the step size evolves (learner.step_size).
    #[arg(long, value_enum)]
    step_size: Option<StepSize>,
    /// Exploration strategy (exploration.strategy).
    #[arg(long, value_enum)]
    exploration: Option<Exploration>,
    /// How epsilon or the temperature decays (exploration.schedule).
    #[arg(long, value_enum)]
    schedule: Option<Decay>,
    /// exploration.epsilon_start.
    #[arg(long, allow_negative_numbers = true)]
    epsilon_start: Option<f64>,
    /// exploration.epsilon_end.
    #[arg(long, allow_negative_numbers = true)]
    epsilon_end: Option<f64>,
}

fn layers(world: &WorldArgs, learn: Option<&LearnArgs>) -> Result<Vec<Layer>> {
    let mut out = Vec::new();
    if let Some(path) = &world.config {
        out.push(Layer::from_file(path)?);
    }
    let mut sets = Layer::new("--set");
    for s in &world.set {
        sets.set_expr(s)?;
    }
    out.push(sets);
    let mut flags = Layer::new("flags");
    let mut put = |k: &str, v: toml::Value| flags.set(k, v);
    if let Some(v) = &world.scenario {
        put("scenario", v.clone().into())?;
    }
    if let Some(v) = &world.map {
        put("map", v.display().to_string().into())?;
    }
    if let Some(v) = world.gamma {
        put("env.gamma", v.into())?;
    }
    if let Some(v) = world.slip {
        put("env.slip", v.into())?;
    }
    if let Some(v) = world.living_reward {
        put("env.living_reward", v.into())?;
    }
    if let Some(v) = world.max_steps {
        put("env.max_steps", int(v, "--max-steps")?)?;
    }
    if let Some(l) = learn {
        if let Some(v) = &l.algo {
            put("algo", value(v))?;
        }
        if let Some(v) = l.episodes {
            put("episodes", int(v, "--episodes")?)?;
        }
        if let Some(v) = l.seed {
            put("seed", int(v, "--seed")?)?;
        }
        if let Some(v) = l.alpha {
            put("learner.alpha", v.into())?;
        }
        if let Some(v) = &l.step_size {
            put("learner.step_size", value(v))?;
        }
        if let Some(v) = &l.exploration {
            put("exploration.strategy", value(v))?;
        }
        if let Some(v) = &l.schedule {
            put("exploration.schedule", value(v))?;
        }
        if let Some(v) = l.epsilon_start {
            put("exploration.epsilon_start", v.into())?;
        }
        if let Some(v) = l.epsilon_end {
            put("exploration.epsilon_end", v.into())?;
        }
    }
    out.push(flags);
    Ok(out)
}

fn int(v: u64, flag: &str) -> Result<toml::Value> {
    i64::try_from(v)
        .map(toml::Value::Integer)
        .map_err(|_| Error::invalid(flag, v, format!("an integer <= {}", i64::MAX)))
}

fn resolve(world: &WorldArgs, learn: Option<&LearnArgs>) -> Result<Resolved> {
    lab::resolve_config(&layers(world, learn)?)
}

/// Runs `metarl gridworld ...`.
pub fn run(cmd: GridCmd) -> Result<()> {
    match cmd {
        GridCmd::Solve {
            world,
            method,
            format,
        } => solve(&world, method, format),
        GridCmd::Learn {
            world,
            learn,
            out,
            runs,
            gif,
            png,
            quiet,
            format,
        } => {
            let opts = LearnOptions {
                // `--format json` is for scripts: it implies --quiet.
                run: RunOptions::new(runs, out, 1, quiet || format == Format::Json),
                gif,
                png,
            };
            learn_run(&world, &learn, &opts, format)
        }
        GridCmd::Show { world } => {
            let r = resolve(&world, None)?;
            print!("{}", lab::show_text(&r.world));
            Ok(())
        }
        GridCmd::Compare {
            world,
            learn,
            num_seeds,
            seeds,
            quiet,
            format,
        } => compare(
            &world,
            &learn,
            &seed_list(num_seeds, seeds)?,
            quiet || format == Format::Json,
            format,
        ),
    }
}

/// `gridworld solve`: V*, Q* and the policy of the exact solution.
fn solve(world: &WorldArgs, method: Method, format: Format) -> Result<()> {
    let r = resolve(world, None)?;
    let method = match method {
        Method::ValueIteration => SolveMethod::ValueIteration,
        Method::PolicyIteration => SolveMethod::PolicyIteration,
    };
    let (report, sol) = lab::solve_report(&r.world, method);
    match format {
        Format::Json => print_json(&report),
        Format::Text => {
            print!("{}", lab::solve_text(&r.world, &sol));
            Ok(())
        }
    }
}

/// `gridworld learn`: one learner into a run folder (and the pictures asked for in `opts`).
fn learn_run(
    world: &WorldArgs,
    learn: &LearnArgs,
    opts: &LearnOptions,
    format: Format,
) -> Result<()> {
    let r = resolve(world, Some(learn))?;
    let summary = lab::learn(&r, opts)?;
    match format {
        Format::Json => print_json(&summary),
        Format::Text => {
            print!("{}", summary.to_text());
            Ok(())
        }
    }
}

/// The seeds `gridworld compare` runs: `--seeds` as listed, `--num-seeds N` (and `--seeds N`,
/// its old spelling) as 0 to N-1, else 0 to 9.
fn seed_list(num_seeds: Option<u64>, seeds: Option<Vec<u64>>) -> Result<Vec<u64>> {
    let count = match (num_seeds, seeds) {
        (_, Some(list)) if list.len() > 1 => return Ok(list),
        (_, Some(one)) => {
            let n = one[0];
            eprintln!(
                "note: --seeds {n} keeps its old meaning, seeds 0 to {}: write --num-seeds {n} \
                 for that, or a list (--seeds 3,5,8) to name seeds",
                n.saturating_sub(1)
            );
            n
        }
        (Some(n), None) => n,
        (None, None) => 10,
    };
    if count == 0 {
        return Err(Error::invalid("--num-seeds", 0, "an integer >= 1"));
    }
    Ok((0..count).collect())
}

/// `gridworld compare`: every exploration strategy over each of `seeds`.
fn compare(
    world: &WorldArgs,
    learn: &LearnArgs,
    seeds: &[u64],
    quiet: bool,
    format: Format,
) -> Result<()> {
    let r = resolve(world, Some(learn))?;
    let results = lab::compare_exploration(&r, seeds, quiet)?;
    match format {
        Format::Json => print_json(&results),
        Format::Text => {
            print_comparison(&r, seeds, &results);
            Ok(())
        }
    }
}

/// The text table of `gridworld compare`: one row per strategy.
fn print_comparison(r: &Resolved, seeds: &[u64], results: &[lab::ExplorationResult]) {
    // Means over seeds, in episodes (1-based; episodes+1 counts "never").
    let named = if seeds.iter().copied().eq(0..seeds.len() as u64) {
        format!("{} seeds", seeds.len())
    } else {
        let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
        format!("seeds {}", list.join(","))
    };
    println!(
        "{} over {named}, {} episodes each (means over seeds)\n{:<16} {:>14} {:>14} {:>14} {:>8} {:>19} {:>12}",
        r.world.name,
        r.config.episodes,
        "strategy",
        "doorway found",
        "(steps)",
        "first success",
        "never",
        "episodes to optimal",
        "mean return"
    );
    for x in results {
        let show = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |d| format!("{d:.1}"));
        println!(
            "{:<16} {:>14} {:>14} {:>14.1} {:>8} {:>19.1} {:>12.4}",
            serde_json::to_value(x.strategy)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
            show(x.mean_first_doorway),
            show(x.mean_steps_to_doorway),
            x.mean_first_success,
            x.never_succeeded,
            x.mean_episodes_to_optimal,
            x.mean_return
        );
    }
}
