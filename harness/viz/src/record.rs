//! MCAP recordings of an episode trace, for Foxglove and for replay.
//!
//! Topics (every 3D entity in the one frame `map`, so the 3D panel needs no
//! transform):
//! - `/map` (foxglove.SceneUpdate, once at the first step): lanes, road
//!   lines, road edges, crosswalks and the ego route as line primitives. It
//!   is its own topic because Foxglove backfills the last message of each
//!   topic on a seek, so the static map survives seeking.
//! - `/scene` (foxglove.SceneUpdate, every step): boxes as cubes coloured by
//!   role (ego, vehicles, pedestrians, cyclists), red while in contact with
//!   the ego; the log ghost of the ego; the ego trail; the plan in force
//!   and the candidate set it was chosen from.
//! - `/metrics` (JSON, jsonschema, every simulated step): overlap, offroad,
//!   edge distance, progress, speed, log divergence, accel, curvature; the
//!   Plot panel plots `/metrics.speed` etc.
//! - `/harness/episode`, `/harness/scene`, `/harness/action` (JSON): the
//!   episode's identity and metrics, the full scene, and every decision's
//!   executed action and candidate set, which is all `replay` needs.
//!
//! Log time is sim time (scene step x 0.1 s): with single-threaded zstd and
//! a fixed library string the file is byte-identical across runs.

use crate::VizError;
use crate::trace::{DecisionTrace, EpisodeMeta, EpisodeTrace, waypoints_to_world};
use foxglove::Encode;
use foxglove::messages::{
    Color, CubePrimitive, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3,
    line_primitive,
};
use harness_core::geometry::{OrientedBox, boxes_overlap};
use harness_core::{MapFeatureKind, ObjectType, Scene, Trajectories};
use harness_scenarios::mcap_corpus::{SCENE_SCHEMA, SCENE_TOPIC, decode_json, read_messages, scene_json_schema};
use std::collections::BTreeMap;
use std::path::Path;

/// The one coordinate frame of every entity.
pub const FRAME_ID: &str = "map";
pub const SCENE_UPDATES_TOPIC: &str = "/scene";
pub const MAP_TOPIC: &str = "/map";
pub const METRICS_TOPIC: &str = "/metrics";
pub const EPISODE_TOPIC: &str = "/harness/episode";
pub const ACTION_TOPIC: &str = "/harness/action";

const STEP_NS: u64 = 100_000_000;

/// Size and content counts of a written recording.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingStats {
    pub bytes: u64,
    pub messages: u64,
}

/// What a recording holds for replay.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeRecording {
    pub meta: EpisodeMeta,
    pub scene: Scene,
    pub decisions: Vec<DecisionTrace>,
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

const RED: (f64, f64, f64) = (0.95, 0.12, 0.1);

fn role_color(kind: ObjectType, ego: bool) -> (f64, f64, f64) {
    if ego {
        return (0.1, 0.45, 0.95);
    }
    match kind {
        ObjectType::Vehicle => (0.6, 0.6, 0.65),
        ObjectType::Pedestrian => (1.0, 0.6, 0.1),
        ObjectType::Cyclist => (0.85, 0.35, 0.85),
        ObjectType::Other => (0.45, 0.45, 0.45),
    }
}

fn stamp(t: usize) -> Option<Timestamp> {
    let ns = t as u64 * STEP_NS;
    Some(Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32))
}

fn yaw_pose(x: f64, y: f64, z: f64, yaw: f64) -> Option<Pose> {
    let (s, c) = (0.5 * yaw).sin_cos();
    Some(Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }),
    })
}

