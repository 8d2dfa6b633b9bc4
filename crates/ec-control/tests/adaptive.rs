//! The adaptive compliant controller and its events on the pure-Rust test plants.

use ec_control::gentle::GentleParams;
use ec_control::testing::{PassageGeometry, PassagePlant, PrismaticPlant, RevolutePlant};
use ec_control::{run_quiet, AdaptiveCompliant, AdaptiveGains, AdaptiveTask, Direction, Event, EventThresholds, Plant, RunLimits};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn task(motion: Option<Direction>, speed: f64, force: Option<Direction>, magnitude: f64) -> AdaptiveTask {
    AdaptiveTask {
        motion,
        speed,
        force,
        force_magnitude: magnitude,
        max_length: 1.0,
        max_duration: 20.0,
        thresholds: EventThresholds::default(),
        gripper_width: 0.0,
        gripper_force: 40.0,
    }
}

fn origin() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(0.5, 0.1, 0.2), UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3))
}

#[test]
fn direction_estimate_converges_from_30_degrees_off_within_5_cm() {
    let axis = Vector3::new(0.3, -0.8, 0.2).normalize();
    // An initial estimate 30° away from the true axis.
    let perpendicular = axis.cross(&Vector3::z()).normalize();
    let wrong = (axis * 30f64.to_radians().cos() + perpendicular * 30f64.to_radians().sin()).normalize();
    let mut plant = PrismaticPlant::new(origin(), axis, (-0.01, 0.5));
    let mut controller =
        AdaptiveCompliant::new(AdaptiveTask { max_length: 0.05, ..task(Some(Direction::linear(wrong)), 0.03, None, 0.0) }, AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(10.0, 0.001)).unwrap();
    let estimate = controller.direction_estimate().unwrap().vector();
    let error = estimate.angle(&axis).to_degrees();
    println!("after {:.3} m: estimate {error:.2}° off ({:?})", plant.s, outcome.event);
    assert_eq!(outcome.event, Event::LengthLimit);
    assert!(plant.s <= 0.055, "moved {:.3} m", plant.s);
    assert!(error < 3.0, "estimate still {error:.2}° off after 5 cm");
    assert!(controller.monitor().peak_force < 15.0, "peak force {:.1} N", controller.monitor().peak_force);
}

#[test]
fn a_stall_ends_the_motion_at_the_end_stop() {
    let axis = Vector3::new(1.0, 0.0, 0.0);
    let mut plant = PrismaticPlant::new(origin(), axis, (-0.01, 0.04));
    let mut controller = AdaptiveCompliant::new(task(Some(Direction::linear(axis)), 0.02, None, 0.0), AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(10.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Stall);
    assert!((plant.s - 0.04).abs() < 1e-6);
    // The set point's lead bounds the push at the end stop.
    let push = plant.state().applied.fixed_rows::<3>(0).dot(&axis);
    assert!(push < 12.0, "pushes {push:.1} N into the end stop");
}

#[test]
fn a_door_arc_is_followed() {
    let start = origin();
    let center = start.translation.vector + Vector3::new(0.0, 0.3, 0.0);
    let mut plant = RevolutePlant::new(start, center, Vector3::z(), (-0.1, 1.2));
    // Start tangent to the arc (−x at the start, for +z rotation about a centre at +y).
    let tangent = Vector3::z().cross(&(start.translation.vector - center)).normalize();
    let mut controller =
        AdaptiveCompliant::new(AdaptiveTask { max_length: 0.15, ..task(Some(Direction::linear(tangent)), 0.03, None, 0.0) }, AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(20.0, 0.001)).unwrap();
    let now_tangent = Vector3::z().cross(&(plant.state().pose.translation.vector - center)).normalize();
    let error = controller.direction_estimate().unwrap().vector().angle(&now_tangent).to_degrees();
    println!("door turned {:.1}°, estimate {error:.1}° from the tangent, peak force {:.1} N", plant.angle.to_degrees(), controller.monitor().peak_force);
    assert_eq!(outcome.event, Event::LengthLimit, "door at {:.3} rad", plant.angle);
    assert!(plant.angle > 0.4, "turned only {:.2} rad", plant.angle);
    assert!(error < 10.0);
    assert!(controller.monitor().peak_force < 20.0);
}

#[test]
fn a_handle_turns_under_an_angular_motion_and_stalls_at_its_stop() {
    let start = origin();
    let axis = start.rotation * Vector3::z();
    let mut plant = RevolutePlant::new(start, start.translation.vector, axis, (0.0, 1.0));
    let mut controller = AdaptiveCompliant::new(task(Some(Direction::angular(axis)), 0.5, None, 0.0), AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(10.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Stall, "handle at {:.3} rad after {} ticks", plant.angle, outcome.ticks);
    assert!((plant.angle - 1.0).abs() < 1e-6, "angle {}", plant.angle);
    // The hand stays on the axis (radius 0): nothing pulls it away.
    assert!((plant.state().pose.translation.vector - start.translation.vector).norm() < 1e-3);
}

fn lift(force: Option<Direction>) -> (PassagePlant, Event) {
    let frame = Isometry3::from_parts(Translation3::new(0.55, -0.05, 0.1), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7));
    let mut plant = PassagePlant::new(frame, PassageGeometry::default());
    let up = frame.rotation * Vector3::z();
    let mut controller =
        AdaptiveCompliant::new(AdaptiveTask { max_length: 0.06, ..task(Some(Direction::linear(up)), 0.02, force, 5.0) }, AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(10.0, 0.001)).unwrap();
    (plant, outcome.event)
}

#[test]
fn the_narrow_passage_is_entered_with_force_along_the_next_direction() {
    let frame_x = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7) * Vector3::x();
    let (plant, event) = lift(Some(Direction::linear(frame_x)));
    println!("pin at {:?}", plant.pin);
    assert_eq!(event, Event::ConstraintChange);
    assert!(plant.in_channel() && !plant.overshot(), "pin at {:?}", plant.pin);
    assert!(plant.pin.0 > 0.01, "the pin is fully in the channel: {:?}", plant.pin);
}

