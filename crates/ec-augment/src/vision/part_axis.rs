//! Grasp yaw from the grasped part's own axis: a drawer's handle bar is long, and a parallel
//! gripper holds it across that length, wherever the bar is turned on its hub and whatever the
//! front around it shows (drawer 2's bar is tilted 30° on a level front). In the approach frame's
//! height map the bar is the raised part at the grasp (the cells a centimetre above the plane of
//! the front, connected to the estimate); its principal axis is the cue, and the middle of its
//! footprint the grasp position (a bar has no top: turned with its cabinet, one end stands
//! highest). Which
//! cue a grasp uses, and the finger axis' offset from it, are learned from the demonstration
//! ([`super::YawPrior`]); a compact knob has no axis of its own to speak of, and its lock's cue is
//! the edges around it ([`super::depth_yaw`]).

use ec_control::half_turn::wrap_half_turn;
use ec_control::Look;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::approach::ApproachFrame;
use super::depth_yaw::DepthYaw;
use super::height_map::{components, from_centre, height_map, DepthYawParams};

/// A part this much longer than wide (the square root of its footprint's eigenvalue ratio) has
/// an axis: a rectangle's ratio is its aspect ratio. Bar handles are 5–6× longer than thick;
/// knobs are at most ~1.5×.
pub const MIN_ELONGATION: f64 = 2.0;

/// The window a part's footprint is read in, in grasp widths: a bar 5–6 grasp widths long, the
/// estimate a grasp width off its middle.
const WINDOW_FACTOR: f64 = 8.0;
/// Cells this far (m) above the surface plane belong to a raised part: a handle stands 4–6 cm
/// out from its front; a tilted front's own cells scatter by millimetres about the plane.
const RAISED: f64 = 0.01;

/// A part cell whose top projects this close (px) to the image's edge may go on beyond it.
const EDGE_PX: f64 = 2.0;

/// The raised part at a grasp estimate, in the approach frame: a handle bar on a drawer's front.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartFootprint {
    /// The middle of the footprint (x, y) and the part's visible top there (z), approach frame.
    pub centre: Point3<f64>,
    /// The footprint's long axis (yaw about the approach, modulo π) and how much longer than wide
    /// it is.
    pub axis_yaw: f64,
    pub elongation: f64,
    pub cells: usize,
    /// The footprint runs into what the camera did not see (beyond the image) or out of the
    /// window: its middle along the axis is unknown.
    pub clipped: bool,
    /// Along the axis from `centre` (m): where the footprint ends, and whether that end is cut
    /// off (by the image's rim or the window).
    pub ends: [(f64, bool); 2],
    /// The surface the part stands on, `z = a x + b y + c` (approach frame): (a, b, c).
    pub surface: Vector3<f64>,
}

impl PartFootprint {
    /// The unit normal of the surface the part stands on, toward the camera's side (approach
    /// frame).
    pub fn surface_normal(&self) -> Vector3<f64> {
        Vector3::new(-self.surface.x, -self.surface.y, 1.0).normalize()
    }

    /// The footprint's length along its axis (m).
    pub fn length(&self) -> f64 {
        self.ends[1].0 - self.ends[0].0
    }

    /// Where along the part to grasp (approach frame): the middle of the footprint; for a
    /// footprint cut off at one end, half the part's `length` (when known) from the end in view;
    /// else the point of its axis nearest `reference` (an earlier estimate, or this look's). Across
    /// the axis a clipped footprint is whole; its height follows the surface's slope from the
    /// visible middle (the bar stands parallel to its front: on a cabinet turned by 0.15 rad the
    /// middle of a half-seen bar stood 10 mm off the visible middle's height).
    pub fn grasp_point(&self, reference: &Point3<f64>, length: Option<f64>) -> Point3<f64> {
        if !self.clipped {
            return self.centre;
        }
        let axis = Vector3::new(self.axis_yaw.cos(), self.axis_yaw.sin(), 0.0);
        let along = match (self.ends, length) {
            ([(low, false), (_, true)], Some(l)) => low + 0.5 * l,
            ([(_, true), (high, false)], Some(l)) => high - 0.5 * l,
            _ => (reference - self.centre).dot(&axis),
        };
        let rise = along * (self.surface.x * axis.x + self.surface.y * axis.y);
        self.centre + axis * along + Vector3::z() * rise
    }

