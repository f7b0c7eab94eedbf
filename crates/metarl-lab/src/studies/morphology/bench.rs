//! `metarl bench mql`: MQL meta-training throughput at a preset's settings.

use super::{MakeEnv, MorphologyConfig, TaskSplit};
#[cfg(feature = "mujoco")]
use super::{body_env, split_for};
#[cfg(not(feature = "mujoco"))]
use metarl_core::Error;
use metarl_core::validate::{Validate, at_least};
use metarl_core::{Env, Result};
use metarl_meta::mql::Mql;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Throughput of MQL meta-training (`metarl bench mql`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MqlBench {
    /// Preset whose MQL settings were used.
    pub preset: String,
    /// Environment.
    pub env: String,
    /// Env steps timed (after the burn-in, each followed by one TD3 update).
    pub steps: u64,
    /// Env steps (with their updates) per second.
    pub steps_per_second: f64,
    /// TD3 updates per second.
    pub updates_per_second: f64,
    /// Fingerprint of every network parameter after the timed steps (16 hex digits): equal
    /// across builds that compute the same bits, so a faster kernel can be checked against
    /// the one it replaces with the same command.
    pub params_fingerprint: String,
}

/// Times `steps` MQL training steps (each an env step and a TD3 update with both context
/// encoders) after the burn-in, with `preset`'s MQL settings, on the 3 training tasks of
/// `make` (single thread).
pub fn bench_mql(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    steps: u64,
) -> Result<MqlBench> {
    config.validate()?;
    at_least("--steps", steps, 1)?;
    let env0 = make(&split.train[0])?;
    let mut mql = Mql::new(
        config.mql.clone(),
        split.train.len(),
        env0.observation_space(),
        env0.action_space(),
        1,
    )?;
    let mut envs: Vec<Box<dyn Env>> = split.train.iter().map(make).collect::<Result<_>>()?;
    let burn = config.mql.td3.learning_starts + 1;
    mql.train_until(&mut envs, burn)?;
    let (s0, u0) = (mql.counters().global_step, mql.counters().updates);
    let t0 = Instant::now();
    mql.train_until(&mut envs, s0 + steps)?;
    let dt = t0.elapsed().as_secs_f64().max(1e-9);
    Ok(MqlBench {
        preset: config.preset.clone(),
        env: config.env.clone(),
        steps: mql.counters().global_step - s0,
        steps_per_second: (mql.counters().global_step - s0) as f64 / dt,
        updates_per_second: (mql.counters().updates - u0) as f64 / dt,
        params_fingerprint: format!(
            "{:016x}",
            metarl_nn::params::fingerprint(&[&mql.nets().flat_params()])
        ),
    })
}

/// [`bench_mql`] on the MuJoCo body's study variants (feature `mujoco`).
#[cfg(feature = "mujoco")]
pub fn bench_mql_mujoco(config: &MorphologyConfig, steps: u64) -> Result<MqlBench> {
    let split = split_for(config)?;
    let make = body_env(config);
    bench_mql(config, &split, &make, steps)
}

/// Without MuJoCo there is nothing to time; says how to build it.
#[cfg(not(feature = "mujoco"))]
pub fn bench_mql_mujoco(config: &MorphologyConfig, _steps: u64) -> Result<MqlBench> {
    config.validate()?;
    Err(Error::Usage(
        "`metarl bench mql` runs on the MuJoCo bodies: build with `--features mujoco`".into(),
    ))
}
