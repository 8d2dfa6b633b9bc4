//! Algorithm 1, its baseline and policy execution on the pure-Rust narrow-passage plant.

use ec_augment::contact::hypotheses;
use ec_augment::{augment_contact, baseline_policy, execute, segment, ContactParams, DemoInfo, Policy, SegmentationParams};
use ec_augment::{DemoSample, Demonstration};
use ec_control::testing::{PassageGeometry, PassagePlant};
use ec_control::{AdaptiveGains, Direction, EeCommand, Interrupt, Plant};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};

fn frame() -> Isometry3<f64> {
    // Passage frame: x along the channel, z up; the hand grasps from above (TCP z down).
    Isometry3::from_parts(Translation3::new(0.55, -0.02, 0.12), UnitQuaternion::from_euler_angles(0.0, 0.0, -1.2))
}

/// A low-force demonstration of lift 30 mm then slide 60 mm, with force noise but hardly any
/// push toward the channel during the lift.
fn demonstration(frame: &Isometry3<f64>) -> (Demonstration, Isometry3<f64>) {
    // The test plant's hand keeps the passage frame's orientation.
    let rot = frame.rotation;
    let mut samples = Vec::new();
    let corner = [[0.0, 0.0], [0.0, 0.0307], [0.0597, 0.0307]];
    let mut t = 0.0;
    for leg in corner.windows(2) {
        for i in 0..2000 {
            let s = i as f64 / 2000.0;
            let (x, z) = (leg[0][0] + (leg[1][0] - leg[0][0]) * s, leg[0][1] + (leg[1][1] - leg[0][1]) * s);
            let p = frame.translation.vector + frame.rotation * Vector3::new(x, 0.0, z);
            // The environment's wrench on the hand: the demonstrator applied the opposite, mostly
            // along the motion (lifting the knob against its spring), a little sideways.
            let applied = frame.rotation * Vector3::new(-0.05 + 0.3 * (t * 3.0f64).sin(), 0.2, if z < 0.03 { 1.0 } else { -0.1 });
            let mut wrench = Vector6::zeros();
            wrench.fixed_rows_mut::<3>(0).copy_from(&-applied);
            samples.push(DemoSample { time: t, pose: Isometry3::from_parts(Translation3::from(p), rot), wrench, gripper_width: 0.03 });
            t += 0.001;
        }
    }
    let grasp = samples[0].pose;
    (Demonstration { samples }, grasp)
}

fn quiet<P>() -> impl FnMut(&P, &EeCommand, &ec_augment::Phase) -> Result<(), Interrupt> {
    |_, _, _| Ok(())
}

fn plant(geometry: PassageGeometry) -> PassagePlant {
    PassagePlant::new(frame(), geometry)
}

#[test]
fn augmentation_finds_the_channel_direction_and_the_policy_opens_larger_and_smaller_passages() {
    let (demo, grasp) = demonstration(&frame());
    let segments = segment(&demo, &SegmentationParams::default()).unwrap();
    assert_eq!(segments.len(), 2);
    let info = DemoInfo { path: "synthetic".into(), scene: "passage".into(), seed: 0, grasp_pose: grasp };
    let params = ContactParams::default();
    let gains = AdaptiveGains::default();

    let mut p = plant(PassageGeometry::default());
    let policy = augment_contact(&mut p, &segments, &info, &params, &gains, &mut quiet()).unwrap();
    println!("{}", policy.describe());
    assert!(p.in_channel(), "the augmentation itself passed the passage: {:?}", p.pin);
    let x = frame().rotation * Vector3::x();
    // Step 1 (lift): the next motion (along the channel) held still at the start.
    let f1 = policy.steps[0].force.expect("a force");
    assert!(!policy.steps[0].fallback);
    // The test plant does not turn the hand: grasp frame = canonical frame of the start pose.
    let canonical = ec_augment::canonical_grasp_frame(&plant(PassageGeometry::default()).state().pose);
    assert!(f1.rotated(&canonical.rotation).angle_to(&Direction::linear(x)) < 0.05, "{f1:?}");
    // Step 2 (slide): the previous motion (up, into the channel's ceiling) holds still.
    let f2 = policy.steps[1].force.expect("a force").rotated(&canonical.rotation);
    assert!(f2.angle_to(&Direction::linear(Vector3::z())) < 0.05, "{f2:?}");
    let first = &policy.provenance.tests[0];
    assert!(first.valid && first.displacement_settling > 0.001, "the play is taken up while settling: {first:?}");

    // The policy round-trips through its file format.
    let text = policy.to_json();
    assert_eq!(Policy::parse(&text, "mem").unwrap().to_json(), text);

    for geometry in [
        PassageGeometry::default(),
        PassageGeometry { lift: 0.038, overshoot: 0.009, travel: 0.075, clearance: 0.001, play: 0.002 },
        PassageGeometry { lift: 0.022, overshoot: 0.007, travel: 0.045, clearance: 0.0015, play: 0.002 },
    ] {
        let mut p = plant(geometry);
        let run = execute(&mut p, &policy, 40.0, 0.2, &mut quiet()).unwrap();
        println!("{geometry:?}: pin {:?} {:?}", p.pin, run.steps.iter().map(|s| s.ended_by).collect::<Vec<_>>());
        assert!(run.completed);
        assert!(p.pin.0 > 0.9 * geometry.travel, "{geometry:?}: pin at {:?}", p.pin);
    }

    // The baseline takes the demonstration's mean force: mostly along the lift, so its lift
    // overshoots the channel.
    let mut baseline = baseline_policy(&segments, &info, &params, &gains);
    baseline.steps.truncate(1);
    let mut p = plant(PassageGeometry::default());
    let run = execute(&mut p, &baseline, 40.0, 0.2, &mut quiet()).unwrap();
    println!("baseline lift: pin {:?} {:?}", p.pin, run.steps);
    assert!(p.overshot() && p.pin.0 < 0.003, "baseline pin at {:?}", p.pin);
}

#[test]
fn hypotheses_skip_missing_parallel_and_repeated_directions() {
    let (demo, _) = demonstration(&frame());
    let segments = segment(&demo, &SegmentationParams::default()).unwrap();
    let g = Vector3::new(0.0, 0.0, -1.0);
    // Lift: next (channel) and gravity is anti-parallel to the lift: only the next motion.
    let h0 = hypotheses(&segments, 0, &g);
    assert_eq!(h0.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["next_motion"]);
    // Slide: no next; previous (up) and gravity (down) are opposite forces: both, in order.
    let h1 = hypotheses(&segments, 1, &g);
    assert_eq!(h1.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["previous_motion", "gravity"]);
}
