//! Vectorised environments: N copies of an environment stepped in lock-step over a small pool
//! of worker threads, with contiguous output buffers for the learner.
//!
//! Determinism: copy `i` is reset with `derive_seed(seed, &[i])` and afterwards continues its own
//! random stream on auto-reset; episode statistics and errors are gathered in env order. No
//! result depends on the number of threads or on scheduling.

use crate::env::{ActionRef, Env, check_action};
use crate::{Error, Result, Space, Task, derive_seed};
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A batch of actions, one per copy, in copy order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Actions<'a> {
    /// One index per copy, for discrete action spaces.
    Discrete(&'a [usize]),
    /// `num_envs * action_dim` values, row-major (copy `i` owns `[i * d, (i + 1) * d)`).
    Continuous(&'a [f32]),
}

impl<'a> Actions<'a> {
    /// Copy `i`'s action, for an action dimension `ad` (ignored for discrete batches).
    fn copy(self, i: usize, ad: usize) -> ActionRef<'a> {
        match self {
            Actions::Discrete(a) => ActionRef::Discrete(a[i]),
            Actions::Continuous(a) => ActionRef::Continuous(&a[i * ad..(i + 1) * ad]),
        }
    }
}

/// An owned batch of actions, one row per copy or sample: what a policy returns and what
/// rollout buffers store. [`ActionBatch::as_actions`] lends it to [`VecEnv::step`].
#[derive(Clone, Debug, PartialEq)]
pub enum ActionBatch {
    /// `rows * act_dim` values, row-major.
    Continuous(Vec<f32>),
    /// One index per row.
    Discrete(Vec<usize>),
}

impl ActionBatch {
    /// Number of values per row (`act_dim` for continuous, 1 for discrete).
    pub fn width(&self, rows: usize) -> usize {
        match self {
            ActionBatch::Continuous(a) => a.len() / rows.max(1),
            ActionBatch::Discrete(_) => 1,
        }
    }

    /// The batch as borrowed [`Actions`].
    pub fn as_actions(&self) -> Actions<'_> {
        match self {
            ActionBatch::Continuous(a) => Actions::Continuous(a),
            ActionBatch::Discrete(a) => Actions::Discrete(a),
        }
    }
}

/// One finished episode of one copy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Index of the copy that ran the episode.
    pub env: usize,
    /// Undiscounted sum of the rewards the copy reported.
    pub episode_return: f64,
    /// Number of steps.
    pub length: usize,
    /// Whether the task's success criterion held after any step of the episode.
    pub success: bool,
    /// Whether the episode ended by truncation (time limit) rather than termination.
    pub truncated: bool,
}

/// Running totals of the episode in progress in one copy.
#[derive(Clone, Copy, Debug, Default)]
struct Tracker {
    ret: f64,
    len: usize,
    success: bool,
}

/// Everything a step writes for one copy besides its observation. Aligned to two cache lines
/// so that copies stepped by different threads never write to the same line (on this kind of
/// VM a cache line moving between cores costs a microsecond or more); the caller gathers the
/// slots into the contiguous arrays after each step.
#[repr(align(128))]
#[derive(Debug, Default)]
struct Slot {
    reward: f64,
    terminated: bool,
    truncated: bool,
    success: bool,
    has_final: bool,
    tracker: Tracker,
    finished: Option<EpisodeStats>,
    error: Option<Error>,
}

/// Mutable views of the buffers of a contiguous range of copies; splitting it hands disjoint
/// ranges to different threads without locks.
struct Lanes<'a, E> {
    envs: &'a mut [E],
    obs: &'a mut [f32],
    final_obs: &'a mut [f32],
    slots: &'a mut [Slot],
}

/// The buffers of one copy.
struct Lane<'a, E> {
    env: &'a mut E,
    obs: &'a mut [f32],
    final_obs: &'a mut [f32],
    slot: &'a mut Slot,
}

type LaneFn<'f, E> = dyn Fn(usize, &mut Lane<'_, E>) -> Result<()> + Sync + 'f;

impl<'a, E> Lanes<'a, E> {
    fn len(&self) -> usize {
        self.envs.len()
    }

    fn split_at(self, k: usize, d: usize) -> (Self, Self) {
        let (envs_a, envs_b) = self.envs.split_at_mut(k);
        let (obs_a, obs_b) = self.obs.split_at_mut(k * d);
        let (fin_a, fin_b) = self.final_obs.split_at_mut(k * d);
        let (s_a, s_b) = self.slots.split_at_mut(k);
        (
            Lanes {
                envs: envs_a,
                obs: obs_a,
                final_obs: fin_a,
                slots: s_a,
            },
            Lanes {
                envs: envs_b,
                obs: obs_b,
                final_obs: fin_b,
                slots: s_b,
            },
        )
    }

