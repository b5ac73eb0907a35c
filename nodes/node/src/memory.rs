//! The in-memory transport: a [`MemoryBus`] that several [`crate::Node`]s of one process
//! share instead of zenoh sessions (`Node::in_memory`), so that the nodes' own loops
//! (`run` of the sim, the lidar, the experts, the recorder) can run and be tested
//! together without a network stack. Zenoh stays the only transport of the shipped
//! binaries; this one is for tests and benchmarks.
//!
//! What it does as zenoh does, for what the nodes use:
//! - **publish / subscribe**: a `put` on key `k` calls, in the publisher's thread and in
//!   the order of the puts, the callback of every subscriber whose key expression
//!   intersects `k` (wildcards as zenoh's: `seg/w0/**`). The callbacks are the same as
//!   on zenoh (decode, count, queue), so a subscriber sees what it would see there: one
//!   publisher's samples in order, malformed payloads counted and dropped.
//! - **liveliness**: tokens by key, counted (two declarations of one key stay alive
//!   until both are dropped); a watcher sees the tokens alive when it is declared
//!   (zenoh's `history(true)`) and every change after.
//! - **queries**: a query calls every queryable whose key intersects the query's and
//!   collects their answers synchronously.
//!
//! Delivery is synchronous and unbounded: a put returns once every callback has queued
//! the sample. Nothing is lost and nothing reorders, which is what zenoh's reliable,
//! blocking delivery on one link gives the lock-step graph.

use crate::NodeError;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use zenoh::key_expr::KeyExpr;

/// A subscriber's callback: the sample's key and payload.
pub(crate) type SampleFn = Arc<dyn Fn(&str, &[u8]) + Send + Sync>;
/// A liveliness watcher's callback: the token's key and whether it is now alive.
pub(crate) type TokenFn = Arc<dyn Fn(&str, bool) + Send + Sync>;
/// A queryable's answer: the payload, or an error text.
pub(crate) type QueryFn = Arc<dyn Fn() -> Result<Vec<u8>, String> + Send + Sync>;

/// A key expression, checked once (as zenoh checks it at a declaration or a put).
pub(crate) type Key = KeyExpr<'static>;

/// Parses `key` as zenoh does, naming it in the error.
pub(crate) fn key(key: &str) -> Result<Key, NodeError> {
    KeyExpr::try_from(key.to_owned()).map_err(|e| NodeError::zenoh(format!("key expression `{key}`"), e))
}

/// The in-memory transport shared by the nodes of one process (cheap to clone: one
/// shared state).
#[derive(Clone, Default)]
pub struct MemoryBus {
    state: Arc<Mutex<BusState>>,
}

impl std::fmt::Debug for MemoryBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self.lock();
        f.debug_struct("MemoryBus")
            .field("subscribers", &s.subs.len())
            .field("tokens", &s.tokens.len())
            .field("queryables", &s.queryables.len())
            .finish()
    }
}

/// One declaration's id, key expression and callback.
type Entry<F> = (u64, Key, F);

#[derive(Default)]
struct BusState {
    next_id: u64,
    subs: Vec<Entry<SampleFn>>,
    /// Alive tokens by key, with how many declarations hold each.
    tokens: BTreeMap<String, (Key, usize)>,
    watchers: Vec<Entry<TokenFn>>,
    queryables: Vec<Entry<QueryFn>>,
}

impl BusState {
    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }
}

/// The callbacks of `entries` whose key expression intersects `key`.
fn matching<F: Clone>(entries: &[Entry<F>], key: &Key) -> Vec<F> {
    entries.iter().filter(|(_, k, _)| k.intersects(key)).map(|(.., f)| f.clone()).collect()
}

/// What keeps a declaration on the bus: dropped, the declaration is withdrawn.
pub struct Declaration {
    bus: MemoryBus,
    id: u64,
    /// The token's key, for a liveliness token (withdrawn with a `false` to watchers).
    token: Option<Key>,
}

