//! Reading episode records back from the Parquet files a run (or a shard
//! of a run) wrote: the inverse of `frames::episodes_frame` and
//! `frames::steps_frame`. `harness merge` rebuilds the records of every
//! shard with it, so a merged report is computed from exactly the values
//! an unsharded run holds in memory (Parquet stores f64 bit for bit).
//! The columns come from `frames::episode_columns` and
//! `frames::STEP_COLUMNS` (each with the setter beside its getter), so no
//! column name is spelled here.

use crate::error::{ReportError, Result};
use crate::frames::{EpisodeColumn, Field, REPLICATE, STEP_COLUMNS, StepColumn, StepField, episode_columns};
use crate::metric::Reading;
use harness_core::{EpisodeMetrics, EpisodeRecord, StepRecord};
use polars::prelude::*;
use polars_io::prelude::{ParquetReader, SerReader};
use std::collections::BTreeMap;
use std::path::Path;

fn read_frame(path: &Path) -> Result<DataFrame> {
    let file = std::fs::File::open(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(ParquetReader::new(file).finish()?)
}

fn bad(path: &Path, what: &str) -> ReportError {
    ReportError::Records(format!("{}: {what}", path.display()))
}

/// Typed column access with a message naming the file and column.
struct Cols<'a> {
    df: &'a DataFrame,
    path: &'a Path,
}

impl<'a> Cols<'a> {
    fn series(&self, name: &str) -> Result<&'a Series> {
        Ok(self
            .df
            .column(name)
            .map_err(|_| bad(self.path, &format!("missing column `{name}`")))?
            .as_materialized_series())
    }
    fn str(&self, name: &str) -> Result<Vec<String>> {
        let s = self.series(name)?.str()?;
        s.iter()
            .map(|v| {
                v.map(str::to_string)
                    .ok_or_else(|| bad(self.path, &format!("null in `{name}`")))
            })
            .collect()
    }
    fn u32(&self, name: &str) -> Result<Vec<Option<u32>>> {
        Ok(self.series(name)?.u32()?.iter().collect())
    }
    fn u32_req(&self, name: &str) -> Result<Vec<u32>> {
        self.u32(name)?
            .into_iter()
            .map(|v| v.ok_or_else(|| bad(self.path, &format!("null in `{name}`"))))
            .collect()
    }
    fn u64_req(&self, name: &str) -> Result<Vec<u64>> {
        let s = self.series(name)?.u64()?;
        s.iter()
            .map(|v| v.ok_or_else(|| bad(self.path, &format!("null in `{name}`"))))
            .collect()
    }
    fn f64(&self, name: &str) -> Result<Vec<Option<f64>>> {
        Ok(self.series(name)?.f64()?.iter().collect())
    }
    fn f64_req(&self, name: &str) -> Result<Vec<f64>> {
        self.f64(name)?
            .into_iter()
            .map(|v| v.ok_or_else(|| bad(self.path, &format!("null in `{name}`"))))
            .collect()
    }
    fn bool(&self, name: &str) -> Result<Vec<Option<bool>>> {
        Ok(self.series(name)?.bool()?.iter().collect())
    }
    fn bool_req(&self, name: &str) -> Result<Vec<bool>> {
        self.bool(name)?
            .into_iter()
            .map(|v| v.ok_or_else(|| bad(self.path, &format!("null in `{name}`"))))
            .collect()
    }
}

fn store<R, T>(records: &mut [R], values: Vec<T>, set: fn(&mut R, T)) {
    for (r, v) in records.iter_mut().zip(values) {
        set(r, v);
    }
}

fn store_metric<T>(records: &mut [EpisodeRecord], values: Vec<T>, set: fn(&mut EpisodeMetrics, T)) {
    for (r, v) in records.iter_mut().zip(values) {
        set(&mut r.metrics, v);
    }
}

