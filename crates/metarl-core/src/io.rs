//! File writing that never leaves a half-written file, or a stray temporary, behind.
//!
//! Every file metarl writes (configs, summaries, checkpoints, CSVs, pictures) goes through
//! [`AtomicFile`]: the bytes go to a temporary with a unique name in the target's own folder
//! (so the final rename stays on one file system), are flushed to disk, and the temporary is
//! renamed over the target, after which the folder itself is synced so the rename survives a
//! power cut. A crash at any point leaves the old file or the new one, never a mixture; a
//! failed or abandoned write deletes its temporary; two writers of one path never share a
//! temporary (the later rename wins, whole).

use crate::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A file being written in place of `path`; nothing is visible at `path` until
/// [`AtomicFile::commit`]. Dropping it uncommitted deletes the temporary.
#[derive(Debug)]
pub struct AtomicFile {
    tmp: tempfile::NamedTempFile,
    path: PathBuf,
}

impl AtomicFile {
    /// Starts writing a replacement for `path`, creating its folder if needed.
    pub fn create(path: &Path) -> Result<Self> {
        let dir = parent_dir(path);
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let name = path
            .file_name()
            .ok_or_else(|| Error::Usage(format!("not a file path: {}", path.display())))?;
        let mut builder = tempfile::Builder::new();
        let prefix = format!(".{}.", name.to_string_lossy());
        builder.prefix(&prefix).suffix(".tmp");
        // A plain `File::create` would give 0o666 less the umask; tempfile's default is 0o600,
        // which would make run folders unreadable to collaborators.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(std::fs::Permissions::from_mode(0o666));
        }
        let tmp = builder.tempfile_in(dir).map_err(|e| Error::io(dir, e))?;
        Ok(AtomicFile {
            tmp,
            path: path.to_path_buf(),
        })
    }

    /// The path the file will have once committed.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes the data to disk, renames it over the target and syncs the folder.
    pub fn commit(mut self) -> Result<()> {
        let tmp_path = self.tmp.path().to_path_buf();
        self.tmp.flush().map_err(|e| Error::io(&tmp_path, e))?;
        self.tmp
            .as_file()
            .sync_all()
            .map_err(|e| Error::io(&tmp_path, e))?;
        // On failure `persist` hands the temporary back; dropping it deletes it.
        self.tmp
            .persist(&self.path)
            .map_err(|e| Error::io(&self.path, e.error))?;
        sync_dir(parent_dir(&self.path));
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.tmp.write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.tmp.write_all(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.tmp.flush()
    }
}

/// The folder a file path lives in (`.` for a bare name).
fn parent_dir(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Makes a rename in `dir` durable. Best effort: some file systems refuse to sync a folder,
/// and the data itself is already on disk by then.
fn sync_dir(dir: &Path) {
    #[cfg(unix)]
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    #[cfg(not(unix))]
    let _ = dir;
}

/// Checks, before any work, that a file can be written at `path` (given by the user with a
/// flag such as `--gif`): its folder is created if needed and a temporary is made there and
/// removed again. The error is a usage error (exit code 2) naming `flag` and the path, so a
/// long run never ends in a failed write.
pub fn check_writable(path: &Path, flag: &str) -> Result<()> {
    if path.is_dir() {
        return Err(Error::Usage(format!(
            "{flag} {}: is a folder; give a file path",
            path.display()
        )));
    }
    AtomicFile::create(path).map(drop).map_err(|e| {
        let why = match &e {
            Error::Io { source, .. } => source.to_string(),
            other => other.to_string(),
        };
        Error::Usage(format!(
            "{flag} {}: cannot write there ({why})",
            path.display()
        ))
    })
}

/// Writes `bytes` to `path` atomically ([`AtomicFile`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| Error::io(path, e))?;
    f.commit()
}

/// [`write_atomic`] for text.
pub fn write_atomic_str(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, text.as_bytes())
}

