//! The quick suite, end to end: the table a new user sees, pinned as an
//! insta snapshot, and the claims the foundation must show (expert tracks
//! the log; constant velocity collides and leaves the road more often).

use harness_reports::Metric;
use harness_tests::{load_repo_suite, run_into};

#[test]
fn quick_suite_report_and_claims() {
    let suite = load_repo_suite("quick.yaml");
    let out = run_into(&suite, 2, "quick");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    insta::assert_snapshot!("quick_report", report);

    let records = harness::run_suite(
        &suite,
        &harness::RunOptions {
            threads: 2,
            progress: false,
            shard: None,
            cancel: None,
        },
    )
    .unwrap();
    let summary = harness_reports::SummaryTable::from_records(&records).unwrap();
    let v = |agent: &str, m: Metric| summary.agent(agent).and_then(|a| a.value(m)).unwrap();
    assert!(v("expert", Metric::LogAde) < 0.05);
    assert!(v("constant_velocity", Metric::Collision) > v("expert", Metric::Collision));
    assert!(v("constant_velocity", Metric::Offroad) > v("expert", Metric::Offroad));
    assert!(v("idm", Metric::Collision) < v("constant_velocity", Metric::Collision));
}

#[test]
fn every_repository_suite_resolves() {
    let data = harness_tests::repo_root().join("../shared/data");
    for entry in std::fs::read_dir(harness_tests::repo_root().join("suites")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            let text = std::fs::read_to_string(&path).unwrap();
            // The user's own WOMD copy is never here: that suite resolves on
            // a written WOMD tree in waymax_parity.rs instead.
            if text.contains("format: womd_tf_example") {
                eprintln!(
                    "notice: {} needs --data-root at a WOMD copy: resolved in waymax_parity",
                    path.display()
                );
                continue;
            }
            if text.contains("kind: log_replay") && !data.exists() {
                eprintln!(
                    "notice: {} reads ../shared/data, which is absent here: skipped",
                    path.display()
                );
                continue;
            }
            // Check-only: learned agents without a checkpoint are not trained here.
            let check = harness::Overrides {
                mode: harness::BuildMode::Check,
                ..harness::Overrides::default()
            };
            match harness::load_suite(&path, &check) {
                Ok(_) => {}
                // A suite over a model the user trains first (suites/
                // ppo-onnx.yaml reads examples/python/ppo.py's export under
                // out/, which git ignores) resolves once it is there; the
                // Python test of the example runs it.
                Err(e) if text.contains("../out/") && e.to_string().contains("cannot read ONNX model") => {
                    eprintln!("notice: {}: {e}: skipped until the model is exported", path.display());
                }
                Err(e) => panic!("{e}"),
            }
        }
    }
}
