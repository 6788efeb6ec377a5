//! Waymax parity (issue 11), end to end:
//! - the same procedural scenes written as WOMD `Scenario` records and as
//!   WOMD `tf.Example` records give byte-identical episode and step rows
//!   (up to the scene-id prefix and format tag each reader adds);
//! - suites/waymax-womd.yaml resolves on a WOMD-shaped tree
//!   (`uncompressed/tf_example/{training,validation}`) given by
//!   `--data-root`;
//! - on the real WOMD samples (../shared/data, skipped when absent), an
//!   independent re-implementation of Waymax's two rules (its
//!   `has_overlap` corner projections on the logged sizes, its signed
//!   `cross_prior < cross` offroad sign) agrees with the simulator's
//!   per-step flags on every step of the expert's closed-loop episodes with
//!   every vehicle valid at step 10 as the ego, and the steps the two old rules
//!   (imputed sizes, the |cross| comparison) flagged differently are
//!   counted and printed.

use harness::Overrides;
use harness_core::geometry::{OrientedBox, cross};
use harness_core::{Action, AgentMemory, Decision, EpisodeRecord, Scene, SceneGeometry, SimConfig, Simulation};
use harness_reports::frames::{csv_bytes, episodes_frame, steps_frame};
use harness_scenarios::readers::{womd_tf_example, womd_tfrecord};
use harness_scenarios::{SourceContext, build_source};
use std::path::{Path, PathBuf};

fn procedural_scenes(count: u64, seed: u64) -> Vec<Scene> {
    let ctx = SourceContext {
        seed,
        suite_dir: PathBuf::from("."),
        data_root: None,
    };
    let source = build_source("procedural", Some(count), &serde_json::Value::Null, &ctx).unwrap();
    (0..source.len()).map(|i| source.scene(i).unwrap()).collect()
}

/// The suite text running the non-learned agents on one log_replay source.
fn suite_text(format: &str) -> String {
    format!(
        "name: parity-{format}\nseed: 3\nscenarios:\n  - name: logs\n    kind: log_replay\n    params:\n      format: \
         {format}\n      data_root: logs\n      ego: sdc\nagents:\n  - kind: expert\n  - kind: constant_velocity\n  - \
         kind: idm\n  - name: heuristic-best\n    kind: heuristic_best\n"
    )
}

