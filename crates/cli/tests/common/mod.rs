//! Shared by the CLI's integration tests.

use std::path::{Path, PathBuf};

/// Where the real 16-base-station recording lives: `../shared/data/lighthouse16`
/// beside the repository (GPL data, never copied into it), or `LHGEO_DATA_DIR`.
/// The tests that read it run by default; missing data fails them with a
/// message saying where it was looked for (a skipped accuracy test would
/// pass silently wherever the data went missing).
pub fn data_dir() -> PathBuf {
    let dir = std::env::var_os("LHGEO_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lighthouse16"));
    assert!(
        dir.join("8_Calibs_2025-03-12.yaml").is_file(),
        "the lighthouse16 recording is not in {} (expected `../shared/data/lighthouse16` beside the repository, \
         or set LHGEO_DATA_DIR to its folder)",
        dir.display()
    );
    dir
}
