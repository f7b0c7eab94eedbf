//! `metarl study grasp-reach`: the Team Grasp report's study. First-order MAML (as the report
//! ran it), Reptile and multi-headed Reptile are meta-trained on the reach `train` targets,
//! then each learned initialisation **and** the random one they all started from is fine-tuned
//! with PPO on each `test` target, for each seed; the figure is the report's Figure 2 (success
//! vs PPO iteration, one line per method), the tables its Table 2 (pre-training time) and the
//! iterations to 80 % success, with the report's numbers beside ours.
//!
//! Fairness (the report's rules, section 4.2) is checked in code, and a violated rule stops the
//! study with an error ([`check_plan`], [`check_finetune_work`]):
//! - same goals: every method fine-tunes on the same targets, in the same order, none of them
//!   a meta-training target; every meta-learner trains on the same task set;
//! - same initial parameters: per seed, every meta-learner starts from, and the random
//!   baseline is, `PpoInner::initial_params(seed)` (compared by fingerprint);
//! - same PPO hyper-parameters: every fine-tuning job of every method has the same inner
//!   config, budget and seed for a given (seed, target), and the meta-learners' inner PPO is
//!   the fine-tuning PPO except for its learning rate (the report's inner lr);
//! - work counted: env steps and gradient steps of pre-training and fine-tuning per method
//!   ([`Counts`]); fine-tuning must have cost every method the same.
//!
//! The run folder holds `config.toml`, `pretrain.csv` (one row per method, seed and
//! meta-iteration), `metrics.csv` (one row per method, target, seed and PPO iteration),
//! `curve.csv` (the aggregated curves), `success_vs_iteration.png`, `summary.json`
//! ([`GraspSummary`]), `report.md` and `tb/<method>-seed<seed>/` (TensorBoard: fine-tuning
//! success per PPO iteration, pre-training per meta-iteration). Every file but the wall times
//! (and the event files' wall-clock stamps) is independent of the thread count.

use crate::finetune::{self, Aggregate, REPORT_SEEDS, SUCCESS_THRESHOLD, fmt_iter};
use crate::plot::{LineChart, Series};
use crate::run::RunDir;
pub use crate::study_reach::StudyOptions;
use metarl_algos::ppo::PpoConfig;
use metarl_core::validate::{self, Validate, at_least, in_closed, positive};
use metarl_core::{Error, Result, Task, derive_seed};
use metarl_envs::reach::kinematics::Vec3;
use metarl_envs::reach::tasks;
use metarl_meta::{
    Counts, EnvSpec, Executor, FoMaml, FoMamlConfig, HeadSchedule, InnerConfig, InnerLearner, Job,
    JobResult, LocalExecutor, MetaIterationStats, MetaLearner, MetaParams, PpoInner, Reptile,
    ReptileConfig, ReptileStep,
};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Names of the presets.
pub const PRESETS: [&str; 3] = ["quick", "paper", "smoke"];
/// Seed coordinate of a meta-learner's run seed under the study seed.
const STREAM_PRETRAIN: u64 = 7;

/// A method of the comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// First-order MAML as the report ran it.
    Maml,
    /// Reptile (one task per iteration).
    Reptile,
    /// The report's multi-headed Reptile (N tasks per iteration, averaged).
    MhReptile,
    /// No pre-training: the random initialisation itself.
    Random,
}

impl Method {
    /// Every method, in the order of the tables.
    pub const ALL: [Method; 4] = [
        Method::Maml,
        Method::Reptile,
        Method::MhReptile,
        Method::Random,
    ];
    /// The meta-learners.
    pub const META: [Method; 3] = [Method::Maml, Method::Reptile, Method::MhReptile];
    /// Accepted spellings, for error messages.
    pub const NAMES: &'static str = "maml, reptile, mh-reptile";

    /// Short name (files, JSON).
    pub fn name(self) -> &'static str {
        match self {
            Method::Maml => "maml",
            Method::Reptile => "reptile",
            Method::MhReptile => "mh-reptile",
            Method::Random => "random",
        }
    }

    /// Name as the report's tables spell it.
    pub fn label(self) -> &'static str {
        match self {
            Method::Maml => "MAML (first-order)",
            Method::Reptile => "Reptile",
            Method::MhReptile => "multi-headed Reptile",
            Method::Random => "random init (PPO)",
        }
    }

    /// A meta-learner by name (`maml`, `reptile`, `mh-reptile`).
    pub fn parse_meta(name: &str) -> Result<Method> {
        Method::META
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| Error::invalid("--method", format!("\"{name}\""), Method::NAMES))
    }

    fn index(self) -> u64 {
        Method::ALL.iter().position(|m| *m == self).unwrap_or(0) as u64
    }

    /// The report's own figures for this method (Figure 2, Table 2).
    pub fn report(self) -> ReportFigures {
        match self {
            Method::Maml => ReportFigures {
                iterations_to_80: Some(100),
                success_at_1: Some(0.4),
                pretrain_minutes: Some(13.5),
            },
            Method::Reptile => ReportFigures {
                iterations_to_80: Some(100),
                success_at_1: Some(0.4),
                pretrain_minutes: Some(2.1),
            },
            Method::MhReptile => ReportFigures {
                iterations_to_80: Some(150),
                success_at_1: None,
                pretrain_minutes: Some(2.6),
            },
            Method::Random => ReportFigures {
                iterations_to_80: Some(225),
                success_at_1: None,
                pretrain_minutes: None,
            },
        }
    }
}

/// What the report says of a method. `None`: the report gives no figure (its Figure 2 only
/// shows multi-headed Reptile and random init starting "poor").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReportFigures {
    /// PPO iterations to 80 % success (Figure 2; MAML and Reptile "within 100").
    pub iterations_to_80: Option<u32>,
    /// Success at the first PPO iteration ("around 40 %").
    pub success_at_1: Option<f64>,
    /// Pre-training time, minutes (Table 2).
    pub pretrain_minutes: Option<f64>,
}

/// Reptile's outer step, as a config value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OuterStep {
    /// Adam(meta_lr) on the pseudo-gradient `theta - mean phi` (the report's code).
    Adam,
    /// `theta += beta (mean phi - theta)` (the report's Algorithm 1).
    Interpolate,
}

/// First-order MAML settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MamlSettings {
    /// PPO iterations of adaptation per task before the outer gradient (one `learn()`).
    pub inner_iterations: usize,
    /// Tasks per meta-iteration.
    pub task_batch: usize,
    /// Adam learning rate of the outer step.
    pub meta_lr: f64,
}

/// Reptile / multi-headed Reptile settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReptileSettings {
    /// k: PPO iterations per task (each is `update_epochs x num_minibatches` SGD steps).
    pub inner_iterations: usize,
    /// N: tasks (heads) per meta-iteration (1 for Reptile).
    pub heads: usize,
    /// Grow N from 1 to `heads` over the run (the report's second hypothesis).
    pub ramp: bool,
    /// Outer step.
    pub outer: OuterStep,
    /// Adam learning rate for `outer = "adam"`.
    pub meta_lr: f64,
    /// Step size for `outer = "interpolate"`.
    pub beta: f64,
}

impl ReptileSettings {
    fn step(&self) -> ReptileStep {
        match self.outer {
            OuterStep::Adam => ReptileStep::Adam { lr: self.meta_lr },
            OuterStep::Interpolate => ReptileStep::Interpolate {
                beta: self.beta as f32,
            },
        }
    }

    fn schedule(&self, iterations: u64) -> HeadSchedule {
        if self.ramp {
            HeadSchedule::ramp(self.heads, iterations)
        } else {
            HeadSchedule::fixed(self.heads)
        }
    }

