//! `ec msg`: message definitions shared with the Python sidecar.

use std::process::ExitCode;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Prints names, sizes and field offsets of every IPC message (compared with the Python mirror).
    Layout {
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let Command::Layout { json } = command;
    let layouts = ec_runtime::messages::layouts();
    if json {
        println!("{}", serde_json::to_string(&layouts)?);
    } else {
        for layout in &layouts {
            println!("{} (size {}, align {})", layout.type_name, layout.size, layout.align);
            for f in &layout.fields {
                println!("  {:<16} offset {:>7}  size {:>7}", f.name, f.offset, f.size);
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
