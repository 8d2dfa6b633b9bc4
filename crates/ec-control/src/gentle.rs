//! Gentle contact for the adaptive controller: a speed governor against wall chatter, a soft
//! approach where contact is lost, and a force ramp-down at stops.
//!
//! Measured on the simulated locks (ARCHITECTURE.md, "Contact chatter"): while the pin slides
//! along a channel wall at 20 mm/s the wrist force jumps between ~2 and ~17 N at 140–330 Hz, with
//! the commanded torques steady to 0.1 N·m. So the chatter is the light slider bouncing between
//! the fingers and the wall, not the impedance or force loop: it did not change with the
//! impedance's stiffness (500–1500 N/m) or damping (ζ 1–4), the normal force (2–10 N), the
//! friction cone's stiffness or a halved time step, and fell with the sliding speed (raw std 6.8 N
//! at 20 mm/s, 3.9 at 10, 1.6 at 5). [`ChatterGovernor`] slows the motion while the force's
//! high-frequency part is above a level and speeds it up again when it is quiet; free motion and
//! smooth walls keep the full speed.
//!
//! Where the wall a step pressed against gives way (a pin passing its junction, a pin over its
//! notch), the force fed forward accelerated the hand and the motion carried it on: a lock 3 pin
//! lifted past its junction after a visual grasp, and a lock 1 pin hit the notch floor at 38 mm/s
//! (a 20 N filtered peak). [`ContactWatch`] sees the measured force along the regulated one fall
//! under half of it; then the motion slows (with its lead bound) and the force loop moves its set
//! point slower, so the force carries the hand across and it lands softly.
//!
//! At a stop (the end of travel, a pin at the bottom of its notch) the set point's lead saturates
//! and the hand pushes with the lead's force plus the regulated one until the stall event fires
//! 0.3–0.6 s later. [`StopRamp`] ramps both down while the hand is blocked.

use serde::{Deserialize, Serialize};

use crate::events::LowPass;

/// Parameters of [`ChatterGovernor`], [`ContactWatch`] and [`StopRamp`] (part of [`crate::AdaptiveGains`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GentleParams {
    /// The level of the applied force's high-frequency part (RMS above the 20 ms filter, N) above
    /// which the motion slows (0: never).
    pub chatter_n: f64,
    /// The slowest the governor goes, as a fraction of the commanded speed.
    pub min_speed_fraction: f64,
    /// How fast the speed fraction falls while chattering and rises while quiet (1/s).
    pub slow_down_rate: f64,
    pub speed_up_rate: f64,
    /// The governor acts from this long into a step (s of motion at the commanded speed).
    pub govern_after_s: f64,
    /// Blocked this long (s) along the motion, the lead and the regulated force are down to
    /// `stop_fraction` of theirs (0 s: no ramp).
    pub stop_ramp_s: f64,
    pub stop_fraction: f64,
    /// Blocked: the hand slower along the motion than this fraction of the commanded speed, from
    /// `stop_after_s` into the step on (a free hand is moving by then; a step that starts at a
    /// stop, a pin already at the bottom of its notch, pushes only that long at full force).
    pub stop_speed_fraction: f64,
    pub stop_after_s: f64,
    /// … and the set point's lead at least this fraction of its bound (the push built up).
    pub stop_lead_fraction: f64,
    /// While the force measured along the regulated one is under half of it (out of contact),
    /// the force loop moves the set point at most this fraction of its speed bound …
    pub approach_fraction: f64,
    /// … and the motion moves at this fraction of its speed, with its lead bound as much.
    pub lost_contact_motion_fraction: f64,
}

