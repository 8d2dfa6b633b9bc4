//! MCAP recording (DESIGN §8). Every message is JSON with a JSON Schema; Foxglove schemas where
//! one exists (`foxglove.FrameTransform`, `foxglove.RawImage`, `foxglove.CameraCalibration`), and
//! documented project schemas (`ec.RobotState`, `ec.JointCommand`, `ec.Wrench`) otherwise.
//! Log times are simulated time, so a recording is identical for identical inputs.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use base64::Engine;
use nalgebra::{Isometry3, Vector6};
use serde_json::json;

use crate::messages::{CameraFrame, RobotState};

pub const TOPIC_STATE: &str = "/robot/state";
pub const TOPIC_COMMAND: &str = "/robot/command";
pub const TOPIC_WRENCH: &str = "/robot/wrench";
pub const TOPIC_TF: &str = "/tf";
pub const TOPIC_RGB: &str = "/camera/wrist/rgb";
pub const TOPIC_DEPTH: &str = "/camera/wrist/depth";
pub const TOPIC_CALIBRATION: &str = "/camera/wrist/calibration";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot create recording {path}: {source}")]
    Create { path: PathBuf, source: std::io::Error },
    #[error("writing recording {path}: {message}")]
    Write { path: PathBuf, message: String },
}

const TIME_SCHEMA: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0}}}"#;

fn schema_frame_transform() -> String {
    format!(
        r#"{{"title":"foxglove.FrameTransform","description":"A transform between two reference frames in 3D space","type":"object","properties":{{"timestamp":{TIME_SCHEMA},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}}}}}},"rotation":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}},"w":{{"type":"number"}}}}}}}}}}"#
    )
}

fn schema_raw_image() -> String {
    format!(
        r#"{{"title":"foxglove.RawImage","description":"A raw image","type":"object","properties":{{"timestamp":{TIME_SCHEMA},"frame_id":{{"type":"string"}},"width":{{"type":"integer","minimum":0}},"height":{{"type":"integer","minimum":0}},"encoding":{{"type":"string"}},"step":{{"type":"integer","minimum":0}},"data":{{"type":"string","contentEncoding":"base64"}}}}}}"#
    )
}

fn schema_camera_calibration() -> String {
    format!(
        r#"{{"title":"foxglove.CameraCalibration","description":"Camera calibration parameters","type":"object","properties":{{"timestamp":{TIME_SCHEMA},"frame_id":{{"type":"string"}},"width":{{"type":"integer"}},"height":{{"type":"integer"}},"distortion_model":{{"type":"string"}},"D":{{"type":"array","items":{{"type":"number"}}}},"K":{{"type":"array","items":{{"type":"number"}},"minItems":9,"maxItems":9}},"R":{{"type":"array","items":{{"type":"number"}},"minItems":9,"maxItems":9}},"P":{{"type":"array","items":{{"type":"number"}},"minItems":12,"maxItems":12}}}}}}"#
    )
}

const SCHEMA_ROBOT_STATE: &str = r#"{"title":"ec.RobotState","description":"Proprioception of the torque-controlled arm at one control tick. q rad, dq rad/s, torques N·m (gravity excluded), wrench_sensor = force N and torque N·m the flange exerts on the hand, panda_ft_sensor frame, gripper_width m.","type":"object","properties":{"timestamp":{"type":"object"},"step":{"type":"integer"},"time":{"type":"number"},"q":{"type":"array","items":{"type":"number"}},"dq":{"type":"array","items":{"type":"number"}},"tau_measured":{"type":"array","items":{"type":"number"}},"coriolis":{"type":"array","items":{"type":"number"}},"wrench_sensor":{"type":"array","items":{"type":"number"}},"gripper_width":{"type":"number"},"status":{"type":"integer"}}}"#;
const SCHEMA_COMMAND: &str = r#"{"title":"ec.JointCommand","description":"Joint torques sent on top of the robot's gravity compensation (N·m) and the gripper target (m, N).","type":"object","properties":{"timestamp":{"type":"object"},"tau":{"type":"array","items":{"type":"number"}},"gripper_width":{"type":"number"},"gripper_force":{"type":"number"},"safety":{"type":"object"}}}"#;
const SCHEMA_WRENCH: &str = r#"{"title":"ec.Wrench","description":"Wrist wrench. raw: sensor frame (panda_ft_sensor), what the flange exerts on the hand. external: base frame, what the environment exerts on the hand (hand weight removed), about the sensor origin. [fx, fy, fz, tx, ty, tz] in N and N·m.","type":"object","properties":{"timestamp":{"type":"object"},"raw":{"type":"array","items":{"type":"number"}},"external":{"type":"array","items":{"type":"number"}}}}"#;

