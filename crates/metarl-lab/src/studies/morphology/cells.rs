//! The (method, seed) cells: running one (MT-PPO or MQL) with its checkpoints, its finished
//! curves and its TensorBoard runs, and reading where each cell stands (`--status`).

use super::{
    CELLS, EvalPoint, JobCurve, MakeEnv, MorphologyConfig, MorphologyOptions, TaskSplit, families,
    load_config, mean,
};
use metarl_algos::mtppo::MtPpo;
use metarl_algos::ppo::Ppo;
use metarl_core::vec_env::{VecEnv, VecEnvSnapshot};
use metarl_core::{Env, Error, Result, derive_seed};
use metarl_meta::mql::{AdaptStats, Mql};
use metarl_nn::Checkpoint;
use metarl_records::run::{BOARD, RunDir};
use metarl_records::tensorboard::EventWriter;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File name ending of a finished cell's policy: `cells/<family>-seed<seed>.policy.safetensors`.
pub const POLICY_SUFFIX: &str = ".policy.safetensors";

/// Seed streams of a cell, under its seed: the MT-PPO learner `[STREAM_MTPPO]`, the MQL
/// learner `[STREAM_MQL]`, evaluation task k at evaluation point p `[STREAM_EVAL, p, k]`, and
/// under an evaluation episode's seed, its MQL adaptation `[STREAM_ADAPT]`.
const STREAM_MTPPO: u64 = 0;
/// See [`STREAM_MTPPO`].
const STREAM_MQL: u64 = 1;
/// See [`STREAM_MTPPO`].
const STREAM_ADAPT: u64 = 1;
/// See [`STREAM_MTPPO`].
const STREAM_EVAL: u64 = 9;

/// Where and how often the cells of a study checkpoint.
pub(super) struct Cells {
    dir: PathBuf,
    every: usize,
    stop_after: Option<u64>,
    /// The study's config as TOML, stored with every checkpoint and compared on load.
    config: String,
    /// Root of the curves' TensorBoard runs (`tb/`).
    board: PathBuf,
}

/// One cell's checkpoint file and progress.
struct Cell<'a> {
    cells: &'a Cells,
    checkpoint: PathBuf,
    /// Where the finished cell keeps its trained policy ([`load_cell_policy`]).
    policy: PathBuf,
}

impl Cells {
    /// The cells of the study in `run` (their folder created).
    pub(super) fn open(
        run: &RunDir,
        config: &MorphologyConfig,
        opts: &MorphologyOptions,
    ) -> Result<Cells> {
        let cells = Cells {
            dir: run.file(CELLS),
            every: opts.checkpoint_every,
            stop_after: opts.run.stop_after,
            config: metarl_records::config::to_toml_string(config)?,
            board: run.file(BOARD),
        };
        std::fs::create_dir_all(&cells.dir).map_err(|e| Error::io(&cells.dir, e))?;
        Ok(cells)
    }

    /// Root of the curves' TensorBoard runs.
    pub(super) fn board_root(&self) -> &Path {
        &self.board
    }

    /// A cell's file stem (and its curves' TensorBoard run names): `<family>-seed<seed>`.
    pub(super) fn stem(family: &str, seed: u64) -> String {
        format!("{family}-seed{seed}")
    }

    /// Runs (or continues, or skips when finished) cell (`family`, `seed`).
    pub(super) fn run(
        &self,
        config: &MorphologyConfig,
        split: &TaskSplit,
        make: &MakeEnv<'_>,
        family: &str,
        seed: u64,
    ) -> Result<Vec<JobCurve>> {
        let stem = Self::stem(family, seed);
        let done = self.dir.join(format!("{stem}.json"));
        if done.is_file() {
            let curves = read_finished(&done)?;
            // Cells finished by a version without boards get theirs now.
            for c in &curves {
                let run = Self::stem(&c.method, c.seed);
                if !self.board.join(&run).is_dir() {
                    Board::start(&self.board, &run, &c.points, &c.adaptation)?;
                }
            }
            return Ok(curves);
        }
        let cell = Cell {
            cells: self,
            checkpoint: self.dir.join(format!("{stem}.safetensors")),
            policy: self.dir.join(format!("{stem}{POLICY_SUFFIX}")),
        };
        let curves = match family {
            "mtppo" => vec![run_mtppo(config, split, make, seed, Some(&cell))?],
            "mql" => run_mql(config, split, make, seed, Some(&cell))?,
            other => return Err(Error::invalid("job", other, "mtppo, mql")),
        };
        let saved: Vec<SavedCurve> = curves.iter().map(SavedCurve::of).collect();
        let text =
            serde_json::to_string(&saved).map_err(|e| Error::Other(format!("cell {stem}: {e}")))?;
        metarl_core::io::write_atomic_str(&done, &text)?;
        // The finished curves replace the checkpoint (replay buffers make it large).
        if cell.checkpoint.exists() {
            std::fs::remove_file(&cell.checkpoint).map_err(|e| Error::io(&cell.checkpoint, e))?;
        }
        Ok(curves)
    }
}

