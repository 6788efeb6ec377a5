//! Bad suites fail before anything runs, with the file, line and column of
//! the offending key or value, and never panic.

use harness::{Overrides, SuiteError, parse_suite};
use std::path::Path;

const GOOD: &str = "name: t
seed: 1
scenarios:
  - kind: procedural
    count: 2
agents:
  - kind: expert
  - kind: idm
    params:
      headway: 1.5
";

fn err(text: &str) -> SuiteError {
    match parse_suite(text, Path::new("bad.yaml"), &Overrides::default()) {
        Ok(_) => panic!("suite should not resolve:\n{text}"),
        Err(e) => e,
    }
}

fn position(e: &SuiteError) -> (u64, u64) {
    match e {
        SuiteError::At { line, column, .. } => (*line, *column),
        other => panic!("expected a positioned error, got: {other}"),
    }
}

#[test]
fn the_good_suite_resolves() {
    let s = parse_suite(GOOD, Path::new("good.yaml"), &Overrides::default()).unwrap();
    assert_eq!(s.agent_names(), vec!["expert", "idm"]);
    assert_eq!(s.num_scenes(), 2);
}

#[test]
fn unknown_top_level_key() {
    let e = err(&format!("{GOOD}agentz: []\n"));
    assert_eq!(position(&e).0, 11, "{e}");
    assert!(e.to_string().starts_with("bad.yaml:11:"), "{e}");
    assert!(e.to_string().contains("agentz"), "{e}");
}

#[test]
fn unknown_agent_kind_points_at_the_kind() {
    let e = err(&GOOD.replace("kind: expert", "kind: mtr"));
    assert_eq!(position(&e), (7, 11), "{e}");
    assert!(e.to_string().contains("unknown agent kind `mtr`"), "{e}");
    assert!(
        e.to_string().contains("heuristic_best") && e.to_string().contains("bc_highest"),
        "lists every kind: {e}"
    );
}

#[test]
fn of_two_bad_agents_built_at_once_the_first_in_the_file_is_reported() {
    // Agents build concurrently; the error must not depend on which
    // thread fails first. The idm (second) fails in its params, the
    // expert (first) in its kind.
    let text = GOOD
        .replace("kind: expert", "kind: mtr")
        .replace("headway: 1.5", "headwey: 1.5");
    for _ in 0..8 {
        let e = err(&text);
        assert_eq!(position(&e), (7, 11), "{e}");
        assert!(e.to_string().contains("unknown agent kind `mtr`"), "{e}");
    }
}

#[test]
fn unknown_agent_param_points_at_the_key() {
    let e = err(&GOOD.replace("headway: 1.5", "headwey: 1.5"));
    assert_eq!(position(&e), (10, 7), "{e}");
    assert!(e.to_string().contains("headwey"), "{e}");
}

#[test]
fn unknown_generator_param_points_at_the_key() {
    let text = GOOD.replace("    count: 2\n", "    count: 2\n    params:\n      lanez: 3\n");
    let e = err(&text);
    assert_eq!(position(&e), (7, 7), "{e}");
}

#[test]
fn bad_values() {
    let e = err(&GOOD.replace("count: 2", "count: 0"));
    assert_eq!(position(&e).0, 5, "{e}");
    let e = err(&GOOD.replace("count: 2", "count: -4"));
    assert_eq!(position(&e).0, 5, "{e}");
    let e = err(&GOOD.replace("count: 2", "count: many"));
    assert_eq!(position(&e).0, 5, "{e}");
    let e = err(&GOOD.replace("headway: 1.5", "headway: fast"));
    assert!(e.to_string().contains("bad.yaml:"), "{e}");
}

#[test]
fn malformed_yaml() {
    let e = err("name: t\nscenarios: [\n  - kind: procedural\n");
    assert!(e.to_string().starts_with("bad.yaml:"), "{e}");
    let e = err("");
    assert!(e.to_string().starts_with("bad.yaml"), "{e}");
    let e = err("name: [unclosed\n");
    assert!(e.to_string().starts_with("bad.yaml"), "{e}");
}

