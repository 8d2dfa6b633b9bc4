//! `ec augment`: augment a demonstration by interaction.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Subcommand, ValueEnum};
use ec_runtime::augment::contact::{self, AugmentOptions};
use ec_runtime::augment::vision::{self, VisionOptions};
use ec_runtime::augment::DatasetMethod;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Algorithm 1: force directions found by interaction (the paper's method).
    Augmented,
    /// The baseline ([li23ral]): force directions from the demonstration, no interaction.
    Demonstration,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Contact augmentation (Algorithm 1): probe force hypotheses in the demonstration's scene and
    /// write the EC policy (JSON).
    ///
    /// Resets the demonstration's scene (name and seed from the file), takes the demonstrated
    /// grasp (joint move to the recorded approach start, approach, close), then for each segment
    /// applies each force hypothesis (next motion, previous motion, gravity) with no commanded
    /// motion, keeps the first that holds still after the play settled, and moves on with the
    /// adaptive compliant controller until a contact event. `--method demonstration` writes the
    /// baseline from the demonstration alone.
    #[command(
        after_help = "Examples:\n  ec demo record --scene lock1 --seed 0 --out demo.mcap\n  ec augment contact --demo demo.mcap --out policy.json --record aug.mcap\n  ec augment contact --demo demo.mcap --method demonstration --out baseline.json\n  ec policy show policy.json"
    )]
    Contact {
        /// A demonstration recorded by `ec demo record`.
        #[arg(long, value_name = "FILE.mcap")]
        demo: PathBuf,
        /// The policy file to write.
        #[arg(long, value_name = "FILE.json")]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Method::Augmented)]
        method: Method,
        /// Record the augmentation (every tick, the phases and each hypothesis test) to MCAP.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Replace --out / --record if they exist.
        #[arg(long)]
        force: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Vision augmentation: drive the wrist camera along a funnel around the demonstrated grasp
    /// pose and write a labelled dataset (MCAP; docs/vision-dataset.md).
    ///
    /// Resets the demonstration's scene (the object stays where it was), moves to the recorded
    /// approach start, then follows a spiral narrowing from ~0.45 m to a few cm above the grasp
    /// pose with the yaw varied over the gripper's symmetric range, lateral offsets across the
    /// image and a share of views with the target out of view, rendering a frame every 20 ms of
    /// simulated time. Each label (box of a square of the demonstrated gripper width around the
    /// grasp position, yaw, visible/out of view/occluded) comes from forward kinematics and the
    /// intrinsics only. `--method demonstration` labels the demonstration's own approach frames
    /// instead (the baseline dataset).
    #[command(
        after_help = "Examples:\n  ec augment vision --demo demo.mcap --out dataset.mcap\n  ec augment vision --demo demo.mcap --out dataset.mcap --images 500 --seed 3\n  ec augment vision --demo demo.mcap --method demonstration --out baseline-dataset.mcap\n  ec dataset show dataset.mcap --out sheet.png\n  ec train detector --dataset dataset.mcap --config fast --out aug.pt"
    )]
    Vision {
        /// A demonstration recorded by `ec demo record`.
        #[arg(long, value_name = "FILE.mcap")]
        demo: PathBuf,
        /// The dataset to write.
        #[arg(long, value_name = "FILE.mcap")]
        out: PathBuf,
        /// Images to capture (the demonstration method: at most this many of its frames).
        #[arg(long, default_value_t = ec_runtime::augment::vision::DEFAULT_IMAGES, allow_negative_numbers = true, value_parser = parse_images)]
        images: usize,
        #[arg(long, value_enum, default_value_t = Method::Augmented)]
        method: Method,
        /// Seed of the funnel's random choices (tilts, offsets, negatives).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Replace --out if it exists.
        #[arg(long)]
        force: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Contact { demo, out, method, record, force, json } => run_contact(demo, out, method, record, force, json),
        Command::Vision { demo, out, images, method, seed, force, json } => run_vision(demo, out, images, method, seed, force, json),
    }
}

