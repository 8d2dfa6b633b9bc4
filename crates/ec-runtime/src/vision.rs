//! Vision augmentation through the real loop (`ec augment vision`): the robot drives its wrist
//! camera along the funnel of `ec_augment::vision` around the demonstrated grasp pose, the sidecar
//! renders every frame, and each frame is labelled from forward kinematics and the intrinsics
//! alone. Also the baseline dataset: the demonstration's own approach frames, labelled the same
//! way. The file format is `docs/vision-dataset.md`.
//!
//! Encoding (PNG) and writing happen on a second thread, so the sidecar renders the next frame
//! while this one is compressed (the two processes use both cores).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::Instant;

use anyhow::Context;
use base64::Engine;
use ec_augment::vision::{
    depth_yaw, finger_yaw, funnel, knob_top, label, label_with_margin, surface_offset, DepthYawParams, FunnelParams, GraspLabel, KnobPrior, LabelReason,
    Timestamp, YawPrior, OCCLUSION_MARGIN,
};
use ec_control::{run, ArmEndEffector, Eye, FollowSetpoint, Hold, ImpedanceGains, Intrinsics, JointMove, JointVector, Look, Plant, PoseMove, RunLimits};
use nalgebra::{Isometry3, Vector6};
use serde::Serialize;
use serde_json::{json, Value};

use ec_rig::demo_file::{MARKER_APPROACH_START, MARKER_GRASP_CLOSED};
use ec_rig::demo_file::{self, DemoFile};
use ec_rig::rig::SimRig;
use ec_rig::frames::{RobotFrames, BASE_FRAME, CAMERA_FRAME};
use ec_rig::images::{self, BoxAnnotation, DEPTH_SCALE};
use ec_rig::recorder::{RecordOptions, Recorder, TOPIC_CALIBRATION, TOPIC_DEPTH, TOPIC_RGB, TOPIC_STATE};
use ec_rig::sidecar::{SessionConfig, SimSession};

pub const TOPIC_LABEL: &str = "/dataset/label";
pub const DATASET_FORMAT: &str = "ec-vision-dataset/1";
const SCHEMA_LABEL: &str = r#"{"title":"ec.GraspLabel","description":"The grasp label of one frame, from kinematics and intrinsics only (docs/vision-dataset.md): box [x1,y1,x2,y2] px of the square of side grasp_width around the grasp position, centre px, yaw rad (finger axis in the camera frame, modulo pi), depth m, visible/reason.","type":"object","properties":{"timestamp":{"type":"object"},"index":{"type":"integer"},"visible":{"type":"boolean"},"reason":{"type":"string"},"box":{},"center":{},"yaw":{"type":"number"},"depth":{"type":"number"},"corners":{}}}"#;

