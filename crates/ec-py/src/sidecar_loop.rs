//! The sidecar's stepping fast path: the Python sidecar builds and owns the MuJoCo world and
//! hands this loop its model and data; the loop answers STEP and PING commands natively
//! (iceoryx2 receive → `mj_step2` + `mj_step1` → one copy of the sensor block → send) and returns
//! every other command (render, reset, shutdown) to Python. Without it the sidecar runs the same
//! loop in Python, about 2× slower per tick; both produce identical states (a test).

use std::collections::HashMap;
use std::ffi::{c_void, CString};
use std::time::{Duration, Instant};

use ::ec_rig::ipc::{Doorbell, Session, Side};
use ::ec_rig::messages::{
    command_flags, command_kind, scene_kind, state_status, CameraFrame, Detections, JointCommand, PrivilegedState, RobotState, SceneCommand, ARM_DOF,
};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

type MjStep = unsafe extern "C" fn(*const c_void, *mut c_void);

/// Reasons `run()` hands control back to Python.
pub const RETURN_COMMAND: u32 = 0;
pub const RETURN_PARENT_GONE: u32 = 1;

/// Poll this long for the next command before sleeping on the doorbell (DESIGN §9: spin briefly,
/// then block). The runtime's controller answers a state in a few µs, so at full speed the loop
/// never sleeps; on a loaded machine the core is handed over.
const SPIN: Duration = Duration::from_micros(100);
/// Longest single sleep: the parent and Python's signals are checked between sleeps.
const SLICE: Duration = Duration::from_millis(20);
/// Without a doorbell (a sidecar started by hand): sleep between polls.
const IDLE_SLEEP: Duration = Duration::from_micros(200);

/// The sensor block (q, dq, tau_measured, wrench_sensor, gripper_width) in f64s.
const SENSOR_BLOCK: usize = 3 * ARM_DOF + 6 + 1;

fn os_error(what: &str) -> PyErr {
    PyOSError::new_err(format!("{what}: {}", std::io::Error::last_os_error()))
}

/// Raw addresses of the MuJoCo arrays the loop reads and writes (from numpy `ctypes.data`).
#[derive(Clone, Copy)]
struct Pointers {
    model: *const c_void,
    data: *mut c_void,
    time: *const f64,
    ctrl: *mut f64,
    gripper_ctrl: *mut f64,
    gripper_forcerange: *mut f64,
    sensordata: *const f64,
    bias: *const f64,
    gravcomp: *const f64,
    /// The mechanism base's mocap pose (3 + 4 values), null when the scene has none.
    mocap_pos: *mut f64,
    mocap_quat: *mut f64,
}

impl Pointers {
    fn from_addresses(addresses: &HashMap<String, usize>) -> PyResult<Self> {
        let get = |key: &str| addresses.get(key).copied().filter(|a| *a != 0).ok_or_else(|| PyValueError::new_err(format!("missing address '{key}'")));
        Ok(Pointers {
            model: get("model")? as *const c_void,
            data: get("data")? as *mut c_void,
            time: get("time")? as *const f64,
            ctrl: get("ctrl")? as *mut f64,
            gripper_ctrl: get("gripper_ctrl")? as *mut f64,
            gripper_forcerange: get("gripper_forcerange")? as *mut f64,
            sensordata: get("sensordata")? as *const f64,
            bias: get("bias")? as *const f64,
            gravcomp: get("gravcomp")? as *const f64,
            mocap_pos: addresses.get("mocap_pos").copied().unwrap_or(0) as *mut f64,
            mocap_quat: addresses.get("mocap_quat").copied().unwrap_or(0) as *mut f64,
        })
    }
}

/// A base motion in progress: start (x, y, z, yaw), displacement, steps total and done.
#[derive(Clone, Copy)]
struct BaseMotion {
    start: [f64; 4],
    delta: [f64; 3],
    steps: u64,
    done: u64,
}

#[pyclass(unsendable)]
pub struct SidecarLoop {
    commands: Subscriber<ipc::Service, JointCommand, ()>,
    states: Publisher<ipc::Service, RobotState, ()>,
    frames: Publisher<ipc::Service, CameraFrame, ()>,
    privileged: Publisher<ipc::Service, PrivilegedState, ()>,
    detections: Publisher<ipc::Service, Detections, ()>,
    scene: Subscriber<ipc::Service, SceneCommand, ()>,
    /// Wake-ups shared with the runtime (None: poll and sleep).
    bell: Option<Doorbell>,
    motion: Option<BaseMotion>,
    timestep: f64,
    _node: Node<ipc::Service>,
    step1: MjStep,
    step2: MjStep,
    p: Pointers,
    state: RobotState,
    gripper_force: f64,
    parent_pid: i32,
    unstable: bool,
    /// The command handed back to Python by the last `run()`.
    pending: JointCommand,
    /// Simulation steps since the last reset.
    #[pyo3(get, set)]
    step_count: u64,
    /// Sequence number of the latest camera frame (set by Python after it renders).
    #[pyo3(get, set)]
    frame_seq: u32,
}

