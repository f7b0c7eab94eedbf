//! `metarl env ...`: look inside environments.

use crate::{Format, print_json};
use clap::{Args, Subcommand};
use metarl_core::Result;
use metarl_envs::reach::report;

#[derive(Args, Debug)]
pub struct EnvArgs {
    #[command(subcommand)]
    env: EnvCmd,
}

#[derive(Subcommand, Debug)]
enum EnvCmd {
    /// Every environment of this build: its name, Gymnasium id and what it is.
    List {
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// The Franka Panda reach arm.
    #[command(subcommand)]
    Reach(ReachCmd),
    /// The MuJoCo planar cheetah (HalfCheetah-v5).
    #[cfg(feature = "mujoco")]
    #[command(subcommand, name = "half-cheetah")]
    HalfCheetah(mujoco_cmd::LocoCmd),
    /// The MuJoCo quadruped (Ant-v5).
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Ant(mujoco_cmd::LocoCmd),
    /// Meta-World's Sawyer tasks on MuJoCo (`--set env.task=push`).
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Metaworld(crate::env_metaworld::MetaWorldCmd),
}

#[derive(Subcommand, Debug)]
enum ReachCmd {
    /// Forward kinematics: tip position and orientation for a joint vector.
    Fk {
        /// Seven joint angles in radians, comma-separated: q1,...,q7.
        #[arg(long, allow_hyphen_values = true)]
        joints: String,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// The world frame, joint limits and task sets.
    Info {
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Draws one episode of a run's trained policy (top and side view) as an animated GIF.
    Render(reach_render::RenderArgs),
}

/// One row of `metarl env list`.
#[derive(serde::Serialize)]
struct Listed {
    name: &'static str,
    gym_id: &'static str,
    render_fps: u32,
    summary: &'static str,
}

fn list(format: Format) -> Result<()> {
    let rows: Vec<Listed> = metarl_envs::registry::TABLE
        .iter()
        .map(|e| Listed {
            name: e.name,
            gym_id: e.gym_id,
            render_fps: e.render_fps,
            summary: e.summary,
        })
        .collect();
    match format {
        Format::Json => print_json(&rows),
        Format::Text => {
            for r in &rows {
                println!("{:<18} {:<34} {}", r.name, r.gym_id, r.summary);
            }
            Ok(())
        }
    }
}

pub fn run(args: EnvArgs) -> Result<()> {
    match args.env {
        EnvCmd::List { format } => list(format),
        #[cfg(feature = "mujoco")]
        EnvCmd::HalfCheetah(cmd) => mujoco_cmd::run("half-cheetah", cmd),
        #[cfg(feature = "mujoco")]
        EnvCmd::Ant(cmd) => mujoco_cmd::run("ant", cmd),
        #[cfg(feature = "mujoco")]
        EnvCmd::Metaworld(cmd) => crate::env_metaworld::run(cmd),
        EnvCmd::Reach(ReachCmd::Fk { joints, format }) => {
            let q = report::parse_joints(&joints)?;
            let r = report::fk_report(&q)?;
            match format {
                Format::Json => print_json(&r),
                Format::Text => {
                    println!("{r}");
                    Ok(())
                }
            }
        }
        EnvCmd::Reach(ReachCmd::Render(args)) => reach_render::run(args),
        EnvCmd::Reach(ReachCmd::Info { format }) => {
            let i = report::info();
            match format {
                Format::Json => print_json(&i),
                Format::Text => {
                    println!("{i}");
                    Ok(())
                }
            }
        }
    }
}

/// `metarl env reach render`: a rollout of a run's deterministic policy as a stick-figure GIF.
mod reach_render {
    use crate::{Format, print_json};
    use clap::Args;
    use metarl_core::vec_env::ActionBatch;
    use metarl_core::{ActionRef, Env, Error, Result, derive_seed};
    use metarl_draw::canvas::{Canvas, GifWriter};
    use metarl_envs::reach::{ReachConfig, ReachEnv};
    use std::path::PathBuf;

    #[derive(Args, Debug)]
    pub struct RenderArgs {
        /// Run folder of `metarl train ppo|td3 --env reach` (with a checkpoint).
        #[arg(long, value_name = "RUN_DIR")]
        run: PathBuf,
        /// Episode index: reset with derive_seed(seed, [episode]), as `metarl eval` does.
        #[arg(long, default_value_t = 0)]
        episode: u64,
        /// Evaluation seed (as `metarl eval --seed`).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Stop after this many steps (default: the episode limit).
        #[arg(long)]
        max_steps: Option<usize>,
        /// The GIF file to write (`--out` is its old spelling).
        #[arg(long = "output", alias = "out", value_name = "GIF")]
        out: PathBuf,
        /// Output format of the summary line.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    }

    /// What was drawn.
    #[derive(serde::Serialize)]
    struct Rendered {
        out: PathBuf,
        frames: usize,
        steps: usize,
        success: bool,
        episode_return: f64,
    }

    pub fn run(a: RenderArgs) -> Result<()> {
        let (config, mut policy) = metarl_lab::runs::train::load_policy(&a.run)?;
        if config.env_name()? != "reach" {
            return Err(Error::Usage(format!(
                "{}: `env reach render` draws runs of the `reach` arm; this run trained `{}`",
                a.run.display(),
                config.env_name()?
            )));
        }
        // The registry validates the options and sets the run's target; the concrete env is
        // rebuilt from the same options because drawing needs the arm's frames.
        let boxed = config.make_env()?;
        let mut opts = config.env_options();
        opts.remove("target");
        let cfg: ReachConfig = toml::Value::Table(opts)
            .try_into()
            .map_err(|e: toml::de::Error| Error::Usage(format!("[env] options of `reach`: {e}")))?;
        let mut env = ReachEnv::new(cfg)?;
        env.set_task(&boxed.task())?;
        let limit = env.max_episode_steps().unwrap_or(200);
        let max_steps = a.max_steps.unwrap_or(limit).min(limit);
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        env.reset(Some(derive_seed(a.seed, &[a.episode])), &mut obs)?;
        let (width, height) = metarl_draw::render::REACH_SIZE;
        let mut gif = GifWriter::create(&a.out, width, height)?;
        let title = format!("episode {} (seed {})", a.episode, a.seed);
        gif.frame(&frame(&env, &title, "start"), DELAY_CS)?;
        let (mut frames, mut steps, mut ret, mut success) = (1, 0, 0.0, false);
        while steps < max_steps {
            let info = match policy.act(&obs)? {
                ActionBatch::Continuous(act) => env.step(ActionRef::Continuous(&act), &mut obs)?,
                ActionBatch::Discrete(_) => {
                    return Err(Error::Other("reach takes continuous actions".into()));
                }
            };
            steps += 1;
            ret += info.reward;
            success |= info.success;
            let status = match (info.success, env.last_illegal()) {
                (true, _) => "success".to_string(),
                (false, Some(why)) => format!("illegal: {why}"),
                (false, None) => format!("return {ret:.2}"),
            };
            // The last frame is held longer so the outcome can be read.
            let delay = if info.done() || steps == max_steps {
                100
            } else {
                DELAY_CS
            };
            gif.frame(&frame(&env, &title, &status), delay)?;
            frames += 1;
            if info.done() {
                break;
            }
        }
        gif.finish()?;
        let r = Rendered {
            out: a.out.clone(),
            frames,
            steps,
            success,
            episode_return: ret,
        };
        match a.format {
            Format::Json => print_json(&r),
            Format::Text => {
                println!(
                    "wrote {}: {frames} frames, {steps} steps, return {ret:.3}, {}",
                    a.out.display(),
                    if success { "success" } else { "no success" }
                );
                Ok(())
            }
        }
    }

    const DELAY_CS: u16 = 5;

    fn frame(env: &ReachEnv, title: &str, status: &str) -> Canvas {
        metarl_draw::render::reach(env, title, status)
    }
}

/// `metarl env half-cheetah|ant render|rollout`: a picture of a (leg-scaled) body, or a GIF of
/// a run's trained policy.
#[cfg(feature = "mujoco")]
mod mujoco_cmd {
    use crate::{Format, print_json};
    use clap::Subcommand;
    use metarl_core::vec_env::ActionBatch;
    use metarl_core::{ActionRef, Env, Error, Result, Task, derive_seed};
    use metarl_draw::canvas::{self, GifWriter};
    use metarl_draw::render::{LocoView as View, loco_caption as caption};
    use metarl_envs::mujoco::{Kind, Locomotion, LocomotionConfig};
    use std::path::{Path, PathBuf};

    #[derive(Subcommand, Debug)]
    pub enum LocoCmd {
        /// Draws the body in its initial pose (or after some passive steps) to a PNG.
        Render {
            /// Leg scale factor, one for all legs (default 1: the standard body).
            #[arg(long, default_value_t = 1.0)]
            scale: f64,
            /// Steps to simulate with zero action before drawing (lets the body settle).
            #[arg(long, default_value_t = 0)]
            steps: usize,
            /// The PNG file to write (`--out` is its old spelling).
            #[arg(long = "output", alias = "out", value_name = "PNG")]
            out: PathBuf,
            /// Output format of the summary line.
            #[arg(long, value_enum, default_value = "text")]
            format: Format,
        },
        /// Plays one episode of a run's deterministic policy (`metarl train ppo|td3 --env
        /// half-cheetah|ant ...`), or of a cell of a morphology study (--study, --cell) on its
        /// leg-scaled body, and writes it as an animated GIF of stick drawings.
        Rollout {
            /// Run folder with a checkpoint.
            #[arg(long, value_name = "RUN_DIR", required_unless_present = "study")]
            run: Option<PathBuf>,
            /// Run folder of a `metarl study morphology` study (with --cell) instead of --run.
            #[arg(
                long,
                value_name = "STUDY_DIR",
                conflicts_with = "run",
                requires = "cell"
            )]
            study: Option<PathBuf>,
            /// The study's cell to play, as `--status` lists them: mtppo-seed1, mql-seed2 (MQL's
            /// meta-trained policy, i.e. TD3-context), ...; a running cell plays its last
            /// checkpoint.
            #[arg(long, requires = "study")]
            cell: Option<String>,
            /// Which of the study's evaluation tasks to play on (zero-shot: 0, the held-out
            /// body; multitask: 0, 1 or 2).
            #[arg(long, default_value_t = 0, requires = "study")]
            task: usize,
            /// Episode index: reset with derive_seed(seed, [episode]), as `metarl eval` does.
            #[arg(long, default_value_t = 0)]
            episode: u64,
            /// Evaluation seed (as `metarl eval --seed`).
            #[arg(long, default_value_t = 0)]
            seed: u64,
            /// Steps to play (at most the episode limit).
            #[arg(long, default_value_t = 300)]
            max_steps: usize,
            /// Draw every k-th step (MuJoCo's 0.05 s control steps: k = 2 gives 10 frames/s).
            #[arg(long, default_value_t = 2)]
            every: usize,
            /// The GIF file to write (`--out` is its old spelling).
            #[arg(long = "output", alias = "out", value_name = "GIF")]
            out: PathBuf,
            /// Output format of the summary line.
            #[arg(long, value_enum, default_value = "text")]
            format: Format,
        },
    }

    pub fn run(name: &str, cmd: LocoCmd) -> Result<()> {
        match cmd {
            LocoCmd::Render {
                scale,
                steps,
                out,
                format,
            } => render(name, scale, steps, &out, format),
            LocoCmd::Rollout {
                run,
                study,
                cell,
                task,
                episode,
                seed,
                max_steps,
                every,
                out,
                format,
            } => {
                let source = match (run, study, cell) {
                    (Some(run), None, None) => Source::Run(run),
                    (None, Some(study), Some(cell)) => Source::Cell { study, cell, task },
                    _ => {
                        return Err(Error::Usage(
                            "give --run RUN_DIR, or --study STUDY_DIR with --cell CELL".into(),
                        ));
                    }
                };
                let play = Playback {
                    episode,
                    seed,
                    max_steps,
                    every,
                };
                rollout(name, &source, &play, &out, format)
            }
        }
    }

    /// What `render` drew.
    #[derive(serde::Serialize)]
    struct Drawn<'a> {
        out: &'a Path,
        env: &'a str,
        leg_scale: f64,
        steps: usize,
        /// How far the root body was raised so the scaled legs start clear of the floor, m.
        lift: f64,
        width: usize,
        height: usize,
    }

