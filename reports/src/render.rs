//! Renderings of a summary for people and for machines: an aligned terminal
//! table, Markdown (for CI job summaries and docs), and a JSON document
//! ([`SummaryJson`]) that is also the stored baseline format the gates read.
//! Terminal and Markdown follow a [`TableSpec`]: absolute tables show rates
//! in % as `12.50 [8.1, 18.3]` (value, 95% Wilson interval) and means as
//! `1.62 [1.20, 2.04]` (value, 95% CI); relative tables show value / baseline
//! x 100. With `paper` set, the paper's values sit beside ours in extra
//! columns, mapped by `paper_rows`; agents without a paper row show "—".
//! Undefined values (zero denominator, zero baseline) show "n/a".
//!
//! The JSON is deterministic: keys in declaration order, rates as fractions
//! and every float rounded to [`JSON_DECIMALS`] decimals.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{ReportError, Result};
use crate::metric::{METRICS, MetricKind};
use crate::paper::PaperTable;
use crate::replicates::{BOOTSTRAP_METHOD, ReplicateStat};
use crate::spec::{TableKind, TableSpec};
use crate::summary::{AgentSummary, Interval, MeanStat, Metric, MetricStat, RateStat, Stat, SummaryTable};

/// Decimals kept for every float in the summary JSON.
pub const JSON_DECIMALS: i32 = 6;
/// The `format` tag of the summary JSON.
pub const SUMMARY_FORMAT: &str = "harness-summary/1";

/// Output flavour of [`render_table`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Terminal,
    Markdown,
}

const NA: &str = "n/a";
const NO_PAPER: &str = "—";

#[derive(Clone, Copy, PartialEq)]
enum Align {
    Left,
    Right,
}

/// A rendered-to-strings table, before layout.
struct Grid {
    title: String,
    note: Option<String>,
    headers: Vec<String>,
    align: Vec<Align>,
    rows: Vec<Vec<String>>,
}

pub(crate) fn header(metric: Metric) -> String {
    match metric.unit() {
        Some("%") => format!("{} %", metric.label()),
        Some(u) => format!("{} ({u})", metric.label()),
        None => metric.label().to_string(),
    }
}

/// `v` with `decimals` decimals, never "-0.00" (a tiny negative bound from
/// rounding noise reads as zero).
fn fixed(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    if text.starts_with('-') && text[1..].chars().all(|c| c == '0' || c == '.') {
        text[1..].to_string()
    } else {
        text
    }
}

fn fmt_rate(r: &RateStat) -> String {
    match (r.value, r.interval) {
        (Some(v), Some(Interval { lo, hi })) => {
            format!(
                "{} [{}, {}]",
                fixed(v * 100.0, 2),
                fixed(lo * 100.0, 1),
                fixed(hi * 100.0, 1)
            )
        }
        (Some(v), None) => fixed(v * 100.0, 2),
        _ => NA.to_string(),
    }
}

fn fmt_mean(m: &MeanStat) -> String {
    match (m.mean, m.interval) {
        (Some(v), Some(Interval { lo, hi })) => format!("{} [{}, {}]", fixed(v, 2), fixed(lo, 2), fixed(hi, 2)),
        (Some(v), None) => fixed(v, 2),
        _ => NA.to_string(),
    }
}

fn fmt_stat(s: Stat<'_>) -> String {
    match s {
        Stat::Rate(r) => fmt_rate(r),
        Stat::Mean(m) => fmt_mean(m),
    }
}

pub(crate) fn fmt_stat_cell(a: &AgentSummary, metric: Metric) -> String {
    fmt_stat(a.stat(metric))
}

/// A summary cell: `value [lo, hi]`, or for a row trained several times
/// `mean [lo, hi] over N runs` (the mean over runs and the bootstrap
/// interval over runs and scenes).
fn fmt_row_stat(a: &AgentSummary, metric: Metric) -> String {
    let cell = fmt_stat(a.stat(metric));
    match &a.replicates {
        Some(reps) if cell != NA => format!("{cell} over {} runs", reps[metric.index()].values.len()),
        _ => cell,
    }
}

/// A value in the metric's display unit (rates in %), or n/a.
fn fmt_metric_value(metric: Metric, v: Option<f64>) -> String {
    match (v, metric.kind()) {
        (Some(v), MetricKind::Rate) => fixed(v * 100.0, 2),
        (Some(v), MetricKind::Mean) => fixed(v, 2),
        (None, _) => NA.to_string(),
    }
}

