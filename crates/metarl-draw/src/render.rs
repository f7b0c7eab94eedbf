//! Pictures of environments, one frame per state: the reach arm's stick figure from two views,
//! the point mass of `point3d` in the same views, the MuJoCo bodies as projected capsules with
//! a follow camera, a gridworld's map with the agent, and simple drawings of `nav2d`,
//! `pendulum` and `cartpole`; Meta-World's scene is [`crate::sawyer`]'s.
//!
//! The per-type functions ([`reach`], `LocoView` with the `mujoco` feature, ...) draw a
//! concrete environment; the CLI's GIFs (`metarl env reach render`, `metarl env half-cheetah
//! rollout`) use them. [`Renderer`] draws any registry environment behind `dyn Env` (the
//! Python package's `render()`): it keeps a concrete twin of the environment and copies the
//! source's task and mid-episode state into it ([`Env::save_state`]) before drawing, so the
//! stepped environment itself needs no drawing code and vectorised copies can be drawn the
//! same way.

use crate::canvas::{self, Canvas};
use metarl_core::{Env, Error, Result};
use metarl_envs::cartpole::{CartPole, X_THRESHOLD};
use metarl_envs::gridworld::GridworldEnv;
use metarl_envs::nav2d::Nav2d;
use metarl_envs::pendulum::Pendulum;
use metarl_envs::reach::kinematics::{self, Vec3};
use metarl_envs::reach::{Point3dEnv, ReachEnv};
use metarl_envs::registry::{self, Picture};
use std::any::Any;

/// Frame size of [`reach`] and [`point3d`] (two panels side by side).
pub const REACH_SIZE: (usize, usize) = (720, 400);
/// Frame size of [`nav2d`] and [`pendulum`].
pub const SQUARE_SIZE: (usize, usize) = (400, 400);
/// Frame size of [`cartpole`] (Gymnasium's 600 x 400).
pub const CARTPOLE_SIZE: (usize, usize) = (600, 400);
/// Frame size of [`Renderer`]'s MuJoCo frames (the CLI's rollout GIFs).
pub const LOCO_SIZE: (usize, usize) = (640, 360);

/// Pixels per metre of the reach views, the same in both so lengths compare.
const PPM: f64 = 330.0;
/// World point at the centre of each panel: top view (x, y), side view (x, z).
const TOP_CENTRE: (f64, f64) = (0.05, 0.0);
const SIDE_CENTRE: (f64, f64) = (0.05, 1.05);
const PANEL_TOP: f64 = 40.0;
const PANEL_H: f64 = 350.0;

/// Reach panel `k` (0 top view, 1 side view): world (u, v) to pixels, v up.
fn to_px(k: usize, u: f64, v: f64) -> (f64, f64) {
    let (w, _) = REACH_SIZE;
    let (cu, cv) = if k == 0 { TOP_CENTRE } else { SIDE_CENTRE };
    let cx = w as f64 / 4.0 + k as f64 * w as f64 / 2.0;
    let cy = PANEL_TOP + PANEL_H / 2.0;
    (cx + PPM * (u - cu), cy - PPM * (v - cv))
}

fn project(k: usize, p: &Vec3) -> (f64, f64) {
    if k == 0 {
        to_px(0, p[0], p[1])
    } else {
        to_px(1, p[0], p[2])
    }
}

/// A filled disc of radius `r` pixels (at least 1.5) centred at `(x, y)`.
pub fn disc(c: &mut Canvas, (x, y): (f64, f64), r: f64, color: u8) {
    let r = r.max(1.5);
    for dy in (-r.ceil() as i64)..=(r.ceil() as i64) {
        let half = (r * r - (dy * dy) as f64).max(0.0).sqrt();
        c.fill_rect(
            (x - half).round() as i64,
            y.round() as i64 + dy,
            (x + half).round() as i64 + 1,
            y.round() as i64 + dy + 1,
            color,
        );
    }
}

/// What the two reach views show besides the fixed scene.
struct ReachScene<'a> {
    target: Vec3,
    distractors: &'a [Vec3],
    success_radius: f64,
    /// The arm's joint points (reach) or none (the point mass of point3d).
    arm: Option<&'a [Vec3]>,
    tip: Vec3,
}

