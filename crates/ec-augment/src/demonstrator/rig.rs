//! What the demonstrator drives and sees: the [`Rig`] (an arm plant that is also an [`Oracle`] of
//! the mechanism's truth and a [`Camera`]), the hand over it, the markers and the [`Observer`],
//! and the loop adapter that lets a strategy watch the truth while it drives the hand.

use ec_control::{
    run, ArmCommand, ArmEndEffector, ArmState, CheckedCommand, Control, Controller, EeCommand, EeState, Hold, Interrupt, JointVector, Plant, RunError,
    RunLimits, RunOutcome,
};
use nalgebra::Isometry3;

/// What kind of mechanism the scene holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MechanismKind {
    #[default]
    None,
    Lock,
    Drawer,
}

impl MechanismKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "mechanism",
            Self::Lock => "lock",
            Self::Drawer => "drawer",
        }
    }
}

/// What the demonstrator knows about the mechanism (the simulator's truth), base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MechanismTruth {
    pub time: f64,
    pub kind: MechanismKind,
    /// Lock [lift, slide] (m); drawer [handle angle (rad), drawer slide (m)].
    pub joint_positions: [f64; 2],
    /// What opening needs of each joint: lock [lift to the junction, slide travel]; drawer
    /// [release angle, drawer travel].
    pub travels: [f64; 2],
    /// The mechanism's base: a lock's slide runs along its x, a drawer pulls along its −x.
    pub base_pose: Isometry3<f64>,
    /// The true grasp pose of the TCP: z along the approach, y along the fingers.
    pub grasp_pose: Isometry3<f64>,
    /// Width of the grasped part between the fingers (m).
    pub grasp_width: f64,
    /// Fraction of the last joint's travel that counts as open.
    pub open_fraction: f64,
    /// Bit 0: the left finger touches the part; bit 1: the right finger does.
    pub finger_contacts: u32,
    /// A lock's notch at the end of its slide (m; 0: none).
    pub notch_depth: f64,
}

impl Default for MechanismTruth {
    fn default() -> Self {
        Self {
            time: 0.0,
            kind: MechanismKind::None,
            joint_positions: [0.0; 2],
            travels: [0.0; 2],
            base_pose: Isometry3::identity(),
            grasp_pose: Isometry3::identity(),
            grasp_width: 0.0,
            open_fraction: 1.0,
            finger_contacts: 0,
            notch_depth: 0.0,
        }
    }
}

/// How far into its notch a lock's pin must have dropped to count as locked open: most of the way
/// (a pin resting on the notch floor is at the whole depth, less play).
pub const NOTCH_DROP_FRACTION: f64 = 0.75;

impl MechanismTruth {
    /// Both fingers touch the knob or handle.
    pub fn grasped(&self) -> bool {
        self.finger_contacts & 3 == 3
    }

    /// The last joint has moved at least `open_fraction` of its travel, and a lock with a notch
    /// has its pin in the notch.
    pub fn opened(&self) -> bool {
        self.slid() && self.in_notch()
    }

    /// The last joint has moved at least `open_fraction` of its travel.
    pub fn slid(&self) -> bool {
        self.kind != MechanismKind::None && self.joint_positions[1] >= self.open_fraction * self.travels[1]
    }

    /// A lock's pin has dropped at least [`NOTCH_DROP_FRACTION`] of its notch's depth below the
    /// channel (true where there is no notch).
    pub fn in_notch(&self) -> bool {
        self.kind != MechanismKind::Lock || self.notch_depth <= 0.0 || self.joint_positions[0] <= self.travels[0] - NOTCH_DROP_FRACTION * self.notch_depth
    }

    /// Progress of the last joint, 0 (closed) to 1 (full travel).
    pub fn progress(&self) -> f64 {
        if self.travels[1] > 0.0 {
            self.joint_positions[1] / self.travels[1]
        } else {
            0.0
        }
    }
}

/// The privileged view of the world: the truth after the latest step.
pub trait Oracle {
    fn truth(&self) -> MechanismTruth;
    /// Makes [`Self::truth`] current without a step, for an oracle that does not fetch it with
    /// every step; the demonstrator calls it before it decides on the truth. (An oracle that
    /// cannot reports it with its next step.)
    fn refresh_truth(&mut self) {}
}

/// The wrist camera's trigger.
pub trait Camera {
    /// Capture `frames` images evenly over the next `ticks` steps (every `ticks / frames`-th step,
    /// from the next one); zero frames captures none.
    fn capture_evenly(&mut self, ticks: u64, frames: u32);
}

/// What the demonstrator drives: an arm plant with an oracle and a camera.
pub trait Rig: Plant<State = ArmState, Command = ArmCommand> + Oracle + Camera {}

impl<T: Plant<State = ArmState, Command = ArmCommand> + Oracle + Camera> Rig for T {}

/// The hand the demonstrator moves: the Cartesian adapter over a rig.
pub type Hand<'m, R> = ArmEndEffector<'m, R>;