    fn validate(&self, key: &str) -> Result<()> {
        at_least(
            &format!("{key}.inner_iterations"),
            self.inner_iterations as u64,
            1,
        )?;
        at_least(&format!("{key}.heads"), self.heads as u64, 1)?;
        positive(&format!("{key}.meta_lr"), self.meta_lr)?;
        if !(self.beta > 0.0 && self.beta <= 1.0) {
            return Err(Error::invalid(
                format!("{key}.beta"),
                self.beta,
                "0 < beta <= 1",
            ));
        }
        Ok(())
    }
}

/// Meta-training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PretrainConfig {
    /// Meta-iterations of every meta-learner (the report: 250).
    pub iterations: u64,
    /// PPO learning rate inside meta-training (the report's code: 1e-3); everything else of
    /// the inner PPO is the fine-tuning PPO.
    pub inner_learning_rate: f64,
    /// First-order MAML.
    pub maml: MamlSettings,
    /// Reptile.
    pub reptile: ReptileSettings,
    /// Multi-headed Reptile.
    pub mh_reptile: ReptileSettings,
}

/// Fine-tuning settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinetuneConfig {
    /// PPO iterations per (method, target, seed).
    pub iterations: usize,
    /// Deterministic evaluation episodes per point of a curve.
    pub eval_episodes: usize,
}

/// What the study runs; `config.toml` of its run folder. `--set key=value` edits any field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspConfig {
    /// Preset it was built from.
    pub preset: String,
    /// Seeds: seed `s` draws the random initialisation every method starts from.
    pub seeds: Vec<u64>,
    /// Meta-training task set (`train`: the report's 10 training targets).
    pub train_tasks: String,
    /// Fine-tuning task set (`test`: the report's 10 test targets).
    pub test_tasks: String,
    /// Environment copies per learner (samples per iteration = `num_envs * ppo.num_steps`).
    pub num_envs: usize,
    /// The environment (`reach`) and its options.
    pub env: EnvSpec,
    /// PPO hyper-parameters of fine-tuning, the same for every method (and, but for the
    /// learning rate, of the inner loops).
    pub ppo: PpoConfig,
    /// Meta-training.
    pub pretrain: PretrainConfig,
    /// Fine-tuning.
    pub finetune: FinetuneConfig,
}

impl GraspConfig {
    /// A preset: `quick` (the default; minutes on two cores), `paper` (the report's sizes:
    /// 1000 samples per task per iteration, 2 epochs, minibatch ~64, task batch 10, 250
    /// pre-training iterations, 400 fine-tuning iterations) or `smoke` (seconds, for tests).
    pub fn preset(name: &str) -> Result<Self> {
        // Report Table 1 and its code (SB3 defaults where the report is silent): 64x64 tanh
        // networks, lr 3e-4 constant, entropy 0.01, value coefficient 0.5; 1000 samples,
        // 2 epochs, minibatch 64. SB3 cuts 1000 samples into 15 x 64 + 40, i.e. 16 gradient
        // steps per epoch; 15 minibatches here make 15 x 66 + 10, the same 16 steps (the
        // fairness rules count gradient steps).
        let paper_ppo = PpoConfig {
            num_steps: 1000,
            update_epochs: 2,
            num_minibatches: 15,
            ent_coef: 0.01,
            vf_coef: 0.5,
            learning_rate: 3e-4,
            hidden: vec![64, 64],
            ..PpoConfig::default()
        };
        // The report's code: one PPO learn() per task, meta lr 1e-3 (Adam) for all three;
        // Reptile one task per iteration, multi-headed Reptile the task batch (10) in
        // parallel, MAML a batch of 10.
        let paper_pretrain = PretrainConfig {
            iterations: 250,
            inner_learning_rate: 1e-3,
            maml: MamlSettings {
                inner_iterations: 1,
                task_batch: 10,
                meta_lr: 1e-3,
            },
            reptile: ReptileSettings {
                inner_iterations: 1,
                heads: 1,
                ramp: false,
                outer: OuterStep::Adam,
                meta_lr: 1e-3,
                beta: 1.0,
            },
            mh_reptile: ReptileSettings {
                inner_iterations: 1,
                heads: 10,
                ramp: false,
                outer: OuterStep::Adam,
                meta_lr: 1e-3,
                beta: 1.0,
            },
        };
        let (ppo, pretrain, finetune) = match name {
            "paper" => (
                paper_ppo,
                paper_pretrain,
                FinetuneConfig {
                    iterations: 400,
                    eval_episodes: 1,
                },
            ),
            // The report's per-iteration sizes and learners, with fewer meta-iterations and a
            // shorter fine-tuning budget.
            "quick" => (
                paper_ppo,
                PretrainConfig {
                    iterations: 100,
                    ..paper_pretrain
                },
                FinetuneConfig {
                    iterations: 100,
                    eval_episodes: 1,
                },
            ),
            "smoke" => {
                let mut p = paper_pretrain;
                p.iterations = 3;
                p.maml.task_batch = 3;
                p.mh_reptile.heads = 3;
                (
                    PpoConfig {
                        num_steps: 64,
                        update_epochs: 1,
                        num_minibatches: 2,
                        ..paper_ppo
                    },
                    p,
                    FinetuneConfig {
                        iterations: 2,
                        eval_episodes: 1,
                    },
                )
            }
            other => {
                return Err(Error::invalid(
                    "--preset",
                    format!("\"{other}\""),
                    PRESETS.join(", "),
                ));
            }
        };
        Ok(GraspConfig {
            preset: name.into(),
            seeds: REPORT_SEEDS.to_vec(),
            train_tasks: "train".into(),
            test_tasks: "test".into(),
            num_envs: 1,
            env: EnvSpec::named("reach"),
            ppo,
            pretrain,
            finetune,
        })
    }

    /// Meta-training targets.
    pub fn train_targets(&self) -> Result<Vec<Vec3>> {
        finetune::fixed_targets(&self.env, &self.train_tasks, "train_tasks")
    }

    /// Fine-tuning targets.
    pub fn test_targets(&self) -> Result<Vec<Vec3>> {
        finetune::fixed_targets(&self.env, &self.test_tasks, "test_tasks")
    }

    /// The fine-tuning learner (the same for every method).
    pub fn finetune_inner(&self) -> PpoInner {
        PpoInner {
            env: self.env.clone(),
            ppo: self.ppo.clone(),
            num_envs: self.num_envs,
        }
    }

    /// The meta-learners' inner learner: the fine-tuning PPO at the inner learning rate.
    pub fn meta_inner(&self) -> PpoInner {
        let mut inner = self.finetune_inner();
        inner.ppo.learning_rate = self.pretrain.inner_learning_rate;
        inner
    }

    /// The run seed of `method`'s meta-training for study seed `seed`.
    pub fn meta_seed(&self, method: Method, seed: u64) -> u64 {
        derive_seed(seed, &[STREAM_PRETRAIN, method.index()])
    }

