//! One grasp trial (Table I "Grasp"): the sidecar loads the detector, the robot starts at the
//! observation pose, the mechanism is moved by a seeded (dx, dy, dyaw) while the robot looks and
//! approaches, and `ec_augment::vision::execute_grasp` (detector + PBVS + search) grasps and lifts.
//! The judge reads only the simulator's truth; the policy never sees it.

use std::collections::BTreeMap;
use std::hash::Hasher;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use ec_augment::vision::{execute_grasp, finger_yaw, wrap_half_turn, GraspEstimate, GraspObserver, GraspOutcome, GraspParams, GraspPhase};
use ec_control::events::LowPass;
use ec_control::{run, ArmEndEffector, EeCommand, EventThresholds, ImpedanceGains, Interrupt, JointMove, Look, Plant, RunLimits};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use serde_json::json;

use ec_rig::frames::{RobotFrames, CAMERA_FRAME};
use ec_rig::images::{self, BoxAnnotation};
use ec_rig::messages::{mechanism_kind, pose_from_wire, PrivilegedState};
use ec_rig::rig::SimRig;
use ec_augment::demonstrator::MechanismTruth;
use ec_rig::recorder::{RecordOptions, Recorder};
use ec_rig::session::Fnv;
use ec_rig::sidecar::{SessionConfig, SimSession};
use crate::trials::{recording_path, scene_seed, Job, PolicyEntry, TrialResult, TrialsOptions, TOPIC_STEP, TOPIC_TRUTH};
use crate::vision::ModelCard;

/// Where every grasp trial starts: the TCP 0.5 m above the table in front of the robot, pointing
/// down, fingers across the robot's x axis (the camera sees about 0.55 × 0.4 m of table).
pub const OBSERVATION_TCP: [f64; 3] = [0.5, 0.0, 0.5];
/// The hook: the mechanism moves by up to this much (m, m, rad) during the first seconds.
pub const MOVE_RANGE: [f64; 3] = [0.04, 0.04, 0.35];
pub const MOVE_DURATION_S: f64 = 3.0;
/// A grasp counts as lifted when the knob rose this much along its lift joint (m).
pub const LIFTED_M: f64 = 0.005;
/// A grasp farther than these from the true grasp pose fails (m, rad): about half the depth of a
/// knob or handle bar.
pub const POSITION_TOLERANCE_M: f64 = 0.012;
/// 20°: the opening policy's adaptive controller turns a direction estimate 30° off onto the
/// mechanism's (measured in issue 6), so a grasp this far off still opens.
pub const YAW_TOLERANCE_RAD: f64 = 0.35;
/// The lift after closing (m): short, so a lock's knob stays in its vertical slot.
pub const LIFT_M: f64 = 0.02;

const SCHEMA_GRASP_PHASE: &str =
    r#"{"title":"ec.GraspPhase","description":"The visual grasp's phase from this time on, and each estimate (base frame).","type":"object"}"#;
const TOPIC_ESTIMATE: &str = "/grasp/estimate";

/// What a grasp trial adds to its result.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct GraspDetails {
    pub looks: usize,
    pub estimates: usize,
    pub searched: bool,
    /// The mechanism's motion during the approach (m, m, rad).
    pub moved: [f64; 3],
    /// At the moment the gripper started closing: TCP vs the true grasp pose.
    pub position_error_m: Option<f64>,
    /// TCP minus true grasp position (base frame, m), and the same for the estimate it went to.
    pub position_error_xyz: Option<[f64; 3]>,
    pub estimate_error_xyz: Option<[f64; 3]>,
    pub yaw_error_deg: Option<f64>,
    pub lifted_m: f64,
    pub detector_failures: u64,
    pub mean_inference_ms: f64,
    /// Looks with a believable depth-geometry yaw, jumps rejected, looks without a believable yaw.
    #[serde(default)]
    pub yaw_believable: usize,
    #[serde(default)]
    pub yaw_jumps_rejected: usize,
    #[serde(default)]
    pub yaw_unverified: usize,
    /// The parameters the grasp ran with.
    #[serde(default)]
    pub params: Option<GraspParams>,
}

