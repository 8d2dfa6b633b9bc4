//! Camera images in recordings: PNG colour and 16-bit depth as `foxglove.CompressedImage`, boxes
//! as `foxglove.ImageAnnotations`, camera poses as `foxglove.PoseInFrame` (JSON encoding; bytes
//! base64 as Foxglove's JSON form expects). A frame pair takes ~60–90 kB instead of the raw
//! frames' ~350 kB.

use base64::Engine;
use nalgebra::Isometry3;
use serde_json::{json, Value};

use crate::recorder::{stamp, RecordError, Recorder};

/// Metres per unit of the 16-bit depth PNG.
pub const DEPTH_SCALE: f64 = 0.001;

pub const SCHEMA_COMPRESSED_IMAGE: &str = r#"{"title":"foxglove.CompressedImage","description":"A compressed image","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0}}},"frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}}}"#;
pub const SCHEMA_IMAGE_ANNOTATIONS: &str = r#"{"title":"foxglove.ImageAnnotations","description":"Array of annotations for a 2D image","type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array"},"texts":{"type":"array"}}}"#;
pub const SCHEMA_POSE_IN_FRAME: &str = r#"{"title":"foxglove.PoseInFrame","description":"A timestamped pose for an object or reference frame in 3D space","type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"pose":{"type":"object"}}}"#;

/// PNG of row-major RGB8 pixels (fast compression: renders are flat-shaded and compress well).
pub fn png_rgb(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, png::EncodingError> {
    encode(width, height, png::ColorType::Rgb, png::BitDepth::Eight, rgb)
}

/// 16-bit grayscale PNG of metric depth in [`DEPTH_SCALE`] units (0: no depth or beyond 65 m).
pub fn png_depth(width: u32, height: u32, depth: &[f32]) -> Result<Vec<u8>, png::EncodingError> {
    let bytes: Vec<u8> = depth
        .iter()
        .flat_map(|&d| {
            let units = if d.is_finite() && d > 0.0 { (d as f64 / DEPTH_SCALE).round().min(65535.0) as u16 } else { 0 };
            units.to_be_bytes()
        })
        .collect();
    encode(width, height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &bytes)
}

fn encode(width: u32, height: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::with_capacity(data.len() / 3);
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(color);
        encoder.set_depth(depth);
        encoder.set_compression(png::Compression::Fast);
        encoder.set_filter(png::FilterType::Sub);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(data)?;
    }
    Ok(out)
}

pub fn compressed_image(time: f64, frame_id: &str, format: &str, bytes: &[u8]) -> Value {
    json!({"timestamp": stamp(time), "frame_id": frame_id, "format": format, "data": base64::engine::general_purpose::STANDARD.encode(bytes)})
}

