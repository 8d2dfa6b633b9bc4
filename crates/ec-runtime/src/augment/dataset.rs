//! The dataset file of `ec augment vision`: frames, depth, camera poses, labels and boxes (the
//! images encoded on any thread, written in order), the dataset's description (`docs/vision-dataset.md`), the summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ec_augment::vision::{GraspLabel, LabelReason, Timestamp};
use ec_control::Intrinsics;
use ec_rig::frames::{BASE_FRAME, CAMERA_FRAME};
use ec_rig::images::{self, BoxAnnotation, DEPTH_SCALE};
use ec_rig::recorder::{RecordOptions, Recorder};
use nalgebra::Isometry3;
use serde::Serialize;
use serde_json::json;

use super::demonstration::DemoSource;

pub const TOPIC_LABEL: &str = "/dataset/label";
pub const DATASET_FORMAT: &str = "ec-vision-dataset/1";
const SCHEMA_LABEL: &str = r#"{"title":"ec.GraspLabel","description":"The grasp label of one frame, from kinematics and intrinsics only (docs/vision-dataset.md): box [x1,y1,x2,y2] px of the square of side grasp_width around the grasp position, centre px, yaw rad (finger axis in the camera frame, modulo pi), depth m, visible/reason.","type":"object","properties":{"timestamp":{"type":"object"},"index":{"type":"integer"},"visible":{"type":"boolean"},"reason":{"type":"string"},"box":{},"center":{},"yaw":{"type":"number"},"depth":{"type":"number"},"corners":{}}}"#;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetMethod {
    Augmented,
    Demonstration,
}

impl DatasetMethod {
    pub fn name(self) -> &'static str {
        match self {
            DatasetMethod::Augmented => "augmented",
            DatasetMethod::Demonstration => "demonstration",
        }
    }
}

/// What `ec augment vision` reports.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    pub out: PathBuf,
    pub kind: &'static str,
    pub images: usize,
    pub positives: usize,
    pub out_of_view: usize,
    pub occluded: usize,
    pub wall_s: f64,
    pub sim_s: f64,
    pub images_per_s: f64,
    /// Largest external force on the wrist while capturing (N): the funnel touches nothing.
    pub max_force_n: f64,
    pub megabytes: f64,
    pub mb_per_1000_images: f64,
    pub grasp_below_surface_m: Option<f64>,
    pub interrupted: bool,
}

/// One frame for the writer thread.
pub(crate) struct Job {
    pub index: usize,
    pub time: f64,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    pub label: GraspLabel,
    pub camera_pose: Isometry3<f64>,
}

#[derive(Default)]
pub(crate) struct Counts {
    pub images: usize,
    pub positives: usize,
    pub out_of_view: usize,
    pub occluded: usize,
}

/// A frame with its images encoded: what [`DatasetWriter::write`] records.
pub(crate) struct EncodedFrame {
    index: usize,
    time: f64,
    rgb_png: Vec<u8>,
    depth_png: Vec<u8>,
    label: GraspLabel,
    camera_pose: Isometry3<f64>,
}

impl Job {
    /// The PNGs of the frame (the costly part of writing it, done on any thread).
    pub(crate) fn encode(self) -> anyhow::Result<EncodedFrame> {
        let rgb_png = images::png_rgb(self.width, self.height, &self.rgb)?;
        let depth_png = images::png_depth(self.width, self.height, &self.depth)?;
        Ok(EncodedFrame { index: self.index, time: self.time, rgb_png, depth_png, label: self.label, camera_pose: self.camera_pose })
    }
}

/// The dataset MCAP being written, frame by frame in order.
pub(crate) struct DatasetWriter {
    recorder: Recorder,
    counts: Counts,
}

impl DatasetWriter {
    /// `meta` is written at once as well as at the end (the last record wins): a dataset cut
    /// short by Ctrl-C is finished by the recorder with what it holds and still loads.
    pub(crate) fn create(
        path: &Path,
        session_meta: &BTreeMap<String, String>,
        meta: &BTreeMap<String, String>,
        overwrite: bool,
        time: f64,
        intrinsics: &Intrinsics,
    ) -> anyhow::Result<Self> {
        let mut recorder = Recorder::create_with(path, session_meta, RecordOptions { overwrite })?;
        let mut provisional = meta.clone();
        provisional.insert("interrupted".into(), "true".into());
        recorder.metadata("dataset", &provisional)?;
        images::add_image_topics(&mut recorder)?;
        recorder.add_topic(TOPIC_LABEL, "ec.GraspLabel", SCHEMA_LABEL)?;
        recorder.calibration_once(time, CAMERA_FRAME, intrinsics)?;
        Ok(Self { recorder, counts: Counts::default() })
    }