fn fmt_metric_interval(metric: Metric, i: Option<Interval>) -> String {
    let (scale, d) = match metric.kind() {
        MetricKind::Rate => (100.0, 1),
        MetricKind::Mean => (1.0, 2),
    };
    i.map_or(NA.to_string(), |i| {
        format!("[{}, {}]", fixed(i.lo * scale, d), fixed(i.hi * scale, d))
    })
}

/// The per-run strip under a summary table with replicated rows: per row
/// and metric, the value on every training run, their mean and IQM, and the
/// bootstrap interval ([`BOOTSTRAP_METHOD`]).
fn replicate_strip(summary: &SummaryTable, spec: &TableSpec, format: Format) -> Option<String> {
    let replicated: Vec<&AgentSummary> = summary.agents.iter().filter(|a| a.replicates.is_some()).collect();
    let most = replicated
        .iter()
        .filter_map(|a| a.replicates.as_ref().map(|r| r[0].values.len()))
        .max()?;
    let mut headers = vec!["Agent".to_string(), "Metric".to_string()];
    headers.extend((0..most).map(|k| format!("run {k}")));
    headers.extend(["mean", "IQM", "95% CI"].map(String::from));
    let mut rows = Vec::new();
    for a in replicated {
        let reps = a.replicates.as_ref()?;
        for m in spec.effective_metrics() {
            let r = &reps[m.index()];
            let mut row = vec![a.agent.clone(), header(m)];
            row.extend((0..most).map(|k| r.values.get(k).map_or(String::new(), |v| fmt_metric_value(m, *v))));
            row.push(fmt_metric_value(m, r.mean));
            row.push(fmt_metric_value(m, r.iqm));
            row.push(fmt_metric_interval(m, r.interval));
            rows.push(row);
        }
    }
    Some(layout(
        &format!("{}: per training run", spec.name),
        Some(format!(
            "rates in %; {BOOTSTRAP_METHOD}; a rate's interval is never narrower than the Wilson interval of its pooled counts"
        )),
        headers,
        2,
        rows,
        format,
    ))
}

