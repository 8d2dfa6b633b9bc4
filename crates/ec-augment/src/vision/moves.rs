//! Poses the visual grasp moves through: above a grasp along its approach, a hand aligned with
//! the approach, raised above the floor, and the search's stops.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::grasp_types::SearchParams;
use super::hand::lowest_point;

/// The pose `height` above `grasp`, against its approach axis.
pub(super) fn above(grasp: &Isometry3<f64>, height: f64) -> Isometry3<f64> {
    Translation3::from(-(grasp.rotation * Vector3::z()) * height) * grasp
}

/// `rotation` turned the least way so that its z axis points along `approach`.
pub(super) fn aligned(rotation: &UnitQuaternion<f64>, approach: &Vector3<f64>) -> UnitQuaternion<f64> {
    let z = rotation * Vector3::z();
    UnitQuaternion::rotation_between(&z, approach).unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)) * rotation
}

/// `pose` raised (base z) until the hand's lowest point clears `floor`.
pub(super) fn above_floor(pose: Isometry3<f64>, floor: f64) -> Isometry3<f64> {
    let short = floor - lowest_point(&pose);
    if short > 0.0 {
        Translation3::new(0.0, 0.0, short) * pose
    } else {
        pose
    }
}

/// The search's stops (approach frame): a grid over the region around `start` (the observation
/// pose), `advance` closer to the surface. First the stops next to the one nearest `from` (a
/// closer look where the first one was), then the grid's border (the first look saw the middle
/// of the region, so a part it missed most likely lies toward the edges), then the rest; each
/// group in a nearest-neighbour tour. Measured on locks outside the first view and on drawers
/// (ARCHITECTURE.md, "Search and target verification"): a serpentine from mid-grid left the row next to the start for
/// last; the border first sent a level hand 15 cm down a cabinet's front to a wrong bar; rings
/// outward reached the border too late.
pub(super) fn stops(search: &SearchParams, start: &Vector3<f64>, from: &Vector3<f64>) -> Vec<Vector3<f64>> {
    let ((x0, x1), (y0, y1)) = search.region;
    let ((x0, x1), (y0, y1)) = ((start.x + x0, start.x + x1), (start.y + y0, start.y + y1));
    let height = start.z - search.advance;
    let grid = |a: f64, b: f64| {
        let n = ((b - a) / search.step).ceil().max(0.0) as usize + 1;
        (0..n).map(move |i| if n > 1 { a + (b - a) * i as f64 / (n - 1) as f64 } else { a }).collect::<Vec<_>>()
    };
    let (xs, ys) = (grid(x0, x1), grid(y0, y1));
    let cells: Vec<(usize, usize)> = (0..xs.len()).flat_map(|i| (0..ys.len()).map(move |j| (i, j))).collect();
    let at = |(i, j): (usize, usize)| Vector3::new(xs[i], ys[j], height);
    let first = cells.iter().copied().min_by(|&a, &b| (at(a) - from).norm().total_cmp(&(at(b) - from).norm())).unwrap_or((0, 0));
    let ring = |(i, j): (usize, usize)| i.abs_diff(first.0).max(j.abs_diff(first.1));
    let border = |(i, j): (usize, usize)| i == 0 || j == 0 || i + 1 == xs.len() || j + 1 == ys.len();
    // First the stops next to the hand, then the border, then the rest.
    let rank = |c: (usize, usize)| {
        if ring(c) <= 1 {
            0
        } else if border(c) {
            1
        } else {
            2
        }
    };
    let mut tour = Vec::with_capacity(cells.len());
    let mut here = *from;
    for r in 0..3 {
        let mut left: Vec<Vector3<f64>> = cells.iter().filter(|&&c| rank(c) == r).map(|&c| at(c)).collect();
        while !left.is_empty() {
            let next = (0..left.len()).min_by(|&a, &b| (left[a] - here).norm().total_cmp(&(left[b] - here).norm())).unwrap_or(0);
            here = left.remove(next);
            tour.push(here);
        }
    }
    tour
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_search_tour_visits_every_stop_once_near_ones_then_the_border() {
        let search = SearchParams { advance: 0.15, region: ((-0.2, 0.2), (-0.4, 0.4)), step: 0.15, timeout: 60.0 };
        let start = Vector3::new(0.5, 0.0, 0.5);
        let from = Vector3::new(0.52, -0.01, 0.35);
        let tour = stops(&search, &start, &from);
        assert_eq!(tour.len(), 4 * 7);
        for (i, a) in tour.iter().enumerate() {
            assert!((a.z - 0.35).abs() < 1e-12);
            assert!(tour[i + 1..].iter().all(|b| (a - b).norm() > 1e-9), "stop {i} visited twice");
        }
        assert!((tour[0] - Vector3::new(0.5667, 0.0, 0.35)).norm() < 1e-3, "first stop {:?}", tour[0]);
        let near = |p: &Vector3<f64>| (p.x - tour[0].x).abs() < 0.14 && (p.y - tour[0].y).abs() < 0.14;
        let border = |p: &Vector3<f64>| (p.x - 0.3).abs() < 1e-9 || (p.x - 0.7).abs() < 1e-9 || (p.y.abs() - 0.4).abs() < 1e-9;
        // 3 × 3 around the first stop (one of its columns on the border), then the rest of the border.
        assert!(tour[..9].iter().all(near), "{tour:?}");
        let rest_of_border = tour.iter().filter(|p| border(p) && !near(p)).count();
        assert!(tour[9..9 + rest_of_border].iter().all(border), "{tour:?}");
        assert!(!tour[9 + rest_of_border..].iter().any(border), "{tour:?}");
    }
}
