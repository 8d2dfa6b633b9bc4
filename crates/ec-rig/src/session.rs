//! A closed-loop session: start the sidecar, reach a Cartesian target (or hold still) for a
//! duration of simulated time, optionally recording everything to MCAP.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::hash::Hasher;
use std::path::PathBuf;

use anyhow::Context;
use ec_control::{ImpedanceGains, Interrupt, Plant, ReachController, ReachStatus, RunError, RunLimits};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::recorder::{RecordOptions, Recorder};
use crate::rig::{BaseMove, RenderSchedule, SimRig};
use crate::sidecar::{SessionConfig, SimSession};

use crate::frames::RobotFrames;

/// A Cartesian goal for the TCP: a position and a yaw about the base z axis, gripper pointing down.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Target {
    pub position: [f64; 3],
    /// Yaw of the gripper about the base z axis (rad); 0 = fingers open along base y.
    pub yaw: f64,
}

impl Target {
    pub fn pose(&self) -> Isometry3<f64> {
        let [x, y, z] = self.position;
        // Pointing down: TCP z along −z of the base; yaw turns about the base z axis.
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw);
        Isometry3::from_parts(Translation3::new(x, y, z), yaw * down)
    }

    /// Rejects targets the Panda cannot reach from above (outside its ~0.855 m sphere around the
    /// shoulder, under the table, or inside its own base).
    pub fn validate(&self) -> Result<(), String> {
        let p = Vector3::from(self.position);
        if !p.iter().all(|v| v.is_finite()) || !self.yaw.is_finite() {
            return Err(format!("target {:?} is not finite", self.position));
        }
        let shoulder = Vector3::new(0.0, 0.0, 0.333);
        // The TCP sits 0.107 + 0.1034 m beyond the wrist; the wrist reaches ~0.855 m.
        let wrist = p + Vector3::new(0.0, 0.0, 0.2104);
        if (wrist - shoulder).norm() > 0.85 {
            return Err(format!(
                "target {:?} is out of reach (wrist would be {:.3} m from the shoulder, max 0.85 m)",
                self.position,
                (wrist - shoulder).norm()
            ));
        }
        if p.z < 0.01 {
            return Err(format!("target z = {:.3} m is at or below the table top (z = 0)", p.z));
        }
        if p.x.hypot(p.y) < 0.2 {
            return Err(format!("target {:?} is within 0.2 m of the base axis", self.position));
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub session: SessionConfig,
    /// `None` holds the start pose.
    pub target: Option<Target>,
    pub duration: f64,
    pub record: Option<PathBuf>,
    /// Replace `record` if it exists — only with a finished recording: one that ends early keeps
    /// the old file.
    pub overwrite: bool,
    /// Render the wrist camera every this many ticks when recording (0 = never).
    pub render_every: u64,
    pub gains: ImpedanceGains,
    /// Move the mechanism's base during the session (a person nudging it).
    pub move_base: Option<BaseMove>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            session: SessionConfig::default(),
            target: None,
            duration: 2.0,
            record: None,
            overwrite: false,
            render_every: 33,
            gains: ImpedanceGains::default(),
            move_base: None,
        }
    }
}

/// What a session did, as `ec run --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub scene: String,
    pub seed: u64,
    pub steps: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub start_position: [f64; 3],
    pub goal_position: [f64; 3],
    pub final_position: [f64; 3],
    pub final_position_error_m: f64,
    pub final_orientation_error_rad: f64,
    /// First time after which the TCP stayed within 2 mm / 0.02 rad of the goal (s), if it did.
    pub settle_time_s: Option<f64>,
    /// Largest distance of the TCP from the goal after settling, or from the start when holding.
    pub max_deviation_after_settle_m: f64,
    pub max_external_force_n: f64,
    pub torque_clamped_ticks: u64,
    pub camera_frames: u64,
    /// FNV-1a over every state the sidecar sent: equal digests = identical state sequences.
    pub state_digest: String,
    pub recording: Option<PathBuf>,
}

