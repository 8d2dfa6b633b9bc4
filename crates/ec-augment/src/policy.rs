//! The EC policy: a versioned, human-readable JSON file.
//!
//! A policy is a sequence of adaptive compliant controllers (the contact part of the paper's
//! EC-exploitation sequence). Each step has a motion direction, a force direction and magnitude,
//! the events that end it (with their thresholds) and a length limit. Directions live in the
//! canonical grasp frame ([`canonical_grasp_frame`]), so a policy transfers to a mechanism placed
//! and rotated elsewhere; steps end on contact events, the demonstrated lengths are only limits.

use std::path::Path;

use ec_control::limits::within;
use ec_control::{AdaptiveGains, Direction, Event, EventThresholds, LimitError, RuntimeLimits, RUNTIME_LIMITS};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The policy file format this build reads and writes.
pub const POLICY_VERSION: u32 = 1;

/// How the force directions were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    /// By interaction: Algorithm 1 of the paper.
    Augmented,
    /// The baseline ([li23ral]): the demonstration's mean force direction of each segment.
    Demonstration,
}

impl PolicyKind {
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Augmented => "augmented",
            PolicyKind::Demonstration => "demonstration",
        }
    }
}

/// One adaptive compliant controller of the sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyStep {
    /// The controller template; only `adaptive_compliant` exists.
    pub controller: String,
    /// Motion direction, canonical grasp frame.
    pub motion: Direction,
    /// m/s (linear) or rad/s (angular).
    pub speed: f64,
    /// Force direction, canonical grasp frame (none: compliant without a regulated force).
    pub force: Option<Direction>,
    /// N (linear force) or N·m (torque).
    pub force_magnitude: f64,
    /// Events that end the step and hand over to the next one; any other event aborts the policy.
    pub end_on: Vec<Event>,
    pub thresholds: EventThresholds,
    /// Stop after this much motion (m or rad): a limit, not the goal.
    pub max_length: f64,
    /// Stop after this long (s).
    pub max_duration: f64,
    /// What the demonstration showed for this segment (m or rad).
    pub demonstrated_extent: f64,
    /// No force hypothesis was valid: the least-moving one was used (see the provenance).
    #[serde(default)]
    pub fallback: bool,
}

/// One force-direction hypothesis tested by interaction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HypothesisTest {
    pub segment: usize,
    /// `next_motion`, `previous_motion` or `gravity`.
    pub hypothesis: String,
    /// Base frame.
    pub direction: Direction,
    /// Force (N) or torque (N·m) commanded.
    pub magnitude: f64,
    /// Mean applied force/torque along the direction over the judged window.
    pub applied: f64,
    /// Displacement along the direction while the play was taken up (m or rad) …
    pub displacement_settling: f64,
    /// … and after settling, which is what is judged (m or rad).
    pub displacement_after_settling: f64,
    /// The event that ended the test (`timeout` = held for the whole test).
    pub ended_by: Event,
    pub valid: bool,
}

/// What happened when a step's controller moved to the next segment during augmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepRecord {
    pub segment: usize,
    pub ended_by: Event,
    /// Progress along the motion (m or rad).
    pub progress: f64,
    pub duration_s: f64,
    pub peak_force_n: f64,
}

/// Where a policy came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    pub demonstration: String,
    pub scene: String,
    pub seed: u64,
    pub segments: usize,
    #[serde(default)]
    pub tests: Vec<HypothesisTest>,
    #[serde(default)]
    pub steps: Vec<StepRecord>,
    /// One line per step: which hypothesis was chosen and why.
    #[serde(default)]
    pub summary: Vec<String>,
    #[serde(default)]
    pub augmentation_record: Option<String>,
    /// The kind of mechanism the demonstration opened (`lock`, `drawer`: its spec's `kind`); a
    /// policy is refused on another kind. Absent in files written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mechanism: Option<String>,
}

/// The whole policy file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Policy {
    pub version: u32,
    pub kind: PolicyKind,
    /// The frame directions are expressed in; only `canonical_grasp` exists.
    pub frame: String,
    pub gains: AdaptiveGains,
    pub steps: Vec<PolicyStep>,
    pub provenance: Provenance,
}

/// A motion of the hand with the grasped part: along or about `direction` (canonical grasp frame)
/// by `extent` (m or rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedMotion {
    pub direction: Direction,
    pub extent: f64,
}