    fn render(name: &str, scale: f64, steps: usize, out: &Path, format: Format) -> Result<()> {
        let config = LocomotionConfig {
            reset_noise_scale: 0.0,
            ..LocomotionConfig::default()
        };
        let mut env = Locomotion::by_name(name, config)?;
        env.set_task(&Task::LegScale {
            scales: vec![scale],
        })?;
        env.reset(Some(0), &mut vec![0.0; env.observation_space().flat_dim()])?;
        let zero = vec![0.0; env.action_space().flat_dim()];
        for _ in 0..steps {
            let s = env.step_owned(ActionRef::Continuous(&zero))?;
            if s.info.done() {
                break;
            }
        }
        no_gl_note();
        let caps = env.capsules();
        let view = View::fit(name, &caps, 640, 420);
        let mut canvas = view.draw(&caps, None);
        caption(
            &mut canvas,
            &format!("{name}, leg scale {scale} (lift {:.3} m)", env.lift()),
        );
        canvas.save_png(out)?;
        let drawn = Drawn {
            out,
            env: name,
            leg_scale: scale,
            steps,
            lift: env.lift(),
            width: canvas.width,
            height: canvas.height,
        };
        match format {
            Format::Json => print_json(&drawn),
            Format::Text => {
                println!("wrote {}", out.display());
                Ok(())
            }
        }
    }