    /// The footprint has an axis to read Ψ from.
    pub fn believable(&self, params: &DepthYawParams) -> bool {
        self.elongation >= MIN_ELONGATION && self.cells >= params.min_edge_cells
    }
}

/// A plane in the base frame: its unit normal, toward the side the camera sees it from, and a
/// point of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurfacePlane {
    pub normal: [f64; 3],
    pub point: [f64; 3],
}

impl SurfacePlane {
    /// Signed distance (m) of `p` from the plane, positive on the normal's side.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        Vector3::from(self.normal).dot(&(p - Point3::from(self.point)))
    }
}

/// The surface the grasped part stands on (a drawer's front), from `looks` at it (base frame): in
/// each, the plane under the part's footprint at `grasp` (in the grasp's approach frame); the
/// median normal and the median distance of the grasp from it. None where no look shows the part.
pub fn grasped_surface<'a>(
    looks: impl IntoIterator<Item = &'a Look>,
    grasp: &Isometry3<f64>,
    grasp_width: f64,
    params: &DepthYawParams,
) -> Option<SurfacePlane> {
    let frame = ApproachFrame::of_grasp(grasp);
    let at = frame.point_to_work(&Point3::from(grasp.translation.vector));
    let (normals, mut depths): (Vec<Vector3<f64>>, Vec<f64>) = looks
        .into_iter()
        .filter_map(|look| part_footprint(&frame.look(look), &at, grasp_width, params))
        .map(|f| {
            let normal = frame.point_to_base(&Point3::from(f.surface_normal())).coords;
            let under = frame.point_to_base(&Point3::new(at.x, at.y, f.surface.x * at.x + f.surface.y * at.y + f.surface.z));
            (normal, normal.dot(&(grasp.translation.vector - under.coords)))
        })
        .unzip();
    if normals.is_empty() {
        return None;
    }
    let median = |values: &mut Vec<f64>| {
        values.sort_by(f64::total_cmp);
        values[values.len() / 2]
    };
    let normal = Vector3::from_fn(|i, _| median(&mut normals.iter().map(|n| n[i]).collect())).try_normalize(1e-9)?;
    let depth = median(&mut depths);
    let point = grasp.translation.vector - normal * depth;
    Some(SurfacePlane { normal: normal.into(), point: point.into() })
}

/// The surface the part stands on as a plane `z = a x + b y + c`: the plane most cells below the
/// part lie within [`PLANE_BAND`] of (RANSAC over seeded triples of them), refitted by least
/// squares on its inliers. A drawer's front is a plane tilted by the cabinet's turn, which no
/// single height describes, and beside it the open carcass shows deeper walls.
fn surface_plane(cells: &[(f64, f64, f64)]) -> Option<Vector3<f64>> {
    if cells.len() < 10 {
        return None;
    }
    let through = |p: [&(f64, f64, f64); 3]| {
        let m = Matrix3::new(p[0].0, p[0].1, 1.0, p[1].0, p[1].1, 1.0, p[2].0, p[2].1, 1.0);
        m.lu().solve(&Vector3::new(p[0].2, p[1].2, p[2].2))
    };
    let residual = |plane: &Vector3<f64>, c: &(f64, f64, f64)| (c.2 - (plane.x * c.0 + plane.y * c.1 + plane.z)).abs();
    let support = |plane: &Vector3<f64>| cells.iter().filter(|c| residual(plane, c) < PLANE_BAND).count();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut best: Option<(Vector3<f64>, usize)> = None;
    for _ in 0..PLANE_TRIES {
        let pick = [(); 3].map(|_| &cells[rng.random_range(0..cells.len())]);
        let Some(plane) = through(pick) else { continue };
        // Steeper than 60° is a wall seen edge-on, not the surface under the part.
        if plane.x.hypot(plane.y) > 1.7 {
            continue;
        }
        let count = support(&plane);
        if best.is_none_or(|(_, b)| count > b) {
            best = Some((plane, count));
        }
    }
    let (plane, _) = best?;
    let (mut a, mut b) = (Matrix3::zeros(), Vector3::zeros());
    for c in cells.iter().filter(|c| residual(&plane, c) < PLANE_BAND) {
        let row = Vector3::new(c.0, c.1, 1.0);
        a += row * row.transpose();
        b += row * c.2;
    }
    a.lu().solve(&b).or(Some(plane))
}

