//! `seg-expert`: the expert driver node of the graph. `seg-expert node --help`.

use clap::{Parser, Subcommand};

/// The SEG-Parking expert (hybrid A* + LQR).
#[derive(Debug, Parser)]
#[command(name = "seg-expert", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run an expert driver node: `{agent}/state` -> `{agent}/expert` + `{agent}/cmd`.
    Node(seg_expert_node::NodeArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Node(a) => seg_expert_node::main(&a),
    }
}
