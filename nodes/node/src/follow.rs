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
//! A START is published before the first state of its episode and zenoh keeps the order
//! of one publisher, so every START the sim sent before a state is queued when the state
//! is taken: draining the START queue then is enough.

use crate::{Node, NodeError, Subscriber};
use seg_msgs::topics::suffix;
use seg_msgs::{EpisodeEvent, VehicleState};
use seg_world::{Env, EnvConfig};
use std::time::Duration;

/// How long one wait for a state lasts before the shutdown token is looked at again.
const STATE_POLL: Duration = Duration::from_millis(100);

/// Follows the sim's episodes for a node that answers the states on one topic.
#[derive(Debug)]
pub struct EpisodeFollower<C> {
    episodes: Subscriber<EpisodeEvent>,
    states: Subscriber<VehicleState>,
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
    /// suffix such as `ego/state`). Declare it before [`Node::announce`], like every
    /// subscriber, so that nothing published after the announcement is missed.
    pub fn new(node: &Node, state_topic: &str) -> Result<Self, NodeError> {
        Ok(Self {
            episodes: node.subscriber(suffix::EPISODE)?,
            states: node.subscriber(state_topic)?,
            current: None,
            skipped: 0,
        })
    }

    /// The next state of the followed episode, waiting for it until the node shuts
    /// down. Every START queued before the state starts an episode: `start` builds its
    /// context from the event (an error is logged, and that episode's states are
    /// skipped). A state of an episode without a context is skipped with a warning and
    /// counted ([`Self::skipped`]).
    pub fn next(
        &mut self,
        node: &Node,
        mut start: impl FnMut(&EpisodeEvent) -> Result<C, NodeError>,
    ) -> Result<Next<'_, C>, NodeError> {
        let state = loop {
            if node.shutdown().is_triggered() {
                return Ok(Next::Shutdown);
            }
            let next = self.states.recv_timeout(STATE_POLL)?;
            // Episodes start also while no state comes (the OV's expert through the
            // episodes without an OV): `start` sees every START as it arrives.
            while let Some(ev) = self.episodes.try_recv() {
                if ev.kind != EpisodeEvent::KIND_START {
                    continue;
                }
                self.current = match start(&ev) {
                    Ok(c) => Some((ev.episode, c)),
                    Err(e) => {
                        tracing::error!("episode {}: cannot start it: {e}", ev.episode);
                        None
                    }
                };
            }
            let Some(state) = next else { continue };
            if self.current.as_ref().is_some_and(|(episode, _)| *episode == state.episode) {
                break state;
            }
            tracing::warn!(
                topic = self.states.topic(),
                "state of episode {} tick {} before its START: skipped",
                state.episode,
                state.tick
            );
            self.skipped += 1;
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
