//! Meta-learners on the fast point-mass reach (`point3d`): exactness properties (Reptile with
//! beta = 1 is plain PPO, identical heads are one head, thread count changes nothing, jobs are
//! pure) and the point of it all: a meta-learned initialisation adapts to held-out targets in
//! fewer PPO iterations than the random initialisation meta-training started from.

use metarl_algos::ppo::{Ppo, PpoConfig};
use metarl_core::Task;
use metarl_core::vec_env::VecEnv;
use metarl_envs::reach::tasks;
use metarl_meta::outer::inner_seed;
use metarl_meta::{
    EnvSpec, Executor, FoMamlConfig, HeadSchedule, InnerConfig, InnerLearner, Job, JobOutput,
    LocalExecutor, Maml, MetaLearner, MetaParams, PpoInner, Reptile, ReptileConfig, ReptileStep,
};

/// Point3d with 5 cm steps and 50-step episodes: every target is 6-10 steps away, so PPO
/// learns in tens of iterations rather than hundreds.
fn inner() -> PpoInner {
    let options: toml::Table = "action_divisor = 20.0\nmax_episode_steps = 50\ndistractors = 0"
        .parse()
        .unwrap();
    PpoInner {
        env: EnvSpec {
            name: "point3d".into(),
            options,
        },
        ppo: PpoConfig {
            num_steps: 128,
            update_epochs: 2,
            num_minibatches: 8,
            learning_rate: 1e-3,
            ..PpoConfig::default()
        },
        num_envs: 4,
    }
}

fn train_tasks() -> Vec<Task> {
    tasks::TRAIN_TARGETS
        .iter()
        .map(|p| tasks::goal_task(*p))
        .collect()
}

fn reptile(heads: HeadSchedule, step: ReptileStep, k: usize, tasks: Vec<Task>) -> Reptile {
    let inner = inner();
    let theta = inner.initial_params(7).unwrap();
    let cfg = ReptileConfig {
        inner: InnerConfig::Ppo(inner),
        inner_iterations: k,
        heads,
        step,
        seed: 11,
    };
    Reptile::new(cfg, tasks, theta).unwrap()
}

#[test]
fn a_job_is_pure_and_survives_json() {
    let inner = inner();
    let job = Job {
        params: inner.initial_params(3).unwrap(),
        task: tasks::goal_task(tasks::TRAIN_TARGETS[2]),
        config: InnerConfig::Ppo(inner),
        budget: 2,
        output: JobOutput::GradientAfter,
        seed: 5,
    };
    let a = serde_json::to_vec(&job.run().unwrap()).unwrap();
    let shipped: Job = serde_json::from_slice(&serde_json::to_vec(&job).unwrap()).unwrap();
    assert_eq!(shipped, job);
    let b = serde_json::to_vec(&shipped.run().unwrap()).unwrap();
    assert_eq!(a, b, "the same job must give the same bytes");
}

#[test]
fn reptile_with_beta_one_on_one_task_is_plain_ppo() {
    // Definition checked: each Reptile iteration with beta = 1 and one task is a fresh PPO
    // run of k iterations from theta (seeded with the documented inner seed), and theta becomes
    // its result exactly; so 3 iterations equal 3 chained plain PPO runs written here with
    // nothing but the PPO API.
    let task = tasks::goal_task(tasks::TRAIN_TARGETS[0]);
    let (k, iterations) = (2, 3);
    let mut r = reptile(
        HeadSchedule::fixed(1),
        ReptileStep::Interpolate { beta: 1.0 },
        k,
        vec![task.clone()],
    );
    let exec = LocalExecutor::new(2).unwrap();
    for _ in 0..iterations {
        r.iterate(&exec).unwrap();
    }

    let cfg = inner();
    let mut theta = cfg.initial_params(7).unwrap();
    for it in 0..iterations {
        let mut env = VecEnv::from_fn(cfg.num_envs, 2, |_| cfg.env.make()).unwrap();
        env.set_tasks(&vec![task.clone(); cfg.num_envs]).unwrap();
        let seed = inner_seed(11, it, 0);
        let mut ppo = Ppo::new(
            cfg.ppo.clone(),
            env.observation_space(),
            env.action_space(),
            seed,
        )
        .unwrap();
        ppo.set_params(&theta.ppo_params()).unwrap();
        ppo.set_obs_stats(theta.obs_stats.clone()).unwrap();
        for _ in 0..k {
            let buf = ppo.collect(&mut env, cfg.ppo.num_steps).unwrap();
            ppo.update(&buf).unwrap();
        }
        theta = MetaParams::from_ppo(&ppo);
    }
    assert_eq!(r.theta().fingerprint(), theta.fingerprint());
    assert_eq!(r.theta(), &theta);
    let c = r.counts();
    assert_eq!(
        c.env_steps,
        (iterations * k as u64) * cfg.samples_per_iteration()
    );
    assert_eq!(c.inner_gradient_steps, iterations * k as u64 * 2 * 8);
    assert_eq!(c.outer_steps, iterations);
}

