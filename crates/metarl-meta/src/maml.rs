//! MAML, first- and second-order: one [`Maml`] whose [`MamlOrder`] says which gradient the
//! outer step takes.
//!
//! First order ([`Maml::first_order`]) is MAML as the Team Grasp report ran it: adapt each task of the batch
//! from theta with k inner PPO iterations, collect one more rollout at the adapted parameters
//! phi_i, take the PPO loss gradient there, average over tasks and apply it to theta with Adam
//! (meta lr). The first-order approximation uses the gradient at phi_i as the gradient at
//! theta, ignoring the Jacobian of the inner loop.
//!
//! Second order ([`Maml::second_order`]) is MAML as Finn et al. (2017) ran it for RL: the inner loop is one or a
//! few vanilla policy-gradient steps ([`crate::pg`]) and the outer gradient flows back through
//! them with exact Hessian-vector products, `(I - α H_in) ∇L_out(phi)` per step; the task
//! average goes to Adam (meta lr). Finn et al. took the outer step with TRPO; here it is Adam.
//!
//! Both orders share everything else: a task batch per iteration from the run seed
//! (`outer::batch`), one [`Job`](crate::job::Job) per task on the executor
//! (`outer::run_batch`), the averaged gradient with Adam on theta (`gradient_step`, below),
//! and the checkpoint record. The inner loop a job runs is [`crate::inner::PpoInner`]'s
//! (first order: PPO iterations, then PPO's loss gradient at phi) or [`crate::pg::PgInner`]'s
//! (second order); the crate docs trace one first-order iteration through every module.

use crate::executor::Executor;
use crate::inner_loop::{Counts, Gradient, JobOutput};
use crate::job::InnerConfig;
use crate::outer::{
    MetaIterationStats, MetaLearner, OuterAdam, OuterState, batch, restore_outer, run_batch,
    save_outer, step_norm, summarize,
};
use crate::params::MetaParams;
use crate::pg::PgInner;
use metarl_core::validate::{Validate, positive};
use metarl_core::{Error, Result, Task};
use metarl_nn::Checkpoint;
use serde::{Deserialize, Serialize};

/// Settings of first-order MAML ([`Maml::first_order`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FoMamlConfig {
    /// The inner learner.
    pub inner: InnerConfig,
    /// Inner iterations before the outer gradient (the report: one PPO `learn()` call).
    pub inner_iterations: usize,
    /// Tasks per iteration (the report's code: 8; Table 1: 10).
    pub task_batch: usize,
    /// Adam learning rate of the outer step (the report: 1e-3).
    pub meta_lr: f64,
    /// Run seed.
    pub seed: u64,
}

/// Settings of second-order MAML ([`Maml::second_order`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MamlConfig {
    /// The policy-gradient inner learner (its `lr` is the inner step size alpha).
    pub pg: PgInner,
    /// Inner policy-gradient steps per task (at least 1; Finn et al.: 1).
    pub inner_steps: usize,
    /// Tasks per iteration (Finn et al.: 20 for 2-D navigation).
    pub task_batch: usize,
    /// Adam learning rate of the outer step.
    pub meta_lr: f64,
    /// Run seed.
    pub seed: u64,
}

impl Validate for MamlConfig {
    fn validate(&self) -> Result<()> {
        self.pg.validate()?;
        if self.inner_steps == 0 {
            return Err(Error::invalid(
                "maml.inner_steps",
                0,
                "at least 1 (with none there is nothing to differentiate through)",
            ));
        }
        if self.task_batch == 0 {
            return Err(Error::invalid("maml.task_batch", 0, "at least 1"));
        }
        positive("maml.meta_lr", self.meta_lr)
    }
}

/// Which gradient MAML's outer step takes, with the settings of that order.
#[derive(Clone, Debug, PartialEq)]
pub enum MamlOrder {
    /// The gradient at the adapted parameters, taken as the gradient at theta (any inner
    /// learner; the report's PPO).
    First(FoMamlConfig),
    /// The exact gradient through vanilla policy-gradient inner steps.
    Second(MamlConfig),
}

impl MamlOrder {
    /// The learner's name in run folders and checkpoints.
    pub fn name(&self) -> &'static str {
        match self {
            MamlOrder::First(_) => "maml-fo",
            MamlOrder::Second(_) => "maml",
        }
    }

    fn task_batch(&self) -> usize {
        match self {
            MamlOrder::First(c) => c.task_batch,
            MamlOrder::Second(c) => c.task_batch,
        }
    }

    fn seed(&self) -> u64 {
        match self {
            MamlOrder::First(c) => c.seed,
            MamlOrder::Second(c) => c.seed,
        }
    }

    /// Inner iterations (steps) per task and what each job returns.
    fn inner_work(&self) -> (usize, JobOutput) {
        match self {
            MamlOrder::First(c) => (c.inner_iterations, JobOutput::GradientAfter),
            MamlOrder::Second(c) => (c.inner_steps, JobOutput::SecondOrderGradient),
        }
    }
}

/// MAML of either order.
pub struct Maml {
    order: MamlOrder,
    inner: InnerConfig,
    tasks: Vec<Task>,
    theta: MetaParams,
    adam: OuterAdam,
    iteration: u64,
    counts: Counts,
}