/// Cells within this (m) of a plane support it.
const PLANE_BAND: f64 = 0.004;
/// Plane hypotheses tried.
const PLANE_TRIES: usize = 64;

/// The raised part nearest `near` (an estimate, approach frame) on `look` (approach frame): the
/// cells more than [`RAISED`] above the surface plane, connected, the component nearest the
/// estimate within a grasp width and a half. None where the window holds no such part.
///
/// A detector fires anywhere along a bar, and from a box near one end the other lies beyond the
/// window: the window is then moved to the part's visible middle and widened to hold it (at most
/// [`RECENTRE`] times), so only the image's rim cuts a footprint off.
pub fn part_footprint(look: &Look, near: &Point3<f64>, grasp_width: f64, params: &DepthYawParams) -> Option<PartFootprint> {
    if !(grasp_width.is_finite() && grasp_width > 0.0 && near.coords.iter().all(|v| v.is_finite())) {
        return None;
    }
    let half = 0.5 * WINDOW_FACTOR * grasp_width;
    let (mut footprint, mut window_cut) = footprint_in_window(look, near, half, near, grasp_width, params)?;
    for _ in 0..RECENTRE {
        if !window_cut {
            break;
        }
        let centre = Point3::new(footprint.centre.x, footprint.centre.y, near.z);
        let wider = half.max(0.5 * footprint.length() + 2.0 * grasp_width);
        match footprint_in_window(look, &centre, wider, near, grasp_width, params) {
            // The same part: its middle moved less than a grasp width off the axis.
            Some((f, cut)) if axis_offset(&footprint, &f.centre) < grasp_width => (footprint, window_cut) = (f, cut),
            _ => break,
        }
    }
    Some(footprint)
}

/// Re-centrings of the window on a part it cut off.
const RECENTRE: usize = 2;

/// How far (m) `point` lies from `footprint`'s axis, across it.
fn axis_offset(footprint: &PartFootprint, point: &Point3<f64>) -> f64 {
    let (dx, dy) = (point.x - footprint.centre.x, point.y - footprint.centre.y);
    (-dx * footprint.axis_yaw.sin() + dy * footprint.axis_yaw.cos()).abs()
}

