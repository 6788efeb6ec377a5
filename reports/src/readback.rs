//! Reading episode records back from the Parquet files a run (or a shard
//! of a run) wrote: the inverse of `frames::episodes_frame` and
//! `frames::steps_frame`. `harness merge` rebuilds the records of every
//! shard with it, so a merged report is computed from exactly the values
//! an unsharded run holds in memory (Parquet stores f64 bit for bit).
//! The episode columns come from `frames::episode_columns` (each with the
//! setter beside its getter), so no column name is spelled here.

use crate::error::{ReportError, Result};
use crate::frames::{EpisodeColumn, Field, episode_columns};
use crate::metric::Reading;
use harness_core::{EpisodeMetrics, EpisodeRecord, StepRecord};
use polars::prelude::*;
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

fn store<T>(records: &mut [EpisodeRecord], values: Vec<T>, set: fn(&mut EpisodeRecord, T)) {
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

    let mut step_map: BTreeMap<(u32, u32, u32), Vec<StepRecord>> = BTreeMap::new();
    if let Some(sp) = steps {
        let sdf = read_frame(sp)?;
        let s = Cols { df: &sdf, path: sp };
        let (ai, si, ep, st) = (
            s.u32_req("agent_index")?,
            s.u32_req("scenario_index")?,
            s.u32_req("episode")?,
            s.u32_req("step")?,
        );
        let (x, y, yaw, vx, vy) = (
            s.f64_req("x")?,
            s.f64_req("y")?,
            s.f64_req("yaw")?,
            s.f64_req("vx")?,
            s.f64_req("vy")?,
        );
        let (accel, curvature) = (s.f64_req("accel")?, s.f64_req("curvature")?);
        let (log_valid, divergence, overlap) = (
            s.bool_req("log_valid")?,
            s.f64("log_divergence")?,
            s.bool_req("overlap")?,
        );
        let (edge, off, inf, prog) = (
            s.f64("edge_distance")?,
            s.bool_req("offroad")?,
            s.bool_req("infeasible")?,
            s.f64_req("progress")?,
        );
        let (wrongway_d, off_route_d, progression_s) = (
            s.f64("wrongway_distance")?,
            s.f64("off_route_distance")?,
            s.f64("progression")?,
        );
        for k in 0..sdf.height() {
            step_map.entry((ai[k], si[k], ep[k])).or_default().push(StepRecord {
                step: st[k],
                x: x[k],
                y: y[k],
                yaw: yaw[k],
                vx: vx[k],
                vy: vy[k],
                accel: accel[k],
                curvature: curvature[k],
                log_valid: log_valid[k],
                log_divergence: divergence[k],
                overlap: overlap[k],
                edge_distance: edge[k],
                offroad: off[k],
                infeasible: inf[k],
                progress: prog[k],
                wrongway_distance: wrongway_d[k],
                off_route_distance: off_route_d[k],
                progression: progression_s[k],
            });
        }
    }
    for r in &mut out {
        r.steps = step_map
            .remove(&(r.agent_index, r.scenario_index, r.episode))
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
