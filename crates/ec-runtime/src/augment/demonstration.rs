//! The one reader of a demonstration file for both augmentations: the scene and its seed, the
//! demonstrated grasp (`ec_augment::DemonstratedGrasp::from_demonstration`: where the fingers
//! started closing) and the approach start, what a real robot recorded.

use std::path::{Path, PathBuf};

use ec_augment::{DemoInfo, DemonstratedGrasp};
use ec_control::JointVector;
use ec_rig::demo_file::{self, DemoFile, MARKER_APPROACH_START, MARKER_GRASP_CLOSED};
use ec_rig::recorder::TOPIC_STATE;

/// Why a demonstration cannot be augmented.
#[derive(Debug, thiserror::Error)]
pub enum DemonstrationError {
    #[error("{path}: no scene in the 'ec.session' metadata; expected a file recorded by `ec demo record`")]
    NoScene { path: PathBuf },
    #[error("{path}: metadata 'ec.session' seed '{value}' is not a number")]
    BadSeed { path: PathBuf, value: String },
    #[error("{path}: no '{marker}' marker: the demonstration has no grasp to augment around (record one with `ec demo record`)")]
    NoGraspMarker { path: PathBuf, marker: &'static str },
    #[error("{path}: no joint state on {TOPIC_STATE} at the approach start")]
    NoJointState { path: PathBuf },
}

/// A demonstration as the augmentations see it.
#[derive(Debug, Clone)]
pub struct DemoSource {
    pub path: PathBuf,
    pub scene: String,
    pub seed: u64,
    pub file: DemoFile,
    grasp: DemonstratedGrasp,
}

impl DemoSource {
    /// The demonstrated grasp.
    pub fn grasp(&self) -> &DemonstratedGrasp {
        &self.grasp
    }

    /// The joint configuration the approach started from.
    pub fn approach_q(&self) -> JointVector {
        self.grasp.approach_q
    }

    /// What a policy records of where it came from.
    pub fn info(&self) -> DemoInfo {
        DemoInfo {
            path: self.path.display().to_string(),
            scene: self.scene.clone(),
            seed: self.seed,
            grasp_pose: self.grasp.pose,
            mechanism: crate::trials::mechanism_kind(&self.scene),
        }
    }
}

/// Reads a demonstration recorded by `ec demo record` (a cut-off file yields what it holds, with a
/// warning).
pub fn read(path: &Path) -> anyhow::Result<DemoSource> {
    let file = demo_file::read(path)?;
    if let Some(line) = &file.recovered {
        tracing::warn!("{}: {line}", path.display());
    }
    let session = file.metadata.get("ec.session");
    let scene = session.and_then(|m| m.get("scene")).cloned().ok_or_else(|| DemonstrationError::NoScene { path: path.into() })?;
    let seed_text = session.and_then(|m| m.get("seed")).cloned().unwrap_or_else(|| "0".into());
    let seed = seed_text.parse().map_err(|_| DemonstrationError::BadSeed { path: path.into(), value: seed_text.clone() })?;
    let marker = |name: &'static str| file.markers.get(name).copied().ok_or(DemonstrationError::NoGraspMarker { path: path.into(), marker: name });
    let (closed, approach_start) = (marker(MARKER_GRASP_CLOSED)?, marker(MARKER_APPROACH_START)?);
    let approach_q = demo_file::joint_state_at(path, approach_start)?.ok_or_else(|| DemonstrationError::NoJointState { path: path.into() })?;
    let grasp = DemonstratedGrasp::from_demonstration(&file.all, closed, approach_q)
        .ok_or(DemonstrationError::NoGraspMarker { path: path.into(), marker: MARKER_GRASP_CLOSED })?;
    Ok(DemoSource { path: path.into(), scene, seed, file, grasp })
}
