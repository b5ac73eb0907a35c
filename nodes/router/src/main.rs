//! `seg-router`: a zenoh router for node graphs that span hosts (`seg-router --help`).
//!
//! The nodes of each host run in client mode (`[zenoh] mode = "client"`, `connect =
//! ["tcp/ROUTER:7447"]`) and talk through it; it is zenohd's routing role on the
//! workspace's zenoh (1.10.2, TCP only), without zenohd's plugins or admin space, so it
//! needs no separate install. `zenohd` 1.10.2 works the same way in its place.

use clap::Parser;
use seg_node::{CommonArgs, Mode, Shutdown};

/// A zenoh router for SEG-Parking graphs across hosts: listens on `--listen` (default
/// `tcp/0.0.0.0:7447`), routes between the clients and peers connected to it, and stops
/// on SIGINT or SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "seg-router", version, about, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

/// The port zenoh routers listen on by default.
const DEFAULT_LISTEN: &str = "tcp/0.0.0.0:7447";

fn main() -> anyhow::Result<()> {
    let mut cli = Cli::parse();
    seg_node::init_tracing(cli.common.log_level.as_deref());
    cli.common.mode = Some(Mode::Router);
    if cli.common.listen.is_empty() {
        cli.common.listen.push(DEFAULT_LISTEN.to_owned());
    }
    let shutdown = Shutdown::on_signals();
    let session = seg_node::open_session(&cli.common)?;
    tracing::info!(zid = %session.zid(), listen = ?cli.common.listen, "router up");
    // One line on stdout once the listeners are bound: what scripts and tests wait for.
    println!("seg-router: listening on {}", cli.common.listen.join(", "));
    shutdown.wait();
    tracing::info!("router stopping");
    drop(session);
    Ok(())
}