fn line(points: &[[f64; 2]], z: f64, thickness: f64, c: Option<Color>, closed: bool) -> LinePrimitive {
    let kind = if closed {
        line_primitive::Type::LineLoop
    } else {
        line_primitive::Type::LineStrip
    };
    LinePrimitive {
        r#type: kind as i32,
        pose: yaw_pose(0.0, 0.0, 0.0, 0.0),
        thickness,
        scale_invariant: false,
        points: points.iter().map(|p| Point3 { x: p[0], y: p[1], z }).collect(),
        color: c,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(t: usize, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: stamp(t),
        frame_id: FRAME_ID.to_string(),
        id: id.to_string(),
        // No lifetime: an entity lasts until the next update of the same id.
        lifetime: None,
        frame_locked: false,
        ..Default::default()
    }
}

/// The static map as one SceneUpdate.
fn map_update(scene: &Scene, t0: usize) -> SceneUpdate {
    let mut e = entity(t0, "map");
    for p in &scene.map {
        if p.points.len() < 2 && p.kind != MapFeatureKind::StopSign {
            continue;
        }
        use MapFeatureKind::*;
        let (z, th, c, closed) = match p.kind {
            k if k.is_lane() => (0.01, 0.1, color(0.45, 0.55, 0.7, 0.6), false),
            k if k.is_road_edge() => (0.03, 0.3, color(0.05, 0.05, 0.05, 1.0), false),
            RoadLineBrokenSingleYellow
            | RoadLineBrokenDoubleYellow
            | RoadLineSolidSingleYellow
            | RoadLineSolidDoubleYellow
            | RoadLinePassingDoubleYellow => (0.02, 0.15, color(0.95, 0.8, 0.1, 1.0), false),
            Crosswalk => (0.02, 0.2, color(0.9, 0.9, 0.9, 1.0), true),
            SpeedBump | Driveway => (0.02, 0.15, color(0.6, 0.5, 0.3, 1.0), true),
            StopSign => continue,
            _ => (0.02, 0.12, color(0.95, 0.95, 0.95, 1.0), false),
        };
        e.lines.push(line(&p.points, z, th, c, closed));
    }
    if scene.route.len() >= 2 {
        e.lines
            .push(line(&scene.route, 0.04, 0.2, color(0.2, 0.8, 0.3, 0.5), false));
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![e],
    }
}

/// Boxes of every valid object at `t` in `traj`.
fn boxes_at(scene: &Scene, traj: &Trajectories, t: usize) -> Vec<Option<OrientedBox>> {
    scene
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            traj.is_valid(i, t).then(|| {
                let s = traj.state(i, t);
                OrientedBox::new(s.x, s.y, o.length, o.width, s.yaw)
            })
        })
        .collect()
}

/// Objects in contact with the ego at step `t` (ego included when any).
pub fn contacts_at(scene: &Scene, traj: &Trajectories, t: usize) -> Vec<bool> {
    let boxes = boxes_at(scene, traj, t);
    let mut hit = vec![false; boxes.len()];
    if let Some(ego) = boxes[scene.sdc] {
        for (j, b) in boxes.iter().enumerate() {
            if j != scene.sdc
                && let Some(b) = b
                && boxes_overlap(&ego, b)
            {
                hit[j] = true;
                hit[scene.sdc] = true;
            }
        }
    }
    hit
}

/// The dynamic scene at step `t`.
fn scene_update(trace: &EpisodeTrace, t: usize) -> SceneUpdate {
    let scene = &trace.scene;
    let traj = &trace.states;
    let hit = contacts_at(scene, traj, t);
    let mut objects = entity(t, "objects");
    for (i, o) in scene.objects.iter().enumerate() {
        if !traj.is_valid(i, t) {
            continue;
        }
        let s = traj.state(i, t);
        let (r, g, b) = if hit[i] {
            RED
        } else {
            role_color(o.kind, i == scene.sdc)
        };
        let h = if o.height > 0.0 { o.height } else { 1.5 };
        // Zero-size objects (logged so, never colliding) drawn at a typical size.
        let (length, width) = o.display_size();
        objects.cubes.push(CubePrimitive {
            pose: yaw_pose(s.x, s.y, 0.5 * h, s.yaw),
            size: Some(Vector3 {
                x: length,
                y: width,
                z: h,
            }),
            color: color(r, g, b, 0.9),
        });
    }
    let mut ghost = entity(t, "log_ghost");
    let ego = scene.sdc;
    if scene.log.is_valid(ego, t) {
        let s = scene.log.state(ego, t);
        let (length, width) = scene.objects[ego].display_size();
        ghost.cubes.push(CubePrimitive {
            pose: yaw_pose(s.x, s.y, 0.05, s.yaw),
            size: Some(Vector3 {
                x: length,
                y: width,
                z: 0.1,
            }),
            color: color(0.2, 0.85, 0.35, 0.35),
        });
    }
    let mut plan = entity(t, "plan");
    let t0 = scene.current_index;
    let trail: Vec<[f64; 2]> = (t0..=t)
        .filter(|&k| traj.is_valid(ego, k))
        .map(|k| [traj.x[traj.idx(ego, k)], traj.y[traj.idx(ego, k)]])
        .collect();
    if trail.len() >= 2 {
        plan.lines
            .push(line(&trail, 0.06, 0.25, color(0.1, 0.45, 0.95, 0.8), false));
    }
    if let Some(d) = trace.decision_at(t)
        && traj.is_valid(ego, d.step as usize)
    {
        let origin = traj.state(ego, d.step as usize);
        for c in &d.candidates {
            let pts = waypoints_to_world(&origin, c);
            if pts.len() >= 2 {
                plan.lines
                    .push(line(&pts, 0.07, 0.08, color(0.7, 0.7, 0.75, 0.6), false));
            }
        }
        if let Some(w) = d.action.waypoints() {
            let mut pts = vec![[origin.x, origin.y]];
            pts.extend(waypoints_to_world(&origin, w));
            plan.lines
                .push(line(&pts, 0.08, 0.2, color(0.0, 0.85, 0.95, 1.0), false));
        }
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![objects, ghost, plan],
    }
}