#[pymethods]
impl SidecarLoop {
    /// `addresses`: model, data, time, ctrl, gripper_ctrl, gripper_forcerange, sensordata, bias,
    /// gravcomp (integers); `libmujoco`: path of the libmujoco the Python bindings loaded;
    /// `doorbell_fd`: the runtime's wake-up page (`--doorbell-fd`), or -1 to poll and sleep.
    #[new]
    #[pyo3(signature = (prefix, libmujoco, addresses, parent_pid, doorbell_fd = -1))]
    fn new(prefix: &str, libmujoco: &str, addresses: HashMap<String, usize>, parent_pid: i32, doorbell_fd: i32) -> PyResult<Self> {
        let p = Pointers::from_addresses(&addresses)?;
        let path = CString::new(libmujoco).map_err(|e| PyValueError::new_err(e.to_string()))?;
        // SAFETY: plain dlopen/dlsym; the library is the one the mujoco bindings already loaded,
        // so this returns the same instance (same global state).
        let (step1, step2) = unsafe {
            let handle = libc::dlopen(path.as_ptr(), libc::RTLD_NOW | libc::RTLD_NOLOAD);
            let handle = if handle.is_null() { libc::dlopen(path.as_ptr(), libc::RTLD_NOW) } else { handle };
            if handle.is_null() {
                return Err(os_error(&format!("dlopen {libmujoco}")));
            }
            let s1 = libc::dlsym(handle, c"mj_step1".as_ptr());
            let s2 = libc::dlsym(handle, c"mj_step2".as_ptr());
            if s1.is_null() || s2.is_null() {
                return Err(PyRuntimeError::new_err(format!("{libmujoco} has no mj_step1/mj_step2")));
            }
            (std::mem::transmute::<*mut c_void, MjStep>(s1), std::mem::transmute::<*mut c_void, MjStep>(s2))
        };
        set_log_level(LogLevel::Error);
        let iox = |what: &'static str| move |e: &dyn std::fmt::Debug| PyRuntimeError::new_err(format!("iceoryx2 {what}: {e:?}"));
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(|e| iox("node")(&e))?;
        let ipc_err = |e: ::ec_rig::ipc::IpcError| PyRuntimeError::new_err(e.to_string());
        use ::ec_rig::messages::channel;
        let session = Session { node: &node, prefix };
        let commands = session.subscriber::<JointCommand>(channel::COMMAND, None).map_err(ipc_err)?;
        let states = session.publisher::<RobotState>(channel::STATE, None).map_err(ipc_err)?;
        let frames = session.publisher::<CameraFrame>(channel::CAMERA, None).map_err(ipc_err)?;
        let privileged = session.publisher::<PrivilegedState>(channel::PRIVILEGED, None).map_err(ipc_err)?;
        let detections = session.publisher::<Detections>(channel::DETECTIONS, None).map_err(ipc_err)?;
        let scene = session.subscriber::<SceneCommand>(channel::SCENE, None).map_err(ipc_err)?;
        let bell = if doorbell_fd >= 0 { Some(Doorbell::from_fd(doorbell_fd).map_err(|e| PyOSError::new_err(format!("doorbell: {e}")))?) } else { None };
        let zero = JointCommand::default();
        Ok(Self {
            bell,
            commands,
            states,
            frames,
            privileged,
            detections,
            scene,
            motion: None,
            timestep: addresses.get("timestep_us").map(|us| *us as f64 * 1e-6).unwrap_or(0.001),
            _node: node,
            step1,
            step2,
            p,
            state: RobotState::default(),
            gripper_force: f64::NAN,
            parent_pid,
            unstable: false,
            pending: zero,
            step_count: 0,
            frame_seq: 0,
        })
    }

    /// Answers STEP (without RENDER) and PING commands until another command arrives or the parent
    /// process goes away. Returns (reason, kind, flags, seq); for a STEP with RENDER the step has
    /// been taken and Python renders, then calls `send_state(seq, status)`.
    fn run(&mut self, py: Python<'_>) -> PyResult<(u32, u32, u32, u64, u32)> {
        loop {
            let Some(command) = self.next_command(py)? else {
                return Ok((RETURN_PARENT_GONE, 0, 0, 0, 0));
            };
            match command.kind {
                command_kind::STEP => {
                    let status = self.apply(&command);
                    if command.flags & (command_flags::RENDER | command_flags::PRIVILEGED) != 0 {
                        self.pending = command;
                        return Ok((RETURN_COMMAND, command.kind, command.flags, command.seq, status));
                    }
                    self.send_state(command.seq, status)?;
                    if self.step_count.is_multiple_of(1000) {
                        py.check_signals()?; // SIGTERM → SystemExit even while busy
                    }
                }
                command_kind::PING if command.flags & (command_flags::PRIVILEGED | command_flags::VIEW) == 0 => {
                    self.send_state(command.seq, state_status::OK)?
                }
                _ => {
                    self.pending = command;
                    return Ok((RETURN_COMMAND, command.kind, command.flags, command.seq, 0));
                }
            }
        }
    }

