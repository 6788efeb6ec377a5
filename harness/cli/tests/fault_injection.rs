//! Fault injection: real `harness run`, `harness run --shard` and `harness
//! merge` processes are killed (SIGKILL) at many moments, into folders that
//! already hold a complete older run, and what they leave is checked
//! against clean runs (issue 12). The contract: a folder with a manifest
//! (`run.json`, or a shard's `manifest.json`) holds exactly a complete run,
//! the older one or the new one, byte for byte; a folder without one holds
//! files of one run only (the older one being cleared, or the new one being
//! moved into place), each complete, never truncated, never mixed. Hidden names (the staging
//! folder, temporary files) are not outputs. And a merge never succeeds
//! with numbers other than the clean run's: a shard re-run with another
//! seed and killed midway is either still the old complete shard or is
//! refused.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SUITE: &str = "name: faults
seed: 42
scenarios:
  - kind: procedural
    count: 6
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
gates:
  - { name: expert-tracks-log, agent: expert, metric: log_ade, max: 0.05 }
";

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-faults-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn harness(dir: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_harness"));
    c.args(args)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

fn run_ok(dir: &Path, args: &[&str]) -> Duration {
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    started.elapsed()
}

/// Every output under `dir` (relative path -> bytes), hidden names skipped.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries {
            let e = e.unwrap();
            if e.file_name().to_string_lossy().starts_with('.') {
                continue;
            }
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn restore(dir: &Path, snap: &BTreeMap<String, Vec<u8>>) {
    let _ = std::fs::remove_dir_all(dir);
    for (rel, bytes) in snap {
        let p = dir.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

/// What a killed writer left, against the old and the new complete folders.
#[derive(Debug, PartialEq, Eq, PartialOrd, Ord, Clone, Copy)]
enum Left {
    OldComplete,
    NewComplete,
    OldPart,
    NewPart,
}

fn judge(dir: &Path, manifest: &str, old: &BTreeMap<String, Vec<u8>>, new: &BTreeMap<String, Vec<u8>>) -> Left {
    let got = snapshot(dir);
    let within = |full: &BTreeMap<String, Vec<u8>>| got.iter().all(|(f, b)| full.get(f) == Some(b));
    if got.contains_key(manifest) {
        if &got == new {
            return Left::NewComplete;
        }
        if &got == old {
            return Left::OldComplete;
        }
        panic!(
            "{}: a manifest beside files of no complete run: {:?}",
            dir.display(),
            got.keys().collect::<Vec<_>>()
        );
    }
    if within(new) {
        Left::NewPart
    } else if within(old) {
        Left::OldPart
    } else {
        let bad: Vec<&String> = got
            .iter()
            .filter(|(f, b)| new.get(*f) != Some(b) && old.get(*f) != Some(b))
            .map(|(f, _)| f)
            .collect();
        panic!(
            "{}: no manifest, and files mixed from two runs or truncated: {bad:?}",
            dir.display()
        );
    }
}

/// When to kill: after a delay, or a delay after the staging folder appears.
#[derive(Clone, Copy, Debug)]
enum Moment {
    After(Duration),
    Staged(Duration),
}

fn moments(typical: Duration) -> Vec<Moment> {
    let mut m: Vec<Moment> = [0.05, 0.25, 0.5, 0.7, 0.85, 0.95, 1.1]
        .iter()
        .map(|f| Moment::After(typical.mul_f64(*f)))
        .collect();
    m.extend([0, 3, 15, 40].map(|ms| Moment::Staged(Duration::from_millis(ms))));
    m
}

fn has_staging(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|es| {
        es.filter_map(Result::ok)
            .any(|e| e.file_name().to_string_lossy().starts_with(".harness-staging-"))
    })
}

/// Runs `cmd` writing into `target` and kills it at `moment`.
fn kill_at(mut cmd: Command, target: &Path, moment: Moment) {
    let mut child: Child = cmd.spawn().unwrap();
    let started = Instant::now();
    match moment {
        Moment::After(d) => {
            while started.elapsed() < d {
                if child.try_wait().unwrap().is_some() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Moment::Staged(d) => loop {
            if child.try_wait().unwrap().is_some() {
                return;
            }
            if has_staging(target) {
                std::thread::sleep(d);
                break;
            }
            if started.elapsed() > Duration::from_secs(120) {
                break;
            }
            std::thread::sleep(Duration::from_micros(500));
        },
    }
    let _ = child.kill();
    let _ = child.wait();
}

#[test]
fn killed_runs_leave_a_complete_run_or_nothing_that_looks_complete() {
    let dir = temp("run");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let args = |out: &'static str, seed: &'static str| {
        vec![
            "run",
            "s.yaml",
            "--quiet",
            "--seed",
            seed,
            "--steps",
            "--record",
            "all",
            "--thumbnails",
            "--out",
            out,
        ]
    };
    let typical = run_ok(&dir, &args("clean", "42"));
    run_ok(&dir, &args("old", "7"));
    let (new, old) = (snapshot(&dir.join("clean")), snapshot(&dir.join("old")));
    assert!(new.contains_key("run.json") && new.keys().any(|f| f.starts_with("recordings/")));
    let mut seen = Vec::new();
    for moment in moments(typical) {
        let victim = dir.join("victim");
        restore(&victim, &old);
        kill_at(harness(&dir, &args("victim", "42")), &victim, moment);
        seen.push((moment, judge(&victim, "run.json", &old, &new)));
    }
    eprintln!("run kills: {seen:?}");
    // The last victim, run again to the end, is the clean run.
    run_ok(&dir, &args("victim", "42"));
    assert_eq!(snapshot(&dir.join("victim")), new);
    assert!(
        seen.iter().any(|(_, l)| *l != Left::NewComplete),
        "no kill landed before the end: {seen:?}"
    );
}

#[test]
fn killed_merges_and_killed_shard_reruns_never_merge_into_other_numbers() {
    let dir = temp("merge");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let shard = |k: u32, seed: &str, out: &str| {
        run_ok(
            &dir,
            &[
                "run",
                "s.yaml",
                "--quiet",
                "--steps",
                "--seed",
                seed,
                "--shard",
                &format!("{k}/2"),
                "--out",
                out,
            ],
        )
    };
    shard(0, "42", "a0");
    let typical_shard = shard(1, "42", "a1");
    shard(0, "7", "b0");
    shard(1, "7", "b1");
    let typical = run_ok(&dir, &["merge", "clean", "a0", "a1"]);
    run_ok(&dir, &["merge", "old", "b0", "b1"]);
    let (new, old) = (snapshot(&dir.join("clean")), snapshot(&dir.join("old")));
    let mut seen = Vec::new();
    for moment in moments(typical) {
        let victim = dir.join("victim");
        restore(&victim, &old);
        kill_at(harness(&dir, &["merge", "victim", "a0", "a1"]), &victim, moment);
        seen.push((moment, judge(&victim, "run.json", &old, &new)));
    }
    eprintln!("merge kills: {seen:?}");

    // Shard 1/2 re-run with another seed into the folder of the complete
    // seed-42 shard, killed midway: the folder is the old shard, the new
    // one, or no shard; merging it with shard 0 either reproduces the clean
    // merge exactly or is refused (exit 2).
    let old_shard = snapshot(&dir.join("a1"));
    let new_shard = snapshot(&dir.join("b1"));
    let mut merged = Vec::new();
    for moment in moments(typical_shard) {
        let victim = dir.join("rerun");
        restore(&victim, &old_shard);
        kill_at(
            harness(
                &dir,
                &[
                    "run", "s.yaml", "--quiet", "--steps", "--seed", "7", "--shard", "1/2", "--out", "rerun",
                ],
            ),
            &victim,
            moment,
        );
        let left = judge(&victim, "manifest.json", &old_shard, &new_shard);
        let _ = std::fs::remove_dir_all(dir.join("m"));
        let status = Command::new(env!("CARGO_BIN_EXE_harness"))
            .args(["merge", "m", "a0", "rerun"])
            .current_dir(&dir)
            .output()
            .unwrap();
        match status.status.code() {
            Some(0) | Some(1) => assert_eq!(snapshot(&dir.join("m")), new, "{moment:?}: merged other numbers"),
            Some(2) => assert_ne!(left, Left::OldComplete, "{moment:?}: the intact shard was refused"),
            other => panic!("merge exit {other:?}"),
        }
        merged.push((moment, left, status.status.code()));
    }
    eprintln!("shard re-run kills: {merged:?}");
}