    /// A meta-learner of `method` on `tasks` starting from `theta`.
    pub fn learner(
        &self,
        method: Method,
        seed: u64,
        tasks: Vec<Task>,
        theta: MetaParams,
    ) -> Result<Box<dyn MetaLearner>> {
        let inner = InnerConfig::Ppo(self.meta_inner());
        let run_seed = self.meta_seed(method, seed);
        let reptile = |s: &ReptileSettings| ReptileConfig {
            inner: inner.clone(),
            inner_iterations: s.inner_iterations,
            heads: s.schedule(self.pretrain.iterations),
            step: s.step(),
            seed: run_seed,
        };
        Ok(match method {
            Method::Maml => Box::new(FoMaml::new(
                FoMamlConfig {
                    inner: inner.clone(),
                    inner_iterations: self.pretrain.maml.inner_iterations,
                    task_batch: self.pretrain.maml.task_batch,
                    meta_lr: self.pretrain.maml.meta_lr,
                    seed: run_seed,
                },
                tasks,
                theta,
            )?),
            Method::Reptile => {
                Box::new(Reptile::new(reptile(&self.pretrain.reptile), tasks, theta)?)
            }
            Method::MhReptile => Box::new(Reptile::new(
                reptile(&self.pretrain.mh_reptile),
                tasks,
                theta,
            )?),
            Method::Random => {
                return Err(Error::invalid("meta-learner", "random", Method::NAMES));
            }
        })
    }
}

impl Validate for GraspConfig {
    fn validate(&self) -> Result<()> {
        if !matches!(self.env.name.as_str(), "reach" | "point3d") {
            return Err(Error::invalid("env.name", &self.env.name, "reach, point3d"));
        }
        validate::seeds("--seed", &self.seeds)?;
        at_least("num_envs", self.num_envs as u64, 1)?;
        self.ppo.validate()?;
        // Early stopping on KL would give methods different numbers of gradient steps for the
        // same samples: the report compares at equal gradient steps.
        if self.ppo.target_kl != 0.0 {
            return Err(Error::invalid(
                "ppo.target_kl",
                self.ppo.target_kl,
                "0 (early stopping would make fine-tuning gradient steps differ per method)",
            ));
        }
        let p = &self.pretrain;
        at_least("pretrain.iterations", p.iterations, 1)?;
        positive("pretrain.inner_learning_rate", p.inner_learning_rate)?;
        in_closed(
            "pretrain.inner_learning_rate",
            p.inner_learning_rate,
            0.0,
            1.0,
        )?;
        at_least(
            "pretrain.maml.inner_iterations",
            p.maml.inner_iterations as u64,
            1,
        )?;
        at_least("pretrain.maml.task_batch", p.maml.task_batch as u64, 1)?;
        positive("pretrain.maml.meta_lr", p.maml.meta_lr)?;
        p.reptile.validate("pretrain.reptile")?;
        if p.reptile.heads != 1 || p.reptile.ramp {
            return Err(Error::invalid(
                "pretrain.reptile.heads",
                p.reptile.heads,
                "1 without ramp (more heads is pretrain.mh_reptile)",
            ));
        }
        p.mh_reptile.validate("pretrain.mh_reptile")?;
        at_least("finetune.iterations", self.finetune.iterations as u64, 1)?;
        at_least(
            "finetune.eval_episodes",
            self.finetune.eval_episodes as u64,
            1,
        )?;
        self.env.make()?;
        self.train_targets()?;
        self.test_targets()?;
        Ok(())
    }
}

/// One meta-training run.
#[derive(Clone, Debug)]
pub struct Pretrained {
    /// The method.
    pub method: Method,
    /// Study seed.
    pub seed: u64,
    /// Fingerprint of theta when the learner was built (before any iteration).
    pub start_fingerprint: u64,
    /// The learned initialisation.
    pub theta: MetaParams,
    /// Work done.
    pub counts: Counts,
    /// Per-iteration figures.
    pub iterations: Vec<MetaIterationStats>,
    /// Wall-clock seconds of the meta-training loop.
    pub wall_seconds: f64,
}

/// Meta-trains `method` from the random initialisation of `seed` (the study's pre-training of
/// one method and seed, also what `metarl bench meta` times). `progress` is called after
/// every meta-iteration with the iterations done.
pub fn pretrain(
    config: &GraspConfig,
    method: Method,
    seed: u64,
    exec: &dyn Executor,
    progress: &mut dyn FnMut(u64),
) -> Result<Pretrained> {
    let tasks = task_list(&config.train_targets()?);
    let theta = config.finetune_inner().initial_params(seed)?;
    let mut learner = config.learner(method, seed, tasks, theta)?;
    let start_fingerprint = learner.theta().fingerprint();
    let started = Instant::now();
    let mut iterations = Vec::with_capacity(config.pretrain.iterations as usize);
    for i in 0..config.pretrain.iterations {
        iterations.push(learner.iterate(exec)?);
        progress(i + 1);
    }
    Ok(Pretrained {
        method,
        seed,
        start_fingerprint,
        theta: learner.theta().clone(),
        counts: learner.counts(),
        iterations,
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}

fn task_list(targets: &[Vec3]) -> Vec<Task> {
    targets.iter().map(|p| tasks::goal_task(*p)).collect()
}

/// One method's part of the fine-tuning plan, as [`check_plan`] sees it.
#[derive(Clone, Debug)]
pub struct MethodPlan {
    /// The method.
    pub method: Method,
    /// Per seed: the fingerprint of theta before meta-training (for `random`, of the
    /// parameters its fine-tuning starts from).
    pub start_fingerprints: Vec<u64>,
    /// Meta-training tasks (`None` for `random`).
    pub meta_tasks: Option<Vec<Task>>,
    /// Meta-training inner learner (`None` for `random`).
    pub meta_inner: Option<PpoInner>,
    /// Fine-tuning jobs, seed-major.
    pub jobs: Vec<Job>,
}

/// One fairness rule and what was compared to check it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FairnessRule {
    /// The rule, in the report's words.
    pub rule: String,
    /// What the code compared.
    pub checked: String,
    /// Whether it holds (a study whose rule fails stops with an error, so a written summary
    /// only has `true` here).
    pub holds: bool,
}

/// The fairness record of `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fairness {
    /// The rules checked.
    pub rules: Vec<FairnessRule>,
    /// Per seed: fingerprint (FNV-1a of the bits) of the random theta every method started
    /// from.
    pub initial_fingerprints: Vec<String>,
}

fn violated(rule: &str, detail: String) -> Error {
    Error::Other(format!("fairness rule violated: {rule}: {detail}"))
}

const RULE_GOALS: &str = "same goals";
const RULE_INIT: &str = "same initial parameters";
const RULE_PPO: &str = "same PPO hyper-parameters";
const RULE_WORK: &str = "same fine-tuning work";

