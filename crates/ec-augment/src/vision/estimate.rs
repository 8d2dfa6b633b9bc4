//! A grasp pose from one detection: the box centre's ray, the depth the camera sees there, the
//! grasp's known depth below that surface, and the detected yaw turned into the table plane.

use ec_control::{Detection, Look};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use super::label::{label, GraspLabel};

/// A grasp pose estimated from a look, base frame: TCP z down (approach perpendicular to the
/// table), y along the fingers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GraspEstimate {
    pub pose: Isometry3<f64>,
    /// The detection's score.
    pub score: f64,
    /// A level grasp's turn (rad) about the base vertical from the demonstrated approach to the
    /// one facing the surface the part stands on ([`super::facing_turn`]); 0 where not measured.
    pub facing: f64,
    /// A bar's length (m) where this look showed it whole ([`super::PartFootprint::length`]).
    pub whole_length: Option<f64>,
}

/// Rays this close to horizontal (the cosine to the vertical) meet the table too obliquely for a
/// height to place a point on them.
const MIN_DOWNWARD: f64 = 0.1;

/// The pixels whose centres lie within `half` of `centre` along an axis of `len` pixels.
fn span(centre: f64, half: f64, len: usize) -> std::ops::Range<usize> {
    let first = (centre - half - 0.5).ceil().max(0.0);
    let last = (centre + half - 0.5).floor().min(len as f64 - 1.0);
    if last < first {
        0..0
    } else {
        first as usize..last as usize + 1
    }
}

/// Median of the valid depths (not 0, not NaN) in the central half (per side) of `bbox`; the
/// box's rim is often background.
fn median_depth(look: &Look, bbox: &[f64; 4]) -> Option<f64> {
    let k = &look.intrinsics;
    let (u, v) = (0.5 * (bbox[0] + bbox[2]), 0.5 * (bbox[1] + bbox[3]));
    let columns = span(u, 0.25 * (bbox[2] - bbox[0]), k.width);
    let rows = span(v, 0.25 * (bbox[3] - bbox[1]), k.height);
    let mut values: Vec<f32> = rows
        .flat_map(|j| columns.clone().map(move |i| (i, j)))
        .filter_map(|(i, j)| look.depth.get(j * k.width + i).copied())
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if values.is_empty() {
        // A box smaller than a pixel: its centre pixel.
        return look.depth_at(u, v);
    }
    values.sort_by(f32::total_cmp);
    let n = values.len();
    let median = if n % 2 == 1 { f64::from(values[n / 2]) } else { 0.5 * (f64::from(values[n / 2 - 1]) + f64::from(values[n / 2])) };
    Some(median)
}

/// The surface point seen at the centre of `bbox` and the unit ray to it, base frame.
fn surface_point(look: &Look, bbox: &[f64; 4]) -> Option<(Point3<f64>, Vector3<f64>)> {
    if !bbox.iter().all(|v| v.is_finite()) || bbox[2] <= bbox[0] || bbox[3] <= bbox[1] {
        return None;
    }
    let (u, v) = (0.5 * (bbox[0] + bbox[2]), 0.5 * (bbox[1] + bbox[3]));
    let z = median_depth(look, bbox)?;
    let k = &look.intrinsics;
    let surface = look.camera_pose * Point3::from(k.deproject(u, v, z));
    let ray = look.camera_pose.rotation * k.deproject(u, v, 1.0).normalize();
    Some((surface, ray))
}

/// The grasp pose of `detection` on `look`. The grasp position lies `below_surface` (m, along
/// the base vertical) below the surface seen at the box centre, on the same ray (the box centre
/// is the grasp position's projection, so moving straight down from the surface point would
/// miss it by `below_surface · tan` of the ray's tilt). None without depth in the box or for a
/// ray that hardly goes down.
pub fn estimate_grasp(look: &Look, detection: &Detection, below_surface: f64) -> Option<GraspEstimate> {
    let (surface, ray) = surface_point(look, &detection.bbox)?;
    let downward = -ray.z;
    if downward < MIN_DOWNWARD {
        return None;
    }
    let position = surface + ray * (below_surface / downward);
    // The label's yaw is atan2(a_y, a_x) of the finger axis a in the camera frame: a lies in the
    // camera plane spanned by the optical axis and (cos ψ, sin ψ, 0), i.e. normal to
    // n = (−sin ψ, cos ψ, 0), and (for a grasp from above) in the table plane.
    let yaw = detection.yaw();
    let in_image = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let rotation = look.camera_pose.rotation;
    let n = rotation * Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let up = Vector3::z();
    let mut finger = up.cross(&n);
    if finger.norm() < 1e-6 {
        // The camera looks horizontally along the fingers' plane: the projection will do.
        let a = rotation * in_image;
        finger = a - up * a.dot(&up);
    }
    let finger = finger.try_normalize(1e-9)?;
    let finger = if (rotation.inverse() * finger).dot(&in_image) < 0.0 { -finger } else { finger };
    let pose = Isometry3::from_parts(Translation3::from(position.coords), grasp_rotation(&finger));
    Some(GraspEstimate { pose, score: detection.score, facing: 0.0, whole_length: None })
}

/// The grasp frame's rotation for a finger axis `finger` (unit, horizontal): z (approach)
/// straight down, y along the fingers.
fn grasp_rotation(finger: &Vector3<f64>) -> UnitQuaternion<f64> {
    let approach = -Vector3::z();
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[finger.cross(&approach), *finger, approach]))
}

