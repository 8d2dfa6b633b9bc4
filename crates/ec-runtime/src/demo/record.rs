//! `ec demo record`: one demonstration of the scene's mechanism, and its truth beside it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_augment::demonstrator::{self, GraspSettings, Oracle};
use ec_control::Plant;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use ec_rig::demo_file::TOPIC_MARKER;
use ec_rig::frames::RobotFrames;
use ec_rig::recorder::{RecordOptions, Recorder};
use ec_rig::sidecar::{SessionConfig, SimSession};

use ec_rig::messages::SCHEMA_PRIVILEGED_STATE;

use super::watch::{grasp, DemoError, Watch, SCHEMA_MARKER, TOPIC_PRIVILEGED};

#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub session: SessionConfig,
    pub out: PathBuf,
    /// Distance of the start pose from the grasp pose along the approach (m). A drawer's
    /// horizontal approach uses at most 0.15 m: farther back, the wrist would have to sit next
    /// to the robot's own base.
    pub approach_distance: f64,
    /// Camera frames over the approach.
    pub approach_frames: u32,
    /// Seed of the demonstrator's own randomness (speeds, wobble, force noise); the scene's seed
    /// only places the mechanism. Two demonstrator seeds = two people demonstrating one lock.
    pub demonstrator_seed: u64,
    /// Replace `out` and its truth file if they exist — only with a finished demonstration.
    pub overwrite: bool,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            session: SessionConfig::default(),
            out: PathBuf::from("demo.mcap"),
            approach_distance: 0.22,
            approach_frames: 50,
            demonstrator_seed: 0,
            overwrite: false,
        }
    }
}

/// Where `ec demo record --out DIR/NAME.mcap` writes the simulator's truth: `DIR/NAME.truth.mcap`.
pub fn truth_path(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "demo".into());
    out.with_file_name(format!("{stem}.truth.mcap"))
}

#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    pub scene: String,
    pub seed: u64,
    pub demonstrator_seed: u64,
    /// The demonstration: only what a real robot records.
    pub out: PathBuf,
    /// The simulator's truth while demonstrating (`/privileged/mechanism` and the markers).
    pub truth: PathBuf,
    pub opened: bool,
    pub grasped: bool,
    pub progress: f64,
    /// Camera frames actually recorded (RGB + depth pairs).
    pub camera_frames: u32,
    /// The gripper-width reading once the grasp closed (m); the part's width is `part_width_m`.
    pub gripper_width_m: f64,
    pub part_width_m: f64,
    /// Largest displacement of the grasped part relative to the fingers during the opening (m):
    /// the true grasp frame in the TCP frame, against its value when the grasp closed.
    pub max_grasp_slip_m: f64,
    pub duration_s: f64,
    /// Largest force the robot applied to the mechanism while opening it (N); short impacts
    /// (the knob dropping into a notch) dominate it.
    pub max_applied_force_n: f64,
    /// 95th percentile of the applied force while opening (N).
    pub p95_applied_force_n: f64,
}

/// Why a demonstration could not be recorded.
/// Records one demonstration of the scene's mechanism.
pub fn record(options: &DemoOptions) -> anyhow::Result<DemoSummary> {
    let robot = RobotFrames::load(&options.session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(options.demonstrator_seed ^ 0xDE30);
    let mut meta = BTreeMap::new();
    meta.insert("scene".into(), options.session.scene.clone());
    meta.insert("seed".into(), options.session.seed.to_string());
    meta.insert("kind".into(), "demonstration".into());
    meta.insert("demonstrator_seed".into(), options.demonstrator_seed.to_string());
    let overwrite = RecordOptions { overwrite: options.overwrite };
    let mut recorder = Recorder::create_with(&options.out, &meta, overwrite)?;
    recorder.add_topic(TOPIC_MARKER, "ec.Marker", SCHEMA_MARKER)?;
    let truth_out = truth_path(&options.out);
    meta.insert("kind".into(), "truth".into());
    meta.insert("demonstration".into(), options.out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
    let mut truth_recorder = Recorder::create_with(&truth_out, &meta, overwrite)?;
    truth_recorder.add_topic(TOPIC_MARKER, "ec.Marker", SCHEMA_MARKER)?;
    truth_recorder.add_topic(TOPIC_PRIVILEGED, "ec.PrivilegedState", SCHEMA_PRIVILEGED_STATE)?;
    let mut watch = Watch::new(&robot, Some((recorder, truth_recorder)));
    let settings = GraspSettings { approach_distance: options.approach_distance, approach_frames: options.approach_frames, bar_turns: true };
    let (mut hand, grasped) = grasp(&robot, SimSession::start(&options.session)?, &options.session, &mut watch, &mut rng, settings, false)?;
    let gripper_width = hand.state().gripper_width;
    let t_start = hand.state().time;
    let opened = demonstrator::open(&mut hand, &grasped, &mut rng, &mut watch).map_err(|e| watch.error_of(e, &options.session.scene))?;
    let truth = hand.inner().truth();
    let duration = hand.state().time - t_start;
    let max_force = watch.max_force;
    let mut forces = std::mem::take(&mut watch.forces);
    forces.sort_by(|a, b| a.total_cmp(b));
    let p95_force = forces.get(forces.len() * 95 / 100).copied().unwrap_or(0.0);
    let (camera_frames, max_slip) = (watch.camera_frames, watch.max_slip);
    hand.into_inner().into_sim().shutdown()?;
    let out = watch.recorder.take().expect("recording").finish().context("finishing the demonstration recording")?;
    let truth_out = watch.truth_recorder.take().expect("recording").finish().context("finishing the truth recording")?;
    if !opened {
        anyhow::bail!(DemoError::Failed(format!(
            "did not open the {}: progress {:.0} % (recording kept at {})",
            truth.kind.name(),
            100.0 * truth.progress(),
            out.display()
        )));
    }
    Ok(DemoSummary {
        scene: options.session.scene.clone(),
        seed: options.session.seed,
        demonstrator_seed: options.demonstrator_seed,
        out,
        truth: truth_out,
        opened,
        grasped: truth.grasped(),
        progress: truth.progress(),
        camera_frames,
        gripper_width_m: gripper_width,
        part_width_m: truth.grasp_width,
        max_grasp_slip_m: max_slip,
        duration_s: duration,
        max_applied_force_n: max_force,
        p95_applied_force_n: p95_force,
    })
}

#[cfg(test)]
mod tests {
    use ec_augment::demonstrator::Marker;
    use ec_rig::demo_file::{MARKER_APPROACH_START, MARKER_GRASP_CLOSED, MARKER_OPENING_DONE};

    #[test]
    fn marker_names_are_the_demonstrators() {
        assert_eq!(Marker::ApproachStart.name(), MARKER_APPROACH_START);
        assert_eq!(Marker::GraspClosed.name(), MARKER_GRASP_CLOSED);
        assert_eq!(Marker::OpeningDone.name(), MARKER_OPENING_DONE);
    }
}
