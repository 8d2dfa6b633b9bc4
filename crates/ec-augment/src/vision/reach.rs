//! Which grasp of the ones that hold the part alike the arm servos to: the one its joints reach
//! with room to their limits.

use ec_control::half_turn::half_turned;
use ec_control::{symmetric_goal, ArmReach, EePlant, IkSolution};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

/// A grasp's turn is chosen again when its estimate has moved this far (m, rad).
const AIM_AGAIN: (f64, f64) = (0.01, 0.05);
/// The turns (rad) about the finger axis a bar may be grasped with, least first. A cabinet 3–4 cm
/// to the side and turned 0.15 rad away needed 0.6 (drawer 1: 3 of 50 trials stalled on joint 5
/// with ±0.45 at most).
const BAR_TURNS: [f64; 11] = [0.0, 0.15, -0.15, 0.3, -0.3, 0.45, -0.45, 0.6, -0.6, 0.75, -0.75];
/// A grasp whose joints keep this far (rad) from every limit needs no other turn.
const GOOD_MARGIN: f64 = 0.15;

/// What was chosen for the current target.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Aim {
    /// The estimate a bar's turn was last chosen for, and the turn.
    bar_turn: Option<(Isometry3<f64>, f64)>,
    /// A knob's grasp, chosen once per target (while the hand turns, the nearer twin changes):
    /// `Some(None)` the usual, `Some(Some(goal))` the twin of each estimate nearest `goal`.
    knob: Option<Option<UnitQuaternion<f64>>>,
}

/// The grasp to servo to for `estimate` (base frame), with the arm's posture aimed at its joints,
/// and whether the servo must aim at exactly it (not at the nearer of it and its half turn).
///
/// A bar is held as well turned about the finger axis (the pads stay on its faces), and a level
/// hand at a drawer's handle is near the Panda's reach: a handle 13–17 cm to the side of the
/// demonstrated one could not be reached with the demonstrated approach from the arm's branch
/// (joint 5 at its limit; 5 of 50 drawer 1 trials pushed into the cabinet). So of the turns in
/// [`BAR_TURNS`] the least that the arm reaches from its joints with [`GOOD_MARGIN`] to the
/// limits wins, else the one with the most. Each turn is judged for the symmetric twin the servo
/// will turn to, the nearer the hand (the posture aimed at the other twin's joints pulls the wrist
/// the other way); chosen again once the estimate has moved by [`AIM_AGAIN`].
///
/// A knob keeps its grasp (and the observation's joints as posture), unless the twin nearer the
/// hand leaves the joints under [`GOOD_MARGIN`] and its half turn leaves more: then the servo
/// turns the hand to that one. A search that wound the wrist (joint 7 at 2.7 of its 2.9 rad after a
/// tour to the table's side) otherwise drove it into its limit, the hand tilted and hit the lock
/// (the n = 50 search row: 12 collisions and 4 failed lifts, all with joint 7 at its limit).
pub(super) fn reachable<P: EePlant + ArmReach>(plant: &mut P, bar: bool, aim: &mut Aim, estimate: &Isometry3<f64>) -> (Isometry3<f64>, bool) {
    let hand = plant.state().pose.rotation;
    let twin = |grasp: &Isometry3<f64>| Isometry3::from_parts(grasp.translation, symmetric_goal(&hand, &grasp.rotation, None));
    if !bar {
        let knob = *aim.knob.get_or_insert_with(|| {
            let near = twin(estimate);
            let far = Isometry3::from_parts(near.translation, half_turned(&near.rotation));
            let margin = |s: &Option<IkSolution>| s.as_ref().map_or(f64::NEG_INFINITY, |s| s.limit_margin);
            let (near_ik, far_ik) = (plant.joints_for(&near), plant.joints_for(&far));
            let flip = margin(&near_ik) < GOOD_MARGIN && margin(&far_ik) > margin(&near_ik);
            let solution = far_ik.filter(|_| flip)?;
            plant.aim_posture(solution.q);
            Some(far.rotation)
        });
        return match knob {
            Some(goal) => (Isometry3::from_parts(estimate.translation, symmetric_goal(&goal, &estimate.rotation, None)), true),
            None => (*estimate, false),
        };
    }
    let moved = |(last, _): &(Isometry3<f64>, f64)| {
        (last.translation.vector - estimate.translation.vector).norm() > AIM_AGAIN.0 || last.rotation.angle_to(&estimate.rotation) > AIM_AGAIN.1
    };
    let turned = |turn: f64| estimate * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), turn);
    if let Some((_, turn)) = aim.bar_turn.filter(|a| !moved(a)) {
        return (turned(turn), false);
    }
    let mut best: Option<(f64, IkSolution)> = None;
    for turn in BAR_TURNS {
        let Some(solution) = plant.joints_for(&twin(&turned(turn))) else { continue };
        if best.as_ref().is_none_or(|(_, b)| solution.limit_margin > b.limit_margin) {
            let good = solution.limit_margin >= GOOD_MARGIN;
            best = Some((turn, solution));
            if good {
                break;
            }
        }
    }
    let turn = match best {
        Some((turn, solution)) => {
            plant.aim_posture(solution.q);
            turn
        }
        None => 0.0,
    };
    aim.bar_turn = Some((*estimate, turn));
    (turned(turn), false)
}
