//! What a picture of a Meta-World scene needs, in plain numbers (world frame, metres), so
//! `metarl-draw` can draw it without knowing MuJoCo: the table, the arm as segments of its
//! body tree, the gripper's geoms, the task's objects as solids of their geoms' sizes, and
//! the goal.
//!
//! Which geom belongs to what comes from the scene's body tree, the same for every task:
//! the arm is the chain of bodies from the world down to `hand` and everything under
//! `hand` (claws and pads); the table is the bodies `tablelink` and `RetainingWall`;
//! every other body hanging from the world, except the mocap target, is one of the task's
//! objects.

use super::sawyer::Sawyer;
use metarl_core::Result;
use mujoco_rs::prelude::*;

/// The shape of a [`Solid`] in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box of these half extents (also meshes, by their bounding box, and ellipsoids).
    Box([f64; 3]),
    /// A sphere of this radius.
    Sphere(f64),
    /// A cylinder along its local z axis.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Half its height.
        half_height: f64,
    },
    /// A capsule along its local z axis.
    Capsule {
        /// Radius of the segment's spheres.
        radius: f64,
        /// Half the length of the segment between the two sphere centres.
        half_length: f64,
    },
}

/// One geom placed in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    /// Centre.
    pub pos: [f64; 3],
    /// Orientation, row-major: column j is the solid's local axis j in world coordinates.
    pub rot: [f64; 9],
    /// Shape and size.
    pub shape: Shape,
    /// Which object it belongs to (0, 1, ... in body order; 0 for the table and the arm).
    pub object: usize,
}

impl Solid {
    /// Local point `p` in world coordinates.
    pub fn to_world(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rot;
        std::array::from_fn(|i| {
            self.pos[i] + r[3 * i] * p[0] + r[3 * i + 1] * p[1] + r[3 * i + 2] * p[2]
        })
    }
}

/// A snapshot of the scene for drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The table top and the walls around it.
    pub table: Vec<Solid>,
    /// The arm as segments from each body's position to its child's: the chain from the
    /// base to the hand, then the hand's subtree (claws, pads).
    pub arm: Vec<[[f64; 3]; 2]>,
    /// The geoms under the hand (the fingers' pads and claws, the hand's rail).
    pub gripper: Vec<Solid>,
    /// The task's objects' geoms: those that collide (their physical shape), or for an
    /// object with none, the visible ones.
    pub objects: Vec<Solid>,
    /// How many objects there are.
    pub n_objects: usize,
    /// The goal position.
    pub goal: [f64; 3],
    /// The tool centre point (between the fingertips).
    pub tcp: [f64; 3],
}

/// Bodies of the scene file that are not the task's: the table and its walls.
const TABLE_BODIES: [&str; 2] = ["tablelink", "RetainingWall"];