fn run_vision(demo: PathBuf, out: PathBuf, images: usize, method: Method, seed: u64, force: bool, json: bool) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(images > 0, "--images must be at least 1 (got 0)");
    // With --force an existing dataset is replaced only when the new one is complete.
    match std::fs::symlink_metadata(&out) {
        Ok(meta) if meta.is_dir() => anyhow::bail!("--out: {} is a directory", out.display()),
        Ok(_) if !force => anyhow::bail!("--out: {} exists; pass --force to replace it", out.display()),
        _ => {}
    }
    check_writable("--out", &out)?;
    let method = match method {
        Method::Augmented => DatasetMethod::Augmented,
        Method::Demonstration => DatasetMethod::Demonstration,
    };
    let options = VisionOptions { demo, out, images, seed, urdf: ec_rig::env::default_urdf(), overwrite: force, method, progress: !json };
    let summary = vision::build_dataset(&options)?;
    super::args::print_summary(json, &summary, |summary| {
        println!(
            "{} dataset: {} images ({} positives, {} out of view, {} occluded) → {}",
            summary.kind,
            summary.images,
            summary.positives,
            summary.out_of_view,
            summary.occluded,
            summary.out.display()
        );
        println!(
            "  {:.1} s wall ({:.0} images/s), {:.1} s simulated, {:.1} MB ({:.0} MB per 1000 images), largest wrist force {:.1} N",
            summary.wall_s, summary.images_per_s, summary.sim_s, summary.megabytes, summary.mb_per_1000_images, summary.max_force_n
        );
        if let Some(b) = summary.grasp_below_surface_m {
            println!("  grasp position {:.1} mm below the surface seen at the box centre", b * 1000.0);
        }
        if summary.interrupted {
            println!("  interrupted: the dataset holds the frames captured until then");
        }
    })?;
    Ok(if summary.interrupted { ExitCode::from(130) } else { ExitCode::SUCCESS })
}

fn run_contact(demo: PathBuf, out: PathBuf, method: Method, record: Option<PathBuf>, force: bool, json: bool) -> anyhow::Result<ExitCode> {
    super::args::check_output("--out", &out, force)?;
    if let Some(path) = &record {
        anyhow::ensure!(method == Method::Augmented, "--record: the demonstration method does not interact; nothing to record");
        super::args::check_output("--record", path, force)?;
    }
    check_writable("--out", &out)?;
    let options = AugmentOptions { demo, out, record, overwrite: force, params: Default::default(), urdf: ec_rig::env::default_urdf() };
    let summary = match method {
        Method::Augmented => contact::augment(&options)?,
        Method::Demonstration => contact::demonstration_policy(&options)?,
    };
    super::args::print_summary(json, &summary, |summary| {
        println!("{} policy with {} steps → {}", summary.kind, summary.steps, summary.policy.display());
        for line in &summary.summary {
            println!("  {line}");
        }
        if summary.fallback_steps > 0 {
            println!("  warning: {} step(s) use the fallback (no hypothesis held still)", summary.fallback_steps);
        }
        if let Some(r) = &summary.record {
            println!("recording: {}", r.display());
        }
        println!("{:.1} s simulated in {:.1} s", summary.sim_time_s, summary.wall_time_s);
    })?;
    Ok(ExitCode::SUCCESS)
}

/// Fails early (before the simulation) when the directory of `path` cannot take a file.
fn check_writable(option: &str, path: &std::path::Path) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        anyhow::bail!("{option}: directory {} does not exist", dir.display());
    }
    ec_rig::env::ensure_writable_dir(&dir).map_err(|e| anyhow::anyhow!("{option}: cannot write to {}: {e}", dir.display()))
}

/// `--images`: ≥ 1, and at most [`MAX_IMAGES`].
fn parse_images(text: &str) -> Result<usize, String> {
    let n = super::args::positive_count(text)?;
    usize::try_from(n).ok().filter(|&n| n <= MAX_IMAGES).ok_or_else(|| format!("at most {MAX_IMAGES} images (a funnel of 2500 takes ~100 MB)"))
}

/// The most images one dataset may hold: 100 000 frames are ~4 GB on disk.
const MAX_IMAGES: usize = 100_000;
