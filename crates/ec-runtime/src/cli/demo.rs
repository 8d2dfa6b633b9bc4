//! `ec demo`: record a scripted demonstration, segment it, plot its forces.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use ec_rig::sidecar::SessionConfig;
use ec_runtime::demo::{self, DemoOptions};

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Record one demonstration by the scripted demonstrator (plays a human who knows the mechanism).
    ///
    /// The demonstration file holds only what a real robot records: joint states, commands, wrist
    /// wrench, gripper, wrist camera, markers, and the scene's name and seed. The simulator's truth
    /// (mechanism joints, base and true grasp poses, finger contacts: /privileged/mechanism, with
    /// the markers) goes to a separate file beside it, <out stem>.truth.mcap.
    #[command(
        after_help = "Examples:\n  ec demo record --scene lock1 --seed 0 --out demo.mcap\n  ec demo record --scene lock1 --seed 0 --demonstrator-seed 7 --out demo-b.mcap   # same lock, another \"person\"\n  ec demo record --scene drawer1 --seed 2 --out runs/drawer1-demo.mcap"
    )]
    Record {
        /// lock1 … lock3, drawer1, drawer2 (optionally with :clutter).
        #[arg(long)]
        scene: String,
        /// Places the mechanism (and clutter).
        #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = super::args::seed)]
        seed: u64,
        /// The demonstrator's own randomness: speeds, path wobble, contact-force noise (default: --seed).
        #[arg(long, allow_negative_numbers = true, value_parser = super::args::seed)]
        demonstrator_seed: Option<u64>,
        /// The demonstration; the truth goes to FILE.truth.mcap beside it.
        #[arg(long, value_name = "FILE.mcap")]
        out: PathBuf,
        /// Replace --out (and its truth file) if they exist.
        #[arg(long)]
        force: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Segments of a recorded demonstration's opening: start p_i, direction m̂_i, length, mean force direction.
    #[command(after_help = "Examples:\n  ec demo segments demo.mcap\n  ec demo segments demo.mcap --json")]
    Segments {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Plot the demonstrated force profile with segment boundaries (PNG).
    #[command(after_help = "Example:\n  ec demo plot demo.mcap --out force.png")]
    Plot {
        file: PathBuf,
        #[arg(long, value_name = "FILE.png")]
        out: PathBuf,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Record { scene, seed, demonstrator_seed, out, force, json } => {
            super::args::check_output("--out", &out, force)?;
            super::args::check_output("--out (its truth file)", &demo::truth_path(&out), force)?;
            let options = DemoOptions {
                session: SessionConfig { scene, seed, ..SessionConfig::default() },
                out,
                demonstrator_seed: demonstrator_seed.unwrap_or(seed),
                overwrite: force,
                ..DemoOptions::default()
            };
            let summary = demo::record(&options)?;
            super::args::print_summary(json, &summary, |summary| {
                println!(
                    "{} seed {}: opened ({:.0} %), {} camera frames, opening took {:.1} s with applied force p95 {:.1} N (peak {:.1} N) -> {} (truth: {})",
                    summary.scene,
                    summary.seed,
                    100.0 * summary.progress,
                    summary.camera_frames,
                    summary.duration_s,
                    summary.p95_applied_force_n,
                    summary.max_applied_force_n,
                    summary.out.display(),
                    summary.truth.display()
                );
            })?;
        }
        Command::Segments { file, json } => {
            let demo = ec_rig::demo_file::read(&file)?;
            let segments =
                ec_augment::segment(&demo.opening(), &ec_augment::SegmentationParams::default()).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            if json {
                println!("{}", serde_json::json!({ "segments": segments }));
            } else {
                for (i, s) in segments.iter().enumerate() {
                    let f = s.mean_force_direction;
                    let m = s.motion.vector();
                    let (kind, unit) = if s.motion.is_linear() { ("linear", "m") } else { ("angular", "rad") };
                    println!(
                        "segment {}: {kind} [{:+.3}, {:+.3}, {:+.3}], {:.4} {unit}, start [{:.4}, {:.4}, {:.4}] m, mean force direction [{:+.2}, {:+.2}, {:+.2}] ({:.2} N)",
                        i + 1, m.x, m.y, m.z, s.extent, s.start[0], s.start[1], s.start[2],
                        f[0], f[1], f[2], nalgebra::Vector3::from(s.mean_force).norm()
                    );
                }
            }
        }
        Command::Plot { file, out } => {
            let demo = ec_rig::demo_file::read(&file)?;
            let segments =
                ec_augment::segment(&demo.opening(), &ec_augment::SegmentationParams::default()).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            let title = format!("demonstrated force, {}", file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
            ec_runtime::plot::force_profile(&demo, &segments, &out, &title)?;
            println!("{}", out.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
