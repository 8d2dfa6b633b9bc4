//! The trial judges: from the simulator's truth after a trial (never seen by the policy), success
//! or the first reason of a failure that applies. One reason enum per experiment; their names are
//! the strings of trial results and tables.

use ec_control::{Event, EventThresholds};
use serde::{Deserialize, Serialize};

use crate::demonstrator::{MechanismKind, MechanismTruth};

/// How a trial ended. `Errored`: a process died or the trial could not run; not counted in n.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Success,
    Failure,
    Errored,
}

/// A judge's verdict: success, or the reason of the failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict<R> {
    Success,
    Failure(R),
}

impl<R: Copy + Into<&'static str>> Verdict<R> {
    pub fn outcome(self) -> Outcome {
        match self {
            Verdict::Success => Outcome::Success,
            Verdict::Failure(_) => Outcome::Failure,
        }
    }

    /// The reason's name, as trial results write it.
    pub fn reason(self) -> Option<String> {
        match self {
            Verdict::Success => None,
            Verdict::Failure(r) => Some(r.into().to_string()),
        }
    }
}

macro_rules! reasons {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident => $text:literal,)* }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum $name {
            $($(#[$vmeta])* $variant,)*
        }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),*];

            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text,)*
                }
            }
        }

        impl From<$name> for &'static str {
            fn from(r: $name) -> &'static str {
                r.name()
            }
        }
    };
}

reasons! {
    /// Why an opening trial failed.
    OpenFailure {
        /// The knob or handle is no longer between both fingers.
        LostGrasp => "lost_grasp",
        /// The filtered force passed the limit by more than [`FORCE_LIMIT_MARGIN`], or the
        /// policy stopped on its force limit.
        ForceLimit => "force_limit",
        Timeout => "timeout",
        /// A lock's pin went past the junction (it missed the narrow passage).
        OvershootAboveChannel => "overshoot_above_channel",
        NotLiftedToChannel => "not_lifted_to_channel",
        StalledInChannel => "stalled_in_channel",
        /// A lock with a notch slid its travel, but its pin did not drop into the notch.
        NotInNotch => "not_in_notch",
        HandleNotReleased => "handle_not_released",
        NotPulled => "not_pulled",
        /// A drawer's pull ended on a constraint change (the force found a new constraint)
        /// before the drawer was open.
        PullEndedOnConstraintChange => "pull_ended_on_constraint_change",
        Stalled => "stalled",
    }
}

reasons! {
    /// Why a grasp trial failed: the visual grasp's own stops first, then the judge's.
    GraspFailure {
        Timeout => "timeout",
        /// No look found the knob or handle, search included.
        NothingDetected => "nothing_detected",
        /// The estimates stopped coming during the approach.
        LostTarget => "lost_target",
        /// The hand hit something (force limit) on the way.
        Collision => "collision",
        NotGrasped => "not_grasped",
        /// Farther than [`POSITION_TOLERANCE_M`] from the true grasp when closing started.
        PositionError => "position_error",
        /// Farther than [`YAW_TOLERANCE_RAD`] in yaw.
        WrongYaw => "wrong_yaw",
        /// A lock's knob did not rise [`LIFTED_M`].
        NotLifted => "not_lifted",
    }
}

/// An opening fails on force when the filtered force passes the force limit by this factor
/// (30 N → 33 N): short impacts while blocked may touch the limit itself.
pub const FORCE_LIMIT_MARGIN: f64 = 1.1;
/// A lock whose pin rose above the junction by more than this (m, beyond any channel's half
/// clearance) failed at the narrow passage, even if a later step brought it partly back.
pub const OVERSHOOT_M: f64 = 0.002;

/// What the opening judge looks at.
#[derive(Debug, Clone, Copy)]
pub struct OpenEvidence {
    /// The truth after the policy ran (one more watched step).
    pub truth: MechanismTruth,
    /// The largest first joint position seen (lock lift m, drawer handle rad).
    pub max_first_joint: f64,
    /// The peak of the filtered applied force (N).
    pub peak_force_n: f64,
    /// The event the policy stopped on, if it did not finish.
    pub aborted_by: Option<Event>,
    /// The trial's time limit ended it.
    pub timed_out: bool,
    /// The event that ended the policy's last step run.
    pub last_event: Option<Event>,
}

