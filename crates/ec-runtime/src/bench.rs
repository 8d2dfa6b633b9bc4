//! `ec bench loop`: the closed loop against in-process Python baselines, idle and beside one
//! competing CPU-bound process, all in one run.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use ec_control::{run_quiet, Control, Controller, ImpedanceGains, Plant, ReachController, RobotModel, RunLimits};
use serde::Serialize;

use ec_rig::env;
use ec_rig::frames::TCP_FRAME;
use ec_rig::session::Target;
use ec_rig::sidecar::{SessionConfig, SimSession, Stepping};

#[derive(Debug, Clone, Serialize)]
pub struct LoopBench {
    pub steps: u64,
    pub closed_loop_steps_per_s: f64,
    /// The same closed loop with the sidecar stepping in Python instead of its native loop.
    pub closed_loop_python_sidecar_steps_per_s: f64,
    pub raw_mujoco_steps_per_s: f64,
    pub python_loop_steps_per_s: f64,
    pub closed_over_raw: f64,
    pub closed_over_python: f64,
    pub rtt_us_p50: f64,
    pub rtt_us_p99: f64,
    pub control_us_p50: f64,
    pub control_us_p99: f64,
    pub render_fps_320x240: f64,
    /// The session's first render (creates the GL context and compiles the scene's GL state).
    pub first_render_ms: f64,
    /// The same closed loop beside one competing CPU-bound process the bench starts itself.
    pub contended_steps_per_s: f64,
    /// `contended_steps_per_s / closed_loop_steps_per_s` (target >= 0.4).
    pub contended_over_idle: f64,
    pub contended_rtt_us_p50: f64,
    pub contended_rtt_us_p99: f64,
    pub contended_render_fps_320x240: f64,
    pub scene: String,
}

/// A CPU-bound busy loop in a child process, killed when dropped: the "one other process" of a
/// contended measurement.
pub struct CompetingProcess(Child);

