//! The top-view height map of the depth around a detection, which both the yaw geometry
//! ([`super::depth_yaw`]) and the knob's top ([`super::knob`]) read: back-projected with the
//! camera pose from kinematics, the highest point per cell, connected parts.

use ec_control::Look;
use nalgebra::Point3;

use serde::{Deserialize, Serialize};

/// How the height map is built and judged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthYawParams {
    /// The window's side as a multiple of the grasp width: it must hold the part around the knob
    /// (the probe of DESIGN §6 broke below ~3×).
    pub window_factor: f64,
    /// Cells higher than the grasp position less this (m) are the knob (its own shape is not the
    /// mechanism's orientation).
    pub knob_cut: f64,
    /// Smallest cell (m); cells grow with the camera distance so each holds a pixel or more.
    pub min_cell: f64,
    /// A cell is an edge where the height map's slope exceeds this (m per m): a step of a few
    /// millimetres between neighbouring cells.
    pub min_slope: f64,
    /// The believability gate: edge cells along the dominant direction over those across it.
    pub min_ratio: f64,
    /// Fewer edge cells than this is no estimate.
    pub min_edge_cells: usize,
    /// The window [`knob_top`] searches, as a multiple of the grasp width.
    pub search_factor: f64,
}

impl Default for DepthYawParams {
    fn default() -> Self {
        Self { window_factor: 4.0, knob_cut: 0.02, min_cell: 0.002, min_slope: 1.0, min_ratio: 1.3, min_edge_cells: 20, search_factor: 6.0 }
    }
}

pub(super) struct HeightMap {
    pub(super) n: usize,
    pub(super) cell: f64,
    pub(super) origin: (f64, f64),
    /// Highest point seen in each cell (m); NaN where nothing was seen.
    pub(super) height: Vec<f64>,
    /// Cells whose column the camera could not see at all (outside the image): no edges there.
    pub(super) unseen: Vec<bool>,
}

impl HeightMap {
    pub(super) fn index(&self, i: usize, j: usize) -> usize {
        j * self.n + i
    }

    pub(super) fn cell_centre(&self, i: usize, j: usize) -> (f64, f64) {
        (self.origin.0 + (i as f64 + 0.5) * self.cell, self.origin.1 + (j as f64 + 0.5) * self.cell)
    }

    pub(super) fn neighbours(&self, i: usize, j: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        let n = self.n as isize;
        (-1isize..=1)
            .flat_map(move |dj| (-1isize..=1).map(move |di| (i as isize + di, j as isize + dj)))
            .filter_map(move |(a, b)| (a >= 0 && b >= 0 && a < n && b < n && (a as usize, b as usize) != (i, j)).then_some((a as usize, b as usize)))
    }

    /// Fills NaN cells from their seen neighbours with `pick` (max for sampling gaps, min for
    /// what a tall part hides), `passes` times.
    pub(super) fn fill(&mut self, passes: usize, pick: fn(f64, f64) -> f64) {
        for _ in 0..passes {
            let mut next = self.height.clone();
            let mut changed = false;
            for j in 0..self.n {
                for i in 0..self.n {
                    let k = self.index(i, j);
                    if !self.height[k].is_nan() {
                        continue;
                    }
                    let v = self.neighbours(i, j).map(|(a, b)| self.height[self.index(a, b)]).filter(|v| !v.is_nan()).reduce(pick);
                    if let Some(v) = v {
                        next[k] = v;
                        changed = true;
                    }
                }
            }
            self.height = next;
            if !changed {
                break;
            }
        }
    }
}

