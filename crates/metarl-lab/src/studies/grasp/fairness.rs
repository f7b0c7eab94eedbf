//! The report's fairness rules (its section 4.2), checked on the plan before fine-tuning
//! starts and on the work after it.

use super::config::Method;
use super::config::task_list;
use metarl_core::{Error, Result, Task};
use metarl_envs::reach::kinematics::Vec3;
use metarl_meta::{Counts, InnerConfig, Job, MetaParams, PpoInner};
use serde::{Deserialize, Serialize};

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

pub(super) const RULE_GOALS: &str = "same goals";
pub(super) const RULE_INIT: &str = "same initial parameters";
pub(super) const RULE_PPO: &str = "same PPO hyper-parameters";
pub(super) const RULE_WORK: &str = "same fine-tuning work";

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
    check_goals(plans, expected_jobs, reference.len(), test, train)?;
    check_initial_params(plans, reference, test.len())?;
    check_ppo(plans, first, finetune_inner)?;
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

/// Same goals: every method's jobs fine-tune on the test targets in order, every meta-learner
/// meta-trains on the train targets, and no test target is a train target.
fn check_goals(
    plans: &[MethodPlan],
    expected_jobs: usize,
    seeds: usize,
    test: &[Vec3],
    train: &[Vec3],
) -> Result<()> {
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
                    seeds,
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
    Ok(())
}

/// Same initial parameters: per seed, every method starts from the seed's random theta (the
/// baseline fine-tunes that theta itself).
fn check_initial_params(
    plans: &[MethodPlan],
    reference: &[MetaParams],
    targets: usize,
) -> Result<()> {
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
                let r = &reference[j / targets];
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
    Ok(())
}

/// Same PPO hyper-parameters, budget and seeds for every (seed, target) job as `first`'s,
/// and meta-training's inner PPO is the fine-tuning PPO but for its learning rate.
fn check_ppo(plans: &[MethodPlan], first: &MethodPlan, finetune_inner: &PpoInner) -> Result<()> {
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
    Ok(())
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
