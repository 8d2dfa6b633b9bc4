//! `ec demo`: record a scripted demonstration, segment it, plot its forces.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use ec_runtime::demo::{self, DemoOptions};
use ec_runtime::sidecar::SessionConfig;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Record one demonstration by the scripted demonstrator (plays a human who knows the mechanism).
    #[command(after_help = "Examples:\n  ec demo record --scene lock1 --seed 0 --out demo.mcap\n  ec demo record --scene drawer1 --seed 2 --out runs/drawer1-demo.mcap")]
    Record {
        #[arg(long)]
        scene: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_name = "FILE.mcap")]
        out: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Record { scene, seed, out, json } => {
            let options = DemoOptions { session: SessionConfig { scene, seed, ..SessionConfig::default() }, out, ..DemoOptions::default() };
            let summary = demo::record(&options)?;
            if json {
                println!("{}", serde_json::to_string(&summary)?);
            } else {
                println!(
                    "{} seed {}: opened ({:.0} %), {} camera frames, {:.1} s, largest applied force {:.1} N -> {}",
                    summary.scene, summary.seed, 100.0 * summary.progress, summary.camera_frames, summary.duration_s,
                    summary.max_applied_force_n, summary.out.display()
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
