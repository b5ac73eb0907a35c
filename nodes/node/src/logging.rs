//! Tracing set-up for node binaries: [`seg_common::logging`] with zenoh's own logs kept
//! at `warn`.

/// Installs the stderr tracing subscriber of a node: `filter` (the `--log-level` value)
/// if given, else `RUST_LOG`, else `info`; zenoh's own logs at `warn` unless the filter
/// names them; colours only when stderr is a terminal. Idempotent.
pub fn init_tracing(filter: Option<&str>) {
    seg_common::logging::Logging {
        filter,
        quiet: &[("zenoh", "zenoh=warn,zenoh_transport=warn")],
        ..seg_common::logging::Logging::default()
    }
    .init();
}
