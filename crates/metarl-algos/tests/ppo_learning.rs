//! PPO learns: nav2d, pendulum and the Panda reach arm with one fixed target, each from a
//! random initialisation with a fixed seed and a small budget. Each test prints the figures
//! it reached (run with `--nocapture` to see them).

use metarl_algos::eval::EvalStats;
use metarl_algos::ppo::{Ppo, PpoConfig};
use metarl_core::vec_env::VecEnv;
use metarl_envs::registry;

/// Trains for `iterations` rollouts of `cfg.num_steps` steps on `n` copies, then evaluates the
/// deterministic policy for `episodes` episodes.
fn train_and_eval(
    env: &str,
    options: &str,
    cfg: PpoConfig,
    n: usize,
    iterations: u64,
    seed: u64,
    episodes: usize,
) -> (EvalStats, f64) {
    let opts: toml::Table = options.parse().unwrap();
    let mut v = VecEnv::from_fn(n, 2, |_| registry::make(env, &opts)).unwrap();
    let mut ppo = Ppo::new(cfg.clone(), v.observation_space(), v.action_space(), seed).unwrap();
    ppo.anneal_over(iterations);
    let mut recent = Vec::new();
    for _ in 0..iterations {
        let buf = ppo.collect(&mut v, cfg.num_steps).unwrap();
        recent.extend(buf.episodes.iter().map(|e| e.episode_return));
        ppo.update(&buf).unwrap();
    }
    let mut e = registry::make(env, &opts).unwrap();
    let max = e.max_episode_steps().unwrap_or(1000);
    let stats = ppo.evaluate(e.as_mut(), episodes, 99, max).unwrap();
    let tail = &recent[recent.len().saturating_sub(20)..];
    let train_recent = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
    println!(
        "{env}: {} steps, eval mean return {:.3} (std {:.3}), success {:.2}, last-20 training return {train_recent:.3}",
        iterations * (cfg.num_steps * n) as u64,
        stats.mean_return,
        stats.std_return,
        stats.success_rate
    );
    (stats, train_recent)
}

#[test]
fn ppo_solves_nav2d() {
    // Goal (0.5, 0.5), 0.1 per axis per step: the optimum reaches the goal in 5 steps with a
    // return of about -1.6; a policy that does not move scores -70.7.
    let cfg = PpoConfig {
        num_steps: 256,
        ..PpoConfig::default()
    };
    let (stats, _) = train_and_eval("nav2d", "", cfg, 8, 25, 1, 5);
    assert!(stats.mean_return > -2.5, "{stats:?}");
}

#[test]
fn ppo_solves_pendulum() {
    // rl-zoo's Pendulum PPO settings (gamma 0.9, lr 1e-3, 4 envs x 1024 steps, 10 epochs,
    // 64-sample minibatches) minus gSDE.
    let cfg = PpoConfig {
        num_steps: 1024,
        num_minibatches: 64,
        gamma: 0.9,
        learning_rate: 1e-3,
        ..PpoConfig::default()
    };
    let (stats, _) = train_and_eval("pendulum", "", cfg, 4, 50, 1, 20);
    assert!(stats.mean_return > -250.0, "{stats:?}");
}

#[test]
fn ppo_learns_a_fixed_reach_target() {
    let cfg = PpoConfig {
        num_steps: 512,
        ..PpoConfig::default()
    };
    let (stats, _) = train_and_eval("reach", "", cfg, 4, 40, 1, 20);
    assert!(stats.success_rate >= 0.8, "{stats:?}");
}
