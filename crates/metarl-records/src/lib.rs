//! Run records: what a run reads and leaves behind, whatever learned in it.
//!
//! - [`config`]: layered TOML configs (defaults, file, `--set key=value`, named flags) with
//!   unknown keys, wrong types and out-of-range values rejected before work starts;
//! - [`run`]: run folders (`runs/<study>/<stamp>/`) with atomic writes;
//! - [`metrics`]: `metrics.csv`, and TensorBoard event files through [`tensorboard`];
//! - [`progress`]: progress bars that stay quiet when asked or when output is not a terminal.

pub mod config;
pub mod metrics;
pub mod progress;
pub mod run;
pub mod tensorboard;
