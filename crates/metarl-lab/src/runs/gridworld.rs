//! The gridworld lab: resolve a gridworld config, solve it exactly, learn it with Q-learning or
//! SARSA into a run folder (metrics, TensorBoard, summary, GIF/PNG of the Q-table), and compare
//! exploration strategies.

use metarl_algos::tabular::Judge;
use metarl_algos::tabular::{
    EpisodeEnd, EpisodeStats, Exploration, ExplorationConfig, LearnerConfig, Solution, SolveMethod,
    StepSize, TabularAlgo, TabularLearner, expected_return, solve,
};
use metarl_core::tabular::TabularMdp;
use metarl_core::validate::{self, Validate};
use metarl_core::{Error, Result};
use metarl_draw::canvas::GifWriter;
use metarl_draw::qtable::{color_scale, draw_q_table};
use metarl_envs::gridworld::{
    ACTION_ARROWS, ACTION_NAMES, Cell, GridParams, Gridworld, SCENARIOS, load_map_file, scenario,
};
use metarl_records::config::{Layer, parse_value, resolve};
use metarl_records::metrics::MetricsLogger;
use metarl_records::progress;
use metarl_records::run::{RunDir, RunOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything a gridworld run is made of (`configs/gridworld.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridworldConfig {
    /// Built-in scenario name (ignored when `map` is set).
    pub scenario: String,
    /// Path of a custom map file; empty for none.
    pub map: String,
    /// `q-learning` or `sarsa`.
    pub algo: TabularAlgo,
    /// Number of training episodes.
    pub episodes: u64,
    /// Seed of every random stream.
    pub seed: u64,
    /// Write a metrics row every this many episodes (0: about 1000 rows per run).
    pub log_every: u64,
    /// Number of frames in the `--gif` animation.
    pub gif_frames: u64,
    /// MDP parameters; defaults come from the scenario (or the map file's settings).
    pub env: GridParams,
    /// Step sizes.
    pub learner: LearnerConfig,
    /// Exploration.
    pub exploration: ExplorationConfig,
}

impl Validate for GridworldConfig {
    fn validate(&self) -> Result<()> {
        if self.map.is_empty() {
            validate::one_of("scenario", &self.scenario, &SCENARIOS)?;
        }
        metarl_core::limits::in_range(
            "episodes",
            self.episodes,
            1,
            metarl_core::limits::MAX_EPISODES,
        )?;
        // Each GIF frame keeps a Q-table snapshot until the GIF is written.
        metarl_core::limits::in_range("gif_frames", self.gif_frames, 2, 10_000)?;
        self.env.validate()?;
        self.learner.validate()?;
        self.exploration.validate()
    }
}

/// A resolved config with its compiled world.
pub struct Resolved {
    /// The config, validated.
    pub config: GridworldConfig,
    /// The world it describes.
    pub world: Gridworld,
}

fn layer_str(layers: &[&Layer], key: &str) -> Option<String> {
    layers
        .iter()
        .rev()
        .find_map(|l| l.get(key).and_then(|v| v.as_str().map(|s| s.to_string())))
}

/// Resolves defaults (from the scenario or map file), then `layers` in order (config file,
/// `--set`, flags), and compiles the world. Nothing is run before this succeeds.
pub fn resolve_config(layers: &[Layer]) -> Result<Resolved> {
    let refs: Vec<&Layer> = layers.iter().collect();
    let map_path = layer_str(&refs, "map").unwrap_or_default();
    let scenario_name = layer_str(&refs, "scenario").unwrap_or_else(|| "classic".into());
    let (name, grid, params, map_layer) = if map_path.is_empty() {
        let sc = scenario(&scenario_name)?;
        (sc.name.to_string(), sc.map, sc.params, None)
    } else {
        let file = load_map_file(Path::new(&map_path))?;
        let mut layer = Layer::new(format!("map file {map_path}"));
        for (k, v) in &file.settings {
            layer.set(&format!("env.{k}"), parse_value(v))?;
        }
        let stem = Path::new(&map_path)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned());
        (
            stem.unwrap_or_else(|| "custom".into()),
            file.map,
            GridParams::default(),
            Some(layer),
        )
    };
    let slip = params.slip;
    let defaults = GridworldConfig {
        scenario: scenario_name,
        map: map_path,
        algo: TabularAlgo::QLearning,
        episodes: 10_000,
        seed: 0,
        log_every: 0,
        gif_frames: 60,
        env: params,
        // With slips, a constant step size keeps Q noisy for ever; a decaying (Robbins-Monro)
        // one averages the noise out. Deterministic worlds converge fastest with a constant step.
        learner: LearnerConfig {
            step_size: if slip > 0.0 {
                StepSize::RobbinsMonro
            } else {
                StepSize::Constant
            },
            ..LearnerConfig::default()
        },
        exploration: ExplorationConfig::default(),
    };
    let mut all: Vec<Layer> = map_layer.into_iter().collect();
    all.extend(layers.iter().cloned());
    let config = resolve(&defaults, &all)?;
    let world = Gridworld::new(name, grid, config.env.clone())?;
    Ok(Resolved { config, world })
}

/// The `gridworld solve` report: V*, Q* and the policy, grid-shaped (top row first).
#[derive(Clone, Debug, Serialize)]
pub struct SolveReport {
    /// World name.
    pub scenario: String,
    /// Solver used.
    pub method: SolveMethod,
    /// Discount factor.
    pub gamma: f64,
    /// Sweeps or improvement rounds.
    pub iterations: usize,
    /// Whether the tolerance was reached.
    pub converged: bool,
    /// The map, one string per row.
    pub map: Vec<String>,
    /// V*, `null` for walls (terminal cells are 0: nothing follows them).
    pub values: Vec<Vec<Option<f64>>>,
    /// Q* as `[up, right, down, left]`, `null` for walls and terminals.
    pub q: Vec<Vec<Option<[f64; 4]>>>,
    /// The greedy optimal action (`up`, `right`, `down`, `left`), `null` for walls and terminals.
    pub policy: Vec<Vec<Option<&'static str>>>,
}

/// Solves a world and arranges the result as a grid.
pub fn solve_report(world: &Gridworld, method: SolveMethod) -> (SolveReport, Solution) {
    let sol = solve(world, method);
    let (h, w) = (world.map.height, world.map.width);
    let mut values = vec![vec![None; w]; h];
    let mut q = vec![vec![None; w]; h];
    let mut policy = vec![vec![None; w]; h];
    for s in 0..world.n_states() {
        let (r, c) = world.cell_of(s);
        values[r][c] = Some(sol.v[s]);
        if !world.is_terminal(s) {
            q[r][c] = Some([
                sol.q[s * 4],
                sol.q[s * 4 + 1],
                sol.q[s * 4 + 2],
                sol.q[s * 4 + 3],
            ]);
            policy[r][c] = Some(ACTION_NAMES[sol.policy[s]]);
        }
    }
    let report = SolveReport {
        scenario: world.name.clone(),
        method,
        gamma: world.params.gamma,
        iterations: sol.iterations,
        converged: sol.converged,
        map: world.map.to_text().lines().map(|l| l.to_string()).collect(),
        values,
        q,
        policy,
    };
    (report, sol)
}

/// The text form of a solve report: values with arrows, one row per grid row.
pub fn solve_text(world: &Gridworld, sol: &Solution) -> String {
    let mut out = format!(
        "{}: V* and greedy policy (gamma {}, {} iterations)\n",
        world.name, world.params.gamma, sol.iterations
    );
    for r in 0..world.map.height {
        let mut line = String::new();
        for c in 0..world.map.width {
            let cell = match world.state_at(r, c) {
                None => "   ####  ".to_string(),
                Some(s) if world.is_terminal(s) => {
                    let sym = world.cell_type(s).symbol();
                    format!("    {sym}    ")
                }
                Some(s) => format!("{}{:+7.3} ", ACTION_ARROWS[sol.policy[s]], sol.v[s]),
            };
            line.push_str(&cell);
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

/// Where `learn` writes and how loudly.
#[derive(Clone, Debug, Default)]
pub struct LearnOptions {
    /// Folder and quietness (threads and `stop_after` are not used: a gridworld run is one
    /// thread and short).
    pub run: RunOptions,
    /// Animated GIF of the Q-table evolving.
    pub gif: Option<PathBuf>,
    /// PNG of the final Q-table.
    pub png: Option<PathBuf>,
}

/// What `gridworld learn` reports (also `summary.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LearnSummary {
    /// World name.
    pub scenario: String,
    /// Learner.
    pub algo: TabularAlgo,
    /// Episodes run.
    pub episodes: u64,
    /// Environment steps taken.
    pub steps: u64,
    /// Seed.
    pub seed: u64,
    /// max over non-terminal (s, a) of |Q(s,a) - Q*(s,a)|.
    pub max_abs_q_error: f64,
    /// Fraction of non-terminal states whose greedy action is optimal.
    pub policy_agreement: f64,
    /// max over states of V*(s) - Q*(s, greedy(s)): how much the worst greedy choice loses.
    pub max_policy_regret: f64,
    /// Exact expected undiscounted return of the greedy policy (episode limit `max_steps`).
    pub greedy_expected_return: f64,
    /// The same for the optimal policy.
    pub optimal_expected_return: f64,
    /// Mean training return over the last 10 % of episodes.
    pub mean_return_last_10pct: f64,
    /// Fraction of the last 10 % of episodes that ended in a goal.
    pub success_rate_last_10pct: f64,
    /// First episode (1-based) that reached a goal, if any.
    pub first_success_episode: Option<u64>,
    /// Wall-clock seconds of the learning loop.
    pub wall_seconds: f64,
    /// The run folder.
    pub run_dir: String,
}

impl LearnSummary {
    /// The human-readable summary printed by `gridworld learn`.
    pub fn to_text(&self) -> String {
        format!(
            "{} {:?} on {}: {} episodes, {} steps in {:.3} s\n  max |Q - Q*|            {:.4}\n  policy agreement        {:.1} % (worst regret {:.4})\n  greedy expected return  {:.4} (optimal {:.4})\n  mean return, last 10 %  {:.4} (success {:.1} %)\n  first success episode   {}\n  run folder              {}\n",
            self.algo_name(),
            self.seed,
            self.scenario,
            self.episodes,
            self.steps,
            self.wall_seconds,
            self.max_abs_q_error,
            100.0 * self.policy_agreement,
            self.max_policy_regret,
            self.greedy_expected_return,
            self.optimal_expected_return,
            self.mean_return_last_10pct,
            100.0 * self.success_rate_last_10pct,
            self.first_success_episode
                .map(|e| e.to_string())
                .unwrap_or_else(|| "never".into()),
            self.run_dir,
        )
    }

    fn algo_name(&self) -> &'static str {
        match self.algo {
            TabularAlgo::QLearning => "q-learning seed",
            TabularAlgo::Sarsa => "sarsa seed",
        }
    }
}

fn frame_schedule(episodes: u64, frames: u64) -> Vec<u64> {
    // Geometric spacing: early episodes change the table most, so they get more frames.
    let mut at: Vec<u64> = (0..frames)
        .map(|i| {
            let t = i as f64 / (frames - 1) as f64;
            ((episodes as f64).powf(t)).round() as u64
        })
        .collect();
    at.insert(0, 0);
    at.dedup();
    at.retain(|e| *e <= episodes);
    at
}

impl LearnOptions {
    /// Tries the picture paths before any learning: a bad `--gif`/`--png` must not cost a run.
    fn check_outputs(&self) -> Result<()> {
        for (path, flag) in [(&self.gif, "--gif"), (&self.png, "--png")] {
            if let Some(p) = path {
                metarl_core::io::check_writable(p, flag)?;
            }
        }
        Ok(())
    }
}

/// Trains a tabular learner on a resolved config and writes its run folder.
pub fn learn(resolved: &Resolved, opts: &LearnOptions) -> Result<LearnSummary> {
    opts.check_outputs()?;
    let cfg = &resolved.config;
    let world = &resolved.world;
    let judge = Judge::new(world);
    let mut learner = TabularLearner::new(
        world,
        cfg.algo,
        cfg.learner.clone(),
        cfg.exploration.clone(),
        cfg.seed,
    )?;
    let run = RunDir::create(
        &opts.run.runs_root,
        &format!("gridworld-{}", world.name),
        opts.run.out.as_deref(),
    )?;
    run.write_config(cfg)?;
    let mut logger = MetricsLogger::create(&run.path, &COLUMNS, true)?;
    let log_every = if cfg.log_every == 0 {
        (cfg.episodes / 1000).max(1)
    } else {
        cfg.log_every
    };
    // The GIF's frames: (episode, Q-table, exploration value) at the scheduled episodes.
    let schedule = if opts.gif.is_some() {
        frame_schedule(cfg.episodes, cfg.gif_frames)
    } else {
        Vec::new()
    };
    let mut snapshots: Vec<(u64, Vec<f64>, f64)> = Vec::new();
    if schedule.first() == Some(&0) {
        let x = cfg.exploration.value_at(0, cfg.episodes);
        snapshots.push((0, learner.q().to_vec(), x));
    }
    let mut next_frame = snapshots.len();
    let tail_from = cfg.episodes - (cfg.episodes / 10).max(1);
    let mut tail = Tail {
        ret: 0.0,
        success: 0,
        n: 0,
        first_success: None,
    };
    let pb = progress::bar(cfg.episodes, "episodes", opts.run.quiet);
    let t0 = Instant::now();
    for e in 0..cfg.episodes {
        let st = learner.run_episode(world, cfg.episodes, |_| {});
        let success =
            st.end == EpisodeEnd::Terminated && world.cell_type(st.last_state) == Cell::Goal;
        if success && tail.first_success.is_none() {
            tail.first_success = Some(e + 1);
        }
        if e >= tail_from {
            tail.ret += st.ret;
            tail.success += success as u64;
            tail.n += 1;
        }
        let done = e + 1;
        if done % log_every == 0 || done == cfg.episodes {
            log_point(&mut logger, &learner, &judge, done, &st, success)?;
        }
        if next_frame < schedule.len() && schedule[next_frame] == done {
            snapshots.push((done, learner.q().to_vec(), st.exploration));
            next_frame += 1;
        }
        if done % 64 == 0 {
            pb.set_position(done);
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    pb.finish_and_clear();
    logger.flush()?;
    let summary = summarize(resolved, &learner, &judge, &tail, wall, &run);
    run.write_summary(&summary)?;
    write_pictures(resolved, opts, &judge, learner.q(), &snapshots)?;
    Ok(summary)
}

/// `metrics.csv` columns of a gridworld run.
const COLUMNS: [&str; 8] = [
    "episode",
    "steps",
    "return",
    "length",
    "exploration",
    "success",
    "max_q_error",
    "policy_agreement",
];

/// Returns and successes of the last 10 % of the episodes, and the first success.
struct Tail {
    ret: f64,
    success: u64,
    n: u64,
    first_success: Option<u64>,
}

/// One `metrics.csv` row after episode `done` (`st`); a non-finite Q-value stops the run.
fn log_point(
    logger: &mut MetricsLogger,
    learner: &TabularLearner,
    judge: &Judge,
    done: u64,
    st: &EpisodeStats,
    success: bool,
) -> Result<()> {
    let q = learner.q();
    if let Some(bad) = q.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            quantity: format!("Q[{bad}]"),
            step: learner.steps(),
        });
    }
    let (agree, _) = judge.policy_quality(&learner.greedy_policy());
    let row = [
        learner.steps() as f64,
        st.ret,
        st.length as f64,
        st.exploration,
        success as u8 as f64,
        judge.q_error(q),
        agree,
    ];
    logger.log(done, &row)?;
    Ok(())
}

