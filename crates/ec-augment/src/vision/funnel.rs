//! The camera funnel the vision dataset is captured along (DESIGN §5): from `top` down to
//! `bottom` above the grasp position along its approach axis, the TCP yawing over the gripper's
//! symmetric range (±π/2) and tilting a little, placed sideways so that the grasp position's
//! projection sweeps the whole image (a Lissajous figure, faster as the view narrows) — a cone
//! narrowing toward the grasp pose — with a share of views swinging it out of the image
//! (negatives).
//!
//! The pattern is set in the image and the TCP solved for it, so coverage holds for any camera
//! mount; every choice comes from a seeded RNG; speeds are bounded (the arm follows the path as
//! captured, one point per frame).
//!
//! The same funnel serves any approach. For a level one (a drawer's handle) two limits bind that
//! never do from above: the hand's lowest point stays above [`FunnelParams::floor`] (a view that
//! would take it lower is pulled toward the approach axis until it clears: the sweep shrinks to
//! the free space between the handle and the table), and the top is shortened so that the TCP
//! keeps [`FunnelParams::base_clearance`] from the robot's own base.

use std::f64::consts::{FRAC_PI_2, TAU};

use ec_control::Intrinsics;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::approach::{cleared_backoff, last_holding};
use super::error::{check, VisionError};
use super::hand::{clearance_from, lowest_point};
use super::part_axis::SurfacePlane;

/// Parameters of [`funnel`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FunnelParams {
    /// Frames captured (one funnel point each).
    pub images: usize,
    /// TCP height above the grasp position along the approach axis at the start and the end (m).
    pub top: f64,
    pub bottom: f64,
    /// Share of frames with the grasp position out of the image.
    pub negative_share: f64,
    /// Largest tilt of the TCP away from the approach axis (rad).
    pub max_tilt: f64,
    /// Simulated time between frames (s); the frame interval is a multiple of it.
    pub capture_period: f64,
    pub seed: u64,
    /// The label square's side (the demonstrated gripper width, m): intended positives keep the
    /// square inside the image.
    pub target_width: f64,
    /// Bounds on the TCP's speed between frames (m/s, rad/s).
    pub max_speed: f64,
    pub max_angular_speed: f64,
    /// The hand's lowest point stays above this base z (m): the table top (z = 0) and a margin.
    pub floor: f64,
    /// The top is lowered until the TCP on the approach axis keeps this horizontal distance (m)
    /// from the robot's base axis (a level approach backs toward the robot).
    pub base_clearance: f64,
    /// The centre of the TCP's turn about the approach, relative to the grasp's (rad): any half
    /// turn of it covers every label yaw, and [`roll_centre_within`] picks one the wrist can make.
    pub roll_centre: f64,
    /// The surface the grasped part stands on ([`super::grasped_surface`]: a drawer's front), if
    /// known: a view is backed off along the approach until the hand keeps `front_clearance` (m)
    /// in front of it. A demonstration that holds a bar turned about the fingers has an approach
    /// oblique to the front, and the hand turned about that approach reaches into it.
    pub front: Option<SurfacePlane>,
    pub front_clearance: f64,
    /// How far (m) the grasped part's visible top stands in front of the grasp position along the
    /// approach ([`super::grasp_below_surface`]), if known. With a `front`, the hand also keeps
    /// `front_clearance` from the plane parallel to the front through that top: a handle stands
    /// proud of its front, and a view tilted and turned near the funnel's bottom put an open
    /// finger on it (37 N).
    pub part_top: Option<f64>,
}

