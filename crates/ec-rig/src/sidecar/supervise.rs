//! Supervision of a sidecar that has not answered yet: how long a command may take, and whether
//! a silent sidecar is stopped, idle or still working (from /proc).

use std::time::Duration;

use crate::messages::command_flags;

/// A stopped or idle sidecar that has not answered a command within this time is reported.
pub const RESPONSE_TIMEOUT: Duration = Duration::from_millis(1000);
/// The longest a plain command (step, ping, reset) may take while the sidecar is alive and busy.
pub const BUSY_STEP_TIMEOUT: Duration = Duration::from_secs(10);
/// The longest a step that renders the wrist camera may take.
pub const RENDER_TIMEOUT: Duration = Duration::from_secs(30);
/// The longest the session's first render may take (GL context, shaders, textures).
pub const FIRST_RENDER_TIMEOUT: Duration = Duration::from_secs(60);

/// How long one wait for an answer may last (see the module documentation).
#[derive(Debug, Clone, Copy)]
pub(super) struct Patience {
    /// After this, a stopped or idle sidecar is reported.
    pub(super) liveness: Duration,
    /// After this, any sidecar is reported.
    pub(super) limit: Duration,
}

/// How long the answer to a command with `flags` may take (`rendered`: the sidecar has rendered).
pub(super) fn patience_for(flags: u32, rendered: bool) -> Patience {
    let limit = if flags & command_flags::RENDER == 0 {
        BUSY_STEP_TIMEOUT
    } else if rendered {
        RENDER_TIMEOUT
    } else {
        FIRST_RENDER_TIMEOUT
    };
    Patience { liveness: RESPONSE_TIMEOUT, limit }
}

/// Decides when an unanswered command is reported, from samples of the sidecar's /proc state.
#[derive(Debug)]
pub(super) struct Watch {
    patience: Patience,
    /// Last sign of life: when (time into the wait) and the CPU ticks used by then.
    progress: Option<(Duration, u64)>,
}

impl Watch {
    pub(super) fn new(patience: Patience) -> Self {
        Self { patience, progress: None }
    }

    /// `elapsed` into the wait, with `sample` giving the sidecar's state letter and CPU ticks
    /// (read only from half the liveness time on): `Some((timeout, why))` to report it now.
    pub(super) fn judge(&mut self, elapsed: Duration, sample: impl FnOnce() -> Option<(char, u64)>) -> Option<(Duration, &'static str)> {
        let Patience { liveness, limit } = self.patience;
        if elapsed > limit {
            return Some((limit, "alive but still working on it"));
        }
        if elapsed <= liveness / 2 {
            return None;
        }
        match sample()? {
            ('T' | 't', _) => (elapsed > liveness).then_some((liveness, "it is stopped")),
            // Runnable, running, or in uninterruptible IO (a loaded machine): alive and busy.
            ('R' | 'D', cpu) => {
                self.progress = Some((elapsed, cpu));
                None
            }
            (_, cpu) => match self.progress {
                Some((_, before)) if cpu > before => {
                    self.progress = Some((elapsed, cpu));
                    None
                }
                Some((since, _)) => (elapsed > liveness && elapsed - since >= liveness / 2).then_some((liveness, "it is idle: sleeping without using CPU")),
                None => {
                    self.progress = Some((elapsed, cpu));
                    None
                }
            },
        }
    }
}

/// What /proc says about the sidecar process: its state letter and CPU time in clock ticks
/// (all threads: the renderer's worker threads count).
pub(super) fn proc_sample(pid: u32) -> Option<(char, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name may hold spaces and parentheses: fields start after the last ')'.
    let mut fields = stat.get(stat.rfind(')')? + 1..)?.split_whitespace();
    let state = fields.next()?.chars().next()?;
    let mut rest = fields.skip(10); // ppid .. cmajflt; then utime, stime
    let utime: u64 = rest.next()?.parse().ok()?;
    let stime: u64 = rest.next()?.parse().ok()?;
    Some((state, utime + stime))
}
