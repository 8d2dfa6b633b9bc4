//! The demonstrator's grasp: planned by inverse kinematics from the truth, a joint-space move to
//! the approach start, a near-straight approach with the camera on, close.

use ec_control::{plan_grasp, run, CloseGripper, FollowSetpoint, GraspPlan, GraspRequest, Hold, JointMove, MinJerkPose, Plant, RunError, RunLimits};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::Rng;

use super::rig::{drive, hold, DemoResult, DemonstratorError, Hand, Marker, MechanismKind, MechanismTruth, Observer, OnHand, Rig};

/// The grasp's gripper force (N) and the force while the fingers close (Franka's grasp()).
pub const GRASP_FORCE: f64 = 40.0;

/// How the demonstrator grasps.
#[derive(Debug, Clone, Copy)]
pub struct GraspSettings {
    /// Distance of the start pose from the grasp pose along the approach (m); a drawer's
    /// horizontal approach uses at most 0.15 m (farther back, the wrist would sit next to the
    /// robot's own base).
    pub approach_distance: f64,
    /// Camera frames over the approach.
    pub approach_frames: u32,
    /// Where the arm cannot hold a drawer's bar square, hold it turned about the finger axis (see
    /// [`BAR_TURNS`]): the grasp frame is then turned against the mechanism's by up to 0.6 rad.
    /// (On trials the adaptive controller takes up the difference: drawer trials with scene seed
    /// 7, n = 8, opened 8/8 with it, 2/8 held square at joint 5's limit.)
    pub bar_turns: bool,
}

/// A grasp the demonstrator holds.
#[derive(Debug, Clone)]
pub struct Grasped {
    /// The TCP pose it grasped at (the true grasp, its symmetric twin, or a variant of either).
    pub grasp: Isometry3<f64>,
    pub plan: GraspPlan,
    /// Truth when the grasp closed.
    pub truth: MechanismTruth,
}

/// A drawer's handle axis and pull direction: the cabinet's −x (base frame).
pub(crate) fn pull_axis(truth: &MechanismTruth) -> Unit<Vector3<f64>> {
    Unit::new_normalize(-(truth.base_pose.rotation * Vector3::x()))
}

/// How far past its release the demonstrator turns a drawer's handle, for planning (rad); the
/// strategy stops 0.12 rad past it.
pub(crate) const PLANNED_TURN_MARGIN: f64 = 0.2;
/// How much of a drawer's travel the demonstrator pulls.
pub(crate) const PULL_FRACTION: f64 = 0.95;

/// Turns about the finger axis the demonstrator may hold a drawer's bar by (rad), when the arm
/// cannot hold it square, and what each costs in the plan's score (rad of joint-limit margin per
/// rad of turn).
pub const BAR_TURNS: [f64; 6] = [0.2, -0.2, 0.4, -0.4, 0.6, -0.6];
const BAR_TURN_PENALTY: f64 = 0.1;
/// How much deeper in the fingers (m, along the approach) a turned bar is held. Held square, the
/// bar's 18–22 mm section sits across the pads with its edges parallel to the fingertip's; turned
/// by up to 0.6 rad across the 20 mm-wide finger it spans up to 20 mm either side of the TCP
/// along the approach, and the fingertip ends 9 mm beyond the TCP: crossing the fingertip's edge
/// obliquely, the pad-on-bar contact flickers (single-tick 5–7 N impulses every 10–20 ms while
/// the handle moves, p95 5.2–5.6 N on drawer seed 1). 15 mm deeper keeps the section on the pads
/// (the fingertips stay > 10 mm from the drawer front, 40 mm behind the bar's centre).
const BAR_TURN_DEPTH: f64 = 0.015;