/// A `kind: compare` table: each claim with both rows' means over runs,
/// the paired difference and its bootstrap interval, whether it holds, at
/// how many runs it held on its own, and the probability of improvement.
fn compare_table(summary: &SummaryTable, spec: &TableSpec, format: Format) -> Result<String> {
    let headers = [
        "Claim",
        "Metric",
        "X",
        "Y",
        "X - Y [95% CI]",
        "Holds",
        "Runs held",
        "P(X better) [95% CI]",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    for c in &spec.claims {
        let row_of = |agent: &str| {
            summary
                .cells
                .row(agent)
                .ok_or_else(|| crate::spec::SpecError::UnknownAgent {
                    context: format!("table {:?} claim", spec.name),
                    agent: agent.to_string(),
                    valid: summary.agent_names().join(", "),
                })
        };
        let cmp = crate::replicates::compare(row_of(&c.x)?, row_of(&c.y)?, c.metric, c.factor, c.relation);
        let m = c.metric;
        let poi = cmp.poi.map_or(NA.to_string(), |p| {
            let i = cmp
                .poi_interval
                .map_or(String::new(), |i| format!(" [{}, {}]", fixed(i.lo, 2), fixed(i.hi, 2)));
            format!("{}{i}", fixed(p, 2))
        });
        rows.push(vec![
            c.display_name(),
            header(m),
            fmt_metric_value(m, cmp.x),
            fmt_metric_value(m, cmp.y),
            format!(
                "{} {}",
                fmt_metric_value(m, cmp.difference),
                fmt_metric_interval(m, cmp.interval)
            ),
            if cmp.holds { "PASS" } else { "MISS" }.to_string(),
            format!("{} of {}", cmp.held_at, cmp.replicates),
            poi,
        ]);
    }
    let held = rows.iter().filter(|r| r[5] == "PASS").count();
    Ok(layout(
        &spec.name,
        Some(format!(
            "{held} of {} claims hold; a claim holds when the paired 95% interval of X - Y (same scenes, runs resampled together) lies on its side of 0; rates in %; {BOOTSTRAP_METHOD}",
            rows.len()
        )),
        headers,
        2,
        rows,
        format,
    ))
}

fn fmt_opt(v: Option<f64>, missing: &str) -> String {
    v.map(|v| fixed(v, 2)).unwrap_or_else(|| missing.to_string())
}

fn paper_cell(spec: &TableSpec, paper: PaperTable, agent: &str, metric: Metric) -> String {
    let value = spec
        .paper_rows
        .get(agent)
        .and_then(|row| paper.row(row))
        .and_then(|row| row.value(metric));
    fmt_opt(value, NO_PAPER)
}

fn paper_row_cell(spec: &TableSpec, paper: PaperTable, agent: &str) -> String {
    spec.paper_rows
        .get(agent)
        .and_then(|row| paper.row(row))
        .map(|r| r.method.to_string())
        .unwrap_or_else(|| NO_PAPER.to_string())
}

fn build_grid(summary: &SummaryTable, spec: &TableSpec) -> Result<Grid> {
    let metrics = spec.effective_metrics();
    // Paper columns only when some agent maps to a paper row; the paper's
    // own table follows in any case (see render_table).
    let paper = spec.paper.filter(|_| !spec.paper_rows.is_empty());
    let has_paper = |m: Metric| paper.is_some_and(|p| p.metrics().contains(&m));
    let mut headers = vec!["Agent".to_string()];
    let mut align = vec![Align::Left];
    if spec.kind == TableKind::Summary {
        headers.push("n".into());
        align.push(Align::Right);
    }
    if paper.is_some() {
        headers.push("Paper row".into());
        align.push(Align::Left);
    }
    for &m in &metrics {
        headers.push(match spec.kind {
            TableKind::Summary | TableKind::Compare => header(m),
            TableKind::Relative => format!("{} (rel)", m.label()),
        });
        align.push(Align::Right);
        if has_paper(m) {
            headers.push(match spec.kind {
                TableKind::Summary | TableKind::Compare => format!("{} paper", header(m)),
                TableKind::Relative => format!("{} paper", m.label()),
            });
            align.push(Align::Right);
        }
    }

    let mut rows = Vec::new();
    let note;
    match spec.kind {
        TableKind::Summary | TableKind::Compare => {
            note = None;
            for a in &summary.agents {
                let mut row = vec![a.agent.clone(), a.episodes.to_string()];
                if let Some(p) = paper {
                    row.push(paper_row_cell(spec, p, &a.agent));
                }
                for &m in &metrics {
                    row.push(fmt_row_stat(a, m));
                    if let Some(p) = paper.filter(|_| has_paper(m)) {
                        row.push(paper_cell(spec, p, &a.agent, m));
                    }
                }
                rows.push(row);
            }
        }
        TableKind::Relative => {
            let baseline = spec
                .baseline
                .as_deref()
                .ok_or_else(|| crate::spec::SpecError::MissingBaseline {
                    table: spec.name.clone(),
                })?;
            let rel = summary.relative(baseline, &metrics)?;
            note = Some(format!("relative to {baseline} = 100"));
            for r in &rel.rows {
                let mut row = vec![r.agent.clone()];
                if let Some(p) = paper {
                    row.push(paper_row_cell(spec, p, &r.agent));
                }
                for (&m, v) in metrics.iter().zip(&r.values) {
                    row.push(fmt_opt(*v, NA));
                    if let Some(p) = paper.filter(|_| has_paper(m)) {
                        row.push(paper_cell(spec, p, &r.agent, m));
                    }
                }
                rows.push(row);
            }
        }
    }
    Ok(Grid {
        title: spec.name.clone(),
        note,
        headers,
        align,
        rows,
    })
}

fn width(s: &str) -> usize {
    s.chars().count()
}

fn pad(s: &str, w: usize, align: Align) -> String {
    let fill = " ".repeat(w.saturating_sub(width(s)));
    match align {
        Align::Left => format!("{s}{fill}"),
        Align::Right => format!("{fill}{s}"),
    }
}

fn layout_terminal(g: &Grid) -> String {
    let mut widths: Vec<usize> = g.headers.iter().map(|h| width(h)).collect();
    for row in &g.rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(width(cell));
        }
    }
    let line = |cells: &[String]| {
        let parts: Vec<String> = cells
            .iter()
            .zip(&widths)
            .zip(&g.align)
            .map(|((c, &w), &a)| pad(c, w, a))
            .collect();
        parts.join("  ").trim_end().to_string()
    };
    let mut out = g.title.clone();
    if let Some(n) = &g.note {
        out.push_str(&format!(" ({n})"));
    }
    out.push('\n');
    out.push_str(&line(&g.headers));
    out.push('\n');
    out.push_str(&widths.iter().map(|&w| "-".repeat(w)).collect::<Vec<_>>().join("  "));
    out.push('\n');
    for row in &g.rows {
        out.push_str(&line(row));
        out.push('\n');
    }
    out
}

fn md_cell(s: &str) -> String {
    s.replace('\\', "\\\\").replace('|', "\\|").replace(['\n', '\r'], " ")
}