/// The observation pose's joints: IK for [`OBSERVATION_TCP`] from the robot's ready pose.
pub fn observation_q(robot: &RobotFrames) -> anyhow::Result<ec_control::JointVector> {
    let ready = robot.model.joint_vector(&[
        0.0,
        -std::f64::consts::FRAC_PI_4,
        0.0,
        -3.0 * std::f64::consts::FRAC_PI_4,
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_4,
    ])?;
    let pose = Isometry3::from_parts(
        Translation3::new(OBSERVATION_TCP[0], OBSERVATION_TCP[1], OBSERVATION_TCP[2]),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    );
    let solution = robot.model.inverse_kinematics(&ready, robot.tcp, &pose, 0.04);
    anyhow::ensure!(solution.converged(), "no joint configuration reaches the observation pose {OBSERVATION_TCP:?}");
    Ok(solution.q)
}

/// The yaw between two grasp frames' finger axes (y) on the table plane, modulo π (rad, ≥ 0).
fn finger_yaw_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let yaw = |p: &Isometry3<f64>| finger_yaw(&(p.rotation * Vector3::y()));
    wrap_half_turn(yaw(a) - yaw(b)).abs()
}

struct Watch<'a> {
    robot: &'a RobotFrames,
    recorder: Option<Recorder>,
    record_every: u64,
    filter: LowPass<f64>,
    peak_force: f64,
    digest: Fnv,
    phase: Option<GraspPhase>,
    /// Truth and TCP when the gripper started closing.
    at_close: Option<(PrivilegedState, Isometry3<f64>)>,
    time_limit: f64,
    t0: f64,
    timed_out: bool,
    record_error: Option<String>,
    last_truth_step: u64,
}

type Hand<'m, 'r> = ArmEndEffector<'m, SimRig<'r>>;

impl Watch<'_> {
    fn record(&mut self, f: impl FnOnce(&mut Recorder) -> Result<(), ec_rig::recorder::RecordError>) -> Result<(), Interrupt> {
        let Some(rec) = self.recorder.as_mut() else { return Ok(()) };
        f(rec).map_err(|e| {
            self.record_error = Some(e.to_string());
            Interrupt(format!("recording failed: {e}"))
        })
    }
}

impl<'m, 'r> GraspObserver<Hand<'m, 'r>> for Watch<'_> {
    fn step(&mut self, plant: &Hand<'m, 'r>, _command: &EeCommand, _phase: GraspPhase) -> Result<(), Interrupt> {
        if ec_rig::interrupt::requested() {
            return Err(Interrupt("interrupted".into()));
        }
        let sim = plant.inner().sim();
        let raw = *sim.raw_state();
        self.digest.write_state(&raw);
        let force = plant.state().applied.fixed_rows::<3>(0).norm();
        self.peak_force = self.peak_force.max(self.filter.update(force, 0.001));
        if raw.time - self.t0 > self.time_limit {
            self.timed_out = true;
            return Err(Interrupt("time limit".into()));
        }
        let truth = sim.truth().copied();
        let (robot, every, last_truth) = (self.robot, self.record_every, self.last_truth_step);
        let mut new_truth_step = None;
        self.record(|rec| {
            if every > 0 && raw.step.is_multiple_of(every) {
                rec.tick(robot, raw.time - 0.001, &plant.last_command, &plant.last_safety, &raw, None)?;
            }
            if let Some(t) = truth.filter(|t| t.step != last_truth) {
                new_truth_step = Some(t.step);
                rec.json(TOPIC_TRUTH, t.time, &serde_json::to_value(t).unwrap_or_default())?;
            }
            Ok(())
        })?;
        if let Some(step) = new_truth_step {
            self.last_truth_step = step;
        }
        Ok(())
    }

    fn phase(&mut self, plant: &Hand<'m, 'r>, phase: GraspPhase) -> Result<(), Interrupt> {
        self.phase = Some(phase);
        let time = plant.state().time;
        if phase == GraspPhase::Close && self.at_close.is_none() {
            if let Some(t) = plant.inner().sim().truth() {
                self.at_close = Some((*t, plant.state().pose));
            }
        }
        let name = serde_json::to_value(phase).unwrap_or_default();
        self.record(|rec| rec.json(TOPIC_STEP, time, &json!({"timestamp": ec_rig::recorder::stamp(time), "phase": name})))
    }

    fn look(&mut self, plant: &Hand<'m, 'r>, look: &Look, estimate: Option<&GraspEstimate>) -> Result<(), Interrupt> {
        let Some(frame) = plant.inner().last_frame() else { return Ok(()) };
        let mut boxes: Vec<BoxAnnotation> = look
            .detections
            .iter()
            .map(|d| BoxAnnotation {
                corners: images::box_corners(&d.bbox),
                caption: format!("{:.2} yaw {:.0}°", d.score, d.yaw().to_degrees()),
                color: if d.score >= 0.5 { [1.0, 0.2, 0.2, 1.0] } else { [1.0, 0.8, 0.2, 0.8] },
            })
            .collect();
        boxes.truncate(3);
        let time = look.time;
        let estimate_json = estimate.map(|e| {
            let (t, q) = (e.pose.translation.vector, e.pose.rotation.quaternion());
            json!({"timestamp": ec_rig::recorder::stamp(time), "score": e.score, "position": [t.x, t.y, t.z], "orientation": [q.w, q.i, q.j, q.k]})
        });
        self.record(|rec| {
            let (w, h) = (frame.width, frame.height);
            let rgb = images::png_rgb(w, h, &frame.rgb[..(w * h * 3) as usize])
                .map_err(|e| ec_rig::recorder::RecordError::Write { path: rec.path().into(), message: e.to_string() })?;
            rec.calibration_once(time, CAMERA_FRAME, &frame.intrinsics())?;
            rec.json(images::TOPIC_IMAGE, time, &images::compressed_image(time, CAMERA_FRAME, "png", &rgb))?;
            rec.json(images::TOPIC_ANNOTATIONS, time, &images::annotations(time, &boxes))?;
            if let Some(e) = &estimate_json {
                rec.json(TOPIC_ESTIMATE, time, e)?;
            }
            Ok(())
        })
    }
}