impl Cell<'_> {
    /// The cell's last checkpoint, if it has one (written with this study's config).
    fn load(&self) -> Result<Option<Checkpoint>> {
        if !self.checkpoint.is_file() {
            return Ok(None);
        }
        let ck = Checkpoint::load(&self.checkpoint)?;
        metarl_records::run::warn_if_other_kernels(&ck);
        if ck.require_meta("config")? != self.cells.config {
            return Err(Error::Usage(format!(
                "{} was written by a study with another configuration",
                self.checkpoint.display()
            )));
        }
        Ok(Some(ck))
    }

    /// Whether to checkpoint once `points` evaluations (counting the one before training)
    /// are done; the caller skips the last one (a finished cell writes its curves instead).
    fn due(&self, points: usize) -> bool {
        points.is_multiple_of(self.cells.every)
    }

    fn save(&self, mut ck: Checkpoint) -> Result<()> {
        ck.set_meta("config", self.cells.config.clone());
        ck.save(&self.checkpoint)
    }

    /// Keeps the trained policy of the finished cell (written before the curves that mark
    /// the cell finished, so a finished cell always has it).
    fn save_policy(&self, mut ck: Checkpoint) -> Result<()> {
        ck.set_meta("config", self.cells.config.clone());
        ck.save(&self.policy)
    }
}

/// The TensorBoard run of one curve. It is rebuilt from the curve's points whenever its cell
/// starts, fresh or resumed: an event file cannot be cut back to a checkpoint, and a cell
/// killed after an evaluation it had not checkpointed would otherwise show that evaluation
/// twice. (The rebuilt points carry the wall time of the rebuild; steps and values are the
/// curve's.)
struct Board {
    events: EventWriter,
    /// Adaptations per evaluation point (one per evaluation task; 0 without adaptation).
    adaptations: usize,
}

impl Board {
    /// Replaces `root/run`'s event files by one holding `points` (and their `adaptation`,
    /// evaluation-task-major within a point).
    fn start(
        root: &Path,
        run: &str,
        points: &[EvalPoint],
        adaptation: &[AdaptStats],
    ) -> Result<Board> {
        let mut board = Board {
            events: EventWriter::replace(&root.join(run))?,
            adaptations: adaptation.len().checked_div(points.len()).unwrap_or(0),
        };
        let n = board.adaptations;
        for (i, p) in points.iter().enumerate() {
            let a = adaptation.get(i * n..(i + 1) * n).unwrap_or_default();
            board.write(p, a)?;
        }
        board.events.flush()?;
        Ok(board)
    }

    /// Adds the curve's newest point: the last of `points`, with the adaptations of it at the
    /// end of `adaptation`.
    fn push(&mut self, points: &[EvalPoint], adaptation: &[AdaptStats]) -> Result<()> {
        let Some(p) = points.last() else {
            return Ok(());
        };
        let n = self.adaptations.min(adaptation.len());
        self.write(p, &adaptation[adaptation.len() - n..])?;
        // Flushed per point, so TensorBoard shows a running study's evaluations as they come.
        self.events.flush()
    }

    fn write(&mut self, p: &EvalPoint, adaptation: &[AdaptStats]) -> Result<()> {
        let step = p.env_steps as i64;
        let mut scalar = |tag: &str, v: f64| -> Result<()> {
            // NaN marks "none" (no training episode finished yet, no propensity model).
            if v.is_finite() {
                self.events.add_scalar(tag, step, v as f32)?;
            }
            Ok(())
        };
        scalar("eval/return", p.eval_return)?;
        for (k, v) in p.per_task.iter().enumerate() {
            scalar(&format!("eval/return_task{k}"), *v)?;
        }
        scalar("train/episode_return", p.train_return)?;
        if !adaptation.is_empty() {
            let avg =
                |f: fn(&AdaptStats) -> f64| mean(&adaptation.iter().map(f).collect::<Vec<_>>());
            scalar("adapt/ess", avg(|a| a.ess))?;
            scalar("adapt/lambda", avg(|a| a.lambda))?;
            scalar("adapt/propensity_accuracy", avg(|a| a.propensity_accuracy))?;
        }
        Ok(())
    }
}

impl Cell<'_> {
    /// The board of this cell's curve `method`, rebuilt from its points so far.
    fn board(
        &self,
        method: &str,
        seed: u64,
        points: &[EvalPoint],
        adaptation: &[AdaptStats],
    ) -> Result<Board> {
        Board::start(
            &self.cells.board,
            &Cells::stem(method, seed),
            points,
            adaptation,
        )
    }
}

fn stopped(steps: u64) -> Error {
    Error::Other(format!(
        "stopped after {steps} training env steps as asked (stop_after); continue with --resume"
    ))
}

fn bits(xs: &[f64]) -> Vec<u64> {
    xs.iter().map(|x| x.to_bits()).collect()
}

fn from_bits(xs: &[u64]) -> Vec<f64> {
    xs.iter().map(|&b| f64::from_bits(b)).collect()
}

/// An [`EvalPoint`] with its floats as bit patterns (JSON has no NaN; resumes are exact).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedPoint {
    env_steps: u64,
    eval_return: u64,
    per_task: Vec<u64>,
    train_return: u64,
}

impl SavedPoint {
    fn of(p: &EvalPoint) -> Self {
        SavedPoint {
            env_steps: p.env_steps,
            eval_return: p.eval_return.to_bits(),
            per_task: bits(&p.per_task),
            train_return: p.train_return.to_bits(),
        }
    }

    fn restore(&self) -> EvalPoint {
        EvalPoint {
            env_steps: self.env_steps,
            eval_return: f64::from_bits(self.eval_return),
            per_task: from_bits(&self.per_task),
            train_return: f64::from_bits(self.train_return),
        }
    }
}

