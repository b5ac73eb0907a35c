//! Graph files: every shipped graph loads; every kind of mistake gets a clear error
//! (`file:line:column`, key) and exit code 2 with nothing started; `--set` overrides.

// Helpers outside `#[test]` functions unwrap too: a panic is a failed test.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

use common::{TESTNODE, graph, launch, run_dir};
use seg_launch::{ExecutableLookup, LoadOptions, graph as g};

fn launch_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shipped() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(launch_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml") && !p.ends_with("Cargo.toml"))
        .collect();
    files.sort();
    files
}

fn skip_executables() -> LoadOptions {
    LoadOptions { executables: ExecutableLookup::Skip, ..LoadOptions::default() }
}

/// STYLE.md: every shipped TOML file is loaded by a test. The node binaries may not be
/// built, so executables are not resolved here; everything else is checked.
#[test]
fn every_shipped_graph_validates() {
    let files = shipped();
    assert!(files.iter().any(|f| f.ends_with("collect.toml")), "{files:?}");
    for file in files {
        let graph = g::load(&file, &[], &skip_executables()).unwrap_or_else(|e| panic!("{}:\n{e}", file.display()));
        assert!(!graph.nodes.is_empty());
        // The effective graph written to the run dir is itself a valid graph file.
        let text = graph.to_toml().unwrap();
        let again = g::load_str(&seg_launch::error::SourceFile::new("graph.toml", text), &[], &skip_executables())
            .unwrap_or_else(|e| panic!("{} re-loaded:\n{e}", file.display()));
        assert_eq!(again.nodes.len(), graph.nodes.len());
        assert_eq!(again.start_order, graph.start_order);
    }
}

