//! The Sawyer arm every Meta-World task shares (`metaworld/sawyer_xyz_env.py`'s
//! `SawyerXYZEnv`): a scene loaded from the installed package, the end effector driven by a
//! mocap weld, the gripper by two opposed actuators, frame skip 5, the 18 values of one frame
//! of the observation, and the gripper-caging reward several tasks build on.
//!
//! Every call sequence into MuJoCo is Meta-World's own (the same `mj_step`s, `mj_forward`s and
//! `mj_rnePostConstraint`s in the same order), so on the same MuJoCo library the two
//! simulations agree bit for bit; the arithmetic around them follows NumPy's order of
//! operations, including the float32 rounding of the action's position delta.

use super::reward::{Sigmoid, hamacher_product, tolerance};
use metarl_core::{Error, Result};
use mujoco_rs::prelude::*;
use std::path::Path;

/// MuJoCo steps per environment step.
pub const FRAME_SKIP: usize = 5;
/// Metres of mocap motion per unit of action (`action_scale = 1/100`), as float32: NumPy
/// multiplies the float32 action by a Python float in float32.
pub const ACTION_SCALE: f32 = 1.0 / 100.0;
/// Hand positions the observation is clipped to (`SawyerXYZEnv._HAND_SPACE`).
pub const HAND_SPACE: ([f64; 3], [f64; 3]) = ([-0.525, 0.348, -0.0525], [0.525, 1.025, 0.7]);
/// The mocap orientation Meta-World writes every step (w, x, y, z; MuJoCo normalises it).
const MOCAP_QUAT: [f64; 4] = [1.0, 0.0, 1.0, 0.0];
/// The weld that drives the hand, as Meta-World's `reset_mocap_welds` writes it (anchor 0,
/// relative pose 0 with quaternion (-1, 0, 0, 0), torque scale 5). MuJoCo 3.17 has a twelfth
/// column; 1 is what it compiles there from the scene file, and is kept.
const WELD: [f64; 11] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0];

/// Names looked up once per scene.
#[derive(Clone, Copy, Debug)]
struct Ids {
    hand: usize,
    right_claw: usize,
    left_claw: usize,
    left_pad: usize,
    right_pad: usize,
    left_pad_geom: usize,
    right_pad_geom: usize,
    right_effector: usize,
    left_effector: usize,
    mocap: usize,
}

/// One Sawyer scene in MuJoCo with Meta-World's actuation and its per-episode constants.
pub struct Sawyer {
    data: MjData<Box<MjModel>>,
    ids: Ids,
    /// Where the mocap target is clipped to (the task's `mocap_low` / `mocap_high`).
    mocap_bounds: ([f64; 3], [f64; 3]),
    /// `qpos` / `qvel` when the scene was loaded (`init_qpos`, `init_qvel`).
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    /// The tool centre point after the last hand reset (`init_tcp`).
    pub init_tcp: [f64; 3],
}

impl Sawyer {
    /// Loads `scene` and sets the mocap weld as Meta-World does.
    pub fn load(scene: &Path, mocap_bounds: ([f64; 3], [f64; 3])) -> Result<Self> {
        crate::mujoco::install_log_handler();
        let mut model = MjModel::from_xml(scene).map_err(|e| {
            Error::Usage(format!(
                "Meta-World scene {} does not load: {e}",
                scene.display()
            ))
        })?;
        // SAFETY: only eq_data values change; the model's sizes and tables stay as compiled.
        let (types, data) = unsafe { (model.eq_type().to_vec(), model.eq_data_mut()) };
        for (t, row) in types.iter().zip(data.iter_mut()) {
            if *t == MjtEq::mjEQ_WELD {
                row[..WELD.len()].copy_from_slice(&WELD);
            }
        }
        let mut data = MjData::new(Box::new(model));
        data.forward();
        let ids = Ids::find(data.model(), scene)?;
        Ok(Sawyer {
            init_qpos: data.qpos().to_vec(),
            init_qvel: data.qvel().to_vec(),
            data,
            ids,
            mocap_bounds,
            init_tcp: [0.0; 3],
        })
    }