/// `summary.json` of a finished run: the learned table judged against the exact solution.
fn summarize(
    resolved: &Resolved,
    learner: &TabularLearner,
    judge: &Judge,
    tail: &Tail,
    wall: f64,
    run: &RunDir,
) -> LearnSummary {
    let (cfg, world) = (&resolved.config, &resolved.world);
    let policy = learner.greedy_policy();
    let (agreement, regret) = judge.policy_quality(&policy);
    let (greedy_ret, _, _) = expected_return(world, &policy, world.params.max_steps);
    let (opt_ret, _, _) = expected_return(world, &judge.solution().policy, world.params.max_steps);
    LearnSummary {
        scenario: world.name.clone(),
        algo: cfg.algo,
        episodes: cfg.episodes,
        steps: learner.steps(),
        seed: cfg.seed,
        max_abs_q_error: judge.q_error(learner.q()),
        policy_agreement: agreement,
        max_policy_regret: regret,
        greedy_expected_return: greedy_ret,
        optimal_expected_return: opt_ret,
        mean_return_last_10pct: tail.ret / tail.n.max(1) as f64,
        success_rate_last_10pct: tail.success as f64 / tail.n.max(1) as f64,
        first_success_episode: tail.first_success,
        wall_seconds: wall,
        run_dir: run.path.display().to_string(),
    }
}

