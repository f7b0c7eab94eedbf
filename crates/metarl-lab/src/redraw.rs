//! What `metarl plot DIR` runs: recognise a folder from its `config.toml` (a `metarl train`
//! run has `algo`, a morphology study `experiment`, a grasp-reach study `pretrain`, a
//! reach-ppo study `tasks` and `iterations`) and redraw its figure with the builder the
//! study itself draws with when it finishes. Sits above the studies ([`crate::figures`]
//! holds what they share), so no study depends on it.

use crate::figures::{self, PlotOptions, XAxis};
use crate::studies::{grasp, morphology, reach};
use metarl_core::{Error, Result};
use metarl_draw::plot::LineChart;
use std::path::{Path, PathBuf};

/// The kinds of folder [`charts`] can draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A `metarl train` run.
    Run,
    /// `metarl study grasp-reach`.
    GraspReach,
    /// `metarl study morphology`.
    Morphology,
    /// `metarl study reach-ppo`.
    ReachPpo,
}

impl Kind {
    /// The name users know it by (`run`, `grasp-reach`, `morphology`, `reach-ppo`).
    pub fn name(self) -> &'static str {
        match self {
            Kind::Run => "run",
            Kind::GraspReach => "grasp-reach",
            Kind::Morphology => "morphology",
            Kind::ReachPpo => "reach-ppo",
        }
    }
}

/// What kind of folder `dir` is, from the keys of its `config.toml`.
pub fn kind(dir: &Path) -> Result<Kind> {
    let path = dir.join("config.toml");
    if !path.is_file() {
        return Err(Error::Usage(format!(
            "{} is not a run or study folder (no config.toml); `metarl plot` draws the folder \
             of a `metarl train` run or of a grasp-reach, morphology or reach-ppo study",
            dir.display()
        )));
    }
    let text = metarl_core::io::read_to_string(&path)?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| Error::Parse {
        path: path.clone(),
        what: e.to_string(),
    })?;
    let has = |k: &str| table.contains_key(k);
    Ok(if has("algo") {
        Kind::Run
    } else if has("experiment") {
        Kind::Morphology
    } else if has("pretrain") {
        Kind::GraspReach
    } else if has("tasks") && has("iterations") {
        Kind::ReachPpo
    } else {
        return Err(Error::Usage(format!(
            "{}: a config.toml of no run or study `metarl plot` knows (a `metarl train` run, \
             or a grasp-reach, morphology or reach-ppo study)",
            dir.display()
        )));
    })
}

/// The file a folder's own figure is saved as (its SVG goes beside it).
pub fn default_output(dir: &Path, kind: Kind) -> PathBuf {
    dir.join(match kind {
        Kind::Run => figures::RUN_FIGURE,
        Kind::Morphology => morphology::FIGURE,
        Kind::GraspReach => grasp::FIGURE,
        Kind::ReachPpo => reach::FIGURE,
    })
}

/// The folder's figure as charts (one; a study's combined figure is [`morphology::figure`]).
pub fn charts(dir: &Path, opts: &PlotOptions) -> Result<Vec<LineChart>> {
    let chart = match kind(dir)? {
        Kind::Run => figures::run_chart(dir, opts.x.unwrap_or(XAxis::Steps))?,
        Kind::GraspReach => grasp::chart(dir, opts.x.unwrap_or(XAxis::Iterations))?,
        Kind::ReachPpo => reach::chart(dir, opts.x.unwrap_or(XAxis::Iterations))?,
        Kind::Morphology => {
            if opts.x == Some(XAxis::Iterations) {
                return Err(Error::invalid(
                    "--x",
                    "iterations",
                    "steps (a morphology study evaluates every eval_every env steps)",
                ));
            }
            morphology::chart(dir)?
        }
    };
    Ok(vec![figures::finish(chart, opts)?])
}

/// Draws the folder's figure into `output` (format by extension), or, without one, into its
/// own figure path as PNG and SVG; returns the files written.
pub fn save_figure(dir: &Path, output: Option<&Path>, opts: &PlotOptions) -> Result<Vec<PathBuf>> {
    let charts = charts(dir, opts)?;
    figures::save(&charts, output, &default_output(dir, kind(dir)?))
}
