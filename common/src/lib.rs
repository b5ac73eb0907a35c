//! Small pieces that every SEG-Parking binary shares and that need neither zenoh nor
//! libtorch, so that any crate can use them.
//!
//! - [`logging`]: the one tracing set-up of every binary (filter, stderr, colours only
//!   on a terminal).

pub mod logging;
