//! Run folders: `runs/<study>/<stamp>/` holding the resolved config, metrics, TensorBoard
//! events, pictures and `summary.json`. Whole files are written atomically.

use metarl_core::{Error, Result};
use serde::Serialize;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

/// How a run is driven, for every kind of run and study: where its folder goes, how much it
/// prints, how many threads it uses. Nothing here changes a result (seeds belong to the
/// config), so none of it is written to `config.toml`.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Root of run folders (`runs/`); a new run goes to `<root>/<kind>/<stamp>/`.
    pub runs_root: PathBuf,
    /// The run folder itself, instead of a stamped one under `runs_root`.
    pub out: Option<PathBuf>,
    /// No progress bars or messages.
    pub quiet: bool,
    /// Worker threads of a study (results do not depend on it). A learner run
    /// (`metarl train`) keeps its environment threads in its config instead, where a resume
    /// may change them.
    pub threads: usize,
    /// Stop as if interrupted after this much progress (a run's iterations, a morphology
    /// cell's env steps); for tests of resuming.
    pub stop_after: Option<u64>,
    /// On resume, start a finished run whose checkpoint is gone over from step 0 (refused
    /// without it, so a finished run is never overwritten by accident).
    pub restart: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            runs_root: PathBuf::from("runs"),
            out: None,
            quiet: false,
            threads: 1,
            stop_after: None,
            restart: false,
        }
    }
}

impl RunOptions {
    /// Options for a run in `out` (or a stamped folder under `runs_root`) on `threads`
    /// workers.
    pub fn new(runs_root: PathBuf, out: Option<PathBuf>, threads: usize, quiet: bool) -> Self {
        RunOptions {
            runs_root,
            out,
            quiet,
            threads,
            stop_after: None,
            restart: false,
        }
    }
}

/// Subfolder of a study's run folder with its TensorBoard runs, one per method and seed
/// (`tb/<method>-seed<seed>`), so `tensorboard --logdir DIR/tb` overlays them.
pub const BOARD: &str = "tb";

/// The lock file inside every run folder a process writes ([`RunLock`]).
pub const LOCK: &str = ".lock";

/// A run's folder. One made by [`RunDir::create`] or [`RunDir::open_exclusive`] holds the
/// folder's [`RunLock`] for as long as it (or a clone) lives.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// The folder.
    pub path: PathBuf,
    lock: Option<Arc<RunLock>>,
}

/// An exclusive hold on a run folder: an operating-system lock on its [`LOCK`] file, so two
/// processes never write one run (two `train --out SAME`, a `--resume` of a run still going).
/// The kernel releases it when the process ends, however it ends, so `kill -9` never leaves a
/// stale lock behind; the file itself stays (deleting it would race with the next taker).
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Takes the lock of `dir` (which must exist), or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        let path = dir.join(LOCK);
        let mut file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {
                // The holder's pid, for the message another process gets.
                let pid = std::process::id().to_string();
                let written = file
                    .set_len(0)
                    .and_then(|_| file.rewind())
                    .and_then(|_| file.write_all(pid.as_bytes()));
                written.map_err(|e| Error::io(&path, e))?;
                Ok(RunLock { _file: file })
            }
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = match holder.trim() {
                    "" => String::new(),
                    pid => format!(" (pid {pid})"),
                };
                Err(Error::Usage(format!(
                    "{} is in use by another metarl process{holder}: wait for it to finish or \
                     stop it, or choose another folder",
                    dir.display()
                )))
            }
            Err(TryLockError::Error(e)) => Err(Error::io(&path, e)),
        }
    }
}

