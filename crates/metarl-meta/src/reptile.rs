//! Reptile (Nichol et al. 2018) and the Team Grasp report's multi-headed Reptile (its
//! Algorithm 1), one implementation: per iteration, N tasks are each adapted from theta by k
//! inner iterations, giving phi_i; then theta moves towards mean(phi_i), either by
//! interpolation (`theta += beta (mean phi - theta)`) or by feeding the pseudo-gradient
//! `theta - mean phi` to Adam, as the report's code did. N = 1 is Reptile; a
//! [`HeadSchedule`] makes N grow from 1 to its target over the run (the report's second
//! hypothesis).

use crate::executor::Executor;
use crate::inner_loop::{Counts, JobOutput};
use crate::job::InnerConfig;
use crate::outer::{
    MetaIterationStats, MetaLearner, OuterAdam, OuterState, batch, restore_outer, run_batch,
    save_outer, step_norm, summarize,
};
use crate::params::MetaParams;
use metarl_core::{Error, Result, Task};
use metarl_nn::Checkpoint;
use serde::{Deserialize, Serialize};

/// How many tasks (heads) an iteration adapts: `start` at iteration 0, growing linearly to
/// `target` at iteration `ramp_iterations` and staying there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeadSchedule {
    /// Heads at the first iteration (at least 1).
    pub start: usize,
    /// Heads from `ramp_iterations` on.
    pub target: usize,
    /// Iterations of the ramp (0: `target` from the start).
    pub ramp_iterations: u64,
}

impl HeadSchedule {
    /// Always `n` heads.
    pub fn fixed(n: usize) -> Self {
        HeadSchedule {
            start: n,
            target: n,
            ramp_iterations: 0,
        }
    }

    /// From 1 head to `target` over `iterations` iterations, reaching it at the last one.
    pub fn ramp(target: usize, iterations: u64) -> Self {
        HeadSchedule {
            start: 1,
            target,
            ramp_iterations: iterations.saturating_sub(1),
        }
    }

    /// Heads at iteration `it`.
    pub fn heads_at(&self, it: u64) -> usize {
        if self.ramp_iterations == 0 || it >= self.ramp_iterations {
            return self.target;
        }
        let (s, t) = (self.start as i128, self.target as i128);
        let n = s + (t - s) * i128::from(it) / i128::from(self.ramp_iterations);
        n.max(1) as usize
    }

    fn validate(&self) -> Result<()> {
        if self.start == 0 || self.target == 0 {
            return Err(Error::invalid(
                "reptile.heads",
                format!("start {} target {}", self.start, self.target),
                "at least 1 head",
            ));
        }
        Ok(())
    }
}

/// Reptile's outer step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ReptileStep {
    /// `theta += beta * (mean phi - theta)` (beta = 1 replaces theta by mean phi exactly).
    Interpolate {
        /// Outer step size in (0, 1].
        beta: f32,
    },
    /// Adam on the pseudo-gradient `theta - mean phi` (the report's code).
    Adam {
        /// Meta learning rate (the report: 1e-3).
        lr: f64,
    },
}

/// Settings of [`Reptile`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReptileConfig {
    /// The inner learner.
    pub inner: InnerConfig,
    /// k: inner iterations per task (the report's one PPO `learn()` call).
    pub inner_iterations: usize,
    /// N per iteration.
    pub heads: HeadSchedule,
    /// Outer step.
    pub step: ReptileStep,
    /// Run seed: task batches and inner seeds derive from it.
    pub seed: u64,
}

/// The outer step as it runs: [`ReptileStep`] with its optimiser state, built from the config
/// once, so the step and its state cannot disagree.
enum Outer {
    /// `theta += beta * (mean phi - theta)`.
    Interpolate { beta: f32 },
    /// Adam on the pseudo-gradient, with its moments.
    Adam(OuterAdam),
}

impl Outer {
    /// The optimiser state a checkpoint holds (none for interpolation).
    fn adam(&self) -> Option<&OuterAdam> {
        match self {
            Outer::Interpolate { .. } => None,
            Outer::Adam(adam) => Some(adam),
        }
    }

    fn adam_mut(&mut self) -> Option<&mut OuterAdam> {
        match self {
            Outer::Interpolate { .. } => None,
            Outer::Adam(adam) => Some(adam),
        }
    }
}

