//! Grasp yaw from depth geometry (DESIGN §6): the part the knob sits on — a lock's slot plate and
//! base, a housing of any mechanism of the type — shows the mechanism's orientation, whatever the
//! knob's own shape (a box long along the fingers, a capsule long across them, a ball with no
//! axis at all). The depth around a detection is back-projected with the camera pose from
//! kinematics into a top-view height map a few grasp widths across; the knob (everything above
//! the grasp height less [`DepthYawParams::knob_cut`]) is removed, parts not connected to the
//! mechanism (clutter) are flattened, and the 4-fold mean of the height gradient's angle over the
//! edge cells gives two candidate edge directions 90° apart. The one more edge cells run along is
//! the dominant edge direction; how the finger axis sits relative to it is *learned* from the
//! demonstration's labelled frames ([`YawPrior::learn`]), never assumed.

use ec_control::Look;
use nalgebra::{Point3, Vector3};
use serde::Serialize;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, FRAC_PI_8};

use ec_control::half_turn::wrap_half_turn;

use super::height_map::{components, from_centre, height_map, mode, DepthYawParams, HeightMap};

/// The dominant edge direction around a grasp, base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DepthYaw {
    /// The yaw (about the base z) of the direction most edge cells run along, in (−π/2, π/2].
    pub edge_yaw: f64,
    /// Edge cells along [`Self::edge_yaw`] over those across it.
    pub ratio: f64,
    pub edge_cells: usize,
    /// How consistently the edges are 4-fold aligned: the mean resultant length of 4θ (0…1).
    pub alignment: f64,
    /// [`Self::ratio`] and the edge count pass the gate.
    pub believable: bool,
}

/// The yaw of a base-frame finger axis as the labels give it: `atan2(a_y, a_x)` of the axis in
/// the camera frame, modulo π.
pub fn image_yaw(camera: &nalgebra::Isometry3<f64>, finger: &Vector3<f64>) -> f64 {
    let a = camera.rotation.inverse() * finger;
    wrap_half_turn(a.y.atan2(a.x))
}

/// The angle wrapped to (−π/4, π/4]: a rectangle's edges are 4-fold symmetric.
fn wrap_quarter_turn(angle: f64) -> f64 {
    let a = (angle + FRAC_PI_4).rem_euclid(FRAC_PI_2) - FRAC_PI_4;
    if a <= -FRAC_PI_4 {
        a + FRAC_PI_2
    } else {
        a
    }
}