impl std::fmt::Debug for Declaration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Declaration").field("bus", &self.bus).field("id", &self.id).field("token", &self.token).finish()
    }
}

impl Drop for Declaration {
    fn drop(&mut self) {
        let mut s = self.bus.lock();
        s.subs.retain(|(id, ..)| *id != self.id);
        s.watchers.retain(|(id, ..)| *id != self.id);
        s.queryables.retain(|(id, ..)| *id != self.id);
        let Some(key) = &self.token else { return };
        let Some((_, n)) = s.tokens.get_mut(key.as_str()) else { return };
        *n -= 1;
        if *n > 0 {
            return;
        }
        s.tokens.remove(key.as_str());
        let watchers = matching(&s.watchers, key);
        drop(s);
        for w in watchers {
            w(key.as_str(), false);
        }
    }
}

impl MemoryBus {
    /// An empty bus.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, BusState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Adds an entry to one of the lists of `state` (chosen by `list`).
    fn declare<F>(
        &self,
        key_expr: &str,
        f: F,
        list: impl FnOnce(&mut BusState) -> &mut Vec<Entry<F>>,
    ) -> Result<Declaration, NodeError> {
        let k = key(key_expr)?;
        let mut s = self.lock();
        let id = s.id();
        list(&mut s).push((id, k, f));
        Ok(Declaration { bus: self.clone(), id, token: None })
    }

    /// Calls `f` with every sample put on a key intersecting `key_expr`.
    pub(crate) fn subscribe(&self, key_expr: &str, f: SampleFn) -> Result<Declaration, NodeError> {
        self.declare(key_expr, f, |s| &mut s.subs)
    }

    /// Delivers `payload` on `key` to every matching subscriber, in this thread.
    pub(crate) fn put(&self, key: &Key, payload: &[u8]) {
        let targets = matching(&self.lock().subs, key);
        for f in targets {
            f(key.as_str(), payload);
        }
    }

    /// Whether a subscriber matches `key`.
    pub(crate) fn has_subscribers(&self, key: &Key) -> bool {
        self.lock().subs.iter().any(|(_, k, _)| k.intersects(key))
    }

    /// Declares a liveliness token on `key`.
    pub(crate) fn declare_token(&self, token: &str) -> Result<Declaration, NodeError> {
        let k = key(token)?;
        let mut s = self.lock();
        let id = s.id();
        let n = &mut s.tokens.entry(token.to_owned()).or_insert_with(|| (k.clone(), 0)).1;
        *n += 1;
        // Watchers hear of a key only when it comes alive.
        let watchers = if *n == 1 { matching(&s.watchers, &k) } else { Vec::new() };
        drop(s);
        for w in watchers {
            w(token, true);
        }
        Ok(Declaration { bus: self.clone(), id, token: Some(k) })
    }

    /// Calls `f` for every token alive on a key intersecting `key_expr` now, then for
    /// every change.
    pub(crate) fn watch_tokens(&self, key_expr: &str, f: &TokenFn) -> Result<Declaration, NodeError> {
        let k = key(key_expr)?;
        // One lock for the declaration and the history: no token comes or goes between.
        let mut s = self.lock();
        let alive: Vec<String> =
            s.tokens.iter().filter(|(_, (t, _))| t.intersects(&k)).map(|(name, _)| name.clone()).collect();
        let id = s.id();
        s.watchers.push((id, k, Arc::clone(f)));
        drop(s);
        for name in alive {
            f(&name, true);
        }
        Ok(Declaration { bus: self.clone(), id, token: None })
    }

    /// Answers queries on keys intersecting `key_expr` with `f`.
    pub(crate) fn declare_queryable(&self, key_expr: &str, f: QueryFn) -> Result<Declaration, NodeError> {
        self.declare(key_expr, f, |s| &mut s.queryables)
    }

