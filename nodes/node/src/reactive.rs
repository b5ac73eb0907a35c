//! The runtime of the reactive nodes of the lock-step graph (the lidar, the experts, the
//! policy): one event stream per node on tokio, and the node as a handler of its ticks.
//!
//! Every input of a node (the sim's episode events, the states of the node's car, its
//! other topics) and its shutdown are items of one tokio queue, fed by the transport's
//! receive callbacks (zenoh's, or the in-memory bus's) and by the shutdown token. The
//! node's task awaits that queue alone, under the deadline of the tick it is gathering
//! (`tokio::select!` of the queue and a timer): no polling, and SIGINT is an event like
//! any other, so a node waiting on a peer that died stops at once.
//!
//! For each state of its car the runtime asks the handler which other inputs that tick
//! needs ([`Reactive::wants`]: a topic and a stamp each), collects them as they come (in
//! any order, before or after the state), and calls [`Reactive::on_tick`] with them. A
//! START builds the episode's context ([`Reactive::on_start`]) and drops what the other
//! topics queued before it. A handler is the node's logic and its publishers, nothing of
//! the transport:
//!
//! ```text
//! let mut reactor = Reactor::new(&node, suffix::EGO_STATE, timeout)?;
//! let ov = reactor.input::<VehicleState>(&node, suffix::OV_STATE, |s| s)?;
//! node.announce()?;
//! let stats = reactor.run(&node, &mut handler)?;
//! ```
//!
//! A START is published before the first state of its episode by the same sim session,
//! and zenoh keeps the order of one session's link, so a START is taken before the
//! states of its episode.
//!
//! The runtime is tokio's multi-thread flavour with one worker, driven from the calling
//! thread ([`tokio::runtime::Runtime::block_on`]): zenoh's synchronous calls, which a
//! handler's publishers make, refuse tokio's current-thread flavour.

use crate::pubsub::{Stamped, SubHandle, TopicStats};
use crate::{Node, NodeError};
use seg_msgs::topics::suffix;
use seg_msgs::{EpisodeEvent, Message, Time, VehicleState};
use seg_world::{Env, EnvConfig};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::mpsc::{UnboundedReceiver, UnboundedSender, unbounded_channel};

/// Which of the node's other inputs ([`Reactor::input`]'s answer).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct InputId(usize);

/// One input a tick needs: the message of `input` stamped `stamp`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Want {
    /// The topic.
    pub input: InputId,
    /// The stamp of the message wanted.
    pub stamp: Time,
}

/// What [`Reactive::on_tick`] did with its tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Answer {
    /// It published its answer.
    Answered,
    /// It had nothing to answer (it logged why).
    Skipped,
}

/// One tick of the followed episode: the state of the node's car, and the inputs it
/// wanted, in the order of [`Reactive::wants`].
#[derive(Debug)]
pub struct Tick<X> {
    /// The state of the node's car.
    pub state: VehicleState,
    /// The wanted inputs, in the order asked for.
    pub inputs: Vec<X>,
}

/// A reactive node's logic: what it builds at each START and how it answers each tick.
pub trait Reactive {
    /// The context of one episode (its world, its expert, ...).
    type Episode;
    /// The node's other inputs: one type over its topics ([`Reactor::input`] maps each
    /// topic's messages into it).
    type Input: Send + 'static;

    /// The context of the episode that `ev` (a START) starts. An error is logged and the
    /// episode's states are skipped.
    fn on_start(&mut self, ev: &EpisodeEvent) -> Result<Self::Episode, NodeError>;

    /// The other inputs `state`'s tick needs (none: the tick is answered at once).
    fn wants(&self, episode: &Self::Episode, state: &VehicleState) -> Vec<Want>;

    /// Answers one tick (publishes). An error ends the node.
    fn on_tick(&mut self, episode: &mut Self::Episode, tick: Tick<Self::Input>) -> Result<Answer, NodeError>;
}

/// What the runtime did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReactorStats {
    /// Ticks the handler answered.
    pub answered: u64,
    /// Ticks the handler skipped ([`Answer::Skipped`]).
    pub skipped_by_handler: u64,
    /// States of an episode that had not started (no START, or its context failed).
    pub skipped_no_episode: u64,
    /// Ticks whose inputs did not all come within the timeout.
    pub skipped_no_input: u64,
    /// Ticks given up before their timeout because the next state or a START came
    /// while they waited (a peer that answers out of the lock-step order).
    pub skipped_overtaken: u64,
}

impl ReactorStats {
    /// Every state not answered.
    pub fn skipped(&self) -> u64 {
        self.skipped_by_handler + self.skipped_no_episode + self.skipped_no_input + self.skipped_overtaken
    }
}

