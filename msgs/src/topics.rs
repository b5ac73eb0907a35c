//! Key expressions (DESIGN.md §5): every topic lives under a namespace, *default*
//! `seg/w0`, so that several worlds run side by side: `{ns}/ego/state`,
//! `{ns}/ego/scan`, `{ns}/ego/cmd`, `{ns}/ego/expert`, `{ns}/ov/state`,
//! `{ns}/ov/cmd`, `{ns}/ov/expert`, `{ns}/world/map` (queryable), `{ns}/clock`,
//! `{ns}/episode`, `{ns}/status`. [`TOPICS`] says which message type each carries.

use crate::vehicle::Agent;
use crate::{
    Clock, ControlCommand, EpisodeEvent, ExpertAction, LaserScan, Message, Scenario, StepStatus, VehicleState,
};
use thiserror::Error;

/// The default namespace.
pub const DEFAULT_NAMESPACE: &str = "seg/w0";

/// Topic suffixes (the part after `{ns}/`).
pub mod suffix {
    /// EV state ([`VehicleState`](crate::VehicleState)).
    pub const EGO_STATE: &str = "ego/state";
    /// EV lidar scan ([`LaserScan`](crate::LaserScan)).
    pub const EGO_SCAN: &str = "ego/scan";
    /// EV command ([`ControlCommand`](crate::ControlCommand)).
    pub const EGO_CMD: &str = "ego/cmd";
    /// EV expert decision ([`ExpertAction`](crate::ExpertAction)).
    pub const EGO_EXPERT: &str = "ego/expert";
    /// OV state.
    pub const OV_STATE: &str = "ov/state";
    /// OV command.
    pub const OV_CMD: &str = "ov/cmd";
    /// OV expert decision.
    pub const OV_EXPERT: &str = "ov/expert";
    /// The world of the current episode (queryable).
    pub const WORLD_MAP: &str = "world/map";
    /// Sim clock ([`Clock`](crate::Clock)).
    pub const CLOCK: &str = "clock";
    /// Episode start/end ([`EpisodeEvent`](crate::EpisodeEvent)).
    pub const EPISODE: &str = "episode";
    /// Step status ([`StepStatus`](crate::StepStatus)).
    pub const STATUS: &str = "status";
}

/// How a key expression is served.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TopicKind {
    /// Published samples (put).
    Publication,
    /// Answered on query (get).
    Queryable,
}

/// One topic: suffix, message type, kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TopicSpec {
    /// The part after `{ns}/`.
    pub suffix: &'static str,
    /// The ROS 2 type name of its payloads (`pkg/msg/Name`).
    pub type_name: &'static str,
    /// Published or queryable.
    pub kind: TopicKind,
    /// What it carries, in a few words.
    pub description: &'static str,
}

const fn publication(suffix: &'static str, type_name: &'static str, description: &'static str) -> TopicSpec {
    TopicSpec { suffix, type_name, kind: TopicKind::Publication, description }
}

/// Every topic of a world, with its message type.
pub const TOPICS: &[TopicSpec] = &[
    publication(suffix::EGO_STATE, VehicleState::TYPE_NAME, "EV state per tick"),
    publication(suffix::EGO_SCAN, LaserScan::TYPE_NAME, "EV lidar scan per tick"),
    publication(suffix::EGO_CMD, ControlCommand::TYPE_NAME, "EV command per tick"),
    publication(suffix::EGO_EXPERT, ExpertAction::TYPE_NAME, "EV expert decision per tick"),
    publication(suffix::OV_STATE, VehicleState::TYPE_NAME, "OV state per tick"),
    publication(suffix::OV_CMD, ControlCommand::TYPE_NAME, "OV command per tick"),
    publication(suffix::OV_EXPERT, ExpertAction::TYPE_NAME, "OV expert decision per tick"),
    TopicSpec {
        suffix: suffix::WORLD_MAP,
        type_name: Scenario::TYPE_NAME,
        kind: TopicKind::Queryable,
        description: "scenario of the current episode (parked cars, starts, targets)",
    },
    publication(suffix::CLOCK, Clock::TYPE_NAME, "sim clock per tick"),
    publication(suffix::EPISODE, EpisodeEvent::TYPE_NAME, "episode start and end"),
    publication(suffix::STATUS, StepStatus::TYPE_NAME, "step status and reward terms per tick"),
];

/// The spec of the topic with suffix `suffix`.
pub fn spec_for_suffix(suffix: &str) -> Option<&'static TopicSpec> {
    TOPICS.iter().find(|t| t.suffix == suffix)
}