    /// Fills the state from the MuJoCo arrays and publishes it.
    fn send_state(&mut self, seq: u64, status: u32) -> PyResult<()> {
        let s = &mut self.state;
        s.seq = seq;
        s.step = self.step_count;
        s.frame_seq = self.frame_seq;
        s.status = status;
        // SAFETY: the addresses point into the live MjData the Python sidecar keeps alive; the
        // sensor block has SENSOR_BLOCK values (checked by the Python side at construction).
        unsafe {
            s.time = *self.p.time;
            let block = std::slice::from_raw_parts(self.p.sensordata, SENSOR_BLOCK);
            s.q.copy_from_slice(&block[0..7]);
            s.dq.copy_from_slice(&block[7..14]);
            s.tau_measured.copy_from_slice(&block[14..21]);
            s.wrench_sensor.copy_from_slice(&block[21..27]);
            s.gripper_width = block[27];
            for i in 0..ARM_DOF {
                s.coriolis[i] = *self.p.bias.add(i) - *self.p.gravcomp.add(i);
            }
        }
        self.states.send_copy(*s).map_err(|e| PyRuntimeError::new_err(format!("iceoryx2 send state: {e:?}")))?;
        if let Some(bell) = &self.bell {
            bell.ring(Side::Runtime);
        }
        Ok(())
    }

    /// Publishes the `CameraFrame` Python rendered at `address` (a ctypes structure of
    /// `frame_size` bytes with the Rust layout).
    fn send_frame(&self, address: usize) -> PyResult<()> {
        send_from_address(&self.frames, address, "frame")
    }

    /// Publishes the `PrivilegedState` Python filled at `address` (ctypes, Rust layout).
    fn send_privileged(&self, address: usize) -> PyResult<()> {
        send_from_address(&self.privileged, address, "privileged state")
    }

    /// Publishes the `Detections` Python filled at `address` (ctypes, Rust layout).
    fn send_detections(&self, address: usize) -> PyResult<()> {
        send_from_address(&self.detections, address, "detections")
    }

    /// Size of a `CameraFrame` in bytes (Python checks its mirror against it).
    #[getter]
    fn frame_size(&self) -> usize {
        std::mem::size_of::<CameraFrame>()
    }

    /// The scene and seed of the latest `LOAD_SCENE` scene command waiting (the runtime sends it
    /// just before its `LOAD` command), or None.
    fn take_scene_load(&mut self) -> Option<(String, u64)> {
        let mut request = None;
        while let Ok(Some(sample)) = self.scene.receive() {
            if sample.kind == scene_kind::LOAD_SCENE {
                let end = sample.name.iter().position(|b| *b == 0).unwrap_or(sample.name.len());
                request = Some((String::from_utf8_lossy(&sample.name[..end]).into_owned(), sample.seed));
            }
        }
        request
    }

    /// Steps the world Python rebuilt in place (`addresses` as for the constructor), from the
    /// state a new loop starts in.
    fn rebind(&mut self, addresses: HashMap<String, usize>) -> PyResult<()> {
        self.p = Pointers::from_addresses(&addresses)?;
        self.timestep = addresses.get("timestep_us").map(|us| *us as f64 * 1e-6).unwrap_or(0.001);
        self.gripper_force = f64::NAN;
        self.frame_seq = 0;
        self.reset();
        Ok(())
    }

    /// Clears the instability flag and any base motion after Python reset the world.
    fn reset(&mut self) {
        self.unstable = false;
        self.step_count = 0;
        self.motion = None;
    }
}

/// Copies a ctypes mirror of `T` at `address` into a loaned sample and sends it.
fn send_from_address<T: std::fmt::Debug + ZeroCopySend>(publisher: &Publisher<ipc::Service, T, ()>, address: usize, what: &str) -> PyResult<()> {
    if address == 0 {
        return Err(PyValueError::new_err(format!("null {what} address")));
    }
    let mut sample = publisher.loan_uninit().map_err(|e| PyRuntimeError::new_err(format!("iceoryx2 loan {what}: {e:?}")))?;
    // SAFETY: the caller passes the address of a live ctypes structure whose layout the message
    // drift test keeps equal to T's; loan_uninit gives room for one T.
    let sample = unsafe {
        std::ptr::copy_nonoverlapping(address as *const u8, sample.payload_mut().as_mut_ptr() as *mut u8, std::mem::size_of::<T>());
        sample.assume_init()
    };
    sample.send().map_err(|e| PyRuntimeError::new_err(format!("iceoryx2 send {what}: {e:?}")))?;
    Ok(())
}

