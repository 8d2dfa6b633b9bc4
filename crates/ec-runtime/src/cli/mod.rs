//! Subcommands of `ec`.

pub(crate) mod args;
mod augment;
mod bench;
mod demo;
mod detector;
mod doctor;
mod kin;
mod msg;
mod policy;
mod reproduce;
mod run;
mod scene;
mod trials;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "ec",
    version = concat!(env!("CARGO_PKG_VERSION"), " (", env!("EC_BUILD_COMMIT"), ")"),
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
    Reproduce(reproduce::Args),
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
        Commands::Reproduce(args) => reproduce::run(args),
    }
}
