//! `ec bench`: performance numbers (benchmarks print numbers; tests check correctness).

use std::process::ExitCode;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The closed loop against raw MuJoCo and a numpy controller, idle and beside one competing
    /// CPU-bound process, measured in one run.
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
    /// Opening trials: wall time per trial, trials per second with 1 and 2 workers, sidecar
    /// restart vs reset, simulated-to-wall ratio, and the projected 300-trial lock table.
    #[command(after_help = "Examples:\n  ec bench trials\n  ec bench trials --policy aug.json --scene lock2 --trials 10 --json")]
    Trials {
        /// The policy to run (default: recorded and augmented from a lock 1 demonstration first).
        #[arg(long, value_name = "FILE.json")]
        policy: Option<std::path::PathBuf>,
        #[arg(long, default_value = "lock1")]
        scene: String,
        /// Trials per measurement.
        #[arg(long, default_value_t = 6)]
        trials: u32,
        #[arg(long)]
        json: bool,
    },
    /// Vision: labelled images/s of `ec augment vision` beside raw render fps (same run), MB per
    /// 1000 images, the detect round trip through the loop and a grasp trial's wall time (with
    /// --model), and training images/s and inference ms per frame of both detector
    /// configurations.
    #[command(after_help = "Examples:\n  ec bench vision\n  ec bench vision --demo demo.mcap --model aug.pt --json")]
    Vision {
        /// A demonstration (default: one of lock 1 is recorded first).
        #[arg(long, value_name = "FILE.mcap")]
        demo: Option<std::path::PathBuf>,
        /// A trained detector for the round-trip and grasp-trial numbers.
        #[arg(long, value_name = "FILE.pt")]
        model: Option<std::path::PathBuf>,
        /// Dataset images to capture for the augmentation rate.
        #[arg(long, default_value_t = 500)]
        images: usize,
        /// Grasp trials to time (with --model).
        #[arg(long, default_value_t = 2)]
        trials: u32,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Trials { policy, scene, trials, json } => bench_trials(policy, &scene, trials, json)?,
        Command::Loop { steps, scene, json } => bench_loop(steps, &scene, json)?,
        Command::Scene { steps, json } => bench_scene(steps, json)?,
        Command::Vision { demo, model, images, trials, json } => bench_vision(demo, model, images, trials, json)?,
    }
    Ok(ExitCode::SUCCESS)
}

fn progress(what: &str) {
    eprintln!("measuring {what} ...");
}

