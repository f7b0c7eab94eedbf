//! Second-order MAML (Finn et al. 2017) on the MAML paper's 2-D navigation (`nav2d`): the
//! meta-gradient through one and two policy-gradient inner steps equals central differences
//! of `L_out(θ - α g_in(θ))` on frozen batches (f64 reference); a job computes exactly that
//! gradient; results do not depend on the thread count; configurations are checked; and a few
//! meta-iterations give a better return after one adaptation step on held-out goals than the
//! same step from the random initialisation.

use metarl_core::task::TaskDistribution;
use metarl_core::vec_env::{ActionBatch, Actions};
use metarl_core::{Task, rng_from};
use metarl_envs::nav2d::GoalDistribution;
use metarl_meta::pg::{PgBatch, batch_seed, inner_step, maml_gradient};
use metarl_meta::{
    EnvSpec, Executor, InnerConfig, InnerLearner, Job, JobOutput, LocalExecutor, Maml, MamlConfig,
    MamlOrder, MetaLearner, MetaParams, PgInner, PpoInner,
};
use metarl_nn::gradcheck::{PolicyRef, RefActions, central_differences, max_error};

/// The second-order settings of `m`.
fn config_of(m: &Maml) -> MamlConfig {
    match m.order() {
        MamlOrder::Second(c) => c.clone(),
        MamlOrder::First(_) => panic!("a first-order MAML in the second-order tests"),
    }
}

/// nav2d with 20-step episodes (every goal is at most 8 steps away at the default speed).
fn pg(activation: &str, hidden: Vec<usize>) -> PgInner {
    let options: toml::Table = "max_episode_steps = 20".parse().unwrap();
    PgInner {
        env: EnvSpec {
            name: "nav2d".into(),
            options,
        },
        hidden,
        activation: activation.into(),
        // sigma = 0.05: the exploration noise of the same order as the 0.1 speed limit.
        init_log_std: (0.05f64).ln(),
        episodes: 10,
        lr: 0.01,
        ..PgInner::default()
    }
}

fn goals(n: usize, seed: u64) -> Vec<Task> {
    GoalDistribution::default().sample_n(&mut rng_from(seed), n)
}

fn to64(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| f64::from(v)).collect()
}

/// `L` of a frozen batch in the reference's terms.
struct Frozen {
    obs: Vec<f64>,
    actions: Vec<f64>,
    weights: Vec<f64>,
}

impl Frozen {
    fn of(b: &PgBatch) -> Self {
        let ActionBatch::Continuous(a) = &b.actions else {
            panic!("nav2d has continuous actions")
        };
        Frozen {
            obs: to64(&b.obs),
            actions: to64(a),
            weights: to64(&b.weights),
        }
    }

    fn grad(&self, r: &PolicyRef, p: &[f64]) -> Vec<f64> {
        r.gradient(
            p,
            &self.obs,
            RefActions::Continuous(&self.actions),
            &self.weights,
        )
    }

    fn value(&self, r: &PolicyRef, p: &[f64]) -> f64 {
        r.value(
            p,
            &self.obs,
            RefActions::Continuous(&self.actions),
            &self.weights,
        )
    }
}

