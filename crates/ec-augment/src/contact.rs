//! Contact augmentation (Algorithm 1 of the paper), its baseline, and running a policy.
//!
//! Algorithm 1, with the grasp of the demonstration established: for each segment i with motion
//! m̂_i, the force hypotheses (m̂_{i+1}, m̂_{i−1}, ĝ) — those that exist, not parallel to m̂_i, not
//! repeated — are applied in turn with no commanded motion; the first under which the hand does
//! not move (judged on the displacement after the play has settled) is f̂_i. Then the adaptive
//! compliant controller (m̂_i, f̂_i) moves on until a contact event: the policy step. Everything
//! drives a [`Plant`] of end-effector states; nothing privileged is reachable from here.

use ec_control::{
    run, AdaptiveCompliant, AdaptiveGains, AdaptiveTask, Direction, EeCommand, EePlant, Event, EventThresholds, Hold, Interrupt, PoseMove, RunError, RunLimits,
};
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::policy::{canonical_grasp_frame, HypothesisTest, Policy, PolicyKind, PolicyStep, Provenance, StepRecord, POLICY_VERSION};
use crate::segment::Segment;

/// Parameters of the augmentation and of the steps it writes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactParams {
    /// Force of a linear hypothesis (N): it must move a free direction clearly within a test.
    pub force_n: f64,
    /// A written step's regulated linear force (N): it only has to keep the hand against the
    /// constraint. Half the test's force halved the chatter against channel walls and the push at
    /// stops (ARCHITECTURE.md, "Contact chatter").
    pub step_force_n: f64,
    /// Torque of an angular hypothesis (N·m).
    pub torque_nm: f64,
    /// Speed of a linear (m/s) and an angular (rad/s) step.
    pub speed: f64,
    pub angular_speed: f64,
    /// A hypothesis test: play is taken up for `test_settle_s`, then `test_s` more are judged.
    pub test_settle_s: f64,
    pub test_s: f64,
    /// Displacement after settling below which the hand "did not move" (m, rad).
    pub still_m: f64,
    pub still_rad: f64,
    /// A step's length limit: `length_factor` × the demonstrated extent, at least the extent
    /// plus `length_margin_m` / `length_margin_rad`.
    pub length_factor: f64,
    pub length_margin_m: f64,
    pub length_margin_rad: f64,
    pub step_timeout_s: f64,
    /// Gravity direction, base frame.
    pub gravity: [f64; 3],
    /// Grip while opening (N). A drawer handle squeezed at 40 N stuck and slipped in the pads as
    /// it turned (one-tick 26 N spikes every 18 ms: raw std 4.4 N); at 20 N 1.8–2.6 N, at 10 N
    /// 1.5 N, but at 10 N a heavier drawer (3 N of friction) stalled in 4 of 10 pulls
    /// (ARCHITECTURE.md, "Contact chatter").
    pub gripper_force: f64,
}

impl Default for ContactParams {
    fn default() -> Self {
        Self {
            force_n: 5.0,
            step_force_n: 2.5,
            torque_nm: 1.0,
            speed: 0.02,
            angular_speed: 0.4,
            test_settle_s: 0.4,
            test_s: 1.0,
            still_m: 0.0015,
            still_rad: 0.03,
            length_factor: 2.0,
            length_margin_m: 0.02,
            length_margin_rad: 0.3,
            step_timeout_s: 15.0,
            gravity: [0.0, 0.0, -1.0],
            gripper_force: 20.0,
        }
    }
}

/// What the robot is doing, for observers (recordings, progress).
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// Testing a force hypothesis of a segment.
    Test { segment: usize, hypothesis: String, direction: Direction },
    /// Going back to where a test started.
    Return { segment: usize },
    /// The adaptive controller of a segment (augmentation) or policy step (execution).
    Step { index: usize },
    /// Holding at the end.
    Hold,
}

/// An observer: called after every period with the plant, the command sent and the phase.
pub type Observer<'a, P> = dyn FnMut(&P, &EeCommand, &Phase) -> Result<(), Interrupt> + 'a;

