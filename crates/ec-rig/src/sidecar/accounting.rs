//! What a session keeps about its own exchanges: where the wall time went, and (when asked) every
//! command, for a replay of the same work.

use crate::messages::ARM_DOF;

/// Where a session's wall time went, from the runtime's side of the exchanges (`ec bench trials`
/// splits stepping from IPC with MuJoCo's rate measured alone). Reset by [`SimSession::load`].
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct ExchangeTimes {
    /// Starting the process (0 for a scene rebuilt in place) and building the scene in place.
    pub start_s: f64,
    pub load_s: f64,
    /// Steps answered without a camera frame (plain and with truth), and their round trips.
    pub steps: u64,
    pub step_s: f64,
    /// Steps that rendered (with or without a detection), their round trips, and how many of
    /// them ran the detector.
    pub renders: u64,
    pub render_s: f64,
    pub detects: u64,
    /// The detector's own time inside those round trips (the sidecar's measurement).
    pub inference_s: f64,
    /// Of the steps without a frame: those that also fetched the truth, and their round trips.
    #[serde(default)]
    pub truths: u64,
    #[serde(default)]
    pub truth_s: f64,
}

/// A command as the sidecar received it, for a replay of the same work in one process
/// (`ec bench trials` times MuJoCo, rendering and the detector alone that way).
#[derive(Debug, Clone, Copy, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoggedCommand {
    Step { tau: [f64; ARM_DOF], gripper_width: f64, gripper_force: f64, flags: u32 },
    MoveBase { dx: f64, dy: f64, dyaw: f64, duration: f64 },
}