/// The `--gif` of the Q-table's `snapshots` (episode, table, exploration value) and the
/// `--png` of the final table `q`, with one colour scale.
fn write_pictures(
    resolved: &Resolved,
    opts: &LearnOptions,
    judge: &Judge,
    q: &[f64],
    snapshots: &[(u64, Vec<f64>, f64)],
) -> Result<()> {
    let (cfg, world) = (&resolved.config, &resolved.world);
    let scale = color_scale(&judge.solution().q, q);
    let label = format!("{} {}", world.name, algo_label(cfg.algo));
    if let Some(path) = &opts.gif {
        let first = draw_q_table(
            world,
            &snapshots[0].1,
            scale,
            &label,
            &footer(snapshots[0].0, cfg, snapshots[0].2),
        );
        let mut gif = GifWriter::create(path, first.width, first.height)?;
        for (i, (ep, q, x)) in snapshots.iter().enumerate() {
            let canvas = draw_q_table(world, q, scale, &label, &footer(*ep, cfg, *x));
            let delay = if i + 1 == snapshots.len() { 300 } else { 12 };
            gif.frame(&canvas, delay)?;
        }
        gif.finish()?;
    }
    if let Some(path) = &opts.png {
        let last = cfg.exploration.value_at(cfg.episodes - 1, cfg.episodes);
        let canvas = draw_q_table(world, q, scale, &label, &footer(cfg.episodes, cfg, last));
        canvas.save_png(path)?;
    }
    Ok(())
}

