//! Train/eval parity (issue 14): for every tick of the committed sample recording, the
//! features the policy driver builds at run time, from the messages the policy node
//! receives, are bit for bit the features the trainer feeds the network for the same
//! tick (the scan stack, the pose, the motion, and after normalisation the differences,
//! the current scan, the pose and the motion), and the driver's action is the network's
//! output on the data set's tensors (its continuous action, and with the `nearest`
//! executor the grid index of `Pi`). A gap here would be a closed-loop input that
//! differs from the training input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::temp_dir;
use seg_bag::Bag;
use seg_msgs::{EpisodeEvent, LaserScan, VehicleState};
use seg_nets::NetConfig;
use seg_policy::PolicyDriver;
use seg_train::config::TrainConfig;
use seg_train::dataset::{BuildOptions, DatasetConfig};
use seg_train::fit::{FitOptions, fit};
use seg_train::{Algo, Dataset};
use std::collections::HashMap;
use std::path::Path;
use tch::Tensor;

fn floats(t: &Tensor) -> Vec<u32> {
    Vec::<f32>::try_from(t.reshape([-1])).unwrap().iter().map(|x| x.to_bits()).collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn the_driver_sees_and_does_what_the_trainer_feeds_the_network() {
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/sample.mcap");
    let dir = temp_dir("parity");
    let built = seg_train::dataset::build(
        std::slice::from_ref(&sample),
        &DatasetConfig::default(),
        &BuildOptions { strict: true, progress: false },
    )
    .unwrap();
    let data = dir.join("data.safetensors");
    seg_train::dataset::write(&data, &built).unwrap();
    let ds = Dataset::load(&data).unwrap();

    // A checkpoint whose normaliser is fitted on this data set (a few BC steps).
    let cfg = TrainConfig { threads: 1, batch_size: 32, net: NetConfig::tiny(4, 360), ..TrainConfig::default() };
    let run = dir.join("bc");
    fit(&FitOptions {
        algo: Algo::Bc,
        data: data.clone(),
        out: run.clone(),
        cfg,
        max_steps: Some(4),
        pretrained: None,
        progress: false,
    })
    .unwrap();
    let mut driver = PolicyDriver::load(&run).unwrap();
    assert_eq!(driver.executor(), seg_world::Executor::Nearest);

    // The messages as the policy node receives them.
    let bag = Bag::open(&sample).unwrap();
    let starts: HashMap<u32, EpisodeEvent> = bag
        .read_all::<EpisodeEvent>("/episode")
        .unwrap()
        .into_iter()
        .filter(|m| m.msg.kind == EpisodeEvent::KIND_START)
        .map(|m| (m.msg.episode, m.msg))
        .collect();
    let states: HashMap<(u32, u32), (u64, VehicleState)> = bag
        .read_all::<VehicleState>("/ego/state")
        .unwrap()
        .into_iter()
        .map(|m| ((m.msg.episode, m.msg.tick), (m.log_time_ns, m.msg)))
        .collect();
    let scans: HashMap<u64, LaserScan> =
        bag.read_all::<LaserScan>("/ego/scan").unwrap().into_iter().map(|m| (m.log_time_ns, m.msg)).collect();

    let table = &built.summary.episode_table;
    assert_eq!(table.len(), 6, "the sample's episodes");
    let mut ticks = 0;
    for row in table {
        let start = &starts[&row.recorded_episode];
        driver.start_episode_msg(&start.scenario).unwrap();
        for t in 0..row.ticks {
            let (stamp, state) = &states[&(row.recorded_episode, t as u32)];
            let a = driver.act_msg(&scans[stamp], state).unwrap();
            let o = driver.observation().clone();
            let i = (row.first_transition + t) as i64;
            let b = ds.batch(&Tensor::from_slice(&[i]));
            let at = format!("episode {} tick {t} (row {i})", row.recorded_episode);
            assert_eq!(bits(&o.scans), floats(&b.obs().unwrap().scans_m), "{at}: scan stack");
            assert_eq!(bits(&o.target_pose), floats(&b.obs().unwrap().pose), "{at}: target pose");
            assert_eq!(bits(&o.ego_motion), floats(&b.obs().unwrap().motion), "{at}: ego motion");
            let policy = driver.policy();
            let run_time = policy.features(&seg_policy::driver::obs_tensors(&o)).unwrap();
            let train = policy.features(b.obs().unwrap()).unwrap();
            for (name, x, y) in [
                ("differences", &run_time.diffs, &train.diffs),
                ("current scan", &run_time.scan, &train.scan),
                ("pose", &run_time.pose, &train.pose),
                ("motion", &run_time.motion, &train.motion),
            ] {
                assert_eq!(floats(x), floats(y), "{at}: normalised {name}");
            }
            let net = Vec::<f32>::try_from(policy.act(b.obs().unwrap()).unwrap().reshape([-1])).unwrap();
            let c = a.continuous.to_array();
            for d in 0..3 {
                assert_eq!(c[d].to_bits(), f64::from(net[d]).to_bits(), "{at}: action dimension {d}");
            }
            let (index, _) = policy.act_grid(b.obs().unwrap()).unwrap();
            assert_eq!(i64::from(a.index), index.int64_value(&[0]), "{at}: grid index");
            ticks += 1;
        }
    }
    assert_eq!(ticks, ds.len(), "every transition checked");
    let _ = std::fs::remove_dir_all(&dir);
}