/// The grasp to plan for the mechanism: for a drawer, with the handle's turn and the pull after
/// it, and — with `turns`, where the arm cannot hold the handle square with [`GraspRequest::min_margin`]
/// to spare (a level hand low in front of the robot needs joint 5 beyond its limit when the
/// cabinet faces the robot nearly straight: drawer scene seeds 1 and 3) — the bar held turned
/// about the finger axis by one of [`BAR_TURNS`] (the pads stay on the bar's faces) and
/// [`BAR_TURN_DEPTH`] deeper.
fn grasp_request(truth: &MechanismTruth, approach_distance: f64, turns: bool) -> GraspRequest {
    match truth.kind {
        MechanismKind::Drawer => {
            let mut request = GraspRequest::approach_from(truth.grasp_pose, approach_distance.min(0.15));
            let axis = pull_axis(truth);
            let pivot = truth.grasp_pose.translation.vector;
            let turn = Translation3::from(pivot) * UnitQuaternion::from_axis_angle(&axis, truth.travels[0] + PLANNED_TURN_MARGIN) * Translation3::from(-pivot);
            let pull = Translation3::from(axis.into_inner() * PULL_FRACTION * truth.travels[1]) * turn;
            request.after = vec![Isometry3::from(turn), pull];
            if turns {
                for angle in BAR_TURNS {
                    let variant = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle))
                        * Translation3::new(0.0, 0.0, BAR_TURN_DEPTH);
                    request.variants.push((variant, BAR_TURN_PENALTY * angle.abs()));
                }
            }
            request
        }
        _ => GraspRequest::approach_from(truth.grasp_pose, approach_distance),
    }
}

/// Sets up and demonstrates the grasp: plans it, moves to the start configuration in joint space
/// (gripper open; setting up, not part of the demonstration), then — [`Marker::ApproachStart`] —
/// approaches in a near-straight line with `approach_frames` camera frames and a seeded sideways
/// wobble, closes the gripper ([`Marker::GraspClosed`]). From then on the posture follows the arm.
pub fn grasp<'m, R: Rig>(
    hand: &mut Hand<'m, R>,
    rng: &mut impl Rng,
    settings: GraspSettings,
    observer: &mut dyn Observer<Hand<'m, R>>,
) -> DemoResult<Grasped, R::Error> {
    let open_width = 0.08;
    hand.set_posture(hand.inner().state().q);
    // One tick for the first truth.
    let here = hand.state().pose;
    drive(hand, &mut OnHand(Hold::new(here, 1.0, open_width, GRASP_FORCE)), hand.dt() * 1.5, observer)?;
    hand.inner_mut().refresh_truth();
    let truth = hand.inner().truth();
    if truth.kind == MechanismKind::None {
        return Err(DemonstratorError::NoMechanism);
    }
    let request = grasp_request(&truth, settings.approach_distance, settings.bar_turns);
    let plan = plan_grasp(hand.model(), hand.frames().tcp, &hand.inner().state().q, &request);
    let grasp = plan.grasp;
    let start = grasp * request.approach;

    // Setting up: to the start configuration in joint space, gripper open; then hold the start
    // pose with the grasp configuration as nullspace posture.
    let width = (truth.grasp_width + 0.04).min(open_width);
    let mut to_start = JointMove::new(plan.q_start, 1.0, width);
    let limits = RunLimits::seconds(30.0, hand.dt());
    run(&mut hand.joint_space(), &mut to_start, limits, |_, _| Ok(()))?;
    hand.set_posture(plan.q_grasp);
    hold(hand, &start, 0.4, width, GRASP_FORCE, observer)?;

    // The demonstration: a near-straight approach with the camera on, no rotation.
    observer.marker(hand, Marker::ApproachStart).map_err(RunError::Interrupted)?;
    let approach_axis = grasp.rotation * Vector3::z();
    let sideways = approach_axis.cross(&Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
    let wobble = if sideways.norm() > 1e-6 { sideways.normalize() * rng.random_range(0.002..0.006) } else { Vector3::zeros() };
    let trajectory = MinJerkPose::new(hand.state().pose, grasp, rng.random_range(0.16..0.22), 0.8);
    let ticks = (trajectory.duration() / hand.dt()).ceil() as u64;
    hand.inner_mut().capture_evenly(ticks, settings.approach_frames);
    let approach = FollowSetpoint::new(trajectory.duration(), width, GRASP_FORCE, ec_control::min_jerk_path(trajectory, wobble, |_| Vector6::zeros()));
    drive(hand, &mut OnHand(approach), trajectory.duration() + 1.0, observer)?;
    hold(hand, &grasp, 0.2, width, GRASP_FORCE, observer)?;
    let mut close = CloseGripper::new(grasp, width);
    close.force = GRASP_FORCE;
    drive(hand, &mut OnHand(close), 10.0, observer)?;
    hand.inner_mut().refresh_truth();
    let truth = hand.inner().truth();
    if !truth.grasped() {
        return Err(DemonstratorError::NotGrasped { kind: truth.kind, contacts: truth.finger_contacts });
    }
    observer.marker(hand, Marker::GraspClosed).map_err(RunError::Interrupted)?;
    hand.posture_follows = true;
    Ok(Grasped { grasp, plan, truth })
}
