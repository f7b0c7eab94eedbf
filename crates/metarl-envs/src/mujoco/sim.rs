//! The MuJoCo side shared by every body: building a (leg-scaled) model from MJCF through
//! `MjSpec`, stepping it with a frame skip, noticing instability, and saving / restoring the
//! simulation state bit for bit.

use metarl_core::{Error, Result};
use mujoco_rs::prelude::*;
use std::sync::{Arc, Once};

/// A leg: the spec elements that a scale factor stretches.
///
/// Geoms are capsules written as `fromto` segments in their body's frame; scaling multiplies
/// both endpoints. Bodies are the leg's child bodies whose `pos` (the joint anchor of the next
/// segment) is multiplied too, so the segments stay connected.
#[derive(Clone, Copy, Debug)]
pub struct Leg {
    /// Name used in messages and docs (`back`, `front_left`, ...).
    pub name: &'static str,
    /// Capsule geoms whose `fromto` is scaled.
    pub geoms: &'static [&'static str],
    /// Child bodies whose `pos` is scaled.
    pub bodies: &'static [&'static str],
}

/// What a body needs from its model file.
#[derive(Clone, Copy, Debug)]
pub struct BodyDef {
    /// Short name used in error messages (`half-cheetah`, `ant`).
    pub name: &'static str,
    /// The root body, lifted when scaled legs would start inside the floor.
    pub root: &'static str,
    /// The legs, in the order of per-leg scale factors.
    pub legs: &'static [Leg],
    /// Number of actuators the environment expects.
    pub nu: usize,
    /// Number of position coordinates the environment expects.
    pub nq: usize,
}

/// A compiled model plus what building it established.
pub struct Built {
    /// The compiled model, shared by the data and by clones of the environment.
    pub model: Arc<MjModel>,
    /// Height the root body was raised by so the scaled legs clear the floor (m).
    pub lift: f64,
}

static LOG_HANDLER: Once = Once::new();

/// MuJoCo's default warning handler appends to `MUJOCO_LOG.TXT` in the working directory;
/// route its messages to stderr instead, once per process.
pub(crate) fn install_log_handler() {
    LOG_HANDLER.call_once(|| {
        fn handler(message: &MjLogMessage) {
            // Info and debug messages (compile timings) are noise in a training log.
            if (message.level() as i32) >= (MjtLogLevel::mjLOG_WARNING as i32) {
                eprintln!("[mujoco] {:?}: {}", message.level(), message.subject());
            }
        }
        // SAFETY: the handler is installed once, before this module touches MuJoCo anywhere
        // else (every model is built through `build`, which calls this first).
        unsafe { set_log_handler(handler) };
    });
}

/// Parses `xml`, scales the legs of `def` by `scales` (one factor per leg), lifts the root
/// so the lowest point of the scaled body (joints clamped into their ranges) is no lower
/// than in the unscaled model, and compiles.
pub fn build(def: &BodyDef, xml: &str, scales: &[f64]) -> Result<Built> {
    install_log_handler();
    assert_eq!(
        scales.len(),
        def.legs.len(),
        "callers expand scales to one per leg"
    );
    let parse_err =
        |e: MjEditError| Error::Usage(format!("{}: the MJCF model does not parse: {e}", def.name));
    // The unscaled model's clearance is the reference; computing it costs one more compile,
    // but only for scaled variants and it keeps the rule independent of the model file.
    let mut spec = MjSpec::from_xml_string(xml).map_err(parse_err)?;
    let base = compile(def, &mut spec)?;
    check_shape(def, &base)?;
    if scales.iter().all(|&k| k == 1.0) {
        return Ok(Built {
            model: Arc::new(base),
            lift: 0.0,
        });
    }
    let base_low = lowest_point(&base);
    for (leg, &k) in def.legs.iter().zip(scales) {
        for g in leg.geoms {
            let geom = spec.geom_mut(g).ok_or_else(|| missing(def, "geom", g))?;
            let ft = geom.fromto_mut();
            for v in ft.iter_mut() {
                *v *= k;
            }
        }
        for b in leg.bodies {
            let body = spec.body_mut(b).ok_or_else(|| missing(def, "body", b))?;
            for v in body.pos_mut().iter_mut() {
                *v *= k;
            }
        }
    }
    let scaled = compile(def, &mut spec)?;
    let low = lowest_point(&scaled);
    if low >= base_low {
        return Ok(Built {
            model: Arc::new(scaled),
            lift: 0.0,
        });
    }
    let lift = base_low - low;
    let root = spec
        .body_mut(def.root)
        .ok_or_else(|| missing(def, "body", def.root))?;
    root.pos_mut()[2] += lift;
    let lifted = compile(def, &mut spec)?;
    Ok(Built {
        model: Arc::new(lifted),
        lift,
    })
}