    /// One [`Lane`] per copy of the range, in order.
    fn into_lanes(self, d: usize) -> impl Iterator<Item = Lane<'a, E>> {
        self.envs
            .iter_mut()
            .zip(self.obs.chunks_mut(d.max(1)))
            .zip(self.final_obs.chunks_mut(d.max(1)))
            .zip(self.slots.iter_mut())
            .map(|(((env, obs), final_obs), slot)| Lane {
                env,
                obs,
                final_obs,
                slot,
            })
    }

    /// Runs `f` on every copy of the range in order, storing each copy's error in its slot.
    fn run(self, start: usize, d: usize, f: &LaneFn<'_, E>) {
        for (j, mut lane) in self.into_lanes(d).enumerate() {
            let r = f(start + j, &mut lane);
            lane.slot.error = r.err();
        }
    }
}

/// N copies of an environment stepped together.
///
/// After [`VecEnv::step`], [`VecEnv::obs`] holds the next observation of every copy; a copy
/// whose episode ended was reset at once, so its row is the first observation of the new
/// episode and the last observation of the finished one is in [`VecEnv::final_obs`] (needed to
/// bootstrap the value of a truncated episode).
pub struct VecEnv<E: Env = Box<dyn Env>> {
    envs: Vec<E>,
    observation_space: Space,
    action_space: Space,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    has_final: Vec<bool>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    success: Vec<bool>,
    slots: Vec<Slot>,
    episodes: Vec<EpisodeStats>,
    blocks: usize,
    // `blocks - 1` workers: the calling thread runs the last block itself, which saves one
    // hand-off per step; `None` when everything runs on the caller.
    pool: Option<rayon::ThreadPool>,
    needs_reset: bool,
}

