//! The encoder as it was before `MapIndex` (straightforward: every
//! polyline resampled at every decision), compiled in tests only and kept
//! to prove the fast path bit-identical. It must stay the plain
//! definition: an optimisation here would make the comparison prove
//! nothing. This file owns that definition and nothing else.

use super::*;
use harness_core::scene::MapPolyline;

/// The speed limit of the lane the ego is on: nearest lane centre within
/// 3 m whose direction is within 60 degrees of the ego's heading.
pub(super) fn reference_lane_speed_limit(map: &[MapPolyline], x: f64, y: f64, yaw: f64) -> Option<f64> {
    let mut best: Option<(f64, Option<f64>)> = None;
    for lane in map.iter().filter(|p| p.kind.is_lane()) {
        for w in lane.points.windows(2) {
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
            let len2 = d[0] * d[0] + d[1] * d[1];
            if !(len2 > 0.0) {
                continue;
            }
            let t = (((x - w[0][0]) * d[0] + (y - w[0][1]) * d[1]) / len2).clamp(0.0, 1.0);
            let dist = (x - w[0][0] - t * d[0]).hypot(y - w[0][1] - t * d[1]);
            let gap = wrap_angle(d[1].atan2(d[0]) - yaw).abs();
            if dist < 3.0 && gap < std::f64::consts::FRAC_PI_3 && best.is_none_or(|(bd, _)| dist < bd) {
                best = Some((dist, lane.speed_limit));
            }
        }
    }
    best.and_then(|(_, l)| l).filter(|l| l.is_finite() && *l > 0.0)
}

/// One map chunk before encoding.
struct RefChunk {
    key: (i64, usize, i64, usize),
    features: Vec<f32>,
}

fn reference_map_chunks(cfg: &EncoderConfig, view: &EgoView<'_>, frame: &Frame) -> Vec<RefChunk> {
    let p = cfg.points_per_polyline;
    let mut out = Vec::new();
    for poly in &view.scene.map {
        let class = map_class(poly.kind);
        let signal = if poly.kind.is_lane() {
            view.scene
                .traffic_lights
                .iter()
                .find(|l| l.lane_id == poly.id)
                .and_then(|l| l.states.get(view.step).copied())
        } else {
            None
        };
        let signal_idx = match signal {
            Some(SignalState::Stop) => 1,
            Some(SignalState::Caution) => 2,
            Some(SignalState::Go) => 3,
            _ => 0,
        };
        let limit = poly.speed_limit.filter(|l| l.is_finite()).unwrap_or(0.0);
        let line = ArcPolyline::new(&poly.points);
        // (points, directions) of each chunk, in world coordinates.
        let mut chunks: Vec<Vec<([f64; 2], [f64; 2])>> = Vec::new();
        if line.is_empty() {
            let Some(pt) = poly.points.iter().find(|q| q[0].is_finite() && q[1].is_finite()) else {
                continue;
            };
            chunks.push(vec![(*pt, [0.0, 0.0]); p]);
        } else {
            let n = (line.length() / cfg.chunk_length).ceil().max(1.0) as usize;
            for c in 0..n.min(10_000) {
                let s0 = c as f64 * cfg.chunk_length;
                let s1 = (s0 + cfg.chunk_length).min(line.length());
                chunks.push(
                    (0..p)
                        .map(|k| {
                            let s = s0 + (s1 - s0) * k as f64 / (p - 1) as f64;
                            let (q, h) = line.at(s);
                            (q, [h.cos(), h.sin()])
                        })
                        .collect(),
                );
            }
        }
        for (ci, pts) in chunks.into_iter().enumerate() {
            let d = pts
                .iter()
                .map(|(q, _)| (q[0] - frame.x).hypot(q[1] - frame.y))
                .fold(f64::INFINITY, f64::min);
            if !(d <= cfg.map_radius) {
                continue;
            }
            let mut features = Vec::with_capacity(cfg.map_dim());
            for (q, dir) in &pts {
                let lp = frame.point(*q);
                let ld = frame.vector(*dir);
                features.extend_from_slice(&[f(lp[0] / MAP_SCALE), f(lp[1] / MAP_SCALE), f(ld[0]), f(ld[1])]);
            }
            let mut one_hot = [0.0f32; 5];
            one_hot[class] = 1.0;
            features.extend_from_slice(&one_hot);
            let mut sig = [0.0f32; 4];
            sig[signal_idx] = 1.0;
            features.extend_from_slice(&sig);
            features.push(f(limit / LIMIT_SCALE));
            out.push(RefChunk {
                key: (dist_key(d), class, poly.id, ci),
                features,
            });
        }
    }
    out.sort_by(|a, b| a.key.cmp(&b.key));
    out.truncate(cfg.max_polylines);
    out
}

