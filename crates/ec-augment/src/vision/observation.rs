//! The observation pose every grasp trial starts from. From above (a lock): the TCP 0.5 m above
//! the table in front of the robot, pointing down, fingers across the robot's x axis (the camera
//! sees about 0.55 × 0.4 m of table). Level (a drawer): the demonstrated grasp backed off along
//! its approach, at its height, as far as the arm can hold a level hand there
//! ([`BASE_CLEARANCE`]): 0.2 m on drawer 1, where the camera faces the handle from 0.26 m and
//! the front from 0.31 m (it sees about 0.32 × 0.24 m of it); turned about the approach to the
//! funnel's roll centre, the view the detector saw most.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use ec_control::{FrameId, JointVector, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::approach::{cleared_backoff, ApproachFrame};
use super::error::VisionError;

/// The observation pose's TCP position (base frame, m).
pub const OBSERVATION_TCP: [f64; 3] = [0.5, 0.0, 0.5];
/// The arm's ready configuration, where the IK starts (the branch every trial uses).
const READY: [f64; 7] = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];
/// The finger opening the IK plans with (m).
const OPENING: f64 = 0.04;

/// The observation pose of the TCP.
pub fn observation_pose() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(OBSERVATION_TCP[0], OBSERVATION_TCP[1], OBSERVATION_TCP[2]), UnitQuaternion::from_euler_angles(PI, 0.0, 0.0))
}

/// How far a level observation pose backs off from the demonstrated grasp along the approach
/// (m), at most; it stays [`BASE_CLEARANCE`] from the robot's base axis.
pub const LEVEL_BACKOFF: f64 = 0.25;
/// The TCP of a level observation pose stays this far (m, horizontally) from the robot's base
/// axis: a level hand at a drawer handle's height backed closer folds the Panda's elbow (joint 4)
/// onto its limit. Measured on drawer 1's demonstrated grasp (0.64 m out, 0.26 m up): the IK's
/// smallest joint-limit margin is 0.28–0.31 rad at 0.10–0.15 m of backoff, 0.18 at 0.20, 0.06 at
/// 0.25; along a funnel reaching 0.31–0.33 m from the axis joint 4 hit its limit.
pub const BASE_CLEARANCE: f64 = 0.44;
/// An observation pose needs no precision (the camera only looks): the IK's clamped steps stall
/// just above its convergence test's 0.1 mm on a level hand.
const OBSERVATION_TOLERANCE: (f64, f64) = (1e-3, 1e-2);

/// The observation pose for grasps like `demonstrated` (base frame): [`observation_pose`] for a
/// top-down approach, else the grasp backed off along its approach and turned about it by `roll`
/// (the funnel's [`super::FunnelParams::roll_centre`]: the view the detector saw most; see the
/// module docs).
pub fn observation_pose_for(demonstrated: &Isometry3<f64>, roll: f64) -> Isometry3<f64> {
    if ApproachFrame::of_grasp(demonstrated).is_top_down() {
        return observation_pose();
    }
    let back = cleared_backoff(demonstrated, LEVEL_BACKOFF, BASE_CLEARANCE);
    demonstrated * Translation3::new(0.0, 0.0, -back) * UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), roll)
}

/// The observation pose's joints: IK for [`observation_pose`] of frame `tcp` from [`READY`].
pub fn observation_q(model: &RobotModel, tcp: FrameId) -> Result<JointVector, VisionError> {
    observation_q_at(model, tcp, &observation_pose())
}

fn close_enough(s: &ec_control::IkSolution) -> bool {
    s.converged() || (s.position_error < OBSERVATION_TOLERANCE.0 && s.orientation_error < OBSERVATION_TOLERANCE.1)
}

/// Seeded restarts of a level observation pose's IK (a level hand low in front of the robot has
/// few configurations, and the one nearest [`READY`] may sit on a limit).
const LEVEL_RESTARTS: usize = 16;

/// A level observation pose whose IK keeps this margin (rad) from every joint limit is taken as
/// it is; else the best of its quarter turns.
const LEVEL_MARGIN: f64 = 0.1;

/// The joints of an observation `pose` (IK of frame `tcp` from [`READY`]). A level pose that the
/// arm holds only near a joint limit is tried turned about its approach by quarter turns (a view,
/// not a grasp: the grasp that follows turns the hand to its yaw), and the solution farthest from
/// the limits kept.
pub fn observation_q_at(model: &RobotModel, tcp: FrameId, pose: &Isometry3<f64>) -> Result<JointVector, VisionError> {
    let ready = model.joint_vector(&READY).map_err(|_| VisionError::Unreachable { what: "the ready pose (the model has other joints)" })?;
    let solution = if ApproachFrame::of_grasp(pose).is_top_down() {
        model.inverse_kinematics(&ready, tcp, pose, OPENING)
    } else {
        let solve = |k: i32| {
            let turned = pose * UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), f64::from(k) * FRAC_PI_2);
            model.inverse_kinematics_multistart(&ready, tcp, &turned, OPENING, LEVEL_RESTARTS, 0)
        };
        let rank = |s: &ec_control::IkSolution| if close_enough(s) { s.limit_margin } else { f64::NEG_INFINITY };
        let first = solve(0);
        if rank(&first) >= LEVEL_MARGIN {
            first
        } else {
            [first, solve(1), solve(-1), solve(2)].into_iter().max_by(|a, b| rank(a).total_cmp(&rank(b))).expect("four candidates")
        }
    };
    if !close_enough(&solution) {
        return Err(VisionError::Unreachable { what: "the observation pose" });
    }
    Ok(solution.q)
}