/// The JSON schema of `/metrics` (what the Plot panel can plot).
fn metrics_schema() -> Vec<u8> {
    let num = serde_json::json!({"type": "number"});
    let mut props = serde_json::Map::new();
    for k in [
        "step",
        "time",
        "overlap",
        "offroad",
        "edge_distance",
        "progress",
        "speed",
        "log_divergence",
        "accel",
        "curvature",
    ] {
        props.insert(k.to_string(), num.clone());
    }
    serde_json::to_vec(&serde_json::json!({
        "title": "harness.StepMetrics",
        "type": "object",
        "properties": props,
    }))
    .unwrap_or_default()
}

fn object_schema(title: &str) -> Vec<u8> {
    format!(r#"{{"title":"{title}","type":"object"}}"#).into_bytes()
}

/// Writes the recording of `trace` at `path`.
pub fn write_recording(trace: &EpisodeTrace, path: &Path) -> Result<RecordingStats, VizError> {
    let p = path.display().to_string();
    let io = |m: String| VizError::Io {
        path: p.clone(),
        message: m,
    };
    // A temporary file renamed when complete (harness-core's AtomicFile):
    // a killed run never leaves a truncated recording under a final name.
    let file = harness_core::fsio::AtomicFile::create(path).map_err(|e| io(format!("cannot create: {e}")))?;
    let mut w = harness_scenarios::mcap_corpus::write_options()
        .create(file)
        .map_err(|e| io(e.to_string()))?;
    let fox = <SceneUpdate as Encode>::get_schema().ok_or_else(|| io("foxglove.SceneUpdate has no schema".into()))?;
    let channel = |w: &mut mcap::Writer<_>, name: &str, encoding: &str, data: &[u8], topic: &str, msg: &str| {
        let schema = w.add_schema(name, encoding, data).map_err(|e| io(e.to_string()))?;
        w.add_channel(schema, topic, msg, &BTreeMap::new())
            .map_err(|e| io(e.to_string()))
    };
    let ch_map = channel(&mut w, &fox.name, &fox.encoding, &fox.data, MAP_TOPIC, "protobuf")?;
    let ch_scene = channel(
        &mut w,
        &fox.name,
        &fox.encoding,
        &fox.data,
        SCENE_UPDATES_TOPIC,
        "protobuf",
    )?;
    let ch_metrics = channel(
        &mut w,
        "harness.StepMetrics",
        "jsonschema",
        &metrics_schema(),
        METRICS_TOPIC,
        "json",
    )?;
    let ch_episode = channel(
        &mut w,
        "harness.Episode",
        "jsonschema",
        &object_schema("harness.Episode"),
        EPISODE_TOPIC,
        "json",
    )?;
    let ch_harness_scene = channel(
        &mut w,
        SCENE_SCHEMA,
        "jsonschema",
        scene_json_schema(),
        SCENE_TOPIC,
        "json",
    )?;
    let ch_action = channel(
        &mut w,
        "harness.Decision",
        "jsonschema",
        &object_schema("harness.Decision"),
        ACTION_TOPIC,
        "json",
    )?;
    let mut seq: BTreeMap<u16, u32> = BTreeMap::new();
    let mut messages = 0u64;
    let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: usize, data: &[u8]| {
        let s = seq.entry(ch).or_insert(0);
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: *s,
            log_time: t as u64 * STEP_NS,
            publish_time: t as u64 * STEP_NS,
        };
        *s += 1;
        messages += 1;
        w.write_to_known_channel(&header, data).map_err(|e| io(e.to_string()))
    };
    let json = |v: &dyn erased::Ser| v.to_json().map_err(|e| io(e.to_string()));
    let proto = |u: &SceneUpdate| prost::Message::encode_to_vec(u);

    let scene = &trace.scene;
    let t0 = scene.current_index;
    put(&mut w, ch_episode, t0, &json(&trace.meta)?)?;
    put(&mut w, ch_harness_scene, t0, &json(scene)?)?;
    put(&mut w, ch_map, t0, &proto(&map_update(scene, t0)))?;
    let mut decisions = trace.decisions.iter().peekable();
    let mut records = trace.steps.iter().peekable();
    for t in t0..scene.num_steps() {
        while let Some(d) = decisions.next_if(|d| d.step as usize == t) {
            put(&mut w, ch_action, t, &json(d)?)?;
        }
        put(&mut w, ch_scene, t, &proto(&scene_update(trace, t)))?;
        while let Some(r) = records.next_if(|r| r.step as usize == t) {
            let mut m = serde_json::json!({
                "step": r.step,
                "time": r.step as f64 * harness_core::DT,
                "overlap": r.overlap as u8,
                "offroad": r.offroad as u8,
                "progress": r.progress,
                "speed": r.vx.hypot(r.vy),
                "accel": r.accel,
                "curvature": r.curvature,
            });
            if let Some(d) = r.edge_distance {
                m["edge_distance"] = d.into();
            }
            if let Some(d) = r.log_divergence {
                m["log_divergence"] = d.into();
            }
            put(&mut w, ch_metrics, t, &json(&m)?)?;
        }
    }
    w.finish().map_err(|e| io(e.to_string()))?;
    w.into_inner().commit().map_err(|e| io(format!("cannot write: {e}")))?;
    let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    Ok(RecordingStats { bytes, messages })
}

