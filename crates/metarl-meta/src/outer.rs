//! What the meta-learners share: the [`MetaLearner`] surface, per-iteration statistics, task
//! batches and inner seeds derived from (run seed, iteration, slot), and the Adam outer step.

use crate::executor::Executor;
use crate::inner_loop::{Counts, JobResult};
use crate::params::MetaParams;
use metarl_core::rng::below;
use metarl_core::{Error, Result, Task, derive_seed, rng_from};
use metarl_nn::Checkpoint;
use metarl_nn::optim::{Adam, AdamConfig};
use serde::{Deserialize, Serialize};

/// Seed coordinates under a meta-learner's seed.
const STREAM_TASKS: u64 = 0;
const STREAM_INNER: u64 = 1;

/// One meta-iteration's figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MetaIterationStats {
    /// Index of the iteration (0-based).
    pub iteration: u64,
    /// Tasks adapted in this iteration (multi-headed Reptile's N).
    pub tasks: usize,
    /// Mean over tasks of the mean training return in the last inner iteration (tasks with no
    /// finished episode are left out; `None` if none finished).
    pub mean_return: Option<f64>,
    /// Same for the training success rate.
    pub success_rate: Option<f64>,
    /// MAML: mean over tasks of the mean return of the outer rollout at the adapted parameters
    /// (the post-adaptation return; `None` for methods without one).
    #[serde(default)]
    pub adapted_return: Option<f64>,
    /// MAML: same for the success rate.
    #[serde(default)]
    pub adapted_success_rate: Option<f64>,
    /// L2 norm of the change of theta's parameters.
    pub theta_step: f64,
    /// Work done in this iteration.
    pub counts: Counts,
}

/// A meta-learner: improves theta one iteration at a time, running inner loops on `exec`.
pub trait MetaLearner {
    /// Method name as reports spell it (`maml-fo`, `maml`, `reptile`, `mh-reptile`).
    fn name(&self) -> &str;
    /// Runs one meta-iteration.
    fn iterate(&mut self, exec: &dyn Executor) -> Result<MetaIterationStats>;
    /// The current theta.
    fn theta(&self) -> &MetaParams;
    /// Work done so far.
    fn counts(&self) -> Counts;
    /// Iterations done so far.
    fn iteration(&self) -> u64;
    /// Stores everything this learner's future depends on besides its settings under
    /// `prefix`: theta, the outer optimiser's moments and step count, the iteration and the
    /// work counts. Task batches and inner seeds derive from (seed, iteration), so no random
    /// generator state is needed: a learner restored from it continues bit-identically.
    fn checkpoint(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        let _ = (ck, prefix);
        Err(Error::Other(format!(
            "meta-learner `{}` cannot be checkpointed",
            self.name()
        )))
    }
    /// Restores what [`MetaLearner::checkpoint`] stored into a learner built with the same
    /// settings; a checkpoint of another method or of other shapes is an error.
    fn restore(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        let _ = (ck, prefix);
        Err(Error::Other(format!(
            "meta-learner `{}` cannot be restored from a checkpoint",
            self.name()
        )))
    }
}

/// The state of an outer loop, borrowed for [`save_outer`] / [`restore_outer`].
pub(crate) struct OuterState<'a> {
    pub(crate) name: &'a str,
    pub(crate) theta: &'a mut MetaParams,
    pub(crate) adam: Option<&'a mut OuterAdam>,
    pub(crate) iteration: &'a mut u64,
    pub(crate) counts: &'a mut Counts,
}

/// [`MetaLearner::checkpoint`] of the learners here: theta's vectors and Adam's moments as
/// tensors, theta's f64 normaliser statistics, the counts and the iteration as metadata
/// (bit patterns / integers, so the round trip is exact).
pub(crate) fn save_outer(
    ck: &mut Checkpoint,
    prefix: &str,
    name: &str,
    theta: &MetaParams,
    adam: Option<&OuterAdam>,
    iteration: u64,
    counts: &Counts,
) -> Result<()> {
    ck.set_meta(&format!("{prefix}.method"), name);
    ck.set_meta(&format!("{prefix}.iteration"), iteration.to_string());
    ck.set_json(&format!("{prefix}.counts"), counts)?;
    ck.insert_vector(&format!("{prefix}.theta.policy"), &theta.policy)?;
    ck.insert_vector(&format!("{prefix}.theta.value"), &theta.value)?;
    // Tensors are f32; the statistics are f64, stored as bit patterns by MetaParams' serde.
    let stats = MetaParams {
        policy: Vec::new(),
        value: Vec::new(),
        obs_stats: theta.obs_stats.clone(),
    };
    ck.set_json(&format!("{prefix}.theta.obs_stats"), &stats)?;
    if let Some(a) = adam {
        ck.insert_adam(&format!("{prefix}.adam.policy"), &a.policy)?;
        ck.insert_adam(&format!("{prefix}.adam.value"), &a.value)?;
    }
    Ok(())
}