/// An invalid namespace.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TopicError {
    /// The namespace is empty.
    #[error("namespace is empty")]
    Empty,
    /// It contains a zenoh wildcard or reserved character.
    #[error("namespace {namespace:?} contains {found:?} (wildcards and '$', '?', '#' are not allowed)")]
    ReservedChar {
        /// The namespace.
        namespace: String,
        /// The offending character.
        found: char,
    },
    /// It starts or ends with `/`, or has an empty chunk (`a//b`).
    #[error("namespace {namespace:?} has a leading, trailing or doubled '/'")]
    EmptyChunk {
        /// The namespace.
        namespace: String,
    },
    /// It contains whitespace or a control character.
    #[error("namespace {namespace:?} contains whitespace or a control character")]
    Whitespace {
        /// The namespace.
        namespace: String,
    },
}

/// Checks a namespace: non-empty, no `*`, `$`, `?`, `#`, no leading, trailing or
/// doubled `/`, no whitespace.
pub fn validate_namespace(namespace: &str) -> Result<(), TopicError> {
    if namespace.is_empty() {
        return Err(TopicError::Empty);
    }
    if let Some(found) = namespace.chars().find(|c| matches!(c, '*' | '$' | '?' | '#')) {
        return Err(TopicError::ReservedChar { namespace: namespace.to_owned(), found });
    }
    if namespace.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(TopicError::Whitespace { namespace: namespace.to_owned() });
    }
    if namespace.split('/').any(str::is_empty) {
        return Err(TopicError::EmptyChunk { namespace: namespace.to_owned() });
    }
    Ok(())
}

/// The key expressions of one world.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Topics {
    namespace: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self { namespace: DEFAULT_NAMESPACE.to_owned() }
    }
}

impl Topics {
    /// The topics under `namespace` (validated, see [`validate_namespace`]).
    pub fn new(namespace: impl Into<String>) -> Result<Self, TopicError> {
        let namespace = namespace.into();
        validate_namespace(&namespace)?;
        Ok(Self { namespace })
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// `{ns}/{suffix}`.
    pub fn key(&self, suffix: &str) -> String {
        format!("{}/{suffix}", self.namespace)
    }

    /// `{ns}/**`: everything of this world (what the recorder subscribes to).
    pub fn all_keys(&self) -> String {
        self.key("**")
    }

    /// `{ns}/ego/state`.
    pub fn ego_state(&self) -> String {
        self.key(suffix::EGO_STATE)
    }
    /// `{ns}/ego/scan`.
    pub fn ego_scan(&self) -> String {
        self.key(suffix::EGO_SCAN)
    }
    /// `{ns}/ego/cmd`.
    pub fn ego_cmd(&self) -> String {
        self.key(suffix::EGO_CMD)
    }
    /// `{ns}/ego/expert`.
    pub fn ego_expert(&self) -> String {
        self.key(suffix::EGO_EXPERT)
    }
    /// `{ns}/ov/state`.
    pub fn ov_state(&self) -> String {
        self.key(suffix::OV_STATE)
    }
    /// `{ns}/ov/cmd`.
    pub fn ov_cmd(&self) -> String {
        self.key(suffix::OV_CMD)
    }
    /// `{ns}/ov/expert`.
    pub fn ov_expert(&self) -> String {
        self.key(suffix::OV_EXPERT)
    }
    /// `{ns}/world/map` (queryable).
    pub fn world_map(&self) -> String {
        self.key(suffix::WORLD_MAP)
    }
    /// `{ns}/clock`.
    pub fn clock(&self) -> String {
        self.key(suffix::CLOCK)
    }
    /// `{ns}/episode`.
    pub fn episode(&self) -> String {
        self.key(suffix::EPISODE)
    }
    /// `{ns}/status`.
    pub fn status(&self) -> String {
        self.key(suffix::STATUS)
    }

    /// The state topic of `agent`.
    pub fn state(&self, agent: Agent) -> String {
        match agent {
            Agent::Ego => self.ego_state(),
            Agent::Ov => self.ov_state(),
        }
    }

    /// The command topic of `agent`.
    pub fn cmd(&self, agent: Agent) -> String {
        match agent {
            Agent::Ego => self.ego_cmd(),
            Agent::Ov => self.ov_cmd(),
        }
    }

    /// The expert topic of `agent`.
    pub fn expert(&self, agent: Agent) -> String {
        match agent {
            Agent::Ego => self.ego_expert(),
            Agent::Ov => self.ov_expert(),
        }
    }

    /// Every topic of this world: `(key expression, spec)`.
    pub fn all(&self) -> Vec<(String, &'static TopicSpec)> {
        TOPICS.iter().map(|t| (self.key(t.suffix), t)).collect()
    }

    /// The suffix of `key` if it lies under this namespace (`seg/w0/ego/cmd` ->
    /// `ego/cmd`).
    pub fn suffix_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(self.namespace.as_str())?.strip_prefix('/').filter(|s| !s.is_empty())
    }

