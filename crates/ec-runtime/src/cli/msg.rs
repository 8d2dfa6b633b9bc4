//! `ec msg`: the message contract shared with the Python sidecar.

use std::process::ExitCode;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Prints the message contract (compared with the Python mirror): names, sizes and field
    /// offsets of every IPC message, the constants carried in their fields, the iceoryx2 service
    /// names and the sensor-block order.
    Layout {
        /// One JSON object: {"messages", "constants", "services", "sensor_block"}.
        #[arg(long)]
        json: bool,
        /// Name the services under this session prefix (default: the placeholder `{prefix}`).
        #[arg(long)]
        prefix: Option<String>,
    },
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let Command::Layout { json, prefix } = command;
    let contract = ec_rig::contract::contract(prefix.as_deref());
    if json {
        println!("{}", serde_json::to_string(&contract)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("messages");
    for layout in &contract.messages {
        println!("  {} (size {}, align {})", layout.type_name, layout.size, layout.align);
        for f in &layout.fields {
            println!("    {:<16} offset {:>7}  size {:>7}", f.name, f.offset, f.size);
        }
    }
    println!("constants");
    for (name, group) in &contract.constants {
        println!("  {name} ({}{})", group.field, if group.bits { ", bits" } else { "" });
        let mut values: Vec<_> = group.values.iter().collect();
        values.sort_by_key(|(_, v)| **v);
        for (value_name, value) in values {
            println!("    {value_name:<16} {value}");
        }
    }
    println!("services (prefix {})", contract.services.prefix);
    for c in &contract.services.channels {
        println!("  {:<12} {:<28} {:<22} {}", c.channel, c.service, c.type_name, c.direction);
    }
    println!("sensor block (ec::RobotState fields filled from sensordata with one copy, in order)");
    for f in &contract.sensor_block {
        println!("  {:<16} offset {:>4}  sensordata[{}..{}]", f.name, f.offset, f.sensor_index, f.sensor_index + f.len);
    }
    Ok(ExitCode::SUCCESS)
}