impl PlannedMotion {
    /// The TCP poses (base frame) a hand grasping at `grasp` passes through when it makes
    /// `motions` in turn, one pose after each, read in `frame` (the canonical frame of the part's
    /// grasp, base frame); a turn pivots about that frame's origin as it has moved so far.
    pub fn poses_after(motions: &[PlannedMotion], frame: &Isometry3<f64>, grasp: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
        let (mut pose, mut pivot) = (*grasp, Translation3::from(frame.translation.vector));
        motions
            .iter()
            .map(|m| {
                let axis = frame.rotation * m.direction.vector();
                let motion = if m.direction.is_linear() {
                    Isometry3::from(Translation3::from(axis * m.extent))
                } else {
                    pivot * UnitQuaternion::from_scaled_axis(axis * m.extent) * pivot.inverse()
                };
                pose = motion * pose;
                pivot = Translation3::from((motion * Point3::from(pivot.vector)).coords);
                pose
            })
            .collect()
    }
}

/// Why a policy file cannot be used; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("cannot read policy {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("cannot write policy {path}: {source}")]
    Write { path: String, source: std::io::Error },
    #[error("{path}: not a policy file: {message}")]
    Malformed { path: String, message: String },
    #[error("{path}: policy version {found} is not supported (this build reads version {POLICY_VERSION})")]
    Version { path: String, found: u64 },
    #[error("{path}: {field}: {message}")]
    Invalid { path: String, field: String, message: String },
}

impl Policy {
    pub const FRAME: &'static str = "canonical_grasp";
    pub const CONTROLLER: &'static str = "adaptive_compliant";

