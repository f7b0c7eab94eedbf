//! A learner run driven from a library instead of the command line (Python's SB3-style
//! `metarl.PPO(...)`): a run extended by more steps after it finished or stopped
//! ([`extend`]), a checkpoint file made back into a run folder ([`adopt`]), the policy of a
//! checkpoint file ([`policy_file`]) and an untrained learner to act with ([`fresh_policy`]).
//!
//! Everything goes through `train`'s run loop, so a model's run folder is an ordinary one:
//! `metarl eval` and `metarl train --resume` read it, and a first `learn(N)` is bit for bit
//! `metarl train` with `total_steps = N`.

use super::train::{
    CHECKPOINT, Observer, RunPolicy, RunState, TrainConfig, TrainSummary, checkpoint_of,
    new_learner, resolve_config, resume_observed,
};
use metarl_core::vec_env::VecEnvSnapshot;
use metarl_core::{Env, Error, Result};
use metarl_nn::Checkpoint;
use metarl_records::config::Layer;
use metarl_records::run::{RunDir, RunOptions};
use std::path::{Path, PathBuf};

/// `config` made `total_steps` long (DQN's exploration schedule, `dqn.total_timesteps`, is
/// the run's length by definition, so it follows).
fn with_total(config: &TrainConfig, total_steps: u64) -> TrainConfig {
    let mut c = config.clone();
    c.total_steps = total_steps;
    if let Some(d) = &mut c.dqn {
        d.total_timesteps = total_steps;
    }
    c
}

/// Continues the run in `run_dir` for `more_steps` environment steps beyond its checkpoint
/// (rounded down to whole iterations, at least one more), reporting each iteration to
/// `observer`. The run's `total_steps` grows to match; a PPO learner anneals its learning rate
/// over the longer run from where it stands (the learner's schedule, [`Learner::set_horizon`]).
/// Other learners keep their own schedules (DQN's epsilon stays where the learner saved it).
/// The rewritten checkpoint and config are an ordinary run's, so `metarl train --resume`
/// continues the extended run exactly.
///
/// [`Learner::set_horizon`]: metarl_algos::learner::Learner::set_horizon
pub fn extend(
    run_dir: &Path,
    more_steps: u64,
    opts: &RunOptions,
    make: &dyn Fn(usize) -> Result<Box<dyn Env>>,
    observer: Option<&mut Observer<'_>>,
) -> Result<TrainSummary> {
    let config = {
        // The lock covers the rewrite; the resume below takes it again.
        let run = RunDir::open_exclusive(run_dir)?;
        let old = resolve_config(&[Layer::from_file(&run.file("config.toml"))?])?;
        let ck_path = run.file(CHECKPOINT);
        if !ck_path.exists() {
            // Stopped before its first checkpoint: nothing was kept, so it starts over.
            let config = with_total(&old, more_steps);
            run.write_config(&config)?;
            config
        } else {
            rewrite_for(&run, &old, &Checkpoint::load(&ck_path)?, more_steps)?
        }
    };
    resume_observed(run_dir, &config, opts, make, observer)
}

/// Rewrites `run`'s checkpoint and config for `more_steps` more steps; returns the new config.
fn rewrite_for(
    run: &RunDir,
    old: &TrainConfig,
    ck: &Checkpoint,
    more_steps: u64,
) -> Result<TrainConfig> {
    let (obs, act) = old.spaces()?;
    let mut learner = old.algo.load(ck, &obs, &act)?;
    let state: RunState = ck.json("run")?;
    let envs: VecEnvSnapshot = ck.json("vec_env")?;
    let per_iteration = old.steps_per_iteration();
    let total = (learner.steps_done() + more_steps).max((state.iteration + 1) * per_iteration);
    let config = with_total(old, total);
    metarl_core::validate::Validate::validate(&config)?;
    learner.set_horizon(config.iterations());
    // summary.json first: a kill before the checkpoint is rewritten leaves the old, finished
    // run without a summary, which a resume completes again as it was.
    let summary = run.file("summary.json");
    if summary.exists() {
        std::fs::remove_file(&summary).map_err(|e| Error::io(&summary, e))?;
    }
    checkpoint_of(learner.as_ref(), &envs, &state, &config)?.save(&run.file(CHECKPOINT))?;
    run.write_config(&config)?;
    Ok(config)
}

/// The config a checkpoint was written with (its `config` metadata).
fn config_of(ck: &Checkpoint) -> Result<TrainConfig> {
    let text = ck.require_meta("config")?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::Corrupt {
        path: ck.source().to_path_buf(),
        what: format!("its config is not valid TOML: {}", e.message()),
    })?;
    resolve_config(&[Layer {
        source: ck.source().display().to_string(),
        table,
    }])
}

/// A new run folder (under `runs_root`, or `out`) holding the config and the checkpoint of
/// the checkpoint file `file` (a saved model), to be continued with [`extend`].
pub fn adopt(file: &Path, runs_root: &Path, out: Option<&Path>) -> Result<PathBuf> {
    let bytes = metarl_core::io::read(file)?;
    let ck = Checkpoint::from_bytes(&bytes, file)?;
    let config = config_of(&ck)?;
    let study = format!("{}-{}", config.algo, config.env_name()?);
    let run = RunDir::create(runs_root, &study, out)?;
    run.write_config(&config)?;
    metarl_core::io::write_atomic(&run.file(CHECKPOINT), &bytes)?;
    Ok(run.path.clone())
}

