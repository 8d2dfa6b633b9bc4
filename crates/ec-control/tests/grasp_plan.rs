//! Grasp planning by inverse kinematics (no simulator).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::path::Path;

use ec_control::{plan_grasp, GraspPlan, GraspRequest, JointVector, RobotModel};
use nalgebra::{Isometry3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};

fn panda() -> (RobotModel, ec_control::FrameId) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
    let model = RobotModel::from_urdf_file(path, "panda_hand_tcp").unwrap();
    let tcp = model.frame("panda_hand_tcp").unwrap();
    (model, tcp)
}

const READY: [f64; 7] = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];

fn reaches(model: &RobotModel, tcp: ec_control::FrameId, q: &JointVector, pose: &Isometry3<f64>) -> bool {
    let at = model.forward_kinematics(q, tcp, 0.0);
    (at.translation.vector - pose.translation.vector).norm() < 1e-3 && at.rotation.angle_to(&pose.rotation) < 1e-2
}

fn margin(model: &RobotModel, q: &JointVector) -> f64 {
    let limits = model.joint_limits();
    (0..7).map(|i| (q[i] - limits[i].lower).min(limits[i].upper - q[i])).fold(f64::INFINITY, f64::min)
}

#[test]
fn a_grasp_from_above_is_planned_on_one_branch_from_the_grasp_back_to_the_start() {
    let (model, tcp) = panda();
    let down = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7) * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let grasp = Isometry3::from_parts(Translation3::new(0.52, -0.08, 0.12), down);
    let request = GraspRequest::approach_from(grasp, 0.22);
    let plan = plan_grasp(&model, tcp, &JointVector::from(READY), &request);
    assert_eq!(plan.variant, None);
    assert!(plan.score > 0.1 && plan.score == plan.nominal_score, "{plan:?}");
    let grasp = plan.grasp;
    assert!(reaches(&model, tcp, &plan.q_grasp, &grasp));
    assert!(reaches(&model, tcp, &plan.q_start, &(grasp * request.approach)));
    // Reached from the grasp in increments: the start is the grasp's branch, a short joint move away.
    assert!((plan.q_start - plan.q_grasp).amax() < 0.8, "{:?} vs {:?}", plan.q_start, plan.q_grasp);
}

/// Drawer 1 in scene seed 1: the bar handle 0.59 m in front of the robot, 0.26 m high, the cabinet
/// turned −0.15 rad (nearly facing the robot). Held square, a level hand there needs joint 5
/// beyond its limit (either symmetric grasp); held turned about the finger axis, it is reached
/// through the handle's turn and the pull, within the limits.
#[test]
fn a_level_bar_low_in_front_is_held_turned_where_the_square_grasp_is_out_of_reach() {
    let (model, tcp) = panda();
    let grasp =
        Isometry3::from_parts(Translation3::new(0.587, -0.0399, 0.26), UnitQuaternion::from_quaternion(Quaternion::new(0.5355, 0.5355, 0.4617, 0.4617)));
    let axis = Unit::new_normalize(-(grasp.rotation * Vector3::z()));
    let pivot = grasp.translation.vector;
    let turn = Translation3::from(pivot) * UnitQuaternion::from_axis_angle(&axis, 1.07) * Translation3::from(-pivot);
    let pull = Translation3::from(axis.into_inner() * 0.171) * turn;
    let mut request = GraspRequest::approach_from(grasp, 0.15);
    request.after = vec![Isometry3::from(turn), pull];
    let square = plan_grasp(&model, tcp, &JointVector::from(READY), &request);
    assert!(square.score < 0.0 && square.variant.is_none(), "{square:?}");

    for angle in [0.2, -0.2, 0.4, -0.4, 0.6, -0.6] {
        let variant =
            Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle)) * Translation3::new(0.0, 0.0, 0.015);
        request.variants.push((variant, 0.1 * f64::abs(angle)));
    }
    let plan: GraspPlan = plan_grasp(&model, tcp, &JointVector::from(READY), &request);
    let turned = plan.variant.expect("a turned grasp");
    assert!(plan.nominal_score < 0.0 && plan.score > 0.05, "{plan:?}");
    assert!(
        plan.grasp
            .rotation
            .angle_to(&grasp.rotation)
            .min((plan.grasp.rotation * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)).angle_to(&grasp.rotation))
            > 0.15
    );
    assert!(reaches(&model, tcp, &plan.q_grasp, &plan.grasp));
    assert!(reaches(&model, tcp, &plan.q_start, &(plan.grasp * request.approach)));
    for (q, m) in plan.q_after.iter().zip(&request.after) {
        assert!(reaches(&model, tcp, q, &(m * plan.grasp)), "variant {turned}");
    }
    for q in [plan.q_start, plan.q_grasp].iter().chain(&plan.q_after) {
        assert!(margin(&model, q) > 0.05, "{q:?}");
    }
}
