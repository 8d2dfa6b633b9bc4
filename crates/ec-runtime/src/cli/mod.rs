//! Subcommands of `ec`.

mod augment;
mod bench;
mod demo;
mod detector;
mod doctor;
mod kin;
mod msg;
mod policy;
mod run;
mod scene;
mod trials;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "ec",
    version,
    about = "One-shot learning from demonstration with environmental constraints, in MuJoCo",
    after_help = "Examples:\n  ec doctor\n  ec run --scene empty --target 0.45,0.1,0.35,0.3 --duration 2 --record runs/reach.mcap\n  ec kin fk --q 0,-0.785,0,-2.356,0,1.571,0.785\n  ec bench loop --json\n  ec scene render --scene lock2 --seed 3 --out lock2.png\n  ec demo record --scene lock1 --seed 0 --out demo.mcap\n  ec demo segments demo.mcap --json\n  ec demo plot demo.mcap --out force.png"
)]
pub struct Cli {
    /// Print debug logs (also: EC_LOG=debug).
    #[arg(long, short, global = true)]
    pub verbose: bool,
    #[command(subcommand)]
    pub command: Commands,
}

#[derive(Debug, Subcommand)]
pub enum Commands {
    Doctor(doctor::Args),
    Run(run::Args),
    #[command(subcommand)]
    Kin(kin::Command),
    #[command(subcommand)]
    Bench(bench::Command),
    #[command(subcommand)]
    Msg(msg::Command),
    #[command(subcommand)]
    Demo(demo::Command),
    #[command(subcommand)]
    Scene(scene::Command),
    #[command(subcommand)]
    Augment(augment::Command),
    #[command(subcommand)]
    Policy(policy::Command),
    #[command(subcommand)]
    Trials(trials::Command),
    #[command(subcommand)]
    Train(detector::TrainCommand),
    #[command(subcommand)]
    Eval(detector::EvalCommand),
    #[command(subcommand)]
    Dataset(detector::DatasetCommand),
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Commands::Doctor(args) => doctor::run(args),
        Commands::Run(args) => run::run(args),
        Commands::Kin(cmd) => kin::run(cmd),
        Commands::Bench(cmd) => bench::run(cmd),
        Commands::Msg(cmd) => msg::run(cmd),
        Commands::Demo(cmd) => demo::run(cmd),
        Commands::Scene(cmd) => scene::run(cmd),
        Commands::Augment(cmd) => augment::run(cmd),
        Commands::Policy(cmd) => policy::run(cmd),
        Commands::Trials(cmd) => trials::run(cmd),
        Commands::Train(cmd) => detector::train(cmd),
        Commands::Eval(cmd) => detector::eval(cmd),
        Commands::Dataset(cmd) => detector::dataset(cmd),
    }
}

/// Parses "a,b,c" into numbers, naming the option and the offending value on error.
pub fn parse_numbers(option: &str, text: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|part| {
            let part = part.trim();
            part.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow::anyhow!("{option}: '{part}' is not a number (expected comma-separated numbers, e.g. {option} 0.4,0,0.3)"))
        })
        .collect()
}

// Value parsers for numeric options. With `allow_negative_numbers = true` on the argument, a
// value like `-1` reaches them (instead of clap's "unexpected argument"), and the error names the
// option and the value: "invalid value '-1' for '--seed <SEED>': a seed is a whole number >= 0".

/// A seed: a whole number ≥ 0.
pub fn seed(text: &str) -> Result<u64, String> {
    text.trim().parse::<u64>().map_err(|_| "a seed is a whole number >= 0".to_string())
}

/// A count: a whole number ≥ 0.
pub fn count(text: &str) -> Result<u64, String> {
    text.trim().parse::<u64>().map_err(|_| "expected a whole number >= 0".to_string())
}

/// Any finite number (no nan, no inf).
pub fn finite(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err("expected a finite number".to_string()),
        Err(_) => Err("not a number".to_string()),
    }
}

/// A duration in seconds: finite and > 0.
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    match finite(text) {
        Ok(v) if v > 0.0 => Ok(v),
        Ok(_) => Err("expected a positive number of seconds".to_string()),
        Err(e) => Err(format!("{e} (expected a positive number of seconds)")),
    }
}

/// Before recording to `path`: refuse an existing file unless `force`, which removes it.
pub fn prepare_output(option: &str, path: &std::path::Path, force: bool) -> anyhow::Result<()> {
    match std::fs::symlink_metadata(path) {
        Err(_) => Ok(()),
        Ok(meta) if meta.is_dir() => anyhow::bail!("{option}: {} is a directory", path.display()),
        Ok(_) if !force => anyhow::bail!("{option}: {} exists; pass --force to overwrite it", path.display()),
        Ok(_) => std::fs::remove_file(path).map_err(|e| anyhow::anyhow!("{option}: cannot replace {}: {e}", path.display())),
    }
}
