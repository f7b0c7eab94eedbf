//! Meta-World's scene (feature `mujoco`): the Sawyer arm, the table, the task's objects and
//! the goal, from the front (x right, z up) and from above (x right, y up) in two panels of
//! one scale, with the task and the step's reward and success in the caption.
//!
//! Everything drawn comes from `metarl_envs::metaworld::scene` (plain positions, orientations
//! and sizes of the model's bodies and geoms); solids are drawn as the convex outline of their
//! orthographic projection, so a box seen at an angle shows its true silhouette and a
//! cylinder seen from above is a disc.

/// Frame size (two panels side by side).
pub const SAWYER_SIZE: (usize, usize) = (720, 400);

#[cfg(feature = "mujoco")]
pub use picture::{OBJECT_COLOURS, PPM, draw, project, sawyer};

#[cfg(feature = "mujoco")]
mod picture {
    use super::SAWYER_SIZE;
    use crate::canvas::{self, Canvas};
    use metarl_core::Result;
    use metarl_envs::metaworld::MetaWorld;
    use metarl_envs::metaworld::scene::{Scene, Shape, Solid};

    /// Pixels per metre in both panels, so lengths compare between them.
    pub const PPM: f64 = 240.0;
    /// World point at the centre of each panel: front view (x, z), top view (x, y).
    const CENTRES: [(f64, f64); 2] = [(0.0, 0.28), (0.0, 0.45)];
    const PANEL_TOP: f64 = 48.0;
    const PANEL_H: f64 = 330.0;
    /// Goal disc radius, m (the goal site's size).
    const GOAL_RADIUS: f64 = 0.02;
    /// Fill colours of the task's objects, in object order (the goal's green left out).
    pub const OBJECT_COLOURS: [u8; 5] = [
        canvas::SERIES[0],
        canvas::SERIES[1],
        canvas::SERIES[4],
        canvas::SERIES[5],
        canvas::SERIES[3],
    ];

    /// Panel `k` (0 front, 1 top): world point to pixels.
    pub fn project(k: usize, p: [f64; 3]) -> (f64, f64) {
        let (w, _) = SAWYER_SIZE;
        let (u, v) = if k == 0 { (p[0], p[2]) } else { (p[0], p[1]) };
        let (cu, cv) = CENTRES[k];
        let cx = w as f64 / 4.0 + k as f64 * w as f64 / 2.0;
        let cy = PANEL_TOP + PANEL_H / 2.0;
        (cx + PPM * (u - cu), cy - PPM * (v - cv))
    }

    /// `env`'s scene from the front and from above ([`SAWYER_SIZE`]): `title` at the top, then a
    /// line with the step, the last reward, success, the object's distance to the goal and
    /// `status`.
    pub fn sawyer(env: &MetaWorld, title: &str, status: &str) -> Result<Canvas> {
        let scene = env.scene()?;
        let e = env.evaluation();
        let line = match env.steps() {
            Some(0) | None => format!("start   {status}"),
            Some(n) => format!(
                "step {n}   reward {:.3}   success {}   obj_to_target {:.3} m   {status}",
                e.reward,
                if e.success { "yes" } else { "no" },
                e.obj_to_target
            ),
        };
        Ok(draw(&scene, title, line.trim_end()))
    }

    /// The two panels of `scene` with a title and a bottom line.
    pub fn draw(scene: &Scene, title: &str, bottom: &str) -> Canvas {
        let (width, height) = SAWYER_SIZE;
        let mut c = Canvas::new(width, height, canvas::BG);
        for k in 0..2 {
            for s in &scene.table {
                // The top is the widest table solid. From above, the walls are a dark
                // frame around it; from the front they would hide the table's edge, so only
                // their outline is drawn.
                let top = matches!(s.shape, Shape::Box(h) if h[0] > 0.3 && h[1] > 0.3);
                let fill = if top || k == 0 {
                    canvas::LIGHT_GRID
                } else {
                    canvas::GRID
                };
                solid(&mut c, k, s, fill, canvas::GRID);
            }
            let goal = project(k, scene.goal);
            fill_disc(&mut c, goal, PPM * GOAL_RADIUS, canvas::GOAL);
            for s in &scene.objects {
                let fill = OBJECT_COLOURS[s.object % OBJECT_COLOURS.len()];
                solid(&mut c, k, s, fill, canvas::INK);
            }
            arm(&mut c, k, scene);
            // A ring keeps the goal visible under an object or the arm.
            ring(&mut c, goal, PPM * GOAL_RADIUS + 4.0, canvas::GOAL);
        }
        c.line(
            (width as f64 / 2.0, PANEL_TOP - 20.0),
            (width as f64 / 2.0, height as f64 - 22.0),
            1.0,
            canvas::GRID,
        );
        c.text(10, 8, title, 2, canvas::INK);
        c.text(10, 30, "front view (x right, z up)", 1, canvas::INK);
        let half = width as i64 / 2;
        c.text(half + 10, 30, "top view (x right, y up)", 1, canvas::INK);
        c.text(10, height as i64 - 14, bottom, 1, canvas::INK);
        c
    }

