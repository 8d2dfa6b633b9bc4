//! PBVS on the pure-Rust plants of `ec_control::testing`: a free hand (over a floor, with a force
//! offset), a slide with an end stop, a pure turn.

use std::f64::consts::PI;

use ec_control::testing::{FreeHand, PrismaticPlant, RevolutePlant};
use ec_control::{run, run_quiet, EeCommand, Event, Pbvs, PbvsGains, Plant, RunLimits};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn down(yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
}

fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), down(yaw))
}

#[test]
fn converges_to_a_target_in_free_space() {
    let mut hand = FreeHand::at(pose(0.4, 0.0, 0.4, 0.0));
    let target = pose(0.55, -0.1, 0.15, 0.6);
    let mut servo = Pbvs::new(target, PbvsGains::default(), 0.08);
    let outcome = run_quiet(&mut hand, &mut servo, RunLimits::seconds(15.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Reached);
    let p = hand.state().pose;
    assert!((p.translation.vector - target.translation.vector).norm() < 0.004);
    assert!(p.rotation.angle_to(&target.rotation) < 0.04, "{}", p.rotation.angle_to(&target.rotation));
    // Approach axis kept the target's (down).
    assert!((p.rotation * Vector3::z()).angle(&-Vector3::z()) < 0.03);
}

#[test]
fn converges_along_a_slide() {
    let start = pose(0.5, 0.0, 0.3, 0.0);
    let axis = Vector3::new(1.0, 1.0, -0.5).normalize();
    let mut slide = PrismaticPlant::new(start, axis, (-1.0, 1.0));
    let target = Isometry3::from_parts(Translation3::from(start.translation.vector + axis * 0.12), start.rotation);
    let mut servo = Pbvs::new(target, PbvsGains::default(), 0.08);
    let outcome = run_quiet(&mut slide, &mut servo, RunLimits::seconds(10.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Reached);
    assert!((slide.s - 0.12).abs() < 0.004, "s = {}", slide.s);
}

#[test]
fn respects_the_speed_cap() {
    let mut hand = FreeHand::at(pose(0.3, 0.3, 0.5, 0.0));
    let gains = PbvsGains { max_speed: 0.08, max_yaw_rate: 0.5, ..PbvsGains::default() };
    let mut servo = Pbvs::new(pose(0.6, -0.2, 0.2, 1.2), gains, 0.08);
    let (mut peak_cmd, mut peak_hand, mut peak_rate) = (0.0f64, 0.0f64, 0.0f64);
    let outcome = run(&mut hand, &mut servo, RunLimits::seconds(20.0, 0.001), |p: &FreeHand, c: &EeCommand| {
        peak_cmd = peak_cmd.max(c.twist.fixed_rows::<3>(0).norm());
        peak_rate = peak_rate.max(c.twist.fixed_rows::<3>(3).norm());
        peak_hand = peak_hand.max(p.state().twist.fixed_rows::<3>(0).norm());
        Ok(())
    })
    .unwrap();
    assert_eq!(outcome.event, Event::Reached);
    assert!(peak_cmd <= 0.08 + 1e-9 && peak_cmd > 0.079, "commanded {peak_cmd}");
    assert!(peak_rate <= 0.5 + 1e-9, "commanded rate {peak_rate}");
    // The hand itself overshoots the set point's speed a little (the impedance's transient).
    assert!(peak_hand < 0.08 * 1.08, "hand {peak_hand}");
}

#[test]
fn follows_a_moving_target_without_set_point_jumps() {
    let mut hand = FreeHand::at(pose(0.5, 0.0, 0.3, 0.0));
    let gains = PbvsGains::default();
    let start = pose(0.5, 0.05, 0.25, 0.2);
    let mut servo = Pbvs::new(start, gains, 0.08);
    // The estimate refreshes every 0.1 s; the target moves at 3 cm/s along x for 3 s, then stops.
    let at = |t: f64| pose(0.5 + 0.03 * t.min(3.0), 0.05, 0.25, 0.2);
    let mut last_setpoint: Option<Isometry3<f64>> = None;
    let mut worst_jump = 0.0f64;
    let mut lag_while_moving = 0.0f64;
    let mut event = Event::Timeout;
    for k in 0..100 {
        let t = 0.1 * k as f64;
        servo.set_target(at(t));
        let outcome = run(&mut hand, &mut servo, RunLimits { max_ticks: 100 }, |p: &FreeHand, c: &EeCommand| {
            if let Some(last) = last_setpoint {
                worst_jump = worst_jump.max((c.setpoint.translation.vector - last.translation.vector).norm());
            }
            last_setpoint = Some(c.setpoint);
            if (2.0..3.0).contains(&p.state().time) {
                lag_while_moving = lag_while_moving.max((p.state().pose.translation.vector - at(p.state().time).translation.vector).norm());
            }
            Ok(())
        })
        .unwrap();
        if outcome.event != Event::Timeout {
            event = outcome.event;
            break;
        }
    }
    assert_eq!(event, Event::Reached);
    assert!((hand.state().pose.translation.vector - at(10.0).translation.vector).norm() < 0.004);
    // Proportional servo: lag ≈ speed / gain (1.5 cm) plus the estimate's 0.1 s staleness (3 mm).
    assert!(lag_while_moving < 0.03 / gains.gain + 0.006, "lag {lag_while_moving}");
    assert!(worst_jump <= gains.max_speed * 0.001 + 1e-9, "set point jumped {worst_jump}");
}

#[test]
fn stops_on_a_force_spike_against_an_end_stop() {
    let start = pose(0.5, 0.0, 0.3, 0.0);
    // The slide ends 5 cm on; the target lies 10 cm on.
    let mut slide = PrismaticPlant::new(start, Vector3::x(), (-0.01, 0.05));
    let target = Isometry3::from_parts(Translation3::new(0.6, 0.0, 0.3), start.rotation);
    let mut servo = Pbvs::new(target, PbvsGains::default(), 0.08);
    let outcome = run_quiet(&mut slide, &mut servo, RunLimits::seconds(10.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::ForceLimit);
    assert!((slide.s - 0.05).abs() < 1e-6);
    // Stopped soon after the push passed the threshold (the impact itself is filtered out).
    let push = slide.state().applied.fixed_rows::<3>(0).norm();
    assert!(push < 2.5 * PbvsGains::default().force_spike, "push {push}");
}

#[test]
fn a_floor_in_the_way_is_a_collision_but_a_steady_offset_is_not() {
    // An offset of more than the spike threshold, there from the start.
    let bias = Vector3::new(0.0, 12.0, -8.0);
    let mut hand = FreeHand::at(pose(0.5, 0.0, 0.2, 0.0)).with_bias(bias).with_floor(0.1);
    let mut servo = Pbvs::new(pose(0.5, 0.0, 0.05, 0.0), PbvsGains::default(), 0.08);
    let outcome = run_quiet(&mut hand, &mut servo, RunLimits::seconds(10.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::ForceLimit);
    let z = hand.state().pose.translation.z;
    assert!(z < 0.1 && z > 0.098, "stopped at z {z}");

    let mut free = FreeHand::at(pose(0.5, 0.0, 0.2, 0.0)).with_bias(bias);
    let mut servo = Pbvs::new(pose(0.5, 0.0, 0.05, 0.0), PbvsGains::default(), 0.08);
    assert_eq!(run_quiet(&mut free, &mut servo, RunLimits::seconds(10.0, 0.001)).unwrap().event, Event::Reached);
}

#[test]
fn yaw_takes_the_short_way_modulo_pi() {
    for (asked, short) in [(2.5, 2.5 - PI), (-2.0, PI - 2.0), (1.2, 1.2), (-0.4, -0.4)] {
        let start = pose(0.5, 0.0, 0.3, 0.0);
        // A pure turn about the vertical through the hand.
        let mut turn = RevolutePlant::new(start, start.translation.vector, Vector3::z(), (-PI, PI));
        let target = pose(0.5, 0.0, 0.3, asked);
        let mut servo = Pbvs::new(target, PbvsGains::default(), 0.08);
        let mut extreme = 0.0f64;
        let outcome = run(&mut turn, &mut servo, RunLimits::seconds(10.0, 0.001), |p: &RevolutePlant, _: &EeCommand| {
            extreme = if short > 0.0 { extreme.max(p.angle) } else { extreme.min(p.angle) };
            Ok(())
        })
        .unwrap();
        assert_eq!(outcome.event, Event::Reached, "asked {asked}");
        assert!((turn.angle - short).abs() < 0.035, "asked {asked}: turned {} instead of {short}", turn.angle);
        assert!(extreme.abs() <= PI / 2.0 + 0.02, "asked {asked}: went as far as {extreme}");
    }
}

#[test]
fn aimed_exactly_the_servo_takes_the_long_way_it_was_given() {
    // The half turn of a 2.5 rad target is 2.5 − π ≈ −0.64 rad away: nearer. Aimed exactly (a
    // caller that knows the arm's joints reach only this twin), the hand turns the 2.5 rad.
    let start = pose(0.5, 0.0, 0.3, 0.0);
    let mut turn = RevolutePlant::new(start, start.translation.vector, Vector3::z(), (-PI, PI));
    let target = pose(0.5, 0.0, 0.3, 2.5);
    let mut servo = Pbvs::new(target, PbvsGains::default(), 0.08);
    servo.aim_exactly(true);
    let outcome = run_quiet(&mut turn, &mut servo, RunLimits::seconds(15.0, 0.001)).unwrap();
    assert_eq!(outcome.event, Event::Reached);
    assert!((turn.angle - 2.5).abs() < 0.035, "turned {}", turn.angle);
}
