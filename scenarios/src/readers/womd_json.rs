//! Reader of WOMD scenes converted to JSON by GPUDrive and Nocturne
//! (SOURCES.md, `womd-json/`). It accepts the three shapes found in the
//! wild: the GPUDrive schema (`metadata.sdc_track_index`, object and road
//! `id`s, `map_element_id` WOMD codes, heading in radians), the older
//! Nocturne schema (no metadata, ids or element codes; heading in degrees,
//! unwrapped) and the columnar Nocturne file (`position` / `velocity` as
//! `{x: [...], y: [...]}`, `tl_states` per lane). The heading unit is not
//! trusted to the schema: it is decided per file by comparing both
//! readings against the direction of the logged velocity. Steps holding
//! the -10000 sentinel, or marked invalid, stay invalid (never zero-filled).
//!
//! Map: lanes (WOMD lane codes; undefined or missing codes read as surface
//! street), road lines (WOMD codes; missing codes read as broken single
//! white, the most common line), road edges (median where the code says
//! 16, boundary otherwise), stop signs, crosswalks, speed bumps and
//! driveways. Objects keep their logged size even when the Nocturne
//! converter left it 0 x 0: the overlap metric must see what Waymax sees
//! (a zero box never overlaps), so only pictures draw such objects at
//! their type's typical size (`ObjectInfo::display_size`; tag
//! `imputed-sizes-display-only:N` counts them). The files carry
//! no lane connectivity, so lanes are connected where one ends at another's
//! start, and left / right neighbours are inferred from the geometry:
//! lanes running the same way 2-5 m to the side over a common stretch
//! (`infer_lane_neighbors`; the lattice's lane changes use them). WOMD road edges are oriented with the
//! road on their left (negative side of the offroad sign, Waymax); the
//! reader checks this per edge polyline against the lane centres next to it
//! and reverses an edge whose nearby lanes all lie on its right (see
//! `orient_road_edges`; on the six sample files no edge needs it).

use super::route::connect_lanes_by_endpoints;
use super::{ReadError, Recording};
use harness_core::geometry::wrap_angle;
use harness_core::roadgraph::RoadEdgeIndex;
use harness_core::{MapFeatureKind, MapPolyline, ObjectInfo, ObjectType, SignalState, TrafficLight, Trajectories};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The invalid-step marker of the converters.
pub const SENTINEL: f64 = -10000.0;
/// Current index of a 91-step WOMD scene (10 steps of history).
pub const WOMD_CURRENT_INDEX: usize = 10;
/// Tag counting objects logged with a zero length or width: they keep it
/// (the metric sees the logged size), pictures alone draw a typical size.
pub const ZERO_SIZE_TAG: &str = "imputed-sizes-display-only";
/// Lanes whose end and start are this close are connected, m.
pub(crate) const LANE_JOIN_TOLERANCE_M: f64 = 0.5;

#[derive(Deserialize)]
struct RawFile {
    objects: Vec<RawObject>,
    roads: Vec<RawRoad>,
    #[serde(default)]
    tl_states: Option<BTreeMap<String, RawLight>>,
    #[serde(default)]
    metadata: Option<RawMetadata>,
}

#[derive(Deserialize)]
struct RawMetadata {
    #[serde(default)]
    sdc_track_index: Option<i64>,
}

#[derive(Deserialize)]
struct RawPoint {
    x: f64,
    y: f64,
}

/// A list of points, or the columnar `{x: [...], y: [...]}` form.
#[derive(Deserialize)]
#[serde(untagged)]
enum Series {
    Points(Vec<RawPoint>),
    Columns { x: Vec<f64>, y: Vec<f64> },
}

impl Series {
    fn into_xy(self, what: &str) -> Result<Vec<[f64; 2]>, String> {
        match self {
            Series::Points(p) => Ok(p.into_iter().map(|p| [p.x, p.y]).collect()),
            Series::Columns { x, y } => {
                if x.len() != y.len() {
                    return Err(format!("{what}: {} x values but {} y values", x.len(), y.len()));
                }
                Ok(x.into_iter().zip(y).map(|(x, y)| [x, y]).collect())
            }
        }
    }
}

