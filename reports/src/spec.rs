//! The report and gate specs a suite YAML embeds: which tables to print (and
//! beside which of the paper's tables), and which CI gates must hold. Plain
//! serde structs with `deny_unknown_fields`, so a typo in a suite fails at
//! load time with the YAML location; [`TableSpec::validate`] and
//! [`GateSpec::validate`] then resolve agent names, paper rows and thresholds
//! against the suite before anything runs.
//!
//! Units: gate thresholds on rate metrics are **fractions in [0, 1]**
//! (`max: 0.25` means 25%), the same unit as the summary JSON; values above 1
//! are rejected so a percent written by mistake is caught. `max_increase` on
//! a rate is also a fraction (0.02 = 2 percentage points). Thresholds on mean
//! metrics are in the metric's unit (m for log_ade/log_fde, unitless for
//! progress_ratio).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::paper::PaperTable;
use crate::replicates::Relation;
use crate::summary::{Metric, MetricKind};

/// Spec problems, each naming the table or gate at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    #[error("unknown metric {name:?}; valid metrics: {valid}")]
    UnknownMetric { name: String, valid: String },
    #[error("{context}: unknown agent {agent:?}; suite agents: {valid}")]
    UnknownAgent {
        context: String,
        agent: String,
        valid: String,
    },
    #[error("table {table:?}: kind relative needs a baseline agent")]
    MissingBaseline { table: String },
    #[error("table {table:?}: unknown paper row {row:?} for agent {agent:?}; rows of the {paper} table: {valid}")]
    UnknownPaperRow {
        table: String,
        agent: String,
        row: String,
        paper: String,
        valid: String,
    },
    #[error("table {table:?}: {message}")]
    Table { table: String, message: String },
    #[error("gate {gate:?}: {message}")]
    Gate { gate: String, message: String },
}

/// What a table shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TableKind {
    /// Absolute values: rates in % with Wilson intervals, means with CIs.
    Summary,
    /// Each agent's value / the baseline agent's value x 100.
    Relative,
    /// Claims about pairs of rows (`claims:`), decided on the paired
    /// bootstrap interval over replicates and scenes, with how many
    /// replicates held each on their own and the probability of improvement.
    Compare,
}

/// One claim of a `kind: compare` table: "`x` is better than `y` on
/// `metric`" (better = lower, or higher where the metric is), optionally
/// against `factor` x `y`, or "no worse than" with `relation: no_worse`.
///
/// ```yaml
/// - { x: cimrl, y: bc-highest, metric: collision }
/// - { x: cimrl-bch, y: bc, metric: stuck, factor: 0.5 }
/// - { x: cimrl-bch, y: heuristic-best, metric: stuck, relation: no_worse }
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub x: String,
    pub y: String,
    pub metric: Metric,
    #[serde(default, skip_serializing_if = "is_better")]
    pub relation: Relation,
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub factor: f64,
}

fn is_better(r: &Relation) -> bool {
    *r == Relation::Better
}
fn one() -> f64 {
    1.0
}
fn is_one(v: &f64) -> bool {
    *v == 1.0
}

impl ClaimSpec {
    /// The claim in words: its name, else e.g. `cimrl collision below bc`.
    pub fn display_name(&self) -> String {
        if let Some(n) = &self.name {
            return n.clone();
        }
        let dir = match (self.relation, self.metric.higher_is_better()) {
            (Relation::Better, false) => "below",
            (Relation::Better, true) => "above",
            (Relation::NoWorse, false) => "no higher than",
            (Relation::NoWorse, true) => "no lower than",
        };
        let y = if self.factor == 1.0 {
            self.y.clone()
        } else {
            format!("{} x {}", self.factor, self.y)
        };
        format!("{} {} {dir} {y}", self.x, self.metric)
    }
}