struct Channel {
    id: u16,
    sequence: u32,
}

/// An open MCAP recording. Call [`Recorder::finish`]; dropping without it loses the index.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: BTreeMap<&'static str, Channel>,
    calibration_written: bool,
}

fn stamp(time: f64) -> serde_json::Value {
    let ns = time_ns(time);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn time_ns(time: f64) -> u64 {
    (time.max(0.0) * 1e9).round() as u64
}

impl Recorder {
    pub fn create(path: &Path, metadata: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| RecordError::Create { path: path.into(), source })?;
        }
        let file = File::create(path).map_err(|source| RecordError::Create { path: path.into(), source })?;
        let werr = |e: mcap::McapError| RecordError::Write { path: path.into(), message: e.to_string() };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .create(BufWriter::new(file))
            .map_err(werr)?;
        let schemas: [(&'static str, &str, String); 7] = [
            (TOPIC_STATE, "ec.RobotState", SCHEMA_ROBOT_STATE.into()),
            (TOPIC_COMMAND, "ec.JointCommand", SCHEMA_COMMAND.into()),
            (TOPIC_WRENCH, "ec.Wrench", SCHEMA_WRENCH.into()),
            (TOPIC_TF, "foxglove.FrameTransform", schema_frame_transform()),
            (TOPIC_RGB, "foxglove.RawImage", schema_raw_image()),
            (TOPIC_DEPTH, "foxglove.RawImage", schema_raw_image()),
            (TOPIC_CALIBRATION, "foxglove.CameraCalibration", schema_camera_calibration()),
        ];
        let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = BTreeMap::new();
        for (topic, schema_name, schema) in schemas {
            let schema_id = match schema_ids.get(schema_name) {
                Some(&id) => id,
                None => {
                    let id = writer.add_schema(schema_name, "jsonschema", schema.as_bytes()).map_err(werr)?;
                    schema_ids.insert(schema_name, id);
                    id
                }
            };
            let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(werr)?;
            channels.insert(topic, Channel { id, sequence: 0 });
        }
        writer
            .write_metadata(&mcap::records::Metadata { name: "ec.session".into(), metadata: metadata.clone() })
            .map_err(werr)?;
        Ok(Self { writer, path: path.into(), channels, calibration_written: false })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, topic: &'static str, time: f64, value: &serde_json::Value) -> Result<(), RecordError> {
        let channel = self.channels.get_mut(topic).expect("topic registered in create()");
        channel.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel.id,
            sequence: channel.sequence,
            log_time: time_ns(time),
            publish_time: time_ns(time),
        };
        let data = serde_json::to_vec(value).expect("JSON values serialize");
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| RecordError::Write { path: self.path.clone(), message: e.to_string() })
    }

    pub fn robot_state(&mut self, raw: &RobotState) -> Result<(), RecordError> {
        let value = json!({
            "timestamp": stamp(raw.time), "step": raw.step, "time": raw.time,
            "q": raw.q, "dq": raw.dq, "tau_measured": raw.tau_measured, "coriolis": raw.coriolis,
            "wrench_sensor": raw.wrench_sensor, "gripper_width": raw.gripper_width, "status": raw.status,
        });
        self.write(TOPIC_STATE, raw.time, &value)
    }

    pub fn command(&mut self, time: f64, command: &ec_control::ArmCommand, safety: &ec_control::SafetyFlags) -> Result<(), RecordError> {
        let tau: Vec<f64> = command.tau.iter().copied().collect();
        let value = json!({
            "timestamp": stamp(time), "tau": tau, "gripper_width": command.gripper_width,
            "gripper_force": command.gripper_force,
            "safety": {"non_finite": safety.non_finite, "torque_clamped": safety.torque_clamped,
                       "rate_limited": safety.rate_limited, "joint_limit": safety.joint_limit},
        });
        self.write(TOPIC_COMMAND, time, &value)
    }

    pub fn wrench(&mut self, time: f64, raw: &[f64; 6], external: &Vector6<f64>) -> Result<(), RecordError> {
        let external: Vec<f64> = external.iter().copied().collect();
        self.write(TOPIC_WRENCH, time, &json!({"timestamp": stamp(time), "raw": raw, "external": external}))
    }

    pub fn transform(&mut self, time: f64, parent: &str, child: &str, pose: &Isometry3<f64>) -> Result<(), RecordError> {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        let value = json!({
            "timestamp": stamp(time), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": t.x, "y": t.y, "z": t.z},
            "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
        });
        self.write(TOPIC_TF, time, &value)
    }

    pub fn camera_frame(&mut self, frame: &CameraFrame, frame_id: &str) -> Result<(), RecordError> {
        let b64 = base64::engine::general_purpose::STANDARD;
        let (w, h) = (frame.width as usize, frame.height as usize);
        if !self.calibration_written {
            self.calibration_written = true;
            let value = json!({
                "timestamp": stamp(frame.time), "frame_id": frame_id, "width": w, "height": h,
                "distortion_model": "plumb_bob", "D": [0.0, 0.0, 0.0, 0.0, 0.0],
                "K": [frame.fx, 0.0, frame.cx, 0.0, frame.fy, frame.cy, 0.0, 0.0, 1.0],
                "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                "P": [frame.fx, 0.0, frame.cx, 0.0, 0.0, frame.fy, frame.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            });
            self.write(TOPIC_CALIBRATION, frame.time, &value)?;
        }
        let rgb = json!({
            "timestamp": stamp(frame.time), "frame_id": frame_id, "width": w, "height": h,
            "encoding": "rgb8", "step": 3 * w, "data": b64.encode(&frame.rgb[..3 * w * h]),
        });
        self.write(TOPIC_RGB, frame.time, &rgb)?;
        let depth_bytes: Vec<u8> = frame.depth[..w * h].iter().flat_map(|d| d.to_le_bytes()).collect();
        let depth = json!({
            "timestamp": stamp(frame.time), "frame_id": frame_id, "width": w, "height": h,
            "encoding": "32FC1", "step": 4 * w, "data": b64.encode(&depth_bytes),
        });
        self.write(TOPIC_DEPTH, frame.time, &depth)
    }

    /// Everything about one control tick: the command sent at `command_time`, the state it
    /// produced (with the external wrench and the TCP pose), and the camera frame if one came.
    pub fn tick(
        &mut self,
        robot: &crate::session::RobotFrames,
        command_time: f64,
        command: &ec_control::ArmCommand,
        safety: &ec_control::SafetyFlags,
        raw: &RobotState,
        frame: Option<&CameraFrame>,
    ) -> Result<(), RecordError> {
        let state = crate::sidecar::arm_state(raw);
        self.command(command_time, command, safety)?;
        self.robot_state(raw)?;
        self.wrench(raw.time, &raw.wrench_sensor, &robot.external_wrench(&state))?;
        self.transform(raw.time, crate::session::BASE_FRAME, crate::session::TCP_FRAME, &robot.tcp_pose(&state))?;
        if let Some(frame) = frame {
            self.transform(raw.time, crate::session::BASE_FRAME, crate::session::CAMERA_FRAME, &robot.camera_pose(&state))?;
            self.camera_frame(frame, crate::session::CAMERA_FRAME)?;
        }
        Ok(())
    }

    /// Any JSON message on a project topic registered with [`Recorder::add_topic`].
    pub fn json(&mut self, topic: &'static str, time: f64, value: &serde_json::Value) -> Result<(), RecordError> {
        self.write(topic, time, value)
    }

    /// Registers a further JSON topic with its schema.
    pub fn add_topic(&mut self, topic: &'static str, schema_name: &str, schema: &str) -> Result<(), RecordError> {
        let werr = |e: mcap::McapError| RecordError::Write { path: self.path.clone(), message: e.to_string() };
        let schema_id = self.writer.add_schema(schema_name, "jsonschema", schema.as_bytes()).map_err(werr)?;
        let id = self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(werr)?;
        self.channels.insert(topic, Channel { id, sequence: 0 });
        Ok(())
    }

    /// Writes the summary and index; the file is complete only after this.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.writer
            .finish()
            .map_err(|e| RecordError::Write { path: self.path.clone(), message: e.to_string() })?;
        Ok(self.path)
    }
}