/// [`MetaLearner::restore`] of the learners here (the inverse of [`save_outer`]).
pub(crate) fn restore_outer(ck: &Checkpoint, prefix: &str, s: OuterState<'_>) -> Result<()> {
    let corrupt = |what: String| Error::Corrupt {
        path: ck.source().to_path_buf(),
        what,
    };
    let method = ck.require_meta(&format!("{prefix}.method"))?;
    if method != s.name {
        return Err(Error::Usage(format!(
            "{}: the checkpoint is of meta-learner `{method}`, not `{}`",
            ck.source().display(),
            s.name
        )));
    }
    let key = format!("{prefix}.iteration");
    let iteration: u64 = ck
        .require_meta(&key)?
        .parse()
        .map_err(|e| corrupt(format!("metadata `{key}` is not an iteration: {e}")))?;
    let counts: Counts = ck.json(&format!("{prefix}.counts"))?;
    let policy = ck
        .tensor(&format!("{prefix}.theta.policy"), &[s.theta.policy.len()])?
        .to_vec();
    let value = ck
        .tensor(&format!("{prefix}.theta.value"), &[s.theta.value.len()])?
        .to_vec();
    let stats: MetaParams = ck.json(&format!("{prefix}.theta.obs_stats"))?;
    let dim = s.theta.obs_stats.mean.len();
    if stats.obs_stats.mean.len() != dim || stats.obs_stats.var.len() != dim {
        return Err(corrupt(format!(
            "theta's observation statistics have {} values, expected {dim}",
            stats.obs_stats.mean.len()
        )));
    }
    match s.adam {
        Some(a) => {
            ck.restore_adam(&format!("{prefix}.adam.policy"), &mut a.policy)?;
            ck.restore_adam(&format!("{prefix}.adam.value"), &mut a.value)?;
        }
        None => {
            if ck.get(&format!("{prefix}.adam.policy.m")).is_some() {
                return Err(Error::Usage(format!(
                    "{}: the checkpoint has an Adam outer step, this `{}` has none",
                    ck.source().display(),
                    s.name
                )));
            }
        }
    }
    s.theta.policy = policy;
    s.theta.value = value;
    s.theta.obs_stats = stats.obs_stats;
    *s.iteration = iteration;
    *s.counts = counts;
    Ok(())
}

/// `n` task indices into `0..len` for `iteration`: without replacement while `n <= len` (the
/// report's batch of 10 over 10 tasks visits every task), with replacement beyond.
pub fn sample_batch(len: usize, n: usize, seed: u64, iteration: u64) -> Result<Vec<usize>> {
    if len == 0 {
        return Err(Error::invalid("meta-training tasks", 0, "at least 1"));
    }
    let mut rng = rng_from(derive_seed(seed, &[STREAM_TASKS, iteration]));
    if n <= len {
        let mut idx: Vec<usize> = (0..len).collect();
        for i in 0..n {
            let j = i + below(&mut rng, len - i);
            idx.swap(i, j);
        }
        idx.truncate(n);
        Ok(idx)
    } else {
        Ok((0..n).map(|_| below(&mut rng, len)).collect())
    }
}

/// The seed of the inner loop in `slot` of `iteration`.
pub fn inner_seed(seed: u64, iteration: u64, slot: usize) -> u64 {
    derive_seed(seed, &[STREAM_INNER, iteration, slot as u64])
}

