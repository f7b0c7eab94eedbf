//! Runs a user starts by hand, one module each; every one writes a run folder
//! (`metarl_records::run`) and can be resumed or re-read from it.

pub mod gridworld;
pub mod meta_train;
pub mod model;
pub mod train;