/// What a demonstration contributes to a policy besides its segments.
#[derive(Debug, Clone)]
pub struct DemoInfo {
    pub path: String,
    pub scene: String,
    pub seed: u64,
    /// TCP pose when the gripper closed (defines the demonstration's canonical grasp frame).
    pub grasp_pose: Isometry3<f64>,
    /// The mechanism's kind (`lock`, `drawer`), where its spec is known.
    pub mechanism: Option<String>,
}

fn same_axis(a: &Direction, b: &Direction, tolerance: f64) -> bool {
    a.is_linear() == b.is_linear() && {
        let angle = a.vector().angle(&b.vector());
        angle < tolerance || angle > std::f64::consts::PI - tolerance
    }
}

/// The hypotheses (m̂_{i+1}, m̂_{i−1}, ĝ) of segment `i`: those that exist, made orthogonal to
/// m̂_i when of the same kind, without ones parallel to m̂_i or repeating an earlier one.
pub fn hypotheses(segments: &[Segment], i: usize, gravity: &Vector3<f64>) -> Vec<(String, Direction)> {
    let motion = segments[i].motion;
    let mut candidates = Vec::new();
    if let Some(next) = segments.get(i + 1) {
        candidates.push(("next_motion".to_string(), next.motion));
    }
    if i > 0 {
        candidates.push(("previous_motion".to_string(), segments[i - 1].motion));
    }
    candidates.push(("gravity".to_string(), Direction::linear(*gravity)));
    let mut out: Vec<(String, Direction)> = Vec::new();
    for (name, h) in candidates {
        if same_axis(&h, &motion, 15f64.to_radians()) {
            continue;
        }
        let h = if h.is_linear() == motion.is_linear() {
            let m = motion.vector();
            let v = h.vector() - m * h.vector().dot(&m);
            if h.is_linear() {
                Direction::linear(v)
            } else {
                Direction::angular(v)
            }
        } else {
            h
        };
        if out.iter().any(|(_, o)| o.is_linear() == h.is_linear() && o.vector().angle(&h.vector()) < 10f64.to_radians()) {
            continue;
        }
        out.push((name, h));
    }
    out
}

fn to_frame(frame: &Isometry3<f64>, d: &Direction) -> Direction {
    d.rotated(&frame.rotation.inverse())
}

fn step_for(segment: &Segment, force: Option<Direction>, frame: &Isometry3<f64>, params: &ContactParams, fallback: bool) -> PolicyStep {
    let linear = segment.motion.is_linear();
    let margin = if linear { params.length_margin_m } else { params.length_margin_rad };
    let magnitude = match &force {
        Some(f) if f.is_linear() => params.step_force_n,
        Some(_) => params.torque_nm,
        None => 0.0,
    };
    PolicyStep {
        controller: Policy::CONTROLLER.into(),
        motion: to_frame(frame, &segment.motion),
        speed: if linear { params.speed } else { params.angular_speed },
        force: force.map(|f| to_frame(frame, &f)),
        force_magnitude: magnitude,
        end_on: vec![Event::ConstraintChange, Event::Stall, Event::LengthLimit],
        thresholds: EventThresholds::default(),
        max_length: (segment.extent * params.length_factor).max(segment.extent + margin),
        max_duration: params.step_timeout_s,
        demonstrated_extent: segment.extent,
        fallback,
    }
}

/// Grip per newton of a step's regulated linear force: a harder push is held harder, as people
/// couple grip to load. A 30 N push held at 20 N made the knob jerk in the fingers and the guard's
/// filtered force overshoot to 34.3 N (40 N of grip: 30.8 N).
const GRIP_PER_NEWTON: f64 = 4.0 / 3.0;

/// The grip for a step: `gripper_force`, or more for a step that pushes harder.
fn grip_for(step: &PolicyStep, gripper_force: f64) -> f64 {
    match step.force {
        Some(f) if f.is_linear() => gripper_force.max(GRIP_PER_NEWTON * step.force_magnitude),
        _ => gripper_force,
    }
}

