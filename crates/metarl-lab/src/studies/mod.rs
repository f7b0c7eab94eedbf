//! The studies that reproduce the seed documents, one module each, behind one [`Study`]
//! interface that the CLI and Python both call, plus what several of them share:
//! [`finetune`] (the PPO fine-tuning stage of the reach studies) and [`run_jobs`].

pub mod finetune;
pub mod grasp;
pub mod morphology;
pub mod reach;

use metarl_core::{Error, Result};
use metarl_meta::{Executor, Job, JobResult};
use metarl_records::config::Layer;
use metarl_records::progress;
use metarl_records::run::RunOptions;
use serde::Serialize;
use std::path::Path;

/// A study: a fixed plan of runs that reproduces a figure of a seed document, started the same
/// way from `metarl study <NAME>` and from Python's `metarl.train({"study": NAME, ...})`.
pub trait Study {
    /// Its name on the command line and in Python configs.
    const NAME: &'static str;
    /// Its settings (`config.toml` of its run folder).
    type Config: Serialize;
    /// What it reports (`summary.json`).
    type Summary: Serialize;
    /// The settings from config layers: the last `preset` key picks the defaults (`quick`
    /// without one), every other key is a config key, as `--set` gives it; checked before any
    /// work starts.
    fn resolve(layers: &[Layer]) -> Result<Self::Config>;
    /// Runs the study into a run folder (its figures and `report.md` included).
    fn run(config: &Self::Config, opts: &RunOptions) -> Result<Self::Summary>;
    /// The run folder a summary describes.
    fn run_dir(summary: &Self::Summary) -> &Path;
}

/// The last `preset` of `layers` (`quick` without one) and the layers without it.
pub fn split_preset(layers: &[Layer]) -> Result<(String, Vec<Layer>)> {
    let mut preset = "quick".to_string();
    let mut rest = Vec::with_capacity(layers.len());
    for layer in layers {
        let mut l = layer.clone();
        match l.table.remove("preset") {
            None => {}
            Some(toml::Value::String(p)) => preset = p,
            Some(other) => {
                return Err(Error::invalid(
                    format!("preset (in {})", l.source),
                    other.to_string(),
                    "a preset name, e.g. \"quick\"",
                ));
            }
        }
        rest.push(l);
    }
    Ok((preset, rest))
}

/// Runs `jobs` on `executor` behind a bar of `what`: the jobs go to the executor a few at a
/// time. Each job is a pure function of its description, so batching changes no result, and
/// the batches keep job order, so the first failing job's error is still the one reported.
/// `threads` sets the batch size (two jobs per thread: the studies' jobs are of equal size, so
/// the wait for a batch's slowest job costs little).
pub fn run_jobs(
    executor: &dyn Executor,
    threads: usize,
    jobs: &[Job],
    what: &str,
    quiet: bool,
) -> metarl_core::Result<Vec<JobResult>> {
    let bar = progress::bar(jobs.len() as u64, what, quiet);
    let batch = 2 * threads.max(1);
    let mut results = Vec::with_capacity(jobs.len());
    for chunk in jobs.chunks(batch) {
        results.extend(executor.run(chunk)?);
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    Ok(results)
}
