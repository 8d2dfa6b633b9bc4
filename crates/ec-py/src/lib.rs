//! `ec_runtime`: the runtime for Python scripts. Thin over ec-runtime; no logic of its own.
//!
//! ```python
//! import ec_runtime
//! robot = ec_runtime.RobotModel()
//! position, quat_wxyz = robot.fk([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
//! summary = ec_runtime.run_session(target=(0.45, 0.1, 0.35), duration=2.0, record="reach.mcap")
//! ```

mod sidecar_loop;

use std::path::PathBuf;

use ::ec_rig::session::{self, RunOptions, Target};
use ::ec_rig::sidecar::SessionConfig;
use ec_control::{JointVector, RobotModel as Model};
use pyo3::exceptions::{PyFileExistsError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn to_python_json(py: Python<'_>, value: &impl serde::Serialize) -> PyResult<Py<PyAny>> {
    let text = serde_json::to_string(value).map_err(value_error)?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// A robot model loaded from URDF (default: the project's Panda).
#[pyclass(frozen)]
struct RobotModel {
    model: Model,
}

impl RobotModel {
    fn joints(&self, q: Vec<f64>) -> PyResult<JointVector> {
        if q.iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!("q must be finite, got {q:?}")));
        }
        self.model.joint_vector(&q).map_err(value_error)
    }
}

#[pymethods]
impl RobotModel {
    #[new]
    #[pyo3(signature = (urdf=None, arm_tip="panda_hand_tcp"))]
    fn new(urdf: Option<PathBuf>, arm_tip: &str) -> PyResult<Self> {
        let path = urdf.unwrap_or_else(::ec_rig::env::default_urdf);
        Ok(Self { model: Model::from_urdf_file(&path, arm_tip).map_err(value_error)? })
    }

    /// Frame (link) names of the URDF.
    fn frames(&self) -> Vec<String> {
        self.model.frame_names().into_iter().map(String::from).collect()
    }

    /// Joint limits as a list of dicts (name, lower, upper, velocity, effort).
    fn joint_limits(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python_json(py, &self.model.joint_limits())
    }

    /// Pose of `frame` in the base frame: (position [x, y, z], quaternion [w, x, y, z]).
    #[pyo3(signature = (q, frame="panda_hand_tcp", finger=0.0))]
    fn fk(&self, q: Vec<f64>, frame: &str, finger: f64) -> PyResult<(Vec<f64>, Vec<f64>)> {
        let q = self.joints(q)?;
        let frame = self.model.frame(frame).map_err(value_error)?;
        let pose = self.model.forward_kinematics(&q, frame, finger);
        let r = pose.rotation.quaternion();
        Ok((pose.translation.vector.iter().copied().collect(), vec![r.w, r.i, r.j, r.k]))
    }

    /// Geometric Jacobian of `frame`: 6 rows (linear then angular, base frame) × 7 joints.
    #[pyo3(signature = (q, frame="panda_hand_tcp", finger=0.0))]
    fn jacobian(&self, q: Vec<f64>, frame: &str, finger: f64) -> PyResult<Vec<Vec<f64>>> {
        let q = self.joints(q)?;
        let frame = self.model.frame(frame).map_err(value_error)?;
        let j = self.model.kinematics(&q, frame, finger).jacobian;
        Ok((0..6).map(|r| j.row(r).iter().copied().collect()).collect())
    }
}

/// Runs `work` on its own thread while this one waits without the GIL and lets Python's signal
/// handlers run every 50 ms. On KeyboardInterrupt (or any exception a handler raises) it sets
/// `ec_rig::interrupt`'s flag, waits for `work` to notice and return (a recording is finished
/// at its next write), clears the flag and raises the exception. For every long call.
fn interruptible<T: Send>(py: Python<'_>, work: impl FnOnce() -> T + Send) -> PyResult<T> {
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let done_rx = std::sync::Mutex::new(done_rx);
    std::thread::scope(|scope| {
        scope.spawn(move || {
            let _ = done_tx.send(work());
        });
        loop {
            let waited = py.detach(|| done_rx.lock().expect("one waiter").recv_timeout(std::time::Duration::from_millis(50)));
            match waited {
                Ok(result) => return Ok(result),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(PyRuntimeError::new_err("the worker thread ended without a result"));
                }
            }
            if let Err(signal_error) = py.check_signals() {
                ::ec_rig::interrupt::request(::ec_rig::interrupt::SIGINT);
                let _ = py.detach(|| done_rx.lock().expect("one waiter").recv());
                ::ec_rig::interrupt::clear();
                return Err(signal_error);
            }
        }
    })
}

