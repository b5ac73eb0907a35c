//! `seg-viewer`: the viewer node of the graph. `seg-viewer node --help`.

use clap::{Parser, Subcommand};

/// The SEG-Parking viewer (rerun).
#[derive(Debug, Parser)]
#[command(name = "seg-viewer", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the viewer node: every topic of the namespace -> rerun.
    Node(seg_viewer::node::NodeArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Node(a) => seg_viewer::node::main(&a),
    }
}
