//! MQL's evidence on 2-D navigation (the goal is the task and is not observed):
//! - the GRU context lets one TD3 policy tell tasks apart (better multi-task return than the
//!   same learner without context);
//! - the propensity model gives the highest weights to the meta-training task closest to a
//!   new one;
//! - the proximal term keeps adapted parameters nearer the meta-parameters as lambda grows;
//! - histories rebuilt by the replay buffer are the tuples an episode produced;
//! - same seed, same bits.

use metarl_algos::td3::Td3Config;
use metarl_core::{Env, Task};
use metarl_meta::mql::{AdaptConfig, ContextReplay, ContextShape, Mql, MqlConfig};

fn goal(x: f64, y: f64) -> Task {
    Task::Goal {
        position: vec![x, y],
    }
}

fn nav(task: &Task) -> Box<dyn Env> {
    let mut e = metarl_envs::registry::make("nav2d", &toml::Table::new()).unwrap();
    e.set_task(task).unwrap();
    e
}

fn config(context: bool) -> MqlConfig {
    MqlConfig {
        td3: Td3Config {
            hidden: vec![64, 64],
            batch_size: 64,
            learning_rate: 1e-3,
            learning_starts: 500,
            buffer_size: 50_000,
            exploration_noise: 0.2,
            ..Td3Config::default()
        },
        context,
        history: 4,
        context_dim: 8,
        adapt: AdaptConfig {
            new_task_steps: 200,
            new_task_updates: 50,
            meta_updates: 100,
            propensity_samples: 600,
            ..AdaptConfig::default()
        },
    }
}

fn train(tasks: &[Task], context: bool, steps: u64, seed: u64) -> Mql {
    let e0 = nav(&tasks[0]);
    let mut m = Mql::new(
        config(context),
        tasks.len(),
        e0.observation_space(),
        e0.action_space(),
        seed,
    )
    .unwrap();
    let mut envs: Vec<Box<dyn Env>> = tasks.iter().map(nav).collect();
    m.train_until(&mut envs, steps).unwrap();
    m
}

fn eval(m: &mut Mql, tasks: &[Task]) -> Vec<f64> {
    tasks
        .iter()
        .map(|t| m.evaluate(nav(t).as_mut(), 1, 7, 100).unwrap().mean_return)
        .collect()
}

#[test]
fn context_lets_one_td3_policy_tell_goals_apart() {
    let tasks = [goal(0.5, 0.0), goal(-0.5, 0.0)];
    // The two runs are independent: train them side by side.
    let (mut with, mut without) = std::thread::scope(|s| {
        let a = s.spawn(|| train(&tasks, true, 5_000, 1));
        let b = train(&tasks, false, 5_000, 1);
        (a.join().unwrap(), b)
    });
    let (a, b) = (eval(&mut with, &tasks), eval(&mut without, &tasks));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "with context {a:?} (mean {:.1}); without {b:?} (mean {:.1})",
        mean(&a),
        mean(&b)
    );
    assert!(mean(&a) > mean(&b) + 10.0, "{a:?} vs {b:?}");
}

#[test]
fn propensity_and_proximal_term_behave_as_the_paper_says() {
    let tasks = [goal(0.5, 0.0), goal(0.0, 0.5), goal(-0.5, 0.0)];
    let m = train(&tasks, true, 5_000, 2);
    let new = goal(0.45, 0.1);
    let (_, st) = m.adapt(nav(&new).as_mut(), 5).unwrap();
    println!("{st:?}");
    let w = &st.mean_weight_per_task;
    assert!(w[0] > w[1] && w[0] > w[2], "{w:?}");
    assert!(st.ess > 0.0 && st.ess < 1.0 && (st.lambda - (1.0 - st.ess)).abs() < 1e-12);
    // Fixed lambdas: the distance to theta_meta shrinks as lambda grows.
    let meta = m.nets().flat_params();
    let dist: Vec<f64> = [0.0, 0.3, 3.0]
        .iter()
        .map(|&l| {
            let mut c = m.config().adapt.clone();
            c.fixed_lambda = Some(l);
            let (nets, st) = m.adapt_with(nav(&new).as_mut(), 5, &c).unwrap();
            assert_eq!(st.lambda, l);
            metarl_nn::params::l2_distance(&nets.flat_params(), &meta) as f64
        })
        .collect();
    println!("distance to theta_meta for lambda 0, 0.3, 3: {dist:?}");
    assert!(dist[0] > dist[1] && dist[1] > dist[2], "{dist:?}");
    // The learner itself is not touched by adaptation.
    assert_eq!(m.nets().flat_params(), meta);
}

