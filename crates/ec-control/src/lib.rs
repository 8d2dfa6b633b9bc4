//! ec-control: robot model from URDF (forward kinematics, Jacobians), Cartesian impedance control,
//! the adaptive compliant controller, contact events, set-point generation, safety limits, the
//! [`Plant`] trait and the one control loop [`run`].
//!
//! No IO here: the runtime drives a [`Plant`] over IPC; tests drive the pure-Rust plants of
//! [`testing`].

pub mod adaptive;
pub mod arm;
pub mod arm_reach;
pub mod cartesian;
pub mod control_loop;
pub mod events;
pub mod gentle;
pub mod grasp;
pub mod half_turn;
pub mod ik;
pub mod impedance;
pub mod limits;
pub mod motion;
pub mod pbvs;
pub mod reach;
pub mod robot;
pub mod safety;
pub mod setpoint;
pub mod testing;
pub mod vision;
pub mod wrench;

pub use adaptive::{AdaptiveCompliant, AdaptiveGains, AdaptiveTask, Direction};
pub use arm::{ArmCommand, ArmState};
pub use arm_reach::ArmReach;
pub use cartesian::{ArmEndEffector, EeCommand, EePlant, EeState, EndEffectorFrames, JointSpace};
pub use control_loop::{run, run_quiet, CheckedCommand, Control, Controller, Interrupt, Plant, RunError, RunLimits, RunOutcome};
pub use events::{Event, EventMonitor, EventThresholds};
pub use grasp::{branch_seeds, plan_grasp, GraspPlan, GraspRequest};
pub use ik::IkSolution;
pub use impedance::{CartesianImpedance, ImpedanceGains, ImpedanceOutput};
pub use limits::{LimitError, RuntimeLimits, RUNTIME_LIMITS};
pub use motion::{min_jerk_path, CloseGripper, FollowSetpoint, Hold, JointMove, PoseMove};
pub use pbvs::{symmetric_goal, Pbvs, PbvsGains};
pub use reach::{Reach, ReachController, ReachStatus};
pub use robot::{FrameId, Jacobian, JointVector, ModelError, RobotModel, ARM_DOF};
pub use safety::{SafetyFlags, TorqueGuard};
pub use setpoint::MinJerkPose;
pub use vision::{Detection, Eye, Intrinsics, Look};
pub use wrench::ToolLoad;
