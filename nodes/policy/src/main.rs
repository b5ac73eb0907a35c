//! `seg-policy`: the learned policy in the graph, and its closed-loop evaluation.

use clap::{Parser, Subcommand};

/// SEG-Parking policy inference and evaluation.
#[derive(Debug, Parser)]
#[command(name = "seg-policy", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the policy node: `ego/state` + `ego/scan` -> `ego/cmd` (params: ckpt, role).
    Node(seg_policy_node::NodeArgs),
    /// Closed-loop evaluation of a checkpoint: the paper's table per split.
    Eval(seg_policy::cli::EvalArgs),
    /// Choose one of several checkpoints (a run's snapshots, seeds) on validation episodes.
    Select(seg_policy::cli::SelectArgs),
    /// Write a randomly initialised (untrained) checkpoint.
    Init(seg_policy::cli::InitArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Node(a) => seg_policy_node::main(&a),
        Command::Eval(a) => {
            seg_node::init_tracing(None);
            seg_policy::cli::run_eval(&a).map(|_| ())
        }
        Command::Select(a) => {
            seg_node::init_tracing(None);
            seg_policy::cli::run_select(&a).map(|_| ())
        }
        Command::Init(a) => seg_policy::cli::run_init(&a),
    }
}
