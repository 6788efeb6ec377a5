//! The command line as a user meets it: exit codes (0 ok, 1 gate failed,
//! 2 error), messages naming the gate or the bad input, the JUnit file.

use std::path::PathBuf;
use std::process::Command;

fn harness() -> Command {
    Command::new(env!("CARGO_BIN_EXE_harness"))
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-cli-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SUITE: &str = "name: gates
seed: 3
scenarios:
  - kind: procedural
    count: 6
agents:
  - kind: expert
  - kind: constant_velocity
gates:
  - { name: expert-clean, agent: expert, metric: collision, max: 0.0 }
";

#[test]
fn passing_run_exits_zero_and_writes_outputs() {
    let dir = temp("pass");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let out = harness()
        .args(["run", "s.yaml", "--quiet", "--out", "o", "--steps"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("expert") && stdout.contains("PASS"), "{stdout}");
    for f in [
        "episodes.parquet",
        "episodes.csv",
        "steps.parquet",
        "summary.json",
        "report.md",
        "gates.xml",
    ] {
        assert!(dir.join("o").join(f).exists(), "{f} missing");
    }
    let junit = std::fs::read_to_string(dir.join("o/gates.xml")).unwrap();
    assert!(junit.contains("<testcase") && !junit.contains("<failure"), "{junit}");
}

#[test]
fn failing_gate_exits_one_and_names_the_gate() {
    let dir = temp("fail");
    let suite = format!("{SUITE}  - {{ name: cv-perfect, agent: constant_velocity, metric: log_ade, max: 0.001 }}\n");
    std::fs::write(dir.join("s.yaml"), suite).unwrap();
    let out = harness()
        .args(["run", "s.yaml", "--quiet", "--out", "o"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("FAIL") && stdout.contains("cv-perfect"), "{stdout}");
    let junit = std::fs::read_to_string(dir.join("o/gates.xml")).unwrap();
    assert!(junit.contains("<failure"), "{junit}");
}

#[test]
fn errors_exit_two_with_a_position() {
    let dir = temp("err");
    std::fs::write(dir.join("s.yaml"), SUITE.replace("kind: expert", "kind: expret")).unwrap();
    let out = harness()
        .args(["run", "s.yaml", "--quiet"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("s.yaml:7:11") && stderr.contains("expret"), "{stderr}");
    let out = harness()
        .args(["run", "missing.yaml"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.yaml"));
    let out = harness().args(["check", "s.yaml"]).current_dir(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn check_and_agents() {
    let dir = temp("check");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let out = harness().args(["check", "s.yaml"]).current_dir(&dir).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("6 scenes"));
    let out = harness().arg("agents").output().unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("expert") && s.contains("constant_velocity") && s.contains("idm"),
        "{s}"
    );
}
