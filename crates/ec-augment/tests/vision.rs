//! The vision funnel and the visual grasp on pure-Rust doubles: the free hand of
//! `ec_control::testing` over a table, and a scripted eye that renders the depth of a flat-topped
//! part and "detects" it by projecting the grasp square with the label code.

use std::f64::consts::{FRAC_PI_2, PI};

use ec_augment::vision::{
    clearance_from, execute_grasp, funnel, interpolate, label, lowest_point, roll_centre_within, wrap_half_turn, FunnelParams, GraspError, GraspEstimate,
    GraspObserver, GraspOutcome, GraspParams, GraspPhase, SearchParams, SurfacePlane, VisionError,
};
use ec_control::testing::{FreeHand, Never};
use ec_control::{
    ArmReach, Detection, EeCommand, EeState, Event, Eye, IkSolution, Interrupt, Intrinsics, JointVector, Look, Plant, RunError, RunLimits, RunOutcome,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn intrinsics() -> Intrinsics {
    Intrinsics { fx: 308.0, fy: 308.0, cx: 160.0, cy: 120.0, width: 320, height: 240 }
}

/// The Panda's camera (assets/robots/panda/panda.urdf): optical frame in the TCP frame.
fn camera_in_tcp() -> Isometry3<f64> {
    let tcp = Isometry3::translation(0.0, 0.0, 0.1034);
    let link = Isometry3::from_parts(Translation3::new(0.066, 0.0, 0.04), UnitQuaternion::from_euler_angles(0.0, -0.2164, 0.0));
    tcp.inverse() * link * UnitQuaternion::from_euler_angles(0.0, 0.0, -FRAC_PI_2)
}

/// A grasp from above at `(x, y, z)` with the fingers turned by `yaw` about the vertical.
fn grasp_at(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
    )
}

const WIDTH: f64 = 0.03; // the label square (the part between the fingers)
const BELOW: f64 = 0.015; // the grasp position below the part's top
const TABLE_BELOW: f64 = 0.01; // the table below the grasp position

/// The free hand of `ec_control::testing` over a table (its floor), with a part on the table and a
/// scripted eye.
struct Rig {
    hand: FreeHand,
    /// The grasp pose of the part at a time; None: nothing on the table.
    part: Box<dyn Fn(f64) -> Option<Isometry3<f64>>>,
    pending: Option<bool>,
    look: Option<Look>,
    /// The fingers closed on the part: it goes where the hand goes.
    held: bool,
    /// Where the detector fires instead of on the part, when it does (a part of the scene it
    /// takes for the target).
    decoy: Box<dyn Fn(f64) -> Option<Isometry3<f64>>>,
}

impl Rig {
    fn new(start: Isometry3<f64>, table: f64, part: impl Fn(f64) -> Option<Isometry3<f64>> + 'static) -> Self {
        Self { hand: FreeHand::at(start).with_floor(table), part: Box::new(part), pending: None, look: None, held: false, decoy: Box::new(|_| None) }
    }

    /// The hand high above a part that stays at `part`, on a table [`TABLE_BELOW`] its grasp.
    fn over(part: Isometry3<f64>) -> Self {
        Self::new(grasp_at(0.45, 0.0, 0.40, 0.0), part.translation.z - TABLE_BELOW, move |_| Some(part))
    }

    fn render(&self, detect: bool) -> Look {
        let k = intrinsics();
        let camera = self.hand.state().pose * camera_in_tcp();
        let part = (self.part)(self.hand.state().time);
        let mut depth = vec![0.0f32; k.width * k.height];
        for j in 0..k.height {
            for i in 0..k.width {
                let ray = camera.rotation * k.deproject(i as f64 + 0.5, j as f64 + 0.5, 1.0);
                let hit = |z: f64| Some((z - camera.translation.z) / ray.z).filter(|t| *t > 0.0);
                let on_top = part.and_then(|g| {
                    let t = hit(g.translation.z + BELOW)?;
                    let local = g.inverse() * (camera * Point3::from(k.deproject(i as f64 + 0.5, j as f64 + 0.5, t)));
                    (local.x.abs() <= 0.02 && local.y.abs() <= 0.02).then_some(t)
                });
                if let Some(t) = on_top.or_else(|| self.hand.floor.and_then(hit)) {
                    depth[j * k.width + i] = t as f32;
                }
            }
        }
        let detections = match part.filter(|_| detect).map(|g| (self.decoy)(self.hand.state().time).unwrap_or(g)) {
            Some(g) => {
                let l = label(&camera, &k, &g, WIDTH, Some(&depth));
                l.bbox
                    .filter(|_| l.visible)
                    .map(|bbox| Detection { bbox, score: 0.9, cos2: (2.0 * l.yaw).cos(), sin2: (2.0 * l.yaw).sin() })
                    .into_iter()
                    .collect()
            }
            None => Vec::new(),
        };
        Look { time: self.hand.state().time, camera_pose: camera, intrinsics: k, depth, detections }
    }
}