#[test]
fn multi_headed_reptile_on_identical_heads_is_reptile() {
    // Identical heads = the same task and the same inner seed in every head: then every phi_i
    // is the same, their mean is exact, and the outer step (interpolation or Adam) and the
    // normaliser must match Reptile's bit for bit.
    let task = tasks::goal_task(tasks::TRAIN_TARGETS[4]);
    let exec = LocalExecutor::new(2).unwrap();
    for step in [
        ReptileStep::Interpolate { beta: 0.3 },
        ReptileStep::Adam { lr: 1e-3 },
    ] {
        let mut one = reptile(HeadSchedule::fixed(1), step, 2, vec![task.clone()]);
        let mut three = reptile(HeadSchedule::fixed(3), step, 2, vec![task.clone()]);
        for it in 0..2 {
            let s = inner_seed(99, it, 0);
            one.step(std::slice::from_ref(&task), &[s], &exec).unwrap();
            three.step(&vec![task.clone(); 3], &[s; 3], &exec).unwrap();
        }
        assert_eq!(one.theta(), three.theta(), "{step:?}");
        let start = inner().initial_params(7).unwrap();
        assert!(one.theta().policy != start.policy, "theta moved ({step:?})");
        assert_eq!(three.counts().env_steps, 3 * one.counts().env_steps);
    }
}

#[test]
fn thread_count_does_not_change_results() {
    let run_reptile = |threads: usize| {
        let exec = LocalExecutor::new(threads).unwrap();
        let mut r = reptile(
            HeadSchedule::ramp(3, 3),
            ReptileStep::Adam { lr: 1e-3 },
            2,
            train_tasks(),
        );
        let heads: Vec<usize> = (0..3).map(|_| r.iterate(&exec).unwrap().tasks).collect();
        assert_eq!(heads, vec![1, 2, 3], "the head schedule grows from 1 to 3");
        // The executor's profile accounts for every job and never more time than it had.
        let p = exec.profile();
        assert_eq!((p.runs, p.jobs), (3, 6));
        assert_eq!(p.workers.iter().map(|w| w.jobs).sum::<u64>(), 6);
        assert_eq!(p.workers.len(), threads);
        for w in &p.workers {
            assert!(
                w.busy_seconds + w.start_seconds <= p.run_seconds + 1e-6,
                "{p:?}"
            );
            assert!(w.tail_seconds <= p.run_seconds + 1e-6, "{p:?}");
        }
        assert!(
            p.utilisation() > 0.0 && p.utilisation() <= 1.0 + 1e-9,
            "{p:?}"
        );
        (r.theta().fingerprint(), r.counts())
    };
    let run_maml = |threads: usize| {
        let exec = LocalExecutor::new(threads).unwrap();
        let inner = inner();
        let theta = inner.initial_params(7).unwrap();
        let cfg = FoMamlConfig {
            inner: InnerConfig::Ppo(inner),
            inner_iterations: 1,
            task_batch: 3,
            meta_lr: 1e-3,
            seed: 5,
        };
        let mut m = Maml::first_order(cfg, train_tasks(), theta).unwrap();
        for _ in 0..2 {
            m.iterate(&exec).unwrap();
        }
        (m.theta().fingerprint(), m.counts())
    };
    let (r1, r2) = (run_reptile(1), run_reptile(2));
    assert_eq!(r1, r2);
    let spi = inner().samples_per_iteration();
    assert_eq!(r1.1.env_steps, (1 + 2 + 3) * 2 * spi);
    let (m1, m2) = (run_maml(1), run_maml(2));
    assert_eq!(m1, m2);
    // Per task: one adaptation iteration plus the post-adaptation rollout.
    assert_eq!(m1.1.env_steps, 2 * 3 * 2 * spi);
    assert_eq!(m1.1.gradient_evaluations, 6);
    assert_eq!(m1.1.outer_steps, 2);
}

/// Mean evaluated success over the held-out targets before fine-tuning and after each of
/// `budget` PPO iterations from `theta`.
fn finetune_curve(
    theta: &MetaParams,
    targets: &[[f64; 3]],
    budget: usize,
    exec: &dyn Executor,
) -> Vec<f64> {
    let jobs: Vec<Job> = targets
        .iter()
        .enumerate()
        .map(|(i, t)| Job {
            params: theta.clone(),
            task: tasks::goal_task(*t),
            config: InnerConfig::Ppo(inner()),
            budget,
            output: JobOutput::Curve { episodes: 1 },
            seed: 1000 + i as u64,
        })
        .collect();
    let results = exec.run(&jobs).unwrap();
    (0..=budget)
        .map(|p| results.iter().map(|r| r.eval_success[p]).sum::<f64>() / results.len() as f64)
        .collect()
}

#[test]
fn a_meta_learned_initialisation_adapts_faster_than_a_random_one() {
    // Measure: PPO iterations of fine-tuning until the deterministic policy succeeds on at
    // least 80 % of the 5 fixed held-out targets (never seen in meta-training), budget + 1 if
    // it never does. Both initialisations are the same random theta, one of them after
    // multi-headed Reptile on the 10 training targets.
    let exec = LocalExecutor::available();
    let mut r = reptile(
        HeadSchedule::fixed(2),
        ReptileStep::Interpolate { beta: 1.0 },
        3,
        train_tasks(),
    );
    for _ in 0..8 {
        let s = r.iterate(&exec).unwrap();
        println!(
            "meta it {}: success {:?} return {:?}",
            s.iteration, s.success_rate, s.mean_return
        );
    }
    let random = inner().initial_params(7).unwrap();
    let budget = 10;
    let meta_curve = finetune_curve(r.theta(), &tasks::TEST_FIXED_TARGETS, budget, &exec);
    let random_curve = finetune_curve(&random, &tasks::TEST_FIXED_TARGETS, budget, &exec);
    let to80 = |c: &[f64]| c.iter().position(|&s| s >= 0.8).unwrap_or(budget + 1);
    println!("meta   {meta_curve:?} -> {}", to80(&meta_curve));
    println!("random {random_curve:?} -> {}", to80(&random_curve));
    assert!(
        to80(&meta_curve) <= budget,
        "the meta-learned start reaches 80 % in the budget"
    );
    assert!(to80(&meta_curve) < to80(&random_curve));
}
