//! Segmentation of a demonstrated end-effector path into straight pieces `(p_i, m̂_i)` with the
//! mean demonstrated force direction of each (the input of Algorithm 1 and of its baseline).

use nalgebra::Vector3;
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
}

impl Default for SegmentationParams {
    fn default() -> Self {
        Self { tolerance: 0.0025, min_length: 0.004, sample_period: 0.01 }
    }
}

/// One straight piece of the path, base frame.
#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    pub start: [f64; 3],
    pub end: [f64; 3],
    /// Unit motion direction m̂.
    pub direction: [f64; 3],
    pub length: f64,
    /// Unit direction of the mean force the demonstrator applied (zero if it applied none).
    pub mean_force_direction: [f64; 3],
    /// Mean applied force (N).
    pub mean_force: [f64; 3],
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
    let points: Vec<Vector3<f64>> = keep.iter().map(|&i| samples[i].pose.translation.vector).collect();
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
            let force: Vector3<f64> = samples[a..=b].iter().map(|s| -s.wrench.fixed_rows::<3>(0)).sum::<Vector3<f64>>() / (b - a + 1) as f64;
            let force_direction = if force.norm() > 1e-9 { force.normalize() } else { Vector3::zeros() };
            Segment {
                start: pa.into(),
                end: pb.into(),
                direction: (chord / length.max(1e-12)).into(),
                length,
                mean_force_direction: force_direction.into(),
                mean_force: force.into(),
                start_time: samples[a].time,
                end_time: samples[b].time,
            }
        })
        .collect())
}

fn split(points: &[Vector3<f64>], first: usize, last: usize, tolerance: f64, breaks: &mut Vec<usize>) {
    if last <= first + 1 {
        return;
    }
    let (a, b) = (points[first], points[last]);
    let chord = b - a;
    let len = chord.norm();
    let (mut worst, mut worst_i) = (0.0, first);
    for (i, p) in points.iter().enumerate().take(last).skip(first + 1) {
        let d = if len < 1e-12 { (p - a).norm() } else { (p - a).cross(&chord).norm() / len };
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
                samples.push(DemoSample { time: t, pose: Isometry3::from_parts(Translation3::from(p), UnitQuaternion::identity()), wrench, gripper_width: 0.03 });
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
