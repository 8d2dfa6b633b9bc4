//! The force a person happens to apply while demonstrating: low, smoothly varying, seeded.

use nalgebra::Vector3;
use rand::Rng;

/// Low, smoothly varying, seeded force the "human" applies on top of the motion (N, base frame):
/// a bias plus a sine per axis.
#[derive(Debug, Clone, PartialEq)]
pub struct InconsistentForce {
    amplitude: [f64; 3],
    frequency: [f64; 3],
    phase: [f64; 3],
    bias: Vector3<f64>,
}

impl InconsistentForce {
    /// No force at all (setting up, probes).
    pub fn none() -> Self {
        Self { amplitude: [0.0; 3], frequency: [1.0; 3], phase: [0.0; 3], bias: Vector3::zeros() }
    }

    /// Bias up to 0.6 N sideways and 0.4 N vertically, sines of 0.2–1.2 N (0.1–0.8 N vertically)
    /// at 0.3–1.5 Hz.
    pub fn new(rng: &mut impl Rng) -> Self {
        let mut f = |lo: f64, hi: f64| rng.random_range(lo..hi);
        let bias = Vector3::new(f(-0.6, 0.6), f(-0.6, 0.6), f(-0.4, 0.4));
        Self {
            amplitude: [f(0.2, 1.2), f(0.2, 1.2), f(0.1, 0.8)],
            frequency: [f(0.3, 1.5), f(0.3, 1.5), f(0.3, 1.5)],
            phase: [f(0.0, 6.3), f(0.0, 6.3), f(0.0, 6.3)],
            bias,
        }
    }

    /// The force at `t` s.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        let w = |i: usize| self.amplitude[i] * (std::f64::consts::TAU * self.frequency[i] * t + self.phase[i]).sin();
        self.bias + Vector3::new(w(0), w(1), w(2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_force_is_low_seeded_and_differs_between_people() {
        let a = InconsistentForce::new(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let b = InconsistentForce::new(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let c = InconsistentForce::new(&mut rand_chacha::ChaCha8Rng::seed_from_u64(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        for k in 0..1000 {
            let f = a.at(k as f64 * 0.01);
            assert!(f.norm() < 3.0, "{f}");
        }
        assert_eq!(InconsistentForce::none().at(1.3), Vector3::zeros());
    }
}
