//! seg-expert
