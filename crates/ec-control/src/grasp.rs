//! Grasp planning by inverse kinematics: of the gripper's two symmetric grasps (the grasp pose and
//! the same pose turned by π about the approach axis), the one whose configurations — at the
//! start of the approach, at the grasp and through what the hand does afterwards (a handle's turn,
//! a drawer's pull) — stay farthest from the joint limits, all on one branch of the arm.
//!
//! The grasp configuration is solved first (from the current arm, from elbow-up postures facing
//! the target and from seeded random restarts); the start of the approach and the poses after the
//! grasp are then reached from it in short increments, each seeded by the previous solution, so
//! they lie on the grasp's branch: the Cartesian approach from the start, with the grasp
//! configuration as nullspace posture, arrives in the planned configuration. (Solving the start
//! first and the grasp from it let the start fall on another branch than the grasp, and the arm
//! ended the drawers' opening at a joint limit.)

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::ik::IkSolution;
use crate::robot::{FrameId, JointVector, RobotModel};

/// What to plan: poses of the TCP, base frame.
#[derive(Debug, Clone)]
pub struct GraspRequest {
    pub grasp: Isometry3<f64>,
    /// Start of the approach in the grasp frame (the pose is `grasp · approach`), e.g. `d` back
    /// along the approach axis: [`GraspRequest::approach_from`].
    pub approach: Isometry3<f64>,
    /// Motions of the grasped part after the grasp, in order, base frame: the hand passes through
    /// `m · grasp` for each `m` (a handle's turn about its axis, then a drawer's pull).
    pub after: Vec<Isometry3<f64>>,
    /// Other ways to hold the part when no plan of the grasp itself keeps [`Self::min_margin`]:
    /// grasp-frame transforms `v` (the grasp becomes `grasp · v`) with a score penalty (rad) each,
    /// e.g. turns about the finger axis of a bar handle (the pads stay on the bar's faces).
    pub variants: Vec<(Isometry3<f64>, f64)>,
    /// Joint-limit margin (rad) a plan of the grasp itself must keep for the variants to be left
    /// untried.
    pub min_margin: f64,
}

impl GraspRequest {
    /// Approach along the TCP's z axis from `distance` m back; nothing after the grasp, no variants.
    pub fn approach_from(grasp: Isometry3<f64>, distance: f64) -> Self {
        Self {
            grasp,
            approach: Isometry3::from_parts(Translation3::new(0.0, 0.0, -distance), UnitQuaternion::identity()),
            after: Vec::new(),
            variants: Vec::new(),
            min_margin: 0.1,
        }
    }
}

/// A planned grasp: the chosen grasp pose with the configurations at the approach start, at the
/// grasp and at each pose after it.
#[derive(Debug, Clone)]
pub struct GraspPlan {
    pub grasp: Isometry3<f64>,
    pub q_start: JointVector,
    pub q_grasp: JointVector,
    pub q_after: Vec<JointVector>,
    /// The plan's score: the smallest joint-limit margin over its configurations (rad), minus
    /// penalties for poses not reached, a branch change along the way, and the variant's own.
    pub score: f64,
    /// Which of [`GraspRequest::variants`] it holds the part by (`None`: the grasp itself).
    pub variant: Option<usize>,
    /// The score of the best plan of the grasp itself (either symmetric twin).
    pub nominal_score: f64,
    /// It is the grasp (or variant) turned by π about the approach axis.
    pub flipped: bool,
}

/// Increments of the chained solutions (m, rad).
const STEP_M: f64 = 0.03;
const STEP_RAD: f64 = 0.2;
/// A joint that moves more than this between two chained increments changed branch (rad).
const BRANCH_JUMP: f64 = 0.5;

/// A pose counts as reached within 1 mm and 0.01 rad: what the impedance controller tracks, and
/// above the 1e-4 m the solver's nullspace term leaves at some poses. (The strict
/// [`IkSolution::converged`] made almost every drawer plan "unreached", and the choice between them
/// one of residuals instead of margins.)
pub(crate) const REACHED_M: f64 = 1e-3;
pub(crate) const REACHED_RAD: f64 = 1e-2;

fn score_of(sol: &IkSolution) -> f64 {
    let reached = sol.position_error < REACHED_M && sol.orientation_error < REACHED_RAD;
    let reach_penalty = if reached { 0.0 } else { 10.0 + sol.position_error * 100.0 + sol.orientation_error };
    sol.limit_margin - reach_penalty
}

/// Solves from `q` at `from` to `target` through increments of at most [`STEP_M`] /
/// [`STEP_RAD`]; returns the final configuration and the worst score along the way.
fn chain(model: &RobotModel, tcp: FrameId, q: &JointVector, from: &Isometry3<f64>, target: &Isometry3<f64>) -> (JointVector, f64) {
    let distance = (target.translation.vector - from.translation.vector).norm();
    let angle = from.rotation.angle_to(&target.rotation);
    let n = ((distance / STEP_M).max(angle / STEP_RAD).ceil() as usize).max(1);
    let (mut q, mut worst) = (*q, f64::INFINITY);
    for k in 1..=n {
        let s = k as f64 / n as f64;
        let pose =
            Isometry3::from_parts(Translation3::from(from.translation.vector.lerp(&target.translation.vector, s)), from.rotation.slerp(&target.rotation, s));
        let sol = model.inverse_kinematics(&q, tcp, &pose, 0.0);
        let jump = (sol.q - q).amax();
        worst = worst.min(score_of(&sol) - if jump > BRANCH_JUMP { 5.0 } else { 0.0 });
        q = sol.q;
    }
    (q, worst)
}

