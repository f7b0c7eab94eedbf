//! MuJoCo locomotion: spaces and rewards as Gymnasium v5, leg scaling, determinism, bad input.
#![cfg(feature = "mujoco")]

use metarl_core::task::TaskDistribution;
use metarl_core::vec_env::{Actions, VecEnv};
use metarl_core::{ActionRef, Env, Rng, Task, rng_from};
use metarl_envs::mujoco::tasks::{self, LegScaleDistribution};
use metarl_envs::mujoco::{BodyKind, Kind, Locomotion, LocomotionConfig, NAMES, mujoco_version};
use mujoco_rs::prelude::MjtObjBase;

fn env(name: &str) -> Locomotion {
    Locomotion::by_name(name, LocomotionConfig::default()).unwrap()
}

fn random_action(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| (2.0 * metarl_core::rng::unit_f64(rng) - 1.0) as f32)
        .collect()
}

fn rollout(e: &mut Locomotion, seed: u64, steps: usize) -> (Vec<Vec<f32>>, Vec<f64>) {
    let mut rng = rng_from(seed ^ 0xA5A5);
    let mut obs = vec![e.reset_owned(Some(seed)).unwrap()];
    let mut rewards = Vec::new();
    let n = e.action_space().flat_dim();
    for _ in 0..steps {
        let a = random_action(&mut rng, n);
        let s = e.step_owned(ActionRef::Continuous(&a)).unwrap();
        rewards.push(s.info.reward);
        obs.push(s.obs);
        if s.info.done() {
            obs.push(e.reset_owned(None).unwrap());
        }
    }
    (obs, rewards)
}

#[test]
fn links_mujoco_3_17() {
    assert_eq!(mujoco_version(), "3.17.0");
}

#[test]
fn spaces_and_limits_are_those_of_v5() {
    let c = env("half-cheetah");
    assert_eq!(c.observation_space().flat_dim(), 17);
    assert_eq!(c.action_space().flat_dim(), 6);
    assert_eq!(c.max_episode_steps(), Some(1000));
    assert!((c.dt() - 0.05).abs() < 1e-12);
    let a = env("ant");
    assert_eq!(a.observation_space().flat_dim(), 105);
    assert_eq!(a.action_space().flat_dim(), 8);
    assert!((a.dt() - 0.05).abs() < 1e-12);
    for n in NAMES {
        let mut e = env(n);
        assert_eq!(e.name(), n);
        let obs = e.reset_owned(Some(3)).unwrap();
        assert!(obs.iter().all(|v| v.is_finite()));
    }
    // The standard cheetah weighs 14 kg (Gymnasium's settotalmass), here through density.
    let total: f64 = c.model().body_mass().iter().sum();
    assert!((total - 14.0).abs() < 1e-3, "{total}");
}

#[test]
fn reset_noise_is_v5s() {
    let mut e = env("half-cheetah");
    e.reset_owned(Some(1)).unwrap();
    // qpos0 is all zeros for the cheetah (root at the body's own position).
    assert!(e.qpos().iter().all(|q| q.abs() <= 0.1));
    assert!(e.qpos().iter().any(|q| q.abs() > 1e-3));
    let mut a = env("ant");
    a.reset_owned(Some(1)).unwrap();
    assert!((a.qpos()[2] - 0.75).abs() <= 0.1);
}

#[test]
fn reward_terms_sum_to_the_reward() {
    for name in NAMES {
        let mut e = env(name);
        let mut rng = rng_from(5);
        e.reset_owned(Some(9)).unwrap();
        let want: &[&str] = match e.kind().body {
            BodyKind::HalfCheetah => &["forward", "ctrl_cost"],
            BodyKind::Ant if name == "ant-goal" => {
                &["goal", "ctrl_cost", "contact_cost", "healthy"]
            }
            BodyKind::Ant => &["forward", "ctrl_cost", "contact_cost", "healthy"],
        };
        let mut contact_seen = false;
        for _ in 0..200 {
            let a = random_action(&mut rng, e.action_space().flat_dim());
            let s = e.step_owned(ActionRef::Continuous(&a)).unwrap();
            let terms = e.reward_terms();
            let names: Vec<_> = terms.iter().map(|t| t.0).collect();
            assert_eq!(names, want, "{name}");
            let sum: f64 = terms.iter().map(|t| t.1).sum();
            assert!(
                (sum - s.info.reward).abs() < 1e-9,
                "{name}: {sum} vs {}",
                s.info.reward
            );
            // Control cost: weight x |a|^2 of the action as given.
            let w = match name {
                "half-cheetah" => 0.1,
                "half-cheetah-vel" | "half-cheetah-dir" => 0.05,
                _ => 0.5,
            };
            let a2: f64 = a.iter().map(|&x| f64::from(x).powi(2)).sum();
            assert!((terms[1].1 + w * a2).abs() < 1e-9, "{name}");
            if terms.len() > 2 && terms[2].1 < 0.0 {
                contact_seen = true;
            }
            if s.info.done() {
                e.reset_owned(None).unwrap();
            }
        }
        if e.kind().body == BodyKind::Ant {
            assert!(
                contact_seen,
                "{name}: the ant touches the floor, so contact cost appears"
            );
        }
    }
}

