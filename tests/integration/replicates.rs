//! Training replicates end to end: a suite row with `replicates: 3` runs
//! as three agents on the same scenes and episodes, its files carry a
//! `replicate` column and the statistics over runs, the bytes are the same
//! at one and two threads, and bad `replicates` / `seeds` values are
//! positioned errors. The learned rows are built in check mode (untrained
//! weights, one per replicate seed), so nothing trains here.

use harness::{BuildMode, Overrides, SuiteError, parse_suite};
use harness_tests::{file_hash, run_into};
use std::path::Path;

const SUITE: &str = "name: reps
seed: 5
scenarios:
  - kind: procedural
    count: 6
agents:
  - kind: constant_velocity
  - name: bc
    kind: bc_highest
    replicates: 3
    params: &bc
      train: { scenes: 4, seed: 7, model: { hidden: 16 } }
  - name: cimrl
    kind: cimrl
    replicates: 3
    params:
      train: { priors: bc_heuristic, bc: *bc }
tables:
  - { name: main, kind: summary, metrics: [collision, log_ade, stuck] }
  - name: axis
    kind: summary
    metrics: [collision, log_ade]
    tradeoff: { x: setting, points: { constant_velocity: 0.5, bc: 0.1, cimrl: 1.0 } }
  - name: claims
    kind: compare
    claims:
      - { x: cimrl, y: bc, metric: collision }
      - { x: bc, y: constant_velocity, metric: log_ade, relation: no_worse }
gates:
  - { agent: cimrl, metric: collision, below_agent: bc }
";

fn check_mode() -> Overrides {
    Overrides {
        mode: BuildMode::Check,
        ..Default::default()
    }
}

fn load(text: &str) -> Result<harness::Suite, SuiteError> {
    parse_suite(text, Path::new("reps.yaml"), &check_mode())
}