impl Default for FunnelParams {
    /// 2500 frames at 50 Hz: 50 s of descent from 45 cm (the whole part and its surroundings in
    /// view) to 5 cm (the last estimate before closing is taken above it); 10 % negatives teach
    /// the detector that no box is an answer; 0.2 rad of tilt covers how a servoing arm holds its
    /// camera; 0.25 m/s and 1.5 rad/s are well within what the impedance-controlled arm follows
    /// (its lag does not matter: labels use the camera pose from kinematics).
    fn default() -> Self {
        Self {
            images: 2500,
            top: 0.45,
            bottom: 0.05,
            negative_share: 0.1,
            max_tilt: 0.2,
            capture_period: 0.02,
            seed: 0,
            target_width: 0.03,
            max_speed: 0.25,
            max_angular_speed: 1.5,
            floor: super::grasp_types::DEFAULT_FLOOR,
            base_clearance: super::observation::BASE_CLEARANCE,
            roll_centre: 0.0,
            front: None,
            front_clearance: 0.02,
            part_top: None,
        }
    }
}

/// One captured frame: where the TCP is (base frame) at `time` (s from the first frame), and
/// whether the grasp position is out of the image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FunnelPoint {
    pub time: f64,
    pub tcp: Isometry3<f64>,
    pub negative: bool,
}

/// A triangle wave in [−1, 1] with rounded turns (period 2π): positions spread evenly, unlike a
/// sine's, and the speed stays bounded (≤ 0.73 per radian of phase).
fn wave(phase: f64) -> f64 {
    const SHARPNESS: f64 = 0.98;
    (SHARPNESS * phase.sin()).asin() / SHARPNESS.asin()
}

/// 0 → 0, 1 → 1, flat at both ends.
fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// At the peak of an excursion the grasp position lies this many image half-sizes out.
const EXCURSION: f64 = 1.5;

/// Width of an excursion's rise in the raised cosine that drives it.
const RISE: f64 = 0.5;

/// Per frame: the image pattern before the excursions are blended in, and the TCP's turn.
struct Pattern {
    /// The two image axes' sweeps in [−1, 1] and their insets (the room the label square needs).
    sweep: (f64, f64),
    inset: (f64, f64),
    /// The excursions' clock (s at the top's pace), the yaw about the approach axis and the tilt.
    clock: f64,
    yaw: f64,
    tilt: Vector3<f64>,
}

/// Swings out of the image: a raised cosine of `period` (on the pattern's clock) above
/// `threshold` (the higher, the shorter the swings) widens the sweeps beyond the image.
#[derive(Clone, Copy)]
struct Excursions {
    period: f64,
    phase: f64,
    threshold: f64,
}

/// Normalised image position (±1 at the edges). An excursion widens each sweep's amplitude from
/// its inset to [`EXCURSION`]: the position only moves outward as it grows, so the share of
/// negatives falls monotonically as the threshold rises.
fn image_position(p: &Pattern, excursions: Option<&Excursions>) -> (f64, f64) {
    let e = excursions.map_or(0.0, |x| {
        let bump = 0.5 * (1.0 - (TAU * p.clock / x.period + x.phase).cos());
        smoothstep(0.5 + (bump - x.threshold) / RISE)
    });
    let amplitude = |inset: f64| inset + e * (EXCURSION - inset);
    (p.sweep.0 * amplitude(p.inset.0), p.sweep.1 * amplitude(p.inset.1))
}

/// Everything drawn and derived once: the image pattern and the TCP's turn per frame.
struct Design<'a> {
    grasp: &'a Isometry3<f64>,
    camera_in_tcp: &'a Isometry3<f64>,
    k: &'a Intrinsics,
    params: &'a FunnelParams,
    /// Half-sizes of the image about the principal point (px).
    half: (f64, f64),
    patterns: Vec<Pattern>,
    /// The excursions' period (s at the top's pace) and phase.
    excursion: (f64, f64),
    tau_step: f64,
}

