//! The hand's extent, so that the camera moves (the funnel, a search) keep it off the table: a
//! level hand (a drawer's approach) rolled about its axis reaches 10 cm below its TCP.

use nalgebra::{Isometry3, Point3};

/// Corners of the Franka Hand's collision boxes in the TCP frame (`assets/robots/panda/panda.urdf`):
/// the hand body (0.05 × 0.2 × 0.05 m, 0.0484–0.0984 m behind the TCP), both fingers fully open
/// (0.02 × 0.016 × 0.054 m, 40 mm out) and the camera housing (0.025 × 0.09 × 0.025 m).
const CORNERS: [(f64, f64, f64, f64, f64, f64); 3] = [
    // (x half, y half, x centre, y centre, z low, z high)
    (0.025, 0.1, 0.0, 0.0, -0.0984, -0.0484),
    (0.01, 0.056, 0.0, 0.0, -0.045, 0.009),
    (0.0125, 0.045, 0.066, 0.0, -0.091, -0.066),
];

/// The base z of the hand's lowest point with its TCP at `tcp`.
pub fn lowest_point(tcp: &Isometry3<f64>) -> f64 {
    let mut lowest = f64::INFINITY;
    for (hx, hy, cx, cy, z0, z1) in CORNERS {
        for (sx, sy, z) in
            [(-1.0, -1.0, z0), (-1.0, 1.0, z0), (1.0, -1.0, z0), (1.0, 1.0, z0), (-1.0, -1.0, z1), (-1.0, 1.0, z1), (1.0, -1.0, z1), (1.0, 1.0, z1)]
        {
            lowest = lowest.min((tcp * Point3::new(cx + sx * hx, cy + sy * hy, z)).z);
        }
    }
    lowest
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn a_hand_pointing_down_ends_at_its_fingertips_and_a_level_one_reaches_down_its_width() {
        let down = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.2), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
        assert!((lowest_point(&down) - (0.2 - 0.009)).abs() < 1e-9);
        // Level, approach along +x, fingers vertical: the hand body's 0.1 m half width is down.
        let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let pose = Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.26), level);
        assert!((lowest_point(&pose) - (0.26 - 0.1)).abs() < 1e-9, "{}", lowest_point(&pose));
    }
}
