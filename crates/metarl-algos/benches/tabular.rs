//! Q-learning throughput: environment steps plus TD updates per second on Classic, one thread.
// `criterion_group!` defines an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metarl_algos::tabular::{ExplorationConfig, LearnerConfig, TabularAlgo, TabularLearner};
use metarl_envs::gridworld::{Gridworld, scenario};

fn classic() -> Gridworld {
    let sc = scenario("classic").unwrap();
    Gridworld::new("classic", sc.map, sc.params).unwrap()
}

fn bench(c: &mut Criterion) {
    let world = classic();
    let mut g = c.benchmark_group("q_learning_classic");
    for algo in [TabularAlgo::QLearning, TabularAlgo::Sarsa] {
        let mut learner = TabularLearner::new(
            &world,
            algo,
            LearnerConfig::default(),
            ExplorationConfig::default(),
            1,
        )
        .unwrap();
        // Measure a steady state: the table is mostly learned, episodes are short and greedy.
        for _ in 0..2_000 {
            learner.run_episode(&world, 10_000, |_| {});
        }
        let steps_per_iter = 100_000u64;
        g.throughput(Throughput::Elements(steps_per_iter));
        g.bench_function(format!("{algo:?}_steps"), |b| {
            b.iter(|| {
                let start = learner.steps();
                while learner.steps() - start < steps_per_iter {
                    learner.run_episode(&world, 10_000, |_| {});
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
