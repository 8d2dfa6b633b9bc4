//! Cartesian impedance control: `τ = Jᵀ(K(x_d ⊖ x) + D(ẋ_d − ẋ) + f_ff) + N(q)·τ_posture + c(q, q̇)`.
//!
//! Gravity is compensated by the robot (as Franka's firmware does); the Coriolis vector comes with
//! the robot state. Orientation error lives on SO(3): the rotation vector of `R_d·Rᵀ`.

use nalgebra::{Isometry3, Matrix6, SMatrix, Vector3, Vector6};

use crate::robot::{FrameId, JointVector, RobotModel, ARM_DOF};
use crate::ArmState;

/// Gains of [`CartesianImpedance`]. Damping is derived from stiffness (critical damping of a
/// nominal end-effector mass), so only stiffnesses and the damping ratio are tuned.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct ImpedanceGains {
    /// Translational stiffness (N/m), same on x, y, z.
    pub translational_stiffness: f64,
    /// Rotational stiffness (N·m/rad).
    pub rotational_stiffness: f64,
    /// 1.0 = critical damping of `nominal_mass` / `nominal_inertia`.
    pub damping_ratio: f64,
    /// Apparent end-effector mass used to derive translational damping (kg).
    pub nominal_mass: f64,
    /// Apparent end-effector rotational inertia used to derive rotational damping (kg·m²).
    pub nominal_inertia: f64,
    /// Joint-space stiffness pulling toward the posture, projected into the task nullspace (N·m/rad).
    pub nullspace_stiffness: f64,
    /// Damping of the nullspace posture term (N·m·s/rad).
    pub nullspace_damping: f64,
    /// Damped least squares factor for the Jacobian pseudo-inverse.
    pub pinv_damping: f64,
}

impl Default for ImpedanceGains {
    /// Tuned in the MuJoCo Panda (see the `reach_*` end-to-end tests): 15 cm reaches settle to
    /// < 2 mm in ~1.3 s without overshoot beyond 1 mm.
    fn default() -> Self {
        Self {
            translational_stiffness: 1500.0,
            rotational_stiffness: 80.0,
            damping_ratio: 1.0,
            nominal_mass: 2.5,
            nominal_inertia: 0.05,
            nullspace_stiffness: 10.0,
            nullspace_damping: 2.0 * 10f64.sqrt(),
            pinv_damping: 1e-3,
        }
    }
}

/// What one control tick computed (for logging and tests).
#[derive(Debug, Clone, Copy)]
pub struct ImpedanceOutput {
    /// Joint torques before safety clamping (gravity excluded, Coriolis included).
    pub tau: JointVector,
    /// Current end-effector pose.
    pub pose: Isometry3<f64>,
    /// Pose error (translation, rotation vector), base frame.
    pub error: Vector6<f64>,
    /// End-effector twist (linear, angular), base frame.
    pub twist: Vector6<f64>,
}

/// Cartesian impedance controller for one end-effector frame.
#[derive(Debug, Clone)]
pub struct CartesianImpedance {
    gains: ImpedanceGains,
    frame: FrameId,
    stiffness: Vector6<f64>,
    damping: Vector6<f64>,
    /// Posture the nullspace term pulls toward.
    pub posture: JointVector,
}

impl CartesianImpedance {
    pub fn new(gains: ImpedanceGains, frame: FrameId, posture: JointVector) -> Self {
        let kt = gains.translational_stiffness;
        let kr = gains.rotational_stiffness;
        let dt = 2.0 * gains.damping_ratio * (kt * gains.nominal_mass).sqrt();
        let dr = 2.0 * gains.damping_ratio * (kr * gains.nominal_inertia).sqrt();
        Self { gains, frame, stiffness: Vector6::new(kt, kt, kt, kr, kr, kr), damping: Vector6::new(dt, dt, dt, dr, dr, dr), posture }
    }

    pub fn gains(&self) -> &ImpedanceGains {
        &self.gains
    }

    pub fn frame(&self) -> FrameId {
        self.frame
    }

    /// One tick: torques that pull `frame` toward `target` moving with `target_twist` (linear,
    /// angular; base frame), plus the feed-forward wrench `wrench_ff` (force, torque in the base
    /// frame, applied by the robot to the environment).
    pub fn compute(
        &self,
        model: &RobotModel,
        state: &ArmState,
        target: &Isometry3<f64>,
        target_twist: &Vector6<f64>,
        wrench_ff: &Vector6<f64>,
    ) -> ImpedanceOutput {
        let kin = model.kinematics(&state.q, self.frame, 0.5 * state.gripper_width);
        let pose = kin.pose;
        let j = kin.jacobian;
        let twist = j * state.dq;

        let position_error: Vector3<f64> = target.translation.vector - pose.translation.vector;
        let rotation_error: Vector3<f64> = (target.rotation * pose.rotation.inverse()).scaled_axis();
        let mut error = Vector6::zeros();
        error.fixed_rows_mut::<3>(0).copy_from(&position_error);
        error.fixed_rows_mut::<3>(3).copy_from(&rotation_error);

        let wrench = self.stiffness.component_mul(&error) + self.damping.component_mul(&(target_twist - twist)) + wrench_ff;
        let tau_task = j.transpose() * wrench;

        // Nullspace projector N = I − Jᵀ J⁺ᵀ with a damped pseudo-inverse J⁺ = Jᵀ (J Jᵀ + λ²I)⁻¹.
        let jjt = j * j.transpose() + Matrix6::identity() * self.gains.pinv_damping.powi(2);
        let tau_nullspace = match jjt.cholesky() {
            Some(chol) => {
                let pinv_t: SMatrix<f64, 6, ARM_DOF> = chol.solve(&j); // (J Jᵀ)⁻¹ J = J⁺ᵀ
                let projector = SMatrix::<f64, ARM_DOF, ARM_DOF>::identity() - j.transpose() * pinv_t;
                let posture_torque = (self.posture - state.q) * self.gains.nullspace_stiffness - state.dq * self.gains.nullspace_damping;
                projector * posture_torque
            }
            None => JointVector::zeros(),
        };
        ImpedanceOutput { tau: tau_task + tau_nullspace + state.coriolis, pose, error, twist }
    }
}