/// The scene of `sim` as it is now, with `goal`.
pub fn describe(sim: &Sawyer, goal: [f64; 3]) -> Result<Scene> {
    let m = sim.model();
    let hand = sim.id(MjtObj::mjOBJ_BODY, "hand")?;
    let parent = |b: usize| m.body_parentid()[b] as usize;
    let xpos = |b: usize| sim.data().xpos()[b];
    let under_hand = |mut b: usize| {
        while b != 0 {
            if b == hand {
                return true;
            }
            b = parent(b);
        }
        false
    };
    // Base to hand: the hand's ancestors below the world, outermost first.
    let mut chain = vec![hand];
    while parent(*chain.last().unwrap_or(&0)) != 0 {
        chain.push(parent(chain[chain.len() - 1]));
    }
    chain.reverse();
    let mut arm: Vec<[[f64; 3]; 2]> = chain.windows(2).map(|w| [xpos(w[0]), xpos(w[1])]).collect();
    let nbody = m.nbody() as usize;
    arm.extend(
        (1..nbody)
            .filter(|&b| b != hand && under_hand(b))
            .map(|b| [xpos(parent(b)), xpos(b)]),
    );
    let arm_root = m.body_rootid()[hand] as usize;
    let mut scene = Scene {
        table: Vec::new(),
        arm,
        gripper: Vec::new(),
        objects: Vec::new(),
        n_objects: 0,
        goal,
        tcp: sim.tcp_center(),
    };
    // Object geoms with whether they collide, then per object the colliding ones (or the
    // visible ones when none collides).
    let mut candidates: Vec<(usize, Solid, bool)> = Vec::new();
    for g in 0..m.ngeom() as usize {
        let body = m.geom_bodyid()[g] as usize;
        let root = m.body_rootid()[body] as usize;
        let Some(solid) = solid(sim, g) else {
            continue;
        };
        if under_hand(body) {
            if collides(m, g) || visible(m, g) {
                scene.gripper.push(solid);
            }
        } else if is_table(m, root) {
            // Boxes only: the table's legs are one mesh reaching to the floor.
            if m.geom_type()[g] == MjtGeomBase::mjGEOM_BOX && visible(m, g) {
                scene.table.push(solid);
            }
        } else if root != 0
            && root != arm_root
            && m.body_mocapid()[root] < 0
            && (collides(m, g) || visible(m, g))
        {
            candidates.push((root, solid, collides(m, g)));
        }
    }
    let mut roots: Vec<usize> = Vec::new();
    for c in &candidates {
        if !roots.contains(&c.0) {
            roots.push(c.0);
        }
    }
    for (object, &root) in roots.iter().enumerate() {
        let mine = candidates.iter().filter(|c| c.0 == root);
        let any_collide = mine.clone().any(|c| c.2);
        scene.objects.extend(
            mine.filter(|c| c.2 || !any_collide)
                .map(|c| Solid { object, ..c.1 }),
        );
    }
    scene.n_objects = roots.len();
    Ok(scene)
}

fn is_table(m: &MjModel, root: usize) -> bool {
    let name = m.id_to_name(MjtObjBase::mjOBJ_BODY, root).unwrap_or("");
    TABLE_BODIES.contains(&name)
}

fn collides(m: &MjModel, g: usize) -> bool {
    m.geom_contype()[g] != 0 || m.geom_conaffinity()[g] != 0
}

/// Shown by MuJoCo's viewer by default (groups 0 to 2) and not transparent.
fn visible(m: &MjModel, g: usize) -> bool {
    (0..=2).contains(&m.geom_group()[g]) && m.geom_rgba()[g][3] > 0.0
}

/// Geom `g` as a solid (`None` for planes and height fields).
fn solid(sim: &Sawyer, g: usize) -> Option<Solid> {
    let m = sim.model();
    let size = m.geom_size()[g];
    let mut s = Solid {
        pos: sim.geom_xpos(g),
        rot: sim.data().geom_xmat()[g],
        shape: Shape::Sphere(size[0]),
        object: 0,
    };
    s.shape = match m.geom_type()[g] {
        MjtGeomBase::mjGEOM_SPHERE => Shape::Sphere(size[0]),
        MjtGeomBase::mjGEOM_CAPSULE => Shape::Capsule {
            radius: size[0],
            half_length: size[1],
        },
        MjtGeomBase::mjGEOM_CYLINDER => Shape::Cylinder {
            radius: size[0],
            half_height: size[1],
        },
        MjtGeomBase::mjGEOM_BOX | MjtGeomBase::mjGEOM_ELLIPSOID => Shape::Box(size),
        MjtGeomBase::mjGEOM_MESH => {
            // A mesh's frame need not be centred on it: its bounding box is (centre, half).
            let aabb = m.geom_aabb()[g];
            s.pos = s.to_world([aabb[0], aabb[1], aabb[2]]);
            Shape::Box([aabb[3], aabb[4], aabb[5]])
        }
        _ => return None,
    };
    Some(s)
}
