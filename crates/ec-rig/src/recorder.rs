//! MCAP recording (DESIGN §8). Every message is JSON with a JSON Schema; Foxglove schemas where
//! one exists (`foxglove.FrameTransform`, `foxglove.RawImage`, `foxglove.CameraCalibration`), and
//! documented project schemas (`ec.RobotState`, `ec.JointCommand`, `ec.Wrench`) otherwise.
//! Log times are simulated time, so a recording is identical for identical inputs.
//!
//! A recording is written to a temporary file next to its path, `<name>.<pid>-<n>.partial`
//! (e.g. `reach.mcap.4711-0.partial`), and renamed onto the path when finished, so a reader never
//! sees half a file under the real name and two writers never write into one file. An existing
//! path is not overwritten unless [`RecordOptions::overwrite`] (`--force`) says so; without it a
//! file that appeared meanwhile (another writer finished first) is left alone and this recording
//! stays at its temporary name ([`RecordError::Collision`]).
//!
//! Chunks are small ([`CHUNK_SIZE`]), so a file cut off by `kill -9` or a full disk loses at most
//! the last ~0.1 s; [`crate::recording`] recovers the rest (the `.partial` file of a killed
//! process is such a file). On SIGINT/SIGTERM ([`crate::interrupt`]) the next write finishes the
//! file, renames it into place and returns [`RecordError::Interrupted`], which ends the loop that
//! records. A recorder dropped without [`Recorder::finish`] (an error ended the session) is
//! finished and renamed too, with a warning — or removed if it holds no message yet. The metadata record `ec.recording` says how it ended
//! (`ended`: `finished`, `interrupted by SIGINT`, or `dropped before finish()`).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use base64::Engine;
use nalgebra::{Isometry3, Vector6};
use serde_json::json;

use crate::interrupt;
use crate::messages::{CameraFrame, RobotState};

/// Target uncompressed chunk size: about 90 control ticks, or one camera frame.
pub const CHUNK_SIZE: u64 = 128 * 1024;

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
    #[error("recording {path} exists; refusing to overwrite it (--force or overwrite=True replaces it)")]
    Exists { path: PathBuf },
    #[error("recording {path} appeared while recording (another writer finished first); this recording is kept at {temp}")]
    Collision { path: PathBuf, temp: PathBuf },
    #[error("writing recording {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("finishing recording {path}: {message}; what was written is in {temp} (readers recover it)")]
    Finish { path: PathBuf, temp: PathBuf, message: String },
    #[error("interrupted by {}; the recording {path} was finished with what it holds ({messages} messages up to t = {time_s:.3} s)", interrupt::signal_name(*.signal))]
    Interrupted { path: PathBuf, signal: i32, messages: u64, time_s: f64 },
}

/// How [`Recorder::create_with`] treats an existing file.
#[derive(Debug, Clone, Copy, Default)]
pub struct RecordOptions {
    /// Replace a file at the path (default: refuse with [`RecordError::Exists`]).
    pub overwrite: bool,
}

/// The temporary file a recording of `path` is written to first: `<name>.<pid>-<n>.partial`.
fn temp_path_for(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "recording".into());
    path.with_file_name(format!("{name}.{}-{n}.partial", std::process::id()))
}

/// An MCAP writer's error with the OS error under it: the mcap crate's own message ("I/O error
/// from writing …") hides that the disk is full. A full disk is said so.
fn describe(e: &mcap::McapError) -> String {
    let mut source = std::error::Error::source(e);
    while let Some(cause) = source {
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            return match io.kind() {
                std::io::ErrorKind::StorageFull => format!("no space left on the disk ({io})"),
                _ => io.to_string(),
            };
        }
        source = cause.source();
    }
    e.to_string()
}

/// The `.partial` files of earlier recordings of `path` (`<name>.<pid>-<n>.partial`): those whose
/// process is gone (killed, or an early end that kept an older file) are removed, the others
/// mentioned; a warning names each with its size.
fn clean_stale_partials(path: &Path) {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else { return };
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let prefix = format!("{name}.");
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(pid) = file.strip_prefix(&prefix).and_then(|rest| rest.strip_suffix(".partial")).and_then(|rest| rest.split('-').next()?.parse::<i32>().ok())
        else {
            continue;
        };
        let megabytes = entry.metadata().map(|m| m.len() as f64 / 1e6).unwrap_or(0.0);
        // kill(pid, 0) probes without signalling; ESRCH: no such process.
        let gone =
            pid as u32 != std::process::id() && unsafe { libc::kill(pid, 0) } != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH);
        if gone && std::fs::remove_file(entry.path()).is_ok() {
            tracing::warn!("removed {} ({megabytes:.1} MB): an unfinished recording of {} whose process {pid} is gone", entry.path().display(), path.display());
        } else if pid as u32 != std::process::id() {
            tracing::warn!("{} ({megabytes:.1} MB) is an unfinished recording of {} by process {pid}, still running", entry.path().display(), path.display());
        }
    }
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

