//! What a run trials and how one trial runs, shared by the local workers and `ec trials worker`:
//! the policies and models of a run (each checked once), and one job.

use std::hash::Hasher;
use std::path::Path;

use anyhow::Context;
use ec_augment::Policy;
use ec_rig::frames::RobotFrames;
use ec_rig::pool::SidecarPool;
use ec_rig::session::Fnv;

use super::grasp::{grasp_params, run_grasp_trial};
use super::open::run_trial;
use super::task::run_task_trial;
use super::types::{mechanism_kind, Experiment, Job, PolicyEntry, Subject, TrialResult, TrialsError, TrialsOptions};

/// A thread that produces trial results (a local worker, or the reader of the Ray driver).
pub(crate) type Worker = std::thread::JoinHandle<anyhow::Result<()>>;

fn policy_id(path: &Path, text: &str) -> String {
    let mut h = Fnv::default();
    h.write(text.as_bytes());
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "policy".into());
    format!("{stem}-{:08x}", h.finish() as u32)
}

/// One trial, whatever its kind: the one code path of local workers and `ec trials worker`.
pub(crate) fn run_job(options: &TrialsOptions, sidecars: &mut SidecarPool, robot: &RobotFrames, entry: &PolicyEntry, job: &Job) -> anyhow::Result<TrialResult> {
    match &entry.subject {
        Subject::Policy(policy) => run_trial(options, sidecars, robot, entry, policy, job),
        Subject::Detector(params) => run_grasp_trial(options, sidecars, robot, entry, params, job),
        Subject::Task(params, policy) => run_task_trial(options, sidecars, robot, entry, params, policy, job),
    }
}

/// What each of `options.policies` is (a policy or a detector with its loop's parameters), each
/// file once.
pub(crate) fn load_entries(options: &TrialsOptions) -> anyhow::Result<Vec<PolicyEntry>> {
    let mut policies: Vec<PolicyEntry> = Vec::new();
    if options.experiment == Experiment::Task && options.task_policies.len() != options.policies.len() {
        return Err(TrialsError::Unpaired { models: options.policies.len(), policies: options.task_policies.len() }.into());
    }
    for (i, path) in options.policies.iter().enumerate() {
        policies.push(match options.experiment {
            Experiment::Open => {
                let (text, policy) = read_policy(path, &options.scenes)?;
                PolicyEntry {
                    path: path.clone(),
                    id: policy_id(path, &text),
                    method: policy.kind.name().into(),
                    subject: Subject::Policy(policy),
                    opener: None,
                }
            }
            Experiment::Grasp => {
                let (digest, card, params) = read_model(path, options)?;
                PolicyEntry { path: path.clone(), id: policy_id(path, &digest), method: card.method.clone(), subject: Subject::Detector(params), opener: None }
            }
            Experiment::Task => {
                let (digest, card, params) = read_model(path, options)?;
                let policy_path = &options.task_policies[i];
                let (text, policy) = read_policy(policy_path, &options.scenes)?;
                if card.method != policy.kind.name() {
                    return Err(TrialsError::MixedMethods {
                        model: path.display().to_string(),
                        model_method: card.method.clone(),
                        policy: policy_path.display().to_string(),
                        policy_method: policy.kind.name().into(),
                    }
                    .into());
                }
                let id = policy_id(path, &format!("{digest}{text}"));
                PolicyEntry { path: path.clone(), id, method: card.method.clone(), subject: Subject::Task(params, policy), opener: Some(policy_path.clone()) }
            }
        });
        if let Some(entry) = policies.pop() {
            match policies.iter().find(|e| e.id == entry.id) {
                Some(same) => tracing::warn!("{} is the same as {}: its trials run once", entry.path.display(), same.path.display()),
                None => policies.push(entry),
            }
        }
    }
    Ok(policies)
}

/// A policy file, checked against the scenes it is to open: its text (for the id) and the policy.
fn read_policy(path: &Path, scenes: &[String]) -> anyhow::Result<(String, Policy)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("--policy: cannot read {}", path.display()))?;
    let policy = Policy::parse(&text, &path.display().to_string())?;
    check_mechanism(path, &policy, scenes)?;
    Ok((text, policy))
}

/// A detector with its card and the grasp loop's parameters, loaded once as the sidecar will; the
/// digest covers the weights and the parameters (other parameters, other results).
fn read_model(path: &Path, options: &TrialsOptions) -> anyhow::Result<(String, crate::model_card::ModelCard, ec_augment::vision::GraspParams)> {
    let bytes = std::fs::read(path).with_context(|| format!("--model: cannot read {}", path.display()))?;
    let card = crate::model_card::ModelCard::read_for(path)?;
    let params = grasp_params(options.grasp_params.as_deref(), &card)?;
    check_model(path)?;
    let digest = format!("{}{}", String::from_utf8_lossy(&bytes), serde_json::to_string(&params)?);
    Ok((digest, card, params))
}

/// Loads `model` once as the sidecar will (`python -m ec_perception.detector check`): a file the
/// sidecar refuses would error every trial.
fn check_model(model: &std::path::Path) -> anyhow::Result<()> {
    let mut command = ec_rig::env::perception_module("detector")?;
    let out = command.arg("check").arg("--model").arg(model).output().context("starting python -m ec_perception.detector check")?;
    if out.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let reason = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("the model cannot be loaded");
    anyhow::bail!("--model: {}", reason.trim_start_matches("error: "))
}

/// A policy opens the kind of mechanism it was made from: a lock's lift-and-slide pushes a
/// drawer's handle about, and the reverse.
fn check_mechanism(path: &std::path::Path, policy: &Policy, scenes: &[String]) -> Result<(), TrialsError> {
    let from = &policy.provenance.scene;
    let Some(made) = policy.provenance.mechanism.clone().or_else(|| mechanism_kind(from)) else { return Ok(()) };
    for scene in scenes {
        if let Some(kind) = mechanism_kind(scene).filter(|k| *k != made) {
            return Err(TrialsError::WrongMechanism { policy: path.display().to_string(), made, from: from.clone(), kind, scene: scene.clone() });
        }
    }
    Ok(())
}
