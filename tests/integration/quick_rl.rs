//! The RL regression gate in the README test command: suites/quick-rl.yaml
//! trains (or loads from $HARNESS_CACHE) the BC prior and a short CIMRL
//! run, evaluates both on held-out procedural scenes and requires every
//! gate of the suite to pass — CIMRL must collide less than BC, and both
//! in-house CIMRL rows (over BC, over BC + heuristics) must be stuck less
//! often than the in-house BC. A failing
//! gate fails CI with the gate's own message and the table.

use harness_tests::{load_repo_suite, run_into};

#[test]
fn quick_rl_gates_pass() {
    let suite = load_repo_suite("quick-rl.yaml");
    let out = run_into(&suite, 2, "quick-rl");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let gates = std::fs::read_to_string(out.join("gates.xml")).unwrap();
    assert!(gates.contains("cimrl-collides-less-than-bc"), "{gates}");
    assert!(gates.contains("cimrl-heuristics-stuck-less-than-bc"), "{gates}");
    assert!(gates.contains("cimrl-bc-stuck-less-than-bc"), "{gates}");
    assert!(!gates.contains("<failure"), "quick-rl gates failed:\n{gates}\n{report}");
    eprintln!("{report}");
}