/// Records from an episodes Parquet file and, when given, the steps file of
/// the same run. Row order is kept.
pub fn records_from_parquet(episodes: &Path, steps: Option<&Path>) -> Result<Vec<EpisodeRecord>> {
    let df = read_frame(episodes)?;
    let c = Cols {
        df: &df,
        path: episodes,
    };
    // Every column of the frame's layout, through the setter its getter
    // sits beside (a record field) or its metric row's reading.
    let mut out = vec![EpisodeRecord::default(); df.height()];
    for col in episode_columns() {
        let name = col.name();
        match col {
            EpisodeColumn::Field(_, field) => match field {
                Field::Str(_, set) => store(&mut out, c.str(name)?, set),
                Field::U32(_, set) => store(&mut out, c.u32_req(name)?, set),
                Field::OptU32(_, set) => store(&mut out, c.u32(name)?, set),
                Field::U64(_, set) => store(&mut out, c.u64_req(name)?, set),
                Field::F64(_, set) => store(&mut out, c.f64_req(name)?, set),
            },
            EpisodeColumn::Metric(m) => match m.def().reading {
                Reading::Flag(_, Some(set)) => store_metric(&mut out, c.bool_req(name)?, set),
                Reading::MaybeFlag(_, Some(set)) => store_metric(&mut out, c.bool(name)?, set),
                Reading::Value(_, Some(set)) => store_metric(&mut out, c.f64(name)?, set),
                // Derived from other fields (`flagged`): nothing to store.
                Reading::Flag(_, None) | Reading::MaybeFlag(_, None) | Reading::Value(_, None) => {}
            },
        }
    }

    // Written only when some row is replicated (else every record is 0).
    if df.column(REPLICATE).is_ok() {
        store(&mut out, c.u32_req(REPLICATE)?, |r, v| r.replicate = v);
    }

    let mut step_map: BTreeMap<(u32, u32, u32, u32), Vec<StepRecord>> = BTreeMap::new();
    if let Some(sp) = steps {
        let sdf = read_frame(sp)?;
        let s = Cols { df: &sdf, path: sp };
        // Each row's episode keys (in a scratch record) and its step.
        let mut keys = vec![EpisodeRecord::default(); sdf.height()];
        let mut rows = vec![StepRecord::default(); sdf.height()];
        for col in STEP_COLUMNS {
            let name = col.name();
            match *col {
                StepColumn::Key(_, field) => match field {
                    Field::Str(_, set) => store(&mut keys, s.str(name)?, set),
                    Field::U32(_, set) => store(&mut keys, s.u32_req(name)?, set),
                    Field::OptU32(_, set) => store(&mut keys, s.u32(name)?, set),
                    Field::U64(_, set) => store(&mut keys, s.u64_req(name)?, set),
                    Field::F64(_, set) => store(&mut keys, s.f64_req(name)?, set),
                },
                StepColumn::Step(_, field) => match field {
                    StepField::U32(_, set) => store(&mut rows, s.u32_req(name)?, set),
                    StepField::F64(_, set) => store(&mut rows, s.f64_req(name)?, set),
                    StepField::Bool(_, set) => store(&mut rows, s.bool_req(name)?, set),
                    StepField::OptF64(_, set) => store(&mut rows, s.f64(name)?, set),
                },
            }
        }
        if sdf.column(REPLICATE).is_ok() {
            store(&mut keys, s.u32_req(REPLICATE)?, |r, v| r.replicate = v);
        }
        for (k, step) in keys.iter().zip(rows) {
            step_map
                .entry((k.agent_index, k.replicate, k.scenario_index, k.episode))
                .or_default()
                .push(step);
        }
    }
    for r in &mut out {
        r.steps = step_map
            .remove(&(r.agent_index, r.replicate, r.scenario_index, r.episode))
            .unwrap_or_default();
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{episodes_frame, steps_frame, write_parquet};

    #[test]
    fn parquet_round_trip_is_exact() {
        let mut records = crate::fixtures::records();
        records[0].steps = vec![
            StepRecord {
                step: 11,
                x: 1.0 / 3.0,
                log_divergence: Some(0.1),
                edge_distance: None,
                wrongway_distance: Some(3.75),
                off_route_distance: Some(0.0),
                progression: Some(1.0 / 7.0),
                ..Default::default()
            },
            StepRecord {
                step: 12,
                x: std::f64::consts::PI,
                overlap: true,
                ..Default::default()
            },
        ];
        records[1].tags = vec![];
        let dir = std::env::temp_dir().join(format!("harness-readback-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_parquet(&episodes_frame(&records).unwrap(), dir.join("e.parquet")).unwrap();
        write_parquet(&steps_frame(&records).unwrap(), dir.join("s.parquet")).unwrap();
        let back = records_from_parquet(&dir.join("e.parquet"), Some(&dir.join("s.parquet"))).unwrap();
        assert_eq!(back, records);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