/// `YYYYMMDD-HHMMSS` in UTC for a Unix time.
pub fn utc_stamp(unix_secs: u64) -> String {
    let days = (unix_secs / 86_400) as i64;
    let rem = unix_secs % 86_400;
    // Civil-from-days (Howard Hinnant's algorithm), valid for every date after 1970.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

impl RunDir {
    /// Creates `root/<study>/<stamp>` (with a `-2`, `-3`... suffix if taken), or exactly
    /// `explicit` when given (which must not already hold a run), and takes its lock: a second
    /// process creating the same folder gets an error and touches nothing.
    pub fn create(root: &Path, study: &str, explicit: Option<&Path>) -> Result<RunDir> {
        let path = match explicit {
            Some(p) => {
                std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))?;
                p.to_path_buf()
            }
            None => {
                let secs = SystemTime::now()
                    .duration_since(UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                let parent = root.join(study);
                std::fs::create_dir_all(&parent).map_err(|e| Error::io(&parent, e))?;
                let base = parent.join(utc_stamp(secs));
                let mut candidate = base.clone();
                let mut n = 2;
                // `create_dir` fails on an existing folder, so two runs started in the same
                // second claim different folders.
                loop {
                    match std::fs::create_dir(&candidate) {
                        Ok(()) => break,
                        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                            candidate = PathBuf::from(format!("{}-{n}", base.display()));
                            n += 1;
                        }
                        Err(e) => return Err(Error::io(&candidate, e)),
                    }
                }
                candidate
            }
        };
        let lock = RunLock::acquire(&path)?;
        // Checked under the lock: a run that finished between our check and our lock would
        // otherwise be overwritten.
        if path.join("config.toml").exists() {
            return Err(Error::Usage(format!(
                "{} already holds a run (config.toml exists); choose another --out or remove it",
                path.display()
            )));
        }
        Ok(RunDir {
            path,
            lock: Some(Arc::new(lock)),
        })
    }

    /// Opens an existing run folder to read it (status, evaluation, figures); takes no lock,
    /// so it works while the run is going.
    pub fn open(path: &Path) -> Result<RunDir> {
        if !path.join("config.toml").is_file() {
            return Err(Error::Usage(format!(
                "{} is not a run folder (no config.toml)",
                path.display()
            )));
        }
        Ok(RunDir {
            path: path.to_path_buf(),
            lock: None,
        })
    }

    /// Opens an existing run folder to write to it (a resume) and takes its lock.
    pub fn open_exclusive(path: &Path) -> Result<RunDir> {
        let mut run = RunDir::open(path)?;
        run.lock = Some(Arc::new(RunLock::acquire(path)?));
        Ok(run)
    }

    /// Whether this handle holds the folder's lock.
    pub fn is_exclusive(&self) -> bool {
        self.lock.is_some()
    }

    /// A path inside the run folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Writes the resolved config as `config.toml`.
    pub fn write_config<T: Serialize>(&self, config: &T) -> Result<()> {
        let text = crate::config::to_toml_string(config)?;
        metarl_core::io::write_atomic_str(&self.file("config.toml"), &text)
    }

    /// Writes `summary.json` (pretty-printed).
    pub fn write_summary<T: Serialize>(&self, summary: &T) -> Result<()> {
        write_json(&self.file("summary.json"), summary)
    }
}

/// Writes pretty JSON atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| Error::Other(format!("JSON: {e}")))?;
    metarl_core::io::write_atomic_str(path, &(text + "\n"))
}

/// The warning to print when resuming from `ck`, if a build whose kernels compute other bits
/// wrote it (another instruction set or metarl version; see `metarl_nn::kernels`): the run
/// continues correctly, but not bit for bit as an uninterrupted one would have.
pub fn other_kernels_warning(ck: &metarl_nn::Checkpoint) -> Option<String> {
    let (theirs, ours) = ck.written_by_other_kernels()?;
    Some(format!(
        "warning: {} was written by a build whose kernels compute other bits (kernel \
         fingerprint {theirs:016x}, this build's {ours:016x}: another instruction set or metarl \
         version); the resumed run continues correctly but will not match an uninterrupted \
         run bit for bit",
        ck.source().display()
    ))
}

/// Prints [`other_kernels_warning`] to stderr, if any (a resume is about to continue `ck`).
pub fn warn_if_other_kernels(ck: &metarl_nn::Checkpoint) {
    if let Some(w) = other_kernels_warning(ck) {
        eprintln!("{w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_this_build_resumes_without_a_kernel_warning() {
        let mut ck = metarl_nn::Checkpoint::new();
        ck.insert_vector("x", &[1.0, 2.0]).unwrap();
        let bytes = ck.to_bytes().unwrap();
        let back = metarl_nn::Checkpoint::from_bytes(&bytes, Path::new("c")).unwrap();
        assert_eq!(other_kernels_warning(&back), None);
    }

    #[test]
    fn stamps_are_utc_calendar_times() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        // 2026-12-12 21:45:18 UTC
        assert_eq!(utc_stamp(1_797_111_918), "20261212-214518");
        assert_eq!(utc_stamp(951_782_400), "20000229-000000");
    }

    #[test]
    fn run_folders_do_not_collide() {
        let root = std::env::temp_dir().join(format!("metarl-run-{}", std::process::id()));
        let a = RunDir::create(&root, "s", None).unwrap();
        let b = RunDir::create(&root, "s", None).unwrap();
        assert_ne!(a.path, b.path);
        a.write_config(&serde_json::json!({"x": 1})).unwrap();
        assert!(RunDir::create(&root, "s", Some(&a.path)).is_err());
        assert!(RunDir::open(&a.path).is_ok());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_run_folder_has_one_writer_at_a_time() {
        let root = std::env::temp_dir().join(format!("metarl-lock-{}", std::process::id()));
        let out = root.join("one");
        let a = RunDir::create(&root, "s", Some(&out)).unwrap();
        assert!(a.is_exclusive());
        // A second writer, even in this process (the lock belongs to the open file).
        let e = RunDir::create(&root, "s", Some(&out)).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("in use by another metarl process")
                && msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        assert_eq!(e.exit_code(), 2);
        a.write_config(&serde_json::json!({"x": 1})).unwrap();
        assert!(RunDir::open_exclusive(&out).is_err());
        // Readers need no lock.
        assert!(!RunDir::open(&out).unwrap().is_exclusive());
        drop(a);
        let resumed = RunDir::open_exclusive(&out).unwrap();
        assert!(resumed.is_exclusive());
        drop(resumed);
        // Once the writer is gone a new run still may not overwrite the finished one.
        let e = RunDir::create(&root, "s", Some(&out)).unwrap_err();
        assert!(e.to_string().contains("already holds a run"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
