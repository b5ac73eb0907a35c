//! [`Node`]: one node's zenoh session, namespace, remaps, shutdown token, liveliness and
//! topic counters, with the helpers that create typed publishers and subscribers.

use crate::args::CommonArgs;
use crate::error::NodeError;
use crate::memory::{Declaration, MemoryBus};
use crate::pubsub::{Publisher, RawSubscriber, SubHandle, Subscriber, TopicStats};
use crate::shutdown::Shutdown;
use seg_msgs::Message;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::sample::SampleKind;

/// The key-expression segment under which nodes declare liveliness: `{ns}/alive/{role}`.
pub const ALIVE_SEGMENT: &str = "alive";
/// The segment of every announced node's readiness queryable: `{ns}/ready/{role}`. An
/// answer to a query on it proves that the node has processed every declaration (the
/// subscribers) the querying session sent it before the query: zenoh delivers the
/// messages of one link in order. `--announce-after` uses it so that an observer (the
/// viewer, the recorder) announces only once every publisher it waits for knows its
/// subscriptions; a liveliness token seen says only the converse.
pub const READY_SEGMENT: &str = "ready";

/// Opens a zenoh session from the common args (config file or embedded default, then
/// `--mode`/`--listen`/`--connect`).
pub fn open_session(args: &CommonArgs) -> Result<zenoh::Session, NodeError> {
    let config = args.zenoh_config()?;
    zenoh::open(config).wait().map_err(|e| NodeError::zenoh("opening the zenoh session", e))
}

/// Parses `--remap FROM=TO` arguments (names relative to the namespace; a TO starting
/// with `/` is absolute).
pub fn parse_remaps(remaps: &[String]) -> Result<Vec<(String, String)>, NodeError> {
    remaps
        .iter()
        .map(|r| {
            let (from, to) = r.split_once('=').ok_or_else(|| NodeError::BadArgument {
                arg: format!("--remap {r}"),
                message: "expected FROM=TO".to_owned(),
            })?;
            let (from, to) = (from.trim().trim_matches('/'), to.trim());
            if from.is_empty() || to.trim_matches('/').is_empty() {
                return Err(NodeError::BadArgument { arg: format!("--remap {r}"), message: "empty name".to_owned() });
            }
            Ok((from.to_owned(), to.to_owned()))
        })
        .collect()
}

/// What a node talks through: a zenoh session (every shipped binary), or the in-memory
/// bus of the nodes of one process ([`crate::memory`]; tests and benchmarks).
#[derive(Debug)]
pub(crate) enum Transport {
    Zenoh(zenoh::Session),
    Memory(MemoryBus),
}

/// A liveliness token on either transport.
#[derive(Debug)]
enum Token {
    Zenoh(zenoh::liveliness::LivelinessToken),
    Memory(#[allow(dead_code)] Declaration),
}

/// A queryable ([`Node::declare_queryable`]): answers while it is kept.
#[derive(Debug)]
pub struct Queryable(QueryableInner);

#[derive(Debug)]
enum QueryableInner {
    Zenoh(zenoh::query::Queryable<()>),
    Memory(#[allow(dead_code)] Declaration),
}

/// One running node: its role (e.g. `sim`, `lidar`, `expert-ego`), namespace, session
/// and bookkeeping. Declare every subscriber and publisher first, then [`Node::announce`]
/// (the liveliness token tells the others this node is ready to receive).
#[derive(Debug)]
pub struct Node {
    role: String,
    namespace: String,
    session: Transport,
    remaps: Vec<(String, String)>,
    shutdown: Shutdown,
    stats: Mutex<Vec<Arc<TopicStats>>>,
    token: Option<Token>,
    /// Answers `{ns}/ready/{role}` from the announcement on.
    ready: Option<Queryable>,
    /// Roles to see before announcing, and how long to wait for them.
    announce_after: Vec<String>,
    announce_timeout: Duration,
}

impl Node {
    /// Opens the session described by `args` for a node of `role`.
    pub fn open(role: &str, args: &CommonArgs, shutdown: Shutdown) -> Result<Node, NodeError> {
        args.apply_nice()?;
        let remaps = parse_remaps(&args.remap)?;
        let announce_timeout = args.announce_timeout()?;
        let session = open_session(args)?;
        tracing::info!(role, namespace = args.namespace(), zid = %session.zid(), "zenoh session open");
        let mut node = Node::with_session(role, args.namespace(), session, remaps, shutdown);
        node.set_announce_after(&args.announce_after, announce_timeout);
        Ok(node)
    }