#[derive(Deserialize)]
struct RawObject {
    position: Series,
    heading: Vec<f64>,
    velocity: Series,
    valid: Vec<bool>,
    width: f64,
    length: f64,
    #[serde(default)]
    height: Option<f64>,
    #[serde(rename = "type", default)]
    kind: Option<String>,
    #[serde(default)]
    id: Option<i64>,
}

#[derive(Deserialize)]
struct RawRoad {
    geometry: Series,
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    map_element_id: Option<i64>,
    #[serde(default)]
    id: Option<i64>,
}

/// One value for every step, or a list.
#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

impl OneOrMany {
    fn get(&self, k: usize) -> Option<f64> {
        match self {
            OneOrMany::One(v) => Some(*v),
            OneOrMany::Many(v) => v.get(k).copied(),
        }
    }
}

#[derive(Deserialize)]
struct RawLight {
    state: Vec<String>,
    x: OneOrMany,
    y: OneOrMany,
    #[serde(default)]
    time_index: Option<Vec<i64>>,
}

/// Which of the three shapes a file had.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schema {
    Gpudrive,
    Nocturne,
    NocturneColumnar,
}

impl Schema {
    pub fn as_str(self) -> &'static str {
        match self {
            Schema::Gpudrive => "gpudrive",
            Schema::Nocturne => "nocturne",
            Schema::NocturneColumnar => "nocturne-columnar",
        }
    }
}

/// Reads one file.
pub fn read_file(path: &Path) -> Result<Recording, ReadError> {
    let (text, name) = super::read_named(path)?;
    parse_str(&text, &name, &path.display().to_string())
}

