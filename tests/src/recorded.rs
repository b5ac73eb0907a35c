//! Recorded per-tick messages, compared across runs: the same episodes recorded by two
//! graphs (an undisturbed one and one with a restarted episode, or one host and two)
//! hold the same messages tick for tick once stamps and aborted attempts are set aside.

use seg_bag::Bag;
use seg_msgs::{ControlCommand, Header, VehicleState};

/// A per-tick message: its episode, tick and stamp, and itself without its header.
pub trait Ticked: seg_msgs::Message {
    /// Its episode, tick and header stamp (ns).
    fn at(&self) -> (u32, u32, i64);
    /// Itself with a default header.
    fn without_header(self) -> Self;
}

impl Ticked for VehicleState {
    fn at(&self) -> (u32, u32, i64) {
        (self.episode, self.tick, self.header.stamp.as_nanos())
    }
    fn without_header(self) -> Self {
        Self { header: Header::default(), ..self }
    }
}

impl Ticked for ControlCommand {
    fn at(&self) -> (u32, u32, i64) {
        (self.episode, self.tick, self.header.stamp.as_nanos())
    }
    fn without_header(self) -> Self {
        Self { header: Header::default(), ..self }
    }
}

/// The messages of `topic` in (episode, tick) order, each without its header, without
/// those of episode `e` stamped at or before `t` for `skip = Some((e, t))` (an aborted
/// attempt).
pub fn final_ticks<T: Ticked>(bag: &Bag, topic: &str, skip: Option<(u32, i64)>) -> anyhow::Result<Vec<T>> {
    let mut v: Vec<((u32, u32), T)> = bag
        .read_all::<T>(topic)?
        .into_iter()
        .map(|m| m.msg)
        .filter(|m| {
            let (e, _, t) = m.at();
            skip.is_none_or(|(cut, until)| e != cut || t > until)
        })
        .map(|m| {
            let (e, k, _) = m.at();
            ((e, k), m.without_header())
        })
        .collect();
    v.sort_by_key(|x| x.0);
    Ok(v.into_iter().map(|x| x.1).collect())
}
