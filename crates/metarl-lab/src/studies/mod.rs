//! The studies that reproduce the seed documents, one module folder each, plus what several of
//! them share: [`finetune`] (the PPO fine-tuning stage of the reach studies) and [`run_jobs`].

pub mod finetune;
pub mod grasp;
pub mod morphology;
pub mod reach;

use metarl_meta::{Executor, Job, JobResult};
use metarl_records::progress;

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
