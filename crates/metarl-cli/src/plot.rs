//! `metarl plot DIR`: redraws a run's or a study's figure from the CSV files in its folder
//! ([`metarl_lab::redraw`]), so a figure can be restyled, smoothed or put on another x axis
//! without rerunning anything. The studies draw their own figures through the same code.

use crate::{Format, print_json};
use clap::{Args, ValueEnum};
use metarl_core::{Error, Result};
use metarl_lab::figures::{PlotOptions, XAxis};
use metarl_lab::redraw;
use std::path::PathBuf;

/// What the x axis counts.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum XArg {
    /// Environment steps.
    Steps,
    /// Iterations (PPO iterations, or a run's `metrics.csv` rows).
    Iterations,
}

/// `metarl plot RUN_OR_STUDY_DIR [--output FILE.svg|png] [--x steps|iterations] [--smooth N]`.
#[derive(Args, Debug)]
pub struct PlotArgs {
    /// A `metarl train` run folder, or a grasp-reach, morphology or reach-ppo study folder
    /// (a morphology study still running is drawn from its cells so far).
    pub dir: PathBuf,
    /// The figure file; `.png` (2x resolution) or `.svg`. Default: the folder's own figure
    /// (`success_vs_iteration`, `return_vs_steps`, or `figure` for a run), PNG and SVG.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// The x axis (default: steps for runs and morphology studies, iterations for the reach
    /// studies).
    #[arg(long, value_enum)]
    pub x: Option<XArg>,
    /// Moving average over N points (1: the raw curves).
    #[arg(long, value_name = "N")]
    pub smooth: Option<usize>,
    /// Output format of the summary line.
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
}

/// Draws the figure and says which files it wrote.
pub fn run(a: PlotArgs) -> Result<()> {
    if a.smooth == Some(0) {
        return Err(Error::invalid(
            "--smooth",
            0,
            "a window of at least 1 point",
        ));
    }
    let opts = PlotOptions {
        x: a.x.map(|x| match x {
            XArg::Steps => XAxis::Steps,
            XArg::Iterations => XAxis::Iterations,
        }),
        smooth: a.smooth,
    };
    let kind = redraw::kind(&a.dir)?;
    let written = redraw::save_figure(&a.dir, a.output.as_deref(), &opts)?;
    match a.format {
        Format::Json => print_json(&serde_json::json!({
            "dir": a.dir,
            "kind": kind.name(),
            "files": written,
        })),
        Format::Text => {
            for f in &written {
                println!("{}", f.display());
            }
            Ok(())
        }
    }
}
