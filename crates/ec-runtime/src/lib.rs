//! ec-runtime: the `ec` binary's library. Message types and iceoryx2 services, the sidecar's
//! lifecycle and the [`ec_control::Plant`] over IPC, MCAP recording, sessions and benchmarks.
//! Algorithms live in ec-control and ec-augment; this crate wires them to processes and files.

pub mod bench;
pub mod contact;
pub mod demo;
pub mod demo_file;
pub mod env;
pub mod eye;
pub mod frames;
pub mod grasp_trial;
pub mod images;
pub mod interrupt;
pub mod ipc;
pub mod messages;
pub mod plot;
pub mod recorder;
pub mod recording;
pub mod session;
pub mod sidecar;
pub mod trials;
pub mod vision;
