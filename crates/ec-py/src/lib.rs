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

use ec_control::{JointVector, RobotModel as Model};
use ::ec_runtime::session::{self, RunOptions, Target};
use ::ec_runtime::sidecar::SessionConfig;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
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
        let path = urdf.unwrap_or_else(::ec_runtime::env::default_urdf);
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

/// Runs one closed-loop session (the sidecar is started and stopped) and returns its summary.
///
/// `target` is (x, y, z) or (x, y, z, yaw) for the TCP, gripper pointing down; None holds still.
#[pyfunction]
#[pyo3(signature = (scene="empty", target=None, duration=2.0, record=None, seed=0, render_every=33))]
fn run_session(
    py: Python<'_>,
    scene: &str,
    target: Option<Vec<f64>>,
    duration: f64,
    record: Option<PathBuf>,
    seed: u64,
    render_every: u64,
) -> PyResult<Py<PyAny>> {
    let target = match target {
        None => None,
        Some(v) if v.len() == 3 || v.len() == 4 => {
            Some(Target { position: [v[0], v[1], v[2]], yaw: v.get(3).copied().unwrap_or(0.0) })
        }
        Some(v) => return Err(PyValueError::new_err(format!("target: expected (x, y, z) or (x, y, z, yaw), got {} values", v.len()))),
    };
    let options = RunOptions {
        session: SessionConfig { scene: scene.to_string(), seed, ..SessionConfig::default() },
        target,
        duration,
        record,
        render_every,
        ..RunOptions::default()
    };
    let summary = py.detach(|| session::run(&options)).map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
    to_python_json(py, &summary)
}

/// Names, sizes and field offsets of the IPC messages (the Rust definitions).
#[pyfunction]
fn message_layouts(py: Python<'_>) -> PyResult<Py<PyAny>> {
    to_python_json(py, &::ec_runtime::messages::layouts())
}

#[pymodule(name = "ec_runtime")]
fn ec_runtime_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RobotModel>()?;
    m.add_class::<sidecar_loop::SidecarLoop>()?;
    m.add_function(wrap_pyfunction!(run_session, m)?)?;
    m.add_function(wrap_pyfunction!(message_layouts, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("ICEORYX2_VERSION", ::ec_runtime::env::ICEORYX2_VERSION)?;
    Ok(())
}