    /// The model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The model, for the few values tasks move at reset (goal sites, object bodies).
    pub fn model_mut(&mut self) -> &mut MjModel {
        // SAFETY: tasks change positions and similar values only, never sizes or tables.
        unsafe { self.data.model_mut() }
    }

    /// The simulation state.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The simulation state, mutably.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// The id of a named element (`kind` is a body, geom, site or joint), or an error
    /// naming the scene element a task needs.
    pub fn id(&self, kind: MjtObj, name: &str) -> Result<usize> {
        lookup(self.data.model(), kind, name)
    }

    /// `init_qpos` (the loaded scene's `qpos`).
    pub fn init_qpos(&self) -> &[f64] {
        &self.init_qpos
    }

    /// `init_qvel`.
    pub fn init_qvel(&self) -> &[f64] {
        &self.init_qvel
    }

    /// `mj_resetData`: everything back to the model's defaults (the mocap body too).
    pub fn reset_data(&mut self) {
        self.data.reset();
    }

    /// A body's `xpos` (Meta-World's `get_body_com` returns this, not the centre of mass).
    pub fn body_xpos(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }

    /// A body's `xquat` (w, x, y, z).
    pub fn body_xquat(&self, body: usize) -> [f64; 4] {
        self.data.xquat()[body]
    }

    /// A site's `site_xpos`.
    pub fn site_xpos(&self, site: usize) -> [f64; 3] {
        self.data.site_xpos()[site]
    }

    /// A geom's `geom_xpos`.
    pub fn geom_xpos(&self, geom: usize) -> [f64; 3] {
        self.data.geom_xpos()[geom]
    }

    /// A geom's orientation as a quaternion (x, y, z, w), the way `scipy.spatial.transform.
    /// Rotation.from_matrix(xmat).as_quat()` computes it.
    pub fn geom_quat(&self, geom: usize) -> [f64; 4] {
        quat_from_matrix(&self.data.geom_xmat()[geom])
    }

    /// The end effector position (body `hand`).
    pub fn hand_pos(&self) -> [f64; 3] {
        self.body_xpos(self.ids.hand)
    }

    /// The left and right pads' positions (`get_body_com("leftpad")`, `"rightpad"`).
    pub fn pads(&self) -> ([f64; 3], [f64; 3]) {
        (
            self.body_xpos(self.ids.left_pad),
            self.body_xpos(self.ids.right_pad),
        )
    }

    /// The midpoint of the two fingers' end-effector sites (`tcp_center`).
    pub fn tcp_center(&self) -> [f64; 3] {
        let r = self.site_xpos(self.ids.right_effector);
        let l = self.site_xpos(self.ids.left_effector);
        std::array::from_fn(|i| (r[i] + l[i]) / 2.0)
    }

    /// Moves the mocap target by the clipped action times [`ACTION_SCALE`] (in float32, as
    /// NumPy does), clipped to the mocap bounds (`set_xyz_action`).
    pub fn set_xyz_action(&mut self, action: &[f32]) {
        let (lo, hi) = self.mocap_bounds;
        let m = self.ids.mocap;
        let pos = &mut self.data.mocap_pos_mut()[m];
        for i in 0..3 {
            let delta = action[i].clamp(-1.0, 1.0) * ACTION_SCALE;
            pos[i] = (pos[i] + f64::from(delta)).clamp(lo[i], hi[i]);
        }
        self.data.mocap_quat_mut()[m] = MOCAP_QUAT;
    }