impl<E: Env> VecEnv<E> {
    /// Wraps `envs` (at least one; all with the same spaces), stepped over `threads` threads
    /// (at least 1; more threads than copies are not used).
    pub fn new(envs: Vec<E>, threads: usize) -> Result<Self> {
        crate::limits::in_range("num_envs", envs.len(), 1, crate::limits::MAX_ENV_COPIES)?;
        crate::limits::in_range("threads", threads, 1, crate::limits::MAX_THREADS)?;
        let first = &envs[0];
        let observation_space = first.observation_space().clone();
        let action_space = first.action_space().clone();
        for (i, e) in envs.iter().enumerate().skip(1) {
            if e.observation_space() != &observation_space || e.action_space() != &action_space {
                return Err(Error::Usage(format!(
                    "environment copy {i} (`{}`) has different spaces from copy 0 (`{}`); \
                     every copy of a VecEnv must have the same observation and action spaces",
                    e.name(),
                    first.name()
                )));
            }
        }
        let n = envs.len();
        let obs_dim = observation_space.flat_dim();
        let act_dim = action_space.flat_dim();
        let blocks = threads.min(n);
        let pool = if blocks > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(blocks - 1)
                .thread_name(|i| format!("metarl-vecenv-{i}"))
                .build()
                .map_err(|e| Error::Other(format!("cannot start VecEnv worker threads: {e}")))?;
            Some(pool)
        } else {
            None
        };
        Ok(VecEnv {
            envs,
            observation_space,
            action_space,
            obs_dim,
            act_dim,
            obs: vec![0.0; n * obs_dim],
            final_obs: vec![0.0; n * obs_dim],
            has_final: vec![false; n],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            success: vec![false; n],
            slots: (0..n).map(|_| Slot::default()).collect(),
            episodes: Vec::new(),
            blocks,
            pool,
            needs_reset: true,
        })
    }

    /// Builds `n` copies with `make(i)` and wraps them as [`VecEnv::new`] does.
    pub fn from_fn(n: usize, threads: usize, make: impl FnMut(usize) -> Result<E>) -> Result<Self> {
        // Checked before the copies are built: a billion of them would exhaust memory first.
        crate::limits::in_range("num_envs", n, 1, crate::limits::MAX_ENV_COPIES)?;
        let envs = (0..n).map(make).collect::<Result<Vec<_>>>()?;
        Self::new(envs, threads)
    }

    /// Number of copies.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Number of threads actually used (at most the number of copies).
    pub fn threads(&self) -> usize {
        self.blocks
    }

    /// The observation space of one copy.
    pub fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    /// The action space of one copy.
    pub fn action_space(&self) -> &Space {
        &self.action_space
    }

    /// Length of one copy's observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Length of one copy's action (1 for discrete spaces).
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The copies, in order.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// The copies, mutably (e.g. to read or set a wrapper's statistics).
    pub fn envs_mut(&mut self) -> &mut [E] {
        &mut self.envs
    }

    /// Switches copy `i` to `task`; call [`VecEnv::reset`] to start episodes on it.
    pub fn set_task(&mut self, i: usize, task: &Task) -> Result<()> {
        let n = self.envs.len();
        let env = self
            .envs
            .get_mut(i)
            .ok_or_else(|| Error::invalid("env index", i, format!("0..{n}")))?;
        env.set_task(task)
    }

    /// Gives copy `i` the task `tasks[i]` (one task per copy).
    pub fn set_tasks(&mut self, tasks: &[Task]) -> Result<()> {
        if tasks.len() != self.envs.len() {
            return Err(Error::invalid(
                "tasks",
                format!("{} tasks", tasks.len()),
                format!("one task per environment copy ({})", self.envs.len()),
            ));
        }
        for (env, task) in self.envs.iter_mut().zip(tasks) {
            env.set_task(task)?;
        }
        Ok(())
    }

    /// The task of every copy, in order.
    pub fn tasks(&self) -> Vec<Task> {
        self.envs.iter().map(|e| e.task()).collect()
    }

    /// Resets every copy, copy `i` with the seed `derive_seed(seed, &[i])`. Episodes in
    /// progress are dropped without statistics; finished ones stay drainable.
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        let seeds: Vec<Option<u64>> = (0..self.envs.len())
            .map(|i| Some(derive_seed(seed, &[i as u64])))
            .collect();
        self.reset_each(&seeds)
    }

    /// Resets every copy, copy `i` with `seeds[i]` as it is (`None` continues the copy's own
    /// random stream, as [`Env::reset`] does), so copy `i` starts exactly as one environment
    /// reset with that seed. Gymnasium's `reset(seed=[...])` of a vector env. Episodes in
    /// progress are dropped without statistics; finished ones stay drainable.
    pub fn reset_each(&mut self, seeds: &[Option<u64>]) -> Result<()> {
        let n = self.envs.len();
        if seeds.len() != n {
            return Err(Error::invalid(
                "seeds",
                format!("{} seeds", seeds.len()),
                format!("one seed (or None) for each of the {n} copies"),
            ));
        }
        let d = self.obs_dim;
        let f = move |i: usize, lane: &mut Lane<'_, E>| -> Result<()> {
            *lane.slot = Slot::default();
            lane.env.reset(seeds[i], lane.obs)
        };
        self.dispatch(d, &f);
        let r = self.gather("reset");
        self.needs_reset = r.is_err();
        r
    }

    /// Steps every copy with its action. Copies whose episode ends are reset (continuing their
    /// own random streams) and their statistics queued for [`VecEnv::drain_episodes`].
    ///
    /// Actions outside the action space (wrong length, NaN, index out of range) are refused
    /// before any copy steps, leaving the batch as it was. An error from a copy's own step is
    /// returned (the lowest copy index wins); the batch is then in an unknown state and
    /// [`VecEnv::reset`] must be called before stepping again.
    pub fn step(&mut self, actions: Actions<'_>) -> Result<()> {
        if self.needs_reset {
            return Err(Error::Usage(
                "VecEnv::step called before reset (or after an error): call reset(seed) first"
                    .into(),
            ));
        }
        self.check_batch(actions)?;
        let ad = self.act_dim;
        let d = self.obs_dim;
        let f = move |i: usize, lane: &mut Lane<'_, E>| -> Result<()> {
            let info = lane.env.step(actions.copy(i, ad), lane.obs)?;
            let s = &mut *lane.slot;
            s.reward = info.reward;
            s.terminated = info.terminated;
            s.truncated = info.truncated;
            s.success = info.success;
            s.tracker.ret += info.reward;
            s.tracker.len += 1;
            s.tracker.success |= info.success;
            s.has_final = info.done();
            if info.done() {
                lane.final_obs.copy_from_slice(lane.obs);
                s.finished = Some(EpisodeStats {
                    env: i,
                    episode_return: s.tracker.ret,
                    length: s.tracker.len,
                    success: s.tracker.success,
                    truncated: info.truncated && !info.terminated,
                });
                s.tracker = Tracker::default();
                lane.env.reset(None, lane.obs)?;
            }
            Ok(())
        };
        self.dispatch(d, &f);
        let r = self.gather("step");
        if r.is_err() {
            self.needs_reset = true;
        }
        r
    }

    /// Refuses a batch of the wrong length or kind, or with any bad action, before any copy
    /// moves.
    fn check_batch(&self, actions: Actions<'_>) -> Result<()> {
        let n = self.envs.len();
        let ad = self.act_dim;
        match (&self.action_space, actions) {
            (Space::Discrete { .. }, Actions::Discrete(a)) if a.len() == n => {}
            (Space::Box { .. }, Actions::Continuous(a)) if a.len() == n * ad => {}
            (space, a) => {
                let got = match a {
                    Actions::Discrete(x) => format!("{} discrete indices", x.len()),
                    Actions::Continuous(x) => format!("{} continuous values", x.len()),
                };
                let want = match space {
                    Space::Discrete { .. } => format!("{n} discrete indices (one per copy)"),
                    Space::Box { .. } => {
                        format!("{} continuous values ({n} copies x {ad})", n * ad)
                    }
                };
                return Err(Error::InvalidAction(format!("got {got}, expected {want}")));
            }
        }
        // Every action is checked before any copy moves: a bad one (NaN, out of range) is
        // refused with the batch untouched, so stepping can go on as with a single env. One
        // pass over the whole batch first (this sits in every step of the fastest envs); the
        // per-copy check only runs to name the culprit.
        let all_fine = match (&self.action_space, actions) {
            (Space::Discrete { n }, Actions::Discrete(a)) => a.iter().all(|&i| i < *n),
            (_, Actions::Continuous(a)) => a.iter().all(|x| x.is_finite()),
            _ => false,
        };
        if !all_fine {
            for i in 0..n {
                check_action(&self.action_space, actions.copy(i, ad))
                    .map_err(|e| prefix_error(e, &format!("environment copy {i} (step)")))?;
            }
        }
        Ok(())
    }

    /// Observations of all copies, `[num_envs * obs_dim]`, row-major.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The observation row of copy `i`.
    pub fn obs_of(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Rewards of the last step, one per copy.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// Whether each copy's last step reached a terminal state (do not bootstrap).
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// Whether each copy's last step was cut short (bootstrap from [`VecEnv::final_obs`]).
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// Whether each copy's success criterion held after the last step.
    pub fn successes(&self) -> &[bool] {
        &self.success
    }

    /// Whether each copy finished an episode at the last step (terminated or truncated).
    pub fn dones(&self) -> impl Iterator<Item = bool> + '_ {
        self.terminated
            .iter()
            .zip(&self.truncated)
            .map(|(a, b)| *a || *b)
    }

    /// Whether each copy's [`VecEnv::final_obs`] row is valid (its episode ended at the last
    /// step).
    pub fn has_final_obs(&self) -> &[bool] {
        &self.has_final
    }

    /// The last observation of the episode copy `i` finished at the last step, if it did.
    pub fn final_obs(&self, i: usize) -> Option<&[f32]> {
        self.has_final
            .get(i)
            .copied()
            .unwrap_or(false)
            .then(|| &self.final_obs[i * self.obs_dim..(i + 1) * self.obs_dim])
    }

    /// The whole final-observation buffer, `[num_envs * obs_dim]`; rows are meaningful only
    /// where [`VecEnv::has_final_obs`] is set.
    pub fn final_obs_buffer(&self) -> &[f32] {
        &self.final_obs
    }

    /// Takes the statistics of every episode finished since the last call, in the order they
    /// finished (by step, then by copy index).
    pub fn drain_episodes(&mut self) -> Vec<EpisodeStats> {
        std::mem::take(&mut self.episodes)
    }

    /// Number of finished episodes waiting in [`VecEnv::drain_episodes`].
    pub fn pending_episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Everything needed to continue this batch exactly where it is: every copy's
    /// [`Env::save_state`], the current observations, the running episode totals and the
    /// finished episodes not yet drained. Fails if a copy cannot save its state.
    pub fn snapshot(&self) -> Result<VecEnvSnapshot> {
        let envs = self
            .envs
            .iter()
            .enumerate()
            .map(|(i, e)| {
                e.save_state()
                    .map(|b| hex_encode(&b))
                    .map_err(|err| prefix_error(err, &format!("environment copy {i} (snapshot)")))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(VecEnvSnapshot {
            num_envs: self.envs.len(),
            obs_dim: self.obs_dim,
            envs,
            obs: self.obs.iter().map(|x| x.to_bits()).collect(),
            trackers: self
                .slots
                .iter()
                .map(|s| (s.tracker.ret.to_bits(), s.tracker.len, s.tracker.success))
                .collect(),
            episodes: self.episodes.clone(),
            needs_reset: self.needs_reset,
        })
    }

    /// Restores a [`VecEnv::snapshot`] into a batch built the same way (same environments,
    /// same number of copies; the number of threads may differ).
    pub fn restore(&mut self, snap: &VecEnvSnapshot) -> Result<()> {
        let n = self.envs.len();
        if snap.num_envs != n || snap.obs_dim != self.obs_dim {
            return Err(Error::Usage(format!(
                "VecEnv snapshot of {} copies with {}-D observations cannot be restored into \
                 {n} copies with {}-D observations",
                snap.num_envs, snap.obs_dim, self.obs_dim
            )));
        }
        if snap.envs.len() != n || snap.trackers.len() != n || snap.obs.len() != self.obs.len() {
            return Err(Error::Usage(
                "VecEnv snapshot is inconsistent (lengths differ)".into(),
            ));
        }
        for (i, (env, state)) in self.envs.iter_mut().zip(&snap.envs).enumerate() {
            let bytes = hex_decode(state).ok_or_else(|| {
                Error::Usage(format!("VecEnv snapshot: state of copy {i} is not hex"))
            })?;
            env.load_state(&bytes)
                .map_err(|e| prefix_error(e, &format!("environment copy {i} (restore)")))?;
        }
        for (o, b) in self.obs.iter_mut().zip(&snap.obs) {
            *o = f32::from_bits(*b);
        }
        for (slot, &(ret, len, success)) in self.slots.iter_mut().zip(&snap.trackers) {
            *slot = Slot::default();
            slot.tracker = Tracker {
                ret: f64::from_bits(ret),
                len,
                success,
            };
        }
        self.has_final.fill(false);
        self.episodes = snap.episodes.clone();
        self.needs_reset = snap.needs_reset;
        Ok(())
    }

    /// Copies the slots into the contiguous arrays and the episode queue, in copy order (so
    /// nothing depends on which thread finished first), and returns the first error.
    fn gather(&mut self, what: &str) -> Result<()> {
        let mut first_error = None;
        for (i, slot) in self.slots.iter_mut().enumerate() {
            self.rewards[i] = slot.reward;
            self.terminated[i] = slot.terminated;
            self.truncated[i] = slot.truncated;
            self.success[i] = slot.success;
            self.has_final[i] = slot.has_final;
            if let Some(ep) = slot.finished.take() {
                self.episodes.push(ep);
            }
            if let Some(e) = slot.error.take() {
                first_error.get_or_insert((i, e));
            }
        }
        match first_error {
            None => Ok(()),
            Some((i, e)) => Err(prefix_error(e, &format!("environment copy {i} ({what})"))),
        }
    }

    /// Runs `f` on every copy. Thread `b` owns the `b`-th contiguous block of copies and steps
    /// them first (so a copy's simulator state stays in one core's cache); a thread whose
    /// block is done takes unclaimed copies from the other blocks, so one slow copy (an Ant
    /// step with many contacts) does not leave the other core idle until the lock-step ends.
    /// Every copy is claimed exactly once through its block's counter, and nothing a copy
    /// computes depends on the thread that runs it.
    fn dispatch(&mut self, d: usize, f: &LaneFn<'_, E>) {
        let lanes = Lanes {
            envs: &mut self.envs,
            obs: &mut self.obs,
            final_obs: &mut self.final_obs,
            slots: &mut self.slots,
        };
        let blocks = self.blocks;
        let Some(pool) = &self.pool else {
            return lanes.run(0, d, f);
        };
        let n = lanes.len();
        let (base, extra) = (n / blocks, n % blocks);
        let mut queues = Vec::with_capacity(blocks);
        let mut rest = lanes;
        let mut start = 0;
        for b in 0..blocks {
            let size = base + usize::from(b < extra);
            let (head, tail) = rest.split_at(size, d);
            queues.push(Queue::new(start, head.into_lanes(d)));
            rest = tail;
            start += size;
        }
        let queues = &queues;
        let work = move |own: usize| {
            for k in 0..blocks {
                let q = &queues[(own + k) % blocks];
                while let Some((i, mut lane)) = q.claim() {
                    let r = f(i, &mut lane);
                    lane.slot.error = r.err();
                }
            }
        };
        pool.in_place_scope(|scope| {
            for b in 0..blocks - 1 {
                scope.spawn(move |_| work(b));
            }
            work(blocks - 1);
        });
    }
}

/// The copies of one block, claimed one at a time by whichever thread gets there first.
struct Queue<'a, E> {
    start: usize,
    next: AtomicUsize,
    lanes: Vec<Mutex<Option<Lane<'a, E>>>>,
}

