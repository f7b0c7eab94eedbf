//! Single-thread step throughput of the `reach` and `point3d` environments with random actions.
//! The target: at least 200,000 `reach` steps per second.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metarl_core::rng::{rng_from, unit_f64};
use metarl_core::{ActionRef, Env};
use metarl_envs::reach::{ActionMode, Point3dEnv, ReachConfig, ReachEnv};
use std::hint::black_box;

const STEPS: u64 = 1000;

/// Runs `STEPS` steps with uniform random actions, resetting whenever an episode ends, so
/// the figure includes resets at the rate training sees them.
fn run(env: &mut dyn Env, actions: &[[f32; 3]], obs: &mut [f32], seed: &mut u64) {
    for a in actions {
        let info = env
            .step(ActionRef::Continuous(a), obs)
            .expect("valid action");
        if info.done() {
            *seed += 1;
            env.reset(Some(*seed), obs).expect("reset");
        }
    }
    black_box(&obs);
}

fn random_actions(n: u64) -> Vec<[f32; 3]> {
    let mut rng = rng_from(99);
    (0..n)
        .map(|_| [0; 3].map(|_: i32| (2.0 * unit_f64(&mut rng) - 1.0) as f32))
        .collect()
}

fn bench(c: &mut Criterion) {
    let actions = random_actions(STEPS);
    let mut g = c.benchmark_group("reach_env");
    g.throughput(Throughput::Elements(STEPS));
    for (label, mode) in [
        ("reach_scaled", ActionMode::Scaled),
        ("reach_fixed_step", ActionMode::FixedStep),
    ] {
        let mut env = ReachEnv::new(ReachConfig {
            action_mode: mode,
            ..ReachConfig::default()
        })
        .expect("config");
        let mut obs = vec![0.0; 6];
        let mut seed = 0;
        env.reset(Some(seed), &mut obs).expect("reset");
        g.bench_function(label, |b| {
            b.iter(|| run(&mut env, &actions, &mut obs, &mut seed))
        });
    }
    let mut env = Point3dEnv::new(ReachConfig::default()).expect("config");
    let mut obs = vec![0.0; 6];
    let mut seed = 0;
    env.reset(Some(seed), &mut obs).expect("reset");
    g.bench_function("point3d", |b| {
        b.iter(|| run(&mut env, &actions, &mut obs, &mut seed))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
