//! Executors map [`Job`]s to [`JobResult`]s. Results come back in job order and depend only on
//! the jobs, never on how many workers ran them or in which order they finished.

use crate::inner_loop::JobResult;
use crate::job::Job;
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Runs batches of inner loops.
pub trait Executor: Send + Sync {
    /// Short name for logs (`local-2`, `ray`, ...).
    fn name(&self) -> String;

    /// Runs every job; result `i` belongs to job `i`. If jobs fail, the error of the lowest
    /// failing index is returned, so the error too is independent of scheduling.
    fn run(&self, jobs: &[Job]) -> Result<Vec<JobResult>>;
}

/// Where one worker's time went over an executor's runs (seconds, summed over runs). Worker
/// `w` is the `w`-th thread of every run; the calling thread is the last worker of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorkerProfile {
    /// Jobs this worker ran.
    pub jobs: u64,
    /// Time inside [`Job::run`].
    pub busy_seconds: f64,
    /// From the start of a run to this worker taking its first job (thread start-up).
    pub start_seconds: f64,
    /// From this worker finding no job left to the end of the run: waiting for the slowest
    /// worker (load imbalance) plus thread exit and join.
    pub tail_seconds: f64,
    /// Time this worker's thread was on a CPU (Linux `/proc/thread-self/schedstat`; `None`
    /// elsewhere).
    pub cpu_seconds: Option<f64>,
    /// Time this worker's thread was runnable but waiting for a CPU (same source): the cost
    /// of other processes on the machine.
    pub runqueue_seconds: Option<f64>,
}

/// Where an executor's time went: per-worker busy and waiting time and the wall time of its
/// runs, for benchmarks (Amdahl's serial fraction is the caller's wall time outside
/// `run_seconds`). Timing only: it never changes what a run computes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExecutorProfile {
    /// Calls of [`Executor::run`].
    pub runs: u64,
    /// Jobs run.
    pub jobs: u64,
    /// Wall time inside [`Executor::run`], from the call to the results being returned.
    pub run_seconds: f64,
    /// One entry per worker slot.
    pub workers: Vec<WorkerProfile>,
}

impl ExecutorProfile {
    /// Summed busy time over all workers.
    pub fn busy_seconds(&self) -> f64 {
        self.workers.iter().map(|w| w.busy_seconds).sum()
    }

    /// Mean fraction of the runs' wall time the workers spent in jobs (1 = no waiting).
    pub fn utilisation(&self) -> f64 {
        let slots = self.workers.len() as f64 * self.run_seconds;
        if slots > 0.0 {
            self.busy_seconds() / slots
        } else {
            0.0
        }
    }
}

/// On-CPU and run-queue nanoseconds of the calling thread, where Linux reports them.
fn thread_schedstat() -> Option<(u64, u64)> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let mut it = s.split_whitespace().map(|x| x.parse::<u64>().ok());
    Some((it.next()??, it.next()??))
}

/// One worker's figures for one run.
#[derive(Default)]
struct WorkerRun {
    jobs: u64,
    busy: f64,
    start: f64,
    /// Seconds from the run's start to the end of this worker's last job.
    finished: f64,
    sched: Option<(u64, u64)>,
}

/// In-process worker threads pulling jobs from a shared counter.
///
/// Clones share one [`ExecutorProfile`].
#[derive(Clone, Debug)]
pub struct LocalExecutor {
    threads: usize,
    profile: Arc<Mutex<ExecutorProfile>>,
}

impl LocalExecutor {
    /// An executor with `threads` workers (at least 1).
    pub fn new(threads: usize) -> Result<Self> {
        if threads == 0 {
            return Err(Error::invalid("executor threads", 0, "at least 1"));
        }
        Ok(Self::with_threads(threads))
    }

    /// One worker per available core.
    pub fn available() -> Self {
        Self::with_threads(std::thread::available_parallelism().map_or(1, |n| n.get()))
    }

    fn with_threads(threads: usize) -> Self {
        LocalExecutor {
            threads,
            profile: Arc::new(Mutex::new(ExecutorProfile::default())),
        }
    }

