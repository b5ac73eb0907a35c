//! Clean shutdown: a cloneable [`Shutdown`] token that SIGINT/SIGTERM (or code) triggers,
//! which long waits poll or block on.

use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// A shutdown token. Clones share one flag. [`Shutdown::on_signals`] makes SIGINT and
/// SIGTERM trigger it (once per process); [`Shutdown::trigger`] does it from code.
#[derive(Clone, Debug, Default)]
pub struct Shutdown {
    inner: Arc<(Mutex<bool>, Condvar)>,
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

    /// Requests shutdown and wakes every waiter.
    pub fn trigger(&self) {
        let (flag, cvar) = &*self.inner;
        *flag.lock().unwrap_or_else(PoisonError::into_inner) = true;
        cvar.notify_all();
    }

    /// Whether shutdown was requested.
    pub fn is_triggered(&self) -> bool {
        *self.inner.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Blocks until shutdown is requested or `timeout` passes; true when requested.
    pub fn wait_timeout(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let (flag, cvar) = &*self.inner;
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
        let (flag, cvar) = &*self.inner;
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
}
