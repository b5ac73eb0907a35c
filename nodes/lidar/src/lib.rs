//! 2D lidar for the EV and the learning state builder (DESIGN.md §3).