#[derive(Debug, thiserror::Error)]
pub enum VisionDatasetError {
    #[error("{path}: no '{marker}' marker: the demonstration has no grasp to augment around (record one with `ec demo record`)")]
    NoGraspMarker { path: PathBuf, marker: &'static str },
    #[error("{path}: no scene in the 'ec.session' metadata; is this a demonstration file?")]
    NoScene { path: PathBuf },
    #[error("{path}: the demonstration has no camera frames on {TOPIC_RGB} to label (the baseline dataset is its approach frames)")]
    NoFrames { path: PathBuf },
    #[error("--images must be at least 1 (got 0)")]
    NoImages,
}

/// What vision augmentation needs from a demonstration (what a real robot recorded).
#[derive(Debug, Clone)]
pub struct GraspDemo {
    pub path: PathBuf,
    pub scene: String,
    pub seed: u64,
    pub approach_q: Option<JointVector>,
    pub open_width: f64,
    /// The last TCP pose before the gripper closed, and the width it closed to.
    pub grasp_pose: Isometry3<f64>,
    pub grasp_width: f64,
    pub file: DemoFile,
}

/// Reads the grasp of a demonstration: the last end-effector pose before the gripper closes.
pub fn load_grasp_demo(path: &Path) -> anyhow::Result<GraspDemo> {
    let file = demo_file::read(path)?;
    let session = file.metadata.get("ec.session");
    let scene = session.and_then(|m| m.get("scene")).cloned().ok_or_else(|| VisionDatasetError::NoScene { path: path.into() })?;
    let seed = session.and_then(|m| m.get("seed")).and_then(|s| s.parse().ok()).unwrap_or(0);
    let closed = *file.markers.get(MARKER_GRASP_CLOSED).ok_or(VisionDatasetError::NoGraspMarker { path: path.into(), marker: MARKER_GRASP_CLOSED })?;
    let samples = &file.all.samples;
    let closed_sample = samples
        .iter()
        .find(|s| s.time >= closed - 1e-9)
        .or(samples.last())
        .ok_or(VisionDatasetError::NoGraspMarker { path: path.into(), marker: MARKER_GRASP_CLOSED })?;
    // The gripper starts closing where its width starts to fall from the approach opening.
    let open_width = samples.iter().filter(|s| s.time <= closed).map(|s| s.gripper_width).fold(0.0, f64::max);
    let before_close = samples.iter().rev().filter(|s| s.time <= closed).find(|s| s.gripper_width >= open_width - 1e-3).unwrap_or(closed_sample);
    let approach_q = file.markers.get(MARKER_APPROACH_START).and_then(|&t| crate::contact::joint_state_at(path, t).ok());
    Ok(GraspDemo { path: path.into(), scene, seed, approach_q, open_width, grasp_pose: before_close.pose, grasp_width: closed_sample.gripper_width, file })
}

fn q_of(v: &Value) -> Option<JointVector> {
    let q: Vec<f64> = v.get("q")?.as_array()?.iter().filter_map(|x| x.as_f64()).collect();
    (q.len() == 7).then(|| JointVector::from_column_slice(&q))
}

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetMethod {
    Augmented,
    Demonstration,
}

impl DatasetMethod {
    pub fn name(self) -> &'static str {
        match self {
            DatasetMethod::Augmented => "augmented",
            DatasetMethod::Demonstration => "demonstration",
        }
    }
}

/// What `ec augment vision` reports.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    pub out: PathBuf,
    pub kind: &'static str,
    pub images: usize,
    pub positives: usize,
    pub out_of_view: usize,
    pub occluded: usize,
    pub wall_s: f64,
    pub sim_s: f64,
    pub images_per_s: f64,
    /// Largest external force on the wrist while capturing (N): the funnel touches nothing.
    pub max_force_n: f64,
    pub megabytes: f64,
    pub mb_per_1000_images: f64,
    pub grasp_below_surface_m: Option<f64>,
    pub interrupted: bool,
}

/// One frame for the writer thread.
struct Job {
    index: usize,
    time: f64,
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    label: GraspLabel,
    camera_pose: Isometry3<f64>,
}

#[derive(Default)]
struct Counts {
    images: usize,
    positives: usize,
    out_of_view: usize,
    occluded: usize,
}

/// The dataset MCAP being written on its own thread.
struct DatasetWriter {
    tx: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<anyhow::Result<(Recorder, Counts)>>>,
}

impl DatasetWriter {
    /// `meta` is written at once as well as at the end (the last record wins): a dataset cut
    /// short by Ctrl-C is finished by the recorder with what it holds and still loads.
    fn create(
        path: &Path,
        session_meta: &BTreeMap<String, String>,
        meta: &BTreeMap<String, String>,
        overwrite: bool,
        time: f64,
        intrinsics: &Intrinsics,
    ) -> anyhow::Result<Self> {
        let mut recorder = Recorder::create_with(path, session_meta, RecordOptions { overwrite })?;
        let mut provisional = meta.clone();
        provisional.insert("interrupted".into(), "true".into());
        recorder.metadata("dataset", &provisional)?;
        images::add_image_topics(&mut recorder)?;
        recorder.add_topic(TOPIC_LABEL, "ec.GraspLabel", SCHEMA_LABEL)?;
        recorder.calibration_once(time, CAMERA_FRAME, intrinsics)?;
        // A few frames of slack: rendering and encoding overlap without unbounded memory.
        let (tx, rx) = sync_channel::<Job>(8);
        let handle = std::thread::Builder::new().name("dataset-writer".into()).spawn(move || write_jobs(recorder, rx))?;
        Ok(Self { tx: Some(tx), handle: Some(handle) })
    }