fn two_views(s: &ReachScene<'_>, title: &str, bottom: &str) -> Canvas {
    let (width, height) = REACH_SIZE;
    let mut c = Canvas::new(width, height, canvas::BG);
    let base = kinematics::BASE_POSITION;
    let col_r = kinematics::BASE_COLUMN_RADIUS;
    // Table (side view) and base column footprint (top view).
    let (_, table_y) = to_px(1, 0.0, kinematics::TABLE_HEIGHT);
    c.fill_rect(
        width as i64 / 2,
        table_y as i64,
        width as i64,
        table_y as i64 + 3,
        canvas::WALL,
    );
    let (a, b) = (
        to_px(1, base[0] - col_r, base[2] + kinematics::BASE_COLUMN_HEIGHT),
        to_px(1, base[0] + col_r, base[2]),
    );
    c.fill_rect(a.0 as i64, a.1 as i64, b.0 as i64, b.1 as i64, canvas::GRID);
    disc(
        &mut c,
        to_px(0, base[0], base[1]),
        PPM * col_r,
        canvas::GRID,
    );
    let radius = PPM * s.success_radius;
    for k in 0..2 {
        for d in s.distractors {
            disc(&mut c, project(k, d), radius * 0.6, canvas::PIT);
        }
        disc(&mut c, project(k, &s.target), radius, canvas::GOAL);
        match s.arm {
            Some(points) => {
                for w in points.windows(2) {
                    c.line(project(k, &w[0]), project(k, &w[1]), 6.0, canvas::INK);
                    c.line(project(k, &w[0]), project(k, &w[1]), 3.0, canvas::AGENT);
                }
                for p in &points[..kinematics::TIP_POINT] {
                    disc(&mut c, project(k, p), 3.0, canvas::INK);
                }
                disc(&mut c, project(k, &s.tip), 4.0, canvas::SERIES[0]);
            }
            None => {
                disc(&mut c, project(k, &s.tip), 7.0, canvas::INK);
                disc(&mut c, project(k, &s.tip), 5.0, canvas::AGENT);
            }
        }
    }
    c.line(
        (width as f64 / 2.0, PANEL_TOP),
        (width as f64 / 2.0, height as f64),
        1.0,
        canvas::GRID,
    );
    c.text(10, 8, title, 2, canvas::INK);
    c.text(10, 28, "top view (x right, y up)", 1, canvas::INK);
    c.text(
        width as i64 / 2 + 10,
        28,
        "side view (x right, z up)",
        1,
        canvas::INK,
    );
    c.text(10, height as i64 - 14, bottom, 1, canvas::INK);
    c
}

/// The reach arm from the top and the side ([`REACH_SIZE`]): table, base column, target
/// (green, the success radius), distractors, the arm's links and joints and its tip; `title`
/// at the top, then a line with the step, the tip's distance and `status`.
pub fn reach(env: &ReachEnv, title: &str, status: &str) -> Canvas {
    let f = env.frames();
    let d = kinematics::distance(f.tip.position, env.target());
    let line = format!("step {}  distance {:.3} m  {status}", env.steps(), d);
    two_views(
        &ReachScene {
            target: env.target(),
            distractors: env.distractors(),
            success_radius: env.config().success_radius,
            arm: Some(&f.points),
            tip: f.tip.position,
        },
        title,
        &line,
    )
}

/// The point mass of `point3d` in the views of [`reach`] ([`REACH_SIZE`]).
pub fn point3d(env: &Point3dEnv, title: &str, status: &str) -> Canvas {
    let d = kinematics::distance(env.tip(), env.target());
    let line = format!("distance {d:.3} m  {status}");
    two_views(
        &ReachScene {
            target: env.target(),
            distractors: env.distractors(),
            success_radius: env.config().success_radius,
            arm: None,
            tip: env.tip(),
        },
        title,
        &line,
    )
}