/// Reads a text file the user named (a config, a map, a task list): every failure is a usage
/// error (exit code 2) naming the file and the problem in words (missing, a folder, not UTF-8,
/// larger than `max_bytes`), never an operating-system error code or a decoder's internals.
pub fn read_input_text(path: &Path, what: &str, max_bytes: u64) -> Result<String> {
    let shown = path.display();
    let meta = std::fs::metadata(path).map_err(|e| {
        Error::Usage(match e.kind() {
            std::io::ErrorKind::NotFound => format!("{what} {shown}: no such file"),
            std::io::ErrorKind::PermissionDenied => format!("{what} {shown}: permission denied"),
            _ => format!("{what} {shown}: cannot be read ({e})"),
        })
    })?;
    if meta.is_dir() {
        return Err(Error::Usage(format!(
            "{what} {shown}: is a folder, not a file"
        )));
    }
    if meta.len() > max_bytes {
        return Err(Error::Usage(format!(
            "{what} {shown}: {} bytes, more than the {max_bytes} a {what} may have",
            meta.len()
        )));
    }
    let bytes = std::fs::read(path)
        .map_err(|e| Error::Usage(format!("{what} {shown}: cannot be read ({e})")))?;
    String::from_utf8(bytes).map_err(|e| Error::Parse {
        path: path.to_path_buf(),
        what: format!(
            "not UTF-8 text (the first bad byte is at offset {}); {what}s are plain text",
            e.utf8_error().valid_up_to()
        ),
    })
}

/// Reads a whole file, naming the path in the error.
pub fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Reads a whole text file, naming the path in the error.
pub fn read_to_string(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("metarl-io-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut n: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        n.sort();
        n
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp() {
        let dir = scratch("replace");
        let p = dir.join("a.txt");
        write_atomic_str(&p, "one").unwrap();
        write_atomic_str(&p, "two").unwrap();
        assert_eq!(read_to_string(&p).unwrap(), "two");
        assert_eq!(names(&dir), ["a.txt"], "temp files left behind");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_abandoned_or_failed_write_leaves_the_old_file_and_no_temp() {
        let dir = scratch("fail");
        let p = dir.join("b.txt");
        write_atomic_str(&p, "old").unwrap();
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"half").unwrap();
        drop(f);
        assert_eq!(read_to_string(&p).unwrap(), "old");
        assert_eq!(names(&dir), ["b.txt"]);
        // The rename fails: the target is a non-empty folder.
        let q = dir.join("sub");
        std::fs::create_dir_all(q.join("x")).unwrap();
        assert!(write_atomic_str(&q, "new").is_err());
        assert_eq!(names(&dir), ["b.txt", "sub"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn two_writers_of_one_path_use_different_temporaries() {
        let dir = scratch("two");
        let p = dir.join("c.txt");
        let mut a = AtomicFile::create(&p).unwrap();
        let mut b = AtomicFile::create(&p).unwrap();
        a.write_all(b"from a").unwrap();
        b.write_all(b"from b").unwrap();
        a.commit().unwrap();
        b.commit().unwrap();
        assert_eq!(read_to_string(&p).unwrap(), "from b");
        assert_eq!(names(&dir), ["c.txt"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unreadable_input_files_are_usage_errors_naming_the_file() {
        let dir = scratch("input");
        std::fs::create_dir_all(&dir).unwrap();
        let cases: Vec<(PathBuf, &str)> = vec![
            (dir.join("missing.toml"), "no such file"),
            (dir.clone(), "is a folder"),
            (
                dir.join("bin.toml"),
                "not UTF-8 text (the first bad byte is at offset 2)",
            ),
            (dir.join("big.toml"), "17 bytes, more than the 16"),
        ];
        std::fs::write(dir.join("bin.toml"), b"a=\xff\xfe").unwrap();
        std::fs::write(dir.join("big.toml"), "x".repeat(17)).unwrap();
        for (path, says) in cases {
            let e = read_input_text(&path, "config", 16).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains(&*path.to_string_lossy()) && msg.contains(says),
                "{msg}"
            );
            assert_eq!(e.exit_code(), 2, "{msg}");
        }
        std::fs::write(dir.join("ok.toml"), "a = 1").unwrap();
        assert_eq!(
            read_input_text(&dir.join("ok.toml"), "config", 16).unwrap(),
            "a = 1"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn output_paths_are_checked_without_leaving_anything() {
        let dir = scratch("writable");
        let target = dir.join("sub").join("a.gif");
        check_writable(&target, "--gif").unwrap();
        assert!(!target.exists());
        assert!(names(&dir.join("sub")).is_empty());
        let e = check_writable(Path::new("/proc/x/a.gif"), "--gif").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--gif /proc/x/a.gif: cannot write there"),
            "{e}"
        );
        assert_eq!(e.exit_code(), 2);
        let e = check_writable(&dir, "--png").unwrap_err();
        assert!(e.to_string().contains("is a folder"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn committed_files_are_readable_by_others_as_plain_files_are() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("mode");
        let atomic = dir.join("atomic");
        write_atomic_str(&atomic, "x").unwrap();
        let plain = dir.join("plain");
        std::fs::write(&plain, "x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&atomic), mode(&plain));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
