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
