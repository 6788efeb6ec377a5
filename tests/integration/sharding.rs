//! Sharded runs merge into byte-identical outputs: N = 1, 3, 7 shards of the
//! quick suite (with per-step export) against the plain run, and merge
//! names missing, doubled or foreign shards.

use harness::shard::{Shard, merge_shards, write_shard};
use harness_tests::{file_hash, load_repo_suite, run_into, shard_dirs, temp_dir};

use harness::output::OUTPUT_FILES as OUTPUTS;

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

/// Rewrites a shard manifest's index and count (a damaged or hand-edited file).
fn edit_manifest(dir: &std::path::Path, index: u32, count: u32) {
    let path = dir.join(harness::outdir::SHARD_MANIFEST);
    let mut m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    m["shard_index"] = index.into();
    m["shard_count"] = count.into();
    std::fs::write(&path, serde_json::to_string(&m).unwrap()).unwrap();
}

/// Reliability item 9: a manifest whose index equals its count, or whose
/// count is 0, panicked merge (an index out of bounds), and merging the one
/// shard of a `--shard 0/4294967295` run allocated a slot per shard (68 GB)
/// and aborted. Each is now a message and exit 2.
#[test]
fn merge_refuses_impossible_shard_manifests_without_panicking_or_allocating() {
    let suite = load_repo_suite("quick.yaml");
    for (index, count, needle) in [
        (3u32, 3u32, "impossible shard: shard 3/3"),
        (0, 0, "impossible shard: shard 0/0"),
    ] {
        let dirs = shard_dirs(&suite, 3, &format!("bad-{index}-{count}"));
        edit_manifest(&dirs[0], index, count);
        for d in &dirs[1..] {
            edit_manifest(d, 1, count.max(1));
        }
        let err = std::panic::catch_unwind(|| merge_shards(&dirs, &Default::default()))
            .expect("merge must not panic")
            .err()
            .unwrap()
            .to_string();
        // A count that differs between shards is named first when it does.
        assert!(err.contains(needle) || err.contains("shard count"), "{err}");
    }
    let dirs = shard_dirs(&suite, 3, "bad-same-count");
    for d in &dirs {
        edit_manifest(d, 3, 3);
    }
    let err = merge_shards(&dirs, &Default::default()).err().unwrap().to_string();
    assert!(err.contains("impossible shard: shard 3/3"), "{err}");
    // The one shard of a 4294967295-shard run: named, not allocated.
    let huge = Shard::new(0, u32::MAX).unwrap();
    let records = harness::run_suite(
        &suite,
        &harness::RunOptions {
            threads: 2,
            progress: false,
            shard: Some(huge),
            cancel: None,
        },
    )
    .unwrap();
    let dir = temp_dir("huge-shard");
    write_shard(&suite, huge, &records, &dir).unwrap();
    let err = merge_shards(&[dir], &Default::default()).err().unwrap().to_string();
    assert!(
        err.contains("missing shard(s) 1/4294967295") && err.contains("and 4294967284 more"),
        "{err}"
    );
}