/// An open MCAP recording. Call [`Recorder::finish`]; see the module docs for what happens
/// otherwise.
pub struct Recorder {
    /// `None` once finished.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    temp: PathBuf,
    overwrite: bool,
    channels: BTreeMap<&'static str, Channel>,
    calibration_written: bool,
    messages: u64,
    last_time: f64,
    /// Where the interruption comes from (the process-wide flag; tests substitute their own).
    interrupted: fn() -> Option<i32>,
    _defer: interrupt::DeferGuard,
}

/// A Foxglove timestamp `{sec, nsec}` for `time` (s).
pub fn stamp(time: f64) -> serde_json::Value {
    let ns = time_ns(time);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn time_ns(time: f64) -> u64 {
    (time.max(0.0) * 1e9).round() as u64
}

impl Recorder {
    /// Starts a recording at `path`, refusing to overwrite an existing file.
    pub fn create(path: &Path, metadata: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        Self::create_with(path, metadata, RecordOptions::default())
    }

    pub fn create_with(path: &Path, metadata: &BTreeMap<String, String>, options: RecordOptions) -> Result<Self, RecordError> {
        let create_err = |source| RecordError::Create { path: path.into(), source };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(create_err)?;
        }
        if !options.overwrite && std::fs::symlink_metadata(path).is_ok() {
            return Err(RecordError::Exists { path: path.into() });
        }
        if path.is_dir() {
            return Err(create_err(std::io::Error::new(std::io::ErrorKind::IsADirectory, "it is a directory")));
        }
        clean_stale_partials(path);
        let temp = temp_path_for(path);
        let file = File::options().write(true).create_new(true).open(&temp).map_err(create_err)?;
        let (writer, channels) = match Self::start(path, file, metadata) {
            Ok(started) => started,
            Err(e) => {
                let _ = std::fs::remove_file(&temp);
                return Err(e);
            }
        };
        Ok(Self {
            writer: Some(writer),
            path: path.into(),
            temp,
            overwrite: options.overwrite,
            channels,
            calibration_written: false,
            messages: 0,
            last_time: 0.0,
            interrupted: interrupt::signal,
            _defer: interrupt::defer(),
        })
    }

    /// The header, the standard schemas and channels, and the session metadata.
    #[allow(clippy::type_complexity)]
    fn start(
        path: &Path,
        file: File,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(mcap::Writer<BufWriter<File>>, BTreeMap<&'static str, Channel>), RecordError> {
        let werr = |e: mcap::McapError| RecordError::Write { path: path.into(), message: describe(&e) };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(CHUNK_SIZE))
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
        writer.write_metadata(&mcap::records::Metadata { name: "ec.session".into(), metadata: metadata.clone() }).map_err(werr)?;
        Ok((writer, channels))
    }

    /// Where the file goes when finished.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where it is written until then (`<name>.<pid>-<n>.partial`).
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, RecordError> {
        if let Some(signal) = (self.interrupted)() {
            if self.writer.is_some() {
                self.finish_in_place(&format!("interrupted by {}", interrupt::signal_name(signal)), false)?;
            }
            return Err(RecordError::Interrupted { path: self.path.clone(), signal, messages: self.messages, time_s: self.last_time });
        }
        match self.writer.as_mut() {
            Some(w) => Ok(w),
            None => Err(RecordError::Write { path: self.path.clone(), message: "the recording is already finished".into() }),
        }
    }

    /// Writes the `ec.recording` metadata and the summary, then renames the file into place.
    /// A recording that ended early (`finished` false) never replaces a file already at the path,
    /// and leaves nothing where it holds no message.
    fn finish_in_place(&mut self, ended: &str, finished: bool) -> Result<(), RecordError> {
        let Some(mut writer) = self.writer.take() else { return Ok(()) };
        if !finished && self.messages == 0 {
            drop(writer);
            let _ = std::fs::remove_file(&self.temp);
            return Ok(());
        }
        let ferr = |message: String| RecordError::Finish { path: self.path.clone(), temp: self.temp.clone(), message };
        let meta = BTreeMap::from([("ended".to_string(), ended.to_string())]);
        writer
            .write_metadata(&mcap::records::Metadata { name: "ec.recording".into(), metadata: meta })
            .and_then(|_| writer.finish())
            .map_err(|e| ferr(describe(&e)))?;
        writer.into_inner().into_inner().map_err(|e| ferr(e.error().to_string()))?;
        if !finished && std::fs::symlink_metadata(&self.path).is_ok() {
            tracing::warn!("kept {}: this recording ended early ({ended}) and stays at {}", self.path.display(), self.temp.display());
            return Ok(());
        }
        if self.overwrite {
            return std::fs::rename(&self.temp, &self.path).map_err(|e| ferr(format!("renaming {} onto it: {e}", self.temp.display())));
        }
        // No-replace rename: a hard link fails if the path exists, atomically.
        match std::fs::hard_link(&self.temp, &self.path) {
            Ok(()) => {
                let _ = std::fs::remove_file(&self.temp);
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(RecordError::Collision { path: self.path.clone(), temp: self.temp.clone() }),
            // A file system without hard links: check, then rename.
            Err(_) if std::fs::symlink_metadata(&self.path).is_ok() => Err(RecordError::Collision { path: self.path.clone(), temp: self.temp.clone() }),
            Err(_) => std::fs::rename(&self.temp, &self.path).map_err(|e| ferr(format!("renaming {} onto it: {e}", self.temp.display()))),
        }
    }

    fn write(&mut self, topic: &'static str, time: f64, value: &serde_json::Value) -> Result<(), RecordError> {
        self.writer()?;
        let channel = self.channels.get_mut(topic).expect("topic registered in create()");
        channel.sequence += 1;
        let header = mcap::records::MessageHeader { channel_id: channel.id, sequence: channel.sequence, log_time: time_ns(time), publish_time: time_ns(time) };
        let data = serde_json::to_vec(value).expect("JSON values serialize");
        let path = &self.path;
        let writer = self.writer.as_mut().expect("checked by writer()");
        writer.write_to_known_channel(&header, &data).map_err(|e| RecordError::Write { path: path.clone(), message: describe(&e) })?;
        self.messages += 1;
        self.last_time = self.last_time.max(time);
        Ok(())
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

    /// The camera's `foxglove.CameraCalibration`, once per recording (later calls do nothing).
    pub fn calibration_once(&mut self, time: f64, frame_id: &str, k: &ec_control::Intrinsics) -> Result<(), RecordError> {
        if self.calibration_written {
            return Ok(());
        }
        self.calibration_written = true;
        let value = json!({
            "timestamp": stamp(time), "frame_id": frame_id, "width": k.width, "height": k.height,
            "distortion_model": "plumb_bob", "D": [0.0, 0.0, 0.0, 0.0, 0.0],
            "K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        });
        self.write(TOPIC_CALIBRATION, time, &value)
    }

    pub fn camera_frame(&mut self, frame: &CameraFrame, frame_id: &str) -> Result<(), RecordError> {
        let b64 = base64::engine::general_purpose::STANDARD;
        let (w, h) = (frame.width as usize, frame.height as usize);
        self.calibration_once(frame.time, frame_id, &frame.intrinsics())?;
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
        robot: &crate::frames::RobotFrames,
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
        self.transform(raw.time, crate::frames::BASE_FRAME, crate::frames::TCP_FRAME, &robot.tcp_pose(&state))?;
        if let Some(frame) = frame {
            self.transform(raw.time, crate::frames::BASE_FRAME, crate::frames::CAMERA_FRAME, &robot.camera_pose(&state))?;
            self.camera_frame(frame, crate::frames::CAMERA_FRAME)?;
        }
        Ok(())
    }

    /// Any JSON message on a project topic registered with [`Recorder::add_topic`].
    pub fn json(&mut self, topic: &'static str, time: f64, value: &serde_json::Value) -> Result<(), RecordError> {
        self.write(topic, time, value)
    }

    /// Writes a metadata record `name` (e.g. a dataset's description, known only at the end).
    pub fn metadata(&mut self, name: &str, values: &BTreeMap<String, String>) -> Result<(), RecordError> {
        let path = self.path.clone();
        let writer = self.writer()?;
        writer
            .write_metadata(&mcap::records::Metadata { name: name.into(), metadata: values.clone() })
            .map_err(|e| RecordError::Write { path, message: describe(&e) })
    }

    /// Registers a further JSON topic with its schema.
    pub fn add_topic(&mut self, topic: &'static str, schema_name: &str, schema: &str) -> Result<(), RecordError> {
        let path = self.path.clone();
        let werr = |e: mcap::McapError| RecordError::Write { path, message: describe(&e) };
        let writer = self.writer()?;
        let schema_id = writer.add_schema(schema_name, "jsonschema", schema.as_bytes()).map_err(werr.clone())?;
        let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(werr)?;
        self.channels.insert(topic, Channel { id, sequence: 0 });
        Ok(())
    }

    /// Writes the summary and index and renames the file into place; the file is complete only
    /// after this. Returns the path.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.finish_in_place("finished", true)?;
        Ok(std::mem::take(&mut self.path))
    }

    /// Finishes a recording that ended early (`ended` says how): it is renamed into place only
    /// where no file is there yet, else it stays at its temporary name. Returns where it is.
    pub fn finish_early(mut self, ended: &str) -> Result<PathBuf, RecordError> {
        self.finish_in_place(ended, false)?;
        let kept = std::mem::take(&mut self.temp);
        Ok(if kept.exists() { kept } else { std::mem::take(&mut self.path) })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.writer.is_none() {
            return;
        }
        if self.messages == 0 {
            // Nothing recorded (the session failed before its first tick): leave nothing behind.
            let _ = self.finish_in_place("", false);
            return;
        }
        let ended = match (self.interrupted)() {
            Some(signal) => format!("interrupted by {}", interrupt::signal_name(signal)),
            None => "dropped before finish()".to_string(),
        };
        match self.finish_in_place(&ended, false) {
            Ok(()) => tracing::warn!(
                "recording {} ended early ({ended}); finished it with {} messages up to t = {:.3} s",
                self.path.display(),
                self.messages,
                self.last_time
            ),
            Err(e) => tracing::warn!("{e}"),
        }
    }
}

#[cfg(test)]
mod tests;
