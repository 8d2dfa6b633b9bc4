//! `ec train detector`, `ec eval detector`, `ec dataset export|show`: the grasp detector's
//! commands, run by `python -m ec_perception.detector` in the venv (the detector lives beside the
//! simulation, in py/perception).

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Subcommand, ValueEnum};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Config {
    /// A small plain backbone for CPU (one stride-16 map, 128 channels; DESIGN §6).
    Fast,
    /// The paper's ResNet-50-FPN (trained from scratch here: no pretrained weights).
    R50fpn,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Input {
    Rgb,
    /// Colour plus depth as a fourth channel (a shape cue).
    Rgbd,
    /// Colour, depth, and the depth's relief as a fifth channel: how far each pixel stands out
    /// of the surface around it (a bar on a front, a knob on its housing, whatever their colours).
    RgbdRelief,
    /// By the dataset's grasped part: rgbd-relief for a bar handle (its yaw cue is the bar's own
    /// axis), else rgbd.
    Auto,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Photometric {
    None,
    /// Hue, saturation, grayscale, blur, brightness/contrast.
    Colour,
    /// Colour, plus a random colour (dark ones included) for the part nearest the camera in the
    /// box: the demonstrated knob's colour is not another knob's.
    Knob,
    /// Whole raised parts (found by their relief) in random colours, by chance also the plane
    /// they stand on, and 30 % of the images without colour (depth and relief alone).
    Surface,
    /// By the dataset's grasped part: surface for a bar handle, else knob.
    Auto,
    /// Colour, plus channel shuffles, pasted flat blobs of random colours, erasing, background
    /// blends outside the box and depth noise.
    Scene,
}

#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Train the grasp detector (Faster R-CNN with a yaw head) from scratch on a dataset.
    ///
    /// Holds out ~10 % of the frames (contiguous blocks: neighbouring funnel frames are
    /// near-duplicates), shows the losses as it goes, checkpoints to --out at least every 2
    /// minutes (Ctrl-C leaves a usable model), and saves the loss curves as <out>.losses.png.
    #[command(
        after_help = "Examples:\n  ec train detector --dataset dataset.mcap --config fast --out aug.pt\n  ec train detector --dataset dataset.mcap --config fast --out aug.pt --minutes 10\n  ec train detector --dataset baseline-dataset.mcap --config fast --out baseline.pt --minutes 10\n  ec eval detector --model aug.pt --dataset other.mcap --json"
    )]
    Detector {
        #[arg(long, value_name = "FILE.mcap")]
        dataset: PathBuf,
        #[arg(long, value_enum, default_value_t = Config::Fast)]
        config: Config,
        #[arg(long, value_name = "FILE.pt")]
        out: PathBuf,
        /// Replace --out (and its model card) if they exist
        #[arg(long)]
        force: bool,
        /// Training time budget (wall clock); the learning-rate schedule spans it.
        #[arg(long, default_value_t = 10.0, allow_negative_numbers = true, value_parser = super::args::positive)]
        minutes: f64,
        /// Stop after this many iterations (tests, quick checks).
        #[arg(long)]
        iterations: Option<u64>,
        /// What the network sees. `auto` (the default): rgbd-relief for a bar handle's dataset,
        /// rgbd for a knob's (each measured best on mechanisms it never saw).
        #[arg(long, value_enum, default_value_t = Input::Auto)]
        input: Input,
        /// Appearance augmentation. `auto` (the default): surface for a bar handle's dataset
        /// (drawer 2's bar found in 15 of 20 trials, 0 with knob), knob for a knob's (best on
        /// locks it never saw).
        #[arg(long, value_enum, default_value_t = Photometric::Auto)]
        photometric: Photometric,
        /// In-plane rotation about the principal point (a roll of the camera; the label's yaw and
        /// box turn with it): every yaw at every distance, whatever the funnel's path.
        #[arg(long, default_value_t = false, action = clap::ArgAction::Set, value_name = "BOOL")]
        rotate: bool,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Evaluate a detector on a dataset: recall at IoU ≥ 0.5 of the top box, false positives on
    /// negatives, centre error (px), yaw error (°), inference ms per frame.
    #[command(
        after_help = "Examples:\n  ec eval detector --model aug.pt --dataset lock2-dataset.mcap\n  ec eval detector --model aug.pt --dataset lock2-dataset.mcap --json\n  ec eval detector --model aug.pt --dataset lock2-dataset.mcap --rotate 40   # a rolled copy: the yaw must follow"
    )]
    Detector {
        #[arg(long, value_name = "FILE.pt")]
        model: PathBuf,
        #[arg(long, value_name = "FILE.mcap")]
        dataset: PathBuf,
        /// Evaluate on a copy of the set rolled about the optical axis by this many degrees (the
        /// yaw must follow; a model that remembers the funnel's path does not).
        #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
        rotate: Option<f64>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Export a dataset as COCO JSON + PNGs (yaw as an extra annotation field).
    #[command(after_help = "Examples:\n  ec dataset export dataset.mcap --coco coco/")]
    Export {
        dataset: PathBuf,
        #[arg(long, value_name = "DIR")]
        coco: PathBuf,
    },
    /// A contact sheet of labelled frames (boxes and yaw drawn) as PNG.
    #[command(after_help = "Examples:\n  ec dataset show dataset.mcap --out sheet.png")]
    Show {
        dataset: PathBuf,
        #[arg(long, value_name = "FILE.png")]
        out: PathBuf,
    },
}

