//! The trial runner (Table I in simulation, DESIGN §11): cells of (experiment, method, scene),
//! n seeded trials each, judged from simulator truth, run by parallel workers, resumable, with a
//! Markdown table laid out like the paper's, CSV and JSON.
//!
//! Layout of `--out DIR`:
//! - `results/<policy-id>/<scene>/trial-NNN.json`: one finished trial (written atomically);
//! - `recordings/<policy-id>/<scene>/trial-NNN.mcap`: its recording;
//! - `table.md`, `table.csv`, `summary.json`: rewritten after every trial, so an interrupted run
//!   leaves the table of what finished.
//!
//! `<policy-id>` is the policy file's stem and a hash of its content: rerunning with the same DIR
//! skips finished trials of the same policies and never mixes results of a changed policy.

use std::collections::{BTreeMap, VecDeque};
use std::hash::Hasher;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use anyhow::Context;
use ec_augment::{Execution, Phase, Policy};
use ec_control::events::LowPass;
use ec_control::{ArmEndEffector, EeCommand, Event, EventThresholds, ImpedanceGains, Interrupt, Plant, RunError};
use serde::{Deserialize, Serialize};
use serde_json::json;

use ec_rig::frames::RobotFrames;
use ec_augment::demonstrator::{MechanismKind, MechanismTruth};
use ec_rig::messages::PrivilegedState;
use ec_rig::recorder::{RecordOptions, Recorder};
use ec_rig::session::Fnv;
use ec_rig::sidecar::{SessionConfig, SimError, SimSession};

pub const TOPIC_TRUTH: &str = "/trial/truth";
pub const TOPIC_STEP: &str = "/trial/step";
pub(crate) const SCHEMA_TRUTH: &str = r#"{"title":"ec.PrivilegedState","description":"Simulator truth for the judge (never seen by the policy): mechanism joints (lock: lift, slide m; drawer: handle rad, drawer m), travels, finger contacts.","type":"object"}"#;
const SCHEMA_STEP: &str = r#"{"title":"ec.PolicyPhase","description":"The policy step (index) or hold running from this time on.","type":"object","properties":{"timestamp":{"type":"object"},"phase":{"type":"string"},"step":{"type":"integer"}}}"#;

/// Which part of Table I a run measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Experiment {
    /// Opening: the grasp is established by the privileged planner, the policy opens.
    Open,
    /// Grasping: from the observation pose, the detector + PBVS grasp and lift the knob or
    /// handle while the mechanism is moved during the approach.
    Grasp,
}

impl Experiment {
    pub fn name(self) -> &'static str {
        match self {
            Experiment::Open => "open",
            Experiment::Grasp => "grasp",
        }
    }
}

#[derive(Debug, Clone)]
pub struct TrialsOptions {
    pub experiment: Experiment,
    /// Policy files (open) or detector models (grasp).
    pub policies: Vec<PathBuf>,
    pub scenes: Vec<String>,
    pub n: u32,
    pub seed: u64,
    pub workers: usize,
    pub out: PathBuf,
    /// Record every this many ticks into the trial's MCAP (0: no recordings).
    pub record_every: u64,
    /// Simulated-time limit of a policy run (s).
    pub time_limit_s: f64,
    pub urdf: PathBuf,
    pub progress: bool,
    /// Grasp trials: a JSON file of `GraspParams` fields that replace the defaults (the rest stay).
    pub grasp_params: Option<PathBuf>,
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
    /// "success", "failure" or "errored" (a process died: not counted as a failure).
    pub outcome: String,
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
    pub grasp: Option<crate::grasp_trial::GraspDetails>,
}

/// One cell of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub experiment: String,
    pub method: String,
    pub policy: String,
    pub scene: String,
    pub n: u32,
    pub successes: u32,
    pub rate: f64,
    pub ci95: [f64; 2],
    pub failures: BTreeMap<String, u32>,
    pub errored: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrialsReport {
    pub cells: Vec<Cell>,
    pub wall_s: f64,
    /// Trials finished in this run (not skipped as already done).
    pub ran: u32,
    pub skipped: u32,
    pub interrupted: bool,
    pub out: PathBuf,
}

