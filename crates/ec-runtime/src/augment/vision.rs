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
    drive_funnel, finger_yaw, funnel, grasp_below_surface, grasped_surface, knob_top, label_with_margin, occlusion_margin, part_footprint, roll_centre_within,
    surface_offset, upper_median, ApproachFrame, DepthYawParams, FunnelError, FunnelObserver, FunnelParams, GraspLabel, KnobPrior, YawCue, YawPrior,
    MIN_ELONGATION,
};
use ec_control::{run, ArmEndEffector, Eye, Hold, ImpedanceGains, Intrinsics, JointMove, JointVector, Look, Plant, RunLimits};
use serde_json::{json, Value};

use ec_rig::demo_file;
use ec_rig::frames::RobotFrames;
use ec_rig::recorder::{TOPIC_CALIBRATION, TOPIC_DEPTH, TOPIC_RGB, TOPIC_STATE};
use ec_rig::rig::SimRig;
use ec_rig::sidecar::{SessionConfig, SimSession};

use super::dataset::{dataset_meta, finish_dataset, summary, DatasetMethod, DatasetSummary, DatasetWriter, Job};
use super::demonstration::{self, DemoSource};

#[derive(Debug, thiserror::Error)]
pub enum VisionDatasetError {
    #[error("{path}: the demonstration has no camera frames on {TOPIC_RGB} to label (the baseline dataset is its approach frames)")]
    NoFrames { path: PathBuf },
    #[error("--images must be at least 1 (got 0)")]
    NoImages,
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

/// Pairs (cue yaw, demonstrated finger yaw) from the labelled frames for each yaw cue, in the
/// demonstrated approach's frame, for the [`YawPrior`] the grasp's depth geometry needs: which
/// cue shows the grasp's yaw, and where the fingers sit relative to it, is learned from the
/// demonstration, not assumed.
struct PriorSamples {
    frame: ApproachFrame,
    edges: Vec<(f64, f64)>,
    axes: Vec<(f64, f64)>,
    /// The grasped part's elongation on every visible frame that showed it.
    elongations: Vec<f64>,
    /// (the knob's top, the labelled grasp) and (the middle of the part's footprint, the grasp).
    knobs: Vec<(nalgebra::Point3<f64>, nalgebra::Point3<f64>)>,
    bars: Vec<(nalgebra::Point3<f64>, nalgebra::Point3<f64>)>,
    /// The part's length on the frames that showed it whole.
    lengths: Vec<f64>,
    tried: usize,
}

impl PriorSamples {
    fn new(demo: &DemoSource) -> Self {
        let frame = ApproachFrame::of_grasp(&demo.grasp().pose);
        Self { frame, edges: Vec::new(), axes: Vec::new(), elongations: Vec::new(), knobs: Vec::new(), bars: Vec::new(), lengths: Vec::new(), tried: 0 }
    }

    fn add(&mut self, look: &Look, label: &GraspLabel, demo: &DemoSource) {
        if !label.visible {
            return;
        }
        self.tried += 1;
        let look = self.frame.look(look);
        let grasp_pose = self.frame.pose_to_work(&demo.grasp().pose);
        let grasp = nalgebra::Point3::from(grasp_pose.translation.vector);
        let (width, params) = (demo.grasp().width, DepthYawParams::default());
        let finger = finger_yaw(&(grasp_pose.rotation * nalgebra::Vector3::y()));
        if let Some(k) = knob_top(&look, &grasp, width, &params) {
            self.knobs.push((k.top, grasp));
        }
        if let Some(f) = part_footprint(&look, &grasp, width, &params) {
            self.bars.push((f.grasp_point(&grasp, None), grasp));
            if !f.clipped {
                self.lengths.push(f.length());
            }
            self.elongations.push(f.elongation);
            if f.believable(&params) {
                self.axes.push((f.axis_yaw, finger));
            }
        }
        if let Some(m) = YawCue::Edges.measure(&look, &grasp, width, &params).filter(|m| m.believable) {
            self.edges.push((m.edge_yaw, finger));
        }
    }

    /// The cue: the grasped part's own axis where it has one on most frames (a handle bar), else
    /// the edges around it (a knob on a lock).
    fn cue(&self) -> YawCue {
        let mut elongations = self.elongations.clone();
        match upper_median(&mut elongations) {
            Some(e) if e >= MIN_ELONGATION => YawCue::PartAxis,
            _ => YawCue::Edges,
        }
    }

