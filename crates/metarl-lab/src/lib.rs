//! The laboratory: the runs and studies that turn learners into results a researcher can trust
//! and look at. What a run writes lives in `metarl-records`, what it draws in `metarl-draw`;
//! this crate decides what to run.
//!
//! - [`runs`]: one module per kind of run a user starts by hand: [`runs::train`] (`metarl
//!   train` / `metarl eval`, learner runs with checkpoints and exact resume),
//!   [`runs::meta_train`] (`metarl meta-train`, meta-learners on the reach targets with any
//!   executor) and [`runs::gridworld`] (the gridworld lab: solve, learn, show, compare
//!   exploration);
//! - [`studies`]: one module per study that reproduces a seed document:
//!   [`studies::reach`] (`metarl study reach-ppo`), [`studies::grasp`] (`metarl study
//!   grasp-reach`, the Team Grasp report's comparison) and [`studies::morphology`] (`metarl
//!   study morphology`, MQL vs MT-PPO on leg-scaled MuJoCo bodies), with the fine-tuning stage
//!   the two reach studies share in [`studies::finetune`];
//! - [`figures`]: what every figure drawn from CSV files shares (reading curves, smoothing,
//!   saving PNG and SVG); the studies draw their own figures with it;
//! - [`redraw`]: `metarl plot DIR`, which recognises a run or study folder and redraws its
//!   figure with the builder the study itself uses.

pub mod figures;
pub mod redraw;
pub mod runs;
pub mod studies;
