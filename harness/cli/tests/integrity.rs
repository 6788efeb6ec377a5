//! What a run or a merge leaves is what it claims (issue 12): a shard
//! manifest binds the bytes of its files, so merge refuses a parquet from
//! another run; merge refuses to write into one of its own shards; a run
//! into a folder with older outputs leaves nothing stale; `--threads`
//! beyond the limit and agent names that collide as file names are errors
//! before anything runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn harness() -> Command {
    Command::new(env!("CARGO_BIN_EXE_harness"))
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-integrity-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SUITE: &str = "name: integrity
seed: 42
scenarios:
  - kind: procedural
    count: 8
agents:
  - kind: expert
  - kind: constant_velocity
";

fn run(dir: &Path, args: &[&str]) -> Output {
    harness().args(args).current_dir(dir).output().unwrap()
}

fn ok(out: &Output) {
    assert_eq!(
        out.status.code(),
        Some(0),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every file under `dir` (relative, sorted).
fn files(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    out.sort();
    out
}

fn shards(dir: &Path, seed: &str, tag: &str) -> [String; 2] {
    for k in 0..2 {
        let out = format!("{tag}-{k}");
        ok(&run(
            dir,
            &[
                "run",
                "s.yaml",
                "--quiet",
                "--seed",
                seed,
                "--shard",
                &format!("{k}/2"),
                "--out",
                &out,
            ],
        ));
    }
    [format!("{tag}-0"), format!("{tag}-1")]
}

#[test]
fn merge_refuses_a_shard_whose_parquet_came_from_another_run() {
    let dir = temp("foreign-parquet");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let [a0, a1] = shards(&dir, "42", "a");
    let [b0, _] = shards(&dir, "7", "b");
    ok(&run(&dir, &["merge", "clean", &a0, &a1]));
    // Another seed's episodes beside shard a-0's manifest.
    std::fs::copy(
        dir.join(&b0).join("episodes.parquet"),
        dir.join(&a0).join("episodes.parquet"),
    )
    .unwrap();
    let out = run(&dir, &["merge", "mixed", &a0, &a1]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(e.contains("episodes.parquet") && e.contains("SHA-256"), "{e}");
    assert!(!dir.join("mixed/summary.json").exists(), "nothing written");
}

#[test]
fn merge_refuses_to_write_into_one_of_its_shards() {
    let dir = temp("merge-into-shard");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let [a0, a1] = shards(&dir, "42", "a");
    let before = files(&dir.join(&a1));
    for out_arg in [a1.clone(), format!("./{a1}"), format!("{a0}/../{a1}")] {
        let out = run(&dir, &["merge", &out_arg, &a0, &a1]);
        assert_eq!(out.status.code(), Some(2), "{out_arg}: {}", stderr(&out));
        assert!(stderr(&out).contains("shard folder"), "{}", stderr(&out));
    }
    assert_eq!(files(&dir.join(&a1)), before, "the shard is untouched");
    ok(&run(&dir, &["merge", "merged", &a0, &a1]));
}

#[test]
fn a_run_into_an_older_runs_folder_leaves_nothing_stale() {
    let dir = temp("stale");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    ok(&run(
        &dir,
        &[
            "run",
            "s.yaml",
            "--quiet",
            "--out",
            "o",
            "--steps",
            "--record",
            "all",
            "--thumbnails",
        ],
    ));
    let full = files(&dir.join("o"));
    assert!(full.iter().any(|f| f.starts_with("recordings/")), "{full:?}");
    assert!(full.contains(&"report.html".to_string()) && full.contains(&"steps.parquet".to_string()));
    // A shard's manifest left in the folder too.
    std::fs::copy(dir.join("s.yaml"), dir.join("o/manifest.json")).unwrap();
    ok(&run(&dir, &["run", "s.yaml", "--quiet", "--out", "o", "--seed", "7"]));
    let plain = files(&dir.join("o"));
    assert_eq!(
        plain,
        [
            "episodes.csv",
            "episodes.parquet",
            "report.md",
            "run.json",
            "summary.json"
        ],
        "only this run's files"
    );
    // run.json vouches for exactly the files beside it.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("o/run.json")).unwrap()).unwrap();
    let listed: Vec<&str> = manifest["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["path"].as_str().unwrap())
        .collect();
    assert_eq!(
        listed,
        ["episodes.csv", "episodes.parquet", "report.md", "summary.json"]
    );
    assert!(dir.join("notes.txt").exists());
    // And a fresh run of the same seed is byte-identical to one into an empty folder.
    ok(&run(&dir, &["run", "s.yaml", "--quiet", "--out", "o"]));
    ok(&run(&dir, &["run", "s.yaml", "--quiet", "--out", "fresh"]));
    for f in files(&dir.join("fresh")) {
        assert_eq!(
            std::fs::read(dir.join("o").join(&f)).unwrap(),
            std::fs::read(dir.join("fresh").join(&f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn threads_beyond_the_limit_exit_two_at_once() {
    let dir = temp("threads");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let out = run(&dir, &["run", "s.yaml", "--quiet", "--threads", "99999999999999"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("at most 256"), "{}", stderr(&out));
}

#[test]
fn agent_names_colliding_as_file_names_are_an_error_before_the_run() {
    let dir = temp("collide");
    let suite = SUITE.replace(
        "  - kind: constant_velocity\n",
        "  - { name: \"cv fast\", kind: constant_velocity }\n  - { name: cv_fast, kind: constant_velocity }\n",
    );
    std::fs::write(dir.join("s.yaml"), suite).unwrap();
    ok(&run(&dir, &["run", "s.yaml", "--quiet", "--out", "plain"]));
    for flag in ["--record", "--thumbnails"] {
        let mut args = vec!["run", "s.yaml", "--quiet", "--out", "o", flag];
        if flag == "--record" {
            args.push("all");
        }
        let out = run(&dir, &args);
        assert_eq!(out.status.code(), Some(2), "{flag}");
        let e = stderr(&out);
        assert!(e.contains("`cv fast`") && e.contains("`cv_fast`"), "{e}");
        assert!(!dir.join("o").exists(), "nothing written");
    }
}

#[test]
fn two_sources_with_the_same_scene_ids_cannot_share_recordings() {
    let dir = temp("same-ids");
    let suite = SUITE.replace(
        "    count: 8\n",
        "    count: 2\n  - name: again\n    kind: procedural\n    count: 2\n",
    );
    std::fs::write(dir.join("s.yaml"), suite).unwrap();
    let out = run(&dir, &["run", "s.yaml", "--quiet", "--out", "o", "--record", "all"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("would share this file"), "{}", stderr(&out));
    assert!(!dir.join("o/run.json").exists());
}