impl Default for GentleParams {
    /// Chosen on the Open and full-task tables (ARCHITECTURE.md, "Contact chatter"): governing
    /// from 0.45 s at 0.8 N, 20/s, took the locks' raw std from 1.6–2.6 N to 1.1–1.4 (from 0.3 s
    /// a tighter lock's lift stalled); the contact watch took lock 1's peak from 20 to 8 N. The
    /// ramp is off, because ramping down while the hand is still took away the push a lift after
    /// a visual grasp needed to break away (lock 2's full task 8/10 with it, 10/10 without).
    fn default() -> Self {
        Self {
            chatter_n: 0.8,
            min_speed_fraction: 0.2,
            slow_down_rate: 20.0,
            speed_up_rate: 0.5,
            govern_after_s: 0.45,
            stop_ramp_s: 0.0,
            stop_fraction: 0.2,
            stop_speed_fraction: 0.1,
            stop_after_s: 0.1,
            stop_lead_fraction: 0.3,
            approach_fraction: 0.33,
            lost_contact_motion_fraction: 0.2,
        }
    }
}

/// The high-pass filter's time constant (s): the events' force filter.
const SMOOTH_S: f64 = 0.02;
/// The time constant of the chatter level's mean square (s).
const LEVEL_S: f64 = 0.05;

/// The fraction of the commanded speed to move at; see the module docs.
#[derive(Debug, Clone)]
pub struct ChatterGovernor {
    params: GentleParams,
    smooth: LowPass<f64>,
    mean_square: LowPass<f64>,
    fraction: f64,
}

impl ChatterGovernor {
    pub fn new(params: GentleParams) -> Self {
        Self { params, smooth: LowPass::new(SMOOTH_S), mean_square: LowPass::new(LEVEL_S), fraction: 1.0 }
    }

    /// One period: |applied force| (N) and the period (s); returns the speed fraction.
    pub fn update(&mut self, force: f64, dt: f64) -> f64 {
        let p = self.params;
        let high = force - self.smooth.update(force, dt);
        let level = self.mean_square.update(high * high, dt).sqrt();
        if p.chatter_n > 0.0 {
            if level > p.chatter_n {
                self.fraction -= p.slow_down_rate * dt;
            } else if level < 0.5 * p.chatter_n {
                self.fraction += p.speed_up_rate * dt;
            }
            self.fraction = self.fraction.clamp(p.min_speed_fraction.clamp(0.01, 1.0), 1.0);
        }
        self.fraction
    }

    pub fn fraction(&self) -> f64 {
        self.fraction
    }
}

/// The fraction of the lead and of the regulated force to keep while blocked; see the module docs.
#[derive(Debug, Clone)]
pub struct StopRamp {
    params: GentleParams,
    stopped: bool,
    blocked_s: f64,
}

impl StopRamp {
    pub fn new(params: GentleParams) -> Self {
        Self { params, stopped: false, blocked_s: 0.0 }
    }

    /// One period: whether the hand is at a stop (still under the full push), whether it moves,
    /// and the period (s). A stop lasts until the hand moves (the ramp's lower push must not end
    /// it); then the ramp goes back up as fast as it came down.
    pub fn update(&mut self, at_stop: bool, moving: bool, dt: f64) {
        self.stopped = (self.stopped || at_stop) && !moving;
        self.blocked_s = if self.stopped { self.blocked_s + dt } else { (self.blocked_s - dt).max(0.0) };
        self.blocked_s = self.blocked_s.min(self.params.stop_ramp_s);
    }

    pub fn fraction(&self) -> f64 {
        let p = self.params;
        if p.stop_ramp_s <= 0.0 {
            return 1.0;
        }
        1.0 - (1.0 - p.stop_fraction.clamp(0.0, 1.0)) * (self.blocked_s / p.stop_ramp_s).min(1.0)
    }
}

/// Whether the force measured along the regulated one holds up: out of contact, the force loop's
/// set point and the motion slow down; see the module docs.
#[derive(Debug, Clone)]
pub struct ContactWatch {
    params: GentleParams,
    measured: LowPass<f64>,
    out_of_contact: bool,
}

impl ContactWatch {
    pub fn new(params: GentleParams) -> Self {
        Self { params, measured: LowPass::new(SMOOTH_S), out_of_contact: false }
    }

