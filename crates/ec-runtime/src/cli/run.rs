//! `ec run`: one closed-loop session in the simulator.

use std::path::PathBuf;
use std::process::ExitCode;

use ec_rig::rig::BaseMove;
use ec_rig::session::{self, RunOptions, Target};
use ec_rig::sidecar::SessionConfig;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Exit status: 0 done (with --target: the reach settled); 1 error or the reach did not settle; 130/143 interrupted (the recording is finished first).\n\nExamples:\n  ec run --scene empty --target 0.45,0.1,0.35 --duration 2\n  ec run --target 0.4,-0.15,0.3,0.5 --duration 3 --record runs/reach.mcap --json\n  ec run --duration 5            # hold the start pose\n  ec run --scene lock1 --duration 3 --move-base 0.05,-0.02,0.4,1.0,0.5 --record runs/nudge.mcap"
)]
pub struct Args {
    /// Scene name (`empty`; more come with the mechanisms).
    #[arg(long, default_value = "empty")]
    scene: String,
    /// TCP target X,Y,Z (m, base frame) and optional YAW (rad); gripper pointing down. Omit to hold still.
    #[arg(long, value_name = "X,Y,Z[,YAW]", allow_hyphen_values = true)]
    target: Option<String>,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 2.0, allow_hyphen_values = true, value_parser = super::args::positive_seconds)]
    duration: f64,
    /// Record the session to this MCAP file (written as FILE.<pid>-<n>.partial, renamed when finished).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Replace the --record file if it exists.
    #[arg(long)]
    force: bool,
    /// Render the wrist camera every N ticks while recording (0 = no images).
    #[arg(long, default_value_t = 33, allow_negative_numbers = true, value_parser = super::args::count)]
    render_every: u64,
    /// Seed of the scene's random choices.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = super::args::seed)]
    seed: u64,
    /// URDF (default: assets/robots/panda/panda.urdf).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Move the mechanism's base by DX, DY (m) and DYAW (rad) over DURATION s, starting AT s (default 0.5).
    #[arg(long, value_name = "DX,DY,DYAW,DURATION[,AT]", allow_hyphen_values = true)]
    move_base: Option<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn parse_target(text: &str) -> anyhow::Result<Target> {
    let v = super::args::parse_numbers("--target", text)?;
    anyhow::ensure!(v.len() == 3 || v.len() == 4, "--target: expected X,Y,Z or X,Y,Z,YAW, got {} numbers", v.len());
    Ok(Target { position: [v[0], v[1], v[2]], yaw: v.get(3).copied().unwrap_or(0.0) })
}

fn parse_move(text: &str) -> anyhow::Result<BaseMove> {
    let v = super::args::parse_numbers("--move-base", text)?;
    anyhow::ensure!(v.len() == 4 || v.len() == 5, "--move-base: expected DX,DY,DYAW,DURATION[,AT], got {} numbers", v.len());
    anyhow::ensure!(v[3] >= 0.0 && v.get(4).copied().unwrap_or(0.5) >= 0.0, "--move-base: DURATION and AT must be >= 0");
    Ok(BaseMove { dx: v[0], dy: v[1], dyaw: v[2], duration: v[3], at: v.get(4).copied().unwrap_or(0.5) })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let target = args.target.as_deref().map(parse_target).transpose().map_err(super::args::usage)?;
    let move_base = args.move_base.as_deref().map(parse_move).transpose().map_err(super::args::usage)?;
    if let Some(t) = &target {
        t.validate().map_err(|e| super::args::usage(anyhow::Error::msg(e)))?;
    }
    if let Some(path) = &args.record {
        super::args::check_output("--record", path, args.force)?;
    }
    let mut session_config = SessionConfig { scene: args.scene, seed: args.seed, ..SessionConfig::default() };
    if let Some(urdf) = args.urdf {
        session_config.urdf = urdf;
    }
    let options = RunOptions {
        session: session_config,
        target,
        duration: args.duration,
        record: args.record,
        overwrite: args.force,
        render_every: args.render_every,
        move_base,
        ..RunOptions::default()
    };
    let options_target_given = options.target.is_some();
    let summary = session::run(&options)?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        let p = summary.final_position;
        println!(
            "scene {} seed {}: {} steps ({:.2} s simulated) in {:.2} s wall",
            summary.scene, summary.seed, summary.steps, summary.sim_time_s, summary.wall_time_s
        );
        println!(
            "final TCP position [{:.4}, {:.4}, {:.4}] m, error {:.2} mm / {:.4} rad",
            p[0],
            p[1],
            p[2],
            summary.final_position_error_m * 1e3,
            summary.final_orientation_error_rad
        );
        match (options_target_given, summary.settle_time_s) {
            (false, _) => println!("held the start pose: largest drift {:.3} mm", summary.max_deviation_after_settle_m * 1e3),
            (true, Some(t)) => println!("settled within 2 mm / 0.02 rad after {t:.3} s"),
            (true, None) => println!("did not settle within 2 mm / 0.02 rad"),
        }
        if let Some(path) = &summary.recording {
            println!("recorded {} ({} camera frames)", path.display(), summary.camera_frames);
        }
    }
    if options_target_given && summary.settle_time_s.is_none() {
        anyhow::bail!(
            "the reach did not settle within 2 mm / 0.02 rad in {} s (final error {:.2} mm / {:.4} rad); try a longer --duration",
            args.duration,
            summary.final_position_error_m * 1e3,
            summary.final_orientation_error_rad
        );
    }
    Ok(ExitCode::SUCCESS)
}
