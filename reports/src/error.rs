//! The crate's one public error type, so callers (the CLI, the suite runner)
//! can report table, IO and spec problems uniformly with the offending path.

use std::path::PathBuf;

use crate::spec::SpecError;

/// Everything that can go wrong while building, writing or checking a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A polars operation (frame building, aggregation, Parquet/CSV writing) failed.
    #[error("table operation failed: {0}")]
    Polars(#[from] polars::error::PolarsError),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A table or gate spec is invalid (unknown metric, agent, paper row...).
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A summary JSON could not be serialized or parsed.
    #[error("summary JSON{}: {source}", path.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    Json {
        path: Option<PathBuf>,
        #[source]
        source: serde_json::Error,
    },
    /// The records are inconsistent (e.g. one agent name at two suite positions).
    #[error("inconsistent episode records: {0}")]
    Records(String),
}

/// Result with [`ReportError`].
pub type Result<T, E = ReportError> = std::result::Result<T, E>;