pub fn pose_in_frame(time: f64, frame_id: &str, pose: &Isometry3<f64>) -> Value {
    let (t, q) = (pose.translation.vector, pose.rotation.quaternion());
    json!({"timestamp": stamp(time), "frame_id": frame_id, "pose": {
        "position": {"x": t.x, "y": t.y, "z": t.z}, "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}}})
}

/// One box to draw: its outline (px), a caption, and an RGBA colour.
pub struct BoxAnnotation {
    pub corners: Vec<[f64; 2]>,
    pub caption: String,
    pub color: [f64; 4],
}

/// `foxglove.ImageAnnotations` with each box as a closed line loop and its caption above it.
pub fn annotations(time: f64, boxes: &[BoxAnnotation]) -> Value {
    const LINE_LOOP: u32 = 2;
    let color = |c: &[f64; 4]| json!({"r": c[0], "g": c[1], "b": c[2], "a": c[3]});
    let points: Vec<Value> = boxes
        .iter()
        .map(|b| {
            json!({"timestamp": stamp(time), "type": LINE_LOOP, "points": b.corners.iter().map(|p| json!({"x": p[0], "y": p[1]})).collect::<Vec<_>>(),
                   "outline_color": color(&b.color), "outline_colors": [], "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}, "thickness": 2.0})
        })
        .collect();
    let texts: Vec<Value> = boxes
        .iter()
        .filter_map(|b| {
            let top_left = b.corners.iter().fold([f64::INFINITY, f64::INFINITY], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
            top_left[0].is_finite().then(|| {
                json!({"timestamp": stamp(time), "position": {"x": top_left[0], "y": (top_left[1] - 4.0).max(0.0)}, "text": b.caption,
                       "font_size": 11.0, "text_color": color(&b.color), "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.5}})
            })
        })
        .collect();
    json!({"circles": [], "points": points, "texts": texts})
}

/// The corners of an axis-aligned box `[x1, y1, x2, y2]`.
pub fn box_corners(b: &[f64; 4]) -> Vec<[f64; 2]> {
    vec![[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]]
}

/// Topics of a recording with compressed camera images.
pub const TOPIC_IMAGE: &str = "/camera/image";
pub const TOPIC_DEPTH_PNG: &str = "/camera/depth";
pub const TOPIC_ANNOTATIONS: &str = "/camera/annotations";
pub const TOPIC_CAMERA_POSE: &str = "/camera/pose";
/// The third-person view of the scene (`SimRig::set_view_every`), for clips; frame `view`.
pub const TOPIC_VIEW: &str = "/camera/view";

/// Writes a camera frame's colour as a PNG `foxglove.CompressedImage` at `time`, with the
/// camera's calibration the first time.
pub fn record_png_frame(rec: &mut Recorder, time: f64, frame_id: &str, frame: &crate::messages::CameraFrame) -> Result<(), RecordError> {
    let (w, h) = (frame.width, frame.height);
    rec.calibration_once(time, frame_id, &frame.intrinsics())?;
    record_png(rec, TOPIC_IMAGE, time, frame_id, (w, h), &frame.rgb[..(w * h * 3) as usize])
}

/// Writes `rgb` (`size` = width, height) as a PNG `foxglove.CompressedImage` on `topic`.
fn record_png(rec: &mut Recorder, topic: &'static str, time: f64, frame_id: &str, size: (u32, u32), rgb: &[u8]) -> Result<(), RecordError> {
    let png = png_rgb(size.0, size.1, rgb).map_err(|e| RecordError::Write { path: rec.path().into(), message: e.to_string() })?;
    rec.json(topic, time, &compressed_image(time, frame_id, "png", &png))
}

/// A third-person view's colour, copied out of its camera frame.
#[derive(Debug, Clone)]
pub struct ViewImage {
    pub time: f64,
    pub width: u32,
    pub height: u32,
    /// Row-major RGB, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl ViewImage {
    pub fn of(frame: &crate::messages::CameraFrame) -> Self {
        let (width, height) = (frame.width, frame.height);
        Self { time: frame.time, width, height, rgb: frame.rgb[..(width * height * 3) as usize].to_vec() }
    }
}

/// Writes a third-person view as a PNG on [`TOPIC_VIEW`] at its time.
pub fn record_view(rec: &mut Recorder, view: &ViewImage) -> Result<(), RecordError> {
    record_png(rec, TOPIC_VIEW, view.time, "view", (view.width, view.height), &view.rgb)
}

/// Registers the compressed-image topics on `recorder`.
pub fn add_image_topics(recorder: &mut Recorder) -> Result<(), RecordError> {
    recorder.add_topic(TOPIC_IMAGE, "foxglove.CompressedImage", SCHEMA_COMPRESSED_IMAGE)?;
    recorder.add_topic(TOPIC_DEPTH_PNG, "foxglove.CompressedImage", SCHEMA_COMPRESSED_IMAGE)?;
    recorder.add_topic(TOPIC_ANNOTATIONS, "foxglove.ImageAnnotations", SCHEMA_IMAGE_ANNOTATIONS)?;
    recorder.add_topic(TOPIC_VIEW, "foxglove.CompressedImage", SCHEMA_COMPRESSED_IMAGE)?;
    recorder.add_topic(TOPIC_CAMERA_POSE, "foxglove.PoseInFrame", SCHEMA_POSE_IN_FRAME)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_png_round_trips_to_the_millimetre() {
        let depth = [0.2f32, 0.2345, f32::NAN, 0.0, 1.5, 70.0];
        let png_bytes = png_depth(3, 2, &depth).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height, info.bit_depth), (3, 2, png::BitDepth::Sixteen));
        let units: Vec<u16> = buf[..12].chunks(2).map(|c| u16::from_be_bytes([c[0], c[1]])).collect();
        assert_eq!(units, [200, 235, 0, 0, 1500, 65535]);
    }
}
