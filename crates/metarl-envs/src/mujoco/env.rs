//! The locomotion environments: one type, [`Locomotion`], for both bodies and every
//! objective, because everything but the reward's first term and the observation layout is
//! shared (see `docs/envs.md` for the definitions and every deviation from Gymnasium).

use super::sim::{self, Built, Sim, SimState};
use super::{ANT, CHEETAH};
use metarl_core::env::{check_action, state};
use metarl_core::rng::unit_f64;
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, StepInfo, Task, TimeLimit, rng_from};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Which body.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BodyKind {
    /// The planar cheetah (HalfCheetah-v5), 2 legs: back, front.
    HalfCheetah,
    /// The quadruped (Ant-v5), 4 legs: front-left, front-right, back, right-back.
    Ant,
}

impl BodyKind {
    /// Number of legs (the length of a per-leg [`Task::LegScale`]).
    pub fn legs(self) -> usize {
        self.def().legs.len()
    }

    /// The legs' spec elements, in the order of per-leg scale factors.
    pub fn leg_parts(self) -> &'static [super::Leg] {
        self.def().legs
    }

    pub(crate) fn def(self) -> &'static sim::BodyDef {
        match self {
            BodyKind::HalfCheetah => &CHEETAH,
            BodyKind::Ant => &ANT,
        }
    }

    /// The embedded MJCF model.
    pub fn xml(self) -> &'static str {
        match self {
            BodyKind::HalfCheetah => include_str!("models/half_cheetah.xml"),
            BodyKind::Ant => include_str!("models/ant.xml"),
        }
    }
}

/// What the first reward term rewards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// Run forward (+x) as fast as possible; tasks are leg scales.
    Run,
    /// Run at a target forward velocity; tasks are [`Task::Velocity`].
    Velocity,
    /// Run forward or backward; tasks are [`Task::Direction`] with value +1 or -1.
    Direction,
    /// Walk to a goal in the plane; tasks are [`Task::Goal`] with 2 coordinates.
    Goal,
}

/// One named environment: a body and an objective.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kind {
    /// The body.
    pub body: BodyKind,
    /// The objective.
    pub objective: Objective,
}

/// The names [`Kind::from_name`] accepts, sorted.
pub const NAMES: [&str; 6] = [
    "ant",
    "ant-dir",
    "ant-goal",
    "half-cheetah",
    "half-cheetah-dir",
    "half-cheetah-vel",
];

impl Kind {
    /// The kind registered under `name` (see [`NAMES`]).
    pub fn from_name(name: &str) -> Result<Kind> {
        use BodyKind::*;
        use Objective::*;
        let (body, objective) = match name {
            "half-cheetah" => (HalfCheetah, Run),
            "half-cheetah-vel" => (HalfCheetah, Velocity),
            "half-cheetah-dir" => (HalfCheetah, Direction),
            "ant" => (Ant, Run),
            "ant-dir" => (Ant, Direction),
            "ant-goal" => (Ant, Goal),
            other => return Err(Error::invalid("env.name", other, NAMES.join(", "))),
        };
        Ok(Kind { body, objective })
    }

    /// The registered name.
    pub fn name(self) -> &'static str {
        use BodyKind::*;
        use Objective::*;
        match (self.body, self.objective) {
            (HalfCheetah, Run) => "half-cheetah",
            (HalfCheetah, Velocity) => "half-cheetah-vel",
            (HalfCheetah, Direction) => "half-cheetah-dir",
            (HalfCheetah, Goal) => "half-cheetah-goal",
            (Ant, Run) => "ant",
            (Ant, Velocity) => "ant-vel",
            (Ant, Direction) => "ant-dir",
            (Ant, Goal) => "ant-goal",
        }
    }

    /// The task the environment starts with.
    pub fn default_task(self) -> Task {
        match self.objective {
            Objective::Run => Task::Default,
            Objective::Velocity => Task::Velocity { target: 1.0 },
            Objective::Direction => Task::Direction { value: 1.0 },
            Objective::Goal => Task::Goal {
                position: vec![3.0, 0.0],
            },
        }
    }

    /// Default control-cost weight: Gymnasium v5's for running (0.1 cheetah, 0.5 ant), MAML's
    /// 0.05 for the cheetah's velocity and direction tasks.
    pub fn default_ctrl_cost_weight(self) -> f64 {
        match (self.body, self.objective) {
            (BodyKind::HalfCheetah, Objective::Run) => 0.1,
            (BodyKind::HalfCheetah, _) => 0.05,
            (BodyKind::Ant, _) => 0.5,
        }
    }
}

