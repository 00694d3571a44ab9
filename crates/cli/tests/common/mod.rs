//! Shared by the CLI's integration tests.

use std::path::{Path, PathBuf};

/// Where the real 16-base-station recording lives: `../shared/data/lighthouse16`
/// beside the repository (GPL data, never copied into it), or `LHGEO_DATA_DIR`.
/// Missing data skips the calling test with a message, except under `CI`,
/// where it is a failure.
pub fn data_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("LHGEO_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lighthouse16"));
    if dir.join("8_Calibs_2025-03-12.yaml").is_file() {
        return Some(dir);
    }
    let msg = format!("lighthouse16 data not found in {} (set LHGEO_DATA_DIR)", dir.display());
    if std::env::var_os("CI").is_some() {
        panic!("{msg}; CI is set, so this is a failure");
    }
    eprintln!("SKIPPED: {msg}");
    None
}