    fn send(&mut self, job: Job) -> anyhow::Result<()> {
        if let Some(tx) = &self.tx {
            if tx.send(job).is_ok() {
                return Ok(());
            }
        }
        // The writer stopped: its error says why.
        self.tx = None;
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(Err(e))) => Err(e),
            _ => anyhow::bail!("the dataset writer stopped"),
        }
    }

    fn finish(mut self) -> anyhow::Result<(Recorder, Counts)> {
        self.tx = None;
        let handle = self.handle.take().context("the dataset writer already stopped")?;
        handle.join().map_err(|_| anyhow::anyhow!("the dataset writer panicked"))?
    }
}

fn write_jobs(mut recorder: Recorder, rx: Receiver<Job>) -> anyhow::Result<(Recorder, Counts)> {
    let mut counts = Counts::default();
    for job in rx {
        let rgb = images::png_rgb(job.width, job.height, &job.rgb)?;
        let depth = images::png_depth(job.width, job.height, &job.depth)?;
        recorder.json(images::TOPIC_IMAGE, job.time, &images::compressed_image(job.time, CAMERA_FRAME, "png", &rgb))?;
        recorder.json(images::TOPIC_DEPTH_PNG, job.time, &images::compressed_image(job.time, CAMERA_FRAME, "png", &depth))?;
        recorder.json(images::TOPIC_CAMERA_POSE, job.time, &images::pose_in_frame(job.time, BASE_FRAME, &job.camera_pose))?;
        let label = &job.label;
        let boxes: Vec<BoxAnnotation> = match (label.visible, label.bbox) {
            (true, Some(b)) => vec![BoxAnnotation {
                corners: images::box_corners(&b),
                caption: format!("grasp, yaw {:.0}°", label.yaw.to_degrees()),
                color: [0.1, 0.9, 0.2, 1.0],
            }],
            _ => Vec::new(),
        };
        recorder.json(images::TOPIC_ANNOTATIONS, job.time, &images::annotations(job.time, &boxes))?;
        let mut label = job.label;
        label.index = job.index;
        label.timestamp = Timestamp::from_seconds(job.time);
        recorder.json(TOPIC_LABEL, job.time, &serde_json::to_value(&label)?)?;
        counts.images += 1;
        match label.reason {
            LabelReason::Visible => counts.positives += 1,
            LabelReason::Occluded => counts.occluded += 1,
            LabelReason::OutOfView => counts.out_of_view += 1,
        }
    }
    Ok((recorder, counts))
}

fn finish_dataset(writer: DatasetWriter, mut meta: BTreeMap<String, String>, below: Option<f64>, interrupted: bool) -> anyhow::Result<(PathBuf, Counts)> {
    let (mut recorder, counts) = writer.finish()?;
    meta.insert("images".into(), counts.images.to_string());
    meta.insert("positives".into(), counts.positives.to_string());
    meta.insert("grasp_below_surface".into(), below.map(|b| format!("{b:.5}")).unwrap_or_else(|| "null".into()));
    meta.insert("interrupted".into(), interrupted.to_string());
    recorder.metadata("dataset", &meta)?;
    let path = recorder.finish()?;
    Ok((path, counts))
}

/// Pairs (dominant edge yaw, demonstrated finger yaw) from the labelled frames, for the
/// [`YawPrior`] the grasp's depth geometry needs: where the fingers sit relative to the part's
/// edges is learned from the demonstration, not assumed.
#[derive(Default)]
struct PriorSamples {
    pairs: Vec<(f64, f64)>,
    knobs: Vec<(nalgebra::Point3<f64>, nalgebra::Point3<f64>)>,
    tried: usize,
}

