//! Reports for the harness benchmark: turns the runner's `EpisodeRecord`s into
//! tables (polars DataFrames, Parquet, CSV), a per-agent summary with Wilson
//! intervals, relative tables in the paper's "BC = 100" form, renderings
//! (terminal, Markdown, JSON) with the CIMRL paper's values beside ours, and
//! CI gates with JUnit output. The suite YAML embeds [`spec::TableSpec`] and
//! [`spec::GateSpec`]; everything here is deterministic (same records, same
//! bytes) and returns [`ReportError`] instead of panicking.

pub mod breakdown;
mod error;
pub mod frames;
pub mod gates;
pub mod paper;
pub mod render;
pub mod spec;
pub mod summary;

#[cfg(test)]
pub(crate) mod fixtures;

pub use error::{ReportError, Result};
pub use frames::{episodes_frame, steps_frame, write_csv, write_parquet};
pub use gates::{GateResult, evaluate_gates, junit_xml};
pub use paper::{PaperRow, PaperTable};
pub use render::{SummaryJson, load_summary_json};
pub use spec::{GateCheck, GateSpec, SpecError, TableKind, TableSpec};
pub use summary::{AgentSummary, Interval, MeanStat, Metric, MetricKind, RateStat, RelativeTable, SummaryTable};
