//! Reading a demonstration back from its MCAP recording (`ec demo record`), through
//! [`crate::recording`]: a cut-off file yields what it holds (with a warning), a corrupt one is
//! an error naming the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ec_augment::{DemoSample, Demonstration};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector6};

use crate::frames::TCP_FRAME;
use crate::recorder::{TOPIC_STATE, TOPIC_TF, TOPIC_WRENCH};
use crate::recording::{self, ReadError};

/// The markers of a demonstration, named as the demonstrator's `Marker::name` names them.
pub const TOPIC_MARKER: &str = "/demo/marker";
pub const MARKER_APPROACH_START: &str = "approach_start";
pub const MARKER_GRASP_CLOSED: &str = "grasp_closed";
pub const MARKER_OPENING_DONE: &str = "opening_done";

#[derive(Debug, thiserror::Error)]
pub enum DemoFileError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error("{path}: no '{topic}' channel; expected a demonstration recorded by `ec demo record`{cut}")]
    MissingChannel { path: PathBuf, topic: &'static str, cut: CutNote },
    #[error("{path}: no '{marker}' marker on {TOPIC_MARKER}; the demonstration did not finish{cut}")]
    MissingMarker { path: PathBuf, marker: &'static str, cut: CutNote },
    #[error("{path}: message {index} on '{topic}' is not what `ec demo record` writes: {message}")]
    BadMessage { path: PathBuf, topic: String, index: usize, message: String },
}

/// "" for a complete file, else " (the file was cut off after t = … s)" (the reader has
/// logged the details).
#[derive(Debug, Clone, Default)]
pub struct CutNote(pub Option<f64>);

impl std::fmt::Display for CutNote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(t) => write!(f, " (the file was cut off after t = {t:.3} s)"),
            None => Ok(()),
        }
    }
}

/// A demonstration with its markers (name → time, s).
#[derive(Debug, Clone)]
pub struct DemoFile {
    pub path: PathBuf,
    /// The whole recording.
    pub all: Demonstration,
    pub markers: BTreeMap<String, f64>,
    /// Metadata records by name (`ec.session`: scene, seed, …).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Set when the file was cut off: "recovered N messages up to t = … s; …".
    pub recovered: Option<String>,
}

impl DemoFile {
    /// The opening: from the grasp closing to the end of the opening.
    pub fn opening(&self) -> Demonstration {
        let (a, b) = (self.markers[MARKER_GRASP_CLOSED], self.markers[MARKER_OPENING_DONE]);
        Demonstration { samples: self.all.samples.iter().filter(|s| s.time >= a && s.time <= b).copied().collect() }
    }
}

fn number(v: &serde_json::Value, key: &str) -> Result<f64, String> {
    v.get(key).and_then(|x| x.as_f64()).ok_or_else(|| format!("missing number '{key}'"))
}

fn numbers<const N: usize>(v: &serde_json::Value, key: &str) -> Result<[f64; N], String> {
    let arr = v.get(key).and_then(|x| x.as_array()).ok_or_else(|| format!("missing array '{key}'"))?;
    if arr.len() < N {
        return Err(format!("'{key}' has {} values, expected {N}", arr.len()));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x.as_f64().ok_or_else(|| format!("'{key}' holds a non-number"))?;
    }
    Ok(out)
}

