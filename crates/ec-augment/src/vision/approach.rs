//! The approach frame (docs/vision-dataset.md, "The geometry of a grasp"): the base frame turned
//! the least way that makes its z axis point against the demonstrated approach. A lock's knob is
//! grasped from above, so its approach frame *is* the base frame; a drawer's handle is grasped
//! horizontally, toward the drawer front, and in its approach frame the front is the "table" and
//! the handle bar stands up from it. Everything that reads depth as a height map (the position
//! estimate, the knob's top, the yaw cues) works in this frame, so the same code serves both, and
//! a grasp's yaw Ψ is its finger axis' angle about the approach.

use ec_control::Look;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Approaches within this angle (rad, 10°) of straight down are top-down: their frame is the
/// base frame itself. The table is level and a knob is approached straight down; a demonstrated
/// grasp pose (forward kinematics where the fingers started closing) tilts by the arm's tracking
/// error, a degree or less, which is not the approach.
pub const TOP_DOWN_TOLERANCE: f64 = 0.1745;

/// See the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ApproachFrame {
    /// Rotation from the base frame into the approach frame.
    work_from_base: UnitQuaternion<f64>,
}

impl Default for ApproachFrame {
    fn default() -> Self {
        Self::top_down()
    }
}

impl ApproachFrame {
    /// The base frame: an approach straight down.
    pub fn top_down() -> Self {
        Self { work_from_base: UnitQuaternion::identity() }
    }

    /// The frame of an approach direction (base frame, any length); top-down for a zero vector.
    pub fn from_approach(approach: &Vector3<f64>) -> Self {
        let Some(a) = approach.try_normalize(1e-12) else { return Self::top_down() };
        let up = -a;
        if up.angle(&Vector3::z()) < TOP_DOWN_TOLERANCE {
            return Self::top_down();
        }
        // The least rotation taking `up` onto z; for an approach straight up (never a grasp) any
        // half turn about a horizontal axis.
        let work_from_base =
            UnitQuaternion::rotation_between(&up, &Vector3::z()).unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
        Self { work_from_base }
    }

    /// The frame of a grasp pose's approach (its z axis).
    pub fn of_grasp(grasp: &Isometry3<f64>) -> Self {
        Self::from_approach(&(grasp.rotation * Vector3::z()))
    }

    pub fn is_top_down(&self) -> bool {
        self.work_from_base == UnitQuaternion::identity()
    }

    /// The approach direction, base frame (unit).
    pub fn approach(&self) -> Vector3<f64> {
        self.work_from_base.inverse() * -Vector3::z()
    }

    /// How far the approach points down (its cosine to the base's −z): 1 from above, 0 level.
    pub fn downward(&self) -> f64 {
        -self.approach().z
    }

    pub fn point_to_work(&self, p: &Point3<f64>) -> Point3<f64> {
        self.work_from_base * p
    }

    pub fn point_to_base(&self, p: &Point3<f64>) -> Point3<f64> {
        self.work_from_base.inverse() * p
    }

    pub fn pose_to_work(&self, pose: &Isometry3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::identity(), self.work_from_base) * pose
    }

    pub fn pose_to_base(&self, pose: &Isometry3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::identity(), self.work_from_base.inverse()) * pose
    }

    /// `look` with its camera pose in the approach frame (the depth is the same either way).
    pub fn look(&self, look: &Look) -> Look {
        if self.is_top_down() {
            return look.clone();
        }
        Look { camera_pose: self.pose_to_work(&look.camera_pose), ..look.clone() }
    }
}

/// A level approach turns to face the surface it grasps from by at most this much (rad) about
/// the vertical: a drawer's placement and a push turn its cabinet by up to 0.45 rad together.
pub const MAX_FACING: f64 = 0.6;

/// The turn (rad) about the base vertical that takes `frame`'s approach, in the horizontal
/// plane, onto the one into a surface of unit normal `normal` (approach frame, toward the camera
/// side), within ±[`MAX_FACING`]; 0 for a top-down frame (a table faces up) or a surface seen
/// edge-on.
pub fn facing_turn(frame: &ApproachFrame, normal: &Vector3<f64>) -> f64 {
    if frame.is_top_down() {
        return 0.0;
    }
    let into = frame.point_to_base(&Point3::from(-normal)).coords;
    let approach = frame.approach();
    let (a, b) = (Vector3::new(approach.x, approach.y, 0.0), Vector3::new(into.x, into.y, 0.0));
    if a.norm() < 1e-6 || b.norm() < 1e-6 {
        return 0.0;
    }
    a.cross(&b).z.atan2(a.dot(&b)).clamp(-MAX_FACING, MAX_FACING)
}

/// `pose` (base frame) turned by `angle` about the vertical through its origin.
pub fn turned_about_vertical(pose: &Isometry3<f64>, angle: f64) -> Isometry3<f64> {
    Isometry3::from_parts(pose.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle) * pose.rotation)
}

