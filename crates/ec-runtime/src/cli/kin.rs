//! `ec kin`: kinematics of the robot model.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use ec_control::RobotModel;
use ec_rig::env;
use serde_json::json;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Forward kinematics of one frame: prints {"frame", "position", "quaternion_wxyz"}.
    #[command(
        after_help = "Examples:\n  ec kin fk --q 0,-0.785,0,-2.356,0,1.571,0.785\n  ec kin fk --q 0,0,0,-1.5,0,1.5,0 --frame panda_camera_optical_frame"
    )]
    Fk(KinArgs),
    /// Geometric Jacobian (6×7, linear rows first, base frame) of one frame.
    #[command(after_help = "Example:\n  ec kin jacobian --q 0,-0.785,0,-2.356,0,1.571,0.785")]
    Jacobian(KinArgs),
    /// Lists the frames of the URDF.
    Frames {
        #[arg(long)]
        urdf: Option<PathBuf>,
    },
}

#[derive(Debug, clap::Args)]
pub struct KinArgs {
    /// Seven joint angles (rad), comma-separated.
    #[arg(long, value_name = "Q1,...,Q7", allow_hyphen_values = true)]
    q: String,
    /// Frame (URDF link) name.
    #[arg(long, default_value = "panda_hand_tcp")]
    frame: String,
    /// Finger joint position (m, half the gripper width, 0 to 0.04); matters only for finger frames.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = finger_position)]
    finger: f64,
    /// URDF file (default: assets/robots/panda/panda.urdf).
    #[arg(long)]
    urdf: Option<PathBuf>,
}

fn load(urdf: Option<PathBuf>) -> anyhow::Result<RobotModel> {
    Ok(RobotModel::from_urdf_file(urdf.unwrap_or_else(env::default_urdf), "panda_hand_tcp")?)
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Fk(args) => {
            let (model, q, frame) = prepare(&args)?;
            let pose = model.forward_kinematics(&q, frame, args.finger);
            let r = pose.rotation.quaternion();
            let p = pose.translation.vector;
            println!("{}", json!({"frame": args.frame, "position": [p.x, p.y, p.z], "quaternion_wxyz": [r.w, r.i, r.j, r.k]}));
        }
        Command::Jacobian(args) => {
            let (model, q, frame) = prepare(&args)?;
            let kin = model.kinematics(&q, frame, args.finger);
            let rows: Vec<Vec<f64>> = (0..6).map(|r| kin.jacobian.row(r).iter().copied().collect()).collect();
            println!("{}", json!({"frame": args.frame, "jacobian": rows}));
        }
        Command::Frames { urdf } => {
            let model = load(urdf)?;
            println!("{}", json!({"frames": model.frame_names()}));
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn prepare(args: &KinArgs) -> anyhow::Result<(RobotModel, ec_control::JointVector, ec_control::FrameId)> {
    let values = super::args::parse_numbers("--q", &args.q).map_err(super::args::usage)?;
    let model = load(args.urdf.clone())?;
    let q = model.joint_vector(&values).map_err(|e| super::args::usage(anyhow::anyhow!("--q: {e} (one angle per arm joint, in radians)")))?;
    let frame = model.frame(&args.frame).map_err(|e| super::args::usage(anyhow::anyhow!("--frame: {e}")))?;
    Ok((model, q, frame))
}

/// A finger joint position within the Franka Hand's travel (0–0.04 m per finger).
fn finger_position(text: &str) -> Result<f64, String> {
    match super::args::finite(text)? {
        v if (0.0..=0.04).contains(&v) => Ok(v),
        v => Err(format!("{v} m is outside the finger's travel (0 to 0.04 m)")),
    }
}