impl Plant for Rig {
    type State = EeState;
    type Command = EeCommand;
    type Error = Never;

    fn state(&self) -> &EeState {
        self.hand.state()
    }

    fn step(&mut self, c: &EeCommand) -> Result<&EeState, Never> {
        let s = *self.hand.step(c)?;
        // The fingers stop on the part when it is between them.
        let between = (self.part)(s.time).is_some_and(|p| (p.translation.vector - s.pose.translation.vector).norm() < 0.01);
        self.held = (self.held || between) && c.gripper_width < WIDTH;
        if self.held {
            self.hand.set_gripper_width(WIDTH);
        }
        if let Some(detect) = self.pending.take() {
            self.look = Some(self.render(detect));
        }
        Ok(self.hand.state())
    }

    fn dt(&self) -> f64 {
        self.hand.dt()
    }
}

/// A point-mass hand reaches every pose, with no joints to choose.
impl ArmReach for Rig {
    fn joints_for(&self, _pose: &Isometry3<f64>) -> Option<IkSolution> {
        Some(IkSolution { q: JointVector::zeros(), position_error: 0.0, orientation_error: 0.0, limit_margin: f64::INFINITY })
    }

    fn margin_through(&self, start: &IkSolution, _from: &Isometry3<f64>, _poses: &[Isometry3<f64>]) -> f64 {
        start.limit_margin
    }

    fn aim_posture(&mut self, _q: JointVector) {}

    fn joints_on_branches(&self, _pose: &Isometry3<f64>) -> Vec<IkSolution> {
        Vec::new()
    }

    fn joints_toward(&self, start: &JointVector, _from: &Isometry3<f64>, _to: &Isometry3<f64>) -> Option<(JointVector, f64)> {
        Some((*start, f64::INFINITY))
    }

    fn joints(&self) -> JointVector {
        JointVector::zeros()
    }

    fn pose_at(&self, _q: &JointVector) -> Isometry3<f64> {
        self.state().pose
    }

    fn move_joints(
        &mut self,
        _q: JointVector,
        _gripper_width: f64,
        _limits: RunLimits,
        _each: &mut dyn FnMut(&Self) -> Result<(), Interrupt>,
    ) -> Result<RunOutcome, RunError<Never>> {
        Ok(RunOutcome { event: Event::Reached, ticks: 0 })
    }
}

impl Eye for Rig {
    fn request_look(&mut self, detect: bool) {
        self.pending = Some(detect);
    }

    fn take_look(&mut self) -> Option<Look> {
        self.look.take()
    }
}

#[derive(Default)]
struct Record {
    phases: Vec<GraspPhase>,
    looks: usize,
    estimates: Vec<GraspEstimate>,
    interrupt_in: Option<GraspPhase>,
}

impl GraspObserver<Rig> for Record {
    fn step(&mut self, _: &Rig, _: &EeCommand, phase: GraspPhase) -> Result<(), Interrupt> {
        match self.interrupt_in {
            Some(p) if p == phase => Err(Interrupt("asked to stop".into())),
            _ => Ok(()),
        }
    }
    fn phase(&mut self, _: &Rig, phase: GraspPhase) -> Result<(), Interrupt> {
        self.phases.push(phase);
        Ok(())
    }
    fn look(&mut self, _: &Rig, _: &Look, estimate: Option<&GraspEstimate>) -> Result<(), Interrupt> {
        self.looks += 1;
        self.estimates.extend(estimate.copied());
        Ok(())
    }
}

fn params() -> GraspParams {
    GraspParams { below_surface: BELOW, ..GraspParams::default() }
}

/// The visual grasp from where `rig` stands, watched by `observer`: it must reach the part.
fn grasp(rig: &mut Rig, observer: &mut impl GraspObserver<Rig>) -> GraspOutcome {
    let outcome = execute_grasp(rig, &params(), observer).unwrap();
    assert!(outcome.reached, "{outcome:?}");
    outcome
}