fn algo_label(algo: TabularAlgo) -> &'static str {
    match algo {
        TabularAlgo::QLearning => "q-learning",
        TabularAlgo::Sarsa => "sarsa",
    }
}

fn footer(episode: u64, cfg: &GridworldConfig, exploration: f64) -> String {
    let what = match cfg.exploration.strategy {
        Exploration::EpsilonGreedy => format!("eps {exploration:.3}"),
        Exploration::Boltzmann => format!("temp {exploration:.3}"),
        Exploration::Ucb => format!("ucb c {}", cfg.exploration.ucb_c),
    };
    format!("episode {episode}/{}\n{what}", cfg.episodes)
}

/// Draws the world in the terminal, with a legend.
pub fn show_text(world: &Gridworld) -> String {
    let mut out = metarl_envs::gridworld::show(world, None);
    let p = &world.params;
    out.push_str(&format!(
        "\nS start  G goal ({:+})  P pit ({:+})  B bonus ({:+}, {:?})  █ wall\ngamma {}  living reward {}  slip {}  max steps {}\n",
        p.goal_reward, p.pit_reward, p.bonus_reward, p.bonus_mode, p.gamma, p.living_reward, p.slip, p.max_steps
    ));
    out
}

/// One strategy's results in [`compare_exploration`].
#[derive(Clone, Debug, Serialize)]
pub struct ExplorationResult {
    /// Strategy.
    pub strategy: Exploration,
    /// Seeds run.
    pub seeds: u64,
    /// Which seeds, in the order they ran.
    pub seed_list: Vec<u64>,
    /// Mean over seeds of the first episode that reached a goal (never: counted as episodes+1).
    pub mean_first_success: f64,
    /// Seeds that never reached a goal.
    pub never_succeeded: u64,
    /// Mean over seeds of the first episode after which the greedy policy's exact expected
    /// return is optimal (episodes+1 if never).
    pub mean_episodes_to_optimal: f64,
    /// Mean over seeds of the first episode (1-based) in which the agent stepped into a doorway
    /// (see [`doorways`]; episodes+1 if never); `null` for worlds without one.
    pub mean_first_doorway: Option<f64>,
    /// The same in environment steps: mean over seeds of the steps taken (all episodes) up to
    /// and including the first step into a doorway (the whole run's steps if never).
    pub mean_steps_to_doorway: Option<f64>,
    /// Seeds that never entered a doorway; `null` for worlds without one.
    pub never_found_doorway: Option<u64>,
    /// Mean training return over all episodes.
    pub mean_return: f64,
}

