//! A counting global allocator: the allocation check of the fuzz runs.
//!
//! Install it in a binary with `#[global_allocator] static A: CountingAlloc =
//! CountingAlloc;` (the `seg-fuzz` binary and this crate's tests do). It counts the
//! bytes live in the whole process; while an input runs ([`arm`]), it also tracks the
//! peak of the bytes allocated since the input started, and a request that would take
//! that above the limit is **refused before the system allocator sees it**: the runner
//! saves the input, names it and exits (see [`crate::runner`]). Nothing above the limit
//! is ever allocated, so a target that asks for 2 GiB costs nothing but the report.
//!
//! Only Rust allocations are seen: libtorch (C++) and zstd (C) allocate with their own
//! `malloc` calls.

// `GlobalAlloc` is an unsafe trait: implementing it is the only way to see every
// allocation of a stable-Rust process (no malloc hooks, no `-Z` flags). The unsafe code
// is limited to forwarding each call to `System` with the caller's own arguments.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Bytes live (process-wide, every thread).
static LIVE: AtomicUsize = AtomicUsize::new(0);
/// [`LIVE`] when the current input started.
static BASE: AtomicUsize = AtomicUsize::new(0);
/// Highest `LIVE - BASE` seen since the input started.
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// Most bytes an input may have live beyond [`BASE`].
static LIMIT: AtomicUsize = AtomicUsize::new(usize::MAX);
/// Whether an input is running (the limit applies).
static ARMED: AtomicBool = AtomicBool::new(false);
/// Whether the allocator is installed (it sets this on its first call).
static INSTALLED: AtomicBool = AtomicBool::new(false);
/// Called (once) with `(requested bytes, bytes the input already had live)` when a
/// request is refused; it is expected not to return (the runner saves the input and
/// exits). Locking a `Mutex` does not allocate.
static ON_LIMIT: Mutex<Option<OnLimit>> = Mutex::new(None);

/// The report of a refused request: `(requested bytes, bytes the input already had live)`.
pub type OnLimit = fn(usize, usize);

/// The counting allocator (forwards to [`System`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

/// Whether [`CountingAlloc`] is this process's global allocator.
pub fn is_installed() -> bool {
    // Make sure at least one allocation went through whatever allocator is installed.
    drop(std::hint::black_box(Box::new(0u8)));
    INSTALLED.load(Ordering::Relaxed)
}

/// Sets the per-input limit (bytes) and the function called when a request exceeds it.
pub fn configure(limit: usize, on_limit: OnLimit) {
    LIMIT.store(limit, Ordering::SeqCst);
    *ON_LIMIT.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(on_limit);
}

/// Starts measuring one input: the peak is reset and the limit applies.
pub fn arm() {
    BASE.store(LIVE.load(Ordering::SeqCst), Ordering::SeqCst);
    PEAK.store(0, Ordering::SeqCst);
    ARMED.store(true, Ordering::SeqCst);
}

/// Stops measuring; returns the input's peak (bytes live beyond what was live when it
/// started).
pub fn disarm() -> usize {
    ARMED.store(false, Ordering::SeqCst);
    PEAK.load(Ordering::SeqCst)
}

/// Bytes live now (process-wide).
pub fn live() -> usize {
    LIVE.load(Ordering::Relaxed)
}

/// Accounts for `size` more bytes; `false` when the request is refused.
fn admit(size: usize) -> bool {
    INSTALLED.store(true, Ordering::Relaxed);
    let live = LIVE.fetch_add(size, Ordering::Relaxed).saturating_add(size);
    if !ARMED.load(Ordering::Relaxed) {
        return true;
    }
    let used = live.saturating_sub(BASE.load(Ordering::Relaxed));
    if used <= LIMIT.load(Ordering::Relaxed) {
        PEAK.fetch_max(used, Ordering::Relaxed);
        return true;
    }
    LIVE.fetch_sub(size, Ordering::Relaxed);
    // Only the first refusal reports (the report itself allocates, unarmed).
    if ARMED.swap(false, Ordering::SeqCst) {
        let f = *ON_LIMIT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(f) = f {
            f(size, used - size);
        }
    }
    false
}

fn release(size: usize) {
    LIVE.fetch_sub(size, Ordering::Relaxed);
}

// SAFETY: every method forwards to `System` with the caller's arguments, unchanged; a
// refused request returns null, which `GlobalAlloc` allows.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !admit(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded as is.
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            release(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !admit(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded as is.
        let p = unsafe { System.alloc_zeroed(layout) };
        if p.is_null() {
            release(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as is.
        unsafe { System.dealloc(ptr, layout) };
        release(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let old = layout.size();
        if new_size > old && !admit(new_size - old) {
            return std::ptr::null_mut();
        }
        // SAFETY: forwarded as is.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            if new_size > old {
                release(new_size - old);
            }
        } else if new_size < old {
            release(old - new_size);
        }
        p
    }
}