/// Settings shared by the locomotion environments; defaults are Gymnasium v5's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocomotionConfig {
    /// Steps after which an episode is truncated (Gymnasium's TimeLimit: 1000).
    pub max_episode_steps: usize,
    /// Half-width of the uniform noise on the initial qpos and scale of the Gaussian noise on
    /// the initial qvel (0.1).
    pub reset_noise_scale: f64,
    /// Weight of the control cost; `None` takes [`Kind::default_ctrl_cost_weight`].
    pub ctrl_cost_weight: Option<f64>,
    /// Allowed leg scale factors `[low, high]`, also the range of the task distribution.
    pub scale_range: [f64; 2],
    /// Ant only: end the episode when the torso leaves the healthy height range (true).
    pub terminate_when_unhealthy: bool,
}

impl Default for LocomotionConfig {
    fn default() -> Self {
        LocomotionConfig {
            max_episode_steps: 1000,
            reset_noise_scale: 0.1,
            ctrl_cost_weight: None,
            scale_range: [0.5, 2.0],
            terminate_when_unhealthy: true,
        }
    }
}

/// Hard limits on [`LocomotionConfig::scale_range`]: shorter legs vanish into the torso's
/// capsule, longer ones make a body the motors cannot lift.
pub const SCALE_LIMITS: [f64; 2] = [0.1, 5.0];

impl LocomotionConfig {
    fn validate(&self) -> Result<()> {
        use metarl_core::validate::{at_least, non_negative};
        at_least("env.max_episode_steps", self.max_episode_steps as u64, 1)?;
        non_negative("env.reset_noise_scale", self.reset_noise_scale)?;
        if let Some(w) = self.ctrl_cost_weight {
            non_negative("env.ctrl_cost_weight", w)?;
        }
        let [lo, hi] = self.scale_range;
        if !(lo.is_finite()
            && hi.is_finite()
            && SCALE_LIMITS[0] <= lo
            && lo <= hi
            && hi <= SCALE_LIMITS[1])
        {
            return Err(Error::invalid(
                "env.scale_range",
                format!("[{lo}, {hi}]"),
                format!(
                    "[low, high] with {} <= low <= high <= {}",
                    SCALE_LIMITS[0], SCALE_LIMITS[1]
                ),
            ));
        }
        Ok(())
    }
}

/// Ant-v5 constants.
const ANT_CONTACT_COST_WEIGHT: f64 = 5e-4;
const ANT_HEALTHY_REWARD: f64 = 1.0;
const ANT_HEALTHY_Z: [f64; 2] = [0.2, 1.0];
/// Frame skip of both v5 environments.
pub const FRAME_SKIP: usize = 5;

/// A capsule (or, with `a == b`, a sphere) of the body in world coordinates, for drawings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// One end of the axis.
    pub a: [f64; 3],
    /// The other end.
    pub b: [f64; 3],
    /// Radius.
    pub radius: f64,
}

