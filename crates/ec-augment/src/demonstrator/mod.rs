//! The scripted demonstrator's strategies (DESIGN §7): it plays the human who knows the
//! mechanism. It reads the simulator's truth through an [`Oracle`], plans the grasp by inverse
//! kinematics ([`ec_control::plan_grasp`]), approaches in a near-straight line with the camera on,
//! grasps, and opens along the mechanism's path with low, inconsistent contact forces
//! ([`InconsistentForce`]) — a successful demonstration that carries little force information.
//! Probes ([`probe`]) try the wrong ways to open.
//!
//! Everything drives an [`ArmEndEffector`] over a [`Rig`] (an arm [`Plant`] that is also an
//! [`Oracle`] and a [`Camera`]) through the one loop [`ec_control::run`]; what is recorded, and
//! where, is the [`Observer`]'s business (the runtime's). Only the demonstrator and the trial
//! judge get a rig: augmentation and policies drive plain plants and cannot reach the truth.

mod force;
mod grasp;
mod open;
mod probe;
mod rig;

pub use force::InconsistentForce;
pub use open::open;
pub use probe::{probe, Probe, ProbeOutcome, PROBE_SLIDE_FORCE, SIDE_PUSH_FORCE};

pub use grasp::{grasp, GraspSettings, Grasped, BAR_TURNS, GRASP_FORCE};
pub use rig::{
    Camera, DemoCommand, DemoResult, DemoState, DemonstratorError, Hand, Marker, MechanismKind, MechanismTruth, Observer, OnHand, Oracle, Rig, Sensed,
};
