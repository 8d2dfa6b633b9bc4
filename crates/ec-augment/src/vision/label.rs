//! The label of one camera frame, exactly as `docs/vision-dataset.md` defines `ec.GraspLabel`:
//! a square of side = the demonstrated gripper width, centred at the grasp position in the grasp
//! frame's x–y plane, projected with the intrinsics and the camera pose from kinematics (never the
//! simulator's truth).

use ec_control::half_turn::wrap_half_turn;
use ec_control::Intrinsics;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::Serialize;

/// A label is `occluded` when the rendered depth at its centre is more than this (m) in front of
/// the grasp position's depth.
pub const OCCLUSION_MARGIN: f64 = 0.02;

/// Foxglove's `{sec, nsec}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Timestamp {
    pub sec: u64,
    pub nsec: u32,
}

impl Timestamp {
    /// Of a non-negative time in seconds (rounded to the nanosecond).
    pub fn from_seconds(t: f64) -> Self {
        let ns = (t.max(0.0) * 1e9).round() as u64;
        Self { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

/// Whether a label counts as a positive, and why not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelReason {
    Visible,
    /// A corner of the square leaves the image or lies behind the camera.
    OutOfView,
    /// The rendered depth at the centre is more than [`OCCLUSION_MARGIN`] in front of the square.
    Occluded,
}

/// `ec.GraspLabel` (field names as the JSON); `timestamp` and `index` are the caller's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspLabel {
    pub timestamp: Timestamp,
    pub index: usize,
    pub visible: bool,
    pub reason: LabelReason,
    /// x1, y1, x2, y2 (px) of the projected corners; None when a corner lies behind the camera.
    #[serde(rename = "box")]
    pub bbox: Option<[f64; 4]>,
    /// The projection of the grasp position (px); None behind the camera.
    pub center: Option<[f64; 2]>,
    /// The finger axis (grasp y) in the camera frame, `atan2(a_y, a_x)` wrapped to (−π/2, π/2].
    pub yaw: f64,
    /// The grasp position's z in the camera frame (m).
    pub depth: f64,
    pub corners: Option<[[f64; 2]; 4]>,
}

/// The occlusion margin of the labels: the part's own top may lie this far in front of the grasp
/// position ([`OCCLUSION_MARGIN`] plus the grasp's depth below the visible surface, if known).
pub fn occlusion_margin(below_surface: Option<f64>) -> f64 {
    OCCLUSION_MARGIN + below_surface.unwrap_or(0.0).max(0.0)
}

/// The label of a frame taken from `camera_pose` (optical frame in the base frame) of the grasp
/// pose `grasp` (base frame) with a square of side `width`; `depth` (row-major, m) decides
/// occlusion when given.
pub fn label(camera_pose: &Isometry3<f64>, intrinsics: &Intrinsics, grasp: &Isometry3<f64>, width: f64, depth: Option<&[f32]>) -> GraspLabel {
    label_with_margin(camera_pose, intrinsics, grasp, width, depth, OCCLUSION_MARGIN)
}

/// [`label`] with the occlusion margin given: a grasp that lies `d` below the part's visible top
/// (a bar held deep in the fingers) needs `OCCLUSION_MARGIN + d`, or the part would occlude its
/// own grasp position in every frame.
pub fn label_with_margin(
    camera_pose: &Isometry3<f64>,
    intrinsics: &Intrinsics,
    grasp: &Isometry3<f64>,
    width: f64,
    depth: Option<&[f32]>,
    occlusion_margin: f64,
) -> GraspLabel {
    let to_camera = camera_pose.inverse() * grasp;
    let h = 0.5 * width;
    let corners_cam = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| to_camera * Point3::new(x, y, 0.0));
    let projected: Option<Vec<(f64, f64)>> = corners_cam.iter().map(|p| intrinsics.project(&p.coords)).collect();
    let corners = projected.map(|c| [0, 1, 2, 3].map(|i| [c[i].0, c[i].1]));
    let bbox = corners.map(|c| {
        let (us, vs) = (c.map(|p| p[0]), c.map(|p| p[1]));
        let min = |a: [f64; 4]| a.iter().copied().fold(f64::INFINITY, f64::min);
        let max = |a: [f64; 4]| a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        [min(us), min(vs), max(us), max(vs)]
    });
    let centre_cam = to_camera.translation.vector;
    let center = intrinsics.project(&centre_cam).map(|(u, v)| [u, v]);
    let finger: Vector3<f64> = to_camera.rotation * Vector3::y();
    let yaw = wrap_half_turn(finger.y.atan2(finger.x));
    let in_view = corners.is_some_and(|c| c.iter().all(|p| intrinsics.contains(p[0], p[1])));
    let occluded = || {
        let [u, v] = center?;
        let d = f64::from(*depth?.get(intrinsics.index(u, v)?)?);
        Some(d.is_finite() && d > 0.0 && d < centre_cam.z - occlusion_margin)
    };
    let reason = if !in_view {
        LabelReason::OutOfView
    } else if occluded().unwrap_or(false) {
        LabelReason::Occluded
    } else {
        LabelReason::Visible
    };
    GraspLabel { timestamp: Timestamp::default(), index: 0, visible: reason == LabelReason::Visible, reason, bbox, center, yaw, depth: centre_cam.z, corners }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use std::f64::consts::{FRAC_PI_2, PI};

