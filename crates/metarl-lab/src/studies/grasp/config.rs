//! The study's settings: presets, methods and their meta-learner settings, validation.

use crate::studies::finetune::{self, REPORT_SEEDS};
use metarl_algos::ppo::PpoConfig;
use metarl_core::validate::{self, Validate, at_least, in_closed, positive};
use metarl_core::{Error, Result, Task, derive_seed};
use metarl_envs::reach::kinematics::Vec3;
use metarl_envs::reach::tasks;
use metarl_meta::{
    EnvSpec, FoMamlConfig, HeadSchedule, InnerConfig, Maml, MetaLearner, MetaParams, PpoInner,
    Reptile, ReptileConfig, ReptileStep,
};
use serde::{Deserialize, Serialize};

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
        let sizes = match name {
            "paper" => paper_sizes(),
            "quick" => quick_sizes(),
            "smoke" => smoke_sizes(),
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
            ppo: sizes.ppo,
            pretrain: sizes.pretrain,
            finetune: sizes.finetune,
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
            Method::Maml => Box::new(Maml::first_order(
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

/// What a preset sets: the PPO of fine-tuning (and of the inner loops), meta-training and
/// fine-tuning.
struct PresetSizes {
    ppo: PpoConfig,
    pretrain: PretrainConfig,
    finetune: FinetuneConfig,
}

/// The report's PPO: Table 1 and its code (SB3 defaults where the report is silent): 64x64
/// tanh networks, lr 3e-4 constant, entropy 0.01, value coefficient 0.5; 1000 samples, 2
/// epochs, minibatch 64. SB3 cuts 1000 samples into 15 x 64 + 40, i.e. 16 gradient steps per
/// epoch; 15 minibatches here make 15 x 66 + 10, the same 16 steps (the fairness rules count
/// gradient steps).
fn paper_ppo() -> PpoConfig {
    PpoConfig {
        num_steps: 1000,
        update_epochs: 2,
        num_minibatches: 15,
        ent_coef: 0.01,
        vf_coef: 0.5,
        learning_rate: 3e-4,
        hidden: vec![64, 64],
        ..PpoConfig::default()
    }
}

/// The report's meta-training (its code): one PPO learn() per task, meta lr 1e-3 (Adam) for
/// all three; Reptile one task per iteration, multi-headed Reptile the task batch (10) in
/// parallel, MAML a batch of 10.
fn paper_pretrain() -> PretrainConfig {
    PretrainConfig {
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
    }
}

/// `paper`: the report's sizes.
fn paper_sizes() -> PresetSizes {
    PresetSizes {
        ppo: paper_ppo(),
        pretrain: paper_pretrain(),
        finetune: FinetuneConfig {
            iterations: 400,
            eval_episodes: 1,
        },
    }
}

/// `quick`: the report's per-iteration sizes and learners, with fewer meta-iterations and a
/// shorter fine-tuning budget.
fn quick_sizes() -> PresetSizes {
    PresetSizes {
        ppo: paper_ppo(),
        pretrain: PretrainConfig {
            iterations: 100,
            ..paper_pretrain()
        },
        finetune: FinetuneConfig {
            iterations: 100,
            eval_episodes: 1,
        },
    }
}

/// `smoke`: every size cut to seconds, for tests.
fn smoke_sizes() -> PresetSizes {
    let mut pretrain = paper_pretrain();
    pretrain.iterations = 3;
    pretrain.maml.task_batch = 3;
    pretrain.mh_reptile.heads = 3;
    PresetSizes {
        ppo: PpoConfig {
            num_steps: 64,
            update_epochs: 1,
            num_minibatches: 2,
            ..paper_ppo()
        },
        pretrain,
        finetune: FinetuneConfig {
            iterations: 2,
            eval_episodes: 1,
        },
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

/// The reach goal tasks of `targets`, in order.
pub(super) fn task_list(targets: &[Vec3]) -> Vec<Task> {
    targets.iter().map(|p| tasks::goal_task(*p)).collect()
}
