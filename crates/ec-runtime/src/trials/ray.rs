//! `--ray ADDRESS`: the jobs run as Ray tasks on a cluster instead of local threads. The Python
//! driver (`python -m ec_perception.ray_trials`) batches them, ships the policy and model files,
//! and runs `ec trials worker` in each task on its node; every finished trial comes back as one
//! JSON line (recording alongside), and goes through the same result path as a local one.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{mpsc, Arc};

use anyhow::Context;
use serde::Serialize;

use super::jobs::Worker;
use super::types::{recording_path, Job, PolicyEntry, TrialResult, TrialsOptions};
use super::worker::{WorkerBatch, WorkerLine};

/// Ray is an optional dependency: `./scripts/setup.sh --with-ray` installs the pinned version.
#[derive(Debug, thiserror::Error)]
pub enum RayError {
    #[error("--ray: Ray is not installed in {python} ({detail}); install the pinned version with ./scripts/setup.sh --with-ray")]
    Missing { python: String, detail: String },
    #[error("{missing} of {total} trials did not come back from Ray{why}; the finished ones are in {out}: rerun the same command to resume")]
    Incomplete { missing: usize, total: usize, why: String, out: PathBuf },
}

/// What the driver reads: the batch (with the head's paths), the files each task needs, where
/// recordings come back to, and the project root workers run `ec` from.
#[derive(Serialize)]
struct Manifest<'a> {
    address: &'a str,
    batch: WorkerBatch,
    /// Per policy: the files to copy into the task's folder (the policy or model, and its card;
    /// for the full task, its policy last).
    ship: Vec<Vec<PathBuf>>,
    incoming: PathBuf,
    root: PathBuf,
}

/// Checks that Ray can be imported, with the error a user can act on.
fn check_ray() -> anyhow::Result<()> {
    let python = ec_rig::env::python();
    let out = std::process::Command::new(&python).args(["-c", "import ray"]).output().with_context(|| format!("starting {}", python.display()))?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let detail = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("import failed").trim().to_string();
    Err(RayError::Missing { python: python.display().to_string(), detail }.into())
}

/// Starts the driver for `jobs` and a thread that turns its lines into results on `tx`.
pub(crate) fn start(
    options: &TrialsOptions,
    policies: &Arc<Vec<PolicyEntry>>,
    jobs: Vec<Job>,
    address: &str,
    tx: mpsc::Sender<(Job, anyhow::Result<TrialResult>)>,
) -> anyhow::Result<Worker> {
    check_ray()?;
    let incoming = options.out.join(".ray-incoming");
    std::fs::create_dir_all(&incoming).with_context(|| format!("cannot create {}", incoming.display()))?;
    // The full task's policy travels with its model, last in the group.
    let ship = policies
        .iter()
        .map(|e| {
            let card = crate::model_card::ModelCard::path_for(&e.path);
            std::iter::once(e.path.clone()).chain(card.exists().then_some(card)).chain(e.opener.clone()).collect()
        })
        .collect();
    let total = jobs.len();
    let batch = WorkerBatch { options: TrialsOptions { ray: None, progress: false, ..options.clone() }, jobs };
    let manifest = Manifest { address, batch, ship, incoming: incoming.clone(), root: ec_rig::env::project_root() };
    let manifest_path = incoming.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::to_string(&manifest)?).with_context(|| format!("writing {}", manifest_path.display()))?;
    let mut command = ec_rig::env::perception_module("ray_trials")?;
    let mut child = command
        .arg("--manifest")
        .arg(&manifest_path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting python -m ec_perception.ray_trials")?;
    let stdout = child.stdout.take().context("the Ray driver's output")?;
    // Ctrl-C in a terminal reaches the driver too; a signal sent to `ec` alone is passed on, so
    // the driver cancels its tasks (their workers and sidecars go with them).
    let child = Arc::new(std::sync::Mutex::new(child));
    let watched = Arc::clone(&child);
    std::thread::spawn(move || loop {
        std::thread::sleep(std::time::Duration::from_millis(100));
        let mut driver = watched.lock().unwrap_or_else(|p| p.into_inner());
        if !matches!(driver.try_wait(), Ok(None)) {
            return; // gone (and reaped under this lock: its pid is not signalled after reuse)
        }
        if ec_rig::interrupt::requested() {
            // SAFETY: kill has no memory preconditions; the child is alive and not reaped.
            unsafe { libc::kill(driver.id() as libc::pid_t, libc::SIGINT) };
            return;
        }
    });
    let (policies, out) = (Arc::clone(policies), options.out.clone());
    let incoming = incoming.clone();
    Ok(std::thread::spawn(move || -> anyhow::Result<()> {
        let mut returned = 0;
        let mut why = String::new();
        let mut fatal = None;
        for line in BufReader::new(stdout).lines() {
            let line = line.context("reading the Ray driver's output")?;
            if let Some(reason) = line.strip_prefix("fatal: ") {
                fatal = Some(reason.to_string());
                continue;
            }
            if let Some(reason) = line.strip_prefix("failed: ") {
                why = format!(" ({reason})");
                continue;
            }
            let Ok(report) = serde_json::from_str::<WorkerLine>(&line) else {
                tracing::warn!("the Ray driver printed: {line}");
                continue;
            };
            let job = Job { policy: report.policy, scene: report.scene.clone(), index: report.index };
            let result = arrived(&policies, &out, &job, report);
            returned += 1;
            if tx.send((job, result)).is_err() {
                break;
            }
        }
        let status = loop {
            if let Some(status) = child.lock().unwrap_or_else(|p| p.into_inner()).try_wait().context("waiting for the Ray driver")? {
                break status;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let _ = std::fs::remove_file(&manifest_path);
        let _ = std::fs::remove_dir(&incoming); // only when empty: recordings not moved stay
        if let Some(reason) = fatal {
            anyhow::bail!("{reason}");
        }
        if returned < total && !ec_rig::interrupt::requested() {
            if why.is_empty() && !status.success() {
                why = format!(" (the driver exited with {status})");
            }
            return Err(RayError::Incomplete { missing: total - returned, total, why, out }.into());
        }
        Ok(())
    }))
}

/// A trial as it came back: its result with the head's policy path and the recording moved to
/// where a local run writes it.
fn arrived(policies: &[PolicyEntry], out: &Path, job: &Job, report: WorkerLine) -> anyhow::Result<TrialResult> {
    let entry = policies.get(job.policy).context("a result for an unknown policy")?;
    let mut result = match (report.result, report.error) {
        (Some(r), _) => r,
        (None, error) => anyhow::bail!("{}", error.unwrap_or_else(|| "the worker reported no result".into())),
    };
    result.policy = entry.label();
    result.recording = match report.recording_file {
        Some(file) => {
            let to = recording_path(out, &entry.id, &job.scene, job.index);
            if let Some(dir) = to.parent() {
                std::fs::create_dir_all(dir)?;
            }
            std::fs::rename(&file, &to).with_context(|| format!("moving {} to {}", file.display(), to.display()))?;
            Some(to.display().to_string())
        }
        None => None,
    };
    Ok(result)
}
