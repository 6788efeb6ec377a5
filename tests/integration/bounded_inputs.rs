//! Small inputs never ask for unbounded work: counts, episodes, include
//! fan-out and depth, long-tail bases and the size of every file read have
//! explicit limits, named in the message, and `check` (suite resolution
//! without running) applies the same limits as `run` (issue 12: these used
//! to pass `check` and then abort or hang).

use harness::{Overrides, SuiteError, load_suite, parse_suite};
use harness_tests::temp_dir;
use std::path::Path;
use std::time::Instant;

const AGENTS: &str = "agents:\n  - kind: expert\n";

fn check(text: &str) -> Result<harness::Suite, SuiteError> {
    let overrides = Overrides {
        mode: harness::BuildMode::Check,
        ..Default::default()
    };
    parse_suite(text, Path::new("limits.yaml"), &overrides)
}

fn err(text: &str) -> String {
    match check(text) {
        Ok(_) => panic!("should not resolve:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_huge_count_is_refused_with_the_limit() {
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: procedural, count: 1000000000 }}\n{AGENTS}"
    ));
    assert!(e.starts_with("limits.yaml:3:") && e.contains("1000000"), "{e}");
    // Also a family's base count.
    let e = err(&format!(
        "name: t\nscenarios:\n  - kind: cut_in\n    params: {{ base: {{ kind: procedural, count: 1000000000 }} }}\n{AGENTS}"
    ));
    assert!(e.contains("1000000"), "{e}");
}

#[test]
fn huge_episodes_and_totals_are_refused_with_the_limit() {
    let e = err(&format!(
        "name: t\nepisodes: 1000000000\nscenarios:\n  - {{ kind: procedural, count: 4 }}\n{AGENTS}"
    ));
    assert!(e.starts_with("limits.yaml:2:") && e.contains("1..=1000"), "{e}");
    let e = err(&format!(
        "name: t\nepisodes: 1000\nscenarios:\n  - {{ kind: procedural, count: 1000000 }}\n{AGENTS}"
    ));
    assert!(e.contains("2000000 episodes"), "{e}");
}

#[test]
fn a_huge_long_tail_base_is_refused_before_scoring() {
    let started = Instant::now();
    let e = err(&format!(
        "name: t\nscenarios:\n  - kind: long_tail\n    params: {{ base: {{ kind: procedural, count: 1000000000 }}, top_percent: 5 }}\n{AGENTS}"
    ));
    assert!(e.contains("1000000"), "{e}");
    let e = err(&format!(
        "name: t\nscenarios:\n  - kind: long_tail\n    params: {{ base: {{ kind: procedural, count: 200000 }}, top_percent: 5 }}\n{AGENTS}"
    ));
    assert!(e.contains("at most 100000"), "{e}");
    assert!(started.elapsed().as_secs() < 10, "{:?}", started.elapsed());
}

/// A chain of suites each including the next twice read 2^depth files
/// (a hang at depth 30); it now stops at the include limits.
#[test]
fn an_include_chain_that_doubles_stops_at_the_limit() {
    let dir = temp_dir("include-fanout");
    for k in 0..30 {
        let text = format!(
            "scenarios:\n  - include: s{next}.yaml\n  - include: s{next}.yaml\n",
            next = k + 1
        );
        std::fs::write(dir.join(format!("s{k}.yaml")), text).unwrap();
    }
    std::fs::write(dir.join("s30.yaml"), "scenarios:\n  - { kind: procedural, count: 1 }\n").unwrap();
    std::fs::write(
        dir.join("top.yaml"),
        format!("name: top\nscenarios:\n  - include: s0.yaml\n{AGENTS}"),
    )
    .unwrap();
    let started = Instant::now();
    let e = load_suite(
        &dir.join("top.yaml"),
        &Overrides {
            mode: harness::BuildMode::Check,
            ..Default::default()
        },
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(e.contains("16 files deep") || e.contains("256 included"), "{e}");
    assert!(started.elapsed().as_secs() < 10, "{:?}", started.elapsed());
}

/// /dev/zero as the suite, an include, a mined index or an MCAP corpus
/// fails at once: it is a device, and inputs are regular files only (it
/// used to grow to 4 GB, then stop at the size limit).
#[test]
fn endless_files_fail_fast_with_the_size_limit() {
    let zero = Path::new("/dev/zero");
    if !zero.exists() {
        eprintln!("no /dev/zero here; skipped");
        return;
    }
    let started = Instant::now();
    let overrides = Overrides {
        mode: harness::BuildMode::Check,
        ..Default::default()
    };
    let e = load_suite(zero, &overrides).err().expect("refused").to_string();
    assert!(e.contains("a device"), "{e}");
    let e = err(&format!("name: t\nscenarios:\n  - include: /dev/zero\n{AGENTS}"));
    assert!(e.starts_with("limits.yaml:3:") && e.contains("a device"), "{e}");
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: mined, params: {{ index: /dev/zero }} }}\n{AGENTS}"
    ));
    assert!(e.contains("a device"), "{e}");
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: mcap, params: {{ path: /dev/zero }} }}\n{AGENTS}"
    ));
    assert!(e.contains("a device"), "{e}");
    assert!(started.elapsed().as_secs() < 20, "{:?}", started.elapsed());
}

