//! The scripted demonstrator on a pure-Rust rig: the unit-inertia arm of `ec_control::testing`
//! with a "lock" that is kinematic (the knob follows the grasping hand: lift = height above the
//! rest pose, slide = travel along the base's x), an oracle and a camera that count. The whole
//! flow — plan, joint move, approach with the camera, close, lift, slide, drop, markers — in well
//! under a second of CPU.

use std::convert::Infallible;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::path::Path;

use ec_augment::demonstrator::{self, Camera, GraspSettings, Hand, Marker, MechanismKind, MechanismTruth, Observer, Oracle};
use ec_control::testing::{Never, UnitInertiaArm};
use ec_control::{
    ArmCommand, ArmEndEffector, ArmState, EeCommand, EndEffectorFrames, FrameId, ImpedanceGains, Interrupt, JointVector, Plant, RobotModel, ToolLoad,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;

const READY: [f64; 7] = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];
const PART_WIDTH: f64 = 0.03;
const TRAVELS: [f64; 2] = [0.02, 0.06];

struct KinematicLock {
    model: RobotModel,
    tcp: FrameId,
    arm: UnitInertiaArm,
    base: Isometry3<f64>,
    grasp: Isometry3<f64>,
    grasped: bool,
    /// Camera schedule (steps since set, steps, every, frames) and the frames captured.
    capture: Option<(u64, u64, u64, u32)>,
    frames: u32,
}

impl KinematicLock {
    fn tcp_pose(&self) -> Isometry3<f64> {
        self.model.forward_kinematics(&self.arm.state.q, self.tcp, 0.5 * self.arm.state.gripper_width)
    }
}

/// The arm's dynamics, with a camera that counts its frames and fingers that close at 10 cm/s and
/// stop on the part.
impl Plant for KinematicLock {
    type State = ArmState;
    type Command = ArmCommand;
    type Error = Never;
    fn state(&self) -> &ArmState {
        self.arm.state()
    }
    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, Never> {
        if let Some((k, _, every, frames)) = self.capture.as_mut().filter(|c| c.0 < c.1) {
            if k.is_multiple_of(*every) && *k / *every < u64::from(*frames) {
                self.frames += 1;
            }
            *k += 1;
        }
        self.arm.step(command)?;
        let dt = self.arm.dt;
        let at_part = (self.tcp_pose().translation.vector - self.grasp.translation.vector).norm() < 0.004;
        let s = &mut self.arm.state;
        let width = s.gripper_width + (command.gripper_width - s.gripper_width).clamp(-0.1 * dt, 0.1 * dt);
        s.gripper_width = if at_part || self.grasped { width.max(PART_WIDTH) } else { width };
        self.grasped |= at_part && s.gripper_width <= PART_WIDTH + 1e-4;
        Ok(self.arm.state())
    }
    fn dt(&self) -> f64 {
        self.arm.dt
    }
}

impl Oracle for KinematicLock {
    fn truth(&self) -> MechanismTruth {
        let offset = self.tcp_pose().translation.vector - self.grasp.translation.vector;
        let joint_positions = if self.grasped { [offset.z.max(0.0), offset.dot(&(self.base.rotation * Vector3::x())).max(0.0)] } else { [0.0; 2] };
        MechanismTruth {
            time: self.arm.state.time,
            kind: MechanismKind::Lock,
            joint_positions,
            travels: TRAVELS,
            base_pose: self.base,
            grasp_pose: self.grasp,
            grasp_width: PART_WIDTH,
            open_fraction: 0.9,
            finger_contacts: if self.grasped { 3 } else { 0 },
            notch_depth: 0.0,
        }
    }
}

impl Camera for KinematicLock {
    fn capture_evenly(&mut self, ticks: u64, frames: u32) {
        self.capture = (frames > 0).then(|| (0, ticks, (ticks / u64::from(frames)).max(1), frames));
    }
}

#[derive(Default)]
struct Log {
    markers: Vec<(Marker, f64, bool)>,
    steps: u64,
}

impl<'m> Observer<Hand<'m, KinematicLock>> for Log {
    fn step(&mut self, _hand: &Hand<'m, KinematicLock>, command: &EeCommand) -> Result<(), Interrupt> {
        assert!(command.setpoint.translation.vector.iter().all(|v| v.is_finite()));
        self.steps += 1;
        Ok(())
    }
    fn marker(&mut self, hand: &Hand<'m, KinematicLock>, marker: Marker) -> Result<(), Interrupt> {
        self.markers.push((marker, hand.state().time, hand.inner().truth().grasped()));
        Ok(())
    }
}

