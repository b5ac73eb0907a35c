//! `rosgraph_msgs/msg/Clock`: the sim clock, published once per tick on `{ns}/clock`.

use crate::builtin::Time;
use crate::impl_message;
use serde::{Deserialize, Serialize};

/// `rosgraph_msgs/msg/Clock`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Clock {
    /// The current sim time.
    pub clock: Time,
}

pub(crate) const CLOCK_MSG: &str = "builtin_interfaces/Time clock\n";

impl_message!(Clock, "rosgraph_msgs/msg/Clock", CLOCK_MSG, [Time]);

#[cfg(test)]
mod tests {
    use crate::test_support::{arb, round_trip};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn clock_round_trips(v in arb::clock()) {
            round_trip(&v)?;
        }
    }
}
