//! The one plant every workflow drives: a [`SimSession`] with a render schedule, the simulator's
//! truth when a workflow may see it (the demonstrator, never a policy), the wrist camera and the
//! sidecar's detector as an [`Eye`], and a scheduled nudge of the mechanism's base. A requested
//! look renders (and detects) on the next step; its camera pose comes from forward kinematics at
//! that step's state, as on a real robot.

use ec_augment::demonstrator::{Camera, MechanismTruth, Oracle};
use ec_control::{ArmCommand, ArmState, Detection, Eye, Look, Plant};
use serde::Serialize;

use crate::frames::RobotFrames;
use crate::images::ViewImage;
use crate::ipc::FrameSample;
use crate::messages::{detections_status, CameraFrame, Detections, PrivilegedState, RobotState};
use crate::sidecar::{SimError, SimSession};

/// When the wrist camera renders without a look being asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RenderSchedule {
    Never,
    /// Every n-th step of the rig, the first step included (n > 0).
    Every(u64),
    /// `frames` frames spread evenly over the next `ticks` steps ([`Camera::capture_evenly`]).
    Evenly {
        done: u64,
        ticks: u64,
        every: u64,
        frames: u32,
    },
}

impl RenderSchedule {
    /// Whether the step about to be taken renders; `tick` counts the rig's steps so far.
    fn renders(&mut self, tick: u64) -> bool {
        match self {
            Self::Never => false,
            Self::Every(n) => *n > 0 && tick.is_multiple_of(*n),
            Self::Evenly { done, ticks, every, frames } if *done < *ticks => {
                let render = done.is_multiple_of(*every) && *done / *every < u64::from(*frames);
                *done += 1;
                render
            }
            Self::Evenly { .. } => false,
        }
    }
}

/// `ec run --move-base DX,DY,DYAW,DURATION[,AT]`: the mechanism's base moved during a session (a
/// person nudging it).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BaseMove {
    pub dx: f64,
    pub dy: f64,
    pub dyaw: f64,
    pub duration: f64,
    /// When the motion starts (s after the rig was made).
    pub at: f64,
}

/// How many looks the rig took, for trial results and benchmarks.
#[derive(Debug, Clone, Copy, Default)]
pub struct LookCounts {
    /// Frames rendered on request.
    pub looks: u64,
    /// Of those, how many were detect requests.
    pub detect_requests: u64,
    /// Detect requests the sidecar could not answer (no model, detector failure).
    pub detector_failures: u64,
    /// Sum of the sidecar's inference times (µs).
    pub inference_us: u64,
}

/// The sidecar as a plant. Build it with [`SimRig::new`] and the `with_…` options.
pub struct SimRig<'r> {
    sim: SimSession,
    /// Needed for looks (the camera pose at the rendered state).
    robot: Option<&'r RobotFrames>,
    schedule: RenderSchedule,
    /// `Some` when the rig serves the simulator's truth: fetched with every step, or (on demand)
    /// only by [`Oracle::refresh_truth`].
    truth: Option<PrivilegedState>,
    truth_on_demand: bool,
    /// A failed [`Oracle::refresh_truth`], returned by the next step.
    truth_error: Option<SimError>,
    base_move: Option<BaseMove>,
    t0: f64,
    /// Steps so far.
    ticks: u64,
    /// Time of the state the latest command was computed from.
    command_time: f64,
    /// The frame the latest step rendered by the schedule (a look's is [`Self::look_frame`]).
    step_frame: Option<FrameSample>,
    /// `Some(detect)` when the next step is to render for a look (and detect).
    request: Option<bool>,
    look: Option<Look>,
    /// The frame of the latest look, kept until the next one.
    look_frame: Option<FrameSample>,
    detections: Option<Detections>,
    /// Every this many steps (0: never) the rig also fetches the third-person view.
    view_every: u64,
    /// The view the latest step fetched, if it did: a copy of its colour, so that the frames
    /// channel's few borrowed samples stay free for the robot's own looks.
    view_frame: Option<ViewImage>,
    pub counts: LookCounts,
}