fn bench_loop(steps: u64, scene: &str, json: bool) -> anyhow::Result<()> {
    anyhow::ensure!(steps >= 100, "--steps: need at least 100, got {steps}");
    let result = ec_runtime::bench::run_loop(steps, scene, progress)?;
    if json {
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    println!(
        "closed loop       {:>10.0} steps/s   (sidecar stepping in Python: {:.0})",
        result.closed_loop_steps_per_s, result.closed_loop_python_sidecar_steps_per_s
    );
    println!("raw MuJoCo        {:>10.0} steps/s   closed/raw    {:.2} (target >= 0.5)", result.raw_mujoco_steps_per_s, result.closed_over_raw);
    println!("Python loop       {:>10.0} steps/s   closed/python {:.2} (target >= 1.5)", result.python_loop_steps_per_s, result.closed_over_python);
    println!("round trip        p50 {:.1} us, p99 {:.1} us (target p99 <= 50)", result.rtt_us_p50, result.rtt_us_p99);
    println!("control compute   p50 {:.2} us, p99 {:.2} us (target p50 <= 5)", result.control_us_p50, result.control_us_p99);
    println!("wrist RGB-D       {:.1} fps at 320x240 (target >= 40), first render {:.0} ms", result.render_fps_320x240, result.first_render_ms);
    println!(
        "contended         {:>10.0} steps/s   contended/idle {:.2} (target >= 0.4), beside one CPU-bound process",
        result.contended_steps_per_s, result.contended_over_idle
    );
    println!(
        "  round trip      p50 {:.1} us, p99 {:.1} us; wrist RGB-D {:.1} fps",
        result.contended_rtt_us_p50, result.contended_rtt_us_p99, result.contended_render_fps_320x240
    );
    Ok(())
}

fn bench_scene(steps: u64, json: bool) -> anyhow::Result<()> {
    anyhow::ensure!(steps >= 100, "--steps: need at least 100, got {steps}");
    let result = ec_runtime::bench::run_scenes(steps, progress)?;
    if json {
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    println!("empty             {:>9.0} steps/s   {:>6.1} fps", result.empty_steps_per_s, result.empty_render_fps);
    for row in &result.scenes {
        println!(
            "{:<8} grasped  {:>9.0} steps/s ({:.2}x slower)   clutter {:>6.1} fps ({:.2}x slower)",
            row.scene, row.grasped_steps_per_s, row.slowdown, row.clutter_render_fps, row.render_slowdown
        );
    }
    Ok(())
}

/// A fresh folder for a benchmark's files, removed when it is done.
fn work_dir(what: &str) -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("ec-bench-{what}-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// A demonstration of lock 1, scene seed 0, into `dir`, when the benchmark was given none.
fn lock1_demonstration(dir: &std::path::Path) -> anyhow::Result<std::path::PathBuf> {
    let session = ec_rig::sidecar::SessionConfig { scene: "lock1".into(), seed: 0, ..Default::default() };
    let options = ec_runtime::demo::DemoOptions { session, out: dir.join("demo.mcap"), ..ec_runtime::demo::DemoOptions::default() };
    Ok(ec_runtime::demo::record(&options)?.out)
}

fn bench_trials(policy: Option<std::path::PathBuf>, scene: &str, trials: u32, json: bool) -> anyhow::Result<()> {
    anyhow::ensure!(trials >= 2, "--trials: need at least 2, got {trials}");
    let work = work_dir("trials")?;
    let policy = match policy {
        Some(p) => p,
        None => {
            progress("a lock 1 demonstration and its augmentation");
            let demo = lock1_demonstration(&work)?;
            let out = work.join("policy.json");
            let augment = ec_runtime::augment::contact::AugmentOptions {
                demo,
                out: out.clone(),
                record: None,
                overwrite: true,
                params: Default::default(),
                urdf: ec_rig::env::default_urdf(),
            };
            ec_runtime::augment::contact::augment(&augment)?;
            out
        }
    };
    let result = ec_runtime::trials::bench(&policy, scene, trials, &work.join("trials"), progress);
    let _ = std::fs::remove_dir_all(&work);
    let result = result?;
    if json {
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    println!(
        "per trial         {:.2} s wall ({:.1} s simulated, {:.1}x real time inside a trial)",
        result.wall_s_per_trial, result.simulated_s_per_trial, result.sim_over_wall
    );
    println!(
        "throughput        {:.2} trials/s with 1 worker, {:.2} with 2 ({:.2}x)",
        result.trials_per_s_1_worker, result.trials_per_s_2_workers, result.speedup_2_over_1
    );
    println!("sidecar           restart {:.2} s, reset {:.4} s", result.sidecar_restart_s, result.sidecar_reset_s);
    println!("lock table        300 trials in {:.0} s projected with 2 workers (goal <= 600 s)", result.projected_lock_table_s);
    Ok(())
}

fn bench_vision(demo: Option<std::path::PathBuf>, model: Option<std::path::PathBuf>, images: usize, trials: u32, json: bool) -> anyhow::Result<()> {
    anyhow::ensure!(images > 0, "--images must be at least 1 (got 0)");
    let dir = work_dir("vision")?;
    let demo = match demo {
        Some(d) => d,
        None => {
            progress("a demonstration of lock 1 (scene seed 0)");
            lock1_demonstration(&dir)?
        }
    };
    let result = ec_runtime::bench::run_vision(&demo, model.as_deref(), images, trials, &dir, progress)?;
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    println!("raw renders        {:.1} frames/s (RGB-D 320x240 through the loop)", result.raw_render_fps);
    println!(
        "augmentation       {:.1} labelled images/s = {:.2} of raw (goal >= 0.8), {} images, {:.0} MB per 1000 images (goal <= 100)",
        result.augmentation_images_per_s, result.augmentation_over_raw, result.augmentation_images, result.dataset_mb_per_1000_images
    );
    if let (Some(rt), Some(inf)) = (result.detect_round_trip_ms, result.sidecar_inference_ms) {
        println!("detect request     +{rt:.1} ms per frame through the loop ({inf:.1} ms inference in the sidecar)");
    }
    if let Some(w) = result.grasp_trial_wall_s {
        println!("grasp trial        {w:.1} s wall (one worker)");
    }
    println!("detector           {}", serde_json::to_string(&result.detector)?);
    Ok(())
}