/// The tasks and seeds of one iteration.
pub(crate) fn batch(tasks: &[Task], n: usize, seed: u64, it: u64) -> Result<(Vec<Task>, Vec<u64>)> {
    let idx = sample_batch(tasks.len(), n, seed, it)?;
    let seeds = (0..n).map(|s| inner_seed(seed, it, s)).collect();
    Ok((idx.into_iter().map(|i| tasks[i].clone()).collect(), seeds))
}

/// Sums counts and training figures of one iteration's results.
pub(crate) fn summarize(it: u64, results: &[JobResult], outer_steps: u64) -> MetaIterationStats {
    let mut counts = Counts::default();
    let (mut rets, mut succ) = (Vec::new(), Vec::new());
    let (mut a_rets, mut a_succ) = (Vec::new(), Vec::new());
    for r in results {
        counts.add(&r.counts);
        if let Some(last) = r.iterations.last() {
            rets.extend(last.mean_return);
            succ.extend(last.success_rate);
        }
        if let Some(after) = &r.after {
            a_rets.extend(after.mean_return);
            a_succ.extend(after.success_rate);
        }
    }
    counts.outer_steps = outer_steps;
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    MetaIterationStats {
        iteration: it,
        tasks: results.len(),
        mean_return: mean(&rets),
        success_rate: mean(&succ),
        adapted_return: mean(&a_rets),
        adapted_success_rate: mean(&a_succ),
        theta_step: 0.0,
        counts,
    }
}

/// L2 distance between two thetas' parameters.
pub(crate) fn step_norm(a: &MetaParams, b: &MetaParams) -> f64 {
    let d2 = metarl_nn::params::sq_distance(&a.policy, &b.policy)
        + metarl_nn::params::sq_distance(&a.value, &b.value);
    f64::from(d2).sqrt()
}

/// Adam on theta's two parameter vectors (separate moments, one learning rate).
#[derive(Clone, Debug)]
pub(crate) struct OuterAdam {
    policy: Adam,
    value: Adam,
}

impl OuterAdam {
    pub(crate) fn new(theta: &MetaParams, lr: f64) -> Result<Self> {
        let cfg = AdamConfig {
            lr: lr as f32,
            ..AdamConfig::default()
        };
        cfg.validate()?;
        Ok(OuterAdam {
            policy: Adam::new(theta.policy.len(), cfg),
            value: Adam::new(theta.value.len(), cfg),
        })
    }

    /// One step down `(gp, gv)`; a non-finite gradient is refused before anything changes.
    pub(crate) fn step(&mut self, theta: &mut MetaParams, gp: &[f32], gv: &[f32]) -> Result<()> {
        if !(metarl_nn::params::all_finite(gp) && metarl_nn::params::all_finite(gv)) {
            return Err(Error::NonFinite {
                quantity: "meta-gradient".into(),
                step: self.policy.steps(),
            });
        }
        self.policy.step(&mut theta.policy, gp);
        self.value.step(&mut theta.value, gv);
        Ok(())
    }
}

/// One outer iteration's inner loops: theta adapted to each of `tasks` with its own seed
/// (`what` names the batch in errors), run by `exec`, every result checked to have theta's
/// shape.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_batch(
    exec: &dyn Executor,
    theta: &MetaParams,
    tasks: &[Task],
    seeds: &[u64],
    inner: &crate::job::InnerConfig,
    budget: usize,
    output: crate::inner_loop::JobOutput,
    what: &str,
) -> Result<Vec<JobResult>> {
    if tasks.is_empty() || tasks.len() != seeds.len() {
        return Err(Error::invalid(
            what,
            format!("{} tasks and {} seeds", tasks.len(), seeds.len()),
            "as many seeds as tasks, at least one",
        ));
    }
    let jobs: Vec<crate::job::Job> = tasks
        .iter()
        .zip(seeds)
        .map(|(task, &seed)| crate::job::Job {
            params: theta.clone(),
            task: task.clone(),
            config: inner.clone(),
            budget,
            output,
            seed,
        })
        .collect();
    let results = exec.run(&jobs)?;
    if results.len() != jobs.len() {
        return Err(Error::Other(format!(
            "executor `{}` returned {} results for {} jobs",
            exec.name(),
            results.len(),
            jobs.len()
        )));
    }
    for r in &results {
        theta.check_same_shape(&r.params, "adapted parameters")?;
    }
    Ok(results)
}
