//! Contact events: what ends a controller (DESIGN §4).
//!
//! Every signal is low-pass filtered and must hold for a minimum duration, with hysteresis where a
//! level is watched, so the 20–40 N spikes of a few milliseconds when a knob drops into its notch
//! do not fire a force-limit event. Displacements are measured from a reference taken after a
//! settling time, so a mechanism's play (2 mm in a lock's slot, 4 mm in a drawer's catch) taken up
//! at the start is not read as motion.

use std::collections::VecDeque;

use crate::limits::RUNTIME_LIMITS;
use nalgebra::{Isometry3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Why a controller stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Event {
    /// The force along the watched direction rose past its threshold.
    ContactGained,
    /// The force along the watched direction fell below its lower threshold.
    ContactLost,
    /// Motion appeared along the force direction (a pin reached a junction and entered the next
    /// passage, a catch released), or the admitted motion direction turned away.
    ConstraintChange,
    /// Motion was commanded but the part made no progress (end of travel).
    Stall,
    /// The filtered force (or torque) passed the safety limit.
    ForceLimit,
    /// The commanded motion covered its length limit.
    LengthLimit,
    /// The controller's time ran out.
    Timeout,
    /// A goal was reached (reach, PBVS, hypothesis test finished).
    Reached,
}

impl Event {
    pub const ALL: [Event; 8] = [
        Event::ContactGained,
        Event::ContactLost,
        Event::ConstraintChange,
        Event::Stall,
        Event::ForceLimit,
        Event::LengthLimit,
        Event::Timeout,
        Event::Reached,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Event::ContactGained => "contact_gained",
            Event::ContactLost => "contact_lost",
            Event::ConstraintChange => "constraint_change",
            Event::Stall => "stall",
            Event::ForceLimit => "force_limit",
            Event::LengthLimit => "length_limit",
            Event::Timeout => "timeout",
            Event::Reached => "reached",
        }
    }
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// First-order low-pass filter with time constant `tau` (s).
#[derive(Debug, Clone)]
pub struct LowPass<T> {
    tau: f64,
    value: Option<T>,
}

impl<T> LowPass<T>
where
    T: Copy + std::ops::Add<Output = T> + std::ops::Sub<Output = T> + std::ops::Mul<f64, Output = T>,
{
    pub fn new(tau: f64) -> Self {
        Self { tau, value: None }
    }

    /// Starting from `value` instead of the first sample.
    pub fn starting_at(tau: f64, value: T) -> Self {
        Self { tau, value: Some(value) }
    }

    pub fn update(&mut self, sample: T, dt: f64) -> T {
        let next = match self.value {
            None => sample,
            Some(v) => {
                let a = if self.tau > 0.0 { (dt / (self.tau + dt)).clamp(0.0, 1.0) } else { 1.0 };
                v + (sample - v) * a
            }
        };
        self.value = Some(next);
        next
    }

    pub fn value(&self) -> Option<T> {
        self.value
    }
}

/// A level crossing with hysteresis and a minimum duration: `on` once the value stayed above
/// `high` for `duration`; off again once it fell below `low`.
#[derive(Debug, Clone)]
pub struct Hysteresis {
    pub high: f64,
    pub low: f64,
    pub duration: f64,
    above_for: f64,
    on: bool,
}

impl Hysteresis {
    pub fn new(high: f64, low: f64, duration: f64) -> Self {
        Self { high, low, duration, above_for: 0.0, on: false }
    }

    /// Returns whether the level is on after `value`.
    pub fn update(&mut self, value: f64, dt: f64) -> bool {
        if self.on {
            if value < self.low {
                self.on = false;
                self.above_for = 0.0;
            }
        } else if value > self.high {
            self.above_for += dt;
            if self.above_for >= self.duration {
                self.on = true;
            }
        } else {
            self.above_for = 0.0;
        }
        self.on
    }

    pub fn is_on(&self) -> bool {
        self.on
    }
}

/// Watch a force level along one direction (base frame, force the robot applies).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactWatch {
    pub direction: [f64; 3],
    /// Contact is gained above this force (N) …
    pub gain_n: f64,
    /// … and lost below this one (N).
    pub lose_n: f64,
}

/// Thresholds of the events; a policy stores them per step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EventThresholds {
    /// Safety limit on the filtered applied force (N) …
    pub force_limit_n: f64,
    /// … and torque (N·m).
    pub torque_limit_nm: f64,
    /// Time constant of the force filter (s).
    pub force_filter_s: f64,
    /// How long a level must hold before it counts (s).
    pub min_duration_s: f64,
    /// Displacements are measured from the pose this long after the start (s): play is taken up
    /// before it.
    pub settle_s: f64,
    /// Motion along a linear force direction beyond this is a constraint change (m); larger than
    /// the play of a mechanism and than the entrance of the next passage.
    pub constraint_change_m: f64,
    /// Rotation about an angular force direction beyond this is a constraint change (rad).
    pub constraint_change_rad: f64,
    /// The motion-direction estimate turning farther than this from its start is a constraint
    /// change (rad).
    pub direction_change_rad: f64,
    /// Stall: progress over `stall_window_s` below this fraction of the commanded speed.
    pub stall_fraction: f64,
    pub stall_window_s: f64,
    /// Optional watched contact (gained/lost events).
    pub contact: Option<ContactWatch>,
}