/// The doorways of a world: open non-terminal cells with walls on two opposite sides (above and
/// below, or left and right), the only way between two walled-off parts such as Two Rooms'
/// rooms. The grid's edge does not count as a wall, so corridors along it are not doorways.
pub fn doorways(world: &Gridworld) -> Vec<usize> {
    let (h, w) = (world.map.height, world.map.width);
    let wall = |r: isize, c: isize| {
        r >= 0
            && c >= 0
            && (r as usize) < h
            && (c as usize) < w
            && world.state_at(r as usize, c as usize).is_none()
    };
    (0..world.n_states())
        .filter(|&s| !world.is_terminal(s))
        .filter(|&s| {
            let (r, c) = world.cell_of(s);
            let (r, c) = (r as isize, c as isize);
            (wall(r - 1, c) && wall(r + 1, c)) || (wall(r, c - 1) && wall(r, c + 1))
        })
        .collect()
}

/// Runs every exploration strategy on the same world for each of `seeds` and compares how
/// fast each finds the doorway (in worlds that have one), the goal and the optimal policy.
pub fn compare_exploration(
    base: &Resolved,
    seeds: &[u64],
    quiet: bool,
) -> Result<Vec<ExplorationResult>> {
    if seeds.is_empty() {
        return Err(Error::invalid("seeds", "[]", "at least one seed"));
    }
    let world = &base.world;
    let judge = Judge::new(world);
    let (opt, _, _) = expected_return(world, &judge.solution().policy, world.params.max_steps);
    let mut is_door = vec![false; world.n_states()];
    for s in doorways(world) {
        is_door[s] = true;
    }
    let has_door = is_door.contains(&true);
    let arena = Arena {
        base,
        is_door,
        optimal_return: opt,
        seeds: seeds.len() as u64,
    };
    let mut out = Vec::new();
    let pb = progress::bar(3 * seeds.len() as u64, "runs", quiet);
    for strategy in [
        Exploration::EpsilonGreedy,
        Exploration::Boltzmann,
        Exploration::Ucb,
    ] {
        let mut tally = Tally::default();
        for &seed in seeds {
            let run = arena.run(strategy, seed, &mut tally.ret_sum)?;
            tally.add(&run, base.config.episodes);
            pb.inc(1);
        }
        out.push(tally.result(strategy, seeds, has_door));
    }
    pb.finish_and_clear();
    Ok(out)
}

