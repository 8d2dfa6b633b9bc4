//! Where the fingers sit relative to a yaw cue in the depth, learned from the demonstration's
//! labelled frames: finger yaw = cue yaw + offset (modulo π), about the approach.

use ec_control::half_turn::wrap_half_turn;
use ec_control::Look;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::depth_yaw::{depth_yaw, DepthYaw};
use super::height_map::DepthYawParams;
use super::part_axis::part_axis;

/// What in the depth around a grasp shows its yaw (approach frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawCue {
    /// The dominant edge direction of the part the grasped knob sits on ([`depth_yaw`]): a lock's
    /// knob may have any shape, its slot plate and housing show the mechanism's orientation.
    #[default]
    Edges,
    /// The grasped part's own long axis ([`part_axis`]): a handle bar.
    PartAxis,
}

impl YawCue {
    /// The cue's direction around `centre` (approach frame) on `look` (approach frame).
    pub fn measure(self, look: &Look, centre: &Point3<f64>, grasp_width: f64, params: &DepthYawParams) -> Option<DepthYaw> {
        match self {
            YawCue::Edges => depth_yaw(look, centre, grasp_width, params),
            YawCue::PartAxis => part_axis(look, centre, grasp_width, params),
        }
    }
}

/// Where the finger axis lies relative to the dominant edge direction, learned from labelled
/// frames: `finger yaw = edge yaw + offset` (mod π).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct YawPrior {
    /// The cue the offset is relative to (absent in cards made before drawers: the edges).
    #[serde(default)]
    pub cue: YawCue,
    /// rad, in (−π/2, π/2].
    pub offset: f64,
    /// Circular standard deviation of the frames' offsets (rad, on the half-turn circle).
    pub spread: f64,
    /// Frames whose believable estimate the offset was learned from.
    pub frames: usize,
    /// Of those, the share within 10° of the offset.
    pub agreement: f64,
}

impl YawPrior {
    /// From pairs (cue yaw, true finger yaw) of believable measurements of `cue`; None without any.
    pub fn learn(cue: YawCue, pairs: &[(f64, f64)]) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let offsets: Vec<f64> = pairs.iter().map(|(edge, finger)| wrap_half_turn(finger - edge)).collect();
        let mean = |within: Option<(f64, f64)>| {
            let kept = offsets.iter().filter(|d| within.is_none_or(|(o, w)| wrap_half_turn(*d - o).abs() <= w));
            let (c, s, n) = kept.fold((0.0, 0.0, 0usize), |(c, s, n), d| (c + (2.0 * d).cos(), s + (2.0 * d).sin(), n + 1));
            (wrap_half_turn(0.5 * s.atan2(c)), ((c * c + s * s).sqrt() / n.max(1) as f64).clamp(1e-12, 1.0))
        };
        let (first, r) = mean(None);
        // Frames whose geometry was off (clutter, a cut-off view) are outliers: refine on the
        // frames within 15° of the first mean.
        let (offset, _) = mean(Some((first, 15f64.to_radians())));
        let spread = 0.5 * (-2.0 * r.ln()).sqrt();
        let close = offsets.iter().filter(|d| wrap_half_turn(*d - offset).abs() < 10f64.to_radians()).count();
        Some(Self { cue, offset, spread, frames: offsets.len(), agreement: close as f64 / offsets.len() as f64 })
    }

    /// The finger axis' yaw (base frame, mod π) for a dominant edge direction.
    pub fn finger_yaw(&self, edge_yaw: f64) -> f64 {
        wrap_half_turn(edge_yaw + self.offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prior_learns_the_offset_modulo_a_half_turn() {
        let error = |a: f64, b: f64| wrap_half_turn(a - b).abs();
        let truth = 88f64.to_radians();
        let pairs: Vec<(f64, f64)> = (0..40)
            .map(|i| {
                let edge = -1.4 + 0.07 * i as f64;
                let noise = if i % 7 == 0 { 0.6 } else { 0.01 * ((i % 5) as f64 - 2.0) };
                (wrap_half_turn(edge), wrap_half_turn(edge + truth + noise))
            })
            .collect();
        let prior = YawPrior::learn(YawCue::Edges, &pairs).unwrap();
        assert!(error(prior.offset, truth).to_degrees() < 3.0, "{prior:?}");
        assert!(prior.agreement > 0.8 && prior.agreement < 0.9, "{prior:?}");
        assert!(error(prior.finger_yaw(0.2), 0.2 + prior.offset) < 1e-9);
        assert!(YawPrior::learn(YawCue::Edges, &[]).is_none());
    }
}
