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
//!   ([`metarl_meta::Counts`]); fine-tuning must have cost every method the same.
//!
//! The run folder holds `config.toml`, `pretrain.csv` (one row per method, seed and
//! meta-iteration), `metrics.csv` (one row per method, target, seed and PPO iteration),
//! `curve.csv` (the aggregated curves), `success_vs_iteration.png` and `.svg`, `summary.json`
//! ([`GraspSummary`]), `report.md` and `tb/<method>-seed<seed>/` (TensorBoard: fine-tuning
//! success per PPO iteration, pre-training per meta-iteration). Every file but the wall times
//! (and the event files' wall-clock stamps) is independent of the thread count.

mod config;
mod fairness;
mod report;
mod run;

pub use config::*;
pub use fairness::*;
pub use report::*;
pub use run::*;

/// `metarl study grasp-reach` as a [`Study`](crate::studies::Study).
pub struct GraspReach;

impl crate::studies::Study for GraspReach {
    const NAME: &'static str = "grasp-reach";
    type Config = GraspConfig;
    type Summary = GraspSummary;

    fn resolve(layers: &[metarl_records::config::Layer]) -> metarl_core::Result<GraspConfig> {
        let (preset, rest) = crate::studies::split_preset(layers)?;
        metarl_records::config::resolve(&GraspConfig::preset(&preset)?, &rest)
    }

    fn run(
        config: &GraspConfig,
        opts: &metarl_records::run::RunOptions,
    ) -> metarl_core::Result<GraspSummary> {
        run(config, opts)
    }

    fn run_dir(summary: &GraspSummary) -> &std::path::Path {
        &summary.run_dir
    }
}

#[cfg(test)]
mod tests {
    use super::fairness::{RULE_GOALS, RULE_INIT, RULE_PPO, RULE_WORK};
    use super::report::reached_before;
    use super::*;
    use crate::studies::finetune::{self, REPORT_SEEDS};
    use metarl_core::validate::Validate;
    use metarl_envs::reach::{kinematics::Vec3, tasks};
    use metarl_meta::{Counts, InnerConfig, InnerLearner, MetaParams};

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
