//! CI gates: checks of a suite's summary against fixed thresholds, other
//! agents, or a stored summary JSON, each giving a pass/fail result with a
//! one-line message that names the gate, plus a JUnit XML rendering so CI
//! systems show one test case per gate. Evaluation never panics: a missing
//! agent, an undefined value or an unreadable baseline file is a failed gate
//! with a message saying so.
//!
//! `observed` and `threshold` are in the metric's own units (fractions for
//! rates, m for log ADE/FDE); messages show rates in %.

use crate::error::Result;
use crate::render::{SummaryJson, round_json};
use crate::spec::{GateCheck, GateSpec};
use crate::summary::{Metric, MetricKind, SummaryTable};

/// The outcome of one gate.
#[derive(Clone, Debug, PartialEq)]
pub struct GateResult {
    /// The gate's name ([`GateSpec::display_name`]).
    pub name: String,
    pub passed: bool,
    /// The agent's value, when defined.
    pub observed: Option<f64>,
    /// The bound the value was compared with (max, min, the other agent's
    /// value, or baseline +- max_increase), when defined.
    pub threshold: Option<f64>,
    /// One line, e.g. `gate "cv-collision" failed: collision of constant_velocity = 31.2% > max 25.0%`.
    pub message: String,
}

/// Slack for comparing a value with a stored (rounded) baseline.
const BASELINE_EPS: f64 = 1e-9;

fn fmt_value(metric: Metric, v: f64, decimals: usize) -> String {
    match metric.kind() {
        MetricKind::Rate => format!("{:.*}%", decimals, v * 100.0),
        MetricKind::Mean => match metric.unit() {
            Some(u) => format!("{:.*} {u}", decimals + 2, v),
            None => format!("{:.*}", decimals + 2, v),
        },
    }
}

/// Formats two values with the fewest decimals (1..=4) that tell them apart.
fn fmt_pair(metric: Metric, a: f64, b: f64) -> (String, String) {
    let mut d = 1;
    loop {
        let (x, y) = (fmt_value(metric, a, d), fmt_value(metric, b, d));
        if x != y || d >= 4 || a == b {
            return (x, y);
        }
        d += 1;
    }
}

fn fmt_delta(metric: Metric, v: f64) -> String {
    match metric.kind() {
        MetricKind::Rate => format!("{:.1} points", v * 100.0),
        MetricKind::Mean => fmt_value(metric, v, 1),
    }
}

