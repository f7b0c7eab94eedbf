//! Tabular Q-learning and SARSA with epsilon-greedy, Boltzmann or UCB exploration and
//! constant or Robbins-Monro step sizes.
//!
//! The learner runs one episode at a time ([`TabularLearner::run_episode`]) so that callers
//! (the lab, the web demo) can snapshot the table between episodes; a per-update callback lets
//! tests and pictures watch every change without slowing the loop when unused.

use metarl_core::rng::{Rng, below, rng_from, unit_f64};
use metarl_core::tabular::TabularMdp;
use metarl_core::validate::{self, Validate};
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which TD target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum TabularAlgo {
    /// Off-policy: bootstrap from max_a' Q(s', a').
    QLearning,
    /// On-policy: bootstrap from Q(s', a') for the action actually taken next.
    Sarsa,
}

/// How the step size evolves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum StepSize {
    /// `alpha` for every update.
    Constant,
    /// `1 / n(s,a)^omega`, n the visit count of the pair: satisfies the Robbins-Monro
    /// conditions (sum of steps infinite, sum of squares finite) for omega in (0.5, 1].
    RobbinsMonro,
}

/// Learner settings (the `[learner]` table of a gridworld config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerConfig {
    /// Constant step size (used when `step_size = "constant"`).
    pub alpha: f64,
    /// Step-size rule.
    pub step_size: StepSize,
    /// Exponent of the Robbins-Monro rule, in (0.5, 1].
    pub omega: f64,
    /// Initial value of every Q(s, a) (optimistic values explore).
    pub initial_q: f64,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            alpha: 0.1,
            step_size: StepSize::Constant,
            omega: 0.8,
            initial_q: 0.0,
        }
    }
}

impl Validate for LearnerConfig {
    fn validate(&self) -> Result<()> {
        validate::in_closed("learner.alpha", self.alpha, 0.0, 1.0)?;
        if self.alpha == 0.0 && self.step_size == StepSize::Constant {
            return Err(Error::invalid("learner.alpha", 0, "0 < alpha <= 1"));
        }
        if !(self.omega > 0.5 && self.omega <= 1.0) {
            return Err(Error::invalid(
                "learner.omega",
                self.omega,
                "0.5 < omega <= 1",
            ));
        }
        validate::finite("learner.initial_q", self.initial_q)
    }
}

/// Exploration strategy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Exploration {
    /// Random action with probability epsilon, else greedy.
    EpsilonGreedy,
    /// Sample from softmax(Q / temperature).
    Boltzmann,
    /// Greedy on Q(s,a) + c * sqrt(ln(N(s) + 1) / (N(s,a) + 1)): a count bonus that is
    /// optimistic about rarely tried actions.
    Ucb,
}

/// How epsilon (or the temperature) moves from its start value to its end value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Decay {
    /// Stay at the start value.
    Constant,
    /// Straight line from start to end over the decay period.
    Linear,
    /// Geometric from start to end over the decay period.
    Exponential,
}

/// Exploration settings (the `[exploration]` table of a gridworld config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExplorationConfig {
    /// Strategy.
    pub strategy: Exploration,
    /// Schedule of epsilon (epsilon-greedy) or temperature (Boltzmann).
    pub schedule: Decay,
    /// Epsilon at the first episode, in [0, 1].
    pub epsilon_start: f64,
    /// Epsilon at the end of the decay period, in [0, 1].
    pub epsilon_end: f64,
    /// Boltzmann temperature at the first episode, > 0.
    pub temperature_start: f64,
    /// Boltzmann temperature at the end of the decay period, > 0.
    pub temperature_end: f64,
    /// UCB bonus scale, >= 0.
    pub ucb_c: f64,
    /// Fraction of the episodes over which the schedule decays, in (0, 1].
    pub decay_fraction: f64,
}

impl Default for ExplorationConfig {
    fn default() -> Self {
        ExplorationConfig {
            strategy: Exploration::EpsilonGreedy,
            schedule: Decay::Exponential,
            epsilon_start: 1.0,
            epsilon_end: 0.01,
            temperature_start: 1.0,
            temperature_end: 0.01,
            ucb_c: 1.0,
            decay_fraction: 0.5,
        }
    }
}