/// Encodes one decision point (see `# Shapes`). Never fails: missing or
/// non-finite values become zeros with their mask at 0.
pub(super) fn encode_reference(cfg: &EncoderConfig, view: &EgoView<'_>) -> Encoded {
    let scene = view.scene;
    let me = view.traj.state(view.ego, view.step);
    let (s, c) = if me.yaw.is_finite() {
        me.yaw.sin_cos()
    } else {
        (0.0, 1.0)
    };
    let frame = Frame {
        x: if me.x.is_finite() { me.x } else { 0.0 },
        y: if me.y.is_finite() { me.y } else { 0.0 },
        yaw: if me.yaw.is_finite() { me.yaw } else { 0.0 },
        c,
        s,
    };
    let info = &scene.objects[view.ego];

    // Ego: history, size, speed limit, route ahead.
    let mut ego = Vec::with_capacity(cfg.ego_dim());
    push_history(&mut ego, view, &frame, view.ego, cfg.history);
    ego.push(f(info.length / 5.0));
    ego.push(f(info.width / 2.0));
    match reference_lane_speed_limit(&scene.map, frame.x, frame.y, frame.yaw) {
        Some(l) => ego.extend_from_slice(&[f(l / LIMIT_SCALE), 1.0]),
        None => ego.extend_from_slice(&[0.0, 0.0]),
    }
    let route = view.route;
    let s0 = route.project([frame.x, frame.y]).map(|p| p.s.max(0.0));
    for k in 1..=cfg.route_points {
        let s = s0.map(|s0| s0 + k as f64 * cfg.route_spacing);
        match s.filter(|s| *s <= route.length()) {
            Some(s) => {
                let (q, _) = route.at(s);
                let lp = frame.point(q);
                ego.extend_from_slice(&[f(lp[0] / MAP_SCALE), f(lp[1] / MAP_SCALE), 1.0]);
            }
            None => ego.extend_from_slice(&[0.0, 0.0, 0.0]),
        }
    }

    // Agents: the nearest valid objects.
    let mut near: Vec<(i64, i64, usize)> = (0..scene.num_objects())
        .filter(|&j| j != view.ego && view.traj.is_valid(j, view.step))
        .filter_map(|j| {
            let st = view.traj.state(j, view.step);
            let d = (st.x - frame.x).hypot(st.y - frame.y);
            (d <= cfg.agent_radius).then(|| (dist_key(d), scene.objects[j].id, j))
        })
        .collect();
    near.sort();
    near.truncate(cfg.max_agents);
    let mut agents = Vec::with_capacity(cfg.max_agents * cfg.agent_dim());
    let mut agent_mask = vec![0.0f32; cfg.max_agents];
    for (slot, &(_, _, j)) in near.iter().enumerate() {
        push_history(&mut agents, view, &frame, j, cfg.history);
        let o = &scene.objects[j];
        agents.push(f(o.length / 5.0));
        agents.push(f(o.width / 2.0));
        agents.extend_from_slice(&type_one_hot(o.kind));
        agent_mask[slot] = 1.0;
    }
    agents.resize(cfg.max_agents * cfg.agent_dim(), 0.0);

    // Map chunks.
    let chunks = reference_map_chunks(cfg, view, &frame);
    let mut map = Vec::with_capacity(cfg.max_polylines * cfg.map_dim());
    let mut map_mask = vec![0.0f32; cfg.max_polylines];
    for (slot, ch) in chunks.iter().enumerate() {
        map.extend_from_slice(&ch.features);
        map_mask[slot] = 1.0;
    }
    map.resize(cfg.max_polylines * cfg.map_dim(), 0.0);

    let v = frame.vector([me.vx, me.vy]);
    Encoded {
        ego,
        agents,
        agent_mask,
        map,
        map_mask,
        cv: [f(v[0]), f(v[1])],
    }
}