fn layout_markdown(g: &Grid) -> String {
    let mut out = format!("### {}\n\n", md_cell(&g.title));
    if let Some(n) = &g.note {
        out.push_str(&format!("_{}_\n\n", md_cell(n)));
    }
    let row = |cells: &[String]| {
        format!(
            "| {} |\n",
            cells.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | ")
        )
    };
    out.push_str(&row(&g.headers));
    let seps: Vec<String> = g
        .align
        .iter()
        .map(|a| {
            if *a == Align::Left {
                ":---".to_string()
            } else {
                "---:".to_string()
            }
        })
        .collect();
    out.push_str(&format!("|{}|\n", seps.join("|")));
    for r in &g.rows {
        out.push_str(&row(r));
    }
    out
}

/// Lay out a table whose first `left` columns are left-aligned.
pub(crate) fn layout(
    title: &str,
    note: Option<String>,
    headers: Vec<String>,
    left: usize,
    rows: Vec<Vec<String>>,
    format: Format,
) -> String {
    let align = (0..headers.len())
        .map(|i| if i < left { Align::Left } else { Align::Right })
        .collect();
    let grid = Grid {
        title: title.to_string(),
        note,
        headers,
        align,
        rows,
    };
    match format {
        Format::Terminal => layout_terminal(&grid),
        Format::Markdown => layout_markdown(&grid),
    }
}

/// Render one table of the summary per `spec`; a table that names a paper
/// is followed by the paper's own table, every row, so the published
/// numbers stand beside ours even for methods we do not run.
pub fn render_table(summary: &SummaryTable, spec: &TableSpec, format: Format) -> Result<String> {
    if spec.kind == TableKind::Compare {
        return compare_table(summary, spec, format);
    }
    let grid = build_grid(summary, spec)?;
    let mut out = match format {
        Format::Terminal => layout_terminal(&grid),
        Format::Markdown => layout_markdown(&grid),
    };
    if spec.kind == TableKind::Summary
        && let Some(strip) = replicate_strip(summary, spec, format)
    {
        out.push('\n');
        out.push_str(&strip);
    }
    if let Some(paper) = spec.paper {
        out.push('\n');
        out.push_str(&paper_reference(paper, format));
    }
    Ok(out)
}

/// The paper's table as published (all rows, its own columns and units).
pub fn paper_reference(paper: crate::PaperTable, format: Format) -> String {
    let metrics = paper.metrics();
    let (title, unit_note) = match paper {
        crate::PaperTable::Waymax => ("The paper's Waymax table (CIMRL, closed loop on WOMD)", None),
        crate::PaperTable::Inhouse => (
            "The paper's in-house table (CIMRL, Nuro's fleet scenes)",
            Some("relative to BC = 100".to_string()),
        ),
    };
    let mut headers = vec!["Method".to_string()];
    headers.extend(metrics.iter().map(|m| match paper {
        crate::PaperTable::Waymax => header(*m),
        crate::PaperTable::Inhouse => format!("{} (rel)", m.label()),
    }));
    let rows = paper
        .rows()
        .iter()
        .map(|r| {
            let mut cells = vec![r.method.to_string()];
            cells.extend(
                metrics
                    .iter()
                    .map(|m| r.value(*m).map_or(NO_PAPER.to_string(), |v| format!("{v:.2}"))),
            );
            cells
        })
        .collect();
    layout(title, unit_note, headers, 1, rows, format)
}

/// The aligned terminal table of `spec`.
pub fn terminal(summary: &SummaryTable, spec: &TableSpec) -> Result<String> {
    render_table(summary, spec, Format::Terminal)
}

/// The Markdown table of `spec`.
pub fn markdown(summary: &SummaryTable, spec: &TableSpec) -> Result<String> {
    render_table(summary, spec, Format::Markdown)
}

/// Several tables, separated by a blank line.
pub fn render_tables(summary: &SummaryTable, specs: &[TableSpec], format: Format) -> Result<String> {
    let parts = specs
        .iter()
        .map(|s| render_table(summary, s, format))
        .collect::<Result<Vec<_>>>()?;
    Ok(parts.join("\n"))
}

/// Round to [`JSON_DECIMALS`] decimals (non-finite values become `None`).
pub fn round_json(v: f64) -> Option<f64> {
    let scale = 10f64.powi(JSON_DECIMALS);
    let r = (v * scale).round() / scale;
    // Avoid "-0.0" in the output.
    r.is_finite().then_some(if r == 0.0 { 0.0 } else { r })
}

fn round_opt(v: Option<f64>) -> Option<f64> {
    v.and_then(round_json)
}

