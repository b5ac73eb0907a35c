//! Typed publish/subscribe over the seg-msgs CDR codec, with per-topic counters of
//! received and malformed messages.
//!
//! - [`Publisher<T>`]: reliable delivery (the default, and TCP underneath) with
//!   `CongestionControl::Block` (a slow subscriber slows the publisher down, nothing is
//!   dropped) and express (unbatched) sending, for lock-step latency.
//! - [`Subscriber<T>`]: decodes every sample in zenoh's receive callback and queues the
//!   good ones (unbounded: in lock-step at most a few are ever queued); a payload that
//!   does not decode as `T` is counted and dropped with a rate-limited warning, never a
//!   panic and never the end of the subscription. The node's shutdown is an event in
//!   the same queue ([`crate::Shutdown::on_trigger`]), so a wait on a peer ends at
//!   SIGINT without polling.
//! - [`RawSubscriber`]: the key expression and the payload bytes as they came (for the
//!   recorder).

use crate::error::NodeError;
use crate::memory::{Declaration, MemoryBus};
use crate::node::Transport;
use seg_msgs::{Message, Time};
use std::collections::VecDeque;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// How often at most a malformed-payload warning is logged per topic.
pub const MALFORMED_WARN_INTERVAL: Duration = Duration::from_secs(1);

/// Counters of one subscribed (or published) topic, shared with the node's summary.
#[derive(Debug)]
pub struct TopicStats {
    /// Key expression.
    pub topic: String,
    /// ROS 2 type name expected on it.
    pub type_name: &'static str,
    /// `"sub"` or `"pub"`.
    pub direction: &'static str,
    /// Messages decoded (sub) or sent (pub).
    pub ok: AtomicU64,
    /// Payloads that did not decode (sub only).
    pub malformed: AtomicU64,
    /// Messages dropped as stale by a lock-step wait (an older stamp than expected).
    pub stale: AtomicU64,
    last_warn: Mutex<Option<Instant>>,
}

impl TopicStats {
    pub(crate) fn new(topic: &str, type_name: &'static str, direction: &'static str) -> Self {
        TopicStats {
            topic: topic.to_owned(),
            type_name,
            direction,
            ok: AtomicU64::new(0),
            malformed: AtomicU64::new(0),
            stale: AtomicU64::new(0),
            last_warn: Mutex::new(None),
        }
    }

    /// Decoded/sent messages so far.
    pub fn ok(&self) -> u64 {
        self.ok.load(Ordering::Relaxed)
    }

    /// Malformed payloads dropped so far.
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }

    /// Stale messages dropped so far.
    pub fn stale(&self) -> u64 {
        self.stale.load(Ordering::Relaxed)
    }

    fn record_malformed(&self, len: usize, err: &dyn std::fmt::Display) {
        let n = self.malformed.fetch_add(1, Ordering::Relaxed) + 1;
        let mut last = self.last_warn.lock().unwrap_or_else(PoisonError::into_inner);
        let now = Instant::now();
        if last.is_none_or(|t| now.duration_since(t) >= MALFORMED_WARN_INTERVAL) {
            *last = Some(now);
            tracing::warn!(
                topic = %self.topic,
                "dropped a malformed {} payload ({len} bytes): {err} ({n} malformed on this topic so far)",
                self.type_name
            );
        }
    }
}

/// A message that carries the sim time of the tick it belongs to.
pub trait Stamped {
    /// The sim-time stamp.
    fn stamp(&self) -> Time;
}

macro_rules! stamped_by_header {
    ($($ty:ty),*) => {
        $(impl Stamped for $ty {
            fn stamp(&self) -> Time {
                self.header.stamp
            }
        })*
    };
}

stamped_by_header!(
    seg_msgs::LaserScan,
    seg_msgs::VehicleState,
    seg_msgs::ControlCommand,
    seg_msgs::ExpertAction,
    seg_msgs::StepStatus,
    seg_msgs::EpisodeEvent
);

impl Stamped for seg_msgs::Clock {
    fn stamp(&self) -> Time {
        self.clock
    }
}

