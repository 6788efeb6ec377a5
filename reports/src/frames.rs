//! Flat tables of the runner's output: one row per episode and one row per
//! (episode, step), as polars DataFrames, plus deterministic Parquet and CSV
//! writers. This module owns the column names and types every other module
//! (summary, breakdown) and every outside tool (pandas, DuckDB) relies on.
//!
//! Conventions: rows keep the order of the records given (the runner passes
//! them in `EpisodeRecord::sort_key` order); `Option` fields become nulls;
//! a non-finite value in an optional float metric (which would mean "could not
//! be computed") is stored as null so it never poisons a mean; booleans are
//! boolean columns; tags are joined by ",".

use std::path::Path;

use harness_core::EpisodeRecord;
use polars::prelude::*;

use crate::error::{ReportError, Result};
use crate::metric::{METRICS, MetricDef, Reading};

/// Column names of [`episodes_frame`], in order.
pub const EPISODE_COLUMNS: &[&str] = &[
    "agent",
    "agent_index",
    "scenario_index",
    "scenario_id",
    "source",
    "episode",
    "seed",
    "tags",
    "num_steps",
    "log_ade",
    "log_fde",
    "collision",
    "at_fault_collision",
    "first_collision_step",
    "offroad",
    "max_offroad_distance",
    "kinematic_infeasible",
    "progress",
    "log_progress",
    "progress_ratio",
    "stuck",
    "sdc_wrongway",
    "sdc_off_route",
    "sdc_progression",
    "replaced_actions",
    "clipped_actions",
    "flagged",
];

/// Column names of [`steps_frame`], in order.
pub const STEP_COLUMNS: &[&str] = &[
    "agent",
    "agent_index",
    "scenario_index",
    "scenario_id",
    "episode",
    "step",
    "x",
    "y",
    "yaw",
    "vx",
    "vy",
    "accel",
    "curvature",
    "log_valid",
    "log_divergence",
    "overlap",
    "edge_distance",
    "offroad",
    "infeasible",
    "progress",
    "wrongway_distance",
    "off_route_distance",
    "progression",
];

fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|x| x.is_finite())
}

fn column<T, P>(name: &str, values: T) -> Column
where
    Series: NamedFrom<T, P>,
    P: ?Sized,
{
    Column::new(name.into(), values)
}

/// The column of metric `def` over `records`, typed by its reading: a
/// boolean column for flags (with nulls where a flag is undefined), a
/// float column for values (a non-finite value stored as null).
fn metric_column(def: &MetricDef, records: &[EpisodeRecord]) -> Column {
    match def.reading {
        Reading::Flag(f) => column(def.name, records.iter().map(|r| f(&r.metrics)).collect::<Vec<bool>>()),
        Reading::MaybeFlag(f) => column(
            def.name,
            records.iter().map(|r| f(&r.metrics)).collect::<Vec<Option<bool>>>(),
        ),
        Reading::Value(f) => column(
            def.name,
            records
                .iter()
                .map(|r| finite(f(&r.metrics)))
                .collect::<Vec<Option<f64>>>(),
        ),
    }
}

/// The column `name` of [`EPISODE_COLUMNS`] that is not a reported metric:
/// the record's keys and the metrics' raw parts.
fn record_column(name: &str, records: &[EpisodeRecord]) -> Option<Column> {
    let u = |f: &dyn Fn(&EpisodeRecord) -> u32| records.iter().map(f).collect::<Vec<_>>();
    let x = |f: &dyn Fn(&EpisodeRecord) -> f64| records.iter().map(f).collect::<Vec<_>>();
    let s = |f: &dyn Fn(&EpisodeRecord) -> &str| records.iter().map(f).collect::<Vec<_>>();
    Some(match name {
        "agent" => column(name, s(&|r| r.agent.as_str())),
        "agent_index" => column(name, u(&|r| r.agent_index)),
        "scenario_index" => column(name, u(&|r| r.scenario_index)),
        "scenario_id" => column(name, s(&|r| r.scenario_id.as_str())),
        "source" => column(name, s(&|r| r.source.as_str())),
        "episode" => column(name, u(&|r| r.episode)),
        "seed" => column(name, records.iter().map(|r| r.seed).collect::<Vec<u64>>()),
        "tags" => {
            let tags: Vec<String> = records.iter().map(|r| r.tags.join(",")).collect();
            column(name, tags.iter().map(String::as_str).collect::<Vec<&str>>())
        }
        "num_steps" => column(name, u(&|r| r.metrics.num_steps)),
        "first_collision_step" => column(
            name,
            records
                .iter()
                .map(|r| r.metrics.first_collision_step)
                .collect::<Vec<Option<u32>>>(),
        ),
        "max_offroad_distance" => column(name, x(&|r| r.metrics.max_offroad_distance)),
        "progress" => column(name, x(&|r| r.metrics.progress)),
        "log_progress" => column(name, x(&|r| r.metrics.log_progress)),
        "replaced_actions" => column(name, u(&|r| r.metrics.replaced_actions)),
        "clipped_actions" => column(name, u(&|r| r.metrics.clipped_actions)),
        _ => return None,
    })
}

