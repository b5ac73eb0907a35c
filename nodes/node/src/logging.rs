//! Tracing set-up for node binaries.

use tracing_subscriber::EnvFilter;

/// Installs a stderr tracing subscriber: `filter` (the `--log-level` value) if given,
/// else `RUST_LOG`, else `info`. Idempotent: a second call does nothing. zenoh's own
/// logs are kept at `warn` unless the filter names them.
pub fn init_tracing(filter: Option<&str>) {
    let spec = match filter {
        Some(f) => f.to_owned(),
        None => std::env::var("RUST_LOG").unwrap_or_else(|_| "info".to_owned()),
    };
    let spec = if spec.contains("zenoh") { spec } else { format!("{spec},zenoh=warn,zenoh_transport=warn") };
    let filter = EnvFilter::try_new(&spec).unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn"));
    // Colours only on a terminal (log files and the launcher's prefixed output stay plain).
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr()) && std::env::var_os("NO_COLOR").is_none();
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr).try_init();
}