impl Validate for ExplorationConfig {
    fn validate(&self) -> Result<()> {
        validate::in_closed("exploration.epsilon_start", self.epsilon_start, 0.0, 1.0)?;
        validate::in_closed("exploration.epsilon_end", self.epsilon_end, 0.0, 1.0)?;
        validate::positive("exploration.temperature_start", self.temperature_start)?;
        validate::positive("exploration.temperature_end", self.temperature_end)?;
        validate::non_negative("exploration.ucb_c", self.ucb_c)?;
        if !(self.decay_fraction > 0.0 && self.decay_fraction <= 1.0) {
            return Err(Error::invalid(
                "exploration.decay_fraction",
                self.decay_fraction,
                "0 < decay_fraction <= 1",
            ));
        }
        if self.strategy == Exploration::EpsilonGreedy
            && self.schedule == Decay::Exponential
            && (self.epsilon_start == 0.0 || self.epsilon_end == 0.0)
        {
            return Err(Error::invalid(
                "exploration.epsilon_end",
                self.epsilon_end.min(self.epsilon_start),
                "epsilon_start and epsilon_end > 0 for an exponential schedule (use linear to reach 0)",
            ));
        }
        Ok(())
    }
}

impl ExplorationConfig {
    /// The schedule's value (epsilon or temperature) at `episode` (0-based) of `total`.
    pub fn value_at(&self, episode: u64, total: u64) -> f64 {
        let (start, end) = match self.strategy {
            Exploration::Boltzmann => (self.temperature_start, self.temperature_end),
            _ => (self.epsilon_start, self.epsilon_end),
        };
        let period = ((total as f64) * self.decay_fraction).max(1.0);
        let t = (episode as f64 / period).min(1.0);
        match self.schedule {
            Decay::Constant => start,
            Decay::Linear => start + (end - start) * t,
            Decay::Exponential => start * (end / start).powf(t),
        }
    }
}

/// One TD update, as seen by an observer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Update {
    /// State.
    pub s: usize,
    /// Action.
    pub a: usize,
    /// Reward received.
    pub reward: f64,
    /// State entered.
    pub next: usize,
    /// Q(s, a) before the update.
    pub before: f64,
    /// Q(s, a) after the update.
    pub after: f64,
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpisodeEnd {
    /// A terminal state was entered.
    Terminated,
    /// The step limit was reached.
    Truncated,
}

/// What one episode did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeStats {
    /// Sum of rewards.
    pub ret: f64,
    /// Discounted sum of rewards.
    pub discounted: f64,
    /// Steps taken.
    pub length: u64,
    /// How it ended.
    pub end: EpisodeEnd,
    /// The last state entered (a terminal one when `end` is `Terminated`).
    pub last_state: usize,
    /// Epsilon or temperature in force during the episode.
    pub exploration: f64,
}

/// An episode in progress, advanced one environment step at a time by
/// [`TabularLearner::step`] (the web demo animates the agent this way).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeCursor {
    /// The state the agent is in.
    pub state: usize,
    /// The action already chosen for `state`: chosen one step ahead, as in
    /// [`TabularLearner::run_episode`], so that stepping draws the same random numbers.
    pub action: usize,
    /// Epsilon or temperature in force for the whole episode.
    pub exploration: f64,
    /// Steps taken so far.
    pub length: u64,
    /// Sum of rewards so far.
    pub ret: f64,
    /// Discounted sum of rewards so far.
    pub discounted: f64,
    discount: f64,
}

/// (max, first argmax, number of entries equal to the max) of a row, in one pass. A plain
/// comparison loop: `f64::max` carries NaN handling the hot loop does not need.
#[inline]
fn scan(row: &[f64]) -> (f64, usize, usize) {
    let mut best = row[0];
    let mut arg = 0;
    let mut ties = 1;
    for (a, &v) in row.iter().enumerate().skip(1) {
        if v > best {
            best = v;
            arg = a;
            ties = 1;
        } else if v == best {
            ties += 1;
        }
    }
    (best, arg, ties)
}

/// A Q-table with its visit counts and random stream.
#[derive(Clone, Debug)]
pub struct TabularLearner {
    /// TD target.
    pub algo: TabularAlgo,
    /// Step-size settings.
    pub learner: LearnerConfig,
    /// Exploration settings.
    pub exploration: ExplorationConfig,
    n_actions: usize,
    q: Vec<f64>,
    visits: Vec<u32>,
    state_visits: Vec<u32>,
    episodes: u64,
    steps: u64,
    rng: Rng,
}