/// One row per episode, in the order given. Columns: [`EPISODE_COLUMNS`]
/// (the key fields, tags joined by ",", every `EpisodeMetrics` field and
/// every metric of [`METRICS`], read as its row says).
pub fn episodes_frame(records: &[EpisodeRecord]) -> Result<DataFrame> {
    let columns = EPISODE_COLUMNS
        .iter()
        .map(|&name| match METRICS.iter().find(|d| d.name == name) {
            Some(def) => Ok(metric_column(def, records)),
            None => record_column(name, records)
                .ok_or_else(|| ReportError::Records(format!("episodes column `{name}` has no reader"))),
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(DataFrame::new(records.len(), columns)?)
}

/// One row per (episode, step): the `StepRecord` fields plus the episode keys
/// (agent, agent_index, scenario_index, scenario_id, episode). Columns:
/// [`STEP_COLUMNS`]. Episodes without exported steps contribute no rows.
pub fn steps_frame(records: &[EpisodeRecord]) -> Result<DataFrame> {
    let rows: Vec<_> = records
        .iter()
        .flat_map(|r| r.steps.iter().map(move |s| (r, s)))
        .collect();
    let f = |g: &dyn Fn(&harness_core::StepRecord) -> f64| rows.iter().map(|(_, s)| g(s)).collect::<Vec<_>>();
    let b = |g: &dyn Fn(&harness_core::StepRecord) -> bool| rows.iter().map(|(_, s)| g(s)).collect::<Vec<_>>();
    let columns = vec![
        column("agent", rows.iter().map(|(r, _)| r.agent.as_str()).collect::<Vec<_>>()),
        column(
            "agent_index",
            rows.iter().map(|(r, _)| r.agent_index).collect::<Vec<_>>(),
        ),
        column(
            "scenario_index",
            rows.iter().map(|(r, _)| r.scenario_index).collect::<Vec<_>>(),
        ),
        column(
            "scenario_id",
            rows.iter().map(|(r, _)| r.scenario_id.as_str()).collect::<Vec<_>>(),
        ),
        column("episode", rows.iter().map(|(r, _)| r.episode).collect::<Vec<_>>()),
        column("step", rows.iter().map(|(_, s)| s.step).collect::<Vec<_>>()),
        column("x", f(&|s| s.x)),
        column("y", f(&|s| s.y)),
        column("yaw", f(&|s| s.yaw)),
        column("vx", f(&|s| s.vx)),
        column("vy", f(&|s| s.vy)),
        column("accel", f(&|s| s.accel)),
        column("curvature", f(&|s| s.curvature)),
        column("log_valid", b(&|s| s.log_valid)),
        column(
            "log_divergence",
            rows.iter().map(|(_, s)| finite(s.log_divergence)).collect::<Vec<_>>(),
        ),
        column("overlap", b(&|s| s.overlap)),
        column(
            "edge_distance",
            rows.iter().map(|(_, s)| finite(s.edge_distance)).collect::<Vec<_>>(),
        ),
        column("offroad", b(&|s| s.offroad)),
        column("infeasible", b(&|s| s.infeasible)),
        column("progress", f(&|s| s.progress)),
        column(
            "wrongway_distance",
            rows.iter()
                .map(|(_, s)| finite(s.wrongway_distance))
                .collect::<Vec<_>>(),
        ),
        column(
            "off_route_distance",
            rows.iter()
                .map(|(_, s)| finite(s.off_route_distance))
                .collect::<Vec<_>>(),
        ),
        column(
            "progression",
            rows.iter().map(|(_, s)| finite(s.progression)).collect::<Vec<_>>(),
        ),
    ];
    Ok(DataFrame::new(rows.len(), columns)?)
}

/// The Parquet bytes of `df`: zstd, statistics on, serial column encoding,
/// one row group per 512^2 rows. Polars writes `created_by = "Polars"` and the
/// Arrow schema as metadata, no timestamps, so equal frames give equal bytes.
pub fn parquet_bytes(df: &DataFrame) -> Result<Vec<u8>> {
    let mut df = df.clone();
    let mut out = Vec::new();
    ParquetWriter::new(&mut out).set_parallel(false).finish(&mut df)?;
    Ok(out)
}

/// The CSV bytes of `df`: header row, "," separator, nulls as empty fields,
/// polars' shortest round-trip float formatting.
pub fn csv_bytes(df: &DataFrame) -> Result<Vec<u8>> {
    let mut df = df.clone();
    let mut out = Vec::new();
    CsvWriter::new(&mut out)
        .include_header(true)
        .n_threads(1)
        .finish(&mut df)?;
    Ok(out)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Write `df` as Parquet to `path` (see [`parquet_bytes`]); deterministic.
pub fn write_parquet(df: &DataFrame, path: impl AsRef<Path>) -> Result<()> {
    write_file(path.as_ref(), &parquet_bytes(df)?)
}

/// Write `df` as CSV to `path` (see [`csv_bytes`]); deterministic.
pub fn write_csv(df: &DataFrame, path: impl AsRef<Path>) -> Result<()> {
    write_file(path.as_ref(), &csv_bytes(df)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::records;

    #[test]
    fn episodes_frame_has_one_row_per_record_in_order() {
        let recs = records();
        let df = episodes_frame(&recs).unwrap();
        assert_eq!(df.height(), recs.len());
        let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
        assert_eq!(names, EPISODE_COLUMNS);
        let agents = df.column("agent").unwrap().str().unwrap();
        for (i, r) in recs.iter().enumerate() {
            assert_eq!(agents.get(i), Some(r.agent.as_str()));
        }
        assert_eq!(df.column("collision").unwrap().dtype(), &DataType::Boolean);
        assert_eq!(df.column("stuck").unwrap().dtype(), &DataType::Boolean);
        // Options become nulls.
        let stuck_nulls = recs.iter().filter(|r| r.metrics.stuck.is_none()).count();
        assert_eq!(df.column("stuck").unwrap().null_count(), stuck_nulls);
        let tags = df.column("tags").unwrap().str().unwrap();
        assert_eq!(tags.get(0), Some(recs[0].tags.join(",").as_str()));
    }

    #[test]
    fn non_finite_optional_metrics_become_null() {
        let mut recs = records();
        recs[0].metrics.log_ade = Some(f64::NAN);
        let df = episodes_frame(&recs).unwrap();
        assert_eq!(df.column("log_ade").unwrap().f64().unwrap().get(0), None);
    }

    #[test]
    fn empty_records_give_empty_frames() {
        let df = episodes_frame(&[]).unwrap();
        assert_eq!(df.height(), 0);
        assert_eq!(df.width(), EPISODE_COLUMNS.len());
        let st = steps_frame(&[]).unwrap();
        assert_eq!(st.height(), 0);
        assert_eq!(st.width(), STEP_COLUMNS.len());
        assert!(!parquet_bytes(&df).unwrap().is_empty());
    }

    #[test]
    fn steps_frame_rows_and_keys() {
        let recs = records();
        let n: usize = recs.iter().map(|r| r.steps.len()).sum();
        assert!(n > 0);
        let df = steps_frame(&recs).unwrap();
        assert_eq!(df.height(), n);
        let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
        assert_eq!(names, STEP_COLUMNS);
    }

    #[test]
    fn parquet_and_csv_bytes_are_deterministic() {
        let recs = records();
        let a = episodes_frame(&recs).unwrap();
        let b = episodes_frame(&recs).unwrap();
        assert_eq!(parquet_bytes(&a).unwrap(), parquet_bytes(&b).unwrap());
        assert_eq!(csv_bytes(&a).unwrap(), csv_bytes(&b).unwrap());
        let s = steps_frame(&recs).unwrap();
        assert_eq!(
            parquet_bytes(&s).unwrap(),
            parquet_bytes(&steps_frame(&recs).unwrap()).unwrap()
        );

        // Two writes to disk, a moment apart, give identical files.
        let dir = std::env::temp_dir().join(format!("harness-reports-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p1 = dir.join("a.parquet");
        let p2 = dir.join("b.parquet");
        write_parquet(&a, &p1).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1100));
        write_parquet(&a, &p2).unwrap();
        assert_eq!(std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());
        let c1 = dir.join("a.csv");
        write_csv(&a, &c1).unwrap();
        let text = std::fs::read_to_string(&c1).unwrap();
        assert!(text.starts_with("agent,agent_index,scenario_index"));
        assert_eq!(text.lines().count(), recs.len() + 1);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn write_to_missing_dir_is_an_io_error_with_path() {
        let df = episodes_frame(&records()).unwrap();
        let err = write_parquet(&df, "/nonexistent-dir-xyz/out.parquet").unwrap_err();
        assert!(matches!(err, ReportError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent-dir-xyz/out.parquet"));
    }
}
