//! Learning curves over training replicates: for a suite row trained
//! several times, the held-out evaluation columns of the curves its
//! trainers wrote beside their checkpoints (`<checkpoint>.curve.csv`;
//! columns named `eval_*` or `val_*`: BC's validation minADE, CIMRL's and
//! SAC's held-out collision, offroad, progress, log ADE), each drawn as its
//! mean over the runs with a 95% band (mean +- 1.96 sd / sqrt(n) over runs,
//! at the points every run measured), one chart per column
//! (`curve-<row>-<column>.png` in the run's folder: the columns have
//! different units). Rows whose runs have no curve files (checked, not
//! trained) are left out.

use crate::suite::Suite;
use anyhow::{Context, Result};
use harness_plots::{Chart, Series};
use std::path::Path;

/// A learning curve as read back from its CSV: column names, then rows of
/// numbers (an empty cell is a point not measured).
#[derive(Clone, Debug, PartialEq)]
pub struct CurveTable {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Option<f64>>>,
}

/// Parses a curve CSV; `None` when it is not one (no header, a cell that
/// is neither empty nor a number, a row of another width).
pub fn parse_curve_csv(text: &str) -> Option<CurveTable> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let columns: Vec<String> = lines.next()?.split(',').map(|c| c.trim().to_string()).collect();
    let rows = lines
        .map(|l| {
            let cells: Vec<Option<f64>> = l
                .split(',')
                .map(|c| {
                    let c = c.trim();
                    if c.is_empty() {
                        Ok(None)
                    } else {
                        c.parse::<f64>().map(|v| v.is_finite().then_some(v))
                    }
                })
                .collect::<Result<_, _>>()
                .ok()?;
            (cells.len() == columns.len()).then_some(cells)
        })
        .collect::<Option<Vec<_>>>()?;
    (columns.len() >= 2).then_some(CurveTable { columns, rows })
}

/// True for a column of held-out evaluation (what a learning curve is read for).
pub fn is_evaluation_column(name: &str) -> bool {
    name.starts_with("eval_") || name.starts_with("val_")
}

/// Each column (but the first, the x) of `curves` as its mean over the
/// runs with a 95% band, at the x values where every run has a value.
pub fn mean_series(curves: &[CurveTable]) -> Vec<Series> {
    let Some(first) = curves.first() else {
        return Vec::new();
    };
    let n = curves.len() as f64;
    let mut out = Vec::new();
    for (c, name) in first.columns.iter().enumerate().skip(1) {
        if curves.iter().any(|t| t.columns.get(c) != Some(name)) {
            continue;
        }
        let mut points = Vec::new();
        let mut band = Vec::new();
        for row in &first.rows {
            let Some(x) = row[0] else { continue };
            let values: Option<Vec<f64>> = curves
                .iter()
                .map(|t| t.rows.iter().find(|r| r[0] == Some(x)).and_then(|r| r[c]))
                .collect();
            let Some(values) = values else { continue };
            let mean = values.iter().sum::<f64>() / n;
            let sd = if values.len() > 1 {
                (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
            } else {
                0.0
            };
            let half = harness_reports::Z95 * sd / n.sqrt();
            points.push((x, mean));
            band.push((x, mean - half, mean + half));
        }
        if !points.is_empty() {
            out.push(Series::new(name.clone(), points).with_band(band));
        }
    }
    out
}

/// Writes `curve-<row>-<column>.png` for every evaluation column of every
/// replicated row whose runs all left a curve; returns the file names and
/// the report's lines about them.
pub fn write_replicate_curves(suite: &Suite, out_dir: &Path) -> Result<(Vec<String>, String)> {
    let mut files = Vec::new();
    let mut md = String::new();
    for row in suite.agents.iter().filter(|a| a.replicate == 0 && a.replicates > 1) {
        let runs: Vec<_> = suite.agents.iter().filter(|a| a.row == row.row).collect();
        let curves: Option<Vec<CurveTable>> = runs
            .iter()
            .map(|a| {
                let csv = a.checkpoint.as_ref()?.with_extension("curve.csv");
                let text =
                    harness_core::fsio::read_to_string_bounded(&csv, harness_core::fsio::MAX_TEXT_FILE_BYTES).ok()?;
                parse_curve_csv(&text)
            })
            .collect();
        let Some(curves) = curves else { continue };
        let x = curves[0].columns[0].clone();
        let mut links = Vec::new();
        for series in mean_series(&curves)
            .into_iter()
            .filter(|s| is_evaluation_column(&s.name))
        {
            let column = series.name.clone();
            let chart = Chart::new(
                format!(
                    "{}: {column} over {} training runs (mean, 95% band)",
                    row.name,
                    runs.len()
                ),
                x.clone(),
                column.clone(),
            )
            .series(Series {
                name: format!("{column}, mean of {} runs", runs.len()),
                ..series
            });
            let name = format!("curve-{}-{column}.png", row.file_stem());
            harness_plots::write_png(&out_dir.join(&name), &chart)
                .with_context(|| format!("cannot write {}", out_dir.join(&name).display()))?;
            links.push(format!("[{column}]({name})"));
            files.push(name);
        }
        if !links.is_empty() {
            md.push_str(&format!("- {}: {}\n", row.name, links.join(", ")));
        }
    }
    if !md.is_empty() {
        md = format!("\n## Learning curves over training runs\n\n{md}");
    }
    Ok((files, md))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_parse_and_average_over_runs_with_a_band() {
        let a = parse_curve_csv("iteration,return,collision\n1,0.5,0.2\n2,1.0,\n3,1.5,0.1\n").unwrap();
        let b = parse_curve_csv("iteration,return,collision\n1,1.5,0.4\n2,2.0,0.3\n3,2.5,0.3\n").unwrap();
        assert_eq!(a.rows[1], vec![Some(2.0), Some(1.0), None]);
        let s = mean_series(&[a, b]);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].points, vec![(1.0, 1.0), (2.0, 1.5), (3.0, 2.0)]);
        // sd of (0.5, 1.5) = 0.7071; half = 1.96 x 0.7071 / sqrt 2 = 0.98.
        let (x, lo, hi) = s[0].band.as_ref().unwrap()[0];
        assert!(x == 1.0 && (hi - lo - 2.0 * harness_reports::Z95 * 0.5).abs() < 1e-9);
        // A point one run did not measure is left out.
        assert_eq!(s[1].points.len(), 2);
        assert!(parse_curve_csv("iteration\n1\n").is_none());
        assert!(parse_curve_csv("a,b\n1,x\n").is_none());
        assert!(parse_curve_csv("a,b\n1\n").is_none());
    }
}
