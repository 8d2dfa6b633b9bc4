//! What every trial watches at each step, whatever it runs: Ctrl-C, the digest of the states, the
//! peak of the filtered applied force, the time limit, and the recording of ticks and truth.

use ec_augment::contact_forces::ContactForces;
use ec_augment::{Execution, Phase};
use ec_control::events::LowPass;
use ec_control::{ArmCommand, EventThresholds, Interrupt, SafetyFlags};
use ec_rig::frames::RobotFrames;
use ec_rig::messages::{PrivilegedState, RobotState};
use ec_rig::recorder::RecordOptions;
use ec_rig::recorder::{RecordError, Recorder};
use ec_rig::session::Fnv;

use ec_rig::messages::SCHEMA_PRIVILEGED_STATE;

use super::types::{recording_path, Job, PolicyEntry, TrialsOptions, TOPIC_TRUTH};

/// The trial's recording (when `--record-every` is not 0), its truth topic and `topics` added:
/// (topic, schema name, schema). `subject`: the metadata key of the trialled file.
pub(crate) fn trial_recorder(
    options: &TrialsOptions,
    entry: &PolicyEntry,
    job: &Job,
    seed: u64,
    subject: &str,
    topics: &[(&'static str, &str, &str)],
) -> anyhow::Result<Option<Recorder>> {
    if options.record_every == 0 {
        return Ok(None);
    }
    let path = recording_path(&options.out, &entry.id, &job.scene, job.index);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let meta = std::collections::BTreeMap::from([
        ("scene".to_string(), job.scene.clone()),
        ("seed".to_string(), seed.to_string()),
        ("kind".to_string(), format!("trial_{}", options.experiment.name())),
        (subject.to_string(), entry.path.display().to_string()),
        ("method".to_string(), entry.method.clone()),
    ]);
    let mut r = Recorder::create_with(&path, &meta, RecordOptions { overwrite: true })?;
    r.add_topic(TOPIC_TRUTH, "ec.PrivilegedState", SCHEMA_PRIVILEGED_STATE)?;
    for (topic, name, schema) in topics {
        r.add_topic(topic, name, schema)?;
    }
    Ok(Some(r))
}

/// Why the trial's loop was stopped from the observer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Stop {
    /// The trial's simulated-time limit: judged (as a timeout), not an error.
    TimeLimit,
    /// SIGINT/SIGTERM: the trial is not done and reruns on resume.
    Signal,
    /// Writing the recording failed.
    Recording(String),
}

pub(crate) struct TrialWatch<'a> {
    robot: &'a RobotFrames,
    pub recorder: Option<Recorder>,
    record_every: u64,
    filter: LowPass<f64>,
    pub peak_force: f64,
    /// The policy's applied-force figures (fed by the opening's observer).
    pub forces: ContactForces,
    digest: Fnv,
    time_limit: f64,
    t0: f64,
    dt: f64,
    stop: Option<Stop>,
    last_truth_step: u64,
    /// Wall time spent writing the recording (s).
    pub recording_s: f64,
}

impl<'a> TrialWatch<'a> {
    /// `t0`: the trial's start (simulated s); `dt`: the plant's period.
    pub fn new(robot: &'a RobotFrames, recorder: Option<Recorder>, record_every: u64, time_limit: f64, t0: f64, dt: f64) -> Self {
        Self {
            robot,
            recorder,
            record_every,
            filter: LowPass::new(EventThresholds::default().force_filter_s),
            peak_force: 0.0,
            forces: ContactForces::default(),
            digest: Fnv::default(),
            time_limit,
            t0,
            dt,
            stop: None,
            last_truth_step: u64::MAX,
            recording_s: 0.0,
        }
    }

    fn halt(&mut self, stop: Stop) -> Interrupt {
        let message = match &stop {
            Stop::TimeLimit => "time limit".to_string(),
            Stop::Signal => "interrupted".to_string(),
            Stop::Recording(e) => format!("recording failed: {e}"),
        };
        self.stop = Some(stop);
        Interrupt(message)
    }

    /// The checks of every step: a signal, the digest, the force peak (`applied_force`: |applied
    /// force| N), the time limit.
    pub fn check(&mut self, raw: &RobotState, applied_force: f64) -> Result<(), Interrupt> {
        if ec_rig::interrupt::requested() {
            return Err(self.halt(Stop::Signal));
        }
        self.digest.write_state(raw);
        self.peak_force = self.peak_force.max(self.filter.update(applied_force, self.dt));
        if raw.time - self.t0 > self.time_limit {
            return Err(self.halt(Stop::TimeLimit));
        }
        Ok(())
    }