#[test]
fn tables_and_gates_name_real_agents_and_metrics() {
    let e = err(&format!(
        "{GOOD}gates:\n  - {{ agent: bc, metric: collision, max: 0.1 }}\n"
    ));
    assert!(e.to_string().contains("bc"), "{e}");
    let e = err(&format!(
        "{GOOD}tables:\n  - {{ name: x, kind: summary, metrics: [colision] }}\n"
    ));
    assert!(e.to_string().contains("colision"), "{e}");
    let e = err(&format!(
        "{GOOD}tables:\n  - {{ name: x, kind: relative, metrics: [collision] }}\n"
    ));
    assert!(e.to_string().contains("baseline"), "{e}");
}

#[test]
fn duplicate_agent_names() {
    let e = err(&GOOD.replace("kind: idm\n    params:\n      headway: 1.5\n", "kind: expert\n"));
    assert!(e.to_string().contains("used twice"), "{e}");
}

#[test]
fn grid_sweeps_expand_into_named_sources() {
    let text = GOOD.replace(
        "    count: 2\n",
        "    count: 2\n    sweep:\n      lanes: [2, 3]\n      density: [10, 20]\n",
    );
    let s = parse_suite(&text, Path::new("sweep.yaml"), &Overrides::default()).unwrap();
    let names: Vec<&str> = s.sources.iter().map(|x| x.name()).collect();
    assert_eq!(
        names,
        [
            "procedural[density=10,lanes=2]",
            "procedural[density=10,lanes=3]",
            "procedural[density=20,lanes=2]",
            "procedural[density=20,lanes=3]"
        ]
    );
    assert_eq!(s.num_scenes(), 8);
    let e = err(&GOOD.replace("    count: 2\n", "    count: 2\n    sweep:\n      lanes: []\n"));
    assert!(
        e.to_string().starts_with("bad.yaml:7:") && e.to_string().contains("lists no value"),
        "{e}"
    );
    let e = err(&GOOD.replace("    count: 2\n", "    count: 2\n    sweep:\n      lanez: [2]\n"));
    assert!(e.to_string().contains("lanez"), "{e}");
}

/// Every resolution error names the file, line and column: the errors
/// that used to name only the file (issue 12), each at the key or value
/// it is about.
#[test]
fn every_suite_error_has_a_line_and_column() {
    let table = "tables:\n  - { name: x, kind: relative, baseline: bc, metrics: [collision] }\n";
    let cases: Vec<(String, u64, &str)> = vec![
        (GOOD.replace("name: t", "name: \"\""), 1, "`name`"),
        (GOOD.replace("seed: 1", "seed: 1\nepisodes: 0"), 3, "`episodes`"),
        (
            GOOD.replace("seed: 1", "seed: 1\nsim: { action_repeat: 0 }"),
            3,
            "action_repeat",
        ),
        (
            GOOD.replace("seed: 1", "seed: 1\nsim: { action_repeat: 81 }"),
            3,
            "action_repeat",
        ),
        (
            "name: t\nscenarios: []\nagents:\n  - kind: expert\n".into(),
            2,
            "lists no source",
        ),
        (
            "name: t\nscenarios:\n  - { kind: procedural, count: 2 }\nagents: []\n".into(),
            4,
            "lists no agent",
        ),
        (
            GOOD.replace("    count: 2\n", "    count: 2\n  - kind: procedural\n    count: 3\n"),
            6,
            "used twice",
        ),
        (
            format!("{GOOD}gates:\n  - {{ agent: bc, metric: collision, max: 0.1 }}\n"),
            12,
            "bc",
        ),
        (
            format!("{GOOD}gates:\n  - {{ agent: idm, metric: collision, below_agent: cv }}\n"),
            12,
            "cv",
        ),
        (format!("{GOOD}{table}"), 12, "baseline"),
        (
            format!("{GOOD}tables:\n  - {{ name: x, kind: summary, metrics: [collision, collision] }}\n"),
            12,
            "twice",
        ),
        (
            format!("{GOOD}tables:\n  - {{ name: x, kind: relative, metrics: [collision] }}\n"),
            12,
            "baseline",
        ),
        (
            format!(
                "{GOOD}gates:\n  - {{ name: g, agent: idm, metric: collision, max: 0.1 }}\n  - {{ name: g, agent: expert, metric: collision, max: 0.1 }}\n"
            ),
            13,
            "two gates",
        ),
    ];
    for (text, line, needle) in cases {
        let e = err(&text);
        let (l, c) = position(&e);
        assert_eq!(l, line, "{e}\n---\n{text}");
        assert!(c >= 1, "{e}");
        assert!(e.to_string().starts_with(&format!("bad.yaml:{line}:")), "{e}");
        assert!(e.to_string().contains(needle), "{e} lacks {needle}");
    }
}

