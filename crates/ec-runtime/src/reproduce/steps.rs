//! The pipeline's steps: each one `ec` subcommand with the files it reads and writes, run as a
//! child process with its output in `DIR/logs/`, and stamped in `DIR/steps/` when it finished.
//! A step is skipped when its stamp holds the digest of its command and of what it reads, and
//! its outputs exist; anything else reruns it (a changed input reruns what depends on it).

use std::hash::Hasher;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use ec_rig::session::Fnv;
use serde::{Deserialize, Serialize};

/// One step of the pipeline.
#[derive(Debug, Clone)]
pub struct Step {
    /// A file-name-safe name, unique in the pipeline (`demo-lock1`, `trials-task-locks`).
    pub name: String,
    /// The group the report's time table puts it in (`demonstrations`, `training`, …).
    pub group: &'static str,
    /// `ec` arguments.
    pub args: Vec<String>,
    /// Files the step reads (their content is part of its digest).
    pub inputs: Vec<PathBuf>,
    /// Files the step writes: all must exist for the step to count as done.
    pub outputs: Vec<PathBuf>,
    /// Expected wall time (s) on these 2 cores, for the progress display's ETA.
    pub expected_s: f64,
}

/// The commit this binary was built from (`build.rs`).
pub const BUILD_COMMIT: &str = env!("EC_BUILD_COMMIT");

/// What `DIR/steps/<name>.json` records of a finished step.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stamp {
    pub name: String,
    pub group: String,
    pub digest: String,
    pub wall_s: f64,
    pub finished: String,
    pub args: Vec<String>,
    /// The commit the `ec` that ran the step was built from (empty in stamps from before).
    #[serde(default)]
    pub commit: String,
}

/// Why the pipeline stopped.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error("step {name} failed (exit {code}): {reason}\n  its log: {log}\n  rerun the same command to resume from this step")]
    Failed { name: String, code: i32, reason: String, log: String },
    #[error("step {name} was interrupted; rerun the same command to resume from it")]
    Interrupted { name: String },
    #[error("step {name}: cannot read its input {path}: {message}")]
    Input { name: String, path: String, message: String },
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
}

/// FNV-1a of a file's bytes, streamed.
fn hash_file(h: &mut Fnv, path: &Path) -> std::io::Result<()> {
    let mut file = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            return Ok(());
        }
        h.write(&buf[..n]);
    }
}

impl Step {
    /// The digest of the command and of the content of every input.
    pub fn digest(&self, shared_inputs: &[PathBuf]) -> Result<String, StepError> {
        let mut h = Fnv::default();
        for a in &self.args {
            h.write(a.as_bytes());
            h.write(&[0]);
        }
        for path in self.inputs.iter().chain(shared_inputs) {
            hash_file(&mut h, path).map_err(|e| StepError::Input { name: self.name.clone(), path: path.display().to_string(), message: e.to_string() })?;
        }
        Ok(format!("{:016x}", h.finish()))
    }
}

/// Where a pipeline keeps its stamps and logs.
pub struct Ledger {
    pub dir: PathBuf,
}

impl Ledger {
    fn stamp_path(&self, name: &str) -> PathBuf {
        self.dir.join("steps").join(format!("{name}.json"))
    }

    pub fn log_path(&self, name: &str) -> PathBuf {
        self.dir.join("logs").join(format!("{name}.log"))
    }

    pub fn stamp(&self, name: &str) -> Option<Stamp> {
        serde_json::from_str(&std::fs::read_to_string(self.stamp_path(name)).ok()?).ok()
    }

    /// Whether `step` is done with this digest (stamped, outputs present).
    pub fn done(&self, step: &Step, digest: &str) -> bool {
        self.stamp(&step.name).is_some_and(|s| s.digest == digest) && step.outputs.iter().all(|o| o.exists())
    }

    /// Runs `step` (`ec` = this executable), its stdout and stderr into its log; stamps it.
    pub fn run(&self, step: &Step, digest: &str) -> Result<Stamp, StepError> {
        let log_path = self.log_path(&step.name);
        let write_error = |path: &Path, e: std::io::Error| StepError::Write { path: path.display().to_string(), message: e.to_string() };
        for dir in [log_path.parent(), self.stamp_path(&step.name).parent()].into_iter().flatten() {
            std::fs::create_dir_all(dir).map_err(|e| write_error(dir, e))?;
        }
        for out in &step.outputs {
            if let Some(dir) = out.parent() {
                std::fs::create_dir_all(dir).map_err(|e| write_error(dir, e))?;
            }
        }
        // A step rerun: the old stamp goes first, so a step killed half-way is never "done".
        let _ = std::fs::remove_file(self.stamp_path(&step.name));
        let log = std::fs::File::create(&log_path).map_err(|e| write_error(&log_path, e))?;
        let err = log.try_clone().map_err(|e| write_error(&log_path, e))?;
        let exe = std::env::current_exe().map_err(|e| write_error(Path::new("ec"), e))?;
        let started = Instant::now();
        let status = Command::new(exe).args(&step.args).stdin(Stdio::null()).stdout(log).stderr(err).status().map_err(|e| StepError::Failed {
            name: step.name.clone(),
            code: -1,
            reason: e.to_string(),
            log: log_path.display().to_string(),
        })?;
        let wall_s = started.elapsed().as_secs_f64();
        if ec_rig::interrupt::requested() || status.code() == Some(130) {
            return Err(StepError::Interrupted { name: step.name.clone() });
        }
        if !status.success() {
            return Err(StepError::Failed {
                name: step.name.clone(),
                code: status.code().unwrap_or(-1),
                reason: last_error_line(&log_path),
                log: log_path.display().to_string(),
            });
        }
        let stamp = Stamp {
            name: step.name.clone(),
            group: step.group.into(),
            digest: digest.into(),
            wall_s,
            finished: now_utc(),
            args: step.args.clone(),
            commit: BUILD_COMMIT.into(),
        };
        let path = self.stamp_path(&step.name);
        crate::trials::write_file_atomic(&path, &serde_json::to_string_pretty(&stamp).unwrap_or_default()).map_err(|e| write_error(&path, e))?;
        Ok(stamp)
    }
}

/// The line of a failed step's log that says why: its last `error:` line, else its last line.
fn last_error_line(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    lines.iter().rev().find(|l| l.starts_with("error")).or(lines.last()).map_or_else(|| "no output".into(), |l| l.to_string())
}

/// UTC now as `YYYY-MM-DDTHH:MM:SSZ` (no date library: days from the civil calendar).
pub fn now_utc() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_digest_changes_with_an_input_and_with_the_command() {
        let dir = std::env::temp_dir().join(format!("ec-steps-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("in.txt");
        std::fs::write(&input, "a").unwrap();
        let step = Step { name: "s".into(), group: "g", args: vec!["x".into()], inputs: vec![input.clone()], outputs: vec![], expected_s: 1.0 };
        let d1 = step.digest(&[]).unwrap();
        assert_eq!(d1, step.digest(&[]).unwrap());
        std::fs::write(&input, "b").unwrap();
        let d2 = step.digest(&[]).unwrap();
        assert_ne!(d1, d2);
        let other = Step { args: vec!["y".into()], ..step.clone() };
        assert_ne!(d2, other.digest(&[]).unwrap());
        std::fs::remove_file(&input).unwrap();
        assert!(matches!(step.digest(&[]), Err(StepError::Input { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn utc_dates_are_civil() {
        let s = now_utc();
        assert_eq!(s.len(), 20, "{s}");
        assert!(s.starts_with("20") && s.ends_with('Z'), "{s}");
    }
}
