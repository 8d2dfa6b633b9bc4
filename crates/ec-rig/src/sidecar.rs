//! Lifecycle of the Python sidecar and the [`Plant`] that steps the robot through it.
//!
//! Waiting: each wait for an answer spins briefly, then sleeps on the session's doorbell (the
//! sidecar rings it after publishing a state), so on a loaded machine neither side holds a core it
//! does not use (DESIGN §9).
//!
//! Supervision: the sidecar is started with a session-unique prefix. A command it has not
//! answered after [`RESPONSE_TIMEOUT`] is reported when the sidecar is stopped (SIGSTOP) or idle
//! (sleeping without using CPU); while it is alive and working (runnable or using CPU, as on a
//! loaded machine) the wait goes on up to the command's limit: [`BUSY_STEP_TIMEOUT`] for plain
//! commands, [`RENDER_TIMEOUT`] for steps that render, [`FIRST_RENDER_TIMEOUT`] for the first
//! render (it creates the GL context and compiles the scene's GL state). A dead sidecar is
//! reported within a few milliseconds. Errors carry the sidecar's last log lines. Dropping a
//! [`SimSession`] asks the sidecar to leave and kills it if it does not.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ec_control::{ArmCommand, ArmState, JointVector, Plant};
use nalgebra::Vector6;

use crate::env;
use crate::ipc::{FrameSample, IpcError, Ports};
use crate::messages::{
    command_flags, command_kind, scene_kind, state_status, Detections, JointCommand, PrivilegedState, RobotState, SceneCommand, ARM_DOF, SCENE_NAME_BYTES,
};
pub use accounting::{ExchangeTimes, LoggedCommand};
use supervise::{patience_for, proc_sample, Patience, Watch};
pub use supervise::{BUSY_STEP_TIMEOUT, FIRST_RENDER_TIMEOUT, RENDER_TIMEOUT, RESPONSE_TIMEOUT};

/// Start-up (importing MuJoCo, compiling the scene) may take this long.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// Poll this long for an answer before sleeping on the doorbell. An idle machine answers a
/// plain step in 5–30 µs, so the loop at full speed never sleeps; a loaded one hands the core over.
const SPIN: Duration = Duration::from_micros(200);
/// Longest single sleep: death and liveness are checked between sleeps.
const SLICE: Duration = Duration::from_millis(10);
const LOG_LINES: usize = 40;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("Python not found at {path}: {hint}")]
    MissingPython { path: PathBuf, hint: &'static str },
    #[error("cannot start the sidecar ({python}): {source}")]
    Spawn { python: PathBuf, source: std::io::Error },
    #[error("the sidecar exited ({status}) {when}{}", format_log(.log))]
    Died { status: String, when: &'static str, log: Vec<String> },
    #[error("the sidecar did not answer within {timeout:?} {when} ({why}){}", format_log(.log))]
    Unresponsive { timeout: Duration, when: &'static str, why: &'static str, log: Vec<String> },
    #[error("the sidecar could not load scene '{scene}'{}", format_log(.log))]
    LoadFailed { scene: String, log: Vec<String> },
    #[error("the simulation became unstable at t = {time:.3} s (MuJoCo reset its state)")]
    Unstable { time: f64 },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

impl SimError {
    /// The sidecar refused its arguments (it exits 2 for an unknown scene only): a usage mistake.
    pub fn is_bad_argument(&self) -> bool {
        matches!(self, SimError::Died { status, .. } if status == "exit status: 2")
    }
}

fn format_log(log: &[String]) -> String {
    // A sidecar that printed `error: ...` said what is wrong: show just that line.
    if let Some(line) = log.iter().rev().find(|l| l.starts_with("error: ")) {
        return format!(": {}", line.trim_start_matches("error: "));
    }
    if log.is_empty() {
        String::new()
    } else {
        format!("; its last log lines:\n  {}", log.join("\n  "))
    }
}

/// Who answers step commands inside the sidecar. Both give identical states (a test).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stepping {
    /// The native loop of the `ec_runtime` module (falls back to Python when it is missing).
    #[default]
    Native,
    /// The loop written in Python (reference; about 2× slower per tick).
    Python,
}

impl Stepping {
    fn as_arg(self) -> &'static str {
        match self {
            Stepping::Native => "native",
            Stepping::Python => "python",
        }
    }
}

