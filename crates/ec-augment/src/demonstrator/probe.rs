//! Physics probes: from the grasp, a wrong way to open (or a sideways push on the grasp).

use ec_control::{Control, Controller, EeCommand, Event, FollowSetpoint, MinJerkPose, Plant, RunError};
use nalgebra::{Isometry3, Translation3, Vector3, Vector6};

use super::grasp::{pull_axis, Grasped, GRASP_FORCE};
use super::rig::{drive, hold, DemoCommand, DemoState, Hand, MechanismTruth, Observer, OnHand, Rig};

/// A wrong way to open (or a test of the grasp).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Probe {
    /// Lock: push the knob along the slide with [`PROBE_SLIDE_FORCE`] before lifting it.
    SlideBeforeLift,
    /// Lock: lift well past the junction without any sideways force, then push along the slide
    /// with [`PROBE_SLIDE_FORCE`].
    LiftWithoutSideForce,
    /// Drawer: pull without turning the handle.
    PullBeforeTurn,
    /// Any mechanism: from the grasp, push sideways with [`SIDE_PUSH_FORCE`] — along the grasp
    /// frame's ±x (across the fingers' faces, the direction a grasp slips in) and ±y (the closing
    /// direction) in turn, 0.6 s each, ramped in 0.2 s.
    SidePush,
}

/// The sideways push of [`Probe::SidePush`] (N).
pub const SIDE_PUSH_FORCE: f64 = 5.0;
/// How hard the lock probes push the knob along the slide (N): 20× what carries a free knob along
/// the channel (return spring ≤ 0.8 N over the travel, 0.2 N friction), and well inside what the
/// 40 N grasp holds along its closing direction (up to 80 N before the leading finger lets go).
pub const PROBE_SLIDE_FORCE: f64 = 20.0;

/// What a probe saw: the truth after its first motion and at the end.
#[derive(Debug, Clone, Copy)]
pub struct ProbeOutcome {
    pub after_first_motion: MechanismTruth,
    pub end: MechanismTruth,
    /// [`Probe::SidePush`]: the smallest, over the push directions, of the mean rise of the force
    /// the hand applied along the push while at full strength (N); zero for the other probes.
    pub push_force: f64,
}

/// Runs `probe` from the grasp.
pub fn probe<'m, R: Rig>(
    hand: &mut Hand<'m, R>,
    grasped: &Grasped,
    probe: Probe,
    observer: &mut dyn Observer<Hand<'m, R>>,
) -> super::rig::DemoResult<ProbeOutcome, R::Error> {
    let grasp = grasped.grasp;
    let truth = hand.inner().truth();
    let slide_axis = truth.base_pose.rotation * Vector3::x();
    let shifted = |pose: &Isometry3<f64>, d: Vector3<f64>| Isometry3::from_parts(Translation3::from(pose.translation.vector + d), pose.rotation);
    let (after_first_motion, end, push_force) = match probe {
        Probe::SlideBeforeLift => {
            let (_, pushed) = push(hand, &grasp, &slide_axis, PROBE_SLIDE_FORCE, observer)?;
            (pushed, pushed, 0.0)
        }
        Probe::LiftWithoutSideForce => {
            let up = shifted(&grasp, Vector3::z() * (truth.travels[0] + 0.02));
            move_to(hand, &up, 0.03, observer)?;
            hold(hand, &up, 0.3, 0.0, GRASP_FORCE, observer)?;
            let first = hand.inner().truth();
            let (_, pushed) = push(hand, &up, &slide_axis, PROBE_SLIDE_FORCE, observer)?;
            (first, pushed, 0.0)
        }
        Probe::PullBeforeTurn => {
            // 3 cm against the stiff impedance is a ~45 N pull: hard, but within the grasp's friction.
            let out = shifted(&grasp, pull_axis(&truth).into_inner() * 0.03);
            move_to(hand, &out, 0.04, observer)?;
            hold(hand, &out, 0.3, 0.0, GRASP_FORCE, observer)?;
            let first = hand.inner().truth();
            (first, first, 0.0)
        }
        Probe::SidePush => {
            let mut weakest = f64::INFINITY;
            let mut first = None;
            for axis in [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y()] {
                let direction = grasp.rotation * axis;
                weakest = weakest.min(push(hand, &grasp, &direction, SIDE_PUSH_FORCE, observer)?.0);
                first.get_or_insert(hand.inner().truth());
            }
            (first.expect("four pushes"), hand.inner().truth(), weakest)
        }
    };
    Ok(ProbeOutcome { after_first_motion, end, push_force })
}