/// Runs one session end to end. The sidecar is always stopped, also on error.
pub fn run(options: &RunOptions) -> anyhow::Result<RunSummary> {
    let robot = RobotFrames::load(&options.session.urdf)?;
    if let Some(target) = &options.target {
        target.validate().map_err(anyhow::Error::msg)?;
    }
    anyhow::ensure!(options.duration.is_finite() && options.duration > 0.0, "--duration must be a positive number of seconds, got {}", options.duration);

    let wall = std::time::Instant::now();
    let sim = SimSession::start(&options.session)?;
    let mut recorder = match &options.record {
        Some(path) => {
            let mut meta = BTreeMap::new();
            meta.insert("scene".into(), options.session.scene.clone());
            meta.insert("seed".into(), options.session.seed.to_string());
            meta.insert("urdf".into(), options.session.urdf.display().to_string());
            meta.insert("target".into(), serde_json::to_string(&options.target)?);
            meta.insert("duration_s".into(), options.duration.to_string());
            Some(Recorder::create_with(path, &meta, RecordOptions { overwrite: options.overwrite })?)
        }
        None => None,
    };

    let state0 = *sim.state();
    let start = robot.tcp_pose(&state0);
    let goal = options.target.map(|t| t.pose()).unwrap_or(start);
    let mut reach = ReachController::new(&robot.model, robot.tcp, options.gains, &state0, goal, sim.dt());

    let ticks = (options.duration / sim.dt()).round() as u64;
    let mut digest = Fnv::default();
    digest.write_state(sim.raw_state());
    let mut settle_time = None;
    let mut max_deviation: f64 = 0.0;
    let mut max_force: f64 = 0.0;
    let mut clamped = 0;
    let mut frames = 0;
    let mut record_error = None;
    let render_every = if recorder.is_some() { options.render_every } else { 0 };
    let schedule = if render_every > 0 { RenderSchedule::Every(render_every) } else { RenderSchedule::Never };
    let mut rig = SimRig::new(sim).with_schedule(schedule).with_base_move(options.move_base);
    // The reach reports each tick's status (errors, safety flags) for the observer.
    let status = Cell::new(None::<ReachStatus>);
    let mut controller = reach.controller(&robot.model, |s| status.set(Some(*s)));
    let outcome = ec_control::run(&mut rig, &mut controller, RunLimits { max_ticks: ticks }, |rig, command| {
        let status = status.get().expect("the reach reports every tick");
        // Ctrl-C ends a session without a recording too (a recording's writer checks it itself).
        if recorder.is_none() {
            crate::interrupt::check().map_err(|e| Interrupt(e.to_string()))?;
        }
        let time = rig.command_time();
        if status.safety.torque_clamped {
            clamped += 1;
        }
        digest.write_state(rig.raw_state());
        let external = robot.external_wrench(rig.state());
        max_force = max_force.max(external.fixed_rows::<3>(0).norm());
        if let Some(rec) = recorder.as_mut() {
            rec.tick(&robot, time, command, &status.safety, rig.raw_state(), rig.step_frame()).map_err(|e| {
                let message = e.to_string();
                record_error = Some(e);
                Interrupt(message)
            })?;
            frames += u64::from(rig.step_frame().is_some());
        }
        match (status.settled, settle_time) {
            (true, None) => settle_time = Some(time - state0.time),
            (false, Some(_)) => {
                settle_time = None;
                max_deviation = 0.0;
            }
            _ => {}
        }
        if settle_time.is_some() || options.target.is_none() {
            max_deviation = max_deviation.max(status.position_error);
        }
        Ok(())
    });
    match outcome {
        Ok(_) => {}
        Err(RunError::Plant(e)) => return Err(e.into()),
        Err(RunError::Interrupted(i)) => {
            return Err(match (record_error, crate::interrupt::check()) {
                (Some(e), _) => e.into(),
                (None, Err(signal)) => signal.into(),
                (None, Ok(())) => anyhow::anyhow!(i.0),
            })
        }
        Err(e) => return Err(e.into()),
    }
    let sim = rig.into_sim();
    let final_state = *sim.state();
    let final_pose = robot.tcp_pose(&final_state);
    let sim_time = final_state.time - state0.time;
    sim.shutdown()?;
    let recording = match recorder {
        Some(rec) => Some(rec.finish().context("finishing the recording")?),
        None => None,
    };
    Ok(RunSummary {
        scene: options.session.scene.clone(),
        seed: options.session.seed,
        steps: ticks,
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        start_position: start.translation.vector.into(),
        goal_position: goal.translation.vector.into(),
        final_position: final_pose.translation.vector.into(),
        final_position_error_m: (goal.translation.vector - final_pose.translation.vector).norm(),
        final_orientation_error_rad: goal.rotation.angle_to(&final_pose.rotation),
        settle_time_s: settle_time,
        max_deviation_after_settle_m: max_deviation,
        max_external_force_n: max_force,
        torque_clamped_ticks: clamped,
        camera_frames: frames,
        state_digest: format!("{:016x}", digest.0),
        recording,
    })
}

/// 64-bit FNV-1a, enough to tell state sequences apart.
pub struct Fnv(pub u64);

impl Default for Fnv {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Hasher for Fnv {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x100_0000_01b3);
        }
    }
}

impl Fnv {
    pub fn write_state(&mut self, s: &crate::messages::RobotState) {
        self.write_u64(s.step);
        for v in [s.time, s.gripper_width].iter().chain(&s.q).chain(&s.dq).chain(&s.tau_measured).chain(&s.wrench_sensor) {
            self.write_u64(v.to_bits());
        }
    }
}