#[test]
fn forward_reward_is_the_velocity_of_the_root() {
    let mut e = env("half-cheetah");
    e.reset_owned(Some(2)).unwrap();
    let x0 = e.qpos()[0];
    let s = e.step_owned(ActionRef::Continuous(&[0.5; 6])).unwrap();
    let v = (e.qpos()[0] - x0) / 0.05;
    assert!((e.reward_terms()[0].1 - v).abs() < 1e-9);
    assert!((s.info.reward - (v - 0.1 * 6.0 * 0.25)).abs() < 1e-9);
}

#[test]
fn ant_terminates_when_unhealthy_and_cheetah_never_does() {
    let mut a = env("ant");
    a.reset_owned(Some(0)).unwrap();
    let mut q = a.qpos().to_vec();
    q[2] = 1.5; // above the healthy range [0.2, 1.0]
    let v = vec![0.0; a.qvel().len()];
    a.set_state(&q, &v).unwrap();
    let s = a.step_owned(ActionRef::Continuous(&[0.0; 8])).unwrap();
    assert!(s.info.terminated && !s.info.truncated);
    assert_eq!(
        a.reward_terms()[3].1,
        0.0,
        "no healthy reward on an unhealthy step"
    );
    assert!(
        a.step_owned(ActionRef::Continuous(&[0.0; 8])).is_err(),
        "episode is over"
    );

    let mut c = env("half-cheetah");
    c.reset_owned(Some(0)).unwrap();
    let mut steps = 0;
    loop {
        let s = c
            .step_owned(ActionRef::Continuous(&[1.0, -1.0, 1.0, -1.0, 1.0, -1.0]))
            .unwrap();
        steps += 1;
        if s.info.done() {
            assert!(s.info.truncated && !s.info.terminated);
            break;
        }
    }
    assert_eq!(steps, 1000);
}

fn geom_len(e: &Locomotion, name: &str) -> f64 {
    let m = e.model();
    let id = m.name_to_id(MjtObjBase::mjOBJ_GEOM, name).unwrap();
    2.0 * m.geom_size()[id][1]
}

fn body_mass(e: &Locomotion, name: &str) -> f64 {
    let m = e.model();
    let id = m.name_to_id(MjtObjBase::mjOBJ_BODY, name).unwrap();
    m.body_mass()[id]
}

