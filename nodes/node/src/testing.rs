//! Helpers for the tests of the node crates.

use std::time::Duration;

/// Runs `f` on a thread and panics if it takes longer than `limit`: a hang guard for
/// tests that talk over zenoh (a lost message would otherwise hang the test run). A
/// panic inside `f` is re-raised as it was.
pub fn with_timeout<F: FnOnce() + Send + 'static>(limit: Duration, f: F) {
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        f();
        let _ = tx.send(());
    });
    match rx.recv_timeout(limit) {
        Ok(()) | Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
            // Finished, or panicked (the sender dropped unsent): re-raise its panic.
            if let Err(p) = handle.join() {
                std::panic::resume_unwind(p);
            }
        }
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => panic!("test exceeded its hard timeout of {limit:?}"),
    }
}