/// Position (m) and finger-axis (rad, modulo π) error of `pose` to `truth`.
fn grasp_error(pose: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let angle = (pose.rotation * Vector3::y()).angle(&(truth.rotation * Vector3::y()));
    ((pose.translation.vector - truth.translation.vector).norm(), wrap_half_turn(angle).abs())
}

#[test]
fn grasps_a_static_target() {
    let part = grasp_at(0.5, 0.05, 0.10, 0.4);
    let mut record = Record::default();
    let outcome = grasp(&mut Rig::over(part), &mut record);
    assert!(!outcome.searched && outcome.reason.is_none());
    use GraspPhase::*;
    assert_eq!(record.phases, vec![Observe, Approach, Descend, Close, Lift]);
    assert_eq!(outcome.estimates, record.estimates.len());
    assert!(outcome.estimates > 10 && record.looks == outcome.looks);
    let (dp, da) = grasp_error(&outcome.final_estimate.unwrap(), &part);
    assert!(dp < 0.002 && da < 2f64.to_radians(), "estimate off by {dp} m, {da} rad");
    // Closed on the part and lifted it.
    assert!((outcome.gripper_width - WIDTH).abs() < 1e-9);
    let lifted = Translation3::new(0.0, 0.0, params().lift_height) * part;
    let (dp, da) = grasp_error(&outcome.final_pose, &lifted);
    assert!(dp < 0.005 && da < 0.05, "ended {dp} m, {da} rad from the lifted grasp");
}

#[test]
fn follows_a_target_that_moves_during_the_approach() {
    // 3 cm/s along y for 4 s, then still.
    let moving = |t: f64| Some(grasp_at(0.5, 0.0 + 0.03 * t.min(4.0), 0.10, -0.3));
    let mut rig = Rig::new(grasp_at(0.45, 0.0, 0.40, 0.0), 0.10 - TABLE_BELOW, moving);
    let outcome = grasp(&mut rig, &mut ());
    let end = moving(100.0).unwrap();
    let (dp, da) = grasp_error(&outcome.final_estimate.unwrap(), &end);
    assert!(dp < 0.002 && da < 2f64.to_radians(), "estimate off by {dp} m, {da} rad");
    assert!((outcome.gripper_width - WIDTH).abs() < 1e-9, "did not close on the part: {}", outcome.gripper_width);
}

#[test]
fn a_detection_far_from_a_steady_estimate_is_dropped() {
    // From 2 s on the detector fires 7 cm beside the part (on the table there) for the rest of
    // the approach: the estimate, steady by then, keeps to the part.
    let part = grasp_at(0.5, 0.05, 0.10, 0.4);
    let mut rig = Rig::over(part);
    rig.decoy = Box::new(|t| (t > 2.0).then(|| grasp_at(0.5, 0.12, 0.10, 0.4)));
    let outcome = grasp(&mut rig, &mut ());
    assert!(outcome.position_jumps_rejected > 3, "{outcome:?}");
    let (dp, _) = grasp_error(&outcome.final_estimate.unwrap(), &part);
    assert!(dp < 0.002, "estimate off by {dp} m");
    // Without the gate the decoy becomes the target.
    let mut rig = Rig::over(part);
    rig.decoy = Box::new(|t| (t > 2.0).then(|| grasp_at(0.5, 0.12, 0.10, 0.4)));
    let open = GraspParams { position_gate: 10.0, ..params() };
    let outcome = execute_grasp(&mut rig, &open, &mut ()).unwrap();
    let (dp, _) = grasp_error(&outcome.final_estimate.unwrap(), &part);
    assert!(dp > 0.05, "the decoy was not taken without the gate: {dp} m");
}

#[test]
fn searches_and_finds_a_target_outside_the_first_view() {
    let part = grasp_at(0.6, 0.28, 0.10, 1.2);
    let mut rig = Rig::new(grasp_at(0.4, -0.2, 0.30, 0.0), 0.10 - TABLE_BELOW, move |_| Some(part));
    assert!(rig.render(true).detections.is_empty(), "the part must start out of view");
    let mut record = Record::default();
    let outcome = grasp(&mut rig, &mut record);
    assert!(outcome.searched, "{outcome:?}");
    assert_eq!(record.phases[..2], [GraspPhase::Observe, GraspPhase::Search]);
    let (dp, da) = grasp_error(&outcome.final_estimate.unwrap(), &part);
    assert!(dp < 0.002 && da < 2f64.to_radians(), "estimate off by {dp} m, {da} rad");
}

