//! One tab's learner: a gridworld, a [`TabularLearner`] stepped by the clock, and the
//! bookkeeping the page shows. Pure and synchronous, so the protocol can be tested without a
//! socket; the server only feeds it messages and ticks.

use crate::protocol::{
    ClientMsg, Hello, Limits, MAX_DECAY_EPISODES, MAX_GAMMA, MAX_MESSAGE_BYTES, MAX_PER_SECOND,
    ScenarioInfo, ServerMsg, Settings, SettingsPatch, Snapshot, Speed, WorldInfo, parse_client,
};
use metarl_algos::tabular::Judge;
use metarl_algos::tabular::learn::EpisodeCursor;
use metarl_algos::tabular::{EpisodeEnd, EpisodeStats, TabularLearner};
use metarl_core::tabular::TabularMdp;
use metarl_core::validate::Validate;
use metarl_core::{Error, Result};
use metarl_draw::canvas;
use metarl_draw::qtable::color_scale;
use metarl_envs::gridworld::{ACTION_NAMES, Cell, Gridworld, SCENARIOS, Scenario, scenario};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Points kept for the returns chart; when full, neighbours are merged in pairs, so the chart
/// covers the whole run in bounded memory and bounded message size.
pub const CHART_POINTS: usize = 240;
/// Episode returns listed raw in every snapshot.
pub const RECENT_RETURNS: usize = 20;
/// Episodes over which the recent success rate is measured.
pub const SUCCESS_WINDOW: usize = 100;
/// Steps between clock checks when running flat out (a check costs about as much as a step).
const CLOCK_EVERY: u64 = 256;

/// Returns of every episode, averaged into at most [`CHART_POINTS`] points.
#[derive(Clone, Debug)]
struct ReturnChart {
    points: Vec<f64>,
    bucket: u64,
    sum: f64,
    n: u64,
}

impl ReturnChart {
    fn new() -> Self {
        ReturnChart {
            points: Vec::new(),
            bucket: 1,
            sum: 0.0,
            n: 0,
        }
    }

    fn push(&mut self, ret: f64) {
        self.sum += ret;
        self.n += 1;
        if self.n < self.bucket {
            return;
        }
        self.points.push(self.sum / self.n as f64);
        self.sum = 0.0;
        self.n = 0;
        if self.points.len() >= CHART_POINTS {
            self.points = self
                .points
                .chunks(2)
                .map(|p| p.iter().sum::<f64>() / p.len() as f64)
                .collect();
            self.bucket *= 2;
        }
    }
}

/// What a session needs to know about the server it runs in.
#[derive(Clone, Copy, Debug)]
pub struct SessionLimits {
    /// Sessions the server runs at once (shown on the page).
    pub max_sessions: usize,
    /// Snapshots per second, at most (shown on the page).
    pub snapshots_per_second: u32,
}

/// One tab's learner and everything shown about it.
pub struct Session {
    id: u64,
    limits: SessionLimits,
    scenario: Scenario,
    settings: Settings,
    world: Gridworld,
    judge: Judge,
    learner: TabularLearner,
    cursor: Option<EpisodeCursor>,
    // Where to draw the agent between episodes: the state the last one ended in.
    agent: usize,
    running: bool,
    resets: u64,
    // Fractional steps or episodes owed by the clock at the chosen speed.
    credit: f64,
    chart: ReturnChart,
    recent: VecDeque<f64>,
    successes: VecDeque<bool>,
}

impl Session {
    /// A paused session on `classic` with default settings; `id` also seeds its random stream.
    pub fn new(id: u64, limits: SessionLimits) -> Result<Session> {
        let sc = scenario("classic")?;
        let settings = Settings {
            gamma: sc.params.gamma,
            slip: sc.params.slip,
            ..Settings::default()
        };
        let world = Self::compile(&sc, &settings)?;
        let learner = Self::fresh_learner(&world, &settings, id, 0)?;
        Ok(Session {
            id,
            limits,
            judge: Judge::new(&world),
            agent: world.start(),
            world,
            scenario: sc,
            settings,
            learner,
            cursor: None,
            running: false,
            resets: 0,
            credit: 0.0,
            chart: ReturnChart::new(),
            recent: VecDeque::new(),
            successes: VecDeque::new(),
        })
    }

    fn compile(sc: &Scenario, settings: &Settings) -> Result<Gridworld> {
        let mut params = sc.params.clone();
        params.gamma = settings.gamma;
        params.slip = settings.slip;
        Gridworld::new(sc.name, sc.map.clone(), params)
    }

    fn fresh_learner(
        world: &Gridworld,
        settings: &Settings,
        id: u64,
        resets: u64,
    ) -> Result<TabularLearner> {
        // Each reset gets its own stream, so "reset" shows a new run rather than a replay.
        let seed = id.wrapping_mul(1_000_003).wrapping_add(resets);
        TabularLearner::new(
            world,
            settings.algo,
            settings.learner_config(),
            settings.exploration_config(),
            seed,
        )
    }