    /// `do_simulation(ctrl, n)`: the controls, `n` MuJoCo steps, then
    /// `mj_rnePostConstraint` as Gymnasium's MuJoCo base does.
    pub fn do_simulation(&mut self, ctrl: [f64; 2], n: usize) {
        self.data.ctrl_mut()[..2].copy_from_slice(&ctrl);
        for _ in 0..n {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }

    /// `mj_forward`.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// `set_state(qpos, qvel)`: both written, then `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// `_set_obj_xyz(pos)`: the first free object's position (`qpos[9:12]`), its velocity
    /// (`qvel[9:15]`) zeroed.
    pub fn set_obj_xyz(&mut self, pos: [f64; 3]) {
        let mut qpos = self.data.qpos().to_vec();
        let mut qvel = self.data.qvel().to_vec();
        qpos[9..12].copy_from_slice(&pos);
        qvel[9..15].fill(0.0);
        self.set_state(&qpos, &qvel);
    }

    /// `_reset_hand`: holds the mocap at `hand_init_pos` with the gripper open for `steps`
    /// environment steps, then records the tool centre point.
    pub fn reset_hand(&mut self, hand_init_pos: [f64; 3], steps: usize) {
        let m = self.ids.mocap;
        for _ in 0..steps {
            self.data.mocap_pos_mut()[m] = hand_init_pos;
            self.data.mocap_quat_mut()[m] = MOCAP_QUAT;
            self.do_simulation([-1.0, 1.0], FRAME_SKIP);
        }
        self.init_tcp = self.tcp_center();
    }

    /// The first 18 values of an observation: hand position, gripper opening (finger
    /// distance / 0.1 clipped to [0, 1]) and 14 object slots (position and quaternion per
    /// object, zero-padded).
    pub fn frame(&self, objects: &[f64]) -> [f64; 18] {
        let mut out = [0.0; 18];
        out[..3].copy_from_slice(&self.hand_pos());
        let r = self.body_xpos(self.ids.right_claw);
        let l = self.body_xpos(self.ids.left_claw);
        out[3] = (norm3(sub3(r, l)) / 0.1).clamp(0.0, 1.0);
        out[4..4 + objects.len()].copy_from_slice(objects);
        out
    }

    /// Whether both pads press on `geom` (`touching_object`): the normal forces of their
    /// contacts with it are both positive.
    pub fn touching(&self, geom: usize) -> bool {
        let d = &self.data;
        // SAFETY: efc_force is read after mj_forward, which filled the constraint arrays.
        let force = unsafe { d.efc_force() };
        let push = |pad: usize| -> f64 {
            d.contact()
                .iter()
                .filter(|c| {
                    let g = [c.geom1 as usize, c.geom2 as usize];
                    g.contains(&pad) && g.contains(&geom)
                })
                .map(|c| force[c.efc_address as usize])
                .sum()
        };
        push(self.ids.left_pad_geom) > 0.0 && push(self.ids.right_pad_geom) > 0.0
    }

    /// `_gripper_caging_reward`: how well the open gripper surrounds the object at `obj`
    /// (in y by the pads, in x-z by the tool centre point), times how closed it is.
    pub fn caging_reward(&self, action: &[f32], obj: [f64; 3], c: &Caging) -> f64 {
        let (left, right) = self.pads();
        let pad_y = [left[1], right[1]];
        let caging_lr: Vec<f64> = (0..2)
            .map(|i| {
                let to_obj = (pad_y[i] - obj[1]).abs();
                let to_init = (pad_y[i] - c.obj_init_pos[1]).abs();
                let margin = (to_init - c.pad_success_thresh).abs();
                tolerance(
                    to_obj,
                    (c.obj_radius, c.pad_success_thresh),
                    margin,
                    Sigmoid::LongTail,
                )
            })
            .collect();
        let caging_y = hamacher_product(caging_lr[0], caging_lr[1]);
        let tcp = self.tcp_center();
        let xz = |p: [f64; 3]| [p[0], 0.0, p[2]];
        let xz_margin = norm3(sub3(xz(c.obj_init_pos), xz(self.init_tcp))) - c.xz_thresh;
        let caging_xz = tolerance(
            norm3(sub3(xz(tcp), xz(obj))),
            (0.0, c.xz_thresh),
            xz_margin,
            Sigmoid::LongTail,
        );
        let closed = gripper_closed(action[3], c.desired_gripper_effort);
        let caging = hamacher_product(caging_y, caging_xz);
        let gripping = if caging > 0.97 { closed } else { 0.0 };
        let mut out = hamacher_product(caging, gripping);
        match c.density {
            Density::Plain => {}
            Density::High => out = (out + caging) / 2.0,
            Density::Medium => {
                let to_obj = norm3(sub3(obj, tcp));
                let to_obj_init = norm3(sub3(c.obj_init_pos, self.init_tcp));
                let margin = (to_obj_init - c.object_reach_radius).abs();
                let reach = tolerance(
                    to_obj,
                    (0.0, c.object_reach_radius),
                    margin,
                    Sigmoid::LongTail,
                );
                out = (out + reach) / 2.0;
            }
        }
        out
    }
}

/// The pad-pair caging reward several tasks define in place of `_gripper_caging_reward`
/// (sweep, sweep-into, push-back, soccer, ...): each pad's y distance to the object within
/// `[obj_radius, 0.05]` (caging) and within `[obj_radius, grip_margin]` (gripping), the tool
/// centre point's x-z distance within `xz_margin`; the average of caging and, once caging
/// exceeds 0.95, gripping. The gripper action plays no part.
#[derive(Clone, Copy, Debug)]
pub struct PadCaging {
    /// The object's position at reset.
    pub obj_init_pos: [f64; 3],
    /// Radius of the object (the inner bound of both pad terms).
    pub obj_radius: f64,
    /// Outer bound of the gripping terms (`grip_success_margin`).
    pub grip_margin: f64,
    /// Tool-centre-to-object distance in x-z that counts as caged (`x_z_success_margin`).
    pub xz_margin: f64,
}

impl Sawyer {
    /// [`PadCaging`]'s reward for the object at `obj`.
    ///
    /// The pads' margins are measured from `init_left_pad` / `init_right_pad`, which
    /// Meta-World takes as live views of the pads' positions: they are the current pads.
    pub fn pad_caging_reward(&self, obj: [f64; 3], c: &PadCaging) -> f64 {
        const PAD_SUCCESS_MARGIN: f64 = 0.05;
        let (left, right) = self.pads();
        let to_left = left[1] - obj[1];
        let to_right = obj[1] - right[1];
        let right_margin = ((obj[1] - right[1]).abs() - PAD_SUCCESS_MARGIN).abs();
        let left_margin = ((obj[1] - left[1]).abs() - PAD_SUCCESS_MARGIN).abs();
        let pad = |x: f64, upper: f64, margin: f64| {
            tolerance(x, (c.obj_radius, upper), margin, Sigmoid::LongTail)
        };
        let y_caging = hamacher_product(
            pad(to_right, PAD_SUCCESS_MARGIN, right_margin),
            pad(to_left, PAD_SUCCESS_MARGIN, left_margin),
        );
        let y_gripping = hamacher_product(
            pad(to_right, c.grip_margin, right_margin),
            pad(to_left, c.grip_margin, left_margin),
        );
        let xz = |p: [f64; 3]| [p[0], 0.0, p[2]];
        let xz_margin = norm3(sub3(xz(c.obj_init_pos), xz(self.init_tcp))) - c.xz_margin;
        let x_z_caging = tolerance(
            norm3(sub3(xz(self.tcp_center()), xz(obj))),
            (0.0, c.xz_margin),
            xz_margin,
            Sigmoid::LongTail,
        );
        let caging = hamacher_product(y_caging, x_z_caging);
        let gripping = if caging > 0.95 { y_gripping } else { 0.0 };
        (caging + gripping) / 2.0
    }
}

/// `min(max(0, a), effort) / effort` as Python evaluates it with a float32 `a`: the
/// division happens in float32 while `a` is below the effort, and the result is exactly 1
/// above it.
fn gripper_closed(a: f32, effort: f64) -> f64 {
    let e = effort as f32;
    if a <= 0.0 {
        0.0
    } else if a <= e {
        f64::from(a / e)
    } else {
        1.0
    }
}

/// `_gripper_caging_reward`'s parameters.
#[derive(Clone, Copy, Debug)]
pub struct Caging {
    /// The object's position at reset.
    pub obj_init_pos: [f64; 3],
    /// Radius of the object's bounding sphere.
    pub obj_radius: f64,
    /// Pad-to-object distance that counts as caged.
    pub pad_success_thresh: f64,
    /// Tool-centre-to-object distance that counts as reached (medium density only).
    pub object_reach_radius: f64,
    /// Tool-centre-to-object distance in x-z that counts as caged.
    pub xz_thresh: f64,
    /// The gripper effort that counts as fully closed (1 by default).
    pub desired_gripper_effort: f64,
    /// Which shaping is added (`high_density` / `medium_density`).
    pub density: Density,
}

/// `_gripper_caging_reward`'s density flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Density {
    /// Neither flag.
    Plain,
    /// `high_density=True`: averaged with the caging term.
    High,
    /// `medium_density=True`: averaged with a reach term.
    Medium,
}

