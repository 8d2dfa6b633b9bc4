//! Which detection the grasp goes after. A detector trained on one part fires on distractors that
//! look like it (a green sphere for a green knob) when the part itself is out of view; the depth
//! geometry around a detection tells them apart, because it is measured against the
//! demonstrated part's shape ([`super::YawPrior`]): every grasp that succeeded had a believable
//! look within its first 4 estimates, and every grasp of a distractor had none in 6–45. So a target
//! whose geometry has not been believable within [`super::GraspParams::verify_within`] estimates
//! is dropped, its place is remembered and skipped, and the grasp searches again.

use nalgebra::Vector3;

/// The current target's evidence and the places of the targets dropped so far (base frame).
#[derive(Debug, Default)]
pub(super) struct Targets {
    rejected: Vec<Vector3<f64>>,
    /// Estimates of the current target, and whether one of them had believable geometry.
    estimates: usize,
    verified: bool,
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
        self.verified |= believable;
    }

    /// The current target has had `within` estimates and none believable (`within` 0: never).
    pub(super) fn unverified(&self, within: usize) -> bool {
        within > 0 && !self.verified && self.estimates >= within
    }

    /// Drops the current target; `at`: its place, to be skipped from now on (None: it was lost,
    /// and may be found again).
    pub(super) fn drop_target(&mut self, at: Option<Vector3<f64>>) {
        self.rejected.extend(at);
        self.estimates = 0;
        self.verified = false;
        self.dropped += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_target_is_dropped_only_without_a_believable_look_and_its_place_is_skipped() {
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
        for i in 0..20 {
            t.note(i == 3);
        }
        assert!(!t.unverified(8), "one believable look verifies the target");
        t.drop_target(None);
        assert_eq!(t.dropped, 2);
    }
}
