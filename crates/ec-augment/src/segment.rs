//! Segmentation of a demonstrated end-effector path into straight pieces `(p_i, m̂_i)` with the
//! mean demonstrated force direction of each (the input of Algorithm 1 and of its baseline).
//!
//! The path is the whole pose: a rotation counts as `rotation_scale` metres per radian, so a
//! drawer handle's turn (almost no translation, ~1 rad) is a segment of its own, angular; the
//! motion direction of a segment is then its rotation axis.

use ec_control::Direction;
use nalgebra::{Isometry3, Vector3, Vector6};
use serde::Serialize;

use crate::Demonstration;

#[derive(Debug, Clone, Copy)]
pub struct SegmentationParams {
    /// A path point farther than this from the chord splits the piece (m).
    pub tolerance: f64,
    /// Pieces shorter than this are merged into their neighbour (m).
    pub min_length: f64,
    /// Samples closer than this in time are thinned out before splitting (s).
    pub sample_period: f64,
    /// Metres of path per radian of rotation (m/rad).
    pub rotation_scale: f64,
}

impl Default for SegmentationParams {
    fn default() -> Self {
        Self { tolerance: 0.0025, min_length: 0.004, sample_period: 0.01, rotation_scale: 0.05 }
    }
}

/// One straight piece of the path, base frame.
#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    /// The motion m̂: linear (unit translation direction) or angular (unit rotation axis).
    pub motion: Direction,
    /// How far it moves along m̂ (m, or rad for an angular segment).
    pub extent: f64,
    pub start: [f64; 3],
    pub end: [f64; 3],
    /// Unit direction of the translation chord (zero if there is none).
    pub direction: [f64; 3],
    /// Length of the translation chord (m).
    pub length: f64,
    /// Rotation over the segment (rotation vector, rad).
    pub rotation: [f64; 3],
    /// Unit direction of the mean force the demonstrator applied (zero if it applied none).
    pub mean_force_direction: [f64; 3],
    /// Mean applied force (N).
    pub mean_force: [f64; 3],
    /// Pose at the start of the segment.
    #[serde(skip)]
    pub start_pose: Isometry3<f64>,
    pub start_time: f64,
    pub end_time: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SegmentError {
    #[error("the demonstration has {0} samples; at least 2 are needed")]
    TooShort(usize),
    #[error("the demonstrated path is only {0:.4} m long; nothing to segment")]
    NoMotion(f64),
}

