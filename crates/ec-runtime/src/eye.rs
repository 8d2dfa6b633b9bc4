//! The wrist camera and the sidecar's detector as an [`Eye`] on the IPC plant: a requested look
//! renders (and detects) on the next step, and the camera pose comes from forward kinematics at
//! that step's state, as on a real robot.

use ec_control::{ArmCommand, ArmState, Detection, Eye, Look, Plant};

use ec_rig::frames::RobotFrames;
use ec_rig::ipc::FrameSample;
use ec_rig::messages::{detections_status, CameraFrame, Detections};
use ec_rig::sidecar::{SimError, SimSession};

/// A [`SimSession`] with eyes: the plant every vision behaviour drives (through
/// [`ec_control::ArmEndEffector`]).
pub struct SeeingSim<'r> {
    sim: SimSession,
    robot: &'r RobotFrames,
    /// `Some(detect)` when the next step is to render (and detect).
    request: Option<bool>,
    look: Option<Look>,
    frame: Option<FrameSample>,
    detections: Option<Detections>,
    /// Looks taken (frames rendered on request) and how many were detect requests.
    pub looks: u64,
    pub detect_requests: u64,
    /// Detect requests the sidecar could not answer (no model, detector failure).
    pub detector_failures: u64,
    /// Sum of the sidecar's inference times (µs), for benchmarks.
    pub inference_us: u64,
}

impl<'r> SeeingSim<'r> {
    pub fn new(sim: SimSession, robot: &'r RobotFrames) -> Self {
        Self { sim, robot, request: None, look: None, frame: None, detections: None, looks: 0, detect_requests: 0, detector_failures: 0, inference_us: 0 }
    }

    pub fn sim(&self) -> &SimSession {
        &self.sim
    }

    pub fn sim_mut(&mut self) -> &mut SimSession {
        &mut self.sim
    }

    pub fn into_sim(self) -> SimSession {
        self.sim
    }

    /// The frame of the latest look (kept for recordings and datasets).
    pub fn last_frame(&self) -> Option<&CameraFrame> {
        self.frame.as_deref()
    }

    /// The detections of the latest detect request.
    pub fn last_detections(&self) -> Option<&Detections> {
        self.detections.as_ref()
    }

    fn make_look(&mut self, frame: &CameraFrame, detections: Option<&Detections>) -> Look {
        let state = self.sim.state();
        let intrinsics = frame.intrinsics();
        let n = intrinsics.width * intrinsics.height;
        let mut found = Vec::new();
        if let Some(d) = detections {
            if d.status == detections_status::OK {
                for i in 0..(d.count as usize).min(d.boxes.len()) {
                    let b = d.boxes[i];
                    found.push(Detection {
                        bbox: [b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64],
                        score: d.scores[i] as f64,
                        cos2: d.yaw_cos2[i] as f64,
                        sin2: d.yaw_sin2[i] as f64,
                    });
                }
            } else {
                self.detector_failures += 1;
            }
            self.inference_us += d.inference_us;
        }
        Look { time: frame.time, camera_pose: self.robot.camera_pose(state), intrinsics, depth: frame.depth[..n].to_vec(), detections: found }
    }
}

impl Eye for SeeingSim<'_> {
    fn request_look(&mut self, detect: bool) {
        self.request = Some(detect);
    }

    fn take_look(&mut self) -> Option<Look> {
        self.look.take()
    }
}

impl Plant for SeeingSim<'_> {
    type State = ArmState;
    type Command = ArmCommand;
    type Error = SimError;

    fn state(&self) -> &ArmState {
        self.sim.state()
    }

    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, SimError> {
        match self.request.take() {
            None => {
                self.sim.step(command)?;
            }
            Some(detect) => {
                let (frame, detections) = if detect { self.sim.step_detect(command)? } else { (self.sim.step_rendered(command)?, None) };
                self.looks += 1;
                self.detect_requests += detect as u64;
                if let Some(frame) = frame {
                    self.look = Some(self.make_look(&frame, detections.as_ref()));
                    self.frame = Some(frame);
                }
                self.detections = detections;
            }
        }
        Ok(self.sim.state())
    }

    fn dt(&self) -> f64 {
        self.sim.dt()
    }
}