/// [`AdaptStats`] with its floats as bit patterns.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedAdapt {
    new_task_steps: usize,
    ess: u64,
    lambda: u64,
    propensity_accuracy: u64,
    mean_weight_per_task: Vec<u64>,
    updates: (usize, usize),
}

impl SavedAdapt {
    fn of(a: &AdaptStats) -> Self {
        SavedAdapt {
            new_task_steps: a.new_task_steps,
            ess: a.ess.to_bits(),
            lambda: a.lambda.to_bits(),
            propensity_accuracy: a.propensity_accuracy.to_bits(),
            mean_weight_per_task: bits(&a.mean_weight_per_task),
            updates: a.updates,
        }
    }

    fn restore(&self) -> AdaptStats {
        AdaptStats {
            new_task_steps: self.new_task_steps,
            ess: f64::from_bits(self.ess),
            lambda: f64::from_bits(self.lambda),
            propensity_accuracy: f64::from_bits(self.propensity_accuracy),
            mean_weight_per_task: from_bits(&self.mean_weight_per_task),
            updates: self.updates,
        }
    }
}

/// A finished [`JobCurve`] (`cells/<cell>.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct SavedCurve {
    method: String,
    seed: u64,
    points: Vec<SavedPoint>,
    gradient_steps: u64,
    wall_seconds: u64,
    adaptation: Vec<SavedAdapt>,
}

impl SavedCurve {
    fn of(c: &JobCurve) -> Self {
        SavedCurve {
            method: c.method.clone(),
            seed: c.seed,
            points: c.points.iter().map(SavedPoint::of).collect(),
            gradient_steps: c.gradient_steps,
            wall_seconds: c.wall_seconds.to_bits(),
            adaptation: c.adaptation.iter().map(SavedAdapt::of).collect(),
        }
    }

    fn restore(&self) -> JobCurve {
        JobCurve {
            method: self.method.clone(),
            seed: self.seed,
            points: self.points.iter().map(SavedPoint::restore).collect(),
            gradient_steps: self.gradient_steps,
            wall_seconds: f64::from_bits(self.wall_seconds),
            adaptation: self.adaptation.iter().map(SavedAdapt::restore).collect(),
        }
    }
}

/// The environments' saved states (metadata `envs` of a cell checkpoint).
fn save_envs(envs: &[Box<dyn Env>]) -> Result<Vec<Vec<u8>>> {
    envs.iter().map(|e| e.save_state()).collect()
}

fn load_envs(envs: &mut [Box<dyn Env>], states: &[Vec<u8>], ck: &Checkpoint) -> Result<()> {
    if states.len() != envs.len() {
        return Err(Error::Corrupt {
            path: ck.source().to_path_buf(),
            what: format!(
                "{} environment states for {} environments",
                states.len(),
                envs.len()
            ),
        });
    }
    for (e, s) in envs.iter_mut().zip(states) {
        e.load_state(s)?;
    }
    Ok(())
}

/// Progress of an MQL cell besides the learner (metadata `progress`).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct MqlProgress {
    plain: Vec<SavedPoint>,
    adapted: Vec<SavedPoint>,
    adaptation: Vec<SavedAdapt>,
    next_eval: u64,
    wall_seconds: u64,
}

/// Progress of an MT-PPO cell besides the learner and its batch (metadata `progress`).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct PpoProgress {
    points: Vec<SavedPoint>,
    iteration: u64,
    done: u64,
    next_eval: u64,
    gradient_steps: u64,
    wall_seconds: u64,
}

/// What a run of either family does with its cell, if it has one ([`run_job`] runs without):
/// resume from the cell's last checkpoint, checkpoint after an evaluation when one is due,
/// keep the trained policy at the end, and count the wall time over all sittings.
struct Sitting<'a> {
    cell: Option<&'a Cell<'a>>,
    started: Instant,
    /// Wall seconds of the earlier sittings: 0 on a fresh start, the checkpoint's once a run
    /// has resumed from one.
    before: f64,
}

impl<'a> Sitting<'a> {
    /// A sitting of `cell` starting now.
    fn begin(cell: Option<&'a Cell<'a>>) -> Self {
        Sitting {
            cell,
            started: Instant::now(),
            before: 0.0,
        }
    }

    /// The cell's last checkpoint, if it has one to resume from.
    fn resume(&self) -> Result<Option<Checkpoint>> {
        Ok(self.cell.map(Cell::load).transpose()?.flatten())
    }

    /// Wall seconds spent on the cell so far, over all sittings.
    fn wall_seconds(&self) -> f64 {
        self.before + self.started.elapsed().as_secs_f64()
    }

    /// The step after which the cell stops as if killed (`stop_after`), if any.
    fn stop_after(&self) -> Option<u64> {
        self.cell.and_then(|c| c.cells.stop_after)
    }

    /// After the evaluation that made the cell's `points`-th point: saves the checkpoint
    /// `make` builds (from the wall seconds so far) if one is due, unless that evaluation was
    /// the `last` (a finished cell writes its curves instead).
    fn checkpoint_if_due(
        &self,
        last: bool,
        points: usize,
        make: impl FnOnce(f64) -> Result<Checkpoint>,
    ) -> Result<()> {
        if let Some(c) = self.cell
            && !last
            && c.due(points)
        {
            c.save(make(self.wall_seconds())?)?;
        }
        Ok(())
    }

