//! `ec bench trials`: where a trial's wall time goes, its overhead over the simulation work it
//! cannot do without (MuJoCo's steps, the renders and the detector, each timed alone in one
//! process by replaying the trial's own commands), and the throughput with 1, 2 and 4 workers.

use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_rig::frames::RobotFrames;
use ec_rig::pool::SidecarPool;
use ec_rig::sidecar::LoggedCommand;
use serde::{Deserialize, Serialize};

use super::jobs::{load_entries, run_job};
use super::queue::run_trials;
use super::types::{Experiment, Job, TrialResult, TrialsOptions};

/// One kind of trial to measure.
#[derive(Debug, Clone)]
pub struct BenchKind {
    pub experiment: Experiment,
    /// The policy (open) or the detector (grasp).
    pub subject: PathBuf,
    pub scene: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrialsBench {
    pub cores: usize,
    pub kinds: Vec<KindBench>,
}

#[derive(Debug, Clone, Serialize)]
pub struct KindBench {
    pub kind: String,
    pub scene: String,
    pub trials: u32,
    /// Mean wall seconds per trial with one worker: one sidecar rebuilt in place for each trial,
    /// and (the reference) a sidecar started for every trial.
    pub wall_s_per_trial: f64,
    pub fresh_sidecar_wall_s_per_trial: f64,
    /// One trial's wall time by part (means over the trials after the first, whose sidecar start
    /// is shown separately: a worker pays it once).
    pub parts: Vec<Part>,
    /// The same trials' commands replayed in one process, each kind of work timed alone (s).
    pub alone: Alone,
    /// Wall time over the alone-timed stepping, rendering and inference (recording and the
    /// in-place scene rebuild included; target: open ≤ 1.5, grasp ≤ 1.6).
    pub overhead_ratio: f64,
    /// Recording's share of the wall time (target ≤ 0.05).
    pub recording_share: f64,
    pub scene_build_ms: f64,
    pub sidecar_start_s: f64,
    pub simulated_s_per_trial: f64,
    pub throughput: Vec<Throughput>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Part {
    pub name: &'static str,
    pub seconds: f64,
    pub share: f64,
}

/// What `python -m ec_perception.sim.bench replay` measured, summed over the steady trials.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Alone {
    pub steps: u64,
    pub mujoco_s: f64,
    pub renders: u64,
    pub render_s: f64,
    pub detects: u64,
    pub inference_s: f64,
    /// Steps that fetched the truth (for the judge) and the sidecar's time filling it.
    #[serde(default)]
    pub truths: u64,
    #[serde(default)]
    pub truth_s: f64,
}

impl std::ops::AddAssign for Alone {
    fn add_assign(&mut self, other: Self) {
        self.steps += other.steps;
        self.mujoco_s += other.mujoco_s;
        self.renders += other.renders;
        self.render_s += other.render_s;
        self.detects += other.detects;
        self.inference_s += other.inference_s;
        self.truths += other.truths;
        self.truth_s += other.truth_s;
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Throughput {
    pub workers: usize,
    /// Once the workers are up: trials over the wall time less the first sidecar start (no trial
    /// can run before it; a worker pays its start once for all its trials, 1,500 for Table I).
    pub trials_per_s: f64,
    /// Over the one-worker rate measured in the same run.
    pub speedup: f64,
    /// Trials over the whole wall time, the workers' sidecar starts included.
    pub trials_per_s_with_start: f64,
    pub speedup_with_start: f64,
}

/// The shortest sidecar start among `out`'s trial results (s): until then no worker runs a trial.
fn first_sidecar_start_s(out: &Path) -> f64 {
    let starts = super::types::read_results(out).into_iter().filter_map(|r| r.timing).map(|t| t.sidecar.start_s).filter(|&s| s > 0.0);
    starts.reduce(f64::min).unwrap_or(0.0)
}

fn options(kind: &BenchKind, trials: u32, workers: usize, out: PathBuf) -> TrialsOptions {
    TrialsOptions {
        reuse_sidecars: true,
        pin_workers: false,
        ray: None,
        inference_threads: Some(TrialsOptions::cores_per_worker(workers)),
        experiment: kind.experiment,
        policies: vec![kind.subject.clone()],
        task_policies: Vec::new(),
        scenes: vec![kind.scene.clone()],
        n: trials,
        seed: 77,
        workers,
        out,
        record_every: 10,
        view_every: 0,
        time_limit_s: kind.experiment.time_limit_s(),
        grasp_params: None,
        urdf: ec_rig::env::default_urdf(),
        progress: false,
    }
}

/// Measures each of `kinds` with `trials` trials per measurement; `worker_counts` for throughput.
/// `pin_workers`: the throughput's runs with 2 or more workers pin them (`TrialsOptions::pin_workers`).
pub fn bench(kinds: &[BenchKind], trials: u32, worker_counts: &[usize], pin_workers: bool, out: &Path, progress: impl Fn(&str)) -> anyhow::Result<TrialsBench> {
    let _ = std::fs::remove_dir_all(out);
    let mut results = Vec::new();
    for kind in kinds {
        let name = kind.experiment.name();
        progress(&format!("{name}: {trials} trials with their commands logged, then replayed alone"));
        let logged = logged_trials(&options(kind, trials, 1, out.join(format!("{name}-logged"))))?;
        let mut alone = Alone::default();
        let mut through_loop = 0.0;
        for (i, (result, log)) in logged.iter().enumerate().skip(1) {
            through_loop += replay_through_loop(kind, result, log)?;
            alone += replay(kind, result, log, &out.join(format!("{name}-log-{i}.jsonl")))?;
        }
        let steady: Vec<&TrialResult> = logged.iter().skip(1).map(|(r, _)| r).collect();
        let count = steady.len() as f64;
        let timing = |f: &dyn Fn(&super::types::TrialTiming) -> f64| steady.iter().filter_map(|r| r.timing.as_ref()).map(f).sum::<f64>() / count;
        let wall = timing(&|t| t.wall_s);
        let exchanges = timing(&|t| t.sidecar.step_s + t.sidecar.render_s);
        let per = |s: f64| s / count;
        let needed = per(alone.mujoco_s + alone.render_s + alone.inference_s);
        let (build, recording) = (timing(&|t| t.sidecar.load_s), timing(&|t| t.recording_s));
        let mut parts = vec![
            ("scene build (in place)", build),
            ("MuJoCo stepping", per(alone.mujoco_s)),
            ("rendering", per(alone.render_s)),
            ("detector inference", per(alone.inference_s)),
            ("IPC and waiting", exchanges - needed),
            ("(replayed through the loop without control)", per(through_loop)),
            ("(steps with truth, in the trial)", timing(&|t| t.sidecar.truth_s)),
            ("(plain steps, in the trial)", timing(&|t| t.sidecar.step_s - t.sidecar.truth_s)),
            ("recording", recording),
            ("judging", timing(&|t| t.judging_s)),
            ("control and planning", timing(&|t| t.other_s)),
        ];
        parts.retain(|(name, s)| *s != 0.0 || !matches!(*name, "rendering" | "detector inference"));

        let mut throughput = Vec::new();
        for &workers in worker_counts {
            progress(&format!("{name}: {trials} trials with {workers} worker(s)"));
            let dir = out.join(format!("{name}-{workers}w"));
            let report = run_trials(&TrialsOptions { pin_workers, ..options(kind, trials, workers, dir.clone()) })?;
            let with_start = f64::from(trials) / report.wall_s;
            let rate = f64::from(trials) / (report.wall_s - first_sidecar_start_s(&dir)).max(1e-9);
            let (one, one_with_start) = throughput.first().map_or((rate, with_start), |t: &Throughput| (t.trials_per_s, t.trials_per_s_with_start));
            throughput.push(Throughput {
                workers,
                trials_per_s: rate,
                speedup: rate / one,
                trials_per_s_with_start: with_start,
                speedup_with_start: with_start / one_with_start,
            });
        }
        progress(&format!("{name}: {trials} trials with a sidecar started for each"));
        let fresh = run_trials(&TrialsOptions { reuse_sidecars: false, ..options(kind, trials, 1, out.join(format!("{name}-fresh"))) })?;
        let first = logged.first().and_then(|(r, _)| r.timing);
        results.push(KindBench {
            kind: name.to_string(),
            scene: kind.scene.clone(),
            trials,
            wall_s_per_trial: throughput.first().map_or(f64::NAN, |t| 1.0 / t.trials_per_s),
            fresh_sidecar_wall_s_per_trial: fresh.wall_s / f64::from(trials),
            parts: parts.into_iter().map(|(name, seconds)| Part { name, seconds, share: seconds / wall }).collect(),
            alone,
            overhead_ratio: wall / needed,
            recording_share: recording / wall,
            scene_build_ms: 1e3 * build,
            sidecar_start_s: first.map_or(f64::NAN, |t| t.sidecar.start_s),
            simulated_s_per_trial: steady.iter().map(|r| r.sim_time_s).sum::<f64>() / count,
            throughput,
        });
    }
    Ok(TrialsBench { cores: std::thread::available_parallelism().map_or(1, |n| n.get()), kinds: results })
}

/// Runs the trials one after another on one worker's sidecar, logging each one's commands.
fn logged_trials(options: &TrialsOptions) -> anyhow::Result<Vec<(TrialResult, Vec<LoggedCommand>)>> {
    let entries = load_entries(options)?;
    let entry = entries.first().context("no policy to trial")?;
    let robot = RobotFrames::load(&options.urdf)?;
    let mut pool = SidecarPool::new(true);
    pool.log_commands = true;
    let mut out = Vec::new();
    for index in 0..options.n {
        let job = Job { policy: 0, scene: options.scenes[0].clone(), index };
        let result = run_job(options, &mut pool, &robot, entry, &job)?;
        out.push((result, pool.last_log.take().unwrap_or_default()));
    }
    Ok(out)
}

/// Sends `log` through a sidecar of the trial's scene as the trial did, without the controller:
/// the loop's own cost over the stepping. Returns the exchanges' wall time (s).
fn replay_through_loop(kind: &BenchKind, result: &TrialResult, log: &[LoggedCommand]) -> anyhow::Result<f64> {
    use ec_rig::messages::command_flags;
    let session = ec_rig::sidecar::SessionConfig {
        scene: result.scene.clone(),
        seed: result.scene_seed,
        model: (kind.experiment == Experiment::Grasp).then(|| kind.subject.clone()),
        ..Default::default()
    };
    let mut sim = ec_rig::sidecar::SimSession::start(&session)?;
    let started = std::time::Instant::now();
    for command in log {
        match *command {
            LoggedCommand::MoveBase { dx, dy, dyaw, duration } => sim.move_base(dx, dy, dyaw, duration)?,
            LoggedCommand::Step { tau, gripper_width, gripper_force, flags } => {
                let arm = ec_control::ArmCommand { tau: tau.into(), gripper_width, gripper_force };
                sim.exchange(ec_rig::messages::command_kind::STEP, flags & (command_flags::RENDER | command_flags::DETECT | command_flags::PRIVILEGED), &arm)?;
            }
        }
    }
    let took = started.elapsed().as_secs_f64();
    sim.shutdown()?;
    Ok(took)
}

/// Replays `log` (the commands of `result`'s trial) in one Python process, timing each part alone.
fn replay(kind: &BenchKind, result: &TrialResult, log: &[LoggedCommand], file: &Path) -> anyhow::Result<Alone> {
    let mut text = String::new();
    for command in log {
        text.push_str(&serde_json::to_string(command)?);
        text.push('\n');
    }
    std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
    let mut command = ec_rig::env::perception_module("sim.bench")?;
    command.args(["replay", "--scene", &result.scene, "--seed", &result.scene_seed.to_string(), "--log"]).arg(file);
    if kind.experiment == Experiment::Grasp {
        command.arg("--model").arg(&kind.subject);
        if result.grasp.as_ref().and_then(|g| g.params).is_some_and(|p| !p.bar_proposals) {
            command.arg("--no-bar-proposals");
        }
    }
    let output = command.env("MUJOCO_GL", std::env::var("MUJOCO_GL").unwrap_or_else(|_| "egl".into())).output().context("running the replay")?;
    anyhow::ensure!(output.status.success(), "the replay failed: {}", String::from_utf8_lossy(&output.stderr).lines().last().unwrap_or(""));
    let alone: Alone = serde_json::from_slice(&output.stdout).context("parsing the replay's JSON")?;
    Ok(alone)
}
