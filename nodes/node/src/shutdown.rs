//! Clean shutdown: a cloneable [`Shutdown`] token that SIGINT/SIGTERM (or code) triggers,
//! which long waits block on, or receive as an event in their own queue
//! ([`Shutdown::on_trigger`]: every subscriber's queue gets one, so no wait polls).

use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

type Waker = Box<dyn Fn() + Send + Sync>;

#[derive(Default)]
struct Inner {
    flag: Mutex<bool>,
    cvar: Condvar,
    /// Called once at the trigger (a subscriber queue's shutdown event).
    wakers: Mutex<Vec<Waker>>,
}

/// A shutdown token. Clones share one flag. [`Shutdown::on_signals`] makes SIGINT and
/// SIGTERM trigger it (once per process); [`Shutdown::trigger`] does it from code.
#[derive(Clone, Default)]
pub struct Shutdown {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Shutdown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shutdown").field("triggered", &self.is_triggered()).finish_non_exhaustive()
    }
}

impl Shutdown {
    /// A token that only code triggers (tests, in-process nodes).
    pub fn new() -> Self {
        Self::default()
    }

    /// A token that SIGINT and SIGTERM trigger. The handler is process-wide: a second
    /// call returns a token that only code triggers, with a warning.
    pub fn on_signals() -> Self {
        let token = Self::new();
        let handler = token.clone();
        if let Err(e) = ctrlc::set_handler(move || {
            tracing::info!("signal received: shutting down");
            handler.trigger();
        }) {
            tracing::warn!("could not install the SIGINT/SIGTERM handler: {e}");
        }
        token
    }

    /// Requests shutdown, wakes every waiter and calls every [`Shutdown::on_trigger`]
    /// callback (once: a second trigger calls none).
    pub fn trigger(&self) {
        *self.inner.flag.lock().unwrap_or_else(PoisonError::into_inner) = true;
        self.inner.cvar.notify_all();
        // The flag is set before the callbacks are taken: a callback registered after
        // this point sees it and runs at once (`on_trigger`).
        let wakers = std::mem::take(&mut *self.inner.wakers.lock().unwrap_or_else(PoisonError::into_inner));
        for w in wakers {
            w();
        }
    }

    /// Whether shutdown was requested.
    pub fn is_triggered(&self) -> bool {
        *self.inner.flag.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Calls `f` once when shutdown is requested (at once if it already was): how a queue
    /// gets its shutdown event (a subscriber's wait ends at it, with no polling).
    pub fn on_trigger(&self, f: impl Fn() + Send + Sync + 'static) {
        let mut wakers = self.inner.wakers.lock().unwrap_or_else(PoisonError::into_inner);
        if self.is_triggered() {
            drop(wakers);
            f();
        } else {
            wakers.push(Box::new(f));
        }
    }

    /// Blocks until shutdown is requested or `timeout` passes; true when requested.
    pub fn wait_timeout(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let (flag, cvar) = (&self.inner.flag, &self.inner.cvar);
        let mut triggered = flag.lock().unwrap_or_else(PoisonError::into_inner);
        while !*triggered {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            triggered = cvar.wait_timeout(triggered, deadline - now).unwrap_or_else(PoisonError::into_inner).0;
        }
        true
    }

    /// Blocks until shutdown is requested.
    pub fn wait(&self) {
        let (flag, cvar) = (&self.inner.flag, &self.inner.cvar);
        let mut triggered = flag.lock().unwrap_or_else(PoisonError::into_inner);
        while !*triggered {
            triggered = cvar.wait(triggered).unwrap_or_else(PoisonError::into_inner);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trigger_wakes_a_waiter() {
        let s = Shutdown::new();
        assert!(!s.wait_timeout(Duration::from_millis(10)));
        let s2 = s.clone();
        let t = std::thread::spawn(move || s2.wait_timeout(Duration::from_secs(10)));
        std::thread::sleep(Duration::from_millis(20));
        s.trigger();
        assert!(t.join().unwrap());
        assert!(s.is_triggered());
    }

    #[test]
    fn callbacks_run_once_at_the_trigger_or_at_once_after_it() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let s = Shutdown::new();
        let n = Arc::new(AtomicUsize::new(0));
        let c = Arc::clone(&n);
        s.on_trigger(move || {
            c.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(n.load(Ordering::SeqCst), 0);
        s.trigger();
        s.trigger();
        assert_eq!(n.load(Ordering::SeqCst), 1, "a callback ran twice or never");
        let c = Arc::clone(&n);
        s.on_trigger(move || {
            c.fetch_add(10, Ordering::SeqCst);
        });
        assert_eq!(n.load(Ordering::SeqCst), 11, "a callback registered after the trigger did not run");
    }
}
