//! Opening strategies: set points servoed on the mechanism's true joints, with the person's
//! inconsistent force on top.

use ec_control::{Control, Controller, EeCommand, Event, JointVector, Plant, RunError};
use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use rand::Rng;

use super::force::InconsistentForce;
use super::grasp::{pull_axis, Grasped, GRASP_FORCE, PLANNED_TURN_MARGIN, PULL_FRACTION};
use super::rig::{drive, hold, DemoCommand, DemoState, Hand, Marker, MechanismKind, MechanismTruth, Observer, Rig};

/// What a servo's update answers each tick.
pub(crate) enum Next {
    /// Command the set point with this force (N, base frame, applied by the robot).
    Go(Vector3<f64>),
    /// The same, and steer the redundancy toward this posture.
    Steer(Vector3<f64>, JointVector),
    /// Command the set point with this force, then stop.
    Last(Vector3<f64>),
    /// Stop now.
    Stop,
}

impl Next {
    /// [`Next::Last`] once `done`, [`Next::Go`] until then.
    fn go_until(done: bool, force: Vector3<f64>) -> Self {
        if done {
            Next::Last(force)
        } else {
            Next::Go(force)
        }
    }
}

/// A set point moved each tick by `update` from the demonstrator's state (truth included); ends
/// with [`Event::Reached`] when `update` says so (the loop's tick limit bounds it otherwise).
pub(crate) struct Servo<U> {
    pub setpoint: Isometry3<f64>,
    update: U,
    stop_next: bool,
}

impl<U: FnMut(&DemoState, &mut Isometry3<f64>) -> Next> Servo<U> {
    pub fn new(setpoint: Isometry3<f64>, update: U) -> Self {
        Self { setpoint, update, stop_next: false }
    }
}

impl<U: FnMut(&DemoState, &mut Isometry3<f64>) -> Next> Controller<DemoState, DemoCommand> for Servo<U> {
    fn tick(&mut self, state: &DemoState) -> Control<DemoCommand> {
        if self.stop_next {
            return Control::Stop(Event::Reached);
        }
        let (force, posture) = match (self.update)(state, &mut self.setpoint) {
            Next::Stop => return Control::Stop(Event::Reached),
            Next::Last(force) => {
                self.stop_next = true;
                (force, None)
            }
            Next::Go(force) => (force, None),
            Next::Steer(force, posture) => (force, Some(posture)),
        };
        let mut wrench = Vector6::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&force);
        let ee = EeCommand { setpoint: self.setpoint, twist: Vector6::zeros(), wrench, gripper_width: 0.0, gripper_force: GRASP_FORCE };
        Control::Command(DemoCommand { ee, posture })
    }
}

/// Opens the grasped mechanism the way a person who knows it would, with a seeded person's
/// force; [`Marker::OpeningDone`] if it opened. Returns whether it did.
pub fn open<'m, R: Rig>(
    hand: &mut Hand<'m, R>,
    grasped: &Grasped,
    rng: &mut impl Rng,
    observer: &mut dyn Observer<Hand<'m, R>>,
) -> super::rig::DemoResult<bool, R::Error> {
    let force = InconsistentForce::new(rng);
    let push = [sideways_push(rng), sideways_push(rng)];
    let opening = Opening { grasped, truth: hand.inner().truth(), dt: hand.dt(), t0: hand.state().time, force, push };
    let opened = match opening.truth.kind {
        MechanismKind::Lock => open_lock(hand, &opening, rng, observer)?,
        _ => open_drawer(hand, &opening, rng, observer)?,
    };
    if opened {
        observer.marker(hand, Marker::OpeningDone).map_err(RunError::Interrupted)?;
    }
    Ok(opened)
}

type Run<T, E> = Result<T, RunError<E>>;

/// The person's steady push across a motion (N): either sign, 0.4–2 N — what a hand leaning a
/// little to one side adds. A seeded quantity of the person, not of the mechanism, so that a
/// demonstration's mean force across the motion says nothing of where the constraint lies.
pub const SIDEWAYS_PUSH_N: std::ops::Range<f64> = 0.4..2.0;

