//! SEG-Parking policy inference (DESIGN.md §8, issue 6): the [`PolicyDriver`] (a
//! checkpoint's policy, with the scan stack and target of the current episode) and
//! closed-loop evaluation with the paper's tables ([`eval`]), in-process or through
//! `launch/eval.toml`. No transport: the policy node of the graph is `seg-policy-node`
//! (`nodes/policy`, binary `seg-policy`).

pub mod cli;
pub mod driver;
pub mod eval;
pub mod random;
pub mod select;
pub mod shield;
pub mod timing;

pub use driver::{PolicyAction, PolicyDriver, QSelectConfig, resolve_checkpoint};
pub use eval::{EvalEpisode, EvalOptions, EvalRun, Split, evaluate, evaluate_graph};
pub use shield::{Shield, ShieldConfig};
pub use timing::{InferenceTimes, TimeSummary};