/// One table of a suite's report.
///
/// ```yaml
/// name: waymax
/// kind: summary            # or relative
/// metrics: [log_ade, collision, offroad]   # empty/omitted: all (summary) or all rates (relative)
/// baseline: bc             # required for kind: relative
/// paper: waymax            # optional: waymax (summary) or inhouse (relative)
/// paper_rows:              # optional: our agent -> the paper's row
///   bc_highest: MTR (highest prob)
///   cimrl: CIMRL
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableSpec {
    pub name: String,
    pub kind: TableKind,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub metrics: Vec<Metric>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper: Option<PaperTable>,
    /// Our agent name -> the paper's row name (sorted for determinism).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub paper_rows: BTreeMap<String, String>,
    /// The claims of a `kind: compare` table.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub claims: Vec<ClaimSpec>,
    /// A summary table's rows placed on a numeric axis: the harness draws
    /// each of the table's metrics against it (`tradeoff-<table>.png`,
    /// replicate bands), e.g. collision and stuck against eps_risk.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tradeoff: Option<TradeoffSpec>,
}

/// The axis of a trade-off plot: its label and each row's position.
///
/// ```yaml
/// tradeoff: { x: eps_risk, points: { cimrl-eps-0.05: 0.05, cimrl-eps-0.1: 0.1 } }
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TradeoffSpec {
    pub x: String,
    /// Row name -> its x (sorted by name for determinism; drawn by x).
    pub points: BTreeMap<String, f64>,
}

fn unknown_agent(context: String, agent: &str, agents: &[String]) -> SpecError {
    SpecError::UnknownAgent {
        context,
        agent: agent.to_string(),
        valid: agents.join(", "),
    }
}

impl TableSpec {
    /// A summary table of every metric, without paper values.
    pub fn summary(name: impl Into<String>) -> Self {
        TableSpec {
            name: name.into(),
            kind: TableKind::Summary,
            metrics: Vec::new(),
            baseline: None,
            paper: None,
            paper_rows: BTreeMap::new(),
            claims: Vec::new(),
            tradeoff: None,
        }
    }

    /// The metrics shown: the listed ones, or the default for the kind
    /// (every metric for summary, every rate for relative).
    pub fn effective_metrics(&self) -> Vec<Metric> {
        if !self.metrics.is_empty() {
            return self.metrics.clone();
        }
        match self.kind {
            TableKind::Summary => Metric::ALL.to_vec(),
            TableKind::Relative => Metric::RATES.to_vec(),
            TableKind::Compare => {
                let mut ms: Vec<Metric> = self.claims.iter().map(|c| c.metric).collect();
                ms.sort();
                ms.dedup();
                ms
            }
        }
    }

