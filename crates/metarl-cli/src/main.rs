//! `metarl`: the command-line front of the metarl laboratory.

mod bench;
mod choices;
#[cfg(feature = "demo")]
mod demo;
mod env_cmd;
#[cfg(feature = "mujoco")]
mod env_metaworld;
mod gridworld;
mod meta_train;
mod morphology;
mod plot;
mod study;
mod train;

use clap::{CommandFactory, Parser, Subcommand};
use metarl_core::Error;
use std::process::ExitCode;

/// A meta-reinforcement-learning laboratory: gridworlds you can watch, fast neural RL, the
/// Panda reach arm and the studies of the seed documents.
#[derive(Parser, Debug)]
#[command(name = "metarl", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Gridworld lab: solve exactly, learn with Q-learning/SARSA, draw, compare exploration.
    #[command(subcommand)]
    Gridworld(Box<gridworld::GridCmd>),
    /// Inspect and draw environments: `metarl env reach fk|info|render`, `env half-cheetah`.
    Env(env_cmd::EnvArgs),
    /// Train a learner (ppo, dqn, td3) into a run folder, or resume one.
    ///
    /// `metarl train td3 --env pendulum`, `metarl train --resume DIR`.
    Train(train::TrainArgs),
    /// Evaluate a run's checkpointed policy: `metarl eval --run DIR --episodes N`.
    Eval(train::EvalArgs),
    /// Interactive Q-learning in the browser: `metarl demo [--port P] [--host 127.0.0.1]`.
    #[cfg(feature = "demo")]
    Demo(demo::DemoArgs),
    /// Benchmarks: env steps/s, network updates/s, meta-training wall time.
    ///
    /// `bench env` (env steps/s), `bench nn` (network updates/s), `bench meta` (meta-training
    /// wall time), `bench mql` (MQL training steps/s).
    #[command(subcommand)]
    Bench(bench::BenchCmd),
    /// Meta-train Reptile, multi-headed Reptile or MAML on the reach train targets.
    ///
    /// Inner loops run on local threads or a Ray cluster: `metarl meta-train --executor ray`.
    MetaTrain(meta_train::MetaTrainArgs),
    /// Studies of the seed documents, each into a run folder: reach-ppo, grasp-reach, ...
    ///
    /// `metarl study reach-ppo`, `metarl study grasp-reach`, `metarl study morphology`.
    #[command(subcommand)]
    Study(study::StudyCmd),
    /// Prints a shell completion script (subcommands, flags and their values).
    ///
    /// bash: `metarl completions bash > ~/.local/share/bash-completion/completions/metarl`;
    /// zsh: `metarl completions zsh > ~/.zfunc/_metarl`; fish: `metarl completions fish >
    /// ~/.config/fish/completions/metarl.fish`.
    Completions {
        /// The shell to complete in.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Redraw a run's or study's figure from its CSV files: `metarl plot DIR`.
    Plot(plot::PlotArgs),
}

/// How results are printed.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Format {
    /// For people.
    #[default]
    Text,
    /// For scripts (stable field names).
    Json,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    #[cfg(feature = "demo")]
    let serving = matches!(cli.command, Command::Demo(_));
    #[cfg(not(feature = "demo"))]
    let serving = false;
    if !serving {
        die_quietly_on_closed_stdout();
    }
    let result = match cli.command {
        Command::Gridworld(cmd) => gridworld::run(*cmd),
        Command::Env(args) => env_cmd::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => train::eval(args),
        #[cfg(feature = "demo")]
        Command::Demo(args) => demo::run(args),
        Command::Bench(cmd) => bench::run(cmd),
        Command::Study(cmd) => study::run(cmd),
        Command::MetaTrain(args) => meta_train::run(args),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "metarl", &mut std::io::stdout());
            Ok(())
        }
        Command::Plot(args) => plot::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

/// `metarl bench ... --format json | head` closes stdout early; Rust ignores SIGPIPE, so the
/// next `println!` would panic with a backtrace. Restoring the default action ends the
/// program silently instead, as `cat` or `grep` do. Not for `demo`: a browser hanging up
/// mid-response must not kill the server.
fn die_quietly_on_closed_stdout() {
    #[cfg(unix)]
    // SAFETY: `signal` with SIG_DFL installs no handler code; it runs before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// `--threads`, defaulting to one per core.
pub fn threads(t: Option<usize>) -> Result<usize, Error> {
    match t {
        Some(0) => Err(Error::invalid("--threads", 0, "at least 1")),
        Some(t) => Ok(t),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// Prints a value as pretty JSON.
pub fn print_json<T: serde::Serialize>(value: &T) -> Result<(), Error> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| Error::Other(format!("JSON: {e}")))?;
    println!("{text}");
    Ok(())
}