impl Maml {
    /// First-order MAML on `tasks` starting from `theta`, with any inner learner.
    pub fn first_order(config: FoMamlConfig, tasks: Vec<Task>, theta: MetaParams) -> Result<Self> {
        if config.task_batch == 0 {
            return Err(Error::invalid("maml.task_batch", 0, "at least 1"));
        }
        if tasks.is_empty() {
            return Err(Error::invalid("meta-training tasks", 0, "at least 1"));
        }
        let adam = OuterAdam::new(&theta, config.meta_lr)?;
        Ok(Maml {
            inner: config.inner.clone(),
            order: MamlOrder::First(config),
            tasks,
            theta,
            adam,
            iteration: 0,
            counts: Counts::default(),
        })
    }

    /// Second-order MAML on `tasks` starting from `theta` (e.g. `config.pg.initial_params(seed)`,
    /// PPO's initialisation, shared by every method of a comparison). The settings, the task
    /// list and theta's shape are checked before any work.
    pub fn second_order(config: MamlConfig, tasks: Vec<Task>, theta: MetaParams) -> Result<Self> {
        config.validate()?;
        if tasks.is_empty() {
            return Err(Error::invalid("meta-training tasks", 0, "at least 1"));
        }
        let env = config.pg.env.make()?;
        let policy = config.pg.policy(env.as_ref())?;
        if theta.policy.len() != policy.num_params() {
            return Err(Error::invalid(
                "theta's policy parameters",
                format!("{} values", theta.policy.len()),
                format!(
                    "{} values (the pg learner's network for {})",
                    policy.num_params(),
                    config.pg.env.name
                ),
            ));
        }
        theta.obs_stats.check(env.observation_space().flat_dim())?;
        let adam = OuterAdam::new(&theta, config.meta_lr)?;
        Ok(Maml {
            inner: InnerConfig::Pg(config.pg.clone()),
            order: MamlOrder::Second(config),
            tasks,
            theta,
            adam,
            iteration: 0,
            counts: Counts::default(),
        })
    }

    /// The order and its settings.
    pub fn order(&self) -> &MamlOrder {
        &self.order
    }

    /// One iteration on explicit tasks and inner seeds: a job per task (returning the gradient
    /// at the adapted parameters, or through the inner steps for the second order), then Adam
    /// on the mean gradient.
    pub fn step(
        &mut self,
        tasks: &[Task],
        seeds: &[u64],
        exec: &dyn Executor,
    ) -> Result<MetaIterationStats> {
        let (inner_iterations, output) = self.order.inner_work();
        let results = run_batch(
            exec,
            &self.theta,
            tasks,
            seeds,
            &self.inner,
            inner_iterations,
            output,
            "MAML task batch",
        )?;
        let stats = gradient_step(&mut self.theta, &mut self.adam, &results, self.iteration)?;
        self.counts.add(&stats.counts);
        self.iteration += 1;
        Ok(stats)
    }
}

impl MetaLearner for Maml {
    fn name(&self) -> &str {
        self.order.name()
    }

    fn iterate(&mut self, exec: &dyn Executor) -> Result<MetaIterationStats> {
        let (tasks, seeds) = batch(
            &self.tasks,
            self.order.task_batch(),
            self.order.seed(),
            self.iteration,
        )?;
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
            self.order.name(),
            &self.theta,
            Some(&self.adam),
            self.iteration,
            &self.counts,
        )
    }

    fn restore(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        restore_outer(
            ck,
            prefix,
            OuterState {
                name: self.order.name(),
                theta: &mut self.theta,
                adam: Some(&mut self.adam),
                iteration: &mut self.iteration,
                counts: &mut self.counts,
            },
        )
    }
}

/// The MAML outer step shared by both orders: Adam on the task-averaged gradient (f64 mean in
/// slot order), theta's normaliser from the adapted learners.
fn gradient_step(
    theta: &mut MetaParams,
    adam: &mut OuterAdam,
    results: &[crate::inner_loop::JobResult],
    iteration: u64,
) -> Result<MetaIterationStats> {
    let grads: Vec<&Gradient> = results
        .iter()
        .map(|r| {
            r.gradient
                .as_ref()
                .ok_or_else(|| Error::Other("an inner loop returned no gradient".into()))
        })
        .collect::<Result<_>>()?;
    let gp = mean_f64(
        grads.iter().map(|g| g.policy.as_slice()),
        theta.policy.len(),
    )?;
    let gv = mean_f64(grads.iter().map(|g| g.value.as_slice()), theta.value.len())?;
    let before = theta.clone();
    adam.step(theta, &gp, &gv)?;
    let phis: Vec<&MetaParams> = results.iter().map(|r| &r.params).collect();
    theta.obs_stats = MetaParams::mean(&phis)?.obs_stats;
    let mut stats = summarize(iteration, results, 1);
    stats.theta_step = step_norm(&before, theta);
    Ok(stats)
}

/// Element-wise mean accumulated in f64.
fn mean_f64<'a>(vs: impl Iterator<Item = &'a [f32]>, len: usize) -> Result<Vec<f32>> {
    let mut acc = vec![0.0f64; len];
    let mut n = 0usize;
    for v in vs {
        if v.len() != len {
            return Err(Error::invalid(
                "gradient length",
                v.len(),
                format!("{len}, the length of theta"),
            ));
        }
        for (a, &x) in acc.iter_mut().zip(v) {
            *a += f64::from(x);
        }
        n += 1;
    }
    let n = n.max(1) as f64;
    Ok(acc.into_iter().map(|a| (a / n) as f32).collect())
}