impl SidecarLoop {
    fn next_command(&self, py: Python<'_>) -> PyResult<Option<JointCommand>> {
        let receive = || -> PyResult<Option<JointCommand>> {
            let sample = self.commands.receive().map_err(|e| PyRuntimeError::new_err(format!("iceoryx2 receive: {e:?}")))?;
            Ok(sample.map(|s| *s))
        };
        if let Some(command) = receive()? {
            return Ok(Some(command));
        }
        let start = Instant::now();
        let mut polls: u32 = 0;
        loop {
            if let Some(bell) = &self.bell {
                if let Some(command) = bell.wait(Side::Sidecar, SPIN, SLICE, receive)? {
                    return Ok(Some(command));
                }
            } else {
                if let Some(command) = receive()? {
                    return Ok(Some(command));
                }
                polls = polls.wrapping_add(1);
                if !(polls.is_multiple_of(256) && start.elapsed() > SPIN) {
                    std::hint::spin_loop();
                    continue;
                }
                std::thread::sleep(IDLE_SLEEP);
            }
            // SAFETY: getppid has no preconditions.
            if unsafe { libc::getppid() } != self.parent_pid {
                return Ok(None);
            }
            // Let Python's signal handlers run (SIGTERM → SystemExit) while idle.
            py.check_signals()?;
        }
    }

    /// Starts a base motion when a scene command is waiting; advances one in progress.
    fn scene_tick(&mut self) {
        if self.p.mocap_pos.is_null() || self.p.mocap_quat.is_null() {
            while let Ok(Some(_)) = self.scene.receive() {} // nothing to move
            return;
        }
        while let Ok(Some(sample)) = self.scene.receive() {
            if sample.kind == scene_kind::MOVE_BASE {
                // SAFETY: mocap_pos/quat point at this mechanism's 3 + 4 values in the live MjData.
                let (pos, quat) = unsafe { (std::slice::from_raw_parts(self.p.mocap_pos, 3), std::slice::from_raw_parts(self.p.mocap_quat, 4)) };
                let yaw = 2.0 * quat[3].atan2(quat[0]);
                let steps = ((sample.duration / self.timestep).round() as u64).max(1);
                self.motion = Some(BaseMotion { start: [pos[0], pos[1], pos[2], yaw], delta: [sample.dx, sample.dy, sample.dyaw], steps, done: 0 });
            }
        }
        if let Some(mut m) = self.motion {
            m.done += 1;
            let s = (m.done as f64 / m.steps as f64).min(1.0);
            let yaw = m.start[3] + s * m.delta[2];
            // SAFETY: as above.
            unsafe {
                *self.p.mocap_pos = m.start[0] + s * m.delta[0];
                *self.p.mocap_pos.add(1) = m.start[1] + s * m.delta[1];
                *self.p.mocap_pos.add(2) = m.start[2];
                *self.p.mocap_quat = (yaw / 2.0).cos();
                *self.p.mocap_quat.add(1) = 0.0;
                *self.p.mocap_quat.add(2) = 0.0;
                *self.p.mocap_quat.add(3) = (yaw / 2.0).sin();
            }
            self.motion = (m.done < m.steps).then_some(m);
        }
    }

    fn apply(&mut self, command: &JointCommand) -> u32 {
        self.scene_tick();
        let finite = command.tau.iter().all(|t| t.is_finite());
        // SAFETY: see send_state; ctrl has at least 7 entries, forcerange 2.
        unsafe {
            for i in 0..ARM_DOF {
                // The robot enforces its torque limits (motor ctrl range in the model).
                *self.p.ctrl.add(i) = if finite { command.tau[i] } else { 0.0 };
            }
            *self.p.gripper_ctrl = command.gripper_width;
            if command.gripper_force != self.gripper_force {
                self.gripper_force = command.gripper_force;
                let f = command.gripper_force.clamp(0.0, 70.0);
                *self.p.gripper_forcerange = -f;
                *self.p.gripper_forcerange.add(1) = f;
            }
            let before = *self.p.time;
            (self.step2)(self.p.model, self.p.data);
            (self.step1)(self.p.model, self.p.data);
            if *self.p.time <= before {
                // MuJoCo resets the data when accelerations blow up (mjWARN_BADQACC).
                self.unstable = true;
            }
        }
        self.step_count += 1;
        if !finite {
            state_status::BAD_COMMAND
        } else if self.unstable {
            state_status::SIM_UNSTABLE
        } else {
            state_status::OK
        }
    }
}