impl PriorSamples {
    fn add(&mut self, look: &Look, label: &GraspLabel, demo: &GraspDemo) {
        if !label.visible {
            return;
        }
        self.tried += 1;
        let grasp = nalgebra::Point3::from(demo.grasp_pose.translation.vector);
        if let Some(k) = knob_top(look, &grasp, demo.grasp_width, &DepthYawParams::default()) {
            self.knobs.push((k.top, grasp));
        }
        if let Some(m) = depth_yaw(look, &grasp, demo.grasp_width, &DepthYawParams::default()).filter(|m| m.believable) {
            self.pairs.push((m.edge_yaw, finger_yaw(&(demo.grasp_pose.rotation * nalgebra::Vector3::y()))));
        }
    }

    /// Into the dataset's description: `yaw_prior` (JSON, or null) and how many frames it used.
    fn describe(&self, meta: &mut BTreeMap<String, String>) {
        let prior = YawPrior::learn(&self.pairs);
        meta.insert("yaw_prior".into(), prior.map(|p| json!(p).to_string()).unwrap_or_else(|| "null".into()));
        meta.insert("yaw_prior_tried".into(), self.tried.to_string());
        let knob = KnobPrior::learn(&self.knobs);
        meta.insert("knob_prior".into(), knob.map(|p| json!(p).to_string()).unwrap_or_else(|| "null".into()));
    }
}

fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    Some(values[values.len() / 2])
}

fn dataset_meta(demo: &GraspDemo, kind: DatasetMethod, seed: u64, frame: &Intrinsics) -> BTreeMap<String, String> {
    let p = &demo.grasp_pose;
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    BTreeMap::from([
        ("format".into(), DATASET_FORMAT.into()),
        ("kind".into(), kind.name().into()),
        ("demo".into(), demo.path.display().to_string()),
        ("scene".into(), demo.scene.clone()),
        ("scene_seed".into(), demo.seed.to_string()),
        ("width".into(), frame.width.to_string()),
        ("height".into(), frame.height.to_string()),
        ("fx".into(), frame.fx.to_string()),
        ("fy".into(), frame.fy.to_string()),
        ("cx".into(), frame.cx.to_string()),
        ("cy".into(), frame.cy.to_string()),
        ("depth_scale".into(), DEPTH_SCALE.to_string()),
        ("grasp_width".into(), format!("{:.5}", demo.grasp_width)),
        ("grasp_pose".into(), json!([t.x, t.y, t.z, q.w, q.i, q.j, q.k]).to_string()),
        ("seed".into(), seed.to_string()),
    ])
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
    let demo = load_grasp_demo(&options.demo)?;
    let robot = RobotFrames::load(&options.urdf)?;
    match options.method {
        DatasetMethod::Augmented => augmented_dataset(options, &demo, &robot),
        DatasetMethod::Demonstration => demonstration_dataset(options, &demo, &robot),
    }
}