/// The task of a policy step in the base frame, given the canonical grasp frame of this grasp.
pub fn task_for(step: &PolicyStep, frame: &Isometry3<f64>, gripper_force: f64) -> AdaptiveTask {
    AdaptiveTask {
        motion: Some(step.motion.rotated(&frame.rotation)),
        speed: step.speed,
        force: step.force.map(|f| f.rotated(&frame.rotation)),
        force_magnitude: step.force_magnitude,
        max_length: step.max_length,
        max_duration: step.max_duration,
        thresholds: step.thresholds,
        gripper_width: 0.0,
        gripper_force: grip_for(step, gripper_force),
    }
}

type RunResult<T, E> = std::result::Result<T, RunError<E>>;

fn limits_for(task: &AdaptiveTask, dt: f64) -> RunLimits {
    RunLimits::seconds(task.max_duration + 1.0, dt)
}

/// Applies one hypothesis with no commanded motion and judges it.
fn test_hypothesis<P>(
    plant: &mut P,
    segment: usize,
    name: &str,
    direction: Direction,
    params: &ContactParams,
    gains: &AdaptiveGains,
    observe: &mut Observer<P>,
) -> RunResult<HypothesisTest, P::Error>
where
    P: EePlant,
{
    let start = plant.state().pose;
    let linear = direction.is_linear();
    let magnitude = if linear { params.force_n } else { params.torque_nm };
    let thresholds = EventThresholds {
        settle_s: params.test_settle_s,
        // Clear motion ends the test early (a few times the stillness threshold).
        constraint_change_m: 3.0 * params.still_m,
        constraint_change_rad: 3.0 * params.still_rad,
        ..EventThresholds::default()
    };
    let task = AdaptiveTask {
        motion: None,
        speed: 0.0,
        force: Some(direction),
        force_magnitude: magnitude,
        max_length: f64::INFINITY,
        max_duration: params.test_settle_s + params.test_s,
        thresholds,
        gripper_width: 0.0,
        gripper_force: params.gripper_force,
    };
    let mut controller = AdaptiveCompliant::new(task, *gains);
    let phase = Phase::Test { segment, hypothesis: name.to_string(), direction };
    let axis = direction.vector();
    let t0 = plant.state().time;
    let (mut sum, mut count) = (0.0, 0u32);
    let outcome = run(plant, &mut controller, limits_for(&task, plant.dt()), |p: &P, c: &EeCommand| {
        let s = p.state();
        if s.time - t0 >= params.test_settle_s {
            let block = if linear { 0 } else { 3 };
            sum += s.applied.fixed_rows::<3>(block).dot(&axis);
            count += 1;
        }
        observe(p, c, &phase)
    })?;
    let end = plant.state().pose;
    let reference = controller.monitor().reference().copied().unwrap_or(end);
    let settling = ec_control::events::displacement_along(&start, &reference, linear, &axis);
    let after = ec_control::events::displacement_along(&reference, &end, linear, &axis);
    let still = if linear { params.still_m } else { params.still_rad };
    let valid = outcome.event == Event::Timeout && after.abs() < still;
    if !valid {
        // Back to where the test started, so the next hypothesis starts from the same place.
        let phase = Phase::Return { segment };
        let mut back = PoseMove::new(start, 0.02, 0.0);
        back.gripper_force = params.gripper_force;
        let dt = plant.dt();
        run(plant, &mut back, RunLimits::seconds(5.0, dt), |p: &P, c: &EeCommand| observe(p, c, &phase))?;
        let mut hold = Hold::new(start, 0.3, 0.0, params.gripper_force);
        run(plant, &mut hold, RunLimits::seconds(1.0, dt), |p: &P, c: &EeCommand| observe(p, c, &phase))?;
    }
    Ok(HypothesisTest {
        segment,
        hypothesis: name.to_string(),
        direction,
        magnitude,
        applied: if count > 0 { sum / f64::from(count) } else { 0.0 },
        displacement_settling: settling,
        displacement_after_settling: after,
        ended_by: outcome.event,
        valid,
    })
}

