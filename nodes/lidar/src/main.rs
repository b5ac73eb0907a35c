//! `seg-lidar`: the lidar node of the graph. `seg-lidar node --help`.

use clap::{Parser, Subcommand};

/// The SEG-Parking lidar.
#[derive(Debug, Parser)]
#[command(name = "seg-lidar", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the lidar node: `ego/state` (+ `ov/state`) -> `ego/scan`, per tick.
    Node(seg_lidar_node::NodeArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Node(a) => seg_lidar_node::main(&a),
    }
}
