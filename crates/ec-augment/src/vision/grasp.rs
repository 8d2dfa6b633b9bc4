//! The visual grasp: look from where the arm is; if nothing is detected, rise and scan a region;
//! servo (PBVS) to a pre-grasp pose above the estimate, refreshing it every `refresh_period`
//! (the target may move); once the camera is within `min_range` of the target (or the target
//! leaves the view on the way down), finish the descent on the last estimate; close and lift. A
//! collision (a wrist force spike) ends it. Everything goes through [`ec_control::run`];
//! "nothing detected" is an outcome, not an error.

use ec_control::{
    run, ArmReach, CloseGripper, Controller, EeCommand, EePlant, EeState, Event, Eye, Hold, Interrupt, Look, Pbvs, PbvsGains, PoseMove, RunError, RunLimits,
    RunOutcome,
};
use nalgebra::{Isometry3, Translation3, Vector3};

use super::approach::ApproachFrame;
use super::estimate::{estimate_grasp, with_finger_yaw, GraspEstimate};
use super::look_estimate::{in_base, is_followed, is_outlier, is_steady, measure_yaw, refine, shows_a_bar};
use super::moves::{above, above_floor, aligned, stops};
use super::reach::{other_branch, reachable, Aim, BRANCH_MOVE_S};
use super::target::Targets;
use super::yaw_fusion::YawFusion;
use super::yaw_prior::YawCue;
use crate::judge::GraspFailure;
use crate::policy::PlannedMotion;

use super::grasp_types::{GraspError, GraspObserver, GraspOutcome, GraspParams, GraspPhase};

/// A failed phase ends the behaviour (an outcome); an error ends the program's run.
enum Halt<E: std::error::Error + 'static> {
    Failed(GraspPhase, GraspFailure),
    Error(GraspError<E>),
}

impl<E: std::error::Error + 'static> From<RunError<E>> for Halt<E> {
    fn from(e: RunError<E>) -> Self {
        Halt::Error(GraspError::Run(e))
    }
}

impl<E: std::error::Error + 'static> From<Interrupt> for Halt<E> {
    fn from(i: Interrupt) -> Self {
        Halt::Error(GraspError::Run(RunError::Interrupted(i)))
    }
}

type Step<T, E> = Result<T, Halt<E>>;

struct Session<'a, P, O> {
    plant: &'a mut P,
    params: &'a GraspParams,
    observer: &'a mut O,
    start: f64,
    phase: GraspPhase,
    looks: usize,
    estimates: usize,
    searched: bool,
    last: Option<Isometry3<f64>>,
    yaw: YawFusion,
    /// The approach's frame: looks are read in it, estimates handed out in the base frame.
    frame: ApproachFrame,
    /// The latest estimates' positions (base frame), newest last, at most `steady_looks`.
    recent: Vec<Vector3<f64>>,
    /// The bar's length (m) as the latest look that showed it whole measured it.
    bar_length: Option<f64>,
    /// The grasp chosen for the current target ([`reachable`]), and what the hand will do with
    /// the part after it.
    aim: Aim,
    /// The arm was moved to another branch for the current target ([`other_branch`]).
    rebranched: bool,
    opening: &'a [PlannedMotion],
    /// When the last estimate was accepted (s since the start), and whether the estimate has
    /// been steady or followed once (from then on the position gate holds).
    accepted_at: f64,
    converged: bool,
    position_rejected: usize,
    targets: Targets,
    /// The search's stops (approach frame) and the next one to visit.
    tour: Vec<Vector3<f64>>,
    next_stop: usize,
}

