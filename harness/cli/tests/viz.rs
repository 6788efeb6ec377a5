//! Traces, recordings, pictures and MCAP corpora from the command line and
//! the library: a re-simulated episode has exactly the run's metrics, a
//! recording replays to the same metrics from the file alone, `run
//! --record failures --thumbnails` writes what it says, bad files exit 2,
//! and a suite exported as an MCAP corpus reads back as the same scenes.

use harness::trace::{RecordMode, find_scene, record_episodes, recording_path, trace_episode};
use std::path::{Path, PathBuf};
use std::process::Command;

fn harness() -> Command {
    Command::new(env!("CARGO_BIN_EXE_harness"))
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-viz-cli-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SUITE: &str = "name: viz
seed: 11
scenarios:
  - kind: procedural
    count: 8
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - kind: heuristic_best
";

fn suite(dir: &Path) -> harness::Suite {
    let path = dir.join("s.yaml");
    std::fs::write(&path, SUITE).unwrap();
    harness::load_suite(&path, &Default::default()).unwrap()
}

fn run(s: &harness::Suite) -> Vec<harness_core::EpisodeRecord> {
    harness::run_suite(
        s,
        &harness::RunOptions {
            threads: 2,
            progress: false,
            shard: None,
            cancel: None,
        },
    )
    .unwrap()
}

#[test]
fn traces_reproduce_the_run_and_recordings_replay_it() {
    let dir = temp("trace");
    let s = suite(&dir);
    let records = run(&s);
    assert_eq!(records.len(), 32);
    let mut with_candidates = 0;
    for r in &records {
        let t = trace_episode(&s, r.scenario_index, r.agent_index as usize, r.episode).unwrap();
        assert_eq!(t.meta.metrics, r.metrics, "{} on {}", r.agent, r.scenario_id);
        assert_eq!(t.meta.scenario_id, r.scenario_id);
        assert_eq!(t.steps.len() as u32, r.metrics.num_steps);
        assert_eq!(t.decisions.len(), 16);
        if r.agent == "heuristic_best" {
            assert!(t.decisions.iter().all(|d| d.action.waypoints().is_some()));
            with_candidates += t.decisions.iter().filter(|d| !d.candidates.is_empty()).count();
        } else {
            assert!(t.decisions.iter().all(|d| d.candidates.is_empty()));
        }
    }
    assert!(with_candidates > 0, "heuristic_best exposed no candidate set");

    let out = dir.join("o");
    let summary = record_episodes(&s, &records, RecordMode::All, &out).unwrap();
    assert_eq!(summary.files, 32);
    for r in &records {
        let path = recording_path(&out, &r.agent, &r.scenario_id, r.episode);
        let rec = harness_viz::read_recording(&path).unwrap();
        assert_eq!(rec.meta.metrics, r.metrics);
        let replayed = rec.replay(&path).unwrap();
        assert_eq!(replayed.meta.metrics, r.metrics, "replay of {}", path.display());
    }
    // Byte-identical across runs.
    let again = dir.join("o2");
    record_episodes(&s, &records, RecordMode::All, &again).unwrap();
    for r in &records {
        let a = std::fs::read(recording_path(&out, &r.agent, &r.scenario_id, r.episode)).unwrap();
        let b = std::fs::read(recording_path(&again, &r.agent, &r.scenario_id, r.episode)).unwrap();
        assert!(a == b, "{} {} differs across writes", r.agent, r.scenario_id);
    }
    assert_eq!(
        find_scene(&s, &records[3].scenario_id).unwrap(),
        records[3].scenario_index
    );
    assert_eq!(find_scene(&s, "5").unwrap(), 5);
    assert!(find_scene(&s, "nope").is_err());
}

#[test]
fn run_records_failures_writes_thumbnails_and_replays() {
    let dir = temp("cli");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let out = harness()
        .args([
            "run",
            "s.yaml",
            "--quiet",
            "--out",
            "o",
            "--record",
            "failures",
            "--thumbnails",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = suite(&dir);
    let records = run(&s);
    let mut failures = 0;
    for r in &records {
        let p = recording_path(&dir.join("o"), &r.agent, &r.scenario_id, r.episode);
        let failed = r.metrics.collision || r.metrics.offroad || r.metrics.stuck == Some(true);
        assert_eq!(p.exists(), failed, "{}", p.display());
        if failed && failures == 0 {
            let rep = harness().arg("replay").arg(&p).output().unwrap();
            assert_eq!(rep.status.code(), Some(0), "{}", String::from_utf8_lossy(&rep.stderr));
            assert!(String::from_utf8_lossy(&rep.stdout).contains("reproduced exactly"));
            let png = dir.join("rec.png");
            let ren = harness().arg("render").arg(&p).arg("-o").arg(&png).output().unwrap();
            assert_eq!(ren.status.code(), Some(0), "{}", String::from_utf8_lossy(&ren.stderr));
            assert!(png.exists());
        }
        failures += failed as u32;
    }
    assert!(failures > 0, "no failed episode to record");
    let md = std::fs::read_to_string(dir.join("o/report.md")).unwrap();
    assert!(md.contains("## Worst episodes"), "{md}");
    for a in ["expert", "constant_velocity", "idm", "heuristic_best"] {
        for k in 1..=3 {
            let f = format!("thumbnails/{a}-{k}.png");
            assert!(dir.join("o").join(&f).exists(), "{f}");
            assert!(md.contains(&f), "{f} not linked");
        }
    }
    let html = std::fs::read_to_string(dir.join("o/report.html")).unwrap();
    assert!(html.contains("<img src=\"thumbnails/idm-1.png\""), "{html}");

    // render from the suite: a scene alone and an episode at a step.
    for args in [
        vec!["render", "s.yaml", "--scene", "2", "-o", "scene.png"],
        vec![
            "render", "s.yaml", "--scene", "2", "--agent", "idm", "--step", "40", "-o", "ep.png",
        ],
    ] {
        let r = harness().args(&args).current_dir(&dir).output().unwrap();
        assert_eq!(
            r.status.code(),
            Some(0),
            "{args:?}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
    }
    let bad = harness()
        .args(["render", "s.yaml", "--scene", "99", "-o", "x.png"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not in the suite"));
}

#[test]
fn malformed_recordings_exit_two() {
    let dir = temp("bad");
    std::fs::write(dir.join("junk.mcap"), b"\x89MCAP0\r\n garbage").unwrap();
    for args in [
        vec!["replay", "junk.mcap"],
        vec!["render", "junk.mcap", "-o", "x.png"],
        vec!["replay", "missing.mcap"],
    ] {
        let out = harness().args(&args).current_dir(&dir).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(".mcap") && !err.contains("panicked"), "{err}");
    }
}

#[test]
fn exported_corpus_reads_back_as_the_same_scenes() {
    let dir = temp("corpus");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let out = harness()
        .args(["export-mcap", "s.yaml", "corpus.mcap"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let original = suite(&dir);
    let from_mcap = "name: viz-mcap
seed: 11
scenarios:
  - name: procedural
    kind: mcap
    params: { path: corpus.mcap }
agents:
  - kind: expert
  - kind: constant_velocity
  - kind: idm
  - kind: heuristic_best
";
    std::fs::write(dir.join("m.yaml"), from_mcap).unwrap();
    let read = harness::load_suite(&dir.join("m.yaml"), &Default::default()).unwrap();
    assert_eq!(read.num_scenes(), 8);
    for k in 0..8 {
        assert_eq!(
            harness::trace::suite_scene(&read, k).unwrap(),
            harness::trace::suite_scene(&original, k).unwrap()
        );
    }
    // Same scenes, same seed: the same episodes.
    let a: Vec<_> = run(&original).into_iter().map(|r| r.metrics).collect();
    let b: Vec<_> = run(&read).into_iter().map(|r| r.metrics).collect();
    assert_eq!(a, b);
    // A bad path is a suite error naming the file.
    std::fs::write(dir.join("bad.yaml"), from_mcap.replace("corpus.mcap", "nope.mcap")).unwrap();
    let e = harness()
        .args(["check", "bad.yaml"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(e.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&e.stderr).contains("nope.mcap"));
}
