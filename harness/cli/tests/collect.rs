//! Distributed CIMRL training as a user runs it: one `harness learn` and
//! N = 2 `harness collect --follow` actors as real processes sharing a
//! folder, against `harness train` of the same suite in one process. The
//! checkpoints (and learning curves) must be byte-identical, and a later
//! suite build must reuse the distributed checkpoint.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

fn harness() -> Command {
    Command::new(env!("CARGO_BIN_EXE_harness"))
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-collect-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A tiny CIMRL config: 24 episodes per iteration = 3 chunks of 8, so the
/// two actors own chunks {0, 2} and {1}; a BC prior small enough to train
/// in seconds, at a fixed path both trainings share.
fn suite(bc: &Path) -> String {
    format!(
        "name: dist-cimrl
seed: 1
scenarios:
  - kind: procedural
    count: 2
agents:
  - name: rl
    kind: cimrl
    params:
      train:
        scenes: 10
        eval_scenes: 3
        priors: bc_heuristic
        max_candidates: 12
        encoder: {{ max_agents: 4, max_polylines: 8 }}
        hidden: 16
        iterations: 3
        episodes_per_iteration: 24
        updates_per_iteration: 2
        batch_episodes: 4
        buffer_episodes: 60
        warmup_iterations: 1
        eval_every: 3
        checkpoint_every: 100
        bc:
          checkpoint: {}
          train: {{ scenes: 10, steps: 20, batch: 16, eval_every: 10, model: {{ hidden: 16 }} }}
",
        bc.display()
    )
}

/// The CIMRL checkpoint in a cache folder.
fn checkpoint(cache: &Path) -> PathBuf {
    let found: Vec<PathBuf> = std::fs::read_dir(cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            n.starts_with("cimrl-") && n.ends_with(".bpk") && !n.contains("partial")
        })
        .collect();
    assert_eq!(found.len(), 1, "{found:?}");
    found[0].clone()
}

fn ok(out: &std::process::Output, what: &str) {
    assert_eq!(
        out.status.code(),
        Some(0),
        "{what}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn learner_and_two_actor_processes_match_one_process_training() {
    let dir = temp("dist");
    let s = dir.join("s.yaml");
    std::fs::write(&s, suite(&dir.join("bc.bpk"))).unwrap();

    // One process (this also trains the shared BC prior).
    let started = Instant::now();
    let out = harness()
        .args(["train", "s.yaml"])
        .env("HARNESS_CACHE", dir.join("cache-one"))
        .current_dir(&dir)
        .output()
        .unwrap();
    ok(&out, "harness train");
    eprintln!("one process: {:.1} s (BC included)", started.elapsed().as_secs_f64());

    // One learner and two following actors.
    let started = Instant::now();
    let cache = dir.join("cache-dist");
    let spawn = |args: &[&str]| {
        harness()
            .args(args)
            .env("HARNESS_CACHE", &cache)
            .env("RAYON_NUM_THREADS", "1")
            .current_dir(&dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let actors: Vec<_> = (0..2)
        .map(|k| {
            spawn(&[
                "collect",
                "s.yaml",
                "--agent",
                "rl",
                "--out",
                "shared",
                "--shard",
                &format!("{k}/2"),
                "--follow",
                "--wait",
                "600",
            ])
        })
        .collect();
    let learner = spawn(&[
        "learn",
        "s.yaml",
        "--agent",
        "rl",
        "--dir",
        "shared",
        "--shards",
        "2",
        "--wait",
        "600",
        "--keep-episodes",
    ]);
    let learned = learner.wait_with_output().unwrap();
    ok(&learned, "harness learn");
    for (k, a) in actors.into_iter().enumerate() {
        let out = a.wait_with_output().unwrap();
        ok(&out, &format!("actor {k}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.matches("collect it ").count(), 3, "one shard per iteration: {err}");
    }
    eprintln!(
        "learner + 2 actors: {:.1} s\n{}",
        started.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&learned.stderr)
    );

    let one = checkpoint(&dir.join("cache-one"));
    let dist = checkpoint(&cache);
    assert_eq!(one.file_name(), dist.file_name(), "same key, same cache name");
    assert!(
        std::fs::read(&one).unwrap() == std::fs::read(&dist).unwrap(),
        "distributed weights differ from one-process training"
    );
    assert_eq!(
        std::fs::read_to_string(one.with_extension("curve.csv")).unwrap(),
        std::fs::read_to_string(dist.with_extension("curve.csv")).unwrap()
    );
    // The shared folder: every shard of every iteration, `done`, no weights left.
    let shared = dir.join("shared");
    for it in 0..3 {
        for k in 0..2 {
            let f = shared.join(format!("episodes-it{it}-shard{k}-of-2.bin"));
            assert!(f.exists(), "{} missing", f.display());
        }
    }
    assert!(shared.join("done").exists());
    assert!(!shared.join("weights-it2.bpk").exists());

    // A suite build finds the distributed checkpoint instead of training.
    let out = harness()
        .args(["check", "s.yaml"])
        .env("HARNESS_CACHE", &cache)
        .current_dir(&dir)
        .output()
        .unwrap();
    ok(&out, "harness check");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cimrl: reused"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn collect_and_learn_name_what_is_wrong() {
    let dir = temp("errors");
    let s = dir.join("s.yaml");
    std::fs::write(&s, suite(&dir.join("bc.bpk"))).unwrap();
    let run = |args: &[&str]| harness().args(args).current_dir(&dir).output().unwrap();
    // Not a cimrl agent / no such agent.
    let out = run(&[
        "collect",
        "s.yaml",
        "--agent",
        "nope",
        "--out",
        "x",
        "--shard",
        "0/2",
        "--iteration",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no agent `nope`"));
    // No shard anywhere.
    let out = run(&["collect", "s.yaml", "--agent", "rl", "--out", "x", "--iteration", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--shard"));
    // Missing weights.
    let out = run(&[
        "collect",
        "s.yaml",
        "--agent",
        "rl",
        "--out",
        "x",
        "--shard",
        "1/2",
        "--iteration",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("weights-it0.bpk"));
    // A learner without actors names the missing shards when it gives up.
    let out = harness()
        .args([
            "learn", "s.yaml", "--agent", "rl", "--dir", "x", "--shards", "2", "--wait", "1",
        ])
        .env("HARNESS_CACHE", dir.join("cache"))
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing shard(s) 0/2, 1/2"), "{err}");
    assert!(dir.join("x/weights-it0.bpk").exists());
    // A damaged shard is refused with the reason.
    std::fs::write(dir.join("x/episodes-it0-shard0-of-2.bin"), b"HCEPISOD\x01\0\0\0garbage").unwrap();
    let out = harness()
        .args([
            "learn", "s.yaml", "--agent", "rl", "--dir", "x", "--shards", "2", "--wait", "5",
        ])
        .env("HARNESS_CACHE", dir.join("cache"))
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("episodes-it0-shard0-of-2.bin") && err.contains("truncated"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