/// serde_json through a trait object, so one closure serializes any message.
mod erased {
    pub trait Ser {
        fn to_json(&self) -> serde_json::Result<Vec<u8>>;
    }
    impl<T: serde::Serialize> Ser for T {
        fn to_json(&self) -> serde_json::Result<Vec<u8>> {
            serde_json::to_vec(self)
        }
    }
}

/// Reads what replay needs from the recording at `path`. A malformed or
/// foreign file is an error naming the file, never a panic.
pub fn read_recording(path: &Path) -> Result<EpisodeRecording, VizError> {
    let p = path.display().to_string();
    let bad = |m: String| VizError::BadRecording {
        path: p.clone(),
        message: m,
    };
    let bytes = harness_scenarios::mcap_corpus::read_mcap_file(path).map_err(|e| match e {
        harness_scenarios::mcap_corpus::CorpusError::Io { message, .. } => VizError::Io {
            path: p.clone(),
            message,
        },
        other => bad(other.to_string()),
    })?;
    let messages = read_messages(&bytes, &p).map_err(|e| bad(e.to_string()))?;
    let (mut meta, mut scene, mut decisions) = (None, None, Vec::new());
    for (k, (topic, _, data)) in messages.iter().enumerate() {
        let what = |e: harness_scenarios::mcap_corpus::JsonError| bad(format!("message {k} on {topic}: {e}"));
        match topic.as_str() {
            EPISODE_TOPIC => meta = Some(decode_json::<EpisodeMeta>(data).map_err(what)?),
            SCENE_TOPIC => scene = Some(decode_json::<Scene>(data).map_err(what)?),
            ACTION_TOPIC => decisions.push(decode_json::<DecisionTrace>(data).map_err(what)?),
            _ => {}
        }
    }
    let meta = meta.ok_or_else(|| bad(format!("no {EPISODE_TOPIC} message")))?;
    let scene = scene.ok_or_else(|| bad(format!("no {SCENE_TOPIC} message")))?;
    // Chunks may interleave channels; decisions are replayed in step order.
    decisions.sort_by_key(|d| d.step);
    Ok(EpisodeRecording { meta, scene, decisions })
}

impl EpisodeRecording {
    /// Re-runs the episode from the recording alone.
    pub fn replay(&self, path: &Path) -> Result<EpisodeTrace, VizError> {
        crate::trace::replay(&self.meta, &self.scene, &self.decisions).map_err(|e| VizError::Replay {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }
}