/// A rate in the summary JSON (fractions).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RateJson {
    pub value: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    pub numerator: u64,
    pub denominator: u64,
    /// Over training replicates (rows trained several times only; then
    /// `value` is their mean and `lo`/`hi` their bootstrap interval, while
    /// the counts stay pooled over every run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replicates: Option<ReplicatesJson>,
}

/// A metric over a row's training replicates in the summary JSON.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplicatesJson {
    /// Per run, in replicate order.
    pub values: Vec<Option<f64>>,
    pub mean: Option<f64>,
    pub iqm: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
}

impl From<&ReplicateStat> for ReplicatesJson {
    fn from(r: &ReplicateStat) -> Self {
        ReplicatesJson {
            values: r.values.iter().map(|v| round_opt(*v)).collect(),
            mean: round_opt(r.mean),
            iqm: round_opt(r.iqm),
            lo: round_opt(r.interval.map(|i| i.lo)),
            hi: round_opt(r.interval.map(|i| i.hi)),
        }
    }
}

/// How the replicate intervals of a summary JSON were computed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BootstrapJson {
    pub method: String,
    pub samples: usize,
    pub seed: u64,
}

/// One claim of a `kind: compare` table in the summary JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClaimJson {
    pub table: String,
    pub claim: String,
    pub x: String,
    pub y: String,
    pub metric: String,
    pub x_value: Option<f64>,
    pub y_value: Option<f64>,
    pub difference: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    pub holds: bool,
    pub held_at: usize,
    pub replicates: usize,
    pub probability_of_improvement: Option<f64>,
    pub poi_lo: Option<f64>,
    pub poi_hi: Option<f64>,
}

/// A mean in the summary JSON (metric units).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanJson {
    pub mean: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    pub sd: Option<f64>,
    pub n: u64,
    /// Over training replicates, as for [`RateJson`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replicates: Option<ReplicatesJson>,
}

impl From<&RateStat> for RateJson {
    fn from(r: &RateStat) -> Self {
        RateJson {
            value: round_opt(r.value),
            lo: round_opt(r.interval.map(|i| i.lo)),
            hi: round_opt(r.interval.map(|i| i.hi)),
            numerator: r.numerator,
            denominator: r.denominator,
            replicates: None,
        }
    }
}

impl From<&MeanStat> for MeanJson {
    fn from(m: &MeanStat) -> Self {
        MeanJson {
            mean: round_opt(m.mean),
            lo: round_opt(m.interval.map(|i| i.lo)),
            hi: round_opt(m.interval.map(|i| i.hi)),
            sd: round_opt(m.sd),
            n: m.n,
            replicates: None,
        }
    }
}

/// A metric's statistic in the summary JSON.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum StatJson {
    Rate(RateJson),
    Mean(MeanJson),
}

impl StatJson {
    /// The stored point value (rate fraction or mean).
    pub fn value(&self) -> Option<f64> {
        match self {
            StatJson::Rate(r) => r.value,
            StatJson::Mean(m) => m.mean,
        }
    }
}

/// One agent in the summary JSON: `agent`, `agent_index`, `episodes`,
/// then one field per row of [`METRICS`], named by it, in its order.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentJson {
    pub agent: String,
    pub agent_index: u32,
    pub episodes: u64,
    /// Training runs behind the row (written only when more than 1).
    pub replicates: Option<u32>,
    /// One per row of [`METRICS`], in its order.
    pub stats: Vec<StatJson>,
}

impl AgentJson {
    /// The stored point value of `metric` (rate fraction or mean).
    pub fn value(&self, metric: Metric) -> Option<f64> {
        self.stats[metric.index()].value()
    }

    /// The stored statistic of `metric`, to change (what-if baselines).
    pub fn stat_mut(&mut self, metric: Metric) -> &mut StatJson {
        &mut self.stats[metric.index()]
    }
}

