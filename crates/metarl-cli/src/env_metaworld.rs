//! `metarl env metaworld info|render|rollout` (feature `mujoco`): Meta-World's tasks and
//! spaces, a picture or GIF of an episode under fixed actions, and a GIF of a trained
//! policy (`metarl train ppo --env metaworld --set env.task=push`).

use crate::{Format, print_json};
use clap::{Args, Subcommand, ValueEnum};
use metarl_core::vec_env::ActionBatch;
use metarl_core::{ActionRef, Env, Error, Result, Task, derive_seed, rng_from};
use metarl_draw::canvas::GifWriter;
use metarl_draw::sawyer::sawyer;
use metarl_envs::metaworld::{self, MetaWorld, tasks};
use metarl_envs::registry;
use std::path::{Path, PathBuf};

#[derive(Subcommand, Debug)]
pub enum MetaWorldCmd {
    /// The tasks (env.task), their parameter ranges, the observation layout and the action.
    Info {
        /// An `[env]` option of `metaworld`: --set env.task=reach (repeatable).
        #[arg(long = "set", value_name = "env.KEY=VALUE")]
        set: Vec<String>,
        /// Output format.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Draws an episode under fixed actions: a PNG of its last frame or a GIF of it.
    Render(RenderArgs),
    /// Plays one episode of a run's deterministic policy and writes it as a GIF.
    Rollout(RolloutArgs),
}

/// The actions `render` plays.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Actions {
    /// All zeros: the hand stays where the reset put it.
    Zero,
    /// Uniform in [-1, 1] from `--seed`.
    Random,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// An `[env]` option of `metaworld`: --set env.task=push (repeatable).
    #[arg(long = "set", value_name = "env.KEY=VALUE")]
    set: Vec<String>,
    /// Steps to play (a PNG shows the state after them; at most the episode limit).
    #[arg(long, default_value_t = 0)]
    steps: usize,
    /// The actions played.
    #[arg(long, value_enum, default_value = "random")]
    actions: Actions,
    /// Seed of the random actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// In a GIF, a frame every this many steps (Meta-World steps 80 times a second).
    #[arg(long, default_value_t = 4)]
    every: usize,
    /// The file to write: `.png` (one frame) or `.gif` (the episode).
    #[arg(long, value_name = "PNG|GIF")]
    output: PathBuf,
    /// Output format of the summary line.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

#[derive(Args, Debug)]
pub struct RolloutArgs {
    /// Run folder of `metarl train ppo|td3 --env metaworld` (with a checkpoint).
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
    /// A frame every this many steps.
    #[arg(long, default_value_t = 4)]
    every: usize,
    /// The GIF file to write.
    #[arg(long, value_name = "GIF")]
    output: PathBuf,
    /// Output format of the summary line.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

pub fn run(cmd: MetaWorldCmd) -> Result<()> {
    match cmd {
        MetaWorldCmd::Info { set, format } => info(&set, format),
        MetaWorldCmd::Render(a) => render(&a),
        MetaWorldCmd::Rollout(a) => rollout(&a),
    }
}

/// `--set env.KEY=VALUE` expressions as `[env]` options; other keys are refused.
fn options(sets: &[String]) -> Result<toml::Table> {
    let mut layer = metarl_records::config::Layer::new("--set");
    for s in sets {
        if !s.trim_start().starts_with("env.") {
            return Err(Error::invalid(
                "--set",
                s,
                "env.KEY=VALUE with a `metaworld` option: env.task, env.variation, \
                 env.benchmark_seed, env.rand_vec, env.goal_observable, env.max_episode_steps",
            ));
        }
        layer.set_expr(s)?;
    }
    Ok(match layer.table.remove("env") {
        Some(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    })
}

/// The registry's `metaworld` with `options`, as its concrete type (for the picture).
fn concrete(env: Box<dyn Env>) -> Result<Box<MetaWorld>> {
    let any: Box<dyn std::any::Any> = env;
    any.downcast::<MetaWorld>()
        .map_err(|_| Error::Other("the registry's `metaworld` is not a MetaWorld".into()))
}

/// `info`'s report.
#[derive(serde::Serialize)]
struct Info {
    assets: String,
    tasks: Vec<TaskInfo>,
    task: String,
    rand_vec: Vec<f64>,
    goal: [f64; 3],
    observation: Vec<(String, &'static str)>,
    action: Vec<(String, &'static str)>,
    max_episode_steps: usize,
    frame_skip: usize,
    timestep: f64,
    render_fps: u32,
}

/// One task of `info`.
#[derive(serde::Serialize)]
struct TaskInfo {
    name: &'static str,
    scene: &'static str,
    rand_low: Vec<f64>,
    rand_high: Vec<f64>,
    goal_low: [f64; 3],
    goal_high: [f64; 3],
}

/// The 39 observation values (Meta-World v3's `_get_obs`).
const OBSERVATION: [(&str, &str); 7] = [
    ("0..3", "hand position (m)"),
    ("3", "gripper opening (0 closed to 1 open)"),
    ("4..7", "first object's position"),
    ("7..11", "first object's quaternion (x, y, z, w)"),
    (
        "11..18",
        "second object's position and quaternion (zeros with one object)",
    ),
    ("18..36", "the previous step's 18 values"),
    (
        "36..39",
        "goal position (zeros unless env.goal_observable = true)",
    ),
];

const ACTION: [(&str, &str); 2] = [
    (
        "0..3",
        "hand motion in x, y, z, times 1 cm per step (clipped to [-1, 1])",
    ),
    ("3", "gripper effort: -1 opens, +1 closes"),
];

fn info(sets: &[String], format: Format) -> Result<()> {
    let opts = options(sets)?;
    let mut env = concrete(registry::make("metaworld", &opts)?)?;
    // The goal is placed by the reset.
    env.reset_owned(None)?;
    let Task::MetaWorld { task, rand_vec } = env.task() else {
        return Err(Error::Other("metaworld without a Meta-World task".into()));
    };
    let mut list = Vec::new();
    for name in tasks::NAMES {
        let s = tasks::spec(name)?;
        list.push(TaskInfo {
            name: s.name,
            scene: s.scene,
            rand_low: s.rand.0.to_vec(),
            rand_high: s.rand.1.to_vec(),
            goal_low: s.goal.0,
            goal_high: s.goal.1,
        });
    }
    let i = Info {
        assets: {
            let dir = metaworld::assets::folder()?;
            std::fs::canonicalize(dir)
                .unwrap_or_else(|_| dir.to_path_buf())
                .display()
                .to_string()
        },
        tasks: list,
        task,
        rand_vec,
        goal: env.goal(),
        observation: OBSERVATION
            .iter()
            .map(|&(r, w)| (r.to_string(), w))
            .collect(),
        action: ACTION.iter().map(|&(r, w)| (r.to_string(), w)).collect(),
        max_episode_steps: env
            .max_episode_steps()
            .unwrap_or(metaworld::MAX_PATH_LENGTH),
        frame_skip: metaworld::sawyer::FRAME_SKIP,
        timestep: env.sim().model().opt().timestep,
        render_fps: registry::entry("metaworld")?.render_fps,
    };
    match format {
        Format::Json => print_json(&i),
        Format::Text => {
            print_info(&i);
            Ok(())
        }
    }
}

fn print_info(i: &Info) {
    println!(
        "metaworld: Meta-World {}'s Sawyer tasks on MuJoCo",
        metaworld::assets::VERSION
    );
    println!("  scenes from {}", i.assets);
    println!("tasks (env.task; rand_vec: the task's parameters, low .. high):");
    for t in &i.tasks {
        println!(
            "  {:<14} {:<24} rand_vec {:?} .. {:?}",
            t.name, t.scene, t.rand_low, t.rand_high
        );
    }
    println!(
        "this env: {} with rand_vec {:?}, goal {:?}",
        i.task, i.rand_vec, i.goal
    );
    println!("observation: {} floats", metaworld::OBS_DIM);
    for (r, w) in &i.observation {
        println!("  [{r:<6}] {w}");
    }
    println!("action: 4 floats in [-1, 1]");
    for (r, w) in &i.action {
        println!("  [{r:<6}] {w}");
    }
    println!(
        "episode: {} steps (env.max_episode_steps), each {} MuJoCo steps of {} s ({} per second)",
        i.max_episode_steps, i.frame_skip, i.timestep, i.render_fps
    );
    println!(
        "options: env.task, env.variation (0..49 of ML1's training variations), \
         env.benchmark_seed, env.rand_vec, env.goal_observable, env.max_episode_steps"
    );
}

/// What was drawn.
#[derive(serde::Serialize)]
struct Filmed {
    output: PathBuf,
    task: String,
    frames: usize,
    steps: usize,
    episode_return: f64,
    /// The first step at which the task succeeded, if it did.
    first_success: Option<usize>,
}

/// Whether `path` names a GIF (else a PNG); other extensions are refused.
fn is_gif(path: &Path) -> Result<bool> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("gif") => Ok(true),
        Some(e) if e.eq_ignore_ascii_case("png") => Ok(false),
        _ => Err(Error::invalid(
            "--output",
            path.display(),
            "a file name ending in .png or .gif",
        )),
    }
}

fn render(a: &RenderArgs) -> Result<()> {
    let gif = is_gif(&a.output)?;
    let mut env = concrete(registry::make("metaworld", &options(&a.set)?)?)?;
    let mut rng = rng_from(a.seed);
    let kind = a.actions;
    let mut act = move |_: &[f32]| -> Result<Vec<f32>> {
        Ok(match kind {
            Actions::Zero => vec![0.0; 4],
            Actions::Random => (0..4)
                .map(|_| (2.0 * metarl_core::rng::unit_f64(&mut rng) - 1.0) as f32)
                .collect(),
        })
    };
    let play = Playback {
        reset_seed: None,
        steps: a.steps,
        every: if gif { a.every } else { usize::MAX },
    };
    let title = format!("metaworld: {}", env.spec().name);
    let r = film(&mut env, &mut act, &play, &a.output, gif, &title)?;
    report(&r, a.format)
}

fn rollout(a: &RolloutArgs) -> Result<()> {
    is_gif(&a.output)?
        .then_some(())
        .ok_or_else(|| Error::invalid("--output", a.output.display(), "a .gif file"))?;
    let (config, mut policy) = metarl_lab::runs::train::load_policy(&a.run)?;
    if config.env_name()? != "metaworld" {
        return Err(Error::Usage(format!(
            "{}: `env metaworld rollout` plays runs of `metaworld`; this run trained `{}`",
            a.run.display(),
            config.env_name()?
        )));
    }
    // The run's own options and task, as its training built the env.
    let mut env = concrete(config.make_env()?)?;
    let limit = env
        .max_episode_steps()
        .unwrap_or(metaworld::MAX_PATH_LENGTH);
    let mut act = |obs: &[f32]| -> Result<Vec<f32>> {
        match policy.act(obs)? {
            ActionBatch::Continuous(v) => Ok(v),
            ActionBatch::Discrete(_) => {
                Err(Error::Other("metaworld takes continuous actions".into()))
            }
        }
    };
    let play = Playback {
        reset_seed: Some(derive_seed(a.seed, &[a.episode])),
        steps: a.max_steps.unwrap_or(limit),
        every: a.every,
    };
    let title = format!(
        "metaworld: {}, {} episode {} (seed {})",
        env.spec().name,
        config.algo.name(),
        a.episode,
        a.seed
    );
    let r = film(&mut env, &mut act, &play, &a.output, true, &title)?;
    report(&r, a.format)
}

/// Which episode is filmed and how.
struct Playback {
    /// The reset's seed.
    reset_seed: Option<u64>,
    /// Steps to play (the episode limit caps them).
    steps: usize,
    /// A GIF frame every this many steps.
    every: usize,
}

/// Plays `play.steps` steps of `act` from a reset and writes a GIF of every `play.every`-th
/// (and the first and last), or with `gif` false a PNG of the last.
fn film(
    env: &mut MetaWorld,
    act: &mut dyn FnMut(&[f32]) -> Result<Vec<f32>>,
    play: &Playback,
    out: &Path,
    gif: bool,
    title: &str,
) -> Result<Filmed> {
    if play.every == 0 {
        return Err(Error::invalid("--every", 0, "a positive integer"));
    }
    let steps = play
        .steps
        .min(env.max_episode_steps().unwrap_or(usize::MAX));
    let mut obs = env.reset_owned(play.reset_seed)?;
    let mut writer = if gif {
        let (w, h) = metarl_draw::sawyer::SAWYER_SIZE;
        let mut g = GifWriter::create(out, w, h)?;
        g.frame(&sawyer(env, title, "")?, 50)?;
        Some(g)
    } else {
        None
    };
    let delay = ((play.every as f64 * 1.25).round() as u16).clamp(2, 100);
    let mut r = Filmed {
        output: out.to_path_buf(),
        task: env.spec().name.to_string(),
        frames: usize::from(gif),
        steps: 0,
        episode_return: 0.0,
        first_success: None,
    };
    while r.steps < steps {
        let a = act(&obs)?;
        let info = env.step(ActionRef::Continuous(&a), &mut obs)?;
        r.steps += 1;
        r.episode_return += info.reward;
        if info.success && r.first_success.is_none() {
            r.first_success = Some(r.steps);
        }
        let last = info.done() || r.steps == steps;
        if let Some(g) = writer
            .as_mut()
            .filter(|_| r.steps.is_multiple_of(play.every) || last)
        {
            let status = format!("return {:.1}", r.episode_return);
            // The last frame is held longer so the outcome can be read.
            g.frame(
                &sawyer(env, title, &status)?,
                if last { 200 } else { delay },
            )?;
            r.frames += 1;
        }
        if info.done() {
            break;
        }
    }
    match writer {
        Some(g) => g.finish()?,
        None => {
            let status = format!("return {:.1}", r.episode_return);
            sawyer(env, title, &status)?.save_png(out)?;
            r.frames = 1;
        }
    }
    Ok(r)
}

fn report(r: &Filmed, format: Format) -> Result<()> {
    match format {
        Format::Json => print_json(r),
        Format::Text => {
            let success = r.first_success.map_or_else(
                || "no success".to_string(),
                |s| format!("success at step {s}"),
            );
            println!(
                "wrote {}: {} {} frames, {} steps, return {:.3}, {success}",
                r.output.display(),
                r.task,
                r.frames,
                r.steps,
                r.episode_return
            );
            Ok(())
        }
    }
}