/// Ramer–Douglas–Peucker on the sample positions, then merging of tiny pieces.
pub fn segment(demo: &Demonstration, params: &SegmentationParams) -> Result<Vec<Segment>, SegmentError> {
    let samples = &demo.samples;
    if samples.len() < 2 {
        return Err(SegmentError::TooShort(samples.len()));
    }
    // Thin out to one sample per period (plus the last one).
    let mut keep = vec![0usize];
    for (i, s) in samples.iter().enumerate().skip(1) {
        if s.time - samples[*keep.last().unwrap()].time >= params.sample_period {
            keep.push(i);
        }
    }
    if *keep.last().unwrap() != samples.len() - 1 {
        keep.push(samples.len() - 1);
    }
    let first = samples[0].pose.rotation;
    let points: Vec<Vector6<f64>> = keep
        .iter()
        .map(|&i| {
            let pose = &samples[i].pose;
            let turned = (pose.rotation * first.inverse()).scaled_axis() * params.rotation_scale;
            let mut p = Vector6::zeros();
            p.fixed_rows_mut::<3>(0).copy_from(&pose.translation.vector);
            p.fixed_rows_mut::<3>(3).copy_from(&turned);
            p
        })
        .collect();
    let mut breaks = vec![0, points.len() - 1];
    split(&points, 0, points.len() - 1, params.tolerance, &mut breaks);
    breaks.sort_unstable();
    breaks.dedup();
    // Merge pieces shorter than min_length by removing their inner breakpoints.
    loop {
        let lengths: Vec<f64> = breaks.windows(2).map(|w| (points[w[1]] - points[w[0]]).norm()).collect();
        let Some((shortest, &len)) = lengths.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)) else { break };
        if len >= params.min_length || breaks.len() <= 2 {
            break;
        }
        // Drop the breakpoint shared with the shorter neighbour (or the only inner one).
        let remove = if shortest == 0 {
            1
        } else if shortest == lengths.len() - 1 {
            breaks.len() - 2
        } else if lengths[shortest - 1] < lengths[shortest + 1] {
            shortest
        } else {
            shortest + 1
        };
        breaks.remove(remove);
    }
    let total: f64 = breaks.windows(2).map(|w| (points[w[1]] - points[w[0]]).norm()).sum();
    if total < params.min_length {
        return Err(SegmentError::NoMotion(total));
    }
    Ok(breaks
        .windows(2)
        .map(|w| {
            let (a, b) = (keep[w[0]], keep[w[1]]);
            let (pa, pb) = (samples[a].pose.translation.vector, samples[b].pose.translation.vector);
            let chord = pb - pa;
            let length = chord.norm();
            let rotation = (samples[b].pose.rotation * samples[a].pose.rotation.inverse()).scaled_axis();
            let angle = rotation.norm();
            let (motion, extent) =
                if angle * params.rotation_scale > length { (Direction::angular(rotation), angle) } else { (Direction::linear(chord), length) };
            let force: Vector3<f64> = samples[a..=b].iter().map(|s| -s.wrench.fixed_rows::<3>(0)).sum::<Vector3<f64>>() / (b - a + 1) as f64;
            let force_direction = if force.norm() > 1e-9 { force.normalize() } else { Vector3::zeros() };
            Segment {
                motion,
                extent,
                start: pa.into(),
                end: pb.into(),
                direction: (chord / length.max(1e-12)).into(),
                length,
                rotation: rotation.into(),
                start_pose: samples[a].pose,
                mean_force_direction: force_direction.into(),
                mean_force: force.into(),
                start_time: samples[a].time,
                end_time: samples[b].time,
            }
        })
        .collect())
}

fn split(points: &[Vector6<f64>], first: usize, last: usize, tolerance: f64, breaks: &mut Vec<usize>) {
    if last <= first + 1 {
        return;
    }
    let (a, b) = (points[first], points[last]);
    let chord = b - a;
    let len = chord.norm();
    let (mut worst, mut worst_i) = (0.0, first);
    for (i, p) in points.iter().enumerate().take(last).skip(first + 1) {
        // Distance from the chord in 6-D: the component of p − a orthogonal to it.
        let d = if len < 1e-12 { (p - a).norm() } else { ((p - a) - chord * ((p - a).dot(&chord) / (len * len))).norm() };
        if d > worst {
            worst = d;
            worst_i = i;
        }
    }
    if worst > tolerance {
        breaks.push(worst_i);
        split(points, first, worst_i, tolerance, breaks);
        split(points, worst_i, last, tolerance, breaks);
    }
}

