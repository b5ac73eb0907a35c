//! SEG-Parking viewer: seg-msgs messages -> rerun (issue 7).
//!
//! [`SceneLogger`] turns the messages of one namespace (live from zenoh, or replayed from
//! an MCAP file by `seg-viewer replay`, which `seg-bag play --rerun` runs) into a rerun recording: the lot, the parked
//! cars, the EV and OV as oriented outlines, the target slots, lidar hits (and rays), the
//! expert's planned path, the EV trail coloured by speed, time series and episode
//! outcomes. [`Sink`] opens the recording stream (`--spawn`, `--connect URL`,
//! `--save FILE.rrd`) and sends the blueprint (a top-down 2D view of the lot beside the
//! time series), so the viewer is sensible from the first frame.
//!
//! Coordinates: rerun's 2D views draw y downwards (image convention); the lot's y axis
//! points north, so every point is logged as `(x, -y)`: north is up in the viewer.
//!
//! Timelines: `sim_time` (the message stamp, a duration since sim time 0), `episode`
//! (run-wide episode number) and `tick` (run-wide tick `g = stamp / dt`, monotonic over
//! the run; the tick within the episode is in the episode text).

pub mod entities;
mod logger;
pub mod node;
pub mod replay;
pub mod rows;
mod sink;
pub mod tally;

pub use logger::speed_color;

pub use logger::{LogError, LogStats, SHOWN_TOPICS, SceneLogger, ViewerOptions};
pub use sink::{Sink, SinkArgs, blueprint, open_stream};