    /// The answers of every queryable matching `key`.
    pub(crate) fn query(&self, key_expr: &str) -> Result<Vec<Result<Vec<u8>, String>>, NodeError> {
        let k = key(key_expr)?;
        let targets = matching(&self.lock().queryables, &k);
        Ok(targets.into_iter().map(|f| f()).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    #[test]
    fn samples_reach_the_matching_subscribers_in_order_until_dropped() {
        let bus = MemoryBus::new();
        let (tx, rx) = mpsc::channel();
        let t2 = tx.clone();
        let all = bus
            .subscribe("seg/w0/**", Arc::new(move |k: &str, p: &[u8]| tx.send((k.to_owned(), p.to_vec())).unwrap()))
            .unwrap();
        let one = bus
            .subscribe(
                "seg/w0/ego/cmd",
                Arc::new(move |k: &str, _: &[u8]| t2.send((format!("one {k}"), vec![])).unwrap()),
            )
            .unwrap();
        let [scan, cmd, other] = ["seg/w0/ego/scan", "seg/w0/ego/cmd", "seg/w1/ego/cmd"].map(|k| key(k).unwrap());
        assert!(bus.has_subscribers(&scan) && !bus.has_subscribers(&other));
        bus.put(&scan, b"a");
        bus.put(&cmd, b"b");
        bus.put(&other, b"c");
        let got: Vec<_> = rx.try_iter().collect();
        assert_eq!(got.len(), 3, "{got:?}");
        assert_eq!(got[0], ("seg/w0/ego/scan".to_owned(), b"a".to_vec()));
        assert!(got[1..].contains(&("seg/w0/ego/cmd".to_owned(), b"b".to_vec())));
        assert!(got[1..].iter().any(|(k, _)| k == "one seg/w0/ego/cmd"));
        drop(all);
        drop(one);
        assert!(!bus.has_subscribers(&scan));
        // A key expression zenoh would refuse is refused here too, named.
        let e = bus.subscribe("seg//w0", Arc::new(|_: &str, _: &[u8]| {})).unwrap_err().to_string();
        assert!(e.contains("`seg//w0`"), "{e}");
        assert!(bus.query("seg//x").is_err() && bus.declare_token("seg//x").is_err());
    }

    #[test]
    fn tokens_are_seen_before_and_after_a_watcher_comes_and_counted() {
        let bus = MemoryBus::new();
        let early = bus.declare_token("seg/w0/alive/sim").unwrap();
        let (tx, rx) = mpsc::channel();
        let _w = bus
            .watch_tokens(
                "seg/w0/alive/**",
                &(Arc::new(move |k: &str, up| tx.send((k.to_owned(), up)).unwrap()) as TokenFn),
            )
            .unwrap();
        let lidar = bus.declare_token("seg/w0/alive/lidar").unwrap();
        let twice = bus.declare_token("seg/w0/alive/lidar").unwrap();
        let _other = bus.declare_token("seg/w1/alive/lidar").unwrap();
        drop(lidar);
        drop(early);
        drop(twice);
        let got: Vec<_> = rx.try_iter().collect();
        let want = [("sim", true), ("lidar", true), ("sim", false), ("lidar", false)]
            .map(|(r, up)| (format!("seg/w0/alive/{r}"), up));
        assert_eq!(got, want, "history, then changes; a key alive until its last token goes");
    }

    #[test]
    fn queries_collect_every_matching_answer() {
        let bus = MemoryBus::new();
        let _a = bus.declare_queryable("seg/w0/recorder/ack", Arc::new(|| Ok(b"{\"episode\":3}".to_vec()))).unwrap();
        let _b = bus.declare_queryable("seg/w0/world/map", Arc::new(|| Err("no episode running".to_owned()))).unwrap();
        assert_eq!(bus.query("seg/w0/recorder/ack").unwrap(), vec![Ok(b"{\"episode\":3}".to_vec())]);
        assert_eq!(bus.query("seg/w0/world/map").unwrap(), vec![Err("no episode running".to_owned())]);
        assert!(bus.query("seg/w0/nothing").unwrap().is_empty());
    }
}