    /// Wraps an open session (tests, several nodes in one process).
    pub fn with_session(
        role: &str,
        namespace: &str,
        session: zenoh::Session,
        remaps: Vec<(String, String)>,
        shutdown: Shutdown,
    ) -> Node {
        Self::with_transport(role, namespace, Transport::Zenoh(session), remaps, shutdown)
    }

    /// A node on the in-memory bus `bus` ([`crate::memory`]) instead of zenoh: every node
    /// of the process given the same bus hears the others. For tests and benchmarks of
    /// the nodes' own loops; the shipped binaries always use zenoh.
    pub fn in_memory(role: &str, namespace: &str, bus: &MemoryBus, shutdown: Shutdown) -> Node {
        Self::with_transport(role, namespace, Transport::Memory(bus.clone()), Vec::new(), shutdown)
    }

    fn with_transport(
        role: &str,
        namespace: &str,
        session: Transport,
        remaps: Vec<(String, String)>,
        shutdown: Shutdown,
    ) -> Node {
        Node {
            role: role.to_owned(),
            namespace: namespace.trim_matches('/').to_owned(),
            session,
            remaps,
            shutdown,
            stats: Mutex::new(Vec::new()),
            token: None,
            ready: None,
            announce_after: Vec::new(),
            announce_timeout: Duration::from_secs_f64(CommonArgs::DEFAULT_ANNOUNCE_TIMEOUT_S),
        }
    }

    /// Makes [`Node::announce`] wait (at most `timeout`) until every role in `roles` has
    /// its token up (`--announce-after`; empty roles are ignored).
    pub fn set_announce_after(&mut self, roles: &[String], timeout: Duration) {
        self.announce_after = roles.iter().map(|r| r.trim().to_owned()).filter(|r| !r.is_empty()).collect();
        self.announce_timeout = timeout;
    }

    /// The node's role.
    pub fn role(&self) -> &str {
        &self.role
    }

    /// The namespace (no leading or trailing `/`).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The zenoh session (`None` on the in-memory bus).
    pub fn session(&self) -> Option<&zenoh::Session> {
        match &self.session {
            Transport::Zenoh(s) => Some(s),
            Transport::Memory(_) => None,
        }
    }

    /// Answers queries on the topic `name` (relative to the namespace) with `answer`:
    /// its payload, or an error text the querier sees as an error reply.
    pub fn declare_queryable(
        &self,
        name: &str,
        answer: impl Fn() -> Result<Vec<u8>, String> + Send + Sync + 'static,
    ) -> Result<Queryable, NodeError> {
        let key = self.key(name);
        Ok(Queryable(match &self.session {
            Transport::Zenoh(session) => QueryableInner::Zenoh(
                session
                    .declare_queryable(key.clone())
                    .callback(move |query: zenoh::query::Query| {
                        let r = match answer() {
                            Ok(bytes) => query.reply(query.key_expr().clone(), bytes).wait(),
                            Err(text) => query.reply_err(text).wait(),
                        };
                        if let Err(e) = r {
                            tracing::warn!("answering a query on `{}`: {e}", query.key_expr());
                        }
                    })
                    .wait()
                    .map_err(|e| NodeError::zenoh(format!("declaring queryable `{key}`"), e))?,
            ),
            Transport::Memory(bus) => QueryableInner::Memory(bus.declare_queryable(&key, Arc::new(answer))?),
        }))
    }

    /// Queries the topic `name` (relative to the namespace): every answer within
    /// `timeout`, each a payload or an error reply's text.
    pub fn query(&self, name: &str, timeout: Duration) -> Result<Vec<Result<Vec<u8>, String>>, NodeError> {
        let key = self.key(name);
        match &self.session {
            Transport::Zenoh(session) => {
                let replies = session
                    .get(key.clone())
                    .timeout(timeout)
                    .wait()
                    .map_err(|e| NodeError::zenoh(format!("querying `{key}`"), e))?;
                let mut out = Vec::new();
                while let Ok(reply) = replies.recv() {
                    out.push(match reply.result() {
                        Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                        Err(e) => Err(e
                            .payload()
                            .try_to_string()
                            .map_or_else(|_| "an error reply".to_owned(), std::borrow::Cow::into_owned)),
                    });
                }
                Ok(out)
            }
            Transport::Memory(bus) => bus.query(&key),
        }
    }

