//! `metarl study morphology`: MQL vs MT-PPO on leg-scaled MuJoCo bodies (seed 003).

use crate::choices::{Body, Experiment, MorphMethod, Preset, name};
use crate::{Format, print_json, threads};
use clap::Args;
use metarl_core::validate::Validate;
use metarl_core::{Error, Result};
use metarl_lab::studies::morphology::{
    self, MorphologyConfig, MorphologyOptions, MorphologySummary,
};
use metarl_records::config::Layer;
use metarl_records::run::RunOptions;
use std::path::{Path, PathBuf};

/// Arguments of `metarl study morphology`.
#[derive(Args, Debug)]
pub struct MorphologyArgs {
    /// Body. Not needed with --resume.
    #[arg(long, value_enum)]
    env: Option<Body>,
    /// multitask (train and test on 3 variants) or zeroshot (train on 2, test on the third).
    /// Not needed with --resume.
    #[arg(long, value_enum)]
    experiment: Option<Experiment>,
    /// Budget: quick (minutes), paper (1M steps per method and seed) or smoke (seconds);
    /// default quick.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Comma-separated seeds (default 1,2,3).
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Comma-separated methods (default: all the study knows).
    #[arg(long, value_enum, value_delimiter = ',')]
    methods: Option<Vec<MorphMethod>>,
    /// Training env steps per method and seed (default: the preset's).
    #[arg(long)]
    steps: Option<u64>,
    /// MT-PPO observes a one-hot task id (multitask only).
    #[arg(long)]
    task_id: bool,
    /// Study config (TOML) over the preset: any keys of a run folder's config.toml, e.g. a
    /// whole saved config.toml to repeat a study. Its env, experiment and preset stand in for
    /// the flags.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override any config key, after --config (repeatable; see the run's config.toml). MQL
    /// ablations are one flag each: --set mql.adapt.propensity=false, mql.adapt.proximal=false,
    /// mql.adapt.fixed_lambda=0.5, mql.adapt.meta_updates=0, mql.adapt.reset_optimizer=false,
    /// mql.context=false.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run folder to create (default: runs/morphology/<stamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Root folder of run folders.
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Continue the interrupted study in this run folder: finished (method, seed) cells are
    /// kept, the others resume from their last checkpoint (only --threads,
    /// --checkpoint-every, --quiet and --format may be given with it).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
    /// Show where every (method, seed) cell of the study in this run folder stands (done,
    /// running, started, i.e. begun but not yet checkpointed, or not started; env steps,
    /// latest evaluation, wall time) and exit; safe while the study runs. Only --format may be
    /// given with it.
    #[arg(long, value_name = "RUN_DIR")]
    status: Option<PathBuf>,
    /// Draw the seed's Figure 2 or 3 into this PNG file from studies of one experiment
    /// (--studies), one panel per study, and exit. A study still running is drawn as far as
    /// its cells' last checkpoints (safe while it runs). Only --studies and --format may be
    /// given with it.
    #[arg(long, value_name = "PNG", requires = "studies")]
    figure: Option<PathBuf>,
    /// Comma-separated run folders of studies for --figure, e.g. the HalfCheetah and the Ant
    /// study of one experiment.
    #[arg(long, value_delimiter = ',', value_name = "DIR", requires = "figure")]
    studies: Option<Vec<PathBuf>>,
    /// Checkpoint every (method, seed) cell after every this many evaluations.
    #[arg(long, default_value_t = 1)]
    checkpoint_every: usize,
    /// Worker threads, one job (method, seed) each (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress messages.
    #[arg(long, short)]
    quiet: bool,
    /// Output format of the summary.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

/// Runs `metarl study morphology`: draws a figure (`--figure`), reports a study's state
/// (`--status`), or runs a study, new or resumed.
pub fn run(a: MorphologyArgs) -> Result<()> {
    if let (Some(png), Some(dirs)) = (&a.figure, &a.studies) {
        return figure(&a, png, dirs);
    }
    if let Some(dir) = &a.status {
        return status(&a, dir);
    }
    let threads = threads(a.threads)?;
    let new_study = study_flags(&a);
    let (config, out, resume) = match a.resume {
        Some(dir) => {
            if new_study {
                return Err(Error::Usage(
                    "--resume continues a study with its saved config.toml; only --threads, \
                     --checkpoint-every, --quiet and --format may be given with it"
                        .into(),
                ));
            }
            (morphology::load_config(&dir)?, Some(dir), true)
        }
        None => (new_config(&a)?, a.out.clone(), false),
    };
    let summary = morphology::run(
        &config,
        &MorphologyOptions {
            resume,
            checkpoint_every: a.checkpoint_every,
            ..MorphologyOptions::new(RunOptions::new(a.runs, out, threads, a.quiet))
        },
    )?;
    match a.format {
        Format::Json => print_json(&summary),
        Format::Text => {
            print_summary(&summary);
            Ok(())
        }
    }
}

/// `--figure PNG --studies DIRS`: the seed's figure of the given studies, one panel each.
fn figure(a: &MorphologyArgs, png: &Path, dirs: &[PathBuf]) -> Result<()> {
    if study_flags(a) || a.resume.is_some() || a.status.is_some() || a.threads.is_some() {
        return Err(Error::Usage(
            "--figure only draws studies' curves; only --studies and --format may be given \
             with it"
                .into(),
        ));
    }
    let charts = morphology::figure(dirs)?;
    let written = metarl_draw::plot::save_with_svg(&charts, png)?;
    let (width, height) = metarl_draw::plot::png_size(&charts)?;
    let out = serde_json::json!({
        "figure": png,
        "panels": dirs.len(),
        "files": written,
        "width": width,
        "height": height,
    });
    match a.format {
        Format::Json => print_json(&out),
        Format::Text => {
            let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
            println!(
                "{}: {} panels, {width}x{height} px",
                names.join(" and "),
                dirs.len(),
            );
            Ok(())
        }
    }
}

/// `--status DIR`: where every cell of the study in `dir` stands.
fn status(a: &MorphologyArgs, dir: &Path) -> Result<()> {
    if study_flags(a) || a.resume.is_some() || a.threads.is_some() {
        return Err(Error::Usage(
            "--status only reads a study's run folder; only --format may be given with it".into(),
        ));
    }
    let cells = morphology::status(dir)?;
    match a.format {
        Format::Json => print_json(&cells),
        Format::Text => {
            print_status(&cells);
            let board = dir.join(morphology::BOARD);
            if board.is_dir() {
                println!("curves: tensorboard --logdir {}", board.display());
            }
            Ok(())
        }
    }
}

/// A new study's config: the preset picked by `--env`, `--experiment` and `--preset` (or by
/// the same keys in `--config` / `--set`), then the `--config` file, the `--set` overrides and
/// the named flags, validated before any work starts.
fn new_config(a: &MorphologyArgs) -> Result<MorphologyConfig> {
    let mut layers = Vec::new();
    if let Some(path) = &a.config {
        layers.push(Layer::from_file(path)?);
    }
    let mut sets = Layer::new("--set");
    for s in &a.set {
        sets.set_expr(s)?;
    }
    layers.push(sets);
    let mut config = morphology::resolve_config(
        &layers,
        a.env.as_ref().map(name).as_deref(),
        a.experiment.as_ref().map(name).as_deref(),
        a.preset.as_ref().map(name).as_deref(),
    )?;
    if let Some(s) = &a.seeds {
        config.seeds = s.clone();
    }
    if let Some(m) = &a.methods {
        config.methods = m.iter().map(name).collect();
    }
    if let Some(s) = a.steps {
        config.total_steps = s;
    }
    if a.task_id {
        config.mtppo.task_id = true;
    }
    config.validate()?;
    Ok(config)
}

/// Whether any flag that defines a new study was given (refused with --resume and --status,
/// which take the study from its run folder).
fn study_flags(a: &MorphologyArgs) -> bool {
    a.env.is_some()
        || a.experiment.is_some()
        || a.preset.is_some()
        || a.seeds.is_some()
        || a.methods.is_some()
        || a.steps.is_some()
        || a.task_id
        || a.config.is_some()
        || !a.set.is_empty()
        || a.out.is_some()
}

fn print_status(cells: &[morphology::CellStatus]) {
    let num = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.1}"));
    let time = |s: f64| {
        if s < 3600.0 {
            format!("{:.0} min", s / 60.0)
        } else {
            format!("{:.1} h", s / 3600.0)
        }
    };
    println!(
        "{:<14} {:<12} {:>21} {:>12} {:>12} {:>9} {:>9}",
        "cell", "state", "env steps", "eval return", "adapted", "wall", "left"
    );
    for c in cells {
        println!(
            "{:<14} {:<12} {:>21} {:>12} {:>12} {:>9} {:>9}",
            c.cell,
            c.state,
            format!("{} / {}", c.env_steps, c.total_steps),
            num(c.eval_return),
            num(c.adapted_return),
            time(c.wall_seconds),
            c.eta_seconds.map_or("-".to_string(), time)
        );
    }
}

