//! Suite composition: `include:` (with `sources:` filters and cycle
//! errors), `kind: mix` (weights sharing one count by largest remainder),
//! random sweeps, `kind: mined` reading back a `harness mine` index, and
//! the sweep outputs (per-parameter table and `sweep-<param>.png`, the same
//! bytes from a run and from a merge of shards).

use harness::shard::{Shard, merge_shards, write_shard};
use harness::suite::largest_remainder;
use harness::{Overrides, SuiteError, load_suite, parse_suite};
use harness_tests::{file_hash, run_into, temp_dir};
use std::path::{Path, PathBuf};

const AGENTS: &str = "agents:\n  - kind: constant_velocity\n  - kind: idm\n";

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn load(path: &Path) -> Result<harness::Suite, SuiteError> {
    load_suite(path, &Overrides::default())
}

fn position(e: &SuiteError) -> (String, u64, u64) {
    match e {
        SuiteError::At { path, line, column, .. } => (path.clone(), *line, *column),
        other => panic!("expected a positioned error, got: {other}"),
    }
}

fn ids(s: &harness::Suite) -> Vec<String> {
    s.sources
        .iter()
        .flat_map(|src| (0..src.count()).map(move |i| src.scene(i).unwrap().id))
        .collect()
}

#[test]
fn include_pulls_the_other_suites_sources() {
    let dir = temp_dir("include");
    write(
        &dir,
        "base.yaml",
        &format!(
            "name: base\nseed: 5\nscenarios:\n  - {{ name: a, kind: procedural, count: 3 }}\n  - {{ name: b, kind: procedural, count: 2, params: {{ lanes: 2 }} }}\n{AGENTS}"
        ),
    );
    let base = load(&dir.join("base.yaml")).unwrap();
    let all = write(
        &dir,
        "all.yaml",
        &format!(
            "name: all\nseed: 1\nscenarios:\n  - include: base.yaml\n  - {{ name: c, kind: procedural, count: 1 }}\n{AGENTS}"
        ),
    );
    let s = load(&all).unwrap();
    let names: Vec<&str> = s.sources.iter().map(|x| x.name()).collect();
    assert_eq!(names, ["a", "b", "c"]);
    // Included sources keep their own file's seed: the very same scenes.
    assert_eq!(ids(&s)[..5], ids(&base)[..]);

    let some = write(
        &dir,
        "some.yaml",
        &format!("name: some\nscenarios:\n  - include: base.yaml\n    sources: [b]\n{AGENTS}"),
    );
    let s = load(&some).unwrap();
    assert_eq!(s.sources.len(), 1);
    assert_eq!(ids(&s), ids(&base)[3..].to_vec());

    let missing = write(
        &dir,
        "missing.yaml",
        &format!("name: m\nscenarios:\n  - include: base.yaml\n    sources: [a, zz]\n{AGENTS}"),
    );
    let e = load(&missing).err().unwrap();
    assert_eq!(position(&e).1, 4, "{e}");
    assert!(
        e.to_string().contains("no source `zz`") && e.to_string().contains("a, b"),
        "{e}"
    );

    let extra = write(
        &dir,
        "extra.yaml",
        &format!("name: x\nscenarios:\n  - include: base.yaml\n    count: 3\n{AGENTS}"),
    );
    let e = load(&extra).err().unwrap();
    assert_eq!(position(&e).1, 4, "{e}");
}

#[test]
fn include_cycles_are_errors_with_a_position() {
    let dir = temp_dir("cycle");
    write(
        &dir,
        "a.yaml",
        &format!("name: a\nscenarios:\n  - {{ kind: procedural, count: 1 }}\n  - include: b.yaml\n{AGENTS}"),
    );
    write(
        &dir,
        "b.yaml",
        "name: b\nscenarios:\n  - name: other\n    kind: procedural\n    count: 1\n  - include: ./a.yaml\n",
    );
    let e = load(&dir.join("a.yaml")).err().unwrap();
    let (path, line, column) = position(&e);
    assert!(path.ends_with("b.yaml"), "{e}");
    assert_eq!((line, column), (6, 14), "{e}");
    assert!(e.to_string().contains("include cycle"), "{e}");
    // A file including itself.
    write(
        &dir,
        "self.yaml",
        &format!("name: s\nscenarios:\n  - include: self.yaml\n{AGENTS}"),
    );
    let e = load(&dir.join("self.yaml")).err().unwrap();
    assert!(e.to_string().contains("include cycle"), "{e}");
    // Errors inside an included file name that file.
    write(
        &dir,
        "bad.yaml",
        "name: bad\nscenarios:\n  - kind: procedural\n    count: 1\n    params: { lanez: 2 }\n",
    );
    write(
        &dir,
        "top.yaml",
        &format!("name: t\nscenarios:\n  - include: bad.yaml\n{AGENTS}"),
    );
    let e = load(&dir.join("top.yaml")).err().unwrap();
    let (path, line, _) = position(&e);
    assert!(path.ends_with("bad.yaml") && line == 5, "{e}");
}

