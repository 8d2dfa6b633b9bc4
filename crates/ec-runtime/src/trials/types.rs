//! The trial runner's types and its files: options, one trial's result, the jobs, where results
//! and recordings go.

use std::path::{Path, PathBuf};

use ec_augment::judge::Outcome;
use ec_augment::vision::GraspParams;
use ec_augment::Policy;
use ec_control::Event;
use serde::{Deserialize, Serialize};

pub const TOPIC_TRUTH: &str = "/trial/truth";
pub const TOPIC_STEP: &str = "/trial/step";
/// The schema of a policy's phase messages (open and full-task recordings).
pub const SCHEMA_POLICY_PHASE: &str = r#"{"title":"ec.PolicyPhase","description":"The policy step (index) or hold running from this time on.","type":"object","properties":{"timestamp":{"type":"object"},"phase":{"type":"string"},"step":{"type":"integer"}}}"#;
/// Which part of Table I a run measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Experiment {
    /// Opening: the grasp is established by the privileged planner, the policy opens.
    Open,
    /// Grasping: from the observation pose, the detector + PBVS grasp and lift the knob or
    /// handle while the mechanism is moved during the approach.
    Grasp,
    /// The full task: grasp by vision (in clutter, the mechanism moved during the approach), then
    /// open with the policy in the grasp frame vision found.
    Task,
}

impl Experiment {
    pub fn name(self) -> &'static str {
        match self {
            Experiment::Open => "open",
            Experiment::Grasp => "grasp",
            Experiment::Task => "task",
        }
    }

    /// Whether the trials load a detector (grasp by vision).
    pub fn sees(self) -> bool {
        matches!(self, Experiment::Grasp | Experiment::Task)
    }

    /// The simulated-time limit of one trial (s): a grasp may search; the full task grasps, then opens.
    pub fn time_limit_s(self) -> f64 {
        match self {
            Experiment::Open => 60.0,
            Experiment::Grasp => 120.0,
            Experiment::Task => 180.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialsOptions {
    pub experiment: Experiment,
    /// Policy files (open) or detector models (grasp, task).
    pub policies: Vec<PathBuf>,
    /// The full task: the opening policy of each model in `policies`, pair by pair.
    #[serde(default)]
    pub task_policies: Vec<PathBuf>,
    pub scenes: Vec<String>,
    pub n: u32,
    pub seed: u64,
    pub workers: usize,
    pub out: PathBuf,
    /// Record every this many ticks into the trial's MCAP (0: no recordings).
    pub record_every: u64,
    /// Grasp and full-task recordings: also a third-person view every this many ticks (0: none).
    #[serde(default)]
    pub view_every: u64,
    /// Simulated-time limit of a policy run (s).
    pub time_limit_s: f64,
    pub urdf: PathBuf,
    pub progress: bool,
    /// Grasp trials: a JSON file of `GraspParams` fields that replace the defaults (the rest stay).
    pub grasp_params: Option<PathBuf>,
    /// One sidecar per worker, its scene rebuilt in place for each trial (else one per trial).
    pub reuse_sidecars: bool,
    /// With 2 or more local workers: worker i and its sidecar stay on core i mod cores
    /// (`ec_rig::cpu`); the scheduler places them when false.
    #[serde(default)]
    pub pin_workers: bool,
    /// Run the trials as tasks on this Ray cluster (`auto` or `HOST:PORT`) instead of local workers.
    #[serde(default)]
    pub ray: Option<String>,
    /// Threads per detector (None: 1, see [`Self::detector_threads`]).
    #[serde(default)]
    pub inference_threads: Option<usize>,
}

impl TrialsOptions {
    /// The detector threads of each worker: what it was given, else 1 whatever `--workers` is.
    /// torch's CPU kernels sum in another order with another thread count (measured: a full-task
    /// trial's state digest changed between 1 and 2 threads), and a trial's detections, so its
    /// outcome, must not depend on how many workers ran it.
    pub fn detector_threads(&self) -> usize {
        self.inference_threads.unwrap_or(1)
    }

    /// The cores shared out among `workers` (a lone worker uses them all): the fastest detector
    /// threads, which the benchmarks use.
    pub fn cores_per_worker(workers: usize) -> usize {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        (cores / workers.max(1)).max(1)
    }
}

/// Why a trial runner cannot start.
#[derive(Debug, thiserror::Error)]
pub enum TrialsError {
    #[error("--n: the number of trials per cell must be at least 1, got 0")]
    NoTrials,
    #[error("--workers: must be at least 1")]
    NoWorkers,
    #[error("--policy: give at least one policy file")]
    NoPolicies,
    #[error("the full task pairs each --model with one --policy: got {models} models and {policies} policies")]
    Unpaired { models: usize, policies: usize },
    #[error("--model {model} ({model_method}) is paired with --policy {policy} ({policy_method}): a method's detector and policy come from the same augmentation (both augmented, or both from the demonstration alone)")]
    MixedMethods { model: String, model_method: String, policy: String, policy_method: String },
    #[error("{out} is in use by another trials run (it holds {out}/.lock); wait for it, or choose another --out")]
    Busy { out: PathBuf },
    #[error("--policy {policy}: made from a {made} demonstration ({from}); it cannot open the {kind} of scene '{scene}'")]
    WrongMechanism { policy: String, made: String, from: String, kind: String, scene: String },
    #[error("--scene: unknown scene '{scene}'; mechanisms available: {available}")]
    UnknownScene { scene: String, available: String },
    #[error("--out: cannot write to {path}: {message}")]
    Unwritable { path: PathBuf, message: String },
}

/// One finished trial.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialResult {
    pub experiment: Experiment,
    pub method: String,
    pub policy: String,
    pub scene: String,
    pub index: u32,
    pub scene_seed: u64,
    /// Errored: a process died (not counted as a failure).
    pub outcome: Outcome,
    /// The judge's reason of a failure ([`ec_augment::judge`]), or an errored trial's error.
    pub reason: Option<String>,
    /// Progress of the mechanism's last joint (fraction of its travel) at the end.
    pub progress: f64,
    /// Largest first joint position seen (lock lift m, drawer handle rad).
    pub max_first_joint: f64,
    pub peak_force_n: f64,
    pub grasp_kept: bool,
    pub steps: Vec<ec_augment::policy::StepRecord>,
    pub aborted_by: Option<Event>,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub recording: Option<String>,
    /// FNV-1a of the states the sidecar sent during the policy: equal digests, equal trials.
    pub state_digest: String,
    /// Grasp trials: how the visual grasp went.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasp: Option<GraspDetails>,
    /// Open and full-task trials: the policy's applied-force figures (N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forces: Option<ec_augment::contact_forces::ForceFigures>,
    /// Where the trial's wall time went (varies from run to run, unlike everything above).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<TrialTiming>,
}

/// A trial's wall time by part (s); `other_s` is the rest: control, planning, bookkeeping.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct TrialTiming {
    pub wall_s: f64,
    /// What the sidecar's exchanges took (start or in-place build, steps, renders, inference).
    pub sidecar: ec_rig::sidecar::ExchangeTimes,
    pub recording_s: f64,
    /// From the end of the policy or grasp to the verdict (the final truth, the judge).
    pub judging_s: f64,
    pub other_s: f64,
}