/// The 2-D point and its goal on the square [-1, 1]^2 ([`SQUARE_SIZE`]; points outside are
/// drawn at the border).
pub fn nav2d(env: &Nav2d, title: &str) -> Canvas {
    let (w, h) = SQUARE_SIZE;
    let mut c = Canvas::new(w, h, canvas::BG);
    let (top, side) = (40.0, h as f64 - 60.0);
    let ppu = side / 2.0;
    let x0 = (w as f64 - side) / 2.0;
    let to_px = |p: [f64; 2]| {
        (
            x0 + ppu * (p[0].clamp(-1.0, 1.0) + 1.0),
            top + ppu * (1.0 - p[1].clamp(-1.0, 1.0)),
        )
    };
    let (a, b) = (to_px([-1.0, 1.0]), to_px([1.0, -1.0]));
    for (p, q) in [
        ((a.0, a.1), (b.0, a.1)),
        ((b.0, a.1), (b.0, b.1)),
        ((b.0, b.1), (a.0, b.1)),
        ((a.0, b.1), (a.0, a.1)),
    ] {
        c.line(p, q, 1.0, canvas::GRID);
    }
    c.line(
        to_px([-1.0, 0.0]),
        to_px([1.0, 0.0]),
        1.0,
        canvas::LIGHT_GRID,
    );
    c.line(
        to_px([0.0, -1.0]),
        to_px([0.0, 1.0]),
        1.0,
        canvas::LIGHT_GRID,
    );
    let r = (ppu * env.config().success_radius).max(4.0);
    disc(&mut c, to_px(env.goal()), r, canvas::GOAL);
    disc(&mut c, to_px(env.position()), 7.0, canvas::INK);
    disc(&mut c, to_px(env.position()), 5.0, canvas::AGENT);
    let (p, g) = (env.position(), env.goal());
    c.text(10, 8, title, 2, canvas::INK);
    c.text(
        10,
        h as i64 - 14,
        &format!(
            "x {:+.3}  y {:+.3}  distance {:.3}",
            p[0],
            p[1],
            (p[0] - g[0]).hypot(p[1] - g[1])
        ),
        1,
        canvas::INK,
    );
    c
}

/// The pendulum's rod from its pivot, angle 0 pointing up ([`SQUARE_SIZE`]).
pub fn pendulum(env: &Pendulum, title: &str) -> Canvas {
    let (w, h) = SQUARE_SIZE;
    let mut c = Canvas::new(w, h, canvas::BG);
    let (theta, theta_dot) = env.state();
    let pivot = (w as f64 / 2.0, h as f64 / 2.0 + 10.0);
    let len = 140.0;
    let end = (pivot.0 + len * theta.sin(), pivot.1 - len * theta.cos());
    c.line(pivot, end, 18.0, canvas::INK);
    c.line(pivot, end, 12.0, canvas::AGENT);
    disc(&mut c, pivot, 5.0, canvas::INK);
    c.text(10, 8, title, 2, canvas::INK);
    c.text(
        10,
        h as i64 - 14,
        &format!("angle {theta:+.3} rad  velocity {theta_dot:+.3} rad/s"),
        1,
        canvas::INK,
    );
    c
}

/// The cart on its track and the pole ([`CARTPOLE_SIZE`], Gymnasium's scale: the track spans
/// twice the termination distance).
pub fn cartpole(env: &CartPole, title: &str) -> Canvas {
    let (w, h) = CARTPOLE_SIZE;
    let mut c = Canvas::new(w, h, canvas::BG);
    let [x, _, theta, _] = env.state();
    let scale = w as f64 / (2.0 * X_THRESHOLD);
    let track = h as f64 * 0.7;
    c.line((0.0, track), (w as f64, track), 1.0, canvas::INK);
    for edge in [-X_THRESHOLD, X_THRESHOLD] {
        let px = w as f64 / 2.0 + scale * edge;
        c.line((px, track - 20.0), (px, track + 20.0), 2.0, canvas::PIT);
    }
    let cx = w as f64 / 2.0 + scale * x;
    let (cw, ch) = (50.0, 30.0);
    c.fill_rect(
        (cx - cw / 2.0).round() as i64,
        (track - ch / 2.0).round() as i64,
        (cx + cw / 2.0).round() as i64,
        (track + ch / 2.0).round() as i64,
        canvas::INK,
    );
    let pivot = (cx, track - ch / 4.0);
    // The pole is 1 m long (Gymnasium's half-length 0.5).
    let len = scale * 1.0;
    let tip = (pivot.0 + len * theta.sin(), pivot.1 - len * theta.cos());
    c.line(pivot, tip, 10.0, canvas::AGENT);
    disc(&mut c, pivot, 5.0, canvas::SERIES[0]);
    c.text(10, 8, title, 2, canvas::INK);
    c.text(
        10,
        h as i64 - 14,
        &format!("x {x:+.3} m  angle {theta:+.3} rad"),
        1,
        canvas::INK,
    );
    c
}