/// The moments of a demonstration a recording marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// The demonstration begins: the approach from its start pose (setting up is over).
    ApproachStart,
    /// The gripper closed on the part; the opening follows.
    GraspClosed,
    /// The mechanism is open.
    OpeningDone,
}

impl Marker {
    pub fn name(self) -> &'static str {
        match self {
            Self::ApproachStart => "approach_start",
            Self::GraspClosed => "grasp_closed",
            Self::OpeningDone => "opening_done",
        }
    }
}

/// Told about every Cartesian step (after it) and every marker; an error stops the demonstrator.
pub trait Observer<H> {
    fn step(&mut self, hand: &H, command: &EeCommand) -> Result<(), Interrupt>;
    fn marker(&mut self, hand: &H, marker: Marker) -> Result<(), Interrupt>;
}

/// Why the demonstrator stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemonstratorError<E: std::error::Error + 'static> {
    #[error("there is no mechanism to demonstrate")]
    NoMechanism,
    #[error("did not grasp the {} (finger contacts {contacts:#b})", kind.name())]
    NotGrasped { kind: MechanismKind, contacts: u32 },
    #[error(transparent)]
    Run(#[from] RunError<E>),
}

pub type DemoResult<T, E> = Result<T, DemonstratorError<E>>;

/// The demonstrator's state each tick: the hand's and the truth.
#[derive(Debug, Clone, Copy)]
pub struct DemoState {
    pub ee: EeState,
    pub truth: MechanismTruth,
}

/// The demonstrator's command: the hand's, and (if any) a new nullspace posture to steer the
/// arm's redundancy toward (the planned configurations through a handle's turn and a pull).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoCommand {
    pub ee: EeCommand,
    pub posture: Option<JointVector>,
}

impl CheckedCommand for DemoCommand {
    fn is_finite(&self) -> bool {
        self.ee.is_finite() && self.posture.is_none_or(|q| q.iter().all(|v| v.is_finite()))
    }
}

/// A [`Plant`] of [`DemoState`]s over the hand: the demonstrator's controllers see the truth.
pub struct Sensed<'h, 'm, R> {
    hand: &'h mut Hand<'m, R>,
    state: DemoState,
}

impl<'h, 'm, R: Rig> Sensed<'h, 'm, R> {
    pub fn new(hand: &'h mut Hand<'m, R>) -> Self {
        let state = DemoState { ee: *hand.state(), truth: hand.inner().truth() };
        Self { hand, state }
    }

    pub fn hand(&self) -> &Hand<'m, R> {
        self.hand
    }
}

impl<R: Rig> Plant for Sensed<'_, '_, R> {
    type State = DemoState;
    type Command = DemoCommand;
    type Error = R::Error;

    fn state(&self) -> &DemoState {
        &self.state
    }

    fn step(&mut self, command: &DemoCommand) -> Result<&DemoState, R::Error> {
        if let Some(q) = command.posture {
            self.hand.set_posture(q);
        }
        let ee = *self.hand.step(&command.ee)?;
        self.state = DemoState { ee, truth: self.hand.inner().truth() };
        Ok(&self.state)
    }

    fn dt(&self) -> f64 {
        self.hand.dt()
    }
}

/// An end-effector controller run on [`DemoState`]s.
pub struct OnHand<C>(pub C);

impl<C: Controller<EeState, EeCommand>> Controller<DemoState, DemoCommand> for OnHand<C> {
    fn tick(&mut self, state: &DemoState) -> Control<DemoCommand> {
        match self.0.tick(&state.ee) {
            Control::Command(ee) => Control::Command(DemoCommand { ee, posture: None }),
            Control::Stop(event) => Control::Stop(event),
        }
    }
}

/// Runs `controller` on the hand for at most `seconds` (whole ticks, rounded down).
pub(crate) fn drive<'m, R: Rig, C: Controller<DemoState, DemoCommand>>(
    hand: &mut Hand<'m, R>,
    controller: &mut C,
    seconds: f64,
    observer: &mut dyn Observer<Hand<'m, R>>,
) -> Result<RunOutcome, RunError<R::Error>> {
    let limits = RunLimits { max_ticks: ((seconds / hand.dt()) as u64).max(1) };
    let mut plant = Sensed::new(hand);
    run(&mut plant, controller, limits, |p, c| observer.step(p.hand(), &c.ee))
}

/// Holds `pose` for `seconds` with the gripper at `width`, `force`.
pub(crate) fn hold<'m, R: Rig>(
    hand: &mut Hand<'m, R>,
    pose: &Isometry3<f64>,
    seconds: f64,
    width: f64,
    force: f64,
    observer: &mut dyn Observer<Hand<'m, R>>,
) -> Result<(), RunError<R::Error>> {
    drive(hand, &mut OnHand(Hold::new(*pose, seconds, width, force)), seconds + 1.0, observer).map(|_| ())
}