pub fn read(path: &Path) -> Result<DemoFile, DemoFileError> {
    let mut reader = recording::Reader::open(path)?;
    let mut poses: BTreeMap<u64, Isometry3<f64>> = BTreeMap::new();
    let mut wrenches: BTreeMap<u64, Vector6<f64>> = BTreeMap::new();
    let mut widths: BTreeMap<u64, f64> = BTreeMap::new();
    let mut markers = BTreeMap::new();
    let mut seen = std::collections::BTreeSet::new();
    for (index, message) in reader.by_ref().enumerate() {
        let message = message?;
        let topic = message.channel.topic.as_str();
        if ![TOPIC_TF, TOPIC_WRENCH, TOPIC_STATE, TOPIC_MARKER].contains(&topic) {
            continue;
        }
        seen.insert(topic.to_string());
        let bad = |message: String| DemoFileError::BadMessage { path: path.into(), topic: topic.to_string(), index, message };
        let v: serde_json::Value = serde_json::from_slice(&message.data).map_err(|e| bad(e.to_string()))?;
        let t = message.log_time;
        match topic {
            TOPIC_TF => {
                if v.get("child_frame_id").and_then(|c| c.as_str()) != Some(TCP_FRAME) {
                    continue;
                }
                let tr = v.get("translation").ok_or_else(|| bad("missing 'translation'".into()))?;
                let ro = v.get("rotation").ok_or_else(|| bad("missing 'rotation'".into()))?;
                let p = Translation3::new(number(tr, "x").map_err(bad)?, number(tr, "y").map_err(bad)?, number(tr, "z").map_err(bad)?);
                let q =
                    Quaternion::new(number(ro, "w").map_err(bad)?, number(ro, "x").map_err(bad)?, number(ro, "y").map_err(bad)?, number(ro, "z").map_err(bad)?);
                poses.insert(t, Isometry3::from_parts(p, UnitQuaternion::from_quaternion(q)));
            }
            TOPIC_WRENCH => {
                wrenches.insert(t, Vector6::from(numbers::<6>(&v, "external").map_err(bad)?));
            }
            TOPIC_STATE => {
                widths.insert(t, number(&v, "gripper_width").map_err(bad)?);
            }
            _ => {
                let name = v.get("name").and_then(|n| n.as_str()).ok_or_else(|| bad("missing 'name'".into()))?;
                markers.insert(name.to_string(), number(&v, "time").map_err(bad)?);
            }
        }
    }
    let recovered = reader.report().recovery_line();
    let cut = CutNote(recovered.as_ref().map(|_| reader.report().last_time_s.unwrap_or(0.0)));
    for topic in [TOPIC_TF, TOPIC_WRENCH, TOPIC_STATE, TOPIC_MARKER] {
        if !seen.contains(topic) {
            return Err(DemoFileError::MissingChannel { path: path.into(), topic, cut });
        }
    }
    for marker in [MARKER_GRASP_CLOSED, MARKER_OPENING_DONE] {
        if !markers.contains_key(marker) {
            return Err(DemoFileError::MissingMarker { path: path.into(), marker, cut });
        }
    }
    let samples = poses
        .iter()
        .filter_map(|(t, pose)| Some(DemoSample { time: *t as f64 * 1e-9, pose: *pose, wrench: *wrenches.get(t)?, gripper_width: *widths.get(t)? }))
        .collect();
    let metadata = reader.metadata().clone();
    Ok(DemoFile { path: path.into(), all: Demonstration { samples }, markers, metadata, recovered })
}

/// The joint positions of a `/robot/state` message.
pub fn state_q(v: &serde_json::Value) -> Option<ec_control::JointVector> {
    let q: Vec<f64> = v.get("q")?.as_array()?.iter().filter_map(|x| x.as_f64()).collect();
    (q.len() == ec_control::ARM_DOF).then(|| ec_control::JointVector::from_column_slice(&q))
}

/// The joint configuration of the first `/robot/state` at or after `time` in a recording (None:
/// there is none).
pub fn joint_state_at(path: &Path, time: f64) -> Result<Option<ec_control::JointVector>, DemoFileError> {
    let reader = recording::Reader::open(path)?;
    for (index, message) in reader.enumerate() {
        let message = message?;
        if message.topic() != TOPIC_STATE || message.time_s() < time - 1e-9 {
            continue;
        }
        let v = message.json().map_err(|e| DemoFileError::BadMessage { path: path.into(), topic: TOPIC_STATE.into(), index, message: e.to_string() })?;
        if let Some(q) = state_q(&v) {
            return Ok(Some(q));
        }
    }
    Ok(None)
}