    /// The arm's segments (outlined), its joints, and the gripper's geoms over them.
    fn arm(c: &mut Canvas, k: usize, scene: &Scene) {
        for [a, b] in &scene.arm {
            c.line(project(k, *a), project(k, *b), 10.0, canvas::INK);
        }
        for [a, b] in &scene.arm {
            c.line(project(k, *a), project(k, *b), 6.0, canvas::AGENT);
        }
        for [a, _] in &scene.arm {
            fill_disc(c, project(k, *a), 3.0, canvas::INK);
        }
        for s in &scene.gripper {
            solid(c, k, s, canvas::WALL, canvas::INK);
        }
    }

    /// A disc of radius `r` pixels.
    fn fill_disc(c: &mut Canvas, centre: (f64, f64), r: f64, color: u8) {
        let n = 32;
        let pts: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / n as f64;
                (centre.0 + r * t.cos(), centre.1 + r * t.sin())
            })
            .collect();
        for i in 1..n - 1 {
            c.fill_triangle([pts[0], pts[i], pts[i + 1]], color);
        }
    }

    /// A circle `r` pixels around `centre`, 2 pixels wide.
    fn ring(c: &mut Canvas, centre: (f64, f64), r: f64, color: u8) {
        let n = 32;
        let at = |i: usize| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            (centre.0 + r * t.cos(), centre.1 + r * t.sin())
        };
        for i in 0..n {
            c.line(at(i), at(i + 1), 2.0, color);
        }
    }

    /// Solid `s` in panel `k`: its projected silhouette filled with `fill`, outlined in
    /// `edge` (the outline also shows solids seen edge-on, whose silhouette has no area).
    fn solid(c: &mut Canvas, k: usize, s: &Solid, fill: u8, edge: u8) {
        let hull = convex_hull(silhouette(k, s));
        for i in 1..hull.len().saturating_sub(1) {
            c.fill_triangle([hull[0], hull[i], hull[i + 1]], fill);
        }
        for (i, &a) in hull.iter().enumerate() {
            c.line(a, hull[(i + 1) % hull.len()], 1.0, edge);
        }
    }

    /// Points whose convex hull is the projection of `s` in panel `k`, in pixels.
    fn silhouette(k: usize, s: &Solid) -> Vec<(f64, f64)> {
        const N: usize = 24;
        let circle = |i: usize| {
            let t = std::f64::consts::TAU * i as f64 / N as f64;
            (t.cos(), t.sin())
        };
        // A sphere projects to a disc around its projected centre, whatever the view.
        let discs = |centres: &[[f64; 3]], r: f64| {
            let px = PPM * r;
            centres
                .iter()
                .flat_map(|&p| {
                    let (x, y) = project(k, p);
                    (0..N).map(move |i| (x + px * circle(i).0, y + px * circle(i).1))
                })
                .collect::<Vec<_>>()
        };
        match s.shape {
            Shape::Box(h) => (0..8)
                .map(|i| {
                    let sign = |bit: usize| if i >> bit & 1 == 1 { 1.0 } else { -1.0 };
                    project(
                        k,
                        s.to_world([sign(0) * h[0], sign(1) * h[1], sign(2) * h[2]]),
                    )
                })
                .collect(),
            Shape::Sphere(r) => discs(&[s.pos], r),
            Shape::Capsule {
                radius,
                half_length,
            } => {
                let ends = [
                    s.to_world([0.0, 0.0, -half_length]),
                    s.to_world([0.0, 0.0, half_length]),
                ];
                discs(&ends, radius)
            }
            Shape::Cylinder {
                radius,
                half_height,
            } => (0..2 * N)
                .map(|i| {
                    let (cos, sin) = circle(i % N);
                    let z = if i < N { -half_height } else { half_height };
                    project(k, s.to_world([radius * cos, radius * sin, z]))
                })
                .collect(),
        }
    }

    /// The convex hull of `pts`, counter-clockwise in pixel coordinates (Andrew's monotone
    /// chain); fewer than three distinct points come back as they are.
    fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        pts.dedup();
        if pts.len() < 3 {
            return pts;
        }
        let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
            (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
        };
        let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
        for pass in 0..2 {
            let start = hull.len();
            let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
                Box::new(pts.iter())
            } else {
                Box::new(pts.iter().rev())
            };
            for &p in iter {
                while hull.len() >= start + 2
                    && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
                {
                    hull.pop();
                }
                hull.push(p);
            }
            // The last point of each chain is the first of the next.
            hull.pop();
        }
        hull
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn the_hull_of_a_square_and_its_centre_is_the_square() {
            let h = convex_hull(vec![
                (0.0, 0.0),
                (2.0, 0.0),
                (1.0, 1.0),
                (2.0, 2.0),
                (0.0, 2.0),
            ]);
            assert_eq!(h.len(), 4, "{h:?}");
            for corner in [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)] {
                assert!(h.contains(&corner), "{h:?}");
            }
        }

        #[test]
        fn a_box_turned_a_quarter_about_z_swaps_its_extents_from_above() {
            let s = Solid {
                pos: [0.0, 0.45, 0.0],
                // Local x along world y, local y along world -x.
                rot: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                shape: Shape::Box([0.1, 0.02, 0.05]),
                object: 0,
            };
            let h = convex_hull(silhouette(1, &s));
            let span = |f: fn(&(f64, f64)) -> f64| {
                let v: Vec<f64> = h.iter().map(f).collect();
                v.iter().cloned().fold(f64::MIN, f64::max)
                    - v.iter().cloned().fold(f64::MAX, f64::min)
            };
            assert!((span(|p| p.0) - 0.04 * PPM).abs() < 1e-9, "{h:?}");
            assert!((span(|p| p.1) - 0.2 * PPM).abs() < 1e-9, "{h:?}");
        }

        use metarl_core::{ActionRef, Env, Task};
        use metarl_envs::metaworld::MetaWorldConfig;

        /// Push with the puck at (0.1, 0.7) and the goal at (-0.1, 0.85), reset.
        fn push() -> MetaWorld {
            let mut env = MetaWorld::new(&MetaWorldConfig::default()).unwrap();
            env.set_task(&Task::MetaWorld {
                task: "push".into(),
                rand_vec: vec![0.1, 0.7, 0.02, -0.1, 0.85, 0.015],
            })
            .unwrap();
            env.reset_owned(None).unwrap();
            env
        }

        fn at(c: &Canvas, (x, y): (f64, f64)) -> u8 {
            c.pixels[y as usize * c.width + x as usize]
        }

        #[test]
        fn goal_puck_table_and_arm_are_where_the_scene_says() {
            let env = push();
            let scene = env.scene().unwrap();
            assert_eq!(scene.n_objects, 1);
            let c = sawyer(&env, "metaworld: push", "").unwrap();
            assert_eq!((c.width, c.height), SAWYER_SIZE);
            // From above: the goal disc and the puck (a cylinder: a disc of its radius).
            assert_eq!(at(&c, project(1, scene.goal)), canvas::GOAL);
            let puck = env.observation_f64();
            let centre = project(1, [puck[4], puck[5], puck[6]]);
            assert_eq!(at(&c, centre), OBJECT_COLOURS[0]);
            // 0.02 m (the puck's radius) from its centre is outside it.
            let out = (centre.0 + PPM * 0.026, centre.1);
            assert_eq!(at(&c, out), canvas::LIGHT_GRID);
            // From the front: the table top just below z = 0, the wall's outline at its top
            // (z = 0.12), the table seen through it.
            assert_eq!(at(&c, project(0, [-0.6, 0.5, -0.02])), canvas::LIGHT_GRID);
            assert_eq!(at(&c, project(0, [-0.6, 0.5, 0.06])), canvas::LIGHT_GRID);
            assert_eq!(at(&c, project(0, [-0.6, 0.5, 0.12])), canvas::GRID);
            // Below the table top: background (its legs are not drawn).
            assert_eq!(at(&c, project(0, [-0.6, 0.5, -0.1])), canvas::BG);
            // Beyond the table's end, x = -0.7: background.
            assert_eq!(at(&c, project(0, [-0.73, 0.5, -0.02])), canvas::BG);
            // The arm: the middle of its longest link, seen from above, is the link colour.
            let (a, b) = scene.arm[..scene.arm.len() - 4]
                .iter()
                .map(|[a, b]| (project(1, *a), project(1, *b)))
                .max_by(|p, q| dist(p.0, p.1).total_cmp(&dist(q.0, q.1)))
                .unwrap();
            assert!(dist(a, b) > 40.0, "{a:?} {b:?}");
            let mid = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
            assert_eq!(at(&c, mid), canvas::AGENT);
            // The caption is set: ink in the title's first letters.
            let title = (8..24).flat_map(|y| (10..60).map(move |x| (x as f64, y as f64)));
            assert!(title.clone().any(|p| at(&c, p) == canvas::INK));
        }

        fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
            (a.0 - b.0).hypot(a.1 - b.1)
        }

        #[test]
        fn the_hand_moves_in_the_picture_and_the_renderer_draws_the_same_frame() {
            let mut env = push();
            let before = env.scene().unwrap();
            for _ in 0..15 {
                env.step_owned(ActionRef::Continuous(&[1.0, 0.0, 0.0, 0.0]))
                    .unwrap();
            }
            let after = env.scene().unwrap();
            // The hand went +x (15 steps of at most 1 cm); the tool centre point with it.
            let dx = after.tcp[0] - before.tcp[0];
            assert!(dx > 0.05 && dx <= 0.15, "{dx}");
            let c = sawyer(&env, "metaworld: push", "").unwrap();
            let r = crate::render::Renderer::new("metaworld", &toml::Table::new())
                .unwrap()
                .frame(&env)
                .unwrap();
            assert_eq!(r, c, "the renderer's twin shows the env's own state");
            assert_ne!(c, draw(&before, "metaworld: push", "step 15"));
        }
    }
}