#[test]
fn the_narrow_passage_is_overshot_without_force() {
    let (plant, event) = lift(None);
    assert_eq!(event, Event::Stall);
    assert!(plant.overshot() && !plant.in_channel(), "pin at {:?}", plant.pin);
}

#[test]
fn pushing_into_a_wall_is_no_motion_after_the_play() {
    // A hypothesis test: force along the channel at rest (2 mm of play, then the slot wall).
    let frame = Isometry3::from_parts(Translation3::new(0.55, 0.0, 0.1), UnitQuaternion::identity());
    let mut plant = PassagePlant::new(frame, PassageGeometry::default());
    let mut controller =
        AdaptiveCompliant::new(AdaptiveTask { max_duration: 1.5, ..task(None, 0.0, Some(Direction::linear(Vector3::x())), 5.0) }, AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(5.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Timeout, "no motion beyond the play");
    assert!((plant.pin.0 - 0.002).abs() < 1e-4, "the play was taken up: {:?}", plant.pin);
    let push = plant.state().applied.x;
    assert!((push - 5.0).abs() < 0.5, "regulated to 5 N, got {push:.2}");
    // Pushing down at the junction moves (the slot is open below): a constraint change.
    let mut plant = PassagePlant::new(frame, PassageGeometry::default());
    plant.set_pin(0.001, 0.03);
    let mut controller =
        AdaptiveCompliant::new(AdaptiveTask { max_duration: 1.5, ..task(None, 0.0, Some(Direction::linear(-Vector3::z())), 5.0) }, AdaptiveGains::default());
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(5.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::ConstraintChange);
}

#[test]
fn at_the_runtimes_gain_and_speed_bounds_the_controller_still_enters_the_passage_and_holds_a_wall() {
    use ec_control::{adaptive::MAX_GAINS, RUNTIME_LIMITS};
    let bounds = MAX_GAINS;
    // The lift into the narrow passage, at the largest gains and speed a file may ask for.
    let frame = Isometry3::from_parts(Translation3::new(0.55, -0.05, 0.1), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7));
    let mut plant = PassagePlant::new(frame, PassageGeometry::default());
    let (up, along) = (frame.rotation * Vector3::z(), frame.rotation * Vector3::x());
    let lift = task(Some(Direction::linear(up)), RUNTIME_LIMITS.linear_speed, Some(Direction::linear(along)), 5.0);
    let mut controller = AdaptiveCompliant::new(AdaptiveTask { max_length: 0.06, ..lift }, bounds);
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(10.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::ConstraintChange, "pin at {:?}", plant.pin);
    assert!(plant.in_channel(), "pin at {:?}", plant.pin);
    assert!(controller.monitor().peak_force < RUNTIME_LIMITS.force_n, "peak {:.1} N", controller.monitor().peak_force);
    // The largest force a file may ask for, against the slot's wall: regulated, no runaway.
    let mut plant = PassagePlant::new(frame, PassageGeometry::default());
    let push = task(None, 0.0, Some(Direction::linear(along)), 0.8 * RUNTIME_LIMITS.force_n);
    let mut controller = AdaptiveCompliant::new(AdaptiveTask { max_duration: 2.0, ..push }, bounds);
    let outcome = run_quiet(&mut plant, &mut controller, RunLimits::seconds(5.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Timeout);
    let applied = plant.state().applied.fixed_rows::<3>(0).dot(&along);
    assert!((applied - 0.8 * RUNTIME_LIMITS.force_n).abs() < 1.5, "regulated to {applied:.1} N");
}

/// A lift that starts just under the junction with a light force across (lock 3 after a visual
/// grasp: the grasp's own lift took the pin there): `gentle` as given.
fn lift_from_the_junction(gentle: GentleParams) -> PassagePlant {
    let frame = Isometry3::from_parts(Translation3::new(0.55, -0.05, 0.1), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7));
    let geometry = PassageGeometry { overshoot: 0.007, ..PassageGeometry::default() };
    let mut plant = PassagePlant::new(frame, geometry);
    plant.mass = 0.1;
    plant.set_pin(0.0, geometry.lift - 0.001);
    let up = frame.rotation * Vector3::z();
    let across = frame.rotation * Vector3::x();
    let gains = AdaptiveGains { gentle, ..AdaptiveGains::default() };
    let mut controller =
        AdaptiveCompliant::new(AdaptiveTask { max_length: 0.06, ..task(Some(Direction::linear(up)), 0.02, Some(Direction::linear(across)), 2.5) }, gains);
    run_quiet(&mut plant, &mut controller, RunLimits::seconds(10.0, 0.001)).unwrap();
    plant
}

#[test]
fn where_the_wall_gives_way_the_force_carries_the_pin_across_before_the_lift_carries_it_past() {
    let plant = lift_from_the_junction(GentleParams::default());
    assert!(plant.in_channel() && !plant.overshot(), "pin at {:?}", plant.pin);
    // Without the contact watch the same lift goes past the junction.
    let plant = lift_from_the_junction(GentleParams { approach_fraction: 1.0, lost_contact_motion_fraction: 1.0, ..GentleParams::default() });
    assert!(plant.overshot(), "pin at {:?}", plant.pin);
}
