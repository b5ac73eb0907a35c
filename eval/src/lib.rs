//! The closed-loop episode harness of SEG-Parking, without transport: the episode list
//! and its seeds, the in-process rollout of the expert (the reference every graph run
//! equals), the paper's tables, the top-view drawing of scenes and episodes, and the sim
//! node's run summary. `seg-sim` (the node and its command line), the policy's
//! evaluation (`seg-policy`), the study and the tests build on it.
//!
//! - [`episode`]: the [`episode::Driver`] trait of the EV's drivers and [`episode::drive`],
//!   the one in-process episode loop (expert rollout, policy evaluation, tests).
//! - [`rollout`]: [`rollout::episode_specs`] (types x slots x episodes per cell, seeded
//!   by [`seg_world::seeds`]), the expert's episode loop, [`rollout::run_many`] on
//!   threads (results independent of the thread count).
//! - [`report`]: the paper's table (TSR, TFR, CR, TR, APE, AOE, APT) with intervals, as
//!   Markdown, CSV and JSON.
//! - [`scene`] and [`render`]: top views as PNG (the lot, cars, trajectories coloured by
//!   speed, plans, lidar rays), with a built-in font.
//! - [`summary`]: the sim node's `summary.json`.

pub mod episode;
pub mod render;
pub mod report;
pub mod rollout;
pub mod scene;
pub mod summary;