#[test]
fn reports_nothing_detected_when_there_is_nothing() {
    let mut rig = Rig::new(grasp_at(0.45, 0.0, 0.40, 0.0), 0.09, |_| None);
    let p = GraspParams { search: SearchParams { timeout: 12.0, ..SearchParams::default() }, ..params() };
    let outcome = execute_grasp(&mut rig, &p, &mut ()).unwrap();
    assert!(!outcome.reached && outcome.searched);
    assert_eq!(outcome.reason, Some(ec_augment::judge::GraspFailure::NothingDetected));
    assert_eq!(outcome.phase_failed, Some(GraspPhase::Search));
    assert_eq!(outcome.estimates, 0);
    assert!(outcome.looks >= 3 && outcome.final_estimate.is_none());
    assert!(outcome.duration >= 12.0 && outcome.duration < 20.0, "took {}", outcome.duration);
}

#[test]
fn a_collision_on_the_way_down_stops_the_grasp() {
    let part = grasp_at(0.5, 0.05, 0.10, 0.4);
    let mut rig = Rig::over(part);
    // Believing the grasp 4 cm below the top puts the target under the table.
    let outcome = execute_grasp(&mut rig, &GraspParams { below_surface: 0.04, ..params() }, &mut ()).unwrap();
    assert!(!outcome.reached);
    assert_eq!(outcome.reason, Some(ec_augment::judge::GraspFailure::Collision));
    assert_eq!(outcome.phase_failed, Some(GraspPhase::Descend));
    assert!(rig.state().pose.translation.z > 0.10 - TABLE_BELOW - 0.003, "pushed into the table");
    assert!(rig.state().gripper_width > 0.07, "must not close after a collision");
}

#[test]
fn an_interrupt_stops_the_grasp_as_an_error() {
    let part = grasp_at(0.5, 0.05, 0.10, 0.4);
    let mut rig = Rig::over(part);
    let mut record = Record { interrupt_in: Some(GraspPhase::Approach), ..Record::default() };
    let result = execute_grasp(&mut rig, &params(), &mut record);
    assert!(matches!(result, Err(GraspError::Run(RunError::Interrupted(_)))), "{result:?}");
    let bad = GraspParams { refresh_period: 0.0, ..params() };
    assert!(matches!(execute_grasp(&mut rig, &bad, &mut ()), Err(GraspError::Params(VisionError::Invalid { name: "refresh_period", .. }))));
}

// ---- the funnel ----

fn demo_grasp() -> Isometry3<f64> {
    grasp_at(0.5, 0.1, 0.12, 0.5)
}

#[test]
fn refuses_zero_images() {
    let err = funnel(&demo_grasp(), &camera_in_tcp(), &intrinsics(), &FunnelParams { images: 0, ..FunnelParams::default() }).unwrap_err();
    assert_eq!(err, VisionError::NoImages);
    assert!(err.to_string().contains("at least one image"), "{err}");
}

#[test]
fn the_funnel_is_followable_and_stays_above_the_grasp() {
    let params = FunnelParams::default();
    let points = funnel(&demo_grasp(), &camera_in_tcp(), &intrinsics(), &params).unwrap();
    assert_eq!(points.len(), params.images);
    let g = demo_grasp();
    let approach = g.rotation * Vector3::z();
    let (mut v_max, mut w_max) = (0.0f64, 0.0f64);
    for w in points.windows(2) {
        let dt = w[1].time - w[0].time;
        assert!(dt >= params.capture_period - 1e-9 && ((dt / params.capture_period).round() * params.capture_period - dt).abs() < 1e-9);
        v_max = v_max.max((w[1].tcp.translation.vector - w[0].tcp.translation.vector).norm() / dt);
        w_max = w_max.max(w[0].tcp.rotation.angle_to(&w[1].tcp.rotation) / dt);
    }
    assert!(v_max <= params.max_speed + 1e-9 && w_max <= params.max_angular_speed + 1e-9, "{v_max} m/s, {w_max} rad/s");
    // At the Panda's camera the design pace needs no slowing down: one frame per capture period.
    assert!((points[1].time - params.capture_period).abs() < 1e-12, "frame interval {}", points[1].time);
    for (i, p) in points.iter().enumerate() {
        let height = (g.translation.vector - p.tcp.translation.vector).dot(&approach);
        assert!(height >= params.bottom - 1e-9, "frame {i} at {height} m");
        let tilt = (p.tcp.rotation * Vector3::z()).angle(&approach);
        assert!(tilt <= params.max_tilt + 1e-9, "frame {i} tilted {tilt}");
        let yaw = (g.rotation.inverse() * p.tcp.rotation).euler_angles().2;
        assert!(yaw.abs() <= FRAC_PI_2 + params.max_tilt, "frame {i} yawed {yaw}");
    }
    let first = (g.translation.vector - points[0].tcp.translation.vector).dot(&approach);
    let last = (g.translation.vector - points.last().unwrap().tcp.translation.vector).dot(&approach);
    assert!((first - params.top).abs() < 1e-9 && (last - params.bottom).abs() < 1e-9);
    // Interpolation between frames for the arm to follow.
    let mid = interpolate(&points, 0.5 * (points[10].time + points[11].time)).unwrap();
    assert!((mid.translation.vector - points[10].tcp.translation.vector.lerp(&points[11].tcp.translation.vector, 0.5)).norm() < 1e-12);
}