/// HalfCheetah or Ant on MuJoCo, with one of the [`Objective`]s.
pub struct Locomotion {
    kind: Kind,
    config: LocomotionConfig,
    xml: Arc<str>,
    sim: Sim,
    lift: f64,
    scales: Vec<f64>,
    task: Task,
    obs_space: Space,
    act_space: Space,
    rng: Rng,
    ctrl: Vec<f64>,
    clock: TimeLimit,
    running: bool,
    terms: [(&'static str, f64); 4],
    dt: f64,
}

impl Locomotion {
    /// The environment `kind` on its embedded model.
    pub fn new(kind: Kind, config: LocomotionConfig) -> Result<Self> {
        Self::from_xml(kind, kind.body.xml(), config)
    }

    /// The environment `kind` on the MJCF model `xml`, which must have the bodies, geoms and
    /// sizes of the embedded one (same names, qpos length and actuators).
    pub fn from_xml(kind: Kind, xml: &str, config: LocomotionConfig) -> Result<Self> {
        config.validate()?;
        let def = kind.body.def();
        let scales = vec![1.0; def.legs.len()];
        let Built { model, lift } = sim::build(def, xml, &scales)?;
        let dt = model.opt().timestep * FRAME_SKIP as f64;
        let obs_dim = match kind.body {
            BodyKind::HalfCheetah => 17,
            BodyKind::Ant => 105,
        };
        let mut env = Locomotion {
            kind,
            config,
            xml: Arc::from(xml),
            sim: Sim::new(model, FRAME_SKIP),
            lift,
            scales,
            task: Task::Default,
            obs_space: Space::uniform_box(obs_dim, f32::NEG_INFINITY, f32::INFINITY),
            act_space: Space::uniform_box(def.nu, -1.0, 1.0),
            rng: rng_from(0),
            ctrl: vec![0.0; def.nu],
            clock: TimeLimit::default(),
            running: false,
            terms: [
                ("forward", 0.0),
                ("ctrl_cost", 0.0),
                ("contact_cost", 0.0),
                ("healthy", 0.0),
            ],
            dt,
        };
        if kind.objective == Objective::Goal {
            env.terms[0].0 = "goal";
        }
        env.task = kind.default_task();
        Ok(env)
    }

    /// The environment registered as `name` (see [`NAMES`]).
    pub fn by_name(name: &str, config: LocomotionConfig) -> Result<Self> {
        Self::new(Kind::from_name(name)?, config)
    }

    /// Body and objective.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// The settings.
    pub fn config(&self) -> &LocomotionConfig {
        &self.config
    }

    /// The compiled model in force (for inspection: masses, geom sizes, ...).
    pub fn model(&self) -> &mujoco_rs::prelude::MjModel {
        &self.sim.model
    }

    /// The current leg scales, one per leg.
    pub fn scales(&self) -> &[f64] {
        &self.scales
    }

    /// How far the root body was raised so the scaled legs start clear of the floor (m).
    pub fn lift(&self) -> f64 {
        self.lift
    }

    /// Time per environment step (timestep x frame skip = 0.05 s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// `qpos` of the running simulation.
    pub fn qpos(&self) -> &[f64] {
        self.sim.data.qpos()
    }

    /// `qvel` of the running simulation.
    pub fn qvel(&self) -> &[f64] {
        self.sim.data.qvel()
    }

    /// Sets the simulation state mid-episode (tests, demonstrations); lengths must match.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        let (nq, nv) = (self.qpos().len(), self.qvel().len());
        if qpos.len() != nq || qvel.len() != nv {
            return Err(Error::Usage(format!(
                "{}: set_state needs {nq} qpos and {nv} qvel values, got {} and {}",
                self.kind.name(),
                qpos.len(),
                qvel.len()
            )));
        }
        self.sim.reset_to(qpos, qvel);
        Ok(())
    }

    /// The body's capsules in world coordinates (floor excluded), for stick drawings.
    pub fn capsules(&self) -> Vec<Capsule> {
        use mujoco_rs::prelude::MjtGeomBase;
        let m = &self.sim.model;
        let d = &self.sim.data;
        let (types, size) = (m.geom_type(), m.geom_size());
        let (pos, mat) = (d.geom_xpos(), d.geom_xmat());
        let mut out = Vec::new();
        for g in 0..m.ngeom() as usize {
            let p = pos[g];
            match types[g] {
                MjtGeomBase::mjGEOM_CAPSULE => {
                    let h = size[g][1];
                    let axis = [mat[g][2], mat[g][5], mat[g][8]];
                    let a = std::array::from_fn(|i| p[i] - h * axis[i]);
                    let b = std::array::from_fn(|i| p[i] + h * axis[i]);
                    out.push(Capsule {
                        a,
                        b,
                        radius: size[g][0],
                    });
                }
                MjtGeomBase::mjGEOM_SPHERE => out.push(Capsule {
                    a: p,
                    b: p,
                    radius: size[g][0],
                }),
                _ => {}
            }
        }
        out
    }

    /// Checks and expands leg scales to one per leg.
    fn check_scales(&self, scales: &[f64]) -> Result<Vec<f64>> {
        let n = self.kind.body.legs();
        let [lo, hi] = self.config.scale_range;
        if scales.len() != 1 && scales.len() != n {
            return Err(Error::invalid(
                "task.scales",
                format!("{scales:?}"),
                format!(
                    "one scale for all legs or one per leg ({n} for {})",
                    self.kind.body.def().name
                ),
            ));
        }
        if let Some(&k) = scales
            .iter()
            .find(|k| !(k.is_finite() && lo <= **k && **k <= hi))
        {
            return Err(Error::invalid(
                "task.scales",
                k,
                format!("leg scale factors in [{lo}, {hi}] (env.scale_range)"),
            ));
        }
        Ok(if scales.len() == 1 {
            vec![scales[0]; n]
        } else {
            scales.to_vec()
        })
    }

    fn rebuild(&mut self, scales: Vec<f64>) -> Result<()> {
        if scales == self.scales {
            return Ok(());
        }
        let Built { model, lift } = sim::build(self.kind.body.def(), &self.xml, &scales)?;
        self.sim = Sim::new(model, FRAME_SKIP);
        self.lift = lift;
        self.scales = scales;
        Ok(())
    }

    fn root_xy(&self) -> [f64; 2] {
        match self.kind.body {
            BodyKind::HalfCheetah => [self.sim.data.qpos()[0], 0.0],
            // Ant-v5 measures the torso body's position (body 1), not qpos.
            BodyKind::Ant => {
                let p = self.sim.data.xpos()[1];
                [p[0], p[1]]
            }
        }
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let d = &self.sim.data;
        let skip = match self.kind.body {
            BodyKind::HalfCheetah => 1,
            BodyKind::Ant => 2,
        };
        let mut i = 0;
        for &v in d.qpos()[skip..].iter().chain(d.qvel()) {
            obs[i] = v as f32;
            i += 1;
        }
        if self.kind.body == BodyKind::Ant {
            for row in &d.cfrc_ext()[1..] {
                for &v in row {
                    obs[i] = v.clamp(-1.0, 1.0) as f32;
                    i += 1;
                }
            }
        }
        // An unstable state must not hand NaN to a learner; the episode ends with it anyway.
        for o in obs.iter_mut() {
            if !o.is_finite() {
                *o = 0.0;
            }
        }
    }

    fn healthy(&self) -> bool {
        let d = &self.sim.data;
        let z = d.qpos()[2];
        let max_scale = self.scales.iter().copied().fold(1.0, f64::max);
        let finite = d.qpos().iter().chain(d.qvel()).all(|v| v.is_finite());
        finite && ANT_HEALTHY_Z[0] <= z && z <= ANT_HEALTHY_Z[1] * max_scale + self.lift
    }

    fn ctrl_cost_weight(&self) -> f64 {
        self.config
            .ctrl_cost_weight
            .unwrap_or_else(|| self.kind.default_ctrl_cost_weight())
    }
}

impl Locomotion {
    /// The step whose simulation went unstable: truncated whatever the clock says (the clock
    /// still counts the step), reward 0, a finite observation and a line on stderr.
    fn unstable_step(&mut self, problem: &str, obs: &mut [f32]) -> StepInfo {
        eprintln!(
            "[metarl] {}: simulation unstable at step {} ({problem}); episode truncated",
            self.name(),
            self.clock.elapsed() + 1
        );
        self.clock.tick(self.config.max_episode_steps);
        self.running = false;
        for t in &mut self.terms {
            t.1 = 0.0;
        }
        self.write_obs(obs);
        StepInfo {
            reward: 0.0,
            terminated: false,
            truncated: true,
            success: false,
            unstable: true,
        }
    }