fn compile(def: &BodyDef, spec: &mut MjSpec) -> Result<MjModel> {
    spec.compile().map_err(|e| {
        Error::Usage(format!(
            "{}: the MJCF model does not compile: {e}",
            def.name
        ))
    })
}

fn missing(def: &BodyDef, kind: &str, name: &str) -> Error {
    Error::Usage(format!(
        "{}: the MJCF model has no {kind} named `{name}` (leg scaling needs it)",
        def.name
    ))
}

fn check_shape(def: &BodyDef, model: &MjModel) -> Result<()> {
    let (nq, nu) = (model.nq() as usize, model.nu() as usize);
    if nq != def.nq || nu != def.nu {
        return Err(Error::Usage(format!(
            "{}: the MJCF model has {nq} position coordinates and {nu} actuators, expected {} and {}",
            def.name, def.nq, def.nu
        )));
    }
    Ok(())
}

/// Lowest z of any capsule or sphere of `model` in its initial pose, with hinge joints clamped
/// into their ranges (a joint starting outside its range is pushed there within a few steps,
/// so that pose is the one that must clear the floor). Planes are ignored.
fn lowest_point(model: &MjModel) -> f64 {
    let mut data = MjData::new(model);
    let q0: Vec<f64> = model.qpos0().to_vec();
    data.qpos_mut().copy_from_slice(&q0);
    let types = model.jnt_type();
    let ranges = model.jnt_range();
    let adr = model.jnt_qposadr();
    let limited = model.jnt_limited();
    for j in 0..model.njnt() as usize {
        if types[j] == MjtJoint::mjJNT_HINGE && limited[j] {
            let a = adr[j] as usize;
            let [lo, hi] = ranges[j];
            let q = data.qpos()[a].clamp(lo, hi);
            data.qpos_mut()[a] = q;
        }
    }
    data.kinematics();
    let mut low = f64::INFINITY;
    let gtype = model.geom_type();
    let size = model.geom_size();
    let pos = data.geom_xpos();
    let mat = data.geom_xmat();
    for g in 0..model.ngeom() as usize {
        let z = match gtype[g] {
            MjtGeomBase::mjGEOM_CAPSULE => {
                // The capsule's axis is the local z column of its orientation.
                pos[g][2] - (size[g][1] * mat[g][8]).abs() - size[g][0]
            }
            MjtGeomBase::mjGEOM_SPHERE => pos[g][2] - size[g][0],
            _ => continue,
        };
        low = low.min(z);
    }
    low
}

/// A running simulation of one compiled model.
pub struct Sim {
    /// The model (shared).
    pub model: Arc<MjModel>,
    /// The state.
    pub data: MjData<Arc<MjModel>>,
    /// MuJoCo steps per environment step.
    pub frame_skip: usize,
    warnings: [i32; WARNINGS],
}

const WARNINGS: usize = MjtWarning::mjNWARNING as usize;

/// The parts of the MuJoCo state a resumed run needs to continue bit for bit.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimState {
    /// `qpos` as IEEE bits.
    pub qpos: Vec<u64>,
    /// `qvel` as IEEE bits.
    pub qvel: Vec<u64>,
    /// `qacc_warmstart` as IEEE bits: the constraint solver starts from it, so the next step
    /// depends on it.
    pub warmstart: Vec<u64>,
    /// `time` as IEEE bits.
    pub time: u64,
    /// Every body's `xpos` as IEEE bits, as the last step left it. `mj_step` computes body
    /// positions before it integrates, so after a step they lag `qpos` by one substep, and
    /// the next step's reward reads them (the Ant's forward progress starts from the torso's
    /// `xpos`); `forward` on load would compute fresh ones, so they are restored as saved.
    /// Empty in states saved before this field existed (then `forward`'s values stand).
    #[serde(default)]
    pub xpos: Vec<u64>,
}

impl Sim {
    /// A simulation of `model` in its initial state.
    pub fn new(model: Arc<MjModel>, frame_skip: usize) -> Self {
        let data = MjData::new(model.clone());
        Sim {
            model,
            data,
            frame_skip,
            warnings: [0; WARNINGS],
        }
    }