impl Ids {
    fn find(model: &MjModel, scene: &Path) -> Result<Self> {
        let _ = scene;
        let body = |n: &str| lookup(model, MjtObj::mjOBJ_BODY, n);
        let geom = |n: &str| lookup(model, MjtObj::mjOBJ_GEOM, n);
        let site = |n: &str| lookup(model, MjtObj::mjOBJ_SITE, n);
        let mocap_body = body("mocap")?;
        let mocap = model.body_mocapid()[mocap_body];
        if mocap < 0 {
            return Err(Error::Usage(
                "Meta-World scene: body `mocap` is not a mocap body".into(),
            ));
        }
        Ok(Ids {
            hand: body("hand")?,
            right_claw: body("rightclaw")?,
            left_claw: body("leftclaw")?,
            left_pad: body("leftpad")?,
            right_pad: body("rightpad")?,
            left_pad_geom: geom("leftpad_geom")?,
            right_pad_geom: geom("rightpad_geom")?,
            right_effector: site("rightEndEffector")?,
            left_effector: site("leftEndEffector")?,
            mocap: mocap as usize,
        })
    }
}

fn lookup(model: &MjModel, kind: MjtObj, name: &str) -> Result<usize> {
    // `name_to_id` takes the base enum; the kinds a Meta-World task names map one to one.
    let base = match kind {
        MjtObj::mjOBJ_BODY => MjtObjBase::mjOBJ_BODY,
        MjtObj::mjOBJ_GEOM => MjtObjBase::mjOBJ_GEOM,
        MjtObj::mjOBJ_SITE => MjtObjBase::mjOBJ_SITE,
        MjtObj::mjOBJ_JOINT => MjtObjBase::mjOBJ_JOINT,
        other => {
            return Err(Error::Usage(format!(
                "Meta-World scene lookup of {other:?} `{name}`: only bodies, geoms, sites and \
                 joints are looked up by name"
            )));
        }
    };
    model.name_to_id(base, name).ok_or_else(|| {
        Error::Usage(format!(
            "Meta-World scene has no {kind:?} named `{name}` (is the metaworld package {}?)",
            super::assets::VERSION
        ))
    })
}