/// One item of a node's event stream.
enum Event<X> {
    Episode(EpisodeEvent),
    State(VehicleState),
    Input(InputId, Time, X),
    Stop,
}

/// A tick waiting for its inputs (its deadline is the loop's one timer).
struct Pending {
    state: VehicleState,
    wants: Vec<Want>,
}

/// A reactive node's event stream and the loop that serves it (module docs).
pub struct Reactor<X> {
    tx: UnboundedSender<Event<X>>,
    rx: UnboundedReceiver<Event<X>>,
    /// Keep the subscriptions alive while the loop runs.
    subscribers: Vec<SubHandle>,
    state_topic: String,
    inputs: Vec<Arc<TopicStats>>,
    timeout: Duration,
}

impl<X> std::fmt::Debug for Reactor<X> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reactor")
            .field("state_topic", &self.state_topic)
            .field("inputs", &self.inputs.iter().map(|s| s.topic.as_str()).collect::<Vec<_>>())
            .field("timeout", &self.timeout)
            .finish_non_exhaustive()
    }
}

impl<X: Send + 'static> Reactor<X> {
    /// The event stream of a node that answers the states on `state_topic` (a topic
    /// suffix such as `ego/state`): the sim's episode events, those states and the node's
    /// shutdown. A tick whose inputs do not all come within `timeout` of its state is
    /// skipped with a warning. Declare it, and every [`Reactor::input`], before
    /// [`Node::announce`], like every subscriber.
    pub fn new(node: &Node, state_topic: &str, timeout: Duration) -> Result<Self, NodeError> {
        let (tx, rx) = unbounded_channel();
        let episodes = Self::feed(node, suffix::EPISODE, &tx, Event::Episode)?.0;
        let states = Self::feed(node, state_topic, &tx, Event::State)?.0;
        let stop = tx.clone();
        node.shutdown().on_trigger(move || {
            // The receiver is gone only once the loop has ended.
            let _ = stop.send(Event::Stop);
        });
        Ok(Self {
            tx,
            rx,
            subscribers: vec![episodes, states],
            state_topic: node.key(state_topic),
            inputs: Vec::new(),
            timeout,
        })
    }

    /// Adds the topic `name` (relative to the namespace) to the node's inputs, its
    /// messages mapped into the handler's input type by `map`.
    pub fn input<T>(
        &mut self,
        node: &Node,
        name: &str,
        map: impl Fn(T) -> X + Send + Sync + 'static,
    ) -> Result<InputId, NodeError>
    where
        T: Message + Stamped + Send + 'static,
    {
        let id = InputId(self.inputs.len());
        let (handle, stats) = Self::feed(node, name, &self.tx, move |m: T| Event::Input(id, m.stamp(), map(m)))?;
        self.subscribers.push(handle);
        self.inputs.push(stats);
        Ok(id)
    }

    fn feed<T: Message + Send + 'static>(
        node: &Node,
        name: &str,
        tx: &UnboundedSender<Event<X>>,
        event: impl Fn(T) -> Event<X> + Send + Sync + 'static,
    ) -> Result<(SubHandle, Arc<TopicStats>), NodeError> {
        let tx = tx.clone();
        node.subscribe_with(name, move |m: T| {
            let _ = tx.send(event(m));
        })
    }

    /// Serves the node's events until its shutdown: runs `handler` on tokio (module
    /// docs). Returns what it did.
    pub fn run<H: Reactive<Input = X>>(mut self, handler: &mut H) -> Result<ReactorStats, NodeError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("seg-node-reactor")
            .enable_time()
            .build()
            .map_err(|source| NodeError::Runtime { source })?;
        runtime.block_on(self.serve(handler))
    }

    async fn serve<H: Reactive<Input = X>>(&mut self, handler: &mut H) -> Result<ReactorStats, NodeError> {
        let mut stats = ReactorStats::default();
        let mut current: Option<(u32, H::Episode)> = None;
        let mut queued: Vec<(InputId, Time, X)> = Vec::new();
        let mut pending: Option<Pending> = None;
        // One timer for the loop, reset to each pending tick's deadline (not a new one per
        // wait: the expert's tick is woken two or three times before it is complete).
        let timer = tokio::time::sleep(Duration::ZERO);
        tokio::pin!(timer);
        loop {
            let event = if pending.is_some() {
                tokio::select! {
                    biased;
                    event = self.rx.recv() => event,
                    () = &mut timer => {
                        if let Some(p) = pending.take() {
                            self.give_up(&p, &queued, "within the timeout");
                            stats.skipped_no_input += 1;
                        }
                        continue;
                    }
                }
            } else {
                self.rx.recv().await
            };
            // The loop holds a sender, so the queue never closes while it runs.
            let Some(event) = event else { return Err(NodeError::Closed { topic: self.state_topic.clone() }) };
            match event {
                Event::Stop => break,
                Event::Episode(ev) if ev.kind == EpisodeEvent::KIND_START => {
                    if let Some(p) = pending.take() {
                        self.give_up(&p, &queued, &format!("before episode {} started", ev.episode));
                        stats.skipped_overtaken += 1;
                    }
                    // What the other topics queued before the START goes: through the
                    // episodes without an OV the OV's expert reads none of it, and the
                    // queue would grow by every tick.
                    let start = ev.header.stamp;
                    self.drop_stale(&mut queued, |_, stamp| stamp < start);
                    current = match handler.on_start(&ev) {
                        Ok(c) => Some((ev.episode, c)),
                        Err(e) => {
                            tracing::error!("episode {}: cannot start it: {e}", ev.episode);
                            None
                        }
                    };
                }
                Event::Episode(_) => {}
                Event::State(state) => {
                    let Some((_, episode)) = current.as_ref().filter(|(n, _)| *n == state.episode) else {
                        tracing::warn!(
                            topic = %self.state_topic,
                            "state of episode {} tick {} before its START: skipped",
                            state.episode,
                            state.tick
                        );
                        stats.skipped_no_episode += 1;
                        continue;
                    };
                    if let Some(p) = pending.take() {
                        self.give_up(&p, &queued, &format!("before the state of tick {}", state.tick));
                        stats.skipped_overtaken += 1;
                    }
                    let wants = handler.wants(episode, &state);
                    timer.as_mut().reset(tokio::time::Instant::now() + self.timeout);
                    pending = Some(Pending { state, wants });
                }
                Event::Input(id, stamp, x) => queued.push((id, stamp, x)),
            }
            if let Some(p) = pending.take_if(|p| complete(p, &queued)) {
                let inputs = self.take_inputs(&p.wants, &mut queued);
                let Some((_, episode)) = current.as_mut() else { continue };
                match handler.on_tick(episode, Tick { state: p.state, inputs })? {
                    Answer::Answered => stats.answered += 1,
                    Answer::Skipped => stats.skipped_by_handler += 1,
                }
            }
        }
        Ok(stats)
    }

    /// Drops (counted stale on their topic) the queued inputs for which `stale(input,
    /// stamp)` holds.
    fn drop_stale(&self, queued: &mut Vec<(InputId, Time, X)>, stale: impl Fn(InputId, Time) -> bool) {
        queued.retain(|(id, stamp, _)| {
            let drop = stale(*id, *stamp);
            if drop {
                self.inputs[id.0].stale.fetch_add(1, Ordering::Relaxed);
            }
            !drop
        });
    }

    /// Takes the wanted inputs out of the queue, in the order of `wants`, and drops
    /// (counted stale) the messages of those topics stamped before what was wanted.
    fn take_inputs(&self, wants: &[Want], queued: &mut Vec<(InputId, Time, X)>) -> Vec<X> {
        let mut out = Vec::with_capacity(wants.len());
        for w in wants {
            if let Some(i) = queued.iter().position(|(id, stamp, _)| *id == w.input && *stamp == w.stamp) {
                out.push(queued.remove(i).2);
            }
        }
        self.drop_stale(queued, |id, stamp| wants.iter().any(|w| w.input == id && stamp < w.stamp));
        out
    }

    /// Logs a tick given up, naming the inputs that did not come and `when` (within the
    /// timeout, before the next state).
    fn give_up(&self, p: &Pending, queued: &[(InputId, Time, X)], when: &str) {
        let missing: Vec<&str> =
            p.wants.iter().filter(|w| !has(queued, w)).map(|w| self.inputs[w.input.0].topic.as_str()).collect();
        tracing::warn!(
            "episode {} tick {}: no {} for it {when} ({:?}): skipped",
            p.state.episode,
            p.state.tick,
            missing.join(", "),
            self.timeout
        );
    }
}

fn has<X>(queued: &[(InputId, Time, X)], w: &Want) -> bool {
    queued.iter().any(|(id, stamp, _)| *id == w.input && *stamp == w.stamp)
}

fn complete<X>(p: &Pending, queued: &[(InputId, Time, X)]) -> bool {
    p.wants.iter().all(|w| has(queued, w))
}

/// The world of a START event's scenario, built as the sim builds it (the shared
/// default [`EnvConfig`]).
pub fn env_of(ev: &EpisodeEvent) -> Result<Env, NodeError> {
    let sc = crate::convert::scenario_from_msg(&ev.scenario)?;
    Env::with_scenario(EnvConfig::default(), &sc)
        .map_err(|source| NodeError::World { context: format!("the world of episode {}", ev.episode), source })
}
