//! The grasp yaw fused over the looks of one approach (see [`YawFusion`]).

use ec_control::half_turn::wrap_half_turn;

use super::grasp_types::YawParams;

/// The grasp yaw fused over the approach in the base frame (finger axis yaw modulo π), with the
/// evidence behind it: each believable look adds its edge ratio, and all evidence fades by a
/// factor per look. A look far (beyond the jump gate) from the fused yaw starts or feeds a rival;
/// the rival takes over only once its evidence exceeds the fused yaw's. A part turned by a hook
/// moves a few degrees between looks; a yaw flipped by 90° comes from views with little of the
/// part in them (a close view cut by the image's edge, the knob hiding the plate), whose ratios
/// are low, while the views before them saw the whole part.
#[derive(Debug, Default)]
pub(super) struct YawFusion {
    fused: Option<(f64, f64)>,
    rival: Option<(f64, f64)>,
    pub(super) believable: usize,
    pub(super) rejected: usize,
    pub(super) unverified: usize,
}

impl YawFusion {
    /// Starts over for another target, keeping the counts.
    pub(super) fn forget(&mut self) {
        self.fused = None;
        self.rival = None;
    }

    /// Takes a believable measurement `yaw` with edge ratio `ratio`; returns the fused yaw.
    pub(super) fn add(&mut self, yaw: f64, ratio: f64, params: &YawParams) -> f64 {
        self.believable += 1;
        let fade = |h: &mut Option<(f64, f64)>| {
            if let Some((_, e)) = h.as_mut() {
                *e *= params.evidence_fade;
            }
        };
        fade(&mut self.fused);
        fade(&mut self.rival);
        let (fused, evidence) = match self.fused {
            None => (yaw, ratio),
            Some((f, e)) => {
                let d = wrap_half_turn(yaw - f);
                if d.abs() <= params.jump_gate {
                    (wrap_half_turn(f + params.fuse_weight * d), e + ratio)
                } else {
                    self.rejected += 1;
                    let rival = match self.rival {
                        Some((r, re)) if wrap_half_turn(yaw - r).abs() <= params.jump_gate => {
                            (wrap_half_turn(r + params.fuse_weight * wrap_half_turn(yaw - r)), re + ratio)
                        }
                        _ => (yaw, ratio),
                    };
                    if rival.1 > e {
                        self.rival = None;
                        rival
                    } else {
                        self.rival = Some(rival);
                        (f, e)
                    }
                }
            }
        };
        self.fused = Some((fused, evidence));
        fused
    }

    pub(super) fn yaw(&self) -> Option<f64> {
        self.fused.map(|(y, _)| y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(d: f64) -> f64 {
        d.to_radians()
    }

    #[test]
    fn fusion_follows_a_part_the_hook_turns() {
        let (mut fusion, params) = (YawFusion::default(), YawParams::default());
        let mut yaw = 0.0;
        for i in 0..30 {
            yaw = fusion.add(deg(2.0 * i as f64), 5.0, &params);
        }
        assert!((yaw - deg(58.0)).abs() < deg(3.0), "fused {:.1}°", yaw.to_degrees());
        assert_eq!(fusion.rejected, 0);
    }

    /// A fusion fed `runs` of (yaw in degrees, edge ratio, how many looks); its last yaw.
    fn fused(runs: &[(f64, f64, usize)]) -> (YawFusion, f64) {
        let (mut fusion, params) = (YawFusion::default(), YawParams::default());
        let mut yaw = 0.0;
        for &(degrees, ratio, looks) in runs {
            for _ in 0..looks {
                yaw = fusion.add(deg(degrees), ratio, &params);
            }
        }
        (fusion, yaw)
    }

    #[test]
    fn a_run_of_weak_flipped_looks_does_not_turn_the_grasp() {
        // Close views cut by the image: 90° off, edge ratios just above the gate.
        let (fusion, _) = fused(&[(10.0, 5.0, 20), (-80.0, 1.8, 8)]);
        assert!((fusion.yaw().unwrap() - deg(10.0)).abs() < 1e-9);
        assert_eq!(fusion.rejected, 8);
    }

    #[test]
    fn strong_agreeing_looks_win_over_a_faded_estimate() {
        let (_, yaw) = fused(&[(10.0, 1.5, 3), (-70.0, 6.0, 4)]);
        assert!(wrap_half_turn(yaw - deg(-70.0)).abs() < deg(1.0), "fused {:.1}°", yaw.to_degrees());
    }
}