#[test]
fn replay_rebuilds_the_histories_an_episode_produced() {
    let s = ContextShape {
        obs_dim: 1,
        act_dim: 1,
        history: 2,
        context: 3,
    };
    let mut b = ContextReplay::new(s, 4).unwrap();
    // Episode 1: steps 0, 1, 2 (obs 10 + t, action t, reward 100 + t); episode 2: step 0.
    for t in 0..3u32 {
        let o = 10.0 + t as f32;
        b.push(&[o], &[t as f32], 100.0 + t as f32, &[o + 1.0], false, t)
            .unwrap();
    }
    b.push(&[20.0], &[9.0], 200.0, &[21.0], false, 0).unwrap();
    // Row 2 (third step): before it the tuples of steps 0 and 1; after it steps 1 and 2.
    let (h, n) = b.histories_of(2);
    assert_eq!(h, vec![0.0, 100.0, 10.0, 1.0, 101.0, 11.0]);
    assert_eq!(n, vec![1.0, 101.0, 11.0, 2.0, 102.0, 12.0]);
    // Row 3 starts an episode: zeros before, its own tuple after.
    let (h, n) = b.histories_of(3);
    assert_eq!(h, vec![0.0; 6]);
    assert_eq!(n, vec![0.0, 0.0, 0.0, 9.0, 200.0, 20.0]);
    // Row 0 of episode 1: zeros before it.
    assert_eq!(b.histories_of(0).0, vec![0.0; 6]);
    // Overwrite the oldest row: step 1's history can no longer reach step 0.
    b.push(&[21.0], &[8.0], 201.0, &[22.0], false, 1).unwrap();
    let (h, _) = b.histories_of(0); // now step 1 of episode 1
    assert_eq!(h, vec![0.0; 6]);
}

#[test]
fn same_seed_same_bits() {
    let tasks = [goal(0.3, 0.2), goal(-0.2, 0.3)];
    let a = train(&tasks, true, 800, 4);
    let b = train(&tasks, true, 800, 4);
    assert_eq!(a.nets().flat_params(), b.nets().flat_params());
    assert_eq!(
        a.nets().agent().fingerprint(),
        b.nets().agent().fingerprint()
    );
    println!("fingerprint {:016x}", a.nets().agent().fingerprint());
    let c = train(&tasks, true, 800, 5);
    assert_ne!(a.nets().flat_params(), c.nets().flat_params());
}

#[test]
fn a_policy_checkpoint_plays_like_the_learner_without_its_buffers() {
    use metarl_core::{ActionRef, derive_seed};
    use metarl_nn::Checkpoint;
    let tasks = [goal(0.3, 0.2), goal(-0.2, 0.3)];
    let mut m = train(&tasks, true, 800, 4);
    let dir = std::env::temp_dir().join(format!("metarl-mql-policy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (full, small) = (dir.join("full.safetensors"), dir.join("policy.safetensors"));
    let mut ck = Checkpoint::new();
    m.save(&mut ck, "mql").unwrap();
    ck.save(&full).unwrap();
    let mut ck = Checkpoint::new();
    m.save_policy(&mut ck, "mql").unwrap();
    ck.save(&small).unwrap();
    let size = |p: &std::path::Path| std::fs::metadata(p).unwrap().len();
    // 800 transitions of 2-D navigation are a small part of a checkpoint of 64x64 networks
    // with their Adam states; a million cheetah transitions are most of it.
    assert!(
        size(&small) < size(&full),
        "{} vs {}",
        size(&small),
        size(&full)
    );

    let e0 = nav(&tasks[0]);
    let ck = Checkpoint::load(&small).unwrap();
    let mut p = Mql::load(&ck, "mql", e0.observation_space(), e0.action_space()).unwrap();
    assert!(p.buffers().iter().all(|b| b.is_empty()));
    assert_eq!(p.nets().flat_params(), m.nets().flat_params());
    let want = eval(&mut m, &tasks);
    assert_eq!(eval(&mut p, &tasks), want);

    // Stepped by hand, the policy plays the episode `evaluate` plays (its reset seed).
    let mut policy = m.policy().unwrap();
    for (t, w) in tasks.iter().zip(&want) {
        let mut env = nav(t);
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        let mut next = obs.clone();
        env.reset(Some(derive_seed(7, &[0])), &mut obs).unwrap();
        policy.reset();
        let mut ret = 0.0;
        for _ in 0..100 {
            let a = policy.act(&obs).unwrap();
            let info = env.step(ActionRef::Continuous(&a), &mut next).unwrap();
            ret += info.reward;
            policy.record(&a, info.reward, &obs);
            std::mem::swap(&mut obs, &mut next);
            if info.done() {
                break;
            }
        }
        assert_eq!(ret, *w);
    }
    assert!(
        policy
            .act(&[0.0])
            .unwrap_err()
            .to_string()
            .contains("observation length")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
