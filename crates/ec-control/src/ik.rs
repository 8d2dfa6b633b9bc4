//! Inverse kinematics by damped least squares within the joint limits: used to pick between
//! symmetric grasps and to give the impedance controller a reachable nullspace posture.

use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};

use crate::robot::{FrameId, JointVector, RobotModel, ARM_DOF};

#[derive(Debug, Clone, Copy)]
pub struct IkSolution {
    pub q: JointVector,
    pub position_error: f64,
    pub orientation_error: f64,
    /// Smallest distance of any joint from its limits (rad).
    pub limit_margin: f64,
}

impl IkSolution {
    pub fn converged(&self) -> bool {
        self.position_error < 1e-4 && self.orientation_error < 1e-3
    }
}

impl RobotModel {
    /// [`Self::inverse_kinematics`] from `q0` and from `extra_starts` seeded random
    /// configurations; the converged solution farthest from the joint limits wins.
    pub fn inverse_kinematics_multistart(
        &self,
        q0: &JointVector,
        frame: FrameId,
        target: &Isometry3<f64>,
        finger: f64,
        extra_starts: usize,
        seed: u64,
    ) -> IkSolution {
        let limits = self.joint_limits();
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut uniform = || {
            // xorshift64*: a tiny deterministic generator (no rand dependency in this crate).
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut best = self.inverse_kinematics(q0, frame, target, finger);
        let rank = |s: &IkSolution| if s.converged() { s.limit_margin } else { -1.0 - s.position_error - s.orientation_error };
        for _ in 0..extra_starts {
            let start = JointVector::from_fn(|i, _| limits[i].lower + uniform() * (limits[i].upper - limits[i].lower));
            let sol = self.inverse_kinematics(&start, frame, target, finger);
            if rank(&sol) > rank(&best) {
                best = sol;
            }
        }
        best
    }

    /// Joint angles that put `frame` at `target`, starting from `q0`; joints stay inside their
    /// limits (clamped each iteration). Returns the best iterate even if it did not converge.
    pub fn inverse_kinematics(&self, q0: &JointVector, frame: FrameId, target: &Isometry3<f64>, finger: f64) -> IkSolution {
        let limits = self.joint_limits();
        let lower = JointVector::from_fn(|i, _| limits[i].lower + 0.02);
        let upper = JointVector::from_fn(|i, _| limits[i].upper - 0.02);
        let mut q = q0.zip_zip_map(&lower, &upper, |v, lo, hi| v.clamp(lo, hi));
        let error_of = |q: &JointVector| {
            let pose = self.forward_kinematics(q, frame, finger);
            let p: Vector3<f64> = target.translation.vector - pose.translation.vector;
            let r: Vector3<f64> = (target.rotation * pose.rotation.inverse()).scaled_axis();
            let mut e = Vector6::zeros();
            e.fixed_rows_mut::<3>(0).copy_from(&p);
            e.fixed_rows_mut::<3>(3).copy_from(&r);
            e
        };
        // No early exit at convergence: the remaining iterations move the arm along the task's
        // nullspace toward mid-range, away from the limits.
        for _ in 0..300 {
            let e = error_of(&q);
            let j = self.kinematics(&q, frame, finger).jacobian;
            let jjt = j * j.transpose() + Matrix6::identity() * 1e-4;
            let Some(chol) = jjt.cholesky() else { break };
            let step = j.transpose() * chol.solve(&e);
            // Secondary objective in the task nullspace: stay near the middle of the joint ranges.
            let pinv_j = j.transpose() * chol.solve(&j);
            let centre = (self.mid_range() - q) * 0.2;
            let step = step + (nalgebra::SMatrix::<f64, ARM_DOF, ARM_DOF>::identity() - pinv_j) * centre;
            let scale = (0.3 / step.amax().max(1e-12)).min(1.0); // at most 0.3 rad per iteration
            q = (q + step * scale).zip_zip_map(&lower, &upper, |v, lo, hi| v.clamp(lo, hi));
        }
        let e = error_of(&q);
        let limit_margin = (0..ARM_DOF).map(|i| (q[i] - limits[i].lower).min(limits[i].upper - q[i])).fold(f64::INFINITY, f64::min);
        IkSolution { q, position_error: e.fixed_rows::<3>(0).norm(), orientation_error: e.fixed_rows::<3>(3).norm(), limit_margin }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn ik_recovers_a_reachable_pose() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/robots/panda/panda.urdf");
        let model = RobotModel::from_urdf_file(path, "panda_hand_tcp").unwrap();
        let tcp = model.frame("panda_hand_tcp").unwrap();
        let q_true = JointVector::from([0.3, 0.2, -0.4, -1.9, 0.3, 2.0, 0.5]);
        let target = model.forward_kinematics(&q_true, tcp, 0.0);
        let ready = JointVector::from([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]);
        let sol = model.inverse_kinematics(&ready, tcp, &target, 0.0);
        assert!(sol.converged(), "{sol:?}");
        let reached = model.forward_kinematics(&sol.q, tcp, 0.0);
        assert!((reached.translation.vector - target.translation.vector).norm() < 1e-4);
        assert!(sol.limit_margin > 0.0);
    }
}
