//! File I/O of the CLI: reading text, atomic writes, progress on stderr.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use lhgeo_formats::text_of;

use crate::CliError;

/// Read a file as UTF-8 text.
pub fn read_text(path: &Path) -> Result<String, CliError> {
    let bytes = std::fs::read(path).map_err(|source| CliError::Io { path: path.to_path_buf(), source })?;
    text_of(&bytes).map(str::to_string).map_err(|source| CliError::Format { path: path.to_path_buf(), source })
}

fn dir_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Fail early (before a long computation) when an output's directory does not exist.
pub fn check_output_dir(path: &Path) -> Result<(), CliError> {
    let dir = dir_of(path);
    if dir.is_dir() {
        Ok(())
    } else {
        Err(CliError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!("directory {} does not exist", dir.display()),
            ),
        })
    }
}

/// Write `contents` to `path` atomically: a temporary file in the same
/// directory, flushed and renamed over the target. On any failure the
/// target is untouched and the temporary file removed.
pub fn write_atomic(path: &Path, contents: &str) -> Result<(), CliError> {
    write_all_atomic(&[(path, contents)])
}

/// Write several outputs all-or-nothing as far as the file system allows:
/// every temporary file is written and flushed first; only then are they
/// renamed into place. A failure before the renames leaves no output at all.
pub fn write_all_atomic(outputs: &[(&Path, &str)]) -> Result<(), CliError> {
    let mut staged = Vec::new();
    for (path, contents) in outputs {
        staged.push((*path, stage(path, contents)?));
    }
    for (path, tmp) in staged {
        tmp.persist(path).map_err(|e| CliError::Io { path: path.to_path_buf(), source: e.error })?;
    }
    Ok(())
}

fn stage(path: &Path, contents: &str) -> Result<tempfile::NamedTempFile, CliError> {
    let io = |source| CliError::Io { path: path.to_path_buf(), source };
    let dir = dir_of(path);
    let mut builder = tempfile::Builder::new();
    builder.prefix(".lhgeo-").suffix(".tmp");
    // A normal file's mode (0666 less the umask), not tempfile's private 0600.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(&dir).map_err(io)?;
    tmp.write_all(contents.as_bytes()).map_err(io)?;
    tmp.as_file().sync_all().map_err(io)?;
    Ok(tmp)
}

/// Progress on stderr: a step announces itself, and reports its duration
/// when it took longer than a second.
pub struct Progress {
    quiet: bool,
}

impl Progress {
    pub fn new(quiet: bool) -> Self {
        Progress { quiet }
    }

    /// Print a note.
    pub fn note(&self, msg: impl AsRef<str>) {
        if !self.quiet {
            eprintln!("lhgeo: {}", msg.as_ref());
        }
    }

    /// Run a step; `announce` steps print their name first (for the slow ones).
    pub fn step<T>(&self, name: &str, announce: bool, f: impl FnOnce() -> T) -> (T, f64) {
        if announce {
            self.note(format!("{name} …"));
        }
        let t = Instant::now();
        let out = f();
        let secs = t.elapsed().as_secs_f64();
        if secs > 1.0 {
            self.note(format!("{name}: {secs:.1} s"));
        }
        (out, secs * 1000.0)
    }
}