    /// What `rollout` drew.
    #[derive(serde::Serialize)]
    struct Rolled {
        out: PathBuf,
        frames: usize,
        steps: usize,
        episode_return: f64,
        /// Root x displacement over the drawn steps, metres.
        distance: f64,
    }

    /// What `rollout` plays.
    enum Source {
        /// A `metarl train` run folder.
        Run(PathBuf),
        /// A cell of a morphology study, on one of its evaluation tasks.
        Cell {
            study: PathBuf,
            cell: String,
            task: usize,
        },
    }

    /// The policy being played: a run's (memoryless) or a study cell's (MQL keeps the
    /// episode's history).
    enum Player {
        Run(metarl_lab::runs::train::RunPolicy),
        Cell(metarl_lab::studies::morphology::CellPolicy),
    }

    impl Player {
        fn act(&mut self, obs: &[f32], what: &str) -> Result<Vec<f32>> {
            match self {
                Player::Run(p) => match p.act(obs)? {
                    ActionBatch::Continuous(a) => Ok(a),
                    ActionBatch::Discrete(_) => {
                        Err(Error::Other(format!("{what} takes continuous actions")))
                    }
                },
                Player::Cell(p) => p.act(obs),
            }
        }

        fn record(&mut self, action: &[f32], reward: f64, obs: &[f32]) {
            if let Player::Cell(p) = self {
                p.record(action, reward, obs);
            }
        }
    }