impl Default for EventThresholds {
    /// Tuned on the simulated locks and drawers (see `ec-control` README notes in ARCHITECTURE.md):
    /// the force filter (20 ms) and 30 ms duration ignore notch impacts of a few ms; 10 mm of
    /// motion along the force is beyond every play (≤ 4 mm) and puts a 4–5 mm pin fully into the
    /// next passage.
    fn default() -> Self {
        Self {
            force_limit_n: 30.0,
            torque_limit_nm: 4.0,
            force_filter_s: 0.02,
            min_duration_s: 0.03,
            settle_s: 0.3,
            constraint_change_m: 0.010,
            constraint_change_rad: 0.15,
            direction_change_rad: 0.7,
            stall_fraction: 0.2,
            stall_window_s: 0.3,
            contact: None,
        }
    }
}

/// What the monitor needs each tick.
#[derive(Debug, Clone, Copy)]
pub struct MonitorInput<'a> {
    pub time: f64,
    pub pose: &'a Isometry3<f64>,
    /// Wrench the robot applies to the environment (force, torque), base frame.
    pub applied: &'a Vector6<f64>,
    /// Commanded motion: (linear?, unit direction, speed m/s or rad/s); None = hold.
    pub motion: Option<(bool, Vector3<f64>, f64)>,
    /// Initial motion direction (for the direction-change test).
    pub initial_motion: Option<Vector3<f64>>,
    /// Force direction: (linear?, unit direction); None = no regulated force.
    pub force: Option<(bool, Vector3<f64>)>,
}

/// Per-controller event detection.
#[derive(Debug, Clone)]
pub struct EventMonitor {
    pub thresholds: EventThresholds,
    start_time: Option<f64>,
    force_filter: LowPass<Vector6<f64>>,
    /// The runtime's own guard ([`crate::limits::RUNTIME_LIMITS`]): its filter, whatever the
    /// thresholds say.
    guard_filter: LowPass<Vector6<f64>>,
    force_level: Hysteresis,
    torque_level: Hysteresis,
    contact_level: Option<Hysteresis>,
    reference: Option<Isometry3<f64>>,
    start_pose: Option<Isometry3<f64>>,
    /// (time, progress along the motion, displacement along the force) samples for the stall
    /// window.
    history: VecDeque<(f64, f64, f64)>,
    last_time: Option<f64>,
    /// Largest filtered applied force seen (N).
    pub peak_force: f64,
}

/// Displacement of `pose` from `reference` along a direction: linear (m) or angular (rad).
pub fn displacement_along(reference: &Isometry3<f64>, pose: &Isometry3<f64>, linear: bool, direction: &Vector3<f64>) -> f64 {
    if linear {
        (pose.translation.vector - reference.translation.vector).dot(direction)
    } else {
        (pose.rotation * reference.rotation.inverse()).scaled_axis().dot(direction)
    }
}

impl EventMonitor {
    pub fn new(thresholds: EventThresholds) -> Self {
        let d = thresholds.min_duration_s;
        Self {
            force_level: Hysteresis::new(thresholds.force_limit_n, 0.8 * thresholds.force_limit_n, d),
            torque_level: Hysteresis::new(thresholds.torque_limit_nm, 0.8 * thresholds.torque_limit_nm, d),
            contact_level: thresholds.contact.map(|c| Hysteresis::new(c.gain_n, c.lose_n, d)),
            force_filter: LowPass::new(thresholds.force_filter_s),
            // From zero: an impact at the first tick is a spike, not a sustained force.
            guard_filter: LowPass::starting_at(RUNTIME_LIMITS.filter_s, Vector6::zeros()),
            thresholds,
            start_time: None,
            reference: None,
            start_pose: None,
            history: VecDeque::new(),
            last_time: None,
            peak_force: 0.0,
        }
    }

    /// Time since the first update (s).
    pub fn elapsed(&self, time: f64) -> f64 {
        self.start_time.map_or(0.0, |t0| time - t0)
    }

    /// The pose displacements are measured from (after settling), once taken.
    pub fn reference(&self) -> Option<&Isometry3<f64>> {
        self.reference.as_ref()
    }

    /// Filtered applied wrench.
    pub fn filtered(&self) -> Vector6<f64> {
        self.force_filter.value().unwrap_or_else(Vector6::zeros)
    }

