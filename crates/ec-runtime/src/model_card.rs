//! The model card: what the runtime needs to know about a trained detector, written next to it as
//! `<model>.json` by `ec train detector` (the weights file itself is for Python). Fields:
//! `docs/vision-dataset.md`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_augment::vision::{KnobPrior, YawPrior};
use serde::Serialize;

/// See the module docs.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ModelCard {
    pub model: String,
    pub config: String,
    /// The training dataset's kind: `augmented` (the funnel) or `demonstration` (the baseline).
    pub method: String,
    pub dataset: String,
    pub scene: String,
    /// The demonstrated gripper width the labels used (m).
    pub grasp_width: f64,
    /// How far the grasp position lies below the surface seen at the box centre (m).
    pub grasp_below_surface: f64,
    /// Where the finger axis lies relative to the part's dominant edges, learned on the
    /// dataset's labelled frames (absent for datasets made before it existed, or where no frame's
    /// depth geometry was believable: the grasp then takes the yaw head's yaw).
    #[serde(default)]
    pub yaw_prior: Option<YawPrior>,
    /// How far the grasp lies below the knob's top, learned likewise (absent: no refinement).
    #[serde(default)]
    pub knob_prior: Option<KnobPrior>,
    /// The demonstrated grasp pose (base frame; x, y, z, qw, qx, qy, qz): its approach is the
    /// grasp's (absent: straight down, as for cards made before drawers).
    #[serde(default)]
    pub grasp_pose: Option<[f64; 7]>,
    /// The funnel's turn about the approach (rad, from the grasp's): the dataset's `roll_centre`.
    #[serde(default)]
    pub roll_centre: f64,
    /// FNV-1a of the model file the card was written for: a card beside other weights (another
    /// training, another dataset) is refused (absent in cards made before it existed).
    #[serde(default)]
    pub model_digest: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelCardError {
    #[error("{path}: no model card (train the model with `ec train detector`, which writes it)")]
    Missing { path: PathBuf },
    #[error("{path}: not a model card: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: not a dataset of `ec augment vision` (no 'dataset' metadata with {field})")]
    NotADataset { path: PathBuf, field: &'static str },
    #[error("{card}: this model card was written for other weights than {model} (trained again, or the card of another dataset's model): retrain with `ec train detector` or put the model's own card beside it")]
    OtherModel { card: PathBuf, model: PathBuf },
}

impl ModelCard {
    pub fn path_for(model: &Path) -> PathBuf {
        let mut name = model.as_os_str().to_os_string();
        name.push(".json");
        PathBuf::from(name)
    }

    /// Writes the card of `model`, trained on `dataset` with `config`.
    pub fn write_for(model: &Path, dataset: &Path, config: &str) -> anyhow::Result<PathBuf> {
        // The dataset's description is written last, after the frames.
        let mut reader = ec_rig::recording::Reader::open(dataset)?;
        for message in reader.by_ref() {
            message?;
        }
        let meta = reader.metadata().get("dataset").cloned().unwrap_or_default();
        let get = |field: &'static str| meta.get(field).cloned().ok_or(ModelCardError::NotADataset { path: dataset.into(), field });
        let number = |field: &'static str| -> anyhow::Result<f64> { Ok(get(field)?.parse::<f64>().unwrap_or(0.0)) };
        let card = ModelCard {
            model: model.display().to_string(),
            config: config.into(),
            method: get("kind")?,
            dataset: dataset.display().to_string(),
            scene: get("scene")?,
            grasp_width: number("grasp_width")?,
            grasp_below_surface: number("grasp_below_surface")?,
            yaw_prior: meta.get("yaw_prior").and_then(|p| serde_json::from_str(p).ok()),
            knob_prior: meta.get("knob_prior").and_then(|p| serde_json::from_str(p).ok()),
            grasp_pose: meta.get("grasp_pose").and_then(|p| serde_json::from_str(p).ok()),
            roll_centre: meta.get("roll_centre").and_then(|p| p.parse().ok()).unwrap_or(0.0),
            model_digest: Some(file_digest(model).with_context(|| format!("reading {}", model.display()))?),
        };
        let path = Self::path_for(model);
        std::fs::write(&path, serde_json::to_string_pretty(&card)? + "\n").with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }

    pub fn read_for(model: &Path) -> Result<Self, ModelCardError> {
        let path = Self::path_for(model);
        let text = std::fs::read_to_string(&path).map_err(|_| ModelCardError::Missing { path: path.clone() })?;
        let card: Self = serde_json::from_str(&text).map_err(|e| ModelCardError::Invalid { path: path.clone(), message: e.to_string() })?;
        if let Some(digest) = &card.model_digest {
            // A model that cannot be read is reported where it is loaded.
            if file_digest(model).is_ok_and(|d| d != *digest) {
                return Err(ModelCardError::OtherModel { card: path, model: model.into() });
            }
        }
        Ok(card)
    }
}

/// FNV-1a of a file's bytes, as hex.
fn file_digest(path: &Path) -> std::io::Result<String> {
    let mut h = ec_rig::session::Fnv::default();
    std::hash::Hasher::write(&mut h, &std::fs::read(path)?);
    Ok(format!("{:016x}", std::hash::Hasher::finish(&h)))
}
