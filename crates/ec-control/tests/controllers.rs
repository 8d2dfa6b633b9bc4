//! Controllers against a pure-Rust test plant (`ec_control::testing::UnitInertiaArm`, a
//! unit-inertia joint-space double integrator with viscous friction): pure logic, milliseconds, no
//! simulator.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::path::Path;

use ec_control::testing::UnitInertiaArm;
use ec_control::{
    run, run_quiet, ArmEndEffector, ArmReach, EndEffectorFrames, Event, FollowSetpoint, FrameId, ImpedanceGains, JointMove, JointVector, MinJerkPose, Plant,
    PoseMove, ReachController, RobotModel, RunLimits, ToolLoad, TorqueGuard,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn panda() -> RobotModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
    RobotModel::from_urdf_file(path, "panda_hand_tcp").unwrap()
}

const READY: [f64; 7] = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];

/// The arm at rest at [`READY`], its TCP frame and the TCP pose there.
fn at_ready(model: &RobotModel) -> (UnitInertiaArm, FrameId, Isometry3<f64>) {
    let tcp = model.frame("panda_hand_tcp").unwrap();
    let arm = UnitInertiaArm::at(JointVector::from(READY));
    let start = model.forward_kinematics(&arm.state.q, tcp, 0.0);
    (arm, tcp, start)
}

#[test]
fn reach_converges_on_the_test_plant() {
    let model = panda();
    let (mut plant, tcp, start) = at_ready(&model);
    let goal = Translation3::from(Vector3::new(0.1, -0.08, -0.05)) * start;
    let goal = Isometry3::from_parts(goal.translation, UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3) * start.rotation);
    let mut reach = ReachController::new(&model, tcp, Default::default(), plant.state(), goal, plant.dt());
    let mut last = None;
    for _ in 0..4000 {
        let state = *plant.state();
        let status = reach.tick(&model, &state);
        assert!(status.command.tau.iter().all(|t| t.is_finite()));
        plant.step(&status.command).unwrap();
        last = Some(status);
    }
    let last = last.unwrap();
    assert!(last.settled, "error {} m / {} rad", last.position_error, last.orientation_error);
}

#[test]
fn the_reach_runs_in_the_one_loop_and_reports_every_tick() {
    let model = panda();
    let (mut plant, tcp, start) = at_ready(&model);
    let goal = Translation3::from(Vector3::new(0.05, 0.04, -0.03)) * start;
    let mut reach = ReachController::new(&model, tcp, Default::default(), plant.state(), goal, plant.dt());
    let mut reports = Vec::new();
    let outcome = run_quiet(&mut plant, &mut reach.controller(&model, |s| reports.push(*s)), RunLimits { max_ticks: 3000 }).unwrap();
    // It holds the goal until the loop's limit ends it.
    assert_eq!((outcome.event, outcome.ticks), (Event::Timeout, 3000));
    assert_eq!(reports.len(), 3000);
    let last = reports.last().unwrap();
    assert!(last.settled, "error {} m / {} rad", last.position_error, last.orientation_error);
}

/// The Cartesian adapter over the unit-inertia arm (no wrist sensor load to speak of).
fn hand(model: &RobotModel) -> ArmEndEffector<'_, UnitInertiaArm> {
    let (arm, tcp, _) = at_ready(model);
    let (sensor, load) = ToolLoad::from_model(model, "panda_ft_sensor").unwrap();
    ArmEndEffector::new(arm, model, EndEffectorFrames { tcp, sensor, load }, ImpedanceGains::default())
}

#[test]
fn a_joint_move_through_the_adapter_keeps_its_cartesian_state_current() {
    let model = panda();
    let mut hand = hand(&model);
    let target = JointVector::from([0.3, -0.5, 0.1, -2.1, 0.2, 1.8, 0.5]);
    let mut to = JointMove::new(target, 1.0, 0.08);
    let outcome = run(&mut hand.joint_space(), &mut to, RunLimits::seconds(10.0, 0.001), |p, _| {
        // The adapter's own state follows every joint-space step.
        assert_eq!(p.hand().state().time, p.state().time);
        Ok(())
    })
    .unwrap();
    assert_eq!(outcome.event, Event::Reached);
    // (The wrist joint, 50 N·m/rad on a unit inertia, is the slowest to settle.)
    assert!((hand.inner().state().q - target).amax() < 0.02, "{:?}", hand.inner().state().q - target);
    let tcp = hand.frames().tcp;
    let expected = model.forward_kinematics(&target, tcp, 0.0);
    assert!((hand.state().pose.translation.vector - expected.translation.vector).norm() < 0.01);
}

#[test]
fn a_set_point_path_is_followed_for_its_duration() {
    let model = panda();
    let mut hand = hand(&model);
    let start = hand.state().pose;
    let goal = Translation3::from(Vector3::new(0.0, 0.06, -0.04)) * start;
    let trajectory = MinJerkPose::new(start, goal, 0.1, 0.8);
    let wobble = Vector3::new(0.004, 0.0, 0.0);
    let path = ec_control::min_jerk_path(trajectory, wobble, |_| nalgebra::Vector6::zeros());
    let mut follow = FollowSetpoint::new(trajectory.duration(), 0.08, 40.0, path);
    let mut max_wobble: f64 = 0.0;
    let outcome = run(&mut hand, &mut follow, RunLimits::seconds(10.0, 0.001), |_, c| {
        max_wobble = max_wobble.max((c.setpoint.translation.vector - start.translation.vector).x);
        Ok(())
    })
    .unwrap();
    assert_eq!(outcome.event, Event::Reached);
    assert_eq!(outcome.ticks, (trajectory.duration() / 0.001).ceil() as u64);
    assert!((max_wobble - 0.004).abs() < 1e-4, "{max_wobble}");
}

