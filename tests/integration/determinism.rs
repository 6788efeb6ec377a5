//! Same inputs give the same bytes at any thread count and across runs:
//! the hashes of every file a run writes are compared.

use harness_tests::{file_hash, load_repo_suite, run_into};

use harness::output::OUTPUT_FILES as OUTPUTS;

#[test]
fn thread_count_determinism() {
    let mut suite = load_repo_suite("quick.yaml");
    suite.export_steps = true;
    suite.sim.record_steps = true;
    let one = run_into(&suite, 1, "t1");
    let two = run_into(&suite, 2, "t2");
    let three = run_into(&suite, 3, "t3");
    let again = run_into(&suite, 2, "t2b");
    for f in OUTPUTS {
        let h1 = file_hash(&one.join(f));
        assert_eq!(h1, file_hash(&two.join(f)), "{f}: 1 vs 2 threads");
        assert_eq!(h1, file_hash(&three.join(f)), "{f}: 1 vs 3 threads");
        assert_eq!(h1, file_hash(&again.join(f)), "{f}: run vs rerun");
    }
}

#[test]
fn seed_changes_the_corpus() {
    let a = load_repo_suite("quick.yaml");
    let b = harness::load_suite(
        &harness_tests::repo_root().join("suites/quick.yaml"),
        &harness::Overrides {
            seed: Some(a.seed + 1),
            ..Default::default()
        },
    )
    .unwrap();
    let da = run_into(&a, 2, "seed-a");
    let db = run_into(&b, 2, "seed-b");
    assert_ne!(file_hash(&da.join("episodes.csv")), file_hash(&db.join("episodes.csv")));
}