    /// Check the spec against the suite's agent names: the baseline and
    /// paper_rows agents exist, paper rows exist in the chosen paper table,
    /// and the paper table matches the kind (waymax holds absolute values,
    /// inhouse relative ones).
    pub fn validate(&self, agents: &[String]) -> Result<(), SpecError> {
        let table = || self.name.clone();
        if self.name.trim().is_empty() {
            return Err(SpecError::Table {
                table: table(),
                message: "name must not be empty".into(),
            });
        }
        for (i, m) in self.metrics.iter().enumerate() {
            if self.metrics[..i].contains(m) {
                return Err(SpecError::Table {
                    table: table(),
                    message: format!("metric {m} listed twice"),
                });
            }
        }
        match (self.kind, self.claims.is_empty()) {
            (TableKind::Compare, true) => {
                return Err(SpecError::Table {
                    table: table(),
                    message: "kind: compare needs `claims:` (each {x, y, metric})".into(),
                });
            }
            (TableKind::Summary | TableKind::Relative, false) => {
                return Err(SpecError::Table {
                    table: table(),
                    message: "`claims` are only used by kind: compare".into(),
                });
            }
            _ => {}
        }
        if self.kind == TableKind::Compare && (!self.metrics.is_empty() || self.paper.is_some()) {
            return Err(SpecError::Table {
                table: table(),
                message: "kind: compare takes `claims` only (each names its metric), not `metrics` or `paper`".into(),
            });
        }
        for c in &self.claims {
            for agent in [&c.x, &c.y] {
                if !agents.contains(agent) {
                    return Err(unknown_agent(format!("table {:?} claim", self.name), agent, agents));
                }
            }
            if c.x == c.y {
                return Err(SpecError::Table {
                    table: table(),
                    message: format!("claim compares {} with itself", c.x),
                });
            }
            if !(c.factor.is_finite() && c.factor > 0.0) {
                return Err(SpecError::Table {
                    table: table(),
                    message: format!("claim factor must be a positive number, got {}", c.factor),
                });
            }
        }
        match (self.kind, &self.baseline) {
            (TableKind::Relative, None) => return Err(SpecError::MissingBaseline { table: table() }),
            (TableKind::Relative, Some(b)) if !agents.contains(b) => {
                return Err(unknown_agent(format!("table {:?} baseline", self.name), b, agents));
            }
            (TableKind::Summary | TableKind::Compare, Some(_)) => {
                return Err(SpecError::Table {
                    table: table(),
                    message: "baseline is only used by kind: relative".into(),
                });
            }
            _ => {}
        }
        match (self.kind, self.paper) {
            (TableKind::Summary, Some(PaperTable::Inhouse)) | (TableKind::Relative, Some(PaperTable::Waymax)) => {
                return Err(SpecError::Table {
                    table: table(),
                    message: "paper waymax goes with kind: summary and paper inhouse with kind: relative".into(),
                });
            }
            _ => {}
        }
        if !self.paper_rows.is_empty() && self.paper.is_none() {
            return Err(SpecError::Table {
                table: table(),
                message: "paper_rows given without paper".into(),
            });
        }
        if let Some(t) = &self.tradeoff {
            if self.kind != TableKind::Summary {
                return Err(SpecError::Table {
                    table: table(),
                    message: "`tradeoff` goes with kind: summary".into(),
                });
            }
            if t.points.len() < 2 || t.x.trim().is_empty() {
                return Err(SpecError::Table {
                    table: table(),
                    message: "`tradeoff` needs an `x` label and at least two `points` (row: value)".into(),
                });
            }
            for (agent, v) in &t.points {
                if !agents.contains(agent) {
                    return Err(unknown_agent(format!("table {:?} tradeoff", self.name), agent, agents));
                }
                if !v.is_finite() {
                    return Err(SpecError::Table {
                        table: table(),
                        message: format!("tradeoff point {agent} must be a finite number"),
                    });
                }
            }
        }
        if let Some(paper) = self.paper {
            for (agent, row) in &self.paper_rows {
                if !agents.contains(agent) {
                    return Err(unknown_agent(
                        format!("table {:?} paper_rows", self.name),
                        agent,
                        agents,
                    ));
                }
                if paper.row(row).is_none() {
                    return Err(SpecError::UnknownPaperRow {
                        table: table(),
                        agent: agent.clone(),
                        row: row.clone(),
                        paper: paper.name().to_string(),
                        valid: paper.rows().iter().map(|r| r.method).collect::<Vec<_>>().join(", "),
                    });
                }
            }
        }
        Ok(())
    }
}

/// The condition a gate checks.
#[derive(Clone, Debug, PartialEq)]
pub enum GateCheck {
    /// The agent's value is at most this.
    Max(f64),
    /// The agent's value is at least this.
    Min(f64),
    /// The agent's value is strictly below the other agent's.
    BelowAgent(String),
    /// The agent's value is no worse than in a stored summary JSON by more
    /// than `max_increase` ("worse" = higher, or lower for progress_ratio).
    Baseline { file: String, max_increase: f64 },
}

impl GateCheck {
    fn short(&self) -> &'static str {
        match self {
            GateCheck::Max(_) => "max",
            GateCheck::Min(_) => "min",
            GateCheck::BelowAgent(_) => "below",
            GateCheck::Baseline { .. } => "baseline",
        }
    }
}

/// One CI gate. YAML (exactly one of `max`, `min`, `below_agent`,
/// `baseline_file` + `max_increase`; `name` optional):
///
/// ```yaml
/// - { name: cv-collision, agent: constant_velocity, metric: collision, max: 0.25 }
/// - { agent: cimrl, metric: progress_ratio, min: 0.8 }
/// - { agent: cimrl, metric: collision, below_agent: bc }
/// - { agent: cimrl, metric: offroad, baseline_file: baselines/smoke.json, max_increase: 0.02 }
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawGateSpec", into = "RawGateSpec")]
pub struct GateSpec {
    pub name: Option<String>,
    pub agent: String,
    pub metric: Metric,
    pub check: GateCheck,
}

