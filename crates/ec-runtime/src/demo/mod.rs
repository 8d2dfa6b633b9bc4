//! The scripted demonstrator that plays the human (DESIGN §7), wired to the sidecar and to files.
//! Its planning and strategies are `ec_augment::demonstrator` (it knows the mechanism: it reads the
//! simulator's privileged truth, so it approaches in a near-straight line, grasps, and opens along
//! the mechanism's path with low, inconsistent contact forces); here: the sidecar as its rig
//! ([`SimRig::with_truth`]: truth every step, the camera on request), the recordings and markers, the
//! summaries. Everything is seeded.
//!
//! A demonstration file holds only what a real robot records (joint states, commands, wrench,
//! gripper, camera, markers, the scene's name and seed). The simulator's truth seen while
//! demonstrating (`/privileged/mechanism`) goes to a separate file beside it, [`truth_path`]:
//! `demo.mcap` → `demo.truth.mcap`, for the trial judge and for checking the demonstrator.

mod probe;
mod record;
mod watch;

pub use probe::{establish_grasp, grasped_steps_per_s, probe, PlannedGrasp, ProbeResult};
pub use record::{record, truth_path, DemoOptions, DemoSummary};
pub use watch::{DemoError, TOPIC_PRIVILEGED};