impl<'a, E> Queue<'a, E> {
    fn new(start: usize, lanes: impl Iterator<Item = Lane<'a, E>>) -> Self {
        Queue {
            start,
            next: AtomicUsize::new(0),
            lanes: lanes.map(|l| Mutex::new(Some(l))).collect(),
        }
    }

    /// The next unclaimed copy (its global index and buffers), or `None` when all are taken.
    fn claim(&self) -> Option<(usize, Lane<'a, E>)> {
        let j = self.next.fetch_add(1, Ordering::Relaxed);
        let slot = self.lanes.get(j)?;
        // The counter hands out each index once, so this lock is never contended.
        let lane = slot.lock().unwrap_or_else(|e| e.into_inner()).take()?;
        Some((self.start + j, lane))
    }
}

/// A saved [`VecEnv`] (see [`VecEnv::snapshot`]): plain serialisable data, with floats as
/// bit patterns so that a JSON round trip restores the same bits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VecEnvSnapshot {
    /// Number of copies.
    pub num_envs: usize,
    /// Observation length of one copy.
    pub obs_dim: usize,
    /// Each copy's saved state, hex-encoded.
    pub envs: Vec<String>,
    /// Current observations as `f32` bit patterns.
    pub obs: Vec<u32>,
    /// Per copy: return so far (`f64` bits), length so far, success so far.
    pub trackers: Vec<(u64, usize, bool)>,
    /// Finished episodes not yet drained.
    pub episodes: Vec<EpisodeStats>,
    /// Whether the batch must be reset before it steps again.
    pub needs_reset: bool,
}

