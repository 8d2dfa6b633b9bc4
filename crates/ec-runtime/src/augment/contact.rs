//! Contact augmentation through the real loop (`ec augment contact`): read a demonstration,
//! reset its scene, take the demonstrated grasp, run Algorithm 1 (ec-augment) on the sidecar's
//! plant, write the policy and (optionally) an MCAP with every hypothesis test.
//!
//! Nothing here reads simulator truth: the session is driven through [`ec_control::Plant`] only.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_augment::{take_demonstrated_grasp, ContactParams, Phase, Policy, Segment, SegmentationParams};
use ec_control::{AdaptiveGains, ArmEndEffector, EeCommand, Interrupt, Plant};
use serde::Serialize;
use serde_json::json;

use ec_rig::frames::RobotFrames;

use super::demonstration::{self, DemoSource};
use ec_rig::recorder::{RecordOptions, Recorder};
use ec_rig::sidecar::{SessionConfig, SimSession};

pub const TOPIC_PHASE: &str = "/augment/phase";
pub const TOPIC_HYPOTHESIS: &str = "/augment/hypothesis";
const SCHEMA_PHASE: &str = r#"{"title":"ec.AugmentPhase","description":"What the augmentation does from this time on: test (a force hypothesis), return (to where the test started), step (the adaptive controller of a segment), hold.","type":"object","properties":{"timestamp":{"type":"object"},"phase":{"type":"string"},"segment":{"type":"integer"},"hypothesis":{"type":"string"},"direction":{"type":"object"}}}"#;
const SCHEMA_HYPOTHESIS: &str = r#"{"title":"ec.HypothesisTest","description":"One force-direction hypothesis of Algorithm 1: the force applied with no commanded motion, the displacement while the play settled and after it (m or rad), the verdict.","type":"object"}"#;

/// Why a demonstration's opening cannot be augmented.
#[derive(Debug, thiserror::Error)]
pub enum ContactDemoError {
    #[error("{path}: the demonstrated opening has no segments ({reason})")]
    NoSegments { path: PathBuf, reason: String },
}

/// The demonstrated opening's segments.
fn segments(demo: &DemoSource) -> Result<Vec<Segment>, ContactDemoError> {
    ec_augment::segment(&demo.file.opening(), &SegmentationParams::default())
        .map_err(|e| ContactDemoError::NoSegments { path: demo.path.clone(), reason: e.to_string() })
}

