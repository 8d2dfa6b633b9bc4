//! Which detection the grasp goes after. A detector trained on one part fires on distractors that
//! look like it (a green sphere for a green knob) when the part itself is out of view; the depth
//! geometry around a detection tells them apart, because it is measured against the
//! demonstrated part's shape ([`super::YawPrior`]): every grasp that succeeded had a believable
//! look within its first 4 estimates, and every grasp of a distractor had none in 6–45. So a target
//! whose geometry is believable on fewer than one in [`super::GraspParams::verify_within`]
//! estimates is dropped, its place is remembered and skipped, and the grasp searches again.

use nalgebra::Vector3;

/// The current target's evidence and the places of the targets dropped so far (base frame).
#[derive(Debug, Default)]
pub(super) struct Targets {
    rejected: Vec<Vector3<f64>>,
    /// Estimates of the current target, and how many of them had believable geometry.
    estimates: usize,
    believable: usize,
    /// Targets dropped: unverified ones and lost ones.
    pub(super) dropped: usize,
}

impl Targets {
    /// Whether `position` lies within `radius` of a dropped target's place.
    pub(super) fn rejected_near(&self, position: &Vector3<f64>, radius: f64) -> bool {
        self.rejected.iter().any(|r| (r - position).norm() <= radius)
    }

    /// One more estimate of the current target; `believable`: its geometry was.
    pub(super) fn note(&mut self, believable: bool) {
        self.estimates += 1;
        self.believable += usize::from(believable);
    }

    /// The current target has had `within` estimates or more and fewer than one believable per
    /// `within` (`within` 0: never). One lucky look verified a distractor for good: in the n = 50
    /// search row every grasp of a distractor (13) had 1–4 believable looks in 32–62 estimates,
    /// every grasp of the lock 21 or more, at least one in four.
    pub(super) fn unverified(&self, within: usize) -> bool {
        within > 0 && self.estimates >= within && self.believable * within < self.estimates
    }

    /// Drops the current target; `at`: its place, to be skipped from now on (None: it was lost,
    /// and may be found again).
    pub(super) fn drop_target(&mut self, at: Option<Vector3<f64>>) {
        self.rejected.extend(at);
        self.estimates = 0;
        self.believable = 0;
        self.dropped += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_target_is_dropped_below_one_believable_look_per_verify_within_and_its_place_is_skipped() {
        let mut t = Targets::default();
        for _ in 0..7 {
            t.note(false);
        }
        assert!(!t.unverified(8));
        t.note(false);
        assert!(t.unverified(8));
        assert!(!t.unverified(0), "0 turns verification off");
        let place = Vector3::new(0.5, 0.3, 0.02);
        t.drop_target(Some(place));
        assert!(!t.unverified(8), "a new target starts without evidence");
        assert!(t.rejected_near(&(place + Vector3::new(0.03, 0.0, 0.0)), 0.05));
        assert!(!t.rejected_near(&(place + Vector3::new(0.08, 0.0, 0.0)), 0.05));
        for i in 0..16 {
            t.note(i == 3 || i == 10);
        }
        assert!(!t.unverified(8), "one believable look per 8 keeps the target");
        t.note(false);
        assert!(t.unverified(8), "one in 17 does not (a distractor's lucky look)");
        t.drop_target(None);
        assert_eq!(t.dropped, 2);
    }
}
