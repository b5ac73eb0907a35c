//! seg-msgs