/// The dominant edge direction of the part around `centre` (the estimated grasp position, base
/// frame) whose grasp is `grasp_width` wide; None where the window holds too little depth.
pub fn depth_yaw(look: &Look, centre: &Point3<f64>, grasp_width: f64, params: &DepthYawParams) -> Option<DepthYaw> {
    if !(grasp_width.is_finite() && grasp_width > 0.0 && centre.coords.iter().all(|v| v.is_finite())) {
        return None;
    }
    let half = 0.5 * params.window_factor * grasp_width;
    let mut map = height_map(look, centre, half, params)?;
    let n = map.n;
    let camera_xy = (look.camera_pose.translation.x, look.camera_pose.translation.y);
    // Sampling gaps (a surface seen between pixels) take the higher neighbour. What a tall part
    // hides stays unknown: filling it would draw edges along the shadow's outline.
    map.fill(1, f64::max);
    // The knob: removed (its own shape is not the mechanism's orientation).
    let cut = centre.z - params.knob_cut;
    let knob: Vec<bool> = map.height.iter().map(|h| *h > cut).collect();
    for (h, k) in map.height.iter_mut().zip(&knob) {
        if *k {
            *h = f64::NAN;
        }
    }
    let valid: Vec<f64> = map.height.iter().copied().filter(|h| !h.is_nan()).collect();
    if valid.is_empty() {
        return None;
    }
    let floor = mode(&valid, 0.002);
    flatten_unconnected(&mut map, floor, grasp_width);

    // Sobel on the height map: slope (m/m) and its angle, at seen cells whose 3×3 was in view
    // and holds no knob. A neighbour nobody saw is hidden: if it lies beyond the cell as seen
    // from the camera, the cell's part hides it, so the cell is that part's top edge and the
    // neighbour lies below it (lower than anything around, at least a centimetre); if it lies
    // toward the camera, some other part hides it and it tells nothing (the cell's own height).
    let eye = (camera_xy.0, camera_xy.1);
    let mut sum = (0.0, 0.0);
    let mut angles = Vec::new();
    let mut gradients = Vec::new();
    for j in 1..n - 1 {
        for i in 1..n - 1 {
            let centre_cell = map.index(i, j);
            let own = map.height[centre_cell];
            if own.is_nan() {
                continue;
            }
            let window = || map.neighbours(i, j).map(|(a, b)| map.index(a, b)).chain(std::iter::once(centre_cell));
            if window().any(|k| map.unseen[k] || knob[k]) {
                continue;
            }
            let low = window().map(|k| map.height[k]).filter(|h| !h.is_nan()).fold(floor, f64::min).min(own - 0.01);
            let (x, y) = map.cell_centre(i, j);
            let outward = (x - eye.0, y - eye.1);
            let h = |a: usize, b: usize| {
                let v = map.height[map.index(a, b)];
                if !v.is_nan() {
                    return v;
                }
                let step = (a as f64 - i as f64, b as f64 - j as f64);
                if step.0 * outward.0 + step.1 * outward.1 > 0.0 {
                    low
                } else {
                    own
                }
            };
            let gx = (h(i + 1, j - 1) + 2.0 * h(i + 1, j) + h(i + 1, j + 1)) - (h(i - 1, j - 1) + 2.0 * h(i - 1, j) + h(i - 1, j + 1));
            let gy = (h(i - 1, j + 1) + 2.0 * h(i, j + 1) + h(i + 1, j + 1)) - (h(i - 1, j - 1) + 2.0 * h(i, j - 1) + h(i + 1, j - 1));
            let slope = (gx * gx + gy * gy).sqrt() / (8.0 * map.cell);
            if slope < params.min_slope {
                continue;
            }
            let theta = gy.atan2(gx);
            sum.0 += (4.0 * theta).cos();
            sum.1 += (4.0 * theta).sin();
            angles.push(theta);
            gradients.push((gx, gy));
        }
    }
    if angles.is_empty() {
        return None;
    }
    let alignment = (sum.0 * sum.0 + sum.1 * sum.1).sqrt() / angles.len() as f64;
    // The mean of quantised angles leans toward the grid's axes (a sampled step is a staircase);
    // the sum of the gradient *vectors* along a straight edge is its exact normal, stair cells
    // included. So refine: every edge cell's gradient turned by the multiple of 90° that brings it
    // nearest φ, summed (twice).
    let mut phi = 0.25 * sum.1.atan2(sum.0);
    for _ in 0..2 {
        let mut v = (0.0, 0.0);
        for (theta, g) in angles.iter().zip(&gradients) {
            let quarter = -((theta - phi) / FRAC_PI_2).round() * FRAC_PI_2;
            let (c, s) = (quarter.cos(), quarter.sin());
            v = (v.0 + c * g.0 - s * g.1, v.1 + s * g.0 + c * g.1);
        }
        if v == (0.0, 0.0) {
            break;
        }
        phi = v.1.atan2(v.0);
    }
    // Gradients along φ belong to edges running along φ + 90°, and the reverse.
    let (mut along_phi, mut across_phi) = (0usize, 0usize);
    for theta in &angles {
        if wrap_quarter_turn(theta - phi).abs() > FRAC_PI_8 {
            continue;
        }
        if wrap_half_turn(theta - phi).abs() < FRAC_PI_4 {
            along_phi += 1;
        } else {
            across_phi += 1;
        }
    }
    let (edge_yaw, more, fewer) =
        if along_phi >= across_phi { (wrap_half_turn(phi + FRAC_PI_2), along_phi, across_phi) } else { (wrap_half_turn(phi), across_phi, along_phi) };
    let ratio = more as f64 / fewer.max(1) as f64;
    let edge_cells = angles.len();
    let believable = ratio >= params.min_ratio && more >= params.min_edge_cells;
    Some(DepthYaw { edge_yaw, ratio, edge_cells, alignment, believable })
}