/// Angle between two unit directions (rad).
pub fn angle_between(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (a, b) = (Vector3::from(*a), Vector3::from(*b));
    a.cross(&b).norm().atan2(a.dot(&b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DemoSample;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector6};

    fn path(points: &[[f64; 3]], per_leg: usize, noise: f64) -> Demonstration {
        let mut samples = Vec::new();
        let mut t = 0.0;
        let mut k = 0u32;
        for leg in points.windows(2) {
            let (a, b) = (Vector3::from(leg[0]), Vector3::from(leg[1]));
            for i in 0..per_leg {
                let s = i as f64 / per_leg as f64;
                k += 1;
                let wiggle = Vector3::new((k as f64 * 0.7).sin(), (k as f64 * 1.3).cos(), (k as f64 * 0.4).sin()) * noise;
                let p = a.lerp(&b, s) + wiggle;
                let mut wrench = Vector6::zeros();
                wrench[0] = -1.0; // applied force +x
                samples.push(DemoSample {
                    time: t,
                    pose: Isometry3::from_parts(Translation3::from(p), UnitQuaternion::identity()),
                    wrench,
                    gripper_width: 0.03,
                });
                t += 0.001;
            }
        }
        Demonstration { samples }
    }

    #[test]
    fn an_l_path_with_a_notch_gives_three_segments() {
        let demo = path(&[[0.5, 0.0, 0.1], [0.5, 0.0, 0.13], [0.56, 0.0, 0.13], [0.56, 0.0, 0.124]], 2000, 0.0003);
        let segments = segment(&demo, &SegmentationParams::default()).unwrap();
        assert_eq!(segments.len(), 3, "{segments:#?}");
        assert!(angle_between(&segments[0].direction, &[0.0, 0.0, 1.0]) < 0.1);
        assert!(angle_between(&segments[1].direction, &[1.0, 0.0, 0.0]) < 0.1);
        assert!(angle_between(&segments[2].direction, &[0.0, 0.0, -1.0]) < 0.2);
        assert!((segments[1].length - 0.06).abs() < 0.004);
        assert!(angle_between(&segments[0].mean_force_direction, &[1.0, 0.0, 0.0]) < 1e-9);
    }

    #[test]
    fn a_turn_then_a_pull_gives_an_angular_then_a_linear_segment() {
        // A drawer: turn 1 rad about the pull axis (−x) in place, then pull 0.15 m along −x.
        let mut samples = Vec::new();
        let start = Isometry3::from_parts(Translation3::new(0.6, 0.0, 0.25), UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0));
        let axis = nalgebra::Unit::new_normalize(Vector3::new(-1.0, 0.0, 0.0));
        for i in 0..2000 {
            let turn = UnitQuaternion::from_axis_angle(&axis, 1.0 * i as f64 / 2000.0);
            let wobble = Vector3::new(0.0, 0.0005 * (i as f64 * 0.01).sin(), 0.0);
            samples.push(DemoSample {
                time: i as f64 * 0.001,
                pose: Isometry3::from_parts(Translation3::from(start.translation.vector + wobble), turn * start.rotation),
                wrench: Vector6::zeros(),
                gripper_width: 0.02,
            });
        }
        let turned = UnitQuaternion::from_axis_angle(&axis, 1.0) * start.rotation;
        for i in 0..3000 {
            let p = start.translation.vector + Vector3::new(-0.15 * i as f64 / 3000.0, 0.0, 0.0);
            samples.push(DemoSample {
                time: 2.0 + i as f64 * 0.001,
                pose: Isometry3::from_parts(Translation3::from(p), turned),
                wrench: Vector6::zeros(),
                gripper_width: 0.02,
            });
        }
        let segments = segment(&Demonstration { samples }, &SegmentationParams::default()).unwrap();
        assert_eq!(segments.len(), 2, "{segments:#?}");
        assert!(!segments[0].motion.is_linear());
        assert!(segments[0].motion.vector().angle(&axis) < 0.05);
        assert!((segments[0].extent - 1.0).abs() < 0.02);
        assert!(segments[1].motion.is_linear());
        assert!(segments[1].motion.vector().angle(&Vector3::new(-1.0, 0.0, 0.0)) < 0.02);
        assert!((segments[1].extent - 0.15).abs() < 0.005);
    }

    #[test]
    fn tiny_wiggles_do_not_make_segments() {
        let demo = path(&[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], 3000, 0.001);
        assert_eq!(segment(&demo, &SegmentationParams::default()).unwrap().len(), 1);
    }

    #[test]
    fn no_motion_is_an_error() {
        let demo = path(&[[0.0, 0.0, 0.0], [0.0, 0.0, 0.001]], 100, 0.0);
        assert!(matches!(segment(&demo, &SegmentationParams::default()), Err(SegmentError::NoMotion(_))));
        assert!(matches!(segment(&Demonstration::default(), &SegmentationParams::default()), Err(SegmentError::TooShort(0))));
    }
}
