//! Vision augmentation through the real loop (`ec augment vision`): the robot drives its wrist
//! camera along the funnel of `ec_augment::vision` around the demonstrated grasp pose, the sidecar
//! renders every frame, and each frame is labelled from forward kinematics and the intrinsics
//! alone. Also the baseline dataset: the demonstration's own approach frames, labelled the same
//! way. The file format is `docs/vision-dataset.md`.
//!
//! Encoding (PNG) and writing happen on a second thread, so the sidecar renders the next frame
//! while this one is compressed (the two processes use both cores).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use base64::Engine;
use ec_augment::vision::{
    drive_funnel, funnel, grasp_below_surface, grasped_surface, occlusion_margin, roll_centre_within, upper_median, ApproachFrame, DepthYawParams, FunnelError,
    FunnelObserver, FunnelParams,
};
use ec_control::{run, ArmEndEffector, Eye, Hold, ImpedanceGains, Intrinsics, JointMove, JointVector, Look, Plant, RunLimits};
use serde_json::Value;

use ec_rig::demo_file;
use ec_rig::frames::RobotFrames;
use ec_rig::recorder::{TOPIC_CALIBRATION, TOPIC_DEPTH, TOPIC_RGB, TOPIC_STATE};
use ec_rig::rig::SimRig;
use ec_rig::sidecar::{SessionConfig, SimSession};

use super::dataset::{dataset_meta, finish_dataset, summary, DatasetMethod, DatasetSummary, DatasetWriter};
use super::demonstration::{self, DemoSource};
use super::idle_work::{in_order, IdleWork, Stopped};
use super::labelling::{Committed, LabelContext};

#[derive(Debug, thiserror::Error)]
pub enum VisionDatasetError {
    #[error("{path}: the demonstration has no camera frames on {TOPIC_RGB} to label (the baseline dataset is its approach frames)")]
    NoFrames { path: PathBuf },
    #[error("--images must be at least 1 (got 0)")]
    NoImages,
}

/// Images `ec augment vision` captures unless told otherwise (`ec reproduce` and `ec bench vision` too).
pub const DEFAULT_IMAGES: usize = 2500;

/// `ec augment vision` options.
#[derive(Debug, Clone)]
pub struct VisionOptions {
    pub demo: PathBuf,
    pub out: PathBuf,
    pub images: usize,
    pub seed: u64,
    pub urdf: PathBuf,
    pub overwrite: bool,
    /// `augmented` (the funnel) or `demonstration` (the baseline: the demonstration's frames).
    pub method: DatasetMethod,
    pub progress: bool,
}

fn progress_bar(show: bool, total: usize, what: &str) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// `ec augment vision`: the augmented dataset (the funnel) or the baseline (the demonstration's
/// own frames).
pub fn build_dataset(options: &VisionOptions) -> anyhow::Result<DatasetSummary> {
    if options.images == 0 {
        return Err(VisionDatasetError::NoImages.into());
    }
    if let Some(dir) = options.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        ec_rig::env::ensure_writable_dir(dir).with_context(|| format!("cannot write the dataset into {}", dir.display()))?;
    }
    let demo = demonstration::read(&options.demo)?;
    let robot = RobotFrames::load(&options.urdf)?;
    match options.method {
        DatasetMethod::Augmented => augmented_dataset(options, &demo, &robot),
        DatasetMethod::Demonstration => demonstration_dataset(options, &demo, &robot),
    }
}

/// A rendered look with its colour image (row-major RGB8, width, height).
type CapturedLook = (Look, Vec<u8>, u32, u32);

/// Watches the funnel and hands its looks on as they come: labelling, the priors and encoding
/// then fill the cores the next leg and render leave idle ([`IdleWork`]).
struct FunnelCapture<'s> {
    looks: Box<dyn FnMut(CapturedLook) -> Result<(), Stopped> + 's>,
    bar: indicatif::ProgressBar,
    /// Largest applied force along the funnel (N): it touches nothing.
    max_force: f64,
    front: Option<ec_augment::vision::SurfacePlane>,
    /// Labelling or writing stopped (writing the dataset failed).
    error: Option<anyhow::Error>,
}