/// What keeps a subscription (or a liveliness watch) alive, on either transport.
#[derive(Debug)]
pub(crate) enum SubHandle {
    Zenoh(#[allow(dead_code)] zenoh::pubsub::Subscriber<()>),
    Memory(#[allow(dead_code)] Declaration),
}

/// A publisher on either transport.
#[derive(Debug)]
enum PubInner {
    Zenoh(zenoh::pubsub::Publisher<'static>),
    Memory(MemoryBus, crate::memory::Key),
}

/// A typed publisher of `T` on one key expression.
#[derive(Debug)]
pub struct Publisher<T: Message> {
    inner: PubInner,
    stats: Arc<TopicStats>,
    _type: PhantomData<fn(&T)>,
}

impl<T: Message> Publisher<T> {
    pub(crate) fn declare(transport: &Transport, key: &str, stats: Arc<TopicStats>) -> Result<Self, NodeError> {
        let inner = match transport {
            Transport::Zenoh(session) => PubInner::Zenoh(
                session
                    .declare_publisher(key.to_owned())
                    .congestion_control(CongestionControl::Block)
                    .express(true)
                    .wait()
                    .map_err(|e| NodeError::zenoh(format!("declaring publisher on `{key}`"), e))?,
            ),
            Transport::Memory(bus) => PubInner::Memory(bus.clone(), crate::memory::key(key)?),
        };
        Ok(Publisher { inner, stats, _type: PhantomData })
    }

    /// Encodes and sends `msg`.
    pub fn put(&self, msg: &T) -> Result<(), NodeError> {
        let bytes = seg_msgs::encode(msg).map_err(|e| NodeError::Encode {
            topic: self.stats.topic.clone(),
            type_name: T::TYPE_NAME,
            message: e.to_string(),
        })?;
        self.put_bytes(bytes)
    }

    /// Sends raw bytes on this topic (tests use it to inject garbage).
    pub fn put_bytes(&self, bytes: Vec<u8>) -> Result<(), NodeError> {
        match &self.inner {
            PubInner::Zenoh(p) => {
                p.put(bytes)
                    .wait()
                    .map_err(|e| NodeError::zenoh(format!("publishing on `{}`", self.stats.topic), e))?;
            }
            PubInner::Memory(bus, key) => bus.put(key, &bytes),
        }
        self.stats.ok.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// The key expression.
    pub fn topic(&self) -> &str {
        &self.stats.topic
    }

    /// Whether at least one subscriber currently matches this publisher.
    pub fn has_subscribers(&self) -> bool {
        match &self.inner {
            PubInner::Zenoh(p) => p.matching_status().wait().is_ok_and(|s| s.matching()),
            PubInner::Memory(bus, key) => bus.has_subscribers(key),
        }
    }
}

/// What a subscriber's queue holds: a message, or the node's shutdown.
#[derive(Debug)]
pub(crate) enum Item<T> {
    /// A decoded message.
    Msg(T),
    /// The node's shutdown was triggered.
    Shutdown,
}

/// Subscribes on `key` (zenoh, or the in-memory bus) to samples decoded as `T`, handing
/// each to `on_msg` (malformed payloads counted in `stats` and dropped): the callback
/// queues it, so one queue may take several topics, in arrival order
/// ([`crate::reactive::Reactor`]).
pub(crate) fn declare_with<T>(
    transport: &Transport,
    key: &str,
    stats: Arc<TopicStats>,
    on_msg: impl Fn(T) + Send + Sync + 'static,
) -> Result<SubHandle, NodeError>
where
    T: Message + Send + 'static,
{
    let on_bytes = move |bytes: &[u8]| match seg_msgs::decode::<T>(bytes) {
        Ok(msg) => {
            stats.ok.fetch_add(1, Ordering::Relaxed);
            on_msg(msg);
        }
        Err(e) => stats.record_malformed(bytes.len(), &e),
    };
    match transport {
        Transport::Zenoh(session) => session
            .declare_subscriber(key.to_owned())
            .callback(move |sample: zenoh::sample::Sample| on_bytes(&sample.payload().to_bytes()))
            .wait()
            .map(SubHandle::Zenoh)
            .map_err(|e| NodeError::zenoh(format!("declaring subscriber on `{key}`"), e)),
        Transport::Memory(bus) => Ok(SubHandle::Memory(bus.subscribe(key, Arc::new(move |_, b: &[u8]| on_bytes(b)))?)),
    }
}

/// Puts the shutdown event into `tx`'s queue when `shutdown` is triggered.
pub(crate) fn wake_on_shutdown<E: Send + 'static>(shutdown: &crate::Shutdown, tx: Sender<Item<E>>) {
    shutdown.on_trigger(move || {
        let _ = tx.send(Item::Shutdown);
    });
}

/// A typed subscriber of `T` on one key expression (see the module docs).
#[derive(Debug)]
pub struct Subscriber<T: Message> {
    _inner: SubHandle,
    rx: Receiver<Item<T>>,
    pending: VecDeque<T>,
    stats: Arc<TopicStats>,
    /// The node's token: a [`Subscriber::recv_stamped`] wait ends when it is triggered.
    shutdown: crate::Shutdown,
}

impl<T: Message + Send + 'static> Subscriber<T> {
    pub(crate) fn declare(
        transport: &Transport,
        key: &str,
        stats: Arc<TopicStats>,
        shutdown: crate::Shutdown,
    ) -> Result<Self, NodeError> {
        let (tx, rx) = mpsc::channel::<Item<T>>();
        let queue = tx.clone();
        let inner = declare_with(transport, key, Arc::clone(&stats), move |m| {
            // The receiver is gone only while the node shuts down.
            let _ = queue.send(Item::Msg(m));
        })?;
        wake_on_shutdown(&shutdown, tx);
        Ok(Subscriber { _inner: inner, rx, pending: VecDeque::new(), stats, shutdown })
    }
}

impl<T: Message> Subscriber<T> {
    /// The key expression.
    pub fn topic(&self) -> &str {
        &self.stats.topic
    }

    /// The topic's counters.
    pub fn stats(&self) -> &TopicStats {
        &self.stats
    }

    /// The next queued message from the channel (the shutdown event skipped).
    fn try_take(&self) -> Option<T> {
        loop {
            match self.rx.try_recv() {
                Ok(Item::Msg(m)) => return Some(m),
                Ok(Item::Shutdown) => {}
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return None,
            }
        }
    }

    /// The next message if one is queued.
    pub fn try_recv(&mut self) -> Option<T> {
        if let Some(m) = self.pending.pop_front() {
            return Some(m);
        }
        self.try_take()
    }

    /// The next message, waiting at most `timeout`; `Ok(None)` on timeout, and at once
    /// when the node's shutdown is triggered during the wait.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<T>, NodeError> {
        if let Some(m) = self.pending.pop_front() {
            return Ok(Some(m));
        }
        match self.rx.recv_timeout(timeout) {
            Ok(Item::Msg(m)) => Ok(Some(m)),
            Ok(Item::Shutdown) | Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(NodeError::Closed { topic: self.stats.topic.clone() }),
        }
    }

    /// Drains the queue and returns the newest message, if any came (free-running mode:
    /// hold the latest).
    pub fn latest(&mut self) -> Option<T> {
        let mut last = self.pending.pop_back();
        self.pending.clear();
        while let Some(m) = self.try_take() {
            last = Some(m);
        }
        last
    }

    /// Puts a message back at the front of the queue (it will be returned next).
    pub fn unread(&mut self, msg: T) {
        self.pending.push_front(msg);
    }
}

impl<T: Message + Stamped> Subscriber<T> {
    /// Drops every queued message stamped before `stamp` (counted as stale) and keeps
    /// the rest; returns how many it dropped. A node that waits for nothing on this topic
    /// for a while (the OV's expert through the episodes without an OV) calls it at each
    /// episode's START, so its queue holds at most one episode.
    pub fn discard_before(&mut self, stamp: Time) -> usize {
        while let Some(m) = self.try_take() {
            self.pending.push_back(m);
        }
        let before = self.pending.len();
        self.pending.retain(|m| m.stamp() >= stamp);
        let dropped = before - self.pending.len();
        self.stats.stale.fetch_add(dropped as u64, Ordering::Relaxed);
        dropped
    }

