//! PPO mechanics: determinism across seeds and thread counts, exact resume through a
//! checkpoint, NaN stops, bad actions, the gradient-only path.

use metarl_algos::ppo::{Ppo, PpoConfig, PpoParams};
use metarl_core::vec_env::{Actions, VecEnv, VecEnvSnapshot};
use metarl_core::{ActionRef, Env, Error, Result, Space, StepInfo};
use metarl_envs::registry;
use metarl_nn::Checkpoint;
use std::path::Path;

fn small_config() -> PpoConfig {
    PpoConfig {
        num_steps: 64,
        num_minibatches: 4,
        update_epochs: 3,
        ..PpoConfig::default()
    }
}

fn vec_of(name: &str, n: usize, threads: usize) -> VecEnv {
    VecEnv::from_fn(n, threads, |_| registry::make(name, &toml::Table::new())).unwrap()
}

#[test]
fn a_learner_built_from_given_parameters_is_new_plus_set_params() {
    let mut v = vec_of("pendulum", 2, 1);
    let (obs, act) = (v.observation_space().clone(), v.action_space().clone());
    let given = Ppo::new(small_config(), &obs, &act, 99)
        .unwrap()
        .params()
        .clone();
    let mut a = Ppo::new(small_config(), &obs, &act, 4).unwrap();
    a.set_params(&given).unwrap();
    let mut b = Ppo::with_params(small_config(), &obs, &act, 4, given.clone()).unwrap();
    assert_eq!(b.params(), &given);
    // Same learner: the same rollout and update bits afterwards.
    let mut w = vec_of("pendulum", 2, 1);
    for _ in 0..2 {
        let ba = a.collect(&mut v, 32).unwrap();
        let bb = b.collect(&mut w, 32).unwrap();
        assert_eq!(ba.rewards, bb.rewards);
        a.update(&ba).unwrap();
        b.update(&bb).unwrap();
    }
    assert_eq!(a.params().fingerprint(), b.params().fingerprint());
    // Wrong lengths and non-finite values are refused with the offending figure named.
    let mut short = given.clone();
    short.value.pop();
    let e = Ppo::with_params(small_config(), &obs, &act, 4, short)
        .err()
        .unwrap();
    assert!(e.to_string().contains("value parameters"), "{e}");
    let mut nan = given;
    nan.policy[3] = f32::NAN;
    let e = Ppo::with_params(small_config(), &obs, &act, 4, nan)
        .err()
        .unwrap();
    assert!(e.to_string().contains("policy parameters[3]"), "{e}");
}

fn run(name: &str, seed: u64, threads: usize, iterations: usize) -> PpoParams {
    let mut v = vec_of(name, 4, threads);
    let mut ppo = Ppo::new(
        small_config(),
        v.observation_space(),
        v.action_space(),
        seed,
    )
    .unwrap();
    ppo.anneal_over(iterations as u64);
    for _ in 0..iterations {
        let buf = ppo.collect(&mut v, 64).unwrap();
        ppo.update(&buf).unwrap();
    }
    ppo.params().clone()
}

#[test]
fn same_seed_same_bits_whatever_the_thread_count() {
    for env in ["pendulum", "cartpole"] {
        let a = run(env, 7, 1, 3);
        let b = run(env, 7, 2, 3);
        let c = run(env, 7, 1, 3);
        assert_eq!(a.fingerprint(), b.fingerprint(), "{env}: 1 vs 2 threads");
        assert_eq!(a, c, "{env}: same seed");
        let other = run(env, 8, 1, 3);
        assert_ne!(
            a.fingerprint(),
            other.fingerprint(),
            "{env}: seeds must matter"
        );
    }
}

/// Runs `first` iterations, checkpoints to bytes, drops everything, rebuilds from the bytes
/// alone and runs `second` more.
fn run_interrupted(name: &str, seed: u64, first: usize, second: usize) -> PpoParams {
    let total = (first + second) as u64;
    let bytes = {
        let mut v = vec_of(name, 4, 1);
        let mut ppo = Ppo::new(
            small_config(),
            v.observation_space(),
            v.action_space(),
            seed,
        )
        .unwrap();
        ppo.anneal_over(total);
        for _ in 0..first {
            let buf = ppo.collect(&mut v, 64).unwrap();
            ppo.update(&buf).unwrap();
        }
        let mut ck = Checkpoint::new();
        ppo.save(&mut ck, "ppo").unwrap();
        ck.set_json("vec_env", &v.snapshot().unwrap()).unwrap();
        ck.to_bytes().unwrap()
    };
    let ck = Checkpoint::from_bytes(&bytes, Path::new("<test>")).unwrap();
    let mut v = vec_of(name, 4, 2);
    let mut ppo = Ppo::load(&ck, "ppo", v.observation_space(), v.action_space()).unwrap();
    v.restore(&ck.json::<VecEnvSnapshot>("vec_env").unwrap())
        .unwrap();
    for _ in 0..second {
        let buf = ppo.collect(&mut v, 64).unwrap();
        ppo.update(&buf).unwrap();
    }
    ppo.params().clone()
}

