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

use harness_core::{EpisodeRecord, StepRecord};
use polars::prelude::*;
// polars' own `csv`/`parquet` features would bring its streaming engine and
// a network stack (issue 30): the writers come from polars-io directly.
use polars_io::prelude::{CsvWriter, ParquetWriter, SerWriter};

use crate::error::{ReportError, Result};
use crate::metric::{METRICS, Metric, MetricDef, Reading};

/// How a column of the episodes frame that is not a reported metric is
/// written from a record and read back into one (`readback`): one getter
/// and one setter per column, so the two directions cannot drift apart.
#[derive(Clone, Copy)]
pub enum Field {
    Str(fn(&EpisodeRecord) -> String, fn(&mut EpisodeRecord, String)),
    U32(fn(&EpisodeRecord) -> u32, fn(&mut EpisodeRecord, u32)),
    OptU32(fn(&EpisodeRecord) -> Option<u32>, fn(&mut EpisodeRecord, Option<u32>)),
    U64(fn(&EpisodeRecord) -> u64, fn(&mut EpisodeRecord, u64)),
    F64(fn(&EpisodeRecord) -> f64, fn(&mut EpisodeRecord, f64)),
}

/// One column of the episodes frame: a record field, or a reported metric
/// (its row of [`METRICS`] says how it is read and stored back).
#[derive(Clone, Copy)]
pub enum EpisodeColumn {
    Field(&'static str, Field),
    Metric(Metric),
}

impl EpisodeColumn {
    pub fn name(&self) -> &'static str {
        match self {
            EpisodeColumn::Field(name, _) => name,
            EpisodeColumn::Metric(m) => m.name(),
        }
    }
}

/// The record's keys, tags and the `EpisodeMetrics` fields in field order,
/// each metric where its field is; a metric of [`METRICS`] not placed here
/// comes after these (see [`episode_columns`]).
const EPISODE_LAYOUT: &[EpisodeColumn] = {
    use EpisodeColumn::{Field as C, Metric as M};
    &[
        C("agent", Field::Str(|r| r.agent.clone(), |r, v| r.agent = v)),
        C("agent_index", Field::U32(|r| r.agent_index, |r, v| r.agent_index = v)),
        C(
            "scenario_index",
            Field::U32(|r| r.scenario_index, |r, v| r.scenario_index = v),
        ),
        C(
            "scenario_id",
            Field::Str(|r| r.scenario_id.clone(), |r, v| r.scenario_id = v),
        ),
        C("source", Field::Str(|r| r.source.clone(), |r, v| r.source = v)),
        C("episode", Field::U32(|r| r.episode, |r, v| r.episode = v)),
        C("seed", Field::U64(|r| r.seed, |r, v| r.seed = v)),
        C(
            "tags",
            Field::Str(
                |r| r.tags.join(","),
                |r, v| {
                    r.tags = if v.is_empty() {
                        Vec::new()
                    } else {
                        v.split(',').map(str::to_string).collect()
                    }
                },
            ),
        ),
        C(
            "num_steps",
            Field::U32(|r| r.metrics.num_steps, |r, v| r.metrics.num_steps = v),
        ),
        M(Metric::LogAde),
        M(Metric::LogFde),
        M(Metric::Collision),
        M(Metric::AtFaultCollision),
        C(
            "first_collision_step",
            Field::OptU32(
                |r| r.metrics.first_collision_step,
                |r, v| r.metrics.first_collision_step = v,
            ),
        ),
        M(Metric::Offroad),
        C(
            "max_offroad_distance",
            Field::F64(
                |r| r.metrics.max_offroad_distance,
                |r, v| r.metrics.max_offroad_distance = v,
            ),
        ),
        M(Metric::KinematicInfeasible),
        C(
            "progress",
            Field::F64(|r| r.metrics.progress, |r, v| r.metrics.progress = v),
        ),
        C(
            "log_progress",
            Field::F64(|r| r.metrics.log_progress, |r, v| r.metrics.log_progress = v),
        ),
        M(Metric::ProgressRatio),
        M(Metric::Stuck),
        M(Metric::SdcWrongway),
        M(Metric::SdcOffRoute),
        M(Metric::SdcProgression),
        C(
            "replaced_actions",
            Field::U32(|r| r.metrics.replaced_actions, |r, v| r.metrics.replaced_actions = v),
        ),
        C(
            "clipped_actions",
            Field::U32(|r| r.metrics.clipped_actions, |r, v| r.metrics.clipped_actions = v),
        ),
        M(Metric::Flagged),
    ]
};

/// The columns of [`episodes_frame`], in order: [`EPISODE_LAYOUT`], then
/// every metric it does not place, in [`METRICS`] order.
pub fn episode_columns() -> Vec<EpisodeColumn> {
    let mut cols = EPISODE_LAYOUT.to_vec();
    for def in &METRICS {
        if !EPISODE_LAYOUT
            .iter()
            .any(|c| matches!(c, EpisodeColumn::Metric(m) if *m == def.metric))
        {
            cols.push(EpisodeColumn::Metric(def.metric));
        }
    }
    cols
}