/// A minimum-jerk move of the set point to `goal` (no force).
fn move_to<'m, R: Rig>(hand: &mut Hand<'m, R>, goal: &Isometry3<f64>, speed: f64, observer: &mut dyn Observer<Hand<'m, R>>) -> Result<(), RunError<R::Error>> {
    let trajectory = MinJerkPose::new(hand.state().pose, *goal, speed, 0.8);
    let path = ec_control::min_jerk_path(trajectory, Vector3::zeros(), |_| Vector6::zeros());
    drive(hand, &mut OnHand(FollowSetpoint::new(trajectory.duration(), 0.0, GRASP_FORCE, path)), trajectory.duration() + 1.0, observer).map(|_| ())
}

/// Pushes along `direction` with `force` (N, feed-forward, ramped up and down in 0.2 s, 0.6 s at
/// full strength), holding the set point `at` across it, then holds `at` for 0.3 s. Returns how
/// much the force the hand applies along `direction` (from the wrist sensor) rose at full strength
/// over what it was just before (holding a grasp may already load the part a little: the set point
/// is not exactly where the mechanism holds the part), and the truth at the end of full strength.
fn push<'m, R: Rig>(
    hand: &mut Hand<'m, R>,
    at: &Isometry3<f64>,
    direction: &Vector3<f64>,
    force: f64,
    observer: &mut dyn Observer<Hand<'m, R>>,
) -> Result<(f64, MechanismTruth), RunError<R::Error>> {
    let dt = hand.dt();
    let mut push = Push {
        at: *at,
        direction: *direction,
        force,
        ramp: (0.2 / dt).round() as u64,
        full: (0.6 / dt).round() as u64,
        index: 0,
        before: (0.0, 0),
        during: (0.0, 0),
        pushed: hand.inner().truth(),
    };
    let seconds = (push.total() + 10) as f64 * dt;
    drive(hand, &mut push, seconds, observer)?;
    hold(hand, at, 0.3, 0.0, GRASP_FORCE, observer)?;
    let (before, during) = (push.before.0 / push.before.1 as f64, push.during.0 / push.during.1 as f64);
    Ok((during - before, push.pushed))
}

/// The push of [`push`]: compliant along the push (the set point follows the hand along it),
/// stiff across it, so the part gets the whole push wherever the mechanism's play lets it go.
/// First 0.4 s without pushing, so that the set point's preload along the push is gone from the
/// reference (measured over its second half); then the ramped push, measured from a third into
/// full strength to its end. Each tick's measurement is of the state the tick's command produced.
struct Push {
    at: Isometry3<f64>,
    direction: Vector3<f64>,
    force: f64,
    ramp: u64,
    full: u64,
    /// Commands sent so far.
    index: u64,
    before: (f64, u64),
    during: (f64, u64),
    pushed: MechanismTruth,
}

impl Push {
    fn total(&self) -> u64 {
        2 * self.ramp + 2 * self.ramp + self.full
    }

    /// Accounts for the state produced by command `index`.
    fn measure(&mut self, index: u64, state: &DemoState) {
        let applied = state.ee.applied.fixed_rows::<3>(0).dot(&self.direction);
        if index < 2 * self.ramp {
            if index >= self.ramp {
                self.before.0 += applied;
                self.before.1 += 1;
            }
        } else {
            let k = index - 2 * self.ramp;
            // Past the transient.
            if k >= self.ramp + self.full / 3 && k < self.ramp + self.full {
                self.during.0 += applied;
                self.during.1 += 1;
                self.pushed = state.truth;
            }
        }
    }
}

impl Controller<DemoState, DemoCommand> for Push {
    fn tick(&mut self, state: &DemoState) -> Control<DemoCommand> {
        if self.index > 0 {
            self.measure(self.index - 1, state);
        }
        if self.index >= self.total() {
            return Control::Stop(Event::Reached);
        }
        let mut setpoint = self.at;
        setpoint.translation.vector += self.direction * (state.ee.pose.translation.vector - self.at.translation.vector).dot(&self.direction);
        let level = if self.index < 2 * self.ramp {
            0.0
        } else {
            let k = self.index - 2 * self.ramp;
            let (ramp, full) = (self.ramp, self.full);
            if k < ramp {
                k as f64 / ramp as f64
            } else if k < ramp + full {
                1.0
            } else {
                (2 * ramp + full - k) as f64 / ramp as f64
            }
        };
        let mut wrench = Vector6::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&(self.direction * self.force * level));
        self.index += 1;
        let ee = EeCommand { setpoint, twist: Vector6::zeros(), wrench, gripper_width: 0.0, gripper_force: GRASP_FORCE };
        Control::Command(DemoCommand { ee, posture: None })
    }
}
