//! Lock-step helpers (the protocol is described in this crate's README):
//!
//! - [`tick_stamp`]: the sim-time stamp of a run-wide tick number.
//! - [`Gather`]: waits, under one deadline, for the message of one tick on each of a set
//!   of topics; a missing one is a [`NodeError::Timeout`] naming the topic and the node
//!   expected to publish it.
//! - [`AckServer`] / [`wait_for_ack`]: the recorder's acknowledgement of the last
//!   episode it has written (queryable `{ns}/recorder/ack`), so that the sim exits only
//!   when nothing is left in flight.

use crate::error::NodeError;
use crate::node::Node;
use crate::pubsub::{Stamped, Subscriber};
use seg_msgs::{Message, Time};
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Duration, Instant};

/// The topic (relative to the namespace) of the recorder's acknowledgement queryable.
pub const RECORDER_ACK_TOPIC: &str = "recorder/ack";

/// The sim-time stamp of run-wide tick `tick` (sim time is `tick * dt`, monotonic over
/// the whole run, exact in nanoseconds).
pub fn tick_stamp(tick: u64, dt_nanos: u64) -> Time {
    Time::of_tick(tick, dt_nanos)
}

/// One tick's wait: every [`Gather::take`] shares the deadline set at creation, so the
/// whole gather takes at most `timeout`, whatever the order of the takes. The node's
/// shutdown (SIGINT) ends it at once ([`Subscriber::recv_stamped`]), even when the peer
/// never answers (a killed lidar).
#[derive(Debug)]
pub struct Gather {
    stamp: Time,
    deadline: Instant,
    timeout: Duration,
    what: String,
}

impl Gather {
    /// A gather for messages stamped `stamp`; `what` describes the tick in errors (e.g.
    /// `tick 12 of episode 3`).
    pub fn new(stamp: Time, timeout: Duration, what: impl Into<String>) -> Gather {
        Gather { stamp, deadline: Instant::now() + timeout, timeout, what: what.into() }
    }

    /// The message stamped with this gather's stamp on `sub`, expected from node
    /// `producer`.
    pub fn take<T: Message + Stamped>(&self, sub: &mut Subscriber<T>, producer: &str) -> Result<T, NodeError> {
        sub.recv_stamped(self.stamp, self.deadline)?.ok_or_else(|| NodeError::Timeout {
            topic: sub.topic().to_owned(),
            producer: producer.to_owned(),
            what: format!("{} (stamp {:.9} s)", self.what, self.stamp.as_secs_f64()),
            timeout: self.timeout,
        })
    }
}

/// The recorder's side of the acknowledgement: a queryable on `{ns}/recorder/ack` that
/// answers with the last episode whose END event has been written, as JSON
/// `{"episode": N}` (`{"episode": null}` before the first).
#[derive(Debug)]
pub struct AckServer {
    _queryable: crate::node::Queryable,
    last: Arc<AtomicI64>,
}

impl AckServer {
    /// Declares the queryable.
    pub fn declare(node: &Node) -> Result<AckServer, NodeError> {
        let last = Arc::new(AtomicI64::new(-1));
        let cb_last = Arc::clone(&last);
        let queryable = node.declare_queryable(RECORDER_ACK_TOPIC, move || {
            let episode = cb_last.load(Ordering::Acquire);
            let body = if episode < 0 { "{\"episode\":null}".to_owned() } else { format!("{{\"episode\":{episode}}}") };
            Ok(body.into_bytes())
        })?;
        Ok(AckServer { _queryable: queryable, last })
    }

    /// Records that the END event of `episode` has been written.
    pub fn set_written(&self, episode: u32) {
        self.last.fetch_max(i64::from(episode), Ordering::AcqRel);
    }
}

/// The last episode the recorder acknowledges (`None` when it answers but has written
/// none, or when nobody answers within `timeout`).
pub fn query_ack(node: &Node, timeout: Duration) -> Result<Option<u32>, NodeError> {
    let mut best: Option<u32> = None;
    for reply in node.query(RECORDER_ACK_TOPIC, timeout)? {
        let Ok(bytes) = reply else { continue };
        let value: serde_json::Value = match serde_json::from_slice(&bytes) {
            Ok(v) => v,
            Err(e) => {
                tracing::warn!("malformed recorder ack reply: {e}");
                continue;
            }
        };
        if let Some(ep) = value.get("episode").and_then(serde_json::Value::as_u64).and_then(|e| u32::try_from(e).ok()) {
            best = Some(best.map_or(ep, |b| b.max(ep)));
        }
    }
    Ok(best)
}

/// Waits until the recorder acknowledges `episode` (polling [`query_ack`]), at most
/// `timeout`. The error names the queryable.
pub fn wait_for_ack(node: &Node, episode: u32, timeout: Duration) -> Result<(), NodeError> {
    let deadline = Instant::now() + timeout;
    loop {
        let now = Instant::now();
        let left = deadline.saturating_duration_since(now);
        if query_ack(node, left.min(Duration::from_millis(500)))?.is_some_and(|e| e >= episode) {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(NodeError::Timeout {
                topic: node.key(RECORDER_ACK_TOPIC),
                producer: "recorder".to_owned(),
                what: format!("the acknowledgement of episode {episode}"),
                timeout,
            });
        }
        if node.shutdown().wait_timeout(Duration::from_millis(20)) {
            return Err(NodeError::Shutdown);
        }
    }
}
