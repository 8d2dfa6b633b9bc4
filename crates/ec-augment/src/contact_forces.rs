//! How gently a policy opened: the applied force's figures per policy step. The filtered force
//! (the events' low-pass, [`ec_control::EventThresholds::force_filter_s`]) gives each step's 95th
//! percentile and the run's peak; the raw force's standard deviation after each step's first
//! [`SETTLE_S`] measures chatter against the walls (the step's start, where the force builds up,
//! is left out).

use ec_control::events::LowPass;
use ec_control::EventThresholds;
use serde::{Deserialize, Serialize};

use crate::contact::Phase;

/// The start of a step left out of its raw-force deviation (s).
pub const SETTLE_S: f64 = 0.3;

/// One policy step's figures (N).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepForces {
    pub step: usize,
    pub duration_s: f64,
    pub filtered_p95_n: f64,
    pub filtered_peak_n: f64,
    /// None when the step ended within [`SETTLE_S`].
    pub raw_std_n: Option<f64>,
}

/// A run's figures (N): the worst step's 95th percentile, the peak, the worst step's deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceFigures {
    pub filtered_p95_n: f64,
    pub filtered_peak_n: f64,
    pub raw_std_n: Option<f64>,
    pub steps: Vec<StepForces>,
}

#[derive(Debug, Default)]
struct StepSamples {
    step: usize,
    start: f64,
    end: f64,
    filtered: Vec<f64>,
    /// Welford's running mean and sum of squared deviations of the raw force after the settle.
    count: u64,
    mean: f64,
    m2: f64,
}

/// Collects [`ForceFigures`] from the applied force of every control period.
#[derive(Debug)]
pub struct ContactForces {
    filter: LowPass<f64>,
    last_time: Option<f64>,
    steps: Vec<StepSamples>,
}

impl Default for ContactForces {
    fn default() -> Self {
        Self { filter: LowPass::new(EventThresholds::default().force_filter_s), last_time: None, steps: Vec::new() }
    }
}

impl ContactForces {
    /// One period: the policy's phase, the time (s) and |applied force| (N). The filter runs
    /// through holds too; only the steps are counted.
    pub fn update(&mut self, phase: &Phase, time: f64, applied_force: f64) {
        let dt = self.last_time.map_or(0.0, |t| (time - t).max(0.0));
        self.last_time = Some(time);
        let filtered = self.filter.update(applied_force, dt);
        let Phase::Step { index } = phase else { return };
        if self.steps.last().is_none_or(|s| s.step != *index) {
            self.steps.push(StepSamples { step: *index, start: time, end: time, ..StepSamples::default() });
        }
        let Some(s) = self.steps.last_mut() else { return };
        s.end = time;
        s.filtered.push(filtered);
        if time - s.start >= SETTLE_S {
            s.count += 1;
            let delta = applied_force - s.mean;
            s.mean += delta / s.count as f64;
            s.m2 += delta * (applied_force - s.mean);
        }
    }

    pub fn figures(&self) -> ForceFigures {
        let steps: Vec<StepForces> = self
            .steps
            .iter()
            .map(|s| {
                let mut sorted = s.filtered.clone();
                sorted.sort_by(f64::total_cmp);
                let p95 = sorted.get(((sorted.len() as f64 * 0.95).ceil() as usize).saturating_sub(1)).copied().unwrap_or(0.0);
                StepForces {
                    step: s.step,
                    duration_s: s.end - s.start,
                    filtered_p95_n: p95,
                    filtered_peak_n: sorted.last().copied().unwrap_or(0.0),
                    raw_std_n: (s.count > 1).then(|| (s.m2 / s.count as f64).sqrt()),
                }
            })
            .collect();
        ForceFigures {
            filtered_p95_n: steps.iter().map(|s| s.filtered_p95_n).fold(0.0, f64::max),
            filtered_peak_n: steps.iter().map(|s| s.filtered_peak_n).fold(0.0, f64::max),
            raw_std_n: steps.iter().filter_map(|s| s.raw_std_n).reduce(f64::max),
            steps,
        }
    }
}

