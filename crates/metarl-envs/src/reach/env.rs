//! [`ReachEnv`]: the kinematic Panda reach environment, and the episode bookkeeping it shares
//! with [`super::Point3dEnv`].

use super::config::{ActionMode, MAX_DISTRACTORS, ReachConfig};
use super::kinematics::{
    self, ArmFrames, Collision, DOF, IkOptions, Joints, Mat3, READY_POSE, Vec3,
};
use super::tasks::{self, SPAWN_MAX, SPAWN_MIN, TRAIN_TARGETS};
use metarl_core::env::{check_action, state};
use metarl_core::rng::{rng_from, unit_f64};
use metarl_core::validate::Validate;
use metarl_core::{ActionRef, Env, Error, Result, Rng, Space, StepInfo, Task, TimeLimit};

/// Why an action was illegal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Illegal {
    /// The commanded fingertip position lies outside the workspace box.
    OutsideWorkspace {
        /// The commanded position.
        position: Vec3,
    },
    /// The IK solve did not converge within its iterations (out of reach or a singularity).
    IkDidNotConverge {
        /// The remaining position error (m).
        position_error: f64,
    },
    /// The IK solution violates a joint limit.
    JointLimit {
        /// Joint index (0-based).
        joint: usize,
        /// The offending angle (rad).
        value: f64,
    },
    /// The IK solution puts a link into the table or the base column.
    Collision(Collision),
}

impl std::fmt::Display for Illegal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Illegal::OutsideWorkspace { position: p } => {
                write!(
                    f,
                    "target ({:.4}, {:.4}, {:.4}) outside the workspace",
                    p[0], p[1], p[2]
                )
            }
            Illegal::IkDidNotConverge { position_error } => {
                write!(
                    f,
                    "IK did not converge ({:.2} mm left)",
                    position_error * 1000.0
                )
            }
            Illegal::JointLimit { joint, value } => write!(
                f,
                "joint {} at {value:.4} rad outside [{}, {}]",
                joint + 1,
                kinematics::JOINT_LOWER[*joint],
                kinematics::JOINT_UPPER[*joint]
            ),
            Illegal::Collision(Collision::BelowTable { point }) => {
                write!(f, "arm point {point} below the table")
            }
            Illegal::Collision(Collision::BaseColumn { point }) => {
                write!(f, "arm point {point} inside the base column")
            }
        }
    }
}

/// The reward of the last step, split into its parts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Terms {
    distance: f64,
    illegal: f64,
    success_bonus: f64,
}

/// The saved form of [`Core`].
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct CoreState {
    rng: Rng,
    target: Vec<u64>,
    distractors: Vec<Vec<u64>>,
    steps: usize,
    done: bool,
    terms: Vec<u64>,
}

/// Episode bookkeeping shared by `reach` and `point3d`: config, spaces, target, distractors,
/// random stream, step counter, reward and termination rules.
#[derive(Clone, Debug)]
pub(crate) struct Core {
    pub(crate) config: ReachConfig,
    name: &'static str,
    obs_space: Space,
    act_space: Space,
    pub(crate) rng: Rng,
    pub(crate) target: Vec3,
    distractors: [Vec3; MAX_DISTRACTORS],
    clock: TimeLimit,
    done: bool,
    terms: Terms,
    pub(crate) illegal: Option<Illegal>,
}

impl Core {
    pub(crate) fn new(config: ReachConfig, name: &'static str, obs_dim: usize) -> Result<Self> {
        config.validate()?;
        Ok(Core {
            config,
            name,
            obs_space: Space::uniform_box(obs_dim, f32::NEG_INFINITY, f32::INFINITY),
            act_space: Space::uniform_box(3, -1.0, 1.0),
            rng: rng_from(0),
            target: TRAIN_TARGETS[0],
            distractors: [[0.0; 3]; MAX_DISTRACTORS],
            clock: TimeLimit::default(),
            done: false,
            terms: Terms::default(),
            illegal: None,
        })
    }

    pub(crate) fn obs_dim(&self) -> usize {
        self.obs_space.flat_dim()
    }

    /// The episode state as plain data (floats as bit patterns, see
    /// [`metarl_core::env::state`]). `illegal` is not kept: it only explains the last step.
    pub(crate) fn saved(&self) -> CoreState {
        CoreState {
            rng: self.rng.clone(),
            target: state::bits(&self.target),
            distractors: self.distractors.iter().map(|d| state::bits(d)).collect(),
            steps: self.clock.elapsed(),
            done: self.done,
            terms: state::bits(&[
                self.terms.distance,
                self.terms.illegal,
                self.terms.success_bonus,
            ]),
        }
    }

