//! Which grasp of the ones that hold the part alike the arm servos to: the one its joints reach
//! with room to their limits.

use ec_control::half_turn::half_turned;
use ec_control::{symmetric_goal, ArmReach, EePlant, IkSolution, JointVector};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::moves::above;
use crate::policy::{canonical_grasp_frame, PlannedMotion};

/// A grasp's turn is chosen again when its estimate has moved this far (m, rad).
const AIM_AGAIN: (f64, f64) = (0.01, 0.05);
/// The turns (rad) about the finger axis a bar may be grasped with, least first. A cabinet 3–4 cm
/// to the side and turned 0.15 rad away needed 0.6 (drawer 1: 3 of 50 trials stalled on joint 5
/// with ±0.45 at most).
const BAR_TURNS: [f64; 11] = [0.0, 0.15, -0.15, 0.3, -0.3, 0.45, -0.45, 0.6, -0.6, 0.75, -0.75];
/// A grasp whose joints keep this far (rad) from every limit needs no other turn …
const GOOD_MARGIN: f64 = 0.15;
/// … when they keep this far through the opening after it too: the torque guard repels a joint
/// from 0.05 rad of its limit.
const OPENING_MARGIN: f64 = 0.1;
/// A bar's turn is the least that keeps this much: a part unseen may turn and pull farther than
/// the demonstrated one, where the plan cannot follow it (drawer 2's handle turns 70° against the
/// demonstrated 50°, its drawer slides 22 cm against 18: with [`GOOD_MARGIN`] the least turn
/// predicted 0.1 rad through the opening and 9 of 50 pulls stalled on the elbow's limit; with 0.2,
/// 5 stalled; with 0.25, 4 and 2 collisions on the way in).
const BAR_MARGIN: f64 = 0.2;

/// Another branch of the arm is moved to when it keeps this much more room (rad) through a bar's
/// grasp and opening than the arm's own branch, which keeps less than [`BAR_MARGIN`].
const BRANCH_GAIN: f64 = 0.1;
/// The most a move to another branch of the arm may take (s): joints swing by up to ~3 rad.
pub(super) const BRANCH_MOVE_S: f64 = 8.0;
/// The move to another branch sweeps the hand; it may not come nearer the part's face, along the
/// approach, than this share of the pre-grasp distance.
const BRANCH_SWEEP_CLEARANCE: f64 = 0.6;

/// What was chosen for the current target.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Aim {
    /// The estimate a bar's turn was last chosen for, the turn and the room it keeps (rad).
    bar_turn: Option<(Isometry3<f64>, f64, f64)>,
    /// A knob's grasp, chosen once per target (while the hand turns, the nearer twin changes):
    /// `Some(None)` the usual, `Some(Some(goal))` the twin of each estimate nearest `goal`.
    knob: Option<Option<UnitQuaternion<f64>>>,
}

impl Aim {
    /// The TCP's pose in the frame of the part's grasp as seen (`seen`, base frame), for a hand
    /// at `tcp` that holds the last chosen grasp: a bar held turned about the finger axis
    /// (identity for a bar held square and for a knob). The servo goes to the nearer of the
    /// turned grasp and its half turn about the approach, and turned back the half-turned one's
    /// way, the other's frame tilts by twice the turn (drawer 2: up to 1.5 rad; every handle held
    /// with a turn of 0.45 rad or more stuck at 0.2–0.3 rad), so of the two the one nearer `seen`
    /// is the hold.
    pub(super) fn held(&self, tcp: &Isometry3<f64>, seen: Option<&Isometry3<f64>>) -> Isometry3<f64> {
        let (Some((_, turn, _)), Some(seen)) = (self.bar_turn, seen) else { return Isometry3::identity() };
        let off = |held: &Isometry3<f64>| {
            let part = (tcp * held.inverse()).rotation;
            part.angle_to(&seen.rotation).min(half_turned(&part).angle_to(&seen.rotation))
        };
        let (square, back) = (held_by(turn), held_by(-turn));
        if off(&square) <= off(&back) {
            square
        } else {
            back
        }
    }
}

/// A bar held turned about the finger axis by `turn`, as deep as held square (the demonstrator's
/// 15 mm deeper hold put the TCP 10–13 mm off the seen grasp and the fingertips into the
/// drawer front: 3 collisions and 3 position errors in 20 drawer full tasks).
fn held_by(turn: f64) -> Isometry3<f64> {
    Isometry3::rotation(Vector3::y() * turn)
}