    /// What the steps do with the part after the grasp, each as far as the demonstration went:
    /// for a grasp the arm can hold through the whole opening. (Judged 1.15 or 1.3 times as far,
    /// for a drawer that pulls farther than the demonstrated one: drawer 2's full task, n = 50,
    /// 40 → 43 opened, but the held-out drawers 34 → 32 of 40; ARCHITECTURE.md, "Following a moving
    /// part".)
    pub fn planned_motions(&self) -> Vec<PlannedMotion> {
        self.steps.iter().map(|s| PlannedMotion { direction: s.motion, extent: s.demonstrated_extent }).collect()
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a policy serialises")
    }

    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        let write = |source| PolicyError::Write { path: path.display().to_string(), source };
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, self.to_json() + "\n").map_err(write)?;
        std::fs::rename(&tmp, path).map_err(write)
    }

    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let text = std::fs::read_to_string(path).map_err(|source| PolicyError::Read { path: path.display().to_string(), source })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates; `path` only names the source in errors.
    pub fn parse(text: &str, path: &str) -> Result<Self, PolicyError> {
        let malformed = |message: String| PolicyError::Malformed { path: path.into(), message };
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| malformed(e.to_string()))?;
        let version = value.get("version").and_then(|v| v.as_u64()).ok_or_else(|| malformed("missing integer field 'version'".into()))?;
        if version != u64::from(POLICY_VERSION) {
            return Err(PolicyError::Version { path: path.into(), found: version });
        }
        if let Some(kind) = value.get("kind").and_then(|k| k.as_str()) {
            if !["augmented", "demonstration"].contains(&kind) {
                return Err(PolicyError::Invalid {
                    path: path.into(),
                    field: "kind".into(),
                    message: format!("unknown kind '{kind}' (expected 'augmented' or 'demonstration')"),
                });
            }
        }
        let policy: Policy = serde_json::from_value(value).map_err(|e| malformed(e.to_string()))?;
        policy.validate(path)?;
        Ok(policy)
    }

    fn validate(&self, path: &str) -> Result<(), PolicyError> {
        let invalid = |field: String, message: String| Err(PolicyError::Invalid { path: path.into(), field, message });
        if self.frame != Self::FRAME {
            return invalid("frame".into(), format!("unknown frame '{}' (expected '{}')", self.frame, Self::FRAME));
        }
        if self.steps.is_empty() {
            return invalid("steps".into(), "a policy needs at least one step".into());
        }
        let beyond = |prefix: &str, e: LimitError| PolicyError::Invalid { path: path.into(), field: format!("{prefix}{}", e.field), message: e.reason() };
        self.gains.check_within_bounds().map_err(|e| beyond("gains.", e))?;
        for (i, step) in self.steps.iter().enumerate() {
            let field = |name: &str| format!("steps[{i}].{name}");
            if step.controller != Self::CONTROLLER {
                return invalid(field("controller"), format!("unknown controller '{}' (expected '{}')", step.controller, Self::CONTROLLER));
            }
            let unit = |d: &Direction| (d.vector().norm() - 1.0).abs() < 1e-3;
            if !unit(&step.motion) {
                return invalid(field("motion"), format!("must be a unit vector, got {:?}", step.motion.vector().as_slice()));
            }
            if let Some(f) = &step.force {
                if !unit(f) {
                    return invalid(field("force"), format!("must be a unit vector, got {:?}", f.vector().as_slice()));
                }
            }
            for (name, v) in [("speed", step.speed), ("max_length", step.max_length), ("max_duration", step.max_duration)] {
                if !(v.is_finite() && v > 0.0) {
                    return invalid(field(name), format!("must be a positive number, got {v}"));
                }
            }
            if !(step.force_magnitude.is_finite() && step.force_magnitude >= 0.0) {
                return invalid(field("force_magnitude"), format!("must be >= 0, got {}", step.force_magnitude));
            }
            if step.end_on.is_empty() {
                return invalid(field("end_on"), "needs at least one event".into());
            }
            if step.end_on.contains(&Event::ForceLimit) {
                return invalid(field("end_on"), "'force_limit' is the runtime's safety stop: it aborts a policy and cannot end a step".into());
            }
            let step_field = format!("steps[{i}].");
            RUNTIME_LIMITS
                .check_step(step.motion.is_linear(), step.speed, step.force.is_none_or(|f| f.is_linear()), step.force_magnitude)
                .map_err(|e| beyond(&step_field, e))?;
            check_thresholds(&step.thresholds, &RUNTIME_LIMITS).map_err(|e| beyond(&step_field, e))?;
        }
        Ok(())
    }

    /// A readable summary (`ec policy show`).
    pub fn describe(&self) -> String {
        let mut out = format!(
            "{} policy (version {}), {} steps, directions in the {} frame\nfrom {} (scene {}, seed {})\n",
            self.kind.name(),
            self.version,
            self.steps.len(),
            self.frame,
            self.provenance.demonstration,
            self.provenance.scene,
            self.provenance.seed
        );
        for (i, s) in self.steps.iter().enumerate() {
            let unit = if s.motion.is_linear() { "m" } else { "rad" };
            let force = match &s.force {
                Some(f) => format!("{} {:.1} {}", describe_direction(f), s.force_magnitude, if f.is_linear() { "N" } else { "N·m" }),
                None => "none".into(),
            };
            out += &format!(
                "  {}. move {} at {:.3} {unit}/s, force {force}; ends on {}; limit {:.3} {unit} (demonstrated {:.3}){}\n",
                i + 1,
                describe_direction(&s.motion),
                s.speed,
                s.end_on.iter().map(|e| e.name()).collect::<Vec<_>>().join("|"),
                s.max_length,
                s.demonstrated_extent,
                if s.fallback { "  [FALLBACK: no hypothesis held still]" } else { "" }
            );
        }
        if !self.provenance.summary.is_empty() {
            out += "augmentation:\n";
            for line in &self.provenance.summary {
                out += &format!("  {line}\n");
            }
        }
        out
    }
}

/// "linear [+0.00, +1.00, +0.00]" / "angular [...]".
pub fn describe_direction(d: &Direction) -> String {
    let v = d.vector();
    format!("{} [{:+.2}, {:+.2}, {:+.2}]", if d.is_linear() { "linear" } else { "angular" }, v.x, v.y, v.z)
}

