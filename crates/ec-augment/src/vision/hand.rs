//! The hand's extent, so that the camera moves (the funnel, a search) keep it off the table and off
//! the surface the grasped part stands on: a level hand (a drawer's approach) rolled about its axis
//! reaches 10 cm below its TCP, and one turned about its fingers reaches forward.

use nalgebra::{Isometry3, Point3};

use super::part_axis::SurfacePlane;

/// Corners of the Franka Hand's collision boxes in the TCP frame (`assets/robots/panda/panda.urdf`):
/// the hand body (0.05 × 0.2 × 0.05 m, 0.0484–0.0984 m behind the TCP), both fingers fully open
/// (0.02 × 0.016 × 0.054 m, 40 mm out), the camera housing (0.025 × 0.09 × 0.025 m) and the
/// square around link 7's cylinder (r = 0.045 m, 0.1 m long, ending 0.11 m behind the TCP): a
/// level view tilted up lowers it toward the table (drawer 2 seed 6's funnel: link 7 on the table,
/// 15 N).
const CORNERS: [(f64, f64, f64, f64, f64, f64); 4] = [
    // (x half, y half, x centre, y centre, z low, z high)
    (0.025, 0.1, 0.0, 0.0, -0.0984, -0.0484),
    (0.01, 0.056, 0.0, 0.0, -0.045, 0.009),
    (0.0125, 0.045, 0.066, 0.0, -0.091, -0.066),
    (0.045, 0.045, 0.0, 0.0, -0.2104, -0.1104),
];

/// The corners of the hand's collision boxes with its TCP at `tcp` (base frame).
fn corners(tcp: &Isometry3<f64>) -> impl Iterator<Item = Point3<f64>> + '_ {
    CORNERS.into_iter().flat_map(move |(hx, hy, cx, cy, z0, z1)| {
        [(-1.0, -1.0, z0), (-1.0, 1.0, z0), (1.0, -1.0, z0), (1.0, 1.0, z0), (-1.0, -1.0, z1), (-1.0, 1.0, z1), (1.0, -1.0, z1), (1.0, 1.0, z1)]
            .map(|(sx, sy, z)| tcp * Point3::new(cx + sx * hx, cy + sy * hy, z))
    })
}

/// The base z of the hand's lowest point with its TCP at `tcp`.
pub fn lowest_point(tcp: &Isometry3<f64>) -> f64 {
    corners(tcp).map(|c| c.z).fold(f64::INFINITY, f64::min)
}

/// How far (m) the hand's nearest point lies in front of `plane` with its TCP at `tcp`
/// (negative: through it).
pub fn clearance_from(tcp: &Isometry3<f64>, plane: &SurfacePlane) -> f64 {
    corners(tcp).map(|c| plane.distance(&c)).fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn a_level_hand_tilted_up_reaches_lowest_with_link_7_behind_it() {
        // Approach along +x, fingers along +y, then the approach tilted 0.3 rad up: link 7's
        // cylinder, 0.11–0.21 m behind the TCP, drops below the hand (drawer 2 seed 6: on the table).
        let level = nalgebra::Rotation3::from_basis_unchecked(&[Vector3::new(0.0, 0.0, -1.0), Vector3::y(), Vector3::x()]);
        let tilted = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.3) * UnitQuaternion::from_rotation_matrix(&level);
        let pose = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.2), tilted);
        let expected = 0.2 - (0.2104 * 0.3f64.sin() + 0.045 * 0.3f64.cos());
        assert!((lowest_point(&pose) - expected).abs() < 1e-9, "{} vs {expected}", lowest_point(&pose));
    }

    #[test]
    fn a_hand_pointing_down_ends_at_its_fingertips_and_a_level_one_reaches_down_its_width() {
        let down = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.2), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
        assert!((lowest_point(&down) - (0.2 - 0.009)).abs() < 1e-9);
        // Level, approach along +x, fingers vertical: the hand body's 0.1 m half width is down.
        let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let pose = Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.26), level);
        assert!((lowest_point(&pose) - (0.26 - 0.1)).abs() < 1e-9, "{}", lowest_point(&pose));
        // A front 0.15 m beyond that TCP, facing it: the open fingertips (9 mm past the TCP) are
        // nearest; turned by 0.5 rad about the fingers, the body's far end (0.1 m out) is.
        let front = SurfacePlane { normal: [-1.0, 0.0, 0.0], point: [0.55, 0.0, 0.26] };
        assert!((clearance_from(&pose, &front) - (0.15 - 0.009)).abs() < 1e-9, "{}", clearance_from(&pose, &front));
        let turned = Isometry3::from_parts(pose.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5) * level);
        let body = 0.15 - (0.1 * 0.5f64.sin() - 0.0484 * 0.5f64.cos());
        assert!(clearance_from(&turned, &front) < body + 1e-9 && clearance_from(&turned, &front) > body - 0.03, "{}", clearance_from(&turned, &front));
    }
}
