//! Integration tests: one binary (each test binary links the whole crate), one module per
//! area.

mod bad_input;
mod cli;
mod delivery;
mod export;
mod hardware;
mod movie;
mod operator;
mod placement;
mod projectors;
mod render;
mod reproduce;
mod scene_errors;
mod sim;
mod simulate;
mod study;

use std::path::{Path, PathBuf};

/// The shipped corner scene's text.
pub fn corner_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/corner.ron"))
        .expect("scenes/corner.ron")
}

/// A small corner (12 x 8 patches) for fast end-to-end runs.
pub fn small_corner_text() -> String {
    corner_text().replace("columns: 84, rows: 60", "columns: 12, rows: 8")
}

/// Writes `text` to `name` in a fresh temporary directory.
pub fn scene_file(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, text).expect("write scene");
    path
}

/// Runs the binary with `args`: (success, stdout, stderr).
pub fn interreflect(args: &[&str]) -> (bool, String, String) {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_interreflect"))
        .args(args)
        .output()
        .expect("run interreflect");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}