/// Checks the report's fairness rules on a fine-tuning plan before any of it runs:
/// `reference` is the random initialisation per seed and `test` the fine-tuning targets.
pub fn check_plan(
    plans: &[MethodPlan],
    reference: &[MetaParams],
    test: &[Vec3],
    train: &[Vec3],
    finetune_inner: &PpoInner,
) -> Result<Vec<FairnessRule>> {
    let Some(first) = plans.first() else {
        return Err(violated(RULE_GOALS, "no methods to compare".into()));
    };
    let expected_jobs = reference.len() * test.len();
    // Same goals.
    let goals: Vec<Task> = task_list(test);
    for p in plans {
        if p.jobs.len() != expected_jobs {
            return Err(violated(
                RULE_GOALS,
                format!(
                    "{} has {} fine-tuning jobs, expected {} ({} seeds x {} targets)",
                    p.method.name(),
                    p.jobs.len(),
                    expected_jobs,
                    reference.len(),
                    test.len()
                ),
            ));
        }
        for (j, job) in p.jobs.iter().enumerate() {
            if job.task != goals[j % test.len()] {
                return Err(violated(
                    RULE_GOALS,
                    format!(
                        "{} fine-tunes job {j} on {:?}, not test target {}",
                        p.method.name(),
                        job.task,
                        j % test.len()
                    ),
                ));
            }
        }
        if let Some(t) = &p.meta_tasks
            && *t != task_list(train)
        {
            return Err(violated(
                RULE_GOALS,
                format!(
                    "{} meta-trains on other tasks than the train set",
                    p.method.name()
                ),
            ));
        }
    }
    for (i, a) in test.iter().enumerate() {
        if let Some(b) = train
            .iter()
            .find(|b| a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() < 1e-9))
        {
            return Err(violated(
                RULE_GOALS,
                format!("test target {i} {a:?} is also a meta-training target {b:?}"),
            ));
        }
    }
    // Same initial parameters.
    for p in plans {
        if p.start_fingerprints.len() != reference.len() {
            return Err(violated(
                RULE_INIT,
                format!(
                    "{} has {} starting points for {} seeds",
                    p.method.name(),
                    p.start_fingerprints.len(),
                    reference.len()
                ),
            ));
        }
        for (s, (fp, r)) in p.start_fingerprints.iter().zip(reference).enumerate() {
            if *fp != r.fingerprint() {
                return Err(violated(
                    RULE_INIT,
                    format!(
                        "{} starts seed {s} from theta {fp:016x}, not the random theta {:016x}",
                        p.method.name(),
                        r.fingerprint()
                    ),
                ));
            }
        }
        if p.meta_tasks.is_none() {
            // The baseline fine-tunes the random theta itself.
            for (j, job) in p.jobs.iter().enumerate() {
                let r = &reference[j / test.len()];
                if job.params.fingerprint() != r.fingerprint() {
                    return Err(violated(
                        RULE_INIT,
                        format!(
                            "{} fine-tuning job {j} does not start from the random theta",
                            p.method.name()
                        ),
                    ));
                }
            }
        }
    }
    // Same PPO hyper-parameters, budget and seeds.
    let cfg = InnerConfig::Ppo(finetune_inner.clone());
    for p in plans {
        for (j, (job, reference_job)) in p.jobs.iter().zip(&first.jobs).enumerate() {
            if job.config != cfg {
                return Err(violated(
                    RULE_PPO,
                    format!(
                        "{} fine-tuning job {j} runs another PPO config",
                        p.method.name()
                    ),
                ));
            }
            if job.budget != reference_job.budget
                || job.seed != reference_job.seed
                || job.output != reference_job.output
            {
                return Err(violated(
                    RULE_PPO,
                    format!(
                        "{} fine-tuning job {j}: budget {} seed {} differ from {}'s {} and {}",
                        p.method.name(),
                        job.budget,
                        job.seed,
                        first.method.name(),
                        reference_job.budget,
                        reference_job.seed
                    ),
                ));
            }
        }
        if let Some(mi) = &p.meta_inner {
            let mut same = mi.clone();
            same.ppo.learning_rate = finetune_inner.ppo.learning_rate;
            if same != *finetune_inner {
                return Err(violated(
                    RULE_PPO,
                    format!(
                        "{}'s inner PPO differs from the fine-tuning PPO in more than the \
                         learning rate",
                        p.method.name()
                    ),
                ));
            }
        }
    }
    Ok(vec![
        FairnessRule {
            rule: RULE_GOALS.into(),
            checked: format!(
                "every method fine-tunes on the {} test targets in the same order ({} jobs \
                 each), every meta-learner meta-trains on the same {} train targets, no test \
                 target is a train target",
                test.len(),
                expected_jobs,
                train.len()
            ),
            holds: true,
        },
        FairnessRule {
            rule: RULE_INIT.into(),
            checked: "per seed, every meta-learner's theta before meta-training and the random \
                      baseline's fine-tuning start have the fingerprint of the seed's random \
                      initialisation"
                .into(),
            holds: true,
        },
        FairnessRule {
            rule: RULE_PPO.into(),
            checked: "every fine-tuning job has the same PPO config, budget and seed as the \
                      other methods' job for that (seed, target); meta-training's inner PPO is \
                      the fine-tuning PPO but for the learning rate"
                .into(),
            holds: true,
        },
    ])
}

/// Checks, after fine-tuning, that it cost every method the same env steps and gradient steps.
pub fn check_finetune_work(counts: &[(Method, Counts)]) -> Result<FairnessRule> {
    if let Some((m0, c0)) = counts.first() {
        for (m, c) in counts {
            if c.env_steps != c0.env_steps || c.inner_gradient_steps != c0.inner_gradient_steps {
                return Err(violated(
                    RULE_WORK,
                    format!(
                        "{} fine-tuned with {} env steps and {} gradient steps, {} with {} and {}",
                        m.name(),
                        c.env_steps,
                        c.inner_gradient_steps,
                        m0.name(),
                        c0.env_steps,
                        c0.inner_gradient_steps
                    ),
                ));
            }
        }
    }
    Ok(FairnessRule {
        rule: RULE_WORK.into(),
        checked: "fine-tuning env steps and PPO gradient steps are equal for every method; \
                  pre-training work is counted per method below"
            .into(),
        holds: true,
    })
}

/// One method's figures in `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// Short name.
    pub method: String,
    /// The report's name.
    pub label: String,
    /// Pre-training wall-clock seconds per seed.
    pub pretrain_seconds_per_seed: Vec<f64>,
    /// Pre-training work, all seeds.
    pub pretrain_counts: Counts,
    /// Pre-training work per seed.
    pub pretrain_counts_per_seed: Vec<Counts>,
    /// Fine-tuning work, all seeds and targets.
    pub finetune_counts: Counts,
    /// Env steps of pre-training and fine-tuning.
    pub total_env_steps: u64,
    /// Optimiser steps of pre-training (inner PPO minibatches and outer steps) and
    /// fine-tuning (PPO minibatches).
    pub total_gradient_steps: u64,
    /// Mean evaluated success before fine-tuning.
    pub success_at_0: f64,
    /// Mean evaluated success after the first PPO iteration.
    pub success_at_1: f64,
    /// First iteration at which the mean curve reaches 80 %.
    pub iterations_to_80: Option<usize>,
    /// The same per seed.
    pub iterations_to_80_per_seed: Vec<Option<usize>>,
    /// Mean success at the last iteration.
    pub final_success: f64,
    /// Lowest and highest per-seed final success.
    pub final_success_seed_range: (f64, f64),
    /// Fingerprints of the fine-tuning starts per seed (the random theta for `random`).
    pub theta_fingerprints: Vec<String>,
    /// The report's figures for this method.
    pub report: ReportFigures,
}

/// A row of the pre-training time table (the report's Table 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeRow {
    /// Method.
    pub method: String,
    /// Our mean wall-clock seconds of one pre-training (one seed).
    pub seconds: f64,
    /// The report's minutes.
    pub report_minutes: f64,
    /// Report time / ours.
    pub times_faster: f64,
}

/// A row of the iterations-to-80 % table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationsRow {
    /// Method.
    pub method: String,
    /// Ours (mean curve); `None`: not reached within the budget.
    pub iterations_to_80: Option<usize>,
    /// Ours per seed.
    pub per_seed: Vec<Option<usize>>,
    /// The report's.
    pub report: Option<u32>,
    /// Our success after one PPO iteration.
    pub success_at_1: f64,
    /// The report's.
    pub report_success_at_1: Option<f64>,
}

/// A claim of the report and whether our run agrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// The claim.
    pub claim: String,
    /// What the report has.
    pub report: String,
    /// What we have.
    pub ours: String,
    /// `Some(true)` agrees, `Some(false)` disagrees, `None`: cannot tell (e.g. neither curve
    /// reached 80 % within the budget).
    pub agrees: Option<bool>,
}

