//! Trade-off plots: a summary table with `tradeoff: { x, points }` places
//! its rows on a numeric axis (e.g. each CIMRL row's eps_risk), and here
//! every metric of the table is drawn against it, one PNG per metric
//! (`tradeoff-<table>-<metric>.png`): the row's value (the replicate mean
//! for a replicated row) with its 95% interval as a band (the bootstrap
//! over runs and scenes, or Wilson for a single run). The report gets the
//! same numbers as a table, with, for CIMRL rows, how often their filter
//! removed a candidate and how often recovery acted (from the calibration
//! rollouts beside their checkpoints, `crate::calibration`).

use crate::suite::Suite;
use anyhow::{Context, Result};
use harness_plots::{Chart, Series};
use harness_reports::{MetricKind, SummaryTable};
use std::path::Path;

fn scale(kind: MetricKind) -> f64 {
    match kind {
        MetricKind::Rate => 100.0,
        MetricKind::Mean => 1.0,
    }
}

/// Writes the plots of every trade-off table; returns the file names and
/// the report's section.
pub fn write_tradeoffs(suite: &Suite, summary: &SummaryTable, out_dir: &Path) -> Result<(Vec<String>, String)> {
    let mut files = Vec::new();
    let mut md = String::new();
    for table in &suite.tables {
        let Some(t) = &table.tradeoff else { continue };
        let mut points: Vec<(&str, f64)> = t.points.iter().map(|(r, x)| (r.as_str(), *x)).collect();
        points.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(b.0)));
        let metrics = table.effective_metrics();
        md.push_str(&format!("\n## Trade-off: {}\n\n| {} | row |", table.name, t.x));
        for m in &metrics {
            md.push_str(&format!(" {} |", m.label()));
        }
        md.push_str(" filter removed (held-out) | recovery acted (held-out) |\n|---|---|");
        md.push_str(&"---|".repeat(metrics.len() + 2));
        md.push('\n');
        for (row, x) in &points {
            md.push_str(&format!("| {x} | {row} |"));
            let a = summary.agent(row);
            for m in &metrics {
                let s = scale(m.def().kind);
                let cell = a
                    .and_then(|a| {
                        let stat = a.stat(*m);
                        let v = stat.value()?;
                        Some(match stat.interval() {
                            Some(i) => format!("{:.2} [{:.2}, {:.2}]", s * v, s * i.lo, s * i.hi),
                            None => format!("{:.2}", s * v),
                        })
                    })
                    .unwrap_or_else(|| "-".into());
                md.push_str(&format!(" {cell} |"));
            }
            let shares = crate::calibration::row_shares(suite, row);
            let share = |v: Option<f64>| v.map_or("-".into(), |v| format!("{:.1}%", 100.0 * v));
            md.push_str(&format!(
                " {} | {} |\n",
                share(shares.map(|s| s.0)),
                share(shares.map(|s| s.1))
            ));
        }
        for m in &metrics {
            let s = scale(m.def().kind);
            let mut line = Vec::new();
            let mut band = Vec::new();
            for (row, x) in &points {
                let Some(stat) = summary.agent(row).map(|a| a.stat(*m)) else {
                    continue;
                };
                let Some(v) = stat.value() else { continue };
                line.push((*x, s * v));
                let i = stat.interval();
                band.push((*x, s * i.map_or(v, |i| i.lo), s * i.map_or(v, |i| i.hi)));
            }
            if line.len() < 2 {
                continue;
            }
            let unit = match (m.def().kind, m.unit()) {
                (MetricKind::Rate, _) => " (%)".to_string(),
                (_, Some(u)) => format!(" ({u})"),
                _ => String::new(),
            };
            let chart = Chart::new(
                format!("{}: {} against {} (95% interval)", table.name, m.label(), t.x),
                t.x.clone(),
                format!("{}{unit}", m.label()),
            )
            .series(Series {
                name: m.label().to_string(),
                points: line,
                band: Some(band),
            });
            let name = format!("tradeoff-{}-{}.png", crate::trace::sanitize(&table.name), m.name());
            harness_plots::write_png(&out_dir.join(&name), &chart)
                .with_context(|| format!("cannot write {}", out_dir.join(&name).display()))?;
            md.push_str(&format!("\n![{} against {}]({name})\n", m.label(), t.x));
            files.push(name);
        }
    }
    Ok((files, md))
}