    /// Number of workers.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Where the time went in the runs so far.
    pub fn profile(&self) -> ExecutorProfile {
        self.profile.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// Runs jobs `next..` as one worker, timing each; `t0` is the start of the run.
    fn work(
        jobs: &[Job],
        next: &AtomicUsize,
        t0: Instant,
        mut put: impl FnMut(usize, Result<JobResult>),
    ) -> WorkerRun {
        let sched0 = thread_schedstat();
        let mut w = WorkerRun {
            start: t0.elapsed().as_secs_f64(),
            ..WorkerRun::default()
        };
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(job) = jobs.get(i) else { break };
            let s = Instant::now();
            let r = job.run();
            w.busy += s.elapsed().as_secs_f64();
            w.jobs += 1;
            put(i, r);
        }
        w.finished = t0.elapsed().as_secs_f64();
        w.sched = sched0
            .zip(thread_schedstat())
            .map(|((c0, q0), (c1, q1))| (c1.saturating_sub(c0), q1.saturating_sub(q0)));
        w
    }

    fn record(&self, jobs: usize, wall: f64, runs: &[WorkerRun]) {
        let Ok(mut p) = self.profile.lock() else {
            return;
        };
        p.runs += 1;
        p.jobs += jobs as u64;
        p.run_seconds += wall;
        if p.workers.len() < runs.len() {
            p.workers.resize(runs.len(), WorkerProfile::default());
        }
        for (acc, w) in p.workers.iter_mut().zip(runs) {
            acc.jobs += w.jobs;
            acc.busy_seconds += w.busy;
            acc.start_seconds += w.start;
            acc.tail_seconds += (wall - w.finished).max(0.0);
            let ns = |x: u64| x as f64 * 1e-9;
            match w.sched {
                Some((cpu, queue)) => {
                    *acc.cpu_seconds.get_or_insert(0.0) += ns(cpu);
                    *acc.runqueue_seconds.get_or_insert(0.0) += ns(queue);
                }
                None => {
                    acc.cpu_seconds = None;
                    acc.runqueue_seconds = None;
                }
            }
        }
    }
}

impl Executor for LocalExecutor {
    fn name(&self) -> String {
        format!("local-{}", self.threads)
    }

    fn run(&self, jobs: &[Job]) -> Result<Vec<JobResult>> {
        let t0 = Instant::now();
        let workers = self.threads.min(jobs.len());
        let next = AtomicUsize::new(0);
        if workers <= 1 {
            let mut out = Vec::with_capacity(jobs.len());
            let w = Self::work(jobs, &next, t0, |_, r| out.push(r));
            self.record(jobs.len(), t0.elapsed().as_secs_f64(), &[w]);
            return out.into_iter().collect();
        }
        let slots: Vec<Mutex<Option<Result<JobResult>>>> =
            jobs.iter().map(|_| Mutex::new(None)).collect();
        let put = |i: usize, r: Result<JobResult>| {
            if let Ok(mut slot) = slots[i].lock() {
                *slot = Some(r);
            }
        };
        let runs: Vec<WorkerRun> = std::thread::scope(|s| {
            // The caller is the last worker: one thread fewer to start and join per run.
            let handles: Vec<_> = (1..workers)
                .map(|_| s.spawn(|| Self::work(jobs, &next, t0, put)))
                .collect();
            let mine = Self::work(jobs, &next, t0, put);
            // A panicked worker leaves its slots empty; that is reported below.
            let mut runs: Vec<WorkerRun> =
                handles.into_iter().filter_map(|h| h.join().ok()).collect();
            runs.push(mine);
            runs
        });
        self.record(jobs.len(), t0.elapsed().as_secs_f64(), &runs);
        slots
            .into_iter()
            .enumerate()
            .map(|(i, slot)| {
                slot.into_inner()
                    .map_err(|_| Error::Other(format!("worker running job {i} panicked")))?
                    .ok_or_else(|| {
                        Error::Other(format!("job {i} was not run (a worker panicked)"))
                    })?
            })
            .collect()
    }
}