#[test]
fn run_refuses_more_threads_than_the_limit() {
    let s = check(&format!(
        "name: t\nscenarios:\n  - {{ kind: procedural, count: 1 }}\n{AGENTS}"
    ))
    .unwrap();
    let e = harness::run_suite(
        &s,
        &harness::RunOptions {
            threads: 99_999_999_999_999,
            progress: false,
            shard: None,
            cancel: None,
        },
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(e.contains("at most 256"), "{e}");
}

/// A named pipe at `dir/name` (None where `mkfifo` is missing).
fn fifo(dir: &Path, name: &str) -> Option<std::path::PathBuf> {
    let path = dir.join(name);
    let made = std::process::Command::new("mkfifo").arg(&path).status().ok()?;
    made.success().then_some(path)
}

/// Reliability item 12: a FIFO given as the suite, a scene source or a
/// checkpoint hung forever (opening it waits for a writer); each is now an
/// error at once saying it is a FIFO.
#[test]
fn a_fifo_as_suite_source_or_checkpoint_is_refused_at_once() {
    let dir = temp_dir("fifo");
    let Some(pipe) = fifo(&dir, "pipe") else {
        eprintln!("no mkfifo here; skipped");
        return;
    };
    let started = Instant::now();
    let overrides = Overrides {
        mode: harness::BuildMode::Check,
        ..Default::default()
    };
    let e = load_suite(&pipe, &overrides).err().expect("refused").to_string();
    assert!(e.contains("is a FIFO (named pipe), not a regular file"), "{e}");
    let p = pipe.display();
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: mcap, params: {{ path: {p} }} }}\n{AGENTS}"
    ));
    assert!(e.contains("FIFO"), "{e}");
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: procedural, count: 1 }}\nagents:\n  - {{ kind: bc_highest, params: {{ checkpoint: {p} }} }}\n"
    ));
    assert!(e.contains("FIFO"), "{e}");
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: procedural, count: 1 }}\nagents:\n  - {{ kind: sac, params: {{ checkpoint: {p} }} }}\n"
    ));
    assert!(e.contains("FIFO"), "{e}");
    assert!(started.elapsed().as_secs() < 10, "{:?}", started.elapsed());
}

/// Reliability item 8: a checkpoint path that is an endless file
/// (/dev/zero) was read until memory ran out; it is now refused at once
/// (a device; endless regular files stop at the 1 GiB checkpoint limit).
#[test]
fn an_endless_checkpoint_stops_at_the_checkpoint_limit() {
    let zero = Path::new("/dev/zero");
    if !zero.exists() {
        eprintln!("no /dev/zero here; skipped");
        return;
    }
    let e = err(&format!(
        "name: t\nscenarios:\n  - {{ kind: procedural, count: 1 }}\nagents:\n  - {{ kind: sac, params: {{ checkpoint: {} }} }}\n",
        zero.display()
    ));
    assert!(e.contains("a device, not a regular file"), "{e}");
}
