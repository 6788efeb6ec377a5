//! harness-viz on a fixed synthetic episode: recordings are byte-identical
//! across writes and replay to the same metrics and states, malformed files
//! are errors (not panics), and the bird's-eye PNG is deterministic and
//! pinned by a checked-in snapshot.

use harness_core::synthetic::benchmark_scene;
use harness_viz::{DecisionTrace, EpisodeMeta, EpisodeTrace, RecordedAction, RenderOptions};
use std::path::PathBuf;

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("harness-viz-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A weaving episode on the benchmark scene, with a trajectory plan and a
/// candidate set at every other decision so every drawing path runs.
fn episode() -> EpisodeTrace {
    let scene = benchmark_scene();
    let meta = EpisodeMeta {
        suite: "viz-test".into(),
        agent: "scripted".into(),
        scenario_index: 0,
        scenario_id: scene.id.clone(),
        episode: 0,
        seed: 1,
        action_repeat: 5,
        other_agents: Default::default(),
        metrics: Default::default(),
    };
    let t0 = scene.current_index;
    let mut decisions = Vec::new();
    let mut step = t0;
    let mut k = 0;
    while step + 1 < scene.num_steps() {
        let action = if k % 2 == 0 {
            RecordedAction::Bicycle {
                accel: 1.5,
                curvature: if k % 4 == 0 { 0.02 } else { -0.02 },
            }
        } else {
            RecordedAction::Trajectory {
                waypoints: (1..=10)
                    .map(|i| [1.2 * i as f64, 0.05 * i as f64, 0.01 * i as f64])
                    .collect(),
            }
        };
        let candidates = if k % 2 == 1 {
            (0..3)
                .map(|c| {
                    (1..=10)
                        .map(|i| [1.2 * i as f64, (c as f64 - 1.0) * 0.3 * i as f64, 0.0])
                        .collect()
                })
                .collect()
        } else {
            Vec::new()
        };
        decisions.push(DecisionTrace {
            step: step as u32,
            action,
            candidates,
        });
        step += 5;
        k += 1;
    }
    harness_viz::replay(&meta, &scene, &decisions).unwrap()
}

#[test]
fn recordings_are_byte_identical_and_replay_exactly() {
    let trace = episode();
    let dir = temp("rec");
    let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
    let stats = harness_viz::write_recording(&trace, &a).unwrap();
    harness_viz::write_recording(&trace, &b).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(stats.messages > 80, "{stats:?}");
    let rec = harness_viz::read_recording(&a).unwrap();
    assert_eq!(rec.scene, trace.scene);
    assert_eq!(rec.decisions, trace.decisions);
    let again = rec.replay(&a).unwrap();
    assert_eq!(again.meta.metrics, trace.meta.metrics);
    assert_eq!(again.states, trace.states);
    assert_eq!(again.steps, trace.steps);

    // What Foxglove needs: exact foxglove.* schema names with protobuf
    // encoding, decodable SceneUpdates in the one frame, JSON metrics.
    let bytes = std::fs::read(&a).unwrap();
    let mut topics = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        topics.insert(
            m.channel.topic.clone(),
            (schema.name.clone(), m.channel.message_encoding.clone()),
        );
        if m.channel.topic == "/scene" || m.channel.topic == "/map" {
            assert_eq!(schema.encoding, "protobuf");
            let u = <foxglove::messages::SceneUpdate as prost::Message>::decode(&m.data[..]).unwrap();
            assert!(u.entities.iter().all(|e| e.frame_id == "map"));
            if m.channel.topic == "/scene" {
                let objects = u.entities.iter().find(|e| e.id == "objects").unwrap();
                assert!(!objects.cubes.is_empty());
            }
        }
        if m.channel.topic == "/metrics" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert!(v["speed"].is_number() && v["progress"].is_number(), "{v}");
        }
    }
    assert_eq!(
        topics["/scene"],
        ("foxglove.SceneUpdate".to_string(), "protobuf".to_string())
    );
    assert_eq!(topics["/map"].0, "foxglove.SceneUpdate");
    assert_eq!(topics["/metrics"].1, "json");
}

#[test]
fn malformed_recordings_are_errors() {
    let trace = episode();
    let dir = temp("bad");
    let good = dir.join("good.mcap");
    harness_viz::write_recording(&trace, &good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("garbage.mcap", b"definitely not an mcap file".to_vec()),
        ("empty.mcap", Vec::new()),
        ("half.mcap", bytes[..bytes.len() / 2].to_vec()),
        ("tail.mcap", bytes[bytes.len() / 3..].to_vec()),
    ];
    for (name, data) in cases {
        let p = dir.join(name);
        std::fs::write(&p, data).unwrap();
        let err = harness_viz::read_recording(&p).and_then(|r| r.replay(&p).map(|_| ()));
        let msg = err.expect_err(name).to_string();
        assert!(msg.contains(name), "{msg}");
    }
    // A scene corpus is a valid MCAP but not a recording.
    let corpus = dir.join("corpus.mcap");
    harness_scenarios::mcap_corpus::write_corpus(std::slice::from_ref(&trace.scene), &corpus).unwrap();
    let msg = harness_viz::read_recording(&corpus).unwrap_err().to_string();
    assert!(msg.contains("/harness/episode"), "{msg}");
}

#[test]
fn bird_eye_png_is_deterministic_and_pinned() {
    let trace = episode();
    let dir = temp("png");
    let opts = RenderOptions {
        width: 320,
        height: 320,
        step: None,
        focus: None,
    };
    let (a, b) = (dir.join("a.png"), dir.join("b.png"));
    harness_viz::render_png(&trace.scene, Some(&trace), &opts, &a).unwrap();
    harness_viz::render_png(&trace.scene, Some(&trace), &opts, &b).unwrap();
    let png = std::fs::read(&a).unwrap();
    assert_eq!(png, std::fs::read(&b).unwrap(), "PNG encoding is not deterministic");
    assert_eq!(&png[1..4], b"PNG");
    assert!(png.len() < 30_000, "thumbnail is {} bytes", png.len());
    // The checked-in snapshot; HARNESS_UPDATE_SNAPSHOTS=1 rewrites it after
    // an intended change of the drawing (look at it before committing).
    let snap = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots/bev-320.png");
    if std::env::var_os("HARNESS_UPDATE_SNAPSHOTS").is_some() || !snap.exists() {
        std::fs::write(&snap, &png).unwrap();
    }
    assert!(
        std::fs::read(&snap).unwrap() == png,
        "{} differs from the render",
        snap.display()
    );
    // A scene alone (no episode) and a chosen step draw too.
    let c = dir.join("scene.png");
    harness_viz::render_png(&trace.scene, None, &opts, &c).unwrap();
    let d = dir.join("step.png");
    harness_viz::render_png(
        &trace.scene,
        Some(&trace),
        &RenderOptions { step: Some(30), ..opts },
        &d,
    )
    .unwrap();
    assert_ne!(std::fs::read(&c).unwrap(), png);
    assert_ne!(std::fs::read(&d).unwrap(), png);
    let f = dir.join("focus.png");
    let focused = RenderOptions {
        focus: Some(25.0),
        ..opts
    };
    harness_viz::render_png(&trace.scene, Some(&trace), &focused, &f).unwrap();
    assert_ne!(std::fs::read(&f).unwrap(), png);
}