/// The names of [`episode_columns`], in order.
pub fn episode_column_names() -> Vec<&'static str> {
    episode_columns().iter().map(EpisodeColumn::name).collect()
}

/// How a `StepRecord` field is written to its steps column and read back.
#[derive(Clone, Copy)]
pub enum StepField {
    U32(fn(&StepRecord) -> u32, fn(&mut StepRecord, u32)),
    F64(fn(&StepRecord) -> f64, fn(&mut StepRecord, f64)),
    Bool(fn(&StepRecord) -> bool, fn(&mut StepRecord, bool)),
    /// A non-finite value is stored as null.
    OptF64(fn(&StepRecord) -> Option<f64>, fn(&mut StepRecord, Option<f64>)),
}

/// One column of the steps frame: a key of the step's episode (a record
/// field) or a field of the step.
#[derive(Clone, Copy)]
pub enum StepColumn {
    Key(&'static str, Field),
    Step(&'static str, StepField),
}

impl StepColumn {
    pub fn name(&self) -> &'static str {
        match self {
            StepColumn::Key(name, _) | StepColumn::Step(name, _) => name,
        }
    }
}

/// The columns of [`steps_frame`], in order; `readback` restores the steps
/// (and the keys that group them) through the same setters.
pub const STEP_COLUMNS: &[StepColumn] = {
    use StepColumn::{Key as K, Step as S};
    &[
        K("agent", Field::Str(|r| r.agent.clone(), |r, v| r.agent = v)),
        K("agent_index", Field::U32(|r| r.agent_index, |r, v| r.agent_index = v)),
        K(
            "scenario_index",
            Field::U32(|r| r.scenario_index, |r, v| r.scenario_index = v),
        ),
        K(
            "scenario_id",
            Field::Str(|r| r.scenario_id.clone(), |r, v| r.scenario_id = v),
        ),
        K("episode", Field::U32(|r| r.episode, |r, v| r.episode = v)),
        S("step", StepField::U32(|s| s.step, |s, v| s.step = v)),
        S("x", StepField::F64(|s| s.x, |s, v| s.x = v)),
        S("y", StepField::F64(|s| s.y, |s, v| s.y = v)),
        S("yaw", StepField::F64(|s| s.yaw, |s, v| s.yaw = v)),
        S("vx", StepField::F64(|s| s.vx, |s, v| s.vx = v)),
        S("vy", StepField::F64(|s| s.vy, |s, v| s.vy = v)),
        S("accel", StepField::F64(|s| s.accel, |s, v| s.accel = v)),
        S("curvature", StepField::F64(|s| s.curvature, |s, v| s.curvature = v)),
        S("log_valid", StepField::Bool(|s| s.log_valid, |s, v| s.log_valid = v)),
        S(
            "log_divergence",
            StepField::OptF64(|s| s.log_divergence, |s, v| s.log_divergence = v),
        ),
        S("overlap", StepField::Bool(|s| s.overlap, |s, v| s.overlap = v)),
        S(
            "edge_distance",
            StepField::OptF64(|s| s.edge_distance, |s, v| s.edge_distance = v),
        ),
        S("offroad", StepField::Bool(|s| s.offroad, |s, v| s.offroad = v)),
        S("infeasible", StepField::Bool(|s| s.infeasible, |s, v| s.infeasible = v)),
        S("progress", StepField::F64(|s| s.progress, |s, v| s.progress = v)),
        S(
            "wrongway_distance",
            StepField::OptF64(|s| s.wrongway_distance, |s, v| s.wrongway_distance = v),
        ),
        S(
            "off_route_distance",
            StepField::OptF64(|s| s.off_route_distance, |s, v| s.off_route_distance = v),
        ),
        S(
            "progression",
            StepField::OptF64(|s| s.progression, |s, v| s.progression = v),
        ),
    ]
};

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
        Reading::Flag(f, _) => column(def.name, records.iter().map(|r| f(&r.metrics)).collect::<Vec<bool>>()),
        Reading::MaybeFlag(f, _) => column(
            def.name,
            records.iter().map(|r| f(&r.metrics)).collect::<Vec<Option<bool>>>(),
        ),
        Reading::Value(f, _) => column(
            def.name,
            records
                .iter()
                .map(|r| finite(f(&r.metrics)))
                .collect::<Vec<Option<f64>>>(),
        ),
    }
}

/// The column `name` of a record field over `records`.
fn field_column(name: &str, field: Field, records: &[EpisodeRecord]) -> Column {
    match field {
        Field::Str(get, _) => {
            let values: Vec<String> = records.iter().map(get).collect();
            column(name, values.iter().map(String::as_str).collect::<Vec<&str>>())
        }
        Field::U32(get, _) => column(name, records.iter().map(get).collect::<Vec<u32>>()),
        Field::OptU32(get, _) => column(name, records.iter().map(get).collect::<Vec<Option<u32>>>()),
        Field::U64(get, _) => column(name, records.iter().map(get).collect::<Vec<u64>>()),
        Field::F64(get, _) => column(name, records.iter().map(get).collect::<Vec<f64>>()),
    }
}