/// Figures over a set of runs (a table's cell, N): the worst run's and the median run's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceSpread {
    pub runs: usize,
    pub filtered_p95_n: [f64; 2],
    pub filtered_peak_n: [f64; 2],
    pub raw_std_n: [f64; 2],
}

impl ForceSpread {
    /// `[worst, median]` of each figure over `runs`; None without runs.
    pub fn of<'a>(runs: impl IntoIterator<Item = &'a ForceFigures>) -> Option<Self> {
        let runs: Vec<&ForceFigures> = runs.into_iter().collect();
        let spread = |values: Vec<f64>| {
            let mut v = values;
            v.sort_by(f64::total_cmp);
            [v.last().copied().unwrap_or(0.0), v.get(v.len() / 2).copied().unwrap_or(0.0)]
        };
        (!runs.is_empty()).then(|| Self {
            runs: runs.len(),
            filtered_p95_n: spread(runs.iter().map(|r| r.filtered_p95_n).collect()),
            filtered_peak_n: spread(runs.iter().map(|r| r.filtered_peak_n).collect()),
            raw_std_n: spread(runs.iter().filter_map(|r| r.raw_std_n).collect()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chatter_shows_in_the_raw_deviation_and_a_spike_in_the_peak() {
        let mut c = ContactForces::default();
        let dt = 0.001;
        // Step 0: a steady 5 N; step 1: 5 N with ±4 N chatter at 250 Hz and a 40 N spike lasting 1 ms.
        for i in 0..1000 {
            c.update(&Phase::Step { index: 0 }, i as f64 * dt, 5.0);
        }
        for i in 1000..2000 {
            let chatter = if (i / 2) % 2 == 0 { 4.0 } else { -4.0 };
            let f = if i == 1500 { 40.0 } else { 5.0 + chatter };
            c.update(&Phase::Step { index: 1 }, i as f64 * dt, f);
        }
        c.update(&Phase::Hold, 2.0, 100.0);
        let f = c.figures();
        assert_eq!(f.steps.len(), 2);
        assert!(f.steps[0].raw_std_n.unwrap() < 1e-9);
        assert!((f.steps[0].filtered_p95_n - 5.0).abs() < 1e-6);
        let chatter_std = f.steps[1].raw_std_n.unwrap();
        assert!((3.9..4.5).contains(&chatter_std), "{chatter_std}");
        // The 20 ms filter takes the edge off a 1 ms spike; the hold is not a step.
        assert!(f.filtered_peak_n > 6.0 && f.filtered_peak_n < 9.0, "{}", f.filtered_peak_n);
        assert_eq!(f.raw_std_n, f.steps[1].raw_std_n);
    }

    #[test]
    fn a_spread_gives_the_worst_and_the_median_run() {
        let run = |p95: f64| ForceFigures { filtered_p95_n: p95, filtered_peak_n: 2.0 * p95, raw_std_n: Some(p95 / 10.0), steps: Vec::new() };
        let runs = [run(3.0), run(9.0), run(4.0)];
        let s = ForceSpread::of(&runs).unwrap();
        assert_eq!((s.runs, s.filtered_p95_n, s.filtered_peak_n), (3, [9.0, 4.0], [18.0, 8.0]));
        assert!(ForceSpread::of(&[]).is_none());
    }

    #[test]
    fn a_step_shorter_than_the_settle_has_no_deviation() {
        let mut c = ContactForces::default();
        for i in 0..200 {
            c.update(&Phase::Step { index: 0 }, i as f64 * 0.001, 3.0 + (i % 2) as f64);
        }
        let f = c.figures();
        assert_eq!(f.steps[0].raw_std_n, None);
        assert_eq!(f.raw_std_n, None);
    }
}