/// [`part_footprint`] in the window `half` (m) across each way about `window` (approach frame), the
/// part chosen near `window` and reaching up to `near`'s height; and whether the window's border
/// cut it off.
fn footprint_in_window(
    look: &Look,
    window: &Point3<f64>,
    half: f64,
    near: &Point3<f64>,
    grasp_width: f64,
    params: &DepthYawParams,
) -> Option<(PartFootprint, bool)> {
    let mut map = height_map(look, window, half, params)?;
    map.fill(1, f64::max);
    let n = map.n;
    // The surface lies below the part: the cells under the estimate less the knob cut.
    let below = near.z - params.knob_cut;
    let seen: Vec<(f64, f64, f64)> = (0..n * n)
        .filter(|&k| !map.height[k].is_nan() && map.height[k] < below)
        .map(|k| {
            let (x, y) = map.cell_centre(k % n, k / n);
            (x, y, map.height[k])
        })
        .collect();
    let plane = surface_plane(&seen)?;
    let above = |k: usize| {
        let (x, y) = map.cell_centre(k % n, k / n);
        map.height[k] - (plane.x * x + plane.y * y + plane.z)
    };
    let raised: Vec<bool> = (0..n * n).map(|k| !map.height[k].is_nan() && above(k) > RAISED).collect();
    let (label, parts) = components(&map, &raised);
    // The part the estimate lies on reaches up to the estimate's height (the box's depth is the
    // part's face): a patch of a tilted front that the plane fit left proud does not.
    let reaches: Vec<bool> = parts.iter().map(|part| part.iter().any(|&k| map.height[k] > near.z - params.knob_cut)).collect();
    let reach = (1.5 * grasp_width / map.cell).max(2.0);
    let nearest = (0..raised.len()).filter(|&k| raised[k] && reaches[label[k]]).min_by(|&a, &b| from_centre(&map, a).total_cmp(&from_centre(&map, b)))?;
    if from_centre(&map, nearest) > reach {
        return None;
    }
    let cells = &parts[label[nearest]];
    // Clipped: a cell on the window's border, or one whose top projects onto the image's rim.
    let last = n - 1;
    let (k, to_camera) = (&look.intrinsics, look.camera_pose.inverse());
    let on_rim = |x: f64, y: f64, z: f64| {
        let p = to_camera * Point3::new(x, y, z);
        k.project(&p.coords).is_none_or(|(u, v)| u < EDGE_PX || v < EDGE_PX || u > k.width as f64 - EDGE_PX || v > k.height as f64 - EDGE_PX)
    };
    let on_border: Vec<bool> = cells.iter().map(|&c| [c % n, c / n].iter().any(|&i| i == 0 || i == last)).collect();
    let cut: Vec<bool> = cells
        .iter()
        .zip(&on_border)
        .map(|(&c, &border)| {
            let (x, y) = map.cell_centre(c % n, c / n);
            border || on_rim(x, y, map.height[c])
        })
        .collect();
    let clipped = cut.iter().any(|&c| c);
    let points: Vec<(f64, f64)> = cells.iter().map(|&k| map.cell_centre(k % n, k / n)).collect();
    let count = points.len() as f64;
    let (mx, my) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / count, b + y / count));
    let (sxx, syy, sxy) = points.iter().fold((0.0, 0.0, 0.0), |(a, b, c), (x, y)| {
        let (dx, dy) = (x - mx, y - my);
        (a + dx * dx, b + dy * dy, c + dx * dy)
    });
    // The footprint's principal axes: eigenvalues of the 2×2 scatter.
    let (mean, half_gap) = (0.5 * (sxx + syy), (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt());
    let (major, minor) = (mean + half_gap, (mean - half_gap).max(1e-12 * mean.max(1e-300)));
    // The top in the middle: the median height of the part's cells within a grasp width of it
    // (a bar turned with its cabinet is higher at one end).
    let mut middle: Vec<f64> = cells.iter().zip(&points).filter(|(_, (x, y))| (x - mx).hypot(y - my) <= grasp_width).map(|(&k, _)| map.height[k]).collect();
    middle.sort_by(f64::total_cmp);
    let top = *middle.get(middle.len() / 2)?;
    let axis_yaw = wrap_half_turn(0.5 * (2.0 * sxy).atan2(sxx - syy));
    // The ends along the axis; an end is cut off when a cut cell lies within two cells of it.
    let along: Vec<f64> = points.iter().map(|(x, y)| (x - mx) * axis_yaw.cos() + (y - my) * axis_yaw.sin()).collect();
    let (low, high) = along.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| (a.min(t), b.max(t)));
    let cut_near = |end: f64| along.iter().zip(&cut).any(|(t, &c)| c && (t - end).abs() <= 2.0 * map.cell);
    let ends = [(low, cut_near(low)), (high, cut_near(high))];
    let footprint =
        PartFootprint { centre: Point3::new(mx, my, top), axis_yaw, elongation: (major / minor).sqrt(), cells: cells.len(), clipped, ends, surface: plane };
    Some((footprint, on_border.iter().any(|&b| b)))
}

