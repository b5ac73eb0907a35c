//! SEG-Parking messages (DESIGN.md §5): the types that travel between the nodes, their
//! ROS 2 compatible CDR encoding, their ros2msg schema texts and the topic names.
//!
//! - Standard ROS 2 types where one fits: [`Time`], [`Header`], [`Clock`],
//!   [`LaserScan`], [`Pose2D`], [`Point`], [`Quaternion`], [`Pose`].
//! - Own types in package `seg_msgs`, with units in the field names:
//!   [`VehicleState`], [`ControlCommand`], [`ExpertAction`] (with its [`PathPoint`]
//!   path), [`EpisodeEvent`] (with [`Scenario`] and [`EpisodeMetrics`]),
//!   [`StepStatus`]. Small enumerations travel as `u8`/`i8` with associated constants
//!   (`VehicleState::AGENT_EGO`, ...) and convert to typed enums ([`Agent`], [`Gear`],
//!   [`Outcome`], ...) with `TryFrom`.
//! - One codec entry point: [`encode`] / [`decode`] (strict; see [`cdr`]).
//! - [`Message`] gives each type its ROS 2 name and schema text; [`all_schemas`] lists
//!   them all (for the MCAP recorder).
//! - [`topics`]: key expressions under a namespace, and which type each carries.

pub mod builtin;
pub mod cdr;
pub mod clock;
pub mod episode;
pub mod expert;
pub mod geometry;
pub mod schema;
pub mod sensor;
pub mod status;
pub mod topics;
pub mod vehicle;

#[cfg(test)]
mod test_support;

pub use builtin::{Header, Time};
pub use cdr::{DecodeError, EncodeError};
pub use clock::Clock;
pub use episode::{CollisionKind, EpisodeEvent, EpisodeMetrics, EventKind, Outcome, Scenario, TaskType};
pub use expert::{ExpertAction, ExpertStatus, PathPoint};
pub use geometry::{Point, Pose, Pose2D, Quaternion};
pub use schema::MsgDef;
pub use sensor::LaserScan;
pub use status::StepStatus;
pub use topics::{TopicError, TopicKind, TopicSpec, Topics};
pub use vehicle::{Agent, CommandSource, ControlCommand, Gear, VehicleState};

use serde::Serialize;
use serde::de::DeserializeOwned;

/// A message type: serde data with a ROS 2 type name and a ros2msg schema.
pub trait Message: Serialize + DeserializeOwned {
    /// Full ROS 2 type name, e.g. `"sensor_msgs/msg/LaserScan"`.
    const TYPE_NAME: &'static str;

    /// The `.msg` definition of this type and of the types it uses.
    const DEFINITION: MsgDef;

    /// The ros2msg schema text (MCAP schema encoding `ros2msg`): this type's
    /// definition, then each nested type after a line of 80 `=` and `MSG: pkg/Name`.
    fn schema_text() -> String {
        Self::DEFINITION.schema_text()
    }
}

/// Encodes a message as a CDR payload (little-endian, with the encapsulation header).
///
/// Fails only for values CDR cannot carry: a string with a NUL character in it, or a
/// sequence longer than `u32::MAX`.
pub fn encode<T: Message>(msg: &T) -> Result<Vec<u8>, EncodeError> {
    cdr::to_vec(msg)
}

/// Like [`encode`], into `out` (its contents are replaced; the allocation is reused).
pub fn encode_into<T: Message>(msg: &T, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    cdr::to_vec_into(msg, out)
}

/// Decodes a CDR payload into a message, strictly (see [`cdr`] for what is rejected).
/// Never panics, whatever the input.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, DecodeError> {
    cdr::from_slice(bytes)
}

/// The definitions of every message type of this crate, standard ones included.
pub const ALL_DEFINITIONS: &[MsgDef] = &[
    Time::DEFINITION,
    Header::DEFINITION,
    Clock::DEFINITION,
    Pose2D::DEFINITION,
    Point::DEFINITION,
    Quaternion::DEFINITION,
    Pose::DEFINITION,
    LaserScan::DEFINITION,
    VehicleState::DEFINITION,
    ControlCommand::DEFINITION,
    PathPoint::DEFINITION,
    ExpertAction::DEFINITION,
    Scenario::DEFINITION,
    EpisodeMetrics::DEFINITION,
    EpisodeEvent::DEFINITION,
    StepStatus::DEFINITION,
];

/// Every message type as `(type name, ros2msg schema text)`, e.g. for registering MCAP
/// schemas.
pub fn all_schemas() -> Vec<(&'static str, String)> {
    ALL_DEFINITIONS.iter().map(|d| (d.name, d.schema_text())).collect()
}

/// The schema text of the type named `type_name` (`pkg/msg/Name`), if it is one of ours.
pub fn schema_for(type_name: &str) -> Option<String> {
    ALL_DEFINITIONS.iter().find(|d| d.name == type_name).map(MsgDef::schema_text)
}