    /// Keeps the trained policy, which `save` writes into a checkpoint, with a finished cell.
    fn keep_policy(&self, save: impl FnOnce(&mut Checkpoint) -> Result<()>) -> Result<()> {
        if let Some(c) = self.cell {
            let mut ck = Checkpoint::new();
            save(&mut ck)?;
            c.save_policy(ck)?;
        }
        Ok(())
    }
}

/// Where and how a cell evaluates its policy: the study's split and environments, the cell's
/// seed, and the config's episodes per evaluation task and episode length.
struct Evaluator<'a> {
    split: &'a TaskSplit,
    make: &'a MakeEnv<'a>,
    seed: u64,
    episodes: usize,
    max_steps: usize,
}

impl<'a> Evaluator<'a> {
    fn new(
        config: &MorphologyConfig,
        split: &'a TaskSplit,
        make: &'a MakeEnv<'a>,
        seed: u64,
    ) -> Self {
        Evaluator {
            split,
            make,
            seed,
            episodes: config.eval_episodes,
            max_steps: config.max_episode_steps,
        }
    }

    /// Evaluates a policy (`eval(env, id, seed)`) on every evaluation task; task `k` at point
    /// `p` gets the evaluation seed `derive_seed(seed, [9, p, k])` (episodes derive theirs
    /// from it).
    fn all(
        &self,
        point: u64,
        mut eval: impl FnMut(Box<dyn Env>, Option<usize>, u64) -> Result<f64>,
    ) -> Result<Vec<f64>> {
        self.split
            .eval
            .iter()
            .zip(&self.split.eval_ids)
            .enumerate()
            .map(|(k, (task, id))| {
                eval(
                    (self.make)(task)?,
                    *id,
                    derive_seed(self.seed, &[STREAM_EVAL, point, k as u64]),
                )
            })
            .collect()
    }

    /// MT-PPO's evaluation point `point`, after `done` training steps; `recent` (the training
    /// returns since the last point) is consumed.
    fn mtppo_point(
        &self,
        mt: &mut MtPpo,
        point: u64,
        done: u64,
        recent: &mut Vec<f64>,
    ) -> Result<EvalPoint> {
        let (episodes, max_steps) = (self.episodes, self.max_steps);
        let per_task = self.all(point, |env, id, s| {
            Ok(mt.evaluate(env, id, episodes, s, max_steps)?.mean_return)
        })?;
        let p = EvalPoint {
            env_steps: done,
            eval_return: mean(&per_task),
            per_task,
            train_return: mean(recent),
        };
        recent.clear();
        Ok(p)
    }
}

/// An MQL cell's evaluation points so far: the meta-trained policy's (`plain`) and, in
/// zero-shot, the adapted copy's with each adaptation's statistics.
#[derive(Default)]
struct MqlPoints {
    plain: Vec<EvalPoint>,
    adapted: Vec<EvalPoint>,
    adapt_stats: Vec<AdaptStats>,
}

/// What an MQL cell evaluates with: the study's split, environments and settings.
struct MqlEval<'a> {
    at: Evaluator<'a>,
    /// Whether the `mql` curve is the adapted copy's (zero-shot: every evaluation task is new).
    adapt: bool,
}

impl MqlEval<'_> {
    /// One evaluation point after `done` training steps; `recent` (the training returns since
    /// the last point) is consumed.
    fn point(
        &self,
        mql: &mut Mql,
        done: u64,
        recent: &mut Vec<f64>,
        pts: &mut MqlPoints,
    ) -> Result<()> {
        let (episodes, max_steps) = (self.at.episodes, self.at.max_steps);
        let point = pts.plain.len() as u64;
        let plain = self.at.all(point, |mut env, _, s| {
            Ok(mql
                .evaluate(env.as_mut(), episodes, s, max_steps)?
                .mean_return)
        })?;
        let train_return = mean(recent);
        recent.clear();
        if self.adapt {
            let stats = &mut pts.adapt_stats;
            let adapted = self.at.all(point, |mut env, _, s| {
                let (mut nets, st) = mql.adapt(env.as_mut(), derive_seed(s, &[STREAM_ADAPT]))?;
                stats.push(st);
                Ok(mql
                    .evaluate_adapted(&mut nets, env.as_mut(), episodes, s, max_steps)?
                    .mean_return)
            })?;
            pts.adapted.push(EvalPoint {
                env_steps: done,
                eval_return: mean(&adapted),
                per_task: adapted,
                train_return,
            });
        }
        pts.plain.push(EvalPoint {
            env_steps: done,
            eval_return: mean(&plain),
            per_task: plain,
            train_return,
        });
        Ok(())
    }
}

