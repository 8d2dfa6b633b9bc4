//! What an eye-in-hand camera and a grasp detector give a controller: pinhole intrinsics, the
//! detector's boxes, one look (pose, depth, detections) and the [`Eye`] trait a plant with a
//! camera implements. Pure types: the runtime implements [`Eye`] over IPC, tests script it.

use nalgebra::{Isometry3, Vector3};

use crate::cartesian::ArmEndEffector;
use crate::control_loop::Plant;
use crate::{ArmCommand, ArmState};

/// Pinhole intrinsics of the optical frame (x right, y down, z forward). Pixel `(i, j)` covers
/// `[i, i+1) × [j, j+1)`, so `cx = width / 2` is the image centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: usize,
    pub height: usize,
}

impl Intrinsics {
    /// Pixel `(u, v)` of a point in the camera frame; None behind (or at) the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<(f64, f64)> {
        (p_cam.z > 1e-9).then(|| (self.fx * p_cam.x / p_cam.z + self.cx, self.fy * p_cam.y / p_cam.z + self.cy))
    }

    /// The point at depth `z` (along the optical axis) seen at pixel `(u, v)`, camera frame.
    pub fn deproject(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// Whether `(u, v)` lies on the image.
    pub fn contains(&self, u: f64, v: f64) -> bool {
        (0.0..=self.width as f64).contains(&u) && (0.0..=self.height as f64).contains(&v)
    }

    /// Row-major index of the pixel holding `(u, v)`, if on the image.
    pub fn index(&self, u: f64, v: f64) -> Option<usize> {
        let (i, j) = (u.floor(), v.floor());
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.width && (j as usize) < self.height).then(|| j as usize * self.width + i as usize)
    }
}

/// One box of the grasp detector, with its yaw head's `(cos 2ψ, sin 2ψ)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// x1, y1, x2, y2 (px).
    pub bbox: [f64; 4],
    pub score: f64,
    pub cos2: f64,
    pub sin2: f64,
}

impl Detection {
    /// The finger axis' yaw in the camera frame, in (−π/2, π/2] (a parallel gripper is symmetric
    /// under π, so the detector predicts the doubled angle).
    pub fn yaw(&self) -> f64 {
        0.5 * self.sin2.atan2(self.cos2)
    }

    pub fn center(&self) -> (f64, f64) {
        (0.5 * (self.bbox[0] + self.bbox[2]), 0.5 * (self.bbox[1] + self.bbox[3]))
    }
}

/// One rendered frame with what the detector found on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// Simulated time of the step that rendered it (s).
    pub time: f64,
    /// Optical frame (x right, y down, z forward) in the base frame, from forward kinematics.
    pub camera_pose: Isometry3<f64>,
    pub intrinsics: Intrinsics,
    /// Row-major depth along the optical axis (m); 0 or NaN where there is none.
    pub depth: Vec<f32>,
    /// Best score first; empty when detection was not asked for.
    pub detections: Vec<Detection>,
}

impl Look {
    /// Valid depth (m) at pixel `(u, v)`.
    pub fn depth_at(&self, u: f64, v: f64) -> Option<f64> {
        let d = *self.depth.get(self.intrinsics.index(u, v)?)?;
        (d.is_finite() && d > 0.0).then_some(f64::from(d))
    }
}

/// A plant with an eye-in-hand camera: ask, and the NEXT step renders (and, if `detect`, runs
/// the detector on that very frame); take the result after that step.
pub trait Eye {
    fn request_look(&mut self, detect: bool);
    /// The look rendered by the last step, once; None if none was asked for (or it failed).
    fn take_look(&mut self) -> Option<Look>;
}

/// The Cartesian adapter sees through the arm's camera.
impl<P> Eye for ArmEndEffector<'_, P>
where
    P: Plant<State = ArmState, Command = ArmCommand> + Eye,
{
    fn request_look(&mut self, detect: bool) {
        self.inner_mut().request_look(detect);
    }

    fn take_look(&mut self) -> Option<Look> {
        self.inner_mut().take_look()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> Intrinsics {
        Intrinsics { fx: 308.0, fy: 308.0, cx: 160.0, cy: 120.0, width: 320, height: 240 }
    }

    #[test]
    fn deproject_inverts_project() {
        let k = intrinsics();
        let p = Vector3::new(0.03, -0.02, 0.4);
        let (u, v) = k.project(&p).unwrap();
        assert!((k.deproject(u, v, p.z) - p).norm() < 1e-12);
        assert_eq!(k.project(&Vector3::new(0.0, 0.0, -0.1)), None);
        assert_eq!(k.index(160.0, 120.0), Some(120 * 320 + 160));
        assert_eq!(k.index(320.0, 0.0), None);
    }

    #[test]
    fn yaw_halves_the_doubled_angle() {
        for yaw in [-1.5f64, -0.4, 0.0, 0.7, 1.5] {
            let d = Detection { bbox: [0.0; 4], score: 1.0, cos2: (2.0 * yaw).cos(), sin2: (2.0 * yaw).sin() };
            assert!((d.yaw() - yaw).abs() < 1e-12);
        }
    }
}