/// The judge: success is the knob or handle between both fingers after the lift (a lock's knob
/// lifted) with the grasp where the demonstration grasped: within [`POSITION_TOLERANCE_M`] and
/// [`YAW_TOLERANCE_RAD`] of the true grasp pose when the gripper started closing, since the opening
/// policy's directions live in the grasp frame. Otherwise the first reason that applies.
fn judge(outcome: &GraspOutcome, truth: &PrivilegedState, lifted: f64, details: &GraspDetails, timed_out: bool) -> (bool, Option<String>) {
    if timed_out {
        return (false, Some("timeout".into()));
    }
    if let Some(reason) = &outcome.reason {
        return (false, Some(reason.clone()));
    }
    let reason = match (details.position_error_m, details.yaw_error_deg) {
        (None, _) | (_, None) => "not_grasped",
        (Some(p), _) if p > POSITION_TOLERANCE_M => "position_error",
        (_, Some(y)) if y > YAW_TOLERANCE_RAD.to_degrees() => "wrong_yaw",
        _ if !MechanismTruth::from(truth).grasped() => "not_grasped",
        _ if truth.kind == mechanism_kind::LOCK && lifted < LIFTED_M => "not_lifted",
        _ => return (true, None),
    };
    (false, Some(reason.into()))
}

/// A grasp-parameter file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum GraspParamsError {
    #[error("--grasp-params: cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("--grasp-params: {path}: {message} (fields: those of `GraspParams`, e.g. {{\"min_range\": 0.12, \"yaw\": {{\"source\": \"head\"}}}})")]
    Invalid { path: PathBuf, message: String },
}

/// JSON objects merged: `patch`'s fields replace `base`'s, recursively.
fn merge(base: &mut serde_json::Value, patch: &serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, p) => *b = p.clone(),
    }
}