/// A new MQL learner for the cell, or the one its checkpoint holds (with its environments,
/// points and schedule restored); returns the learner, the next evaluation step and the
/// wall seconds already spent.
fn start_mql(
    config: &MorphologyConfig,
    split: &TaskSplit,
    env0: &dyn Env,
    envs: &mut [Box<dyn Env>],
    seed: u64,
    ck: Option<&Checkpoint>,
    pts: &mut MqlPoints,
) -> Result<(Mql, u64, f64)> {
    let Some(ck) = ck else {
        let mql = Mql::new(
            config.mql.clone(),
            split.train.len(),
            env0.observation_space(),
            env0.action_space(),
            derive_seed(seed, &[STREAM_MQL]),
        )?;
        return Ok((mql, config.eval_every, 0.0));
    };
    let mql = Mql::load(ck, "mql", env0.observation_space(), env0.action_space())?;
    load_envs(envs, &ck.json::<Vec<Vec<u8>>>("envs")?, ck)?;
    let p: MqlProgress = ck.json("progress")?;
    pts.plain = p.plain.iter().map(SavedPoint::restore).collect();
    pts.adapted = p.adapted.iter().map(SavedPoint::restore).collect();
    pts.adapt_stats = p.adaptation.iter().map(SavedAdapt::restore).collect();
    Ok((mql, p.next_eval, f64::from_bits(p.wall_seconds)))
}

/// The cell's checkpoint between evaluations: the learner, its environments and the points
/// (episodes are drained and `recent` is empty right after an evaluation).
fn mql_checkpoint(
    mql: &Mql,
    envs: &[Box<dyn Env>],
    pts: &MqlPoints,
    next_eval: u64,
    wall_seconds: f64,
) -> Result<Checkpoint> {
    let mut ck = Checkpoint::new();
    mql.save(&mut ck, "mql")?;
    ck.set_json("envs", &save_envs(envs)?)?;
    ck.set_json(
        "progress",
        &MqlProgress {
            plain: pts.plain.iter().map(SavedPoint::of).collect(),
            adapted: pts.adapted.iter().map(SavedPoint::of).collect(),
            adaptation: pts.adapt_stats.iter().map(SavedAdapt::of).collect(),
            next_eval,
            wall_seconds: wall_seconds.to_bits(),
        },
    )?;
    Ok(ck)
}

/// A TensorBoard run per curve of an MQL cell, each with whether it is the adapted one.
fn mql_boards(
    c: &Cell<'_>,
    config: &MorphologyConfig,
    seed: u64,
    adapt: bool,
    pts: &MqlPoints,
) -> Result<Vec<(bool, Board)>> {
    let want = |m: &str| config.methods.iter().any(|x| x == m);
    let mut boards = Vec::new();
    if want("mql") {
        let b = if adapt {
            c.board("mql", seed, &pts.adapted, &pts.adapt_stats)?
        } else {
            c.board("mql", seed, &pts.plain, &[])?
        };
        boards.push((adapt, b));
    }
    if want("td3-context") {
        boards.push((false, c.board("td3-context", seed, &pts.plain, &[])?));
    }
    Ok(boards)
}

fn run_mql(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    seed: u64,
    cell: Option<&Cell<'_>>,
) -> Result<Vec<JobCurve>> {
    let mut sitting = Sitting::begin(cell);
    let env0 = make(&split.train[0])?;
    let mut envs: Vec<Box<dyn Env>> = split.train.iter().map(make).collect::<Result<_>>()?;
    let ck = sitting.resume()?;
    let mut pts = MqlPoints::default();
    let (mut mql, mut next_eval, wall_before) = start_mql(
        config,
        split,
        env0.as_ref(),
        &mut envs,
        seed,
        ck.as_ref(),
        &mut pts,
    )?;
    sitting.before = wall_before;
    // On seen tasks (multitask) MQL is the meta-trained policy itself; adaptation is for a
    // new task.
    let adapt = config.methods.iter().any(|m| m == "mql") && config.zero_shot();
    let eval = MqlEval {
        at: Evaluator::new(config, split, make, seed),
        adapt,
    };
    let mut recent = Vec::new();
    if ck.is_none() {
        eval.point(&mut mql, 0, &mut recent, &mut pts)?;
    }
    let mut boards = match cell {
        Some(c) => mql_boards(c, config, seed, eval.adapt, &pts)?,
        None => Vec::new(),
    };
    while mql.counters().global_step < config.total_steps {
        let target = next_eval.min(config.total_steps);
        if let Some(s) = sitting.stop_after().filter(|&s| s < target) {
            mql.train_until(&mut envs, s)?;
            return Err(stopped(mql.counters().global_step));
        }
        mql.train_until(&mut envs, target)?;
        recent.extend(mql.drain_episodes().into_iter().map(|(_, r)| r));
        let done = mql.counters().global_step;
        while next_eval <= done {
            next_eval += config.eval_every;
        }
        eval.point(&mut mql, done, &mut recent, &mut pts)?;
        for (adapted, b) in &mut boards {
            match adapted {
                true => b.push(&pts.adapted, &pts.adapt_stats)?,
                false => b.push(&pts.plain, &[])?,
            }
        }
        sitting.checkpoint_if_due(done >= config.total_steps, pts.plain.len(), |wall| {
            mql_checkpoint(&mql, &envs, &pts, next_eval, wall)
        })?;
    }
    sitting.keep_policy(|ck| mql.save_policy(ck, "mql"))?;
    let wall = sitting.wall_seconds();
    Ok(mql_curves(config, seed, pts, mql.counters().updates, wall))
}