    pub(crate) fn write(&mut self, frame: EncodedFrame) -> anyhow::Result<()> {
        let (recorder, time) = (&mut self.recorder, frame.time);
        recorder.json(images::TOPIC_IMAGE, time, &images::compressed_image(time, CAMERA_FRAME, "png", &frame.rgb_png))?;
        recorder.json(images::TOPIC_DEPTH_PNG, time, &images::compressed_image(time, CAMERA_FRAME, "png", &frame.depth_png))?;
        recorder.json(images::TOPIC_CAMERA_POSE, time, &images::pose_in_frame(time, BASE_FRAME, &frame.camera_pose))?;
        let mut label = frame.label;
        let boxes: Vec<BoxAnnotation> = match (label.visible, label.bbox) {
            (true, Some(b)) => vec![BoxAnnotation {
                corners: images::box_corners(&b),
                caption: format!("grasp, yaw {:.0}°", label.yaw.to_degrees()),
                color: [0.1, 0.9, 0.2, 1.0],
            }],
            _ => Vec::new(),
        };
        recorder.json(images::TOPIC_ANNOTATIONS, time, &images::annotations(time, &boxes))?;
        label.index = frame.index;
        label.timestamp = Timestamp::from_seconds(time);
        recorder.json(TOPIC_LABEL, time, &serde_json::to_value(&label)?)?;
        let counts = &mut self.counts;
        counts.images += 1;
        match label.reason {
            LabelReason::Visible => counts.positives += 1,
            LabelReason::Occluded => counts.occluded += 1,
            LabelReason::OutOfView => counts.out_of_view += 1,
        }
        Ok(())
    }
}

pub(crate) fn finish_dataset(
    writer: DatasetWriter,
    mut meta: BTreeMap<String, String>,
    below: Option<f64>,
    interrupted: bool,
) -> anyhow::Result<(PathBuf, Counts)> {
    let DatasetWriter { mut recorder, counts } = writer;
    meta.insert("images".into(), counts.images.to_string());
    meta.insert("positives".into(), counts.positives.to_string());
    meta.insert("grasp_below_surface".into(), below.map(|b| format!("{b:.5}")).unwrap_or_else(|| "null".into()));
    meta.insert("interrupted".into(), interrupted.to_string());
    recorder.metadata("dataset", &meta)?;
    let path = if interrupted { recorder.finish_early("interrupted")? } else { recorder.finish()? };
    Ok((path, counts))
}

pub(crate) fn dataset_meta(demo: &DemoSource, kind: DatasetMethod, seed: u64, frame: &Intrinsics) -> BTreeMap<String, String> {
    let p = &demo.grasp().pose;
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    BTreeMap::from([
        ("format".into(), DATASET_FORMAT.into()),
        ("kind".into(), kind.name().into()),
        ("demo".into(), demo.path.display().to_string()),
        ("scene".into(), demo.scene.clone()),
        ("scene_seed".into(), demo.seed.to_string()),
        ("width".into(), frame.width.to_string()),
        ("height".into(), frame.height.to_string()),
        ("fx".into(), frame.fx.to_string()),
        ("fy".into(), frame.fy.to_string()),
        ("cx".into(), frame.cx.to_string()),
        ("cy".into(), frame.cy.to_string()),
        ("depth_scale".into(), DEPTH_SCALE.to_string()),
        ("grasp_width".into(), format!("{:.5}", demo.grasp().width)),
        ("grasp_pose".into(), json!([t.x, t.y, t.z, q.w, q.i, q.j, q.k]).to_string()),
        ("seed".into(), seed.to_string()),
    ])
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn summary(
    path: PathBuf,
    kind: DatasetMethod,
    counts: Counts,
    wall: Instant,
    sim_s: f64,
    max_force: f64,
    below: Option<f64>,
    interrupted: bool,
) -> anyhow::Result<DatasetSummary> {
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0) as f64;
    let wall_s = wall.elapsed().as_secs_f64();
    let megabytes = bytes / 1e6;
    Ok(DatasetSummary {
        out: path,
        kind: kind.name(),
        images: counts.images,
        positives: counts.positives,
        out_of_view: counts.out_of_view,
        occluded: counts.occluded,
        wall_s,
        sim_s,
        images_per_s: counts.images as f64 / wall_s.max(1e-9),
        max_force_n: max_force,
        megabytes,
        mb_per_1000_images: if counts.images > 0 { megabytes * 1000.0 / counts.images as f64 } else { 0.0 },
        grasp_below_surface_m: below,
        interrupted,
    })
}
