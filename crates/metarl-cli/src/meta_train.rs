//! `metarl meta-train`: Reptile, multi-headed Reptile or first-order MAML on the reach
//! training targets (metarl_lab::runs::meta_train). `--executor local` (the default) runs the inner
//! loops on threads here; `--executor ray` hands the whole run to the Python driver
//! (`python -m metarl.meta`, from the `metarl` package) with the same arguments, because the
//! Ray client is Python. The interpreter is the first with the `metarl` package of
//! `$METARL_PYTHON`, the active `$VIRTUAL_ENV`, the workspace's `.venv` the binary was built
//! beside, `./.venv` and `python3` ([`candidates`]). `--resume RUN_DIR` continues a run from its
//! `checkpoint.safetensors` (metarl_lab::runs::meta_train::resume) on either executor.

use crate::choices::{Executor, MetaMethod, MetaPreset, name, value};
use crate::{Format, print_json};
use clap::Args;
use metarl_core::{Error, Result};
use metarl_lab::runs::meta_train as lab;
use metarl_records::config::Layer;
use metarl_records::run::RunOptions;
use std::path::{Path, PathBuf};

/// Arguments of `metarl meta-train`.
#[derive(Args, Debug)]
pub struct MetaTrainArgs {
    /// Config file (TOML) with the keys of metarl_lab::runs::meta_train::MetaTrainConfig.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Budget to start from (default quick).
    #[arg(long, value_enum)]
    preset: Option<MetaPreset>,
    /// Override any config key: --set inner_iterations=5 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Meta-learner (default mh-reptile).
    #[arg(long, value_enum)]
    method: Option<MetaMethod>,
    /// Run seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Meta-iterations.
    #[arg(long)]
    iterations: Option<u64>,
    /// Who runs the inner loops (default local).
    #[arg(long, value_enum)]
    executor: Option<Executor>,
    /// Ray cluster address (HOST:PORT or auto) for --executor ray; default: a local cluster.
    #[arg(long)]
    ray_address: Option<String>,
    /// Local worker threads (default: one per core; results do not depend on it).
    #[arg(long)]
    threads: Option<u64>,
    /// Run folder to create (default: runs/meta-train-<method>/<stamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Root folder of run folders.
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Continue the run in this folder from its last checkpoint (only --threads, --executor,
    /// --ray-address, --quiet and --format may be given with it).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
    /// No progress lines.
    #[arg(long, short)]
    quiet: bool,
    /// With --executor ray: do not forward the Ray workers' output (it is shown by default,
    /// so a failing job's messages are seen where the run was started).
    #[arg(long)]
    quiet_workers: bool,
    /// Output format of the summary.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
}

fn layers(a: &MetaTrainArgs) -> Result<Vec<Layer>> {
    let mut out = Vec::new();
    if let Some(path) = &a.config {
        out.push(Layer::from_file(path)?);
    }
    let mut sets = Layer::new("--set");
    for s in &a.set {
        sets.set_expr(s)?;
    }
    out.push(sets);
    let mut flags = Layer::new("flags");
    let int = |v: u64, flag: &str| {
        i64::try_from(v)
            .map(toml::Value::Integer)
            .map_err(|_| Error::invalid(flag, v, format!("at most {}", i64::MAX)))
    };
    if let Some(v) = &a.preset {
        flags.set("preset", value(v))?;
    }
    if let Some(v) = &a.method {
        flags.set("method", value(v))?;
    }
    if let Some(v) = a.seed {
        flags.set("seed", int(v, "--seed")?)?;
    }
    if let Some(v) = a.iterations {
        flags.set("iterations", int(v, "--iterations")?)?;
    }
    if let Some(v) = &a.executor {
        flags.set("executor", value(v))?;
    }
    if let Some(v) = &a.ray_address {
        flags.set("ray_address", v.clone().into())?;
    }
    if let Some(v) = a.threads {
        flags.set("threads", int(v, "--threads")?)?;
    }
    out.push(flags);
    Ok(out)
}

/// An interpreter `--executor ray` may hand over to, and where it came from.
struct Candidate {
    python: PathBuf,
    from: String,
}

/// The interpreter of a virtual environment folder.
fn venv_python(venv: &Path) -> PathBuf {
    if cfg!(windows) {
        venv.join("Scripts").join("python.exe")
    } else {
        venv.join("bin").join("python")
    }
}

/// Where to look for a Python with the `metarl` package, in order: `$METARL_PYTHON` (the
/// user's word, used alone), the active `$VIRTUAL_ENV`, the workspace's `.venv` beside the
/// sources this binary was built from (`scripts/setup.sh` makes it), a `.venv` in the current
/// folder, then `python3` on the PATH. The build-time folder is what makes the command work
/// from any folder; a binary moved to another machine simply finds it missing.
fn candidates() -> Vec<Candidate> {
    if let Some(p) = std::env::var_os("METARL_PYTHON") {
        return vec![Candidate {
            python: PathBuf::from(p),
            from: "$METARL_PYTHON".into(),
        }];
    }
    let mut out = Vec::new();
    if let Some(v) = std::env::var_os("VIRTUAL_ENV") {
        out.push(Candidate {
            python: venv_python(Path::new(&v)),
            from: "the active $VIRTUAL_ENV".into(),
        });
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    out.push(Candidate {
        python: venv_python(&workspace.join(".venv")),
        from: "the venv of the workspace this binary was built in".into(),
    });
    out.push(Candidate {
        python: venv_python(Path::new(".venv")),
        from: "the current folder's .venv".into(),
    });
    out.push(Candidate {
        python: PathBuf::from("python3"),
        from: "the PATH".into(),
    });
    out
}

/// The first candidate that starts and has the `metarl` package (checked with `find_spec`,
/// which imports nothing), or an error listing what was tried and why each failed.
fn python() -> Result<PathBuf> {
    let probe =
        "import importlib.util, sys; sys.exit(0 if importlib.util.find_spec('metarl') else 3)";
    let mut tried = Vec::new();
    for c in candidates() {
        let shown = c.python.display().to_string();
        let why = match std::process::Command::new(&c.python)
            .args(["-c", probe])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
        {
            Ok(s) if s.success() => return Ok(c.python),
            Ok(s) if s.code() == Some(3) => "has no `metarl` package".to_string(),
            Ok(s) => format!("failed ({s})"),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => "not found".to_string(),
            Err(e) => format!("could not be started ({e})"),
        };
        tried.push(format!("{shown} ({}): {why}", c.from));
    }
    Err(Error::Usage(format!(
        "--executor ray runs through the Python package `metarl` (python -m metarl.meta), but \
         no interpreter with it was found; tried {}. Run scripts/setup.sh, or set \
         METARL_PYTHON to a Python that has metarl installed",
        tried.join("; ")
    )))
}

/// Hands the run to `python -m metarl.meta` with the same arguments; its exit code is ours.
fn hand_over(a: &MetaTrainArgs) -> Result<()> {
    let py = python()?;
    let mut cmd = std::process::Command::new(&py);
    cmd.args(["-m", "metarl.meta"]);
    if let Some(c) = &a.config {
        cmd.arg("--config").arg(c);
    }
    for (flag, v) in [
        ("--preset", a.preset.as_ref().map(name)),
        ("--method", a.method.as_ref().map(name)),
        ("--seed", a.seed.map(|v| v.to_string())),
        ("--iterations", a.iterations.map(|v| v.to_string())),
        ("--ray-address", a.ray_address.clone()),
        ("--threads", a.threads.map(|v| v.to_string())),
    ] {
        if let Some(v) = v {
            cmd.arg(flag).arg(v);
        }
    }
    for s in &a.set {
        cmd.arg("--set").arg(s);
    }
    cmd.args(["--executor", "ray", "--runs"]).arg(&a.runs);
    if let Some(r) = &a.resume {
        cmd.arg("--resume").arg(r);
    }
    if let Some(o) = &a.out {
        cmd.arg("--out").arg(o);
    }
    if a.quiet {
        cmd.arg("--quiet");
    }
    if a.quiet_workers {
        cmd.arg("--quiet-workers");
    }
    if a.format == Format::Json {
        cmd.args(["--format", "json"]);
    }
    let status = cmd.status().map_err(|e| {
        Error::Usage(format!(
            "--executor ray runs through the Python package (python -m metarl.meta), but `{}` \
             could not be started: {e}; run scripts/setup.sh, or set METARL_PYTHON",
            py.display()
        ))
    })?;
    match status.code() {
        Some(0) => Ok(()),
        Some(2) => Err(Error::Usage(
            "the Python driver rejected the run (see above)".into(),
        )),
        code => Err(Error::Other(format!(
            "the Python driver failed (exit status {})",
            code.map_or_else(|| "killed by a signal".to_string(), |c| c.to_string())
        ))),
    }
}

/// Runs `metarl meta-train`.
pub fn run(a: MetaTrainArgs) -> Result<()> {
    let opts = RunOptions::new(a.runs.clone(), a.out.clone(), 1, a.quiet);
    let summary = match &a.resume {
        Some(dir) => {
            let conflicting = a.config.is_some()
                || a.preset.is_some()
                || !a.set.is_empty()
                || a.method.is_some()
                || a.seed.is_some()
                || a.iterations.is_some()
                || a.out.is_some();
            if conflicting {
                return Err(Error::Usage(
                    "--resume continues a run with its saved config; only --threads, \
                     --executor, --ray-address, --quiet and --format may be given with it"
                        .into(),
                ));
            }
            let threads = a
                .threads
                .map(|t| {
                    usize::try_from(t).map_err(|_| Error::invalid("--threads", t, "a thread count"))
                })
                .transpose()?;
            // Checked here first, so a bad folder fails with exit code 2 on any executor.
            let config = lab::resume_config(
                dir,
                threads,
                a.executor.as_ref().map(name).as_deref(),
                a.ray_address.as_deref(),
            )?;
            if config.executor == "ray" {
                return hand_over(&a);
            }
            lab::resume(dir, &config, &config.local_executor()?, &opts)?
        }
        None => {
            let layers = layers(&a)?;
            let base = lab::preset_of(&layers)?;
            // Resolved first in any case, so a bad config fails here with exit code 2.
            let config = lab::resolve_config(&base, &layers)?;
            if config.executor == "ray" {
                return hand_over(&a);
            }
            lab::run(&config, &config.local_executor()?, &opts)?
        }
    };
    match a.format {
        Format::Json => print_json(&summary),
        Format::Text => {
            println!("run folder:       {}", summary.run_dir.display());
            println!(
                "{} on {} (seed {}): {} iterations, {} inner loops, {} env steps, {:.1} s ({:.2} s per iteration)",
                summary.method,
                summary.executor,
                summary.seed,
                summary.iterations,
                summary.jobs,
                summary.env_steps,
                summary.wall_seconds,
                summary.seconds_per_iteration
            );
            println!(
                "theta:            fingerprint {}",
                summary.theta_fingerprint
            );
            Ok(())
        }
    }
}