impl<'a> Design<'a> {
    fn new(grasp: &'a Isometry3<f64>, camera_in_tcp: &'a Isometry3<f64>, k: &'a Intrinsics, params: &'a FunnelParams, seed: u64) -> Self {
        let p = params;
        let half = (k.cx.min(k.width as f64 - k.cx), k.cy.min(k.height as f64 - k.cy));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // The camera's distance to the grasp plane, nominally: it sits this far behind the TCP.
        let behind = -camera_in_tcp.translation.z;
        let depth = |h: f64| (h + behind).max(0.02);
        // How far sideways the view reaches at the top (m).
        let reach = depth(p.top) * (half.0 / k.fx).max(half.1 / k.fy);
        // Design rates: each of the two sweeps, an excursion's swing and the yaw's turn of the
        // pattern about the TCP moves the TCP at up to 40 % of the speed bound at the top (they
        // seldom peak together; a wave moves at ≤ 0.73 per radian of phase); everything speeds up
        // as the cone narrows, keeping the TCP's speed, the turns capped at a quarter of the
        // angular bound. The frame interval below makes the bounds hold exactly.
        let budget = 0.4 * p.max_speed;
        let sweep_period = 0.73 * TAU * reach / budget * rng.random_range(0.9..1.1);
        // The golden ratio between the sweeps: the least rational, so the figure never closes on
        // itself and fills the image evenly.
        let periods = (sweep_period, sweep_period * 1.618_034);
        // An excursion widens the amplitude by up to EXCURSION − 0.5 at a rate ≤ 1.5 · π / (period
        // · RISE) (smoothstep's slope times the raised cosine's).
        let excursion_period = 1.5 * 0.5 * TAU * (EXCURSION - 0.5) * reach / (RISE * budget);
        let excursion = (excursion_period * rng.random_range(0.9..1.1), rng.random_range(0.0..TAU));
        // The yaw swings the pattern's offset (up to the image's corner) about the TCP.
        let turn_cap = 0.25 * p.max_angular_speed;
        let yaw_amplitude = 0.97 * FRAC_PI_2;
        let yaw_sweep = 0.73 * TAU * yaw_amplitude;
        let yaw_period = (yaw_sweep * std::f64::consts::SQRT_2 * reach / budget).max(yaw_sweep / turn_cap) * rng.random_range(0.8..1.2);
        let tilt_periods = (rng.random_range(0.4..0.8) * yaw_period, rng.random_range(0.4..0.8) * yaw_period);
        let yaw_pace_cap = turn_cap * yaw_period / yaw_sweep;
        let tilt_pace_cap = turn_cap * tilt_periods.0.min(tilt_periods.1) / (TAU * p.max_tilt.max(1e-9));
        let mut phase = [(); 5].map(|_| rng.random_range(0.0..TAU));

        let n = p.images;
        // At least one swing over the yaw range, however few the images.
        let tau_step = (n as f64 * p.capture_period).max(0.5 * yaw_period) / n as f64;
        let mut patterns = Vec::with_capacity(n);
        let mut clock = 0.0;
        for i in 0..n {
            let d = depth(Self::height(p, i));
            // Keep the square (half-diagonal, 10 % margin) inside the image.
            let margin = 0.78 * p.target_width / d;
            let inset = ((1.0 - margin * k.fx / half.0).max(0.1), (1.0 - margin * k.fy / half.1).max(0.1));
            let tilt = Vector3::new(phase[3].sin(), phase[4].sin(), 0.0) * (p.max_tilt / std::f64::consts::SQRT_2);
            patterns.push(Pattern { sweep: (wave(phase[0]), wave(phase[1])), inset, clock, yaw: p.roll_centre + yaw_amplitude * wave(phase[2]), tilt });
            let pace = depth(p.top) / d;
            let step = tau_step * pace;
            clock += step;
            phase[0] += TAU / periods.0 * step;
            phase[1] += TAU / periods.1 * step;
            phase[2] += TAU / yaw_period * tau_step * pace.min(yaw_pace_cap).max(1.0);
            phase[3] += TAU / tilt_periods.0 * tau_step * pace.min(tilt_pace_cap).max(1.0);
            phase[4] += TAU / tilt_periods.1 * tau_step * pace.min(tilt_pace_cap).max(1.0);
        }
        Self { grasp, camera_in_tcp, k, params, half, patterns, excursion, tau_step }
    }