/// Samples the batches a job with `seed` samples (each at the point it is used), then checks
/// the analytic meta-gradient on them against central differences of the f64 reference of
/// `θ ↦ L_out(θ_K(θ))` with the batches frozen.
fn check_meta_gradient(pg: &PgInner, steps: usize, seed: u64) {
    let env = pg.env.make().unwrap();
    let policy = pg.policy(env.as_ref()).unwrap();
    let mut start = pg.initial_params(21).unwrap();
    // A larger output layer than the init's gain of 0.01, so every second-order term is
    // exercised (tanh curvature, the log-std coupling), and a non-trivial log-std.
    let np = policy.net().num_params();
    let mut r = rng_from(22);
    for x in start.policy[..np].iter_mut() {
        *x += 0.3 * (metarl_core::rng::unit_f64(&mut r) as f32 - 0.5);
    }
    let task = goals(1, 5).remove(0);
    let stats = start.obs_stats.clone();
    let alpha = pg.lr as f32;
    let mut ws = policy.workspace();
    let mut theta = start.policy.clone();
    let mut inner = Vec::new();
    for k in 0..steps {
        let b = pg
            .sample(&policy, &theta, &stats, &task, batch_seed(seed, k))
            .unwrap();
        theta = inner_step(&policy, &theta, &b, alpha, &mut ws);
        inner.push(b);
    }
    let outer = pg
        .sample(&policy, &theta, &stats, &task, batch_seed(seed, steps))
        .unwrap();
    let (adapted, _, meta) = maml_gradient(&policy, &start.policy, &inner, &outer, alpha);
    assert_eq!(adapted, theta);

    // The job computes exactly this (same batches, same arithmetic).
    let job = Job {
        params: start.clone(),
        task: task.clone(),
        config: InnerConfig::Pg(pg.clone()),
        budget: steps,
        output: JobOutput::SecondOrderGradient,
        seed,
    };
    let res = job.run().unwrap();
    assert_eq!(
        res.gradient.as_ref().unwrap().policy,
        meta,
        "job = pure function"
    );
    assert_eq!(res.params.policy, adapted);
    assert_eq!(res.counts.hessian_vector_products, steps as u64);
    assert_eq!(res.counts.inner_gradient_steps, steps as u64);
    assert_eq!(res.counts.gradient_evaluations, 1);
    let rows: usize = inner.iter().map(|b| b.len()).sum::<usize>() + outer.len();
    assert_eq!(res.counts.env_steps, rows as u64);

    let reference = PolicyRef::of(&policy);
    let frozen_in: Vec<Frozen> = inner.iter().map(Frozen::of).collect();
    let frozen_out = Frozen::of(&outer);
    let a = f64::from(alpha);
    let objective = |p: &[f64]| {
        let mut t = p.to_vec();
        for b in &frozen_in {
            let g = b.grad(&reference, &t);
            for (ti, gi) in t.iter_mut().zip(&g) {
                *ti -= a * gi;
            }
        }
        frozen_out.value(&reference, &t)
    };
    let numeric = central_differences(objective, &to64(&start.policy), 1e-6);
    let (e, i) = max_error(&meta, &numeric);
    // First-order MAML's gradient (at θ_K, no Hessian terms) must be visibly different, or
    // this comparison would not test the second-order terms.
    let first_order = {
        let mut g = vec![0.0f32; adapted.len()];
        let ActionBatch::Continuous(acts) = &outer.actions else {
            unreachable!()
        };
        policy.weighted_log_prob(
            &adapted,
            &outer.obs,
            Actions::Continuous(acts),
            &outer.weights,
            &mut ws,
            &mut g,
        );
        g
    };
    let (e_fo, _) = max_error(&first_order, &numeric);
    println!(
        "{} {steps} step(s): meta-gradient error {e:.2e} (first-order gradient: {e_fo:.2e}), \
         {} parameters, {} + {} rows",
        pg.activation,
        meta.len(),
        rows - outer.len(),
        outer.len()
    );
    assert!(
        e <= 2e-3,
        "meta-gradient off at {i} ({e:e}): analytic {}, numeric {}",
        meta[i],
        numeric[i]
    );
    assert!(
        e_fo > 20.0 * e.max(1e-4),
        "the second-order terms are too small to be tested ({e_fo:e})"
    );
}

#[test]
fn meta_gradient_matches_finite_differences_through_one_and_two_steps() {
    // Tolerance: the f64 central differences are exact to ~1e-8 (step 1e-6); the f32
    // meta-gradient accumulates the rounding of K + 1 gradients and K Hessian-vector
    // products over ~200 rows (relative 1e-5 to 1e-4, printed). 2e-3 is 20x above that, and
    // dropping the second-order terms gives errors above 0.1 (asserted).
    for act in ["tanh", "relu"] {
        let pg = pg(act, vec![16, 16]);
        check_meta_gradient(&pg, 1, 40);
        check_meta_gradient(&pg, 2, 41);
    }
}

fn maml(threads_seed: u64, tasks: Vec<Task>) -> Maml {
    let pg = pg("tanh", vec![32, 32]);
    let theta = pg.initial_params(7).unwrap();
    let cfg = MamlConfig {
        pg,
        inner_steps: 1,
        task_batch: 10,
        meta_lr: 1e-2,
        seed: threads_seed,
    };
    Maml::second_order(cfg, tasks, theta).unwrap()
}

