//! `ec scene`: look at a scene.

use std::path::PathBuf;
use std::process::{Command as Process, ExitCode};

use anyhow::Context;
use clap::Subcommand;
use ec_rig::env;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Render a scene to PNG: the overview camera (default) or the wrist camera at the ready pose.
    #[command(
        after_help = "Examples:\n  ec scene render --scene lock2 --seed 3 --out lock2.png\n  ec scene render --scene drawer1:clutter --seed 1 --camera wrist --out wrist.png"
    )]
    Render {
        /// empty, lock1 … lock3, drawer1, drawer2, optionally with :clutter.
        #[arg(long)]
        scene: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_parser = ["overview", "wrist"], default_value = "overview")]
        camera: String,
        #[arg(long, value_name = "FILE.png")]
        out: PathBuf,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let Command::Render { scene, seed, camera, out } = command;
    // The output first, before seconds of scene building.
    if out.is_dir() {
        return Err(super::args::usage(anyhow::anyhow!(
            "--out: {} is a directory, expected an image file (e.g. {})",
            out.display(),
            out.join("scene.png").display()
        )));
    }
    let extension = out.extension().map(|e| e.to_string_lossy().to_lowercase());
    if !matches!(extension.as_deref(), Some("png" | "jpg" | "jpeg")) {
        return Err(super::args::usage(anyhow::anyhow!("--out: {}: expected a .png (or .jpg) file name", out.display())));
    }
    let python = env::python();
    anyhow::ensure!(python.exists(), "Python not found at {}: {}", python.display(), env::SETUP_HINT);
    let output = Process::new(&python)
        .args(["-m", "ec_perception.sim.snapshot", "--scene", &scene, "--seed", &seed.to_string(), "--camera", &camera, "--out"])
        .arg(&out)
        .env("PYTHONPATH", env::perception_package_dir())
        .env("EC_ROOT", env::project_root())
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let line = stderr.lines().rev().find(|l| l.starts_with("error: ")).map(|l| l.trim_start_matches("error: ").to_string());
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message (the renderer exited without one)");
        anyhow::bail!(line.unwrap_or_else(|| format!("rendering failed: {last}")));
    }
    println!("{}", out.display());
    Ok(ExitCode::SUCCESS)
}