    /// The policy, the body it plays on (built as its training built it) and a title.
    fn open(name: &str, source: &Source) -> Result<(Player, Locomotion, String)> {
        match source {
            Source::Run(run) => {
                let (config, policy) = metarl_lab::runs::train::load_policy(run)?;
                let trained = config.env_name()?.to_string();
                let kind = Kind::from_name(&trained).map_err(|_| {
                    Error::Usage(format!(
                        "{}: `env {name} rollout` plays runs of a MuJoCo body; this run trained \
                         `{trained}`",
                        run.display()
                    ))
                })?;
                check_body(name, &trained, run)?;
                // The registry validates the run's options and sets its task; the concrete env
                // is rebuilt from the same options because drawing needs the body's geometry.
                let boxed = config.make_env()?;
                let loco: LocomotionConfig = toml::Value::Table(config.env_options())
                    .try_into()
                    .map_err(|e: toml::de::Error| Error::Usage(format!("[env] options: {e}")))?;
                let mut env = Locomotion::new(kind, loco)?;
                env.set_task(&boxed.task())?;
                Ok((Player::Run(policy), env, trained))
            }
            Source::Cell { study, cell, task } => {
                let (config, t, mut policy, source) =
                    metarl_lab::studies::morphology::load_cell_policy(study, cell, *task)?;
                check_body(name, &config.env, study)?;
                // As the study's environments: its episode limit, the defaults otherwise.
                let loco = LocomotionConfig {
                    max_episode_steps: config.max_episode_steps,
                    ..LocomotionConfig::default()
                };
                let mut env = Locomotion::new(Kind::from_name(&config.env)?, loco)?;
                env.set_task(&t)?;
                policy.reset();
                let scales = match &t {
                    Task::LegScale { scales } => scales
                        .iter()
                        .map(|s| format!("{s:.3}"))
                        .collect::<Vec<_>>()
                        .join("/"),
                    other => format!("{other:?}"),
                };
                let which = if config.zero_shot() {
                    "held-out"
                } else {
                    "training"
                };
                let progress = if source.finished {
                    String::new()
                } else {
                    format!(" at {}k steps", source.env_steps / 1000)
                };
                let title = format!("{} {cell}{progress}, {which} legs x{scales}", config.env);
                Ok((Player::Cell(policy), env, title))
            }
        }
    }

    /// Refuses to draw one body with the other's command.
    fn check_body(name: &str, trained: &str, dir: &std::path::Path) -> Result<()> {
        if trained.starts_with(name) {
            return Ok(());
        }
        Err(Error::Usage(format!(
            "{}: this trained `{trained}`; use `metarl env {} rollout`",
            dir.display(),
            if trained.starts_with("ant") {
                "ant"
            } else {
                "half-cheetah"
            }
        )))
    }

    /// Which episode `rollout` plays and how it films it.
    struct Playback {
        /// Episode index (reset with `derive_seed(seed, [episode])`).
        episode: u64,
        /// Evaluation seed.
        seed: u64,
        /// Steps to play, at most (the episode limit caps it too).
        max_steps: usize,
        /// A frame every this many steps.
        every: usize,
    }