#[test]
fn thread_count_does_not_change_results_and_jobs_survive_json() {
    let run = |threads: usize| {
        let exec = LocalExecutor::new(threads).unwrap();
        let mut m = maml(3, goals(6, 1));
        let mut cfg = config_of(&m);
        cfg.inner_steps = 2;
        let mut m2 = Maml::second_order(cfg, goals(6, 1), m.theta().clone()).unwrap();
        for _ in 0..2 {
            m.iterate(&exec).unwrap();
            m2.iterate(&exec).unwrap();
        }
        (
            m.theta().clone(),
            m.counts(),
            m2.theta().clone(),
            m2.counts(),
        )
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.0, b.0, "1 inner step: theta bit for bit");
    assert_eq!(a.2, b.2, "2 inner steps: theta bit for bit");
    assert_eq!((a.1, a.3), (b.1, b.3));
    let start = pg("tanh", vec![32, 32]).initial_params(7).unwrap();
    assert!(a.0.policy != start.policy, "theta moved");
    assert_eq!(a.0.value, start.value, "the value vector is carried along");
    // 2 iterations x 6 tasks (the batch of 10 is with replacement beyond 6) = 12 jobs; each:
    // K inner batches + 1 outer batch of 10 episodes of 20 steps (nobody reaches the goal
    // disc of radius 0.01 from a random start).
    let c = a.1;
    assert_eq!((c.jobs, c.outer_steps), (20, 2));
    assert_eq!(c.hessian_vector_products, 20);
    assert_eq!(c.inner_gradient_steps, 20);
    assert_eq!(c.gradient_evaluations, 20);
    assert!(c.env_steps <= 20 * 2 * 10 * 20 && c.env_steps > 20 * 2 * 10 * 10);
    assert_eq!(a.3.hessian_vector_products, 40);

    let small = pg("relu", vec![8]);
    let job = Job {
        params: small.initial_params(2).unwrap(),
        task: goals(1, 9).remove(0),
        config: InnerConfig::Pg(small),
        budget: 2,
        output: JobOutput::SecondOrderGradient,
        seed: 5,
    };
    let text = serde_json::to_string(&job).unwrap();
    assert!(text.contains("\"learner\":\"pg\"") && text.contains("second-order-gradient"));
    let shipped: Job = serde_json::from_str(&text).unwrap();
    assert_eq!(shipped, job);
    let (r1, r2) = (job.run().unwrap(), shipped.run().unwrap());
    assert_eq!(
        serde_json::to_vec(&r1).unwrap(),
        serde_json::to_vec(&r2).unwrap()
    );
}

#[test]
fn configurations_are_checked_before_work() {
    let tasks = goals(3, 1);
    let good = config_of(&maml(1, tasks.clone()));
    let theta = good.pg.initial_params(1).unwrap();
    let err = |cfg: MamlConfig, theta: &MetaParams| {
        Maml::second_order(cfg, tasks.clone(), theta.clone())
            .err()
            .expect("must be refused")
            .to_string()
    };
    let mut c = good.clone();
    c.pg.lr = 0.0;
    assert!(err(c, &theta).contains("pg.lr"), "alpha must be > 0");
    let mut c = good.clone();
    c.pg.lr = f64::NAN;
    assert!(err(c, &theta).contains("pg.lr"));
    let mut c = good.clone();
    c.inner_steps = 0;
    assert!(err(c, &theta).contains("maml.inner_steps"));
    let mut c = good.clone();
    c.task_batch = 0;
    assert!(err(c, &theta).contains("maml.task_batch"));
    let mut c = good.clone();
    c.meta_lr = -1.0;
    assert!(err(c, &theta).contains("maml.meta_lr"));
    let mut c = good.clone();
    c.pg.episodes = 0;
    assert!(err(c, &theta).contains("pg.episodes"));
    let mut c = good.clone();
    c.pg.gamma = 1.5;
    assert!(err(c, &theta).contains("pg.gamma"));
    let mut c = good.clone();
    c.pg.activation = "gelu".into();
    assert!(err(c, &theta).contains("activation"));
    let small = pg("tanh", vec![4]).initial_params(1).unwrap();
    assert!(err(good.clone(), &small).contains("policy parameters"));
    assert!(Maml::second_order(good, vec![], theta.clone()).is_err());

    // PPO is not differentiated through: a second-order job with it is refused.
    let ppo = PpoInner {
        env: EnvSpec::named("nav2d"),
        ppo: Default::default(),
        num_envs: 1,
    };
    let job = Job {
        params: ppo.initial_params(1).unwrap(),
        task: tasks[0].clone(),
        config: InnerConfig::Ppo(ppo),
        budget: 1,
        output: JobOutput::SecondOrderGradient,
        seed: 1,
    };
    let e = job.run().unwrap_err().to_string();
    assert!(e.contains("pg inner learner"), "{e}");
}

