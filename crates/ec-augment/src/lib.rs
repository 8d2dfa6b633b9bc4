//! ec-augment: demonstrations and their augmentation. It drives a [`ec_control::Plant`] and never
//! talks to processes directly.
//!
//! Here: the demonstration type and its segmentation over the whole pose, contact augmentation
//! (Algorithm 1) and its baseline, the EC policy type and running a policy, and the scripted
//! demonstrator's strategies ([`demonstrator`]: the only code here that sees the simulator's
//! truth, through a [`demonstrator::Rig`] the runtime hands it), and the vision side ([`vision`]: the
//! camera funnel and its labels, the grasp-pose estimate, the visual grasp with search and PBVS).

pub mod contact;
pub mod contact_forces;
pub mod demonstrated_grasp;
pub mod demonstration;
pub mod demonstrator;
pub mod judge;
pub mod policy;
pub mod segment;
pub mod vision;

pub use contact::{augment_contact, baseline_policy, execute, execute_held, ContactParams, DemoInfo, Execution, Phase};
pub use demonstrated_grasp::{take_demonstrated_grasp, DemonstratedGrasp, TakeGraspError};
pub use demonstration::{DemoSample, Demonstration};
pub use policy::{canonical_grasp_frame, PlannedMotion, Policy, PolicyError, PolicyKind, PolicyStep, POLICY_VERSION};
pub use segment::{segment, Segment, SegmentError, SegmentationParams};
