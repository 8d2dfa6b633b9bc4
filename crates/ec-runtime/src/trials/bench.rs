//! `ec bench trials`: what an opening trial costs.

use std::path::Path;
use std::time::Instant;

use ec_rig::sidecar::{SessionConfig, SimSession};
use serde::Serialize;

use super::queue::run_trials;
use super::types::{Experiment, TrialResult, TrialsOptions};

/// `ec bench trials`: what an opening trial costs.
#[derive(Debug, Clone, Serialize)]
pub struct TrialsBench {
    pub trials: u32,
    pub scene: String,
    /// Wall seconds per trial with one worker (sidecar start, privileged grasp, policy, judge).
    pub wall_s_per_trial: f64,
    pub trials_per_s_1_worker: f64,
    pub trials_per_s_2_workers: f64,
    pub speedup_2_over_1: f64,
    /// Starting and stopping a sidecar with the scene (s), and resetting a running one (s).
    pub sidecar_restart_s: f64,
    pub sidecar_reset_s: f64,
    /// Simulated seconds per wall second inside a trial (one worker).
    pub sim_over_wall: f64,
    pub simulated_s_per_trial: f64,
    /// 3 locks × 2 methods × 50 trials at the 2-worker rate (goal ≤ 600 s).
    pub projected_lock_table_s: f64,
}

/// Measures trials of `policy` on `scene`: `trials` with one worker, then with two.
pub fn bench(policy: &Path, scene: &str, trials: u32, out: &Path, progress: impl Fn(&str)) -> anyhow::Result<TrialsBench> {
    let urdf = ec_rig::env::default_urdf();
    let options = |workers: usize, dir: &str| TrialsOptions {
        reuse_sidecars: true,
        experiment: Experiment::Open,
        policies: vec![policy.to_path_buf()],
        scenes: vec![scene.to_string()],
        n: trials,
        seed: 77,
        workers,
        out: out.join(dir),
        record_every: 10,
        time_limit_s: 60.0,
        grasp_params: None,
        urdf: urdf.clone(),
        progress: false,
    };
    let _ = std::fs::remove_dir_all(out);
    progress("trials with 1 worker");
    let one = run_trials(&options(1, "one"))?;
    progress("trials with 2 workers");
    let two = run_trials(&options(2, "two"))?;
    let results: Vec<TrialResult> = walk_results(&out.join("one"));
    let sim: f64 = results.iter().map(|r| r.sim_time_s).sum::<f64>() / results.len().max(1) as f64;
    let wall_in: f64 = results.iter().map(|r| r.wall_time_s).sum::<f64>() / results.len().max(1) as f64;
    progress("sidecar restart and reset");
    let session = SessionConfig { scene: scene.to_string(), seed: 77, urdf, ..SessionConfig::default() };
    let t = Instant::now();
    let k = 3;
    for _ in 0..k {
        SimSession::start(&session)?.shutdown()?;
    }
    let restart = t.elapsed().as_secs_f64() / f64::from(k);
    let mut sim_session = SimSession::start(&session)?;
    let t = Instant::now();
    for _ in 0..10 {
        sim_session.reset()?;
    }
    let reset = t.elapsed().as_secs_f64() / 10.0;
    sim_session.shutdown()?;
    let per_s_1 = f64::from(trials) / one.wall_s;
    let per_s_2 = f64::from(trials) / two.wall_s;
    Ok(TrialsBench {
        trials,
        scene: scene.to_string(),
        wall_s_per_trial: one.wall_s / f64::from(trials),
        trials_per_s_1_worker: per_s_1,
        trials_per_s_2_workers: per_s_2,
        speedup_2_over_1: per_s_2 / per_s_1,
        sidecar_restart_s: restart,
        sidecar_reset_s: reset,
        sim_over_wall: sim / wall_in.max(1e-9),
        simulated_s_per_trial: sim,
        projected_lock_table_s: 300.0 / per_s_2,
    })
}

fn walk_results(dir: &Path) -> Vec<TrialResult> {
    let mut out = Vec::new();
    let mut stack = vec![dir.join("results")];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Some(r) = std::fs::read_to_string(&p).ok().and_then(|t| serde_json::from_str(&t).ok()) {
                out.push(r);
            }
        }
    }
    out
}