fn print_summary(s: &MorphologySummary) {
    println!("run folder: {}", s.run_dir.display());
    println!(
        "morphology {} on {} ({}): {} seeds, {} env steps per method and seed, {:.1} s on {} threads",
        s.experiment,
        s.env,
        s.preset,
        s.seeds.len(),
        s.total_steps,
        s.wall_seconds,
        s.threads
    );
    for r in &s.results {
        println!(
            "  {:<28} eval return {:>9.1} before, {:>9.1} final ({:.1} to {:.1}), {:>9.1} last quarter",
            morphology::method_label(&r.method),
            r.initial_return,
            r.final_return,
            r.final_range.0,
            r.final_range.1,
            r.late_return
        );
    }
}

/// `metarl bench mql`.
pub fn bench(env: Body, preset: Preset, steps: u64, format: Format) -> Result<()> {
    let config = MorphologyConfig::preset(&name(&preset), &name(&env), "multitask")?;
    let report = morphology::bench_mql_mujoco(&config, steps)?;
    match format {
        Format::Json => print_json(&report),
        Format::Text => {
            println!(
                "mql ({} preset, {}): {:.0} training steps/s ({:.0} TD3 updates/s) over {} steps; \
                 parameters {}",
                report.preset,
                report.env,
                report.steps_per_second,
                report.updates_per_second,
                report.steps,
                report.params_fingerprint
            );
            Ok(())
        }
    }
}
