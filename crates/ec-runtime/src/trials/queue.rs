//! The queue: what is done already (resume), the workers that take the rest, the tables
//! rewritten after every trial.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use anyhow::Context;
use ec_augment::judge::Outcome;
use ec_rig::frames::RobotFrames;
use ec_rig::pool::SidecarPool;
use serde::Serialize;

use super::jobs::{load_entries, run_job, Worker};
use super::table::{cells, running_rates, write_tables, Cell};
use super::types::{check_scenes, result_path, write_atomic, Job, PolicyEntry, TrialResult, TrialsError, TrialsOptions};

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
    // A scene or a policy named twice is run once (one row, one set of files); the full task's
    // (model, policy) pairs are made unique by their entries' ids.
    let policies = if options.task_policies.is_empty() { unique(&options.policies) } else { options.policies.clone() };
    let options = &TrialsOptions { scenes: unique(&options.scenes), policies, ..options.clone() };
    check_scenes(&options.scenes)?;
    let policies = load_entries(options)?;
    std::fs::create_dir_all(&options.out).map_err(|e| TrialsError::Unwritable { path: options.out.clone(), message: e.to_string() })?;
    ec_rig::env::ensure_writable_dir(&options.out).map_err(|e| TrialsError::Unwritable { path: options.out.clone(), message: e.to_string() })?;

    let _lock = lock_out(&options.out)?;
    // What is done already (resume), what is left.
    let mut results: BTreeMap<(usize, String, u32), TrialResult> = BTreeMap::new();
    let mut jobs = VecDeque::new();
    for index in 0..options.n {
        for scene in &options.scenes {
            for (p, entry) in policies.iter().enumerate() {
                let path = result_path(&options.out, &entry.id, scene, index);
                match std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<TrialResult>(&t).ok()) {
                    Some(done) if done.outcome != Outcome::Errored => {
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
    let (tx, rx) = mpsc::channel::<(Job, anyhow::Result<TrialResult>)>();
    let handles = match &options.ray {
        None => local_workers(options, &policies, jobs, &tx),
        // Everything done already (a resumed run): no cluster to connect to.
        Some(_) if jobs.is_empty() => Vec::new(),
        Some(address) => vec![super::ray::start(options, &policies, jobs.into(), address, tx.clone())?],
    };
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

/// `options.workers` threads, each with its sidecar, taking jobs from one queue.
fn local_workers(
    options: &TrialsOptions,
    policies: &Arc<Vec<PolicyEntry>>,
    jobs: VecDeque<Job>,
    tx: &mpsc::Sender<(Job, anyhow::Result<TrialResult>)>,
) -> Vec<Worker> {
    let total = jobs.len();
    let queue = Arc::new(Mutex::new(jobs));
    let mut handles = Vec::new();
    for worker_index in 0..options.workers.min(total.max(1)) {
        let (queue, tx, policies, options) = (Arc::clone(&queue), tx.clone(), Arc::clone(policies), options.clone());
        handles.push(std::thread::spawn(move || -> anyhow::Result<()> {
            if options.pin_workers && options.workers > 1 {
                match ec_rig::cpu::pin_current_thread(worker_index) {
                    Ok(cpu) => tracing::debug!(worker_index, cpu, "worker and its sidecar pinned"),
                    Err(e) => tracing::warn!(worker_index, error = %e, "worker not pinned to a core"),
                }
            }
            let robot = RobotFrames::load(&options.urdf)?;
            let mut sidecars = SidecarPool::new(options.reuse_sidecars);
            loop {
                if ec_rig::interrupt::requested() {
                    return Ok(());
                }
                let Some(job) = queue.lock().unwrap_or_else(|p| p.into_inner()).pop_front() else { return Ok(()) };
                let result = run_job(&options, &mut sidecars, &robot, &policies[job.policy], &job);
                if tx.send((job, result)).is_err() {
                    return Ok(());
                }
            }
        }));
    }
    handles
}

pub(crate) fn unique<T: PartialEq + Clone>(items: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for item in items {
        if !out.contains(item) {
            out.push(item.clone());
        }
    }
    out
}

/// Holds `out/.lock` for the run: a second run on the same directory would run every trial again.
fn lock_out(out: &std::path::Path) -> anyhow::Result<std::fs::File> {
    let path = out.join(".lock");
    let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path).with_context(|| format!("cannot open {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(TrialsError::Busy { out: out.to_path_buf() }.into()),
        Err(std::fs::TryLockError::Error(e)) => Err(anyhow::Error::new(e).context(format!("cannot lock {}", path.display()))),
    }
}

fn progress_bar(show: bool, total: u64) -> Option<indicatif::ProgressBar> {
    if !show || total == 0 {
        return None;
    }
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} trials {elapsed_precise} (eta {eta}) {msg}").expect("valid template"));
    Some(bar)
}

fn errored(options: &TrialsOptions, entry: &PolicyEntry, job: &Job, error: &anyhow::Error) -> TrialResult {
    tracing::warn!("trial {} {} #{}: errored: {error:#}", entry.id, job.scene, job.index);
    TrialResult { outcome: Outcome::Errored, reason: Some(format!("{error:#}")), ..TrialResult::of(options, entry, job) }
}