    /// Restores what [`Core::saved`] returned.
    pub(crate) fn restore(&mut self, s: CoreState) -> Result<()> {
        let name = self.name;
        let target = state::from_bits(name, "target", &s.target)?;
        if s.distractors.len() != MAX_DISTRACTORS {
            return Err(Error::Usage(format!(
                "saved state of `{name}`: {} distractors, expected {MAX_DISTRACTORS}",
                s.distractors.len()
            )));
        }
        let mut distractors = [[0.0; 3]; MAX_DISTRACTORS];
        for (d, bits) in distractors.iter_mut().zip(&s.distractors) {
            *d = state::from_bits(name, "distractors", bits)?;
        }
        let [distance, illegal, success_bonus] = state::from_bits(name, "terms", &s.terms)?;
        self.rng = s.rng;
        self.target = target;
        self.distractors = distractors;
        self.clock = TimeLimit::at(s.steps);
        self.done = s.done;
        self.terms = Terms {
            distance,
            illegal,
            success_bonus,
        };
        self.illegal = None;
        Ok(())
    }

    /// Reseeds if asked and clears the episode counters.
    pub(crate) fn begin_episode(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.rng = rng_from(s);
        }
        self.clock.reset();
        self.done = false;
        self.terms = Terms::default();
        self.illegal = None;
    }

    /// Distractors uniform in the spawn box, each at least `distractor_separation` from the
    /// target and from the others. Rejection sampling; after many misses the last draw is kept
    /// (only a tiny box or huge separation could cause that, and distractors are cosmetic).
    pub(crate) fn spawn_distractors(&mut self) {
        let sep2 = self.config.distractor_separation * self.config.distractor_separation;
        for k in 0..self.config.distractors {
            let mut p = [0.0; 3];
            for _ in 0..1000 {
                for (i, pi) in p.iter_mut().enumerate() {
                    *pi = SPAWN_MIN[i] + unit_f64(&mut self.rng) * (SPAWN_MAX[i] - SPAWN_MIN[i]);
                }
                let far = |o: &Vec3| {
                    let d = kinematics::sub(p, *o);
                    d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= sep2
                };
                if far(&self.target) && self.distractors[..k].iter().all(far) {
                    break;
                }
            }
            self.distractors[k] = p;
        }
    }

    /// Validates the action and turns it into a fingertip displacement.
    pub(crate) fn begin_step(&self, action: ActionRef<'_>) -> Result<Vec3> {
        if self.done {
            return Err(Error::Usage(format!(
                "environment `{}`: step after the episode ended (terminated or truncated); call reset first",
                self.name
            )));
        }
        check_action(&self.act_space, action)?;
        let a = match action {
            ActionRef::Continuous(a) => [a[0] as f64, a[1] as f64, a[2] as f64],
            // check_action rejects discrete actions for a box space.
            ActionRef::Discrete(_) => [0.0; 3],
        };
        Ok(match self.config.action_mode {
            ActionMode::Scaled => {
                let k = 1.0 / self.config.action_divisor;
                [
                    a[0].clamp(-1.0, 1.0) * k,
                    a[1].clamp(-1.0, 1.0) * k,
                    a[2].clamp(-1.0, 1.0) * k,
                ]
            }
            ActionMode::FixedStep => {
                let n = kinematics::norm(a);
                // Below this the direction is meaningless: treat it as "stay".
                if n < 1e-12 {
                    [0.0; 3]
                } else {
                    kinematics::scale(a, self.config.fixed_step / n)
                }
            }
        })
    }

    /// Applies the reward and termination rules after the move (or the refusal to move).
    pub(crate) fn finish_step(&mut self, tip: &Vec3, illegal: Option<Illegal>) -> StepInfo {
        let c = &self.config;
        let truncated = self.clock.tick(c.max_episode_steps);
        self.illegal = illegal;
        let d = kinematics::distance(*tip, self.target);
        let mut terms = Terms {
            distance: -d * c.reward_scale,
            ..Terms::default()
        };
        let mut terminated = false;
        let mut success = false;
        if illegal.is_some() {
            if c.penalize_illegal {
                // The original code replaced the step's reward by the penalty.
                terms = Terms {
                    illegal: c.illegal_penalty,
                    ..Terms::default()
                };
            }
            terminated = c.manual_terminate;
        }
        if !terminated && d <= c.success_radius {
            success = true;
            terminated = true;
            terms.success_bonus = c.success_bonus;
        }
        self.done = terminated || truncated;
        self.terms = terms;
        StepInfo {
            reward: terms.distance + terms.illegal + terms.success_bonus,
            terminated,
            truncated,
            success,
            unstable: false,
        }
    }

    /// Errors unless `obs` has the observation's length.
    pub(crate) fn check_obs(&self, obs: &[f32]) -> Result<()> {
        if obs.len() != self.obs_dim() {
            return Err(Error::Usage(format!(
                "environment `{}`: observation buffer has length {} (expected {})",
                self.name,
                obs.len(),
                self.obs_dim()
            )));
        }
        Ok(())
    }

    /// Writes `[tip, target, quaternion?, joints?]`.
    pub(crate) fn write_obs(
        &self,
        obs: &mut [f32],
        tip: &Vec3,
        rot: &Mat3,
        joints: Option<&Joints>,
    ) -> Result<()> {
        self.check_obs(obs)?;
        for i in 0..3 {
            obs[i] = tip[i] as f32;
            obs[3 + i] = self.target[i] as f32;
        }
        let mut at = 6;
        if self.config.observe_orientation {
            let q = kinematics::quat_from_matrix(rot);
            for (o, v) in obs[at..at + 4].iter_mut().zip(q) {
                *o = v as f32;
            }
            at += 4;
        }
        if let Some(j) = joints {
            for (o, v) in obs[at..at + DOF].iter_mut().zip(j) {
                *o = *v as f32;
            }
        }
        Ok(())
    }

    pub(crate) fn set_target(&mut self, task: &Task) -> Result<()> {
        self.target = tasks::target_of(task, self.name)?;
        Ok(())
    }

    pub(crate) fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("distance", self.terms.distance),
            ("illegal", self.terms.illegal),
            ("success_bonus", self.terms.success_bonus),
        ]
    }

    pub(crate) fn distractors(&self) -> &[Vec3] {
        &self.distractors[..self.config.distractors]
    }

    pub(crate) fn steps(&self) -> usize {
        self.clock.elapsed()
    }

    pub(crate) fn name(&self) -> &'static str {
        self.name
    }

    pub(crate) fn obs_space(&self) -> &Space {
        &self.obs_space
    }

    pub(crate) fn act_space(&self) -> &Space {
        &self.act_space
    }
}