    /// Lock-step receive: the message stamped `stamp`, waiting until `deadline`.
    /// Messages with an older stamp are dropped (counted as stale); a newer one is kept
    /// for later and the wait goes on. `Ok(None)` when the deadline passes;
    /// [`NodeError::Shutdown`] as soon as the node's shutdown (SIGINT) is triggered and no
    /// message is queued, so that a node waiting on a peer that died still stops at once
    /// (the shutdown is an event in this queue: the wait does not poll).
    pub fn recv_stamped(&mut self, stamp: Time, deadline: Instant) -> Result<Option<T>, NodeError> {
        loop {
            if let Some(i) = self.pending.iter().position(|m| m.stamp() == stamp) {
                return Ok(self.pending.remove(i));
            }
            let now = Instant::now();
            let item = if now >= deadline {
                match self.rx.try_recv() {
                    Ok(item) => item,
                    Err(_) => return Ok(None),
                }
            } else if self.shutdown.is_triggered() {
                match self.try_take() {
                    Some(m) => Item::Msg(m),
                    None => return Err(NodeError::Shutdown),
                }
            } else {
                match self.rx.recv_timeout(deadline - now) {
                    Ok(item) => item,
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => {
                        return Err(NodeError::Closed { topic: self.stats.topic.clone() });
                    }
                }
            };
            // The shutdown event: the next round sees the token and drains what is left.
            let Item::Msg(msg) = item else { continue };
            match msg.stamp().cmp(&stamp) {
                std::cmp::Ordering::Equal => return Ok(Some(msg)),
                std::cmp::Ordering::Less => {
                    self.stats.stale.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(topic = %self.stats.topic, "dropped a stale message (stamp {:?} < {:?})", msg.stamp(), stamp);
                }
                std::cmp::Ordering::Greater => self.pending.push_back(msg),
            }
        }
    }
}

/// One sample as it came: key expression and payload bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawSample {
    /// The key expression it was published on.
    pub key: String,
    /// The payload (CDR for every topic of the namespace).
    pub payload: Vec<u8>,
}

