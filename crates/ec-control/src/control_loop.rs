//! The one control loop: `run(plant, controller)` owns read → compute → check → step.
//!
//! As in libfranka's control callbacks, a controller is called once per period with the latest
//! state and answers either a command or a stop with the event that ended it. The loop never
//! sends a command that is not finite and stops on a timeout of its own.

use std::fmt;

use crate::events::Event;

/// Something that advances one control period per command: the MuJoCo sidecar over IPC (arm
/// torques), the Cartesian adapter over it ([`crate::ArmEndEffector`]), or a test plant.
pub trait Plant {
    type State;
    type Command;
    type Error: std::error::Error + Send + Sync + 'static;
    /// Latest state (after the last step, or the initial state).
    fn state(&self) -> &Self::State;
    /// Applies `command` for one control period and returns the new state.
    fn step(&mut self, command: &Self::Command) -> Result<&Self::State, Self::Error>;
    /// Control period, s.
    fn dt(&self) -> f64;
}

/// What a controller answers each period.
#[derive(Debug, Clone, PartialEq)]
pub enum Control<C> {
    /// Send this command and call again next period.
    Command(C),
    /// Done: the event that ended the controller.
    Stop(Event),
}

/// A controller for states `S` and commands `C`.
pub trait Controller<S, C> {
    fn tick(&mut self, state: &S) -> Control<C>;
}

/// Commands the loop can check before sending.
pub trait CheckedCommand {
    /// Every number is finite.
    fn is_finite(&self) -> bool;
}

/// Limits the loop enforces itself.
#[derive(Debug, Clone, Copy)]
pub struct RunLimits {
    /// Stop with [`Event::Timeout`] after this many periods.
    pub max_ticks: u64,
}

impl RunLimits {
    pub fn seconds(duration: f64, dt: f64) -> Self {
        Self { max_ticks: (duration / dt).ceil().max(1.0) as u64 }
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    pub event: Event,
    /// Periods stepped.
    pub ticks: u64,
}

/// Why a run could not go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Plant(E),
    #[error("the controller produced a non-finite command at tick {tick}; nothing was sent")]
    NonFinite { tick: u64 },
    #[error("stopped by the observer: {0}")]
    Interrupted(Interrupt),
}

/// An observer's reason to stop the loop (a recording failed, the user pressed Ctrl-C).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Interrupt(pub String);

impl fmt::Display for Interrupt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Runs `controller` on `plant` until it stops, the limit is reached, or `observe` (called after
/// every step with the plant and the command just sent) interrupts.
pub fn run<P, C>(
    plant: &mut P,
    controller: &mut C,
    limits: RunLimits,
    mut observe: impl FnMut(&P, &P::Command) -> Result<(), Interrupt>,
) -> Result<RunOutcome, RunError<P::Error>>
where
    P: Plant,
    P::Command: CheckedCommand,
    C: Controller<P::State, P::Command> + ?Sized,
{
    for tick in 0..limits.max_ticks {
        let command = match controller.tick(plant.state()) {
            Control::Command(command) => command,
            Control::Stop(event) => return Ok(RunOutcome { event, ticks: tick }),
        };
        if !command.is_finite() {
            return Err(RunError::NonFinite { tick });
        }
        plant.step(&command).map_err(RunError::Plant)?;
        observe(plant, &command).map_err(RunError::Interrupted)?;
    }
    Ok(RunOutcome { event: Event::Timeout, ticks: limits.max_ticks })
}

/// [`run`] without an observer.
pub fn run_quiet<P, C>(plant: &mut P, controller: &mut C, limits: RunLimits) -> Result<RunOutcome, RunError<P::Error>>
where
    P: Plant,
    P::Command: CheckedCommand,
    C: Controller<P::State, P::Command> + ?Sized,
{
    run(plant, controller, limits, |_, _| Ok(()))
}

impl CheckedCommand for crate::ArmCommand {
    fn is_finite(&self) -> bool {
        self.tau.iter().all(|v| v.is_finite()) && self.gripper_width.is_finite() && self.gripper_force.is_finite()
    }
}