impl FunnelObserver<ArmEndEffector<'_, SimRig<'_>>> for FunnelCapture<'_> {
    fn step(&mut self, hand: &ArmEndEffector<SimRig>, leg: Option<usize>) -> Result<(), ec_control::Interrupt> {
        if leg.is_some() {
            let f = hand.state().applied.fixed_rows::<3>(0).norm();
            if f > self.max_force {
                let p = hand.state().pose.translation.vector;
                let c = self.front.as_ref().map(|fr| ec_augment::vision::clearance_from(&hand.state().pose, fr));
                let l = ec_augment::vision::lowest_point(&hand.state().pose);
                tracing::debug!(leg, force_n = f, x = p.x, y = p.y, z = p.z, ?c, l, "funnel: largest wrist force so far");
            }
            self.max_force = self.max_force.max(f);
        }
        interrupted()
    }

    fn look(&mut self, hand: &ArmEndEffector<SimRig>, index: usize, look: Look) -> Result<(), ec_control::Interrupt> {
        let Some(frame) = hand.inner().last_frame() else { return Err(self.fail(anyhow::anyhow!("funnel frame {index}: no frame"))) };
        let rgb = frame.rgb[..(frame.width * frame.height * 3) as usize].to_vec();
        let (width, height) = (frame.width, frame.height);
        if let Err(e) = (self.looks)((look, rgb, width, height)) {
            return Err(self.fail(e.into()));
        }
        self.bar.inc(1);
        Ok(())
    }
}

impl FunnelCapture<'_> {
    fn fail(&mut self, e: anyhow::Error) -> ec_control::Interrupt {
        let message = e.to_string();
        self.error = Some(e);
        ec_control::Interrupt(message)
    }
}

fn augmented_dataset(options: &VisionOptions, demo: &DemoSource, robot: &RobotFrames) -> anyhow::Result<DatasetSummary> {
    let wall = Instant::now();
    let session = SessionConfig { scene: demo.scene.clone(), seed: demo.seed, urdf: options.urdf.clone(), ..SessionConfig::default() };
    let mut sim = SimSession::start(&session)?;
    let open = demo.grasp().open_width.max(0.04);
    let dt = sim.dt();
    run(&mut sim, &mut JointMove::new(demo.approach_q(), 1.0, open), RunLimits::seconds(20.0, dt), |_, _| Ok(()))
        .context("moving to the demonstration's approach start")?;
    let seeing = SimRig::new(sim).with_eyes(robot);
    let mut hand = ArmEndEffector::new(seeing, &robot.model, robot.end_effector(), ImpedanceGains::default());
    hand.set_posture(demo.approach_q());
    let t0 = hand.state().time;
    // One look where we are: the intrinsics, and the camera's place on the hand.
    let first = look_now(&mut hand, open)?;
    let camera_in_tcp = hand.state().pose.inverse() * first.camera_pose;
    let intrinsics = first.intrinsics;
    // The grasp's depth below the part's visible top, from the demonstration's frames (when it
    // has any), sets the occlusion margin; else it is measured on the funnel's own frames.
    let frames = demo_frames(demo, robot).ok().map(|(frames, _)| frames).unwrap_or_default();
    let demo_below = below_surface(&frames, demo);
    let margin = occlusion_margin(demo_below);
    // A level grasp's views keep the hand off the front the part stands on, as the demonstration's
    // frames show it (from above, the floor keeps it off the table).
    let grasp = demo.grasp();
    let front = if ApproachFrame::of_grasp(&grasp.pose).is_top_down() {
        None
    } else {
        grasped_surface(frames.iter().map(|f| &f.look), &grasp.pose, grasp.width, &DepthYawParams::default())
    };
    // The wrist joint turns the hand about the approach: keep the funnel's turn inside its range.
    let wrist = robot.model.joint_limits().last().context("the robot model has no joints")?;
    let roll_centre = roll_centre_within(demo.approach_q()[demo.approach_q().len() - 1], wrist.lower, wrist.upper);
    let params = FunnelParams {
        images: options.images,
        seed: options.seed,
        target_width: grasp.width,
        roll_centre,
        front,
        part_top: demo_below,
        ..FunnelParams::default()
    };
    let points = funnel(&demo.grasp().pose, &camera_in_tcp, &intrinsics, &params)?;
    let mut meta = dataset_meta(demo, DatasetMethod::Augmented, options.seed, &intrinsics);
    meta.insert("occlusion_margin".into(), format!("{margin:.4}"));
    meta.insert("grasp_below_surface".into(), demo_below.map(|b| format!("{b:.5}")).unwrap_or_else(|| "null".into()));
    meta.insert("roll_centre".into(), format!("{roll_centre:.6}"));
    meta.insert("front".into(), serde_json::to_string(&front)?);
    let mut session_meta = BTreeMap::from([("scene".to_string(), demo.scene.clone()), ("seed".to_string(), demo.seed.to_string())]);
    session_meta.insert("kind".into(), "vision_dataset".into());
    let writer = DatasetWriter::create(&options.out, &session_meta, &meta, options.overwrite, first.time, &intrinsics)?;
    let context = LabelContext::new(demo, margin);
    let work = |(index, (look, rgb, width, height)): (usize, CapturedLook)| context.label(index, look, rgb, width, height);
    let bar = progress_bar(options.progress, points.len(), "funnel");
    let (driven, committed, capture) = std::thread::scope(|scope| -> anyhow::Result<_> {
        // A few looks waiting at most: memory stays bounded.
        let (frames, labelled) = IdleWork::spawn(scope, "dataset-frames", 4, &work)?;
        let mut committed = Committed::new(writer);
        let committing = std::thread::Builder::new().name("dataset-writer".into()).spawn_scoped(scope, move || -> anyhow::Result<Committed> {
            for frame in in_order(labelled) {
                committed.commit(frame?)?;
            }
            Ok(committed)
        })?;
        let frames = std::cell::RefCell::new(Some(frames));
        let mut index = 0usize;
        let submit = |captured| {
            index += 1;
            frames.borrow_mut().as_mut().ok_or(Stopped)?.submit((index - 1, captured))
        };
        let mut capture = FunnelCapture { looks: Box::new(submit), bar, max_force: 0.0, front, error: None };
        let driven = drive_funnel(&mut hand, &points, open, &mut capture);
        // The looks still waiting are labelled here; a stopped worker shows as the writer's error.
        let _ = frames.borrow_mut().take().map(IdleWork::finish);
        Ok((driven, committing.join(), (capture.bar, capture.max_force, capture.error)))
    })?;
    let (bar, max_force, mut capture_error) = capture;
    let Committed { writer, priors, mut offsets } = match committed {
        Ok(Ok(c)) => c,
        Ok(Err(e)) => return Err(e),
        Err(_) => anyhow::bail!("the dataset writer panicked"),
    };
    let stopped = match driven {
        Ok(()) => false,
        Err(_) if capture_error.is_some() => return Err(capture_error.take().expect("checked")),
        Err(FunnelError::ToStart(e)) => return Err(anyhow::Error::new(e).context("moving to the funnel's start")),
        Err(_) if ec_rig::interrupt::requested() => true,
        Err(e) => return Err(e.into()),
    };
    bar.finish_and_clear();
    let sim_s = hand.state().time - t0;
    hand.into_inner().into_sim().shutdown()?;
    let below = demo_below.or_else(|| upper_median(&mut offsets));
    priors.describe(&mut meta);
    let (path, counts) = finish_dataset(writer, meta, below, stopped)?;
    summary(path, DatasetMethod::Augmented, counts, wall, sim_s, max_force, below, stopped)
}