    /// The shutdown token.
    pub fn shutdown(&self) -> &Shutdown {
        &self.shutdown
    }

    /// The full key expression of a topic named relative to the namespace (e.g.
    /// `ego/cmd` -> `seg/w0/ego/cmd`), after remapping. A name that already starts with
    /// the namespace is taken as full.
    pub fn key(&self, name: &str) -> String {
        let name = name.trim_start_matches('/');
        let rel = name.strip_prefix(&self.namespace).and_then(|r| r.strip_prefix('/')).unwrap_or(name);
        for (from, to) in &self.remaps {
            if from == rel {
                return match to.strip_prefix('/') {
                    Some(abs) => abs.to_owned(),
                    None => format!("{}/{}", self.namespace, to.trim_end_matches('/')),
                };
            }
        }
        format!("{}/{rel}", self.namespace)
    }

    fn register(&self, key: &str, type_name: &'static str, direction: &'static str) -> Arc<TopicStats> {
        let stats = Arc::new(TopicStats::new(key, type_name, direction));
        self.stats.lock().unwrap_or_else(PoisonError::into_inner).push(Arc::clone(&stats));
        stats
    }

    /// A typed publisher on topic `name` (relative to the namespace).
    pub fn publisher<T: Message>(&self, name: &str) -> Result<Publisher<T>, NodeError> {
        let key = self.key(name);
        let stats = self.register(&key, T::TYPE_NAME, "pub");
        Publisher::declare(&self.session, &key, stats)
    }

    /// A typed subscriber on topic `name` (relative to the namespace).
    pub fn subscriber<T: Message + Send + 'static>(&self, name: &str) -> Result<Subscriber<T>, NodeError> {
        let key = self.key(name);
        let stats = self.register(&key, T::TYPE_NAME, "sub");
        Subscriber::declare(&self.session, &key, stats, self.shutdown.clone())
    }

    /// A subscriber on topic `name` that hands each decoded message to `on_msg`, counted
    /// in the node's summary like [`Node::subscriber`]'s (several topics into one queue:
    /// [`crate::reactive::Reactor`]); also its counters.
    pub(crate) fn subscribe_with<T>(
        &self,
        name: &str,
        on_msg: impl Fn(T) + Send + Sync + 'static,
    ) -> Result<(SubHandle, Arc<TopicStats>), NodeError>
    where
        T: Message + Send + 'static,
    {
        let key = self.key(name);
        let stats = self.register(&key, T::TYPE_NAME, "sub");
        let handle = crate::pubsub::declare_with(&self.session, &key, Arc::clone(&stats), on_msg)?;
        Ok((handle, stats))
    }

    /// An undecoded subscriber on a full key expression (wildcards allowed, e.g.
    /// `seg/w0/**`).
    pub fn raw_subscriber(&self, key_expr: &str) -> Result<RawSubscriber, NodeError> {
        RawSubscriber::declare_many(&self.session, &[key_expr.to_owned()], &self.shutdown)
    }

    /// A raw subscriber on several key expressions (absolute, like
    /// [`Node::raw_subscriber`]'s), with one queue: an observer that needs some topics
    /// only, since every sample delivered costs its publisher, too.
    pub fn raw_subscriber_many(&self, key_exprs: &[String]) -> Result<RawSubscriber, NodeError> {
        RawSubscriber::declare_many(&self.session, key_exprs, &self.shutdown)
    }

    /// The liveliness key of a role: `{ns}/alive/{role}`.
    pub fn alive_key(&self, role: &str) -> String {
        format!("{}/{ALIVE_SEGMENT}/{role}", self.namespace)
    }

    /// The readiness key of a role: `{ns}/ready/{role}` ([`READY_SEGMENT`]).
    pub fn ready_key(&self, role: &str) -> String {
        format!("{}/{READY_SEGMENT}/{role}", self.namespace)
    }