/// The curves one MQL training run gives, as the config asks: `mql` (the adapted copy's
/// points in zero-shot, the meta-trained policy's in multitask, where no task is new) and
/// `td3-context` (the meta-trained policy, never adapted).
fn mql_curves(
    config: &MorphologyConfig,
    seed: u64,
    pts: MqlPoints,
    gradient_steps: u64,
    wall_seconds: f64,
) -> Vec<JobCurve> {
    let MqlPoints {
        plain,
        adapted,
        adapt_stats: adaptation,
    } = pts;
    let want = |m: &str| config.methods.iter().any(|x| x == m);
    let curve = |method: &str, points: Vec<EvalPoint>, adaptation: Vec<AdaptStats>| JobCurve {
        method: method.into(),
        seed,
        points,
        gradient_steps,
        wall_seconds,
        adaptation,
    };
    let mut out = Vec::new();
    if want("mql") {
        out.push(if config.zero_shot() {
            curve("mql", adapted, adaptation)
        } else {
            curve("mql", plain.clone(), Vec::new())
        });
    }
    if want("td3-context") {
        out.push(curve("td3-context", plain, Vec::new()));
    }
    out
}

/// An MT-PPO cell's schedule and points so far: what its checkpoint keeps besides the
/// learner, its batch and the wall time ([`PpoProgress`]).
struct PpoState {
    points: Vec<EvalPoint>,
    /// Iterations done (the index of the next one).
    iteration: u64,
    /// Training env steps done.
    done: u64,
    /// The step at or after which the next evaluation is.
    next_eval: u64,
    gradient_steps: u64,
}

/// An MT-PPO cell's learner (its learning rate annealed over the cell's iterations) with its
/// batch of training environments (`envs_per_task` copies of each task) and its budget.
struct PpoLearner {
    mt: MtPpo,
    vec: VecEnv,
    /// Steps per copy per rollout.
    steps: usize,
    /// Env steps of one iteration, over all copies.
    per_iter: u64,
    iterations: u64,
}

impl PpoLearner {
    fn new(
        config: &MorphologyConfig,
        split: &TaskSplit,
        make: &MakeEnv<'_>,
        seed: u64,
    ) -> Result<Self> {
        let env0 = make(&split.train[0])?;
        let mut mt = MtPpo::new(
            config.mtppo.clone(),
            split.train.clone(),
            env0.observation_space(),
            env0.action_space(),
            derive_seed(seed, &[STREAM_MTPPO]),
        )?;
        let steps = config.mtppo.ppo.num_steps;
        let per_iter = (mt.num_envs() * steps) as u64;
        let iterations = (config.total_steps / per_iter).max(1);
        mt.ppo_mut().anneal_over(iterations);
        let ept = config.mtppo.envs_per_task;
        let train = &split.train;
        let vec = mt.make_vec_env(|i| make(&train[i / ept]), 1)?;
        Ok(PpoLearner {
            mt,
            vec,
            steps,
            per_iter,
            iterations,
        })
    }

    /// Puts the checkpoint's learner and batch in place; returns the schedule and points it
    /// kept and the wall seconds already spent.
    fn resume(&mut self, ck: &Checkpoint) -> Result<(PpoState, f64)> {
        let (obs, act) = (self.vec.observation_space(), self.vec.action_space());
        *self.mt.ppo_mut() = Ppo::load(ck, "ppo", obs, act)?;
        self.vec.restore(&ck.json::<VecEnvSnapshot>("vec_env")?)?;
        let p: PpoProgress = ck.json("progress")?;
        let state = PpoState {
            points: p.points.iter().map(SavedPoint::restore).collect(),
            iteration: p.iteration,
            done: p.done,
            next_eval: p.next_eval,
            gradient_steps: p.gradient_steps,
        };
        Ok((state, f64::from_bits(p.wall_seconds)))
    }

    /// The cell's checkpoint right after an evaluation: the learner, its batch and `state`.
    fn checkpoint(&self, state: &PpoState, wall_seconds: f64) -> Result<Checkpoint> {
        let mut ck = Checkpoint::new();
        self.mt.ppo().save(&mut ck, "ppo")?;
        ck.set_json("vec_env", &self.vec.snapshot()?)?;
        ck.set_json(
            "progress",
            &PpoProgress {
                points: state.points.iter().map(SavedPoint::of).collect(),
                iteration: state.iteration,
                done: state.done,
                next_eval: state.next_eval,
                gradient_steps: state.gradient_steps,
                wall_seconds: wall_seconds.to_bits(),
            },
        )?;
        Ok(ck)
    }
}

fn run_mtppo(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    seed: u64,
    cell: Option<&Cell<'_>>,
) -> Result<JobCurve> {
    let mut sitting = Sitting::begin(cell);
    let mut l = PpoLearner::new(config, split, make, seed)?;
    let eval = Evaluator::new(config, split, make, seed);
    let mut recent = Vec::new();
    let mut st = match sitting.resume()? {
        // The point before training has no training episodes (its train return is NaN).
        None => PpoState {
            points: vec![eval.mtppo_point(&mut l.mt, 0, 0, &mut recent)?],
            iteration: 0,
            done: 0,
            next_eval: config.eval_every,
            gradient_steps: 0,
        },
        Some(ck) => {
            let (st, wall_before) = l.resume(&ck)?;
            sitting.before = wall_before;
            st
        }
    };
    let mut board = match cell {
        Some(c) => Some(c.board("mtppo", seed, &st.points, &[])?),
        None => None,
    };
    while st.iteration < l.iterations {
        let last = st.iteration + 1 == l.iterations;
        st.iteration += 1;
        if let Some(s) = sitting.stop_after()
            && st.done >= s
        {
            return Err(stopped(st.done));
        }
        let buf = l.mt.collect(&mut l.vec, l.steps)?;
        recent.extend(buf.episodes.iter().map(|e| e.episode_return));
        st.gradient_steps += l.mt.update(&buf)?.minibatches as u64;
        st.done += l.per_iter;
        if st.done < st.next_eval && !last {
            continue;
        }
        while st.next_eval <= st.done {
            st.next_eval += config.eval_every;
        }
        let point = eval.mtppo_point(&mut l.mt, st.points.len() as u64, st.done, &mut recent)?;
        st.points.push(point);
        if let Some(b) = &mut board {
            b.push(&st.points, &[])?;
        }
        sitting.checkpoint_if_due(last, st.points.len(), |wall| l.checkpoint(&st, wall))?;
    }
    sitting.keep_policy(|ck| l.mt.ppo().save(ck, "ppo"))?;
    Ok(JobCurve {
        method: "mtppo".into(),
        seed,
        points: st.points,
        gradient_steps: st.gradient_steps,
        wall_seconds: sitting.wall_seconds(),
        adaptation: Vec::new(),
    })
}

