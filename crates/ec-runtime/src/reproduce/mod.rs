//! `ec reproduce`: Table I from nothing, as one resumable pipeline of `ec` steps (`steps`), and
//! the report that lays it out like the paper (`report`).
//!
//! Layout of `DIR`:
//! - `demos/`, `policies/`, `datasets/`, `models/`: what the demonstrations, the augmentations
//!   and the trainings made;
//! - `trials/<row>-<locks|drawers>/`: each trial run's own `--out` (results, recordings, tables);
//! - `steps/<step>.json`: a finished step's stamp (digest of its command and inputs, wall time);
//! - `logs/<step>.log`: each step's output;
//! - `report.md`, `report.html` (self-contained) and `report/` (its pictures).

mod html;
mod plan;
mod report;
mod steps;

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;

pub use plan::{plan, ReproduceOptions, Sizes, ROW_NAMES};
pub use report::write_report;
pub use steps::{now_utc, Ledger, Stamp, Step, StepError};

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct ReproduceSummary {
    pub out: PathBuf,
    pub steps_run: usize,
    pub steps_skipped: usize,
    /// The steps this run ran, in order.
    pub ran: Vec<String>,
    pub wall_s: f64,
    pub report: PathBuf,
}

/// Every mechanism spec: a changed spec reruns what used it.
fn spec_files() -> Vec<PathBuf> {
    let dir = crate::trials::mechanisms_dir();
    crate::trials::available_mechanisms().into_iter().map(|name| dir.join(format!("{name}.toml"))).collect()
}

/// Runs the pipeline's unfinished steps in order, then writes the report.
pub fn reproduce(options: &ReproduceOptions) -> anyhow::Result<ReproduceSummary> {
    let wall = Instant::now();
    std::fs::create_dir_all(&options.out).map_err(|e| anyhow::anyhow!("--out: cannot create {}: {e}", options.out.display()))?;
    ec_rig::env::ensure_writable_dir(&options.out).map_err(|e| anyhow::anyhow!("--out: cannot write to {}: {e}", options.out.display()))?;
    let steps = plan(options);
    let ledger = Ledger { dir: options.out.clone() };
    let specs = spec_files();
    let total: f64 = steps.iter().map(|s| s.expected_s).sum();
    let bar = progress_bar(options.progress, total);
    let (mut ran, mut skipped) = (Vec::new(), 0);
    for step in &steps {
        let digest = step.digest(&specs)?;
        if ledger.done(step, &digest) {
            skipped += 1;
            if let Some(b) = &bar {
                b.inc(step.expected_s.round() as u64);
            }
            continue;
        }
        if let Some(b) = &bar {
            b.set_message(step.name.clone());
        } else if options.progress {
            eprintln!("[reproduce] {}", step.name);
        }
        tracing::info!("step {}: ec {}", step.name, step.args.join(" "));
        ledger.run(step, &digest)?;
        ran.push(step.name.clone());
        if let Some(b) = &bar {
            b.inc(step.expected_s.round() as u64);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let report = write_report(options, &steps, &ledger)?;
    Ok(ReproduceSummary { out: options.out.clone(), steps_run: ran.len(), ran, steps_skipped: skipped, wall_s: wall.elapsed().as_secs_f64(), report })
}

/// One bar for the whole pipeline, in expected seconds of work (its ETA follows the real pace).
fn progress_bar(show: bool, total_s: f64) -> Option<indicatif::ProgressBar> {
    if !show || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return None;
    }
    let bar = indicatif::ProgressBar::new(total_s.round().max(1.0) as u64);
    let style = indicatif::ProgressStyle::with_template("reproduce [{elapsed_precise}] {wide_bar} {percent:>3}% ETA {eta} {msg}")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style);
    bar.enable_steady_tick(std::time::Duration::from_secs(1));
    Some(bar)
}
