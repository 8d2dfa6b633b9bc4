//! Lifecycle of the Python sidecar and the [`Plant`] that steps the robot through it.
//!
//! Supervision: the sidecar is started with a session-unique prefix; each wait for an answer
//! checks that the child is alive and gives up after [`RESPONSE_TIMEOUT`], reporting the sidecar's
//! last log lines. Dropping a [`SimSession`] asks the sidecar to leave and kills it if it does not.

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
use crate::messages::{command_flags, command_kind, scene_kind, state_status, JointCommand, PrivilegedState, RobotState, SceneCommand, ARM_DOF};

/// A sidecar that does not answer a command within this time is reported (issue: ≤ 1 s).
pub const RESPONSE_TIMEOUT: Duration = Duration::from_millis(1000);
/// Start-up (importing MuJoCo, compiling the scene) may take this long.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// Busy-poll this long for an answer before sleeping between polls (2 cores: spin briefly).
const SPIN: Duration = Duration::from_micros(2000);
const LOG_LINES: usize = 40;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("Python not found at {path}: {hint}")]
    MissingPython { path: PathBuf, hint: &'static str },
    #[error("cannot start the sidecar ({python}): {source}")]
    Spawn { python: PathBuf, source: std::io::Error },
    #[error("the sidecar exited ({status}) {when}{}", format_log(.log))]
    Died { status: String, when: &'static str, log: Vec<String> },
    #[error("the sidecar did not answer within {timeout:?} {when}{}", format_log(.log))]
    Unresponsive { timeout: Duration, when: &'static str, log: Vec<String> },
    #[error("the simulation became unstable at t = {time:.3} s (MuJoCo reset its state)")]
    Unstable { time: f64 },
    #[error(transparent)]
    Ipc(#[from] IpcError),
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
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self { scene: "empty".into(), seed: 0, urdf: env::default_urdf(), stepping: Stepping::default() }
    }
}

/// A running sidecar and our ports to it.
pub struct SimSession {
    ports: Ports,
    child: Option<Child>,
    log: Arc<Mutex<VecDeque<String>>>,
    seq: u64,
    raw: RobotState,
    state: ArmState,
    dt: f64,
    /// Round-trip and sidecar-status bookkeeping for benchmarks and tests.
    pub last_status: u32,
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
        let mut child = Command::new(&python)
            .args(["-m", "ec_perception.sidecar", "--prefix", &prefix, "--scene", &config.scene])
            .args(["--seed", &config.seed.to_string()])
            .arg("--urdf")
            .arg(&config.urdf)
            .args(["--parent-pid", &std::process::id().to_string()])
            .args(["--expect-iceoryx2", env::ICEORYX2_VERSION])
            .args(["--stepping", config.stepping.as_arg()])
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
            ports,
            child: Some(child),
            log,
            seq: 0,
            raw: RobotState::default(),
            state: ArmState::default(),
            dt: 0.001,
            last_status: 0,
        };
        session.raw = session.wait_for(0, STARTUP_TIMEOUT, "while starting")?;
        session.state = arm_state(&session.raw);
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

    fn wait_for(&mut self, seq: u64, timeout: Duration, when: &'static str) -> Result<RobotState, SimError> {
        let start = Instant::now();
        let mut polls: u32 = 0;
        loop {
            while let Some(state) = self.ports.try_state()? {
                if state.seq == seq {
                    return Ok(state);
                }
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(256) {
                let elapsed = start.elapsed();
                if let Some(child) = self.child.as_mut() {
                    if let Ok(Some(status)) = child.try_wait() {
                        let log = self.log_tail();
                        return Err(SimError::Died { status: status.to_string(), when, log });
                    }
                }
                if elapsed > timeout {
                    let log = self.log_tail();
                    return Err(SimError::Unresponsive { timeout, when, log });
                }
                if elapsed > SPIN {
                    std::thread::sleep(Duration::from_micros(50));
                }
            }
            std::hint::spin_loop();
        }
    }

    /// Sends one command and waits for its answer.
    pub fn exchange(&mut self, kind: u32, flags: u32, command: &ArmCommand) -> Result<&RobotState, SimError> {
        self.seq += 1;
        let tau: [f64; ARM_DOF] = command.tau.into();
        self.ports.send(JointCommand {
            seq: self.seq,
            kind,
            flags,
            tau,
            gripper_width: command.gripper_width,
            gripper_force: command.gripper_force,
        })?;
        self.raw = self.wait_for(self.seq, RESPONSE_TIMEOUT, "during the session")?;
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

    /// One step that also returns the simulator's truth (for the scripted demonstrator and success
    /// evaluation only: policy code steps through [`Plant`]), and renders if `render`.
    pub fn step_privileged(&mut self, command: &ArmCommand, render: bool) -> Result<(PrivilegedState, Option<FrameSample>), SimError> {
        let flags = command_flags::PRIVILEGED | if render { command_flags::RENDER } else { 0 };
        self.exchange(command_kind::STEP, flags, command)?;
        let truth = self.ports.latest_privileged()?.ok_or_else(|| SimError::Unresponsive {
            timeout: Duration::ZERO,
            when: "(no privileged state arrived with the step)",
            log: Vec::new(),
        })?;
        let frame = if render { self.ports.latest_frame()? } else { None };
        Ok((truth, frame))
    }

    /// Moves the mechanism's base by (dx, dy, dyaw) over `duration` s of simulated time, starting
    /// with the next step. A scene without a mechanism ignores it.
    pub fn move_base(&mut self, dx: f64, dy: f64, dyaw: f64, duration: f64) -> Result<(), SimError> {
        self.seq += 1;
        let command = SceneCommand { seq: self.seq, kind: scene_kind::MOVE_BASE, reserved: 0, dx, dy, dyaw, duration: duration.max(0.0) };
        self.ports.scene.send_copy(command).map_err(|e| IpcError::Iceoryx { what: "send scene command", detail: format!("{e:?}") })?;
        Ok(())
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
    type Error = SimError;

    fn state(&self) -> &ArmState {
        &self.state
    }

    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, SimError> {
        self.exchange(command_kind::STEP, 0, command)?;
        Ok(&self.state)
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}