/// The grasp to servo to for `estimate` (base frame), with the arm's posture aimed at its joints,
/// and whether the servo must aim at exactly it (not at the nearer of it and its half turn).
///
/// A bar is held as well turned about the finger axis (the pads stay on its faces), and a level
/// hand at a drawer's handle is near the Panda's reach: a handle 13–17 cm to the side of the
/// demonstrated one could not be reached with the demonstrated approach from the arm's branch
/// (joint 5 at its limit; 5 of 50 drawer 1 trials pushed into the cabinet). So of the turns in
/// [`BAR_TURNS`] the least that the arm reaches from its joints with [`BAR_MARGIN`] to the
/// limits wins, else the one with the most. Each turn is judged for the symmetric twin the servo
/// will turn to, the nearer the hand (the posture aimed at the other twin's joints pulls the wrist
/// the other way); chosen again once the estimate has moved by [`AIM_AGAIN`].
///
/// A knob keeps its grasp (and the observation's joints as posture), unless the twin nearer the
/// hand leaves the joints under [`GOOD_MARGIN`] and its half turn leaves more: then the servo
/// turns the hand to that one. A search that wound the wrist (joint 7 at 2.7 of its 2.9 rad after a
/// tour to the table's side) otherwise drove it into its limit, the hand tilted and hit the lock
/// (the n = 50 search row: 12 collisions and 4 failed lifts, all with joint 7 at its limit).
pub(super) fn reachable<P: EePlant + ArmReach>(
    plant: &mut P,
    bar: bool,
    aim: &mut Aim,
    estimate: &Isometry3<f64>,
    opening: &[PlannedMotion],
) -> (Isometry3<f64>, bool) {
    let hand = plant.state().pose.rotation;
    let twin = |grasp: &Isometry3<f64>| twin_near(&hand, grasp);
    if !bar {
        let knob = *aim.knob.get_or_insert_with(|| {
            let near = twin(estimate);
            let far = Isometry3::from_parts(near.translation, half_turned(&near.rotation));
            let margin = |s: &Option<(f64, IkSolution)>| s.as_ref().map_or(f64::NEG_INFINITY, |s| s.0);
            let (near_ik, far_ik) = (holding(plant, &near, estimate, opening), holding(plant, &far, estimate, opening));
            let flip = margin(&near_ik) < GOOD_MARGIN && margin(&far_ik) > margin(&near_ik);
            let (_, solution) = far_ik.filter(|_| flip)?;
            plant.aim_posture(solution.q);
            Some(far.rotation)
        });
        return match knob {
            Some(goal) => (Isometry3::from_parts(estimate.translation, symmetric_goal(&goal, &estimate.rotation, None)), true),
            None => (*estimate, false),
        };
    }
    let moved = |(last, _, _): &(Isometry3<f64>, f64, f64)| {
        (last.translation.vector - estimate.translation.vector).norm() > AIM_AGAIN.0 || last.rotation.angle_to(&estimate.rotation) > AIM_AGAIN.1
    };
    let turned = |turn: f64| estimate * held_by(turn);
    if let Some((_, turn, _)) = aim.bar_turn.filter(|a| !moved(a)) {
        return (turned(turn), false);
    }
    let best = least_turn(|grasp| holding(plant, grasp, estimate, opening).into_iter().collect(), &twin, estimate);
    let (turn, margin) = match best {
        Some((turn, margin, solution)) => {
            plant.aim_posture(solution.q);
            (turn, margin)
        }
        None => (0.0, f64::NEG_INFINITY),
    };
    aim.bar_turn = Some((*estimate, turn, margin));
    (turned(turn), false)
}

/// Of `grasp` and its half turn about the approach, the one nearer a hand turned `hand`: the one
/// the servo turns to.
fn twin_near(hand: &UnitQuaternion<f64>, grasp: &Isometry3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(grasp.translation, symmetric_goal(hand, &grasp.rotation, None))
}

