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
            TableKind::Summary => header(m),
            TableKind::Relative => format!("{} (rel)", m.label()),
        });
        align.push(Align::Right);
        if has_paper(m) {
            headers.push(match spec.kind {
                TableKind::Summary => format!("{} paper", header(m)),
                TableKind::Relative => format!("{} paper", m.label()),
            });
            align.push(Align::Right);
        }
    }

    let mut rows = Vec::new();
    let note;
    match spec.kind {
        TableKind::Summary => {
            note = None;
            for a in &summary.agents {
                let mut row = vec![a.agent.clone(), a.episodes.to_string()];
                if let Some(p) = paper {
                    row.push(paper_row_cell(spec, p, &a.agent));
                }
                for &m in &metrics {
                    row.push(fmt_stat(a.stat(m)));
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
    let grid = build_grid(summary, spec)?;
    let mut out = match format {
        Format::Terminal => layout_terminal(&grid),
        Format::Markdown => layout_markdown(&grid),
    };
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
}

/// A mean in the summary JSON (metric units).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanJson {
    pub mean: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    pub sd: Option<f64>,
    pub n: u64,
}

impl From<&RateStat> for RateJson {
    fn from(r: &RateStat) -> Self {
        RateJson {
            value: round_opt(r.value),
            lo: round_opt(r.interval.map(|i| i.lo)),
            hi: round_opt(r.interval.map(|i| i.hi)),
            numerator: r.numerator,
            denominator: r.denominator,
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
            stats: a
                .stats
                .iter()
                .map(|s| match s {
                    MetricStat::Rate(r) => StatJson::Rate(r.into()),
                    MetricStat::Mean(m) => StatJson::Mean(m.into()),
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
}

impl SummaryJson {
    /// The JSON form of a summary (floats rounded).
    pub fn from_summary(summary: &SummaryTable) -> Self {
        SummaryJson {
            format: SUMMARY_FORMAT.to_string(),
            agents: summary.agents.iter().map(AgentJson::from).collect(),
        }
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