/// The YAML shape of a gate, before the one-condition check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGateSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    agent: String,
    metric: Metric,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    min: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    below_agent: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    baseline_file: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max_increase: Option<f64>,
}

impl TryFrom<RawGateSpec> for GateSpec {
    type Error = SpecError;

    fn try_from(raw: RawGateSpec) -> Result<Self, SpecError> {
        let label = raw
            .name
            .clone()
            .unwrap_or_else(|| format!("{}-{}", raw.agent, raw.metric));
        let err = |message: &str| SpecError::Gate {
            gate: label.clone(),
            message: message.to_string(),
        };
        let check = match (raw.max, raw.min, raw.below_agent, raw.baseline_file, raw.max_increase) {
            (Some(v), None, None, None, None) => GateCheck::Max(v),
            (None, Some(v), None, None, None) => GateCheck::Min(v),
            (None, None, Some(a), None, None) => GateCheck::BelowAgent(a),
            (None, None, None, Some(file), Some(max_increase)) => GateCheck::Baseline { file, max_increase },
            (None, None, None, Some(_), None) => return Err(err("baseline_file needs max_increase")),
            (None, None, None, None, Some(_)) => return Err(err("max_increase needs baseline_file")),
            (None, None, None, None, None) => {
                return Err(err("give one of max, min, below_agent or baseline_file + max_increase"));
            }
            _ => {
                return Err(err(
                    "give only one of max, min, below_agent or baseline_file + max_increase",
                ));
            }
        };
        let gate = GateSpec {
            name: raw.name,
            agent: raw.agent,
            metric: raw.metric,
            check,
        };
        gate.check_thresholds()?;
        Ok(gate)
    }
}

impl From<GateSpec> for RawGateSpec {
    fn from(g: GateSpec) -> Self {
        let mut raw = RawGateSpec {
            name: g.name,
            agent: g.agent,
            metric: g.metric,
            max: None,
            min: None,
            below_agent: None,
            baseline_file: None,
            max_increase: None,
        };
        match g.check {
            GateCheck::Max(v) => raw.max = Some(v),
            GateCheck::Min(v) => raw.min = Some(v),
            GateCheck::BelowAgent(a) => raw.below_agent = Some(a),
            GateCheck::Baseline { file, max_increase } => {
                raw.baseline_file = Some(file);
                raw.max_increase = Some(max_increase);
            }
        }
        raw
    }
}

impl GateSpec {
    /// The gate's name: the given one, or `<agent>-<metric>-<max|min|below|baseline>`.
    pub fn display_name(&self) -> String {
        self.name
            .clone()
            .unwrap_or_else(|| format!("{}-{}-{}", self.agent, self.metric, self.check.short()))
    }

    fn err(&self, message: String) -> SpecError {
        SpecError::Gate {
            gate: self.display_name(),
            message,
        }
    }

    fn check_thresholds(&self) -> Result<(), SpecError> {
        let rate = self.metric.kind() == MetricKind::Rate;
        match &self.check {
            GateCheck::Max(v) | GateCheck::Min(v) => {
                if !v.is_finite() {
                    return Err(self.err(format!("threshold {v} is not a finite number")));
                }
                if rate && !(0.0..=1.0).contains(v) {
                    return Err(self.err(format!(
                        "rate thresholds are fractions in [0, 1] (0.25 = 25%); got {v}{}",
                        if *v > 1.0 && *v <= 100.0 {
                            format!(", did you mean {}?", v / 100.0)
                        } else {
                            String::new()
                        }
                    )));
                }
            }
            GateCheck::Baseline { file, max_increase } => {
                if file.trim().is_empty() {
                    return Err(self.err("baseline_file must not be empty".into()));
                }
                if !max_increase.is_finite() || *max_increase < 0.0 {
                    return Err(self.err(format!("max_increase must be a finite number >= 0; got {max_increase}")));
                }
                if rate && *max_increase > 1.0 {
                    return Err(self.err(format!(
                        "max_increase on a rate is a fraction (0.02 = 2 points); got {max_increase}"
                    )));
                }
            }
            GateCheck::BelowAgent(other) => {
                if *other == self.agent {
                    return Err(self.err("below_agent names the gate's own agent".into()));
                }
            }
        }
        Ok(())
    }