fn evaluate_one(summary: &SummaryTable, gate: &GateSpec, load: &dyn Fn(&str) -> Result<SummaryJson>) -> GateResult {
    let name = gate.display_name();
    let metric = gate.metric;
    let result = |passed: bool, observed: Option<f64>, threshold: Option<f64>, detail: String| GateResult {
        message: format!("gate \"{name}\" {}: {detail}", if passed { "passed" } else { "failed" }),
        name: name.clone(),
        passed,
        observed,
        threshold,
    };
    let what = format!("{metric} of {}", gate.agent);
    let Some(agent) = summary.agent(&gate.agent) else {
        return result(
            false,
            None,
            None,
            format!("agent {:?} is not in the summary", gate.agent),
        );
    };
    let Some(obs) = agent.value(metric) else {
        return result(
            false,
            None,
            None,
            format!("{what} is undefined (no episodes with a value)"),
        );
    };
    match &gate.check {
        GateCheck::Max(max) => {
            let passed = obs <= *max;
            let (o, t) = fmt_pair(metric, obs, *max);
            result(
                passed,
                Some(obs),
                Some(*max),
                format!("{what} = {o} {} max {t}", if passed { "<=" } else { ">" }),
            )
        }
        GateCheck::Min(min) => {
            let passed = obs >= *min;
            let (o, t) = fmt_pair(metric, obs, *min);
            result(
                passed,
                Some(obs),
                Some(*min),
                format!("{what} = {o} {} min {t}", if passed { ">=" } else { "<" }),
            )
        }
        GateCheck::BelowAgent(other) => {
            let Some(other_summary) = summary.agent(other) else {
                return result(false, Some(obs), None, format!("agent {other:?} is not in the summary"));
            };
            let Some(theirs) = other_summary.value(metric) else {
                return result(false, Some(obs), None, format!("{metric} of {other} is undefined"));
            };
            // A replicated row on either side decides on the paired
            // bootstrap interval of the difference over runs and scenes.
            let replicated = summary.replicates_of(&gate.agent) > 1 || summary.replicates_of(other) > 1;
            if replicated && let (Some(x), Some(y)) = (summary.cells.row(&gate.agent), summary.cells.row(other)) {
                let c = crate::replicates::compare(x, y, metric, 1.0, crate::replicates::Relation::Better);
                let passed = c.interval.is_some_and(|i| i.hi < 0.0);
                let (o, t) = fmt_pair(metric, obs, theirs);
                let ci = c.interval.map_or("n/a".to_string(), |i| {
                    let (lo, hi) = fmt_pair(metric, i.lo, i.hi);
                    format!("[{lo}, {hi}]")
                });
                return result(
                    passed,
                    Some(obs),
                    Some(theirs),
                    format!(
                        "{what} = {o} vs {other} {t} over runs: paired 95% interval of the difference {ci} {} 0 (held at {} of {} runs)",
                        if passed { "below" } else { "not below" },
                        c.held_at,
                        c.replicates
                    ),
                );
            }
            let passed = obs < theirs;
            let (o, t) = fmt_pair(metric, obs, theirs);
            let op = if passed { "<" } else { ">=" };
            result(
                passed,
                Some(obs),
                Some(theirs),
                format!("{what} = {o} {op} {other} {t}"),
            )
        }
        GateCheck::Baseline { file, max_increase } => {
            let baseline = match load(file) {
                Ok(b) => b,
                Err(e) => return result(false, Some(obs), None, format!("cannot load baseline {file:?}: {e}")),
            };
            let Some(base) = baseline.value(&gate.agent, metric) else {
                return result(false, Some(obs), None, format!("baseline {file:?} has no {what}"));
            };
            // Compare at the stored precision so a summary equal to its own
            // baseline always passes.
            let obs_r = round_json(obs).unwrap_or(obs);
            let (limit, passed, op_ok, op_bad, sign) = if metric.higher_is_better() {
                let limit = base - max_increase;
                (limit, obs_r >= limit - BASELINE_EPS, ">=", "<", "-")
            } else {
                let limit = base + max_increase;
                (limit, obs_r <= limit + BASELINE_EPS, "<=", ">", "+")
            };
            let (o, l) = fmt_pair(metric, obs, limit);
            let (_, b) = fmt_pair(metric, obs, base);
            let op = if passed { op_ok } else { op_bad };
            let detail = format!(
                "{what} = {o} {op} baseline {b} {sign} {} = {l} ({file})",
                fmt_delta(metric, *max_increase)
            );
            result(passed, Some(obs), Some(limit), detail)
        }
    }
}

/// Evaluate every gate against the summary, in order. `load_baseline` maps a
/// gate's `baseline_file` to a stored summary (e.g.
/// `|p| load_summary_json(suite_dir.join(p))`); it is called once per
/// baseline gate.
pub fn evaluate_gates(
    summary: &SummaryTable,
    gates: &[GateSpec],
    load_baseline: impl Fn(&str) -> Result<SummaryJson>,
) -> Vec<GateResult> {
    gates.iter().map(|g| evaluate_one(summary, g, &load_baseline)).collect()
}

/// True when every gate passed.
pub fn all_passed(results: &[GateResult]) -> bool {
    results.iter().all(|r| r.passed)
}

/// Escape text for XML attributes and content; characters XML 1.0 cannot
/// hold become U+FFFD.
pub fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\n' => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' => out.push_str("&#9;"),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