/// The Panda reach environment: a kinematic 7-DoF arm whose fingertip is moved by Cartesian
/// deltas through damped-least-squares IK, orientation held at its value at reset.
///
/// Observation `[tip xyz, target xyz]` (plus the tip quaternion `[x, y, z, w]` and the joint
/// angles when configured); action in `[-1, 1]^3` (see [`ActionMode`]); reward
/// `-distance * reward_scale`; success within `success_radius` terminates; illegal actions
/// leave the arm where it was and are penalised and/or terminate (see [`ReachConfig`]).
#[derive(Clone, Debug)]
pub struct ReachEnv {
    core: Core,
    q: Joints,
    frames: ArmFrames,
    hold: Mat3,
    ik: IkOptions,
}

impl ReachEnv {
    /// Builds the environment (target: the first training target) after validating `config`,
    /// in the state a `reset(Some(0))` would give.
    pub fn new(config: ReachConfig) -> Result<Self> {
        let dim = 6
            + if config.observe_orientation { 4 } else { 0 }
            + if config.observe_joints { DOF } else { 0 };
        let ik = config.ik_options();
        let core = Core::new(config, "reach", dim)?;
        let frames = kinematics::forward(&READY_POSE);
        let mut env = ReachEnv {
            core,
            q: READY_POSE,
            frames,
            hold: frames.tip.rotation,
            ik,
        };
        env.start_episode(Some(0));
        Ok(env)
    }

    fn start_episode(&mut self, seed: Option<u64>) {
        self.core.begin_episode(seed);
        let noise = self.core.config.init_noise;
        self.q = READY_POSE;
        if noise > 0.0 {
            // Redraw noisy starts that would begin illegal; the ready pose itself is legal.
            for _ in 0..100 {
                let mut q = READY_POSE;
                for (i, qi) in q.iter_mut().enumerate() {
                    let u = 2.0 * unit_f64(&mut self.core.rng) - 1.0;
                    *qi = (*qi + noise * u)
                        .clamp(kinematics::JOINT_LOWER[i], kinematics::JOINT_UPPER[i]);
                }
                let f = kinematics::forward(&q);
                if kinematics::collision(&f).is_none()
                    && self.core.config.in_workspace(&f.tip.position)
                {
                    self.q = q;
                    break;
                }
            }
        }
        self.frames = kinematics::forward(&self.q);
        self.hold = self.frames.tip.rotation;
        self.core.spawn_distractors();
    }

    fn observe(&self, obs: &mut [f32]) -> Result<()> {
        let joints = if self.core.config.observe_joints {
            Some(&self.q)
        } else {
            None
        };
        self.core.write_obs(
            obs,
            &self.frames.tip.position,
            &self.frames.tip.rotation,
            joints,
        )
    }

