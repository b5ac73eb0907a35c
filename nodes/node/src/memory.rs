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

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use zenoh::key_expr::KeyExpr;

/// A subscriber's callback: the sample's key and payload.
pub(crate) type SampleFn = Arc<dyn Fn(&str, &[u8]) + Send + Sync>;
/// A liveliness watcher's callback: the token's key and whether it is now alive.
pub(crate) type TokenFn = Arc<dyn Fn(&str, bool) + Send + Sync>;
/// A queryable's answer: the payload, or an error text.
pub(crate) type QueryFn = Arc<dyn Fn() -> Result<Vec<u8>, String> + Send + Sync>;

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

#[derive(Default)]
struct BusState {
    next_id: u64,
    subs: Vec<(u64, String, SampleFn)>,
    tokens: BTreeMap<String, usize>,
    watchers: Vec<(u64, String, TokenFn)>,
    queryables: Vec<(u64, String, QueryFn)>,
}

impl BusState {
    fn id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }
}

/// Whether two key expressions intersect (zenoh's rules); a malformed one intersects
/// nothing.
fn intersects(a: &str, b: &str) -> bool {
    match (KeyExpr::try_from(a), KeyExpr::try_from(b)) {
        (Ok(a), Ok(b)) => a.intersects(&b),
        _ => false,
    }
}

/// What keeps a declaration on the bus: dropped, the declaration is withdrawn.
pub struct Declaration {
    bus: MemoryBus,
    id: u64,
    /// The token's key, for a liveliness token (withdrawn with a `false` to watchers).
    token: Option<String>,
}

impl std::fmt::Debug for Declaration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Declaration").field("bus", &self.bus).field("id", &self.id).field("token", &self.token).finish()
    }
}

