//! What never came: per episode, the messages of each per-tick topic are counted, and
//! once the episode is over (its END gives the tick count `K`) every topic the run has
//! shown so far owes `K` of them (the OV's topics only in episodes with an OV). The
//! difference is counted as lost, per topic ([`crate::LogStats::lost`]).
//!
//! An episode is closed one episode late (at the START of episode `e + 2`, or at the
//! logger's flush), so that messages of a link running behind the others still count.
//! An episode without END (cut off at shutdown) is not checked: its `K` is unknown.

use seg_msgs::topics::suffix;
use std::collections::{BTreeMap, BTreeSet};

/// The topics that carry one message per tick of an episode.
pub const PER_TICK_TOPICS: [&str; 7] = [
    suffix::EGO_STATE,
    suffix::EGO_SCAN,
    suffix::EGO_CMD,
    suffix::EGO_EXPERT,
    suffix::OV_STATE,
    suffix::OV_EXPERT,
    suffix::STATUS,
];

/// Episodes kept open at most (a bound on memory for a viewer that never sees END).
const MAX_OPEN: usize = 8;

#[derive(Debug, Default)]
struct EpisodeTally {
    has_ov: Option<bool>,
    ticks: Option<u32>,
    counts: BTreeMap<&'static str, u32>,
}

/// The per-episode counts (see the module docs).
#[derive(Debug, Default)]
pub struct LossTally {
    open: BTreeMap<u32, EpisodeTally>,
    seen: BTreeSet<&'static str>,
}

impl LossTally {
    /// One message of `topic` (one of [`PER_TICK_TOPICS`]) of `episode` arrived.
    pub fn count(&mut self, episode: u32, topic: &str, lost: &mut BTreeMap<String, u64>) {
        let Some(t) = PER_TICK_TOPICS.iter().copied().find(|t| *t == topic) else { return };
        self.seen.insert(t);
        *self.open.entry(episode).or_default().counts.entry(t).or_insert(0) += 1;
        self.bound(lost);
    }

    /// Episode `episode` started (with or without an OV): closes those up to `episode - 2`.
    pub fn start(&mut self, episode: u32, has_ov: bool, lost: &mut BTreeMap<String, u64>) {
        self.open.entry(episode).or_default().has_ov = Some(has_ov);
        let old: Vec<u32> = self.open.range(..episode.saturating_sub(1)).map(|(e, _)| *e).collect();
        for e in old {
            self.close(e, lost);
        }
        self.bound(lost);
    }

    /// Episode `episode` ended after `ticks` ticks.
    pub fn end(&mut self, episode: u32, ticks: u32) {
        self.open.entry(episode).or_default().ticks = Some(ticks);
    }

    /// Closes every open episode (the logger's flush).
    pub fn close_all(&mut self, lost: &mut BTreeMap<String, u64>) {
        let all: Vec<u32> = self.open.keys().copied().collect();
        for e in all {
            self.close(e, lost);
        }
    }

    fn bound(&mut self, lost: &mut BTreeMap<String, u64>) {
        while self.open.len() > MAX_OPEN {
            let Some(first) = self.open.keys().next().copied() else { break };
            self.close(first, lost);
        }
    }

    fn close(&mut self, episode: u32, lost: &mut BTreeMap<String, u64>) {
        let Some(t) = self.open.remove(&episode) else { return };
        let Some(ticks) = t.ticks else { return };
        let has_ov = t.has_ov.unwrap_or_else(|| t.counts.contains_key(suffix::OV_STATE));
        for topic in &self.seen {
            if !has_ov && (*topic == suffix::OV_STATE || *topic == suffix::OV_EXPERT) {
                continue;
            }
            let got = t.counts.get(topic).copied().unwrap_or(0);
            let missing = u64::from(ticks.saturating_sub(got));
            if missing > 0 {
                *lost.entry((*topic).to_owned()).or_insert(0) += missing;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_message_is_counted_once_the_episode_is_closed() {
        let mut lost = BTreeMap::new();
        let mut t = LossTally::default();
        t.start(0, true, &mut lost);
        for _ in 0..10 {
            t.count(0, suffix::EGO_STATE, &mut lost);
            t.count(0, suffix::OV_STATE, &mut lost);
        }
        for _ in 0..8 {
            t.count(0, suffix::EGO_SCAN, &mut lost);
        }
        t.end(0, 10);
        // Not yet: the scans' link may be behind.
        t.start(1, false, &mut lost);
        assert!(lost.is_empty());
        t.count(0, suffix::EGO_SCAN, &mut lost);
        for _ in 0..5 {
            t.count(1, suffix::EGO_STATE, &mut lost);
            t.count(1, suffix::EGO_SCAN, &mut lost);
        }
        t.end(1, 5);
        t.start(2, true, &mut lost);
        assert_eq!(lost, BTreeMap::from([(suffix::EGO_SCAN.to_owned(), 1)]));
        // Episode 1 has no OV: its OV topics owe nothing; episode 2 has no END.
        t.close_all(&mut lost);
        assert_eq!(lost, BTreeMap::from([(suffix::EGO_SCAN.to_owned(), 1)]));
    }
}