impl TrialTiming {
    pub fn new(wall_s: f64, sidecar: ec_rig::sidecar::ExchangeTimes, recording_s: f64, judging_s: f64) -> Self {
        let s = &sidecar;
        let other_s = wall_s - (s.start_s + s.load_s + s.step_s + s.render_s + recording_s + judging_s);
        Self { wall_s, sidecar, recording_s, judging_s, other_s }
    }
}

impl TrialResult {
    /// The result of `job` before it ran: who and what it is, nothing measured (errored until a
    /// judge says otherwise).
    pub(crate) fn of(options: &TrialsOptions, entry: &PolicyEntry, job: &Job) -> Self {
        TrialResult {
            experiment: options.experiment,
            method: entry.method.clone(),
            policy: entry.label(),
            scene: job.scene.clone(),
            index: job.index,
            scene_seed: scene_seed(options.seed, job.index),
            outcome: Outcome::Errored,
            reason: None,
            progress: 0.0,
            max_first_joint: 0.0,
            peak_force_n: 0.0,
            grasp_kept: false,
            steps: Vec::new(),
            aborted_by: None,
            sim_time_s: 0.0,
            wall_time_s: 0.0,
            recording: None,
            state_digest: String::new(),
            grasp: None,
            forces: None,
            timing: None,
        }
    }
}

/// The scene seed of trial `index`: the same for every method (paired comparison), far from
/// the small seeds demonstrations use.
pub fn scene_seed(seed: u64, index: u32) -> u64 {
    1_000_000 + seed.wrapping_mul(10_007) + u64::from(index)
}