/// Of the turns in [`BAR_TURNS`], the least whose grasp of `estimate` (its `twin`) some joints
/// of `solve` hold with [`BAR_MARGIN`], else the one with the most room: the turn, the room and
/// the joints.
fn least_turn(
    solve: impl Fn(&Isometry3<f64>) -> Vec<(f64, IkSolution)>,
    twin: &impl Fn(&Isometry3<f64>) -> Isometry3<f64>,
    estimate: &Isometry3<f64>,
) -> Option<(f64, f64, IkSolution)> {
    let mut best: Option<(f64, f64, IkSolution)> = None;
    for turn in BAR_TURNS {
        for (margin, solution) in solve(&twin(&(estimate * held_by(turn)))) {
            if best.as_ref().is_none_or(|(_, b, _)| margin > *b) {
                best = Some((turn, margin, solution));
            }
        }
        if best.as_ref().is_some_and(|(_, b, _)| *b >= BAR_MARGIN) {
            break;
        }
    }
    best
}

/// Joints on another branch of the arm to move to at the pre-grasp pose, before descending to
/// the bar chosen by [`reachable`] (call that first): where the arm's own branch keeps less than
/// [`BAR_MARGIN`] through the grasp and the opening and another keeps [`BRANCH_GAIN`] more, the
/// joints on that branch at the pre-grasp pose, `pregrasp` m back along the approach. None for a
/// knob, where no branch does better, or where the joint-space move would bring the hand nearer
/// the part's face than [`BRANCH_SWEEP_CLEARANCE`] of `pregrasp`.
///
/// Drawer 2 (its handle turns 70° and its drawer slides 22 cm, the demonstrated 50° and 18 cm):
/// 5 of 50 pulls stalled with the elbow on its limit at the most turn the arm's branch could
/// take; with the move, 2. Judged at the first look instead (the part is still to be moved, the
/// hand 10–20 cm back, out of the other branch's reach), 2 of 6 moves ended in a collision or a
/// position error and 4 stalls stayed.
pub(super) fn other_branch<P: EePlant + ArmReach>(
    plant: &P,
    aim: &Aim,
    estimate: &Isometry3<f64>,
    opening: &[PlannedMotion],
    pregrasp: f64,
) -> Option<JointVector> {
    let (_, _, own) = aim.bar_turn?;
    if own >= BAR_MARGIN {
        return None;
    }
    let here = plant.state().pose;
    let twin = |grasp: &Isometry3<f64>| twin_near(&here.rotation, grasp);
    let solve = |grasp: &Isometry3<f64>| plant.joints_on_branches(grasp).into_iter().map(|s| (through(plant, &s, grasp, estimate, opening), s)).collect();
    let (turn, margin, solution) = least_turn(solve, &twin, estimate)?;
    if margin < own + BRANCH_GAIN {
        return None;
    }
    let grasp = twin(&(estimate * held_by(turn)));
    let (q, _) = plant.joints_toward(&solution.q, &grasp, &above(&grasp, pregrasp))?;
    let now = plant.joints();
    // The part's face is square to its approach as seen, whatever turn the hand holds it with.
    let approach = estimate.rotation * Vector3::z();
    let depth = |pose: &Isometry3<f64>| (pose.translation.vector - estimate.translation.vector).dot(&approach);
    let sweeps_near = (1..=20).any(|k| depth(&plant.pose_at(&now.lerp(&q, k as f64 / 20.0))) > -BRANCH_SWEEP_CLEARANCE * pregrasp);
    (!sweeps_near).then_some(q)
}

/// The joints that hold `grasp` and the margin they keep to the limits there and (less
/// [`OPENING_MARGIN`]'s allowance) through the `opening` the part is then made (read in the
/// canonical frame of `estimate`, the part's grasp as seen: a turn about the finger axis changes
/// how the bar is held, not where the drawer goes); None where the arm cannot reach `grasp`.
/// Judged at the grasp alone, 2 of 10 drawer 1 full tasks stalled on joint 5 during the handle's
/// turn or on joint 4 at the end of the pull.
fn holding<P: ArmReach>(plant: &P, grasp: &Isometry3<f64>, estimate: &Isometry3<f64>, opening: &[PlannedMotion]) -> Option<(f64, IkSolution)> {
    let solution = plant.joints_for(grasp)?;
    Some((through(plant, &solution, grasp, estimate, opening), solution))
}