    /// The fewest frames with the grasp position in view in any cell of a 4 × 4 grid over the
    /// image: how evenly the pattern covers it.
    fn coverage(&self, excursions: Option<&Excursions>) -> usize {
        let mut cells = [0usize; 16];
        for (a, b) in self.patterns.iter().map(|q| image_position(q, excursions)).filter(|&ab| !self.out_of_view(ab)) {
            let cell = |x: f64| ((0.5 * (x + 1.0) * 4.0) as usize).min(3);
            cells[4 * cell(b) + cell(a)] += 1;
        }
        cells.into_iter().min().unwrap_or(0)
    }

    fn height(p: &FunnelParams, i: usize) -> f64 {
        if p.images > 1 {
            p.top + (p.bottom - p.top) * i as f64 / (p.images - 1) as f64
        } else {
            p.top
        }
    }

    /// The front, and the plane parallel to it through the part's top where that is known.
    fn surfaces(&self, front: &SurfacePlane) -> Vec<SurfacePlane> {
        let z = self.grasp.rotation * Vector3::z();
        let top = self.params.part_top.map(|above| {
            let point = self.grasp.translation.vector - z * above;
            SurfacePlane { normal: front.normal, point: point.into() }
        });
        std::iter::once(*front).chain(top).collect()
    }

    fn out_of_view(&self, (a, b): (f64, f64)) -> bool {
        !self.k.contains(self.k.cx + a * self.half.0, self.k.cy + b * self.half.1)
    }

    /// Excursions of `period` that give `wanted` negatives (bisection on the threshold).
    fn excursions(&self, period: f64, wanted: usize) -> Result<Excursions, VisionError> {
        let with = |threshold: f64| Excursions { period, phase: self.excursion.1, threshold };
        let count = |threshold: f64| self.patterns.iter().filter(|q| self.out_of_view(image_position(q, Some(&with(threshold))))).count();
        // Below `lo` the excursion never ends, above `hi` it never starts.
        let (lo, hi) = (-0.5 * RISE - 1e-6, 1.0 + 0.5 * RISE + 1e-6);
        if count(lo) < wanted {
            let share = self.params.negative_share;
            return Err(VisionError::Invalid { name: "negative_share", value: share, why: "more negatives than excursions of this camera's view give" });
        }
        Ok(with(last_holding(lo, hi, 50, |threshold| count(threshold) >= wanted)))
    }

    /// The TCP of every frame (times not set yet).
    fn points(&self, excursions: Option<&Excursions>) -> Result<Vec<FunnelPoint>, VisionError> {
        let k = self.k;
        let z = self.grasp.rotation * Vector3::z();
        let mut points = Vec::with_capacity(self.patterns.len());
        for (i, pattern) in self.patterns.iter().enumerate() {
            let h = Self::height(self.params, i);
            let rotation =
                self.grasp.rotation * UnitQuaternion::from_scaled_axis(pattern.tilt) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pattern.yaw);
            let (a, b) = image_position(pattern, excursions);
            // The TCP's sideways offset that puts the grasp position on this pixel's ray.
            let offset = rotation * self.camera_in_tcp.translation.vector;
            let ray = rotation * self.camera_in_tcp.rotation * k.deproject(k.cx + a * self.half.0, k.cy + b * self.half.1, 1.0);
            let along = ray.dot(&z);
            let lambda = (h - offset.dot(&z)) / along;
            if along < 0.05 * ray.norm() || lambda <= 0.0 {
                return Err(VisionError::CameraGeometry);
            }
            let axis = self.grasp.translation.vector - z * h;
            let sideways = z * h - offset - ray * lambda;
            let tcp = off_the_floor(axis, sideways, rotation, self.params.floor);
            let tcp = match &self.params.front {
                Some(front) => off_the_front(tcp, z, &self.surfaces(front), self.params.front_clearance),
                None => tcp,
            };
            // Out of view as the label code sees it (to the last bit, at the image's edge).
            let centre = ((tcp * self.camera_in_tcp).inverse() * self.grasp).translation.vector;
            let negative = k.project(&centre).is_none_or(|(u, v)| !k.contains(u, v));
            points.push(FunnelPoint { time: 0.0, tcp, negative });
        }
        Ok(points)
    }
}

