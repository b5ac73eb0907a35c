//! Parallel worlds (issue 15, item 4): `seg-launch launch/collect.toml --set
//! graph.worlds=2` runs two worlds at once under `seg/w0` and `seg/w1`, each a disjoint
//! deterministic slice of the episode list (episode `e` in world `e % 2`), one MCAP per
//! world; with the seeds of `recordings/sample.mcap` the union of the two recordings is
//! the one-world recording tick for tick, and the data set builder takes both files as
//! they are. The same from two launchers, one world each (`graph.first_world`,
//! `graph.total_worlds`: hosts sharing one list).

// Test helpers outside #[test] fns unwrap too: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use seg_bag::Bag;
use seg_e2e_tests::recorded::{EgoTicks, sample_recording};
use seg_e2e_tests::{Proc, node_binaries, temp_dir, workspace_binary};
use seg_msgs::EpisodeEvent;
use std::time::Duration;

#[test]
fn two_worlds_share_the_episode_list_and_their_union_is_the_one_world_run() {
    union_is_the_one_world_run("worlds", &[&["graph.worlds=2"]]);
}

/// Two hosts sharing one list without a router: each launcher runs one world of two
/// (`graph.first_world = k`, `graph.total_worlds = 2`), world k's nodes named, keyed and
/// numbered as in the two-world graph. (Run one after the other here; on two hosts they
/// run at once, sharing nothing.)
#[test]
fn two_launchers_with_first_and_total_worlds_share_the_list_as_two_hosts() {
    union_is_the_one_world_run(
        "worlds-hosts",
        &[&["graph.first_world=0", "graph.total_worlds=2"], &["graph.first_world=1", "graph.total_worlds=2"]],
    );
}

/// Runs `launch/collect.toml` with the sample's seeds once per entry of `launchers` (its
/// extra `--set`s), which together run worlds 0 and 1 of two; checks each world's slice,
/// that the union of the two recordings is the one-world recording tick for tick, and
/// that the data set builder takes both files as they are.
fn union_is_the_one_world_run(label: &str, launchers: &[&[&str]]) {
    let bins = node_binaries().unwrap();
    let dir = temp_dir(label).unwrap();
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let mut files = Vec::new();
    for (h, sets) in launchers.iter().enumerate() {
        let run_dir = dir.join(format!("run{h}"));
        let mut args: Vec<String> = vec![
            repo.join("launch/collect.toml").display().to_string(),
            "--set".into(),
            "sim.episodes_per_cell=2".into(),
            "--set".into(),
            "sim.slots=[15]".into(),
            "--run-dir".into(),
            run_dir.display().to_string(),
        ];
        for s in *sets {
            args.extend(["--set".to_owned(), (*s).to_owned()]);
        }
        let mut launch = Proc::spawn("seg-launch", &bins.launch, &args, &dir).unwrap();
        let status = launch.wait_timeout(Duration::from_mins(3)).unwrap();
        let log = launch.log_text();
        assert_eq!(status.and_then(|s| s.code()), Some(0), "{log}");
        for k in 0..2 {
            let f = run_dir.join(format!("w{k}/collect.mcap"));
            if f.exists() {
                assert!(log.contains(&format!("`sim_w{k}`")), "{log}");
                files.push((k, f));
            }
        }
    }
    assert_eq!(files.iter().map(|(k, _)| *k).collect::<Vec<_>>(), [0, 1], "one MCAP per world: {files:?}");
    let bags: Vec<Bag> = files.iter().map(|(_, f)| Bag::open(f).unwrap()).collect();
    // Each world ran its slice: episodes 0, 2, 4 in world 0 and 1, 3, 5 in world 1.
    for (k, bag) in bags.iter().enumerate() {
        let mut episodes: Vec<u32> = bag
            .read_all::<EpisodeEvent>("/episode")
            .unwrap()
            .into_iter()
            .map(|m| m.msg)
            .filter(|e| e.kind == EpisodeEvent::KIND_END)
            .map(|e| e.episode)
            .collect();
        episodes.sort_unstable();
        assert_eq!(episodes, (0..6).filter(|e| e % 2 == k as u32).collect::<Vec<_>>(), "world {k}");
    }
    // The union, in (episode, tick) order, is the one-world recording.
    let theirs = EgoTicks::of(&[&sample_recording().unwrap()], None).unwrap();
    EgoTicks::of(&bags.iter().collect::<Vec<_>>(), None).unwrap().assert_equal(&theirs, "the one-world recording");

    // The data set builder takes both files as they are: 6 episodes, every tick.
    let out = dir.join("data.safetensors");
    let train = workspace_binary("seg-train").unwrap();
    let files: Vec<String> = files.iter().map(|(_, f)| f.display().to_string()).collect();
    let o = std::process::Command::new(&train)
        .args([
            "dataset",
            &files[0],
            &files[1],
            "--out",
            &out.display().to_string(),
            "--strict",
            "--json",
            "--no-progress",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let b = &v["seg_dataset_build"];
    assert_eq!(b["episodes"].as_u64(), Some(6), "{b}");
    assert_eq!(b["transitions"].as_u64(), Some(theirs.states.len() as u64), "{b}");
}