fn interrupted() -> Result<(), ec_control::Interrupt> {
    if ec_rig::interrupt::requested() {
        Err(ec_control::Interrupt("interrupted".into()))
    } else {
        Ok(())
    }
}

/// Holds still for one tick with a look requested; returns the look.
fn look_now(hand: &mut ArmEndEffector<SimRig>, width: f64) -> anyhow::Result<Look> {
    let pose = hand.state().pose;
    hand.inner_mut().request_look(false);
    let mut hold = Hold::new(pose, hand.dt(), width, 20.0);
    run(hand, &mut hold, RunLimits { max_ticks: 1 }, |_, _| Ok(()))?;
    hand.inner_mut().take_look().context("the camera rendered no frame")
}

/// One of the demonstration's camera frames with its camera pose from forward kinematics.
struct DemoFrame {
    time: f64,
    rgb: Vec<u8>,
    look: Look,
}

/// The demonstration's camera frames (`/camera/wrist/*`), each with the camera pose from the
/// joint state of the same tick.
fn demo_frames(demo: &DemoSource, robot: &RobotFrames) -> anyhow::Result<(Vec<DemoFrame>, Intrinsics)> {
    let reader = ec_rig::recording::Reader::open(&demo.path)?;
    let b64 = base64::engine::general_purpose::STANDARD;
    let mut states: Vec<(f64, JointVector, f64)> = Vec::new();
    let mut rgb: BTreeMap<u64, Vec<u8>> = BTreeMap::new();
    let mut depth: BTreeMap<u64, Vec<f32>> = BTreeMap::new();
    let mut calibration: Option<Value> = None;
    let key = |t: f64| (t * 1e6).round() as u64;
    for message in reader {
        let message = message?;
        let topic = message.topic().to_string();
        if topic != TOPIC_STATE && topic != TOPIC_RGB && topic != TOPIC_DEPTH && topic != TOPIC_CALIBRATION {
            continue;
        }
        let v = message.json()?;
        match topic.as_str() {
            TOPIC_STATE => {
                if let Some(q) = demo_file::state_q(&v) {
                    states.push((message.time_s(), q, v.get("gripper_width").and_then(Value::as_f64).unwrap_or(0.0)));
                }
            }
            TOPIC_CALIBRATION => calibration = Some(v),
            _ => {
                let data = v.get("data").and_then(Value::as_str).map(|d| b64.decode(d)).transpose()?.unwrap_or_default();
                if topic == TOPIC_RGB {
                    rgb.insert(key(message.time_s()), data);
                } else {
                    depth.insert(key(message.time_s()), data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect());
                }
            }
        }
    }
    let calibration = calibration.ok_or(VisionDatasetError::NoFrames { path: demo.path.clone() })?;
    let k = |i: usize| calibration["K"][i].as_f64().unwrap_or(0.0);
    let (width, height) = (calibration["width"].as_u64().unwrap_or(0) as usize, calibration["height"].as_u64().unwrap_or(0) as usize);
    let intrinsics = Intrinsics { fx: k(0), fy: k(4), cx: k(2), cy: k(5), width, height };
    let mut frames = Vec::new();
    for (time_key, colour) in rgb {
        let time = time_key as f64 * 1e-6;
        let Some(depth) = depth.remove(&time_key) else { continue };
        // The frame was rendered after the step whose state has the same time.
        let Some((_, q, grip)) = states.iter().find(|(t, _, _)| (t - time).abs() < 5e-4).cloned() else { continue };
        let camera_pose = robot.model.forward_kinematics(&q, robot.camera, 0.5 * grip);
        frames.push(DemoFrame { time, rgb: colour, look: Look { time, camera_pose, intrinsics, depth, detections: Vec::new() } });
    }
    if frames.is_empty() {
        return Err(VisionDatasetError::NoFrames { path: demo.path.clone() }.into());
    }
    Ok((frames, intrinsics))
}