impl Serialize for AgentJson {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(3 + self.stats.len()))?;
        map.serialize_entry("agent", &self.agent)?;
        map.serialize_entry("agent_index", &self.agent_index)?;
        map.serialize_entry("episodes", &self.episodes)?;
        if let Some(n) = self.replicates {
            map.serialize_entry("replicates", &n)?;
        }
        for (def, stat) in METRICS.iter().zip(&self.stats) {
            map.serialize_entry(def.name, stat)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for AgentJson {
    /// A metric missing from the file (a summary written before it was
    /// added, e.g. the Waymax route metrics) reads as empty, so old
    /// baselines still load.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Fields {
            agent: String,
            agent_index: u32,
            episodes: u64,
            #[serde(default)]
            replicates: Option<u32>,
            #[serde(flatten)]
            metrics: BTreeMap<String, serde_json::Value>,
        }
        let mut f = Fields::deserialize(d)?;
        let stats = METRICS
            .iter()
            .map(|def| {
                let v = f.metrics.remove(def.name);
                let stat = match (def.kind, v) {
                    (MetricKind::Rate, None) => StatJson::Rate(RateJson::default()),
                    (MetricKind::Mean, None) => StatJson::Mean(MeanJson::default()),
                    (MetricKind::Rate, Some(v)) => StatJson::Rate(
                        serde_json::from_value(v)
                            .map_err(|e| serde::de::Error::custom(format!("{}: {e}", def.name)))?,
                    ),
                    (MetricKind::Mean, Some(v)) => StatJson::Mean(
                        serde_json::from_value(v)
                            .map_err(|e| serde::de::Error::custom(format!("{}: {e}", def.name)))?,
                    ),
                };
                Ok(stat)
            })
            .collect::<std::result::Result<Vec<_>, D::Error>>()?;
        Ok(AgentJson {
            agent: f.agent,
            agent_index: f.agent_index,
            episodes: f.episodes,
            replicates: f.replicates,
            stats,
        })
    }
}

impl From<&AgentSummary> for AgentJson {
    fn from(a: &AgentSummary) -> Self {
        AgentJson {
            agent: a.agent.clone(),
            agent_index: a.agent_index,
            episodes: a.episodes,
            replicates: a
                .replicates
                .as_ref()
                .and_then(|r| r.first())
                .map(|r| r.values.len() as u32),
            stats: a
                .stats
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let reps = a.replicates.as_ref().map(|r| ReplicatesJson::from(&r[i]));
                    match s {
                        MetricStat::Rate(r) => StatJson::Rate(RateJson {
                            replicates: reps,
                            ..r.into()
                        }),
                        MetricStat::Mean(m) => StatJson::Mean(MeanJson {
                            replicates: reps,
                            ..m.into()
                        }),
                    }
                })
                .collect(),
        }
    }
}

/// The summary as stored JSON: `{"format": "harness-summary/1", "agents": [...]}`.
/// Also the baseline format of `baseline_file` gates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryJson {
    pub format: String,
    pub agents: Vec<AgentJson>,
    /// The replicate intervals' method (only when some row is replicated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bootstrap: Option<BootstrapJson>,
    /// The claims of the suite's `kind: compare` tables.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub claims: Vec<ClaimJson>,
}

impl SummaryJson {
    /// The JSON form of a summary (floats rounded).
    pub fn from_summary(summary: &SummaryTable) -> Self {
        SummaryJson {
            format: SUMMARY_FORMAT.to_string(),
            agents: summary.agents.iter().map(AgentJson::from).collect(),
            bootstrap: summary
                .agents
                .iter()
                .any(|a| a.replicates.is_some())
                .then(|| BootstrapJson {
                    method: BOOTSTRAP_METHOD.to_string(),
                    samples: crate::replicates::BOOTSTRAP_SAMPLES,
                    seed: crate::replicates::BOOTSTRAP_SEED,
                }),
            claims: Vec::new(),
        }
    }

    /// [`Self::from_summary`] with the claims of `tables`' `kind: compare`
    /// tables (a claim naming a row the summary lacks is left out).
    pub fn with_claims(summary: &SummaryTable, tables: &[TableSpec]) -> Self {
        let mut json = Self::from_summary(summary);
        for t in tables.iter().filter(|t| t.kind == TableKind::Compare) {
            for c in &t.claims {
                let (Some(x), Some(y)) = (summary.cells.row(&c.x), summary.cells.row(&c.y)) else {
                    continue;
                };
                let r = crate::replicates::compare(x, y, c.metric, c.factor, c.relation);
                json.claims.push(ClaimJson {
                    table: t.name.clone(),
                    claim: c.display_name(),
                    x: c.x.clone(),
                    y: c.y.clone(),
                    metric: c.metric.name().to_string(),
                    x_value: round_opt(r.x),
                    y_value: round_opt(r.y),
                    difference: round_opt(r.difference),
                    lo: round_opt(r.interval.map(|i| i.lo)),
                    hi: round_opt(r.interval.map(|i| i.hi)),
                    holds: r.holds,
                    held_at: r.held_at,
                    replicates: r.replicates,
                    probability_of_improvement: round_opt(r.poi),
                    poi_lo: round_opt(r.poi_interval.map(|i| i.lo)),
                    poi_hi: round_opt(r.poi_interval.map(|i| i.hi)),
                });
            }
        }
        json
    }