#[test]
fn guard_never_passes_non_finite_torques_and_enforces_limits() {
    let model = panda();
    let mut guard = TorqueGuard::new(&model, 0.001);
    let q = JointVector::from(READY);
    let dq = JointVector::from([0.1; 7]);
    let (out, flags) = guard.apply(&JointVector::from([f64::NAN, 0.0, 0.0, 0.0, f64::INFINITY, 0.0, 0.0]), &q, &dq);
    assert!(flags.non_finite && out.iter().all(|t| t.is_finite()));
    let (out, _) = guard.apply(&JointVector::zeros(), &q, &JointVector::from([f64::NAN; 7]));
    assert!(out.iter().all(|t| t.is_finite()));
    // Rate limit: at most 1 N·m per 1 ms tick (1000 N·m/s).
    guard.reset();
    let (out, flags) = guard.apply(&JointVector::from([500.0; 7]), &q, &JointVector::zeros());
    assert!(flags.rate_limited && out.iter().all(|t| (*t - 1.0).abs() < 1e-12), "{out}");
    // Effort limits after enough ticks: 87 for joints 1-4, 12 for 5-7.
    let mut out = out;
    for _ in 0..200 {
        out = guard.apply(&JointVector::from([500.0; 7]), &q, &JointVector::zeros()).0;
    }
    assert_eq!(out, JointVector::from([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]));
}

#[test]
fn guard_pushes_back_near_joint_limits() {
    let model = panda();
    let mut guard = TorqueGuard::new(&model, 0.001);
    let mut q = JointVector::from(READY);
    q[3] = -0.0698 - 0.01; // beyond the upper limit of joint 4
    let (out, flags) = guard.apply(&JointVector::zeros(), &q, &JointVector::zeros());
    assert!(flags.joint_limit && out[3] < 0.0, "{out}");
}

#[test]
fn the_arm_reaches_poses_on_its_branch_and_heads_for_the_aimed_joints() {
    let model = panda();
    let mut hand = hand(&model);
    let start = hand.state().pose;
    // 10 cm over and turned a little: reached from the arm's joints, close to them.
    let near = Translation3::new(0.0, 0.1, -0.05) * start * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
    let solution = hand.joints_for(&near).expect("a pose in front of the arm");
    let tcp = hand.frames().tcp;
    let at = model.forward_kinematics(&solution.q, tcp, 0.5 * hand.state().gripper_width);
    assert!((at.translation.vector - near.translation.vector).norm() < 1e-3 && at.rotation.angle_to(&near.rotation) < 1e-2);
    assert!((solution.q - hand.inner().state().q).amax() < 1.0, "on the arm's branch: {:?}", solution.q);
    // Beyond the arm's reach: none.
    assert!(hand.joints_for(&(Translation3::new(1.5, 0.0, 0.0) * start)).is_none());
    // A Cartesian move to `near` with the posture aimed there ends in those joints.
    hand.aim_posture(solution.q);
    let mut motion = PoseMove::new(near, 0.1, 0.08);
    run(&mut hand, &mut motion, RunLimits::seconds(10.0, 0.001), |_, _| Ok(())).unwrap();
    let q = hand.inner().state().q;
    assert!((q - solution.q).amax() < 0.05, "{:?} vs {:?}", q, solution.q);
}

#[test]
fn the_arm_finds_a_pose_on_other_branches_and_moves_to_one_in_joint_space() {
    let model = panda();
    let mut hand = hand(&model);
    let tcp = hand.frames().tcp;
    let finger = 0.5 * hand.state().gripper_width;
    // A level hand in front of the robot, fingers closing up and down: a drawer's handle.
    let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
    let handle = Isometry3::from_parts(Translation3::new(0.5, 0.05, 0.5), level);
    let branches = hand.joints_on_branches(&handle);
    for s in &branches {
        let at = model.forward_kinematics(&s.q, tcp, finger);
        assert!((at.translation.vector - handle.translation.vector).norm() < 1e-3 && at.rotation.angle_to(&handle.rotation) < 1e-2);
    }
    let apart = |a: &JointVector, b: &JointVector| (a - b).amax() > 0.5;
    let (a, b) =
        branches.iter().flat_map(|a| branches.iter().map(move |b| (a, b))).find(|(a, b)| apart(&a.q, &b.q)).expect("at least two branches reach the handle");
    // 10 cm back along the approach, each solution's own branch: near it, not near the other.
    let back = handle * Translation3::new(0.0, 0.0, -0.1);
    let (qa, margin) = hand.joints_toward(&a.q, &handle, &back).expect("reached on the branch");
    assert!(margin >= 0.0 && (qa - a.q).amax() < 0.5 && apart(&qa, &b.q), "{qa:?}");
    assert!((hand.pose_at(&qa).translation.vector - back.translation.vector).norm() < 1e-3);
    assert!(hand.joints_toward(&a.q, &handle, &(Translation3::new(1.5, 0.0, 0.0) * back)).is_none());
    // The move ends there, and the pose is then solved on that branch.
    let outcome = hand.move_joints(qa, 0.08, RunLimits::seconds(10.0, 0.001), &mut |_| Ok(())).unwrap();
    assert_eq!(outcome.event, Event::Reached);
    assert!((hand.joints() - qa).amax() < 0.02, "{:?}", hand.joints() - qa);
    let solved = hand.joints_for(&back).expect("reached from there");
    assert!((solved.q - qa).amax() < 0.1, "{:?} vs {qa:?}", solved.q);
}
