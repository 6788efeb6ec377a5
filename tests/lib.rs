//! Helpers shared by the integration tests: run a suite into a fresh
//! temporary folder and hash what it wrote, and locate the repository's
//! suites.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// The workspace root (where suites/ lives).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A fresh, empty temporary folder unique to this process and call.
pub fn temp_dir(tag: &str) -> PathBuf {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("harness-test-{}-{tag}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create temp dir");
    dir
}

/// SHA-256 of a file, hex.
pub fn file_hash(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    harness_core::fsio::hex(&Sha256::digest(&bytes))
}

/// Loads a suite of the repository by file name (e.g. "quick.yaml").
pub fn load_repo_suite(name: &str) -> harness::Suite {
    harness::load_suite(&repo_root().join("suites").join(name), &harness::Overrides::default())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Runs a suite with `threads` workers into a new folder; returns the folder.
pub fn run_into(suite: &harness::Suite, threads: usize, tag: &str) -> PathBuf {
    let out = temp_dir(tag);
    let records = harness::run_suite(
        suite,
        &harness::RunOptions {
            threads,
            progress: false,
            shard: None,
            cancel: None,
        },
    )
    .expect("run");
    harness::write_outputs(suite, &records, &out).expect("write outputs");
    out
}

/// Runs `suite` as `n` shards (2 threads each), each written into a new
/// folder tagged `tag`; returns the folders in shard order.
pub fn shard_dirs(suite: &harness::Suite, n: u32, tag: &str) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let shard = harness::shard::Shard::new(k, n).expect("a valid shard");
            let opts = harness::RunOptions {
                threads: 2,
                progress: false,
                shard: Some(shard),
                cancel: None,
            };
            let records = harness::run_suite(suite, &opts).expect("run a shard");
            let dir = temp_dir(&format!("{tag}-{k}-of-{n}"));
            harness::shard::write_shard(suite, shard, &records, &dir).expect("write a shard");
            dir
        })
        .collect()
}