impl CompetingProcess {
    pub fn start() -> anyhow::Result<Self> {
        let child = Command::new("sh")
            .args(["-c", "while :; do :; done"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .context("starting a competing busy loop (sh)")?;
        std::thread::sleep(Duration::from_millis(100)); // let it get going
        Ok(Self(child))
    }
}

impl Drop for CompetingProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p / 100.0 * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(|a, b| a.total_cmp(b));
    v
}

#[derive(serde::Deserialize)]
struct PythonBaselines {
    raw_mujoco_steps_per_s: f64,
    python_loop_steps_per_s: f64,
}

/// A controller whose every tick is timed (µs).
struct Timed<C> {
    inner: C,
    micros: Vec<f64>,
}

impl<S, Cmd, C: Controller<S, Cmd>> Controller<S, Cmd> for Timed<C> {
    fn tick(&mut self, state: &S) -> Control<Cmd> {
        let t = Instant::now();
        let control = self.inner.tick(state);
        self.micros.push(t.elapsed().as_secs_f64() * 1e6);
        control
    }
}

/// Runs every measurement of `ec bench loop`; `progress` is told what is being measured.
pub fn run_loop(steps: u64, scene: &str, mut progress: impl FnMut(&str)) -> anyhow::Result<LoopBench> {
    let config = SessionConfig { scene: scene.to_string(), ..SessionConfig::default() };
    let model = RobotModel::from_urdf_file(&config.urdf, TCP_FRAME)?;
    let tcp = model.frame(TCP_FRAME)?;

    let target = Target { position: [0.45, 0.1, 0.35], yaw: 0.3 };
    // One reach through the one loop, the controller timed tick by tick: (steps per second,
    // controller compute times in µs).
    let closed_loop = |sim: &mut SimSession| -> anyhow::Result<(f64, Vec<f64>)> {
        let state0 = *sim.state();
        let mut reach = ReachController::new(&model, tcp, ImpedanceGains::default(), &state0, target.pose(), sim.dt());
        let mut controller = Timed { inner: reach.controller(&model, |_| {}), micros: Vec::with_capacity(steps as usize) };
        run_quiet(sim, &mut controller, RunLimits { max_ticks: 500 })?;
        controller.micros.clear();
        let t0 = Instant::now();
        run_quiet(sim, &mut controller, RunLimits { max_ticks: steps })?;
        Ok((steps as f64 / t0.elapsed().as_secs_f64(), controller.micros))
    };

    progress("closed loop, sidecar stepping in Python");
    let mut python_sidecar = SimSession::start(&SessionConfig { stepping: Stepping::Python, ..config.clone() })?;
    let (closed_python_sidecar, _) = closed_loop(&mut python_sidecar)?;
    python_sidecar.shutdown()?;

    progress("closed loop (Rust impedance + iceoryx2 + MuJoCo)");
    let mut sim = SimSession::start(&config)?;
    let (closed, control_us) = closed_loop(&mut sim)?;

    progress("round trip (ping, no stepping)");
    let pings = steps.clamp(1000, 20000);
    let round_trips = |sim: &mut SimSession| -> anyhow::Result<Vec<f64>> {
        let mut rtt_us = Vec::with_capacity(pings as usize);
        for _ in 0..pings {
            let t = Instant::now();
            sim.ping()?;
            rtt_us.push(t.elapsed().as_secs_f64() * 1e6);
        }
        Ok(sorted(rtt_us))
    };
    let rtt = round_trips(&mut sim)?;

    progress("wrist camera RGB + depth through the loop");
    let hold = ec_control::ArmCommand::default();
    let t = Instant::now();
    sim.step_rendered(&hold)?; // the first frame creates the renderer
    let first_render_ms = t.elapsed().as_secs_f64() * 1e3;
    let frames_per_s = |sim: &mut SimSession| -> anyhow::Result<f64> {
        let frames = 60;
        let t = Instant::now();
        for _ in 0..frames {
            let frame = sim.step_rendered(&hold)?.context("the sidecar sent no camera frame")?;
            std::hint::black_box(frame.rgb[0]);
        }
        Ok(frames as f64 / t.elapsed().as_secs_f64())
    };
    let render_fps = frames_per_s(&mut sim)?;

    progress("the same beside one competing CPU-bound process");
    let competitor = CompetingProcess::start()?;
    let (contended, _) = closed_loop(&mut sim)?;
    let contended_rtt = round_trips(&mut sim)?;
    let contended_fps = frames_per_s(&mut sim)?;
    drop(competitor);
    sim.shutdown()?;

    progress("in-process Python baselines (raw MuJoCo, numpy impedance)");
    let output = Command::new(env::python())
        .args(["-m", "ec_perception.sim.bench", "--steps", &steps.to_string(), "--scene", scene, "--json"])
        .env("PYTHONPATH", env::perception_package_dir())
        .env("EC_ROOT", env::project_root())
        .output()
        .with_context(|| format!("running the Python baselines with {}", env::python().display()))?;
    anyhow::ensure!(output.status.success(), "the Python baselines failed: {}", String::from_utf8_lossy(&output.stderr).lines().last().unwrap_or(""));
    let baselines: PythonBaselines = serde_json::from_slice(&output.stdout).context("parsing the Python baselines' JSON")?;

    let control = sorted(control_us);
    Ok(LoopBench {
        steps,
        closed_loop_steps_per_s: closed,
        closed_loop_python_sidecar_steps_per_s: closed_python_sidecar,
        raw_mujoco_steps_per_s: baselines.raw_mujoco_steps_per_s,
        python_loop_steps_per_s: baselines.python_loop_steps_per_s,
        closed_over_raw: closed / baselines.raw_mujoco_steps_per_s,
        closed_over_python: closed / baselines.python_loop_steps_per_s,
        rtt_us_p50: percentile(&rtt, 50.0),
        rtt_us_p99: percentile(&rtt, 99.0),
        control_us_p50: percentile(&control, 50.0),
        control_us_p99: percentile(&control, 99.0),
        render_fps_320x240: render_fps,
        first_render_ms,
        contended_steps_per_s: contended,
        contended_over_idle: contended / closed,
        contended_rtt_us_p50: percentile(&contended_rtt, 50.0),
        contended_rtt_us_p99: percentile(&contended_rtt, 99.0),
        contended_render_fps_320x240: contended_fps,
        scene: scene.to_string(),
    })
}

/// `ec bench scene`: the loop with the gripper holding each mechanism, and the wrist camera with
/// distractors, beside the empty scene's numbers from the same run.
#[derive(Debug, Clone, Serialize)]
pub struct SceneBench {
    pub steps: u64,
    pub empty_steps_per_s: f64,
    pub empty_render_fps: f64,
    pub scenes: Vec<SceneRow>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SceneRow {
    pub scene: String,
    /// Closed loop with the fingers closed on the knob or handle.
    pub grasped_steps_per_s: f64,
    /// Empty-scene rate divided by this one (target < 2).
    pub slowdown: f64,
    /// Wrist RGB-D frames per second in the cluttered variant of the scene.
    pub clutter_render_fps: f64,
    pub render_slowdown: f64,
}

fn hold_rate(config: &SessionConfig, steps: u64) -> anyhow::Result<(f64, f64)> {
    let mut sim = SimSession::start(config)?;
    let hold = ec_control::ArmCommand::default();
    for _ in 0..200 {
        sim.step(&hold)?;
    }
    let t = Instant::now();
    for _ in 0..steps {
        sim.step(&hold)?;
    }
    let rate = steps as f64 / t.elapsed().as_secs_f64();
    sim.step_rendered(&hold)?;
    let t = Instant::now();
    for _ in 0..30 {
        sim.step_rendered(&hold)?.context("the sidecar sent no camera frame")?;
    }
    let fps = 30.0 / t.elapsed().as_secs_f64();
    sim.shutdown()?;
    Ok((rate, fps))
}

pub fn run_scenes(steps: u64, mut progress: impl FnMut(&str)) -> anyhow::Result<SceneBench> {
    progress("empty scene");
    let (empty_rate, empty_fps) = hold_rate(&SessionConfig::default(), steps)?;
    let mut scenes = Vec::new();
    for name in ["lock1", "lock2", "lock3", "drawer1", "drawer2"] {
        progress(name);
        let config = SessionConfig { scene: name.into(), ..SessionConfig::default() };
        let grasped = crate::demo::grasped_steps_per_s(&config, steps)?;
        let (_, clutter_fps) = hold_rate(&SessionConfig { scene: format!("{name}:clutter"), ..SessionConfig::default() }, 1000)?;
        scenes.push(SceneRow {
            scene: name.into(),
            grasped_steps_per_s: grasped,
            slowdown: empty_rate / grasped,
            clutter_render_fps: clutter_fps,
            render_slowdown: empty_fps / clutter_fps,
        });
    }
    Ok(SceneBench { steps, empty_steps_per_s: empty_rate, empty_render_fps: empty_fps, scenes })
}

/// `ec bench vision`: what vision augmentation, the detector and a grasp trial cost.
#[derive(Debug, Clone, Serialize)]
pub struct VisionBench {
    pub scene: String,
    /// Raw RGB-D renders through the loop (a step with RENDER, nothing else), frames/s, before
    /// and after the augmentation pooled …
    pub raw_render_fps: f64,
    /// The raw rate before and after the augmentation on their own.
    pub raw_render_fps_before_after: [f64; 2],
    /// … and the labelled dataset images/s of `ec augment vision` measured in the same run
    /// (moving along the funnel, labelling, PNG encoding, writing).
    pub augmentation_images_per_s: f64,
    pub augmentation_over_raw: f64,
    pub augmentation_images: usize,
    pub dataset_mb_per_1000_images: f64,
    /// A detect request's extra cost over a plain render (ms per frame, through the loop).
    pub detect_round_trip_ms: Option<f64>,
    /// The sidecar's own inference time per frame (ms).
    pub sidecar_inference_ms: Option<f64>,
    /// Wall seconds per grasp trial (one worker).
    pub grasp_trial_wall_s: Option<f64>,
    /// Training images/s and inference ms/frame of each configuration (Python, same machine).
    pub detector: serde_json::Value,
}

const RAW_FRAMES: usize = 300;

/// Seconds for [`RAW_FRAMES`] wrist frames of a held arm (after one that creates the GL context).
fn raw_render_s(sim: &mut SimSession, hold: &ec_control::ArmCommand) -> anyhow::Result<f64> {
    sim.step_rendered(hold)?;
    let t = Instant::now();
    for _ in 0..RAW_FRAMES {
        let frame = sim.step_rendered(hold)?.context("the sidecar sent no camera frame")?;
        std::hint::black_box(frame.rgb[0]);
    }
    Ok(t.elapsed().as_secs_f64())
}

/// Measures vision augmentation from `demo` (`images` frames) against raw renders; with `model`,
/// the detect round trip and `trials` grasp trials; and the detector configurations in Python.
pub fn run_vision(
    demo: &std::path::Path,
    model: Option<&std::path::Path>,
    images: usize,
    trials: u32,
    out: &std::path::Path,
    progress: impl Fn(&str),
) -> anyhow::Result<VisionBench> {
    std::fs::create_dir_all(out)?;
    let grasp_demo = crate::augment::demonstration::read(demo)?;
    let session = SessionConfig { scene: grasp_demo.scene.clone(), seed: grasp_demo.seed, model: model.map(|m| m.to_path_buf()), ..SessionConfig::default() };
    progress("raw renders");
    let mut sim = SimSession::start(&session)?;
    let hold = ec_control::ArmCommand { tau: sim.state().coriolis, gripper_width: 0.08, gripper_force: 20.0 };
    let raw_before_s = raw_render_s(&mut sim, &hold)?;
    let (detect_ms, inference_ms) = match model {
        Some(_) => {
            progress("detect requests");
            sim.step_detect(&hold)?; // warm-up
            let n = 40;
            let mut inference_us = 0u64;
            let t = Instant::now();
            for _ in 0..n {
                let (_, detections) = sim.step_detect(&hold)?;
                let d = detections.context("the sidecar sent no detections")?;
                anyhow::ensure!(d.status == ec_rig::messages::detections_status::OK, "the sidecar could not detect (status {})", d.status);
                inference_us += d.inference_us;
            }
            let per_detect = t.elapsed().as_secs_f64() / f64::from(n);
            (Some(1000.0 * (per_detect - raw_before_s / RAW_FRAMES as f64)), Some(inference_us as f64 / 1000.0 / f64::from(n)))
        }
        None => (None, None),
    };
    sim.shutdown()?;

    progress("vision augmentation");
    let options = crate::augment::vision::VisionOptions {
        demo: demo.to_path_buf(),
        out: out.join("bench-dataset.mcap"),
        images,
        seed: 0,
        urdf: env::default_urdf(),
        overwrite: true,
        method: crate::augment::DatasetMethod::Augmented,
        progress: false,
    };
    let dataset = crate::augment::vision::build_dataset(&options)?;
    // Raw renders again after the augmentation: this VM's speed drifts over a minute, so the
    // ratio's raw rate is both runs' frames over both runs' time.
    progress("raw renders again");
    let mut sim = SimSession::start(&SessionConfig { model: None, ..session.clone() })?;
    let raw_after_s = raw_render_s(&mut sim, &hold)?;
    sim.shutdown()?;
    let raw_fps = 2.0 * RAW_FRAMES as f64 / (raw_before_s + raw_after_s);

    let grasp_trial_wall_s = match model {
        Some(m) if trials > 0 => {
            progress("grasp trials");
            let trial_options = crate::trials::TrialsOptions {
                reuse_sidecars: true,
                pin_workers: true,
                ray: None,
                inference_threads: Some(crate::trials::TrialsOptions::cores_per_worker(1)),
                experiment: crate::trials::Experiment::Grasp,
                policies: vec![m.to_path_buf()],
                task_policies: Vec::new(),
                scenes: vec![grasp_demo.scene.clone()],
                n: trials,
                seed: 77,
                workers: 1,
                out: out.join("grasp-trials"),
                record_every: 10,
                view_every: 0,
                time_limit_s: 120.0,
                grasp_params: None,
                urdf: env::default_urdf(),
                progress: false,
            };
            let _ = std::fs::remove_dir_all(&trial_options.out);
            let report = crate::trials::run_trials(&trial_options)?;
            Some(report.wall_s / f64::from(trials))
        }
        _ => None,
    };

    progress("detector configurations (Python)");
    let mut command = env::perception_module("detector")?;
    command.args(["bench", "--dataset"]).arg(&options.out).arg("--json");
    let output = command.output().context("running python -m ec_perception.detector bench")?;
    anyhow::ensure!(output.status.success(), "the detector benchmark failed: {}", String::from_utf8_lossy(&output.stderr).lines().last().unwrap_or(""));
    let detector: serde_json::Value = serde_json::from_slice(&output.stdout).context("parsing the detector benchmark's JSON")?;
    Ok(VisionBench {
        scene: grasp_demo.scene,
        raw_render_fps: raw_fps,
        raw_render_fps_before_after: [RAW_FRAMES as f64 / raw_before_s, RAW_FRAMES as f64 / raw_after_s],
        augmentation_images_per_s: dataset.images_per_s,
        augmentation_over_raw: dataset.images_per_s / raw_fps,
        augmentation_images: dataset.images,
        dataset_mb_per_1000_images: dataset.mb_per_1000_images,
        detect_round_trip_ms: detect_ms,
        sidecar_inference_ms: inference_ms,
        grasp_trial_wall_s,
        detector,
    })
}