/// What a session simulates.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    pub scene: String,
    pub seed: u64,
    pub urdf: PathBuf,
    pub stepping: Stepping,
    /// Grasp detector the sidecar loads for detect requests (`ec train detector`'s file).
    pub model: Option<PathBuf>,
    /// Where the model finds nothing, the sidecar adds bar proposals (raised parts of the
    /// demonstrated bar's length) for a model of a bar handle (`ec_perception.detector.proposals`).
    pub bar_proposals: bool,
    /// Threads the detector's inference may use (None: torch's default, one per core). Workers
    /// that run side by side share the cores: `ec trials` gives each cores / workers.
    pub inference_threads: Option<usize>,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            scene: "empty".into(),
            seed: 0,
            urdf: env::default_urdf(),
            stepping: Stepping::default(),
            model: None,
            bar_proposals: true,
            inference_threads: None,
        }
    }
}

/// A running sidecar and our ports to it.
pub struct SimSession {
    /// Every step and base move since [`Self::log_commands`] (None: not logging).
    pub command_log: Option<Vec<LoggedCommand>>,
    /// Where the session's time went so far.
    pub times: ExchangeTimes,
    ports: Ports,
    child: Option<Child>,
    log: Arc<Mutex<VecDeque<String>>>,
    seq: u64,
    raw: RobotState,
    state: ArmState,
    dt: f64,
    /// Round-trip and sidecar-status bookkeeping for benchmarks and tests.
    pub last_status: u32,
    /// Whether the sidecar has rendered once (the first render gets [`FIRST_RENDER_TIMEOUT`]).
    rendered: bool,
    /// For the trial judge: fetch the truth with every n-th plain step (0: never).
    truth_every: u64,
    truth: Option<PrivilegedState>,
}

pub fn arm_state(raw: &RobotState) -> ArmState {
    ArmState {
        time: raw.time,
        q: JointVector::from(raw.q),
        dq: JointVector::from(raw.dq),
        tau_measured: JointVector::from(raw.tau_measured),
        coriolis: JointVector::from(raw.coriolis),
        wrench_sensor: Vector6::from(raw.wrench_sensor),
        gripper_width: raw.gripper_width,
    }
}