/// `summary.json` of a grasp-reach run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspSummary {
    /// `grasp-reach`.
    pub study: String,
    /// Preset.
    pub preset: String,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Meta-training targets.
    pub train_targets: usize,
    /// Fine-tuning targets.
    pub test_targets: usize,
    /// Meta-iterations per meta-learner and seed.
    pub pretrain_iterations: u64,
    /// PPO iterations per fine-tuning run.
    pub finetune_iterations: usize,
    /// Env steps per PPO iteration (inner loops and fine-tuning alike).
    pub samples_per_iteration: u64,
    /// Threshold of the iterations-to-80 % figures.
    pub threshold: f64,
    /// Multi-headed Reptile's N (its final N with a growing schedule).
    pub mh_heads: usize,
    /// What "success rate" means.
    pub success_measure: String,
    /// Per method, in table order (maml, reptile, mh-reptile, random).
    pub methods: Vec<MethodSummary>,
    /// The report's Table 2 beside ours.
    pub pretrain_time_table: Vec<TimeRow>,
    /// Iterations to 80 % (and success at iteration 1), ours and the report's.
    pub iterations_to_80_table: Vec<IterationsRow>,
    /// The report's claims, agreed or not.
    pub claims: Vec<Claim>,
    /// The fairness rules checked.
    pub fairness: Fairness,
    /// Wall-clock seconds of all pre-training.
    pub pretrain_seconds: f64,
    /// Wall-clock seconds of fine-tuning.
    pub finetune_seconds: f64,
    /// Wall-clock seconds of the whole study.
    pub wall_seconds: f64,
    /// Worker threads.
    pub threads: usize,
    /// The run folder.
    pub run_dir: PathBuf,
}

/// Runs the study into a new run folder.
pub fn run(config: &GraspConfig, opts: &StudyOptions) -> Result<GraspSummary> {
    config.validate()?;
    let train = config.train_targets()?;
    let test = config.test_targets()?;
    let executor = LocalExecutor::new(opts.threads)?;
    let run = RunDir::create(&opts.runs_root, "grasp-reach", opts.out.as_deref())?;
    run.write_config(config)?;
    let started = Instant::now();
    let ft_inner = config.finetune_inner();
    let seeds = &config.seeds;
    let randoms = seeds
        .iter()
        .map(|&s| ft_inner.initial_params(s))
        .collect::<Result<Vec<_>>>()?;
    let say = |msg: String| {
        if !opts.quiet {
            eprintln!("{msg}");
        }
    };
    say(format!(
        "grasp-reach ({}): pre-training {} on {} train targets, {} iterations x {} seeds, on {} threads",
        config.preset,
        Method::META.map(Method::name).join(", "),
        train.len(),
        config.pretrain.iterations,
        seeds.len(),
        executor.threads()
    ));

    // Pre-training: method by method, so each method's wall time is its own.
    let mut pre: Vec<Vec<Pretrained>> = Vec::new();
    let pre_total = (Method::META.len() * seeds.len()) as u64 * config.pretrain.iterations;
    let bar = crate::progress::bar(pre_total, "meta-iters", opts.quiet);
    for m in Method::META {
        let mut per_seed = Vec::new();
        for &seed in seeds {
            let p = pretrain(config, m, seed, &executor, &mut |_| bar.inc(1))?;
            bar.suspend(|| {
                say(format!(
                    "  {:<10} seed {:<6} {:>6.1} s, {} env steps",
                    m.name(),
                    seed,
                    p.wall_seconds,
                    p.counts.env_steps
                ))
            });
            per_seed.push(p);
        }
        pre.push(per_seed);
    }
    bar.finish_and_clear();
    let pretrain_seconds = started.elapsed().as_secs_f64();

    // The fine-tuning plan, checked for fairness before it runs.
    let mut plans = Vec::new();
    for m in Method::ALL {
        let (thetas, starts, meta_tasks, meta_inner): (Vec<&MetaParams>, Vec<u64>, _, _) =
            match Method::META.iter().position(|x| *x == m) {
                Some(i) => (
                    pre[i].iter().map(|p| &p.theta).collect(),
                    pre[i].iter().map(|p| p.start_fingerprint).collect(),
                    Some(task_list(&train)),
                    Some(config.meta_inner()),
                ),
                None => (
                    randoms.iter().collect(),
                    randoms.iter().map(MetaParams::fingerprint).collect(),
                    None,
                    None,
                ),
            };
        plans.push(MethodPlan {
            method: m,
            start_fingerprints: starts,
            meta_tasks,
            meta_inner,
            jobs: finetune::jobs(
                &ft_inner,
                &thetas,
                seeds,
                &test,
                config.finetune.iterations,
                config.finetune.eval_episodes,
            ),
        });
    }
    let mut rules = check_plan(&plans, &randoms, &test, &train, &ft_inner)?;
    let per_method = seeds.len() * test.len();
    say(format!(
        "fine-tuning {} methods x {} targets x {} seeds, {} PPO iterations of {} samples",
        plans.len(),
        test.len(),
        seeds.len(),
        config.finetune.iterations,
        ft_inner.samples_per_iteration()
    ));
    let ft_started = Instant::now();
    let all_jobs: Vec<Job> = plans.iter().flat_map(|p| p.jobs.clone()).collect();
    let results = crate::progress::run_jobs(
        &executor,
        executor.threads(),
        &all_jobs,
        "fine-tunes",
        opts.quiet,
    )?;
    let finetune_seconds = ft_started.elapsed().as_secs_f64();
    let by_method: Vec<&[JobResult]> = results.chunks(per_method).collect();
    let ft_counts: Vec<(Method, Counts)> = Method::ALL
        .iter()
        .zip(&by_method)
        .map(|(m, r)| (*m, finetune::total_counts(r)))
        .collect();
    rules.push(check_finetune_work(&ft_counts)?);

    let aggs: Vec<Aggregate> = by_method
        .iter()
        .map(|r| finetune::aggregate(&finetune::curves(r, seeds.len(), test.len())))
        .collect();
    let methods: Vec<MethodSummary> = Method::ALL
        .iter()
        .enumerate()
        .map(|(i, &m)| {
            let p = pre.get(i).filter(|_| m != Method::Random);
            let mut pc = Counts::default();
            let mut pc_seed = Vec::new();
            let mut secs = Vec::new();
            if let Some(p) = p {
                for x in p {
                    pc.add(&x.counts);
                    pc_seed.push(x.counts);
                    secs.push(x.wall_seconds);
                }
            }
            let fc = ft_counts[i].1;
            let a = &aggs[i];
            MethodSummary {
                method: m.name().into(),
                label: m.label().into(),
                pretrain_seconds_per_seed: secs,
                pretrain_counts: pc,
                pretrain_counts_per_seed: pc_seed,
                finetune_counts: fc,
                total_env_steps: pc.env_steps + fc.env_steps,
                total_gradient_steps: pc.inner_gradient_steps
                    + pc.outer_steps
                    + fc.inner_gradient_steps,
                success_at_0: a.at(0),
                success_at_1: a.at(1),
                iterations_to_80: a.iterations_to_80(),
                iterations_to_80_per_seed: a.iterations_to_80_per_seed(),
                final_success: a.mean.last().copied().unwrap_or(f64::NAN),
                final_success_seed_range: a.final_seed_range(),
                theta_fingerprints: plans[i]
                    .jobs
                    .chunks(test.len())
                    .map(|c| format!("{:016x}", c[0].params.fingerprint()))
                    .collect(),
                report: m.report(),
            }
        })
        .collect();
    let pretrain_time_table = methods
        .iter()
        .zip(Method::ALL)
        .filter_map(|(s, m)| {
            let minutes = m.report().pretrain_minutes?;
            let secs = mean(&s.pretrain_seconds_per_seed);
            Some(TimeRow {
                method: s.method.clone(),
                seconds: secs,
                report_minutes: minutes,
                times_faster: minutes * 60.0 / secs,
            })
        })
        .collect();
    let iterations_to_80_table = methods
        .iter()
        .map(|s| IterationsRow {
            method: s.method.clone(),
            iterations_to_80: s.iterations_to_80,
            per_seed: s.iterations_to_80_per_seed.clone(),
            report: s.report.iterations_to_80,
            success_at_1: s.success_at_1,
            report_success_at_1: s.report.success_at_1,
        })
        .collect();
    let mut summary = GraspSummary {
        study: "grasp-reach".into(),
        preset: config.preset.clone(),
        seeds: seeds.clone(),
        train_targets: train.len(),
        test_targets: test.len(),
        pretrain_iterations: config.pretrain.iterations,
        finetune_iterations: config.finetune.iterations,
        samples_per_iteration: ft_inner.samples_per_iteration(),
        threshold: SUCCESS_THRESHOLD,
        mh_heads: config.pretrain.mh_reptile.heads,
        success_measure: format!(
            "deterministic policy evaluated before fine-tuning and after every PPO iteration, \
             {} episode(s) per point; curve = mean over {} targets and {} seeds, band = min-max \
             over seeds",
            config.finetune.eval_episodes,
            test.len(),
            seeds.len()
        ),
        methods,
        pretrain_time_table,
        iterations_to_80_table,
        claims: Vec::new(),
        fairness: Fairness {
            rules,
            initial_fingerprints: randoms
                .iter()
                .map(|r| format!("{:016x}", r.fingerprint()))
                .collect(),
        },
        pretrain_seconds,
        finetune_seconds,
        wall_seconds: started.elapsed().as_secs_f64(),
        threads: executor.threads(),
        run_dir: run.path.clone(),
    };
    summary.claims = claims(&summary);

    write_pretrain_csv(&run, &pre)?;
    let mut metrics = format!("method,{}\n", finetune::METRICS_HEADER);
    let mut curve = format!("method,{}\n", finetune::curve_header(seeds));
    for (m, (r, a)) in Method::ALL.iter().zip(by_method.iter().zip(&aggs)) {
        let prefix = format!("{},", m.name());
        finetune::metrics_rows(&mut metrics, &prefix, seeds, &test, r);
        finetune::curve_rows(&mut curve, &prefix, a);
    }
    finetune::write_text(&run, "metrics.csv", &metrics)?;
    finetune::write_text(&run, "curve.csv", &curve)?;
    write_boards(&run, seeds, &aggs, &pre)?;
    plot(&aggs, config).save_png(&run.file("success_vs_iteration.png"))?;
    run.write_summary(&summary)?;
    finetune::write_text(&run, "report.md", &report(config, &summary))?;
    Ok(summary)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// `tb/<method>-seed<seed>`: the fine-tuning curve and, for a meta-learner, its pre-training
/// (`pretrain/train_success`, `pretrain/train_return`, `pretrain/theta_step` per
/// meta-iteration).
fn write_boards(
    run: &RunDir,
    seeds: &[u64],
    aggs: &[Aggregate],
    pre: &[Vec<Pretrained>],
) -> Result<()> {
    for (m, agg) in Method::ALL.iter().zip(aggs) {
        for (&seed, success) in seeds.iter().zip(&agg.per_seed) {
            let mut w = finetune::seed_board(run, m.name(), seed, success)?;
            let mine = pre
                .iter()
                .flatten()
                .filter(|p| p.method == *m && p.seed == seed);
            for it in mine.flat_map(|p| &p.iterations) {
                let step = it.iteration as i64;
                if let Some(v) = it.success_rate {
                    w.add_scalar("pretrain/train_success", step, v as f32)?;
                }
                if let Some(v) = it.mean_return {
                    w.add_scalar("pretrain/train_return", step, v as f32)?;
                }
                w.add_scalar("pretrain/theta_step", step, it.theta_step as f32)?;
            }
            w.flush()?;
        }
    }
    Ok(())
}

fn write_pretrain_csv(run: &RunDir, pre: &[Vec<Pretrained>]) -> Result<()> {
    let mut s = String::from(
        "method,seed,iteration,tasks,train_success,train_return,theta_step,env_steps,inner_gradient_steps\n",
    );
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    for p in pre.iter().flatten() {
        for it in &p.iterations {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{}",
                p.method.name(),
                p.seed,
                it.iteration,
                it.tasks,
                opt(it.success_rate),
                opt(it.mean_return),
                it.theta_step,
                it.counts.env_steps,
                it.counts.inner_gradient_steps
            );
        }
    }
    finetune::write_text(run, "pretrain.csv", &s)
}