/// The grasp trial's parameters: the defaults with a short lift, the fields of `file` (if any)
/// over them, then what the model card knows of the demonstration (the grasp's depth below the
/// visible surface, the gripper width, the learned yaw prior).
pub fn grasp_params(file: Option<&Path>, card: &ModelCard) -> Result<GraspParams, GraspParamsError> {
    let mut params = GraspParams { lift_height: LIFT_M, ..GraspParams::default() };
    if let Some(path) = file {
        let text = std::fs::read_to_string(path).map_err(|e| GraspParamsError::Read { path: path.into(), message: e.to_string() })?;
        let invalid = |message: String| GraspParamsError::Invalid { path: path.into(), message };
        let patch: serde_json::Value = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        let mut value = serde_json::to_value(params).map_err(|e| invalid(e.to_string()))?;
        merge(&mut value, &patch);
        params = serde_json::from_value(value).map_err(|e| invalid(e.to_string()))?;
    }
    params.below_surface = card.grasp_below_surface;
    params.yaw.prior = card.yaw_prior;
    params.knob_prior = card.knob_prior;
    if card.grasp_width > 0.0 {
        params.yaw.grasp_width = card.grasp_width;
    }
    params.validate().map_err(|e| GraspParamsError::Invalid { path: file.map(Path::to_path_buf).unwrap_or_default(), message: e.to_string() })?;
    Ok(params)
}

