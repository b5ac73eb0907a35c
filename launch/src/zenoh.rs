//! Zenoh wiring without multicast and without a router.
//!
//! In `peer` mode the launcher gives every node its own loopback TCP port (chosen by the
//! OS: bind `127.0.0.1:0`, read the port, release it) and writes one config per node:
//! listen on its own endpoint, connect to every other node's endpoint. Zenoh peers retry
//! a configured `connect` endpoint in the background until the other side is up
//! (`timeout_ms: -1`, `exit_on_failure: false`), so start order does not matter for
//! connectivity and a respawned node (same port) reconnects to everyone. Each pair of
//! peers ends up with one session (zenoh merges the two directions by peer id).
//! Multicast scouting stays off unless the graph turns it on; gossip stays on so that
//! peers learned through an extra endpoint (a router, a remote peer) are connected too.
//!
//! With `[graph] worlds` > 1 each world is its own mesh: a node connects to the nodes of
//! its world only.
//!
//! In `client` mode nodes only connect to the graph's `connect` endpoints (a zenohd
//! router), waiting for it indefinitely.
//!
//! The port is free when the launcher reads it; another process could take it before
//! the node binds it. On a machine running one graph at a time this does not happen in
//! practice, and the node then fails loudly (`listen.exit_on_failure: true`).

use std::net::{Ipv4Addr, TcpListener};

use serde_json::{Value, json};

use crate::config::ZenohMode;
use crate::graph::Graph;

/// Retry schedule of `connect` endpoints: start fast (peers come up within
/// milliseconds of each other), back off to one attempt per second.
const RETRY_INIT_MS: u64 = 50;
const RETRY_MAX_MS: u64 = 1000;

/// One free loopback TCP port per entry of the graph in peer mode, none in client mode.
/// All listeners are held until every port is read, so the ports are distinct.
pub fn allocate_ports(graph: &Graph) -> std::io::Result<Vec<Option<u16>>> {
    if graph.zenoh.mode == ZenohMode::Client {
        return Ok(vec![None; graph.nodes.len()]);
    }
    let listeners =
        graph.nodes.iter().map(|_| TcpListener::bind((Ipv4Addr::LOCALHOST, 0))).collect::<std::io::Result<Vec<_>>>()?;
    listeners.iter().map(|l| l.local_addr().map(|a| Some(a.port()))).collect()
}

/// The loopback endpoint of a port.
pub fn loopback_endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// The zenoh config of node `index`, given every node's port from [`allocate_ports`].
pub fn node_config(graph: &Graph, index: usize, ports: &[Option<u16>]) -> Value {
    let z = &graph.zenoh;
    let retry = json!({
        "period_init_ms": RETRY_INIT_MS,
        "period_max_ms": RETRY_MAX_MS,
        "period_increase_factor": 2,
    });
    // Peers of the node's own world only: worlds share no link (gossip cannot join them).
    let world = |i: usize| graph.nodes.get(i).map(|n| n.world);
    let mut connect: Vec<String> = ports
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != index && world(*i) == world(index))
        .filter_map(|(_, p)| p.map(loopback_endpoint))
        .collect();
    connect.extend(z.connect.iter().cloned());
    let mode = match z.mode {
        ZenohMode::Peer => "peer",
        ZenohMode::Client => "client",
    };
    let mut config = json!({
        "mode": mode,
        "connect": {
            "endpoints": connect,
            "timeout_ms": -1,
            "exit_on_failure": false,
            "retry": retry,
        },
        "scouting": {
            "multicast": { "enabled": z.multicast_scouting },
            "gossip": { "enabled": true },
        },
    });
    if z.mode == ZenohMode::Peer {
        let mut listen: Vec<String> = ports.get(index).copied().flatten().map(loopback_endpoint).into_iter().collect();
        listen.extend(z.listen.iter().cloned());
        config["listen"] = json!({
            "endpoints": listen,
            "timeout_ms": 0,
            "exit_on_failure": true,
        });
    }
    config
}

/// [`node_config`] as the JSON5 text written to `{run_dir}/zenoh/{node}.json5` (strict
/// JSON under a comment line, which JSON5 allows).
pub fn node_config_text(graph: &Graph, index: usize, ports: &[Option<u16>]) -> String {
    let body = serde_json::to_string_pretty(&node_config(graph, index, ports)).unwrap_or_else(|_| "{}".to_owned());
    let name = graph.nodes.get(index).map_or("?", |n| n.name.as_str());
    format!("// zenoh config of node `{name}` in graph `{}`, written by seg-launch\n{body}\n", graph.graph.name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::SourceFile;
    use crate::graph::{ExecutableLookup, LoadOptions, load_str};

    fn graph(zenoh: &str) -> Graph {
        let text = format!(
            "[graph]\nname = \"g\"\n[zenoh]\n{zenoh}\n\
             [[node]]\nname = \"a\"\nexecutable = \"x\"\nends_graph = true\n\
             [[node]]\nname = \"b\"\nexecutable = \"x\"\n\
             [[node]]\nname = \"c\"\nexecutable = \"x\"\n"
        );
        let options = LoadOptions { executables: ExecutableLookup::Skip, ..LoadOptions::default() };
        load_str(&SourceFile::new("g.toml", text), &[], &options).unwrap()
    }

    fn strings(v: &serde_json::Value) -> Vec<String> {
        v.as_array().unwrap().iter().map(|s| s.as_str().unwrap().to_owned()).collect()
    }

    #[test]
    fn peer_configs_form_a_full_mesh_on_loopback() {
        let g = graph("connect = [\"tcp/10.0.0.2:7447\"]");
        let ports = allocate_ports(&g).unwrap();
        let ports_only: Vec<u16> = ports.iter().map(|p| p.unwrap()).collect();
        let mut distinct = ports_only.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 3, "distinct ports: {ports_only:?}");
        for i in 0..3 {
            let text = node_config_text(&g, i, &ports);
            // What the nodes' zenoh will read: JSON5 (a comment line, then JSON).
            let parsed: serde_json::Value = json5::from_str(&text).unwrap();
            assert_eq!(parsed["mode"], "peer");
            assert_eq!(strings(&parsed["listen"]["endpoints"]), vec![format!("tcp/127.0.0.1:{}", ports_only[i])]);
            let mut expected: Vec<String> =
                (0..3).filter(|&j| j != i).map(|j| format!("tcp/127.0.0.1:{}", ports_only[j])).collect();
            expected.push("tcp/10.0.0.2:7447".into());
            assert_eq!(strings(&parsed["connect"]["endpoints"]), expected);
            assert_eq!(parsed["connect"]["timeout_ms"], -1);
            assert_eq!(parsed["connect"]["exit_on_failure"], false);
            assert_eq!(parsed["scouting"]["multicast"]["enabled"], false);
            assert_eq!(parsed["scouting"]["gossip"]["enabled"], true);
        }
    }

    #[test]
    fn client_configs_only_connect_to_the_router() {
        let g = graph("mode = \"client\"\nconnect = [\"tcp/10.0.0.2:7447\"]");
        let ports = allocate_ports(&g).unwrap();
        assert!(ports.iter().all(Option::is_none));
        let parsed: serde_json::Value = json5::from_str(&node_config_text(&g, 1, &ports)).unwrap();
        assert_eq!(parsed["mode"], "client");
        assert_eq!(strings(&parsed["connect"]["endpoints"]), vec!["tcp/10.0.0.2:7447"]);
        assert!(parsed.get("listen").is_none());
    }
}