    /// Progress along the commanded motion since the start.
    pub fn progress(&self, pose: &Isometry3<f64>, linear: bool, direction: &Vector3<f64>) -> f64 {
        self.start_pose.as_ref().map_or(0.0, |s| displacement_along(s, pose, linear, direction))
    }

    /// Updates with one tick; returns the first event that fired (safety first).
    pub fn update(&mut self, input: &MonitorInput) -> Option<Event> {
        let t0 = *self.start_time.get_or_insert(input.time);
        let dt = self.last_time.map_or(0.0, |t| (input.time - t).max(0.0));
        self.last_time = Some(input.time);
        let start_pose = *self.start_pose.get_or_insert(*input.pose);
        let elapsed = input.time - t0;
        let filtered = self.force_filter.update(*input.applied, dt);
        let force = filtered.fixed_rows::<3>(0).norm();
        let torque = filtered.fixed_rows::<3>(3).norm();
        self.peak_force = self.peak_force.max(force);
        // The runtime's limit holds at once, the thresholds' (lower) ones after their duration.
        let guarded = self.guard_filter.update(*input.applied, dt);
        let over_limit = guarded.fixed_rows::<3>(0).norm() > RUNTIME_LIMITS.force_n || guarded.fixed_rows::<3>(3).norm() > RUNTIME_LIMITS.torque_nm;
        if self.force_level.update(force, dt) | self.torque_level.update(torque, dt) || over_limit {
            return Some(Event::ForceLimit);
        }
        if let (Some(watch), Some(level)) = (self.thresholds.contact, self.contact_level.as_mut()) {
            let was = level.is_on();
            let along = filtered.fixed_rows::<3>(0).dot(&Vector3::from(watch.direction));
            let now = level.update(along, dt);
            if now && !was {
                return Some(Event::ContactGained);
            }
            if was && !now {
                return Some(Event::ContactLost);
            }
        }
        if elapsed < self.thresholds.settle_s {
            return None;
        }
        let reference = *self.reference.get_or_insert(*input.pose);
        if let Some((linear, direction)) = input.force {
            let moved = displacement_along(&reference, input.pose, linear, &direction);
            let limit = if linear { self.thresholds.constraint_change_m } else { self.thresholds.constraint_change_rad };
            if moved > limit {
                return Some(Event::ConstraintChange);
            }
        }
        if let (Some((_, direction, _)), Some(initial)) = (input.motion, input.initial_motion) {
            if direction.angle(&initial) > self.thresholds.direction_change_rad {
                return Some(Event::ConstraintChange);
            }
        }
        if let Some((linear, direction, speed)) = input.motion {
            let progress = displacement_along(&start_pose, input.pose, linear, &direction);
            let along_force = input.force.map_or(0.0, |(l, f)| displacement_along(&start_pose, input.pose, l, &f));
            self.history.push_back((input.time, progress, along_force));
            let window = self.thresholds.stall_window_s;
            while self.history.len() > 2 && input.time - self.history[1].0 >= window {
                self.history.pop_front();
            }
            let (t_old, p_old, f_old) = self.history[0];
            if input.time - t_old >= window && elapsed >= self.thresholds.settle_s + window {
                let rate = (progress - p_old) / (input.time - t_old);
                // Not a stall while the hand is giving way along the force: that is a constraint
                // change on its way (a pin at a junction stops rising as it starts to slide).
                let force_limit = input
                    .force
                    .map_or(f64::INFINITY, |(l, _)| 0.25 * if l { self.thresholds.constraint_change_m } else { self.thresholds.constraint_change_rad });
                let giving_way = (along_force - f_old).abs() > force_limit;
                if rate < self.thresholds.stall_fraction * speed && !giving_way {
                    return Some(Event::Stall);
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn at(x: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, 0.0, z), nalgebra::UnitQuaternion::identity())
    }

    fn wrench(fx: f64, fz: f64) -> Vector6<f64> {
        Vector6::new(fx, 0.0, fz, 0.0, 0.0, 0.0)
    }

    /// What the monitor watches besides the hand: the task's motion and force (see
    /// [`MonitorInput`]).
    #[derive(Clone, Copy, Default)]
    struct Task {
        motion: Option<(bool, Vector3<f64>, f64)>,
        initial_motion: Option<Vector3<f64>>,
        force: Option<(bool, Vector3<f64>)>,
    }

    /// Feeds `m` one tick a millisecond over `ticks`, the hand at `hand(t)` (pose, applied
    /// wrench) under `task`, and yields the events with their times.
    fn events<'a>(
        m: &'a mut EventMonitor,
        ticks: std::ops::Range<u32>,
        task: Task,
        mut hand: impl FnMut(f64) -> (Isometry3<f64>, Vector6<f64>) + 'a,
    ) -> impl Iterator<Item = (Event, f64)> + 'a {
        ticks.filter_map(move |k| {
            let time = f64::from(k) * 0.001;
            let (pose, applied) = hand(time);
            let input = MonitorInput { time, pose: &pose, applied: &applied, motion: task.motion, initial_motion: task.initial_motion, force: task.force };
            m.update(&input).map(|e| (e, time))
        })
    }