impl TabularLearner {
    /// A fresh learner for `mdp`; configs are validated here.
    pub fn new<M: TabularMdp>(
        mdp: &M,
        algo: TabularAlgo,
        learner: LearnerConfig,
        exploration: ExplorationConfig,
        seed: u64,
    ) -> Result<Self> {
        learner.validate()?;
        exploration.validate()?;
        let n = mdp.n_states() * mdp.n_actions();
        let mut q = vec![learner.initial_q; n];
        // Terminal states are worth 0 however the table starts, or bootstrapping would leak
        // the initial value out of them.
        for s in 0..mdp.n_states() {
            if mdp.is_terminal(s) {
                q[s * mdp.n_actions()..(s + 1) * mdp.n_actions()].fill(0.0);
            }
        }
        Ok(TabularLearner {
            algo,
            learner,
            exploration,
            n_actions: mdp.n_actions(),
            q,
            visits: vec![0; n],
            state_visits: vec![0; mdp.n_states()],
            episodes: 0,
            steps: 0,
            rng: rng_from(seed),
        })
    }

    /// The Q-table, row-major `[s * n_actions + a]`.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Visit counts per (s, a).
    pub fn visits(&self) -> &[u32] {
        &self.visits
    }

    /// Episodes run so far.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// Environment steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The greedy policy (lowest index among ties).
    pub fn greedy_policy(&self) -> Vec<usize> {
        super::solve::greedy_policy(&self.q, self.n_actions)
    }

    #[inline]
    fn greedy(&mut self, s: usize) -> usize {
        let scan = scan(&self.q[s * self.n_actions..(s + 1) * self.n_actions]);
        self.break_ties(s, scan)
    }

    #[inline]
    fn break_ties(&mut self, s: usize, (best, arg, ties): (f64, usize, usize)) -> usize {
        if ties == 1 {
            return arg;
        }
        // Break exact ties uniformly, or an all-zero table would always walk "up".
        let mut k = below(&mut self.rng, ties);
        let row = &self.q[s * self.n_actions..(s + 1) * self.n_actions];
        for (a, &v) in row.iter().enumerate() {
            if v == best {
                if k == 0 {
                    return a;
                }
                k -= 1;
            }
        }
        arg
    }

    #[inline]
    fn select(&mut self, s: usize, param: f64) -> usize {
        match self.exploration.strategy {
            Exploration::EpsilonGreedy => {
                if unit_f64(&mut self.rng) < param {
                    below(&mut self.rng, self.n_actions)
                } else {
                    self.greedy(s)
                }
            }
            Exploration::Boltzmann => {
                let row = &self.q[s * self.n_actions..(s + 1) * self.n_actions];
                let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let mut w = [0.0f64; 16];
                let mut total = 0.0;
                for (a, &v) in row.iter().enumerate() {
                    w[a] = ((v - m) / param).exp();
                    total += w[a];
                }
                let mut u = unit_f64(&mut self.rng) * total;
                for (a, &wa) in w.iter().enumerate().take(self.n_actions) {
                    if u < wa {
                        return a;
                    }
                    u -= wa;
                }
                self.n_actions - 1
            }
            Exploration::Ucb => {
                let ns = self.state_visits[s] as f64;
                let base = s * self.n_actions;
                let mut best = f64::NEG_INFINITY;
                let mut arg = 0;
                for a in 0..self.n_actions {
                    let n = self.visits[base + a] as f64;
                    let score = self.q[base + a]
                        + self.exploration.ucb_c * ((ns + 1.0).ln() / (n + 1.0)).sqrt();
                    if score > best {
                        best = score;
                        arg = a;
                    }
                }
                arg
            }
        }
    }

    /// Runs one episode of `total_episodes`, calling `on_update` after every TD update.
    /// `mdp.max_steps()` must be at least 1.
    pub fn run_episode<M: TabularMdp, F: FnMut(&Update)>(
        &mut self,
        mdp: &M,
        total_episodes: u64,
        mut on_update: F,
    ) -> EpisodeStats {
        let mut ep = self.start_episode(mdp, total_episodes);
        loop {
            let (update, done) = self.step(mdp, &mut ep);
            on_update(&update);
            if let Some(stats) = done {
                return stats;
            }
        }
    }

