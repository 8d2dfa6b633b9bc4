//! The trial runner (Table I in simulation, DESIGN §11): cells of (experiment, method, scene),
//! n seeded trials each, judged from simulator truth, run by parallel workers, resumable, with a
//! Markdown table laid out like the paper's, CSV and JSON.
//!
//! Layout of `--out DIR`:
//! - `results/<policy-id>/<scene>/trial-NNN.json`: one finished trial (written atomically);
//! - `recordings/<policy-id>/<scene>/trial-NNN.mcap`: its recording;
//! - `table.md`, `table.csv`, `summary.json`: rewritten after every trial, so an interrupted run
//!   leaves the table of what finished.
//!
//! - with `--ray`: `.ray-incoming/`, recordings on their way back from the cluster (removed when
//!   the run ends).
//!
//! Who runs the jobs: local worker threads, one sidecar each, its scene rebuilt in place for every
//! trial (`jobs`, `queue`); or Ray tasks running `ec trials worker` (`ray`, `worker`). Either way
//! every result goes through the same writing of results and tables.
//!
//! `<policy-id>` is the policy file's stem and a hash of its content: rerunning with the same DIR
//! skips finished trials of the same policies and never mixes results of a changed policy.

mod bench;
mod grasp;
mod jobs;
mod observer;
mod open;
mod queue;
mod ray;
mod table;
mod task;
mod types;
mod worker;

pub use bench::{bench, BenchKind, KindBench, TrialsBench};
pub use grasp::{grasp_params, GraspParamsError};
pub use queue::{run_trials, TrialsReport};
pub use table::{csv, markdown, wilson, Cell};
pub use task::TOPIC_POLICY_STEP;
pub(crate) use types::read_results;
pub(crate) use types::write_atomic as write_file_atomic;
pub use types::{
    available_mechanisms, mechanism_kind, mechanism_of, mechanisms_dir, scene_seed, Experiment, GraspDetails, TrialResult, TrialsError, TrialsOptions,
    TOPIC_STEP, TOPIC_TRUTH,
};
pub use worker::run_worker;
