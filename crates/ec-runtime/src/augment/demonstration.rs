//! What the augmentations read from a demonstration file: the scene, the demonstrated grasp and
//! the approach start (what a real robot recorded).

use std::path::{Path, PathBuf};

use ec_control::JointVector;
use ec_rig::demo_file::{self, DemoFile, MARKER_APPROACH_START, MARKER_GRASP_CLOSED};
use nalgebra::Isometry3;

/// Why a demonstration has no grasp to augment around.
#[derive(Debug, thiserror::Error)]
pub enum DemonstrationError {
    #[error("{path}: no '{marker}' marker: the demonstration has no grasp to augment around (record one with `ec demo record`)")]
    NoGraspMarker { path: PathBuf, marker: &'static str },
    #[error("{path}: no scene in the 'ec.session' metadata; is this a demonstration file?")]
    NoScene { path: PathBuf },
}

/// What vision augmentation needs from a demonstration (what a real robot recorded).
#[derive(Debug, Clone)]
pub struct GraspDemo {
    pub path: PathBuf,
    pub scene: String,
    pub seed: u64,
    pub approach_q: Option<JointVector>,
    pub open_width: f64,
    /// The last TCP pose before the gripper closed, and the width it closed to.
    pub grasp_pose: Isometry3<f64>,
    pub grasp_width: f64,
    pub file: DemoFile,
}

/// Reads the grasp of a demonstration: the last end-effector pose before the gripper closes.
pub fn load_grasp_demo(path: &Path) -> anyhow::Result<GraspDemo> {
    let file = demo_file::read(path)?;
    let session = file.metadata.get("ec.session");
    let scene = session.and_then(|m| m.get("scene")).cloned().ok_or_else(|| DemonstrationError::NoScene { path: path.into() })?;
    let seed = session.and_then(|m| m.get("seed")).and_then(|s| s.parse().ok()).unwrap_or(0);
    let closed = *file.markers.get(MARKER_GRASP_CLOSED).ok_or(DemonstrationError::NoGraspMarker { path: path.into(), marker: MARKER_GRASP_CLOSED })?;
    let samples = &file.all.samples;
    let closed_sample = samples
        .iter()
        .find(|s| s.time >= closed - 1e-9)
        .or(samples.last())
        .ok_or(DemonstrationError::NoGraspMarker { path: path.into(), marker: MARKER_GRASP_CLOSED })?;
    // The gripper starts closing where its width starts to fall from the approach opening.
    let open_width = samples.iter().filter(|s| s.time <= closed).map(|s| s.gripper_width).fold(0.0, f64::max);
    let before_close = samples.iter().rev().filter(|s| s.time <= closed).find(|s| s.gripper_width >= open_width - 1e-3).unwrap_or(closed_sample);
    let approach_q = file.markers.get(MARKER_APPROACH_START).and_then(|&t| demo_file::joint_state_at(path, t).ok().flatten());
    Ok(GraspDemo { path: path.into(), scene, seed, approach_q, open_width, grasp_pose: before_close.pose, grasp_width: closed_sample.gripper_width, file })
}
