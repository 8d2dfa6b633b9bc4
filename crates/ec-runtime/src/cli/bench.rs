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
    /// Trials: one trial's wall time by part (sidecar start, scene build, MuJoCo stepping,
    /// rendering, detector inference, IPC and waiting, recording, judging, control), its overhead
    /// ratio over the stepping, rendering and inference it needs (its own commands replayed in one
    /// process, each timed alone), the in-place scene rebuild, and trials/s with 1, 2 and 4
    /// workers; opening trials, and grasp trials with --model.
    #[command(
        after_help = "Examples:\n  ec bench trials\n  ec bench trials --policy aug.json --model lock1-aug.pt --trials 8 --json\n  ec bench trials --model drawer1-aug.pt --grasp-scene drawer1:background --workers 1,2"
    )]
    Trials(TrialsBench),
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
        /// Dataset images to capture for the augmentation rate (default: as many as `ec augment
        /// vision` captures, so that its set-up is shared out as in real use).
        #[arg(long, default_value_t = ec_runtime::augment::vision::DEFAULT_IMAGES)]
        images: usize,
        /// Grasp trials to time (with --model).
        #[arg(long, default_value_t = 2)]
        trials: u32,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, clap::Args)]
/// `ec bench trials`' options.
pub struct TrialsBench {
    /// The opening policy (default: recorded and augmented from a lock 1 demonstration first).
    #[arg(long, value_name = "FILE.json")]
    policy: Option<std::path::PathBuf>,
    #[arg(long, default_value = "lock1")]
    scene: String,
    /// A grasp detector: grasp trials are measured too.
    #[arg(long, value_name = "FILE.pt")]
    model: Option<std::path::PathBuf>,
    /// The grasp trials' scene (default: --scene).
    #[arg(long)]
    grasp_scene: Option<String>,
    /// Trials per measurement.
    #[arg(long, default_value_t = 8)]
    trials: u32,
    /// Worker counts for the throughput, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    workers: Vec<usize>,
    /// Let the scheduler place the workers (as `ec trials --no-pin`).
    #[arg(long)]
    no_pin: bool,
    #[arg(long)]
    json: bool,
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Trials(args) => bench_trials(args)?,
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

fn bench_trials(args: TrialsBench) -> anyhow::Result<()> {
    let TrialsBench { policy, scene, model, grasp_scene, trials, workers, no_pin, json } = args;
    let (scene, workers, pin_workers) = (scene.as_str(), workers.as_slice(), !no_pin);
    anyhow::ensure!(trials >= 2, "--trials: need at least 2, got {trials}");
    anyhow::ensure!(!workers.is_empty() && !workers.contains(&0), "--workers: give worker counts of at least 1, e.g. 1,2,4");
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
    use ec_runtime::trials::{BenchKind, Experiment};
    let mut kinds = vec![BenchKind { experiment: Experiment::Open, subject: policy, scene: scene.to_string() }];
    if let Some(model) = model {
        kinds.push(BenchKind { experiment: Experiment::Grasp, subject: model, scene: grasp_scene.unwrap_or_else(|| scene.to_string()) });
    }
    let result = ec_runtime::trials::bench(&kinds, trials, workers, pin_workers, &work.join("trials"), progress);
    let _ = std::fs::remove_dir_all(&work);
    let result = result?;
    if json {
        println!("{}", serde_json::to_string(&result)?);
        return Ok(());
    }
    for k in &result.kinds {
        println!("{} trials on {} ({} per measurement, {} cores)", k.kind, k.scene, k.trials, result.cores);
        println!(
            "  per trial       {:.2} s wall ({:.2} s with a sidecar started per trial), {:.1} s simulated",
            k.wall_s_per_trial, k.fresh_sidecar_wall_s_per_trial, k.simulated_s_per_trial
        );
        for p in &k.parts {
            println!("    {:<22} {:>7.3} s {:>5.1} %", p.name, p.seconds, 100.0 * p.share);
        }
        println!("  sidecar start   {:.2} s once per worker; scene rebuilt in place in {:.1} ms", k.sidecar_start_s, k.scene_build_ms);
        println!(
            "  overhead ratio  {:.2} (wall over stepping + rendering + inference timed alone); recording {:.1} % of the wall time",
            k.overhead_ratio,
            100.0 * k.recording_share
        );
        let rates: Vec<String> = k
            .throughput
            .iter()
            .map(|t| format!("{} worker(s) {:.2}/s ({:.2}x; {:.2}x with the sidecar starts)", t.workers, t.trials_per_s, t.speedup, t.speedup_with_start))
            .collect();
        println!("  throughput      {}", rates.join(", "));
    }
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
    println!(
        "raw renders        {:.1} frames/s (RGB-D 320x240 through the loop; {:.1} before, {:.1} after the augmentation)",
        result.raw_render_fps, result.raw_render_fps_before_after[0], result.raw_render_fps_before_after[1]
    );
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
