//! Driving the camera funnel: a pose move to its first point, then one set-point leg per point,
//! each ending with a look on its last step, so frame `i` is rendered exactly at point `i`.

use ec_control::{run, EePlant, Eye, FollowSetpoint, Interrupt, Look, PoseMove, RunError, RunLimits};
use nalgebra::Vector6;

use super::funnel::FunnelPoint;

/// The speed of the move to the funnel's first point (m/s) and the time it may take (s).
const TO_START_SPEED: f64 = 0.25;
const TO_START_S: f64 = 30.0;
/// The gripper force held while capturing (N); the fingers stay open.
const HOLD_FORCE: f64 = 20.0;

/// What watches the funnel.
pub trait FunnelObserver<P> {
    /// After every step: `leg` is the point being approached, `None` on the way to the start.
    fn step(&mut self, plant: &P, leg: Option<usize>) -> Result<(), Interrupt>;
    /// The look at point `index`.
    fn look(&mut self, plant: &P, index: usize, look: Look) -> Result<(), Interrupt>;
}

/// Why the funnel stopped before its last point.
#[derive(Debug, thiserror::Error)]
pub enum FunnelError<E: std::error::Error + 'static> {
    #[error("moving to the funnel's start: {0}")]
    ToStart(RunError<E>),
    #[error("capturing funnel frame {index}: {source}")]
    Leg { index: usize, source: RunError<E> },
    #[error("capturing funnel frame {index}: a requested look rendered no frame")]
    NoFrame { index: usize },
}

/// Moves along `points` with the fingers `opening` apart, a look at each.
pub fn drive_funnel<P, O>(plant: &mut P, points: &[FunnelPoint], opening: f64, observer: &mut O) -> Result<(), FunnelError<P::Error>>
where
    P: EePlant + Eye,
    O: FunnelObserver<P>,
{
    let Some(first) = points.first() else { return Ok(()) };
    let dt = plant.dt();
    let mut to_start = PoseMove::new(first.tcp, TO_START_SPEED, opening);
    run(plant, &mut to_start, RunLimits::seconds(TO_START_S, dt), |p, _| observer.step(p, None)).map_err(FunnelError::ToStart)?;
    let (mut previous, mut previous_time) = (first.tcp, first.time);
    for (index, point) in points.iter().enumerate() {
        let duration = (point.time - previous_time).max(dt);
        let (from, to) = (previous, point.tcp);
        let mut leg = FollowSetpoint::new(duration, opening, HOLD_FORCE, move |t: f64| {
            let s = (t / duration).clamp(0.0, 1.0);
            (from.lerp_slerp(&to, s), Vector6::zeros())
        });
        let ticks = ((duration / dt).round() as u64).max(1);
        let leg_error = |source| FunnelError::Leg { index, source };
        if ticks > 1 {
            run(plant, &mut leg, RunLimits { max_ticks: ticks - 1 }, |p, _| observer.step(p, Some(index))).map_err(leg_error)?;
        }
        plant.request_look(false);
        run(plant, &mut leg, RunLimits { max_ticks: 1 }, |p, _| observer.step(p, Some(index))).map_err(leg_error)?;
        let look = plant.take_look().ok_or(FunnelError::NoFrame { index })?;
        previous = point.tcp;
        previous_time = point.time;
        observer.look(plant, index, look).map_err(|i| FunnelError::Leg { index, source: RunError::Interrupted(i) })?;
    }
    Ok(())
}