#[test]
fn the_funnel_covers_the_image_and_the_yaw_range_with_the_asked_negatives() {
    let k = intrinsics();
    for seed in 0..5 {
        let params = FunnelParams { seed, ..FunnelParams::default() };
        let points = funnel(&demo_grasp(), &camera_in_tcp(), &k, &params).unwrap();
        assert!((points[1].time - params.capture_period).abs() < 1e-12, "seed {seed}: frame interval {}", points[1].time);
        let mut cells = [[0usize; 4]; 4];
        let mut yaws = [0usize; 6];
        let (mut negatives, mut positives) = (0usize, 0usize);
        for p in &points {
            let l = label(&(p.tcp * camera_in_tcp()), &k, &demo_grasp(), params.target_width, None);
            let centre_in = l.center.is_some_and(|[u, v]| k.contains(u, v));
            assert_eq!(p.negative, !centre_in, "the flag says whether the grasp position is out of the image");
            negatives += usize::from(p.negative);
            if l.visible {
                positives += 1;
                let [u, v] = l.center.unwrap();
                cells[(v / 60.0) as usize][(u / 80.0) as usize] += 1;
                yaws[(((l.yaw + FRAC_PI_2) / PI * 6.0) as usize).min(5)] += 1;
            }
        }
        let share = negatives as f64 / points.len() as f64;
        assert!((share - params.negative_share).abs() < 0.005, "seed {seed}: negative share {share}");
        assert!(positives as f64 > 0.75 * points.len() as f64, "seed {seed}: {positives} positives");
        // Every part of the image, corners included (fewer there: the square needs room).
        assert!(cells.iter().flatten().all(|&c| c as f64 > 0.01 * positives as f64), "seed {seed}: image cells {cells:?}");
        assert!(yaws.iter().all(|&c| c as f64 > 0.08 * positives as f64), "seed {seed}: yaw bins {yaws:?}");
    }
}

#[test]
fn the_same_seed_gives_the_same_funnel() {
    let small = FunnelParams { images: 300, ..FunnelParams::default() };
    let a = funnel(&demo_grasp(), &camera_in_tcp(), &intrinsics(), &small).unwrap();
    let b = funnel(&demo_grasp(), &camera_in_tcp(), &intrinsics(), &small).unwrap();
    assert_eq!(a, b);
    let c = funnel(&demo_grasp(), &camera_in_tcp(), &intrinsics(), &FunnelParams { seed: 7, ..small }).unwrap();
    assert_ne!(a, c);
    // Few images over a long design path: the frames spread out in time, speeds still bounded.
    assert!(a[1].time > small.capture_period);
    for w in a.windows(2) {
        let dt = w[1].time - w[0].time;
        assert!((w[1].tcp.translation.vector - w[0].tcp.translation.vector).norm() / dt <= small.max_speed + 1e-9);
    }
}

/// Records how far the hand ever turned from where it started.
#[derive(Default)]
struct Turn {
    start: Option<UnitQuaternion<f64>>,
    max: f64,
}

impl GraspObserver<Rig> for Turn {
    fn step(&mut self, rig: &Rig, _: &EeCommand, _: GraspPhase) -> Result<(), Interrupt> {
        let r = rig.state().pose.rotation;
        let start = *self.start.get_or_insert(r);
        self.max = self.max.max(start.angle_to(&r));
        Ok(())
    }
}