#[test]
fn largest_remainder_is_exact_and_deterministic() {
    assert_eq!(largest_remainder(10, &[1.0, 1.0, 1.0]), [4, 3, 3]);
    assert_eq!(largest_remainder(10, &[3.0, 1.0]), [8, 2]);
    // Quotas 3.5, 1.75, 1.75: the two 0.75 remainders win.
    assert_eq!(largest_remainder(7, &[0.5, 0.25, 0.25]), [3, 2, 2]);
    assert_eq!(largest_remainder(1, &[1.0, 1.0]), [1, 0]);
    for total in [0u64, 1, 9, 100, 1001] {
        let w = [0.3, 2.0, 0.01, 1.7];
        assert_eq!(largest_remainder(total, &w).iter().sum::<u64>(), total);
    }
    assert_eq!(largest_remainder(5, &[]), Vec::<u64>::new());
}

const MIX: &str = "name: mix
seed: 3
scenarios:
  - name: blend
    kind: mix
    count: 10
    mix:
      - { name: straight, kind: procedural, weight: 2, params: { families: { straight: 1, curved: 0, merge: 0, intersection: 0 } } }
      - { name: merge, kind: procedural, weight: 1, params: { families: { straight: 0, curved: 0, merge: 1, intersection: 0 } } }
";