/// `a - b`.
pub fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `np.linalg.norm` of a 3-vector: the square root of the sum of squares, left to right.
pub fn norm3(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// `np.linalg.norm` of the first two coordinates.
pub fn norm2(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

/// A rotation matrix (row-major) as a unit quaternion (x, y, z, w), by the method SciPy's
/// `Rotation.from_matrix` uses: the largest of the diagonal and the trace picks the
/// well-conditioned formula, then the result is normalised.
pub fn quat_from_matrix(m: &[f64; 9]) -> [f64; 4] {
    let at = |r: usize, c: usize| m[3 * r + c];
    let trace = at(0, 0) + at(1, 1) + at(2, 2);
    let decision = [at(0, 0), at(1, 1), at(2, 2), trace];
    let mut choice = 0;
    for (i, &d) in decision.iter().enumerate() {
        if d > decision[choice] {
            choice = i;
        }
    }
    let mut q = [0.0; 4];
    if choice != 3 {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - trace + 2.0 * at(i, i);
        q[j] = at(j, i) + at(i, j);
        q[k] = at(k, i) + at(i, k);
        q[3] = at(k, j) - at(j, k);
    } else {
        q[0] = at(2, 1) - at(1, 2);
        q[1] = at(0, 2) - at(2, 0);
        q[2] = at(1, 0) - at(0, 1);
        q[3] = 1.0 + trace;
    }
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    q.map(|v| v / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_and_a_quarter_turn_become_scalar_last_quaternions() {
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert_eq!(quat_from_matrix(&id), [0.0, 0.0, 0.0, 1.0]);
        // 90 degrees about z.
        let z = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        let q = quat_from_matrix(&z);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (q[2] - h).abs() < 1e-15 && (q[3] - h).abs() < 1e-15,
            "{q:?}"
        );
    }
}