/// [`chain`] from `q` at `from` through `poses` in turn, each from the last's configuration:
/// the configuration at each pose and the worst score along the whole way (∞ for no poses).
pub(crate) fn chain_through(
    model: &RobotModel,
    tcp: FrameId,
    q: &JointVector,
    from: &Isometry3<f64>,
    poses: impl IntoIterator<Item = Isometry3<f64>>,
) -> (Vec<JointVector>, f64) {
    let (mut q, mut from, mut worst, mut configurations) = (*q, *from, f64::INFINITY, Vec::new());
    for pose in poses {
        let (q_next, score) = chain(model, tcp, &q, &from, &pose);
        worst = worst.min(score);
        configurations.push(q_next);
        (q, from) = (q_next, pose);
    }
    (configurations, worst)
}

/// Seeds of the arm's branches for a TCP at `at`: elbow-up postures facing it (both wrist
/// turns), and the same with the wrist turned over (joint 5 near either limit: a hand held level
/// in front of the robot, low and close, is only reached that way).
pub fn branch_seeds(at: &Vector3<f64>) -> Vec<JointVector> {
    let facing = at.y.atan2(at.x);
    let mut seeds = vec![
        JointVector::from([facing, 0.1, 0.0, -2.0, 0.0, 2.1, 0.785]),
        JointVector::from([facing, 0.1, 0.0, -2.0, 0.0, 2.1, -0.785]),
        JointVector::from([facing, -0.3, 0.0, -2.3, 0.0, 2.0, 2.0]),
        JointVector::from([facing, -0.3, 0.0, -2.3, 0.0, 2.0, -2.0]),
    ];
    for q5 in [2.6, -2.6] {
        for q7 in [-2.3, -0.8, 0.8, 2.3] {
            seeds.push(JointVector::from([facing, 0.2, 0.0, -2.4, q5, 2.1, q7]));
        }
    }
    seeds
}

/// [`chain`]'s configuration at `to` from `q` at `from`, with the least margin on the way; None
/// where a pose is not reached or the branch changes.
pub(crate) fn chain_to(model: &RobotModel, tcp: FrameId, q: &JointVector, from: &Isometry3<f64>, to: &Isometry3<f64>) -> Option<(JointVector, f64)> {
    let (q, worst) = chain(model, tcp, q, from, to);
    // Penalties take a score below 0; a margin is never below.
    (worst >= 0.0).then_some((q, worst))
}

/// Plans `request` for the arm at `q` (see the module docs).
pub fn plan_grasp(model: &RobotModel, tcp: FrameId, q: &JointVector, request: &GraspRequest) -> GraspPlan {
    // Seeds: the current arm (with random restarts), then [`branch_seeds`].
    let mut seeds = vec![*q];
    seeds.extend(branch_seeds(&request.grasp.translation.vector));
    let evaluate = |grasp: &Isometry3<f64>, penalty: f64, variant: Option<usize>, flipped: bool, best: &mut Option<GraspPlan>| {
        let start = grasp * request.approach;
        for (k, seed) in seeds.iter().enumerate() {
            let at_grasp =
                if k == 0 { model.inverse_kinematics_multistart(seed, tcp, grasp, 0.0, 12, 0x1C) } else { model.inverse_kinematics(seed, tcp, grasp, 0.0) };
            let mut score = score_of(&at_grasp) - penalty;
            if best.as_ref().is_some_and(|b| score <= b.score) {
                continue; // the chains can only lower it
            }
            let (q_start, start_score) = chain(model, tcp, &at_grasp.q, grasp, &start);
            score = score.min(start_score - penalty);
            let (q_after, after_score) = chain_through(model, tcp, &at_grasp.q, grasp, request.after.iter().map(|m| m * grasp));
            score = score.min(after_score - penalty);
            if best.as_ref().is_none_or(|b| score > b.score) {
                *best = Some(GraspPlan { grasp: *grasp, q_start, q_grasp: at_grasp.q, q_after, score, variant, flipped, nominal_score: f64::NAN });
            }
        }
    };
    let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let mut best = None;
    for flipped in [false, true] {
        let grasp = if flipped { request.grasp * flip } else { request.grasp };
        evaluate(&grasp, 0.0, None, flipped, &mut best);
    }
    let nominal_score = best.as_ref().map_or(f64::NEG_INFINITY, |b: &GraspPlan| b.score);
    if nominal_score < request.min_margin {
        for (i, (v, penalty)) in request.variants.iter().enumerate() {
            for flipped in [false, true] {
                let grasp = if flipped { request.grasp * v * flip } else { request.grasp * v };
                evaluate(&grasp, *penalty, Some(i), flipped, &mut best);
            }
        }
    }
    GraspPlan { nominal_score, ..best.expect("at least one seed") }
}
