//! The per-agent summary of a suite: for every agent (in the suite's order,
//! via `agent_index`) the episode count, the rate metrics as fractions with a
//! 95% Wilson interval and their numerator/denominator, and the mean metrics
//! with a normal-approximation 95% interval. This module owns the interval
//! formulas, the aggregation of every metric of [`crate::metric::METRICS`]
//! (declared there, once), and the relative table (each agent's value / a baseline agent's
//! value x 100, the paper's in-house form). The aggregation runs as a polars
//! lazy group_by over the episodes frame of [`crate::frames`].

use harness_core::EpisodeRecord;
use polars::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ReportError, Result};
use crate::frames::episodes_frame;
pub use crate::metric::{METRICS, Metric, MetricKind};
use crate::replicates::{ReplicateStat, SuiteCells, row_stats};
use crate::spec::SpecError;

/// The two-sided 95% normal quantile, used for the Wilson interval and for
/// the mean's normal-approximation interval (the "1.96").
pub const Z95: f64 = 1.959964;

/// A closed interval `[lo, hi]` in the metric's own units (fractions for rates).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

/// The 95% Wilson score interval for `k` successes out of `n` (z = [`Z95`]).
/// `None` when `n == 0` or `k > n`. Bounds are clamped to [0, 1] (exactly 0
/// at k = 0 and 1 at k = n).
pub fn wilson_interval(k: u64, n: u64) -> Option<Interval> {
    wilson_interval_z(k, n, Z95)
}

/// The Wilson score interval with an explicit normal quantile `z`.
pub fn wilson_interval_z(k: u64, n: u64, z: f64) -> Option<Interval> {
    if n == 0 || k > n || !z.is_finite() {
        return None;
    }
    let nf = n as f64;
    let p = k as f64 / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let center = (p + z2 / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt() / denom;
    // The bounds at k = 0 and k = n are exactly 0 and 1 (avoid 0.9999999999999999).
    let lo = if k == 0 { 0.0 } else { (center - half).max(0.0) };
    let hi = if k == n { 1.0 } else { (center + half).min(1.0) };
    Some(Interval { lo, hi })
}

/// The normal-approximation 95% interval of a mean: `mean +- z sd / sqrt(n)`.
/// `None` when `n < 2` or a value is not finite.
pub fn mean_interval(mean: f64, sd: f64, n: u64) -> Option<Interval> {
    if n < 2 || !mean.is_finite() || !sd.is_finite() {
        return None;
    }
    let half = Z95 * sd / (n as f64).sqrt();
    Some(Interval {
        lo: mean - half,
        hi: mean + half,
    })
}

/// A rate over episodes: `numerator / denominator` as a fraction.
#[derive(Clone, Debug, PartialEq)]
pub struct RateStat {
    pub numerator: u64,
    pub denominator: u64,
    /// `None` when the denominator is 0.
    pub value: Option<f64>,
    /// 95% Wilson interval; `None` when the denominator is 0.
    pub interval: Option<Interval>,
}

impl RateStat {
    /// The rate of `numerator` out of `denominator`, with its Wilson interval.
    pub fn new(numerator: u64, denominator: u64) -> Self {
        let value = (denominator > 0 && numerator <= denominator).then(|| numerator as f64 / denominator as f64);
        RateStat {
            numerator,
            denominator,
            value,
            interval: wilson_interval(numerator, denominator),
        }
    }
}

/// A mean over the episodes where the metric is defined (nulls excluded).
#[derive(Clone, Debug, PartialEq)]
pub struct MeanStat {
    /// Episodes with a value.
    pub n: u64,
    /// `None` when `n == 0`.
    pub mean: Option<f64>,
    /// Sample standard deviation (ddof 1); `None` when `n < 2`.
    pub sd: Option<f64>,
    /// Normal-approximation 95% interval; `None` when `n < 2`.
    pub interval: Option<Interval>,
}

impl MeanStat {
    /// Build from an aggregate (mean, sample sd, count), sanitising non-finite values.
    pub fn new(n: u64, mean: Option<f64>, sd: Option<f64>) -> Self {
        let mean = mean.filter(|m| m.is_finite() && n > 0);
        let sd = sd.filter(|s| s.is_finite() && n > 1);
        let interval = match (mean, sd) {
            (Some(m), Some(s)) => mean_interval(m, s, n),
            _ => None,
        };
        MeanStat { n, mean, sd, interval }
    }
}

/// A borrowed statistic of either kind.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stat<'a> {
    Rate(&'a RateStat),
    Mean(&'a MeanStat),
}

impl Stat<'_> {
    /// The point value (rate fraction or mean), if defined.
    pub fn value(&self) -> Option<f64> {
        match self {
            Stat::Rate(r) => r.value,
            Stat::Mean(m) => m.mean,
        }
    }

    /// The 95% interval, if defined.
    pub fn interval(&self) -> Option<Interval> {
        match self {
            Stat::Rate(r) => r.interval,
            Stat::Mean(m) => m.interval,
        }
    }
}

/// A metric's statistic in a summary row.
#[derive(Clone, Debug, PartialEq)]
pub enum MetricStat {
    Rate(RateStat),
    Mean(MeanStat),
}

/// One agent's row of the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSummary {
    pub agent: String,
    pub agent_index: u32,
    /// Episodes run.
    pub episodes: u64,
    /// One statistic per row of [`METRICS`], in its order. A rate's
    /// denominator is the episodes where the metric is defined (`stuck`:
    /// the log moves >= 5 m; `sdc_wrongway`: the scene has lane paths from
    /// the ego's start; `sdc_off_route`: it has a route); a mean's `n` the
    /// episodes with a finite value.
    ///
    /// For a row trained several times (replicates), the counts stay
    /// pooled over every run, but the point value is the mean over runs and
    /// the interval the bootstrap interval over runs and scenes
    /// (`crate::replicates`), so every table shows the spread over training.
    pub stats: Vec<MetricStat>,
    /// Per metric ([`METRICS`] order), the statistics over training
    /// replicates; `None` for a row with one run.
    pub replicates: Option<Vec<ReplicateStat>>,
}