/// The canonical one of the two grasp frames a parallel gripper cannot tell apart (the grasp
/// and the same grasp turned by π about the approach axis z), chosen without privileged data:
/// if the finger axis y is tilted more than ~17° from horizontal, the frame whose y points up;
/// otherwise the frame whose y points to the robot's right, `r̂ × ẑ` with r̂ the horizontal
/// direction from the robot's base to the grasp. Mechanisms placed facing the robot within ±60°
/// (the scenes do so) therefore get the same canonical frame as in the demonstration.
pub fn canonical_grasp_frame(tcp: &Isometry3<f64>) -> Isometry3<f64> {
    let flipped = Isometry3::from_parts(tcp.translation, ec_control::half_turn::half_turned(&tcp.rotation));
    let y = tcp.rotation * Vector3::y();
    let keep = if y.z.abs() > 0.3 {
        y.z > 0.0
    } else {
        let radial = Vector3::new(tcp.translation.x, tcp.translation.y, 0.0);
        let radial = if radial.norm() > 1e-6 { radial.normalize() } else { Vector3::x() };
        y.dot(&radial.cross(&Vector3::z())) >= 0.0
    };
    if keep {
        *tcp
    } else {
        flipped
    }
}

/// A step's event thresholds within `limits` (and its contact watch's levels): a file may only
/// lower the safety ones.
fn check_thresholds(t: &EventThresholds, limits: &RuntimeLimits) -> Result<(), LimitError> {
    within("thresholds.force_limit_n", t.force_limit_n, limits.force_n, "N", false)?;
    within("thresholds.torque_limit_nm", t.torque_limit_nm, limits.torque_nm, "N·m", false)?;
    for (name, value) in [
        ("thresholds.force_filter_s", t.force_filter_s),
        ("thresholds.min_duration_s", t.min_duration_s),
        ("thresholds.settle_s", t.settle_s),
        ("thresholds.stall_window_s", t.stall_window_s),
    ] {
        within(name, value, 10.0, "s", true)?;
    }
    if let Some(c) = &t.contact {
        within("thresholds.contact.gain_n", c.gain_n, limits.force_n, "N", true)?;
        within("thresholds.contact.lose_n", c.lose_n, limits.force_n, "N", true)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_symmetric_grasps_give_one_canonical_frame() {
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        for yaw in [-1.0, -0.3, 0.0, 0.4, 1.2] {
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * down;
            let a = Isometry3::from_parts(Translation3::new(0.5, 0.1, 0.1), r);
            let b = a * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
            let (ca, cb) = (canonical_grasp_frame(&a), canonical_grasp_frame(&b));
            assert!(ca.rotation.angle_to(&cb.rotation) < 1e-9, "yaw {yaw}");
        }
        // A horizontal approach with a vertical finger axis: y up wins.
        let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let a = Isometry3::from_parts(Translation3::new(0.6, 0.0, 0.25), r);
        let c = canonical_grasp_frame(&a);
        assert!((c.rotation * Vector3::y()).z >= 0.0);
    }

    #[test]
    fn a_planned_turn_pivots_about_the_parts_grasp_and_a_pull_follows_its_axis() {
        // A level grasp facing +x at a handle; the hand holds it 1 cm off the axis, turned.
        let level = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let frame = Isometry3::from_parts(Translation3::new(0.6, 0.05, 0.26), level);
        let grasp = frame * Isometry3::from_parts(Translation3::new(0.01, 0.0, 0.0), UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.45));
        let motions = [
            PlannedMotion { direction: Direction::angular(-Vector3::z()), extent: 1.0 },
            PlannedMotion { direction: Direction::linear(-Vector3::z()), extent: 0.17 },
        ];
        let poses = PlannedMotion::poses_after(&motions, &frame, &grasp);
        assert_eq!(poses.len(), 2);
        let pivot = frame.translation.vector;
        // The turn: 1 rad about the frame's −z (base −x) through its origin; the hand keeps its
        // distance to the axis and its hold on the part.
        let turn = UnitQuaternion::from_scaled_axis(frame.rotation * -Vector3::z());
        assert!((turn.angle() - 1.0).abs() < 1e-12);
        assert!(((poses[0].translation.vector - pivot).norm() - 0.01).abs() < 1e-12);
        assert!((poses[0].rotation.angle_to(&(turn * grasp.rotation))).abs() < 1e-12);
        assert!((poses[0].translation.vector - (pivot + turn * (grasp.translation.vector - pivot))).norm() < 1e-12);
        // The pull: 0.17 m along base −x, the turned hand carried along.
        let pulled = poses[1].translation.vector - poses[0].translation.vector;
        assert!((pulled - Vector3::new(-0.17, 0.0, 0.0)).norm() < 1e-12, "{pulled:?}");
        assert!(poses[1].rotation.angle_to(&poses[0].rotation) < 1e-12);
    }
}
