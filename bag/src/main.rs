//! `seg-bag`: record, inspect, recover and replay SEG-Parking MCAP recordings.

fn main() {}
