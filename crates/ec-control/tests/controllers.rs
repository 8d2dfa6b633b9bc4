//! Controllers against a pure-Rust test plant (unit-inertia joint-space double integrator with
//! viscous friction): pure logic, milliseconds, no simulator.

use std::convert::Infallible;
use std::path::Path;

use ec_control::{ArmCommand, ArmState, JointVector, Plant, ReachController, RobotModel, TorqueGuard};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

struct UnitInertiaArm {
    state: ArmState,
    dt: f64,
}

impl Plant for UnitInertiaArm {
    type State = ArmState;
    type Command = ArmCommand;
    type Error = Infallible;
    fn state(&self) -> &ArmState {
        &self.state
    }
    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, Infallible> {
        let ddq = command.tau - self.state.dq * 0.5;
        self.state.dq += ddq * self.dt;
        self.state.q += self.state.dq * self.dt;
        self.state.time += self.dt;
        self.state.tau_measured = command.tau;
        Ok(&self.state)
    }
    fn dt(&self) -> f64 {
        self.dt
    }
}

fn panda() -> RobotModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
    RobotModel::from_urdf_file(path, "panda_hand_tcp").unwrap()
}

const READY: [f64; 7] = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398];

#[test]
fn reach_converges_on_the_test_plant() {
    let model = panda();
    let tcp = model.frame("panda_hand_tcp").unwrap();
    let mut plant = UnitInertiaArm { state: ArmState { q: JointVector::from(READY), ..ArmState::default() }, dt: 0.001 };
    let start = model.forward_kinematics(&plant.state.q, tcp, 0.0);
    let goal = Translation3::from(Vector3::new(0.1, -0.08, -0.05)) * start;
    let goal = nalgebra::Isometry3::from_parts(goal.translation, UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3) * start.rotation);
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