    /// Starts an episode of `total_episodes` for [`step`](Self::step): the agent at the start
    /// state with its first action chosen. Stepping an episode to its end changes the learner
    /// exactly as one [`run_episode`](Self::run_episode) call would (same Q-table, same random
    /// stream), so a paused-and-stepped run matches an unattended one.
    pub fn start_episode<M: TabularMdp>(&mut self, mdp: &M, total_episodes: u64) -> EpisodeCursor {
        let exploration = self.exploration.value_at(self.episodes, total_episodes);
        let state = mdp.start();
        let action = self.select(state, exploration);
        EpisodeCursor {
            state,
            action,
            exploration,
            length: 0,
            ret: 0.0,
            discounted: 0.0,
            discount: 1.0,
        }
    }

    /// Takes one step of the episode `ep` (at least one step is always taken, so `mdp.max_steps()`
    /// must be >= 1) and applies its TD update. Returns the update and, when this step ended the
    /// episode (terminal state or step limit), the episode's statistics; the cursor must not be
    /// stepped after that.
    #[inline]
    pub fn step<M: TabularMdp>(
        &mut self,
        mdp: &M,
        ep: &mut EpisodeCursor,
    ) -> (Update, Option<EpisodeStats>) {
        let gamma = mdp.gamma();
        let (s, a, param) = (ep.state, ep.action, ep.exploration);
        let t = *mdp.sample(s, a, unit_f64(&mut self.rng));
        let next = t.next as usize;
        ep.record(t.reward, gamma);
        let terminal = mdp.is_terminal(next);
        // SARSA picks a' before its update, Q-learning after it, so that its choice sees the
        // freshly updated row when s' == s.
        let next_a = if self.algo == TabularAlgo::Sarsa && !terminal {
            Some(self.select(next, param))
        } else {
            None
        };
        let (bootstrap, next_scan) = self.bootstrap(next, terminal, next_a);
        let (before, after) = self.td_update(s, a, t.reward + gamma * bootstrap);
        let update = Update {
            s,
            a,
            reward: t.reward,
            next,
            before,
            after,
        };
        ep.state = next;
        if !terminal {
            ep.action = self.next_action(s, next, param, next_a, next_scan);
        }
        let done = terminal || ep.length >= mdp.max_steps();
        (update, done.then(|| self.finish_episode(ep, terminal)))
    }

    /// The value of the state `next` that the update bootstraps from: 0 if it is terminal,
    /// `Q(s', a')` of SARSA's chosen `a'`, else the row's maximum (Q-learning), whose scan is
    /// returned too for [`next_action`](Self::next_action) to reuse.
    #[inline]
    fn bootstrap(
        &self,
        next: usize,
        terminal: bool,
        next_a: Option<usize>,
    ) -> (f64, Option<(f64, usize, usize)>) {
        let na = self.n_actions;
        if terminal {
            return (0.0, None);
        }
        match next_a {
            Some(x) => (self.q[next * na + x], None),
            None => {
                let sc = scan(&self.q[next * na..(next + 1) * na]);
                (sc.0, Some(sc))
            }
        }
    }

    /// Moves `Q(s, a)` towards the TD target `target`: `Q += alpha * (target - Q)`, with the
    /// pair's (and the state's) visit counted first, as the Robbins-Monro step size needs.
    /// Returns Q(s, a) before and after.
    #[inline]
    fn td_update(&mut self, s: usize, a: usize, target: f64) -> (f64, f64) {
        let idx = s * self.n_actions + a;
        self.visits[idx] = self.visits[idx].saturating_add(1);
        self.state_visits[s] = self.state_visits[s].saturating_add(1);
        let alpha = match self.learner.step_size {
            StepSize::Constant => self.learner.alpha,
            StepSize::RobbinsMonro => (self.visits[idx] as f64).powf(-self.learner.omega),
        };
        let before = self.q[idx];
        let after = before + alpha * (target - before);
        self.q[idx] = after;
        (before, after)
    }

    /// The action for the state `next` (not terminal) entered from `s`: SARSA's, chosen before
    /// the update; otherwise chosen now, after it.
    #[inline]
    fn next_action(
        &mut self,
        s: usize,
        next: usize,
        param: f64,
        next_a: Option<usize>,
        next_scan: Option<(f64, usize, usize)>,
    ) -> usize {
        match (next_a, next_scan) {
            (Some(x), _) => x,
            // Q-learning with epsilon-greedy: reuse the scan of the next row (the hot path)
            // unless the update just changed that very row (a bump into a wall, s' == s).
            (None, Some(sc))
                if self.exploration.strategy == Exploration::EpsilonGreedy && next != s =>
            {
                if unit_f64(&mut self.rng) < param {
                    below(&mut self.rng, self.n_actions)
                } else {
                    self.break_ties(next, sc)
                }
            }
            _ => self.select(next, param),
        }
    }