/// [`holding`]'s margin for `solution`'s joints at `grasp`.
fn through<P: ArmReach>(plant: &P, solution: &IkSolution, grasp: &Isometry3<f64>, estimate: &Isometry3<f64>, opening: &[PlannedMotion]) -> f64 {
    let poses = PlannedMotion::poses_after(opening, &canonical_grasp_frame(estimate), grasp);
    let through = plant.margin_through(solution, grasp, &poses);
    solution.limit_margin.min(through + GOOD_MARGIN - OPENING_MARGIN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ec_control::testing::{FreeHand, Never};
    use ec_control::{EeCommand, EeState, Event, Interrupt, JointVector, Plant, RunError, RunLimits, RunOutcome};
    use nalgebra::Translation3;

    /// A hand whose joints keep `margin(turn)` to their limits when it holds the bar `seen` turned
    /// by `turn` about the finger axis (read from the approach axis, which either twin shares);
    /// another branch (its joints all 2.0) keeps `other` at every turn, and a move there passes
    /// the TCP through `sweep`.
    struct TurnedHand<F> {
        hand: FreeHand,
        seen: Isometry3<f64>,
        margin: F,
        aimed: Option<JointVector>,
        other: Option<f64>,
        sweep: Option<Isometry3<f64>>,
    }

    impl<F> Plant for TurnedHand<F> {
        type State = EeState;
        type Command = EeCommand;
        type Error = Never;
        fn state(&self) -> &EeState {
            self.hand.state()
        }
        fn step(&mut self, c: &EeCommand) -> Result<&EeState, Never> {
            self.hand.step(c)
        }
        fn dt(&self) -> f64 {
            self.hand.dt()
        }
    }

    impl<F: Fn(f64) -> f64> ArmReach for TurnedHand<F> {
        fn joints_for(&self, pose: &Isometry3<f64>) -> Option<IkSolution> {
            let approach = self.seen.rotation.inverse() * (pose.rotation * Vector3::z());
            let turn = approach.x.atan2(approach.z);
            let q = JointVector::from_element(turn);
            Some(IkSolution { q, position_error: 0.0, orientation_error: 0.0, limit_margin: (self.margin)(turn) })
        }
        fn margin_through(&self, start: &IkSolution, _from: &Isometry3<f64>, _poses: &[Isometry3<f64>]) -> f64 {
            start.limit_margin
        }
        fn aim_posture(&mut self, q: JointVector) {
            self.aimed = Some(q);
        }

        fn joints_on_branches(&self, _pose: &Isometry3<f64>) -> Vec<IkSolution> {
            let q = JointVector::from_element(2.0);
            self.other.map(|m| IkSolution { q, position_error: 0.0, orientation_error: 0.0, limit_margin: m }).into_iter().collect()
        }

        fn joints_toward(&self, start: &JointVector, _from: &Isometry3<f64>, _to: &Isometry3<f64>) -> Option<(JointVector, f64)> {
            Some((*start, f64::INFINITY))
        }

        fn joints(&self) -> JointVector {
            JointVector::zeros()
        }

        fn pose_at(&self, _q: &JointVector) -> Isometry3<f64> {
            self.sweep.unwrap_or(self.state().pose)
        }

        fn move_joints(
            &mut self,
            _q: JointVector,
            _gripper_width: f64,
            _limits: RunLimits,
            _each: &mut dyn FnMut(&Self) -> Result<(), Interrupt>,
        ) -> Result<RunOutcome, RunError<Never>> {
            Ok(RunOutcome { event: Event::Reached, ticks: 0 })
        }
    }

    fn level_bar() -> Isometry3<f64> {
        let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        Isometry3::from_parts(Translation3::new(0.55, 0.0, 0.27), level)
    }

    fn hand_before<F>(seen: Isometry3<f64>, margin: F) -> TurnedHand<F> {
        TurnedHand { hand: FreeHand::at(seen * Isometry3::translation(0.0, 0.0, -0.2)), seen, margin, aimed: None, other: None, sweep: None }
    }

    fn chosen_turn(margin: impl Fn(f64) -> f64) -> f64 {
        let seen = level_bar();
        let mut hand = hand_before(seen, margin);
        let mut aim = Aim::default();
        let (grasp, exact) = reachable(&mut hand, true, &mut aim, &seen, &[]);
        assert!(!exact);
        let (_, turn, _) = aim.bar_turn.expect("a bar's turn is chosen");
        // The servo goes to the bar turned so, with the posture aimed at those joints.
        assert!(grasp.rotation.angle_to(&(seen * held_by(turn)).rotation) < 1e-9);
        assert!((hand.aimed.expect("the posture is aimed")[0].abs() - turn.abs()).abs() < 1e-9);
        turn
    }

    #[test]
    fn a_bar_is_held_with_the_least_turn_that_keeps_room_for_a_longer_opening() {
        // 0.15 rad of room at the square grasp is not enough for an opening that goes farther
        // than planned; the least turn with BAR_MARGIN is taken.
        let margin = |turn: f64| {
            if turn.abs() < 0.2 {
                0.16
            } else if turn.abs() < 0.4 {
                BAR_MARGIN - 0.01
            } else {
                BAR_MARGIN + 0.02
            }
        };
        assert!((chosen_turn(margin).abs() - 0.45).abs() < 1e-9);
        // Where the square grasp keeps it, the bar is held square.
        assert_eq!(chosen_turn(|_| BAR_MARGIN + 0.1), 0.0);
        // Where no turn keeps it, the one with the most room.
        assert!((chosen_turn(|turn: f64| 0.1 - (turn.abs() - 0.6).abs() * 0.1).abs() - 0.6).abs() < 1e-9);
    }

    #[test]
    fn the_arm_moves_to_another_branch_only_for_room_its_own_lacks_and_clear_of_the_part() {
        let seen = level_bar();
        let moved_to = |own: f64, other: f64, sweep: Option<Isometry3<f64>>| {
            let mut hand = hand_before(seen, move |_| own);
            (hand.other, hand.sweep) = (Some(other), sweep);
            let mut aim = Aim::default();
            reachable(&mut hand, true, &mut aim, &seen, &[]);
            other_branch(&hand, &aim, &seen, &[], 0.1)
        };
        // The own branch keeps too little and the other enough more: the joints of the other.
        assert_eq!(moved_to(0.05, 0.3, None), Some(JointVector::from_element(2.0)));
        // Enough room on the own branch, or too little gained: the arm stays on it.
        assert_eq!(moved_to(BAR_MARGIN, 0.5, None), None);
        assert_eq!(moved_to(0.1, 0.1 + BRANCH_GAIN - 0.01, None), None);
        // A move that would sweep the hand to 3 cm before the part's face (of a 10 cm pre-grasp
        // distance) is not made; to 10 cm before it, it is.
        assert_eq!(moved_to(0.05, 0.3, Some(seen * Isometry3::translation(0.03, 0.0, -0.03))), None);
        assert!(moved_to(0.05, 0.3, Some(seen * Isometry3::translation(0.03, 0.0, -0.1))).is_some());
        // A knob is never moved for.
        let mut hand = hand_before(seen, |_| 0.0);
        hand.other = Some(1.0);
        let mut aim = Aim::default();
        reachable(&mut hand, false, &mut aim, &seen, &[]);
        assert_eq!(other_branch(&hand, &aim, &seen, &[], 0.1), None);
    }

    #[test]
    fn a_bar_held_turned_is_turned_back_to_the_grasp_as_seen_for_either_twin() {
        let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let seen = Isometry3::from_parts(Translation3::new(0.6, 0.05, 0.26), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.5) * level);
        let half = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        let off_seen = |part: &Isometry3<f64>| canonical_grasp_frame(part).rotation.angle_to(&canonical_grasp_frame(&seen).rotation);
        for turn in [0.45, -0.75] {
            let aim = Aim { bar_turn: Some((seen, turn, 0.0)), knob: None };
            for tcp in [seen * held_by(turn), seen * held_by(turn) * half] {
                let held = aim.held(&tcp, Some(&seen));
                assert!(off_seen(&(tcp * held.inverse())) < 1e-9, "turn {turn}");
            }
            // Turned back the one way for the half-turned twin, the frame tilts by twice the turn.
            let twin = seen * held_by(turn) * half;
            assert!((off_seen(&(twin * held_by(turn).inverse())) - 2.0 * turn.abs()).abs() < 1e-9);
        }
        // Held square, or nothing seen: the TCP is the part's grasp.
        let square = Aim { bar_turn: Some((seen, 0.0, 0.0)), knob: None };
        assert_eq!(square.held(&seen, Some(&seen)), Isometry3::identity());
        assert_eq!(Aim::default().held(&seen, Some(&seen)), Isometry3::identity());
        assert_eq!(Aim { bar_turn: Some((seen, 0.3, 0.0)), knob: None }.held(&seen, None), Isometry3::identity());
    }
}