    /// The agent named `name`.
    pub fn agent(&self, name: &str) -> Option<&AgentJson> {
        self.agents.iter().find(|a| a.agent == name)
    }

    /// The stored value of `metric` for `agent`.
    pub fn value(&self, agent: &str, metric: Metric) -> Option<f64> {
        self.agent(agent).and_then(|a| a.value(metric))
    }

    /// Pretty JSON text with a trailing newline; deterministic.
    pub fn to_json_string(&self) -> Result<String> {
        let mut s = serde_json::to_string_pretty(self).map_err(|source| ReportError::Json { path: None, source })?;
        s.push('\n');
        Ok(s)
    }

    /// Parse summary JSON text, checking the `format` tag.
    pub fn parse(text: &str, path: Option<&Path>) -> Result<Self> {
        let json_err = |source| ReportError::Json {
            path: path.map(Path::to_path_buf),
            source,
        };
        let parsed: SummaryJson = serde_json::from_str(text).map_err(json_err)?;
        if parsed.format != SUMMARY_FORMAT {
            let msg = format!("unsupported format {:?}, expected {SUMMARY_FORMAT:?}", parsed.format);
            return Err(json_err(<serde_json::Error as serde::de::Error>::custom(msg)));
        }
        Ok(parsed)
    }

    /// Write the JSON to `path`.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json_string()?).map_err(|source| ReportError::Io {
            path: path.into(),
            source,
        })
    }
}

/// The summary JSON text of a summary.
pub fn summary_json(summary: &SummaryTable) -> Result<String> {
    SummaryJson::from_summary(summary).to_json_string()
}

/// Read a stored summary JSON (e.g. for `baseline_file` gates).
pub fn load_summary_json(path: impl AsRef<Path>) -> Result<SummaryJson> {
    let path = path.as_ref();
    // Bounded: a gate baseline is a small JSON file, never /dev/zero.
    let text = harness_core::fsio::read_to_string_bounded(path, harness_core::fsio::MAX_TEXT_FILE_BYTES).map_err(
        |source| ReportError::Io {
            path: path.into(),
            source,
        },
    )?;
    SummaryJson::parse(&text, Some(path))
}