impl AgentSummary {
    /// The statistic of `metric`.
    pub fn stat(&self, metric: Metric) -> Stat<'_> {
        match &self.stats[metric.index()] {
            MetricStat::Rate(r) => Stat::Rate(r),
            MetricStat::Mean(m) => Stat::Mean(m),
        }
    }

    /// The statistic of `metric`, to change (tests, what-if baselines).
    pub fn stat_mut(&mut self, metric: Metric) -> &mut MetricStat {
        &mut self.stats[metric.index()]
    }

    /// The rate statistic of a rate metric (`None` for a mean).
    pub fn rate(&self, metric: Metric) -> Option<&RateStat> {
        match self.stat(metric) {
            Stat::Rate(r) => Some(r),
            Stat::Mean(_) => None,
        }
    }

    /// The mean statistic of a mean metric (`None` for a rate).
    pub fn mean(&self, metric: Metric) -> Option<&MeanStat> {
        match self.stat(metric) {
            Stat::Mean(m) => Some(m),
            Stat::Rate(_) => None,
        }
    }

    /// The point value of `metric` (rate as a fraction, mean in its unit).
    pub fn value(&self, metric: Metric) -> Option<f64> {
        self.stat(metric).value()
    }
}

/// The per-agent summary of a suite, rows in suite agent order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SummaryTable {
    pub agents: Vec<AgentSummary>,
    /// The records folded per (row, replicate, scene): what comparisons
    /// over replicates resample (empty when built without records).
    pub cells: SuiteCells,
}

/// Aggregate expressions shared by the summary and the tag breakdown:
/// per rate metric its numerator `__k` and denominator `__n`, then per mean
/// metric `__mean`, `__sd` and `__n`, in [`METRICS`] order.
pub(crate) fn summary_aggs() -> Vec<Expr> {
    let mut aggs = vec![len().cast(DataType::UInt64).alias("episodes")];
    for def in METRICS.iter().filter(|d| d.kind == MetricKind::Rate) {
        let name = def.name;
        aggs.push(
            col(name)
                .cast(DataType::UInt64)
                .sum()
                .cast(DataType::UInt64)
                .alias(format!("{name}__k")),
        );
        aggs.push(col(name).count().cast(DataType::UInt64).alias(format!("{name}__n")));
    }
    for def in METRICS.iter().filter(|d| d.kind == MetricKind::Mean) {
        let name = def.name;
        aggs.push(col(name).mean().alias(format!("{name}__mean")));
        aggs.push(col(name).std(1).alias(format!("{name}__sd")));
        aggs.push(col(name).count().cast(DataType::UInt64).alias(format!("{name}__n")));
    }
    aggs
}

/// Reads the aggregated columns of row `i` back into an [`AgentSummary`].
pub(crate) struct AggReader<'a> {
    df: &'a DataFrame,
}

impl<'a> AggReader<'a> {
    pub(crate) fn new(df: &'a DataFrame) -> Self {
        AggReader { df }
    }