/// `pose` (approach straight down) with its finger axis (y) turned to `yaw` about the base z.
pub fn with_finger_yaw(pose: &Isometry3<f64>, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(pose.translation, grasp_rotation(&Vector3::new(yaw.cos(), yaw.sin(), 0.0)))
}

/// For the demonstration's own frames: how far (m) the labelled grasp position lies below the
/// surface the camera sees at the label's box centre, measured as [`estimate_grasp`] measures it
/// (None for a label that is not visible or a box without depth).
pub fn surface_offset(look: &Look, label: &GraspLabel) -> Option<f64> {
    if !label.visible {
        return None;
    }
    let (surface, _) = surface_point(look, label.bbox.as_ref()?)?;
    let [u, v] = label.center?;
    let grasp = look.camera_pose * Point3::from(look.intrinsics.deproject(u, v, label.depth));
    Some(surface.z - grasp.z)
}

/// The upper median of `values` (sorted in place); None if empty.
pub fn upper_median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    Some(values[values.len() / 2])
}

/// How far the grasp position lies below the surface the camera sees at the box centre, from
/// `looks` (the demonstration's own frames) where the grasp's square is in view: the median of
/// [`surface_offset`] over frames labelled without the occlusion test, which needs this very
/// number.
pub fn grasp_below_surface<'a>(looks: impl IntoIterator<Item = &'a Look>, grasp: &Isometry3<f64>, width: f64) -> Option<f64> {
    let mut offsets: Vec<f64> =
        looks.into_iter().filter_map(|look| surface_offset(look, &label(&look.camera_pose, &look.intrinsics, grasp, width, None))).collect();
    upper_median(&mut offsets)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ec_control::half_turn::wrap_half_turn;
    use ec_control::Intrinsics;
    use std::f64::consts::PI;

    fn intrinsics() -> Intrinsics {
        Intrinsics { fx: 308.0, fy: 308.0, cx: 160.0, cy: 120.0, width: 320, height: 240 }
    }

    /// Depth of the horizontal plane z = `top` seen from `camera` at every pixel centre.
    fn flat_depth(camera: &Isometry3<f64>, k: &Intrinsics, top: f64) -> Vec<f32> {
        let mut depth = vec![0.0f32; k.width * k.height];
        for j in 0..k.height {
            for i in 0..k.width {
                let ray = camera.rotation * k.deproject(i as f64 + 0.5, j as f64 + 0.5, 1.0);
                let t = (top - camera.translation.z) / ray.z;
                if t > 0.0 {
                    depth[j * k.width + i] = t as f32;
                }
            }
        }
        depth
    }

    #[test]
    fn label_then_estimate_round_trips_within_a_millimetre_and_a_degree() {
        let k = intrinsics();
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        let below = 0.015;
        for (yaw, offset, tilt) in [(0.3, (0.0, 0.0), 0.0), (-1.1, (0.05, -0.04), 0.25), (1.5, (-0.08, 0.06), -0.3), (2.6, (0.02, 0.09), 0.15)] {
            let grasp = Isometry3::from_parts(Translation3::new(0.55, -0.05, 0.12), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * down);
            // An oblique camera 0.3 m above, shifted and tilted, turned about its axis.
            let r = UnitQuaternion::from_euler_angles(tilt, 0.5 * tilt, 0.7 * yaw) * down;
            let camera = Isometry3::from_parts(Translation3::new(0.55 + offset.0, -0.05 + offset.1, 0.42), r);
            let l = label(&camera, &k, &grasp, 0.03, None);
            assert!(l.visible, "{l:?}");
            let look = Look { time: 0.0, camera_pose: camera, intrinsics: k, depth: flat_depth(&camera, &k, 0.12 + below), detections: Vec::new() };
            let detection = Detection { bbox: l.bbox.unwrap(), score: 0.9, cos2: (2.0 * l.yaw).cos(), sin2: (2.0 * l.yaw).sin() };
            let estimate = estimate_grasp(&look, &detection, below).unwrap();
            let error = (estimate.pose.translation.vector - grasp.translation.vector).norm();
            assert!(error < 0.001, "yaw {yaw}: {error} m");
            let finger = estimate.pose.rotation * Vector3::y();
            let truth = grasp.rotation * Vector3::y();
            let angle = wrap_half_turn(finger.angle(&truth)).abs();
            assert!(angle < 1f64.to_radians(), "yaw {yaw}: {angle} rad");
            assert!((estimate.pose.rotation * Vector3::z() + Vector3::z()).norm() < 1e-9);
            let measured = surface_offset(&look, &l).unwrap();
            assert!((measured - below).abs() < 0.0005, "offset {measured}");
        }
    }

    #[test]
    fn no_estimate_without_depth() {
        let k = intrinsics();
        let camera = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.3), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
        let look = Look { time: 0.0, camera_pose: camera, intrinsics: k, depth: vec![f32::NAN; k.width * k.height], detections: Vec::new() };
        let d = Detection { bbox: [150.0, 110.0, 170.0, 130.0], score: 0.9, cos2: 1.0, sin2: 0.0 };
        assert!(estimate_grasp(&look, &d, 0.01).is_none());
    }
}