/// One row per episode, in the order given. Columns: [`episode_columns`]
/// (the key fields, tags joined by ",", every `EpisodeMetrics` field and
/// every metric of [`METRICS`], read as its row says).
pub fn episodes_frame(records: &[EpisodeRecord]) -> Result<DataFrame> {
    let mut columns = episode_columns()
        .iter()
        .map(|c| match *c {
            EpisodeColumn::Field(name, field) => field_column(name, field, records),
            EpisodeColumn::Metric(m) => metric_column(m.def(), records),
        })
        .collect::<Vec<_>>();
    if has_replicates(records) {
        columns.insert(REPLICATE_AFTER, field_column(REPLICATE, REPLICATE_FIELD, records));
    }
    Ok(DataFrame::new(records.len(), columns)?)
}

/// The `replicate` column (which training run of a learned row an episode
/// is): written after `agent_index`, and only when some row is replicated,
/// so a suite without `replicates:` keeps its files byte for byte.
pub const REPLICATE: &str = "replicate";
pub(crate) const REPLICATE_AFTER: usize = 2;
pub(crate) const REPLICATE_FIELD: Field = Field::U32(|r| r.replicate, |r, v| r.replicate = v);

/// True when some record is of a replicate other than 0.
pub fn has_replicates(records: &[EpisodeRecord]) -> bool {
    records.iter().any(|r| r.replicate > 0)
}

/// One row per (episode, step): the `StepRecord` fields plus the episode keys
/// (agent, agent_index, scenario_index, scenario_id, episode). Columns:
/// [`STEP_COLUMNS`]. Episodes without exported steps contribute no rows.
pub fn steps_frame(records: &[EpisodeRecord]) -> Result<DataFrame> {
    let rows: Vec<_> = records
        .iter()
        .flat_map(|r| r.steps.iter().map(move |s| (r, s)))
        .collect();
    let columns = STEP_COLUMNS
        .iter()
        .map(|c| match *c {
            StepColumn::Key(name, Field::Str(get, _)) => {
                let values: Vec<String> = rows.iter().map(|(r, _)| get(r)).collect();
                column(name, values.iter().map(String::as_str).collect::<Vec<&str>>())
            }
            StepColumn::Key(name, Field::U32(get, _)) => {
                column(name, rows.iter().map(|(r, _)| get(r)).collect::<Vec<u32>>())
            }
            StepColumn::Key(name, Field::OptU32(get, _)) => {
                column(name, rows.iter().map(|(r, _)| get(r)).collect::<Vec<Option<u32>>>())
            }
            StepColumn::Key(name, Field::U64(get, _)) => {
                column(name, rows.iter().map(|(r, _)| get(r)).collect::<Vec<u64>>())
            }
            StepColumn::Key(name, Field::F64(get, _)) => {
                column(name, rows.iter().map(|(r, _)| get(r)).collect::<Vec<f64>>())
            }
            StepColumn::Step(name, StepField::U32(get, _)) => {
                column(name, rows.iter().map(|(_, s)| get(s)).collect::<Vec<u32>>())
            }
            StepColumn::Step(name, StepField::F64(get, _)) => {
                column(name, rows.iter().map(|(_, s)| get(s)).collect::<Vec<f64>>())
            }
            StepColumn::Step(name, StepField::Bool(get, _)) => {
                column(name, rows.iter().map(|(_, s)| get(s)).collect::<Vec<bool>>())
            }
            StepColumn::Step(name, StepField::OptF64(get, _)) => column(
                name,
                rows.iter().map(|(_, s)| finite(get(s))).collect::<Vec<Option<f64>>>(),
            ),
        })
        .collect::<Vec<_>>();
    let mut columns = columns;
    if has_replicates(records) {
        let values: Vec<u32> = rows.iter().map(|(r, _)| r.replicate).collect();
        columns.insert(REPLICATE_AFTER, column(REPLICATE, values));
    }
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
        assert_eq!(names, episode_column_names());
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
    fn episode_columns_keep_their_published_order() {
        // Outside tools read these by name; the order is part of the file.
        let published = [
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
        assert_eq!(episode_column_names(), published);
        // Every metric has its column, once.
        for def in &METRICS {
            assert_eq!(published.iter().filter(|n| **n == def.name).count(), 1, "{}", def.name);
        }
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
        assert_eq!(df.width(), episode_columns().len());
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
        assert_eq!(names, STEP_COLUMNS.iter().map(StepColumn::name).collect::<Vec<_>>());
        // The published order (outside tools read these files).
        let published = [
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
        assert_eq!(names, published);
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