/// The funnel's turn about the approach reaches this far either side of its centre (rad), tilt
/// included: `0.97 · π/2` and a margin.
const ROLL_REACH: f64 = 0.97 * FRAC_PI_2 + 0.15;

/// The [`FunnelParams::roll_centre`] nearest 0 at which the funnel's turn about the approach stays
/// inside the range of the joint that turns the hand about it (the Panda's joint 7, whose axis is
/// the approach), given that joint's position `at_grasp` at the grasp and its limits. A turn of
/// the TCP about its z is a turn of that joint by as much. 0 where the grasp leaves room either
/// side (a lock's, seen from above); the middle of the range where the range is too short.
pub fn roll_centre_within(at_grasp: f64, lower: f64, upper: f64) -> f64 {
    let (lo, hi) = (lower + ROLL_REACH - at_grasp, upper - ROLL_REACH - at_grasp);
    if lo > hi {
        return 0.5 * (lower + upper) - at_grasp;
    }
    0f64.clamp(lo, hi)
}

/// The TCP `sideways` of `axis`, pulled toward the axis as far as the hand's lowest point needs
/// to clear `floor` (bisection on the share kept; the axis itself if nothing less will do).
fn off_the_floor(axis: Vector3<f64>, sideways: Vector3<f64>, rotation: UnitQuaternion<f64>, floor: f64) -> Isometry3<f64> {
    let at = |share: f64| Isometry3::from_parts(Translation3::from(axis + sideways * share), rotation);
    let clears = |share: f64| lowest_point(&at(share)) >= floor;
    if clears(1.0) {
        return at(1.0);
    }
    at(last_holding(0.0, 1.0, 30, clears))
}

/// The farthest a view is backed off from a surface (m).
const MAX_BACK_OFF: f64 = 0.3;