/// Reptile / multi-headed Reptile.
pub struct Reptile {
    config: ReptileConfig,
    name: String,
    tasks: Vec<Task>,
    theta: MetaParams,
    outer: Outer,
    iteration: u64,
    counts: Counts,
}

impl Reptile {
    /// A meta-learner on `tasks`, starting from `theta` (e.g. the inner learner's
    /// `initial_params(seed)`, shared by every method of a comparison).
    pub fn new(config: ReptileConfig, tasks: Vec<Task>, theta: MetaParams) -> Result<Self> {
        config.heads.validate()?;
        if config.inner_iterations == 0 {
            return Err(Error::invalid(
                "reptile.inner_iterations",
                0,
                "at least 1 (Reptile's k; k > 1 differs from joint training)",
            ));
        }
        if tasks.is_empty() {
            return Err(Error::invalid("meta-training tasks", 0, "at least 1"));
        }
        let outer = match config.step {
            ReptileStep::Interpolate { beta } => {
                if !(beta > 0.0 && beta <= 1.0) {
                    return Err(Error::invalid("reptile.beta", beta, "0 < beta <= 1"));
                }
                Outer::Interpolate { beta }
            }
            ReptileStep::Adam { lr } => Outer::Adam(OuterAdam::new(&theta, lr)?),
        };
        let name = if config.heads == HeadSchedule::fixed(1) {
            "reptile"
        } else {
            "mh-reptile"
        };
        Ok(Reptile {
            name: name.into(),
            config,
            tasks,
            theta,
            outer,
            iteration: 0,
            counts: Counts::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &ReptileConfig {
        &self.config
    }

    /// One iteration on explicit tasks and inner seeds (one each per head); [`Reptile::iterate`]
    /// draws them from the run seed.
    pub fn step(
        &mut self,
        tasks: &[Task],
        seeds: &[u64],
        exec: &dyn Executor,
    ) -> Result<MetaIterationStats> {
        let results = run_batch(
            exec,
            &self.theta,
            tasks,
            seeds,
            &self.config.inner,
            self.config.inner_iterations,
            JobOutput::Params,
            "Reptile heads",
        )?;
        let phis: Vec<&MetaParams> = results.iter().map(|r| &r.params).collect();
        let mean_phi = MetaParams::mean(&phis)?;
        let before = self.theta.clone();
        match &mut self.outer {
            Outer::Adam(adam) => {
                let mut gp = self.theta.policy.clone();
                let mut gv = self.theta.value.clone();
                metarl_nn::params::axpy(-1.0, &mean_phi.policy, &mut gp);
                metarl_nn::params::axpy(-1.0, &mean_phi.value, &mut gv);
                adam.step(&mut self.theta, &gp, &gv)?;
            }
            Outer::Interpolate { beta } => self.theta.move_towards(&mean_phi, *beta)?,
        }
        // The normaliser follows the adapted learners: it describes the observations phi saw.
        self.theta.obs_stats = mean_phi.obs_stats;
        let mut stats = summarize(self.iteration, &results, 1);
        stats.theta_step = step_norm(&before, &self.theta);
        self.counts.add(&stats.counts);
        self.iteration += 1;
        Ok(stats)
    }
}

impl MetaLearner for Reptile {
    fn name(&self) -> &str {
        &self.name
    }

    fn iterate(&mut self, exec: &dyn Executor) -> Result<MetaIterationStats> {
        let n = self.config.heads.heads_at(self.iteration);
        let (tasks, seeds) = batch(&self.tasks, n, self.config.seed, self.iteration)?;
        self.step(&tasks, &seeds, exec)
    }

    fn theta(&self) -> &MetaParams {
        &self.theta
    }

    fn counts(&self) -> Counts {
        self.counts
    }

    fn iteration(&self) -> u64 {
        self.iteration
    }

    fn checkpoint(&self, ck: &mut Checkpoint, prefix: &str) -> Result<()> {
        save_outer(
            ck,
            prefix,
            &self.name,
            &self.theta,
            self.outer.adam(),
            self.iteration,
            &self.counts,
        )
    }

    fn restore(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        restore_outer(
            ck,
            prefix,
            OuterState {
                name: &self.name,
                theta: &mut self.theta,
                adam: self.outer.adam_mut(),
                iteration: &mut self.iteration,
                counts: &mut self.counts,
            },
        )
    }
}
