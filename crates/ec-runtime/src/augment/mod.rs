//! The augmentations of one demonstration through the real loop: contact (Algorithm 1 and its
//! baseline, `ec augment contact`) and vision (the funnel's dataset and the baseline of the
//! demonstration's own frames, `ec augment vision`).

pub mod contact;
mod dataset;
pub mod demonstration;
mod idle_work;
mod labelling;
pub mod vision;

pub use dataset::{DatasetMethod, DatasetSummary, DATASET_FORMAT, TOPIC_LABEL};