    /// Into the dataset's description: `yaw_prior` (JSON, or null) and how many frames it used.
    fn describe(&self, meta: &mut BTreeMap<String, String>) {
        let cue = self.cue();
        let prior = YawPrior::learn(cue, if cue == YawCue::PartAxis { &self.axes } else { &self.edges });
        meta.insert("yaw_prior".into(), prior.map(|p| json!(p).to_string()).unwrap_or_else(|| "null".into()));
        meta.insert("yaw_prior_tried".into(), self.tried.to_string());
        let knob = match cue {
            YawCue::PartAxis => KnobPrior::learn(&self.bars).map(|k| KnobPrior { length: upper_median(&mut self.lengths.clone()), ..k }),
            YawCue::Edges => KnobPrior::learn(&self.knobs),
        };
        meta.insert("knob_prior".into(), knob.map(|p| json!(p).to_string()).unwrap_or_else(|| "null".into()));
    }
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

/// Watches the funnel and hands its looks on to the labeller thread as they come: labelling,
/// the priors and the frame's copy then overlap the next leg and render.
struct FunnelCapture {
    looks: std::sync::mpsc::SyncSender<(usize, Look, Vec<u8>, u32, u32)>,
    bar: indicatif::ProgressBar,
    /// Largest applied force along the funnel (N): it touches nothing.
    max_force: f64,
    front: Option<ec_augment::vision::SurfacePlane>,
    /// The labeller stopped (writing the dataset failed).
    error: Option<anyhow::Error>,
}

/// Labels and writes the looks in order (the dataset is the same as labelling them in the loop).
struct Labeller<'d> {
    demo: &'d DemoSource,
    margin: f64,
    writer: DatasetWriter,
    /// The grasp's depth below the visible surface, per positive frame.
    offsets: Vec<f64>,
    priors: PriorSamples,
}

impl Labeller<'_> {
    fn label(&mut self, index: usize, look: Look, rgb: Vec<u8>, width: u32, height: u32) -> anyhow::Result<()> {
        let demo = self.demo;
        let label = label_with_margin(&look.camera_pose, &look.intrinsics, &demo.grasp().pose, demo.grasp().width, Some(&look.depth), self.margin);
        if label.visible {
            if let Some(offset) = surface_offset(&self.priors.frame.look(&look), &label) {
                self.offsets.push(offset);
            }
        }
        self.priors.add(&look, &label, demo);
        let job = Job { index, time: look.time, width, height, rgb, depth: look.depth, label, camera_pose: look.camera_pose };
        self.writer.send(job)
    }
}

impl FunnelObserver<ArmEndEffector<'_, SimRig<'_>>> for FunnelCapture {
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
        if self.looks.send((index, look, rgb, frame.width, frame.height)).is_err() {
            return Err(self.fail(anyhow::anyhow!("the dataset labeller stopped")));
        }
        self.bar.inc(1);
        Ok(())
    }
}

impl FunnelCapture {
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
    let mut labeller = Labeller { demo, margin, writer, offsets: Vec::new(), priors: PriorSamples::new(demo) };
    // A few looks in flight at most: the labeller keeps up with the renders, and memory stays bounded.
    let (looks, arriving) = std::sync::mpsc::sync_channel(4);
    let mut capture = FunnelCapture { looks, bar: progress_bar(options.progress, points.len(), "funnel"), max_force: 0.0, front, error: None };
    let (driven, labelled) = std::thread::scope(|scope| {
        let labelling = scope.spawn(move || -> anyhow::Result<Labeller> {
            for (index, look, rgb, width, height) in arriving {
                labeller.label(index, look, rgb, width, height)?;
            }
            Ok(labeller)
        });
        let driven = drive_funnel(&mut hand, &points, open, &mut capture);
        drop(std::mem::replace(&mut capture.looks, std::sync::mpsc::sync_channel(1).0));
        (driven, labelling.join())
    });
    let labeller = match labelled {
        Ok(Ok(l)) => l,
        Ok(Err(e)) => return Err(e),
        Err(_) => anyhow::bail!("the dataset labeller panicked"),
    };
    let stopped = match driven {
        Ok(()) => false,
        Err(_) if capture.error.is_some() => return Err(capture.error.take().expect("checked")),
        Err(FunnelError::ToStart(e)) => return Err(anyhow::Error::new(e).context("moving to the funnel's start")),
        Err(_) if ec_rig::interrupt::requested() => true,
        Err(e) => return Err(e.into()),
    };
    let FunnelCapture { bar, max_force, .. } = capture;
    let Labeller { writer, mut offsets, priors, .. } = labeller;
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
    let mut writer = DatasetWriter::create(&options.out, &session_meta, &meta, options.overwrite, frames[0].time, &intrinsics)?;
    let bar = progress_bar(options.progress, frames.len().min(options.images), "demonstration frames");
    let (width, height) = (intrinsics.width as u32, intrinsics.height as u32);
    let mut priors = PriorSamples::new(demo);
    for (index, frame) in frames.into_iter().take(options.images).enumerate() {
        let look = frame.look;
        let label = label_with_margin(&look.camera_pose, &intrinsics, &demo.grasp().pose, demo.grasp().width, Some(&look.depth), margin);
        priors.add(&look, &label, demo);
        writer.send(Job { index, time: frame.time, width, height, rgb: frame.rgb, depth: look.depth, label, camera_pose: look.camera_pose })?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    priors.describe(&mut meta);
    let (path, counts) = finish_dataset(writer, meta, below, false)?;
    summary(path, DatasetMethod::Demonstration, counts, wall, 0.0, 0.0, below, false)
}