/// Where one (family, seed) cell of a study stands (`metarl study morphology --status`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CellStatus {
    /// `mtppo-seed1`, `mql-seed2`, ...: the cell's file stem in `cells/`.
    pub cell: String,
    /// `done`, `running` (a checkpoint, the cell unfinished), `started` (its curves'
    /// TensorBoard runs begun, no checkpoint yet: killed now, it starts over) or
    /// `not started`.
    pub state: String,
    /// Training env steps of the cell's latest evaluation.
    pub env_steps: u64,
    /// The cell's budget (the study's `total_steps`).
    pub total_steps: u64,
    /// Mean evaluation return at that point (MQL cells: TD3-context's, unadapted), if any.
    pub eval_return: Option<f64>,
    /// MQL cells: the adapted copy's return at that point.
    pub adapted_return: Option<f64>,
    /// Wall time spent on the cell so far, over all sittings.
    pub wall_seconds: f64,
    /// A running cell's time to finish at the rate it has had so far (its sittings' wall time
    /// per env step; the steps after its last checkpoint are redone after a kill).
    pub eta_seconds: Option<f64>,
}

/// The state of every cell of the study in run folder `dir`, from the finished cells' curves
/// and the checkpoints' headers (nothing is loaded into a learner, so this is quick even with
/// replay buffers of hundreds of megabytes, and safe while the study runs).
pub fn status(dir: &Path) -> Result<Vec<CellStatus>> {
    let (config, files) = cell_files(dir)?;
    let last = |points: &[EvalPoint]| points.last().map(|p| (p.env_steps, p.eval_return));
    let mut out = Vec::new();
    for CellFiles {
        family,
        stem,
        done,
        checkpoint,
        board,
        ..
    } in files
    {
        let mut st = CellStatus {
            cell: stem,
            state: "not started".into(),
            env_steps: 0,
            total_steps: config.total_steps,
            eval_return: None,
            adapted_return: None,
            wall_seconds: 0.0,
            eta_seconds: None,
        };
        if done.is_file() {
            st.state = "done".into();
            for c in &read_finished(&done)? {
                let (steps, ret) = last(&c.points).unwrap_or((0, f64::NAN));
                st.env_steps = st.env_steps.max(steps);
                st.wall_seconds = c.wall_seconds;
                match c.method.as_str() {
                    "mql" => st.adapted_return = Some(ret),
                    _ => st.eval_return = Some(ret),
                }
            }
        } else if checkpoint.is_file() {
            st.state = "running".into();
            let (steps, ret, adapted, wall) = match read_progress(&checkpoint, family)? {
                Progress::Mql(p) => {
                    let (steps, ret) = last(&p.plain).unwrap_or((0, f64::NAN));
                    let adapted = last(&p.adapted).map(|a| a.1);
                    (steps, Some(ret), adapted, p.wall_seconds)
                }
                Progress::Ppo(p) => {
                    let (steps, ret) = last(&p.points).unwrap_or((0, f64::NAN));
                    (steps, Some(ret), None, p.wall_seconds)
                }
            };
            st.env_steps = steps;
            st.eval_return = ret;
            st.adapted_return = adapted;
            st.wall_seconds = wall;
            if steps > 0 {
                let left = config.total_steps.saturating_sub(steps) as f64;
                st.eta_seconds = Some(st.wall_seconds / steps as f64 * left);
            }
        } else if board.is_dir() {
            // A cell makes its TensorBoard run when it begins, long before its first
            // checkpoint on the paper preset (25k steps, minutes of MQL).
            st.state = "started".into();
        }
        out.push(st);
    }
    Ok(out)
}