/// The report's Figure 2: mean success over test targets and seeds per PPO iteration, one line
/// per method with its min-max band over seeds.
pub fn plot(aggs: &[Aggregate], config: &GraspConfig) -> LineChart {
    LineChart {
        title: format!(
            "reach: PPO fine-tuning on {} test targets ({} preset)",
            config.test_targets().map_or(0, |t| t.len()),
            config.preset
        ),
        x_label: "PPO iteration".into(),
        y_label: format!(
            "success rate (deterministic eval, mean of {} seeds, band min-max)",
            config.seeds.len()
        ),
        series: Method::ALL
            .iter()
            .zip(aggs)
            .map(|(m, a)| Series {
                name: m.label().into(),
                x: a.iteration.clone(),
                mean: a.mean.clone(),
                lo: a.seed_min.clone(),
                hi: a.seed_max.clone(),
            })
            .collect(),
        x_range: Some((0.0, config.finetune.iterations as f64)),
        y_range: Some((0.0, 1.0)),
        h_lines: vec![(SUCCESS_THRESHOLD, "80 %".into())],
        ..LineChart::default()
    }
}

/// `None` (not reached) sorts after every iteration count.
fn reached_before(a: Option<usize>, b: Option<usize>) -> Option<bool> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x < y),
        (Some(_), None) => Some(true),
        (None, Some(_)) => Some(false),
        (None, None) => None,
    }
}

fn pct(v: f64) -> String {
    format!("{:.0} %", 100.0 * v)
}

