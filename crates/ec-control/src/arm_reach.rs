//! What a redundant arm can still reach from its joints: the joints for a pose on the arm's own
//! branch or on others, how much room they keep through what the hand does next, and a move to
//! another branch in joint space.

use nalgebra::Isometry3;

use crate::cartesian::ArmEndEffector;
use crate::control_loop::{run, Interrupt, Plant, RunError, RunLimits, RunOutcome};
use crate::ik::IkSolution;
use crate::motion::JointMove;
use crate::robot::JointVector;
use crate::{ArmCommand, ArmState};

/// What a redundant arm can still reach from its joints, and which joints it heads for.
pub trait ArmReach: Plant {
    /// Joints that hold the TCP at `pose`, solved from the arm's current ones and from those it
    /// started at (so on their branch, pulled toward mid-range), the farther from the limits; or
    /// None where the solver finds none within a millimetre and 0.01 rad.
    fn joints_for(&self, pose: &Isometry3<f64>) -> Option<IkSolution>;
    /// The least joint-limit margin (rad) on the way from `start` (the joints at `from`) through
    /// `poses` in turn, in short increments on `start`'s branch: lowered where a pose is not
    /// reached or the branch changes (see [`crate::grasp`]). What a hand that grasped at `from`
    /// keeps while it turns and pulls a part through `poses`.
    fn margin_through(&self, start: &IkSolution, from: &Isometry3<f64>, poses: &[Isometry3<f64>]) -> f64;
    /// Heads the nullspace posture for `q`.
    fn aim_posture(&mut self, q: JointVector);
    /// Joints that hold the TCP at `pose` on the arm's other branches ([`crate::branch_seeds`]),
    /// those that reach it; none for a hand without joints to choose.
    fn joints_on_branches(&self, pose: &Isometry3<f64>) -> Vec<IkSolution>;
    /// The joints at `to` reached from `start` (the joints at `from`) in short increments on its
    /// branch, with the least limit margin on the way; None where a pose is not reached or the
    /// branch changes.
    fn joints_toward(&self, start: &JointVector, from: &Isometry3<f64>, to: &Isometry3<f64>) -> Option<(JointVector, f64)>;
    /// The arm's joints now.
    fn joints(&self) -> JointVector;
    /// The TCP's pose at joints `q` (the gripper as it is).
    fn pose_at(&self, q: &JointVector) -> Isometry3<f64>;
    /// Moves the arm to `q` in joint space (a [`crate::JointMove`], the gripper at
    /// `gripper_width`), `each` told after every tick; from then on [`Self::joints_for`] solves
    /// from `q`'s branch instead of the start's.
    fn move_joints(
        &mut self,
        q: JointVector,
        gripper_width: f64,
        limits: RunLimits,
        each: &mut dyn FnMut(&Self) -> Result<(), Interrupt>,
    ) -> Result<RunOutcome, RunError<Self::Error>>;
}

impl<P> ArmReach for ArmEndEffector<'_, P>
where
    P: Plant<State = ArmState, Command = ArmCommand>,
{
    fn joints_for(&self, pose: &Isometry3<f64>) -> Option<IkSolution> {
        let arm = self.inner().state();
        // A servoing arm drifts along its self-motion, and the solver started from there settles
        // nearer the limits than from the start (a level hand at a drawer: joint 5's margin 0.07
        // rad from the current joints, 0.5 from the start).
        [arm.q, self.start_q]
            .iter()
            .map(|q| self.model().inverse_kinematics(q, self.frames().tcp, pose, 0.5 * arm.gripper_width))
            // Reached as a grasp plan counts it reached: what the impedance controller tracks.
            .filter(|s| s.position_error < crate::grasp::REACHED_M && s.orientation_error < crate::grasp::REACHED_RAD)
            .max_by(|a, b| a.limit_margin.total_cmp(&b.limit_margin))
    }

    fn margin_through(&self, start: &IkSolution, from: &Isometry3<f64>, poses: &[Isometry3<f64>]) -> f64 {
        let (_, worst) = crate::grasp::chain_through(self.model(), self.frames().tcp, &start.q, from, poses.iter().copied());
        start.limit_margin.min(worst)
    }

    fn aim_posture(&mut self, q: JointVector) {
        self.set_posture(q);
    }

    fn joints_on_branches(&self, pose: &Isometry3<f64>) -> Vec<IkSolution> {
        let finger = 0.5 * self.inner().state().gripper_width;
        crate::grasp::branch_seeds(&pose.translation.vector)
            .iter()
            .map(|q| self.model().inverse_kinematics(q, self.frames().tcp, pose, finger))
            .filter(|s| s.position_error < crate::grasp::REACHED_M && s.orientation_error < crate::grasp::REACHED_RAD)
            .collect()
    }

    fn joints_toward(&self, start: &JointVector, from: &Isometry3<f64>, to: &Isometry3<f64>) -> Option<(JointVector, f64)> {
        crate::grasp::chain_to(self.model(), self.frames().tcp, start, from, to)
    }

    fn joints(&self) -> JointVector {
        self.inner().state().q
    }

    fn pose_at(&self, q: &JointVector) -> Isometry3<f64> {
        self.model().forward_kinematics(q, self.frames().tcp, 0.5 * self.inner().state().gripper_width)
    }

    fn move_joints(
        &mut self,
        q: JointVector,
        gripper_width: f64,
        limits: RunLimits,
        each: &mut dyn FnMut(&Self) -> Result<(), Interrupt>,
    ) -> Result<RunOutcome, RunError<P::Error>> {
        let mut to = JointMove::new(q, 1.0, gripper_width);
        let outcome = run(&mut self.joint_space(), &mut to, limits, |arm, _| each(arm.hand()))?;
        self.start_q = q;
        self.set_posture(q);
        Ok(outcome)
    }
}
