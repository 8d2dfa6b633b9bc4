//! The half-turn symmetry of a parallel gripper: a grasp and the same grasp turned by π about its
//! approach axis (z) hold the part alike, so a grasp's yaw is known modulo π. The one place this
//! symmetry is coded; PBVS, the labels, the yaw estimates, the canonical grasp frame and the trial
//! judge use it.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

/// An angle wrapped to (−π/2, π/2].
pub fn wrap_half_turn(angle: f64) -> f64 {
    let a = angle.rem_euclid(PI); // [0, π)
    if a > FRAC_PI_2 {
        a - PI
    } else {
        a
    }
}

/// The other grasp of the pair: `rotation` turned by π about its own z (the approach axis).
pub fn half_turned(rotation: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    rotation * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI)
}

/// The yaw (about base z) of a finger axis `finger` (base frame), modulo π.
pub fn finger_yaw(finger: &Vector3<f64>) -> f64 {
    wrap_half_turn(finger.y.atan2(finger.x))
}

/// The angle Ψ between two grasp frames' finger axes (y) about `b`'s approach axis (z), modulo π
/// (rad, ≥ 0): both axes projected onto the plane across the approach. For a grasp from above
/// (`b`'s z straight down), the yaw on the table plane.
pub fn finger_yaw_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let z = b.rotation * Vector3::z();
    let across = |v: Vector3<f64>| v - z * v.dot(&z);
    let (fa, fb) = (across(a.rotation * Vector3::y()), across(b.rotation * Vector3::y()));
    wrap_half_turn(z.dot(&fb.cross(&fa)).atan2(fb.dot(&fa))).abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    #[test]
    fn wrap_keeps_the_right_end_of_the_half_turn() {
        assert_eq!(wrap_half_turn(FRAC_PI_2), FRAC_PI_2);
        assert!((wrap_half_turn(-FRAC_PI_2) - FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_half_turn(PI + 0.3) - 0.3).abs() < 1e-12);
        assert!((wrap_half_turn(2.0) - (2.0 - PI)).abs() < 1e-12);
    }

    #[test]
    fn a_half_turned_grasp_has_the_same_yaw_and_approach() {
        let r = UnitQuaternion::from_euler_angles(PI, 0.0, 0.4);
        let twin = half_turned(&r);
        assert!(((twin * Vector3::z()) - (r * Vector3::z())).norm() < 1e-12);
        assert!(((twin * Vector3::y()) + (r * Vector3::y())).norm() < 1e-12);
        let (a, b) = (Isometry3::from_parts(Translation3::identity(), r), Isometry3::from_parts(Translation3::identity(), twin));
        assert!(finger_yaw_error(&a, &b) < 1e-12);
        let turned = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(PI, 0.0, 0.4 + 0.25));
        assert!((finger_yaw_error(&a, &turned) - 0.25).abs() < 1e-9);
        // About a level approach: a turn about the approach counts, one about the fingers not.
        let level = Isometry3::from_parts(Translation3::new(0.6, 0.0, 0.26), UnitQuaternion::from_euler_angles(0.0, FRAC_PI_2, 0.0));
        let rolled = level * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        assert!((finger_yaw_error(&rolled, &level) - 0.3).abs() < 1e-9);
        let about_fingers = level * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.4);
        assert!(finger_yaw_error(&about_fingers, &level) < 1e-9);
        let twin = Isometry3::from_parts(rolled.translation, half_turned(&rolled.rotation));
        assert!((finger_yaw_error(&twin, &level) - 0.3).abs() < 1e-9);
    }
}