/// Flattens (to `floor`) what rises above the floor but is not connected to the cells around the
/// window's centre: distractors beside the mechanism.
fn flatten_unconnected(map: &mut HeightMap, floor: f64, grasp_width: f64) {
    let raised: Vec<bool> = map.height.iter().map(|h| *h > floor + 0.003).collect();
    let (_, components) = components(map, &raised);
    // Kept: the components with a cell within a grasp width of the centre (the knob stands on the
    // mechanism; its removed cells took the height of what is around it).
    let reach = (grasp_width / map.cell).max(2.0);
    for cells in components {
        if !cells.iter().any(|&k| from_centre(map, k) <= reach) {
            for k in cells {
                map.height[k] = floor;
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ec_control::Intrinsics;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use std::f64::consts::PI;

    /// A box in a frame turned by `yaw` about z: centre, half sizes.
    #[derive(Clone, Copy)]
    pub(crate) struct Block {
        pub centre: Vector3<f64>,
        pub half: Vector3<f64>,
        /// Turned about its centre's vertical, relative to the part (rad).
        pub yaw: f64,
    }

    fn block(centre: Vector3<f64>, half: Vector3<f64>) -> Block {
        Block { centre, half, yaw: 0.0 }
    }

    /// A lock-like part, long along its x: base, a tall thin plate, and a knob in front of the
    /// plate whose own long axis is `knob_long` (x or y) — its shape must not decide the yaw.
    pub(crate) fn lock_like(knob_along_x: bool) -> Vec<Block> {
        let knob = if knob_along_x { Vector3::new(0.015, 0.011, 0.0125) } else { Vector3::new(0.011, 0.015, 0.0125) };
        vec![
            block(Vector3::new(0.03, 0.0, 0.006), Vector3::new(0.055, 0.03, 0.006)),
            block(Vector3::new(0.03, 0.0, 0.057), Vector3::new(0.045, 0.005, 0.045)),
            block(Vector3::new(0.0, -0.015, 0.142), knob),
        ]
    }

    /// Depth along the optical axis of the table (z = 0) and `blocks` (placed at `at`, turned by
    /// `yaw`) at every pixel centre, by ray casting.
    pub(crate) fn render(camera: &Isometry3<f64>, k: &Intrinsics, blocks: &[Block], at: Vector3<f64>, yaw: f64) -> Vec<f32> {
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let mut depth = vec![0.0f32; k.width * k.height];
        for j in 0..k.height {
            for i in 0..k.width {
                let dir_cam = k.deproject(i as f64 + 0.5, j as f64 + 0.5, 1.0);
                let dir = camera.rotation * dir_cam;
                let origin = camera.translation.vector;
                let mut best = if dir.z < -1e-9 { -origin.z / dir.z } else { f64::INFINITY };
                // In the part's frame.
                let (o, d) = (turn.inverse() * (origin - at), turn.inverse() * dir);
                for b in blocks {
                    let own = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.yaw).inverse();
                    let (o, d) = (own * (o - b.centre), own * d);
                    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                    for a in 0..3 {
                        let (lo, hi) = (-b.half[a], b.half[a]);
                        if d[a].abs() < 1e-12 {
                            if o[a] < lo || o[a] > hi {
                                t0 = f64::INFINITY;
                            }
                            continue;
                        }
                        let (ta, tb) = ((lo - o[a]) / d[a], (hi - o[a]) / d[a]);
                        t0 = t0.max(ta.min(tb));
                        t1 = t1.min(ta.max(tb));
                    }
                    if t0 <= t1 && t0 < best {
                        best = t0;
                    }
                }
                if best.is_finite() {
                    depth[j * k.width + i] = (best * dir_cam.z) as f32;
                }
            }
        }
        depth
    }

    pub(crate) fn intrinsics() -> Intrinsics {
        Intrinsics { fx: 308.0, fy: 308.0, cx: 160.0, cy: 120.0, width: 320, height: 240 }
    }

    /// A camera `height` above `target`, shifted sideways by `offset`, looking at it.
    pub(crate) fn camera_looking_at(target: Vector3<f64>, offset: Vector3<f64>, roll: f64) -> Isometry3<f64> {
        let eye = target + offset;
        let forward = (target - eye).normalize();
        let right0 = forward.cross(&Vector3::z()).try_normalize(1e-9).unwrap_or(Vector3::x());
        let right = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(forward), roll) * right0;
        let down = forward.cross(&right);
        let r = nalgebra::Rotation3::from_basis_unchecked(&[right, down, forward]);
        Isometry3::from_parts(Translation3::from(eye), UnitQuaternion::from_rotation_matrix(&r))
    }

    pub(crate) fn look(camera: Isometry3<f64>, depth: Vec<f32>) -> Look {
        Look { time: 0.0, camera_pose: camera, intrinsics: intrinsics(), depth, detections: Vec::new() }
    }

    fn half_turn_error(a: f64, b: f64) -> f64 {
        wrap_half_turn(a - b).abs()
    }

    #[test]
    fn edge_direction_follows_the_plate_whatever_the_knob_and_view() {
        let at = Vector3::new(0.55, -0.05, 0.0);
        for (yaw, knob_x, offset, roll) in [
            (0.3, true, Vector3::new(0.0, 0.0, 0.45), 0.0),
            (-1.1, false, Vector3::new(0.08, -0.05, 0.3), 0.7),
            (1.4, true, Vector3::new(-0.05, 0.04, 0.16), -1.2),
            (2.6, false, Vector3::new(0.02, 0.06, 0.12), 2.0),
            (-0.6, false, Vector3::new(-0.1, 0.0, 0.5), 0.3),
        ] {
            let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            let knob = at + turn * Vector3::new(0.0, -0.015, 0.142);
            let camera = camera_looking_at(knob, offset, roll);
            let depth = render(&camera, &intrinsics(), &lock_like(knob_x), at, yaw);
            let estimate = depth_yaw(&look(camera, depth), &Point3::from(knob), 0.03, &DepthYawParams::default()).unwrap();
            assert!(estimate.believable, "yaw {yaw}: {estimate:?}");
            let error = half_turn_error(estimate.edge_yaw, yaw).to_degrees();
            assert!(error < 5.0, "yaw {yaw} knob along x {knob_x}: edge yaw off by {error:.1}° ({estimate:?})");
        }
    }

    #[test]
    fn distractors_beside_the_part_do_not_turn_the_estimate() {
        let at = Vector3::new(0.5, 0.0, 0.0);
        let yaw = 0.5;
        let mut blocks = lock_like(true);
        // Tall boxes beside the part, turned 45° to it, not touching it.
        blocks.push(Block { centre: Vector3::new(0.0, -0.07, 0.04), half: Vector3::new(0.03, 0.01, 0.04), yaw: FRAC_PI_4 });
        blocks.push(Block { centre: Vector3::new(-0.05, 0.04, 0.03), half: Vector3::new(0.025, 0.008, 0.03), yaw: -FRAC_PI_4 });
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let knob = at + turn * Vector3::new(0.0, -0.015, 0.142);
        let camera = camera_looking_at(knob, Vector3::new(0.03, 0.02, 0.35), 0.4);
        let depth = render(&camera, &intrinsics(), &blocks, at, yaw);
        let estimate = depth_yaw(&look(camera, depth), &Point3::from(knob), 0.03, &DepthYawParams::default()).unwrap();
        assert!(half_turn_error(estimate.edge_yaw, yaw).to_degrees() < 3.0, "{estimate:?}");
    }

    #[test]
    fn a_square_part_is_not_believable() {
        let at = Vector3::new(0.5, 0.0, 0.0);
        let blocks = [block(Vector3::new(0.0, 0.0, 0.05), Vector3::new(0.04, 0.04, 0.05))];
        let camera = camera_looking_at(at + Vector3::new(0.0, 0.0, 0.13), Vector3::new(0.0, 0.0, 0.3), 0.2);
        let depth = render(&camera, &intrinsics(), &blocks, at, 0.4);
        let estimate = depth_yaw(&look(camera, depth), &Point3::from(at + Vector3::new(0.0, 0.0, 0.13)), 0.03, &DepthYawParams::default()).unwrap();
        assert!(!estimate.believable, "a square gives no dominant direction: {estimate:?}");
    }

    #[test]
    fn nothing_in_view_is_no_estimate() {
        let camera = camera_looking_at(Vector3::new(0.5, 0.0, 0.1), Vector3::new(0.0, 0.0, 0.3), 0.0);
        let l = look(camera, vec![0.0; 320 * 240]);
        assert!(depth_yaw(&l, &Point3::new(0.5, 0.0, 0.1), 0.03, &DepthYawParams::default()).is_none());
        assert!(depth_yaw(&l, &Point3::new(0.5, 0.0, 0.1), 0.0, &DepthYawParams::default()).is_none());
    }

    #[test]
    fn a_quarter_turn_wraps_to_its_nearest_axis() {
        assert!((wrap_quarter_turn(PI / 3.0) - (PI / 3.0 - PI / 2.0)).abs() < 1e-12);
    }
}