#[test]
fn the_hand_closes_on_the_nearer_of_the_two_symmetric_grasps() {
    // The detector's estimate is the far one of the two symmetric grasps (yaw 2.6 rad, the hand
    // at 0): servoing and closing must both use the near one (−0.54 rad), never half a turn.
    let part = grasp_at(0.5, 0.0, 0.10, 2.6);
    let mut turn = Turn::default();
    let outcome = grasp(&mut Rig::over(part), &mut turn);
    assert!(turn.max < FRAC_PI_2, "the hand turned {:.2} rad", turn.max);
    let (_, da) = grasp_error(&outcome.final_pose, &part);
    assert!(da < 0.05, "finger axis {da} rad off");
}

/// A level grasp like drawer 1's: the approach along +x toward a front 0.64 m out, the bar at
/// 0.26 m above the table, the fingers vertical.
fn level_grasp() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.64, -0.04, 0.26),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
    )
}

#[test]
fn a_level_funnel_keeps_the_hand_off_the_table_and_away_from_the_robot_and_still_covers_the_yaw() {
    let k = intrinsics();
    let g = level_grasp();
    let approach = g.rotation * Vector3::z();
    assert!((approach - Vector3::x()).norm() < 1e-12);
    for seed in 0..4 {
        let params = FunnelParams { seed, ..FunnelParams::default() };
        let points = funnel(&g, &camera_in_tcp(), &k, &params).unwrap();
        let mut yaws = [0usize; 6];
        let mut positives = 0usize;
        for (i, p) in points.iter().enumerate() {
            // The hand's lowest point clears the floor (the table top and a margin).
            let lowest = lowest_point(&p.tcp);
            assert!(lowest >= params.floor - 1e-9, "seed {seed} frame {i}: the hand reaches down to {lowest:.3} m");
            // Above the grasp along the approach (never into the drawer), no farther back than the
            // robot's base allows.
            let height = (g.translation.vector - p.tcp.translation.vector).dot(&approach);
            assert!(height >= params.bottom - 1e-9, "seed {seed} frame {i}: {height:.3} m");
            let on_axis = g.translation.vector - approach * height;
            assert!(on_axis.xy().norm() >= params.base_clearance - 1e-6, "seed {seed} frame {i}: {on_axis:?}");
            let l = label(&(p.tcp * camera_in_tcp()), &k, &g, params.target_width, None);
            if l.visible {
                positives += 1;
                yaws[(((l.yaw + FRAC_PI_2) / PI * 6.0) as usize).min(5)] += 1;
            }
        }
        // The top is shortened: 0.64 m out less the base clearance.
        let first = (g.translation.vector - points[0].tcp.translation.vector).dot(&approach);
        assert!((first - (0.64 - params.base_clearance)).abs() < 0.01 && first < params.top, "seed {seed}: top {first:.3}");
        // The floor pulls low views in, but the image and every yaw are still covered.
        assert!(positives as f64 > 0.7 * points.len() as f64, "seed {seed}: {positives} positives");
        assert!(yaws.iter().all(|&c| c as f64 > 0.08 * positives as f64), "seed {seed}: yaw bins {yaws:?}");
    }
    // From the full 0.45 m top (no base clearance) the sweep would reach the table: the floor
    // binds, and holds.
    let tall = FunnelParams { base_clearance: 0.0, ..FunnelParams::default() };
    let floored = funnel(&g, &camera_in_tcp(), &k, &tall).unwrap();
    assert!(floored.iter().all(|p| lowest_point(&p.tcp) >= tall.floor - 1e-9));
    let unlimited = funnel(&g, &camera_in_tcp(), &k, &FunnelParams { floor: -10.0, ..tall }).unwrap();
    assert!(unlimited.iter().any(|p| lowest_point(&p.tcp) < tall.floor), "without the floor the sweep reaches the table");
}