fn sideways_push(rng: &mut impl Rng) -> f64 {
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    sign * rng.random_range(SIDEWAYS_PUSH_N)
}

/// What both strategies start from: the grasp, the truth and the time when the opening began,
/// the period, and the person's force.
struct Opening<'g> {
    grasped: &'g Grasped,
    truth: MechanismTruth,
    dt: f64,
    t0: f64,
    force: InconsistentForce,
    /// The person's push across the first and the second motion (N, signed along the axis each
    /// strategy names: a lock's lift along the slide, its slide vertically; a drawer's turn and
    /// pull horizontally across the pull).
    push: [f64; 2],
}

impl Opening<'_> {
    /// The person's force at the demonstrator's state `s`.
    fn force(&self, s: &DemoState) -> Vector3<f64> {
        self.force.at(s.ee.time - self.t0)
    }

    /// The person's force during motion `i` (0 or 1), with its push along `across`.
    fn force_across(&self, s: &DemoState, i: usize, across: &Vector3<f64>) -> Vector3<f64> {
        self.force(s) + across * self.push[i]
    }
}

/// Lift to the junction (servoing on the true lift), slide along the channel, let the knob drop
/// into the notch if there is one.
fn open_lock<'m, R: Rig>(hand: &mut Hand<'m, R>, opening: &Opening, rng: &mut impl Rng, observer: &mut dyn Observer<Hand<'m, R>>) -> Run<bool, R::Error> {
    let Opening { grasped, truth, dt, .. } = *opening;
    let slide_axis = truth.base_pose.rotation * Vector3::x();
    let (lift_target, travel) = (truth.travels[0], truth.travels[1]);
    // Lift: raise the set point until the pin is at the junction, then hold it there.
    let lift_speed = rng.random_range(0.015..0.03);
    let mut settled = 0;
    let mut lift = Servo::new(grasped.grasp, |s: &DemoState, setpoint: &mut Isometry3<f64>| {
        let error = lift_target - s.truth.joint_positions[0];
        setpoint.translation.vector.z += (error * 4.0).clamp(-lift_speed, lift_speed) * dt;
        settled = if error.abs() < 0.0002 { settled + 1 } else { 0 };
        Next::go_until(settled > 100, opening.force_across(s, 0, &slide_axis))
    });
    drive(hand, &mut lift, 6.0, observer)?;
    // Slide, keeping the pin on the channel axis with the same servo.
    let slide_speed = rng.random_range(0.02..0.04);
    let mut at_end = 0;
    let mut slide = Servo::new(lift.setpoint, |s: &DemoState, setpoint: &mut Isometry3<f64>| {
        let lift_error = lift_target - s.truth.joint_positions[0];
        setpoint.translation.vector.z += (lift_error * 4.0).clamp(-0.01, 0.01) * dt;
        let remaining = travel - s.truth.joint_positions[1];
        setpoint.translation.vector += slide_axis * (remaining * 3.0).clamp(-slide_speed, slide_speed) * dt;
        // At the end and settled there (the hand too), before letting the knob drop.
        at_end = if remaining < 0.0002 { at_end + 1 } else { 0 };
        Next::go_until(at_end > 250, opening.force_across(s, 1, &Vector3::z()))
    });
    drive(hand, &mut slide, 8.0, observer)?;
    // Let the knob drop into the notch (if any): keep the slide servo on the channel end and lower
    // until the hand feels the notch floor (or the channel floor) push back.
    let mut stepped = false;
    let mut drop = Servo::new(slide.setpoint, |s: &DemoState, setpoint: &mut Isometry3<f64>| {
        let pushed_up = -s.ee.applied[2];
        if std::mem::replace(&mut stepped, true) && pushed_up > 1.5 {
            return Next::Stop;
        }
        setpoint.translation.vector.z -= 0.01 * dt;
        let remaining = travel - s.truth.joint_positions[1];
        setpoint.translation.vector += slide_axis * (remaining * 3.0).clamp(-0.01, 0.01) * dt;
        Next::Go(opening.force(s))
    });
    drive(hand, &mut drop, 1.5, observer)?;
    hold(hand, &drop.setpoint, 0.3, 0.0, GRASP_FORCE, observer)?;
    Ok(hand.inner().truth().opened())
}