impl<P, O> Session<'_, P, O>
where
    P: EePlant + Eye + ArmReach,
    O: GraspObserver<P>,
{
    fn now(&self) -> f64 {
        self.plant.state().time - self.start
    }

    fn ticks(&self, seconds: f64) -> u64 {
        RunLimits::seconds(seconds, self.plant.dt()).max_ticks
    }

    fn enter(&mut self, phase: GraspPhase) -> Step<(), P::Error> {
        self.phase = phase;
        Ok(self.observer.phase(self.plant, phase)?)
    }

    fn drive<C: Controller<EeState, EeCommand>>(&mut self, controller: &mut C, ticks: u64) -> Step<RunOutcome, P::Error> {
        let (phase, observer) = (self.phase, &mut *self.observer);
        Ok(run(&mut *self.plant, controller, RunLimits { max_ticks: ticks }, |p: &P, c: &EeCommand| observer.step(p, c, phase))?)
    }

    /// Counts a look, picks its estimate (nearest the previous one, else the best score) and
    /// tells the observer.
    fn consider(&mut self, look: &Look) -> Step<Option<GraspEstimate>, P::Error> {
        self.looks += 1;
        let p = self.params;
        let frame = self.frame;
        let work = frame.look(look);
        let reference = self.last.map(|last| nalgebra::Point3::from(frame.pose_to_work(&last).translation.vector));
        let bar = p.yaw.geometry_prior().is_some_and(|prior| prior.cue == YawCue::PartAxis);
        let candidates = work
            .detections
            .iter()
            .filter(|d| d.score >= p.score_threshold.min(if bar { p.verified_score_threshold } else { f64::INFINITY }))
            .filter_map(|d| estimate_grasp(&work, d, p.below_surface).map(|e| (d.score, e)))
            .filter(|(score, e)| *score >= p.score_threshold || shows_a_bar(&work, e, p))
            .filter(|(_, e)| !self.targets.rejected_near(&in_base(&frame, *e).pose.translation.vector, p.reject_radius))
            .map(|(_, e)| refine(&work, e, p, reference.as_ref(), self.bar_length));
        let chosen = match self.last.map(|last| frame.pose_to_work(&last)) {
            Some(last) => candidates.min_by(|a, b| {
                let d = |e: &GraspEstimate| (e.pose.translation.vector - last.translation.vector).norm();
                d(a).total_cmp(&d(b))
            }),
            None => candidates.max_by(|a, b| a.score.total_cmp(&b.score)),
        };
        let believable_before = self.yaw.believable;
        let chosen = chosen.map(|e| in_base(&frame, self.with_fused_yaw(&work, e)));
        let believable = self.yaw.believable > believable_before;
        let gate = p.position_gate + p.part_speed * (self.now() - self.accepted_at).min(1.0);
        // On the way down a jump deeper than `position_gate` is an outlier however long the look took.
        let depth_gate = (self.phase == GraspPhase::Descend).then_some(p.position_gate);
        let outlier = |e: &GraspEstimate, last: &Isometry3<f64>| is_outlier(&e.pose, last, gate, depth_gate);
        let chosen = match (chosen, self.last) {
            (Some(e), Some(last)) if self.converged && outlier(&e, &last) => {
                self.position_rejected += 1;
                None
            }
            (chosen, _) => chosen,
        };
        if let Some(e) = chosen {
            self.accepted_at = self.now();
            self.targets.note(believable);
            self.bar_length = e.whole_length.or(self.bar_length);
            self.estimates += 1;
            self.last = Some(e.pose);
            self.recent.push(e.pose.translation.vector);
            let excess = self.recent.len().saturating_sub(p.steady_looks.max(1));
            self.recent.drain(..excess);
            self.converged |= self.steady() || is_followed(&self.recent, p.steady_looks, p.steady_tolerance);
        }
        self.observer.look(self.plant, look, chosen.as_ref())?;
        Ok(chosen)
    }

    /// The estimate with the yaw fused so far from the depth geometry (the head's yaw where the
    /// geometry is off or has not been believable yet); `look` and `estimate` in the approach
    /// frame.
    fn with_fused_yaw(&mut self, look: &Look, estimate: GraspEstimate) -> GraspEstimate {
        let y = &self.params.yaw;
        let Some(prior) = y.geometry_prior() else { return estimate };
        let fused = match measure_yaw(look, &estimate, y, prior.cue).filter(|m| m.believable) {
            Some(m) => Some(self.yaw.add(prior.finger_yaw(m.edge_yaw), m.ratio, y)),
            None => {
                self.yaw.unverified += 1;
                self.yaw.yaw()
            }
        };
        match fused {
            Some(yaw) => GraspEstimate { pose: with_finger_yaw(&estimate.pose, yaw), ..estimate },
            None => estimate,
        }
    }

    /// The part stands still: the last `steady_looks` estimates lie within `steady_tolerance` of
    /// the newest.
    fn steady(&self) -> bool {
        is_steady(&self.recent, self.params.steady_looks, self.params.steady_tolerance)
    }

    /// Holds still, then looks.
    fn observe(&mut self) -> Step<Option<GraspEstimate>, P::Error> {
        let p = self.params;
        let pose = self.plant.state().pose;
        let mut hold = Hold::new(pose, p.observe_settle, p.open_width, p.close_force);
        self.drive(&mut hold, self.ticks(p.observe_settle + 1.0))?;
        self.plant.request_look(true);
        let mut one = Hold::new(pose, f64::INFINITY, p.open_width, p.close_force);
        self.drive(&mut one, 1)?;
        match self.plant.take_look() {
            Some(look) => self.consider(&look),
            None => Ok(None),
        }
    }

    fn move_to(&mut self, goal: Isometry3<f64>) -> Step<(), P::Error> {
        let p = self.params;
        let from = self.plant.state().pose;
        let span = (goal.translation.vector - from.translation.vector).norm() / p.speed + from.rotation.angle_to(&goal.rotation) / 0.8;
        let mut motion = PoseMove::new(goal, p.speed, p.open_width);
        motion.gripper_force = p.close_force;
        self.drive(&mut motion, self.ticks(2.0 * span + 3.0))?;
        Ok(())
    }

    /// Moves along the approach and scans across it until a detection, the search's timeout
    /// (None) or the grasp's.
    fn search(&mut self) -> Step<Option<GraspEstimate>, P::Error> {
        let (p, s, frame) = (self.params, self.params.search, self.frame);
        let t0 = self.now();
        let hand = frame.pose_to_work(&self.plant.state().pose);
        let rotation = frame.pose_to_base(&Isometry3::from_parts(Translation3::identity(), aligned(&hand.rotation, &-Vector3::z()))).rotation;
        // The region lies around the observation pose, wherever the search starts.
        let centre = frame.pose_to_work(&p.observation_pose()).translation.vector;
        let rise = Vector3::new(hand.translation.x, hand.translation.y, centre.z - s.advance);
        // The tour goes on where the last search left it (after a dropped target).
        if self.tour.is_empty() {
            self.tour = stops(&s, &centre, &rise);
        }
        let mut rising = true;
        loop {
            // The first stop: straight up from the hand, to the search's height.
            let stop = if std::mem::take(&mut rising) {
                rise
            } else {
                self.next_stop += 1;
                self.tour[(self.next_stop - 1) % self.tour.len()]
            };
            if self.now() >= p.timeout {
                return Err(Halt::Failed(GraspPhase::Search, GraspFailure::Timeout));
            }
            if self.now() - t0 >= s.timeout {
                return Ok(None);
            }
            let stop = frame.point_to_base(&nalgebra::Point3::from(stop));
            self.move_to(above_floor(Isometry3::from_parts(Translation3::from(stop.coords), rotation), p.floor))?;
            if let Some(found) = self.observe()? {
                return Ok(Some(found));
            }
        }
    }

    /// The grasp to servo to for `estimate` and whether to aim at exactly it ([`reachable`]).
    fn reachable(&mut self, estimate: &Isometry3<f64>) -> (Isometry3<f64>, bool) {
        let bar = self.params.yaw.geometry_prior().is_some_and(|prior| prior.cue == YawCue::PartAxis);
        reachable(&mut *self.plant, bar, &mut self.aim, estimate, self.opening)
    }

    /// Forgets the current target (see [`Targets`]); `at`: its place, skipped from now on.
    fn forget_target(&mut self, at: Option<Vector3<f64>>) {
        self.targets.drop_target(at);
        self.last = None;
        self.recent.clear();
        self.converged = false;
        self.aim = Aim::default();
        self.rebranched = false;
        self.bar_length = None;
        self.yaw.forget();
        self.accepted_at = self.now();
    }

    /// PBVS to the pre-grasp pose, then down to the grasp; returns the grasp pose reached, or None
    /// when the target was dropped: lost on the way, or its geometry never that of the part.
    fn servo(&mut self, first: GraspEstimate) -> Step<Option<Isometry3<f64>>, P::Error> {
        let p = self.params;
        self.enter(GraspPhase::Approach)?;
        let (mut estimate, exact) = self.reachable(&first.pose);
        let approach = PbvsGains { reached_distance: p.pregrasp_tolerance.max(p.pbvs.reached_distance), ..p.pbvs };
        let to_pregrasp = |estimate: &Isometry3<f64>, exact: bool| {
            let mut servo = Pbvs::new(above(estimate, p.pregrasp_height), approach, p.open_width);
            servo.aim_exactly(exact);
            servo.gripper_force = p.close_force;
            servo
        };
        let mut servo = to_pregrasp(&estimate, exact);
        let chunk = ((p.refresh_period / self.plant.dt()).round() as u64).max(1);
        let (mut refreshing, mut seen) = (true, self.now());
        loop {
            if self.now() >= p.timeout {
                return Err(Halt::Failed(self.phase, GraspFailure::Timeout));
            }
            let descending = self.phase == GraspPhase::Descend;
            let target = |e: &Isometry3<f64>| if descending { *e } else { above(e, p.pregrasp_height) };
            let mut left = chunk;
            let mut event = None;
            if refreshing {
                // The look renders on the next step, which the servo drives on.
                self.plant.request_look(true);
                let out = self.drive(&mut servo, 1)?;
                left -= out.ticks;
                if out.ticks == 0 {
                    event = Some(out.event);
                }
                if let Some(look) = self.plant.take_look() {
                    if let Some(e) = self.consider(&look)? {
                        if p.yaw.geometry_prior().is_some() && self.targets.unverified(p.verify_within) {
                            self.forget_target(Some(e.pose.translation.vector));
                            return Ok(None);
                        }
                        let exact;
                        (estimate, exact) = self.reachable(&e.pose);
                        servo.aim_exactly(exact);
                        seen = self.now();
                        servo.set_target(target(&estimate));
                        refreshing = (look.camera_pose.translation.vector - estimate.translation.vector).norm() >= p.min_range;
                    }
                }
                if refreshing && self.now() - seen > p.lost_timeout {
                    let waiting = servo.error(&self.plant.state().pose).0 < p.pregrasp_tolerance;
                    if !descending && !waiting {
                        // Search again while there is time: the part may have been moved.
                        if self.now() + p.lost_timeout >= p.timeout {
                            return Err(Halt::Failed(self.phase, GraspFailure::LostTarget));
                        }
                        self.forget_target(None);
                        return Ok(None);
                    }
                    // Close above the target the camera's view is narrow and the target may
                    // leave it (on the way down, or waiting at the pre-grasp pose for it to stand
                    // still): go on with the last estimate, as within `min_range`.
                    refreshing = false;
                }
            }
            if event.is_none() {
                let out = self.drive(&mut servo, left)?;
                event = (out.ticks < left || out.event != Event::Timeout).then_some(out.event);
            }
            let near = servo.error(&self.plant.state().pose).0 < p.pregrasp_tolerance;
            match event {
                Some(Event::ForceLimit) => return Err(Halt::Failed(self.phase, GraspFailure::Collision)),
                // The goal, not the estimate: of the two symmetric grasps it is the one the hand
                // turned to (closing on the other would swing the hand half a turn).
                Some(Event::Reached) if descending => return Ok(Some(servo.goal().copied().unwrap_or(estimate))),
                Some(Event::Reached) | None if !descending && (near || event.is_some()) && (self.steady() || !refreshing) => {
                    // Judged on the steady estimate: the part may be moved on the way.
                    let seen = self.last.unwrap_or(estimate);
                    if let Some(q) = (!self.rebranched).then(|| other_branch(&*self.plant, &self.aim, &seen, self.opening, p.pregrasp_height)).flatten() {
                        self.rebranched = true;
                        self.enter(GraspPhase::Rebranch)?;
                        let (limits, width) = (RunLimits { max_ticks: self.ticks(BRANCH_MOVE_S) }, p.open_width);
                        let (phase, observer) = (self.phase, &mut *self.observer);
                        let hold = |p: &P| EeCommand::hold(p.state().pose, width, 0.0);
                        self.plant.move_joints(q, width, limits, &mut |p: &P| observer.step(p, &hold(p), phase))?;
                        self.enter(GraspPhase::Approach)?;
                        self.aim = Aim::default();
                        let exact;
                        (estimate, exact) = self.reachable(&seen);
                        // A new servo: the old one's set point and force reference are where
                        // the hand was.
                        servo = to_pregrasp(&estimate, exact);
                        continue;
                    }
                    self.enter(GraspPhase::Descend)?;
                    servo.gains = p.pbvs;
                    servo.set_target(estimate);
                }
                // At the pre-grasp pose with the part still moving: hold a refresh period (the
                // look asked for renders on its first step), then look again.
                Some(Event::Reached) | None if !descending && (near || event.is_some()) => {
                    let pose = self.plant.state().pose;
                    let mut hold = Hold::new(pose, p.refresh_period, p.open_width, p.close_force);
                    self.drive(&mut hold, chunk)?;
                }
                None => {}
                Some(_) => return Err(Halt::Failed(self.phase, GraspFailure::Timeout)),
            }
        }
    }

    fn outcome(&self, failed: Option<(GraspPhase, GraspFailure)>) -> GraspOutcome {
        let state = self.plant.state();
        GraspOutcome {
            reached: failed.is_none(),
            phase_failed: failed.map(|f| f.0),
            reason: failed.map(|f| f.1),
            looks: self.looks,
            estimates: self.estimates,
            searched: self.searched,
            yaw_believable: self.yaw.believable,
            yaw_jumps_rejected: self.yaw.rejected,
            position_jumps_rejected: self.position_rejected,
            targets_dropped: self.targets.dropped,
            yaw_unverified: self.yaw.unverified,
            final_estimate: self.last,
            held: self.aim.held(&state.pose, self.last.as_ref()),
            final_pose: state.pose,
            gripper_width: state.gripper_width,
            duration: self.now(),
        }
    }

    fn grasp(&mut self) -> Step<(), P::Error> {
        let p = self.params;
        self.enter(GraspPhase::Observe)?;
        let mut found = self.observe()?;
        let pose = loop {
            if found.is_none() {
                self.searched = true;
                self.enter(GraspPhase::Search)?;
                found = self.search()?;
            }
            let Some(target) = found.take() else {
                return Err(Halt::Failed(self.phase, GraspFailure::NothingDetected));
            };
            if let Some(pose) = self.servo(target)? {
                break pose;
            }
        };
        self.enter(GraspPhase::Close)?;
        let mut close = CloseGripper::new(pose, p.open_width);
        close.force = p.close_force;
        let ticks = self.ticks(p.open_width / close.speed + close.squeeze + 1.0);
        self.drive(&mut close, ticks)?;
        // A look asked for on the servo's last step may have rendered since: nobody wants it.
        let _ = self.plant.take_look();
        self.enter(GraspPhase::Lift)?;
        // A knob from above is lifted; a handle grasped level (a drawer's) cannot be.
        if self.frame.downward() < LIFTS_ABOVE {
            return Ok(());
        }
        let hand = self.plant.state().pose;
        let mut lift = PoseMove::new(Translation3::new(0.0, 0.0, p.lift_height) * hand, p.speed, 0.0);
        lift.gripper_force = p.close_force;
        self.drive(&mut lift, self.ticks(2.0 * p.lift_height / p.speed + 3.0))?;
        Ok(())
    }
}