/// What a [`RawSubscriber::recv_until`] wait ended with: the node's events in arrival
/// order (a dora-like event stream: inputs, timers, stop).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RawEvent {
    /// A sample.
    Sample(RawSample),
    /// The deadline passed with nothing queued.
    Timer,
    /// The node's shutdown was triggered (SIGINT).
    Stop,
}

/// A subscriber that hands over samples undecoded (e.g. to record them). The node's
/// shutdown is an event in its queue, as in [`Subscriber`]'s.
#[derive(Debug)]
pub struct RawSubscriber {
    _inner: Vec<SubHandle>,
    rx: Receiver<Item<RawSample>>,
    key: String,
    /// The shutdown event, taken by [`RawSubscriber::try_recv`] and not yet returned.
    stop_pending: std::cell::Cell<bool>,
}

impl RawSubscriber {
    /// One zenoh subscriber per key expression, all into one queue (in arrival order),
    /// woken by `shutdown`.
    pub(crate) fn declare_many(
        transport: &Transport,
        keys: &[String],
        shutdown: &crate::Shutdown,
    ) -> Result<Self, NodeError> {
        let (tx, rx) = mpsc::channel::<Item<RawSample>>();
        let mut inner = Vec::with_capacity(keys.len());
        for key in keys {
            let tx = tx.clone();
            inner.push(match transport {
                Transport::Zenoh(session) => SubHandle::Zenoh(
                    session
                        .declare_subscriber(key.clone())
                        .callback(move |sample: zenoh::sample::Sample| {
                            let _ = tx.send(Item::Msg(RawSample {
                                key: sample.key_expr().as_str().to_owned(),
                                payload: sample.payload().to_bytes().into_owned(),
                            }));
                        })
                        .wait()
                        .map_err(|e| NodeError::zenoh(format!("declaring subscriber on `{key}`"), e))?,
                ),
                Transport::Memory(bus) => SubHandle::Memory(bus.subscribe(
                    key,
                    Arc::new(move |k: &str, p: &[u8]| {
                        let _ = tx.send(Item::Msg(RawSample { key: k.to_owned(), payload: p.to_vec() }));
                    }),
                )?),
            });
        }
        wake_on_shutdown(shutdown, tx);
        Ok(RawSubscriber { _inner: inner, rx, key: keys.join(", "), stop_pending: std::cell::Cell::new(false) })
    }

    /// The key expression(s) subscribed to (comma-separated).
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The next event: a sample, [`RawEvent::Stop`] when the node's shutdown comes (once:
    /// a later wait sees the samples still queued, then waits again), or
    /// [`RawEvent::Timer`] when `deadline` passes first (`None`: no deadline). A loop
    /// over it needs no polling interval: it wakes for samples, for its own deadlines
    /// and for the shutdown only.
    pub fn recv_until(&self, deadline: Option<Instant>) -> Result<RawEvent, NodeError> {
        if self.stop_pending.replace(false) {
            return Ok(RawEvent::Stop);
        }
        let item = match deadline {
            None => self.rx.recv().map_err(|_| NodeError::Closed { topic: self.key.clone() })?,
            Some(d) => match self.rx.recv_timeout(d.saturating_duration_since(Instant::now())) {
                Ok(item) => item,
                Err(RecvTimeoutError::Timeout) => return Ok(RawEvent::Timer),
                Err(RecvTimeoutError::Disconnected) => return Err(NodeError::Closed { topic: self.key.clone() }),
            },
        };
        Ok(match item {
            Item::Msg(s) => RawEvent::Sample(s),
            Item::Shutdown => RawEvent::Stop,
        })
    }

    /// The next sample, waiting at most `timeout`; `Ok(None)` on timeout, and at once
    /// when the node's shutdown is triggered during the wait.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<RawSample>, NodeError> {
        match self.recv_until(Some(Instant::now() + timeout))? {
            RawEvent::Sample(s) => Ok(Some(s)),
            RawEvent::Timer | RawEvent::Stop => Ok(None),
        }
    }

    /// The next sample if one is queued (a shutdown event on the way is kept for the
    /// next [`RawSubscriber::recv_until`]).
    pub fn try_recv(&self) -> Option<RawSample> {
        loop {
            match self.rx.try_recv() {
                Ok(Item::Msg(s)) => return Some(s),
                Ok(Item::Shutdown) => self.stop_pending.set(true),
                Err(_) => return None,
            }
        }
    }
}
