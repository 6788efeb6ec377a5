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
pub mod metric;
pub mod paper;
pub mod readback;
pub mod render;
pub mod replicates;
pub mod spec;
pub mod summary;

#[cfg(test)]
pub(crate) mod fixtures;

pub use breakdown::{BreakdownRow, BreakdownTable, breakdown_by_source, breakdown_by_tag};
pub use error::{ReportError, Result};
pub use frames::{csv_bytes, episodes_frame, parquet_bytes, steps_frame, write_csv, write_parquet};
pub use gates::{GateResult, all_passed, evaluate_gates, junit_xml};
pub use metric::{METRICS, MetricDef, Reading};
pub use paper::{PaperRow, PaperTable};
pub use readback::records_from_parquet;
pub use render::{
    Format, StatJson, SummaryJson, load_summary_json, markdown, render_table, render_tables, summary_json, terminal,
};
pub use spec::{GateCheck, GateSpec, SpecError, TableKind, TableSpec, TradeoffSpec, validate_gates};
pub use summary::{
    AgentSummary, Interval, MeanStat, Metric, MetricKind, MetricStat, RateStat, RelativeRow, RelativeTable, Stat,
    SummaryTable, Z95, wilson_interval,
};