/// The report's claims, each with our figures and whether they agree.
pub fn claims(s: &GraspSummary) -> Vec<Claim> {
    let get = |m: Method| &s.methods[Method::ALL.iter().position(|x| *x == m).unwrap_or(0)];
    let (maml, rep, mh, rnd) = (
        get(Method::Maml),
        get(Method::Reptile),
        get(Method::MhReptile),
        get(Method::Random),
    );
    let budget = s.finetune_iterations;
    let it = |x: &MethodSummary| match x.iterations_to_80 {
        Some(i) => i.to_string(),
        None => format!("not reached in {budget}"),
    };
    let mut out = Vec::new();
    for x in [maml, rep] {
        out.push(Claim {
            claim: format!("{} is ahead of random init at PPO iteration 1", x.label),
            report: "about 40 % vs poor".into(),
            ours: format!("{} vs {}", pct(x.success_at_1), pct(rnd.success_at_1)),
            agrees: Some(x.success_at_1 > rnd.success_at_1),
        });
    }
    for x in [maml, rep, mh] {
        let r = x.report.iterations_to_80.unwrap_or(0);
        out.push(Claim {
            claim: format!(
                "{} reaches 80 % in fewer PPO iterations than random init",
                x.label
            ),
            report: format!("{r} vs 225"),
            ours: format!("{} vs {}", it(x), it(rnd)),
            agrees: reached_before(x.iterations_to_80, rnd.iterations_to_80),
        });
    }
    // Slower than both: each of MAML and Reptile reaches 80 % first.
    let slower = |x: &MethodSummary| reached_before(x.iterations_to_80, mh.iterations_to_80);
    out.push(Claim {
        claim: "multi-headed Reptile is slower to 80 % than MAML and Reptile".into(),
        report: "150 vs 100".into(),
        ours: format!("{} vs {} / {}", it(mh), it(maml), it(rep)),
        agrees: match (slower(maml), slower(rep)) {
            (Some(a), Some(b)) => Some(a && b),
            (Some(false), None) | (None, Some(false)) => Some(false),
            _ => None,
        },
    });
    out.push(Claim {
        claim: "multi-headed Reptile starts below MAML and Reptile (iteration 1)".into(),
        report: "poor vs about 40 %".into(),
        ours: format!(
            "{} vs {} / {}",
            pct(mh.success_at_1),
            pct(maml.success_at_1),
            pct(rep.success_at_1)
        ),
        agrees: Some(mh.success_at_1 < maml.success_at_1.min(rep.success_at_1)),
    });
    if s.preset == "paper" {
        out.push(Claim {
            claim: "MAML and Reptile reach 80 % within 100 PPO iterations".into(),
            report: "within 100".into(),
            ours: format!("{} / {}", it(maml), it(rep)),
            agrees: Some(
                maml.iterations_to_80.is_some_and(|i| i <= 100)
                    && rep.iterations_to_80.is_some_and(|i| i <= 100),
            ),
        });
    }
    let secs = |x: &MethodSummary| mean(&x.pretrain_seconds_per_seed);
    out.push(Claim {
        claim: "Reptile pre-trains several times faster than MAML".into(),
        report: "13.5 / 2.1 min = 6.4x".into(),
        ours: format!(
            "{:.2} / {:.2} s = {:.1}x",
            secs(maml),
            secs(rep),
            secs(maml) / secs(rep)
        ),
        agrees: Some(secs(maml) / secs(rep) > 2.0),
    });
    out.push(Claim {
        claim: "multi-headed Reptile pre-trains in time comparable to Reptile (parallel heads)"
            .into(),
        report: "2.6 vs 2.1 min = 1.2x".into(),
        ours: format!(
            "{:.2} vs {:.2} s = {:.1}x",
            secs(mh),
            secs(rep),
            secs(mh) / secs(rep)
        ),
        agrees: Some(secs(mh) / secs(rep) < 2.0),
    });
    if let Some(c) = out.last_mut() {
        // N heads are N times Reptile's work; parallel workers hide it only with N of them.
        c.ours
            .push_str(&format!(" ({} heads on {} threads)", s.mh_heads, s.threads));
    }
    out
}