/// How far the grasp lies below the surface seen at the box centre on the demonstration's own
/// frames, along its approach ([`grasp_below_surface`] in the approach frame).
fn below_surface(frames: &[DemoFrame], demo: &DemoSource) -> Option<f64> {
    let frame = ApproachFrame::of_grasp(&demo.grasp().pose);
    let looks: Vec<Look> = frames.iter().map(|f| frame.look(&f.look)).collect();
    grasp_below_surface(looks.iter(), &frame.pose_to_work(&demo.grasp().pose), demo.grasp().width)
}

/// The demonstration's own approach frames, labelled the same way (the baseline dataset).
fn demonstration_dataset(options: &VisionOptions, demo: &DemoSource, robot: &RobotFrames) -> anyhow::Result<DatasetSummary> {
    let wall = Instant::now();
    let (frames, intrinsics) = demo_frames(demo, robot)?;
    let below = below_surface(&frames, demo);
    let margin = occlusion_margin(below);
    let mut meta = dataset_meta(demo, DatasetMethod::Demonstration, options.seed, &intrinsics);
    meta.insert("occlusion_margin".into(), format!("{margin:.4}"));
    meta.insert("grasp_below_surface".into(), below.map(|b| format!("{b:.5}")).unwrap_or_else(|| "null".into()));
    let session_meta = BTreeMap::from([
        ("scene".to_string(), demo.scene.clone()),
        ("seed".to_string(), demo.seed.to_string()),
        ("kind".to_string(), "vision_dataset".to_string()),
    ]);
    let writer = DatasetWriter::create(&options.out, &session_meta, &meta, options.overwrite, frames[0].time, &intrinsics)?;
    let bar = progress_bar(options.progress, frames.len().min(options.images), "demonstration frames");
    let (width, height) = (intrinsics.width as u32, intrinsics.height as u32);
    let (context, mut committed) = (LabelContext::new(demo, margin), Committed::new(writer));
    for (index, frame) in frames.into_iter().take(options.images).enumerate() {
        committed.commit(context.label(index, frame.look, frame.rgb, width, height)?)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    committed.priors.describe(&mut meta);
    let (path, counts) = finish_dataset(committed.writer, meta, below, false)?;
    summary(path, DatasetMethod::Demonstration, counts, wall, 0.0, 0.0, below, false)
}
