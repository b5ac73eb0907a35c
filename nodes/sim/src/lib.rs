//! The simulator node library and the `seg-sim` command line.