    fn u64_at(&self, name: &str, i: usize) -> Result<u64> {
        Ok(self.df.column(name)?.u64()?.get(i).unwrap_or(0))
    }

    fn f64_at(&self, name: &str, i: usize) -> Result<Option<f64>> {
        let c = self.df.column(name)?.cast(&DataType::Float64)?;
        Ok(c.f64()?.get(i))
    }

    pub(crate) fn str_at(&self, name: &str, i: usize) -> Result<String> {
        Ok(self.df.column(name)?.str()?.get(i).unwrap_or_default().to_string())
    }

    fn rate(&self, name: &str, i: usize) -> Result<RateStat> {
        Ok(RateStat::new(
            self.u64_at(&format!("{name}__k"), i)?,
            self.u64_at(&format!("{name}__n"), i)?,
        ))
    }

    fn mean(&self, name: &str, i: usize) -> Result<MeanStat> {
        Ok(MeanStat::new(
            self.u64_at(&format!("{name}__n"), i)?,
            self.f64_at(&format!("{name}__mean"), i)?,
            self.f64_at(&format!("{name}__sd"), i)?,
        ))
    }

    pub(crate) fn row(&self, i: usize) -> Result<AgentSummary> {
        let agent_index = self.df.column("agent_index")?.u32()?.get(i).unwrap_or(0);
        let stats = METRICS
            .iter()
            .map(|def| match def.kind {
                MetricKind::Rate => self.rate(def.name, i).map(MetricStat::Rate),
                MetricKind::Mean => self.mean(def.name, i).map(MetricStat::Mean),
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(AgentSummary {
            agent: self.str_at("agent", i)?,
            agent_index,
            episodes: self.u64_at("episodes", i)?,
            stats,
            replicates: None,
        })
    }
}

/// Fails when one agent name appears at two suite positions or one position
/// carries two names (the summary rows would be ambiguous).
pub(crate) fn check_agent_keys(agents: &[AgentSummary]) -> Result<()> {
    for (i, a) in agents.iter().enumerate() {
        for b in agents.iter().skip(i + 1) {
            if a.agent == b.agent || a.agent_index == b.agent_index {
                return Err(ReportError::Records(format!(
                    "agent {:?} at index {} and agent {:?} at index {}: each agent needs one name and one index",
                    a.agent, a.agent_index, b.agent, b.agent_index
                )));
            }
        }
    }
    Ok(())
}

impl SummaryTable {
    /// Summarise episode records (builds the episodes frame first).
    /// Rows with several training replicates get their statistics over
    /// replicates (mean, IQM, bootstrap interval), which also replace
    /// their point values and intervals; a rate's interval is the hull of
    /// the bootstrap interval and the Wilson interval of the pooled counts
    /// (the percentile bootstrap of a rate that no episode hit is [0, 0]).
    pub fn from_records(records: &[EpisodeRecord]) -> Result<Self> {
        let mut table = Self::from_episodes(&episodes_frame(records)?)?;
        table.cells = SuiteCells::from_records(records);
        for a in &mut table.agents {
            let Some(row) = table.cells.row(&a.agent).filter(|r| r.num_replicates() > 1) else {
                continue;
            };
            let mut stats = row_stats(row);
            for (stat, rep) in a.stats.iter_mut().zip(&mut stats) {
                match stat {
                    MetricStat::Rate(r) => {
                        // Never narrower than the pooled Wilson interval: a
                        // rate no run ever hit would otherwise read [0, 0].
                        rep.interval = match (rep.interval, r.interval) {
                            (Some(b), Some(w)) => Some(Interval {
                                lo: b.lo.min(w.lo),
                                hi: b.hi.max(w.hi),
                            }),
                            (b, w) => b.or(w),
                        };
                        r.value = rep.mean;
                        r.interval = rep.interval;
                    }
                    MetricStat::Mean(m) => {
                        m.mean = rep.mean;
                        m.interval = rep.interval;
                    }
                }
            }
            a.replicates = Some(stats);
        }
        Ok(table)
    }

    /// The number of training runs behind row `agent` (1 when not replicated).
    pub fn replicates_of(&self, agent: &str) -> usize {
        self.agent(agent)
            .and_then(|a| a.replicates.as_ref())
            .and_then(|r| r.first())
            .map_or(1, |s| s.values.len())
    }

    /// Summarise an episodes frame as built by [`episodes_frame`]: a lazy
    /// group_by over (agent_index, agent), rows sorted by agent_index.
    pub fn from_episodes(episodes: &DataFrame) -> Result<Self> {
        let agg = episodes
            .clone()
            .lazy()
            .group_by([col("agent_index"), col("agent")])
            .agg(summary_aggs())
            .sort(["agent_index", "agent"], SortMultipleOptions::default())
            .collect()?;
        let reader = AggReader::new(&agg);
        let agents = (0..agg.height()).map(|i| reader.row(i)).collect::<Result<Vec<_>>>()?;
        check_agent_keys(&agents)?;
        Ok(SummaryTable {
            agents,
            cells: SuiteCells::default(),
        })
    }

    /// The row of agent `name`.
    pub fn agent(&self, name: &str) -> Option<&AgentSummary> {
        self.agents.iter().find(|a| a.agent == name)
    }

    /// Agent names in row order.
    pub fn agent_names(&self) -> Vec<String> {
        self.agents.iter().map(|a| a.agent.clone()).collect()
    }

    /// The relative table: each agent's value of each metric divided by the
    /// `baseline` agent's value, times 100. A zero or undefined baseline (or
    /// an undefined agent value) gives `None`, rendered "n/a".
    pub fn relative(&self, baseline: &str, metrics: &[Metric]) -> Result<RelativeTable> {
        let base = self.agent(baseline).ok_or_else(|| SpecError::UnknownAgent {
            context: "relative table baseline".to_string(),
            agent: baseline.to_string(),
            valid: self.agent_names().join(", "),
        })?;
        let rows = self
            .agents
            .iter()
            .map(|a| RelativeRow {
                agent: a.agent.clone(),
                values: metrics
                    .iter()
                    .map(|&m| relative_value(a.value(m), base.value(m)))
                    .collect(),
            })
            .collect();
        Ok(RelativeTable {
            baseline: baseline.to_string(),
            metrics: metrics.to_vec(),
            rows,
        })
    }
}

/// `value / baseline x 100`, or `None` when either is undefined or the
/// baseline is zero (never inf or NaN).
pub fn relative_value(value: Option<f64>, baseline: Option<f64>) -> Option<f64> {
    match (value, baseline) {
        (Some(v), Some(b)) if b != 0.0 => Some(v / b * 100.0).filter(|r| r.is_finite()),
        _ => None,
    }
}

/// Each agent's value relative to a baseline agent (= 100).
#[derive(Clone, Debug, PartialEq)]
pub struct RelativeTable {
    pub baseline: String,
    pub metrics: Vec<Metric>,
    pub rows: Vec<RelativeRow>,
}

/// One agent's relative values, one per metric of the table (`None` = n/a).
#[derive(Clone, Debug, PartialEq)]
pub struct RelativeRow {
    pub agent: String,
    pub values: Vec<Option<f64>>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::records;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 5e-5
    }

    #[test]
    fn wilson_hand_values() {
        // 0/10: [0, 0.2775]
        let i = wilson_interval(0, 10).unwrap();
        assert_eq!(i.lo, 0.0);
        assert!(close(i.hi, 0.27753), "{i:?}");
        // 5/10: [0.2366, 0.7634]
        let i = wilson_interval(5, 10).unwrap();
        assert!(close(i.lo, 0.23659) && close(i.hi, 0.76341), "{i:?}");
        // 10/10: [0.7225, 1]
        let i = wilson_interval(10, 10).unwrap();
        assert!(close(i.lo, 0.72247) && i.hi == 1.0, "{i:?}");
        // 1/1: [0.2065, 1]
        let i = wilson_interval(1, 1).unwrap();
        assert!(close(i.lo, 0.20654), "{i:?}");
        // 20/100: [0.1334, 0.2888]
        let i = wilson_interval(20, 100).unwrap();
        assert!(close(i.lo, 0.13335) && close(i.hi, 0.28883), "{i:?}");
        assert_eq!(wilson_interval(0, 0), None);
        assert_eq!(wilson_interval(3, 2), None);
    }

    #[test]
    fn mean_interval_hand_values() {
        let i = mean_interval(2.0, 1.0, 4).unwrap();
        assert!(close(i.lo, 2.0 - 0.979982) && close(i.hi, 2.0 + 0.979982));
        assert_eq!(mean_interval(2.0, 1.0, 1), None);
        assert_eq!(mean_interval(f64::NAN, 1.0, 5), None);
    }

    #[test]
    fn metric_names_round_trip_and_unknown_lists_valid() {
        for m in Metric::ALL {
            assert_eq!(m.name().parse::<Metric>().unwrap(), m);
        }
        let err = "colision".parse::<Metric>().unwrap_err().to_string();
        assert!(err.contains("colision"), "{err}");
        assert!(err.contains("log_ade, log_fde, collision, at_fault_collision"), "{err}");
    }

    #[test]
    fn summary_counts_match_hand_count() {
        let recs = records();
        let s = SummaryTable::from_records(&recs).unwrap();
        assert_eq!(s.agent_names(), vec!["constant_velocity", "bc", "cimrl"]);
        for a in &s.agents {
            let mine: Vec<_> = recs.iter().filter(|r| r.agent == a.agent).collect();
            assert_eq!(a.episodes, mine.len() as u64);
            let coll = mine.iter().filter(|r| r.metrics.collision).count() as u64;
            assert_eq!(
                (
                    a.rate(Metric::Collision).unwrap().numerator,
                    a.rate(Metric::Collision).unwrap().denominator
                ),
                (coll, mine.len() as u64)
            );
            let stuck_n = mine.iter().filter(|r| r.metrics.stuck.is_some()).count() as u64;
            let stuck_k = mine.iter().filter(|r| r.metrics.stuck == Some(true)).count() as u64;
            assert_eq!(
                (
                    a.rate(Metric::Stuck).unwrap().numerator,
                    a.rate(Metric::Stuck).unwrap().denominator
                ),
                (stuck_k, stuck_n)
            );
            let flagged = mine.iter().filter(|r| r.metrics.replaced_actions > 0).count() as u64;
            assert_eq!(a.rate(Metric::Flagged).unwrap().numerator, flagged);
            // The Waymax route metrics: null scenes leave the denominator.
            let ww_n = mine.iter().filter(|r| r.metrics.sdc_wrongway.is_some()).count() as u64;
            let ww_k = mine.iter().filter(|r| r.metrics.sdc_wrongway == Some(true)).count() as u64;
            assert_eq!(
                (
                    a.rate(Metric::SdcWrongway).unwrap().numerator,
                    a.rate(Metric::SdcWrongway).unwrap().denominator
                ),
                (ww_k, ww_n)
            );
            assert_eq!((ww_k, ww_n), (1, 3), "{}", a.agent);
            let or_k = mine.iter().filter(|r| r.metrics.sdc_off_route == Some(true)).count() as u64;
            assert_eq!(a.rate(Metric::SdcOffRoute).unwrap().numerator, or_k);
            assert_eq!(a.rate(Metric::SdcOffRoute).unwrap().denominator, 3);
            assert_eq!(a.mean(Metric::SdcProgression).unwrap().n, 3);
            let ades: Vec<f64> = mine.iter().filter_map(|r| r.metrics.log_ade).collect();
            assert_eq!(a.mean(Metric::LogAde).unwrap().n, ades.len() as u64);
            if !ades.is_empty() {
                let mean = ades.iter().sum::<f64>() / ades.len() as f64;
                assert!((a.mean(Metric::LogAde).unwrap().mean.unwrap() - mean).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn summary_of_nothing_is_empty() {
        let s = SummaryTable::from_records(&[]).unwrap();
        assert!(s.agents.is_empty());
    }

    #[test]
    fn inconsistent_agent_keys_are_an_error() {
        let mut recs = records();
        recs[0].agent_index = 7;
        assert!(matches!(
            SummaryTable::from_records(&recs),
            Err(ReportError::Records(_))
        ));
    }

    #[test]
    fn relative_table_with_zero_baseline_is_na() {
        let s = SummaryTable::from_records(&records()).unwrap();
        // cimrl has no collisions in the fixture: relative to it is n/a.
        assert_eq!(s.agent("cimrl").unwrap().rate(Metric::Collision).unwrap().numerator, 0);
        let rel = s.relative("cimrl", &[Metric::Collision, Metric::Offroad]).unwrap();
        for row in &rel.rows {
            assert_eq!(row.values[0], None, "{row:?}");
        }
        let rel = s.relative("bc", &[Metric::Collision, Metric::Stuck]).unwrap();
        let bc = rel.rows.iter().find(|r| r.agent == "bc").unwrap();
        assert_eq!(bc.values, vec![Some(100.0), Some(100.0)]);
        let cimrl = rel.rows.iter().find(|r| r.agent == "cimrl").unwrap();
        assert_eq!(cimrl.values[0], Some(0.0));
        assert!(s.relative("nobody", &[Metric::Collision]).is_err());
        assert_eq!(relative_value(Some(1.0), Some(0.0)), None);
        assert_eq!(relative_value(Some(0.0), Some(0.0)), None);
        assert_eq!(relative_value(None, Some(1.0)), None);
        assert_eq!(relative_value(Some(0.5), Some(0.25)), Some(200.0));
    }
}