/// The gridworld's map (as `metarl gridworld show --png` draws it, with no values) and the
/// agent as a disc on its cell.
pub fn gridworld(env: &GridworldEnv, title: &str, footer: &str) -> Canvas {
    let world = env.world();
    let q = vec![
        0.0;
        metarl_core::tabular::TabularMdp::n_states(world)
            * metarl_envs::gridworld::N_ACTIONS
    ];
    let mut c = crate::qtable::draw_q_table(world, &q, 1.0, title, footer);
    let (r, col) = world.cell_of(env.state());
    let (x, y) = crate::qtable::cell_origin(world, r, col);
    let half = crate::qtable::CELL as f64 / 2.0;
    disc(
        &mut c,
        (x as f64 + half, y as f64 + half),
        half * 0.45,
        canvas::INK,
    );
    disc(
        &mut c,
        (x as f64 + half, y as f64 + half),
        half * 0.35,
        canvas::AGENT,
    );
    c
}

#[cfg(feature = "mujoco")]
pub use loco::LocoView;

/// The MuJoCo bodies as stick drawings (no GL context is needed).
#[cfg(feature = "mujoco")]
mod loco {
    use crate::canvas::{self, Canvas};
    use metarl_envs::mujoco::Capsule;

    /// Side view for the planar cheetah; a slightly raised oblique view for the ant.
    fn project(ant: bool, p: [f64; 3]) -> (f64, f64) {
        if ant {
            (p[0] + 0.45 * p[1], p[2] + 0.3 * p[1])
        } else {
            (p[0], p[2])
        }
    }

    /// A fixed scale (pixels per metre) and ground line, fitted once to a pose so every frame
    /// of a rollout is drawn at the same size.
    #[derive(Clone, Debug)]
    pub struct LocoView {
        ant: bool,
        w: usize,
        h: usize,
        ppm: f64,
        ground: f64,
        /// Projected x of the body's centre in the fitted pose.
        centre: f64,
    }

    impl LocoView {
        /// Fits a `w` x `h` view to `caps`, the capsules of body `name` (names starting with
        /// `ant` get the oblique view).
        pub fn fit(name: &str, caps: &[Capsule], w: usize, h: usize) -> LocoView {
            let ant = name.starts_with("ant");
            let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
            let mut z1 = 0.5f64;
            for k in caps {
                for (x, z) in [project(ant, k.a), project(ant, k.b)] {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    z1 = z1.max(z);
                }
            }
            let px = (w as f64 - 80.0) / (x1 - x0 + 0.6).max(0.5);
            let pz = (h as f64 - 110.0) / (z1 + 0.4);
            LocoView {
                ant,
                w,
                h,
                ppm: px.min(pz),
                ground: h as f64 - 40.0,
                centre: (x0 + x1) / 2.0,
            }
        }

