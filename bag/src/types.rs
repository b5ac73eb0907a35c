//! What the bag tool knows about each seg-msgs type: its schema, how to check that a
//! payload decodes as it, and where its sim-time stamp sits in the CDR bytes.

use seg_msgs::{
    Clock, ControlCommand, DecodeError, EpisodeEvent, EpisodeMetrics, ExpertAction, Header, LaserScan, Message, MsgDef,
    PathPoint, Point, Pose, Pose2D, Quaternion, Scenario, StepStatus, Time, VehicleState,
};

/// Where a type keeps its stamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StampField {
    /// The first field is a `std_msgs/Header` (its stamp comes first) or a
    /// `builtin_interfaces/Time` (e.g. `rosgraph_msgs/Clock`), or the type is `Time`
    /// itself: the stamp is the first 8 bytes after the encapsulation header.
    Leading,
    /// No stamp (e.g. `geometry_msgs/Pose2D`).
    None,
}

/// One known message type.
#[derive(Clone, Copy, Debug)]
pub struct TypeInfo {
    /// `pkg/msg/Name`.
    pub type_name: &'static str,
    /// Its `.msg` definition (with the nested ones).
    pub definition: MsgDef,
    /// Where its stamp is.
    pub stamp: StampField,
    check: fn(&[u8]) -> Result<(), DecodeError>,
}

impl TypeInfo {
    fn of<T: Message>() -> Self {
        Self {
            type_name: T::TYPE_NAME,
            definition: T::DEFINITION,
            stamp: stamp_field(&T::DEFINITION),
            check: |bytes| seg_msgs::decode::<T>(bytes).map(|_| ()),
        }
    }

    /// The ros2msg schema text.
    pub fn schema_text(&self) -> String {
        self.definition.schema_text()
    }

    /// Checks that `payload` decodes as this type (strictly), and returns its stamp
    /// if the type has one.
    pub fn inspect(&self, payload: &[u8]) -> Result<Option<Time>, DecodeError> {
        (self.check)(payload)?;
        Ok(match self.stamp {
            StampField::Leading => leading_time(payload),
            StampField::None => None,
        })
    }
}

/// Every seg-msgs type (standard and own), in `seg_msgs::ALL_DEFINITIONS` order.
pub fn all_types() -> Vec<TypeInfo> {
    vec![
        TypeInfo::of::<Time>(),
        TypeInfo::of::<Header>(),
        TypeInfo::of::<Clock>(),
        TypeInfo::of::<Pose2D>(),
        TypeInfo::of::<Point>(),
        TypeInfo::of::<Quaternion>(),
        TypeInfo::of::<Pose>(),
        TypeInfo::of::<LaserScan>(),
        TypeInfo::of::<VehicleState>(),
        TypeInfo::of::<ControlCommand>(),
        TypeInfo::of::<PathPoint>(),
        TypeInfo::of::<ExpertAction>(),
        TypeInfo::of::<Scenario>(),
        TypeInfo::of::<EpisodeMetrics>(),
        TypeInfo::of::<EpisodeEvent>(),
        TypeInfo::of::<StepStatus>(),
    ]
}

/// The type named `type_name`, if seg-msgs has it.
pub fn type_info(type_name: &str) -> Option<TypeInfo> {
    all_types().into_iter().find(|t| t.type_name == type_name)
}

/// Where the stamp of a definition is: its first field's type decides.
fn stamp_field(def: &MsgDef) -> StampField {
    if def.name == Time::TYPE_NAME {
        return StampField::Leading;
    }
    let first =
        def.text.lines().map(|l| l.split('#').next().unwrap_or("").trim()).find(|l| !l.is_empty() && !l.contains('='));
    match first.and_then(|l| l.split_whitespace().next()) {
        Some("std_msgs/Header" | "builtin_interfaces/Time") => StampField::Leading,
        _ => StampField::None,
    }
}

/// The `builtin_interfaces/Time` at the start of a CDR body: `int32 sec`, `uint32
/// nanosec`, little-endian, right after the 4-byte encapsulation header (both fields
/// are aligned there, so no padding precedes them).
fn leading_time(payload: &[u8]) -> Option<Time> {
    let sec = i32::from_le_bytes(payload.get(4..8)?.try_into().ok()?);
    let nanosec = u32::from_le_bytes(payload.get(8..12)?.try_into().ok()?);
    Some(Time::new(sec, nanosec))
}

/// A sim time as MCAP nanoseconds (negative times clamp to 0).
pub fn time_to_ns(t: Time) -> u64 {
    u64::try_from(t.as_nanos()).unwrap_or(0)
}

/// MCAP nanoseconds as a sim time.
pub fn ns_to_time(ns: u64) -> Time {
    Time::from_nanos(i64::try_from(ns).unwrap_or(i64::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_covers_every_seg_msgs_type() {
        let ours: Vec<&str> = all_types().iter().map(|t| t.type_name).collect();
        let theirs: Vec<&str> = seg_msgs::ALL_DEFINITIONS.iter().map(|d| d.name).collect();
        assert_eq!(ours, theirs);
        for (name, schema) in seg_msgs::all_schemas() {
            assert_eq!(type_info(name).map(|t| t.schema_text()), Some(schema));
        }
    }

    #[test]
    fn stamps_are_found_where_the_types_keep_them() {
        let stamp = Time::new(12, 300_000_000);
        let state = VehicleState { header: Header::new(stamp, "map"), ..VehicleState::default() };
        let clock = Clock { clock: stamp };
        let info = type_info(VehicleState::TYPE_NAME).unwrap();
        assert_eq!(info.inspect(&seg_msgs::encode(&state).unwrap()).unwrap(), Some(stamp));
        let info = type_info(Clock::TYPE_NAME).unwrap();
        assert_eq!(info.inspect(&seg_msgs::encode(&clock).unwrap()).unwrap(), Some(stamp));
        let info = type_info(Time::TYPE_NAME).unwrap();
        assert_eq!(info.inspect(&seg_msgs::encode(&stamp).unwrap()).unwrap(), Some(stamp));
        let info = type_info(Pose2D::TYPE_NAME).unwrap();
        assert_eq!(info.stamp, StampField::None);
        assert_eq!(info.inspect(&seg_msgs::encode(&Pose2D::default()).unwrap()).unwrap(), None);
        let leading: Vec<&str> =
            all_types().iter().filter(|t| t.stamp == StampField::Leading).map(|t| t.type_name).collect();
        assert_eq!(
            leading,
            [
                "builtin_interfaces/msg/Time",
                "std_msgs/msg/Header",
                "rosgraph_msgs/msg/Clock",
                "sensor_msgs/msg/LaserScan",
                "seg_msgs/msg/VehicleState",
                "seg_msgs/msg/ControlCommand",
                "seg_msgs/msg/ExpertAction",
                "seg_msgs/msg/EpisodeEvent",
                "seg_msgs/msg/StepStatus",
            ]
        );
    }

    #[test]
    fn garbage_is_rejected_not_panicked_on() {
        for t in all_types() {
            for bytes in [&b""[..], &[0, 1, 0, 0][..], &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13][..]] {
                let _ = t.inspect(bytes);
            }
            assert!(t.inspect(&[0xde, 0xad, 0xbe, 0xef, 0, 0, 0, 0]).is_err(), "{}", t.type_name);
        }
    }

    #[test]
    fn negative_times_clamp() {
        assert_eq!(time_to_ns(Time::new(-1, 0)), 0);
        assert_eq!(time_to_ns(Time::new(2, 5)), 2_000_000_005);
        assert_eq!(ns_to_time(2_000_000_005), Time::new(2, 5));
    }
}
