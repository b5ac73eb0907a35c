//! `seg-viewer`: the viewer node of the graph (`seg-viewer node --help`) and the
//! recording converter (`seg-viewer replay --help`).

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
    /// Convert a recording (MCAP file or run folder) into rerun, as fast as possible:
    /// the same picture as the live node. `seg-bag play FILE --rerun ...` runs this.
    Replay(seg_viewer::replay::ReplayArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Node(a) => seg_viewer::node::main(&a),
        Command::Replay(a) => seg_viewer::replay::main(&a),
    }
}
