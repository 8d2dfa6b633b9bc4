//! ec-runtime: the `ec` binary's library. Message types and iceoryx2 services, the sidecar's
//! lifecycle and the [`ec_control::Plant`] over IPC, MCAP recording, sessions and benchmarks.
//! Algorithms live in ec-control and ec-augment; this crate wires them to processes and files.

pub mod augment;
pub mod bench;
pub mod demo;
pub mod model_card;
pub mod plot;
pub mod trials;
