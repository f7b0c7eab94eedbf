//! VecEnv throughput, 1 thread against 2.
//!
//! The workload is `pendulum` with 400 integration substeps per step (about 16 us of work per
//! env step on the reference VM, between a MuJoCo HalfCheetah step and an Ant step), so the
//! benchmark measures how well stepping spreads over threads rather than the fixed cost of a
//! hand-off (several microseconds per batch step on a 2-vCPU VM). The plain one-substep
//! pendulum (well under 0.1 us per step) is measured too, to show where threading stops
//! paying. Actions are drawn up front and cycled, so the timed loop is stepping only.
//!
//! `vec_env/ceiling` is the machine's own limit for the same work: 1 or 2 plain threads step
//! their share of the 16 heavy pendulums for a whole timing batch with no synchronisation at
//! all. A VecEnv's 2-thread speed-up can only be judged against that figure (on a VM the two
//! vCPUs may share a physical core or be preempted).
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use metarl_core::rng::{rng_from, unit_f64};
use metarl_core::vec_env::{Actions, VecEnv};
use metarl_core::{ActionRef, Env};
use metarl_envs::pendulum::{Pendulum, PendulumConfig};
use std::hint::black_box;
use std::time::{Duration, Instant};

const ENVS: usize = 16;

fn bench_pendulum(c: &mut Criterion, substeps: usize) {
    let mut group = c.benchmark_group(format!("vec_env/pendulum_substeps{substeps}"));
    group.throughput(Throughput::Elements(ENVS as u64));
    let mut rng = rng_from(7);
    let actions: Vec<Vec<f32>> = (0..64)
        .map(|_| {
            (0..ENVS)
                .map(|_| (unit_f64(&mut rng) * 4.0 - 2.0) as f32)
                .collect()
        })
        .collect();
    for threads in [1, 2] {
        let cfg = PendulumConfig {
            substeps,
            ..PendulumConfig::default()
        };
        let mut v = VecEnv::from_fn(ENVS, threads, |_| Pendulum::new(cfg.clone()))
            .expect("benchmark VecEnv");
        v.reset(0).expect("reset");
        let mut k = 0;
        group.bench_with_input(
            BenchmarkId::new(format!("envs{ENVS}"), format!("threads{threads}")),
            &threads,
            |b, _| {
                b.iter(|| {
                    k = (k + 1) % actions.len();
                    v.step(Actions::Continuous(&actions[k])).expect("step");
                    black_box(v.obs()[0])
                })
            },
        );
    }
    group.finish();
}

/// Steps of 16 heavy pendulums split over `threads` unsynchronised threads: the ceiling.
fn bench_ceiling(c: &mut Criterion) {
    let mut group = c.benchmark_group("vec_env/ceiling");
    group.throughput(Throughput::Elements(ENVS as u64));
    let cfg = PendulumConfig {
        substeps: 400,
        ..PendulumConfig::default()
    };
    for threads in [1usize, 2] {
        group.bench_with_input(
            BenchmarkId::new(format!("envs{ENVS}"), format!("threads{threads}")),
            &threads,
            |b, &threads| {
                b.iter_custom(|iters| {
                    let share = ENVS / threads;
                    let mut envs: Vec<Vec<Pendulum>> = (0..threads)
                        .map(|_| {
                            (0..share)
                                .map(|i| {
                                    let mut e = Pendulum::new(cfg.clone()).expect("pendulum");
                                    e.reset_owned(Some(i as u64)).expect("reset");
                                    e
                                })
                                .collect()
                        })
                        .collect();
                    let t0 = Instant::now();
                    std::thread::scope(|s| {
                        for mine in envs.iter_mut() {
                            s.spawn(move || {
                                let mut obs = [0.0f32; 3];
                                for k in 0..iters {
                                    let a = [((k % 7) as f32 - 3.0) * 0.5];
                                    for e in mine.iter_mut() {
                                        let info = e
                                            .step(ActionRef::Continuous(&a), &mut obs)
                                            .expect("step");
                                        if info.done() {
                                            e.reset(Some(k), &mut obs).expect("reset");
                                        }
                                    }
                                }
                                black_box(obs[0]);
                            });
                        }
                    });
                    t0.elapsed()
                })
            },
        );
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_ceiling(c);
    bench_pendulum(c, 400);
    bench_pendulum(c, 1);
}

criterion_group! {
    name = vec_env;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    targets = benches
}
criterion_main!(vec_env);