impl SimSession {
    /// Starts the sidecar for `config` and waits for its first state.
    pub fn start(config: &SessionConfig) -> Result<Self, SimError> {
        let started = Instant::now();
        let python = env::python();
        if !python.exists() {
            return Err(SimError::MissingPython { path: python, hint: env::SETUP_HINT });
        }
        let prefix = crate::ipc::unique_prefix();
        let ports = Ports::create(&prefix)?;
        let mut pythonpath = env::perception_package_dir().into_os_string();
        if let Some(existing) = std::env::var_os("PYTHONPATH") {
            pythonpath.push(":");
            pythonpath.push(existing);
        }
        let mut command = Command::new(&python);
        ports.bell.inherit(&mut command);
        let mut child = command
            .args(["-m", "ec_perception.sim.sidecar", "--prefix", &prefix, "--scene", &config.scene])
            .args(["--seed", &config.seed.to_string()])
            .args(["--doorbell-fd", &ports.bell.raw_fd().to_string()])
            .arg("--urdf")
            .arg(&config.urdf)
            .args(["--parent-pid", &std::process::id().to_string()])
            .args(["--expect-iceoryx2", env::ICEORYX2_VERSION])
            .args(["--stepping", config.stepping.as_arg()])
            .args(config.model.iter().flat_map(|m| [std::ffi::OsStr::new("--model"), m.as_os_str()]))
            .args((!config.bar_proposals).then_some("--no-bar-proposals"))
            .args(config.inference_threads.iter().flat_map(|n| ["--threads".to_string(), n.to_string()]))
            // torch's OpenMP busy-waits by default: beside the runtime on 2 cores that made it 6×
            // slower (DESIGN §9).
            .env("OMP_WAIT_POLICY", "PASSIVE")
            .env("PYTHONPATH", pythonpath)
            .env("PYTHONUNBUFFERED", "1")
            .env("EC_ROOT", env::project_root())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| SimError::Spawn { python: python.clone(), source })?;
        let log = Arc::new(Mutex::new(VecDeque::with_capacity(LOG_LINES)));
        if let Some(stderr) = child.stderr.take() {
            let log = Arc::clone(&log);
            std::thread::Builder::new()
                .name("sidecar-log".into())
                .spawn(move || {
                    for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                        tracing::debug!(target: "sidecar", "{line}");
                        let mut log = log.lock().unwrap_or_else(|p| p.into_inner());
                        if log.len() == LOG_LINES {
                            log.pop_front();
                        }
                        log.push_back(line);
                    }
                })
                .ok();
        }
        let mut session = Self {
            command_log: None,
            times: ExchangeTimes::default(),
            ports,
            child: Some(child),
            log,
            seq: 0,
            raw: RobotState::default(),
            state: ArmState::default(),
            dt: 0.001,
            last_status: 0,
            rendered: false,
            truth_every: 0,
            truth: None,
        };
        let startup = Patience { liveness: STARTUP_TIMEOUT, limit: STARTUP_TIMEOUT };
        session.raw = session.wait_for(0, startup, "while starting")?;
        session.state = arm_state(&session.raw);
        session.times.start_s = started.elapsed().as_secs_f64();
        Ok(session)
    }

    pub fn prefix(&self) -> &str {
        &self.ports.prefix
    }

    pub fn raw_state(&self) -> &RobotState {
        &self.raw
    }

    fn log_tail(&self) -> Vec<String> {
        // Give the log thread a moment to drain what a dying sidecar printed.
        std::thread::sleep(Duration::from_millis(50));
        self.log.lock().unwrap_or_else(|p| p.into_inner()).iter().cloned().collect()
    }

    fn wait_for(&mut self, seq: u64, patience: Patience, when: &'static str) -> Result<RobotState, SimError> {
        let start = Instant::now();
        let mut watch = Watch::new(patience);
        loop {
            if let Some(state) = self.ports.wait_state(seq, SPIN, SLICE)? {
                return Ok(state);
            }
            let Some(child) = self.child.as_mut() else {
                return Err(SimError::Died { status: "(already shut down)".into(), when, log: Vec::new() });
            };
            if let Ok(Some(status)) = child.try_wait() {
                let log = self.log_tail();
                return Err(SimError::Died { status: status.to_string(), when, log });
            }
            let pid = child.id();
            if let Some((timeout, why)) = watch.judge(start.elapsed(), || proc_sample(pid)) {
                return Err(SimError::Unresponsive { timeout, when, why, log: self.log_tail() });
            }
        }
    }

    /// Sends one command and waits for its answer.
    pub fn exchange(&mut self, kind: u32, flags: u32, command: &ArmCommand) -> Result<&RobotState, SimError> {
        let exchange = Instant::now();
        self.seq += 1;
        let tau: [f64; ARM_DOF] = command.tau.into();
        if let Some(log) = self.command_log.as_mut().filter(|_| kind == command_kind::STEP) {
            log.push(LoggedCommand::Step { tau, gripper_width: command.gripper_width, gripper_force: command.gripper_force, flags });
        }
        self.ports.send(JointCommand { seq: self.seq, kind, flags, tau, gripper_width: command.gripper_width, gripper_force: command.gripper_force })?;
        let patience = patience_for(flags, self.rendered);
        self.raw = self.wait_for(self.seq, patience, "during the session")?;
        self.rendered |= flags & command_flags::RENDER != 0;
        if kind == command_kind::STEP {
            let took = exchange.elapsed().as_secs_f64();
            if flags & command_flags::RENDER != 0 {
                self.times.renders += 1;
                self.times.render_s += took;
                self.times.detects += u64::from(flags & command_flags::DETECT != 0);
            } else {
                self.times.steps += 1;
                self.times.step_s += took;
                if flags & command_flags::PRIVILEGED != 0 {
                    self.times.truths += 1;
                    self.times.truth_s += took;
                }
            }
        }
        self.last_status = self.raw.status;
        if self.raw.status == state_status::SIM_UNSTABLE {
            return Err(SimError::Unstable { time: self.raw.time });
        }
        self.state = arm_state(&self.raw);
        Ok(&self.raw)
    }

    /// One step that also renders the wrist camera; returns the frame.
    pub fn step_rendered(&mut self, command: &ArmCommand) -> Result<Option<FrameSample>, SimError> {
        self.exchange(command_kind::STEP, command_flags::RENDER, command)?;
        Ok(self.ports.latest_frame()?)
    }

    /// One step that renders the wrist camera and runs the sidecar's detector on that frame (a
    /// detect request); returns the frame and the detections.
    pub fn step_detect(&mut self, command: &ArmCommand) -> Result<(Option<FrameSample>, Option<Detections>), SimError> {
        self.exchange(command_kind::STEP, command_flags::RENDER | command_flags::DETECT, command)?;
        let detections = self.ports.latest_detections()?;
        self.times.inference_s += detections.map_or(0.0, |d| d.inference_us as f64 * 1e-6);
        Ok((self.ports.latest_frame()?, detections))
    }

    /// One step that also returns the simulator's truth (for the scripted demonstrator and success
    /// evaluation only: policy code steps through [`Plant`]), and renders if `render`.
    pub fn step_privileged(&mut self, command: &ArmCommand, render: bool) -> Result<(PrivilegedState, Option<FrameSample>), SimError> {
        let flags = command_flags::PRIVILEGED | if render { command_flags::RENDER } else { 0 };
        self.exchange(command_kind::STEP, flags, command)?;
        let truth = self.ports.latest_privileged()?.ok_or_else(|| SimError::Unresponsive {
            timeout: Duration::ZERO,
            when: "with a privileged step",
            why: "no privileged state arrived with the step",
            log: Vec::new(),
        })?;
        let frame = if render { self.ports.latest_frame()? } else { None };
        Ok((truth, frame))
    }

    /// The simulator's truth now, without a step (a ping that also publishes it); like
    /// [`Self::step_privileged`], for the demonstrator and the judges only.
    pub fn fetch_truth(&mut self) -> Result<PrivilegedState, SimError> {
        self.exchange(command_kind::PING, command_flags::PRIVILEGED, &ArmCommand::default())?;
        self.ports.latest_privileged()?.ok_or_else(|| SimError::Unresponsive {
            timeout: Duration::ZERO,
            when: "with a truth request",
            why: "no privileged state arrived with the answer",
            log: Vec::new(),
        })
    }

    /// The third-person view of the scene now (`VIEW`, no step taken), for the reports' clips.
    pub fn fetch_view(&mut self) -> Result<Option<FrameSample>, SimError> {
        self.exchange(command_kind::PING, command_flags::VIEW, &ArmCommand::default())?;
        Ok(self.ports.latest_frame()?)
    }

    /// Moves the mechanism's base by (dx, dy, dyaw) over `duration` s of simulated time, starting
    /// with the next step. A scene without a mechanism ignores it.
    pub fn move_base(&mut self, dx: f64, dy: f64, dyaw: f64, duration: f64) -> Result<(), SimError> {
        self.seq += 1;
        let command = SceneCommand { seq: self.seq, kind: scene_kind::MOVE_BASE, dx, dy, dyaw, duration: duration.max(0.0), ..SceneCommand::default() };
        if let Some(log) = self.command_log.as_mut() {
            log.push(LoggedCommand::MoveBase { dx, dy, dyaw, duration: command.duration });
        }
        self.ports.scene.send_copy(command).map_err(|e| IpcError::Iceoryx { what: "send scene command", detail: format!("{e:?}") })?;
        Ok(())
    }

    /// Rebuilds the world in place from (`scene`, `seed`): afterwards the session is in the state
    /// a sidecar started with them is in, byte for byte (a test), at a fraction of a start's cost.
    /// The process-wide settings (URDF, stepping, model) stay.
    pub fn load(&mut self, scene: &str, seed: u64) -> Result<(), SimError> {
        let started = Instant::now();
        let mut name = [0u8; SCENE_NAME_BYTES];
        if scene.len() > name.len() {
            return Err(SimError::LoadFailed { scene: scene.into(), log: vec![format!("error: scene names are at most {SCENE_NAME_BYTES} bytes")] });
        }
        name[..scene.len()].copy_from_slice(scene.as_bytes());
        self.seq += 1;
        let command = SceneCommand { seq: self.seq, kind: scene_kind::LOAD_SCENE, seed, name, ..SceneCommand::default() };
        self.ports.scene.send_copy(command).map_err(|e| IpcError::Iceoryx { what: "send scene command", detail: format!("{e:?}") })?;
        self.exchange(command_kind::LOAD, 0, &ArmCommand::default())?;
        if self.raw.status != state_status::OK {
            return Err(SimError::LoadFailed { scene: scene.into(), log: self.log_tail() });
        }
        // Nothing of the last scene is read as this one's: frames, truth, detections.
        self.ports.drain()?;
        self.truth = None;
        self.truth_every = 0;
        self.rendered = false;
        self.times = ExchangeTimes { load_s: started.elapsed().as_secs_f64(), ..ExchangeTimes::default() };
        if let Some(log) = self.command_log.as_mut() {
            log.clear();
        }
        Ok(())
    }

    /// Starts logging every command from now on ([`Self::command_log`]); a [`Self::load`] keeps
    /// logging into a fresh log.
    pub fn log_commands(&mut self) {
        self.command_log = Some(Vec::new());
    }

    /// Round trip without stepping (benchmarks).
    pub fn ping(&mut self) -> Result<(), SimError> {
        let command = ArmCommand::default();
        self.exchange(command_kind::PING, 0, &command).map(|_| ())
    }

    /// Resets the world to its initial state.
    pub fn reset(&mut self) -> Result<(), SimError> {
        let command = ArmCommand::default();
        self.exchange(command_kind::RESET, 0, &command).map(|_| ())
    }

    /// Asks the sidecar to leave and waits for it; kills it if it does not leave in time.
    pub fn shutdown(mut self) -> Result<(), SimError> {
        self.stop()
    }

    fn stop(&mut self) -> Result<(), SimError> {
        let Some(mut child) = self.child.take() else { return Ok(()) };
        if matches!(child.try_wait(), Ok(None)) {
            self.seq += 1;
            let _ = self.ports.send(JointCommand { seq: self.seq, kind: command_kind::SHUTDOWN, ..JointCommand::default() });
            let deadline = Instant::now() + Duration::from_secs(2);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = child.try_wait() {
                    return Ok(());
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            tracing::warn!("sidecar did not leave within 2 s; killing it");
            let _ = child.kill();
        }
        let _ = child.wait();
        Ok(())
    }

    /// For the trial judge only (policies step through [`Plant`], which never returns it): let
    /// every `every`-th plain step also fetch the simulator's truth, readable with [`Self::truth`].
    pub fn watch_truth(&mut self, every: u64) {
        self.truth_every = every;
    }

    /// The truth fetched by the latest watched step (see [`Self::watch_truth`]).
    pub fn truth(&self) -> Option<&PrivilegedState> {
        self.truth.as_ref()
    }

    /// Process id of the sidecar (tests check that it is gone after the session).
    pub fn sidecar_pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }
}

impl Drop for SimSession {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

impl Plant for SimSession {
    type State = ArmState;
    type Command = ArmCommand;
    type Error = SimError;

    fn state(&self) -> &ArmState {
        &self.state
    }

    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, SimError> {
        if self.truth_every > 0 && (self.raw.step + 1).is_multiple_of(self.truth_every) {
            let (truth, _) = self.step_privileged(command, false)?;
            self.truth = Some(truth);
        } else {
            self.exchange(command_kind::STEP, 0, command)?;
        }
        Ok(&self.state)
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

mod accounting;
mod supervise;
#[cfg(test)]
mod tests;
