//! MuJoCo locomotion throughput: single-thread env steps/s of `half-cheetah` and `ant`
//! (compare Gymnasium v5: ~15-16k and ~3.8k env steps/s on this kind of machine), a 2-thread
//! VecEnv against 1 thread, and the cost of creating a leg-scaled variant (parse + edit +
//! compile, plus the lift's extra compiles). Actions are drawn up front and cycled; episodes
//! that end are reset inside the timed loop, as a learner would see them.
//!
//! `mujoco/ceiling_*` is the machine's own limit for MuJoCo work, the counterpart of
//! `vec_env/ceiling` (pendulum) for these bodies: the same 8 copies split over 1 or 2 plain
//! threads that step their share for a whole timing batch with no synchronisation at all. A
//! VecEnv's 2-thread speed-up on a body can only be judged against that body's ceiling: on a VM
//! the two vCPUs may share a physical core, and MuJoCo's dense floating-point code may suffer
//! more from a busy sibling than the pendulum's short dependency chains.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use metarl_core::rng::{rng_from, unit_f64};
use metarl_core::vec_env::{Actions, VecEnv};
use metarl_core::{ActionRef, Env, Task};
use metarl_envs::mujoco::{Locomotion, LocomotionConfig};
use std::hint::black_box;
use std::time::{Duration, Instant};

fn actions(n: usize, len: usize) -> Vec<Vec<f32>> {
    let mut rng = rng_from(7);
    (0..n)
        .map(|_| {
            (0..len)
                .map(|_| (2.0 * unit_f64(&mut rng) - 1.0) as f32)
                .collect()
        })
        .collect()
}

fn single(c: &mut Criterion) {
    let mut group = c.benchmark_group("mujoco/single_thread");
    group.throughput(Throughput::Elements(1));
    for name in ["half-cheetah", "ant"] {
        let mut env = Locomotion::by_name(name, LocomotionConfig::default()).expect("env");
        let acts = actions(64, env.action_space().flat_dim());
        let mut obs = vec![0.0; env.observation_space().flat_dim()];
        env.reset(Some(0), &mut obs).expect("reset");
        let mut k = 0;
        group.bench_function(BenchmarkId::new("env_step", name), |b| {
            b.iter(|| {
                k = (k + 1) % acts.len();
                let info = env
                    .step(ActionRef::Continuous(&acts[k]), &mut obs)
                    .expect("step");
                if info.done() {
                    env.reset(None, &mut obs).expect("reset");
                }
                black_box(info.reward)
            })
        });
    }
    group.finish();
}

/// One bare `mj_step` on the embedded models: the floor under an env step (x frame skip).
fn raw_mj_step(c: &mut Criterion) {
    use mujoco_rs::prelude::{MjData, MjModel};
    let mut group = c.benchmark_group("mujoco/raw");
    for name in ["half-cheetah", "ant"] {
        let env = Locomotion::by_name(name, LocomotionConfig::default()).expect("env");
        let model = MjModel::from_xml_string(env.kind().body.xml()).expect("model");
        let mut data = MjData::new(&model);
        let acts = actions(64, env.action_space().flat_dim());
        let mut k = 0;
        group.bench_function(BenchmarkId::new("mj_step", name), |b| {
            b.iter(|| {
                k = (k + 1) % acts.len();
                for (c, &a) in data.ctrl_mut().iter_mut().zip(&acts[k]) {
                    *c = f64::from(a);
                }
                data.step();
                black_box(data.qpos()[0])
            })
        });
    }
    group.finish();
}

fn vec_env(c: &mut Criterion) {
    const ENVS: usize = 8;
    for name in ["half-cheetah", "ant"] {
        let mut group = c.benchmark_group(format!("mujoco/vec_env_{name}"));
        group.throughput(Throughput::Elements(ENVS as u64));
        for threads in [1, 2] {
            let mut v = VecEnv::from_fn(ENVS, threads, |_| {
                Locomotion::by_name(name, LocomotionConfig::default())
            })
            .expect("VecEnv");
            let acts = actions(64, ENVS * v.act_dim());
            v.reset(0).expect("reset");
            let mut k = 0;
            group.bench_function(BenchmarkId::new(format!("envs{ENVS}"), threads), |b| {
                b.iter(|| {
                    k = (k + 1) % acts.len();
                    v.step(Actions::Continuous(&acts[k])).expect("step");
                    black_box(v.rewards()[0])
                })
            });
        }
        group.finish();
    }
}

/// 8 copies split over `threads` unsynchronised threads, each with its own actions: the
/// ceiling for a 2-thread VecEnv on the same body. The copies persist across timing batches
/// (building them costs a compile each), so episodes run on as in `vec_env`.
fn ceiling(c: &mut Criterion) {
    const ENVS: usize = 8;
    for name in ["half-cheetah", "ant"] {
        let mut group = c.benchmark_group(format!("mujoco/ceiling_{name}"));
        group.throughput(Throughput::Elements(ENVS as u64));
        for threads in [1usize, 2] {
            let share = ENVS / threads;
            let mut parts: Vec<Vec<(Locomotion, Vec<f32>)>> = (0..threads)
                .map(|t| {
                    (0..share)
                        .map(|j| {
                            let mut e = Locomotion::by_name(name, LocomotionConfig::default())
                                .expect("env");
                            let obs = e.reset_owned(Some((t * share + j) as u64)).expect("reset");
                            (e, obs)
                        })
                        .collect()
                })
                .collect();
            let act_dim = parts[0][0].0.action_space().flat_dim();
            let acts = actions(64, ENVS * act_dim);
            group.bench_function(BenchmarkId::new(format!("envs{ENVS}"), threads), |b| {
                b.iter_custom(|iters| {
                    let t0 = Instant::now();
                    std::thread::scope(|s| {
                        for (t, mine) in parts.iter_mut().enumerate() {
                            let acts = &acts;
                            s.spawn(move || {
                                for k in 0..iters as usize {
                                    let row = &acts[k % acts.len()];
                                    for (j, (e, obs)) in mine.iter_mut().enumerate() {
                                        let i = t * share + j;
                                        let a = &row[i * act_dim..(i + 1) * act_dim];
                                        let info =
                                            e.step(ActionRef::Continuous(a), obs).expect("step");
                                        if info.done() {
                                            e.reset(None, obs).expect("reset");
                                        }
                                    }
                                }
                                black_box(mine[0].1[0]);
                            });
                        }
                    });
                    t0.elapsed()
                })
            });
        }
        group.finish();
    }
}

fn variant_creation(c: &mut Criterion) {
    let mut group = c.benchmark_group("mujoco/variant");
    for name in ["half-cheetah", "ant"] {
        let mut env = Locomotion::by_name(name, LocomotionConfig::default()).expect("env");
        // Alternate two scales so every iteration really rebuilds (a same-scale task is free).
        let tasks = [
            Task::LegScale { scales: vec![1.5] },
            Task::LegScale { scales: vec![0.7] },
        ];
        let mut k = 0;
        group.bench_function(BenchmarkId::new("set_task_leg_scale", name), |b| {
            b.iter(|| {
                k ^= 1;
                env.set_task(&tasks[k]).expect("variant");
                black_box(env.lift())
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = single, raw_mj_step, ceiling, vec_env, variant_creation
}
criterion_main!(benches);