#[test]
fn a_mix_shares_its_count_by_weight() {
    let text = format!("{MIX}{AGENTS}");
    let s = parse_suite(&text, Path::new("mix.yaml"), &Overrides::default()).unwrap();
    assert_eq!(s.sources.len(), 1);
    assert_eq!(s.num_scenes(), 10);
    let tags: Vec<Vec<String>> = (0..10).map(|i| s.sources[0].scene(i).unwrap().tags).collect();
    let n = |t: &str| tags.iter().filter(|ts| ts.iter().any(|x| x == t)).count();
    assert_eq!((n("mix:straight"), n("mix:merge")), (7, 3));
    // Bad mixes point at the key.
    let e = parse_suite(
        &format!("{}{AGENTS}", MIX.replace("weight: 1,", "weight: 0,")),
        Path::new("bad.yaml"),
        &Overrides::default(),
    )
    .err()
    .unwrap();
    assert_eq!(position(&e).1, 9, "{e}");
    let e = parse_suite(
        &format!("{}{AGENTS}", MIX.replace("weight: 1,", "count: 4,")),
        Path::new("bad.yaml"),
        &Overrides::default(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("weight"), "{e}");
    let e = parse_suite(
        &format!("name: w\nscenarios:\n  - kind: procedural\n    count: 2\n    weight: 3\n{AGENTS}"),
        Path::new("bad.yaml"),
        &Overrides::default(),
    )
    .err()
    .unwrap();
    assert_eq!(position(&e).1, 5, "{e}");
}

const RANDOM: &str = "name: r
seed: 11
scenarios:
  - name: p
    kind: procedural
    count: 2
    sweep:
      random: 5
      params:
        lanes: { min: 2, max: 5 }
        density: { min: 10.0, max: 30.0 }
";

#[test]
fn random_sweeps_are_seeded_and_in_range() {
    let text = format!("{RANDOM}{AGENTS}");
    let s = parse_suite(&text, Path::new("r.yaml"), &Overrides::default()).unwrap();
    assert_eq!(s.sources.len(), 5);
    for src in &s.sources {
        let point = src.sweep.as_ref().unwrap();
        let lanes = point["lanes"].as_i64().unwrap();
        let density = point["density"].as_f64().unwrap();
        assert!(
            (2..=5).contains(&lanes) && (10.0..=30.0).contains(&density),
            "{}",
            src.name
        );
        assert_eq!(src.name, format!("p[density={},lanes={lanes}]", point["density"]));
        assert_eq!(src.entry, "p");
    }
    let names = |s: &harness::Suite| s.sources.iter().map(|x| x.name.clone()).collect::<Vec<_>>();
    let again = parse_suite(&text, Path::new("r.yaml"), &Overrides::default()).unwrap();
    assert_eq!(names(&s), names(&again));
    let reseeded = parse_suite(
        &text.replace("seed: 11", "seed: 12"),
        Path::new("r.yaml"),
        &Overrides::default(),
    )
    .unwrap();
    assert_ne!(names(&s), names(&reseeded));
    let e = parse_suite(
        &format!("{}{AGENTS}", RANDOM.replace("random: 5", "random: 0")),
        Path::new("bad.yaml"),
        &Overrides::default(),
    )
    .err()
    .unwrap();
    assert_eq!(position(&e).1, 8, "{e}");
    let e = parse_suite(
        &format!("{}{AGENTS}", RANDOM.replace("{ min: 2, max: 5 }", "{ min: 5, max: 2 }")),
        Path::new("bad.yaml"),
        &Overrides::default(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("min") && position(&e).1 == 8, "{e}");
}

#[test]
fn a_mined_index_reads_back_as_exactly_those_scenes() {
    let dir = temp_dir("mined");
    let corpus = write(
        &dir,
        "corpus.yaml",
        &format!("name: corpus\nseed: 21\nscenarios:\n  - {{ name: pool, kind: procedural, count: 40 }}\n{AGENTS}"),
    );
    let s = load(&corpus).unwrap();
    let src = &s.sources[0];
    let config = harness_scenarios::mining::MineConfig {
        top_k: Some(6),
        ..Default::default()
    };
    let selected = harness_scenarios::mining::mine(src.scenes.as_ref(), &config).unwrap();
    let want: Vec<String> = selected.iter().map(|(i, _)| src.scene(*i).unwrap().id).collect();
    // The document `harness mine` writes.
    let doc = serde_json::json!({
        "suite": s.name,
        "source": src.name,
        "scene_ids": want,
        "selection": harness_scenarios::mining::selection_json(&selected),
        "spec": src.spec,
    });
    let index = dir.join("mined").join("pool.json");
    std::fs::create_dir_all(index.parent().unwrap()).unwrap();
    std::fs::write(&index, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    let user = write(
        &dir,
        "hard.yaml",
        &format!(
            "name: hard\nscenarios:\n  - name: hard\n    kind: mined\n    params:\n      index: mined/pool.json\n{AGENTS}"
        ),
    );
    let hard = load(&user).unwrap();
    assert_eq!(ids(&hard), want);
    let tags = hard.sources[0].scene(0).unwrap().tags;
    assert!(tags.iter().any(|t| t.starts_with("mined:score=")), "{tags:?}");
    // `count` keeps the first (best) ones.
    let top = write(
        &dir,
        "top.yaml",
        &format!(
            "name: top\nscenarios:\n  - kind: mined\n    count: 2\n    params: {{ index: mined/pool.json }}\n{AGENTS}"
        ),
    );
    assert_eq!(ids(&load(&top).unwrap()), want[..2].to_vec());
    // A stale index (the source no longer gives the recorded scenes).
    let mut stale = doc.clone();
    stale["scene_ids"][0] = serde_json::json!("procedural-0/nope");
    std::fs::write(&index, serde_json::to_string(&stale).unwrap()).unwrap();
    let e = load(&user).err().unwrap();
    assert_eq!(position(&e).1, 6, "{e}");
    assert!(e.to_string().contains("mine again"), "{e}");
    // Unknown params and missing files point at the params.
    let bad = write(
        &dir,
        "bad.yaml",
        &format!("name: b\nscenarios:\n  - kind: mined\n    params:\n      index: nothere.json\n{AGENTS}"),
    );
    let e = load(&bad).err().unwrap();
    assert_eq!(position(&e).1, 5, "{e}");
    let bad = write(
        &dir,
        "bad2.yaml",
        &format!("name: b\nscenarios:\n  - kind: mined\n    params:\n      index: x.json\n      top: 3\n{AGENTS}"),
    );
    let e = load(&bad).err().unwrap();
    assert_eq!(position(&e).1, 6, "{e}");
    // Reliability item 20: an index that selects one scene twice, or none,
    // was accepted; both are now errors at the index.
    let mut doubled = doc.clone();
    let first = doubled["selection"]["selected"][0].clone();
    doubled["selection"]["selected"][1] = first;
    doubled.as_object_mut().unwrap().remove("scene_ids");
    std::fs::write(&index, serde_json::to_string(&doubled).unwrap()).unwrap();
    let e = load(&user).err().unwrap();
    assert!(e.to_string().contains("both scene"), "{e}");
    let mut empty = doc.clone();
    empty["selection"]["selected"] = serde_json::json!([]);
    std::fs::write(&index, serde_json::to_string(&empty).unwrap()).unwrap();
    let e = load(&user).err().unwrap();
    assert!(e.to_string().contains("selects no scene"), "{e}");
}

const SWEEP: &str = "name: sw
seed: 4
scenarios:
  - name: p
    kind: procedural
    count: 6
    sweep:
      lanes: [2, 3]
      families: [{ straight: 1, curved: 0, merge: 0, intersection: 0 }]
";

#[test]
fn sweeps_write_plots_and_tables_identically_from_run_and_merge() {
    let dir = temp_dir("sweep-suite");
    let path = write(&dir, "sw.yaml", &format!("{SWEEP}{AGENTS}"));
    let suite = load(&path).unwrap();
    let plain = run_into(&suite, 2, "sweep-plain");
    let report = std::fs::read_to_string(plain.join("report.md")).unwrap();
    assert!(report.contains("## Sweep `p`: collision by `lanes`"), "{report}");
    assert!(plain.join("sweep-lanes.png").exists());
    // A parameter whose values are not numbers gets a table but no plot.
    assert!(report.contains("collision by `families`") && !plain.join("sweep-families.png").exists());
    let dirs: Vec<PathBuf> = (0..2)
        .map(|k| {
            let shard = Shard::new(k, 2).unwrap();
            let opts = harness::RunOptions {
                threads: 2,
                progress: false,
                shard: Some(shard),
                cancel: None,
            };
            let records = harness::run_suite(&suite, &opts).unwrap();
            let d = temp_dir(&format!("sweep-shard-{k}"));
            write_shard(&suite, shard, &records, &d).unwrap();
            d
        })
        .collect();
    let merged = merge_shards(&dirs, &Default::default()).unwrap();
    let out = temp_dir("sweep-merged");
    harness::write_outputs(&merged.suite, &merged.records, &out).unwrap();
    for f in ["report.md", "sweep-lanes.png", "episodes.csv"] {
        assert_eq!(file_hash(&plain.join(f)), file_hash(&out.join(f)), "{f}");
    }
}

/// Shards of a suite whose included file changed between them do not
/// merge: the included text is part of the shard hash.
#[test]
fn editing_an_included_suite_between_shards_is_caught_at_merge() {
    let dir = temp_dir("include-shards");
    let base = "name: base\nseed: 3\nscenarios:\n  - { name: a, kind: procedural, count: 4 }\n";
    write(&dir, "base.yaml", base);
    let top = write(
        &dir,
        "top.yaml",
        &format!("name: top\nscenarios:\n  - include: base.yaml\n{AGENTS}"),
    );
    let run_shard = |k: u32| {
        let suite = load(&top).unwrap();
        let shard = Shard::new(k, 2).unwrap();
        let opts = harness::RunOptions {
            threads: 1,
            progress: false,
            shard: Some(shard),
            cancel: None,
        };
        let records = harness::run_suite(&suite, &opts).unwrap();
        let d = temp_dir(&format!("include-shard-{k}"));
        write_shard(&suite, shard, &records, &d).unwrap();
        (d, harness::shard::suite_hash(&suite))
    };
    let (d0, h0) = run_shard(0);
    // Same top-level text, different included source.
    write(&dir, "base.yaml", &base.replace("count: 4", "count: 5"));
    let (d1, h1) = run_shard(1);
    assert_ne!(h0, h1);
    let err = merge_shards(&[d0, d1], &Default::default())
        .err()
        .expect("must not merge");
    assert!(err.to_string().contains("suite hash"), "{err}");
}