/// Runs one closed-loop session (the sidecar is started and stopped) and returns its summary.
///
/// `target` is (x, y, z) or (x, y, z, yaw) for the TCP, gripper pointing down; None holds still.
/// `record` must not exist unless `overwrite=True`. Ctrl-C (KeyboardInterrupt) ends a recording
/// session at its next tick with the recording finished, then raises KeyboardInterrupt.
#[pyfunction]
#[pyo3(signature = (scene="empty", target=None, duration=2.0, record=None, seed=0, render_every=33, overwrite=false))]
#[allow(clippy::too_many_arguments)]
fn run_session(
    py: Python<'_>,
    scene: &str,
    target: Option<Vec<f64>>,
    duration: f64,
    record: Option<PathBuf>,
    seed: u64,
    render_every: u64,
    overwrite: bool,
) -> PyResult<Py<PyAny>> {
    let target = match target {
        None => None,
        Some(v) if v.len() == 3 || v.len() == 4 => Some(Target { position: [v[0], v[1], v[2]], yaw: v.get(3).copied().unwrap_or(0.0) }),
        Some(v) => return Err(ArgumentError::new_err(format!("target: expected (x, y, z) or (x, y, z, yaw), got {} values", v.len()))),
    };
    // Checked here, naming the Python arguments (the runtime's messages name the CLI's flags).
    if let Some(t) = &target {
        t.validate().map_err(|e| ArgumentError::new_err(format!("target: {e}")))?;
    }
    if !(duration.is_finite() && duration > 0.0) {
        return Err(ArgumentError::new_err(format!("duration: must be a positive number of seconds, got {duration}")));
    }
    if let Some(path) = record.as_ref().filter(|p| p.exists()) {
        if !overwrite {
            return Err(PyFileExistsError::new_err(format!("record: {} exists; pass overwrite=True to replace it", path.display())));
        }
    }
    let options = RunOptions {
        session: SessionConfig { scene: scene.to_string(), seed, ..SessionConfig::default() },
        target,
        duration,
        record,
        overwrite,
        render_every,
        ..RunOptions::default()
    };
    let outcome = interruptible(py, || session::run(&options))?;
    let summary = outcome.map_err(|e| runtime_error(&e))?;
    to_python_json(py, &summary)
}

pyo3::create_exception!(ec_runtime, EcError, PyRuntimeError, "An ec_runtime operation failed; the message names the file, field or value.");
pyo3::create_exception!(ec_runtime, ArgumentError, EcError, "An argument is out of range or malformed; the message names the argument.");
pyo3::create_exception!(ec_runtime, PolicyError, EcError, "A policy file cannot be read or is not a valid EC policy.");
pyo3::create_exception!(ec_runtime, DemonstrationError, EcError, "A demonstration file cannot be augmented.");
pyo3::create_exception!(ec_runtime, SidecarError, EcError, "The MuJoCo sidecar died, hung or failed.");

/// The most specific exception class for an error of the runtime.
fn runtime_error(e: &anyhow::Error) -> PyErr {
    let message = ::ec_runtime::error_line(e);
    if e.chain().any(|c| c.is::<ec_augment::PolicyError>()) {
        PolicyError::new_err(message)
    } else if e.chain().any(|c| {
        c.is::<::ec_runtime::augment::contact::ContactDemoError>()
            || c.is::<::ec_runtime::augment::demonstration::DemonstrationError>()
            || c.is::<::ec_rig::demo_file::DemoFileError>()
    }) {
        DemonstrationError::new_err(message)
    } else if e.chain().any(|c| c.downcast_ref::<::ec_rig::sidecar::SimError>().is_some_and(|s| s.is_bad_argument())) {
        ArgumentError::new_err(message)
    } else if e.chain().any(|c| c.is::<::ec_rig::sidecar::SimError>()) {
        SidecarError::new_err(message)
    } else if e.chain().any(|c| c.is::<::ec_runtime::trials::TrialsError>()) {
        PyValueError::new_err(message)
    } else {
        EcError::new_err(message)
    }
}