/// The long axis of the part at `centre` (the estimated grasp position, approach frame): its yaw
/// in [`DepthYaw::edge_yaw`] and its elongation in [`DepthYaw::ratio`]; None where the window
/// holds no raised part near the centre.
pub fn part_axis(look: &Look, centre: &Point3<f64>, grasp_width: f64, params: &DepthYawParams) -> Option<DepthYaw> {
    let f = part_footprint(look, centre, grasp_width, params)?;
    let believable = f.believable(params);
    Some(DepthYaw { edge_yaw: f.axis_yaw, ratio: f.elongation, edge_cells: f.cells, alignment: 1.0 - 1.0 / (f.elongation * f.elongation), believable })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::depth_yaw::tests::{camera_looking_at, intrinsics, look, render, Block};

    /// A level front (a "table" in the approach frame) with a bar on a hub standing 40 mm out.
    fn bar_on_front(length: f64, thickness: f64, bar_yaw: f64) -> Vec<Block> {
        vec![
            Block { centre: Vector3::new(0.0, 0.0, 0.01), half: Vector3::new(0.16, 0.07, 0.01), yaw: 0.0 },
            Block { centre: Vector3::new(0.0, 0.0, 0.03), half: Vector3::new(0.008, 0.008, 0.012), yaw: 0.0 },
            Block { centre: Vector3::new(0.0, 0.0, 0.04 + 0.5 * thickness), half: Vector3::new(0.5 * length, 0.5 * thickness, 0.5 * thickness), yaw: bar_yaw },
        ]
    }

    #[test]
    fn the_axis_follows_the_bar_not_the_front_whatever_the_view() {
        let at = Vector3::new(0.0, 0.0, 0.0);
        for (bar_yaw, offset, roll) in [
            (0.0, Vector3::new(0.0, 0.0, 0.35), 0.0),
            (0.52, Vector3::new(0.06, -0.04, 0.25), 0.8),
            (-0.9, Vector3::new(-0.05, 0.08, 0.15), -1.3),
            (1.4, Vector3::new(0.0, 0.03, 0.4), 2.2),
        ] {
            let grasp = Vector3::new(0.0, 0.0, 0.051);
            let camera = camera_looking_at(grasp, offset, roll);
            let depth = render(&camera, &intrinsics(), &bar_on_front(0.12, 0.022, bar_yaw), at, 0.0);
            let axis = part_axis(&look(camera, depth), &Point3::from(grasp), 0.022, &DepthYawParams::default()).unwrap();
            assert!(axis.believable, "{axis:?}");
            let error = wrap_half_turn(axis.edge_yaw - bar_yaw).abs().to_degrees();
            assert!(error < 3.0, "bar at {bar_yaw} rad: axis off by {error:.1}° ({axis:?})");
        }
    }

    #[test]
    fn a_front_turned_against_the_approach_still_gives_the_bar_its_middle_and_axis() {
        // The cabinet turned by 0.3 rad about a vertical (the approach frame's x here): the front
        // is a tilted plane, and one end of the bar stands 3.5 cm higher than the other.
        let grasp = Vector3::new(0.0, 0.0, 0.051);
        for (bar_yaw, tilt) in [(0.0, 0.3), (0.52, -0.25), (1.2, 0.2)] {
            let camera = camera_looking_at(grasp, Vector3::new(0.03, -0.02, 0.28), 0.5);
            let depth = render(&camera, &intrinsics(), &bar_on_front(0.12, 0.022, bar_yaw), Vector3::zeros(), 0.0);
            let turn = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt);
            let turned = Look { camera_pose: nalgebra::Isometry3::from_parts(nalgebra::Translation3::identity(), turn) * camera, ..look(camera, depth) };
            let middle = turn * grasp;
            // The estimate a grasp width off along the bar.
            let near = Point3::from(middle + turn * Vector3::new(0.022 * bar_yaw.cos(), 0.022 * bar_yaw.sin(), 0.0));
            let f = part_footprint(&turned, &near, 0.022, &DepthYawParams::default()).unwrap();
            let off = (f.centre.coords.xy() - middle.xy()).norm();
            assert!(off < 0.005, "bar {bar_yaw}, tilt {tilt}: middle {off:.4} m off ({f:?})");
            assert!((f.centre.z - (middle.z + 0.011)).abs() < 0.004, "the bar's face in the middle: {f:?}");
            let axis = turn * Vector3::new(bar_yaw.cos(), bar_yaw.sin(), 0.0);
            let error = wrap_half_turn(f.axis_yaw - axis.y.atan2(axis.x)).abs().to_degrees();
            assert!(error < 3.0 && f.elongation > MIN_ELONGATION, "bar {bar_yaw}, tilt {tilt}: axis {error:.1}° off ({f:?})");
        }
    }

    #[test]
    fn a_detection_near_one_end_of_a_long_bar_still_finds_the_whole_bar() {
        // A 16 cm bar seen whole; the estimate 6 cm from its middle, so the bar's far end lies
        // 14 cm off, beyond the window's 8.8 cm half-width.
        let grasp = Vector3::new(0.0, 0.0, 0.051);
        for bar_yaw in [0.0, 0.7, -1.2] {
            let camera = camera_looking_at(grasp, Vector3::new(0.02, 0.01, 0.4), 0.3);
            let depth = render(&camera, &intrinsics(), &bar_on_front(0.16, 0.022, bar_yaw), Vector3::zeros(), 0.0);
            let near = Point3::new(0.06 * f64::cos(bar_yaw), 0.06 * f64::sin(bar_yaw), 0.051);
            let f = part_footprint(&look(camera, depth), &near, 0.022, &DepthYawParams::default()).unwrap();
            assert!(!f.clipped, "bar {bar_yaw}: the whole bar is in view ({f:?})");
            assert!(f.centre.coords.xy().norm() < 0.004 && (f.length() - 0.16).abs() < 0.008, "bar {bar_yaw}: {f:?}");
        }
    }

    #[test]
    fn a_half_seen_bar_on_a_turned_front_is_grasped_at_its_middle_height() {
        // The front rises 0.3 m per m along x; the bar (0.12 m) is cut off beyond x = 0.03.
        let slope = 0.3;
        let f = PartFootprint {
            centre: Point3::new(0.0, 0.0, 0.05),
            axis_yaw: 0.0,
            elongation: 4.0,
            cells: 200,
            clipped: true,
            ends: [(-0.03, false), (0.03, true)],
            surface: Vector3::new(slope, 0.0, 0.01),
        };
        let p = f.grasp_point(&Point3::origin(), Some(0.12));
        assert!((p.x - 0.03).abs() < 1e-12 && p.y.abs() < 1e-12, "{p:?}");
        assert!((p.z - (0.05 + slope * 0.03)).abs() < 1e-12, "the bar's face at its middle: {p:?}");
        // Whole in view, the middle is the footprint's.
        assert_eq!(PartFootprint { clipped: false, ..f }.grasp_point(&Point3::origin(), Some(0.12)), f.centre);
    }

    #[test]
    fn a_compact_knob_has_no_axis() {
        let blocks = [
            Block { centre: Vector3::new(0.0, 0.0, 0.01), half: Vector3::new(0.1, 0.1, 0.01), yaw: 0.0 },
            Block { centre: Vector3::new(0.0, 0.0, 0.04), half: Vector3::new(0.016, 0.013, 0.02), yaw: 0.3 },
        ];
        let grasp = Vector3::new(0.0, 0.0, 0.045);
        let camera = camera_looking_at(grasp, Vector3::new(0.02, 0.0, 0.3), 0.4);
        let depth = render(&camera, &intrinsics(), &blocks, Vector3::zeros(), 0.0);
        let axis = part_axis(&look(camera, depth), &Point3::from(grasp), 0.03, &DepthYawParams::default()).unwrap();
        assert!(!axis.believable && axis.ratio < MIN_ELONGATION, "{axis:?}");
    }
}