        /// Draws the capsules; with `follow = Some(x)` the camera tracks the root at world x
        /// and ground ticks every 0.5 m show the motion.
        pub fn draw(&self, caps: &[Capsule], follow: Option<f64>) -> Canvas {
            let mut c = Canvas::new(self.w, self.h, canvas::BG);
            let centre = follow.map_or(self.centre, |x| x);
            let cx = self.w as f64 / 2.0 - self.ppm * centre;
            let (ppm, ground) = (self.ppm, self.ground);
            let to_px = |(x, z): (f64, f64)| (cx + ppm * x, ground - ppm * z);
            c.line((0.0, ground), (self.w as f64, ground), 2.0, canvas::GRID);
            if follow.is_some() {
                let half = self.w as f64 / (2.0 * ppm);
                let mut t = ((centre - half) / 0.5).floor() * 0.5;
                while t <= centre + half {
                    let x = cx + ppm * t;
                    c.line((x, ground), (x, ground + 8.0), 2.0, canvas::GRID);
                    t += 0.5;
                }
            }
            // Far capsules first, so nearer legs are drawn over them.
            let mut order: Vec<&Capsule> = caps.iter().collect();
            order.sort_by(|a, b| (b.a[1] + b.b[1]).total_cmp(&(a.a[1] + a.b[1])));
            for k in order {
                let (a, b) = (to_px(project(self.ant, k.a)), to_px(project(self.ant, k.b)));
                let t = 2.0 * k.radius * ppm;
                c.line(a, b, t, canvas::INK);
                c.line(a, b, (t - 4.0).max(1.0), canvas::AGENT);
            }
            c.text(
                12,
                self.h as i64 - 22,
                "stick drawing: MuJoCo offscreen renderer unavailable (no GL)",
                1,
                canvas::INK,
            );
            c
        }
    }

    /// The title line of a MuJoCo picture.
    pub fn caption(c: &mut Canvas, title: &str) {
        c.text(12, 12, title, 2, canvas::INK);
    }
}

#[cfg(feature = "mujoco")]
pub use loco::caption as loco_caption;

/// Draws frames of any registry environment: `Renderer::new(name, options)` with the same
/// name and `[env]` options as `registry::make`, then [`Renderer::frame`] of an environment
/// built from them. Which picture it draws comes from the environment table
/// ([`registry::Picture`]).
pub struct Renderer {
    name: String,
    picture: Picture,
    /// The renderer's own copy of the environment, built by the registry; `frame` copies the
    /// drawn environment's task and state into it.
    twin: Box<dyn Env>,
    /// The MuJoCo follow camera, fitted to the first frame after a task change (leg scales
    /// change the size).
    #[cfg(feature = "mujoco")]
    view: Option<LocoView>,
}