    /// Counts the episode `ep`, which has just ended in `ep.state` (a terminal state if
    /// `terminal`, else at the step limit), and returns its statistics.
    fn finish_episode(&mut self, ep: &EpisodeCursor, terminal: bool) -> EpisodeStats {
        self.episodes += 1;
        self.steps += ep.length;
        EpisodeStats {
            ret: ep.ret,
            discounted: ep.discounted,
            length: ep.length,
            end: if terminal {
                EpisodeEnd::Terminated
            } else {
                EpisodeEnd::Truncated
            },
            last_state: ep.state,
            exploration: ep.exploration,
        }
    }
}

impl EpisodeCursor {
    /// Adds one step's `reward` to the episode's length, return and discounted return (the
    /// discount `gamma^t` advancing after it is applied).
    #[inline]
    fn record(&mut self, reward: f64, gamma: f64) {
        self.length += 1;
        self.ret += reward;
        self.discounted += self.discount * reward;
        self.discount *= gamma;
    }
}

#[cfg(test)]
mod stepwise_tests {
    use super::*;
    use metarl_core::tabular::Transition;

    /// A 1-D corridor 0..n with the goal at n-1; action 1 moves right, 0 left; moves slip
    /// (stay put) with probability 0.3 so both outcome branches and wall bumps occur.
    struct Corridor {
        n: usize,
        out: Vec<[Transition; 2]>,
    }

    impl Corridor {
        fn new(n: usize) -> Self {
            let mut out = Vec::new();
            for s in 0..n {
                for a in 0..2 {
                    let to = if a == 1 {
                        (s + 1).min(n - 1)
                    } else {
                        s.saturating_sub(1)
                    };
                    let r = |x: usize| if x == n - 1 { 1.0 } else { -0.01 };
                    out.push([
                        Transition {
                            next: to as u32,
                            prob: 0.7,
                            reward: r(to),
                        },
                        Transition {
                            next: s as u32,
                            prob: 0.3,
                            reward: r(s),
                        },
                    ]);
                }
            }
            Corridor { n, out }
        }
    }

    impl TabularMdp for Corridor {
        fn n_states(&self) -> usize {
            self.n
        }
        fn n_actions(&self) -> usize {
            2
        }
        fn start(&self) -> usize {
            0
        }
        fn is_terminal(&self, s: usize) -> bool {
            s == self.n - 1
        }
        fn gamma(&self) -> f64 {
            0.9
        }
        fn max_steps(&self) -> u64 {
            12
        }
        fn transitions(&self, s: usize, a: usize) -> &[Transition] {
            &self.out[s * 2 + a]
        }
        fn sample(&self, s: usize, a: usize, u: f64) -> &Transition {
            &self.out[s * 2 + a][(u >= 0.7) as usize]
        }
    }

    fn learner(algo: TabularAlgo, strategy: Exploration, mdp: &Corridor) -> TabularLearner {
        let exploration = ExplorationConfig {
            strategy,
            ..ExplorationConfig::default()
        };
        TabularLearner::new(mdp, algo, LearnerConfig::default(), exploration, 7).unwrap()
    }

    #[test]
    fn stepping_matches_run_episode_bit_for_bit() {
        let mdp = Corridor::new(6);
        for algo in [TabularAlgo::QLearning, TabularAlgo::Sarsa] {
            for strategy in [
                Exploration::EpsilonGreedy,
                Exploration::Boltzmann,
                Exploration::Ucb,
            ] {
                let mut whole = learner(algo, strategy, &mdp);
                let mut stepped = whole.clone();
                let (mut truncated, mut terminated) = (0, 0);
                for _ in 0..300 {
                    let mut seen = Vec::new();
                    let a = whole.run_episode(&mdp, 300, |u| seen.push(*u));
                    let mut ep = stepped.start_episode(&mdp, 300);
                    let mut stepped_updates = Vec::new();
                    let b = loop {
                        let (u, done) = stepped.step(&mdp, &mut ep);
                        stepped_updates.push(u);
                        if let Some(st) = done {
                            break st;
                        }
                    };
                    assert_eq!(a, b, "{algo:?} {strategy:?}");
                    assert_eq!(seen, stepped_updates);
                    match a.end {
                        EpisodeEnd::Truncated => truncated += 1,
                        EpisodeEnd::Terminated => terminated += 1,
                    }
                }
                assert_eq!(whole.q(), stepped.q());
                assert_eq!(whole.visits(), stepped.visits());
                assert_eq!(
                    (whole.episodes(), whole.steps()),
                    (stepped.episodes(), stepped.steps())
                );
                // Both endings were exercised, so the truncation path is covered too.
                assert!(
                    truncated > 0 && terminated > 0,
                    "{algo:?} {strategy:?}: {truncated} {terminated}"
                );
            }
        }
    }