fn name<T: ValueEnum>(value: T) -> String {
    value.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default()
}

pub fn train(command: TrainCommand) -> anyhow::Result<ExitCode> {
    let TrainCommand::Detector { dataset, config, out, force, minutes, iterations, input, photometric, rotate, seed } = command;
    anyhow::ensure!(minutes > 0.0 && minutes.is_finite(), "--minutes must be positive (got {minutes})");
    // Before any work: where the model, its checkpoints and its card go.
    super::args::check_output("--out", &out, force)?;
    super::args::check_output("--out (its model card)", &ec_runtime::model_card::ModelCard::path_for(&out), force)?;
    if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        ec_rig::env::ensure_writable_dir(dir).with_context(|| format!("--out: cannot write the model into {}", dir.display()))?;
    }
    let mut args: Vec<OsString> =
        vec!["train".into(), "--dataset".into(), dataset.clone().into(), "--config".into(), name(config).into(), "--out".into(), out.clone().into()];
    args.extend(["--minutes".into(), minutes.to_string().into(), "--input".into(), name(input).into(), "--photometric".into(), name(photometric).into()]);
    args.extend(["--seed".into(), seed.to_string().into()]);
    if rotate {
        args.push("--rotate".into());
    }
    if let Some(n) = iterations {
        args.extend(["--iterations".into(), n.to_string().into()]);
    }
    let code = detector(args)?;
    if code == ExitCode::SUCCESS || out.exists() {
        // Also after Ctrl-C: the checkpoint is a usable model and gets its card.
        let card = ec_runtime::model_card::ModelCard::write_for(&out, &dataset, name(config).as_str())?;
        eprintln!("model card: {}", card.display());
    }
    Ok(code)
}

pub fn eval(command: EvalCommand) -> anyhow::Result<ExitCode> {
    let EvalCommand::Detector { model, dataset, rotate, json } = command;
    let mut args: Vec<OsString> = vec!["eval".into(), "--model".into(), model.into(), "--dataset".into(), dataset.into()];
    if let Some(deg) = rotate {
        anyhow::ensure!(deg.is_finite(), "--rotate must be a finite angle in degrees (got {deg})");
        args.extend(["--rotate".into(), deg.to_string().into()]);
    }
    if json {
        args.push("--json".into());
    }
    detector(args)
}

pub fn dataset(command: DatasetCommand) -> anyhow::Result<ExitCode> {
    let args: Vec<OsString> = match command {
        DatasetCommand::Export { dataset, coco } => vec!["export".into(), dataset.into(), "--coco".into(), coco.into()],
        DatasetCommand::Show { dataset, out } => vec!["show".into(), dataset.into(), "--out".into(), out.into()],
    };
    detector(args)
}

/// Runs the Python side in the foreground (its progress bar and messages go straight to the
/// terminal); its exit status is ours. Ctrl-C reaches it too: training saves a checkpoint first.
fn detector(args: Vec<OsString>) -> anyhow::Result<ExitCode> {
    let mut command = ec_rig::env::perception_module("detector")?;
    let status = command.args(&args).status().context("starting python -m ec_perception.detector")?;
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(code) => ExitCode::from(code.clamp(1, 255) as u8),
        // Killed by a signal: 128 + signal, as a shell reports it.
        None => ExitCode::from(130),
    })
}