/// Wilson score interval at 95 %.
pub fn wilson(successes: u32, n: u32) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (f64::from(successes), f64::from(n));
    let z = 1.959_963_984_540_054;
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let center = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(center - half).max(0.0), (center + half).min(1.0)]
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
}

/// What a trial runs: an EC policy (open) or a grasp detector (grasp).
pub(crate) enum Subject {
    Policy(Policy),
    Detector(ec_augment::vision::GraspParams),
}

fn policy_id(path: &Path, text: &str) -> String {
    let mut h = Fnv::default();
    h.write(text.as_bytes());
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "policy".into());
    format!("{stem}-{:08x}", h.finish() as u32)
}

#[derive(Debug, Clone)]
pub(crate) struct Job {
    pub policy: usize,
    pub scene: String,
    pub index: u32,
}

/// Mechanism scene names available (spec files), for validating `--scene`.
pub fn available_mechanisms() -> Vec<String> {
    let dir = std::env::var_os("EC_MECHANISMS_DIR").map(PathBuf::from).unwrap_or_else(|| ec_rig::env::project_root().join("assets").join("mechanisms"));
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

fn check_scenes(scenes: &[String]) -> Result<(), TrialsError> {
    let available = available_mechanisms();
    for scene in scenes {
        let base = scene.strip_suffix(":clutter").unwrap_or(scene);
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
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

fn result_path(out: &Path, policy_id: &str, scene: &str, index: u32) -> PathBuf {
    out.join("results").join(policy_id).join(scene.replace(':', "_")).join(format!("trial-{index:03}.json"))
}

pub(crate) fn recording_path(out: &Path, policy_id: &str, scene: &str, index: u32) -> PathBuf {
    out.join("recordings").join(policy_id).join(scene.replace(':', "_")).join(format!("trial-{index:03}.mcap"))
}

/// Runs the trials; see the module docs.
pub fn run_trials(options: &TrialsOptions) -> anyhow::Result<TrialsReport> {
    let wall = Instant::now();
    if options.n == 0 {
        return Err(TrialsError::NoTrials.into());
    }
    if options.workers == 0 {
        return Err(TrialsError::NoWorkers.into());
    }
    if options.policies.is_empty() {
        return Err(TrialsError::NoPolicies.into());
    }
    check_scenes(&options.scenes)?;
    let mut policies = Vec::new();
    for path in &options.policies {
        policies.push(match options.experiment {
            Experiment::Open => {
                let text = std::fs::read_to_string(path).with_context(|| format!("--policy: cannot read {}", path.display()))?;
                let policy = Policy::parse(&text, &path.display().to_string())?;
                PolicyEntry { path: path.clone(), id: policy_id(path, &text), method: policy.kind.name().into(), subject: Subject::Policy(policy) }
            }
            Experiment::Grasp => {
                let bytes = std::fs::read(path).with_context(|| format!("--model: cannot read {}", path.display()))?;
                let card = crate::vision::ModelCard::read_for(path)?;
                let params = crate::grasp_trial::grasp_params(options.grasp_params.as_deref(), &card)?;
                // The loop's parameters are part of what is trialled: other parameters, other results.
                let digest = format!("{}{}", String::from_utf8_lossy(&bytes), serde_json::to_string(&params)?);
                PolicyEntry { path: path.clone(), id: policy_id(path, &digest), method: card.method.clone(), subject: Subject::Detector(params) }
            }
        });
    }
    std::fs::create_dir_all(&options.out).map_err(|e| TrialsError::Unwritable { path: options.out.clone(), message: e.to_string() })?;
    ec_rig::env::ensure_writable_dir(&options.out).map_err(|e| TrialsError::Unwritable { path: options.out.clone(), message: e.to_string() })?;

    // What is done already (resume), what is left.
    let mut results: BTreeMap<(usize, String, u32), TrialResult> = BTreeMap::new();
    let mut jobs = VecDeque::new();
    for index in 0..options.n {
        for scene in &options.scenes {
            for (p, entry) in policies.iter().enumerate() {
                let path = result_path(&options.out, &entry.id, scene, index);
                match std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<TrialResult>(&t).ok()) {
                    Some(done) if done.outcome != "errored" => {
                        results.insert((p, scene.clone(), index), done);
                    }
                    _ => jobs.push_back(Job { policy: p, scene: scene.clone(), index }),
                }
            }
        }
    }
    let skipped = results.len() as u32;
    let total = jobs.len();
    let _defer = ec_rig::interrupt::defer();
    let policies = Arc::new(policies);
    let queue = Arc::new(Mutex::new(jobs));
    let (tx, rx) = mpsc::channel::<(Job, anyhow::Result<TrialResult>)>();
    let mut handles = Vec::new();
    for _ in 0..options.workers.min(total.max(1)) {
        let (queue, tx, policies, options) = (Arc::clone(&queue), tx.clone(), Arc::clone(&policies), options.clone());
        handles.push(std::thread::spawn(move || -> anyhow::Result<()> {
            let robot = RobotFrames::load(&options.urdf)?;
            loop {
                if ec_rig::interrupt::requested() {
                    return Ok(());
                }
                let Some(job) = queue.lock().unwrap_or_else(|p| p.into_inner()).pop_front() else { return Ok(()) };
                let entry = &policies[job.policy];
                let result = match &entry.subject {
                    Subject::Policy(policy) => run_trial(&options, &robot, entry, policy, &job),
                    Subject::Detector(params) => crate::grasp_trial::run_grasp_trial(&options, &robot, entry, params, &job),
                };
                if tx.send((job, result)).is_err() {
                    return Ok(());
                }
            }
        }));
    }
    drop(tx);
    let bar = progress_bar(options.progress, total as u64);
    let mut ran = 0;
    let mut interrupted = false;
    for (job, result) in rx {
        let entry = &policies[job.policy];
        let result = match result {
            Ok(r) => r,
            // A trial cut short by Ctrl-C is not done (it reruns on resume), whatever it failed with.
            Err(e) if e.downcast_ref::<ec_rig::interrupt::Interrupted>().is_some() || ec_rig::interrupt::requested() => {
                interrupted = true;
                continue;
            }
            Err(e) => errored(options, entry, &job, &e),
        };
        write_atomic(&result_path(&options.out, &entry.id, &job.scene, job.index), &(serde_json::to_string_pretty(&result)? + "\n"))?;
        results.insert((job.policy, job.scene.clone(), job.index), result);
        ran += 1;
        let cells = cells(options, &policies, &results);
        write_tables(&options.out, &cells, options.n)?;
        if let Some(bar) = &bar {
            bar.inc(1);
            bar.set_message(running_rates(&cells));
        }
    }
    for h in handles {
        match h.join() {
            Ok(r) => r?,
            Err(_) => anyhow::bail!("a trial worker panicked"),
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    interrupted |= ec_rig::interrupt::requested();
    let cells = cells(options, &policies, &results);
    write_tables(&options.out, &cells, options.n)?;
    let report = TrialsReport { cells, wall_s: wall.elapsed().as_secs_f64(), ran, skipped, interrupted, out: options.out.clone() };
    write_atomic(&options.out.join("summary.json"), &(serde_json::to_string_pretty(&report)? + "\n"))?;
    Ok(report)
}

fn progress_bar(show: bool, total: u64) -> Option<indicatif::ProgressBar> {
    if !show || total == 0 {
        return None;
    }
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} trials {elapsed_precise} (eta {eta}) {msg}").expect("valid template"));
    Some(bar)
}

fn running_rates(cells: &[Cell]) -> String {
    cells.iter().filter(|c| c.n > 0).map(|c| format!("{}/{} {}/{}", c.method, c.scene, c.successes, c.n)).collect::<Vec<_>>().join("  ")
}

fn errored(options: &TrialsOptions, entry: &PolicyEntry, job: &Job, error: &anyhow::Error) -> TrialResult {
    tracing::warn!("trial {} {} #{}: errored: {error:#}", entry.id, job.scene, job.index);
    TrialResult {
        experiment: options.experiment,
        method: entry.method.clone(),
        policy: entry.path.display().to_string(),
        scene: job.scene.clone(),
        index: job.index,
        scene_seed: scene_seed(options.seed, job.index),
        outcome: "errored".into(),
        reason: Some(format!("{error:#}")),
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
    }
}

fn cells(options: &TrialsOptions, policies: &[PolicyEntry], results: &BTreeMap<(usize, String, u32), TrialResult>) -> Vec<Cell> {
    let mut out = Vec::new();
    for (p, entry) in policies.iter().enumerate() {
        for scene in &options.scenes {
            let mut cell = Cell {
                experiment: options.experiment.name().into(),
                method: entry.method.clone(),
                policy: entry.path.display().to_string(),
                scene: scene.clone(),
                n: 0,
                successes: 0,
                rate: 0.0,
                ci95: [0.0, 1.0],
                failures: BTreeMap::new(),
                errored: 0,
            };
            for r in results.range((p, scene.clone(), 0)..=(p, scene.clone(), u32::MAX)).map(|(_, r)| r) {
                match r.outcome.as_str() {
                    "errored" => cell.errored += 1,
                    "success" => {
                        cell.n += 1;
                        cell.successes += 1;
                    }
                    _ => {
                        cell.n += 1;
                        *cell.failures.entry(r.reason.clone().unwrap_or_else(|| "unknown".into())).or_default() += 1;
                    }
                }
            }
            if cell.n > 0 {
                cell.rate = f64::from(cell.successes) / f64::from(cell.n);
                cell.ci95 = wilson(cell.successes, cell.n);
            }
            out.push(cell);
        }
    }
    out
}

/// The Markdown table, laid out like the paper's Table I (one row per method/policy).
pub fn markdown(cells: &[Cell], n_per_cell: u32) -> String {
    let mut scenes: Vec<&str> = Vec::new();
    let mut rows: Vec<(&str, &str)> = Vec::new();
    for c in cells {
        if !scenes.contains(&c.scene.as_str()) {
            scenes.push(&c.scene);
        }
        if !rows.contains(&(c.method.as_str(), c.policy.as_str())) {
            rows.push((&c.method, &c.policy));
        }
    }
    let experiment = cells.first().map_or("open", |c| c.experiment.as_str());
    let mut s = format!("### {} (n = {n_per_cell} per cell; success rate [Wilson 95 % interval])\n\n", capitalise(experiment));
    s += &format!("| Method | {} | Avg. |\n|---|{}---|\n", scenes.join(" | "), "---|".repeat(scenes.len()));
    for (method, policy) in &rows {
        let label = if *method == "augmented" { "w/ augmentation" } else { "w/o augmentation" };
        let name = Path::new(policy).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let mut line = format!("| {label} (`{name}`) |");
        let (mut k, mut n) = (0, 0);
        for scene in &scenes {
            match cells.iter().find(|c| c.method == *method && c.policy == *policy && c.scene == *scene) {
                Some(c) if c.n > 0 => {
                    k += c.successes;
                    n += c.n;
                    line += &format!(" {:.0} % [{:.0}–{:.0}] ({}/{}) |", 100.0 * c.rate, 100.0 * c.ci95[0], 100.0 * c.ci95[1], c.successes, c.n);
                }
                _ => line += " – |",
            }
        }
        line += &if n > 0 { format!(" {:.0} % ({k}/{n}) |\n", 100.0 * f64::from(k) / f64::from(n)) } else { " – |\n".into() };
        s += &line;
    }
    s += "\nFailure reasons (errored trials, where a process died, are not counted in n):\n\n| Method | Scene | Failures | Errored |\n|---|---|---|---|\n";
    for c in cells {
        let failures =
            if c.failures.is_empty() { "none".to_string() } else { c.failures.iter().map(|(r, k)| format!("{r} {k}")).collect::<Vec<_>>().join(", ") };
        let name = Path::new(&c.policy).file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        s += &format!("| {} (`{name}`) | {} | {failures} | {} |\n", c.method, c.scene, c.errored);
    }
    s
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map(|f| f.to_uppercase().collect::<String>() + c.as_str()).unwrap_or_default()
}

pub fn csv(cells: &[Cell]) -> String {
    let mut s = String::from("experiment,method,policy,scene,n,successes,rate,ci95_lo,ci95_hi,errored,failures\n");
    for c in cells {
        let failures = c.failures.iter().map(|(r, k)| format!("{r}={k}")).collect::<Vec<_>>().join(";");
        s += &format!(
            "{},{},{},{},{},{},{:.4},{:.4},{:.4},{},{}\n",
            c.experiment, c.method, c.policy, c.scene, c.n, c.successes, c.rate, c.ci95[0], c.ci95[1], c.errored, failures
        );
    }
    s
}

fn write_tables(out: &Path, cells: &[Cell], n: u32) -> anyhow::Result<()> {
    write_atomic(&out.join("table.md"), &markdown(cells, n))?;
    write_atomic(&out.join("table.csv"), &csv(cells))?;
    Ok(())
}

/// Judges a finished policy run from truth.
fn judge(wire: &PrivilegedState, max_first: f64, peak_force: f64, execution: Option<&Execution>, timed_out: bool) -> (bool, Option<String>) {
    let truth = &MechanismTruth::from(wire);
    let limit = EventThresholds::default().force_limit_n;
    let aborted = execution.and_then(|e| e.aborted_by);
    if !truth.grasped() {
        return (false, Some("lost_grasp".into()));
    }
    if peak_force > 1.1 * limit || aborted == Some(Event::ForceLimit) {
        return (false, Some("force_limit".into()));
    }
    if truth.opened() {
        return (true, None);
    }
    if timed_out || aborted == Some(Event::Timeout) {
        return (false, Some("timeout".into()));
    }
    let progress = truth.progress();
    // A lock whose pin went past the junction (by more than any channel's half clearance) failed
    // at the narrow passage, even if a later step brought it partly into the channel.
    let reason = match truth.kind {
        MechanismKind::Lock if max_first > truth.travels[0] + 0.002 => "overshoot_above_channel",
        MechanismKind::Lock if progress < 0.1 => "not_lifted_to_channel",
        MechanismKind::Lock => "stalled_in_channel",
        MechanismKind::Drawer if progress < 0.05 && max_first < truth.travels[0] => "handle_not_released",
        MechanismKind::Drawer if progress < 0.05 => "not_pulled",
        _ => "stalled",
    };
    (false, Some(reason.into()))
}

fn run_trial(options: &TrialsOptions, robot: &RobotFrames, entry: &PolicyEntry, policy: &Policy, job: &Job) -> anyhow::Result<TrialResult> {
    let wall = Instant::now();
    let seed = scene_seed(options.seed, job.index);
    let session = SessionConfig { scene: job.scene.clone(), seed, urdf: options.urdf.clone(), ..SessionConfig::default() };
    let planned = crate::demo::establish_grasp(&session, robot, seed)?;
    let mut sim = planned.sim;
    sim.watch_truth(10);
    let recording_path = (options.record_every > 0).then(|| recording_path(&options.out, &entry.id, &job.scene, job.index));
    let mut recorder = match &recording_path {
        Some(path) => {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            let mut meta = BTreeMap::new();
            meta.insert("scene".into(), job.scene.clone());
            meta.insert("seed".into(), seed.to_string());
            meta.insert("kind".into(), format!("trial_{}", options.experiment.name()));
            meta.insert("policy".into(), entry.path.display().to_string());
            meta.insert("method".into(), entry.method.clone());
            let mut r = Recorder::create_with(path, &meta, RecordOptions { overwrite: true })?;
            r.add_topic(TOPIC_TRUTH, "ec.PrivilegedState", SCHEMA_TRUTH)?;
            r.add_topic(TOPIC_STEP, "ec.PolicyPhase", SCHEMA_STEP)?;
            Some(r)
        }
        None => None,
    };
    let t0 = sim.state().time;
    let mut hand = ArmEndEffector::new(sim, &robot.model, crate::contact::end_effector_frames(robot), ImpedanceGains::default());
    let mut filter = LowPass::new(EventThresholds::default().force_filter_s);
    let mut peak_force: f64 = 0.0;
    let mut max_first = planned.truth.joint_positions[0];
    let mut last_truth_step = u64::MAX;
    let mut last_phase: Option<Phase> = None;
    let mut digest = Fnv::default();
    let mut timed_out = false;
    let mut record_error: Option<String> = None;
    let mut observe = |p: &ArmEndEffector<SimSession>, _c: &EeCommand, phase: &Phase| -> Result<(), Interrupt> {
        if ec_rig::interrupt::requested() {
            return Err(Interrupt("interrupted".into()));
        }
        let sim = p.inner();
        let raw = sim.raw_state();
        digest.write_state(raw);
        let force = p.state().applied.fixed_rows::<3>(0).norm();
        peak_force = peak_force.max(filter.update(force, 0.001));
        if raw.time - t0 > options.time_limit_s {
            timed_out = true;
            return Err(Interrupt("time limit".into()));
        }
        let truth = sim.truth().copied();
        if let Some(t) = truth {
            max_first = max_first.max(t.joint_positions[0]);
        }
        let Some(rec) = recorder.as_mut() else { return Ok(()) };
        let result = (|| -> Result<(), ec_rig::recorder::RecordError> {
            if last_phase.as_ref() != Some(phase) {
                let (name, step) = match phase {
                    Phase::Step { index } => ("step", Some(*index)),
                    _ => ("hold", None),
                };
                let stamp = ec_rig::recorder::stamp(raw.time);
                rec.json(TOPIC_STEP, raw.time, &json!({"timestamp": stamp, "phase": name, "step": step}))?;
                last_phase = Some(phase.clone());
            }
            if raw.step.is_multiple_of(options.record_every) {
                rec.tick(robot, raw.time - 0.001, &p.last_command, &p.last_safety, raw, None)?;
            }
            if let Some(t) = truth.filter(|t| t.step != last_truth_step) {
                last_truth_step = t.step;
                rec.json(TOPIC_TRUTH, t.time, &serde_json::to_value(t).unwrap_or_default())?;
            }
            Ok(())
        })();
        result.map_err(|e| {
            record_error = Some(e.to_string());
            Interrupt(format!("recording failed: {e}"))
        })
    };
    let outcome = ec_augment::execute(&mut hand, policy, 40.0, 0.3, &mut observe);
    let execution = match outcome {
        Ok(e) => Some(e),
        Err(RunError::Interrupted(_)) if timed_out => None,
        Err(RunError::Interrupted(_)) => {
            if let Some(e) = record_error {
                anyhow::bail!("recording failed: {e}");
            }
            anyhow::bail!(ec_rig::interrupt::Interrupted(ec_rig::interrupt::signal().unwrap_or(ec_rig::interrupt::SIGINT)));
        }
        Err(RunError::Plant(e)) => return Err(anyhow::Error::new(e).context("the sidecar failed during the trial")),
        Err(e) => return Err(e.into()),
    };
    let sim_time = hand.state().time - t0;
    let mut sim = hand.into_inner();
    // The judge's last look: one more watched step.
    sim.watch_truth(1);
    let hold = ec_control::ArmCommand { tau: sim_hold_torque(&sim), gripper_width: 0.0, gripper_force: 40.0 };
    let truth = sim.step_privileged(&hold, false).map(|(t, _)| t).map_err(|e: SimError| anyhow::Error::new(e).context("reading the final state"))?;
    sim.shutdown()?;
    let recording = match recorder {
        Some(rec) => Some(rec.finish()?.display().to_string()),
        None => None,
    };
    max_first = max_first.max(truth.joint_positions[0]);
    let (success, reason) = judge(&truth, max_first, peak_force, execution.as_ref(), timed_out);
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
        max_first_joint: max_first,
        peak_force_n: peak_force,
        grasp_kept: MechanismTruth::from(&truth).grasped(),
        aborted_by: execution.as_ref().and_then(|e| e.aborted_by),
        steps: execution.map(|e| e.steps).unwrap_or_default(),
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        recording,
        state_digest: format!("{:016x}", digest.finish()),
        grasp: None,
    })
}

/// Coriolis only: one tick of "do nothing" (the robot compensates gravity).
pub(crate) fn sim_hold_torque(sim: &SimSession) -> ec_control::JointVector {
    sim.state().coriolis
}

/// `ec bench trials`: what an opening trial costs.
#[derive(Debug, Clone, Serialize)]
pub struct TrialsBench {
    pub trials: u32,
    pub scene: String,
    /// Wall seconds per trial with one worker (sidecar start, privileged grasp, policy, judge).
    pub wall_s_per_trial: f64,
    pub trials_per_s_1_worker: f64,
    pub trials_per_s_2_workers: f64,
    pub speedup_2_over_1: f64,
    /// Starting and stopping a sidecar with the scene (s), and resetting a running one (s).
    pub sidecar_restart_s: f64,
    pub sidecar_reset_s: f64,
    /// Simulated seconds per wall second inside a trial (one worker).
    pub sim_over_wall: f64,
    pub simulated_s_per_trial: f64,
    /// 3 locks × 2 methods × 50 trials at the 2-worker rate (goal ≤ 600 s).
    pub projected_lock_table_s: f64,
}

/// Measures trials of `policy` on `scene`: `trials` with one worker, then with two.
pub fn bench(policy: &Path, scene: &str, trials: u32, out: &Path, progress: impl Fn(&str)) -> anyhow::Result<TrialsBench> {
    let urdf = ec_rig::env::default_urdf();
    let options = |workers: usize, dir: &str| TrialsOptions {
        experiment: Experiment::Open,
        policies: vec![policy.to_path_buf()],
        scenes: vec![scene.to_string()],
        n: trials,
        seed: 77,
        workers,
        out: out.join(dir),
        record_every: 10,
        time_limit_s: 60.0,
        grasp_params: None,
        urdf: urdf.clone(),
        progress: false,
    };
    let _ = std::fs::remove_dir_all(out);
    progress("trials with 1 worker");
    let one = run_trials(&options(1, "one"))?;
    progress("trials with 2 workers");
    let two = run_trials(&options(2, "two"))?;
    let results: Vec<TrialResult> = walk_results(&out.join("one"));
    let sim: f64 = results.iter().map(|r| r.sim_time_s).sum::<f64>() / results.len().max(1) as f64;
    let wall_in: f64 = results.iter().map(|r| r.wall_time_s).sum::<f64>() / results.len().max(1) as f64;
    progress("sidecar restart and reset");
    let session = SessionConfig { scene: scene.to_string(), seed: 77, urdf, ..SessionConfig::default() };
    let t = Instant::now();
    let k = 3;
    for _ in 0..k {
        SimSession::start(&session)?.shutdown()?;
    }
    let restart = t.elapsed().as_secs_f64() / f64::from(k);
    let mut sim_session = SimSession::start(&session)?;
    let t = Instant::now();
    for _ in 0..10 {
        sim_session.reset()?;
    }
    let reset = t.elapsed().as_secs_f64() / 10.0;
    sim_session.shutdown()?;
    let per_s_1 = f64::from(trials) / one.wall_s;
    let per_s_2 = f64::from(trials) / two.wall_s;
    Ok(TrialsBench {
        trials,
        scene: scene.to_string(),
        wall_s_per_trial: one.wall_s / f64::from(trials),
        trials_per_s_1_worker: per_s_1,
        trials_per_s_2_workers: per_s_2,
        speedup_2_over_1: per_s_2 / per_s_1,
        sidecar_restart_s: restart,
        sidecar_reset_s: reset,
        sim_over_wall: sim / wall_in.max(1e-9),
        simulated_s_per_trial: sim,
        projected_lock_table_s: 300.0 / per_s_2,
    })
}

fn walk_results(dir: &Path) -> Vec<TrialResult> {
    let mut out = Vec::new();
    let mut stack = vec![dir.join("results")];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Some(r) = std::fs::read_to_string(&p).ok().and_then(|t| serde_json::from_str(&t).ok()) {
                out.push(r);
            }
        }
    }
    out
}