    /// The model's initial `qpos`.
    pub fn qpos0(&self) -> Vec<f64> {
        self.model.qpos0().to_vec()
    }

    /// Resets to `qpos`, `qvel` at time 0 and recomputes the derived quantities.
    pub fn reset_to(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.warnings = self.warning_counts();
    }

    fn warning_counts(&self) -> [i32; WARNINGS] {
        let w = self.data.warning();
        std::array::from_fn(|i| w[i].number)
    }

    /// Applies `ctrl` (MuJoCo clamps it to the control range) for `frame_skip` steps and, if
    /// `contact_forces`, computes `cfrc_ext` (which `mj_step` leaves stale; only the ant's
    /// observation and contact cost read it). Returns a description of the instability if
    /// MuJoCo warned (it resets the state on a bad acceleration) or the state is no longer
    /// finite.
    pub fn advance(&mut self, ctrl: &[f64], contact_forces: bool) -> Option<String> {
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(ctrl) {
            *c = a;
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        if contact_forces {
            self.data.rne_post_constraint();
        }
        let now = self.warning_counts();
        let mut problem = None;
        for (i, (&n, &before)) in now.iter().zip(&self.warnings).enumerate() {
            // Contact / constraint buffer warnings are about memory, not divergence.
            if n > before && i >= MjtWarning::mjWARN_BADQPOS as usize {
                problem = Some(format!("MuJoCo warning {} (count {n})", warning_name(i)));
                break;
            }
        }
        self.warnings = now;
        if problem.is_none() {
            let d = &self.data;
            if let Some(i) = d.qpos().iter().position(|v| !v.is_finite()) {
                problem = Some(format!("qpos[{i}] = {}", d.qpos()[i]));
            } else if let Some(i) = d.qvel().iter().position(|v| !v.is_finite()) {
                problem = Some(format!("qvel[{i}] = {}", d.qvel()[i]));
            }
        }
        problem
    }

    /// The state to save.
    pub fn save(&self) -> SimState {
        let bits = |xs: &[f64]| xs.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        SimState {
            qpos: bits(self.data.qpos()),
            qvel: bits(self.data.qvel()),
            warmstart: bits(self.data.qacc_warmstart()),
            time: self.data.time().to_bits(),
            xpos: self
                .data
                .xpos()
                .iter()
                .flatten()
                .map(|x| x.to_bits())
                .collect(),
        }
    }

    /// Restores a state from [`Sim::save`] of the same model; sizes are checked.
    pub fn load(&mut self, env: &str, s: &SimState) -> Result<()> {
        let (nq, nv) = (self.model.nq() as usize, self.model.nv() as usize);
        if s.qpos.len() != nq || s.qvel.len() != nv || s.warmstart.len() != nv {
            return Err(Error::Usage(format!(
                "saved state of `{env}` has {} qpos / {} qvel values, expected {nq} / {nv}",
                s.qpos.len(),
                s.qvel.len()
            )));
        }
        let f = |b: &[u64]| b.iter().map(|&x| f64::from_bits(x)).collect::<Vec<_>>();
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&f(&s.qpos));
        self.data.qvel_mut().copy_from_slice(&f(&s.qvel));
        self.data.set_time(f64::from_bits(s.time));
        self.data.forward();
        self.data.rne_post_constraint();
        // After `forward`, which must not be the last word on the solver's starting point.
        self.data
            .qacc_warmstart_mut()
            .copy_from_slice(&f(&s.warmstart));
        let bodies = self.data.xpos().len();
        if s.xpos.len() == 3 * bodies {
            for (p, b) in self.data.xpos_mut().iter_mut().zip(s.xpos.chunks_exact(3)) {
                *p = [
                    f64::from_bits(b[0]),
                    f64::from_bits(b[1]),
                    f64::from_bits(b[2]),
                ];
            }
        } else if !s.xpos.is_empty() {
            return Err(Error::Usage(format!(
                "saved state of `{env}` has {} xpos values, expected {}",
                s.xpos.len(),
                3 * bodies
            )));
        }
        self.warnings = self.warning_counts();
        Ok(())
    }
}

fn warning_name(i: usize) -> &'static str {
    match i {
        3 => "BADQPOS (bad position, state reset)",
        4 => "BADQVEL (bad velocity, state reset)",
        5 => "BADQACC (bad acceleration, state reset)",
        6 => "BADCTRL (bad control)",
        _ => "(other)",
    }
}
