//! `metarl study ...`: the studies of the seed documents, each a subcommand writing one run
//! folder: `reach-ppo` (PPO from random initialisation) and `grasp-reach` (the Team Grasp
//! report's meta-learning comparison).

use crate::choices::Preset;
use crate::{Format, print_json, threads};
use clap::{Args, Subcommand};
use metarl_core::{Error, Result};
use metarl_lab::studies::Study;
use metarl_lab::studies::grasp::{self, GraspConfig, GraspReach, GraspSummary};
use metarl_lab::studies::reach::{self, ReachPpo, StudySummary};
use metarl_records::config::Layer;
use metarl_records::run::RunOptions;
use std::path::PathBuf;

/// The studies.
#[derive(Subcommand, Debug)]
pub enum StudyCmd {
    /// PPO from random init on each reach test target: success rate vs PPO iteration.
    ReachPpo(ReachPpoArgs),
    /// MQL vs MT-PPO on leg-scaled HalfCheetah / Ant: multitask and zeroshot (seed 003).
    Morphology(Box<crate::morphology::MorphologyArgs>),
    /// The Team Grasp study: MAML, Reptile and MH-Reptile vs random init on reach.
    ///
    /// MAML, Reptile and multi-headed Reptile meta-trained on the reach train targets, each and
    /// a random initialisation fine-tuned with PPO on the test targets; Figure 2, Table 2 and
    /// iterations to 80 % beside the report's.
    GraspReach(GraspReachArgs),
}

/// Arguments of `metarl study grasp-reach`.
#[derive(Args, Debug)]
pub struct GraspReachArgs {
    /// Budget: quick (minutes on 2 cores), paper (the report's sizes) or smoke (seconds).
    #[arg(long, value_enum, default_value = "quick")]
    preset: Preset,
    /// Comma-separated seeds (default: the report's 12345,320,420).
    #[arg(long, alias = "seed", value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Any config key: --set pretrain.iterations=50 (repeatable; see the run's config.toml).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run folder to create (default: runs/grasp-reach/<stamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Root folder of run folders.
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Worker threads (default: one per core; results do not depend on it).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress messages.
    #[arg(long, short)]
    quiet: bool,
    /// Output format of the summary.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

/// The study config of a preset with `--set` overrides and seeds applied, validated.
pub fn grasp_config(
    preset: Preset,
    set: &[String],
    seeds: Option<Vec<u64>>,
) -> Result<GraspConfig> {
    GraspReach::resolve(&flag_layers(preset, seeds, set)?)
}

/// The layers of a study's flags: `--preset` and `--seeds` first, then every `--set` (later
/// layers win, so `--set seeds=[...]` overrides `--seeds`).
fn flag_layers(preset: Preset, seeds: Option<Vec<u64>>, set: &[String]) -> Result<Vec<Layer>> {
    let mut flags = Layer::new("flags");
    flags.set("preset", crate::choices::value(&preset))?;
    if let Some(seeds) = seeds {
        let list = seeds
            .iter()
            .map(|&s| i64::try_from(s).map(toml::Value::Integer))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|_| Error::invalid("--seeds", format!("{seeds:?}"), "seeds below 2^63"))?;
        flags.set("seeds", toml::Value::Array(list))?;
    }
    let mut sets = Layer::new("--set");
    for s in set {
        sets.set_expr(s)?;
    }
    Ok(vec![flags, sets])
}