/// Runs the adaptive controller of one step; returns its record.
fn run_step<P>(plant: &mut P, index: usize, task: AdaptiveTask, gains: &AdaptiveGains, observe: &mut Observer<P>) -> RunResult<StepRecord, P::Error>
where
    P: EePlant,
{
    let t0 = plant.state().time;
    let limits = limits_for(&task, plant.dt());
    let mut controller = AdaptiveCompliant::new(task, *gains);
    let phase = Phase::Step { index };
    let outcome = run(plant, &mut controller, limits, |p: &P, c: &EeCommand| observe(p, c, &phase))?;
    Ok(StepRecord {
        segment: index,
        ended_by: outcome.event,
        progress: controller.progress(&plant.state().pose),
        duration_s: plant.state().time - t0,
        peak_force_n: controller.monitor().peak_force,
    })
}

/// Algorithm 1 on a plant holding the demonstrated grasp (see the module docs). Returns the
/// augmented policy, with every hypothesis test in its provenance.
pub fn augment_contact<P>(
    plant: &mut P,
    segments: &[Segment],
    demo: &DemoInfo,
    params: &ContactParams,
    gains: &AdaptiveGains,
    observe: &mut Observer<P>,
) -> RunResult<Policy, P::Error>
where
    P: EePlant,
{
    let frame = canonical_grasp_frame(&plant.state().pose);
    let gravity = Vector3::from(params.gravity);
    let mut provenance = Provenance {
        demonstration: demo.path.clone(),
        scene: demo.scene.clone(),
        seed: demo.seed,
        segments: segments.len(),
        mechanism: demo.mechanism.clone(),
        ..Provenance::default()
    };
    let mut steps = Vec::new();
    for (i, segment) in segments.iter().enumerate() {
        let mut tests = Vec::new();
        let mut chosen = None;
        for (name, h) in hypotheses(segments, i, &gravity) {
            let test = test_hypothesis(plant, i, &name, h, params, gains, observe)?;
            let valid = test.valid;
            tests.push(test);
            if valid {
                chosen = Some((name, h));
                break;
            }
        }
        let fallback = chosen.is_none();
        let (name, force) = match chosen {
            Some((name, h)) => (name, Some(h)),
            None => match tests.iter().min_by(|a, b| a.displacement_after_settling.abs().total_cmp(&b.displacement_after_settling.abs())) {
                Some(least) => (format!("{} (fallback: least motion)", least.hypothesis), Some(least.direction)),
                None => ("none (no hypothesis exists)".to_string(), None),
            },
        };
        let step = step_for(segment, force, &frame, params, fallback);
        let task = task_for(&step, &frame, params.gripper_force);
        let record = run_step(plant, i, task, gains, observe)?;
        provenance.summary.push(format!(
            "segment {}: {} tested {}; chose {name}; moved {:.4} until {}",
            i + 1,
            crate::policy::describe_direction(&segment.motion),
            tests
                .iter()
                .map(|t| format!("{}={} ({:+.4} after settling)", t.hypothesis, if t.valid { "still" } else { "moved" }, t.displacement_after_settling))
                .collect::<Vec<_>>()
                .join(", "),
            record.progress,
            record.ended_by
        ));
        provenance.tests.extend(tests);
        provenance.steps.push(record);
        steps.push(step);
    }
    Ok(Policy { version: POLICY_VERSION, kind: PolicyKind::Augmented, frame: Policy::FRAME.into(), gains: *gains, steps, provenance })
}

/// The baseline ([li23ral]): the same steps with f̂_i = the demonstration's mean applied force
/// direction of segment i, and no interaction.
pub fn baseline_policy(segments: &[Segment], demo: &DemoInfo, params: &ContactParams, gains: &AdaptiveGains) -> Policy {
    let frame = canonical_grasp_frame(&demo.grasp_pose);
    let steps = segments
        .iter()
        .map(|s| {
            let mean = Vector3::from(s.mean_force_direction);
            let force = (mean.norm() > 1e-6).then(|| Direction::linear(mean));
            step_for(s, force, &frame, params, false)
        })
        .collect();
    let provenance = Provenance {
        demonstration: demo.path.clone(),
        scene: demo.scene.clone(),
        seed: demo.seed,
        segments: segments.len(),
        mechanism: demo.mechanism.clone(),
        summary: segments
            .iter()
            .enumerate()
            .map(|(i, s)| {
                format!("segment {}: force direction = demonstrated mean {:?} ({:.2} N)", i + 1, s.mean_force_direction, Vector3::from(s.mean_force).norm())
            })
            .collect(),
        ..Provenance::default()
    };
    Policy { version: POLICY_VERSION, kind: PolicyKind::Demonstration, frame: Policy::FRAME.into(), gains: *gains, steps, provenance }
}

