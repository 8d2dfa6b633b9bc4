//! The knob on the part a detection lies on (DESIGN §6): a detector trained on one knob may fire
//! beside another, on the housing under it; the knob is what stands highest on that part,
//! whatever its shape. Its top, less a depth learned on the demonstration's labelled frames
//! ([`KnobPrior`]), is the grasp position.

use ec_control::Look;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::height_map::{components, from_centre, height_map, mode, DepthYawParams};

/// The top of the part a detection lies on: the highest cells of the raised part nearest the
/// window's centre, within [`DepthYawParams::knob_cut`] of its highest point and connected to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct KnobTop {
    /// x, y: the centroid of the top cells; z: the highest point (base frame, m).
    pub top: Point3<f64>,
    pub cells: usize,
}

/// Finds the knob near `near` (an estimate from a detection, base frame) in the depth: a detector
/// trained on one knob may fire beside another (on the housing under it); the knob is what stands
/// highest on the part it fired on, whatever its shape. Searches a window
/// [`DepthYawParams::search_factor`] grasp widths across.
pub fn knob_top(look: &Look, near: &Point3<f64>, grasp_width: f64, params: &DepthYawParams) -> Option<KnobTop> {
    if !(grasp_width.is_finite() && grasp_width > 0.0 && near.coords.iter().all(|v| v.is_finite())) {
        return None;
    }
    let mut map = height_map(look, near, 0.5 * params.search_factor * grasp_width, params)?;
    map.fill(1, f64::max);
    let valid: Vec<f64> = map.height.iter().copied().filter(|h| !h.is_nan()).collect();
    if valid.is_empty() {
        return None;
    }
    let floor = mode(&valid, 0.002);
    let raised: Vec<bool> = map.height.iter().map(|h| *h > floor + 0.003).collect();
    let (label, parts) = components(&map, &raised);
    // The part under the detection, or the nearest within a grasp width and a half.
    let reach = (1.5 * grasp_width / map.cell).max(2.0);
    let nearest = (0..raised.len()).filter(|&k| raised[k]).min_by(|&a, &b| from_centre(&map, a).total_cmp(&from_centre(&map, b)))?;
    if from_centre(&map, nearest) > reach {
        return None;
    }
    let part = &parts[label[nearest]];
    let &highest = part.iter().max_by(|&&a, &&b| map.height[a].total_cmp(&map.height[b]))?;
    let h_max = map.height[highest];
    let top: Vec<bool> = (0..raised.len()).map(|k| label[k] == label[nearest] && map.height[k] > h_max - params.knob_cut).collect();
    let (top_label, top_parts) = components(&map, &top);
    let cells = &top_parts[top_label[highest]];
    let (sx, sy) = cells.iter().fold((0.0, 0.0), |(sx, sy), &k| {
        let (x, y) = map.cell_centre(k % map.n, k / map.n);
        (sx + x, sy + y)
    });
    let count = cells.len() as f64;
    Some(KnobTop { top: Point3::new(sx / count, sy / count, h_max), cells: cells.len() })
}

/// How far the grasp lies below the knob's top (m), learned on the demonstration's labelled frames
/// like the [`YawPrior`]: the grasp position of a refined estimate is [`KnobTop::top`] this far
/// down.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KnobPrior {
    pub below_top: f64,
    /// Frames it was learned from, and the median horizontal distance (m) of their knob top's
    /// centroid from the labelled grasp position (how well the centroid finds the grasp).
    pub frames: usize,
    pub centroid_error: f64,
    /// A bar's length along its axis (m), the median over the frames that showed it whole
    /// ([`super::PartFootprint::length`]): its middle from the end in view when the other is cut
    /// off. Absent for a knob.
    #[serde(default)]
    pub length: Option<f64>,
}

impl KnobPrior {
    /// From pairs (knob top, labelled grasp position); None without any.
    pub fn learn(pairs: &[(Point3<f64>, Point3<f64>)]) -> Option<Self> {
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied()
        };
        let below_top = median(pairs.iter().map(|(t, g)| t.z - g.z).collect())?;
        let centroid_error = median(pairs.iter().map(|(t, g)| (t.xy() - g.xy()).norm()).collect())?;
        Some(Self { below_top, frames: pairs.len(), centroid_error, length: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::depth_yaw::tests::{camera_looking_at, intrinsics, lock_like, look, render, Block};
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn the_knob_is_found_from_a_detection_on_the_housing_beside_it_and_a_taller_distractor_is_not() {
        let at = Vector3::new(0.5, 0.05, 0.0);
        let yaw = 0.7;
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let mut blocks = lock_like(false);
        // A taller box off the part (not touching it).
        blocks.push(Block { centre: Vector3::new(0.03, -0.09, 0.09), half: Vector3::new(0.015, 0.015, 0.09), yaw: 0.3 });
        let knob = at + turn * Vector3::new(0.0, -0.015, 0.142);
        let top = knob.z + 0.0125;
        for (offset, roll) in [(Vector3::new(0.0, 0.0, 0.3), 0.0), (Vector3::new(0.06, -0.04, 0.25), 1.0), (Vector3::new(-0.05, 0.02, 0.4), -0.5)] {
            let camera = camera_looking_at(knob, offset, roll);
            let depth = render(&camera, &intrinsics(), &blocks, at, yaw);
            // The detection landed on the housing 4 cm along the plate from the knob.
            let near = Point3::from(at + turn * Vector3::new(0.04, 0.0, 0.1));
            let found = knob_top(&look(camera, depth), &near, 0.03, &DepthYawParams::default()).unwrap();
            let error = (found.top.coords.xy() - knob.xy()).norm();
            assert!(error < 0.004, "{offset:?}: knob centroid {error} m off ({found:?})");
            assert!((found.top.z - top).abs() < 0.002, "{offset:?}: top {} vs {top}", found.top.z);
        }
    }

    #[test]
    fn the_prior_is_the_median_depth_below_the_top() {
        let pairs = [(0.14, 0.127), (0.15, 0.1375), (0.15, 0.14)].map(|(top, grasp)| (Point3::new(0.0, 0.0, top), Point3::new(0.001, 0.0, grasp)));
        let knob = KnobPrior::learn(&pairs).unwrap();
        assert!((knob.below_top - 0.0125).abs() < 1e-9 && knob.frames == 3 && (knob.centroid_error - 0.001).abs() < 1e-12, "{knob:?}");
        assert!(KnobPrior::learn(&[]).is_none());
    }
}