/// The curves of the study in run folder `dir` so far, for a figure of a study still running:
/// a finished cell's curves whole, a running cell's up to its last checkpoint (read from the
/// checkpoint's header, like [`status`]); cells not started give none.
pub(super) fn curves_so_far(dir: &Path) -> Result<Vec<JobCurve>> {
    let (config, files) = cell_files(dir)?;
    let mut out = Vec::new();
    for CellFiles {
        family,
        seed,
        done,
        checkpoint,
        ..
    } in files
    {
        if done.is_file() {
            out.extend(read_finished(&done)?);
        } else if checkpoint.is_file() {
            out.extend(match read_progress(&checkpoint, family)? {
                Progress::Mql(p) => {
                    let pts = MqlPoints {
                        plain: p.plain,
                        adapted: p.adapted,
                        adapt_stats: p.adaptation,
                    };
                    mql_curves(&config, seed, pts, p.gradient_steps, p.wall_seconds)
                }
                Progress::Ppo(p) => vec![JobCurve {
                    method: "mtppo".into(),
                    seed,
                    points: p.points,
                    gradient_steps: p.gradient_steps,
                    wall_seconds: p.wall_seconds,
                    adaptation: Vec::new(),
                }],
            });
        }
    }
    Ok(out)
}

/// Where one cell of a study keeps its files.
struct CellFiles {
    family: &'static str,
    seed: u64,
    stem: String,
    /// The finished cell's curves (`cells/<stem>.json`).
    done: PathBuf,
    /// The running cell's last checkpoint (`cells/<stem>.safetensors`).
    checkpoint: PathBuf,
    /// The TensorBoard run of the cell's (first) curve, `tb/<stem>`, made when the cell begins.
    board: PathBuf,
}

/// The config of the study in run folder `dir` and its cells' files, in `--status` order
/// (family, then seed).
fn cell_files(dir: &Path) -> Result<(MorphologyConfig, Vec<CellFiles>)> {
    let config = load_config(dir)?;
    let run = RunDir::open(dir)?;
    let (cells, boards) = (run.file(CELLS), run.file(BOARD));
    let mut files = Vec::new();
    for family in families(&config) {
        for &seed in &config.seeds {
            let stem = Cells::stem(family, seed);
            files.push(CellFiles {
                family,
                seed,
                done: cells.join(format!("{stem}.json")),
                checkpoint: cells.join(format!("{stem}.safetensors")),
                board: boards.join(&stem),
                stem,
            });
        }
    }
    Ok((config, files))
}

/// The curves of a finished cell (`cells/<cell>.json`).
fn read_finished(path: &Path) -> Result<Vec<JobCurve>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let saved: Vec<SavedCurve> = serde_json::from_str(&text).map_err(|e| Error::Corrupt {
        path: path.to_path_buf(),
        what: format!("not a finished cell: {e}"),
    })?;
    Ok(saved.iter().map(SavedCurve::restore).collect())
}

/// A running cell's progress as of its last checkpoint, its floats restored.
enum Progress {
    Mql(MqlSoFar),
    Ppo(PpoSoFar),
}

struct MqlSoFar {
    plain: Vec<EvalPoint>,
    adapted: Vec<EvalPoint>,
    adaptation: Vec<AdaptStats>,
    gradient_steps: u64,
    wall_seconds: f64,
}

struct PpoSoFar {
    points: Vec<EvalPoint>,
    gradient_steps: u64,
    wall_seconds: f64,
}

/// The `progress` metadata of cell checkpoint `path` (of family `family`), read from the
/// header alone: the learner and its replay buffers are not loaded.
fn read_progress(path: &Path, family: &str) -> Result<Progress> {
    let meta = Checkpoint::read_metadata(path)?;
    let progress = meta.get("progress").ok_or_else(|| Error::Corrupt {
        path: path.to_path_buf(),
        what: "no `progress` metadata: not a study cell".into(),
    })?;
    let bad = |e: serde_json::Error| Error::Corrupt {
        path: path.to_path_buf(),
        what: format!("unreadable progress: {e}"),
    };
    let points = |v: &[SavedPoint]| v.iter().map(SavedPoint::restore).collect();
    Ok(if family == "mql" {
        let p: MqlProgress = serde_json::from_str(progress).map_err(bad)?;
        // The learner's counters are in its own metadata (`mql.state`, see `Mql::save`).
        let state: serde_json::Value = meta
            .get("mql.state")
            .map(|s| serde_json::from_str(s))
            .transpose()
            .map_err(bad)?
            .unwrap_or_default();
        let gradient_steps =
            state["counters"]["updates"]
                .as_u64()
                .ok_or_else(|| Error::Corrupt {
                    path: path.to_path_buf(),
                    what: "no MQL counters (`mql.state`)".into(),
                })?;
        Progress::Mql(MqlSoFar {
            plain: points(&p.plain),
            adapted: points(&p.adapted),
            adaptation: p.adaptation.iter().map(SavedAdapt::restore).collect(),
            gradient_steps,
            wall_seconds: f64::from_bits(p.wall_seconds),
        })
    } else {
        let p: PpoProgress = serde_json::from_str(progress).map_err(bad)?;
        Progress::Ppo(PpoSoFar {
            points: points(&p.points),
            gradient_steps: p.gradient_steps,
            wall_seconds: f64::from_bits(p.wall_seconds),
        })
    })
}

/// Runs one job without checkpoints: `mtppo`, or `mql` (the curves of whichever of MQL and
/// TD3-context the config asks for, from one training run).
pub fn run_job(
    config: &MorphologyConfig,
    split: &TaskSplit,
    make: &MakeEnv<'_>,
    family: &str,
    seed: u64,
) -> Result<Vec<JobCurve>> {
    match family {
        "mtppo" => Ok(vec![run_mtppo(config, split, make, seed, None)?]),
        "mql" => run_mql(config, split, make, seed, None),
        other => Err(Error::invalid("job", other, "mtppo, mql")),
    }
}