/// Turn the handle past its release angle (about its axis), then pull along the slide.
fn open_drawer<'m, R: Rig>(hand: &mut Hand<'m, R>, opening: &Opening, rng: &mut impl Rng, observer: &mut dyn Observer<Hand<'m, R>>) -> Run<bool, R::Error> {
    let Opening { grasped, truth, dt, .. } = *opening;
    // The handle joint turns about the cabinet's −x axis, the pull direction.
    let axis = pull_axis(&truth);
    let into = -axis.into_inner();
    let (release, travel) = (truth.travels[0], truth.travels[1]);
    let pivot = truth.grasp_pose.translation.vector;
    let lateral = Vector3::z().cross(&axis).try_normalize(1e-9).unwrap_or_else(Vector3::y);
    let turn_speed: f64 = rng.random_range(0.4..0.7);
    // Steer the arm's redundancy along the plan: from the grasp configuration toward the planned
    // turned one as the handle turns, then toward the pulled one as the drawer slides (a posture
    // set far from the arm at once pulls the hand off the handle through the nullspace's leak).
    let plan = &grasped.plan;
    let (q_turned, q_pulled) = (plan.q_after.first().copied(), plan.q_after.get(1).copied());
    let planned_turn = release + PLANNED_TURN_MARGIN;
    let along = |from: JointVector, to: JointVector, s: f64| from + (to - from) * s.clamp(0.0, 1.0);
    let at_grasp = hand.inner().state().q;
    let mut turn = Servo::new(grasped.grasp, |s: &DemoState, setpoint: &mut Isometry3<f64>| {
        let remaining = release + 0.12 - s.truth.joint_positions[0];
        if remaining < 0.0 {
            return Next::Stop;
        }
        // About the handle's axis through its pivot (the TCP sits on it unless the grasp is deeper).
        let step = UnitQuaternion::from_axis_angle(&axis, turn_speed.min(remaining * 4.0 + 0.05) * dt);
        setpoint.translation.vector = pivot + step * (setpoint.translation.vector - pivot);
        setpoint.rotation = step * setpoint.rotation;
        // Knowing the catch, the demonstrator does not pull while turning.
        let noise = opening.force_across(s, 0, &lateral);
        let noise = noise - into * noise.dot(&into).min(0.0);
        match q_turned {
            Some(q) => Next::Steer(noise, along(at_grasp, q, s.truth.joint_positions[0] / planned_turn)),
            None => Next::Go(noise),
        }
    });
    drive(hand, &mut turn, 6.0, observer)?;
    let at_turn = hand.inner().state().q;
    let pull_speed: f64 = rng.random_range(0.04..0.07);
    let mut pull = Servo::new(turn.setpoint, |s: &DemoState, setpoint: &mut Isometry3<f64>| {
        let remaining = PULL_FRACTION * travel - s.truth.joint_positions[1];
        if remaining < 0.0 {
            return Next::Stop;
        }
        setpoint.translation.vector += axis.into_inner() * pull_speed.min(remaining * 3.0 + 0.005) * dt;
        let f = opening.force_across(s, 1, &lateral);
        match q_pulled {
            Some(q) => Next::Steer(f, along(at_turn, q, s.truth.joint_positions[1] / (PULL_FRACTION * travel))),
            None => Next::Go(f),
        }
    });
    drive(hand, &mut pull, 10.0, observer)?;
    hold(hand, &pull.setpoint, 0.3, 0.0, GRASP_FORCE, observer)?;
    Ok(hand.inner().truth().opened())
}