/// `ec augment contact` options.
#[derive(Debug, Clone)]
pub struct AugmentOptions {
    pub demo: PathBuf,
    pub out: PathBuf,
    pub record: Option<PathBuf>,
    pub overwrite: bool,
    pub params: ContactParams,
    pub urdf: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
pub struct AugmentSummary {
    pub policy: PathBuf,
    pub kind: String,
    pub scene: String,
    pub seed: u64,
    pub segments: usize,
    pub steps: usize,
    pub tests: usize,
    pub fallback_steps: usize,
    pub record: Option<PathBuf>,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub summary: Vec<String>,
}

fn summary_of(policy: &Policy, out: &Path, record: Option<PathBuf>, sim_time_s: f64, wall: std::time::Instant) -> AugmentSummary {
    AugmentSummary {
        policy: out.into(),
        kind: policy.kind.name().into(),
        scene: policy.provenance.scene.clone(),
        seed: policy.provenance.seed,
        segments: policy.provenance.segments,
        steps: policy.steps.len(),
        tests: policy.provenance.tests.len(),
        fallback_steps: policy.steps.iter().filter(|s| s.fallback).count(),
        record,
        sim_time_s,
        wall_time_s: wall.elapsed().as_secs_f64(),
        summary: policy.provenance.summary.clone(),
    }
}

/// The baseline policy from the demonstration alone (no simulation).
pub fn demonstration_policy(options: &AugmentOptions) -> anyhow::Result<AugmentSummary> {
    let wall = std::time::Instant::now();
    let demo = demonstration::read(&options.demo)?;
    let policy = ec_augment::baseline_policy(&segments(&demo)?, &demo.info(), &options.params, &AdaptiveGains::default());
    policy.save(&options.out)?;
    Ok(summary_of(&policy, &options.out, None, 0.0, wall))
}

/// Algorithm 1 through the real loop.
pub fn augment(options: &AugmentOptions) -> anyhow::Result<AugmentSummary> {
    let wall = std::time::Instant::now();
    let demo = demonstration::read(&options.demo)?;
    let segments = segments(&demo)?;
    let robot = RobotFrames::load(&options.urdf)?;
    let session = SessionConfig { scene: demo.scene.clone(), seed: demo.seed, urdf: options.urdf.clone(), ..SessionConfig::default() };
    let mut recorder = match &options.record {
        Some(path) => {
            let mut meta = BTreeMap::new();
            meta.insert("scene".into(), demo.scene.clone());
            meta.insert("seed".into(), demo.seed.to_string());
            meta.insert("kind".into(), "contact_augmentation".into());
            meta.insert("demonstration".into(), options.demo.display().to_string());
            let mut r = Recorder::create_with(path, &meta, RecordOptions { overwrite: options.overwrite })?;
            r.add_topic(TOPIC_PHASE, "ec.AugmentPhase", SCHEMA_PHASE)?;
            r.add_topic(TOPIC_HYPOTHESIS, "ec.HypothesisTest", SCHEMA_HYPOTHESIS)?;
            Some(r)
        }
        None => None,
    };
    let sim = SimSession::start(&session)?;
    let t0 = sim.state().time;
    let mut last_phase: Option<Phase> = None;
    let mut failure: Option<String> = None;
    let mut observe = |p: &ArmEndEffector<SimSession>, _c: &EeCommand, phase: &Phase| -> Result<(), Interrupt> {
        if ec_rig::interrupt::requested() {
            return Err(Interrupt("interrupted".into()));
        }
        let Some(rec) = recorder.as_mut() else { return Ok(()) };
        let raw = p.inner().raw_state();
        let result = (|| -> Result<(), ec_rig::recorder::RecordError> {
            if last_phase.as_ref() != Some(phase) {
                rec.json(TOPIC_PHASE, raw.time, &phase_json(phase, raw.time))?;
                last_phase = Some(phase.clone());
            }
            rec.tick(&robot, raw.time - p.dt(), &p.last_command, &p.last_safety, raw, None)
        })();
        result.map_err(|e| {
            failure = Some(e.to_string());
            Interrupt(format!("recording failed: {e}"))
        })
    };
    let mut hand = take_demonstrated_grasp(sim, &robot.model, robot.end_effector(), demo.grasp(), |p, c| observe(p, c, &Phase::Hold))?;
    let policy = ec_augment::augment_contact(&mut hand, &segments, &demo.info(), &options.params, &AdaptiveGains::default(), &mut observe);
    let sim_time = hand.state().time - t0;
    hand.into_inner().shutdown()?;
    let mut policy = policy.context("contact augmentation")?;
    let record = match recorder {
        Some(mut rec) => {
            for test in &policy.provenance.tests {
                rec.json(TOPIC_HYPOTHESIS, sim_time, &serde_json::to_value(test)?)?;
            }
            Some(rec.finish().context("finishing the augmentation recording")?)
        }
        None => None,
    };
    if let Some(f) = failure {
        anyhow::bail!("recording failed: {f}");
    }
    policy.provenance.augmentation_record = record.as_ref().map(|p| p.display().to_string());
    policy.save(&options.out)?;
    Ok(summary_of(&policy, &options.out, record, sim_time, wall))
}

fn phase_json(phase: &Phase, time: f64) -> serde_json::Value {
    let stamp = ec_rig::recorder::stamp(time);
    match phase {
        Phase::Test { segment, hypothesis, direction } => {
            json!({"timestamp": stamp, "phase": "test", "segment": segment, "hypothesis": hypothesis, "direction": direction})
        }
        Phase::Return { segment } => json!({"timestamp": stamp, "phase": "return", "segment": segment}),
        Phase::Step { index } => json!({"timestamp": stamp, "phase": "step", "segment": index}),
        Phase::Hold => json!({"timestamp": stamp, "phase": "hold"}),
    }
}