    /// Declares this node's readiness queryable `{ns}/ready/{role}` and its liveliness
    /// token `{ns}/alive/{role}`. Call it after every subscriber and publisher is
    /// declared. With `--announce-after` roles ([`Node::set_announce_after`]) it first
    /// waits until their tokens are up ([`NodeError::NotReadyToAnnounce`] names those
    /// still missing at the timeout) and until each has answered on its readiness key,
    /// so that each knows this node's subscriptions ([`NodeError::NoReadyAnswer`]); no
    /// token is declared on either error.
    pub fn announce(&mut self) -> Result<(), NodeError> {
        if !self.announce_after.is_empty() {
            let deadline = Instant::now() + self.announce_timeout;
            tracing::info!(roles = ?self.announce_after, "waiting for these tokens before announcing");
            match self.wait_for_roles(&self.announce_after, self.announce_timeout) {
                Ok(()) => {}
                Err(NodeError::NotReady { namespace, missing, timeout }) => {
                    return Err(NodeError::NotReadyToAnnounce { role: self.role.clone(), namespace, missing, timeout });
                }
                Err(e) => return Err(e),
            }
            self.wait_for_ready_answers(&self.announce_after, deadline)?;
        }
        let ready_key = self.ready_key(&self.role);
        self.ready = Some(self.declare_queryable(&ready_key, || Ok(Vec::new()))?);
        let key = self.alive_key(&self.role);
        let token = match &self.session {
            Transport::Zenoh(session) => Token::Zenoh(
                session
                    .liveliness()
                    .declare_token(key.clone())
                    .wait()
                    .map_err(|e| NodeError::zenoh(format!("declaring liveliness token `{key}`"), e))?,
            ),
            Transport::Memory(bus) => Token::Memory(bus.declare_token(&key)?),
        };
        tracing::info!(token = %key, "announced");
        self.token = Some(token);
        Ok(())
    }