/// A JUnit XML `<testsuite>` with one `<testcase>` per gate (classname
/// `<suite>.gates`), a `<failure>` on each failed gate and the message as
/// `<system-out>` on passed ones. Deterministic: no timestamps or durations.
pub fn junit_xml(suite_name: &str, results: &[GateResult]) -> String {
    let failures = results.iter().filter(|r| !r.passed).count();
    let suite = xml_escape(suite_name);
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str(&format!(
        "<testsuite name=\"{suite}\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" skipped=\"0\">\n",
        results.len()
    ));
    for r in results {
        let name = xml_escape(&r.name);
        let msg = xml_escape(&r.message);
        out.push_str(&format!("  <testcase classname=\"{suite}.gates\" name=\"{name}\">\n"));
        if r.passed {
            out.push_str(&format!("    <system-out>{msg}</system-out>\n"));
        } else {
            out.push_str(&format!(
                "    <failure message=\"{msg}\" type=\"gate\">{msg}</failure>\n"
            ));
        }
        out.push_str("  </testcase>\n");
    }
    out.push_str("</testsuite>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ReportError;
    use crate::fixtures::records;
    use crate::render::{StatJson, summary_json};

    fn summary() -> SummaryTable {
        SummaryTable::from_records(&records()).unwrap()
    }

    fn gate(yaml_like_json: &str) -> GateSpec {
        serde_json::from_str(yaml_like_json).unwrap()
    }

    fn no_baseline(_: &str) -> Result<SummaryJson> {
        Err(ReportError::Records("no baselines in this test".into()))
    }

    #[test]
    fn max_min_below_pass_and_fail() {
        let s = summary();
        // constant_velocity: 2 collisions of 4 episodes in the fixture.
        assert_eq!(
            s.agent("constant_velocity")
                .unwrap()
                .rate(Metric::Collision)
                .unwrap()
                .value,
            Some(0.5)
        );
        let gates = vec![
            gate(r#"{"name":"cv-collision","agent":"constant_velocity","metric":"collision","max":0.25}"#),
            gate(r#"{"name":"cv-collision-loose","agent":"constant_velocity","metric":"collision","max":0.5}"#),
            gate(r#"{"agent":"cimrl","metric":"progress_ratio","min":0.8}"#),
            gate(r#"{"agent":"bc","metric":"progress_ratio","min":0.99}"#),
            gate(r#"{"agent":"cimrl","metric":"collision","below_agent":"bc"}"#),
            gate(r#"{"agent":"bc","metric":"collision","below_agent":"cimrl"}"#),
            gate(r#"{"agent":"ghost","metric":"collision","max":0.5}"#),
        ];
        let r = evaluate_gates(&s, &gates, no_baseline);
        let passed: Vec<bool> = r.iter().map(|g| g.passed).collect();
        assert_eq!(passed, vec![false, true, true, false, true, false, false], "{r:#?}");
        assert_eq!(
            r[0].message,
            "gate \"cv-collision\" failed: collision of constant_velocity = 50.0% > max 25.0%"
        );
        assert_eq!(
            r[1].message,
            "gate \"cv-collision-loose\" passed: collision of constant_velocity = 50.0% <= max 50.0%"
        );
        assert_eq!(r[0].observed, Some(0.5));
        assert_eq!(r[0].threshold, Some(0.25));
        assert!(
            r[4].message.contains("collision of cimrl = 0.0% < bc 25.0%"),
            "{}",
            r[4].message
        );
        assert!(r[6].message.contains("\"ghost\" is not in the summary"));
        for g in &r {
            assert!(g.message.starts_with(&format!("gate \"{}\" ", g.name)));
        }
    }

    #[test]
    fn undefined_value_fails() {
        let mut recs = records();
        for r in recs.iter_mut().filter(|r| r.agent == "constant_velocity") {
            r.metrics.stuck = None;
        }
        let s = SummaryTable::from_records(&recs).unwrap();
        assert_eq!(
            s.agent("constant_velocity")
                .unwrap()
                .rate(Metric::Stuck)
                .unwrap()
                .denominator,
            0
        );
        let r = evaluate_gates(
            &s,
            &[gate(r#"{"agent":"constant_velocity","metric":"stuck","max":1.0}"#)],
            no_baseline,
        );
        assert!(!r[0].passed);
        assert!(r[0].message.contains("undefined"), "{}", r[0].message);
    }

    #[test]
    fn baseline_round_trip() {
        let s = summary();
        let text = summary_json(&s).unwrap();
        let load = |path: &str| {
            assert_eq!(path, "baselines/smoke.json");
            SummaryJson::parse(&text, None)
        };
        // Every metric of every agent is within 0 of itself.
        let mut gates = Vec::new();
        for a in &s.agents {
            for m in Metric::ALL {
                if a.value(m).is_some() {
                    gates.push(GateSpec {
                        name: Some(format!("{}-{m}", a.agent)),
                        agent: a.agent.clone(),
                        metric: m,
                        check: GateCheck::Baseline {
                            file: "baselines/smoke.json".into(),
                            max_increase: 0.0,
                        },
                    });
                }
            }
        }
        let r = evaluate_gates(&s, &gates, load);
        assert!(all_passed(&r), "{r:#?}");

        // A worse baseline comparison: bc's collision rate against a stored
        // lower value fails; progress_ratio is "worse" when lower.
        let mut stored = SummaryJson::parse(&text, None).unwrap();
        let bc = stored.agents.iter_mut().find(|a| a.agent == "bc").unwrap();
        if let StatJson::Rate(r) = bc.stat_mut(Metric::Collision) {
            r.value = Some(0.1);
        }
        if let StatJson::Mean(m) = bc.stat_mut(Metric::ProgressRatio) {
            m.mean = m.mean.map(|v| v + 0.5);
        }
        let load = |_: &str| Ok(stored.clone());
        let gates = vec![
            gate(r#"{"agent":"bc","metric":"collision","baseline_file":"b.json","max_increase":0.02}"#),
            gate(r#"{"agent":"bc","metric":"collision","baseline_file":"b.json","max_increase":0.2}"#),
            gate(r#"{"agent":"bc","metric":"progress_ratio","baseline_file":"b.json","max_increase":0.1}"#),
        ];
        let r = evaluate_gates(&s, &gates, load);
        assert_eq!(
            r.iter().map(|g| g.passed).collect::<Vec<_>>(),
            vec![false, true, false],
            "{r:#?}"
        );
        assert_eq!(
            r[0].message,
            "gate \"bc-collision-baseline\" failed: collision of bc = 25.0% > baseline 10.0% + 2.0 points = 12.0% (b.json)"
        );
        // Unloadable baseline: a failed gate, not a panic.
        let r = evaluate_gates(&s, &gates[..1], no_baseline);
        assert!(!r[0].passed && r[0].message.contains("cannot load baseline"));
    }

    #[test]
    fn junit_is_escaped_and_deterministic() {
        let results = vec![
            GateResult {
                name: "a<b>".into(),
                passed: false,
                observed: Some(0.5),
                threshold: Some(0.25),
                message: "gate \"a<b>\" failed: x & y\u{1}".into(),
            },
            GateResult {
                name: "ok".into(),
                passed: true,
                observed: None,
                threshold: None,
                message: "fine".into(),
            },
        ];
        let xml = junit_xml("smoke & co", &results);
        assert_eq!(xml, junit_xml("smoke & co", &results));
        let expected = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
<testsuite name=\"smoke &amp; co\" tests=\"2\" failures=\"1\" errors=\"0\" skipped=\"0\">\n  \
<testcase classname=\"smoke &amp; co.gates\" name=\"a&lt;b&gt;\">\n    \
<failure message=\"gate &quot;a&lt;b&gt;&quot; failed: x &amp; y\u{FFFD}\" type=\"gate\">gate &quot;a&lt;b&gt;&quot; failed: x &amp; y\u{FFFD}</failure>\n  \
</testcase>\n  \
<testcase classname=\"smoke &amp; co.gates\" name=\"ok\">\n    <system-out>fine</system-out>\n  </testcase>\n\
</testsuite>\n";
        assert_eq!(xml, expected);
    }

    #[test]
    fn gates_from_summary_snapshot() {
        let s = summary();
        let gates = vec![
            gate(r#"{"name":"cv-collision","agent":"constant_velocity","metric":"collision","max":0.25}"#),
            gate(r#"{"agent":"cimrl","metric":"log_ade","max":2.0}"#),
            gate(r#"{"agent":"cimrl","metric":"collision","below_agent":"bc"}"#),
        ];
        insta::assert_snapshot!("junit", junit_xml("smoke", &evaluate_gates(&s, &gates, no_baseline)));
    }
}
