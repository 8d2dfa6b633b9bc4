//! The vision side of augmentation and grasping (DESIGN §5): the camera funnel the dataset is
//! captured along ([`funnel`]), the labels of its frames ([`label`]), the grasp pose estimated
//! from a detection and depth ([`estimate_grasp`]) and the grasp behaviour that looks, searches,
//! servos and grasps ([`execute_grasp`]). Pure logic: the runtime renders, detects and records.

mod depth_yaw;
mod estimate;
mod funnel;
mod grasp;
mod grasp_types;
mod knob;
mod label;

pub use depth_yaw::{depth_yaw, finger_yaw, image_yaw, DepthYaw, DepthYawParams, YawPrior};
pub use estimate::{estimate_grasp, surface_offset, with_finger_yaw, GraspEstimate};
pub use funnel::{funnel, interpolate, FunnelParams, FunnelPoint};
pub use grasp::{estimate_grasp_with_yaw, execute_grasp, refine};
pub use grasp_types::{GraspError, GraspObserver, GraspOutcome, GraspParams, GraspPhase, SearchParams, YawParams, YawSource};
pub use knob::{knob_top, KnobPrior, KnobTop};
pub use label::{label, label_with_margin, wrap_half_turn, GraspLabel, LabelReason, Timestamp, OCCLUSION_MARGIN};

/// Parameters a vision function cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    #[error("the funnel needs at least one image (--images 0 asks for none)")]
    NoImages,
    #[error("invalid {name} = {value}: {why}")]
    Invalid { name: &'static str, value: f64, why: &'static str },
    #[error("the camera does not look along the grasp's approach axis (the funnel cannot place the target in its image)")]
    CameraGeometry,
}

/// `Ok` if `ok`, else [`VisionError::Invalid`].
fn check(ok: bool, name: &'static str, value: f64, why: &'static str) -> Result<(), VisionError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(VisionError::Invalid { name, value, why })
    }
}