/// Finn et al.'s measure on held-out goals: the mean return of the stochastic policy's
/// episodes before (the inner batch at theta) and after one inner policy-gradient step (the
/// batch at the adapted parameters), averaged over `goals` and `seeds` adaptation seeds each.
fn one_step_returns(
    pg: &PgInner,
    theta: &MetaParams,
    goals: &[Task],
    seeds: u64,
    exec: &dyn Executor,
) -> (f64, f64) {
    let jobs: Vec<Job> = goals
        .iter()
        .enumerate()
        .flat_map(|(i, g)| {
            (0..seeds).map(move |s| Job {
                params: theta.clone(),
                task: g.clone(),
                config: InnerConfig::Pg(pg.clone()),
                budget: 1,
                output: JobOutput::GradientAfter,
                seed: 7000 + 10 * i as u64 + s,
            })
        })
        .collect();
    let res = exec.run(&jobs).unwrap();
    let n = res.len() as f64;
    let ret = |s: &metarl_meta::IterationStats| s.mean_return.unwrap();
    (
        res.iter().map(|r| ret(&r.iterations[0])).sum::<f64>() / n,
        res.iter()
            .map(|r| ret(r.after.as_ref().unwrap()))
            .sum::<f64>()
            / n,
    )
}

#[test]
fn meta_training_improves_the_return_after_one_adaptation_step() {
    // Measure (Finn et al.'s): mean return of the stochastic policy on 10 held-out goals (4
    // adaptation seeds each) after one inner step of alpha = 0.01 from theta, for the random
    // initialisation and for theta after 40 iterations of second-order MAML (10 tasks of 10
    // episodes per iteration) on 40 training goals. Measured (seed 11): random -7.37 before,
    // -7.37 after; MAML -6.40 before, -3.30 after. Other run seeds (12, 13) gave MAML -5.10
    // and -4.44 after one step; the margin asserted below (1.0) is under half the smallest.
    let exec = LocalExecutor::available();
    let mut m = maml(11, goals(40, 100));
    let pg = config_of(&m).pg;
    let start = m.theta().clone();
    let held_out = goals(10, 200);
    let (pre0, post0) = one_step_returns(&pg, &start, &held_out, 4, &exec);
    for _ in 0..40 {
        let s = m.iterate(&exec).unwrap();
        println!(
            "it {:2}: pre-adaptation {:.3} post-adaptation {:.3} step {:.3}",
            s.iteration,
            s.mean_return.unwrap_or(f64::NAN),
            s.adapted_return.unwrap_or(f64::NAN),
            s.theta_step
        );
    }
    let (pre1, post1) = one_step_returns(&pg, m.theta(), &held_out, 4, &exec);
    // Not asserted, for the record: the random initialisation with a smaller step, which
    // suits it better.
    let mut half = pg.clone();
    half.lr /= 2.0;
    let (_, post_half) = one_step_returns(&half, &start, &held_out, 4, &exec);
    println!("random init: before {pre0:.3} after one step {post0:.3} (alpha/2: {post_half:.3})");
    println!("maml init:   before {pre1:.3} after one step {post1:.3}");
    println!("counts {:?}", m.counts());
    assert!(
        post1 > post0 + 1.0,
        "after one step: MAML {post1} vs random {post0}"
    );
    assert!(
        post1 > pre1 + 0.5,
        "adapting the meta-learned theta helps: {pre1} -> {post1}"
    );
    let c = m.counts();
    assert_eq!(
        (c.outer_steps, c.jobs, c.hessian_vector_products),
        (40, 400, 400)
    );
}