    /// The session number.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// The settings in force.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Whether the learner is playing.
    pub fn running(&self) -> bool {
        self.running
    }

    /// The world being learned.
    pub fn world(&self) -> &Gridworld {
        &self.world
    }

    /// The learner.
    pub fn learner(&self) -> &TabularLearner {
        &self.learner
    }

    /// The messages that open a session: hello, world, settings, snapshot.
    pub fn greeting(&self) -> Vec<ServerMsg> {
        let scenarios = SCENARIOS
            .iter()
            .filter_map(|n| scenario(n).ok())
            .map(|s| ScenarioInfo {
                name: s.name,
                summary: s.summary,
                watch_for: s.watch_for,
            })
            .collect();
        let rgb = canvas::palette();
        let palette = (0..canvas::SCALE_LEN as usize)
            .map(|i| format!("rgb({},{},{})", rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]))
            .collect();
        let hello = Hello {
            session: self.id,
            scenarios,
            experiments: &crate::protocol::EXPERIMENTS,
            limits: Limits {
                max_gamma: MAX_GAMMA,
                max_per_second: MAX_PER_SECOND,
                max_decay_episodes: MAX_DECAY_EPISODES,
                max_message_bytes: MAX_MESSAGE_BYTES,
                snapshots_per_second: self.limits.snapshots_per_second,
                max_sessions: self.limits.max_sessions,
            },
            palette,
            actions: ACTION_NAMES,
        };
        vec![
            ServerMsg::Hello(hello),
            ServerMsg::World(self.world_info()),
            ServerMsg::Settings(self.settings.clone()),
            ServerMsg::Snapshot(self.snapshot()),
        ]
    }

    /// Handles one text message: the replies to send, or an error (with the settings, so
    /// the page can put its controls back) when the message is rejected.
    pub fn handle_text(&mut self, text: &str) -> std::result::Result<Vec<ServerMsg>, Error> {
        let msg = parse_client(text)?;
        self.handle(msg)
    }

    /// Applies one control message. On error nothing has changed.
    pub fn handle(&mut self, msg: ClientMsg) -> Result<Vec<ServerMsg>> {
        let mut out = Vec::new();
        match msg {
            ClientMsg::Scenario { name } => {
                let sc = scenario(&name)?;
                let settings = Settings {
                    gamma: sc.params.gamma,
                    slip: sc.params.slip,
                    ..self.settings.clone()
                };
                settings.validate()?;
                let world = Self::compile(&sc, &settings)?;
                let learner = Self::fresh_learner(&world, &settings, self.id, self.resets)?;
                self.judge = Judge::new(&world);
                self.scenario = sc;
                self.settings = settings;
                self.world = world;
                self.learner = learner;
                self.restart();
                out.push(ServerMsg::World(self.world_info()));
                out.push(ServerMsg::Settings(self.settings.clone()));
            }
            ClientMsg::Set(patch) => {
                self.set(&patch)?;
                out.push(ServerMsg::Settings(self.settings.clone()));
            }
            ClientMsg::Play {} => {
                self.running = true;
                self.credit = 0.0;
            }
            ClientMsg::Pause {} => self.running = false,
            ClientMsg::Step {} => {
                self.running = false;
                self.step_once();
            }
            ClientMsg::Episode {} => {
                self.running = false;
                self.finish_episode();
            }
            ClientMsg::Reset {} => {
                self.resets += 1;
                self.learner =
                    Self::fresh_learner(&self.world, &self.settings, self.id, self.resets)?;
                self.restart();
            }
        }
        out.push(ServerMsg::Snapshot(self.snapshot()));
        Ok(out)
    }

    fn restart(&mut self) {
        self.cursor = None;
        self.agent = self.world.start();
        self.running = false;
        self.credit = 0.0;
        self.chart = ReturnChart::new();
        self.recent.clear();
        self.successes.clear();
    }

    fn set(&mut self, patch: &SettingsPatch) -> Result<()> {
        let next = self.settings.apply(patch)?;
        if next.gamma != self.settings.gamma || next.slip != self.settings.slip {
            // Same map, so the same states: the Q-table (and an episode in progress) carry
            // over, and the page shows the agent re-learning under the new MDP.
            let world = Self::compile(&self.scenario, &next)?;
            self.judge = Judge::new(&world);
            self.world = world;
        }
        self.learner.algo = next.algo;
        self.learner.learner = next.learner_config();
        self.learner.exploration = next.exploration_config();
        if let Some(c) = self.cursor.as_mut() {
            // A new schedule takes effect now, not at the next episode.
            c.exploration = self
                .learner
                .exploration
                .value_at(self.learner.episodes(), next.decay_episodes);
        }
        if next.speed != self.settings.speed {
            self.credit = 0.0;
        }
        self.settings = next;
        Ok(())
    }

    /// One environment step (starting an episode first if none is in progress); returns the
    /// episode's statistics when the step ended it.
    fn step_once(&mut self) -> Option<EpisodeStats> {
        let total = self.settings.decay_episodes;
        let mut cursor = match self.cursor.take() {
            Some(c) => c,
            None => self.learner.start_episode(&self.world, total),
        };
        let (update, done) = self.learner.step(&self.world, &mut cursor);
        self.agent = update.next;
        match done {
            Some(stats) => {
                self.record(&stats);
                Some(stats)
            }
            None => {
                self.cursor = Some(cursor);
                None
            }
        }
    }

    fn finish_episode(&mut self) {
        // Every episode ends within max_steps, so this loop is bounded by it.
        while self.step_once().is_none() {}
    }

    fn record(&mut self, stats: &EpisodeStats) {
        self.chart.push(stats.ret);
        self.recent.push_back(stats.ret);
        if self.recent.len() > RECENT_RETURNS {
            self.recent.pop_front();
        }
        let success = stats.end == EpisodeEnd::Terminated
            && self.world.cell_type(stats.last_state) == Cell::Goal;
        self.successes.push_back(success);
        if self.successes.len() > SUCCESS_WINDOW {
            self.successes.pop_front();
        }
    }

    /// Advances a playing learner by `dt` of wall-clock time at the chosen speed, working no
    /// later than `deadline` (the server's per-tick time slice). Returns whether anything
    /// changed.
    pub fn advance(&mut self, dt: Duration, deadline: Instant) -> bool {
        if !self.running {
            return false;
        }
        let before = self.learner.steps() + self.cursor.map_or(0, |c| c.length);
        match self.settings.speed {
            Speed::Steps { per_second } | Speed::Episodes { per_second } => {
                // Owed work is capped at half a second's worth, so a stalled tick does not
                // turn into a burst afterwards.
                self.credit =
                    (self.credit + per_second * dt.as_secs_f64()).min(per_second * 0.5 + 1.0);
                let whole = matches!(self.settings.speed, Speed::Episodes { .. });
                let mut done = 0u64;
                while self.credit >= 1.0 {
                    if whole {
                        self.finish_episode();
                    } else {
                        self.step_once();
                    }
                    self.credit -= 1.0;
                    done += 1;
                    if done.is_multiple_of(16) && Instant::now() >= deadline {
                        // Over budget: drop what is owed rather than fall ever further behind.
                        self.credit = 0.0;
                        break;
                    }
                }
            }
            Speed::Max => {
                let mut n = 0u64;
                loop {
                    self.step_once();
                    n += 1;
                    if n.is_multiple_of(CLOCK_EVERY) && Instant::now() >= deadline {
                        break;
                    }
                }
            }
        }
        self.learner.steps() + self.cursor.map_or(0, |c| c.length) != before
    }

    /// The world as the page draws it.
    pub fn world_info(&self) -> WorldInfo {
        let w = &self.world;
        let p = &w.params;
        WorldInfo {
            name: self.scenario.name.to_string(),
            summary: self.scenario.summary.to_string(),
            watch_for: self.scenario.watch_for.to_string(),
            rows: w.map.to_text().lines().map(str::to_string).collect(),
            states: (0..w.n_states())
                .map(|s| {
                    let (r, c) = w.cell_of(s);
                    [r, c]
                })
                .collect(),
            goal_reward: p.goal_reward,
            pit_reward: p.pit_reward,
            bonus_reward: p.bonus_reward,
            living_reward: p.living_reward,
            max_steps: p.max_steps,
        }
    }

    /// The learner as it is now.
    pub fn snapshot(&self) -> Snapshot {
        let q = self.learner.q();
        let na = self.world.n_actions();
        let scale = color_scale(&self.judge.solution().q, q);
        let policy = self.learner.greedy_policy();
        let greedy = (0..self.world.n_states())
            .map(|s| {
                let row = &q[s * na..(s + 1) * na];
                if self.world.is_terminal(s) || row.iter().all(|v| *v == row[0]) {
                    -1
                } else {
                    policy[s] as i8
                }
            })
            .collect();
        let (agreement, _) = self.judge.policy_quality(&policy);
        let episode_step = self.cursor.map_or(0, |c| c.length);
        let epsilon = match &self.cursor {
            Some(c) => c.exploration,
            None => self
                .learner
                .exploration
                .value_at(self.learner.episodes(), self.settings.decay_episodes),
        };
        let wins = self.successes.iter().filter(|s| **s).count();
        Snapshot {
            episode: self.learner.episodes(),
            steps: self.learner.steps() + episode_step,
            episode_step,
            epsilon,
            agent: self.cursor.map_or(self.agent, |c| c.state),
            running: self.running,
            q: q.iter().map(|v| *v as f32).collect(),
            colors: q.iter().map(|v| canvas::scale_index(*v, scale)).collect(),
            scale,
            greedy,
            returns: self.chart.points.clone(),
            bucket: self.chart.bucket,
            recent_returns: self.recent.iter().copied().collect(),
            recent_success: if self.successes.is_empty() {
                0.0
            } else {
                wins as f64 / self.successes.len() as f64
            },
            policy_agreement: agreement,
            max_q_error: self.judge.q_error(q),
        }
    }
}