#[test]
fn the_demonstrator_grasps_and_opens_a_kinematic_lock_with_low_force_noise() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
    let model = RobotModel::from_urdf_file(path, "panda_hand_tcp").unwrap();
    let tcp = model.frame("panda_hand_tcp").unwrap();
    let (sensor, load) = ToolLoad::from_model(&model, "panda_ft_sensor").unwrap();
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4);
    let base = Isometry3::from_parts(Translation3::new(0.5, 0.05, 0.1), yaw);
    let grasp = Isometry3::from_parts(base.translation, yaw * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    let mut arm = UnitInertiaArm::at(JointVector::from(READY));
    arm.state.gripper_width = 0.08;
    let rig = KinematicLock { model: model.clone(), tcp, arm, base, grasp, grasped: false, capture: None, frames: 0 };
    let mut hand = ArmEndEffector::new(rig, &model, EndEffectorFrames { tcp, sensor, load }, ImpedanceGains::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut log = Log::default();
    let settings = GraspSettings { approach_distance: 0.2, approach_frames: 12, bar_turns: false };
    let grasped = demonstrator::grasp(&mut hand, &mut rng, settings, &mut log).unwrap();
    assert!(grasped.truth.grasped());
    assert_eq!(grasped.plan.variant, None);
    // The approach was filmed: every requested frame, none later.
    assert_eq!(hand.inner().frames, 12);
    let opened = demonstrator::open(&mut hand, &grasped, &mut rng, &mut log).unwrap();
    assert!(opened, "{:?}", hand.inner().truth());
    assert_eq!(hand.inner().frames, 12);
    let truth = hand.inner().truth();
    assert!((truth.joint_positions[0] - TRAVELS[0]).abs() < 0.002, "lifted to {}", truth.joint_positions[0]);
    assert!(truth.joint_positions[1] > 0.95 * TRAVELS[1], "slid {}", truth.joint_positions[1]);
    let names: Vec<Marker> = log.markers.iter().map(|m| m.0).collect();
    assert_eq!(names, [Marker::ApproachStart, Marker::GraspClosed, Marker::OpeningDone]);
    assert!(!log.markers[0].2 && log.markers[1].2, "grasped only once the gripper closed: {:?}", log.markers);
    assert!(log.markers.windows(2).all(|w| w[0].1 < w[1].1));
    assert!(log.steps > 5000, "{} Cartesian steps", log.steps);
}

#[test]
fn no_mechanism_is_an_error() {
    struct Empty(ArmState);
    impl Plant for Empty {
        type State = ArmState;
        type Command = ArmCommand;
        type Error = Infallible;
        fn state(&self) -> &ArmState {
            &self.0
        }
        fn step(&mut self, _: &ArmCommand) -> Result<&ArmState, Infallible> {
            self.0.time += 0.001;
            Ok(&self.0)
        }
        fn dt(&self) -> f64 {
            0.001
        }
    }
    impl Oracle for Empty {
        fn truth(&self) -> MechanismTruth {
            MechanismTruth::default()
        }
    }
    impl Camera for Empty {
        fn capture_evenly(&mut self, _: u64, _: u32) {}
    }
    struct Quiet;
    impl<'m> Observer<Hand<'m, Empty>> for Quiet {
        fn step(&mut self, _: &Hand<'m, Empty>, _: &EeCommand) -> Result<(), Interrupt> {
            Ok(())
        }
        fn marker(&mut self, _: &Hand<'m, Empty>, _: Marker) -> Result<(), Interrupt> {
            Ok(())
        }
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
    let model = RobotModel::from_urdf_file(path, "panda_hand_tcp").unwrap();
    let tcp = model.frame("panda_hand_tcp").unwrap();
    let (sensor, load) = ToolLoad::from_model(&model, "panda_ft_sensor").unwrap();
    let mut hand = ArmEndEffector::new(
        Empty(ArmState { q: JointVector::from(READY), ..ArmState::default() }),
        &model,
        EndEffectorFrames { tcp, sensor, load },
        ImpedanceGains::default(),
    );
    let settings = GraspSettings { approach_distance: 0.2, approach_frames: 0, bar_turns: false };
    let result = demonstrator::grasp(&mut hand, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0), settings, &mut Quiet);
    assert!(matches!(result, Err(demonstrator::DemonstratorError::NoMechanism)), "{result:?}");
}
