//! The fixed sets of values flags take, as clap value enums: `--help` lists them, shell
//! completion offers them, and a value outside the set is clap's error (exit code 2) naming
//! the value and the accepted ones. Each value's name is the one configs use, so a flag
//! becomes a config layer through [`name`].

use clap::ValueEnum;
use clap::builder::PossibleValuesParser;

/// The name of a value, as configs and the Python driver spell it.
pub fn name<T: ValueEnum>(v: &T) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
}

/// [`name`] as a config value.
pub fn value<T: ValueEnum>(v: &T) -> toml::Value {
    toml::Value::String(name(v))
}

/// A study's budget. The smallest is `smoke` in every study (`tiny`, the morphology study's
/// old name for it, is still accepted).
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// Minutes on 2 cores.
    Quick,
    /// The seed document's sizes.
    Paper,
    /// Seconds: for tests and a first look.
    #[value(alias = "tiny")]
    Smoke,
}

/// `metarl meta-train`'s budgets.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetaPreset {
    /// Minutes on 2 cores.
    Quick,
    /// Seconds: for tests and a first look.
    #[value(alias = "tiny")]
    Smoke,
}

/// `metarl meta-train`'s meta-learners.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetaMethod {
    /// Reptile.
    Reptile,
    /// Multi-headed Reptile.
    MhReptile,
    /// First-order MAML.
    MamlFo,
}

/// Who runs the inner loops.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Executor {
    /// Threads of this process.
    Local,
    /// A Ray cluster, through the Python driver (`python -m metarl.meta`).
    Ray,
}

/// The grasp-reach study's meta-learners (`metarl bench meta`).
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspMeta {
    /// Second-order MAML.
    Maml,
    /// Reptile.
    Reptile,
    /// Multi-headed Reptile.
    MhReptile,
}

/// `metarl bench nn`'s workloads.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Workload {
    /// 17-64-64-6 policy and value network, batch 64.
    Ppo,
    /// 23-256-256-1 critic, batch 256.
    Td3,
    /// A full TD3 update: both critics, the delayed actor and the targets.
    Td3Update,
    /// The policy on 8 observations.
    Infer,
}

/// The morphology study's bodies.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Body {
    /// The planar cheetah (HalfCheetah-v5).
    HalfCheetah,
    /// The quadruped (Ant-v5).
    Ant,
}

/// The morphology study's experiments.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Experiment {
    /// Train and test on the same 3 variants.
    Multitask,
    /// Train on 2 variants, test on the third.
    Zeroshot,
}

/// The morphology study's methods.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MorphMethod {
    /// Multi-task PPO.
    Mtppo,
    /// Meta-Q-Learning, adapted to the held-out task.
    Mql,
    /// MQL's meta-trained learner without adaptation.
    Td3Context,
}

/// Environment names of the registry (`--env` of `train` and `bench env`).
pub fn env_names() -> PossibleValuesParser {
    PossibleValuesParser::new(metarl_envs::registry::names().iter().copied())
}

/// Built-in gridworld scenarios (`--scenario`).
pub fn scenarios() -> PossibleValuesParser {
    PossibleValuesParser::new(metarl_envs::gridworld::SCENARIOS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Flag values are the names the library's configs use: a rename on one side alone would
    /// turn a valid flag into a rejected config.
    #[test]
    fn names_are_the_config_names() {
        use metarl_lab::runs::meta_train::{EXECUTORS, METHODS};
        let all = |v: &[MetaMethod]| v.iter().map(name).collect::<Vec<_>>();
        assert_eq!(all(MetaMethod::value_variants()), METHODS);
        let ex: Vec<_> = Executor::value_variants().iter().map(name).collect();
        assert_eq!(ex, EXECUTORS);
        let presets: Vec<_> = Preset::value_variants().iter().map(name).collect();
        for p in metarl_lab::studies::morphology::PRESETS {
            assert!(presets.contains(&p.to_string()), "{p}");
        }
        let m: Vec<_> = MorphMethod::value_variants().iter().map(name).collect();
        assert_eq!(m, metarl_lab::studies::morphology::METHODS);
        let b: Vec<_> = Body::value_variants().iter().map(name).collect();
        assert_eq!(b, metarl_lab::studies::morphology::ENVS);
        let e: Vec<_> = Experiment::value_variants().iter().map(name).collect();
        assert_eq!(e, metarl_lab::studies::morphology::EXPERIMENTS);
        let g: Vec<_> = GraspMeta::value_variants().iter().map(name).collect();
        for n in &g {
            metarl_lab::studies::grasp::Method::parse_meta(n).unwrap();
        }
        assert_eq!(name(&Workload::Td3Update), "td3-update");
        assert_eq!(Preset::from_str("tiny", false), Ok(Preset::Smoke));
    }
}
