//! Sharded runs merge into byte-identical outputs: N = 1, 3, 7 shards of the
//! quick suite (with per-step export) against the plain run, and merge
//! names missing, doubled or foreign shards.

use harness::shard::{Shard, merge_shards, write_shard};
use harness_tests::{file_hash, load_repo_suite, run_into, temp_dir};
use std::path::PathBuf;

use harness::output::OUTPUT_FILES as OUTPUTS;

fn shard_dirs(suite: &harness::Suite, n: u32, tag: &str) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let shard = Shard::new(k, n).unwrap();
            let opts = harness::RunOptions {
                threads: 2,
                progress: false,
                shard: Some(shard),
            };
            let records = harness::run_suite(suite, &opts).unwrap();
            let dir = temp_dir(&format!("{tag}-{k}-of-{n}"));
            write_shard(suite, shard, &records, &dir).unwrap();
            dir
        })
        .collect()
}

fn steps_suite() -> harness::Suite {
    let mut suite = load_repo_suite("quick.yaml");
    suite.export_steps = true;
    suite.sim.record_steps = true;
    suite
}

#[test]
fn merged_shards_are_byte_identical_to_the_plain_run() {
    let suite = steps_suite();
    let plain = run_into(&suite, 2, "plain");
    for n in [1u32, 3, 7] {
        let mut dirs = shard_dirs(&suite, n, "shard");
        // The merge must not depend on the order the shards are listed in.
        dirs.reverse();
        let merged = merge_shards(&dirs, &Default::default()).unwrap();
        let out = temp_dir(&format!("merged-{n}"));
        harness::write_outputs(&merged.suite, &merged.records, &out).unwrap();
        for f in OUTPUTS {
            assert_eq!(
                file_hash(&plain.join(f)),
                file_hash(&out.join(f)),
                "{f} with {n} shards"
            );
        }
    }
}

#[test]
fn merge_names_missing_doubled_and_foreign_shards() {
    let suite = steps_suite();
    let dirs = shard_dirs(&suite, 3, "check");
    let err = merge_shards(&dirs[..2], &Default::default()).err().unwrap().to_string();
    assert!(err.contains("missing shard(s) 2/3"), "{err}");
    let doubled = vec![dirs[0].clone(), dirs[1].clone(), dirs[1].clone()];
    let err = merge_shards(&doubled, &Default::default()).err().unwrap().to_string();
    assert!(err.contains("appears twice"), "{err}");
    let mut other = load_repo_suite("quick.yaml");
    other.seed += 1;
    let foreign = shard_dirs(&other, 3, "foreign");
    let mixed = vec![dirs[0].clone(), dirs[1].clone(), foreign[2].clone()];
    let err = merge_shards(&mixed, &Default::default()).err().unwrap().to_string();
    assert!(err.contains("suite hash"), "{err}");
}

#[test]
fn a_rerun_shard_replaces_a_lost_one() {
    let suite = steps_suite();
    let mut dirs = shard_dirs(&suite, 3, "lost");
    std::fs::remove_dir_all(&dirs[1]).unwrap();
    let err = merge_shards(&dirs, &Default::default()).err().unwrap().to_string();
    assert!(err.contains("manifest"), "{err}");
    dirs[1] = shard_dirs(&suite, 3, "rerun").remove(1);
    assert!(merge_shards(&dirs, &Default::default()).is_ok());
}
