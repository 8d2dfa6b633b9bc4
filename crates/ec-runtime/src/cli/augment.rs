//! `ec augment`: augment a demonstration by interaction.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Subcommand, ValueEnum};
use ec_runtime::contact::{self, AugmentOptions};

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
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let Command::Contact { demo, out, method, record, force, json } = command;
    super::prepare_output("--out", &out, force)?;
    if let Some(path) = &record {
        anyhow::ensure!(method == Method::Augmented, "--record: the demonstration method does not interact; nothing to record");
        super::prepare_output("--record", path, force)?;
    }
    check_writable("--out", &out)?;
    let options = AugmentOptions { demo, out, record, overwrite: force, params: Default::default(), urdf: ec_runtime::env::default_urdf() };
    let summary = match method {
        Method::Augmented => contact::augment(&options)?,
        Method::Demonstration => contact::demonstration_policy(&options)?,
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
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
    }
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
    ec_runtime::env::ensure_writable_dir(&dir).map_err(|e| anyhow::anyhow!("{option}: cannot write to {}: {e}", dir.display()))
}