impl<'r> SimRig<'r> {
    /// A rig that only steps: no rendering, no truth, no eyes.
    pub fn new(sim: SimSession) -> Self {
        let t0 = sim.state().time;
        Self {
            sim,
            robot: None,
            schedule: RenderSchedule::Never,
            truth: None,
            truth_on_demand: false,
            truth_error: None,
            base_move: None,
            t0,
            ticks: 0,
            command_time: t0,
            step_frame: None,
            request: None,
            look: None,
            look_frame: None,
            detections: None,
            view_every: 0,
            view_frame: None,
            counts: LookCounts::default(),
        }
    }

    pub fn with_schedule(mut self, schedule: RenderSchedule) -> Self {
        self.schedule = schedule;
        self
    }

    /// A new render schedule from the next step on (`Every(n)` counts from the rig's first step).
    pub fn set_schedule(&mut self, schedule: RenderSchedule) {
        self.schedule = schedule;
    }

    /// From the next step on, every `every`-th step (0: none) also fetches the third-person view
    /// ([`SimSession::fetch_view`]: a render, no step), for recordings' clips.
    pub fn set_view_every(&mut self, every: u64) {
        self.view_every = every;
    }

    /// Every step also fetches the simulator's truth ([`SimSession::step_privileged`]); for the
    /// demonstrator only. Looks are not served in this mode.
    pub fn with_truth(mut self) -> Self {
        self.truth = Some(PrivilegedState { open_fraction: 1.0, ..PrivilegedState::default() });
        self
    }

    /// The truth only when the demonstrator asks ([`Oracle::refresh_truth`], no step taken): the
    /// same trajectory as [`Self::with_truth`] for a workflow that records no truth, without a
    /// trip through Python on every step (the trials' privileged grasp).
    pub fn with_truth_on_demand(mut self) -> Self {
        self.truth_on_demand = true;
        self.with_truth()
    }

    /// Looks ([`Eye`]) with camera poses from `robot`'s kinematics.
    pub fn with_eyes(mut self, robot: &'r RobotFrames) -> Self {
        self.robot = Some(robot);
        self
    }

    pub fn with_base_move(mut self, base_move: Option<BaseMove>) -> Self {
        self.base_move = base_move;
        self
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

    /// The sidecar's raw state after the latest step.
    pub fn raw_state(&self) -> &RobotState {
        self.sim.raw_state()
    }

    /// Time of the state the latest command was computed from (a recording's tick time).
    pub fn command_time(&self) -> f64 {
        self.command_time
    }

    /// The frame the latest step rendered by the schedule, if it did.
    pub fn step_frame(&self) -> Option<&CameraFrame> {
        self.step_frame.as_deref()
    }

    /// The third-person view the latest step fetched ([`Self::set_view_every`]), if it did.
    pub fn view_frame(&self) -> Option<&ViewImage> {
        self.view_frame.as_ref()
    }

    /// The frame of the latest look (kept for recordings and datasets).
    pub fn last_frame(&self) -> Option<&CameraFrame> {
        self.look_frame.as_deref()
    }

    /// The detections of the latest detect request.
    pub fn last_detections(&self) -> Option<&Detections> {
        self.detections.as_ref()
    }

    /// The truth after the latest step, as the sidecar sent it ([`Self::with_truth`]).
    pub fn privileged(&self) -> Option<&PrivilegedState> {
        self.truth.as_ref()
    }

    fn make_look(&mut self, frame: &CameraFrame, detections: Option<&Detections>) -> Look {
        let state = self.sim.state();
        let intrinsics = frame.intrinsics();
        let n = intrinsics.width * intrinsics.height;
        let mut found = Vec::new();
        if let Some(d) = detections {
            if d.status == detections_status::OK {
                found = d.detections();
            } else {
                self.counts.detector_failures += 1;
            }
            self.counts.inference_us += d.inference_us;
        }
        let robot = self.robot.expect("a look needs SimRig::with_eyes");
        Look { time: frame.time, camera_pose: robot.camera_pose(state), intrinsics, depth: frame.depth[..n].to_vec(), detections: found }
    }

    fn take_look_step(&mut self, command: &ArmCommand, detect: bool) -> Result<(), SimError> {
        let (frame, detections) = if detect { self.sim.step_detect(command)? } else { (self.sim.step_rendered(command)?, None) };
        self.counts.looks += 1;
        self.counts.detect_requests += u64::from(detect);
        if let Some(frame) = frame {
            self.look = Some(self.make_look(&frame, detections.as_ref()));
            self.look_frame = Some(frame);
        }
        self.detections = detections;
        Ok(())
    }
}

impl Detections {
    /// The valid boxes as the control side's [`Detection`]s.
    pub fn detections(&self) -> Vec<Detection> {
        (0..(self.count as usize).min(self.boxes.len()))
            .map(|i| {
                let b = self.boxes[i];
                Detection {
                    bbox: [b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64],
                    score: self.scores[i] as f64,
                    cos2: self.yaw_cos2[i] as f64,
                    sin2: self.yaw_sin2[i] as f64,
                }
            })
            .collect()
    }
}

impl Plant for SimRig<'_> {
    type State = ArmState;
    type Command = ArmCommand;
    type Error = SimError;