/// Judges a finished opening from truth.
pub fn judge_open(e: &OpenEvidence) -> Verdict<OpenFailure> {
    let truth = &e.truth;
    let limit = EventThresholds::default().force_limit_n;
    if !truth.grasped() {
        return Verdict::Failure(OpenFailure::LostGrasp);
    }
    if e.peak_force_n > FORCE_LIMIT_MARGIN * limit || e.aborted_by == Some(Event::ForceLimit) {
        return Verdict::Failure(OpenFailure::ForceLimit);
    }
    if truth.opened() {
        return Verdict::Success;
    }
    if e.timed_out || e.aborted_by == Some(Event::Timeout) {
        return Verdict::Failure(OpenFailure::Timeout);
    }
    let progress = truth.progress();
    Verdict::Failure(match truth.kind {
        MechanismKind::Lock if e.max_first_joint > truth.travels[0] + OVERSHOOT_M => OpenFailure::OvershootAboveChannel,
        MechanismKind::Lock if progress < 0.1 => OpenFailure::NotLiftedToChannel,
        MechanismKind::Lock if truth.slid() => OpenFailure::NotInNotch,
        MechanismKind::Lock => OpenFailure::StalledInChannel,
        MechanismKind::Drawer if progress < 0.05 && e.max_first_joint < truth.travels[0] => OpenFailure::HandleNotReleased,
        MechanismKind::Drawer if progress < 0.05 => OpenFailure::NotPulled,
        MechanismKind::Drawer if e.last_event == Some(Event::ConstraintChange) => OpenFailure::PullEndedOnConstraintChange,
        _ => OpenFailure::Stalled,
    })
}

/// A grasp counts as lifted when a lock's knob rose this much along its lift joint (m).
pub const LIFTED_M: f64 = 0.005;
/// A grasp farther than this from the true grasp pose fails (m): about half the depth of a knob
/// or handle bar.
pub const POSITION_TOLERANCE_M: f64 = 0.012;
/// 20°: the opening policy's adaptive controller turns a direction estimate 30° off onto the
/// mechanism's (measured in issue 6), so a grasp this far off still opens.
pub const YAW_TOLERANCE_RAD: f64 = 0.35;

/// What the grasp judge looks at.
#[derive(Debug, Clone, Copy)]
pub struct GraspEvidence {
    /// The visual grasp's own stop, if it stopped.
    pub loop_failure: Option<GraspFailure>,
    /// The truth after the lift.
    pub truth: MechanismTruth,
    /// How far a lock's knob rose (m).
    pub lifted_m: f64,
    /// When the gripper started closing: TCP vs the true grasp pose; `None` if it never closed.
    pub position_error_m: Option<f64>,
    pub yaw_error_deg: Option<f64>,
    pub timed_out: bool,
}