/// Parses the text of one file; `path` names it in errors.
pub fn parse_str(text: &str, name: &str, path: &str) -> Result<Recording, ReadError> {
    let raw: RawFile = serde_json::from_str(text).map_err(|e| ReadError::Json {
        path: path.to_string(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })?;
    convert(raw, name).map_err(|message| ReadError::Invalid {
        path: path.to_string(),
        message,
    })
}

fn is_value(v: f64) -> bool {
    super::is_plausible(v) && v != SENTINEL
}

fn object_type(kind: Option<&str>) -> ObjectType {
    match kind {
        Some("vehicle") => ObjectType::Vehicle,
        Some("pedestrian") => ObjectType::Pedestrian,
        Some("cyclist") => ObjectType::Cyclist,
        _ => ObjectType::Other,
    }
}

fn map_kind(kind: &str, code: Option<i64>) -> MapFeatureKind {
    let code = code.and_then(|c| u8::try_from(c).ok());
    match kind {
        "lane" => match code {
            Some(1) => MapFeatureKind::LaneFreeway,
            Some(3) => MapFeatureKind::LaneBikeLane,
            _ => MapFeatureKind::LaneSurfaceStreet,
        },
        "road_line" => match code.map(MapFeatureKind::from_womd_code) {
            Some(
                k @ (MapFeatureKind::RoadLineBrokenSingleWhite
                | MapFeatureKind::RoadLineSolidSingleWhite
                | MapFeatureKind::RoadLineSolidDoubleWhite
                | MapFeatureKind::RoadLineBrokenSingleYellow
                | MapFeatureKind::RoadLineBrokenDoubleYellow
                | MapFeatureKind::RoadLineSolidSingleYellow
                | MapFeatureKind::RoadLineSolidDoubleYellow
                | MapFeatureKind::RoadLinePassingDoubleYellow),
            ) => k,
            _ => MapFeatureKind::RoadLineBrokenSingleWhite,
        },
        "road_edge" => match code {
            Some(16) => MapFeatureKind::RoadEdgeMedian,
            _ => MapFeatureKind::RoadEdgeBoundary,
        },
        "stop_sign" => MapFeatureKind::StopSign,
        "crosswalk" => MapFeatureKind::Crosswalk,
        "speed_bump" => MapFeatureKind::SpeedBump,
        "driveway" => MapFeatureKind::Driveway,
        _ => MapFeatureKind::Unknown,
    }
}

fn signal_state(s: &str) -> SignalState {
    // WOMD states: (arrow_|flashing_)stop / caution / go, and unknown.
    if s.ends_with("stop") {
        SignalState::Stop
    } else if s.ends_with("caution") {
        SignalState::Caution
    } else if s.ends_with("go") {
        SignalState::Go
    } else {
        SignalState::Unknown
    }
}

/// Per-object arrays after unpacking, before the heading unit is known.
struct Unpacked {
    xy: Vec<[f64; 2]>,
    v: Vec<[f64; 2]>,
    heading: Vec<f64>,
    valid: Vec<bool>,
}

fn convert(raw: RawFile, name: &str) -> Result<Recording, String> {
    if raw.objects.is_empty() {
        return Err("the file lists no objects".into());
    }
    let columnar = raw.objects.iter().any(|o| matches!(o.position, Series::Columns { .. }));
    let schema = if raw.metadata.is_some() {
        Schema::Gpudrive
    } else if columnar {
        Schema::NocturneColumnar
    } else {
        Schema::Nocturne
    };
    let num_steps = raw.objects[0].valid.len();
    if num_steps == 0 {
        return Err("object 0 has no steps".into());
    }
    let mut objects = Vec::with_capacity(raw.objects.len());
    let mut unpacked = Vec::with_capacity(raw.objects.len());
    let mut zero_sizes = 0usize;
    for (i, o) in raw.objects.into_iter().enumerate() {
        let xy = o.position.into_xy(&format!("object {i} position"))?;
        let v = o.velocity.into_xy(&format!("object {i} velocity"))?;
        for (what, len) in [
            ("position", xy.len()),
            ("velocity", v.len()),
            ("heading", o.heading.len()),
            ("valid", o.valid.len()),
        ] {
            if len != num_steps {
                return Err(format!("object {i}: {what} has {len} steps, the scene {num_steps}"));
            }
        }
        let valid: Vec<bool> = (0..num_steps)
            .map(|t| {
                o.valid[t]
                    && is_value(xy[t][0])
                    && is_value(xy[t][1])
                    && is_value(o.heading[t])
                    && is_value(v[t][0])
                    && is_value(v[t][1])
            })
            .collect();
        let ever_valid = valid.iter().any(|&b| b);
        let kind = object_type(o.kind.as_deref());
        let (length, width) = (o.length, o.width);
        if ever_valid && !(length.is_finite() && width.is_finite() && length >= 0.0 && width >= 0.0) {
            return Err(format!("object {i}: invalid size {length} x {width}"));
        }
        // The Nocturne converter lost the size of some objects (0 x 0).
        // They stay zero: Waymax's overlap never counts them, and neither
        // may ours; pictures impute a size (`display_size`).
        if ever_valid && (length == 0.0 || width == 0.0) {
            zero_sizes += 1;
        }
        objects.push(ObjectInfo {
            id: o.id.unwrap_or(i as i64),
            kind,
            length: length.max(0.0),
            width: width.max(0.0),
            height: o.height.filter(|h| is_value(*h)).unwrap_or(0.0),
        });
        unpacked.push(Unpacked {
            xy,
            v,
            heading: o.heading,
            valid,
        });
    }
    let degrees = headings_in_degrees(&unpacked, schema);
    let mut log = Trajectories::new(objects.len(), num_steps);
    for (i, u) in unpacked.iter().enumerate() {
        for t in 0..num_steps {
            if u.valid[t] {
                let h = if degrees {
                    u.heading[t].to_radians()
                } else {
                    u.heading[t]
                };
                log.set(
                    i,
                    t,
                    harness_core::ObjectState {
                        x: u.xy[t][0],
                        y: u.xy[t][1],
                        yaw: wrap_angle(h),
                        vx: u.v[t][0],
                        vy: u.v[t][1],
                    },
                );
            }
        }
    }
    let sdc = match raw.metadata.and_then(|m| m.sdc_track_index) {
        Some(k) if k >= 0 && (k as usize) < objects.len() => Some(k as usize),
        Some(k) => {
            return Err(format!(
                "metadata.sdc_track_index {k} out of range ({} objects)",
                objects.len()
            ));
        }
        None => None,
    };
    let mut map = Vec::with_capacity(raw.roads.len());
    for (r, road) in raw.roads.into_iter().enumerate() {
        let points: Vec<[f64; 2]> = road
            .geometry
            .into_xy(&format!("road {r} geometry"))?
            .into_iter()
            .filter(|p| is_value(p[0]) && is_value(p[1]))
            .collect();
        if points.is_empty() {
            continue;
        }
        map.push(MapPolyline::new(
            road.id.unwrap_or(r as i64),
            map_kind(&road.kind, road.map_element_id),
            points,
        ));
    }
    connect_lanes_by_endpoints(&mut map, LANE_JOIN_TOLERANCE_M);
    infer_lane_neighbors(&mut map);
    let flipped = orient_road_edges(&mut map);
    let mut traffic_lights = Vec::new();
    for (lane, light) in raw.tl_states.unwrap_or_default() {
        let lane_id: i64 = lane
            .parse()
            .map_err(|_| format!("tl_states: lane id `{lane}` is not an integer"))?;
        let mut states = vec![SignalState::Unknown; num_steps];
        let mut stop_point = None;
        for (k, s) in light.state.iter().enumerate() {
            let t = match &light.time_index {
                Some(ti) => match ti.get(k) {
                    Some(&t) if t >= 0 => t as usize,
                    _ => continue,
                },
                None => k,
            };
            if t < num_steps {
                states[t] = signal_state(s);
            }
            if stop_point.is_none()
                && let (Some(x), Some(y)) = (light.x.get(k), light.y.get(k))
                && is_value(x)
                && is_value(y)
            {
                stop_point = Some([x, y]);
            }
        }
        if let Some(stop_point) = stop_point {
            traffic_lights.push(TrafficLight {
                lane_id,
                stop_point,
                states,
            });
        }
    }
    let mut tags = vec!["womd-json".to_string(), format!("schema:{}", schema.as_str())];
    if flipped > 0 {
        tags.push(format!("road-edges-reversed:{flipped}"));
    }
    if zero_sizes > 0 {
        tags.push(format!("{ZERO_SIZE_TAG}:{zero_sizes}"));
    }
    Ok(Recording {
        name: name.to_string(),
        objects,
        log,
        current_index: WOMD_CURRENT_INDEX.min(num_steps - 1),
        sdc,
        map,
        traffic_lights,
        tags,
    })
}

/// Whether the file's headings are degrees: the reading (radians or
/// degrees) whose median disagreement with the velocity direction over
/// moving steps is smaller; the schema decides when nothing moves.
fn headings_in_degrees(objects: &[Unpacked], schema: Schema) -> bool {
    const MOVING: f64 = 2.0;
    let (mut as_rad, mut as_deg) = (Vec::new(), Vec::new());
    for u in objects {
        for t in 0..u.valid.len() {
            let [vx, vy] = u.v[t];
            if u.valid[t] && vx.hypot(vy) > MOVING {
                let dir = vy.atan2(vx);
                as_rad.push(wrap_angle(u.heading[t] - dir).abs());
                as_deg.push(wrap_angle(u.heading[t].to_radians() - dir).abs());
            }
        }
    }
    if as_rad.is_empty() {
        return schema != Schema::Gpudrive;
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    median(&mut as_deg) < median(&mut as_rad)
}

/// Makes every road edge keep the road on its left: an edge whose nearby
/// lane-centre points (those whose nearest edge point lies on it, within
/// 8 m) are all on its right is reversed. Returns how many were reversed.
/// Edges with no nearby lane or mixed evidence keep the file's orientation
/// (Waymax uses them as they are).
pub fn orient_road_edges(map: &mut [MapPolyline]) -> usize {
    const NEAR_M: f64 = 8.0;
    let edge_slots: Vec<usize> = (0..map.len()).filter(|&i| map[i].kind.is_road_edge()).collect();
    if edge_slots.is_empty() {
        return 0;
    }
    let mut votes: BTreeMap<usize, (u32, u32)> = BTreeMap::new();
    // One index over all edges tells which edge is nearest to a lane point;
    // the sign comes from that edge alone.
    let edges: Vec<MapPolyline> = edge_slots.iter().map(|&i| map[i].clone()).collect();
    let nearest_edge = EdgeOwner::new(&edges);
    for lane in map.iter().filter(|p| p.kind.is_lane()) {
        for &q in &lane.points {
            let Some((e, dist, side)) = nearest_edge.classify(q) else {
                continue;
            };
            if dist > NEAR_M || dist < 0.3 {
                continue;
            }
            let v = votes.entry(e).or_default();
            if side > 0.0 { v.0 += 1 } else { v.1 += 1 }
        }
    }
    let mut flipped = 0;
    for (e, (off, on)) in votes {
        if on == 0 && off >= 3 {
            map[edge_slots[e]].points.reverse();
            // Stored directions (tf.Example) describe the old order.
            map[edge_slots[e]].dirs.clear();
            flipped += 1;
        }
    }
    flipped
}

/// Nearest road-edge point with the polyline it belongs to, and the side
/// of that polyline a query is on (Waymax's sign rule).
struct EdgeOwner {
    index: RoadEdgeIndex,
    owner: Vec<usize>,
}

impl EdgeOwner {
    fn new(edges: &[MapPolyline]) -> Self {
        // RoadEdgeIndex skips non-finite points and polylines under two
        // points; mirror that to map its point indices back to polylines.
        let mut owner = Vec::new();
        for (e, pl) in edges.iter().enumerate() {
            let n = pl
                .points
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .count();
            if n >= 2 {
                owner.extend(std::iter::repeat_n(e, n));
            }
        }
        Self {
            index: RoadEdgeIndex::new(edges),
            owner,
        }
    }

    /// (edge, distance, signed side) of the nearest edge point to `q`.
    fn classify(&self, q: [f64; 2]) -> Option<(usize, f64, f64)> {
        let i = self.index.nearest_point(q)?;
        let e = *self.owner.get(i)?;
        let sd = self.index.signed_distance(q)?;
        Some((e, sd.abs(), sd))
    }
}

/// Fewest lateral offset between neighbouring lane centres, m.
const NEIGHBOR_MIN_OFFSET_M: f64 = 2.0;
/// Largest lateral offset between neighbouring lane centres (one lane
/// width, up to wide urban lanes; the next lane over is ~7 m away), m.
const NEIGHBOR_MAX_OFFSET_M: f64 = 5.0;
/// Largest heading difference between neighbouring lanes, rad (25 deg).
const NEIGHBOR_MAX_HEADING: f64 = 0.436;
/// Spacing of the samples along a lane that look for a neighbour, m.
const NEIGHBOR_SAMPLE_M: f64 = 1.0;
/// A neighbour must run beside the lane for this long, or half the lane
/// when it is shorter, m.
const NEIGHBOR_MIN_OVERLAP_M: f64 = 8.0;

/// Fills `left_neighbors` / `right_neighbors` of every lane geometrically:
/// the GPUDrive/Nocturne JSON carries no lane neighbours (SOURCES.md: a
/// road has geometry, type, code and id only). A lane M is a left (right)
/// neighbour of lane L when, over at least `NEIGHBOR_MIN_OVERLAP_M` of L
/// (or half of a shorter L), L's samples project inside M's extent at a
/// lateral offset of 2-5 m to the left (right) and M runs the same way
/// (within 25 deg). Bike lanes only pair with bike lanes. Neighbours are
/// listed by increasing id. Returns how many neighbour links were added.
pub fn infer_lane_neighbors(map: &mut [MapPolyline]) -> usize {
    struct Lane {
        slot: usize,
        id: i64,
        bike: bool,
        pts: Vec<[f64; 2]>,
        lo: [f64; 2],
        hi: [f64; 2],
        length: f64,
    }
    let lanes: Vec<Lane> = (0..map.len())
        .filter(|&i| map[i].kind.is_lane() && map[i].points.len() >= 2)
        .map(|i| {
            let pts = map[i].points.clone();
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for p in &pts {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            let length = pts
                .windows(2)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum();
            Lane {
                slot: i,
                id: map[i].id,
                bike: map[i].kind == MapFeatureKind::LaneBikeLane,
                pts,
                lo,
                hi,
                length,
            }
        })
        .filter(|l| l.length > 0.0 && l.lo.iter().chain(&l.hi).all(|v| v.is_finite()))
        .collect();
    let mut links: BTreeMap<usize, (Vec<i64>, Vec<i64>)> = BTreeMap::new();
    for a in &lanes {
        let samples = samples_along(&a.pts, NEIGHBOR_SAMPLE_M);
        let need = NEIGHBOR_MIN_OVERLAP_M.min(0.5 * a.length);
        for b in &lanes {
            let near =
                |k: usize| a.lo[k] <= b.hi[k] + NEIGHBOR_MAX_OFFSET_M && b.lo[k] <= a.hi[k] + NEIGHBOR_MAX_OFFSET_M;
            if b.slot == a.slot || b.bike != a.bike || !near(0) || !near(1) {
                continue;
            }
            let (mut left, mut right) = (0.0, 0.0);
            for &(p, heading) in &samples {
                let Some((lateral, b_heading)) = beside(&b.pts, p, heading) else {
                    continue;
                };
                if harness_core::geometry::wrap_angle(b_heading - heading).abs() > NEIGHBOR_MAX_HEADING {
                    continue;
                }
                // `lateral` is where b lies seen from a: positive = left.
                if (NEIGHBOR_MIN_OFFSET_M..=NEIGHBOR_MAX_OFFSET_M).contains(&lateral) {
                    left += NEIGHBOR_SAMPLE_M;
                } else if (NEIGHBOR_MIN_OFFSET_M..=NEIGHBOR_MAX_OFFSET_M).contains(&-lateral) {
                    right += NEIGHBOR_SAMPLE_M;
                }
            }
            let entry = links.entry(a.slot).or_default();
            if left >= need && left >= right {
                entry.0.push(b.id);
            } else if right >= need {
                entry.1.push(b.id);
            }
        }
    }
    let mut added = 0;
    for (slot, (mut left, mut right)) in links {
        left.sort_unstable();
        left.dedup();
        right.sort_unstable();
        right.dedup();
        added += left.len() + right.len();
        map[slot].left_neighbors = left;
        map[slot].right_neighbors = right;
    }
    added
}

/// Points every `spacing` m along `pts` (from the start) with the heading
/// of their segment.
fn samples_along(pts: &[[f64; 2]], spacing: f64) -> Vec<([f64; 2], f64)> {
    let mut out = Vec::new();
    let mut next = 0.0;
    let mut s = 0.0;
    for w in pts.windows(2) {
        let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
        let len = d[0].hypot(d[1]);
        if len <= 0.0 {
            continue;
        }
        let heading = d[1].atan2(d[0]);
        while next <= s + len {
            let t = (next - s) / len;
            out.push(([w[0][0] + t * d[0], w[0][1] + t * d[1]], heading));
            next += spacing;
        }
        s += len;
    }
    out
}

/// Where polyline `pts` passes beside `p` (heading `heading`): the signed
/// lateral offset of its nearest point (positive = to the left of the
/// heading) and its heading there, or None when the nearest point is one
/// of its ends (`p` is before or after it, not beside it).
fn beside(pts: &[[f64; 2]], p: [f64; 2], heading: f64) -> Option<(f64, f64)> {
    // The segment direction is kept and its heading taken once at the end
    // (an atan2 per improvement dominated reading large maps).
    let mut best: Option<(f64, [f64; 2], [f64; 2], bool)> = None;
    let last = pts.len().saturating_sub(2);
    for (k, w) in pts.windows(2).enumerate() {
        let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        if len2 <= 0.0 {
            continue;
        }
        let t = ((p[0] - w[0][0]) * d[0] + (p[1] - w[0][1]) * d[1]) / len2;
        let end = (k == 0 && t < 0.0) || (k == last && t > 1.0);
        let tc = t.clamp(0.0, 1.0);
        let f = [w[0][0] + tc * d[0], w[0][1] + tc * d[1]];
        let dist2 = (p[0] - f[0]).powi(2) + (p[1] - f[1]).powi(2);
        if best.is_none_or(|b| dist2 < b.0) {
            best = Some((dist2, f, d, end));
        }
    }
    let (_, f, d, end) = best?;
    if end {
        return None;
    }
    let (s, c) = heading.sin_cos();
    Some((c * (f[1] - p[1]) - s * (f[0] - p[0]), d[1].atan2(d[0])))
}