#[test]
fn a_funnel_along_an_approach_oblique_to_the_front_keeps_the_hand_off_the_front() {
    // A bar held turned 0.7 rad about the (vertical) fingers: the approach meets the front, 3 cm
    // behind the bar's middle, at 40°. Turned about that approach the hand's 0.2 m body reaches
    // toward the front (drawer 2 scene seed 3's demonstration: 55 N on the wrist).
    let k = intrinsics();
    let g = level_grasp() * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.7);
    let front = SurfacePlane { normal: [-1.0, 0.0, 0.0], point: [0.67, 0.0, 0.0] };
    let params = FunnelParams { images: 600, front: Some(front), ..FunnelParams::default() };
    let points = funnel(&g, &camera_in_tcp(), &k, &params).unwrap();
    for (i, p) in points.iter().enumerate() {
        let clear = clearance_from(&p.tcp, &front);
        assert!(clear >= params.front_clearance - 1e-6, "frame {i}: the hand {clear:.3} m from the front");
    }
    let positives = points.iter().filter(|p| label(&(p.tcp * camera_in_tcp()), &k, &g, params.target_width, None).visible).count();
    assert!(positives as f64 > 0.6 * points.len() as f64, "{positives} positives");
    let unaware = funnel(&g, &camera_in_tcp(), &k, &FunnelParams { front: None, ..params }).unwrap();
    let least = unaware.iter().map(|p| clearance_from(&p.tcp, &front)).fold(f64::INFINITY, f64::min);
    assert!(least < 0.5 * params.front_clearance, "without the front the hand comes within {least:.3} m of it");
}

#[test]
fn the_funnel_turns_about_the_approach_where_the_wrist_has_room() {
    // The Panda's joint 7: ±2.8973 rad. Room either side (a lock's grasp): no shift.
    assert_eq!(roll_centre_within(0.8, -2.8973, 2.8973), 0.0);
    // Drawer 1's demonstrated grasp holds it at 2.59 rad: the turn centres lower.
    let centre = roll_centre_within(2.59, -2.8973, 2.8973);
    let reach = 0.97 * FRAC_PI_2;
    assert!(centre < 0.0 && 2.59 + centre + reach <= 2.8973 && 2.59 + centre - reach >= -2.8973, "centre {centre}");
    // The pattern's turn follows the centre.
    let params = FunnelParams { roll_centre: centre, ..FunnelParams::default() };
    let g = level_grasp();
    let points = funnel(&g, &camera_in_tcp(), &intrinsics(), &params).unwrap();
    let turns: Vec<f64> = points.iter().map(|p| (g.rotation.inverse() * p.tcp.rotation).euler_angles().2).collect();
    let (low, high) = turns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| (a.min(t), b.max(t)));
    assert!((0.5 * (low + high) - centre).abs() < 0.2 && high - low > 2.0 * reach - 0.3, "turns {low:.2}…{high:.2} about {centre:.2}");
    assert!(turns.iter().all(|t| (t - centre).abs() <= reach + params.max_tilt), "turns {low:.2}…{high:.2} about {centre:.2}");
}

#[test]
fn a_funnel_keeps_the_open_fingers_off_a_handle_that_stands_proud_of_its_front() {
    // A square level grasp of a bar whose top stands 2.1 cm in front of the grasp position, on a
    // front 3 cm behind it: tilted and turned near the funnel's bottom (5 cm), an open finger
    // reaches the bar's plane (drawer 2 seed 3's 150-image funnel: 37 N, the left finger on the bar).
    let k = intrinsics();
    let g = level_grasp();
    let z = g.rotation * Vector3::z();
    let front = SurfacePlane { normal: (-z).into(), point: (g.translation.vector + z * 0.03).into() };
    let top = SurfacePlane { normal: front.normal, point: (g.translation.vector - z * 0.021).into() };
    let params = FunnelParams { images: 600, front: Some(front), part_top: Some(0.021), ..FunnelParams::default() };
    let points = funnel(&g, &camera_in_tcp(), &k, &params).unwrap();
    for (i, p) in points.iter().enumerate() {
        let clear = clearance_from(&p.tcp, &top);
        assert!(clear >= params.front_clearance - 1e-6, "frame {i}: the hand {clear:.3} m from the handle's top");
    }
    let positives = points.iter().filter(|p| label(&(p.tcp * camera_in_tcp()), &k, &g, params.target_width, None).visible).count();
    assert!(positives as f64 > 0.6 * points.len() as f64, "{positives} positives");
    let unaware = funnel(&g, &camera_in_tcp(), &k, &FunnelParams { part_top: None, ..params }).unwrap();
    let least = unaware.iter().map(|p| clearance_from(&p.tcp, &top)).fold(f64::INFINITY, f64::min);
    assert!(least < 0.75 * params.front_clearance, "with the front alone the hand comes within {least:.3} m of the handle's top");
}