/// Contact augmentation of a demonstration (`ec augment contact`); returns the same summary as
/// `--json`. `method` is "augmented" (Algorithm 1, through the simulation) or "demonstration"
/// (the baseline, from the file alone).
#[pyfunction]
#[pyo3(signature = (demo, out, method="augmented", record=None, overwrite=false))]
fn augment_contact(py: Python<'_>, demo: PathBuf, out: PathBuf, method: &str, record: Option<PathBuf>, overwrite: bool) -> PyResult<Py<PyAny>> {
    for (name, path) in [("out", Some(&out)), ("record", record.as_ref())] {
        if let Some(path) = path.filter(|p| p.exists()) {
            if !overwrite {
                return Err(PyFileExistsError::new_err(format!("{name}: {} exists; pass overwrite=True to replace it", path.display())));
            }
        }
    }
    let options =
        ::ec_runtime::augment::contact::AugmentOptions { demo, out, record, overwrite, params: Default::default(), urdf: ::ec_rig::env::default_urdf() };
    let outcome = match method {
        "augmented" => interruptible(py, || ::ec_runtime::augment::contact::augment(&options))?,
        "demonstration" => ::ec_runtime::augment::contact::demonstration_policy(&options),
        other => return Err(PyValueError::new_err(format!("method: expected 'augmented' or 'demonstration', got '{other}'"))),
    };
    let summary = outcome.map_err(|e| runtime_error(&e))?;
    to_python_json(py, &summary)
}

/// Opening trials (`ec trials open`); returns the same object as `--json`:
/// `{"cells": [{"experiment", "method", "policy", "scene", "n", "successes", "rate", "ci95",
/// "failures", "errored"}], "wall_s", "ran", "skipped", "interrupted", "out"}`. `ray`: a Ray
/// cluster's address (`"auto"` or `"HOST:PORT"`) to run the trials on instead of local workers.
#[pyfunction]
#[pyo3(signature = (policies, scenes, n=50, seed=0, workers=1, out=PathBuf::from("runs/trials"), record_every=10, ray=None))]
#[allow(clippy::too_many_arguments)]
fn run_trials(
    py: Python<'_>,
    policies: Vec<PathBuf>,
    scenes: Vec<String>,
    n: u32,
    seed: u64,
    workers: usize,
    out: PathBuf,
    record_every: u64,
    ray: Option<String>,
) -> PyResult<Py<PyAny>> {
    let options = ::ec_runtime::trials::TrialsOptions {
        reuse_sidecars: true,
        pin_workers: true,
        ray,
        inference_threads: None,
        experiment: ::ec_runtime::trials::Experiment::Open,
        policies,
        task_policies: Vec::new(),
        scenes,
        n,
        seed,
        workers,
        out,
        record_every,
        view_every: 0,
        time_limit_s: 60.0,
        grasp_params: None,
        urdf: ::ec_rig::env::default_urdf(),
        progress: false,
    };
    let outcome = interruptible(py, || ::ec_runtime::trials::run_trials(&options))?;
    let report = outcome.map_err(|e| runtime_error(&e))?;
    to_python_json(py, &report)
}