#[test]
fn scaled_legs_are_k_times_longer_and_heavier_accordingly() {
    for (name, geoms, radius, density) in [
        (
            "half-cheetah",
            ["bthigh", "bshin", "fshin", "ffoot"],
            0.046,
            660.8849500775,
        ),
        (
            "ant",
            ["hip_geom_1", "thigh_geom_2", "ankle_geom_3", "ankle_geom_4"],
            0.08,
            5.0,
        ),
    ] {
        let base = env(name);
        let k = 1.7;
        let mut e = env(name);
        e.set_task(&Task::LegScale { scales: vec![k] }).unwrap();
        assert_eq!(e.scales(), vec![k; e.kind().body.legs()]);
        for g in geoms {
            let (l0, l1) = (geom_len(&base, g), geom_len(&e, g));
            assert!((l1 - k * l0).abs() < 1e-9, "{name}/{g}: {l1} vs {k} x {l0}");
        }
        // A capsule's mass is density x (pi r^2 L + 4/3 pi r^3): compare the change in total
        // mass with that of every scaled capsule's cylinder part.
        let pi = std::f64::consts::PI;
        let m0: f64 = base.model().body_mass().iter().sum();
        let m1: f64 = e.model().body_mass().iter().sum();
        let legs = e.kind().body.leg_parts();
        let leg_len0: f64 = legs
            .iter()
            .flat_map(|l| l.geoms.iter())
            .map(|g| geom_len(&base, g))
            .sum();
        let want = density * pi * radius * radius * leg_len0 * (k - 1.0);
        assert!(
            (m1 - m0 - want).abs() < 1e-6 * m0,
            "{name}: {m1} - {m0} vs {want}"
        );
        // Inertia follows too (not just mass): the thigh's body inertia grows.
        let id = e
            .model()
            .name_to_id(MjtObjBase::mjOBJ_BODY, legs[0].bodies[0])
            .unwrap();
        assert!(e.model().body_inertia()[id][0] > base.model().body_inertia()[id][0]);
    }
    // Per-leg scales touch only their own leg.
    let base = env("ant");
    let mut e = env("ant");
    e.set_task(&Task::LegScale {
        scales: vec![1.0, 2.0, 1.0, 0.5],
    })
    .unwrap();
    assert!((geom_len(&e, "ankle_geom_1") - geom_len(&base, "ankle_geom_1")).abs() < 1e-12);
    assert!((geom_len(&e, "ankle_geom_2") - 2.0 * geom_len(&base, "ankle_geom_2")).abs() < 1e-9);
    assert!((geom_len(&e, "thigh_geom_4") - 0.5 * geom_len(&base, "thigh_geom_4")).abs() < 1e-9);
    assert!(body_mass(&e, "ankle_2") > body_mass(&base, "ankle_2"));
    assert!(body_mass(&e, "ankle_4") < body_mass(&base, "ankle_4"));
}

#[test]
fn long_legs_are_lifted_clear_of_the_floor() {
    for name in ["half-cheetah", "ant"] {
        let mut e = env(name);
        assert_eq!(e.lift(), 0.0);
        e.set_task(&Task::LegScale { scales: vec![2.0] }).unwrap();
        assert!(e.lift() > 0.05, "{name}: lift {}", e.lift());
        let cfg = LocomotionConfig {
            reset_noise_scale: 0.0,
            ..LocomotionConfig::default()
        };
        let mut z = Locomotion::by_name(name, cfg).unwrap();
        z.set_task(&Task::LegScale { scales: vec![2.0] }).unwrap();
        z.reset_owned(Some(0)).unwrap();
        let lowest = z
            .capsules()
            .iter()
            .map(|c| c.a[2].min(c.b[2]) - c.radius)
            .fold(f64::INFINITY, f64::min);
        assert!(lowest > 0.0, "{name}: starts inside the floor ({lowest})");
        // Short legs need no lift.
        e.set_task(&Task::LegScale { scales: vec![0.5] }).unwrap();
        assert_eq!(e.lift(), 0.0);
    }
    // A long-legged ant stands above 1 m; the healthy range grows with the legs.
    let mut a = env("ant");
    a.set_task(&Task::LegScale { scales: vec![2.0] }).unwrap();
    let (_, r) = rollout(&mut a, 1, 20);
    assert!(r.iter().all(|x| x.is_finite()));
}

#[test]
fn same_seed_same_trajectory() {
    for name in ["half-cheetah", "ant", "ant-goal"] {
        let (o1, r1) = rollout(&mut env(name), 11, 150);
        let (o2, r2) = rollout(&mut env(name), 11, 150);
        assert_eq!(o1, o2, "{name}");
        assert_eq!(r1, r2, "{name}");
        let (o3, _) = rollout(&mut env(name), 12, 150);
        assert_ne!(o1, o3, "{name}: another seed, another trajectory");
    }
}

