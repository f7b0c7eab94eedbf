//! Running the study: pre-training each meta-learner, fine-tuning every initialisation, and
//! the files of the run folder.

use super::config::task_list;
use super::config::{GraspConfig, Method};
use super::fairness::{Fairness, MethodPlan, check_finetune_work, check_plan};
use super::report::{GraspSummary, IterationsRow, MethodSummary, TimeRow, claims, mean, report};
use crate::studies::finetune::{self, Aggregate, SUCCESS_THRESHOLD};
use metarl_core::Result;
use metarl_core::validate::Validate;
use metarl_envs::reach::kinematics::Vec3;
use metarl_meta::{
    Counts, Executor, InnerLearner, Job, JobResult, LocalExecutor, MetaIterationStats, MetaParams,
};
use metarl_records::run::{RunDir, RunOptions};
use std::fmt::Write as _;
use std::time::Instant;

/// One meta-training run.
#[derive(Clone, Debug)]
pub struct Pretrained {
    /// The method.
    pub method: Method,
    /// Study seed.
    pub seed: u64,
    /// Fingerprint of theta when the learner was built (before any iteration).
    pub start_fingerprint: u64,
    /// The learned initialisation.
    pub theta: MetaParams,
    /// Work done.
    pub counts: Counts,
    /// Per-iteration figures.
    pub iterations: Vec<MetaIterationStats>,
    /// Wall-clock seconds of the meta-training loop.
    pub wall_seconds: f64,
}