pub(crate) fn run_grasp_trial(
    options: &TrialsOptions,
    robot: &RobotFrames,
    entry: &PolicyEntry,
    params: &GraspParams,
    job: &Job,
) -> anyhow::Result<TrialResult> {
    let wall = Instant::now();
    let seed = scene_seed(options.seed, job.index);
    let session = SessionConfig { scene: job.scene.clone(), seed, urdf: options.urdf.clone(), model: Some(entry.path.clone()), ..SessionConfig::default() };
    let mut sim = SimSession::start(&session)?;
    let q_obs = observation_q(robot)?;
    run(&mut sim, &mut JointMove::new(q_obs, 1.0, 0.08), RunLimits::seconds(20.0, 0.001), |_, _| Ok(())).context("moving to the observation pose")?;
    sim.watch_truth(10);
    let (start_truth, _) =
        sim.step_privileged(&ec_control::ArmCommand { tau: crate::trials::sim_hold_torque(&sim), gripper_width: 0.08, gripper_force: 20.0 }, false)?;
    // The hook: seeded, the same for every method (paired comparison).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x686f_6f6b);
    let moved =
        [rng.random_range(-MOVE_RANGE[0]..=MOVE_RANGE[0]), rng.random_range(-MOVE_RANGE[1]..=MOVE_RANGE[1]), rng.random_range(-MOVE_RANGE[2]..=MOVE_RANGE[2])];
    sim.move_base(moved[0], moved[1], moved[2], MOVE_DURATION_S)?;

    let recording_path = (options.record_every > 0).then(|| recording_path(&options.out, &entry.id, &job.scene, job.index));
    let recorder = match &recording_path {
        Some(path) => {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            let meta = BTreeMap::from([
                ("scene".to_string(), job.scene.clone()),
                ("seed".to_string(), seed.to_string()),
                ("kind".to_string(), "trial_grasp".to_string()),
                ("model".to_string(), entry.path.display().to_string()),
                ("method".to_string(), entry.method.clone()),
            ]);
            let mut r = Recorder::create_with(path, &meta, RecordOptions { overwrite: true })?;
            r.add_topic(TOPIC_TRUTH, "ec.PrivilegedState", crate::trials::SCHEMA_TRUTH)?;
            r.add_topic(TOPIC_STEP, "ec.GraspPhase", SCHEMA_GRASP_PHASE)?;
            r.add_topic(TOPIC_ESTIMATE, "ec.GraspEstimate", SCHEMA_GRASP_PHASE)?;
            images::add_image_topics(&mut r)?;
            Some(r)
        }
        None => None,
    };
    let t0 = sim.state().time;
    let seeing = SimRig::new(sim).with_eyes(robot);
    let mut hand = ArmEndEffector::new(seeing, &robot.model, robot.end_effector(), ImpedanceGains::default());
    hand.set_posture(q_obs);
    let mut watch = Watch {
        robot,
        recorder,
        record_every: options.record_every,
        filter: LowPass::new(EventThresholds::default().force_filter_s),
        peak_force: 0.0,
        digest: Fnv::default(),
        phase: None,
        at_close: None,
        time_limit: options.time_limit_s,
        t0,
        timed_out: false,
        record_error: None,
        last_truth_step: u64::MAX,
    };
    let outcome = execute_grasp(&mut hand, params, &mut watch);
    let outcome = match outcome {
        Ok(o) => o,
        Err(ec_augment::vision::GraspError::Run(ec_control::RunError::Interrupted(_))) if watch.timed_out => GraspOutcome {
            reached: false,
            phase_failed: watch.phase,
            reason: Some("timeout".into()),
            looks: 0,
            estimates: 0,
            searched: false,
            yaw_believable: 0,
            yaw_jumps_rejected: 0,
            yaw_unverified: 0,
            final_estimate: None,
            final_pose: hand.state().pose,
            gripper_width: hand.state().gripper_width,
            duration: hand.state().time - t0,
        },
        Err(ec_augment::vision::GraspError::Run(ec_control::RunError::Interrupted(_))) => {
            if let Some(e) = watch.record_error.take() {
                anyhow::bail!("recording failed: {e}");
            }
            anyhow::bail!(ec_rig::interrupt::Interrupted(ec_rig::interrupt::signal().unwrap_or(ec_rig::interrupt::SIGINT)));
        }
        Err(ec_augment::vision::GraspError::Run(ec_control::RunError::Plant(e))) => {
            return Err(anyhow::Error::new(e).context("the sidecar failed during the trial"))
        }
        Err(e) => return Err(anyhow::anyhow!("{e}")),
    };
    let sim_time = hand.state().time - t0;
    let seeing = hand.into_inner();
    let (looks_failed, inference_us, detect_requests) = (seeing.counts.detector_failures, seeing.counts.inference_us, seeing.counts.detect_requests);
    let mut sim = seeing.into_sim();
    let hold = ec_control::ArmCommand { tau: crate::trials::sim_hold_torque(&sim), gripper_width: 0.0, gripper_force: params.close_force };
    let (truth, _) = sim.step_privileged(&hold, false).context("reading the final state")?;
    sim.shutdown()?;
    let recording = match watch.recorder.take() {
        Some(rec) => Some(rec.finish()?.display().to_string()),
        None => None,
    };
    let lifted = truth.joint_positions[0] - start_truth.joint_positions[0];
    let xyz = |v: Vector3<f64>| [v.x, v.y, v.z];
    let (position_error_m, position_error_xyz, estimate_error_xyz, yaw_error_deg) = match &watch.at_close {
        Some((t, tcp)) => {
            let true_grasp = pose_from_wire(&t.grasp_pose);
            let error = tcp.translation.vector - true_grasp.translation.vector;
            let estimate_error = outcome.final_estimate.map(|e| xyz(e.translation.vector - true_grasp.translation.vector));
            (Some(error.norm()), Some(xyz(error)), estimate_error, Some(finger_yaw_error(tcp, &true_grasp).to_degrees()))
        }
        None => (None, None, None, None),
    };
    let details = GraspDetails {
        looks: outcome.looks,
        estimates: outcome.estimates,
        searched: outcome.searched,
        moved,
        position_error_m,
        position_error_xyz,
        estimate_error_xyz,
        yaw_error_deg,
        lifted_m: lifted,
        detector_failures: looks_failed,
        mean_inference_ms: if detect_requests > 0 { inference_us as f64 / detect_requests as f64 / 1000.0 } else { 0.0 },
        yaw_believable: outcome.yaw_believable,
        yaw_jumps_rejected: outcome.yaw_jumps_rejected,
        yaw_unverified: outcome.yaw_unverified,
        params: Some(*params),
    };
    let (success, reason) = judge(&outcome, &truth, lifted, &details, watch.timed_out);
    Ok(TrialResult {
        experiment: options.experiment,
        method: entry.method.clone(),
        policy: entry.path.display().to_string(),
        scene: job.scene.clone(),
        index: job.index,
        scene_seed: seed,
        outcome: if success { "success" } else { "failure" }.into(),
        reason,
        progress: MechanismTruth::from(&truth).progress(),
        max_first_joint: truth.joint_positions[0],
        peak_force_n: watch.peak_force,
        grasp_kept: MechanismTruth::from(&truth).grasped(),
        steps: Vec::new(),
        aborted_by: None,
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        recording,
        state_digest: format!("{:016x}", watch.digest.finish()),
        grasp: Some(details),
    })
}
