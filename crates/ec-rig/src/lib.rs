//! ec-rig: the simulated rig every workflow drives. The MuJoCo sidecar's lifecycle and its
//! messages over iceoryx2 ([`sidecar::SimSession`], an [`ec_control::Plant`]), the one plant
//! wrapper with a render schedule, truth and looks ([`rig::SimRig`]), the robot's frames, MCAP
//! recordings and the demonstration file, a bare session (`ec run`), signals and the project's
//! paths. Algorithms live in ec-control and ec-augment; workflows in ec-runtime.

pub mod contract;
pub mod cpu;
pub mod demo_file;
pub mod env;
pub mod frames;
pub mod images;
pub mod interrupt;
pub mod ipc;
pub mod messages;
pub mod pool;
pub mod recorder;
pub mod recording;
pub mod rig;
pub mod session;
pub mod sidecar;