    /// Check the gate against the suite's agent names (the agent and any
    /// below_agent must be suite agents) and its thresholds.
    pub fn validate(&self, agents: &[String]) -> Result<(), SpecError> {
        let context = format!("gate {:?}", self.display_name());
        if !agents.contains(&self.agent) {
            return Err(unknown_agent(context, &self.agent, agents));
        }
        if let GateCheck::BelowAgent(other) = &self.check
            && !agents.contains(other)
        {
            return Err(unknown_agent(format!("{context} below_agent"), other, agents));
        }
        self.check_thresholds()
    }
}

/// Validate a list of gates, also rejecting two gates with the same name.
pub fn validate_gates(gates: &[GateSpec], agents: &[String]) -> Result<(), SpecError> {
    for (i, g) in gates.iter().enumerate() {
        g.validate(agents)?;
        let name = g.display_name();
        if gates[..i].iter().any(|h| h.display_name() == name) {
            return Err(SpecError::Gate {
                gate: name,
                message: "two gates share this name".into(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agents() -> Vec<String> {
        ["constant_velocity", "bc", "cimrl"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    #[test]
    fn table_spec_json_shape_and_validation() {
        let spec: TableSpec = serde_json::from_str(
            r#"{"name":"waymax","kind":"summary","metrics":["log_ade","collision","offroad"],
                "paper":"waymax","paper_rows":{"bc":"MTR (highest prob)","cimrl":"CIMRL"}}"#,
        )
        .unwrap();
        assert_eq!(spec.metrics, vec![Metric::LogAde, Metric::Collision, Metric::Offroad]);
        spec.validate(&agents()).unwrap();

        let bad: Result<TableSpec, _> = serde_json::from_str(r#"{"name":"x","kind":"summary","metrcs":[]}"#);
        assert!(bad.unwrap_err().to_string().contains("metrcs"));
        let bad: Result<TableSpec, _> = serde_json::from_str(r#"{"name":"x","kind":"summary","metrics":["ade"]}"#);
        assert!(bad.unwrap_err().to_string().contains("valid metrics: log_ade"));

        let mut rel = TableSpec {
            kind: TableKind::Relative,
            paper: Some(PaperTable::Inhouse),
            ..spec.clone()
        };
        rel.paper_rows.clear();
        assert!(matches!(
            rel.validate(&agents()),
            Err(SpecError::MissingBaseline { .. })
        ));
        rel.baseline = Some("nobody".into());
        assert!(matches!(rel.validate(&agents()), Err(SpecError::UnknownAgent { .. })));
        rel.baseline = Some("bc".into());
        rel.validate(&agents()).unwrap();
        rel.paper_rows.insert("bc".into(), "MTR (sample)".into());
        let e = rel.validate(&agents()).unwrap_err().to_string();
        assert!(e.contains("CIMRL (BC+Heuristics)"), "{e}");

        let wrong_paper = TableSpec {
            paper: Some(PaperTable::Inhouse),
            ..spec.clone()
        };
        assert!(wrong_paper.validate(&agents()).is_err());

        // A trade-off axis: known rows, finite values, two points at least,
        // on a summary table only.
        let mut t = TableSpec {
            paper: None,
            paper_rows: BTreeMap::new(),
            tradeoff: Some(TradeoffSpec {
                x: "eps_risk".into(),
                points: [("bc".to_string(), 0.1), ("cimrl".to_string(), 0.2)].into(),
            }),
            ..spec
        };
        t.validate(&agents()).unwrap();
        let with = |f: &dyn Fn(&mut TableSpec)| {
            let mut u = t.clone();
            f(&mut u);
            u.validate(&agents()).unwrap_err().to_string()
        };
        assert!(
            with(&|u| {
                u.tradeoff.as_mut().unwrap().points.insert("nobody".into(), 0.3);
            })
            .contains("nobody")
        );
        assert!(
            with(&|u| {
                u.tradeoff.as_mut().unwrap().points.insert("bc".into(), f64::NAN);
            })
            .contains("finite")
        );
        assert!(
            with(&|u| {
                u.tradeoff.as_mut().unwrap().points.remove("bc");
            })
            .contains("at least two")
        );
        t.kind = TableKind::Relative;
        t.baseline = Some("bc".into());
        assert!(t.validate(&agents()).unwrap_err().to_string().contains("kind: summary"));
    }

    #[test]
    fn gate_shapes() {
        let gates: Vec<GateSpec> = serde_json::from_str(
            r#"[{"name":"cv-collision","agent":"constant_velocity","metric":"collision","max":0.25},
                {"agent":"cimrl","metric":"progress_ratio","min":0.8},
                {"agent":"cimrl","metric":"collision","below_agent":"bc"},
                {"agent":"cimrl","metric":"offroad","baseline_file":"b.json","max_increase":0.02}]"#,
        )
        .unwrap();
        assert_eq!(gates[0].check, GateCheck::Max(0.25));
        assert_eq!(gates[1].check, GateCheck::Min(0.8));
        assert_eq!(gates[2].check, GateCheck::BelowAgent("bc".into()));
        assert_eq!(
            gates[3].check,
            GateCheck::Baseline {
                file: "b.json".into(),
                max_increase: 0.02
            }
        );
        assert_eq!(gates[1].display_name(), "cimrl-progress_ratio-min");
        validate_gates(&gates, &agents()).unwrap();
        // Round trip through the raw shape.
        let text = serde_json::to_string(&gates).unwrap();
        let back: Vec<GateSpec> = serde_json::from_str(&text).unwrap();
        assert_eq!(back, gates);
    }

    #[test]
    fn yaml_shapes() {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Report {
            tables: Vec<TableSpec>,
            gates: Vec<GateSpec>,
        }
        let yaml = r#"
tables:
  - name: waymax
    kind: summary
    metrics: [log_ade, collision, offroad]
    paper: waymax
    paper_rows:
      bc: MTR (highest prob)
      cimrl: CIMRL
  - name: inhouse
    kind: relative
    metrics: [collision, stuck]
    baseline: bc
    paper: inhouse
    paper_rows: { bc: BC, cimrl: "CIMRL (BC+Heuristics)" }
gates:
  - { name: cv-collision, agent: constant_velocity, metric: collision, max: 0.25 }
  - { agent: cimrl, metric: progress_ratio, min: 0.8 }
  - { agent: cimrl, metric: collision, below_agent: bc }
  - { agent: cimrl, metric: offroad, baseline_file: baselines/smoke.json, max_increase: 0.02 }
"#;
        let r: Report = serde_saphyr::from_str(yaml).unwrap();
        for t in &r.tables {
            t.validate(&agents()).unwrap();
        }
        validate_gates(&r.gates, &agents()).unwrap();
        assert_eq!(r.tables[1].paper_rows["cimrl"], "CIMRL (BC+Heuristics)");
        assert_eq!(
            r.gates[3].check,
            GateCheck::Baseline {
                file: "baselines/smoke.json".into(),
                max_increase: 0.02
            }
        );

        let bad = "- { agent: bc, metric: collision, max: 25 }\n";
        let e = serde_saphyr::from_str::<Vec<GateSpec>>(bad).unwrap_err().to_string();
        assert!(e.contains("did you mean 0.25"), "{e}");
        let bad = "name: x\nkind: summary\nmetric: [collision]\n";
        let e = serde_saphyr::from_str::<TableSpec>(bad).unwrap_err().to_string();
        assert!(e.contains("metric"), "{e}");
        let bad = "name: x\nkind: sumary\n";
        assert!(serde_saphyr::from_str::<TableSpec>(bad).is_err());
    }

    #[test]
    fn gate_errors() {
        let parse = |s: &str| serde_json::from_str::<GateSpec>(s).map_err(|e| e.to_string());
        let e = parse(r#"{"agent":"bc","metric":"collision"}"#).unwrap_err();
        assert!(e.contains("give one of"), "{e}");
        let e = parse(r#"{"agent":"bc","metric":"collision","max":0.2,"min":0.1}"#).unwrap_err();
        assert!(e.contains("only one"), "{e}");
        let e = parse(r#"{"agent":"bc","metric":"collision","max":25}"#).unwrap_err();
        assert!(e.contains("did you mean 0.25"), "{e}");
        let e = parse(r#"{"agent":"bc","metric":"collision","baseline_file":"x.json"}"#).unwrap_err();
        assert!(e.contains("needs max_increase"), "{e}");
        let e = parse(r#"{"agent":"bc","metric":"collision","max":0.2,"maximum":1}"#).unwrap_err();
        assert!(e.contains("maximum"), "{e}");
        // Means are not limited to [0, 1].
        parse(r#"{"agent":"bc","metric":"log_ade","max":25}"#).unwrap();

        let g = parse(r#"{"agent":"bc","metric":"collision","below_agent":"nobody"}"#).unwrap();
        assert!(matches!(g.validate(&agents()), Err(SpecError::UnknownAgent { .. })));
        let g = parse(r#"{"agent":"ghost","metric":"collision","max":0.1}"#).unwrap();
        assert!(g.validate(&agents()).unwrap_err().to_string().contains("ghost"));
        let twice = vec![
            parse(r#"{"name":"a","agent":"bc","metric":"collision","max":0.1}"#).unwrap(),
            parse(r#"{"name":"a","agent":"bc","metric":"offroad","max":0.1}"#).unwrap(),
        ];
        assert!(validate_gates(&twice, &agents()).is_err());
    }

    #[test]
    fn compare_tables_take_claims_about_real_rows_only() {
        let agents = vec!["bc".to_string(), "cimrl".to_string()];
        let table = |v: serde_json::Value| -> TableSpec { serde_json::from_value(v).unwrap() };
        let ok = table(serde_json::json!({"name": "c", "kind": "compare",
            "claims": [{"x": "cimrl", "y": "bc", "metric": "collision"}]}));
        assert!(ok.validate(&agents).is_ok());
        assert_eq!(ok.effective_metrics(), vec![Metric::Collision]);
        assert_eq!(ok.claims[0].display_name(), "cimrl collision below bc");
        for (bad, needle) in [
            (serde_json::json!({"name": "c", "kind": "compare"}), "needs `claims:`"),
            (
                serde_json::json!({"name": "c", "kind": "summary",
                "claims": [{"x": "cimrl", "y": "bc", "metric": "collision"}]}),
                "only used by kind: compare",
            ),
            (
                serde_json::json!({"name": "c", "kind": "compare",
                "claims": [{"x": "cimrl", "y": "sac", "metric": "collision"}]}),
                "unknown agent \"sac\"",
            ),
            (
                serde_json::json!({"name": "c", "kind": "compare",
                "claims": [{"x": "bc", "y": "bc", "metric": "collision"}]}),
                "with itself",
            ),
            (
                serde_json::json!({"name": "c", "kind": "compare",
                "claims": [{"x": "cimrl", "y": "bc", "metric": "collision", "factor": 0}]}),
                "positive",
            ),
            (
                serde_json::json!({"name": "c", "kind": "compare", "metrics": ["stuck"],
                "claims": [{"x": "cimrl", "y": "bc", "metric": "collision"}]}),
                "claims` only",
            ),
        ] {
            let e = table(bad).validate(&agents).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
        // Unknown claim keys are parse errors.
        let typo: Result<TableSpec, _> = serde_json::from_value(serde_json::json!({"name": "c", "kind": "compare",
            "claims": [{"x": "cimrl", "y": "bc", "metric": "collision", "relaton": "better"}]}));
        assert!(typo.is_err());
    }
}
