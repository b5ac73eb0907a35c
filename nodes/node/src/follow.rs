//! The loop every reactive node of the lock-step graph shares (the lidar, the experts, the
//! policy): wait for the next state of the node's car, start the episodes whose START
//! came before it, and hand the state to the node with the context it built for that
//! episode, skipping (with a warning) a state whose episode has not started.
//!
//! ```text
//! let mut follow = EpisodeFollower::new(&node, suffix::EGO_STATE)?;
//! node.announce()?;
//! while let Next::State(state, env) = follow.next(&node, |ev| follow::env_of(ev))? {
//!     // answer `state` (gather the other inputs of its tick, publish)
//! }
//! ```
//!
//! The follower's inputs are one event stream in arrival order: the episode events, the
//! states and the node's shutdown, each an item of one queue (two zenoh subscribers and
//! the shutdown token feed it), so the loop blocks on that queue alone and never polls.
//! A START is published before the first state of its episode by the same sim session,
//! and zenoh keeps the order of one session's link, so a START is taken before the
//! states of its episode.

use crate::pubsub::{Item, wake_on_shutdown};
use crate::{Node, NodeError};
use seg_msgs::topics::suffix;
use seg_msgs::{EpisodeEvent, VehicleState};
use seg_world::{Env, EnvConfig};
use std::sync::mpsc::{self, Receiver};

/// One input of the follower's event stream.
#[derive(Debug)]
enum Input {
    Episode(EpisodeEvent),
    State(VehicleState),
}

/// Follows the sim's episodes for a node that answers the states on one topic.
#[derive(Debug)]
pub struct EpisodeFollower<C> {
    _subscribers: [crate::pubsub::SubHandle; 2],
    events: Receiver<Item<Input>>,
    state_topic: String,
    current: Option<(u32, C)>,
    skipped: u64,
}

/// What [`EpisodeFollower::next`] returns.
#[derive(Debug)]
pub enum Next<'a, C> {
    /// A state of the episode being followed, with the context built from its START.
    State(VehicleState, &'a mut C),
    /// The node's shutdown token was triggered (SIGINT, SIGTERM).
    Shutdown,
}

impl<C> EpisodeFollower<C> {
    /// Subscribes to the episode events and to the states on `state_topic` (a topic
    /// suffix such as `ego/state`), into one event stream with the node's shutdown.
    /// Declare it before [`Node::announce`], like every subscriber, so that nothing
    /// published after the announcement is missed.
    pub fn new(node: &Node, state_topic: &str) -> Result<Self, NodeError> {
        let (tx, events) = mpsc::channel();
        let episodes = node.subscribe_into(suffix::EPISODE, tx.clone(), Input::Episode)?;
        let states = node.subscribe_into(state_topic, tx.clone(), Input::State)?;
        wake_on_shutdown(node.shutdown(), tx);
        Ok(Self {
            _subscribers: [episodes, states],
            events,
            state_topic: node.key(state_topic),
            current: None,
            skipped: 0,
        })
    }

    /// The next state of the followed episode, waiting for it until the node shuts
    /// down. Each START starts an episode as it arrives (also while no state comes: the
    /// OV's expert through the episodes without an OV): `start` builds its context from
    /// the event (an error is logged, and that episode's states are skipped). A state of
    /// an episode without a context is skipped with a warning and counted
    /// ([`Self::skipped`]).
    pub fn next(
        &mut self,
        node: &Node,
        mut start: impl FnMut(&EpisodeEvent) -> Result<C, NodeError>,
    ) -> Result<Next<'_, C>, NodeError> {
        let state = loop {
            if node.shutdown().is_triggered() {
                return Ok(Next::Shutdown);
            }
            let input = match self.events.recv() {
                Ok(Item::Msg(input)) => input,
                // The next round sees the token.
                Ok(Item::Shutdown) => continue,
                Err(_) => return Err(NodeError::Closed { topic: self.state_topic.clone() }),
            };
            match input {
                Input::Episode(ev) if ev.kind == EpisodeEvent::KIND_START => {
                    self.current = match start(&ev) {
                        Ok(c) => Some((ev.episode, c)),
                        Err(e) => {
                            tracing::error!("episode {}: cannot start it: {e}", ev.episode);
                            None
                        }
                    };
                }
                Input::Episode(_) => {}
                Input::State(state) => {
                    if self.current.as_ref().is_some_and(|(episode, _)| *episode == state.episode) {
                        break state;
                    }
                    tracing::warn!(
                        topic = %self.state_topic,
                        "state of episode {} tick {} before its START: skipped",
                        state.episode,
                        state.tick
                    );
                    self.skipped += 1;
                }
            }
        };
        match self.current.as_mut() {
            Some((_, c)) => Ok(Next::State(state, c)),
            None => Err(NodeError::Invalid("the followed episode vanished".into())),
        }
    }

    /// States skipped because their episode had not started.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

/// The world of a START event's scenario, built as the sim builds it (the shared
/// default [`EnvConfig`]).
pub fn env_of(ev: &EpisodeEvent) -> Result<Env, NodeError> {
    let sc = crate::convert::scenario_from_msg(&ev.scenario)?;
    Env::with_scenario(EnvConfig::default(), &sc)
        .map_err(|source| NodeError::World { context: format!("the world of episode {}", ev.episode), source })
}