/// What [`compare_exploration`] runs every strategy and seed on: the world and learner
/// settings, which states are doorways, and the optimal policy's exact expected return.
struct Arena<'a> {
    base: &'a Resolved,
    is_door: Vec<bool>,
    optimal_return: f64,
    /// Seeds per strategy (the mean return is over all of them).
    seeds: u64,
}

/// What one seed's run found: the first episode (1-based) that reached a goal, after which
/// the greedy policy was optimal, and that stepped into a doorway; the env steps up to and
/// including the first step into a doorway, and in all.
struct SeedRun {
    first: Option<u64>,
    optimal_at: Option<u64>,
    door_at: Option<u64>,
    door_step: Option<u64>,
    steps: u64,
}

impl Arena<'_> {
    /// One seed's run of `strategy`; adds each episode's share of the mean return to
    /// `ret_sum` as it goes (so the sum runs in episode order over all seeds).
    fn run(&self, strategy: Exploration, seed: u64, ret_sum: &mut f64) -> Result<SeedRun> {
        let (world, n, seeds) = (&self.base.world, self.base.config.episodes, self.seeds);
        let opt = self.optimal_return;
        let exploration = ExplorationConfig {
            strategy,
            ..self.base.config.exploration.clone()
        };
        let mut l = TabularLearner::new(
            world,
            self.base.config.algo,
            self.base.config.learner.clone(),
            exploration,
            seed,
        )?;
        let (mut first, mut optimal_at, mut door_at) = (None, None, None);
        let (mut steps, mut door_step) = (0u64, None);
        for e in 0..n {
            let st = l.run_episode(world, n, |u| {
                steps += 1;
                if door_step.is_none() && self.is_door[u.next] {
                    door_step = Some(steps);
                }
            });
            if door_step.is_some() && door_at.is_none() {
                door_at = Some(e + 1);
            }
            *ret_sum += st.ret / (n * seeds) as f64;
            if first.is_none()
                && st.end == EpisodeEnd::Terminated
                && world.cell_type(st.last_state) == Cell::Goal
            {
                first = Some(e + 1);
            }
            if optimal_at.is_none() && first.is_some() {
                let (r, _, _) = expected_return(world, &l.greedy_policy(), world.params.max_steps);
                if r >= opt - 1e-9 * opt.abs().max(1.0) {
                    optimal_at = Some(e + 1);
                }
            }
        }
        Ok(SeedRun {
            first,
            optimal_at,
            door_at,
            door_step,
            steps,
        })
    }
}

