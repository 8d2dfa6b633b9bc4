//! The vision side of augmentation and grasping (DESIGN §5): the camera funnel the dataset is
//! captured along ([`funnel`]), the labels of its frames ([`label`]), the grasp pose estimated
//! from a detection and depth ([`estimate_grasp`]) and the grasp behaviour that looks, searches,
//! servos and grasps ([`execute_grasp`]). Pure logic: the runtime renders, detects and records.

mod approach;
mod capture;
mod depth_yaw;
mod error;
mod estimate;
mod funnel;
mod grasp;
mod grasp_types;
mod hand;
mod height_map;
mod knob;
mod label;
mod look_estimate;
mod moves;
mod observation;
mod part_axis;
mod reach;
mod target;
mod yaw_fusion;
mod yaw_prior;

pub use approach::{cleared_backoff, facing_turn, turned_about_vertical, ApproachFrame, MAX_FACING, TOP_DOWN_TOLERANCE};
pub use capture::{drive_funnel, FunnelError, FunnelObserver};
pub use depth_yaw::{depth_yaw, image_yaw, DepthYaw};
pub use ec_control::half_turn::{finger_yaw, finger_yaw_error, wrap_half_turn};
pub use error::VisionError;
pub use estimate::{estimate_grasp, grasp_below_surface, surface_offset, upper_median, with_finger_yaw, GraspEstimate};
pub use funnel::{funnel, interpolate, roll_centre_within, FunnelParams, FunnelPoint};
pub use grasp::{execute_grasp, execute_grasp_for};
pub use grasp_types::{GraspError, GraspObserver, GraspOutcome, GraspParams, GraspPhase, SearchParams, YawParams, YawSource, DEFAULT_FLOOR};
pub use hand::{clearance_from, lowest_point};
pub use height_map::DepthYawParams;
pub use knob::{knob_top, KnobPrior, KnobTop};
pub use label::{label, label_with_margin, occlusion_margin, GraspLabel, LabelReason, Timestamp, OCCLUSION_MARGIN};
pub use look_estimate::{estimate_grasp_with_yaw, refine};
pub use observation::{observation_pose, observation_pose_for, observation_q, observation_q_at, BASE_CLEARANCE, LEVEL_BACKOFF, OBSERVATION_TCP};
pub use part_axis::{grasped_surface, part_axis, part_footprint, PartFootprint, SurfacePlane, MIN_ELONGATION};
pub use yaw_prior::{YawCue, YawPrior};
