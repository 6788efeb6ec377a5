//! Sweep outputs: for every swept entry of a suite (sources expanded by
//! `sweep:`, grid or random) and every swept parameter, the collision rate
//! of each agent against the parameter's value, pooled over the other
//! swept parameters, with its 95% Wilson interval: a Markdown table for
//! report.md and `sweep-<param>.png` (one line per agent, the interval
//! shaded; numeric parameters only). Pure functions of the sorted records
//! and the resolved suite, so the run and the merge write the same bytes;
//! suites without sweeps get nothing.

use crate::suite::Suite;
use anyhow::{Context, Result};
use harness_core::EpisodeRecord;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// One (value, agent) cell: collisions `k` of `n` episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepCell {
    pub value: Value,
    pub agent: String,
    pub k: u64,
    pub n: u64,
}

/// The marginal table of one swept parameter of one entry.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepTable {
    pub entry: String,
    pub param: String,
    /// Values in ascending order (numbers by value, others by text), agents
    /// in suite order.
    pub cells: Vec<SweepCell>,
}

fn value_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn value_order(a: &Value, b: &Value) -> std::cmp::Ordering {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        _ => value_text(a).cmp(&value_text(b)),
    }
}

/// Every sweep table of `suite` (empty without sweeps).
pub fn sweep_tables(suite: &Suite, records: &[EpisodeRecord]) -> Vec<SweepTable> {
    // Entries in suite order, with their sources' swept points.
    let mut entries: Vec<(String, Vec<(&str, &BTreeMap<String, Value>)>)> = Vec::new();
    for s in &suite.sources {
        let Some(point) = &s.sweep else { continue };
        match entries.iter_mut().find(|e| e.0 == s.entry) {
            Some(e) => e.1.push((s.name.as_str(), point)),
            None => entries.push((s.entry.clone(), vec![(s.name.as_str(), point)])),
        }
    }
    let agents = suite.agent_names();
    let mut tables = Vec::new();
    for (entry, sources) in entries {
        let params: BTreeSet<&String> = sources.iter().flat_map(|(_, p)| p.keys()).collect();
        for param in params {
            let mut values: Vec<&Value> = Vec::new();
            for (_, p) in &sources {
                if let Some(v) = p.get(param)
                    && !values.contains(&v)
                {
                    values.push(v);
                }
            }
            values.sort_by(|a, b| value_order(a, b));
            let mut cells = Vec::new();
            for v in values {
                let names: BTreeSet<&str> = sources
                    .iter()
                    .filter(|(_, p)| p.get(param) == Some(v))
                    .map(|(n, _)| *n)
                    .collect();
                for agent in &agents {
                    let (mut k, mut n) = (0, 0);
                    for r in records
                        .iter()
                        .filter(|r| &r.agent == agent && names.contains(r.source.as_str()))
                    {
                        n += 1;
                        k += u64::from(r.metrics.collision);
                    }
                    cells.push(SweepCell {
                        value: v.clone(),
                        agent: agent.clone(),
                        k,
                        n,
                    });
                }
            }
            tables.push(SweepTable {
                entry: entry.clone(),
                param: param.clone(),
                cells,
            });
        }
    }
    tables
}

/// The Markdown section of the sweep tables ("" without sweeps).
pub fn sweep_markdown(tables: &[SweepTable]) -> String {
    let mut md = String::new();
    for t in tables {
        md.push_str(&format!(
            "\n## Sweep `{}`: collision by `{}`\n\nPooled over the other swept parameters; 95% Wilson interval.\n\n",
            t.entry, t.param
        ));
        md.push_str(&format!(
            "| {} | agent | collision | 95% CI | episodes |\n|---|---|---|---|---|\n",
            t.param
        ));
        for c in &t.cells {
            let (rate, ci) = match harness_reports::wilson_interval(c.k, c.n) {
                Some(iv) => (
                    format!("{:.3}", c.k as f64 / c.n as f64),
                    format!("[{:.3}, {:.3}]", iv.lo, iv.hi),
                ),
                None => ("-".into(), "-".into()),
            };
            md.push_str(&format!(
                "| {} | {} | {rate} | {ci} | {} |\n",
                value_text(&c.value),
                c.agent,
                c.n
            ));
        }
    }
    md
}

/// File name of a sweep plot: `sweep-<param>.png`, with the entry name
/// too when the suite sweeps several entries; unsafe characters become `_`.
pub fn plot_file_name(t: &SweepTable, several_entries: bool) -> String {
    let clean = |s: &str| -> String {
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "._-".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    };
    if several_entries {
        format!("sweep-{}-{}.png", clean(&t.entry), clean(&t.param))
    } else {
        format!("sweep-{}.png", clean(&t.param))
    }
}

/// The chart of one table (`None` when a value is not a number).
pub fn sweep_chart(t: &SweepTable, agents: &[String]) -> Option<harness_plots::Chart> {
    if t.cells.iter().any(|c| c.value.as_f64().is_none()) {
        return None;
    }
    let mut chart = harness_plots::Chart::new(
        format!("{}: collision rate vs {}", t.entry, t.param),
        t.param.clone(),
        "collision rate (95% Wilson band)",
    );
    chart.y_range = Some((0.0, 1.0));
    for agent in agents {
        let mut points = Vec::new();
        let mut band = Vec::new();
        for c in t.cells.iter().filter(|c| &c.agent == agent) {
            let x = c.value.as_f64()?;
            if let Some(iv) = harness_reports::wilson_interval(c.k, c.n) {
                points.push((x, c.k as f64 / c.n as f64));
                band.push((x, iv.lo, iv.hi));
            }
        }
        chart
            .series
            .push(harness_plots::Series::new(agent.clone(), points).with_band(band));
    }
    Some(chart)
}

/// Writes every sweep plot of `tables` into `out_dir`; returns the file names.
pub fn write_sweep_plots(suite: &Suite, tables: &[SweepTable], out_dir: &Path) -> Result<Vec<String>> {
    let entries: BTreeSet<&str> = tables.iter().map(|t| t.entry.as_str()).collect();
    let agents = suite.agent_names();
    let mut written = Vec::new();
    for t in tables {
        let Some(chart) = sweep_chart(t, &agents) else { continue };
        let name = plot_file_name(t, entries.len() > 1);
        harness_plots::write_png(&out_dir.join(&name), &chart)
            .with_context(|| format!("cannot write {}", out_dir.join(&name).display()))?;
        written.push(name);
    }
    Ok(written)
}
