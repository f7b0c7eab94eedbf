//! Every environment in the table keeps time the same way (`metarl_core::TimeLimit`): the step
//! that reaches `max_episode_steps` is truncated, no earlier step is, and the limit comes from
//! the one config key `max_episode_steps`.

use metarl_core::{ActionRef, Env, Space};
use metarl_envs::registry;

/// A fixed action in the middle of the space (so locomotion stays stable and reach moves).
fn middle_action(space: &Space) -> Vec<f32> {
    match space {
        Space::Box { low, high } => low
            .iter()
            .zip(high)
            .map(|(&l, &h)| {
                if l.is_finite() && h.is_finite() {
                    0.5 * (l + h) + 0.1 * (h - l) / 2.0
                } else {
                    0.1
                }
            })
            .collect(),
        Space::Discrete { .. } => Vec::new(),
    }
}

#[test]
fn every_env_truncates_the_step_that_reaches_its_limit() {
    const LIMIT: usize = 7;
    for &name in registry::names() {
        let options: toml::Table = toml::from_str(&format!("max_episode_steps = {LIMIT}")).unwrap();
        let mut env = registry::make(name, &options).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(env.max_episode_steps(), Some(LIMIT), "{name}");
        let space = env.action_space().clone();
        let action = middle_action(&space);
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        let mut limited = 0;
        for episode in 0..3u64 {
            env.reset(Some(episode), &mut obs).unwrap();
            for t in 1..=LIMIT {
                let a = match &space {
                    Space::Discrete { n } => ActionRef::Discrete(t % n),
                    Space::Box { .. } => ActionRef::Continuous(&action),
                };
                let info = env.step(a, &mut obs).unwrap();
                if t < LIMIT {
                    assert!(!info.truncated, "{name}: step {t} of {LIMIT} truncated");
                    if info.terminated {
                        break;
                    }
                } else {
                    assert!(
                        info.truncated,
                        "{name}: step {LIMIT} of {LIMIT} not truncated"
                    );
                    limited += 1;
                }
            }
        }
        assert!(limited > 0, "{name}: no episode reached the limit");
    }
}