/// The farthest (m, at most `distance`) a TCP may back off from `grasp` along its approach axis
/// and keep `clearance` horizontally from the robot's base axis (bisection; a top-down approach
/// keeps its distance to the axis all the way).
pub fn cleared_backoff(grasp: &Isometry3<f64>, distance: f64, clearance: f64) -> f64 {
    let z = grasp.rotation * Vector3::z();
    let reach = |h: f64| (grasp.translation.vector - z * h).xy().norm();
    if reach(distance) >= clearance {
        return distance;
    }
    last_holding(0.0, distance, 40, |h| reach(h) >= clearance)
}

/// Bisection: the end of the run of values from `lo` (where `holds` holds) toward `hi` (where it
/// does not) on which it still holds, after `steps` halvings.
pub(super) fn last_holding(lo: f64, hi: f64, steps: usize, holds: impl Fn(f64) -> bool) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        if holds(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn a_level_approach_turns_to_face_the_surface_and_a_top_down_one_never() {
        let frame = ApproachFrame::from_approach(&Vector3::new(1.0, 0.0, 0.0));
        for turn in [-0.4, -0.1, 0.0, 0.25] {
            // A front turned by `turn` about the vertical: its normal (toward the robot) in base.
            let normal_base = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn) * -Vector3::x();
            let normal_work = frame.point_to_work(&Point3::from(normal_base)).coords;
            assert!((facing_turn(&frame, &normal_work) - turn).abs() < 1e-9, "{turn}");
            // Turning the demonstrated approach by it points it into the front.
            let grasp = Isometry3::from_parts(Translation3::new(0.6, 0.0, 0.26), UnitQuaternion::rotation_between(&Vector3::z(), &Vector3::x()).unwrap());
            let faced = turned_about_vertical(&grasp, facing_turn(&frame, &normal_work));
            assert!((faced.rotation * Vector3::z() + normal_base).norm() < 1e-9);
            assert_eq!(faced.translation, grasp.translation);
        }
        let steep = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.2) * -Vector3::x();
        assert_eq!(facing_turn(&frame, &frame.point_to_work(&Point3::from(steep)).coords), MAX_FACING);
        assert_eq!(facing_turn(&ApproachFrame::top_down(), &Vector3::new(0.3, 0.0, 1.0).normalize()), 0.0);
    }

    #[test]
    fn a_top_down_approach_is_the_base_frame_exactly() {
        let frame = ApproachFrame::from_approach(&Vector3::new(0.0, 0.0, -2.0));
        assert!(frame.is_top_down());
        assert!(ApproachFrame::from_approach(&Vector3::new(0.05, -0.03, -1.0)).is_top_down());
        assert!(!ApproachFrame::from_approach(&Vector3::new(0.3, 0.0, -1.0)).is_top_down());
        let down = Isometry3::from_parts(Translation3::new(0.5, 0.1, 0.1), UnitQuaternion::from_euler_angles(PI, 0.0, 0.3));
        assert!(ApproachFrame::of_grasp(&down).is_top_down());
        assert_eq!(frame.pose_to_work(&down), down);
        assert!((frame.downward() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_level_approach_points_down_in_its_frame_and_round_trips() {
        for yaw in [0.0, 0.4, -1.2] {
            let approach = Vector3::new(f64::cos(yaw), f64::sin(yaw), 0.0);
            let frame = ApproachFrame::from_approach(&approach);
            assert!(!frame.is_top_down());
            assert!((frame.approach() - approach).norm() < 1e-12);
            assert!(frame.downward().abs() < 1e-12);
            // The approach is straight down in the frame; the base's vertical stays in its x–y plane.
            let a = frame.work_from_base * approach;
            assert!((a + Vector3::z()).norm() < 1e-12);
            assert!((frame.work_from_base * Vector3::z()).z.abs() < 1e-12);
            let p = Point3::new(0.6, -0.1, 0.26);
            assert!((frame.point_to_base(&frame.point_to_work(&p)) - p).norm() < 1e-12);
            let pose = Isometry3::from_parts(Translation3::new(0.3, 0.2, 0.1), UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0));
            let back = frame.pose_to_base(&frame.pose_to_work(&pose));
            assert!((back.translation.vector - pose.translation.vector).norm() < 1e-12 && back.rotation.angle_to(&pose.rotation) < 1e-12);
        }
    }

    #[test]
    fn backing_off_toward_the_robot_stops_at_the_clearance() {
        let level = Isometry3::from_parts(Translation3::new(0.6, 0.0, 0.26), UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.5 * PI));
        assert!((cleared_backoff(&level, 0.45, 0.3) - 0.3).abs() < 1e-9);
        assert_eq!(cleared_backoff(&level, 0.2, 0.3), 0.2);
        let down = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.1), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
        assert_eq!(cleared_backoff(&down, 0.45, 0.3), 0.45);
    }
}
