//! The reference workloads of `metarl_nn::bench`, measured with criterion (single thread).
//! Targets from the neural-core issue: PPO >= 10,000 updates/s, TD3 critic >= 600 updates/s,
//! inference for 8 observations >= 250,000 calls/s.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metarl_nn::activation::tanh_inplace;
use metarl_nn::bench::{PolicyHvp, PolicyInference, PpoUpdate, Td3CriticUpdate};
use std::hint::black_box;

fn workloads(c: &mut Criterion) {
    let mut g = c.benchmark_group("nn");
    g.throughput(Throughput::Elements(1));
    let mut ppo = PpoUpdate::new(1);
    g.bench_function("ppo_update_64", |b| b.iter(|| black_box(ppo.step())));
    let mut td3 = Td3CriticUpdate::new(1);
    g.bench_function("td3_critic_update_256", |b| {
        b.iter(|| black_box(td3.step()))
    });
    let mut inf = PolicyInference::new(1);
    g.bench_function("policy_infer_8", |b| b.iter(|| black_box(inf.step())));
    // Second-order MAML's cost: a Hessian-vector product beside the gradient it extends.
    let mut hvp = PolicyHvp::new(1);
    g.bench_function("policy_grad_64", |b| b.iter(|| black_box(hvp.gradient())));
    g.bench_function("policy_hvp_64", |b| b.iter(|| black_box(hvp.hvp())));
    g.finish();
}

fn kernels(c: &mut Criterion) {
    let mut g = c.benchmark_group("kernels");
    let n = 64 * 64;
    g.throughput(Throughput::Elements(n as u64));
    let base: Vec<f32> = (0..n).map(|i| (i as f32 * 0.013).sin() * 4.0).collect();
    let mut xs = base.clone();
    g.bench_function("fast_tanh_4096", |b| {
        b.iter(|| {
            xs.copy_from_slice(&base);
            tanh_inplace(black_box(&mut xs));
        })
    });
    g.bench_function("std_tanh_4096", |b| {
        b.iter(|| {
            xs.copy_from_slice(&base);
            for x in black_box(&mut xs).iter_mut() {
                *x = x.tanh();
            }
        })
    });
    g.finish();
}

criterion_group!(benches, workloads, kernels);
criterion_main!(benches);
