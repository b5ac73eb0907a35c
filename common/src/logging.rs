//! The tracing set-up of every SEG-Parking binary: one subscriber on stderr, with an
//! env filter, and ANSI colours only when stderr is a terminal and `NO_COLOR` is unset,
//! so that log files and pipes (`seg-train dataset x.mcap 2>log`, the launcher's node
//! logs) get plain text.

use std::io::IsTerminal;
use tracing_subscriber::EnvFilter;

/// How a binary logs. [`Logging::default`]: filter `info`, overridden by `RUST_LOG`,
/// with times and targets.
#[derive(Clone, Debug)]
pub struct Logging<'a> {
    /// The filter when neither [`Logging::filter`] nor the environment variable gives
    /// one (tracing's `EnvFilter` syntax).
    pub default_filter: &'a str,
    /// The environment variable that overrides the default (default `RUST_LOG`).
    pub env_var: &'a str,
    /// A filter that wins over both (e.g. a `--log-level` flag).
    pub filter: Option<&'a str>,
    /// Directives appended unless the filter names their targets itself (e.g. keep
    /// zenoh's own logs at `warn`): `(target, directive)`.
    pub quiet: &'a [(&'a str, &'a str)],
    /// Lines without the time and the target (the launcher's own short lines).
    pub compact: bool,
}

impl Default for Logging<'_> {
    fn default() -> Self {
        Self { default_filter: "info", env_var: "RUST_LOG", filter: None, quiet: &[], compact: false }
    }
}

impl Logging<'_> {
    /// The filter text this set-up resolves to, with the environment's value `env`.
    pub fn spec(&self, env: Option<&str>) -> String {
        let mut spec = match (self.filter, env) {
            (Some(f), _) => f.to_owned(),
            (None, Some(e)) if !e.trim().is_empty() => e.to_owned(),
            _ => self.default_filter.to_owned(),
        };
        for (target, directive) in self.quiet {
            if !spec.contains(target) {
                spec.push(',');
                spec.push_str(directive);
            }
        }
        spec
    }

    /// Installs the subscriber (a second call in one process does nothing). A filter
    /// that does not parse falls back to the default, with a warning naming it.
    pub fn init(&self) {
        let env = std::env::var(self.env_var).ok();
        let spec = self.spec(env.as_deref());
        let (filter, bad) = match EnvFilter::try_new(&spec) {
            Ok(f) => (f, None),
            Err(e) => (
                EnvFilter::new(self.spec(None)),
                Some(format!("bad log filter {spec:?} ({e}); using {:?}", self.spec(None))),
            ),
        };
        let ansi = ansi_for(&std::io::stderr());
        let builder = tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr);
        let installed =
            if self.compact { builder.with_target(false).without_time().try_init() } else { builder.try_init() };
        if installed.is_ok()
            && let Some(msg) = bad
        {
            tracing::warn!("{msg}");
        }
    }
}

/// Whether output on `stream` may carry ANSI colours: it is a terminal and `NO_COLOR`
/// is unset (<https://no-color.org>).
pub fn ansi_for(stream: &impl IsTerminal) -> bool {
    ansi_allowed(stream.is_terminal(), std::env::var_os("NO_COLOR").is_some())
}

/// The rule of [`ansi_for`]: colours only on a terminal without `NO_COLOR`.
pub fn ansi_allowed(is_terminal: bool, no_color: bool) -> bool {
    is_terminal && !no_color
}

/// [`Logging::default`] with `filter` (a `--log-level` value, or `None`) installed:
/// what most binaries call first.
pub fn init(filter: Option<&str>) {
    Logging { filter, ..Logging::default() }.init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_only_on_a_terminal_without_no_color() {
        assert!(ansi_allowed(true, false));
        assert!(!ansi_allowed(false, false));
        assert!(!ansi_allowed(true, true));
        assert!(!ansi_allowed(false, true));
    }

    #[test]
    fn the_flag_wins_over_the_environment_which_wins_over_the_default() {
        let l = Logging { default_filter: "info", ..Logging::default() };
        assert_eq!(l.spec(None), "info");
        assert_eq!(l.spec(Some("debug")), "debug");
        assert_eq!(l.spec(Some("  ")), "info");
        let l = Logging { filter: Some("warn"), ..l };
        assert_eq!(l.spec(Some("debug")), "warn");
    }

    #[test]
    fn quiet_targets_are_added_unless_the_filter_names_them() {
        let l = Logging { quiet: &[("zenoh", "zenoh=warn")], ..Logging::default() };
        assert_eq!(l.spec(None), "info,zenoh=warn");
        assert_eq!(l.spec(Some("debug,zenoh=trace")), "debug,zenoh=trace");
    }
}
