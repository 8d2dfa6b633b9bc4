//! Sidecars kept for many sessions (one worker's trials): a session whose process settings match
//! a held sidecar's is rebuilt in place ([`SimSession::load`], ~25 ms) instead of starting a
//! process (~0.3 s, and seconds with a detector to load).

use std::path::PathBuf;

use crate::sidecar::{SessionConfig, SimError, SimSession, Stepping};

/// What a sidecar process is started with and keeps across scenes (everything but scene and seed).
#[derive(Debug, Clone, PartialEq, Eq)]
struct ProcessKey {
    urdf: PathBuf,
    stepping: Stepping,
    model: Option<PathBuf>,
    bar_proposals: bool,
    inference_threads: Option<usize>,
}

impl ProcessKey {
    fn of(config: &SessionConfig) -> Self {
        Self {
            urdf: config.urdf.clone(),
            stepping: config.stepping,
            model: config.model.clone(),
            bar_proposals: config.bar_proposals,
            inference_threads: config.inference_threads,
        }
    }
}

/// Idle sidecars, newest last; at most [`SidecarPool::CAPACITY`] (one per model a worker's
/// trials alternate between: the augmented and the baseline detector).
pub struct SidecarPool {
    reuse: bool,
    idle: Vec<(ProcessKey, SimSession)>,
    /// Sidecars started and scenes rebuilt in place so far (benchmarks, tests).
    pub started: u32,
    pub loaded: u32,
    /// Log the commands of every session handed out; the log of the latest one given back.
    pub log_commands: bool,
    pub last_log: Option<Vec<crate::sidecar::LoggedCommand>>,
}

impl SidecarPool {
    pub const CAPACITY: usize = 2;

    /// `reuse: false` starts a sidecar for every session (the reference the benchmark compares with).
    pub fn new(reuse: bool) -> Self {
        Self { reuse, idle: Vec::new(), started: 0, loaded: 0, log_commands: false, last_log: None }
    }

    /// A session of `config`, in the state a fresh sidecar starts in. A held sidecar that fails to
    /// rebuild (it died between sessions) is replaced by a new one; a scene that cannot be built
    /// is an error either way.
    pub fn take(&mut self, config: &SessionConfig) -> Result<SimSession, SimError> {
        let mut sim = self.take_session(config)?;
        if self.log_commands {
            sim.log_commands();
        }
        Ok(sim)
    }

    fn take_session(&mut self, config: &SessionConfig) -> Result<SimSession, SimError> {
        let key = ProcessKey::of(config);
        if let Some(at) = self.idle.iter().position(|(k, _)| *k == key) {
            let (_, mut sim) = self.idle.remove(at);
            match sim.load(&config.scene, config.seed) {
                Ok(()) => {
                    self.loaded += 1;
                    return Ok(sim);
                }
                Err(e @ SimError::LoadFailed { .. }) => return Err(e),
                Err(e) => tracing::warn!("a held sidecar could not rebuild its scene ({e}); starting a new one"),
            }
        }
        self.started += 1;
        SimSession::start(config)
    }

    /// Keeps `sim` (started for `config`) for a later [`Self::take`]; without reuse it is shut down.
    pub fn give_back(&mut self, config: &SessionConfig, mut sim: SimSession) {
        self.last_log = sim.command_log.take();
        if !self.reuse {
            let _ = sim.shutdown();
            return;
        }
        self.idle.push((ProcessKey::of(config), sim));
        if self.idle.len() > Self::CAPACITY {
            let (_, oldest) = self.idle.remove(0);
            let _ = oldest.shutdown();
        }
    }
}