/// How running a policy went.
#[derive(Debug, Clone, Serialize)]
pub struct Execution {
    pub steps: Vec<StepRecord>,
    /// Every step ended on one of its `end_on` events.
    pub completed: bool,
    /// The event that aborted the policy, if one did.
    pub aborted_by: Option<Event>,
}

/// Runs `policy` on a plant holding a grasp: steps in order, each until an event; a step that
/// ends on an event not in its `end_on` aborts. Holds still for `final_hold_s` at the end.
pub fn execute<P>(plant: &mut P, policy: &Policy, gripper_force: f64, final_hold_s: f64, observe: &mut Observer<P>) -> RunResult<Execution, P::Error>
where
    P: EePlant,
{
    execute_held(plant, policy, &Isometry3::identity(), gripper_force, final_hold_s, observe)
}

/// [`execute`] for a hand that holds the part by `held` (TCP frame) off the grasp the policy was
/// demonstrated from: its directions are read in the canonical frame of `TCP · held⁻¹`. A bar
/// held turned about the finger axis (the visual grasp's choice for the joints) still turns
/// about its hinge and pulls along its drawer; read in the turned TCP's frame both tilt with the
/// turn (up to 0.75 rad), and 6 of 20 drawer full tasks ended the handle's turn on a constraint
/// change at 0.3 rad, the handle not released.
pub fn execute_held<P>(
    plant: &mut P,
    policy: &Policy,
    held: &Isometry3<f64>,
    gripper_force: f64,
    final_hold_s: f64,
    observe: &mut Observer<P>,
) -> RunResult<Execution, P::Error>
where
    P: EePlant,
{
    let frame = canonical_grasp_frame(&(plant.state().pose * held.inverse()));
    let mut records = Vec::new();
    let mut aborted_by = None;
    for (i, step) in policy.steps.iter().enumerate() {
        let record = run_step(plant, i, task_for(step, &frame, gripper_force), &policy.gains, observe)?;
        let event = record.ended_by;
        records.push(record);
        if !step.end_on.contains(&event) {
            aborted_by = Some(event);
            break;
        }
    }
    let pose = plant.state().pose;
    let mut hold = Hold::new(pose, final_hold_s, 0.0, gripper_force);
    let dt = plant.dt();
    run(plant, &mut hold, RunLimits::seconds(final_hold_s + 1.0, dt), |p: &P, c: &EeCommand| observe(p, c, &Phase::Hold))?;
    Ok(Execution { completed: aborted_by.is_none(), steps: records, aborted_by })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_harder_push_is_held_harder() {
        let mut step = PolicyStep {
            controller: Policy::CONTROLLER.into(),
            motion: Direction::Linear([0.0, 0.0, 1.0]),
            speed: 0.02,
            force: Some(Direction::Linear([1.0, 0.0, 0.0])),
            force_magnitude: 2.5,
            end_on: vec![Event::Stall],
            thresholds: EventThresholds::default(),
            max_length: 0.05,
            max_duration: 10.0,
            demonstrated_extent: 0.03,
            fallback: false,
        };
        let grip = |step: &PolicyStep| task_for(step, &Isometry3::identity(), 20.0).gripper_force;
        assert_eq!(grip(&step), 20.0);
        step.force_magnitude = 30.0;
        assert!((grip(&step) - 40.0).abs() < 1e-9);
        // A torque is not a load on the grip's friction along the fingers' pads.
        step.force = Some(Direction::Angular([1.0, 0.0, 0.0]));
        step.force_magnitude = 3.0;
        assert_eq!(grip(&step), 20.0);
    }
}