/// Success is the knob or handle between both fingers after the lift (a lock's knob lifted) with
/// the grasp where the demonstration grasped: within [`POSITION_TOLERANCE_M`] and
/// [`YAW_TOLERANCE_RAD`] of the true grasp pose when the gripper started closing, since the
/// opening policy's directions live in the grasp frame.
pub fn judge_grasp(e: &GraspEvidence) -> Verdict<GraspFailure> {
    if e.timed_out {
        return Verdict::Failure(GraspFailure::Timeout);
    }
    if let Some(reason) = e.loop_failure {
        return Verdict::Failure(reason);
    }
    Verdict::Failure(match (e.position_error_m, e.yaw_error_deg) {
        (None, _) | (_, None) => GraspFailure::NotGrasped,
        (Some(p), _) if p > POSITION_TOLERANCE_M => GraspFailure::PositionError,
        (_, Some(y)) if y > YAW_TOLERANCE_RAD.to_degrees() => GraspFailure::WrongYaw,
        _ if !e.truth.grasped() => GraspFailure::NotGrasped,
        _ if e.truth.kind == MechanismKind::Lock && e.lifted_m < LIFTED_M => GraspFailure::NotLifted,
        _ => return Verdict::Success,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lock 1 cm lifted into its channel with a slide of 0.1 m, both fingers on the knob.
    fn lock(slide: f64) -> MechanismTruth {
        MechanismTruth {
            kind: MechanismKind::Lock,
            joint_positions: [0.01, slide],
            travels: [0.01, 0.1],
            open_fraction: 0.9,
            finger_contacts: 3,
            ..MechanismTruth::default()
        }
    }

    fn drawer(handle: f64, pull: f64) -> MechanismTruth {
        MechanismTruth {
            kind: MechanismKind::Drawer,
            joint_positions: [handle, pull],
            travels: [0.8, 0.2],
            open_fraction: 0.8,
            finger_contacts: 3,
            ..MechanismTruth::default()
        }
    }

    fn open(truth: MechanismTruth) -> OpenEvidence {
        OpenEvidence { truth, max_first_joint: truth.joint_positions[0], peak_force_n: 10.0, aborted_by: None, timed_out: false, last_event: None }
    }

    #[test]
    fn an_opening_succeeds_at_ninety_percent_of_the_slide_and_not_below() {
        // 0.9 × 0.1 m is 0.09 m (plus a rounding ulp).
        assert_eq!(judge_open(&open(lock(0.0901))), Verdict::Success);
        assert_eq!(judge_open(&open(lock(0.089))), Verdict::Failure(OpenFailure::StalledInChannel));
        assert_eq!(judge_open(&open(drawer(0.9, 0.161))), Verdict::Success);
        assert_eq!(judge_open(&open(drawer(0.9, 0.159))), Verdict::Failure(OpenFailure::Stalled));
    }

    #[test]
    fn the_force_limit_fails_above_33_n_filtered() {
        let limit = EventThresholds::default().force_limit_n;
        assert_eq!(limit, 30.0);
        let at = |peak: f64| judge_open(&OpenEvidence { peak_force_n: peak, ..open(lock(0.1)) });
        assert_eq!(at(33.0), Verdict::Success);
        assert_eq!(at(33.01), Verdict::Failure(OpenFailure::ForceLimit));
        let aborted = OpenEvidence { aborted_by: Some(Event::ForceLimit), ..open(lock(0.1)) };
        assert_eq!(judge_open(&aborted), Verdict::Failure(OpenFailure::ForceLimit));
    }

    #[test]
    fn each_opening_reason() {
        let lost = MechanismTruth { finger_contacts: 1, ..lock(0.1) };
        assert_eq!(judge_open(&open(lost)), Verdict::Failure(OpenFailure::LostGrasp));
        // A lost grasp is named before the force and before success.
        assert_eq!(judge_open(&OpenEvidence { peak_force_n: 50.0, ..open(lost) }), Verdict::Failure(OpenFailure::LostGrasp));
        assert_eq!(judge_open(&OpenEvidence { timed_out: true, ..open(lock(0.05)) }), Verdict::Failure(OpenFailure::Timeout));
        assert_eq!(judge_open(&OpenEvidence { aborted_by: Some(Event::Timeout), ..open(lock(0.05)) }), Verdict::Failure(OpenFailure::Timeout));
        // Timed out but open: open counts.
        assert_eq!(judge_open(&OpenEvidence { timed_out: true, ..open(lock(0.1)) }), Verdict::Success);
        let overshot = OpenEvidence { max_first_joint: 0.0121, ..open(lock(0.05)) };
        assert_eq!(judge_open(&overshot), Verdict::Failure(OpenFailure::OvershootAboveChannel));
        let within = OpenEvidence { max_first_joint: 0.0119, ..open(lock(0.05)) };
        assert_eq!(judge_open(&within), Verdict::Failure(OpenFailure::StalledInChannel));
        assert_eq!(judge_open(&open(lock(0.009))), Verdict::Failure(OpenFailure::NotLiftedToChannel));
        assert_eq!(judge_open(&open(drawer(0.5, 0.0))), Verdict::Failure(OpenFailure::HandleNotReleased));
        assert_eq!(judge_open(&open(drawer(0.85, 0.0))), Verdict::Failure(OpenFailure::NotPulled));
        assert_eq!(judge_open(&open(drawer(0.85, 0.1))), Verdict::Failure(OpenFailure::Stalled));
        let changed = OpenEvidence { last_event: Some(Event::ConstraintChange), ..open(drawer(0.85, 0.1)) };
        assert_eq!(judge_open(&changed), Verdict::Failure(OpenFailure::PullEndedOnConstraintChange));
        // Open is open, whatever ended the last step.
        assert_eq!(judge_open(&OpenEvidence { last_event: Some(Event::ConstraintChange), ..open(drawer(0.9, 0.17)) }), Verdict::Success);
    }

    #[test]
    fn a_lock_with_a_notch_is_open_only_with_its_pin_in_the_notch() {
        // Junction at 10 mm of lift, a 6 mm notch: in it at 10 − 0.75 × 6 = 5.5 mm or lower.
        let notched = |lift: f64, slide: f64| MechanismTruth { joint_positions: [lift, slide], notch_depth: 0.006, ..lock(slide) };
        assert_eq!(judge_open(&open(notched(0.0045, 0.1))), Verdict::Success);
        assert_eq!(judge_open(&open(notched(0.0054, 0.1))), Verdict::Success);
        assert_eq!(judge_open(&open(notched(0.0057, 0.1))), Verdict::Failure(OpenFailure::NotInNotch));
        assert_eq!(judge_open(&open(notched(0.01, 0.1))), Verdict::Failure(OpenFailure::NotInNotch));
        // Not slid far enough stays "stalled in the channel"; without a notch the slide decides.
        assert_eq!(judge_open(&open(notched(0.01, 0.05))), Verdict::Failure(OpenFailure::StalledInChannel));
        assert_eq!(judge_open(&open(lock(0.1))), Verdict::Success);
    }

    fn grasped(truth: MechanismTruth) -> GraspEvidence {
        GraspEvidence { loop_failure: None, truth, lifted_m: 0.01, position_error_m: Some(0.004), yaw_error_deg: Some(2.0), timed_out: false }
    }

    #[test]
    fn a_grasp_succeeds_within_12_mm_and_20_degrees() {
        assert_eq!(judge_grasp(&grasped(lock(0.0))), Verdict::Success);
        let at = |p: f64, y: f64| judge_grasp(&GraspEvidence { position_error_m: Some(p), yaw_error_deg: Some(y), ..grasped(lock(0.0)) });
        assert_eq!(at(0.012, 20.0), Verdict::Success);
        assert_eq!(at(0.0121, 2.0), Verdict::Failure(GraspFailure::PositionError));
        assert_eq!(at(0.004, 20.06), Verdict::Failure(GraspFailure::WrongYaw));
    }

    #[test]
    fn each_grasp_reason() {
        let e = grasped(lock(0.0));
        assert_eq!(judge_grasp(&GraspEvidence { timed_out: true, ..e }), Verdict::Failure(GraspFailure::Timeout));
        for stop in [GraspFailure::NothingDetected, GraspFailure::LostTarget, GraspFailure::Collision] {
            assert_eq!(judge_grasp(&GraspEvidence { loop_failure: Some(stop), ..e }), Verdict::Failure(stop));
        }
        assert_eq!(judge_grasp(&GraspEvidence { position_error_m: None, ..e }), Verdict::Failure(GraspFailure::NotGrasped));
        let one_finger = GraspEvidence { truth: MechanismTruth { finger_contacts: 2, ..lock(0.0) }, ..e };
        assert_eq!(judge_grasp(&one_finger), Verdict::Failure(GraspFailure::NotGrasped));
        assert_eq!(judge_grasp(&GraspEvidence { lifted_m: 0.0049, ..e }), Verdict::Failure(GraspFailure::NotLifted));
        // A drawer's handle is not lifted.
        assert_eq!(judge_grasp(&GraspEvidence { lifted_m: 0.0, ..grasped(drawer(0.0, 0.0)) }), Verdict::Success);
    }

    #[test]
    fn reasons_serialise_to_their_names() {
        for r in OpenFailure::ALL {
            assert_eq!(serde_json::to_value(r).unwrap(), r.name());
        }
        for r in GraspFailure::ALL {
            assert_eq!(serde_json::to_value(r).unwrap(), r.name());
        }
        assert_eq!(serde_json::to_value(Outcome::Errored).unwrap(), "errored");
        assert_eq!(Verdict::<GraspFailure>::Failure(GraspFailure::WrongYaw).reason().as_deref(), Some("wrong_yaw"));
        assert_eq!(Verdict::<GraspFailure>::Success.outcome(), Outcome::Success);
    }
}