#[test]
fn collect_graph_is_the_papers_protocol() {
    let graph = g::load(&launch_dir().join("collect.toml"), &[], &skip_executables()).unwrap();
    let names: Vec<&str> = graph.start_order.iter().map(|&i| graph.nodes[i].name.as_str()).collect();
    assert_eq!(names.first(), Some(&"recorder"), "the recorder starts first: {names:?}");
    assert_eq!(names.last(), Some(&"sim"), "the sim starts last: {names:?}");
    let sim = graph.node("sim").unwrap();
    assert!(sim.ends_graph && sim.required);
    assert_eq!(sim.executable, "seg-sim");
    assert_eq!(sim.args, ["node"]);
    let p = &sim.params;
    let types: Vec<&str> = p["task_types"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(types, ["i", "ii", "iii"]);
    let slots = p["slots"].as_array().unwrap().len() as i64;
    let per_cell = p["episodes_per_cell"].as_integer().unwrap();
    assert_eq!(slots * per_cell, 100, "100 episodes per task type");
    assert_eq!(p["mode"].as_str(), Some("lockstep"));
    let ego = graph.node("ego_expert").unwrap();
    assert_eq!(ego.args, ["node", "--agent", "ego"]);
    assert_eq!(ego.params["epsilon"].as_float(), Some(0.2));
    let ov = graph.node("ov_expert").unwrap();
    assert_eq!(ov.args, ["node", "--agent", "ov"]);
    assert_eq!(ov.params["epsilon"].as_float(), Some(0.0));
    let recorder = graph.node("recorder").unwrap();
    assert!(recorder.required);
    assert_eq!(recorder.executable, "seg-bag");
    let out = format!("{}/collect.mcap", graph.graph.run_dir.display());
    assert_eq!(
        recorder.args,
        ["record", "--out", out.as_str(), "--announce-after", "sim,lidar,ego_expert,ov_expert", "--nice", "10"]
    );
    assert!(graph.node("lidar").is_some());
    assert_eq!(graph.graph.namespace, "seg/w0");

    // The quick check people will type.
    let quick =
        g::load(&launch_dir().join("collect.toml"), &["sim.episodes_per_cell=1".into()], &skip_executables()).unwrap();
    assert_eq!(quick.node("sim").unwrap().params["episodes_per_cell"].as_integer(), Some(1));
}

/// One mistake: the graph body (after `[graph]`), extra CLI args, and what stderr must
/// say (each string must appear).
struct Case {
    what: &'static str,
    text: String,
    args: Vec<&'static str>,
    expect: Vec<&'static str>,
}

fn case(what: &'static str, text: String, args: &[&'static str], expect: &[&'static str]) -> Case {
    Case { what, text, args: args.to_vec(), expect: expect.to_vec() }
}

const OK_NODE: &str = "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nends_graph = true\n";

#[test]
fn every_kind_of_mistake_gets_its_clear_error_and_exit_code_2() {
    let cases = vec![
        case("TOML syntax", "[graph]\nname = \"t\nx = 1\n".into(), &[], &["graph.toml:2:10", "invalid basic string"]),
        case(
            "unknown key",
            graph("[[node]]\nname = \"a\"\nexectuable = \"@TN@\"\n"),
            &[],
            &["graph.toml:7:1", "key `node.a.exectuable`", "unknown field `exectuable`"],
        ),
        case(
            "unknown table",
            graph(&format!("{OK_NODE}[zenho]\nmode = \"peer\"\n")),
            &[],
            &["graph.toml:9:2", "unknown field `zenho`"],
        ),
        case(
            "missing required key",
            graph("[[node]]\nname = \"a\"\n"),
            &[],
            &["graph.toml:5:1", "key `node.a`", "missing field `executable`"],
        ),
        case("missing [graph]", OK_NODE.replace("@TN@", TESTNODE), &[], &["graph.toml:1:1", "missing field `graph`"]),
        case(
            "wrong type",
            graph(&format!("{OK_NODE}required = \"yes\"\n")),
            &[],
            &["graph.toml:9:12", "key `node.a.required`", "expected a boolean"],
        ),
        case(
            "negative retries",
            graph(&format!("{OK_NODE}respawn = {{ max_retries = -1 }}\n")),
            &[],
            &["graph.toml:9:27", "key `node.a.respawn.max_retries`", "integer `-1`, expected u32"],
        ),
        case(
            "negative delay",
            graph(&format!("{OK_NODE}respawn = {{ delay_s = -0.5 }}\n")),
            &[],
            &["graph.toml:9:23", "key `node.a.respawn.delay_s`", "expected seconds"],
        ),
        case(
            "bad grace period",
            "[graph]\nname = \"t\"\ngrace_period_s = -1\n".to_owned() + &OK_NODE.replace("@TN@", TESTNODE),
            &[],
            &["graph.toml:3:18", "key `graph.grace_period_s`"],
        ),
        case(
            "duplicate node names",
            graph(&format!("{OK_NODE}{}", OK_NODE.replace("ends_graph = true\n", ""))),
            &[],
            &["graph.toml:10:8", "duplicate node name `a`", "first used at line 6:8"],
        ),
        case(
            "empty node name",
            graph("[[node]]\nname = \"\"\nexecutable = \"@TN@\"\n"),
            &[],
            &["graph.toml:6:8", "the node name is empty"],
        ),
        case(
            "node name with a dot",
            graph("[[node]]\nname = \"a.b\"\nexecutable = \"@TN@\"\n"),
            &[],
            &["graph.toml:6:8", "has `.`"],
        ),
        case(
            "unknown start_after target",
            graph(&format!("{OK_NODE}start_after = [\"nobody\"]\n")),
            &[],
            &["graph.toml:9:16", "key `node.a.start_after[0]`", "no node named `nobody`"],
        ),
        case(
            "start_after cycle",
            graph(
                "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nstart_after = [\"b\"]\n\
                 [[node]]\nname = \"b\"\nexecutable = \"@TN@\"\nstart_after = [\"a\"]\n",
            ),
            &[],
            &["graph.toml:8:16", "start_after has a cycle: a -> b -> a"],
        ),
        case(
            "nothing ends the graph",
            graph("[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nrequired = false\n"),
            &[],
            &["nothing can end this graph"],
        ),
        case("no nodes", graph(""), &[], &["no [[node]] entries"]),
        case(
            "missing executable",
            graph("[[node]]\nname = \"a\"\nexecutable = \"seg-no-such-node\"\nends_graph = true\n"),
            &[],
            &["graph.toml:7:14", "key `node.a.executable`", "`seg-no-such-node` not found", "nor on PATH"],
        ),
        case(
            "executable path that does not exist",
            graph("[[node]]\nname = \"a\"\nexecutable = \"./bin/nothing\"\nends_graph = true\n"),
            &[],
            &["graph.toml:7:14", "`./bin/nothing` does not exist"],
        ),
        case(
            "unknown placeholder in a param",
            graph(&format!("{OK_NODE}[node.params]\nlog = {{ path = \"{{rundir}}/x\" }}\n")),
            &[],
            &["key `node.a.params.log.path`", "unknown placeholder `{rundir}`"],
        ),
        case(
            "unknown placeholder",
            graph(&format!("{OK_NODE}args = [\"--out\", \"{{rundir}}/x\"]\n")),
            &[],
            &["graph.toml:9:18", "key `node.a.args[1]`", "unknown placeholder `{rundir}`"],
        ),
        case("bad namespace", graph(&format!("{OK_NODE}namespace = \"seg/*\"\n")), &[], &["graph.toml:9:13", "`*`"]),
        case(
            "params without the common args",
            graph(&format!("{OK_NODE}pass_common_args = false\nparams = {{ x = 1 }}\n")),
            &[],
            &["key `node.a.params`", "would never see them"],
        ),
        case(
            "client mode without a router",
            graph(&format!("[zenoh]\nmode = \"client\"\n{OK_NODE}")),
            &[],
            &["key `zenoh.connect`", "needs at least one `connect` endpoint"],
        ),
        case(
            "bad endpoint",
            graph(&format!("[zenoh]\nconnect = [\"10.0.0.2:7447\"]\n{OK_NODE}")),
            &[],
            &["graph.toml:6:12", "is not a zenoh endpoint"],
        ),
        case(
            "bad zenoh mode",
            graph(&format!("[zenoh]\nmode = \"router\"\n{OK_NODE}")),
            &[],
            &["graph.toml:6:8", "unknown variant `router`"],
        ),
        case(
            "--set on an unknown node",
            graph(OK_NODE),
            &["--set", "nobody.x=1"],
            &["--set nobody.x=1", "no node named `nobody`"],
        ),
        case(
            "--set of an unknown param",
            graph(&format!("{OK_NODE}[node.params]\nepisodes_per_cell = 50\n")),
            &["--set", "a.episodes_per_cel=1"],
            &["--set a.episodes_per_cel=1", "no param `episodes_per_cel`", "episodes_per_cell"],
        ),
        case(
            "--set with the wrong type",
            graph(&format!("{OK_NODE}[node.params]\nepisodes_per_cell = 50\n")),
            &["--set", "a.episodes_per_cell=\"many\""],
            &["is integer in the graph file, the new value is string"],
        ),
        case(
            "--set of an unknown graph key",
            graph(OK_NODE),
            &["--set", "graph.grace=1"],
            &["unknown key `grace` in [graph]"],
        ),
        case(
            "--set of a bad graph value",
            graph(OK_NODE),
            &["--set", "graph.grace_period_s=-3"],
            &["--set graph.grace_period_s=-3", "key `graph.grace_period_s`", "expected seconds"],
        ),
        case("--set without a key", graph(OK_NODE), &["--set", "a=1"], &["--set a=1", "is not TARGET.key"]),
    ];
    let mut failures = Vec::new();
    for c in &cases {
        let dir = tempfile::tempdir().unwrap();
        let run = launch(dir.path(), &c.text, &c.args);
        let missing: Vec<&&str> = c.expect.iter().filter(|e| !run.stderr.contains(**e)).collect();
        if run.code != Some(2) || !missing.is_empty() || run_dir(dir.path()).exists() {
            failures.push(format!(
                "{}: exit {:?}, run dir created: {}, missing {missing:?} in stderr:\n{}",
                c.what,
                run.code,
                run_dir(dir.path()).exists(),
                run.stderr
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn several_mistakes_are_reported_together() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nstart_after = [\"x\"]\n\
         [[node]]\nname = \"a\"\nexecutable = \"@TN@\"\nrespawn = { delay_s = -1 }\n",
    );
    let run = launch(dir.path(), &text, &[]);
    assert_eq!(run.code, Some(2));
    for e in ["no node named `x`", "duplicate node name `a`", "expected seconds"] {
        assert!(run.stderr.contains(e), "{e} missing in:\n{}", run.stderr);
    }
}

#[test]
fn set_overrides_params_graph_and_zenoh() {
    let dir = tempfile::tempdir().unwrap();
    let text = graph(
        "[[node]]\nname = \"sim\"\nexecutable = \"@TN@\"\nends_graph = true\n\
         [node.params]\nepisodes_per_cell = 50\ntask_types = [\"i\", \"ii\"]\nmode = \"free\"\nrate = 1.5\n\
         out = \"{run_dir}/{node}.json\"\nlabels = [\"{name}\", \"{namespace}\", \"{\\\"json\\\": 1}\"]\n\
         [node.params.world]\naisle_m = 7.0\nnote = \"\"\n",
    );
    let run = launch(
        dir.path(),
        &text,
        &[
            "--set",
            "sim.episodes_per_cell=1",
            "--set",
            "sim.task_types=[\"i\"]",
            "--set",
            "sim.mode=lockstep",
            "--set",
            "sim.rate=2",
            "--set",
            "sim.world.aisle_m=6.5",
            "--set",
            "graph.namespace=seg/w3",
            "--set",
            "zenoh.connect=[\"tcp/127.0.0.1:1\"]",
            "--set",
            "sim.world.note=\"{node} in {run_dir}\"",
        ],
    );
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let params: toml::Table =
        toml::from_str(&std::fs::read_to_string(run_dir(dir.path()).join("params/sim.toml")).unwrap()).unwrap();
    assert_eq!(params["episodes_per_cell"].as_integer(), Some(1));
    assert_eq!(params["task_types"].as_array().unwrap().len(), 1);
    assert_eq!(params["mode"].as_str(), Some("lockstep"));
    assert_eq!(params["rate"].as_float(), Some(2.0));
    assert_eq!(params["world"]["aisle_m"].as_float(), Some(6.5));
    // Placeholders in string params (from the file, nested, and from --set) are
    // substituted; other braces stay.
    let rd = std::fs::canonicalize(run_dir(dir.path())).unwrap();
    assert_eq!(params["out"].as_str().map(std::path::PathBuf::from), Some(rd.join("sim.json")));
    let labels: Vec<&str> = params["labels"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(labels, ["t", "seg/w3", "{\"json\": 1}"]);
    assert_eq!(params["world"]["note"].as_str(), Some(format!("sim in {}", rd.display()).as_str()));
    let effective = std::fs::read_to_string(run_dir(dir.path()).join("graph.toml")).unwrap();
    assert!(effective.contains("namespace = \"seg/w3\""), "{effective}");
    assert!(effective.contains("episodes_per_cell = 1"), "{effective}");
    let zenoh = std::fs::read_to_string(run_dir(dir.path()).join("zenoh/sim.json5")).unwrap();
    assert!(zenoh.contains("tcp/127.0.0.1:1\""), "{zenoh}");
}

#[test]
fn dry_run_prints_commands_and_starts_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let pid_file = dir.path().join("pid");
    let text = graph(&format!(
        "[[node]]\nname = \"late\"\nexecutable = \"@TN@\"\nstart_after = [\"early\"]\nargs = [\"--pid-file\", \"{}\"]\nends_graph = true\n\
         [node.env]\nX = \"{{node}}\"\n\
         [[node]]\nname = \"early\"\nexecutable = \"@TN@\"\n",
        pid_file.display()
    ));
    let run = launch(dir.path(), &text, &["--dry-run"]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let early = run.stdout.find("[early]").expect("early listed");
    let late = run.stdout.find("[late]").expect("late listed");
    assert!(early < late, "start order:\n{}", run.stdout);
    assert!(run.stdout.contains("X=late "), "{}", run.stdout);
    assert!(run.stdout.contains("--zenoh-config"), "{}", run.stdout);
    assert!(!run_dir(dir.path()).exists());
    assert!(!pid_file.exists());
}

#[test]
fn relative_executable_paths_resolve_from_the_working_directory() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("bin")).unwrap();
    std::os::unix::fs::symlink(TESTNODE, dir.path().join("bin/node")).unwrap();
    let text = graph("[[node]]\nname = \"a\"\nexecutable = \"./bin/node\"\nends_graph = true\n");
    let run = launch(dir.path(), &text, &["--dry-run"]);
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let expected = Path::new(dir.path()).join("bin/node");
    assert!(run.stdout.contains(&expected.display().to_string()), "{}", run.stdout);
}

/// The worlds of a graph's nodes, in order (each once).
fn worlds_of(graph: &g::Graph) -> Vec<u32> {
    graph.nodes.iter().filter_map(|n| n.world).collect::<std::collections::BTreeSet<_>>().into_iter().collect()
}

/// `graph.first_world` and `graph.total_worlds`: a launcher running worlds 2 and 3 of 4
/// (one host of two) names, keys and numbers them so; one world of two is expanded too;
/// fewer total worlds than its own are refused.
#[test]
fn first_and_total_worlds_give_a_host_its_slice_of_the_worlds() {
    let file = launch_dir().join("collect.toml");
    let run = std::env::temp_dir().join("seg-launch-hosts-test");
    let opts = LoadOptions { run_dir: Some(run.clone()), ..skip_executables() };
    let sets = ["graph.worlds=2", "graph.first_world=2", "graph.total_worlds=4"].map(str::to_owned);
    let graph = g::load(&file, &sets, &opts).unwrap();
    let one = g::load(&file, &[], &opts).unwrap();
    assert_eq!(graph.nodes.len(), 2 * one.nodes.len());
    assert_eq!(worlds_of(&graph), [2, 3]);
    assert!(one.nodes.iter().all(|n| n.world.is_none()), "one world is not expanded");
    for k in [2u32, 3] {
        let sim = graph.node(&format!("sim_w{k}")).unwrap();
        assert_eq!(sim.namespace, format!("seg/w{k}"));
        assert_eq!(sim.world, Some(k));
        assert_eq!(sim.params.get("world").and_then(toml::Value::as_integer), Some(i64::from(k)));
        assert_eq!(sim.params.get("worlds").and_then(toml::Value::as_integer), Some(4));
        let rec = graph.node(&format!("recorder_w{k}")).unwrap();
        assert!(rec.args.contains(&run.join(format!("w{k}/collect.mcap")).display().to_string()), "{:?}", rec.args);
    }
    assert!(graph.node("sim_w0").is_none() && graph.node("sim_w1").is_none(), "the other host's worlds");
    let graph = g::load(&file, &["graph.first_world=1".into()], &opts).unwrap();
    assert_eq!(worlds_of(&graph), [1]);
    let sim = graph.node("sim_w1").unwrap();
    assert_eq!(sim.params.get("worlds").and_then(toml::Value::as_integer), Some(2), "default total: first + worlds");
    let sets = ["graph.worlds=2", "graph.first_world=2", "graph.total_worlds=3"].map(str::to_owned);
    let e = g::load(&file, &sets, &opts).unwrap_err().to_string();
    assert!(e.contains("graph.total_worlds") && e.contains("3 is fewer than this launcher's worlds 2..4"), "{e}");
}

/// `graph.worlds = N`: every node N times, world k's named `{name}_w{k}` under
/// `seg/w{k}` with the run directory `{run_dir}/w{k}` in its placeholders; the episode
/// source (the `ends_graph` sim) gets `world` and `worlds`; start order by node, then
/// world; peers wired within their world only.
#[test]
fn parallel_worlds_expand_the_graph_per_world() {
    let file = launch_dir().join("collect.toml");
    let run = std::env::temp_dir().join("seg-launch-worlds-test");
    let opts = LoadOptions { run_dir: Some(run.clone()), ..skip_executables() };
    let graph = g::load(&file, &["graph.worlds=3".into(), "sim.seed=5".into()], &opts).unwrap();
    let one = g::load(&file, &[], &opts).unwrap();
    assert_eq!(graph.nodes.len(), 3 * one.nodes.len());
    for k in 0..3u32 {
        let sim = graph.node(&format!("sim_w{k}")).unwrap();
        assert_eq!(sim.namespace, format!("seg/w{k}"));
        assert_eq!(sim.world, Some(k));
        assert_eq!(sim.params.get("world").and_then(toml::Value::as_integer), Some(i64::from(k)));
        assert_eq!(sim.params.get("worlds").and_then(toml::Value::as_integer), Some(3));
        assert_eq!(sim.params.get("seed").and_then(toml::Value::as_integer), Some(5), "--set reaches every world");
        let summary = run.join(format!("w{k}/summary.json")).display().to_string();
        assert_eq!(sim.params.get("summary_path").and_then(toml::Value::as_str), Some(summary.as_str()));
        assert_eq!(sim.start_after, ["recorder", "lidar", "ego_expert", "ov_expert"].map(|n| format!("{n}_w{k}")));
        let rec = graph.node(&format!("recorder_w{k}")).unwrap();
        assert!(rec.args.contains(&run.join(format!("w{k}/collect.mcap")).display().to_string()), "{:?}", rec.args);
        assert!(!rec.params.contains_key("world"), "only the episode source is told its world");
    }
    let names: Vec<&str> = graph.start_order.iter().map(|&i| graph.nodes[i].name.as_str()).collect();
    assert_eq!(&names[..3], ["recorder_w0", "recorder_w1", "recorder_w2"]);
    assert_eq!(&names[names.len() - 3..], ["sim_w0", "sim_w1", "sim_w2"]);
    // Peer wiring: each node connects to the 4 others of its world and to no other world.
    let ports: Vec<Option<u16>> = (0..graph.nodes.len()).map(|i| Some(20_000 + i as u16)).collect();
    for (i, n) in graph.nodes.iter().enumerate() {
        let cfg = seg_launch::zenoh::node_config(&graph, i, &ports);
        let connect: Vec<&str> =
            cfg["connect"]["endpoints"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        let want: Vec<String> = (0..graph.nodes.len())
            .filter(|&j| j != i && graph.nodes[j].world == n.world)
            .map(|j| format!("tcp/127.0.0.1:{}", 20_000 + j))
            .collect();
        assert_eq!(connect, want, "{}", n.name);
        assert_eq!(connect.len(), 4);
    }
    // The effective graph file holds the expanded nodes and loads as one graph again.
    let again =
        g::load_str(&seg_launch::error::SourceFile::new("graph.toml", graph.to_toml().unwrap()), &[], &opts).unwrap();
    assert_eq!(again.nodes.len(), graph.nodes.len());
    let worlds =
        |g: &g::Graph| g.nodes.iter().map(|n| (n.name.clone(), n.world, n.namespace.clone())).collect::<Vec<_>>();
    assert_eq!(worlds(&again), worlds(&graph), "graph.toml keeps each node's world and namespace");
    // Refused: no world, too many, a node with its own namespace, a world param of one's own.
    for (sets, want) in [(vec!["graph.worlds=0"], "must be in 1..=64"), (vec!["graph.worlds=65"], "must be in 1..=64")]
    {
        let sets: Vec<String> = sets.into_iter().map(str::to_owned).collect();
        let e = g::load(&file, &sets, &opts).unwrap_err().to_string();
        assert!(e.contains(want), "{sets:?}: {e}");
    }
    let text = std::fs::read_to_string(&file).unwrap().replacen(
        "name = \"lidar\"\n",
        "name = \"lidar\"\nnamespace = \"seg/other\"\n",
        1,
    );
    let e = g::load_str(&seg_launch::error::SourceFile::new("c.toml", text), &["graph.worlds=2".into()], &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("node.lidar.namespace") && e.contains("takes its world's namespace"), "{e}");
    let text = std::fs::read_to_string(&file).unwrap().replacen("seed = 1\n", "seed = 1\nworld = 1\n", 1);
    let e = g::load_str(&seg_launch::error::SourceFile::new("c.toml", text), &["graph.worlds=2".into()], &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("node.sim.params.world") && e.contains("set by the launcher for each world"), "{e}");
    assert_eq!(g::world_namespace("seg/w0", 4), "seg/w4");
    assert_eq!(g::world_namespace("lab", 1), "lab/w1");
}