#[cfg(test)]
mod fixed_tests {
    #[test]
    fn no_negative_zero() {
        assert_eq!(super::fixed(-1e-12, 2), "0.00");
        assert_eq!(super::fixed(-0.004, 2), "0.00");
        assert_eq!(super::fixed(-0.006, 2), "-0.01");
        assert_eq!(super::fixed(3.14159, 1), "3.1");
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::fixtures::records;

    fn summary() -> SummaryTable {
        SummaryTable::from_records(&records()).unwrap()
    }

    fn waymax_spec() -> TableSpec {
        TableSpec {
            name: "waymax".into(),
            kind: TableKind::Summary,
            metrics: vec![Metric::LogAde, Metric::Collision, Metric::Offroad],
            baseline: None,
            paper: Some(PaperTable::Waymax),
            paper_rows: BTreeMap::from([
                ("bc".to_string(), "MTR (highest prob)".to_string()),
                ("cimrl".to_string(), "CIMRL".to_string()),
            ]),
            claims: Vec::new(),
            tradeoff: None,
        }
    }

    fn inhouse_spec() -> TableSpec {
        TableSpec {
            name: "inhouse".into(),
            kind: TableKind::Relative,
            metrics: vec![Metric::Collision, Metric::Stuck],
            baseline: Some("bc".into()),
            paper: Some(PaperTable::Inhouse),
            paper_rows: BTreeMap::from([
                ("bc".to_string(), "BC".to_string()),
                ("cimrl".to_string(), "CIMRL (BC+Heuristics)".to_string()),
            ]),
            claims: Vec::new(),
            tradeoff: None,
        }
    }

    #[test]
    fn terminal_all_metrics() {
        insta::assert_snapshot!(
            "terminal_all",
            terminal(&summary(), &TableSpec::summary("smoke")).unwrap()
        );
    }

    #[test]
    fn terminal_with_paper() {
        let s = summary();
        let text = render_tables(&s, &[waymax_spec(), inhouse_spec()], Format::Terminal).unwrap();
        insta::assert_snapshot!("terminal_paper", text);
    }

    #[test]
    fn markdown_tables() {
        let s = summary();
        let specs = [TableSpec::summary("smoke"), waymax_spec(), inhouse_spec()];
        insta::assert_snapshot!("markdown", render_tables(&s, &specs, Format::Markdown).unwrap());
    }

    /// The fixture with two more training runs of bc and cimrl: run 1
    /// collides in the first scene, run 2 tracks the log 0.5 m closer.
    fn replicated_summary() -> SummaryTable {
        let mut recs = records();
        let extra: Vec<_> = recs
            .iter()
            .filter(|r| r.agent != "constant_velocity")
            .flat_map(|r| {
                (1..3u32).map(move |k| {
                    let mut r = r.clone();
                    r.replicate = k;
                    if k == 1 && r.scenario_index == 0 {
                        r.metrics.collision = true;
                    }
                    if k == 2 {
                        r.metrics.log_ade = r.metrics.log_ade.map(|v| (v - 0.5).max(0.0));
                    }
                    r
                })
            })
            .collect();
        recs.extend(extra);
        recs.sort_by_key(|r| r.sort_key());
        SummaryTable::from_records(&recs).unwrap()
    }

    fn claims_spec() -> TableSpec {
        serde_json::from_value(serde_json::json!({
            "name": "claims",
            "kind": "compare",
            "claims": [
                {"x": "cimrl", "y": "bc", "metric": "collision"},
                {"x": "cimrl", "y": "constant_velocity", "metric": "log_ade", "factor": 0.5},
                {"name": "cimrl stuck not worse", "x": "cimrl", "y": "bc", "metric": "stuck", "relation": "no_worse"}
            ]
        }))
        .unwrap()
    }

    #[test]
    fn markdown_with_replicates_and_claims() {
        let s = replicated_summary();
        let spec = TableSpec {
            metrics: vec![Metric::LogAde, Metric::Collision, Metric::Stuck],
            ..TableSpec::summary("runs")
        };
        let text = render_tables(&s, &[spec, inhouse_spec(), claims_spec()], Format::Markdown).unwrap();
        assert!(
            text.contains("over 3 runs") && text.contains("runs: per training run"),
            "{text}"
        );
        insta::assert_snapshot!("markdown_replicates", text);
    }

    #[test]
    fn json_with_replicates_and_claims() {
        let s = replicated_summary();
        let json = SummaryJson::with_claims(&s, &[claims_spec()]);
        let text = json.to_json_string().unwrap();
        // What is written reads back.
        let back = SummaryJson::parse(&text, None).unwrap();
        assert_eq!(back.agents[1].replicates, Some(3));
        assert_eq!(back.claims.len(), 3);
        insta::assert_snapshot!("json_replicates", text);
    }

    #[test]
    fn json_summary() {
        insta::assert_snapshot!("json", summary_json(&summary()).unwrap());
    }

    #[test]
    fn json_round_trip() {
        let s = summary();
        let text = summary_json(&s).unwrap();
        let back = SummaryJson::parse(&text, None).unwrap();
        assert_eq!(back, SummaryJson::from_summary(&s));
        assert_eq!(back.to_json_string().unwrap(), text);
        let bad = text.replace(SUMMARY_FORMAT, "other/9");
        assert!(
            SummaryJson::parse(&bad, None)
                .unwrap_err()
                .to_string()
                .contains("unsupported format")
        );
        assert!(load_summary_json("/nonexistent/summary.json").is_err());
    }

    #[test]
    fn relative_with_zero_baseline_renders_na() {
        let s = summary();
        let spec = TableSpec {
            name: "vs-cimrl".into(),
            kind: TableKind::Relative,
            metrics: vec![Metric::Collision, Metric::Offroad],
            baseline: Some("cimrl".into()),
            paper: None,
            paper_rows: BTreeMap::new(),
            claims: Vec::new(),
            tradeoff: None,
        };
        let text = terminal(&s, &spec).unwrap();
        assert!(text.contains("n/a"), "{text}");
        assert!(!text.contains("inf") && !text.contains("NaN"), "{text}");
        insta::assert_snapshot!("terminal_relative_zero_baseline", text);
    }

    #[test]
    fn rounding() {
        assert_eq!(round_json(0.1234564), Some(0.123456));
        assert_eq!(round_json(-0.0000001), Some(0.0));
        assert_eq!(round_json(f64::NAN), None);
        assert_eq!(serde_json::to_string(&round_json(1.0 / 3.0)).unwrap(), "0.333333");
    }

    #[test]
    fn empty_summary_renders() {
        let s = SummaryTable::default();
        let text = terminal(&s, &TableSpec::summary("empty")).unwrap();
        assert!(text.starts_with("empty\nAgent"));
        assert!(terminal(&s, &inhouse_spec()).is_err());
    }
}