#[test]
fn resume_from_a_checkpoint_gives_the_uninterrupted_parameters() {
    // Pendulum: random starts and truncations; point3d: the reach bookkeeping and successes.
    for env in ["pendulum", "point3d"] {
        let full = {
            let mut v = vec_of(env, 4, 1);
            let mut ppo =
                Ppo::new(small_config(), v.observation_space(), v.action_space(), 3).unwrap();
            ppo.anneal_over(5);
            for _ in 0..5 {
                let buf = ppo.collect(&mut v, 64).unwrap();
                ppo.update(&buf).unwrap();
            }
            ppo.params().clone()
        };
        assert_eq!(run_interrupted(env, 3, 2, 3), full, "{env}");
    }
}

/// An environment that emits a bad observation or reward after `after` steps.
struct Faulty {
    inner: Box<dyn Env>,
    steps: usize,
    after: usize,
    bad_reward: bool,
}

impl Env for Faulty {
    fn name(&self) -> &str {
        "faulty"
    }
    fn observation_space(&self) -> &Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.inner.reset(seed, obs)
    }
    fn step(&mut self, a: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        let mut info = self.inner.step(a, obs)?;
        self.steps += 1;
        if self.steps > self.after {
            if self.bad_reward {
                info.reward = f64::INFINITY;
            } else {
                obs[0] = f32::NAN;
            }
        }
        Ok(info)
    }
}

#[test]
fn non_finite_observations_and_rewards_stop_with_the_quantity_and_step() {
    for bad_reward in [false, true] {
        let mut v = VecEnv::from_fn(2, 1, |i| {
            Ok(Faulty {
                inner: registry::make("nav2d", &toml::Table::new())?,
                steps: 0,
                after: if i == 1 { 20 } else { usize::MAX },
                bad_reward,
            })
        })
        .unwrap();
        let mut ppo = Ppo::new(small_config(), v.observation_space(), v.action_space(), 1).unwrap();
        let before = ppo.params().clone();
        let err = ppo.collect(&mut v, 64).unwrap_err();
        let Error::NonFinite { quantity, step } = &err else {
            panic!("expected NonFinite, got {err}");
        };
        if bad_reward {
            // The 21st step's reward, seen right after that step.
            assert!(
                quantity.contains("reward of environment copy 1"),
                "{quantity}"
            );
            assert_eq!(*step, 42);
        } else {
            // The 21st step's observation, seen when the 22nd step reads it.
            assert!(
                quantity.contains("observation[0] of environment copy 1"),
                "{quantity}"
            );
            assert_eq!(*step, 42);
        }
        assert_eq!(ppo.params(), &before, "nothing applied");
    }
}

#[test]
fn diverging_parameters_are_caught_before_they_act() {
    let mut v = vec_of("pendulum", 2, 1);
    let mut ppo = Ppo::new(small_config(), v.observation_space(), v.action_space(), 1).unwrap();
    let mut p = ppo.params().clone();
    assert!(
        ppo.set_params(&PpoParams {
            policy: vec![f32::NAN; p.policy.len()],
            value: p.value.clone()
        })
        .is_err()
    );
    // Huge but finite weights: the log-std's exp overflows, and so do the samples.
    for x in p.policy.iter_mut() {
        *x = 1e30;
    }
    ppo.set_params(&p).unwrap();
    let err = ppo.collect(&mut v, 8).unwrap_err();
    assert!(
        matches!(err, Error::NonFinite { ref quantity, step: 0 } if quantity.contains("sampled action")),
        "{err}"
    );
    // Weights so large that the network output itself overflows.
    for x in p.policy.iter_mut() {
        *x = 3e38;
    }
    ppo.set_params(&p).unwrap();
    let err = ppo.collect(&mut v, 8).unwrap_err();
    assert!(
        matches!(err, Error::NonFinite { ref quantity, .. } if quantity.contains("policy output")),
        "{err}"
    );
}