    fn intrinsics() -> Intrinsics {
        Intrinsics { fx: 308.0, fy: 308.0, cx: 160.0, cy: 120.0, width: 320, height: 240 }
    }

    /// A grasp at the base origin approached from above (z down) with its fingers at `yaw` about
    /// the vertical, and a camera `height` straight above looking down (optical x along base x).
    fn scene(yaw: f64, height: f64) -> (Isometry3<f64>, Isometry3<f64>) {
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        let grasp = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.0), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * down);
        let camera = Isometry3::from_parts(Translation3::new(0.0, 0.0, height), down);
        (camera, grasp)
    }

    #[test]
    fn a_camera_straight_above_sees_a_centred_box_of_the_expected_side() {
        let (camera, grasp) = scene(0.0, 0.3);
        let k = intrinsics();
        let l = label(&camera, &k, &grasp, 0.03, None);
        assert!(l.visible && l.reason == LabelReason::Visible);
        let b = l.bbox.unwrap();
        let side = k.fx * 0.03 / 0.3;
        assert!(((b[2] - b[0]) - side).abs() < 1e-9 && ((b[3] - b[1]) - side).abs() < 1e-9, "{b:?}");
        assert!((l.center.unwrap()[0] - 160.0).abs() < 1e-9 && (l.center.unwrap()[1] - 120.0).abs() < 1e-9);
        assert!((l.depth - 0.3).abs() < 1e-12);
        let json = serde_json::to_value(&l).unwrap();
        for key in ["timestamp", "index", "visible", "reason", "box", "center", "yaw", "depth", "corners"] {
            assert!(json.get(key).is_some(), "{key} missing in {json}");
        }
        assert_eq!(json["reason"], "visible");
    }

    #[test]
    fn yaw_follows_the_grasp_modulo_pi() {
        // Camera x = base x, camera y = base −y (looking down).
        for theta in [-1.2, -0.5, 0.0, 0.3, 1.0, 1.5, 2.0, 3.0] {
            let (camera, grasp) = scene(theta, 0.4);
            let l = label(&camera, &intrinsics(), &grasp, 0.03, None);
            // The finger axis (grasp y = Rz(θ)·(0, −1, 0)) is (sin θ, −cos θ) in the base and
            // (sin θ, cos θ) in the camera.
            let expected = wrap_half_turn(theta.cos().atan2(theta.sin()));
            assert!((l.yaw - expected).abs() < 1e-9, "θ {theta}: {} vs {expected}", l.yaw);
            assert!(l.yaw > -FRAC_PI_2 && l.yaw <= FRAC_PI_2);
            // Half a turn of the grasp gives the same label.
            let (_, flipped) = scene(theta + PI, 0.4);
            assert!((label(&camera, &intrinsics(), &flipped, 0.03, None).yaw - l.yaw).abs() < 1e-9);
        }
        assert_eq!(wrap_half_turn(FRAC_PI_2), FRAC_PI_2);
        assert!((wrap_half_turn(-FRAC_PI_2) - FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn out_of_view_when_a_corner_leaves_the_image_or_the_square_is_behind() {
        let (camera, grasp) = scene(0.0, 0.3);
        let k = intrinsics();
        // The edge of the view at 0.3 m: u = 320 at x = 160 / 308 · 0.3 ≈ 0.156 m.
        let shifted = Translation3::new(0.15, 0.0, 0.0) * grasp;
        let l = label(&camera, &k, &shifted, 0.03, None);
        assert_eq!(l.reason, LabelReason::OutOfView);
        assert!(!l.visible && l.bbox.is_some() && l.center.is_some());
        let behind = Translation3::new(0.0, 0.0, 0.5) * grasp;
        let l = label(&camera, &k, &behind, 0.03, None);
        assert_eq!(l.reason, LabelReason::OutOfView);
        assert!(l.bbox.is_none() && l.center.is_none() && l.corners.is_none());
    }

    #[test]
    fn occluded_when_something_is_well_in_front_of_the_grasp() {
        let (camera, grasp) = scene(0.0, 0.3);
        let k = intrinsics();
        let mut depth = vec![0.29f32; k.width * k.height]; // a surface 1 cm in front: not occluding
        assert_eq!(label(&camera, &k, &grasp, 0.03, Some(&depth)).reason, LabelReason::Visible);
        // 5 cm in front around the centre pixel (the centre lies on a pixel corner).
        let around = [119 * 320 + 159, 119 * 320 + 160, 120 * 320 + 159, 120 * 320 + 160];
        around.iter().for_each(|&i| depth[i] = 0.25);
        let l = label(&camera, &k, &grasp, 0.03, Some(&depth));
        assert_eq!(l.reason, LabelReason::Occluded);
        assert!(!l.visible);
        around.iter().for_each(|&i| depth[i] = 0.0); // no depth: cannot tell, not occluded
        assert_eq!(label(&camera, &k, &grasp, 0.03, Some(&depth)).reason, LabelReason::Visible);
    }

    #[test]
    fn timestamps_split_seconds() {
        assert_eq!(Timestamp::from_seconds(1.25), Timestamp { sec: 1, nsec: 250_000_000 });
    }
}