    /// Queries `{ns}/ready/{role}` of every role until each has answered (retrying
    /// every 0.5 s at most), or `deadline` passes, or shutdown is requested.
    fn wait_for_ready_answers(&self, roles: &[String], deadline: Instant) -> Result<(), NodeError> {
        let started = Instant::now();
        let mut missing: Vec<String> = roles.to_vec();
        loop {
            let mut still = Vec::new();
            for role in &missing {
                let key = self.ready_key(role);
                let wait = deadline
                    .saturating_duration_since(Instant::now())
                    .clamp(Duration::from_millis(10), Duration::from_millis(500));
                let answered = self.query(&key, wait)?.iter().any(Result::is_ok);
                if !answered {
                    still.push(role.clone());
                }
            }
            if still.is_empty() {
                return Ok(());
            }
            if self.shutdown.is_triggered() {
                return Err(NodeError::Shutdown);
            }
            if Instant::now() >= deadline {
                return Err(NodeError::NoReadyAnswer {
                    role: self.role.clone(),
                    namespace: self.namespace.clone(),
                    missing: still,
                    timeout: started.elapsed(),
                });
            }
            missing = still;
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A live view of which roles have a liveliness token up in this namespace.
    pub fn presence(&self) -> Result<Presence, NodeError> {
        Presence::declare(&self.session, &self.namespace)
    }

    /// Waits until every role in `roles` has its liveliness token up (or `timeout`
    /// passes, or shutdown is requested).
    pub fn wait_for_roles(&self, roles: &[String], timeout: Duration) -> Result<(), NodeError> {
        if roles.is_empty() {
            return Ok(());
        }
        let presence = self.presence()?;
        presence.wait_for(roles, timeout, &self.shutdown)
    }

    /// Counters of every topic this node declared.
    pub fn topic_stats(&self) -> Vec<Arc<TopicStats>> {
        self.stats.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    /// Malformed payloads dropped so far on the topic `key` (a full key expression).
    pub fn malformed_on(&self, key: &str) -> u64 {
        self.topic_stats().iter().filter(|s| s.topic == key).map(|s| s.malformed()).sum()
    }

    /// A one-line summary of the topic counters, e.g. for the log at shutdown.
    pub fn summary(&self) -> String {
        let mut line = format!("{}: ", self.role);
        for (i, s) in self.topic_stats().iter().enumerate() {
            if i > 0 {
                line.push_str(", ");
            }
            let _ = write!(line, "{} {} {}", s.direction, s.topic, s.ok.load(Ordering::Relaxed));
            let (bad, stale) = (s.malformed(), s.stale());
            if bad > 0 {
                let _ = write!(line, " (+{bad} malformed dropped)");
            }
            if stale > 0 {
                let _ = write!(line, " (+{stale} stale dropped)");
            }
        }
        line
    }

    /// Logs [`Node::summary`], withdraws the liveliness token and closes the session.
    pub fn close(mut self) {
        tracing::info!("{}", self.summary());
        if let Some(Token::Zenoh(token)) = self.token.take()
            && let Err(e) = token.undeclare().wait()
        {
            tracing::warn!("undeclaring the liveliness token: {e}");
        }
        if let Some(Queryable(QueryableInner::Zenoh(q))) = self.ready.take()
            && let Err(e) = q.undeclare().wait()
        {
            tracing::warn!("undeclaring the readiness queryable: {e}");
        }
        if let Transport::Zenoh(session) = &self.session
            && let Err(e) = session.close().wait()
        {
            tracing::warn!("closing the zenoh session: {e}");
        }
    }
}

/// Which roles are alive (liveliness tokens `{ns}/alive/{role}` up), kept current by a
/// liveliness subscriber with history.
#[derive(Debug)]
pub struct Presence {
    _sub: SubHandle,
    state: Arc<(Mutex<BTreeSet<String>>, Condvar)>,
    namespace: String,
}

impl Presence {
    fn declare(transport: &Transport, namespace: &str) -> Result<Presence, NodeError> {
        let prefix = format!("{namespace}/{ALIVE_SEGMENT}/");
        let key = format!("{prefix}**");
        let state: Arc<(Mutex<BTreeSet<String>>, Condvar)> = Arc::default();
        let cb_state = Arc::clone(&state);
        let on_token = move |token: &str, alive: bool| {
            let Some(role) = token.strip_prefix(&prefix) else { return };
            let (set, cvar) = &*cb_state;
            let mut set = set.lock().unwrap_or_else(PoisonError::into_inner);
            if alive {
                set.insert(role.to_owned());
            } else {
                set.remove(role);
            }
            cvar.notify_all();
        };
        let sub = match transport {
            Transport::Zenoh(session) => SubHandle::Zenoh(
                session
                    .liveliness()
                    .declare_subscriber(key.clone())
                    .history(true)
                    .callback(move |sample: zenoh::sample::Sample| {
                        on_token(sample.key_expr().as_str(), sample.kind() == SampleKind::Put);
                    })
                    .wait()
                    .map_err(|e| NodeError::zenoh(format!("declaring liveliness subscriber `{key}`"), e))?,
            ),
            Transport::Memory(bus) => {
                let on_token: crate::memory::TokenFn = Arc::new(on_token);
                SubHandle::Memory(bus.watch_tokens(&key, &on_token)?)
            }
        };
        Ok(Presence { _sub: sub, state, namespace: namespace.to_owned() })
    }

    /// The roles alive now.
    pub fn alive(&self) -> BTreeSet<String> {
        self.state.0.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }

    /// Whether `role` is alive now.
    pub fn is_alive(&self, role: &str) -> bool {
        self.state.0.lock().unwrap_or_else(PoisonError::into_inner).contains(role)
    }

    /// Waits until every role in `roles` is alive.
    pub fn wait_for(&self, roles: &[String], timeout: Duration, shutdown: &Shutdown) -> Result<(), NodeError> {
        let deadline = Instant::now() + timeout;
        let (set, cvar) = &*self.state;
        let mut guard = set.lock().unwrap_or_else(PoisonError::into_inner);
        loop {
            let missing: Vec<String> = roles.iter().filter(|r| !guard.contains(r.as_str())).cloned().collect();
            if missing.is_empty() {
                return Ok(());
            }
            if shutdown.is_triggered() {
                return Err(NodeError::Shutdown);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(NodeError::NotReady { namespace: self.namespace.clone(), missing, timeout });
            }
            // Wake at least every 100 ms to notice a shutdown request.
            let slice = (deadline - now).min(Duration::from_millis(100));
            guard = cvar.wait_timeout(guard, slice).unwrap_or_else(PoisonError::into_inner).0;
        }
    }
}
