//! `ec trials worker BATCH.json`: the trials of one batch, run by the local workers' code path
//! (one sidecar rebuilt in place per trial), one JSON line per finished trial on stdout. A Ray
//! task runs it on its node (`ec_perception.ray_trials`); any other engine can.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_rig::frames::RobotFrames;
use ec_rig::pool::SidecarPool;
use serde::{Deserialize, Serialize};

use super::jobs::{load_entries, run_job};
use super::types::{Job, TrialResult, TrialsOptions};

/// What a worker runs: the run's options (its policies and `out` as the worker sees them) and
/// its share of the jobs.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct WorkerBatch {
    pub options: TrialsOptions,
    pub jobs: Vec<Job>,
}

/// One finished trial as a worker reports it: its result, or why it errored.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct WorkerLine {
    pub policy: usize,
    pub scene: String,
    pub index: u32,
    #[serde(default)]
    pub result: Option<TrialResult>,
    #[serde(default)]
    pub error: Option<String>,
    /// Where the engine put the trial's recording (set by the Ray driver, not the worker).
    #[serde(default)]
    pub recording_file: Option<PathBuf>,
}

/// Runs `batch_file`'s jobs; returns whether a signal cut the batch short (its unfinished
/// trials are not reported: they rerun on resume).
pub fn run_worker(batch_file: &Path) -> anyhow::Result<bool> {
    let text = std::fs::read_to_string(batch_file).with_context(|| format!("cannot read {}", batch_file.display()))?;
    let batch: WorkerBatch = serde_json::from_str(&text).with_context(|| format!("{}: not a worker batch", batch_file.display()))?;
    let options = TrialsOptions { ray: None, progress: false, ..batch.options };
    std::fs::create_dir_all(&options.out).with_context(|| format!("cannot create {}", options.out.display()))?;
    let entries = load_entries(&options)?;
    let robot = RobotFrames::load(&options.urdf)?;
    let mut sidecars = SidecarPool::new(options.reuse_sidecars);
    let _defer = ec_rig::interrupt::defer();
    let stdout = std::io::stdout();
    for job in batch.jobs {
        if ec_rig::interrupt::requested() {
            return Ok(true);
        }
        let entry = entries.get(job.policy).with_context(|| format!("job names policy {} of {}", job.policy, entries.len()))?;
        let (result, error) = match run_job(&options, &mut sidecars, &robot, entry, &job) {
            Ok(r) => (Some(r), None),
            Err(e) if e.downcast_ref::<ec_rig::interrupt::Interrupted>().is_some() || ec_rig::interrupt::requested() => return Ok(true),
            Err(e) => (None, Some(format!("{e:#}"))),
        };
        let line = WorkerLine { policy: job.policy, scene: job.scene, index: job.index, result, error, recording_file: None };
        let mut out = stdout.lock();
        writeln!(out, "{}", serde_json::to_string(&line)?)?;
        out.flush()?;
    }
    Ok(false)
}