fn report(config: &GraspConfig, s: &GraspSummary) -> String {
    let mut r = String::new();
    let p = &config.pretrain;
    let _ = writeln!(r, "# grasp-reach ({} preset)\n", s.preset);
    let _ = writeln!(
        r,
        "The Team Grasp report's study on the Panda reach arm: first-order MAML, Reptile and \
         multi-headed Reptile meta-trained for {} iterations on the {} `{}` targets, then each \
         learned initialisation and the random one they all started from fine-tuned with PPO \
         for {} iterations on each of the {} `{}` targets, seeds {:?}.\n",
        s.pretrain_iterations,
        s.train_targets,
        config.train_tasks,
        s.finetune_iterations,
        s.test_targets,
        config.test_tasks,
        s.seeds
    );
    let _ = writeln!(
        r,
        "PPO (every method, fine-tuning and inner loops): {} samples per iteration ({} env \
         copies x {} steps), {} epochs, {} minibatches, learning rate {} (inner loops {}), \
         entropy {}, value coefficient {}, hidden {:?}. MAML: {} inner iteration(s), task batch \
         {}, Adam meta lr {}. Reptile: k = {}, one task, outer step {:?} (meta lr {}). \
         Multi-headed Reptile: k = {}, N = {}{}, outer step {:?} (meta lr {}).\n",
        s.samples_per_iteration,
        config.num_envs,
        config.ppo.num_steps,
        config.ppo.update_epochs,
        config.ppo.num_minibatches,
        config.ppo.learning_rate,
        p.inner_learning_rate,
        config.ppo.ent_coef,
        config.ppo.vf_coef,
        config.ppo.hidden,
        p.maml.inner_iterations,
        p.maml.task_batch,
        p.maml.meta_lr,
        p.reptile.inner_iterations,
        p.reptile.outer,
        p.reptile.meta_lr,
        p.mh_reptile.inner_iterations,
        p.mh_reptile.heads,
        if p.mh_reptile.ramp {
            " (growing from 1)"
        } else {
            ""
        },
        p.mh_reptile.outer,
        p.mh_reptile.meta_lr,
    );
    let _ = writeln!(r, "Success rate: {}.\n", s.success_measure);
    let _ = writeln!(r, "![success vs iteration](success_vs_iteration.png)\n");

    let _ = writeln!(r, "## Iterations to 80 % success\n");
    let _ = writeln!(
        r,
        "| method | ours (mean curve) | ours per seed | report (Figure 2) | success at iteration 0 / 1 (ours) | at iteration 1 (report) |\n| --- | --- | --- | --- | --- | --- |"
    );
    for (row, m) in s.iterations_to_80_table.iter().zip(&s.methods) {
        let per: Vec<String> = row.per_seed.iter().map(|v| fmt_iter(*v)).collect();
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} / {} | {} |",
            m.label,
            fmt_iter(row.iterations_to_80),
            per.join(", "),
            row.report.map_or_else(
                || "-".into(),
                |v| format!("{v}{}", if v == 100 { " (\"within 100\")" } else { "" })
            ),
            pct(m.success_at_0),
            pct(row.success_at_1),
            row.report_success_at_1.map_or_else(
                || "poor (no figure)".into(),
                |v| format!("about {}", pct(v))
            )
        );
    }
    let _ = writeln!(r);
    let _ = writeln!(r, "## Pre-training time (the report's Table 2)\n");
    let _ = writeln!(
        r,
        "| method | ours, one pre-training (mean over seeds) | report | report / ours |\n| --- | --- | --- | --- |"
    );
    for t in &s.pretrain_time_table {
        let label = Method::ALL
            .iter()
            .find(|m| m.name() == t.method)
            .map_or(t.method.as_str(), |m| m.label());
        let _ = writeln!(
            r,
            "| {label} | {:.2} s | {} min | {:.0}x |",
            t.seconds, t.report_minutes, t.times_faster
        );
    }
    let _ = writeln!(
        r,
        "\nOurs on {} threads of this machine; the report's on its own hardware with Ray \
         workers.\n",
        s.threads
    );
    let _ = writeln!(r, "## Work per method (fairness: counted, not assumed)\n");
    let _ = writeln!(
        r,
        "| method | pre-training env steps | pre-training PPO minibatches | outer steps | outer gradients | fine-tuning env steps | fine-tuning minibatches |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for m in &s.methods {
        let (pc, fc) = (m.pretrain_counts, m.finetune_counts);
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} | {} | {} |",
            m.label,
            pc.env_steps,
            pc.inner_gradient_steps,
            pc.outer_steps,
            pc.gradient_evaluations,
            fc.env_steps,
            fc.inner_gradient_steps
        );
    }
    let _ = writeln!(
        r,
        "\nFairness rules checked in code (a violation stops the study):\n"
    );
    for rule in &s.fairness.rules {
        let _ = writeln!(r, "- **{}**: {}.", rule.rule, rule.checked);
    }
    let _ = writeln!(
        r,
        "- Random initialisation per seed (fingerprints): {}.\n",
        s.seeds
            .iter()
            .zip(&s.fairness.initial_fingerprints)
            .map(|(s, f)| format!("{s}: `{f}`"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(r, "## Where we agree and disagree with the report\n");
    let _ = writeln!(
        r,
        "| claim | report | ours | verdict |\n| --- | --- | --- | --- |"
    );
    for c in &s.claims {
        let verdict = match c.agrees {
            Some(true) => "agrees",
            Some(false) => "**disagrees**",
            None => "cannot tell",
        };
        let _ = writeln!(r, "| {} | {} | {} | {verdict} |", c.claim, c.report, c.ours);
    }
    let disagree = s.claims.iter().filter(|c| c.agrees == Some(false)).count();
    let _ = writeln!(
        r,
        "\n{} of {} claims agree, {} disagree, {} cannot be told from this run. Nothing was tuned \
         to match the report: the hyper-parameters are the report's (or, for `quick`, its sizes \
         shortened), and the verdicts are computed from the curves above.",
        s.claims.iter().filter(|c| c.agrees == Some(true)).count(),
        s.claims.len(),
        disagree,
        s.claims.iter().filter(|c| c.agrees.is_none()).count()
    );
    if s.preset != "paper" {
        let _ = writeln!(
            r,
            "\nThe `{}` preset pre-trains for {} iterations instead of 250 and fine-tunes for {} \
             instead of 400, so absolute iteration counts and times are not the report's; the \
             `paper` preset is the like-for-like comparison.",
            s.preset, s.pretrain_iterations, s.finetune_iterations
        );
    }
    let _ = writeln!(
        r,
        "\nWall time: {:.1} s ({:.1} s pre-training, {:.1} s fine-tuning) on {} threads. \
         Per-iteration meta-training figures are in `pretrain.csv`, every fine-tuning point in \
         `metrics.csv`, the aggregated curves in `curve.csv`.",
        s.wall_seconds, s.pretrain_seconds, s.finetune_seconds, s.threads
    );
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_unknown_ones_name_the_accepted() {
        for p in PRESETS {
            let c = GraspConfig::preset(p).unwrap();
            c.validate().unwrap();
            assert_eq!(c.seeds, REPORT_SEEDS);
            assert_eq!(c.test_targets().unwrap().len(), 10);
            assert_eq!(c.train_targets().unwrap().len(), 10);
        }
        let paper = GraspConfig::preset("paper").unwrap();
        assert_eq!(paper.finetune_inner().samples_per_iteration(), 1000);
        assert_eq!(paper.pretrain.iterations, 250);
        assert_eq!(paper.pretrain.maml.task_batch, 10);
        assert_eq!(paper.ppo.update_epochs, 2);
        let e = GraspConfig::preset("huge").unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("quick, paper, smoke"), "{e}");
        let mut bad = paper.clone();
        bad.ppo.target_kl = 0.02;
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("target_kl")
        );
    }

    /// A plan of the smoke preset's shape, with the random theta as every method's start.
    fn plan() -> (
        GraspConfig,
        Vec<MethodPlan>,
        Vec<MetaParams>,
        Vec<Vec3>,
        Vec<Vec3>,
    ) {
        let c = GraspConfig::preset("smoke").unwrap();
        let ft = c.finetune_inner();
        let randoms: Vec<MetaParams> = c
            .seeds
            .iter()
            .map(|&s| ft.initial_params(s).unwrap())
            .collect();
        let (train, test) = (c.train_targets().unwrap(), c.test_targets().unwrap());
        let refs: Vec<&MetaParams> = randoms.iter().collect();
        let plans = Method::ALL
            .iter()
            .map(|&m| MethodPlan {
                method: m,
                start_fingerprints: randoms.iter().map(MetaParams::fingerprint).collect(),
                meta_tasks: (m != Method::Random).then(|| task_list(&train)),
                meta_inner: (m != Method::Random).then(|| c.meta_inner()),
                jobs: finetune::jobs(&ft, &refs, &c.seeds, &test, 2, 1),
            })
            .collect();
        (c, plans, randoms, train, test)
    }

    #[test]
    fn a_fair_plan_passes_and_each_violation_is_an_error() {
        let (c, plans, randoms, train, test) = plan();
        let ft = c.finetune_inner();
        let rules = check_plan(&plans, &randoms, &test, &train, &ft).unwrap();
        assert_eq!(rules.len(), 3);
        let fails = |plans: &[MethodPlan], test: &[Vec3], rule: &str| {
            let e = check_plan(plans, &randoms, test, &train, &ft)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("fairness rule violated: {rule}")),
                "{e}"
            );
        };
        // Another goal for one method's job.
        let mut p = plans.clone();
        p[1].jobs[3].task = tasks::goal_task([0.3, 0.25, 1.0]);
        fails(&p, &test, RULE_GOALS);
        // A test target that is a train target.
        let mut leaky = test.clone();
        leaky[0] = train[2];
        let mut p = plans.clone();
        for m in &mut p {
            m.jobs[0].task = tasks::goal_task(train[2]);
            m.jobs[test.len()].task = tasks::goal_task(train[2]);
            m.jobs[2 * test.len()].task = tasks::goal_task(train[2]);
        }
        fails(&p, &leaky, RULE_GOALS);
        // A meta-learner that started elsewhere.
        let mut p = plans.clone();
        p[2].start_fingerprints[1] ^= 1;
        fails(&p, &test, RULE_INIT);
        // A baseline that fine-tunes another random theta.
        let mut p = plans.clone();
        p[3].jobs[0].params = ft.initial_params(99).unwrap();
        fails(&p, &test, RULE_INIT);
        // Another PPO config, budget or seed.
        let mut p = plans.clone();
        let mut other = ft.clone();
        other.ppo.update_epochs = 3;
        p[0].jobs[5].config = InnerConfig::Ppo(other.clone());
        fails(&p, &test, RULE_PPO);
        let mut p = plans.clone();
        p[2].jobs[5].budget += 1;
        fails(&p, &test, RULE_PPO);
        let mut p = plans.clone();
        p[3].jobs[7].seed += 1;
        fails(&p, &test, RULE_PPO);
        // Inner PPO differing in more than the learning rate.
        let mut p = plans.clone();
        p[1].meta_inner = Some(other);
        fails(&p, &test, RULE_PPO);
        // Unequal fine-tuning work.
        let c0 = Counts {
            env_steps: 100,
            inner_gradient_steps: 10,
            ..Counts::default()
        };
        let c1 = Counts {
            inner_gradient_steps: 11,
            ..c0
        };
        assert!(check_finetune_work(&[(Method::Maml, c0), (Method::Random, c0)]).is_ok());
        let e = check_finetune_work(&[(Method::Maml, c0), (Method::Random, c1)])
            .unwrap_err()
            .to_string();
        assert!(e.contains(RULE_WORK), "{e}");
    }

    #[test]
    fn not_reached_sorts_last() {
        assert_eq!(reached_before(Some(3), Some(5)), Some(true));
        assert_eq!(reached_before(Some(5), None), Some(true));
        assert_eq!(reached_before(None, Some(5)), Some(false));
        assert_eq!(reached_before(None, None), None);
        assert!(Method::parse_meta("mh-reptile").is_ok());
        let e = Method::parse_meta("random").unwrap_err().to_string();
        assert!(e.contains("maml, reptile, mh-reptile"), "{e}");
    }
}