/// Arguments of `metarl study reach-ppo`.
#[derive(Args, Debug)]
pub struct ReachPpoArgs {
    /// Budget: quick (minutes), paper (the report's 400 x 1000 samples) or smoke (seconds).
    #[arg(long, value_enum, default_value = "quick")]
    preset: Preset,
    /// Comma-separated seeds (default: the report's 12345,320,420).
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Any config key: --set iterations=100, --set tasks=my-targets.toml (repeatable; see the
    /// run's config.toml).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run folder to create (default: runs/reach-ppo/<stamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Root folder of run folders.
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Worker threads (default: one per core; results do not depend on it).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar or messages.
    #[arg(long, short)]
    quiet: bool,
    /// Output format of the summary.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

/// Runs `metarl study ...`.
pub fn run(cmd: StudyCmd) -> Result<()> {
    match cmd {
        StudyCmd::ReachPpo(a) => reach_ppo(a),
        StudyCmd::Morphology(a) => crate::morphology::run(*a),
        StudyCmd::GraspReach(a) => grasp_reach(a),
    }
}

fn grasp_reach(a: GraspReachArgs) -> Result<()> {
    let config = grasp_config(a.preset, &a.set, a.seeds)?;
    let summary = grasp::run(
        &config,
        &RunOptions::new(a.runs, a.out, threads(a.threads)?, a.quiet),
    )?;
    match a.format {
        Format::Json => print_json(&summary),
        Format::Text => {
            print_grasp(&summary);
            Ok(())
        }
    }
}

fn print_grasp(s: &GraspSummary) {
    let it = |v: Option<usize>| v.map_or_else(|| "not reached".to_string(), |i| i.to_string());
    println!("run folder: {}", s.run_dir.display());
    println!(
        "grasp-reach ({}): {} test targets x {} seeds, {} pre-training iterations, {} PPO iterations, {:.1} s on {} threads",
        s.preset,
        s.test_targets,
        s.seeds.len(),
        s.pretrain_iterations,
        s.finetune_iterations,
        s.wall_seconds,
        s.threads
    );
    println!(
        "{:<22} {:>10} {:>8} {:>9} {:>8} {:>14}",
        "method", "to 80 %", "report", "at it. 1", "final", "pre-train (s)"
    );
    for m in &s.methods {
        let pre = m.pretrain_seconds_per_seed.iter().sum::<f64>()
            / m.pretrain_seconds_per_seed.len().max(1) as f64;
        println!(
            "{:<22} {:>10} {:>8} {:>8.0}% {:>7.0}% {:>14}",
            m.label,
            it(m.iterations_to_80),
            m.report
                .iterations_to_80
                .map_or_else(|| "-".to_string(), |v| v.to_string()),
            100.0 * m.success_at_1,
            100.0 * m.final_success,
            if m.pretrain_seconds_per_seed.is_empty() {
                "-".to_string()
            } else {
                format!("{pre:.2}")
            }
        );
    }
    let agree = s.claims.iter().filter(|c| c.agrees == Some(true)).count();
    println!(
        "report's claims: {agree} of {} agree (see report.md)",
        s.claims.len()
    );
}

fn reach_ppo(a: ReachPpoArgs) -> Result<()> {
    // Resolving validates too (a custom target file's unreachable targets included), so bad
    // values stop here, before a run folder exists.
    let config = ReachPpo::resolve(&flag_layers(a.preset, a.seeds, &a.set)?)?;
    let threads = threads(a.threads)?;
    let summary = reach::run(&config, &RunOptions::new(a.runs, a.out, threads, a.quiet))?;
    match a.format {
        Format::Json => print_json(&summary),
        Format::Text => {
            print_summary(&summary);
            Ok(())
        }
    }
}

fn print_summary(s: &StudySummary) {
    let it = |v: Option<usize>| v.map_or_else(|| "not reached".to_string(), |i| i.to_string());
    println!("run folder:        {}", s.run_dir.display());
    println!(
        "reach-ppo ({}):    {} targets x {} seeds, {} iterations, {} env steps, {:.1} s on {} threads",
        s.preset,
        s.targets,
        s.seeds.len(),
        s.iterations,
        s.env_steps,
        s.wall_seconds,
        s.threads
    );
    println!(
        "success:           {:.0} % before training, {:.0} % at the end (seeds {:.0}-{:.0} %)",
        100.0 * s.initial_success,
        100.0 * s.final_success,
        100.0 * s.final_success_seed_range.0,
        100.0 * s.final_success_seed_range.1
    );
    println!(
        "iterations to 80 %: {} (mean curve)",
        it(s.iterations_to_80)
    );
}
