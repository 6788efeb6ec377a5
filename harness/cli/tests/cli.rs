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
    for f in harness::output::OUTPUT_FILES {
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

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn bin_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_harness"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn plain_report(dir: &std::path::Path, suite: &std::path::Path) -> Vec<u8> {
    let out = harness()
        .arg("run")
        .arg(suite)
        .args(["--quiet", "--out"])
        .arg(dir.join("plain"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(dir.join("plain/report.md")).unwrap()
}

/// The Kubernetes manifest's own pod script, run as 3 concurrent "pods"
/// with the env the Job controller sets, merges into the plain run's report.
#[test]
fn kubernetes_indexed_job_script_runs_and_merges() {
    let dir = temp("k8s");
    let text = std::fs::read_to_string(repo().join("deploy/k8s/indexed-job.yaml")).unwrap();
    let job: serde_json::Value = serde_saphyr::from_str(&text).unwrap();
    let spec = &job["spec"];
    assert_eq!(spec["completionMode"], "Indexed");
    let completions = spec["completions"].as_u64().unwrap();
    let container = &spec["template"]["spec"]["containers"][0];
    let env = container["env"].as_array().unwrap();
    let count = env.iter().find(|e| e["name"] == "HARNESS_SHARD_COUNT").unwrap()["value"]
        .as_str()
        .unwrap();
    assert_eq!(
        count,
        completions.to_string(),
        "HARNESS_SHARD_COUNT must equal spec.completions"
    );
    let script = container["command"][2].as_str().unwrap().to_string();
    let suite = repo().join("suites/quick.yaml");
    let expected = plain_report(&dir, &suite);
    let n = 3;
    let path = format!("{}:{}", bin_dir().display(), std::env::var("PATH").unwrap_or_default());
    let pods: Vec<_> = (0..n)
        .map(|k| {
            Command::new("sh")
                .arg("-c")
                .arg(&script)
                .env("PATH", &path)
                .env("JOB_COMPLETION_INDEX", k.to_string())
                .env("HARNESS_SHARD_COUNT", n.to_string())
                .env("SUITE", &suite)
                .env("RESULTS", dir.join("results"))
                .spawn_piped()
        })
        .collect();
    for (k, p) in pods.into_iter().enumerate() {
        let out = p.wait_with_output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "pod {k}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(std::fs::read(dir.join("results/merged/report.md")).unwrap(), expected);
}

/// The sbatch script, run as the 4 tasks of `--array=1-4`, merges into the
/// plain run's report.
#[test]
fn slurm_array_script_runs_and_merges() {
    let dir = temp("slurm");
    let script = repo().join("deploy/slurm/run-suite.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.contains("#SBATCH --array="), "the script declares its array");
    let suite = repo().join("suites/quick.yaml");
    let expected = plain_report(&dir, &suite);
    let path = format!("{}:{}", bin_dir().display(), std::env::var("PATH").unwrap_or_default());
    let tasks: Vec<_> = (1..=4)
        .map(|id| {
            Command::new("bash")
                .arg(&script)
                .arg(&suite)
                .current_dir(&dir)
                .env("PATH", &path)
                .env("SLURM_ARRAY_JOB_ID", "77")
                .env("SLURM_ARRAY_TASK_ID", id.to_string())
                .env("SLURM_ARRAY_TASK_COUNT", "4")
                .env("SLURM_ARRAY_TASK_MIN", "1")
                .env("SLURM_ARRAY_TASK_MAX", "4")
                .env("SLURM_CPUS_PER_TASK", "1")
                .spawn_piped()
        })
        .collect();
    for (k, t) in tasks.into_iter().enumerate() {
        let out = t.wait_with_output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "task {k}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(
        std::fs::read(dir.join("results/77/merged/report.md")).unwrap(),
        expected
    );
}

trait SpawnPiped {
    fn spawn_piped(&mut self) -> std::process::Child;
}

impl SpawnPiped for Command {
    fn spawn_piped(&mut self) -> std::process::Child {
        self.stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    }
}

#[test]
fn mine_writes_the_selected_index_with_scores() {
    let dir = temp("mine");
    std::fs::write(dir.join("s.yaml"), SUITE).unwrap();
    let out = harness()
        .args(["mine", "s.yaml", "--top-k", "2", "--out", "m"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("6 candidates"));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("m/procedural.json")).unwrap()).unwrap();
    assert_eq!(doc["kept"], 2);
    let sel = doc["selection"]["selected"].as_array().unwrap();
    assert!(sel[0]["score"].as_f64().unwrap() >= sel[1]["score"].as_f64().unwrap());
    assert_eq!(doc["scene_ids"].as_array().unwrap().len(), 2);
    let bad = harness().args(["mine", "s.yaml"]).current_dir(&dir).output().unwrap();
    assert_eq!(bad.status.code(), Some(2), "top_k or top_percent is required");
}