    #[test]
    fn short_spikes_do_not_fire_the_force_limit_but_a_sustained_force_does() {
        let mut m = EventMonitor::new(EventThresholds::default());
        // 40 N for 4 ms every 100 ms, 3 N otherwise, for 2 s.
        let spikes = |t: f64| (at(0.0, 0.0), wrench(0.0, if (t * 1e3).round() as u32 % 100 < 4 { 40.0 } else { 3.0 }));
        assert_eq!(events(&mut m, 0..2000, Task::default(), spikes).next(), None);
        // 35 N held: fires after filter rise + 30 ms, not before 30 ms.
        let (event, t) = events(&mut m, 2000..2200, Task::default(), |_| (at(0.0, 0.0), wrench(0.0, 35.0))).next().expect("sustained force fires");
        assert_eq!(event, Event::ForceLimit);
        let after = ((t - 2.0) * 1e3).round() as u32;
        assert!((30..120).contains(&after), "fired after {after} ms");
    }

    #[test]
    fn the_runtimes_force_limit_holds_whatever_the_thresholds_say() {
        let lax = EventThresholds { force_limit_n: 1e6, torque_limit_nm: 1e6, min_duration_s: 5.0, ..EventThresholds::default() };
        let mut m = EventMonitor::new(lax);
        // A push rising at 200 N/s: stopped once the filtered force passes 30 N, long before 5 s.
        let (event, t) = events(&mut m, 0..2000, Task::default(), |t| (at(0.0, 0.0), wrench(0.0, 200.0 * t))).next().expect("the guard fires");
        assert_eq!(event, Event::ForceLimit);
        assert!((0.15..0.2).contains(&t), "fired at {t:.3} s");
        assert!(m.peak_force < 33.0, "{:.1} N", m.peak_force);
    }

    #[test]
    fn play_taken_up_while_settling_is_not_a_constraint_change() {
        let mut m = EventMonitor::new(EventThresholds::default());
        // 4 mm of play along the force in the first 0.1 s, then still, then 12 mm more.
        let play = |t: f64| {
            let px = if t < 0.1 {
                0.04 * t
            } else if t < 1.5 {
                0.004
            } else {
                0.004 + 0.02 * (t - 1.5)
            };
            (at(px, 0.0), wrench(5.0, 0.0))
        };
        let task = Task { force: Some((true, Vector3::x())), ..Task::default() };
        let (e, t) = events(&mut m, 0..3000, task, play).next().expect("motion along the force fires");
        assert_eq!(e, Event::ConstraintChange);
        // 10 mm beyond the settled reference (4 mm) at 20 mm/s: 0.5 s after 1.5 s.
        assert!((1.95..2.05).contains(&t), "fired at {t}");
    }

    #[test]
    fn stall_fires_when_progress_stops() {
        let mut m = EventMonitor::new(EventThresholds::default());
        let z = Vector3::z();
        // Moves at the commanded 2 cm/s for 1 s, then blocked.
        let task = Task { motion: Some((true, z, 0.02)), initial_motion: Some(z), ..Task::default() };
        let (e, t) = events(&mut m, 0..4000, task, |t| (at(0.0, 0.02 * t.min(1.0)), wrench(0.0, 0.0))).next().expect("stall");
        assert_eq!(e, Event::Stall);
        assert!((1.0..1.4).contains(&t), "stalled at {t}");
    }

    #[test]
    fn contact_gained_then_lost_with_hysteresis() {
        let th = EventThresholds { contact: Some(ContactWatch { direction: [0.0, 0.0, -1.0], gain_n: 2.0, lose_n: 0.5 }), ..Default::default() };
        let mut m = EventMonitor::new(th);
        // Pushing down 3 N from 0.5 s to 1.5 s, then 1 N (inside the band), then 0.
        let push = |t: f64| {
            let f = if (0.5..1.5).contains(&t) {
                -3.0
            } else if (1.5..2.0).contains(&t) {
                -1.0
            } else {
                0.0
            };
            (at(0.0, 0.0), wrench(0.0, f))
        };
        let seen: Vec<_> = events(&mut m, 0..3000, Task::default(), push).collect();
        assert_eq!(seen.len(), 2, "{seen:?}");
        assert_eq!(seen[0].0, Event::ContactGained);
        assert!((0.5..0.6).contains(&seen[0].1));
        assert_eq!(seen[1].0, Event::ContactLost);
        assert!((2.0..2.1).contains(&seen[1].1), "lost at {}", seen[1].1);
    }
}