    #[test]
    fn schedules_move_from_start_to_end_as_documented() {
        // The default: epsilon 1.0 -> 0.01, exponentially, over the first half of the run.
        let d = ExplorationConfig::default();
        assert_eq!((d.epsilon_start, d.epsilon_end), (1.0, 0.01));
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let at = |c: &ExplorationConfig, e| c.value_at(e, 1000);
        assert_eq!(at(&d, 0), 1.0);
        assert!(close(at(&d, 250), 0.1), "{}", at(&d, 250)); // halfway: sqrt(1.0 * 0.01)
        assert!(close(at(&d, 500), 0.01));
        assert!(
            close(at(&d, 999), 0.01),
            "stays at the end value after the decay period"
        );
        let lin = ExplorationConfig {
            schedule: Decay::Linear,
            ..d.clone()
        };
        assert_eq!(at(&lin, 0), 1.0);
        assert!(close(at(&lin, 250), 0.505));
        assert!(close(at(&lin, 700), 0.01));
        let constant = ExplorationConfig {
            schedule: Decay::Constant,
            epsilon_start: 0.2,
            ..d.clone()
        };
        assert!([0, 250, 999].iter().all(|e| at(&constant, *e) == 0.2));
        // Boltzmann follows the same schedule with the temperatures.
        let boltz = ExplorationConfig {
            strategy: Exploration::Boltzmann,
            temperature_start: 2.0,
            temperature_end: 0.02,
            ..d
        };
        assert_eq!(at(&boltz, 0), 2.0);
        assert!(close(at(&boltz, 250), 0.2));
    }

    /// Replays every update against a shadow copy of the table and returns, per update, the
    /// step size it used: (Q' - Q) / (target - Q) with the Q-learning target
    /// r + gamma max_a' Q(s', a') (0 after a terminal), and the pair's visit count.
    fn observed_steps(learner: LearnerConfig) -> Vec<(f64, u64)> {
        let mdp = Corridor::new(4);
        let mut l = TabularLearner::new(
            &mdp,
            TabularAlgo::QLearning,
            learner.clone(),
            ExplorationConfig::default(),
            3,
        )
        .unwrap();
        let mut q = [learner.initial_q; 4 * 2];
        let mut visits = [0u64; 4 * 2];
        let mut out = Vec::new();
        for _ in 0..50 {
            l.run_episode(&mdp, 50, |u| {
                let boot = if mdp.is_terminal(u.next) {
                    0.0
                } else {
                    q[u.next * 2].max(q[u.next * 2 + 1])
                };
                let target = u.reward + mdp.gamma() * boot;
                let i = u.s * 2 + u.a;
                assert_eq!(
                    u.before.to_bits(),
                    q[i].to_bits(),
                    "the shadow table agrees"
                );
                visits[i] += 1;
                // Far enough from the target for the ratio to be exact to ~1e-10.
                if (target - u.before).abs() > 1e-6 {
                    out.push(((u.after - u.before) / (target - u.before), visits[i]));
                }
                q[i] = u.after;
            });
        }
        assert_eq!(l.q(), &q[..]);
        out
    }

    #[test]
    fn step_sizes_are_constant_or_robbins_monro() {
        let constant = observed_steps(LearnerConfig::default());
        assert!(constant.len() > 50);
        for (alpha, _) in &constant {
            assert!((alpha - 0.1).abs() < 1e-9, "{alpha}");
        }
        let rm = observed_steps(LearnerConfig {
            step_size: StepSize::RobbinsMonro,
            omega: 0.8,
            ..LearnerConfig::default()
        });
        // Step n of a pair is 1 / n^0.8: 1 on the first visit (Q jumps to the target), then
        // decaying with the pair's own count.
        assert!(rm.iter().any(|(_, n)| *n == 1) && rm.iter().any(|(_, n)| *n > 20));
        for (alpha, n) in &rm {
            let want = (*n as f64).powf(-0.8);
            assert!((alpha - want).abs() < 1e-9, "visit {n}: {alpha} vs {want}");
        }
    }
}
