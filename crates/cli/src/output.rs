//! File I/O of the CLI: reading text, atomic writes, progress on stderr.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use lhgeo_formats::text_of;

use crate::CliError;

/// Read a file as UTF-8 text.
pub fn read_text(path: &Path) -> Result<String, CliError> {
    let bytes = std::fs::read(path).map_err(|source| CliError::Io { path: path.to_path_buf(), source })?;
    text_of(&bytes)
        .map(str::to_string)
        .map_err(|source| CliError::Format { path: path.to_path_buf(), source })
}

/// Write `contents` to `path` atomically: a temporary file in the same
/// directory, flushed and renamed over the target. On any failure the
/// target is untouched and the temporary file removed.
pub fn write_atomic(path: &Path, contents: &str) -> Result<(), CliError> {
    let io = |source| CliError::Io { path: path.to_path_buf(), source };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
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
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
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
