//! seg-lidar
