//! harness: the top layer. It owns suites (YAML parsed strictly, then
//! resolved), the parallel deterministic runner, the writing of a run's
//! outputs (episode tables, reports, gate results), distributed CIMRL
//! collection (`collect`) and the `harness` command line. It reads every
//! crate below it and nothing reads it.

pub mod calibration;
pub mod collect;
pub mod curves;
pub mod outdir;
pub mod output;
pub mod progress;
pub mod runner;
pub mod shard;
pub mod suite;
pub mod sweep;
pub mod trace;
pub mod tradeoff;

pub use harness_learn::BuildMode;
pub use output::{RunOutputs, Visuals, write_outputs, write_run};
pub use runner::{RunOptions, run_suite};
pub use suite::{Overrides, Suite, SuiteError, load_suite, parse_suite};