    /// One period: the force measured along the regulated one as a fraction of it (1 with none
    /// regulated), whether the hand moves along the regulated force, and the period (s). Out of
    /// contact is both: the wall gave way and the hand goes with the force (a loose drawer handle
    /// pressed down does not move, and keeps its motion).
    pub fn update(&mut self, measured_fraction: f64, giving_way: bool, dt: f64) {
        self.out_of_contact = self.measured.update(measured_fraction, dt) < 0.5 && giving_way;
    }

    pub fn out_of_contact(&self) -> bool {
        self.out_of_contact
    }

    /// The fraction of the force loop's speed bound to move the set point at.
    pub fn approach_fraction(&self) -> f64 {
        if self.out_of_contact {
            self.params.approach_fraction.clamp(0.05, 1.0)
        } else {
            1.0
        }
    }

    /// The fraction of the motion's speed and of its lead bound to keep (never 0: a step that
    /// never regains contact still ends by its events or its duration).
    pub fn motion_fraction(&self) -> f64 {
        if self.out_of_contact {
            self.params.lost_contact_motion_fraction.clamp(0.05, 1.0)
        } else {
            1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chatter_slows_the_motion_and_quiet_brings_the_speed_back() {
        let mut g = ChatterGovernor::new(GentleParams::default());
        let dt = 0.001;
        // A steady 5 N: full speed.
        for _ in 0..500 {
            assert_eq!(g.update(5.0, dt), 1.0);
        }
        // ±6 N at 250 Hz: down to the floor within half a second.
        for i in 0..500 {
            g.update(if (i / 2) % 2 == 0 { 11.0 } else { -1.0 }, dt);
        }
        assert!((g.fraction() - 0.2).abs() < 1e-9, "{}", g.fraction());
        // Quiet again: back up at 0.5/s.
        for _ in 0..1000 {
            g.update(5.0, dt);
        }
        assert!(g.fraction() > 0.55 && g.fraction() < 0.75, "{}", g.fraction());
        // A slow change of force (a spring winding up) is not chatter.
        let mut g = ChatterGovernor::new(GentleParams::default());
        for i in 0..2000 {
            g.update(5.0 + 5.0 * (i as f64 * dt), dt);
        }
        assert_eq!(g.fraction(), 1.0);
    }

    #[test]
    fn a_stop_ramps_down_until_the_hand_moves_again() {
        let mut r = StopRamp::new(GentleParams { stop_ramp_s: 0.15, ..GentleParams::default() });
        assert_eq!(r.fraction(), 1.0);
        for _ in 0..75 {
            r.update(true, false, 0.001);
        }
        assert!((r.fraction() - 0.6).abs() < 1e-9, "{}", r.fraction());
        // The lower push no longer reads as a stop, but the hand has not moved: still down.
        for _ in 0..200 {
            r.update(false, false, 0.001);
        }
        assert!((r.fraction() - 0.2).abs() < 1e-9);
        for _ in 0..150 {
            r.update(false, true, 0.001);
        }
        assert!((r.fraction() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn contact_is_lost_when_the_force_falls_and_the_hand_goes_with_it() {
        let mut w = ContactWatch::new(GentleParams::default());
        let dt = 0.001;
        // Pressing with the full force: in contact.
        for _ in 0..100 {
            w.update(1.0, false, dt);
        }
        assert!(!w.out_of_contact() && w.motion_fraction() == 1.0 && w.approach_fraction() == 1.0);
        // No force, but the hand does not move along it (a loose handle): still in contact.
        for _ in 0..100 {
            w.update(0.0, false, dt);
        }
        assert!(!w.out_of_contact());
        // No force and the hand goes with it (the wall gave way): out of contact once the
        // filtered force is under half.
        w.update(1.0, true, dt);
        for _ in 0..100 {
            w.update(0.0, true, dt);
        }
        assert!(w.out_of_contact());
        assert!((w.motion_fraction() - 0.2).abs() < 1e-12 && (w.approach_fraction() - 0.33).abs() < 1e-12);
        // Pressing again: back in contact.
        for _ in 0..100 {
            w.update(1.0, true, dt);
        }
        assert!(!w.out_of_contact());
    }
}