fn augmented_dataset(options: &VisionOptions, demo: &GraspDemo, robot: &RobotFrames) -> anyhow::Result<DatasetSummary> {
    let wall = Instant::now();
    let session = SessionConfig { scene: demo.scene.clone(), seed: demo.seed, urdf: options.urdf.clone(), ..SessionConfig::default() };
    let mut sim = SimSession::start(&session)?;
    let open = demo.open_width.max(0.04);
    if let Some(q) = demo.approach_q {
        run(&mut sim, &mut JointMove::new(q, 1.0, open), RunLimits::seconds(20.0, 0.001), |_, _| Ok(()))
            .context("moving to the demonstration's approach start")?;
    }
    let seeing = SimRig::new(sim).with_eyes(robot);
    let mut hand = ArmEndEffector::new(seeing, &robot.model, robot.end_effector(), ImpedanceGains::default());
    if let Some(q) = demo.approach_q {
        hand.set_posture(q);
    }
    let t0 = hand.state().time;
    // One look where we are: the intrinsics, and the camera's place on the hand.
    let first = look_now(&mut hand, open)?;
    let camera_in_tcp = hand.state().pose.inverse() * first.camera_pose;
    let intrinsics = first.intrinsics;
    // The grasp's depth below the part's visible top, from the demonstration's frames (when it
    // has any), sets the occlusion margin; else it is measured on the funnel's own frames.
    let demo_below = demo_frames(demo, robot).ok().and_then(|(frames, _)| demo_surface_offset(demo, &frames));
    let margin = occlusion_margin(demo_below);
    let params = FunnelParams { images: options.images, seed: options.seed, target_width: demo.grasp_width, ..FunnelParams::default() };
    let points = funnel(&demo.grasp_pose, &camera_in_tcp, &intrinsics, &params)?;
    let mut meta = dataset_meta(demo, DatasetMethod::Augmented, options.seed, &intrinsics);
    meta.insert("occlusion_margin".into(), format!("{margin:.4}"));
    meta.insert("grasp_below_surface".into(), demo_below.map(|b| format!("{b:.5}")).unwrap_or_else(|| "null".into()));
    let mut session_meta = BTreeMap::from([("scene".to_string(), demo.scene.clone()), ("seed".to_string(), demo.seed.to_string())]);
    session_meta.insert("kind".into(), "vision_dataset".into());
    let mut writer = DatasetWriter::create(&options.out, &session_meta, &meta, options.overwrite, first.time, &intrinsics)?;

    let mut to_start = PoseMove::new(points[0].tcp, 0.25, open);
    run(&mut hand, &mut to_start, RunLimits::seconds(30.0, 0.001), |_, _| interrupted()).context("moving to the funnel's start")?;
    let bar = progress_bar(options.progress, points.len(), "funnel");
    let mut offsets = Vec::new();
    let mut priors = PriorSamples::default();
    let mut max_force: f64 = 0.0;
    let mut previous = points[0].tcp;
    let mut previous_time = points[0].time;
    let mut stopped = false;
    for (index, point) in points.iter().enumerate() {
        let duration = (point.time - previous_time).max(hand.dt());
        let (from, to) = (previous, point.tcp);
        let mut leg = FollowSetpoint::new(duration, open, 20.0, move |t: f64| {
            let s = (t / duration).clamp(0.0, 1.0);
            (from.lerp_slerp(&to, s), Vector6::zeros())
        });
        let ticks = ((duration / hand.dt()).round() as u64).max(1);
        let mut watch = |p: &ArmEndEffector<SimRig>, _: &ec_control::EeCommand| {
            max_force = max_force.max(p.state().applied.fixed_rows::<3>(0).norm());
            interrupted()
        };
        let leg_result = (|| -> anyhow::Result<Look> {
            if ticks > 1 {
                run(&mut hand, &mut leg, RunLimits { max_ticks: ticks - 1 }, &mut watch)?;
            }
            hand.inner_mut().request_look(false);
            run(&mut hand, &mut leg, RunLimits { max_ticks: 1 }, &mut watch)?;
            hand.inner_mut().take_look().context("a requested look rendered no frame")
        })();
        let look = match leg_result {
            Ok(look) => look,
            Err(_) if ec_rig::interrupt::requested() => {
                stopped = true;
                break;
            }
            Err(e) => return Err(e.context(format!("capturing funnel frame {index}"))),
        };
        previous = point.tcp;
        previous_time = point.time;
        let frame = hand.inner().last_frame().context("no frame")?;
        let label = label_with_margin(&look.camera_pose, &look.intrinsics, &demo.grasp_pose, demo.grasp_width, Some(&look.depth), margin);
        if label.visible {
            if let Some(offset) = surface_offset(&look, &label) {
                offsets.push(offset);
            }
        }
        priors.add(&look, &label, demo);
        writer.send(Job {
            index,
            time: look.time,
            width: frame.width,
            height: frame.height,
            rgb: frame.rgb[..(frame.width * frame.height * 3) as usize].to_vec(),
            depth: look.depth,
            label,
            camera_pose: look.camera_pose,
        })?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let sim_s = hand.state().time - t0;
    hand.into_inner().into_sim().shutdown()?;
    let below = demo_below.or_else(|| median(&mut offsets));
    priors.describe(&mut meta);
    let (path, counts) = finish_dataset(writer, meta, below, stopped)?;
    summary(path, DatasetMethod::Augmented, counts, wall, sim_s, max_force, below, stopped)
}

#[allow(clippy::too_many_arguments)]
fn summary(
    path: PathBuf,
    kind: DatasetMethod,
    counts: Counts,
    wall: Instant,
    sim_s: f64,
    max_force: f64,
    below: Option<f64>,
    interrupted: bool,
) -> anyhow::Result<DatasetSummary> {
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0) as f64;
    let wall_s = wall.elapsed().as_secs_f64();
    let megabytes = bytes / 1e6;
    Ok(DatasetSummary {
        out: path,
        kind: kind.name(),
        images: counts.images,
        positives: counts.positives,
        out_of_view: counts.out_of_view,
        occluded: counts.occluded,
        wall_s,
        sim_s,
        images_per_s: counts.images as f64 / wall_s.max(1e-9),
        max_force_n: max_force,
        megabytes,
        mb_per_1000_images: if counts.images > 0 { megabytes * 1000.0 / counts.images as f64 } else { 0.0 },
        grasp_below_surface_m: below,
        interrupted,
    })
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
    let mut hold = Hold::new(pose, 0.001, width, 20.0);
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
fn demo_frames(demo: &GraspDemo, robot: &RobotFrames) -> anyhow::Result<(Vec<DemoFrame>, Intrinsics)> {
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
                if let Some(q) = q_of(&v) {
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

/// How far the grasp position lies below the surface the camera sees at the box centre, from
/// the demonstration's own frames where the square is in view (labelled without the occlusion
/// test, which needs this very number).
fn demo_surface_offset(demo: &GraspDemo, frames: &[DemoFrame]) -> Option<f64> {
    let mut offsets: Vec<f64> = frames
        .iter()
        .filter_map(|f| {
            let l = label(&f.look.camera_pose, &f.look.intrinsics, &demo.grasp_pose, demo.grasp_width, None);
            surface_offset(&f.look, &l)
        })
        .collect();
    median(&mut offsets)
}

/// The occlusion margin of the labels: the part's own top may lie this far in front of the
/// grasp position.
fn occlusion_margin(below_surface: Option<f64>) -> f64 {
    OCCLUSION_MARGIN + below_surface.unwrap_or(0.0).max(0.0)
}

/// The demonstration's own approach frames, labelled the same way (the baseline dataset).
fn demonstration_dataset(options: &VisionOptions, demo: &GraspDemo, robot: &RobotFrames) -> anyhow::Result<DatasetSummary> {
    let wall = Instant::now();
    let (frames, intrinsics) = demo_frames(demo, robot)?;
    let below = demo_surface_offset(demo, &frames);
    let margin = occlusion_margin(below);
    let mut meta = dataset_meta(demo, DatasetMethod::Demonstration, options.seed, &intrinsics);
    meta.insert("occlusion_margin".into(), format!("{margin:.4}"));
    meta.insert("grasp_below_surface".into(), below.map(|b| format!("{b:.5}")).unwrap_or_else(|| "null".into()));
    let session_meta = BTreeMap::from([
        ("scene".to_string(), demo.scene.clone()),
        ("seed".to_string(), demo.seed.to_string()),
        ("kind".to_string(), "vision_dataset".to_string()),
    ]);
    let mut writer = DatasetWriter::create(&options.out, &session_meta, &meta, options.overwrite, frames[0].time, &intrinsics)?;
    let bar = progress_bar(options.progress, frames.len().min(options.images), "demonstration frames");
    let (width, height) = (intrinsics.width as u32, intrinsics.height as u32);
    let mut priors = PriorSamples::default();
    for (index, frame) in frames.into_iter().take(options.images).enumerate() {
        let look = frame.look;
        let label = label_with_margin(&look.camera_pose, &intrinsics, &demo.grasp_pose, demo.grasp_width, Some(&look.depth), margin);
        priors.add(&look, &label, demo);
        writer.send(Job { index, time: frame.time, width, height, rgb: frame.rgb, depth: look.depth, label, camera_pose: look.camera_pose })?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    priors.describe(&mut meta);
    let (path, counts) = finish_dataset(writer, meta, below, false)?;
    summary(path, DatasetMethod::Demonstration, counts, wall, 0.0, 0.0, below, false)
}

/// What the runtime needs to know about a trained detector, written next to it as
/// `<model>.json` by `ec train detector` (the weights file itself is for Python).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ModelCard {
    pub model: String,
    pub config: String,
    /// The training dataset's kind: `augmented` (the funnel) or `demonstration` (the baseline).
    pub method: String,
    pub dataset: String,
    pub scene: String,
    /// The demonstrated gripper width the labels used (m).
    pub grasp_width: f64,
    /// How far the grasp position lies below the surface seen at the box centre (m).
    pub grasp_below_surface: f64,
    /// Where the finger axis lies relative to the part's dominant edges, learned on the
    /// dataset's labelled frames (absent for datasets made before it existed, or where no frame's
    /// depth geometry was believable: the grasp then takes the yaw head's yaw).
    #[serde(default)]
    pub yaw_prior: Option<YawPrior>,
    /// How far the grasp lies below the knob's top, learned likewise (absent: no refinement).
    #[serde(default)]
    pub knob_prior: Option<KnobPrior>,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelCardError {
    #[error("{path}: no model card (train the model with `ec train detector`, which writes it)")]
    Missing { path: PathBuf },
    #[error("{path}: not a model card: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: not a dataset of `ec augment vision` (no 'dataset' metadata with {field})")]
    NotADataset { path: PathBuf, field: &'static str },
}

impl ModelCard {
    pub fn path_for(model: &Path) -> PathBuf {
        let mut name = model.as_os_str().to_os_string();
        name.push(".json");
        PathBuf::from(name)
    }

    /// Writes the card of `model`, trained on `dataset` with `config`.
    pub fn write_for(model: &Path, dataset: &Path, config: &str) -> anyhow::Result<PathBuf> {
        // The dataset's description is written last, after the frames.
        let mut reader = ec_rig::recording::Reader::open(dataset)?;
        for message in reader.by_ref() {
            message?;
        }
        let meta = reader.metadata().get("dataset").cloned().unwrap_or_default();
        let get = |field: &'static str| meta.get(field).cloned().ok_or(ModelCardError::NotADataset { path: dataset.into(), field });
        let number = |field: &'static str| -> anyhow::Result<f64> { Ok(get(field)?.parse::<f64>().unwrap_or(0.0)) };
        let card = ModelCard {
            model: model.display().to_string(),
            config: config.into(),
            method: get("kind")?,
            dataset: dataset.display().to_string(),
            scene: get("scene")?,
            grasp_width: number("grasp_width")?,
            grasp_below_surface: number("grasp_below_surface")?,
            yaw_prior: meta.get("yaw_prior").and_then(|p| serde_json::from_str(p).ok()),
            knob_prior: meta.get("knob_prior").and_then(|p| serde_json::from_str(p).ok()),
        };
        let path = Self::path_for(model);
        std::fs::write(&path, serde_json::to_string_pretty(&card)? + "\n").with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }

    pub fn read_for(model: &Path) -> Result<Self, ModelCardError> {
        let path = Self::path_for(model);
        let text = std::fs::read_to_string(&path).map_err(|_| ModelCardError::Missing { path: path.clone() })?;
        serde_json::from_str(&text).map_err(|e| ModelCardError::Invalid { path, message: e.to_string() })
    }
}
