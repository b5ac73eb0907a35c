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
    final_ticks_of(&[bag], topic, skip)
}

/// [`final_ticks`] of several recordings together (the worlds or hosts that shared one
/// episode list), in (episode, tick) order.
pub fn final_ticks_of<T: Ticked>(bags: &[&Bag], topic: &str, skip: Option<(u32, i64)>) -> anyhow::Result<Vec<T>> {
    let mut v: Vec<((u32, u32), T)> = Vec::new();
    for bag in bags {
        v.extend(
            bag.read_all::<T>(topic)?
                .into_iter()
                .map(|m| m.msg)
                .filter(|m| {
                    let (e, _, t) = m.at();
                    skip.is_none_or(|(cut, until)| e != cut || t > until)
                })
                .map(|m| {
                    let (e, k, _) = m.at();
                    ((e, k), m.without_header())
                }),
        );
    }
    v.sort_by_key(|x| x.0);
    Ok(v.into_iter().map(|x| x.1).collect())
}

/// The ego states and commands of recordings, as [`final_ticks_of`] gives them.
#[derive(Debug, PartialEq)]
pub struct EgoTicks {
    /// `/ego/state`.
    pub states: Vec<VehicleState>,
    /// `/ego/cmd`.
    pub cmds: Vec<ControlCommand>,
}

impl EgoTicks {
    /// The ego states and commands of `bags` together, `skip` as in [`final_ticks`].
    pub fn of(bags: &[&Bag], skip: Option<(u32, i64)>) -> anyhow::Result<Self> {
        Ok(Self { states: final_ticks_of(bags, "/ego/state", skip)?, cmds: final_ticks_of(bags, "/ego/cmd", skip)? })
    }

    /// Panics, naming `what` they are compared with, unless `self` equals `theirs` tick
    /// for tick (first the counts, then the states, then the commands).
    pub fn assert_equal(&self, theirs: &Self, what: &str) {
        assert_eq!(self.states.len(), theirs.states.len(), "ego states: as many as {what}'s");
        assert!(self.states == theirs.states, "ego states differ from {what}'s");
        assert!(self.cmds == theirs.cmds, "commands differ from {what}'s");
    }
}

/// `recordings/sample.mcap`: 6 episodes (2 per type at S15) of the collect graph on one
/// host, what the runs of the same graph and seeds are compared with.
pub fn sample_recording() -> anyhow::Result<Bag> {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    Ok(Bag::open(repo.join("recordings/sample.mcap"))?)
}