/// The twin as its concrete type (the registry built it for this picture, so this holds).
fn concrete<'a, T: 'static>(twin: &'a mut dyn Env, name: &str) -> Result<&'a mut T> {
    let any: &mut dyn Any = twin;
    any.downcast_mut::<T>().ok_or_else(|| {
        Error::Other(format!(
            "renderer: the registry's `{name}` is not a {}",
            std::any::type_name::<T>()
        ))
    })
}

impl Renderer {
    /// A renderer for registry environment `name` with `options`.
    pub fn new(name: &str, options: &toml::Table) -> Result<Renderer> {
        let entry = registry::entry(name)?;
        Ok(Renderer {
            name: name.to_string(),
            picture: entry.picture,
            twin: entry.make(options)?,
            #[cfg(feature = "mujoco")]
            view: None,
        })
    }

    /// Width and height of this renderer's frames.
    pub fn size(&self) -> (usize, usize) {
        match self.picture {
            Picture::Reach | Picture::Point3d => REACH_SIZE,
            Picture::Nav2d | Picture::Pendulum => SQUARE_SIZE,
            Picture::CartPole => CARTPOLE_SIZE,
            Picture::Gridworld => {
                let any: &dyn Any = self.twin.as_ref();
                any.downcast_ref::<GridworldEnv>()
                    .map_or((0, 0), |g| crate::qtable::q_table_size(g.world()))
            }
            Picture::Locomotion => LOCO_SIZE,
            Picture::Sawyer => crate::sawyer::SAWYER_SIZE,
        }
    }

    /// Draws `src` (an environment built from this renderer's name and options) in its
    /// current state: its task and mid-episode state are copied into the renderer's own
    /// environment first, so `src` is left untouched.
    pub fn frame(&mut self, src: &dyn Env) -> Result<Canvas> {
        let task = src.task();
        let state = src.save_state()?;
        if self.twin.task() != task {
            self.twin.set_task(&task)?;
            #[cfg(feature = "mujoco")]
            {
                self.view = None;
            }
        }
        self.twin.load_state(&state)?;
        let title = self.name.as_str();
        let twin = self.twin.as_mut();
        Ok(match self.picture {
            Picture::Reach => {
                let e = concrete::<ReachEnv>(twin, title)?;
                let status = e
                    .last_illegal()
                    .map_or_else(String::new, |why| format!("illegal: {why}"));
                reach(e, title, &status)
            }
            Picture::Point3d => {
                let e = concrete::<Point3dEnv>(twin, title)?;
                let status = e
                    .last_illegal()
                    .map_or_else(String::new, |why| format!("illegal: {why}"));
                point3d(e, title, &status)
            }
            Picture::Nav2d => nav2d(concrete::<Nav2d>(twin, title)?, title),
            Picture::Pendulum => pendulum(concrete::<Pendulum>(twin, title)?, title),
            Picture::CartPole => cartpole(concrete::<CartPole>(twin, title)?, title),
            Picture::Gridworld => {
                let e = concrete::<GridworldEnv>(twin, title)?;
                let (r, col) = e.world().cell_of(e.state());
                let head = format!("{title}: {}", e.name());
                gridworld(e, &head, &format!("row {r}  column {col}"))
            }
            #[cfg(feature = "mujoco")]
            Picture::Locomotion => {
                let env = concrete::<metarl_envs::mujoco::Locomotion>(twin, title)?;
                let caps = env.capsules();
                let (w, h) = LOCO_SIZE;
                let v = self
                    .view
                    .get_or_insert_with(|| LocoView::fit(title, &caps, w, h));
                let mut c = v.draw(&caps, Some(env.qpos()[0]));
                loco_caption(&mut c, title);
                c.text(
                    12,
                    36,
                    &format!("x = {:+.2} m   lift {:.3} m", env.qpos()[0], env.lift()),
                    1,
                    canvas::INK,
                );
                c
            }
            #[cfg(feature = "mujoco")]
            Picture::Sawyer => {
                let env = concrete::<metarl_envs::metaworld::MetaWorld>(twin, title)?;
                let head = format!("{title}: {}", env.spec().name);
                crate::sawyer::sawyer(env, &head, "")?
            }
            #[cfg(not(feature = "mujoco"))]
            Picture::Locomotion | Picture::Sawyer => {
                return Err(Error::Usage(format!(
                    "drawing `{title}` needs the `mujoco` feature"
                )));
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use metarl_core::ActionRef;
    use metarl_envs::registry;

    #[test]
    fn every_registry_env_draws_and_a_step_changes_the_frame() {
        for name in registry::names() {
            let opts = toml::Table::new();
            let mut env = registry::make(name, &opts).unwrap();
            let mut r = Renderer::new(name, &opts).unwrap();
            let mut obs = vec![0.0; env.observation_space().flat_dim()];
            env.reset(Some(3), &mut obs).unwrap();
            let a = r.frame(env.as_ref()).unwrap();
            assert_eq!((a.width, a.height), r.size(), "{name}");
            assert_eq!(a.to_rgb().len(), a.width * a.height * 3);
            let space = env.action_space().clone();
            let mut moved = false;
            for _ in 0..5 {
                let info = match space.n() {
                    Some(_) => env.step(ActionRef::Discrete(1), &mut obs).unwrap(),
                    None => {
                        let act = vec![0.7f32; space.flat_dim()];
                        env.step(ActionRef::Continuous(&act), &mut obs).unwrap()
                    }
                };
                moved |= r.frame(env.as_ref()).unwrap() != a;
                if info.done() {
                    break;
                }
            }
            assert!(moved, "{name}: the frame did not change over 5 steps");
            // Drawing leaves the source alone: the same state draws the same frame.
            let again = r.frame(env.as_ref()).unwrap();
            assert_eq!(again, r.frame(env.as_ref()).unwrap(), "{name}");
        }
    }

    #[test]
    fn unknown_names_are_named() {
        let e = Renderer::new("hopper", &toml::Table::new())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("hopper") && e.contains("pendulum"), "{e}");
    }
}