fn hex_encode(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[usize::from(b >> 4)] as char);
        s.push(DIGITS[usize::from(b & 15)] as char);
    }
    s
}

fn hex_decode(s: &str) -> Option<Vec<u8>> {
    let digit = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let b = s.as_bytes();
    if !b.len().is_multiple_of(2) {
        return None;
    }
    b.chunks_exact(2)
        .map(|p| Some(digit(p[0])? << 4 | digit(p[1])?))
        .collect()
}

/// Adds which copy failed to an error message, keeping the variant (and so its exit code).
fn prefix_error(e: Error, context: &str) -> Error {
    match e {
        Error::InvalidAction(m) => Error::InvalidAction(format!("{context}: {m}")),
        Error::Usage(m) => Error::Usage(format!("{context}: {m}")),
        Error::Other(m) => Error::Other(format!("{context}: {m}")),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::StepInfo;
    use crate::rng::{Rng, rng_from, unit_f64};

    /// A 1-D random walk: obs = [position, step count]; the reset position is drawn from the
    /// env's stream, so seeding mistakes show up in the observations.
    struct Walk {
        rng: Rng,
        pos: f32,
        t: usize,
        limit: usize,
        goal: f32,
        obs_space: Space,
        act_space: Space,
    }

    impl Walk {
        fn new(limit: usize) -> Self {
            Walk {
                rng: rng_from(0),
                pos: 0.0,
                t: 0,
                limit,
                goal: 3.0,
                obs_space: Space::uniform_box(2, f32::NEG_INFINITY, f32::INFINITY),
                act_space: Space::uniform_box(1, -1.0, 1.0),
            }
        }
    }

    impl Env for Walk {
        fn name(&self) -> &str {
            "walk"
        }
        fn observation_space(&self) -> &Space {
            &self.obs_space
        }
        fn action_space(&self) -> &Space {
            &self.act_space
        }
        fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
            if let Some(s) = seed {
                self.rng = rng_from(s);
            }
            self.pos = unit_f64(&mut self.rng) as f32;
            self.t = 0;
            obs.copy_from_slice(&[self.pos, 0.0]);
            Ok(())
        }
        fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
            crate::env::check_action(&self.act_space, action)?;
            let ActionRef::Continuous(a) = action else {
                unreachable!()
            };
            self.pos += a[0];
            self.t += 1;
            obs.copy_from_slice(&[self.pos, self.t as f32]);
            let success = self.pos >= self.goal;
            Ok(StepInfo {
                reward: f64::from(a[0]),
                terminated: success,
                truncated: !success && self.t >= self.limit,
                success,
                unstable: false,
            })
        }
        fn set_task(&mut self, task: &Task) -> Result<()> {
            match task {
                Task::Goal { position } if position.len() == 1 => {
                    self.goal = position[0] as f32;
                    Ok(())
                }
                other => Err(Error::Usage(format!(
                    "walk takes a 1-D goal, got {}",
                    other.describe()
                ))),
            }
        }
        fn task(&self) -> Task {
            Task::Goal {
                position: vec![f64::from(self.goal)],
            }
        }
    }

    fn run(threads: usize) -> (Vec<f32>, Vec<EpisodeStats>) {
        let mut v = VecEnv::from_fn(5, threads, |i| Ok(Walk::new(3 + i))).unwrap();
        v.reset(11).unwrap();
        let mut trace = v.obs().to_vec();
        let mut rng = rng_from(5);
        for _ in 0..40 {
            let a: Vec<f32> = (0..5)
                .map(|_| unit_f64(&mut rng) as f32 * 2.0 - 1.0)
                .collect();
            v.step(Actions::Continuous(&a)).unwrap();
            trace.extend_from_slice(v.obs());
            trace.extend_from_slice(v.final_obs_buffer());
        }
        (trace, v.drain_episodes())
    }

    #[test]
    fn results_do_not_depend_on_thread_count() {
        let (t1, e1) = run(1);
        for threads in [2, 3, 8] {
            let (t, e) = run(threads);
            assert_eq!(t, t1, "{threads} threads");
            assert_eq!(e, e1, "{threads} threads");
        }
        assert!(e1.len() > 10);
    }

    #[test]
    fn reset_each_seeds_every_copy_as_one_env_would_be() {
        let mut v = VecEnv::from_fn(3, 2, |_| Ok(Walk::new(5))).unwrap();
        v.reset(7).unwrap();
        let stepped = v.obs_of(2).to_vec();
        v.reset_each(&[Some(11), Some(derive_seed(7, &[1])), None])
            .unwrap();
        let mut lone = Walk::new(5);
        assert_eq!(v.obs_of(0), lone.reset_owned(Some(11)).unwrap());
        assert_eq!(
            v.obs_of(1),
            lone.reset_owned(Some(derive_seed(7, &[1]))).unwrap()
        );
        // `None` continues copy 2's stream: its second draw, not its first.
        let mut again = Walk::new(5);
        again.reset_owned(Some(derive_seed(7, &[2]))).unwrap();
        assert_eq!(v.obs_of(2), again.reset_owned(None).unwrap());
        assert_ne!(v.obs_of(2), stepped);
        let e = v.reset_each(&[Some(1)]).unwrap_err().to_string();
        assert!(
            e.contains("1 seeds") && e.contains("each of the 3 copies"),
            "{e}"
        );
    }

    /// A walk whose copy 0 is slow, recording which thread stepped which copy.
    struct Timed {
        walk: Walk,
        index: usize,
        log: std::sync::Arc<Mutex<Vec<(usize, std::thread::ThreadId)>>>,
    }

    impl Env for Timed {
        fn name(&self) -> &str {
            "timed"
        }
        fn observation_space(&self) -> &Space {
            self.walk.observation_space()
        }
        fn action_space(&self) -> &Space {
            self.walk.action_space()
        }
        fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
            self.walk.reset(seed, obs)
        }
        fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
            if self.index == 0 {
                std::thread::sleep(std::time::Duration::from_millis(30));
            }
            let me = std::thread::current().id();
            self.log.lock().unwrap().push((self.index, me));
            self.walk.step(action, obs)
        }
    }

    #[test]
    fn an_idle_thread_takes_copies_a_slow_one_has_not_started() {
        // Copies 0 and 1 are thread A's, 2 and 3 thread B's. Copy 0 sleeps 30 ms per step, so
        // B finishes its own half long before A gets to copy 1 and steps copy 1 itself.
        let log = std::sync::Arc::new(Mutex::new(Vec::new()));
        let mut v = VecEnv::from_fn(4, 2, |i| {
            Ok(Timed {
                walk: Walk::new(1000),
                index: i,
                log: log.clone(),
            })
        })
        .unwrap();
        v.reset(1).unwrap();
        let steps = 10;
        for _ in 0..steps {
            v.step(Actions::Continuous(&[0.0; 4])).unwrap();
        }
        let log = log.lock().unwrap();
        assert_eq!(log.len(), 4 * steps, "every copy stepped once per step");
        let thread_of = |copy: usize| -> Vec<std::thread::ThreadId> {
            log.iter().filter(|e| e.0 == copy).map(|e| e.1).collect()
        };
        let (slow, next) = (thread_of(0), thread_of(1));
        let taken = slow.iter().zip(&next).filter(|(a, b)| a != b).count();
        // Any scheduling noise leaves B well ahead within 30 ms; require it in most steps.
        assert!(
            taken >= steps / 2,
            "copy 1 taken over in {taken} of {steps} steps"
        );
    }

    #[test]
    fn copies_are_seeded_from_the_vec_seed_and_their_index() {
        let mut v = VecEnv::from_fn(3, 2, |_| Ok(Walk::new(10))).unwrap();
        v.reset(42).unwrap();
        for i in 0..3 {
            let mut w = Walk::new(10);
            let o = w.reset_owned(Some(derive_seed(42, &[i as u64]))).unwrap();
            assert_eq!(v.obs_of(i), &o[..]);
        }
        assert_ne!(v.obs_of(0), v.obs_of(1));
    }

    #[test]
    fn auto_reset_keeps_the_final_observation_and_counts_the_episode() {
        let mut v = VecEnv::from_fn(2, 2, |i| Ok(Walk::new(2 + i))).unwrap();
        v.reset(1).unwrap();
        let start0 = v.obs_of(0)[0];
        let start1 = v.obs_of(1)[0];
        v.step(Actions::Continuous(&[0.5, 0.25])).unwrap();
        assert_eq!(v.has_final_obs(), &[false, false]);
        assert!(v.final_obs(0).is_none());
        v.step(Actions::Continuous(&[0.5, 0.25])).unwrap();
        // Copy 0 hit its 2-step limit: truncated, reset, final observation kept.
        assert_eq!(v.truncated(), &[true, false]);
        assert_eq!(v.terminated(), &[false, false]);
        assert_eq!(v.final_obs(0), Some(&[start0 + 1.0, 2.0][..]));
        assert_eq!(v.obs_of(0)[1], 0.0, "copy 0 starts a new episode");
        assert_eq!(v.obs_of(1), &[start1 + 0.5, 2.0]);
        let eps = v.drain_episodes();
        assert_eq!(
            eps,
            vec![EpisodeStats {
                env: 0,
                episode_return: 1.0,
                length: 2,
                success: false,
                truncated: true
            }]
        );
        assert!(v.drain_episodes().is_empty());
    }

    #[test]
    fn a_bad_action_is_refused_before_any_copy_steps_and_stepping_goes_on() {
        let mut v = VecEnv::from_fn(3, 2, |_| Ok(Walk::new(100))).unwrap();
        v.reset(4).unwrap();
        let before = v.obs().to_vec();
        let e = v
            .step(Actions::Continuous(&[0.5, f32::NAN, 0.5]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("copy 1") && e.contains("finite"), "{e}");
        assert_eq!(v.obs(), &before[..], "no copy moved");
        v.step(Actions::Continuous(&[0.5, 0.5, 0.5])).unwrap();
        assert_eq!(v.obs_of(1), &[before[2] + 0.5, 1.0]);
        // A wrong-length batch is refused the same way, and its message stays short.
        let huge = vec![0.0f32; 1_000_001];
        let e = v.step(Actions::Continuous(&huge)).unwrap_err().to_string();
        assert!(e.len() < 300, "{e}");
        v.step(Actions::Continuous(&[0.5, 0.5, 0.5])).unwrap();
    }

    #[test]
    fn termination_and_success_are_reported_per_copy_and_task() {
        let mut v = VecEnv::from_fn(2, 1, |_| Ok(Walk::new(100))).unwrap();
        v.set_tasks(&[
            Task::Goal {
                position: vec![2.0],
            },
            Task::Goal {
                position: vec![50.0],
            },
        ])
        .unwrap();
        assert_eq!(
            v.tasks()[1],
            Task::Goal {
                position: vec![50.0]
            }
        );
        v.reset(3).unwrap();
        for _ in 0..2 {
            v.step(Actions::Continuous(&[1.0, 1.0])).unwrap();
        }
        assert_eq!(v.terminated(), &[true, false]);
        assert_eq!(v.successes(), &[true, false]);
        let eps = v.drain_episodes();
        assert_eq!(eps.len(), 1);
        assert!(eps[0].success && !eps[0].truncated);
        assert_eq!(
            (eps[0].env, eps[0].length, eps[0].episode_return),
            (0, 2, 2.0)
        );
        assert!(v.set_tasks(&[Task::Default]).is_err());
        assert!(v.set_task(0, &Task::Default).is_err());
        assert!(
            v.set_task(
                7,
                &Task::Goal {
                    position: vec![1.0]
                }
            )
            .is_err()
        );
    }

    #[test]
    fn bad_actions_are_errors_not_panics() {
        let mut v = VecEnv::from_fn(3, 2, |_| Ok(Walk::new(5))).unwrap();
        let e = v
            .step(Actions::Continuous(&[0.0; 3]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("before reset"), "{e}");
        v.reset(0).unwrap();
        let e = v
            .step(Actions::Continuous(&[0.0; 2]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("got 2 continuous values, expected 3"), "{e}");
        let e = v
            .step(Actions::Discrete(&[0, 0, 0]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("discrete"), "{e}");
        let e = v
            .step(Actions::Continuous(&[0.0, f32::NAN, 0.0]))
            .unwrap_err();
        assert!(matches!(e, Error::InvalidAction(_)));
        assert!(e.to_string().contains("environment copy 1"), "{e}");
        // A refused action leaves the batch as it was (issue 19: it used to need a reset).
        v.step(Actions::Continuous(&[0.0; 3])).unwrap();
    }

    impl Walk {
        fn state_bits(&self) -> (Rng, u32, usize, u32) {
            (
                self.rng.clone(),
                self.pos.to_bits(),
                self.t,
                self.goal.to_bits(),
            )
        }
    }

    #[test]
    fn snapshot_restore_continues_exactly() {
        // Walk has no saved state: a snapshot names the copy that cannot save.
        let v = VecEnv::from_fn(2, 1, |_| Ok(Walk::new(4))).unwrap();
        let e = v.snapshot().unwrap_err().to_string();
        assert!(
            e.contains("environment copy 0") && e.contains("walk"),
            "{e}"
        );

        struct Saved(Walk);
        impl Env for Saved {
            fn name(&self) -> &str {
                "saved-walk"
            }
            fn observation_space(&self) -> &Space {
                self.0.observation_space()
            }
            fn action_space(&self) -> &Space {
                self.0.action_space()
            }
            fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
                self.0.reset(seed, obs)
            }
            fn step(&mut self, a: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
                self.0.step(a, obs)
            }
            fn save_state(&self) -> Result<Vec<u8>> {
                crate::env::state::encode("saved-walk", &self.0.state_bits())
            }
            fn load_state(&mut self, s: &[u8]) -> Result<()> {
                let (rng, pos, t, goal): (Rng, u32, usize, u32) =
                    crate::env::state::decode("saved-walk", s)?;
                self.0.rng = rng;
                self.0.pos = f32::from_bits(pos);
                self.0.t = t;
                self.0.goal = f32::from_bits(goal);
                Ok(())
            }
        }
        let make = |threads| VecEnv::from_fn(3, threads, |i| Ok(Saved(Walk::new(3 + i)))).unwrap();
        let acts = |k: usize| -> Vec<f32> {
            (0..3)
                .map(|i| ((k * 7 + i) % 5) as f32 * 0.3 - 0.6)
                .collect()
        };
        let mut a = make(1);
        a.reset(9).unwrap();
        for k in 0..5 {
            a.step(Actions::Continuous(&acts(k))).unwrap();
        }
        let snap = a.snapshot().unwrap();
        let json = serde_json::to_string(&snap).unwrap();
        let mut b = make(2);
        b.restore(&serde_json::from_str(&json).unwrap()).unwrap();
        assert_eq!(a.drain_episodes(), b.drain_episodes());
        for k in 5..20 {
            a.step(Actions::Continuous(&acts(k))).unwrap();
            b.step(Actions::Continuous(&acts(k))).unwrap();
            assert_eq!(a.obs(), b.obs());
            for i in 0..3 {
                assert_eq!(a.final_obs(i), b.final_obs(i));
            }
        }
        assert_eq!(a.drain_episodes(), b.drain_episodes());
        let mut small = VecEnv::from_fn(2, 1, |i| Ok(Saved(Walk::new(3 + i)))).unwrap();
        assert!(small.restore(&snap).is_err());
    }

    #[test]
    fn construction_checks_its_arguments() {
        assert!(VecEnv::<Walk>::new(Vec::new(), 1).is_err());
        assert!(VecEnv::new(vec![Walk::new(1)], 0).is_err());
        let mut other = Walk::new(1);
        other.obs_space = Space::uniform_box(3, -1.0, 1.0);
        let e = VecEnv::new(vec![Walk::new(1), other], 1)
            .err()
            .map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("copy 1")));
        let v = VecEnv::from_fn(2, 8, |_| Ok(Walk::new(1))).unwrap();
        assert_eq!(v.threads(), 2);
    }
}