/// One strategy's figures summed over its seeds, in seed order; a run that never got there
/// counts as `episodes + 1` episodes (or all its steps).
#[derive(Default)]
struct Tally {
    first_sum: f64,
    never: u64,
    opt_sum: f64,
    /// The mean training return itself, summed per episode ([`Arena::run`]).
    ret_sum: f64,
    door_sum: f64,
    door_never: u64,
    door_steps_sum: f64,
}

impl Tally {
    /// Counts one seed's run of `n` episodes.
    fn add(&mut self, run: &SeedRun, n: u64) {
        if run.first.is_none() {
            self.never += 1;
        }
        if run.door_at.is_none() {
            self.door_never += 1;
        }
        self.door_sum += run.door_at.unwrap_or(n + 1) as f64;
        self.door_steps_sum += run.door_step.unwrap_or(run.steps) as f64;
        self.first_sum += run.first.unwrap_or(n + 1) as f64;
        self.opt_sum += run.optimal_at.unwrap_or(n + 1) as f64;
    }

    /// The means over `seeds` (the doorway's only where the world `has_door`).
    fn result(
        &self,
        strategy: Exploration,
        seed_list: &[u64],
        has_door: bool,
    ) -> ExplorationResult {
        let seeds = seed_list.len() as u64;
        ExplorationResult {
            strategy,
            seeds,
            seed_list: seed_list.to_vec(),
            mean_first_success: self.first_sum / seeds as f64,
            never_succeeded: self.never,
            mean_episodes_to_optimal: self.opt_sum / seeds as f64,
            mean_first_doorway: has_door.then(|| self.door_sum / seeds as f64),
            mean_steps_to_doorway: has_door.then(|| self.door_steps_sum / seeds as f64),
            never_found_doorway: has_door.then_some(self.door_never),
            mean_return: self.ret_sum,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(name: &str) -> Vec<(usize, usize)> {
        let sc = scenario(name).unwrap();
        let world = Gridworld::new(name, sc.map, sc.params).unwrap();
        doorways(&world).iter().map(|&s| world.cell_of(s)).collect()
    }

    #[test]
    fn doorways_are_the_gaps_in_walls() {
        // Two Rooms' single doorway, the gap in the top wall of Detour's box; Classic's cells
        // next to its lone wall have the grid's edge, not a wall, on the other side.
        assert_eq!(cells("two-rooms"), [(3, 6)]);
        assert_eq!(cells("detour"), [(1, 4)]);
        assert_eq!(cells("classic"), []);
        assert_eq!(cells("cliff"), []);
    }
}