/// One frame's grasp estimate as the grasp loop computes it from one detection (no fusion over
/// looks): the box centre deprojected with the median depth, the grasp `below_surface` deeper
/// along the ray, and the yaw from the depth geometry around it where that is believable and a
/// `prior_offset` (the model card's `yaw_prior.offset`) is given, else the yaw head's; with
/// `below_top` (the card's `knob_prior.below_top`) the position moves onto the knob's top first.
/// `cue` is the prior's cue (`"edges"`, the default, or `"part_axis"`); `grasp_pose` (the card's,
/// x, y, z, qw, qx, qy, qz) sets the approach (straight down without it); `part_length` is the
/// card's `knob_prior.length` (a bar's).
/// `depth`: float32 little-endian bytes, row-major, metres along the optical axis; `intrinsics`:
/// (fx, fy, cx, cy, width, height); `camera_pose`: (x, y, z, qw, qx, qy, qz) of the optical frame
/// in the base frame. Returns a dict: `yaw` and `head_yaw` (camera frame, rad, modulo π, as the
/// labels), `position` (base frame), `believable`, `edge_yaw`, `ratio`, `edge_cells`; None where
/// the box has no depth.
#[pyfunction]
#[pyo3(signature = (depth, intrinsics, camera_pose, bbox, cos2, sin2, below_surface, grasp_width, prior_offset=None, below_top=None, cue=None, grasp_pose=None, part_length=None))]
#[allow(clippy::too_many_arguments)]
fn grasp_estimate(
    py: Python<'_>,
    depth: &[u8],
    intrinsics: (f64, f64, f64, f64, usize, usize),
    camera_pose: [f64; 7],
    bbox: [f64; 4],
    cos2: f64,
    sin2: f64,
    below_surface: f64,
    grasp_width: f64,
    prior_offset: Option<f64>,
    below_top: Option<f64>,
    cue: Option<&str>,
    grasp_pose: Option<[f64; 7]>,
    part_length: Option<f64>,
) -> PyResult<Py<PyAny>> {
    use ec_augment::vision::{estimate_grasp_with_yaw, image_yaw, GraspParams, KnobPrior, YawCue, YawParams, YawPrior};
    let cue = match cue {
        None | Some("edges") => YawCue::Edges,
        Some("part_axis") => YawCue::PartAxis,
        Some(other) => return Err(PyValueError::new_err(format!("cue: expected 'edges' or 'part_axis', got '{other}'"))),
    };
    let (fx, fy, cx, cy, width, height) = intrinsics;
    if depth.len() != 4 * width * height {
        return Err(PyValueError::new_err(format!("depth: expected {} bytes (float32 × {width} × {height}), got {}", 4 * width * height, depth.len())));
    }
    if !(grasp_width.is_finite() && grasp_width > 0.0) {
        return Err(PyValueError::new_err(format!("grasp_width must be positive, got {grasp_width}")));
    }
    let depth: Vec<f32> = depth.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let [x, y, z, qw, qx, qy, qz] = camera_pose;
    let rotation = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz));
    let camera = nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(x, y, z), rotation);
    let look = ec_control::Look {
        time: 0.0,
        camera_pose: camera,
        intrinsics: ec_control::Intrinsics { fx, fy, cx, cy, width, height },
        depth,
        detections: Vec::new(),
    };
    let detection = ec_control::Detection { bbox, score: 1.0, cos2, sin2 };
    let prior = prior_offset.map(|offset| YawPrior { cue, offset, spread: 0.0, frames: 0, agreement: 0.0 });
    let knob_prior = below_top.map(|below_top| KnobPrior { below_top, frames: 0, centroid_error: 0.0, length: part_length });
    let approach = grasp_pose.map_or(nalgebra::Vector3::new(0.0, 0.0, -1.0), |[_, _, _, qw, qx, qy, qz]| {
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz)) * nalgebra::Vector3::z()
    });
    let params = GraspParams {
        below_surface,
        knob_prior,
        yaw: YawParams { prior, grasp_width, ..YawParams::default() },
        approach: approach.into(),
        ..GraspParams::default()
    };
    let Some((estimate, measured)) = estimate_grasp_with_yaw(&look, &detection, &params) else { return Ok(py.None()) };
    let finger = estimate.pose.rotation * nalgebra::Vector3::y();
    let t = estimate.pose.translation.vector;
    let result = serde_json::json!({
        "yaw": image_yaw(&camera, &finger),
        "head_yaw": detection.yaw(),
        "position": [t.x, t.y, t.z],
        "whole_length": estimate.whole_length,
        "believable": measured.is_some_and(|m| m.believable),
        "edge_yaw": measured.map(|m| m.edge_yaw),
        "ratio": measured.map(|m| m.ratio),
        "edge_cells": measured.map(|m| m.edge_cells),
    });
    to_python_json(py, &result)
}

/// The message contract (the Rust definitions), the same object as `ec msg layout --json`:
/// `{"messages", "constants", "services", "sensor_block"}`, services named under `prefix`
/// (default `"{prefix}"`).
#[pyfunction]
#[pyo3(signature = (prefix=None))]
fn message_layouts(py: Python<'_>, prefix: Option<&str>) -> PyResult<Py<PyAny>> {
    to_python_json(py, &::ec_rig::contract::contract(prefix))
}

#[pymodule(name = "ec_runtime")]
fn ec_runtime_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RobotModel>()?;
    m.add_class::<sidecar_loop::SidecarLoop>()?;
    m.add_function(wrap_pyfunction!(run_session, m)?)?;
    m.add_function(wrap_pyfunction!(message_layouts, m)?)?;
    m.add_function(wrap_pyfunction!(augment_contact, m)?)?;
    m.add_function(wrap_pyfunction!(run_trials, m)?)?;
    m.add_function(wrap_pyfunction!(grasp_estimate, m)?)?;
    m.add("EcError", m.py().get_type::<EcError>())?;
    m.add("PolicyError", m.py().get_type::<PolicyError>())?;
    m.add("ArgumentError", m.py().get_type::<ArgumentError>())?;
    m.add("DemonstrationError", m.py().get_type::<DemonstrationError>())?;
    m.add("SidecarError", m.py().get_type::<SidecarError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("ICEORYX2_VERSION", ::ec_rig::env::ICEORYX2_VERSION)?;
    Ok(())
}