/// Meta-trains `method` from the random initialisation of `seed` (the study's pre-training of
/// one method and seed, also what `metarl bench meta` times). `progress` is called after
/// every meta-iteration with the iterations done.
pub fn pretrain(
    config: &GraspConfig,
    method: Method,
    seed: u64,
    exec: &dyn Executor,
    progress: &mut dyn FnMut(u64),
) -> Result<Pretrained> {
    let tasks = task_list(&config.train_targets()?);
    let theta = config.finetune_inner().initial_params(seed)?;
    let mut learner = config.learner(method, seed, tasks, theta)?;
    let start_fingerprint = learner.theta().fingerprint();
    let started = Instant::now();
    let mut iterations = Vec::with_capacity(config.pretrain.iterations as usize);
    for i in 0..config.pretrain.iterations {
        iterations.push(learner.iterate(exec)?);
        progress(i + 1);
    }
    Ok(Pretrained {
        method,
        seed,
        start_fingerprint,
        theta: learner.theta().clone(),
        counts: learner.counts(),
        iterations,
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}

/// Runs the study into a new run folder: pre-training, the fine-tuning plan checked for
/// fairness, fine-tuning, then the summary and the run folder's files.
pub fn run(config: &GraspConfig, opts: &RunOptions) -> Result<GraspSummary> {
    config.validate()?;
    let train = config.train_targets()?;
    let test = config.test_targets()?;
    let executor = LocalExecutor::new(opts.threads)?;
    let run = RunDir::create(&opts.runs_root, "grasp-reach", opts.out.as_deref())?;
    run.write_config(config)?;
    let started = Instant::now();
    let ft_inner = config.finetune_inner();
    let randoms = config
        .seeds
        .iter()
        .map(|&s| ft_inner.initial_params(s))
        .collect::<Result<Vec<_>>>()?;
    let say = |msg: String| {
        if !opts.quiet {
            eprintln!("{msg}");
        }
    };
    say(format!(
        "grasp-reach ({}): pre-training {} on {} train targets, {} iterations x {} seeds, on {} threads",
        config.preset,
        Method::META.map(Method::name).join(", "),
        train.len(),
        config.pretrain.iterations,
        config.seeds.len(),
        executor.threads()
    ));
    let pre = pretrain_all(config, &executor, opts.quiet, &say)?;
    let pretrain_seconds = started.elapsed().as_secs_f64();

    let plans = finetune_plans(config, &pre, &randoms, &train, &test);
    let mut rules = check_plan(&plans, &randoms, &test, &train, &ft_inner)?;
    let ft = finetune_all(config, &executor, &plans, test.len(), opts.quiet, &say)?;
    rules.push(check_finetune_work(&ft.counts)?);

    let methods = method_summaries(&pre, &ft, &plans, test.len());
    let fairness = Fairness {
        rules,
        initial_fingerprints: randoms
            .iter()
            .map(|r| format!("{:016x}", r.fingerprint()))
            .collect(),
    };
    let seconds = Seconds {
        pretrain: pretrain_seconds,
        finetune: ft.seconds,
        wall: started.elapsed().as_secs_f64(),
    };
    let targets = (train.len(), test.len());
    let summary = summarize(config, targets, methods, fairness, seconds, &executor, &run);
    let by_method = ft.by_method();
    write_files(&run, config, &test, &pre, &by_method, &ft.aggs, &summary)?;
    Ok(summary)
}

/// Every fine-tuning run's result, with each method's work and aggregated curve (methods in
/// the order of [`Method::ALL`]) and the wall seconds it all took.
struct FineTuned {
    results: Vec<JobResult>,
    /// Results of one method: a run per seed and test target.
    per_method: usize,
    counts: Vec<(Method, Counts)>,
    aggs: Vec<Aggregate>,
    seconds: f64,
}

impl FineTuned {
    /// The results, method by method.
    fn by_method(&self) -> Vec<&[JobResult]> {
        self.results.chunks(self.per_method).collect()
    }
}

/// Runs every method's fine-tuning plan (all methods' jobs in one batch over the executor's
/// threads) on `test_targets` targets.
fn finetune_all(
    config: &GraspConfig,
    executor: &LocalExecutor,
    plans: &[MethodPlan],
    test_targets: usize,
    quiet: bool,
    say: &dyn Fn(String),
) -> Result<FineTuned> {
    let seeds = config.seeds.len();
    say(format!(
        "fine-tuning {} methods x {} targets x {} seeds, {} PPO iterations of {} samples",
        plans.len(),
        test_targets,
        seeds,
        config.finetune.iterations,
        config.finetune_inner().samples_per_iteration()
    ));
    let started = Instant::now();
    let all_jobs: Vec<Job> = plans.iter().flat_map(|p| p.jobs.clone()).collect();
    let results =
        crate::studies::run_jobs(executor, executor.threads(), &all_jobs, "fine-tunes", quiet)?;
    let seconds = started.elapsed().as_secs_f64();
    let per_method = seeds * test_targets;
    let by_method: Vec<&[JobResult]> = results.chunks(per_method).collect();
    let counts: Vec<(Method, Counts)> = Method::ALL
        .iter()
        .zip(&by_method)
        .map(|(m, r)| (*m, finetune::total_counts(r)))
        .collect();
    let aggs: Vec<Aggregate> = by_method
        .iter()
        .map(|r| finetune::aggregate(&finetune::curves(r, seeds, test_targets)))
        .collect();
    Ok(FineTuned {
        results,
        per_method,
        counts,
        aggs,
        seconds,
    })
}

/// Wall-clock seconds of the study's stages and of all of it.
struct Seconds {
    pretrain: f64,
    finetune: f64,
    wall: f64,
}

/// `summary.json` of the study, with the report's claims judged from it; `targets` are the
/// numbers of training and test targets.
fn summarize(
    config: &GraspConfig,
    targets: (usize, usize),
    methods: Vec<MethodSummary>,
    fairness: Fairness,
    seconds: Seconds,
    executor: &LocalExecutor,
    run: &RunDir,
) -> GraspSummary {
    let (train, test) = targets;
    let mut summary = GraspSummary {
        study: "grasp-reach".into(),
        preset: config.preset.clone(),
        seeds: config.seeds.clone(),
        train_targets: train,
        test_targets: test,
        pretrain_iterations: config.pretrain.iterations,
        finetune_iterations: config.finetune.iterations,
        samples_per_iteration: config.finetune_inner().samples_per_iteration(),
        threshold: SUCCESS_THRESHOLD,
        mh_heads: config.pretrain.mh_reptile.heads,
        success_measure: format!(
            "deterministic policy evaluated before fine-tuning and after every PPO iteration, \
             {} episode(s) per point; curve = mean over {} targets and {} seeds, band = min-max \
             over seeds",
            config.finetune.eval_episodes,
            test,
            config.seeds.len()
        ),
        pretrain_time_table: time_table(&methods),
        iterations_to_80_table: iterations_table(&methods),
        methods,
        claims: Vec::new(),
        fairness,
        pretrain_seconds: seconds.pretrain,
        finetune_seconds: seconds.finetune,
        wall_seconds: seconds.wall,
        threads: executor.threads(),
        run_dir: run.path.clone(),
    };
    summary.claims = claims(&summary);
    summary
}

/// Pre-trains every meta-learner for every seed, method by method, so each method's wall time
/// is its own.
fn pretrain_all(
    config: &GraspConfig,
    executor: &LocalExecutor,
    quiet: bool,
    say: &dyn Fn(String),
) -> Result<Vec<Vec<Pretrained>>> {
    let seeds = &config.seeds;
    let mut pre: Vec<Vec<Pretrained>> = Vec::new();
    let pre_total = (Method::META.len() * seeds.len()) as u64 * config.pretrain.iterations;
    let bar = metarl_records::progress::bar(pre_total, "meta-iters", quiet);
    for m in Method::META {
        let mut per_seed = Vec::new();
        for &seed in seeds {
            let p = pretrain(config, m, seed, executor, &mut |_| bar.inc(1))?;
            bar.suspend(|| {
                say(format!(
                    "  {:<10} seed {:<6} {:>6.1} s, {} env steps",
                    m.name(),
                    seed,
                    p.wall_seconds,
                    p.counts.env_steps
                ))
            });
            per_seed.push(p);
        }
        pre.push(per_seed);
    }
    bar.finish_and_clear();
    Ok(pre)
}

/// The fine-tuning plan of every method (the meta-learners' initialisations, then the random
/// one), for [`check_plan`] to check before it runs.
fn finetune_plans(
    config: &GraspConfig,
    pre: &[Vec<Pretrained>],
    randoms: &[MetaParams],
    train: &[Vec3],
    test: &[Vec3],
) -> Vec<MethodPlan> {
    let ft_inner = config.finetune_inner();
    Method::ALL
        .into_iter()
        .map(|m| {
            let (thetas, starts, meta_tasks, meta_inner): (Vec<&MetaParams>, Vec<u64>, _, _) =
                match Method::META.iter().position(|x| *x == m) {
                    Some(i) => (
                        pre[i].iter().map(|p| &p.theta).collect(),
                        pre[i].iter().map(|p| p.start_fingerprint).collect(),
                        Some(task_list(train)),
                        Some(config.meta_inner()),
                    ),
                    None => (
                        randoms.iter().collect(),
                        randoms.iter().map(MetaParams::fingerprint).collect(),
                        None,
                        None,
                    ),
                };
            MethodPlan {
                method: m,
                start_fingerprints: starts,
                meta_tasks,
                meta_inner,
                jobs: finetune::jobs(
                    &ft_inner,
                    &thetas,
                    &config.seeds,
                    test,
                    config.finetune.iterations,
                    config.finetune.eval_episodes,
                ),
            }
        })
        .collect()
}

/// Every method's record in `summary.json`, in table order (the random initialisation has
/// no pre-training).
fn method_summaries(
    pre: &[Vec<Pretrained>],
    ft: &FineTuned,
    plans: &[MethodPlan],
    test_targets: usize,
) -> Vec<MethodSummary> {
    Method::ALL
        .iter()
        .enumerate()
        .map(|(i, &m)| {
            let p = pre.get(i).filter(|_| m != Method::Random);
            method_summary(m, p, ft.counts[i].1, &ft.aggs[i], &plans[i], test_targets)
        })
        .collect()
}

/// One method's record in `summary.json`: its pre-training (`pre`, none for the random
/// initialisation) and fine-tuning work and curve.
fn method_summary(
    m: Method,
    pre: Option<&Vec<Pretrained>>,
    fc: Counts,
    a: &Aggregate,
    plan: &MethodPlan,
    test_targets: usize,
) -> MethodSummary {
    let mut pc = Counts::default();
    let mut pc_seed = Vec::new();
    let mut secs = Vec::new();
    for x in pre.into_iter().flatten() {
        pc.add(&x.counts);
        pc_seed.push(x.counts);
        secs.push(x.wall_seconds);
    }
    MethodSummary {
        method: m.name().into(),
        label: m.label().into(),
        pretrain_seconds_per_seed: secs,
        pretrain_counts: pc,
        pretrain_counts_per_seed: pc_seed,
        finetune_counts: fc,
        total_env_steps: pc.env_steps + fc.env_steps,
        total_gradient_steps: pc.inner_gradient_steps + pc.outer_steps + fc.inner_gradient_steps,
        success_at_0: a.at(0),
        success_at_1: a.at(1),
        iterations_to_80: a.iterations_to_80(),
        iterations_to_80_per_seed: a.iterations_to_80_per_seed(),
        final_success: a.mean.last().copied().unwrap_or(f64::NAN),
        final_success_seed_range: a.final_seed_range(),
        theta_fingerprints: plan
            .jobs
            .chunks(test_targets)
            .map(|c| format!("{:016x}", c[0].params.fingerprint()))
            .collect(),
        report: m.report(),
    }
}

/// The report's Table 2 beside ours: pre-training seconds per seed of each meta-learner.
fn time_table(methods: &[MethodSummary]) -> Vec<TimeRow> {
    methods
        .iter()
        .zip(Method::ALL)
        .filter_map(|(s, m)| {
            let minutes = m.report().pretrain_minutes?;
            let secs = mean(&s.pretrain_seconds_per_seed);
            Some(TimeRow {
                method: s.method.clone(),
                seconds: secs,
                report_minutes: minutes,
                times_faster: minutes * 60.0 / secs,
            })
        })
        .collect()
}

/// Iterations to 80 % success and success at iteration 1, ours beside the report's.
fn iterations_table(methods: &[MethodSummary]) -> Vec<IterationsRow> {
    methods
        .iter()
        .map(|s| IterationsRow {
            method: s.method.clone(),
            iterations_to_80: s.iterations_to_80,
            per_seed: s.iterations_to_80_per_seed.clone(),
            report: s.report.iterations_to_80,
            success_at_1: s.success_at_1,
            report_success_at_1: s.report.success_at_1,
        })
        .collect()
}

/// `pretrain.csv`, `metrics.csv`, `curve.csv`, the TensorBoard runs, the figure,
/// `summary.json` and `report.md`.
fn write_files(
    run: &RunDir,
    config: &GraspConfig,
    test: &[Vec3],
    pre: &[Vec<Pretrained>],
    by_method: &[&[JobResult]],
    aggs: &[Aggregate],
    summary: &GraspSummary,
) -> Result<()> {
    let seeds = &config.seeds;
    write_pretrain_csv(run, pre)?;
    let mut metrics = format!("method,{}\n", finetune::METRICS_HEADER);
    let mut curve = format!("method,{}\n", finetune::curve_header(seeds));
    for (m, (r, a)) in Method::ALL.iter().zip(by_method.iter().zip(aggs)) {
        let prefix = format!("{},", m.name());
        finetune::metrics_rows(&mut metrics, &prefix, seeds, test, r);
        finetune::curve_rows(&mut curve, &prefix, a);
    }
    finetune::write_text(run, "metrics.csv", &metrics)?;
    finetune::write_text(run, "curve.csv", &curve)?;
    write_boards(run, seeds, aggs, pre)?;
    // Drawn from the curve.csv just written, exactly as `metarl plot` redraws it.
    let chart = super::chart(&run.path, crate::figures::XAxis::Iterations)?;
    crate::figures::save(&[chart], None, &run.path.join(super::FIGURE))?;
    run.write_summary(summary)?;
    finetune::write_text(run, "report.md", &report(config, summary))
}

/// `tb/<method>-seed<seed>`: the fine-tuning curve and, for a meta-learner, its pre-training
/// (`pretrain/train_success`, `pretrain/train_return`, `pretrain/theta_step` per
/// meta-iteration).
fn write_boards(
    run: &RunDir,
    seeds: &[u64],
    aggs: &[Aggregate],
    pre: &[Vec<Pretrained>],
) -> Result<()> {
    for (m, agg) in Method::ALL.iter().zip(aggs) {
        for (&seed, success) in seeds.iter().zip(&agg.per_seed) {
            let mut w = finetune::seed_board(run, m.name(), seed, success)?;
            let mine = pre
                .iter()
                .flatten()
                .filter(|p| p.method == *m && p.seed == seed);
            for it in mine.flat_map(|p| &p.iterations) {
                let step = it.iteration as i64;
                if let Some(v) = it.success_rate {
                    w.add_scalar("pretrain/train_success", step, v as f32)?;
                }
                if let Some(v) = it.mean_return {
                    w.add_scalar("pretrain/train_return", step, v as f32)?;
                }
                w.add_scalar("pretrain/theta_step", step, it.theta_step as f32)?;
            }
            w.flush()?;
        }
    }
    Ok(())
}

fn write_pretrain_csv(run: &RunDir, pre: &[Vec<Pretrained>]) -> Result<()> {
    let mut s = String::from(
        "method,seed,iteration,tasks,train_success,train_return,theta_step,env_steps,inner_gradient_steps\n",
    );
    let opt = metarl_records::metrics::csv_opt;
    for p in pre.iter().flatten() {
        for it in &p.iterations {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{}",
                p.method.name(),
                p.seed,
                it.iteration,
                it.tasks,
                opt(it.success_rate),
                opt(it.mean_return),
                it.theta_step,
                it.counts.env_steps,
                it.counts.inner_gradient_steps
            );
        }
    }
    finetune::write_text(run, "pretrain.csv", &s)
}