/// Suite, source and agent names become path segments of outputs
/// (out/<suite>/, mine's <source>.json, recordings/<agent>/): each must be
/// one safe file name, or the suite does not resolve.
#[test]
fn names_used_as_paths_must_be_single_safe_segments() {
    for bad in ["../../X", "/tmp/abs", "a/b", "..", ".", " ", "a\\\\b", "c:x"] {
        let e = err(&GOOD.replace("name: t", &format!("name: \"{bad}\"")));
        assert_eq!(position(&e).0, 1, "{bad}: {e}");
        assert!(e.to_string().contains("`name`"), "{e}");
    }
    let e = err(&GOOD.replace("  - kind: procedural\n", "  - name: ../up\n    kind: procedural\n"));
    assert_eq!(position(&e).0, 4, "{e}");
    assert!(e.to_string().contains("source `name`"), "{e}");
    let e = err(&GOOD.replace("  - kind: expert\n", "  - name: a/b\n    kind: expert\n"));
    assert_eq!(position(&e).0, 7, "{e}");
    assert!(e.to_string().contains("agent `name`"), "{e}");
    let e = err(&GOOD.replace("  - kind: expert\n", "  - name: \"\"\n    kind: expert\n"));
    assert!(e.to_string().contains("must not be empty"), "{e}");
}

/// IDM parameters are checked for their physical meaning: a negative
/// headway used to run (and change the results).
#[test]
fn idm_params_are_validated() {
    let e = err(&GOOD.replace("headway: 1.5", "headway: -5"));
    assert_eq!(position(&e), (10, 7), "{e}");
    assert!(e.to_string().contains("`headway`"), "{e}");
    for bad in [
        "max_accel: 0",
        "comfort_decel: -1",
        "desired_speed: -3",
        "min_gap: -0.5",
    ] {
        let e = err(&GOOD.replace("headway: 1.5", bad));
        assert!(e.to_string().contains(bad.split(':').next().unwrap()), "{bad}: {e}");
    }
    let e = err(&GOOD.replace("seed: 1", "seed: 1\nsim:\n  other_agents: { idm: { headway: -5 } }"));
    assert!(e.to_string().contains("headway"), "{e}");
    assert_eq!(position(&e).0, 4, "{e}");
}

/// Reliability item 19: a `baseline_file` that cannot be read made the run
/// finish and exit 1 (a failed gate, as for a regression); it is now a
/// positioned error before anything runs (exit 2), naming the file.
#[test]
fn an_unreadable_baseline_file_is_a_positioned_error_not_a_failed_gate() {
    let e = err(&format!(
        "{GOOD}gates:\n  - {{ agent: idm, metric: collision, baseline_file: no-such-baseline.json, max_increase: 0.02 }}\n"
    ));
    assert_eq!(position(&e).0, 12, "{e}");
    assert!(e.to_string().contains("no-such-baseline.json"), "{e}");
    assert!(e.to_string().contains("baseline_file"), "{e}");
}