/// Back-projects the look's depth within the window around `centre` (base frame).
pub(super) fn height_map(look: &Look, centre: &Point3<f64>, half: f64, params: &DepthYawParams) -> Option<HeightMap> {
    let k = &look.intrinsics;
    let camera = &look.camera_pose;
    let distance = (centre - Point3::from(camera.translation.vector)).norm();
    let cell = params.min_cell.max(1.5 * distance / k.fx.min(k.fy));
    let n = ((2.0 * half / cell).ceil() as usize).clamp(8, 400);
    let origin = (centre.x - half, centre.y - half);
    let mut map = HeightMap { n, cell, origin, height: vec![f64::NAN; n * n], unseen: vec![false; n * n] };
    // Only the pixels the window can project to: its corners from the table to above the grasp.
    let (mut u0, mut v0, mut u1, mut v1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let to_camera = camera.inverse();
    for (dx, dy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        for z in [centre.z - 0.5, centre.z + 0.05] {
            let p = to_camera * Point3::new(centre.x + dx * half, centre.y + dy * half, z);
            match k.project(&p.coords) {
                Some((u, v)) => {
                    (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
                }
                None => (u0, v0, u1, v1) = (0.0, 0.0, k.width as f64, k.height as f64),
            }
        }
    }
    let columns = (u0.floor().max(0.0) as usize)..(u1.ceil().min(k.width as f64).max(0.0) as usize);
    let rows = (v0.floor().max(0.0) as usize)..(v1.ceil().min(k.height as f64).max(0.0) as usize);
    // Each pixel's ray is R (x, y, 1) with x per column and y per row, so the rotation is paid
    // per row and per column rather than per pixel (the maps are built for every labelled frame).
    let rotation = camera.rotation.to_rotation_matrix().into_inner();
    let per_cell = 1.0 / cell;
    let origin_in_map = (camera.translation.vector - nalgebra::Vector3::new(origin.0, origin.1, 0.0)) * per_cell;
    let along_x: Vec<nalgebra::Vector3<f64>> = columns.clone().map(|i| rotation.column(0) * ((i as f64 + 0.5 - k.cx) / k.fx)).collect();
    let mut seen = 0usize;
    for j in rows {
        let row_ray = rotation.column(1) * ((j as f64 + 0.5 - k.cy) / k.fy) + rotation.column(2);
        let row_depth = &look.depth[j * k.width..(j + 1) * k.width];
        for (x_ray, &d) in along_x.iter().zip(&row_depth[columns.clone()]) {
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            let ray = (row_ray + x_ray) * f64::from(d);
            let (a, b) = (origin_in_map.x + ray.x * per_cell, origin_in_map.y + ray.y * per_cell);
            if a < 0.0 || b < 0.0 || a >= n as f64 || b >= n as f64 {
                continue;
            }
            let z = camera.translation.vector.z + ray.z;
            let idx = map.index(a as usize, b as usize);
            if map.height[idx].is_nan() || z > map.height[idx] {
                map.height[idx] = z;
            }
            seen += 1;
        }
    }
    if seen < n {
        return None;
    }
    // A column outside the image at both the table and the grasp height was never in view.
    let low = centre.z - 0.3;
    let (into_camera, camera_origin) = (rotation.transpose(), to_camera.translation.vector);
    for j in 0..n {
        for i in 0..n {
            let (x, y) = map.cell_centre(i, j);
            let outside = |z: f64| {
                let p = into_camera * nalgebra::Vector3::new(x, y, z) + camera_origin;
                k.project(&p).is_none_or(|(u, v)| !k.contains(u, v))
            };
            let idx = map.index(i, j);
            map.unseen[idx] = outside(low) || outside(centre.z);
        }
    }
    Some(map)
}

/// The most common value, in bins of `bin`.
pub(super) fn mode(values: &[f64], bin: f64) -> f64 {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let mut counts = std::collections::BTreeMap::<i64, usize>::new();
    for v in values {
        *counts.entry(((v - lo) / bin) as i64).or_default() += 1;
    }
    let best = counts.iter().max_by_key(|(b, c)| (**c, -**b)).map(|(b, _)| *b).unwrap_or(0);
    lo + (best as f64 + 0.5) * bin
}

/// The 8-connected components of the `member` cells: each cell's component (usize::MAX for
/// none) and the cells of each component.
pub(super) fn components(map: &HeightMap, member: &[bool]) -> (Vec<usize>, Vec<Vec<usize>>) {
    let n = map.n;
    let mut label = vec![usize::MAX; n * n];
    let mut components = Vec::new();
    for start in 0..n * n {
        if !member[start] || label[start] != usize::MAX {
            continue;
        }
        let id = components.len();
        let mut stack = vec![start];
        label[start] = id;
        let mut cells = Vec::new();
        while let Some(k) = stack.pop() {
            cells.push(k);
            for (a, b) in map.neighbours(k % n, k / n) {
                let m = map.index(a, b);
                if member[m] && label[m] == usize::MAX {
                    label[m] = id;
                    stack.push(m);
                }
            }
        }
        components.push(cells);
    }
    (label, components)
}

/// Distance (cells) of cell `k` from the window's centre.
pub(super) fn from_centre(map: &HeightMap, k: usize) -> f64 {
    let n = map.n;
    let centre = 0.5 * n as f64;
    let (i, j) = ((k % n) as f64 + 0.5, (k / n) as f64 + 0.5);
    ((i - centre).powi(2) + (j - centre).powi(2)).sqrt()
}