    /// The spec of the topic `key`, if it is one of this world's.
    pub fn spec_of(&self, key: &str) -> Option<&'static TopicSpec> {
        self.suffix_of(key).and_then(spec_for_suffix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_namespace_keys() {
        let t = Topics::default();
        assert_eq!(t.namespace(), "seg/w0");
        assert_eq!(t.ego_state(), "seg/w0/ego/state");
        assert_eq!(t.ego_scan(), "seg/w0/ego/scan");
        assert_eq!(t.ego_cmd(), "seg/w0/ego/cmd");
        assert_eq!(t.ego_expert(), "seg/w0/ego/expert");
        assert_eq!(t.ov_state(), "seg/w0/ov/state");
        assert_eq!(t.ov_cmd(), "seg/w0/ov/cmd");
        assert_eq!(t.ov_expert(), "seg/w0/ov/expert");
        assert_eq!(t.world_map(), "seg/w0/world/map");
        assert_eq!(t.clock(), "seg/w0/clock");
        assert_eq!(t.episode(), "seg/w0/episode");
        assert_eq!(t.status(), "seg/w0/status");
        assert_eq!(t.all_keys(), "seg/w0/**");
        assert_eq!(t, Topics::new(DEFAULT_NAMESPACE).unwrap());
    }

    #[test]
    fn per_agent_keys() {
        let t = Topics::new("lab/w3").unwrap();
        assert_eq!(t.state(Agent::Ov), "lab/w3/ov/state");
        assert_eq!(t.cmd(Agent::Ego), "lab/w3/ego/cmd");
        assert_eq!(t.expert(Agent::Ov), "lab/w3/ov/expert");
    }

    #[test]
    fn namespaces_are_validated() {
        assert_eq!(Topics::new(""), Err(TopicError::Empty));
        for bad in ["seg/*", "seg/**", "a$b", "a?b", "a#b"] {
            assert!(matches!(Topics::new(bad), Err(TopicError::ReservedChar { .. })), "{bad}");
        }
        for bad in ["/seg", "seg/", "seg//w0", "/"] {
            assert!(matches!(Topics::new(bad), Err(TopicError::EmptyChunk { .. })), "{bad}");
        }
        assert!(matches!(Topics::new("seg w0"), Err(TopicError::Whitespace { .. })));
        assert!(Topics::new("w0").is_ok());
        assert!(Topics::new("robots/lot-4/world_07").is_ok());
        let msg = Topics::new("seg/*").unwrap_err().to_string();
        assert!(msg.contains("seg/*") && msg.contains('*'), "{msg}");
    }

    #[test]
    fn table_covers_every_key_with_a_known_type() {
        let t = Topics::default();
        let all = t.all();
        assert_eq!(all.len(), 11);
        let mut suffixes: Vec<&str> = TOPICS.iter().map(|s| s.suffix).collect();
        suffixes.sort_unstable();
        suffixes.dedup();
        assert_eq!(suffixes.len(), TOPICS.len());
        for (key, spec) in all {
            assert!(crate::schema_for(spec.type_name).is_some(), "{}", spec.type_name);
            assert_eq!(t.spec_of(&key), Some(spec));
        }
        assert_eq!(spec_for_suffix("ego/scan").map(|s| s.type_name), Some("sensor_msgs/msg/LaserScan"));
        assert_eq!(spec_for_suffix("world/map").map(|s| s.kind), Some(TopicKind::Queryable));
    }

    #[test]
    fn suffixes_are_stripped_only_under_the_namespace() {
        let t = Topics::default();
        assert_eq!(t.suffix_of("seg/w0/ego/cmd"), Some("ego/cmd"));
        assert_eq!(t.suffix_of("seg/w01/ego/cmd"), None);
        assert_eq!(t.suffix_of("seg/w0"), None);
        assert_eq!(t.suffix_of("seg/w0/"), None);
        assert_eq!(t.spec_of("seg/w0/unknown"), None);
    }
}