    /// The reward of the step that moved the root from `before` (recorded by term in
    /// `self.terms`) and whether the body became unhealthy (terminated).
    fn reward_after(&mut self, before: [f64; 2]) -> (f64, bool) {
        let after = self.root_xy();
        let vx = (after[0] - before[0]) / self.dt;
        let ctrl_cost = self.ctrl_cost_weight() * self.ctrl.iter().map(|u| u * u).sum::<f64>();
        let first = match &self.task {
            Task::Velocity { target } => -(vx - target).abs(),
            Task::Direction { value } => value * vx,
            Task::Goal { position } => {
                -((after[0] - position[0]).abs() + (after[1] - position[1]).abs())
            }
            _ => vx,
        };
        let mut terminated = false;
        let (contact_cost, healthy) = match self.kind.body {
            BodyKind::HalfCheetah => (0.0, 0.0),
            BodyKind::Ant => {
                let c: f64 = self.sim.data.cfrc_ext()[1..]
                    .iter()
                    .flatten()
                    .map(|f| f.clamp(-1.0, 1.0).powi(2))
                    .sum();
                let h = self.healthy();
                terminated = self.config.terminate_when_unhealthy && !h;
                (
                    ANT_CONTACT_COST_WEIGHT * c,
                    if h { ANT_HEALTHY_REWARD } else { 0.0 },
                )
            }
        };
        self.terms[0].1 = first;
        self.terms[1].1 = -ctrl_cost;
        self.terms[2].1 = -contact_cost;
        self.terms[3].1 = healthy;
        let reward = first - ctrl_cost - contact_cost + healthy;
        (reward, terminated)
    }
}

impl Env for Locomotion {
    fn name(&self) -> &str {
        self.kind.name()
    }

    fn observation_space(&self) -> &Space {
        &self.obs_space
    }

    fn action_space(&self) -> &Space {
        &self.act_space
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.config.max_episode_steps)
    }

    fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        let n = match self.kind.body {
            BodyKind::HalfCheetah => 2,
            BodyKind::Ant => 4,
        };
        self.terms[..n].to_vec()
    }

    fn task(&self) -> Task {
        self.task.clone()
    }

    fn set_task(&mut self, task: &Task) -> Result<()> {
        let name = self.kind.name();
        let wrong = |t: &Task| {
            Error::Usage(format!(
                "environment `{name}` takes {} tasks; got {}",
                match self.kind.objective {
                    Objective::Run => "leg-scale (or default)",
                    Objective::Velocity => "velocity",
                    Objective::Direction => "direction",
                    Objective::Goal => "goal",
                },
                t.describe()
            ))
        };
        match (self.kind.objective, task) {
            (Objective::Run, Task::Default) => self.rebuild(vec![1.0; self.kind.body.legs()])?,
            (Objective::Run, Task::LegScale { scales }) => {
                let s = self.check_scales(scales)?;
                self.rebuild(s)?;
            }
            (Objective::Velocity, Task::Velocity { target }) => {
                if !target.is_finite() {
                    return Err(Error::invalid(
                        "task.target",
                        target,
                        "a finite velocity (m/s)",
                    ));
                }
            }
            (Objective::Direction, Task::Direction { value }) => {
                if *value != 1.0 && *value != -1.0 {
                    return Err(Error::invalid(
                        "task.value",
                        value,
                        "+1 (forward) or -1 (backward)",
                    ));
                }
            }
            (Objective::Goal, Task::Goal { position }) => {
                if position.len() != 2 || position.iter().any(|v| !v.is_finite()) {
                    return Err(Error::invalid(
                        "task.position",
                        format!("{position:?}"),
                        "two finite coordinates [x, y] (m)",
                    ));
                }
            }
            (_, other) => return Err(wrong(other)),
        }
        self.task = task.clone();
        self.running = false;
        Ok(())
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        if let Some(s) = seed {
            self.rng = rng_from(s);
        }
        let s = self.config.reset_noise_scale;
        let qpos: Vec<f64> = self
            .sim
            .qpos0()
            .iter()
            .map(|&q| q + s * (2.0 * unit_f64(&mut self.rng) - 1.0))
            .collect();
        let nv = self.sim.model.nv() as usize;
        let qvel: Vec<f64> = (0..nv)
            .map(|_| {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                s * n
            })
            .collect();
        self.sim.reset_to(&qpos, &qvel);
        self.sim.data.rne_post_constraint();
        self.clock.reset();
        self.running = true;
        for t in &mut self.terms {
            t.1 = 0.0;
        }
        self.write_obs(obs);
        Ok(())
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        check_action(&self.act_space, action)?;
        let ActionRef::Continuous(a) = action else {
            return Err(Error::InvalidAction(format!(
                "{} takes a torque vector",
                self.name()
            )));
        };
        if !self.running {
            return Err(Error::Usage(format!(
                "{}: step called before reset, after the episode ended or after set_task",
                self.name()
            )));
        }
        for (c, &x) in self.ctrl.iter_mut().zip(a) {
            *c = f64::from(x);
        }
        let before = self.root_xy();
        let contact_forces = self.kind.body == BodyKind::Ant;
        if let Some(problem) = self.sim.advance(&self.ctrl, contact_forces) {
            return Ok(self.unstable_step(&problem, obs));
        }
        let (reward, terminated) = self.reward_after(before);
        let truncated = self.clock.tick(self.config.max_episode_steps);
        if terminated || truncated {
            self.running = false;
        }
        self.write_obs(obs);
        Ok(StepInfo {
            reward,
            terminated,
            truncated,
            success: false,
            unstable: false,
        })
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        let s = Saved {
            sim: self.sim.save(),
            rng: self.rng.clone(),
            task: self.task.clone(),
            elapsed: self.clock.elapsed(),
            running: self.running,
            terms: self.terms.iter().map(|t| t.1.to_bits()).collect(),
        };
        state::encode(self.kind.name(), &s)
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let s: Saved = state::decode(self.kind.name(), bytes)?;
        self.set_task(&s.task)?;
        self.sim.load(self.kind.name(), &s.sim)?;
        self.rng = s.rng;
        self.clock = TimeLimit::at(s.elapsed);
        self.running = s.running;
        for (t, b) in self.terms.iter_mut().zip(&s.terms) {
            t.1 = f64::from_bits(*b);
        }
        Ok(())
    }
}

#[derive(Serialize, Deserialize)]
struct Saved {
    sim: SimState,
    rng: Rng,
    task: Task,
    elapsed: usize,
    running: bool,
    terms: Vec<u64>,
}
