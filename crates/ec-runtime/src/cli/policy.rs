//! `ec policy`: inspect EC policy files.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use ec_augment::Policy;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// A readable summary of a policy: steps, directions, forces, events, limits, provenance.
    #[command(after_help = "Examples:\n  ec policy show policy.json\n  ec policy show policy.json --json   # the validated file itself")]
    Show {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let Command::Show { file, json } = command;
    let policy = Policy::load(&file)?;
    if json {
        println!("{}", policy.to_json());
    } else {
        print!("{}", policy.describe());
    }
    Ok(ExitCode::SUCCESS)
}
