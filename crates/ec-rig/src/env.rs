//! Where the project's files are: repository root, assets, the Python venv.

use std::path::{Path, PathBuf};

const URDF_RELATIVE: &str = "assets/robots/panda/panda.urdf";
/// The Rust iceoryx2 version; the venv's Python package must be the same (DESIGN §9).
pub const ICEORYX2_VERSION: &str = "0.10.0";

/// The repository root: `EC_ROOT`, else the first ancestor of the executable (or of the current
/// directory) that holds the robot URDF, else where this crate was built from.
pub fn project_root() -> PathBuf {
    if let Some(root) = std::env::var_os("EC_ROOT") {
        return PathBuf::from(root);
    }
    let looks_like_root = |p: &Path| p.join(URDF_RELATIVE).is_file();
    let starts = [std::env::current_exe().ok(), std::env::current_dir().ok()];
    for start in starts.into_iter().flatten() {
        if let Some(found) = start.ancestors().find(|p| looks_like_root(p)) {
            return found.to_path_buf();
        }
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap_or_else(|_| PathBuf::from("."))
}

pub fn default_urdf() -> PathBuf {
    project_root().join(URDF_RELATIVE)
}

/// The venv interpreter that hosts the sidecar: `EC_PYTHON`, else `<root>/.venv/bin/python`.
pub fn python() -> PathBuf {
    match std::env::var_os("EC_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => project_root().join(".venv/bin/python"),
    }
}

pub fn perception_package_dir() -> PathBuf {
    project_root().join("py/perception")
}

pub const SETUP_HINT: &str = "run ./scripts/setup.sh (or set EC_PYTHON to an interpreter with the pinned packages)";

/// Fails early (before minutes of work) when `dir` cannot take a new file: writes and removes a
/// probe file there.
pub fn ensure_writable_dir(dir: &Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".ec-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// `python -m ec_perception.<module> args…` in the venv, with the package on the path and
/// torch's OpenMP told not to busy-wait (DESIGN §9: 6× slower beside a simulation otherwise).
pub fn perception_module(module: &str) -> std::io::Result<std::process::Command> {
    let python = python();
    if !python.exists() {
        return Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("Python not found at {}: {SETUP_HINT}", python.display())));
    }
    let mut command = std::process::Command::new(&python);
    command
        .args(["-m", &format!("ec_perception.{module}")])
        .env("PYTHONPATH", perception_package_dir())
        .env("EC_ROOT", project_root())
        .env("OMP_WAIT_POLICY", "PASSIVE")
        .env("PYTHONUNBUFFERED", "1");
    Ok(command)
}