impl Drop for Declaration {
    fn drop(&mut self) {
        let watchers: Vec<TokenFn> = {
            let mut s = self.bus.lock();
            s.subs.retain(|(id, ..)| *id != self.id);
            s.watchers.retain(|(id, ..)| *id != self.id);
            s.queryables.retain(|(id, ..)| *id != self.id);
            let Some(key) = &self.token else { return };
            let gone = match s.tokens.get_mut(key) {
                Some(n) if *n > 1 => {
                    *n -= 1;
                    false
                }
                Some(_) => {
                    s.tokens.remove(key);
                    true
                }
                None => false,
            };
            if !gone {
                return;
            }
            s.watchers.iter().filter(|(_, k, _)| intersects(k, key)).map(|(.., f)| Arc::clone(f)).collect()
        };
        if let Some(key) = &self.token {
            for w in watchers {
                w(key, false);
            }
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

    fn declaration(&self, id: u64, token: Option<String>) -> Declaration {
        Declaration { bus: self.clone(), id, token }
    }

    /// Calls `f` with every sample put on a key intersecting `key_expr`.
    pub(crate) fn subscribe(&self, key_expr: &str, f: SampleFn) -> Declaration {
        let mut s = self.lock();
        let id = s.id();
        s.subs.push((id, key_expr.to_owned(), f));
        drop(s);
        self.declaration(id, None)
    }

    /// Delivers `payload` on `key` to every matching subscriber, in this thread.
    pub(crate) fn put(&self, key: &str, payload: &[u8]) {
        let targets: Vec<SampleFn> = {
            let s = self.lock();
            s.subs.iter().filter(|(_, k, _)| intersects(k, key)).map(|(.., f)| Arc::clone(f)).collect()
        };
        for f in targets {
            f(key, payload);
        }
    }

    /// Whether a subscriber matches `key`.
    pub(crate) fn has_subscribers(&self, key: &str) -> bool {
        self.lock().subs.iter().any(|(_, k, _)| intersects(k, key))
    }

    /// Declares a liveliness token on `key`.
    pub(crate) fn declare_token(&self, key: &str) -> Declaration {
        let (id, watchers) = {
            let mut s = self.lock();
            let id = s.id();
            let n = s.tokens.entry(key.to_owned()).or_insert(0);
            *n += 1;
            let new = *n == 1;
            let watchers: Vec<TokenFn> = if new {
                s.watchers.iter().filter(|(_, k, _)| intersects(k, key)).map(|(.., f)| Arc::clone(f)).collect()
            } else {
                Vec::new()
            };
            (id, watchers)
        };
        for w in watchers {
            w(key, true);
        }
        self.declaration(id, Some(key.to_owned()))
    }

    /// Calls `f` for every token alive on a key intersecting `key_expr` now, then for
    /// every change.
    pub(crate) fn watch_tokens(&self, key_expr: &str, f: &TokenFn) -> Declaration {
        let (id, alive) = {
            let mut s = self.lock();
            let id = s.id();
            s.watchers.push((id, key_expr.to_owned(), Arc::clone(f)));
            let alive: Vec<String> = s.tokens.keys().filter(|k| intersects(key_expr, k)).cloned().collect();
            (id, alive)
        };
        for k in alive {
            f(&k, true);
        }
        self.declaration(id, None)
    }

    /// Answers queries on keys intersecting `key_expr` with `f`.
    pub(crate) fn declare_queryable(&self, key_expr: &str, f: QueryFn) -> Declaration {
        let mut s = self.lock();
        let id = s.id();
        s.queryables.push((id, key_expr.to_owned(), f));
        drop(s);
        self.declaration(id, None)
    }

    /// The answers of every queryable matching `key`.
    pub(crate) fn query(&self, key: &str) -> Vec<Result<Vec<u8>, String>> {
        let targets: Vec<QueryFn> = {
            let s = self.lock();
            s.queryables.iter().filter(|(_, k, _)| intersects(k, key)).map(|(.., f)| Arc::clone(f)).collect()
        };
        targets.into_iter().map(|f| f()).collect()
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
        let all =
            bus.subscribe("seg/w0/**", Arc::new(move |k: &str, p: &[u8]| tx.send((k.to_owned(), p.to_vec())).unwrap()));
        let one = bus.subscribe(
            "seg/w0/ego/cmd",
            Arc::new(move |k: &str, _: &[u8]| t2.send((format!("one {k}"), vec![])).unwrap()),
        );
        assert!(bus.has_subscribers("seg/w0/ego/scan") && !bus.has_subscribers("seg/w1/ego/scan"));
        bus.put("seg/w0/ego/scan", b"a");
        bus.put("seg/w0/ego/cmd", b"b");
        bus.put("seg/w1/ego/cmd", b"c");
        let got: Vec<_> = rx.try_iter().collect();
        assert_eq!(got.len(), 3, "{got:?}");
        assert_eq!(got[0], ("seg/w0/ego/scan".to_owned(), b"a".to_vec()));
        assert!(got[1..].contains(&("seg/w0/ego/cmd".to_owned(), b"b".to_vec())));
        assert!(got[1..].iter().any(|(k, _)| k == "one seg/w0/ego/cmd"));
        drop(all);
        drop(one);
        assert!(!bus.has_subscribers("seg/w0/ego/scan"));
    }

    #[test]
    fn tokens_are_seen_before_and_after_a_watcher_comes_and_counted() {
        let bus = MemoryBus::new();
        let early = bus.declare_token("seg/w0/alive/sim");
        let (tx, rx) = mpsc::channel();
        let _w = bus.watch_tokens(
            "seg/w0/alive/**",
            &(Arc::new(move |k: &str, up| tx.send((k.to_owned(), up)).unwrap()) as TokenFn),
        );
        let lidar = bus.declare_token("seg/w0/alive/lidar");
        let twice = bus.declare_token("seg/w0/alive/lidar");
        let _other = bus.declare_token("seg/w1/alive/lidar");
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
        let _a = bus.declare_queryable("seg/w0/recorder/ack", Arc::new(|| Ok(b"{\"episode\":3}".to_vec())));
        let _b = bus.declare_queryable("seg/w0/world/map", Arc::new(|| Err("no episode running".to_owned())));
        assert_eq!(bus.query("seg/w0/recorder/ack"), vec![Ok(b"{\"episode\":3}".to_vec())]);
        assert_eq!(bus.query("seg/w0/world/map"), vec![Err("no episode running".to_owned())]);
        assert!(bus.query("seg/w0/nothing").is_empty());
    }
}
