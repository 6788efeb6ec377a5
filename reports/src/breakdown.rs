//! Rates per agent per scene tag (e.g. `family:merge`, `event:cut_in`), so a
//! suite can show where an agent fails, not only how often. An episode counts
//! once under each of its scene's tags; untagged episodes appear under no
//! tag. The statistics are the same as the summary's (same polars
//! aggregation, grouped by tag as well), rows sorted by tag then suite agent
//! order.

use harness_core::EpisodeRecord;
use polars::prelude::*;

use crate::error::Result;
use crate::frames::episodes_frame;
use crate::render::{Format, fmt_stat_cell, layout};
use crate::summary::{AgentSummary, AggReader, Metric, summary_aggs};

/// One (tag, agent) cell group.
#[derive(Clone, Debug, PartialEq)]
pub struct BreakdownRow {
    pub tag: String,
    pub summary: AgentSummary,
}

/// Per-tag, per-agent statistics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BreakdownTable {
    pub rows: Vec<BreakdownRow>,
}

/// Group the episodes by (tag, agent).
pub fn breakdown_by_tag(records: &[EpisodeRecord]) -> Result<BreakdownTable> {
    let mut tags = Vec::new();
    let mut exploded = Vec::new();
    for r in records {
        for t in &r.tags {
            tags.push(t.as_str());
            exploded.push(EpisodeRecord {
                steps: Vec::new(),
                ..r.clone()
            });
        }
    }
    let mut df = episodes_frame(&exploded)?;
    df.with_column(Column::new("tag".into(), tags))?;
    let agg = df
        .lazy()
        .group_by([col("tag"), col("agent_index"), col("agent")])
        .agg(summary_aggs())
        .sort(["tag", "agent_index", "agent"], SortMultipleOptions::default())
        .collect()?;
    let reader = AggReader::new(&agg);
    let rows = (0..agg.height())
        .map(|i| {
            Ok(BreakdownRow {
                tag: reader.str_at("tag", i)?,
                summary: reader.row(i)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(BreakdownTable { rows })
}

/// Group the episodes by (source, agent): one row per suite source and
/// agent (the `tag` field holds the source name), sources in suite order
/// (by their first scene index), agents in suite order. Sweeps written as
/// one source per parameter value read straight off this table.
pub fn breakdown_by_source(records: &[EpisodeRecord]) -> Result<BreakdownTable> {
    let bare: Vec<EpisodeRecord> = records
        .iter()
        .map(|r| EpisodeRecord {
            steps: Vec::new(),
            ..r.clone()
        })
        .collect();
    let df = episodes_frame(&bare)?;
    let mut aggs = summary_aggs();
    aggs.push(col("scenario_index").min().alias("first_scene"));
    let agg = df
        .lazy()
        .group_by([col("source"), col("agent_index"), col("agent")])
        .agg(aggs)
        .sort(["source", "agent_index"], SortMultipleOptions::default())
        .collect()?;
    let reader = AggReader::new(&agg);
    let first = agg.column("first_scene")?.cast(&DataType::UInt64)?;
    let first = first.u64()?;
    let mut order: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    let mut rows = Vec::with_capacity(agg.height());
    for i in 0..agg.height() {
        let source = reader.str_at("source", i)?;
        let f = first.get(i).unwrap_or(u64::MAX);
        order
            .entry(source.clone())
            .and_modify(|o| *o = (*o).min(f))
            .or_insert(f);
        rows.push(BreakdownRow {
            tag: source,
            summary: reader.row(i)?,
        });
    }
    // Stable: inside a source the agent order of the polars sort stays.
    rows.sort_by_key(|r| (order[&r.tag], r.tag.clone()));
    Ok(BreakdownTable { rows })
}

impl BreakdownTable {
    /// Render as a table titled `title` with columns Tag, Agent, n and one per
    /// metric (empty `metrics`: every rate).
    pub fn render(&self, title: &str, metrics: &[Metric], format: Format) -> String {
        self.render_grouped(title, "Tag", metrics, format)
    }

    /// Like `render`, with the first column headed `group` (e.g. "Source"
    /// for `breakdown_by_source`).
    pub fn render_grouped(&self, title: &str, group: &str, metrics: &[Metric], format: Format) -> String {
        let metrics = if metrics.is_empty() {
            Metric::RATES.to_vec()
        } else {
            metrics.to_vec()
        };
        let mut headers = vec![group.to_string(), "Agent".to_string(), "n".to_string()];
        headers.extend(metrics.iter().map(|&m| crate::render::header(m)));
        let rows = self
            .rows
            .iter()
            .map(|r| {
                let mut row = vec![r.tag.clone(), r.summary.agent.clone(), r.summary.episodes.to_string()];
                row.extend(metrics.iter().map(|&m| fmt_stat_cell(&r.summary, m)));
                row
            })
            .collect();
        layout(title, None, headers, 2, rows, format)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::records;

    #[test]
    fn counts_per_tag() {
        let recs = records();
        let b = breakdown_by_tag(&recs).unwrap();
        // 3 tags x 3 agents.
        assert_eq!(b.rows.len(), 9);
        let tags: Vec<&str> = b.rows.iter().map(|r| r.tag.as_str()).collect();
        assert_eq!(tags[0], "event:cut_in");
        assert_eq!(tags[8], "family:merge");
        let row = b
            .rows
            .iter()
            .find(|r| r.tag == "event:cut_in" && r.summary.agent == "constant_velocity")
            .unwrap();
        assert_eq!(
            (
                row.summary.rate(Metric::Collision).unwrap().numerator,
                row.summary.rate(Metric::Collision).unwrap().denominator
            ),
            (2, 2)
        );
        // Agent order inside a tag follows the suite.
        let merge: Vec<&str> = b
            .rows
            .iter()
            .filter(|r| r.tag == "family:merge")
            .map(|r| r.summary.agent.as_str())
            .collect();
        assert_eq!(merge, vec!["constant_velocity", "bc", "cimrl"]);
        insta::assert_snapshot!("breakdown_terminal", b.render("by tag", &[], Format::Terminal));
        assert!(breakdown_by_tag(&[]).unwrap().rows.is_empty());
    }

    #[test]
    fn counts_per_source_in_suite_order() {
        let mut recs = records();
        // Two sources: the later scenes come from "b-gap-3", the first ones from "z-gap-15".
        let split = recs.iter().map(|r| r.scenario_index).max().unwrap() / 2;
        for r in &mut recs {
            r.source = if r.scenario_index <= split {
                "z-gap-15"
            } else {
                "b-gap-3"
            }
            .into();
        }
        let b = breakdown_by_source(&recs).unwrap();
        let agents = recs
            .iter()
            .map(|r| r.agent_index)
            .collect::<std::collections::BTreeSet<_>>()
            .len();
        assert_eq!(b.rows.len(), 2 * agents);
        assert_eq!(b.rows[0].tag, "z-gap-15");
        assert_eq!(b.rows[agents].tag, "b-gap-3");
        let total: u64 = b.rows.iter().map(|r| r.summary.episodes as u64).sum();
        assert_eq!(total, recs.len() as u64);
        assert!(
            b.render_grouped("by source", "Source", &[], Format::Terminal)
                .contains("Source")
        );
    }
}