/// A wire value that is not one of the values its enumeration defines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{value} is not a valid {type_name}")]
pub struct InvalidValue {
    /// The Rust enumeration.
    pub type_name: &'static str,
    /// The value found.
    pub value: i64,
}

/// Declares a typed enumeration of a `u8`/`i8` wire field: `From<Enum> for repr`,
/// `TryFrom<repr>`, `ALL`.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident: $repr:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr($repr)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant = $value ),+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The wire value.
            pub const fn to_wire(self) -> $repr {
                self as $repr
            }
        }

        impl From<$name> for $repr {
            fn from(v: $name) -> $repr {
                v as $repr
            }
        }

        impl TryFrom<$repr> for $name {
            type Error = $crate::InvalidValue;

            fn try_from(v: $repr) -> Result<Self, Self::Error> {
                match v {
                    $( $value => Ok($name::$variant), )+
                    _ => Err($crate::InvalidValue { type_name: stringify!($name), value: i64::from(v) }),
                }
            }
        }
    };
}
pub(crate) use wire_enum;

/// Converts a wire value where `none` means "no value" (e.g. `OUTCOME_NONE`).
pub(crate) fn optional<E: TryFrom<u8, Error = InvalidValue>>(v: u8, none: u8) -> Result<Option<E>, InvalidValue> {
    if v == none { Ok(None) } else { E::try_from(v).map(Some) }
}

/// Implements [`Message`] for a type: its name, `.msg` text and nested types.
macro_rules! impl_message {
    ($ty:ty, $name:literal, $text:expr, [$($dep:ty),* $(,)?]) => {
        impl $crate::Message for $ty {
            const TYPE_NAME: &'static str = $name;
            const DEFINITION: $crate::MsgDef = $crate::MsgDef {
                name: $name,
                text: $text,
                deps: &[$(<$dep as $crate::Message>::DEFINITION),*],
            };
        }
    };
}
pub(crate) use impl_message;

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses the field lines of a `.msg` text: `(type, name)`, constants excluded.
    fn fields(text: &str) -> Vec<(String, String)> {
        text.lines()
            .map(|l| l.split('#').next().unwrap_or("").trim())
            .filter(|l| !l.is_empty() && !l.contains('='))
            .map(|l| {
                let mut parts = l.split_whitespace();
                (parts.next().unwrap().to_owned(), parts.next().unwrap().to_owned())
            })
            .collect()
    }

    const PRIMITIVES: &[&str] = &[
        "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32",
        "float64", "string",
    ];

    #[test]
    fn every_definition_lists_exactly_the_types_its_fields_use() {
        for def in ALL_DEFINITIONS {
            let mut used: Vec<String> = Vec::new();
            for (ty, _) in fields(def.text) {
                let base = ty.split('[').next().unwrap().to_owned();
                if !PRIMITIVES.contains(&base.as_str()) && !used.contains(&base) {
                    assert!(base.contains('/'), "{}: field type {base} must be qualified as pkg/Name", def.name);
                    used.push(base);
                }
            }
            let deps: Vec<String> = def.deps.iter().map(MsgDef::short_name).collect();
            assert_eq!(used, deps, "{}: nested types in field order", def.name);
        }
    }

    #[test]
    fn names_are_unique_and_well_formed() {
        let mut names: Vec<&str> = ALL_DEFINITIONS.iter().map(|d| d.name).collect();
        for n in &names {
            let parts: Vec<&str> = n.split('/').collect();
            assert_eq!(parts.len(), 3, "{n}");
            assert_eq!(parts[1], "msg", "{n}");
        }
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), ALL_DEFINITIONS.len());
        assert_eq!(all_schemas().len(), ALL_DEFINITIONS.len());
    }

    #[test]
    fn field_names_follow_ros2_rules() {
        for def in ALL_DEFINITIONS {
            for (_, name) in fields(def.text) {
                let ok = name.starts_with(|c: char| c.is_ascii_lowercase())
                    && name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
                    && !name.ends_with('_')
                    && !name.contains("__");
                assert!(ok, "{}: field name {name}", def.name);
            }
        }
    }

    #[test]
    fn laser_scan_schema_is_the_ros2_one() {
        let sep = "=".repeat(80);
        let expected = format!(
            "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n\
             float32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\n\
             float32[] ranges\nfloat32[] intensities\n\
             {sep}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
             {sep}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
        );
        assert_eq!(LaserScan::schema_text(), expected);
        assert_eq!(schema_for("sensor_msgs/msg/LaserScan"), Some(expected));
        assert_eq!(schema_for("nope/msg/Nope"), None);
    }

    #[test]
    fn episode_event_schema_contains_each_nested_type_once() {
        let text = EpisodeEvent::schema_text();
        for dep in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "seg_msgs/Scenario",
            "geometry_msgs/Pose2D",
            "seg_msgs/EpisodeMetrics",
        ] {
            assert_eq!(text.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep} in\n{text}");
        }
        assert_eq!(text.matches("MSG: ").count(), 5);
    }
}