    /// Tries to move the fingertip by `delta`; `Some(reason)` if the move is illegal (the arm
    /// then stays where it is).
    fn apply(&mut self, delta: &Vec3) -> Option<Illegal> {
        if *delta == [0.0; 3] {
            return None;
        }
        let goal = kinematics::add(self.frames.tip.position, *delta);
        if !self.core.config.in_workspace(&goal) {
            return Some(Illegal::OutsideWorkspace { position: goal });
        }
        let s = kinematics::solve_ik(&self.q, &goal, Some(&self.hold), &self.ik);
        if !s.converged {
            return Some(Illegal::IkDidNotConverge {
                position_error: s.position_error,
            });
        }
        if let Some((joint, value)) = kinematics::limit_violation(&s.q) {
            return Some(Illegal::JointLimit { joint, value });
        }
        if let Some(c) = kinematics::collision(&s.frames) {
            return Some(Illegal::Collision(c));
        }
        self.q = s.q;
        self.frames = s.frames;
        None
    }

    /// The configuration in force.
    pub fn config(&self) -> &ReachConfig {
        &self.core.config
    }

    /// Current joint angles (rad).
    pub fn joints(&self) -> &Joints {
        &self.q
    }

    /// Every frame of the arm at the current joints (for stick-figure rendering).
    pub fn frames(&self) -> &ArmFrames {
        &self.frames
    }

    /// Current fingertip position (world frame, m).
    pub fn tip(&self) -> Vec3 {
        self.frames.tip.position
    }

    /// The orientation held during this episode (the fingertip's at reset).
    pub fn held_orientation(&self) -> &Mat3 {
        &self.hold
    }

    /// The target position.
    pub fn target(&self) -> Vec3 {
        self.core.target
    }

    /// The distractor spheres' centres (spawned at reset; not in the observation).
    pub fn distractors(&self) -> &[Vec3] {
        self.core.distractors()
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.core.steps()
    }

    /// Why the last step was illegal, if it was.
    pub fn last_illegal(&self) -> Option<Illegal> {
        self.core.illegal
    }

    /// Puts the arm at `q` (e.g. to replay a logged episode) and holds its orientation from
    /// now on. Rejects joint vectors outside the limits; a colliding configuration is accepted
    /// (every move from it is then illegal), so logged states replay as they were.
    pub fn set_joints(&mut self, q: &Joints) -> Result<()> {
        if let Some((i, v)) = kinematics::limit_violation(q) {
            return Err(Error::invalid(
                format!("joints[{i}]"),
                v,
                format!(
                    "{} <= q{} <= {}",
                    kinematics::JOINT_LOWER[i],
                    i + 1,
                    kinematics::JOINT_UPPER[i]
                ),
            ));
        }
        self.q = *q;
        self.frames = kinematics::forward(q);
        self.hold = self.frames.tip.rotation;
        Ok(())
    }
}

impl Env for ReachEnv {
    fn name(&self) -> &str {
        self.core.name()
    }

    fn observation_space(&self) -> &Space {
        self.core.obs_space()
    }

    fn action_space(&self) -> &Space {
        self.core.act_space()
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.start_episode(seed);
        self.observe(obs)
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Result<StepInfo> {
        // Checked before anything moves, so a bad buffer leaves the episode untouched.
        self.core.check_obs(obs)?;
        let delta = self.core.begin_step(action)?;
        let illegal = self.apply(&delta);
        let info = self.core.finish_step(&self.frames.tip.position, illegal);
        self.observe(obs)?;
        Ok(info)
    }

    fn set_task(&mut self, task: &Task) -> Result<()> {
        self.core.set_target(task)
    }

    fn task(&self) -> Task {
        tasks::goal_task(self.core.target)
    }

    // The frames are a pure function of the joints, so they are recomputed, not stored.
    fn save_state(&self) -> Result<Vec<u8>> {
        let hold: Vec<u64> = self.hold.iter().flat_map(|r| state::bits(r)).collect();
        state::encode(
            self.core.name(),
            &(self.core.saved(), state::bits(&self.q), hold),
        )
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let name = self.core.name();
        let (core, q, hold): (CoreState, Vec<u64>, Vec<u64>) = state::decode(name, bytes)?;
        let q: Joints = state::from_bits(name, "q", &q)?;
        let h: [f64; 9] = state::from_bits(name, "hold", &hold)?;
        self.core.restore(core)?;
        self.q = q;
        self.frames = kinematics::forward(&q);
        self.hold = [[h[0], h[1], h[2]], [h[3], h[4], h[5]], [h[6], h[7], h[8]]];
        Ok(())
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.core.config.max_episode_steps)
    }

    fn reward_terms(&self) -> Vec<(&'static str, f64)> {
        self.core.reward_terms()
    }
}
