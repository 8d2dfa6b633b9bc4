//! `ec bench`: performance numbers (benchmarks print numbers; tests check correctness).

use std::process::ExitCode;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The closed loop against raw MuJoCo and a numpy controller, measured in one run.
    #[command(after_help = "Examples:\n  ec bench loop\n  ec bench loop --steps 50000 --json")]
    Loop {
        /// Timed control ticks per measurement.
        #[arg(long, default_value_t = 20000)]
        steps: u64,
        #[arg(long, default_value = "empty")]
        scene: String,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Each mechanism scene with the gripper in contact, and the wrist camera with distractors,
    /// beside the empty scene measured in the same run.
    #[command(after_help = "Examples:\n  ec bench scene\n  ec bench scene --steps 20000 --json")]
    Scene {
        #[arg(long, default_value_t = 10000)]
        steps: u64,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let (steps, scene, json) = match command {
        Command::Loop { steps, scene, json } => (steps, scene, json),
        Command::Scene { steps, json } => {
            anyhow::ensure!(steps >= 100, "--steps: need at least 100, got {steps}");
            let result = ec_runtime::bench::run_scenes(steps, |what| eprintln!("measuring {what} ..."))?;
            if json {
                println!("{}", serde_json::to_string(&result)?);
            } else {
                println!("empty             {:>9.0} steps/s   {:>6.1} fps", result.empty_steps_per_s, result.empty_render_fps);
                for row in &result.scenes {
                    println!(
                        "{:<8} grasped  {:>9.0} steps/s ({:.2}x slower)   clutter {:>6.1} fps ({:.2}x slower)",
                        row.scene, row.grasped_steps_per_s, row.slowdown, row.clutter_render_fps, row.render_slowdown
                    );
                }
            }
            return Ok(ExitCode::SUCCESS);
        }
    };
    anyhow::ensure!(steps >= 100, "--steps: need at least 100, got {steps}");
    let result = ec_runtime::bench::run_loop(steps, &scene, |what| eprintln!("measuring {what} ..."))?;
    if json {
        println!("{}", serde_json::to_string(&result)?);
    } else {
        println!("closed loop       {:>10.0} steps/s   (sidecar stepping in Python: {:.0})", result.closed_loop_steps_per_s, result.closed_loop_python_sidecar_steps_per_s);
        println!("raw MuJoCo        {:>10.0} steps/s   closed/raw    {:.2} (target >= 0.5)", result.raw_mujoco_steps_per_s, result.closed_over_raw);
        println!("Python loop       {:>10.0} steps/s   closed/python {:.2} (target >= 1.5)", result.python_loop_steps_per_s, result.closed_over_python);
        println!("round trip        p50 {:.1} us, p99 {:.1} us (target p99 <= 50)", result.rtt_us_p50, result.rtt_us_p99);
        println!("control compute   p50 {:.2} us, p99 {:.2} us (target p50 <= 5)", result.control_us_p50, result.control_us_p99);
        println!("wrist RGB-D       {:.1} fps at 320x240 (target >= 40)", result.render_fps_320x240);
    }
    Ok(ExitCode::SUCCESS)
}
