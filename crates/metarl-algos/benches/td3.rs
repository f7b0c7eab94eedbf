//! The full TD3 update (both critics, the delayed actor, the targets; 256-256, batch 256,
//! 17-D observations, 6-D actions) measured with criterion, single thread. Compare with the
//! critic-only `td3_critic_update_256` of `cargo bench -p metarl-nn`.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metarl_algos::td3::bench::Td3UpdateBench;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("td3");
    g.throughput(Throughput::Elements(1));
    let mut w = Td3UpdateBench::new(1);
    g.bench_function("td3_full_update_256", |b| b.iter(|| black_box(w.step())));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