    fn state(&self) -> &ArmState {
        self.sim.state()
    }

    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, SimError> {
        let time = self.sim.state().time;
        self.command_time = time;
        if let Some(m) = self.base_move.filter(|m| time - self.t0 >= m.at) {
            self.sim.move_base(m.dx, m.dy, m.dyaw, m.duration)?;
            self.base_move = None;
        }
        self.step_frame = None;
        // The view of the state this step starts from, fetched while only a look's frame is
        // borrowed (the frames channel lends two samples at a time).
        self.view_frame = None;
        if self.view_every > 0 && self.ticks.is_multiple_of(self.view_every) {
            self.view_frame = self.sim.fetch_view()?.map(|f| ViewImage::of(&f));
        }
        if let Some(e) = self.truth_error.take() {
            return Err(e);
        }
        let scheduled = self.schedule.renders(self.ticks);
        match self.request.take() {
            Some(detect) => self.take_look_step(command, detect)?,
            None if self.truth.is_some() && !self.truth_on_demand => {
                let (truth, frame) = self.sim.step_privileged(command, scheduled)?;
                self.truth = Some(truth);
                self.step_frame = frame;
            }
            None if scheduled => self.step_frame = self.sim.step_rendered(command)?,
            None => {
                self.sim.step(command)?;
            }
        }
        self.ticks += 1;
        Ok(self.sim.state())
    }

    fn dt(&self) -> f64 {
        self.sim.dt()
    }
}

impl Eye for SimRig<'_> {
    fn request_look(&mut self, detect: bool) {
        self.request = Some(detect);
    }

    fn take_look(&mut self) -> Option<Look> {
        self.look.take()
    }
}

impl Oracle for SimRig<'_> {
    fn truth(&self) -> MechanismTruth {
        self.truth.as_ref().map(MechanismTruth::from).unwrap_or_default()
    }

    fn refresh_truth(&mut self) {
        if self.truth_on_demand {
            match self.sim.fetch_truth() {
                Ok(truth) => self.truth = Some(truth),
                Err(e) => self.truth_error = Some(e),
            }
        }
    }
}

impl Camera for SimRig<'_> {
    fn capture_evenly(&mut self, ticks: u64, frames: u32) {
        self.schedule =
            if frames > 0 { RenderSchedule::Evenly { done: 0, ticks, every: (ticks / u64::from(frames)).max(1), frames } } else { RenderSchedule::Never };
    }
}