    /// Writes to the recording, if there is one; a failure stops the loop.
    pub fn record(&mut self, f: impl FnOnce(&mut Recorder) -> Result<(), RecordError>) -> Result<(), Interrupt> {
        let Some(rec) = self.recorder.as_mut() else { return Ok(()) };
        let started = std::time::Instant::now();
        let written = f(rec);
        self.recording_s += started.elapsed().as_secs_f64();
        written.map_err(|e| self.halt(Stop::Recording(e.to_string())))
    }

    /// Finishes the recording, if there is one: its path.
    pub fn finish_recording(&mut self) -> anyhow::Result<Option<String>> {
        let Some(rec) = self.recorder.take() else { return Ok(None) };
        let started = std::time::Instant::now();
        let path = rec.finish()?;
        self.recording_s += started.elapsed().as_secs_f64();
        Ok(Some(path.display().to_string()))
    }

    /// Records the tick every `record_every` steps (stamped with the time its command was computed
    /// at) and the truth whenever the sidecar sent a new one.
    pub fn record_tick(&mut self, raw: &RobotState, command: &ArmCommand, safety: &SafetyFlags, truth: Option<PrivilegedState>) -> Result<(), Interrupt> {
        let (robot, every, last_truth, dt) = (self.robot, self.record_every, self.last_truth_step, self.dt);
        let mut new_truth_step = None;
        self.record(|rec| {
            if every > 0 && raw.step.is_multiple_of(every) {
                rec.tick(robot, raw.time - dt, command, safety, raw, None)?;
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

    /// Records the third-person view the rig's latest step fetched, if it did.
    pub fn record_view(&mut self, rig: &ec_rig::rig::SimRig<'_>) -> Result<(), Interrupt> {
        match rig.view_frame() {
            Some(view) => self.record(|rec| ec_rig::images::record_view(rec, view)),
            None => Ok(()),
        }
    }

    /// Records the policy's phase (step index or hold) on `topic` when it changed since `last`.
    pub fn record_phase(&mut self, topic: &'static str, last: &mut Option<Phase>, phase: &Phase, time: f64) -> Result<(), Interrupt> {
        if last.as_ref() == Some(phase) {
            return Ok(());
        }
        let (name, step) = match phase {
            Phase::Step { index } => ("step", Some(*index)),
            _ => ("hold", None),
        };
        self.record(|rec| rec.json(topic, time, &serde_json::json!({"timestamp": ec_rig::recorder::stamp(time), "phase": name, "step": step})))?;
        *last = Some(phase.clone());
        Ok(())
    }

    /// What a policy run's outcome is to the trial: its execution, `None` when the time limit
    /// ended it (judged as a timeout), else the error (a signal, the recording, the sidecar).
    pub fn execution<E: std::error::Error + Send + Sync + 'static>(
        &mut self,
        outcome: Result<Execution, ec_control::RunError<E>>,
    ) -> anyhow::Result<Option<Execution>> {
        use ec_control::RunError;
        match outcome {
            Ok(e) => Ok(Some(e)),
            Err(RunError::Interrupted(_)) if self.timed_out() => Ok(None),
            Err(RunError::Interrupted(_)) => Err(self.interruption()),
            Err(RunError::Plant(e)) => Err(anyhow::Error::new(e).context("the sidecar failed during the trial")),
            Err(e) => Err(anyhow::anyhow!("{e}")),
        }
    }

    pub fn timed_out(&self) -> bool {
        self.stop == Some(Stop::TimeLimit)
    }

    /// The error of a loop this observer interrupted for another reason than the time limit.
    pub fn interruption(&mut self) -> anyhow::Error {
        match self.stop.take() {
            Some(Stop::Recording(e)) => anyhow::anyhow!("recording failed: {e}"),
            _ => ec_rig::interrupt::Interrupted(ec_rig::interrupt::signal().unwrap_or(ec_rig::interrupt::SIGINT)).into(),
        }
    }

    pub fn digest(&self) -> String {
        format!("{:016x}", std::hash::Hasher::finish(&self.digest))
    }
}
