//! `seg-study`: the whole study of the paper (collect, data set, five methods, evaluation,
//! report). `seg-study --help`; the stages are in the crate docs (`study/src/lib.rs`).

use clap::Parser;

/// The whole study: collect, build the data set, train the five methods, evaluate, report.
#[derive(Debug, Parser)]
#[command(name = "seg-study", version, about)]
struct Cli {
    #[command(flatten)]
    args: seg_study::ReproduceArgs,
}

fn main() -> anyhow::Result<()> {
    seg_common::logging::Logging { default_filter: "info,tiny_skia=error", ..Default::default() }.init();
    let report = seg_study::run(&Cli::parse().args)?;
    println!("{}", report.display());
    Ok(())
}