/// The grasp lifts after closing when its approach points down at least this much (its cosine
/// to the base −z: within 45° of straight down).
const LIFTS_ABOVE: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// Grasps what the detector finds; see the module docs.
pub fn execute_grasp<P, O>(plant: &mut P, params: &GraspParams, observer: &mut O) -> Result<GraspOutcome, GraspError<P::Error>>
where
    P: EePlant + Eye + ArmReach,
    O: GraspObserver<P>,
{
    execute_grasp_for(plant, params, &[], observer)
}

/// [`execute_grasp`] for a part the hand will then move through `opening` (a policy's
/// [`crate::Policy::planned_motions`]): of the grasps that hold it alike, the one whose joints
/// keep their margin through the opening too.
pub fn execute_grasp_for<P, O>(plant: &mut P, params: &GraspParams, opening: &[PlannedMotion], observer: &mut O) -> Result<GraspOutcome, GraspError<P::Error>>
where
    P: EePlant + Eye + ArmReach,
    O: GraspObserver<P>,
{
    params.validate()?;
    let start = plant.state().time;
    let frame = params.frame();
    let mut session = Session {
        plant,
        params,
        observer,
        start,
        phase: GraspPhase::Observe,
        looks: 0,
        estimates: 0,
        searched: false,
        last: None,
        yaw: YawFusion::default(),
        frame,
        recent: Vec::new(),
        bar_length: None,
        aim: Aim::default(),
        rebranched: false,
        opening,
        accepted_at: 0.0,
        converged: false,
        position_rejected: 0,
        targets: Targets::default(),
        tour: Vec::new(),
        next_stop: 0,
    };
    match session.grasp() {
        Ok(()) => Ok(session.outcome(None)),
        Err(Halt::Failed(phase, reason)) => {
            if reason == GraspFailure::Collision {
                // Let the push relax where the hand is before handing back.
                let pose = session.plant.state().pose;
                let mut hold = Hold::new(pose, params.observe_settle, params.open_width, params.close_force);
                let ticks = session.ticks(params.observe_settle + 1.0);
                if let Err(Halt::Error(e)) = session.drive(&mut hold, ticks) {
                    return Err(e);
                }
            }
            Ok(session.outcome(Some((phase, reason))))
        }
        Err(Halt::Error(e)) => Err(e),
    }
}