/// Records of `format`'s suite over the folder `dir` (which holds `logs/`),
/// with the format-specific parts made equal: the scene-id prefix and the
/// reader's format tag.
fn run(dir: &Path, format: &str, prefix: &str, tag: &str) -> Vec<EpisodeRecord> {
    let path = dir.join("suite.yaml");
    let mut suite =
        harness::parse_suite(&suite_text(format), &path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    suite.sim.record_steps = true;
    let mut records = harness::run_suite(
        &suite,
        &harness::RunOptions {
            threads: 2,
            progress: false,
            shard: None,
            cancel: None,
        },
    )
    .unwrap();
    for r in &mut records {
        r.scenario_id = r
            .scenario_id
            .strip_prefix(prefix)
            .unwrap_or_else(|| panic!("{} has no {prefix} prefix", r.scenario_id))
            .to_string();
        let before = r.tags.len();
        r.tags.retain(|t| t != tag);
        assert_eq!(r.tags.len() + 1, before, "{}: the format tag", r.scenario_id);
    }
    records
}

#[test]
fn scenario_and_tf_example_give_byte_identical_episode_rows() {
    // What both formats hold: tf.Example's f32 and inferred lane graph.
    let scenes: Vec<Scene> = procedural_scenes(16, 21)
        .iter()
        .map(|s| womd_tfrecord::as_stored(&womd_tf_example::as_stored(s)))
        .collect();
    let root = harness_tests::temp_dir("parity");
    let (a, b) = (root.join("scenario"), root.join("tf-example"));
    for d in [&a, &b] {
        std::fs::create_dir_all(d.join("logs")).unwrap();
    }
    // The same file name in both, so the `source` column agrees too.
    let name = "scenes.tfrecord-00000-of-00001";
    womd_tfrecord::write_file(&a.join("logs").join(name), &scenes).unwrap();
    womd_tf_example::write_file(&b.join("logs").join(name), &scenes).unwrap();

    let ctx = |dir: &Path| SourceContext {
        seed: 3,
        suite_dir: dir.to_path_buf(),
        data_root: None,
    };
    let sa = build_source(
        "log_replay",
        None,
        &serde_json::json!({"format": "womd_tfrecord", "data_root": "logs"}),
        &ctx(&a),
    )
    .unwrap();
    let sb = build_source(
        "log_replay",
        None,
        &serde_json::json!({"format": "womd_tf_example", "data_root": "logs"}),
        &ctx(&b),
    )
    .unwrap();
    assert_eq!(sa.len(), sb.len());
    assert!(sa.len() >= 12, "{} scenes", sa.len());
    // The scenes agree field by field, except the directions the tf.Example
    // stores (the Scenario reader derives them), the id prefix and tag.
    for i in 0..sa.len() {
        let (x, mut y) = (sa.scene(i).unwrap(), sb.scene(i).unwrap());
        for p in &mut y.map {
            p.dirs.clear();
        }
        assert_eq!(x.objects, y.objects, "{}", x.id);
        assert_eq!(x.log, y.log, "{}", x.id);
        assert_eq!(x.map, y.map, "{}", x.id);
        assert_eq!(x.traffic_lights, y.traffic_lights, "{}", x.id);
        assert_eq!(x.route, y.route, "{}", x.id);
    }

    let ra = run(&a, "womd_tfrecord", "womd-tfrecord/", womd_tfrecord::FORMAT_TAG);
    let rb = run(&b, "womd_tf_example", "womd-tf-example/", womd_tf_example::FORMAT_TAG);
    assert_eq!(ra.len(), 4 * sa.len() as usize);
    let episodes = |r: &[EpisodeRecord]| csv_bytes(&episodes_frame(r).unwrap()).unwrap();
    let steps = |r: &[EpisodeRecord]| csv_bytes(&steps_frame(r).unwrap()).unwrap();
    let (ea, eb) = (episodes(&ra), episodes(&rb));
    if ea != eb {
        let (ta, tb) = (String::from_utf8_lossy(&ea), String::from_utf8_lossy(&eb));
        for (la, lb) in ta.lines().zip(tb.lines()) {
            if la != lb {
                panic!("episode rows differ:\n  Scenario:   {la}\n  tf.Example: {lb}");
            }
        }
    }
    assert_eq!(steps(&ra), steps(&rb), "step rows differ");
    // The route metrics are defined on these scenes (lanes, a route).
    assert!(
        ra.iter()
            .all(|r| r.metrics.sdc_wrongway.is_some() && r.metrics.sdc_progression.is_some())
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn waymax_womd_suite_resolves_on_a_womd_tree() {
    let root = harness_tests::temp_dir("womd-tree");
    let uncompressed = root.join("uncompressed");
    for (split, seed) in [("training", 31), ("validation", 32)] {
        let dir = uncompressed.join("tf_example").join(split);
        std::fs::create_dir_all(&dir).unwrap();
        for shard in 0..2u64 {
            let scenes = procedural_scenes(3, seed * 10 + shard);
            let name = format!("{split}_tfexample.tfrecord-{shard:05}-of-00002");
            womd_tf_example::write_file(&dir.join(name), &scenes).unwrap();
        }
    }
    let path = harness_tests::repo_root().join("suites/waymax-womd.yaml");
    let overrides = Overrides {
        data_root: Some(uncompressed.clone()),
        mode: harness::BuildMode::Check,
        ..Overrides::default()
    };
    let suite = harness::load_suite(&path, &overrides).unwrap_or_else(|e| panic!("{e}"));
    // Validation shards only: 2 files x 3 scenes.
    assert_eq!(suite.num_scenes(), 6);
    let names = suite.agent_names();
    assert!(names.contains(&"bc-highest".to_string()) && names.contains(&"cimrl".to_string()));
    let all = suite.tables.iter().find(|t| t.name == "All metrics").unwrap();
    let listed: Vec<String> = all.metrics.iter().map(|m| m.to_string()).collect();
    for m in ["sdc_wrongway", "sdc_off_route", "sdc_progression"] {
        assert!(listed.contains(&m.to_string()), "{m}");
    }
    // Without --data-root the suite says what it needs.
    let e = harness::load_suite(
        &path,
        &Overrides {
            mode: harness::BuildMode::Check,
            ..Overrides::default()
        },
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("data_root") || e.contains("data-root"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}

// ---- The two rules on the real WOMD samples, re-implemented from Waymax ----

/// Waymax `has_overlap` (utils/geometry.py), re-stated: project both boxes'
/// corners on each box's two axes; overlap iff min(max) - max(min) > 0 on
/// all four.
fn waymax_overlap(a: &OrientedBox, b: &OrientedBox) -> bool {
    let one_way = |first: &OrientedBox, second: &OrientedBox| {
        let (s, c) = first.yaw.sin_cos();
        [[c, s], [-s, c]].iter().all(|ax| {
            let proj = |o: &OrientedBox| {
                let ps = o.corners().map(|p| p[0] * ax[0] + p[1] * ax[1]);
                (
                    ps.iter().copied().fold(f64::INFINITY, f64::min),
                    ps.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                )
            };
            let ((amin, amax), (bmin, bmax)) = (proj(first), proj(second));
            amax.min(bmax) - amin.max(bmin) > 0.0
        })
    };
    one_way(a, b) && one_way(b, a)
}

/// The flattened road-edge points of a map: xy, direction, polyline.
struct Edges {
    pts: Vec<[f64; 2]>,
    dirs: Vec<[f64; 2]>,
    line: Vec<usize>,
}

fn edges_of(scene: &Scene) -> Edges {
    let mut e = Edges {
        pts: Vec::new(),
        dirs: Vec::new(),
        line: Vec::new(),
    };
    for (li, pl) in scene.map.iter().enumerate().filter(|(_, p)| p.kind.is_road_edge()) {
        let pts: Vec<[f64; 2]> = pl
            .points
            .iter()
            .copied()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .collect();
        if pts.len() < 2 {
            continue;
        }
        for k in 0..pts.len() {
            let (a, b) = if k + 1 < pts.len() {
                (pts[k], pts[k + 1])
            } else {
                (pts[k - 1], pts[k])
            };
            let d = [b[0] - a[0], b[1] - a[1]];
            let n = d[0].hypot(d[1]);
            e.dirs.push(if n > 0.0 { [d[0] / n, d[1] / n] } else { [0.0, 0.0] });
            e.pts.push(pts[k]);
            e.line.push(li);
        }
    }
    e
}

/// Waymax's signed distance (metrics/roadgraph.py) by brute force; `signed`
/// false applies the old |cross| comparison instead.
fn signed_distance(e: &Edges, q: [f64; 2], signed: bool) -> Option<f64> {
    let i = (0..e.pts.len()).min_by(|&a, &b| {
        let d = |k: usize| (e.pts[k][0] - q[0]).powi(2) + (e.pts[k][1] - q[1]).powi(2);
        d(a).total_cmp(&d(b)).then(a.cmp(&b))
    })?;
    let to_q = [q[0] - e.pts[i][0], q[1] - e.pts[i][1]];
    let mut c = cross(to_q, e.dirs[i]);
    if i > 0 && e.line[i - 1] == e.line[i] {
        let cp = cross(to_q, e.dirs[i - 1]);
        if (signed && cp < c) || (!signed && cp.abs() < c.abs()) {
            c = cp;
        }
    }
    Some(
        to_q[0].hypot(to_q[1])
            * if c > 0.0 {
                1.0
            } else if c < 0.0 {
                -1.0
            } else {
                0.0
            },
    )
}

#[test]
fn waymax_rules_agree_per_step_on_the_real_womd_samples() {
    let dir = harness_tests::repo_root().join("../shared/data/womd-json");
    if !dir.is_dir() {
        eprintln!(
            "NOTICE: {} is absent; skipping the per-step Waymax agreement",
            dir.display()
        );
        return;
    }
    // Every vehicle valid at the current index is an ego in turn (parked
    // ones too, unlike `ego: every_vehicle`), its episode as long as its log.
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let mut scenes = Vec::new();
    for f in &files {
        let rec = harness_scenarios::readers::womd_json::read_file(f).unwrap();
        let name = f.file_stem().unwrap().to_string_lossy().into_owned();
        for i in 0..rec.objects.len() {
            // (An ego logged at the current step only has no closed loop:
            // its scene is refused, as it would have no step to compare.)
            if rec.objects[i].kind == harness_core::ObjectType::Vehicle
                && rec.log.is_valid(i, rec.current_index)
                && rec.valid_run_from_current(i) >= 2
            {
                let id = format!("womd-json/{name}/ego{}", rec.objects[i].id);
                scenes.push(rec.into_scene(i, id, name.clone()).unwrap());
            }
        }
    }
    let expert = harness_agents::build_agent("expert", "expert", &serde_json::Value::Null).unwrap();
    let (mut episodes, mut steps) = (0, 0);
    let (mut overlap_agree, mut offroad_agree) = (0, 0);
    let (mut overlap_changed, mut offroad_changed) = (0, 0);
    let (mut overlap_old, mut overlap_new, mut offroad_old, mut offroad_new) = (0, 0, 0, 0);
    let mut examples: Vec<String> = Vec::new();
    // Egos whose overlap count changed: (old, new) overlap steps.
    let mut per_ego: std::collections::BTreeMap<String, (u32, u32)> = Default::default();
    for scene in &scenes {
        let geo = SceneGeometry::new(scene);
        let cfg = SimConfig {
            record_steps: true,
            ..SimConfig::default()
        };
        let mut sim = Simulation::new(scene, &geo, cfg);
        let mut rng = harness_core::rng::derive_rng(0, &scene.id, 0, "agent");
        let mut mem: AgentMemory = expert.begin_episode(&sim.observation());
        while !sim.done() {
            let a: Vec<Action> = expert
                .act(&mut [Decision {
                    obs: sim.observation(),
                    rng: &mut rng,
                    memory: &mut mem,
                }])
                .unwrap();
            sim.apply(&a[0]);
        }
        let traj = sim.trajectories().clone();
        let (_, records) = sim.finish();
        let edges = edges_of(scene);
        episodes += 1;
        for r in &records {
            let t = r.step as usize;
            steps += 1;
            let ego = scene.sdc;
            let boxes: Vec<Option<(OrientedBox, OrientedBox)>> = (0..scene.num_objects())
                .map(|j| {
                    traj.is_valid(j, t).then(|| {
                        let s = traj.state(j, t);
                        let o = &scene.objects[j];
                        let (il, iw) = if o.length == 0.0 || o.width == 0.0 {
                            o.kind.typical_size()
                        } else {
                            (o.length, o.width)
                        };
                        (
                            OrientedBox::new(s.x, s.y, o.length, o.width, s.yaw),
                            OrientedBox::new(s.x, s.y, il, iw, s.yaw),
                        )
                    })
                })
                .collect();
            let (ego_box, ego_imputed) = boxes[ego].unwrap();
            let others = (0..boxes.len()).filter(|&j| j != ego).filter_map(|j| boxes[j]);
            let (mut new, mut old) = (false, false);
            for (logged, imputed) in others {
                new |= waymax_overlap(&ego_box, &logged);
                old |= waymax_overlap(&ego_imputed, &imputed);
            }
            let corners = ego_box.corners();
            let off = |signed: bool| {
                corners
                    .iter()
                    .any(|&c| signed_distance(&edges, c, signed).is_some_and(|d| d > 0.0))
            };
            let (off_new, off_old) = (off(true), off(false));
            overlap_agree += (new == r.overlap) as u32;
            offroad_agree += (off_new == r.offroad) as u32;
            overlap_changed += (new != old) as u32;
            offroad_changed += (off_new != off_old) as u32;
            overlap_old += old as u32;
            overlap_new += new as u32;
            offroad_old += off_old as u32;
            offroad_new += off_new as u32;
            if off_new != off_old && examples.len() < 12 {
                examples.push(format!("{} step {t}: offroad {off_old} -> {off_new}", scene.id));
            }
            let e = per_ego.entry(scene.id.clone()).or_default();
            e.0 += old as u32;
            e.1 += new as u32;
        }
    }
    eprintln!(
        "Waymax rules on the real WOMD samples: {episodes} expert episodes (every vehicle valid at step 10 as ego), {steps} \
         steps.\n  simulator vs re-implemented Waymax rules: overlap agrees on {overlap_agree}/{steps} steps, offroad \
         on {offroad_agree}/{steps}.\n  old vs new rules: overlap steps {overlap_old} -> {overlap_new} \
         ({overlap_changed} steps changed), offroad steps {offroad_old} -> {offroad_new} ({offroad_changed} changed)."
    );
    for e in &examples {
        eprintln!("  {e}");
    }
    for (ego, (old, new)) in per_ego.iter().filter(|(_, (o, n))| o != n) {
        eprintln!("  {ego}: overlap steps {old} -> {new}");
    }
    assert_eq!(overlap_agree, steps, "overlap disagrees with Waymax's rule");
    assert_eq!(offroad_agree, steps, "offroad disagrees with Waymax's rule");
    assert!(episodes > 100);
}