/// The config and the policy of a checkpoint file (a run's `checkpoint.safetensors` or a
/// model saved from Python), whichever learner wrote it.
pub fn policy_file(file: &Path) -> Result<(TrainConfig, RunPolicy)> {
    let ck = Checkpoint::load(file)?;
    let config = config_of(&ck)?;
    let (obs, act) = config.spaces()?;
    let learner = config.algo.load(&ck, &obs, &act)?;
    Ok((config, RunPolicy(learner)))
}

/// The untrained learner of `config` (as its run starts), to act with before training.
pub fn fresh_policy(config: &TrainConfig) -> Result<RunPolicy> {
    let (obs, act) = config.spaces()?;
    Ok(RunPolicy(new_learner(
        config,
        (&obs, &act),
        config.iterations(),
    )?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::train::{Flow, IterationReport, train_observed};

    fn config(total: i64) -> TrainConfig {
        let mut l = Layer::new("test");
        l.set("env.name", "cartpole".into()).unwrap();
        for (k, v) in [
            ("total_steps", total),
            ("checkpoint_every", 3),
            ("eval_episodes", 0),
            ("ppo.num_steps", 64),
            ("ppo.num_minibatches", 2),
            ("ppo.update_epochs", 1),
        ] {
            l.set(k, v.into()).unwrap();
        }
        resolve_config(&[l]).unwrap()
    }

    fn opts(dir: &Path) -> RunOptions {
        RunOptions::new(dir.to_path_buf(), Some(dir.to_path_buf()), 1, true)
    }

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("metarl-model-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn an_observer_sees_every_row_and_a_stop_leaves_a_checkpoint_there() {
        let d = tmp("stop");
        let cfg = config(64 * 8);
        let make = |_: usize| cfg.make_env();
        let mut seen = Vec::new();
        let mut watch = |r: &IterationReport<'_>| -> Result<Flow> {
            assert_eq!(r.columns.len(), r.row.len());
            seen.push((r.row[0] as u64, r.row[1] as u64));
            Ok(if r.row[1] as u64 == 5 {
                Flow::Stop
            } else {
                Flow::Continue
            })
        };
        let s = train_observed(&cfg, &opts(&d), &make, Some(&mut watch)).unwrap();
        assert!(!s.complete);
        assert_eq!(seen, (1..=5).map(|i| (64 * i, i)).collect::<Vec<_>>());
        // Stopped off the checkpoint schedule (every 3): the stop wrote one at iteration 5.
        let ck = Checkpoint::load(&d.join(CHECKPOINT)).unwrap();
        assert_eq!(ck.json::<RunState>("run").unwrap().iteration, 5);
        // Extending by 3 iterations' steps ends at iteration 8, as an 8-iteration run would
        // (same learning-rate horizon: 8 iterations).
        let e = extend(&d, 64 * 3, &opts(&d), &make, None).unwrap();
        assert!(e.complete);
        assert_eq!((e.iterations, e.global_step), (8, 512));
        let full = tmp("stop-full");
        let f = train_observed(&cfg, &opts(&full), &make, None).unwrap();
        assert_eq!(e.params_fingerprint, f.params_fingerprint);
        std::fs::remove_dir_all(&d).unwrap();
        std::fs::remove_dir_all(&full).unwrap();
    }

    #[test]
    fn an_observer_error_ends_the_run_resumable() {
        let d = tmp("err");
        let cfg = config(64 * 4);
        let make = |_: usize| cfg.make_env();
        let mut fail = |r: &IterationReport<'_>| -> Result<Flow> {
            if r.row[1] as u64 == 4 {
                return Err(Error::Other("callback failed".into()));
            }
            Ok(Flow::Continue)
        };
        let e = train_observed(&cfg, &opts(&d), &make, Some(&mut fail)).unwrap_err();
        assert!(e.to_string().contains("callback failed"), "{e}");
        // Iteration 4 is the last, so its checkpoint was written before the observer failed;
        // the error kept the run from finishing, and a resume completes it from there.
        assert!(!d.join("summary.json").exists());
        let r = crate::runs::train::resume(&d, None, &opts(&d)).unwrap();
        assert!(r.complete);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_adopted_model_file_continues_like_its_run() {
        let a = tmp("adopt-a");
        let cfg = config(64 * 3);
        let make = |_: usize| cfg.make_env();
        train_observed(&cfg, &opts(&a), &make, None).unwrap();
        let (c, p) = policy_file(&a.join(CHECKPOINT)).unwrap();
        assert_eq!(c, cfg);
        assert_eq!(p.steps_done(), 192);
        let root = tmp("adopt-root");
        let b = adopt(&a.join(CHECKPOINT), &root, None).unwrap();
        let from_file = extend(&b, 128, &opts(&root), &make, None).unwrap();
        let in_place = extend(&a, 128, &opts(&a), &make, None).unwrap();
        assert_eq!(from_file.global_step, 320);
        assert_eq!(from_file.params_fingerprint, in_place.params_fingerprint);
        let fresh = fresh_policy(&cfg).unwrap();
        assert_eq!(fresh.steps_done(), 0);
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&root).unwrap();
    }
}