#[test]
fn bad_actions_are_errors_for_every_registered_env() {
    for name in registry::names() {
        let mut env = registry::make(name, &toml::Table::new()).unwrap();
        let mut obs = env.reset_owned(Some(0)).unwrap();
        let d = env.action_space().flat_dim();
        let too_long = vec![0.0f32; d + 1];
        let e = env
            .step(ActionRef::Continuous(&too_long), &mut obs)
            .unwrap_err();
        assert!(matches!(e, Error::InvalidAction(_)), "{name}: {e}");
        if let Space::Box { .. } = env.action_space() {
            let mut nan = vec![0.0f32; d];
            nan[0] = f32::NAN;
            let e = env.step(ActionRef::Continuous(&nan), &mut obs).unwrap_err();
            assert!(matches!(e, Error::InvalidAction(_)), "{name}: {e}");
            let mut inf = vec![0.0f32; d];
            inf[d - 1] = f32::INFINITY;
            assert!(
                matches!(
                    env.step(ActionRef::Continuous(&inf), &mut obs),
                    Err(Error::InvalidAction(_))
                ),
                "{name}"
            );
        } else {
            assert!(
                matches!(
                    env.step(ActionRef::Discrete(99), &mut obs),
                    Err(Error::InvalidAction(_))
                ),
                "{name}"
            );
        }
    }
    let mut v = vec_of("pendulum", 2, 1);
    v.reset(0).unwrap();
    assert!(matches!(
        v.step(Actions::Continuous(&[0.0; 3])),
        Err(Error::InvalidAction(_))
    ));
    // A learner refuses a VecEnv with other spaces.
    let mut ppo = Ppo::new(small_config(), v.observation_space(), v.action_space(), 1).unwrap();
    let mut other = vec_of("nav2d", 2, 1);
    assert!(ppo.collect(&mut other, 4).is_err());
}

#[test]
fn gradient_matches_finite_differences_and_changes_nothing() {
    let mut v = vec_of("pendulum", 2, 1);
    let cfg = PpoConfig {
        ent_coef: 0.01,
        ..small_config()
    };
    let mut ppo = Ppo::new(cfg.clone(), v.observation_space(), v.action_space(), 5).unwrap();
    let buf = ppo.collect(&mut v, 64).unwrap();
    let theta = ppo.params().clone();
    let g = ppo.gradient(&buf).unwrap();
    assert_eq!(
        ppo.params(),
        &theta,
        "gradient() must not move the parameters"
    );
    assert_eq!(ppo.policy_gradient(&buf).unwrap(), g.policy);
    let loss = |s: &metarl_algos::ppo::UpdateStats| {
        s.policy_loss - cfg.ent_coef * s.entropy + cfg.vf_coef * s.value_loss
    };
    let norm = (g
        .policy
        .iter()
        .chain(&g.value)
        .map(|x| f64::from(*x).powi(2))
        .sum::<f64>())
    .sqrt();
    assert!(norm > 0.0);
    let eps = 1e-3;
    let at = |ppo: &mut Ppo, s: f64| {
        let p = PpoParams {
            policy: theta
                .policy
                .iter()
                .zip(&g.policy)
                .map(|(t, d)| t + (s * f64::from(*d) / norm) as f32)
                .collect(),
            value: theta
                .value
                .iter()
                .zip(&g.value)
                .map(|(t, d)| t + (s * f64::from(*d) / norm) as f32)
                .collect(),
        };
        ppo.set_params(&p).unwrap();
        loss(&ppo.gradient(&buf).unwrap().stats)
    };
    let numeric = (at(&mut ppo, eps) - at(&mut ppo, -eps)) / (2.0 * eps);
    // Along the normalised gradient the directional derivative is the gradient's norm.
    assert!(
        (numeric - norm).abs() < 0.05 * norm,
        "finite difference {numeric} vs analytic {norm}"
    );
}

#[test]
fn discrete_actions_use_a_categorical_policy() {
    let mut v = vec_of("cartpole", 2, 1);
    let mut ppo = Ppo::new(small_config(), v.observation_space(), v.action_space(), 2).unwrap();
    let buf = ppo.collect(&mut v, 32).unwrap();
    assert!(
        matches!(buf.actions, metarl_core::vec_env::ActionBatch::Discrete(ref a) if a.iter().all(|&x| x < 2))
    );
    let st = ppo.update(&buf).unwrap();
    assert!(
        st.entropy > 0.6 && st.entropy <= std::f64::consts::LN_2 + 1e-6,
        "{st:?}"
    );
}
