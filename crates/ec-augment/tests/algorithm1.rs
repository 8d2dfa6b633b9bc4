//! Algorithm 1, its baseline and policy execution on the pure-Rust narrow-passage plant.

use ec_augment::contact::hypotheses;
use ec_augment::{augment_contact, baseline_policy, execute, segment, ContactParams, DemoInfo, Policy, PolicyStep, SegmentationParams};
use ec_augment::{DemoSample, Demonstration};
use ec_control::testing::{PassageGeometry, PassagePlant};
use ec_control::{AdaptiveGains, Direction, EeCommand, Interrupt, Plant};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};

fn frame() -> Isometry3<f64> {
    // Passage frame: x along the channel, z up; the hand grasps from above (TCP z down).
    Isometry3::from_parts(Translation3::new(0.55, -0.02, 0.12), UnitQuaternion::from_euler_angles(0.0, 0.0, -1.2))
}

/// A low-force demonstration of lift 30 mm then slide 60 mm, with force noise. `lean` is how hard
/// the demonstrator pushed toward the channel during the lift (N, passage frame x), beside 1 N up.
fn demonstration(frame: &Isometry3<f64>, lean: f64) -> (Demonstration, Isometry3<f64>) {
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
            // What the demonstrator applied: during the lift 1 N up (lifting the knob against its
            // spring) and `lean` toward the channel; a little sideways, with noise. The
            // environment's wrench on the hand is the opposite.
            let lift = z < 0.03;
            let applied = frame.rotation * Vector3::new(if lift { lean } else { 0.0 } + 0.3 * (t * 3.0f64).sin(), 0.2, if lift { 1.0 } else { -0.1 });
            let mut wrench = Vector6::zeros();
            wrench.fixed_rows_mut::<3>(0).copy_from(&-applied);
            samples.push(DemoSample { time: t, pose: Isometry3::from_parts(Translation3::from(p), rot), wrench, gripper_width: 0.03 });
            t += 0.001;
        }
    }
    let grasp = samples[0].pose;
    (Demonstration { samples }, grasp)
}

/// Two demonstrators of the same path: one who only lifts during the lift, one who leans toward
/// the channel as hard as they lift.
const LEANS: [f64; 2] = [0.0, 1.0];

fn quiet<P>() -> impl FnMut(&P, &EeCommand, &ec_augment::Phase) -> Result<(), Interrupt> {
    |_, _, _| Ok(())
}

fn plant(geometry: PassageGeometry) -> PassagePlant {
    PassagePlant::new(frame(), geometry)
}

#[test]
fn augmentation_finds_the_channel_direction_and_the_policy_opens_larger_and_smaller_passages() {
    let params = ContactParams::default();
    let gains = AdaptiveGains::default();
    let x = frame().rotation * Vector3::x();
    // The test plant does not turn the hand: grasp frame = canonical frame of the start pose.
    let canonical = ec_augment::canonical_grasp_frame(&plant(PassageGeometry::default()).state().pose);
    let mut policies = Vec::new();
    for lean in LEANS {
        let (demo, grasp) = demonstration(&frame(), lean);
        let segments = segment(&demo, &SegmentationParams::default()).unwrap();
        assert_eq!(segments.len(), 2);
        let info = DemoInfo { path: "synthetic".into(), scene: "passage".into(), seed: 0, grasp_pose: grasp, mechanism: None };
        let mut p = plant(PassageGeometry::default());
        let policy = augment_contact(&mut p, &segments, &info, &params, &gains, &mut quiet()).unwrap();
        println!("lean {lean} N: {}", policy.describe());
        assert!(p.in_channel(), "lean {lean} N: the augmentation itself passed the passage: {:?}", p.pin);

        // The baseline ([li23ral]) is, by construction, Algorithm 1's steps with the
        // demonstration's mean force direction in place of the tested one: whether that opens
        // the lock depends on how the demonstrator pushed, so only its construction is asserted.
        let baseline = baseline_policy(&segments, &info, &params, &gains);
        assert!(baseline.provenance.tests.is_empty(), "the baseline tests nothing");
        assert_eq!(baseline.steps.len(), policy.steps.len());
        for ((b, a), s) in baseline.steps.iter().zip(&policy.steps).zip(&segments) {
            assert_eq!(PolicyStep { force: a.force, ..b.clone() }, *a, "lean {lean} N: the same step but for the force");
            let mean = Direction::linear(Vector3::from(s.mean_force_direction)).rotated(&canonical.rotation.inverse());
            assert!(b.force.expect("a mean force").angle_to(&mean) < 1e-9, "lean {lean} N: {:?} is not the mean {mean:?}", b.force);
        }
        let mut p = plant(PassageGeometry::default());
        let run = execute(&mut p, &baseline, 40.0, 0.2, &mut quiet()).unwrap();
        println!("lean {lean} N: baseline pin {:?} {:?}", p.pin, run.steps.iter().map(|s| s.ended_by).collect::<Vec<_>>());
        policies.push(policy);
    }
    // Algorithm 1 never reads the demonstrated force: the same path gives the same policy.
    assert_eq!(policies[0], policies[1]);
    let policy = &policies[0];

    // Step 1 (lift): the next motion (along the channel) held still at the start.
    let f1 = policy.steps[0].force.expect("a force");
    assert!(!policy.steps[0].fallback);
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
        let run = execute(&mut p, policy, 40.0, 0.2, &mut quiet()).unwrap();
        println!("{geometry:?}: pin {:?} {:?}", p.pin, run.steps.iter().map(|s| s.ended_by).collect::<Vec<_>>());
        assert!(run.completed);
        assert!(p.pin.0 > 0.9 * geometry.travel, "{geometry:?}: pin at {:?}", p.pin);
    }
}

#[test]
fn hypotheses_skip_missing_parallel_and_repeated_directions() {
    let (demo, _) = demonstration(&frame(), LEANS[0]);
    let segments = segment(&demo, &SegmentationParams::default()).unwrap();
    let g = Vector3::new(0.0, 0.0, -1.0);
    // Lift: next (channel) and gravity is anti-parallel to the lift: only the next motion.
    let h0 = hypotheses(&segments, 0, &g);
    assert_eq!(h0.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["next_motion"]);
    // Slide: no next; previous (up) and gravity (down) are opposite forces: both, in order.
    let h1 = hypotheses(&segments, 1, &g);
    assert_eq!(h1.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["previous_motion", "gravity"]);
}