#[test]
fn replicated_rows_run_every_replicate_on_the_same_episodes_with_the_same_bytes_at_any_thread_count() {
    let suite = load(SUITE).unwrap();
    assert_eq!(suite.agent_names(), ["constant_velocity", "bc", "cimrl"]);
    assert_eq!(suite.agents.len(), 7, "1 + 3 + 3 runs");
    let one = run_into(&suite, 1, "reps1");
    let two = run_into(&suite, 2, "reps2");
    // Every file the run writes (it exports no steps).
    for f in harness::output::OUTPUT_FILES.iter().filter(|f| **f != "steps.parquet") {
        assert_eq!(file_hash(&one.join(f)), file_hash(&two.join(f)), "{f}: 1 vs 2 threads");
    }
    // The trade-off table: one plot per metric (same bytes at 1 and 2
    // threads) and its rows in x order in the report.
    for f in ["tradeoff-axis-collision.png", "tradeoff-axis-log_ade.png"] {
        assert_eq!(file_hash(&one.join(f)), file_hash(&two.join(f)), "{f}: 1 vs 2 threads");
    }
    let md = std::fs::read_to_string(one.join("report.md")).unwrap();
    let at = md.find("## Trade-off: axis").expect("the trade-off section");
    let section = &md[at..];
    let (b, c, cv) = (
        section.find("| 0.1 | bc |").unwrap(),
        section.find("| 0.5 | constant_velocity |").unwrap(),
        section.find("| 1 | cimrl |").unwrap(),
    );
    assert!(b < c && c < cv, "{section}");
    let csv = std::fs::read_to_string(one.join("episodes.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(&header[..3], ["agent", "agent_index", "replicate"]);
    // Every replicate of bc has every (scene, episode) once.
    for k in 0..3 {
        let rows = csv.lines().filter(|l| l.starts_with(&format!("bc,1,{k},"))).count();
        assert_eq!(rows, 6, "bc replicate {k}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("summary.json")).unwrap()).unwrap();
    let agents = json["agents"].as_array().unwrap();
    assert_eq!(agents.len(), 3, "one summary row per suite row");
    let bc = &agents[1];
    assert_eq!(bc["replicates"], 3);
    assert_eq!(bc["episodes"], 18);
    let reps = &bc["log_ade"]["replicates"];
    let values: Vec<f64> = reps["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(values.len(), 3);
    // Untrained weights of three seeds drive three different ways.
    assert!(values[0] != values[1] || values[1] != values[2], "{values:?}");
    let mean = values.iter().sum::<f64>() / 3.0;
    assert!((reps["mean"].as_f64().unwrap() - mean).abs() < 1e-6);
    assert!(
        (bc["log_ade"]["mean"].as_f64().unwrap() - mean).abs() < 1e-6,
        "the row's value is the mean over runs"
    );
    assert!(reps["lo"].as_f64().unwrap() <= mean && mean <= reps["hi"].as_f64().unwrap());
    assert!(
        agents[0].get("replicates").is_none(),
        "an unreplicated row has no replicate fields"
    );
    assert!(json["bootstrap"]["method"].as_str().unwrap().contains("bootstrap"));
    assert_eq!(json["bootstrap"]["samples"], 2000);
    let claims = json["claims"].as_array().unwrap();
    assert_eq!(claims.len(), 2);
    assert_eq!(claims[0]["replicates"], 3);
    let md = std::fs::read_to_string(one.join("report.md")).unwrap();
    assert!(md.contains("over 3 runs"), "{md}");
    assert!(md.contains("main: per training run"), "{md}");
    assert!(md.contains("| claims") || md.contains("claims"), "{md}");
    assert!(md.contains("Runs held") && md.contains("P(X better)"), "{md}");
    assert!(md.contains("paired 95% interval"), "{md}");
}

#[test]
fn merge_reads_the_replicate_column_back() {
    let suite = load(SUITE).unwrap();
    let out = run_into(&suite, 2, "reps-merge");
    let records = harness_reports::records_from_parquet(&out.join("episodes.parquet"), None).expect("read back");
    let mut reps: Vec<(u32, u32)> = records.iter().map(|r| (r.agent_index, r.replicate)).collect();
    reps.dedup();
    assert_eq!(reps, [(0, 0), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1), (2, 2)]);
}

#[test]
fn a_suite_without_replicates_writes_no_replicate_column() {
    let text = SUITE
        .replace("    replicates: 3\n", "")
        .replace("gates:\n  - { agent: cimrl, metric: collision, below_agent: bc }\n", "");
    let suite = load(&text).unwrap();
    assert_eq!(suite.agents.len(), 3);
    let out = run_into(&suite, 2, "reps-none");
    let csv = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    assert!(csv.starts_with("agent,agent_index,scenario_index"), "{}", &csv[..60]);
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(json.get("bootstrap").is_none(), "{text}");
    for a in json["agents"].as_array().unwrap() {
        assert!(a.get("replicates").is_none(), "{a}");
        assert!(a["collision"].get("replicates").is_none(), "{a}");
    }
    // Claims still decide, over the one run each row has.
    assert_eq!(json["claims"][0]["replicates"], 1);
}

fn err(text: &str) -> SuiteError {
    match load(text) {
        Ok(_) => panic!("suite should not resolve:\n{text}"),
        Err(e) => e,
    }
}

fn line_of(e: &SuiteError) -> u64 {
    match e {
        SuiteError::At { line, .. } => *line,
        other => panic!("expected a positioned error, got: {other}"),
    }
}

#[test]
fn bad_replicates_and_seeds_are_positioned_errors() {
    let first = "    replicates: 3\n    params: &bc\n";
    for (bad, needle) in [
        ("    replicates: 0\n", "1..=64"),
        ("    replicates: -2\n", "1..=64"),
        ("    replicates: 65\n", "1..=64"),
        (
            "    replicates: 2\n    seeds: [1, 2, 3]\n",
            "`replicates` is 2 but `seeds` lists 3",
        ),
        ("    replicates: 3\n    seeds: [1, 2, 1]\n", "lists 1 twice"),
        ("    seeds: []\n", "`seeds` must list"),
        ("    replicates: 3\n    replicats: 3\n", "replicats"),
    ] {
        let text = SUITE.replacen(first, &format!("{bad}    params: &bc\n"), 1);
        let e = err(&text);
        assert!(e.to_string().contains(needle), "{bad:?}: {e}");
        assert!((9..=11).contains(&line_of(&e)), "{bad:?}: {e}");
    }
    // Only learned kinds train, so only they have replicates.
    let e = err(&SUITE.replace(
        "  - kind: constant_velocity\n",
        "  - kind: constant_velocity\n    replicates: 2\n",
    ));
    assert!(e.to_string().contains("for learned kinds"), "{e}");
    assert_eq!(line_of(&e), 8, "{e}");
    // One explicit checkpoint file cannot hold several runs.
    let e = err(&SUITE.replace(
        "      train: { scenes: 4, seed: 7, model: { hidden: 16 } }\n",
        "      train: { scenes: 4, seed: 7, model: { hidden: 16 } }\n      checkpoint: bc.bpk\n",
    ));
    assert!(e.to_string().contains("needs cached checkpoints"), "{e}");
}

#[test]
fn named_seeds_set_each_replicates_training_seed() {
    let text = SUITE.replacen("    replicates: 3\n", "    seeds: [7, 8]\n", 1);
    let suite = load(&text).unwrap();
    let bc: Vec<_> = suite.agents.iter().filter(|a| a.name == "bc").collect();
    assert_eq!(bc.len(), 2);
    assert_eq!((bc[0].replicate, bc[1].replicate, bc[1].replicates), (0, 1, 2));
}

#[test]
fn sharded_replicated_runs_merge_into_the_plain_runs_bytes() {
    use harness::shard::merge_shards;
    let dir = harness_tests::temp_dir("reps-shards");
    let path = dir.join("reps.yaml");
    std::fs::write(&path, format!("{SUITE}output: {{ steps: true }}\n")).unwrap();
    let suite = harness::load_suite(&path, &check_mode()).unwrap();
    let plain = run_into(&suite, 2, "reps-plain");
    let shards = harness_tests::shard_dirs(&suite, 3, "reps-shard");
    let merged = merge_shards(&shards, &check_mode()).unwrap();
    let out = harness_tests::temp_dir("reps-merged");
    harness::write_outputs(&merged.suite, &merged.records, &out).unwrap();
    for f in harness::output::OUTPUT_FILES {
        assert_eq!(
            file_hash(&plain.join(f)),
            file_hash(&out.join(f)),
            "{f}: merged vs plain"
        );
    }
}