#[test]
fn save_and_load_resume_bit_for_bit() {
    for name in ["half-cheetah", "ant"] {
        let mut e = env(name);
        e.set_task(&Task::LegScale { scales: vec![1.3] }).ok();
        let mut rng = rng_from(3);
        let n = e.action_space().flat_dim();
        e.reset_owned(Some(4)).unwrap();
        for _ in 0..40 {
            e.step_owned(ActionRef::Continuous(&random_action(&mut rng, n)))
                .unwrap();
        }
        let saved = e.save_state().unwrap();
        let actions: Vec<_> = (0..40).map(|_| random_action(&mut rng, n)).collect();
        // Observations and rewards: the first reward after a load reads what the last step
        // left behind (the Ant's torso `xpos`), not only the state the observation shows.
        let go = |e: &mut Locomotion| -> (Vec<Vec<f32>>, Vec<u64>) {
            let (mut out, mut rewards) = (Vec::new(), Vec::new());
            for a in &actions {
                let s = e.step_owned(ActionRef::Continuous(a)).unwrap();
                out.push(s.obs);
                rewards.push(s.info.reward.to_bits());
            }
            out.push(e.reset_owned(None).unwrap());
            (out, rewards)
        };
        let first = go(&mut e);
        // A fresh environment (default task) picks up the task and the state from the bytes.
        let mut f = env(name);
        f.load_state(&saved).unwrap();
        assert_eq!(f.task(), e.task());
        assert_eq!(go(&mut f), first, "{name}");
        let other = if name == "ant" { "half-cheetah" } else { "ant" };
        assert!(env(other).load_state(&saved).is_err());
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let kind = Kind::from_name("half-cheetah").unwrap();
    let cfg = LocomotionConfig::default;
    let e = Locomotion::from_xml(kind, "<mujoco><worldbody><body", cfg())
        .err()
        .unwrap();
    assert!(e.to_string().contains("does not parse"), "{e}");
    let bad = r#"<mujoco><worldbody><geom type="capsule" size="0.1"/></worldbody></mujoco>"#;
    let e = Locomotion::from_xml(kind, bad, cfg()).err().unwrap();
    assert!(e.to_string().contains("does not compile"), "{e}");
    let other = BodyKind::Ant.xml();
    let e = Locomotion::from_xml(kind, other, cfg()).err().unwrap();
    assert!(e.to_string().contains("expected 9 and 6"), "{e}");
    assert!(Kind::from_name("hopper").is_err());

    let mut c = env("half-cheetah");
    for scales in [vec![2.5], vec![0.4], vec![f64::NAN], vec![1.0, 1.0, 1.0]] {
        let e = c
            .set_task(&Task::LegScale {
                scales: scales.clone(),
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("task.scales"), "{scales:?}: {e}");
    }
    assert!(c.set_task(&Task::Velocity { target: 1.0 }).is_err());
    // A wider configured range admits what the default rejects; the hard limits still hold.
    let wide = LocomotionConfig {
        scale_range: [0.25, 3.0],
        ..LocomotionConfig::default()
    };
    let mut w = Locomotion::by_name("half-cheetah", wide).unwrap();
    w.set_task(&Task::LegScale { scales: vec![2.5] }).unwrap();
    let silly = LocomotionConfig {
        scale_range: [0.0, 10.0],
        ..LocomotionConfig::default()
    };
    assert!(Locomotion::by_name("ant", silly).is_err());

    assert!(
        c.step_owned(ActionRef::Continuous(&[0.0; 6])).is_err(),
        "step before reset"
    );
    c.reset_owned(Some(0)).unwrap();
    let e = c.step_owned(ActionRef::Continuous(&[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0]));
    assert!(e.unwrap_err().to_string().contains("component 1 is NaN"));
    assert!(c.step_owned(ActionRef::Continuous(&[0.0; 5])).is_err());
    assert!(c.step_owned(ActionRef::Discrete(0)).is_err());
    let mut d = env("ant-dir");
    assert!(d.set_task(&Task::Direction { value: 0.5 }).is_err());
    let mut g = env("ant-goal");
    assert!(
        g.set_task(&Task::Goal {
            position: vec![1.0]
        })
        .is_err()
    );
    // Out-of-range actions are clamped by MuJoCo (ctrlrange) but cost as given.
    c.step_owned(ActionRef::Continuous(&[3.0; 6])).unwrap();
    assert!((c.reward_terms()[1].1 + 0.1 * 6.0 * 9.0).abs() < 1e-9);
}

#[test]
fn an_unstable_simulation_ends_the_episode_with_a_flag() {
    for name in ["half-cheetah", "ant"] {
        let mut e = env(name);
        e.reset_owned(Some(0)).unwrap();
        let q = e.qpos().to_vec();
        let v = vec![1e30; e.qvel().len()];
        e.set_state(&q, &v).unwrap();
        let n = e.action_space().flat_dim();
        let s = e.step_owned(ActionRef::Continuous(&vec![0.0; n])).unwrap();
        assert!(
            s.info.unstable && s.info.truncated && !s.info.terminated,
            "{name}"
        );
        assert!(s.info.reward.is_finite() && s.obs.iter().all(|o| o.is_finite()));
        assert!(e.step_owned(ActionRef::Continuous(&vec![0.0; n])).is_err());
        // A reset starts a healthy episode again.
        e.reset_owned(Some(1)).unwrap();
        let s = e.step_owned(ActionRef::Continuous(&vec![0.0; n])).unwrap();
        assert!(!s.info.unstable);
    }
}

#[test]
fn vec_env_is_identical_on_one_and_two_threads() {
    for name in ["half-cheetah", "ant"] {
        let variants = tasks::study_variants(BodyKind::HalfCheetah);
        let run = |threads: usize| {
            let mut v = VecEnv::from_fn(4, threads, |i| {
                let mut e = Locomotion::by_name(name, LocomotionConfig::default())?;
                if i < 3 {
                    e.set_task(&variants[i])?;
                }
                Ok(e)
            })
            .unwrap();
            v.reset(7).unwrap();
            let mut rng = rng_from(8);
            let n = v.act_dim() * v.num_envs();
            let mut trace = Vec::new();
            for _ in 0..100 {
                let a = random_action(&mut rng, n);
                v.step(Actions::Continuous(&a)).unwrap();
                trace.extend_from_slice(v.obs());
                trace.extend(v.rewards().iter().map(|&r| r as f32));
            }
            trace
        };
        assert_eq!(run(1), run(2), "{name}");
    }
}

#[test]
fn task_distributions_and_study_variants() {
    let mut rng = rng_from(1);
    let d = LegScaleDistribution::default();
    for _ in 0..200 {
        let Task::LegScale { scales } = d.sample(&mut rng) else {
            panic!()
        };
        assert!(scales.len() == 1 && (0.5..=2.0).contains(&scales[0]));
    }
    let per = LegScaleDistribution {
        low: 0.8,
        high: 1.2,
        per_leg: Some(4),
    };
    let Task::LegScale { scales } = per.sample(&mut rng) else {
        panic!()
    };
    assert_eq!(scales.len(), 4);
    assert!(scales.iter().all(|k| (0.8..=1.2).contains(k)));
    let v = tasks::VelocityDistribution::default().sample_n(&mut rng, 100);
    assert!(
        v.iter()
            .all(|t| matches!(t, Task::Velocity { target } if (0.0..=2.0).contains(target)))
    );
    let g = tasks::GoalDistribution::default().sample_n(&mut rng, 100);
    assert!(g.iter().all(
        |t| matches!(t, Task::Goal { position } if position.len() == 2
        && (position[0].hypot(position[1]) <= 3.0))
    ));
    let dirs = tasks::DirectionDistribution.sample_n(&mut rng, 100);
    assert!(dirs.contains(&Task::Direction { value: 1.0 }));
    assert!(dirs.contains(&Task::Direction { value: -1.0 }));

    for body in [BodyKind::HalfCheetah, BodyKind::Ant] {
        let s = tasks::study_variants(body);
        assert_eq!(s, tasks::study_variants(body), "fixed");
        assert_eq!(s.len(), 3);
        let (train, held) = tasks::zero_shot_split(body);
        assert_eq!(train.len(), 2);
        assert!(s.contains(&held) && !train.contains(&held));
        // Every study variant builds.
        let name = if body == BodyKind::Ant {
            "ant"
        } else {
            "half-cheetah"
        };
        for t in &s {
            env(name).set_task(t).unwrap();
        }
    }
}

#[test]
fn make_reads_env_options() {
    let opts: toml::Table = "max_episode_steps = 50\nscale_range = [0.25, 3.0]"
        .parse()
        .unwrap();
    let e = metarl_envs::mujoco::make("ant", &opts).unwrap();
    assert_eq!(e.max_episode_steps(), Some(50));
    let opts: toml::Table = "max_steps = 50".parse().unwrap();
    let e = metarl_envs::mujoco::make("ant", &opts)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("max_steps"), "{e}");
}