    /// Plays one episode of `source`'s policy on its body and writes it to the GIF `out`.
    fn rollout(
        name: &str,
        source: &Source,
        play: &Playback,
        out: &Path,
        format: Format,
    ) -> Result<()> {
        if play.every == 0 || play.max_steps == 0 {
            return Err(Error::invalid(
                "--every / --max-steps",
                format!("{} / {}", play.every, play.max_steps),
                "positive integers",
            ));
        }
        let (mut policy, mut env, trained) = open(name, source)?;
        let r = film_episode(name, &mut policy, &mut env, &trained, play, out)?;
        match format {
            Format::Json => print_json(&r),
            Format::Text => {
                println!(
                    "wrote {}: {} frames, {} steps, return {:.1}, moved {:+.2} m",
                    out.display(),
                    r.frames,
                    r.steps,
                    r.episode_return,
                    r.distance
                );
                Ok(())
            }
        }
    }

    /// The episode's steps, every `play.every`-th one (and the last) a frame of the GIF.
    fn film_episode(
        name: &str,
        policy: &mut Player,
        env: &mut Locomotion,
        trained: &str,
        play: &Playback,
        out: &Path,
    ) -> Result<Rolled> {
        let limit = env.max_episode_steps().unwrap_or(1000);
        let max_steps = play.max_steps.min(limit);
        let mut obs = vec![0.0f32; env.observation_space().flat_dim()];
        env.reset(Some(derive_seed(play.seed, &[play.episode])), &mut obs)?;
        let x0 = env.qpos()[0];
        let title = format!("{trained}, episode {} (seed {})", play.episode, play.seed);
        let mut film = Film::create(name, env, out, title)?;
        film.frame(env, "start", 10)?;
        let (mut frames, mut steps, mut ret) = (1usize, 0usize, 0.0f64);
        let delay = (play.every as f64 * env.dt() * 100.0).round().max(2.0) as u16;
        let mut next = obs.clone();
        while steps < max_steps {
            let act = policy.act(&obs, trained)?;
            let info = env.step(ActionRef::Continuous(&act), &mut next)?;
            policy.record(&act, info.reward, &obs);
            std::mem::swap(&mut obs, &mut next);
            steps += 1;
            ret += info.reward;
            let last = info.done() || steps == max_steps;
            if steps % play.every == 0 || last {
                let status = format!(
                    "t = {:.2} s   x = {:+.2} m   return {ret:.1}",
                    steps as f64 * env.dt(),
                    env.qpos()[0] - x0
                );
                // The last frame is held longer so the outcome can be read.
                film.frame(env, &status, if last { 150 } else { delay })?;
                frames += 1;
            }
            if info.done() {
                break;
            }
        }
        film.finish()?;
        Ok(Rolled {
            out: out.to_path_buf(),
            frames,
            steps,
            episode_return: ret,
            distance: env.qpos()[0] - x0,
        })
    }

    /// The GIF being written: a view fitted once to the body's starting pose (so every frame
    /// is drawn at the same scale), and the title every frame carries.
    struct Film {
        view: View,
        title: String,
        gif: GifWriter,
    }

    impl Film {
        /// Width and height of every frame, pixels.
        const SIZE: (usize, usize) = (640, 360);

        fn create(name: &str, env: &Locomotion, out: &Path, title: String) -> Result<Film> {
            let caps = env.capsules();
            let (w, h) = Film::SIZE;
            let view = View::fit(name, &caps, w, h);
            let gif = GifWriter::create(out, w, h)?;
            Ok(Film { view, title, gif })
        }

        /// Adds the body as it is now, following it along x, with a status line.
        fn frame(&mut self, env: &Locomotion, status: &str, delay: u16) -> Result<()> {
            let caps = env.capsules();
            let mut c = self.view.draw(&caps, Some(env.qpos()[0]));
            caption(&mut c, &self.title);
            c.text(12, 36, status, 1, canvas::INK);
            self.gif.frame(&c, delay)
        }

        /// Writes the end of the GIF.
        fn finish(self) -> Result<()> {
            self.gif.finish()
        }
    }

    fn no_gl_note() {
        // The offscreen renderer needs an OpenGL context (EGL/OSMesa) and mujoco-rs's
        // `renderer` feature, which this build leaves out to keep dependencies lean and because
        // headless machines like the reference VM have no GL: say so, then draw sticks.
        eprintln!(
            "note: MuJoCo's offscreen renderer is not available in this build (it needs an \
             OpenGL/EGL context); drawing a projected stick figure instead"
        );
    }
}