pub(crate) struct PolicyEntry {
    pub path: PathBuf,
    pub id: String,
    /// `augmented` or `demonstration`: the row of the table.
    pub method: String,
    pub subject: Subject,
    /// The full task: the policy file that opens after this model's grasp.
    pub opener: Option<PathBuf>,
}

impl PolicyEntry {
    /// What results and cells name as the policy: the file, or the full task's `model + policy`.
    pub fn label(&self) -> String {
        match &self.opener {
            Some(policy) => format!("{} + {}", self.path.display(), policy.display()),
            None => self.path.display().to_string(),
        }
    }
}

/// What a trial runs: an EC policy (open) or a grasp detector (grasp).
// One per policy or model of a run, built once: their sizes do not matter.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Subject {
    Policy(Policy),
    Detector(ec_augment::vision::GraspParams),
    /// The full task: a detector's grasp, then this policy.
    Task(ec_augment::vision::GraspParams, Policy),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Job {
    pub policy: usize,
    pub scene: String,
    pub index: u32,
}

pub fn mechanisms_dir() -> PathBuf {
    std::env::var_os("EC_MECHANISMS_DIR").map(PathBuf::from).unwrap_or_else(|| ec_rig::env::project_root().join("assets").join("mechanisms"))
}

/// The mechanism of a scene name without its `:clutter`/`:background`/`:aside` suffix.
pub fn mechanism_of(scene: &str) -> &str {
    scene.split(':').next().unwrap_or(scene)
}

/// A scene's mechanism kind (`lock`, `drawer`): its spec file's `kind`; None without a readable spec.
pub fn mechanism_kind(scene: &str) -> Option<String> {
    let text = std::fs::read_to_string(mechanisms_dir().join(format!("{}.toml", mechanism_of(scene)))).ok()?;
    let spec: toml::Table = text.parse().ok()?;
    spec.get("kind")?.as_str().map(str::to_string)
}

/// Mechanism scene names available (spec files), for validating `--scene`.
pub fn available_mechanisms() -> Vec<String> {
    let dir = mechanisms_dir();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter_map(|e| e.path().file_stem().filter(|_| e.path().extension().is_some_and(|x| x == "toml")).map(|s| s.to_string_lossy().into_owned()))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

pub(crate) fn check_scenes(scenes: &[String]) -> Result<(), TrialsError> {
    let available = available_mechanisms();
    for scene in scenes {
        let base = mechanism_of(scene);
        if !available.iter().any(|a| a == base) {
            return Err(TrialsError::UnknownScene { scene: scene.clone(), available: available.join(", ") });
        }
    }
    Ok(())
}

pub(crate) fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    // A failed write (a full disk) leaves no empty temporary file behind.
    let written = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Every trial result a run wrote under `dir` (unreadable files left out), by method, scene and index.
pub(crate) fn read_results(dir: &Path) -> Vec<TrialResult> {
    let mut out = Vec::new();
    let Ok(policies) = std::fs::read_dir(dir.join("results")) else { return out };
    for policy in policies.flatten() {
        for scene in std::fs::read_dir(policy.path()).into_iter().flatten().flatten() {
            for file in std::fs::read_dir(scene.path()).into_iter().flatten().flatten() {
                if let Some(r) = std::fs::read_to_string(file.path()).ok().and_then(|t| serde_json::from_str::<TrialResult>(&t).ok()) {
                    out.push(r);
                }
            }
        }
    }
    out.sort_by(|a, b| (&a.method, &a.scene, a.index).cmp(&(&b.method, &b.scene, b.index)));
    out
}

pub(crate) fn result_path(out: &Path, policy_id: &str, scene: &str, index: u32) -> PathBuf {
    out.join("results").join(policy_id).join(scene.replace(':', "_")).join(format!("trial-{index:03}.json"))
}

pub(crate) fn recording_path(out: &Path, policy_id: &str, scene: &str, index: u32) -> PathBuf {
    out.join("recordings").join(policy_id).join(scene.replace(':', "_")).join(format!("trial-{index:03}.mcap"))
}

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
    pub position_jumps_rejected: usize,
    #[serde(default)]
    pub yaw_unverified: usize,
    /// Targets the grasp dropped (lost, or never verified by their depth geometry) and searched
    /// again after.
    #[serde(default)]
    pub targets_dropped: usize,
    /// The turn about the finger axis (rad) the bar was held by, chosen for the joints.
    #[serde(default)]
    pub held_turn_rad: f64,
    /// The parameters the grasp ran with.
    #[serde(default)]
    pub params: Option<GraspParams>,
}