/// `tcp` backed off along the approach `z` (unit, base frame) by the least that keeps the hand
/// `clearance` in front of each of `surfaces` (bisection; [`MAX_BACK_OFF`] if nothing less will do).
fn off_the_front(tcp: Isometry3<f64>, z: Vector3<f64>, surfaces: &[SurfacePlane], clearance: f64) -> Isometry3<f64> {
    let at = |back: f64| Translation3::from(-z * back) * tcp;
    let clears = |back: f64| surfaces.iter().all(|s| clearance_from(&at(back), s) >= clearance);
    if clears(0.0) {
        return tcp;
    }
    let (mut lo, mut hi) = (0.0, MAX_BACK_OFF);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if clears(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    at(hi)
}

/// The shortest frame interval (s) at which `points` keep within the speed bounds.
fn fastest_interval(points: &[FunnelPoint], p: &FunnelParams) -> f64 {
    points.windows(2).fold(0.0, |needed: f64, w| {
        let (a, b) = (&w[0].tcp, &w[1].tcp);
        needed.max((b.translation.vector - a.translation.vector).norm() / p.max_speed).max(a.rotation.angle_to(&b.rotation) / p.max_angular_speed)
    })
}

/// The funnel's frames; see the module docs. `grasp` is the grasp pose (z along the approach),
/// `camera_in_tcp` the optical frame in the TCP frame.
pub fn funnel(grasp: &Isometry3<f64>, camera_in_tcp: &Isometry3<f64>, intrinsics: &Intrinsics, params: &FunnelParams) -> Result<Vec<FunnelPoint>, VisionError> {
    if params.images == 0 {
        return Err(VisionError::NoImages);
    }
    check(params.base_clearance >= 0.0, "base_clearance", params.base_clearance, "must not be negative")?;
    check(params.floor.is_finite(), "floor", params.floor, "must be a number")?;
    let cleared = FunnelParams { top: cleared_backoff(grasp, params.top, params.base_clearance), ..*params };
    if cleared.top < params.top {
        check(cleared.top > params.bottom, "base_clearance", params.base_clearance, "leaves no room for the funnel between the grasp and the robot's base")?;
    }
    let p = &cleared;
    check(p.bottom > 0.0, "bottom", p.bottom, "the funnel must end above the grasp position")?;
    check(p.top > p.bottom, "top", p.top, "must lie above bottom")?;
    check((0.0..=0.35).contains(&p.negative_share), "negative_share", p.negative_share, "must lie in [0, 0.35]")?;
    check((0.0..=0.5).contains(&p.max_tilt), "max_tilt", p.max_tilt, "must lie in [0, 0.5] rad")?;
    check(p.capture_period > 0.0, "capture_period", p.capture_period, "must be positive")?;
    check(p.target_width >= 0.0, "target_width", p.target_width, "must not be negative")?;
    check(p.max_speed > 0.0, "max_speed", p.max_speed, "must be positive")?;
    check(p.max_angular_speed > 0.0, "max_angular_speed", p.max_angular_speed, "must be positive")?;
    let k = intrinsics;
    let inside = k.cx > 0.0 && k.cx < k.width as f64 && k.cy > 0.0 && k.cy < k.height as f64;
    check(k.fx > 0.0 && k.fy > 0.0 && inside, "fx", k.fx, "intrinsics must describe an image around the principal point")?;
    let wanted = (p.negative_share * p.images as f64).round() as usize;
    let excursions = |design: &Design, period: f64| if wanted > 0 { design.excursions(period, wanted).map(Some) } else { Ok(None) };
    // A few candidate patterns from the seed; the one that covers the image most evenly.
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut design: Option<(Design, usize)> = None;
    for _ in 0..4 {
        let candidate = Design::new(grasp, camera_in_tcp, k, p, rng.random());
        let coverage = candidate.coverage(excursions(&candidate, candidate.excursion.0)?.as_ref());
        if design.as_ref().is_none_or(|(_, c)| coverage > *c) {
            design = Some((candidate, coverage));
        }
    }
    let (design, _) = design.expect("candidates");
    // Swinging out and back in too quickly would slow the whole capture down: lengthen the
    // excursions' period (fewer, slower swings) until the design pace holds, or keep the best.
    let (mut period, mut best): (f64, Option<(Vec<FunnelPoint>, f64)>) = (design.excursion.0, None);
    for _ in 0..6 {
        let excursions = excursions(&design, period)?;
        let points = design.points(excursions.as_ref())?;
        let needed = fastest_interval(&points, p).max(design.tau_step);
        let done = excursions.is_none() || needed <= design.tau_step * (1.0 + 1e-9);
        if best.as_ref().is_none_or(|(_, b)| needed < *b) {
            best = Some((points, needed));
        }
        if done {
            break;
        }
        period *= 1.5;
    }
    let (mut points, needed) = best.expect("at least one attempt");
    // A whole number of capture periods, no faster than the design and within both bounds.
    let interval = p.capture_period * (needed / p.capture_period - 1e-9).ceil().max(1.0);
    for (i, point) in points.iter_mut().enumerate() {
        point.time = i as f64 * interval;
    }
    Ok(points)
}

/// The TCP pose along `points` at `time` (s): linear in position, slerp in orientation; held at
/// the ends. None for no points.
pub fn interpolate(points: &[FunnelPoint], time: f64) -> Option<Isometry3<f64>> {
    let first = points.first()?;
    let last = points.last()?;
    if time <= first.time {
        return Some(first.tcp);
    }
    if time >= last.time {
        return Some(last.tcp);
    }
    let i = points.partition_point(|p| p.time <= time);
    let (a, b) = (&points[i - 1], &points[i]);
    let s = ((time - a.time) / (b.time - a.time)).clamp(0.0, 1.0);
    let position = a.tcp.translation.vector.lerp(&b.tcp.translation.vector, s);
    Some(Isometry3::from_parts(Translation3::from(position), a.tcp.rotation.slerp(&b.tcp.rotation, s)))
}
