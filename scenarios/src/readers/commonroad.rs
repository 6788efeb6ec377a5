//! Reader of CommonRoad XML scenarios (version 2020a, and the 2018b files
//! commonroad-io ships: `<obstacle>` with role `dynamic`, `<speedLimit>`
//! per lanelet), such as the NGSIM recordings of the CommonRoad benchmark
//! (SOURCES.md, `commonroad/`).
//!
//! - Dynamic obstacles become tracks: rectangle length/width, one state per
//!   time step (initial state and trajectory) with position, orientation and
//!   speed along the orientation; steps without a state are invalid. The
//!   planning problem is not a recording (its vehicle has no log) and is
//!   ignored: any recorded vehicle can be the ego (`log_replay`).
//! - Time step from the file (`timeStepSize`); harness runs at 0.1 s, so any
//!   other step is reported as unsupported. The scene has as many steps as
//!   the latest state; the closed loop starts at step 10
//!   (`NGSIM_CURRENT_INDEX`: one second of history, as WOMD's 1.1 s) and
//!   runs to the scene's last step.
//! - Lanelets become lane centres (the mean of their left and right bounds),
//!   with predecessors / successors as entry / exit lanes, same-direction
//!   adjacent lanelets as left / right neighbours, and the R2-1 speed-limit
//!   sign (m/s) as speed limit. Bounds with markings become road lines.
//! - Road edges are the outer boundary of the union of drivable lanelets.
//!   The union is rasterised (0.2 m cells) and closed with a 1 m disc, so
//!   shared bounds that differ by a few centimetres, overlapping or
//!   crossing lanelets, predecessor/successor joints and unmapped slivers
//!   narrower than 2 m (gore tips) are all inside, and the road's concave
//!   corners are rounded to 1 m (the Waymax nearest-point sign misjudges
//!   sharp ones). Its contour is traced into closed rings with the road on
//!   their left (outer rings counter-clockwise, islands clockwise: SPEC
//!   offroad rule), simplified and resampled to 0.5 m like WOMD's road
//!   graph. Where the contour runs along a lanelet's end joint, the map
//!   stops but the road need not (the recording's edge, an intersection
//!   without lanelets): that stretch is left open, so a vehicle beyond it
//!   is judged by the side edges' extension rather than by a made-up kerb.
//!   The earlier per-bound edges left dangling ends inside the road (at
//!   gores and lane splits), which the nearest-point rule extends into a
//!   half-plane: 38% expert offroad on NGSIM, now 15% and every logged
//!   excursion under 1.3 m (box corners over the outermost lanelet bound).
//! - Traffic lights with cycles become per-step states for the lanelets
//!   that reference them, stopping at the lanelet's end.
//! - Set-based scenarios (`_S-` files: occupancy sets instead of
//!   trajectories) are `ReadError::Unsupported`.

use super::road_raster::{Raster, path_length, ring_area, segment_distance, simplify};
use super::route::connect_lanes_by_endpoints;
use super::{ReadError, Recording};
use harness_core::{
    MapFeatureKind, MapPolyline, ObjectInfo, ObjectState, ObjectType, SignalState, TrafficLight, Trajectories,
};
use roxmltree::{Document, Node};
use std::collections::BTreeMap;
use std::path::Path;

/// Closed-loop start of a CommonRoad scene: 10 steps (1 s) of history.
pub const NGSIM_CURRENT_INDEX: usize = 10;
/// The only time step harness simulates, s.
const SUPPORTED_DT: f64 = 0.1;
/// Scenes longer than this are refused (guards allocation on bad input).
const MAX_STEPS: usize = 100_000;
/// The widest drivable area the road-edge raster covers, m (the NGSIM maps
/// span under 1 km). Coordinates may reach `MAX_ABS_VALUE`, but a map that
/// wide traces contours of tens of millions of points (4.8 GB at 9e6 m).
pub const MAX_MAP_EXTENT_M: f64 = 100_000.0;
/// Radius of the closing of the lanelet union, m: gaps narrower than twice
/// this between lanelets are road, concave corners are rounded to it.
const CLOSING_RADIUS_M: f64 = 1.0;
/// Contour points this many cells from a lanelet's end joint, running
/// along it, are where the map stops (left open).
const OPEN_END_TOL_CELLS: f64 = 1.5;
/// |cos| of the angle between the contour and a joint for "along it".
const OPEN_END_MIN_COS: f64 = 0.7;
/// Contour rings smaller than this (raster specks) are dropped, m^2.
const MIN_RING_AREA_M2: f64 = 2.0;
/// Douglas-Peucker tolerance that removes the raster staircase, m.
const SIMPLIFY_TOL_M: f64 = 0.12;
/// Open edge pieces shorter than this are dropped, m.
const MIN_EDGE_M: f64 = 1.0;
/// Spacing of road-edge points, m.
const EDGE_SPACING_M: f64 = 0.5;

/// Reads one file; without `with_map` only the tracks are converted (what
/// indexing ego candidates needs).
pub fn read_file(path: &Path, with_map: bool) -> Result<Recording, ReadError> {
    let (text, name) = super::read_named(path)?;
    parse_str(&text, &name, &path.display().to_string(), with_map)
}

/// Parses the text of one file; `path` names it in errors.
pub fn parse_str(text: &str, name: &str, path: &str, with_map: bool) -> Result<Recording, ReadError> {
    let doc = Document::parse(text).map_err(|e| ReadError::Xml {
        path: path.to_string(),
        message: e.to_string(),
    })?;
    let invalid = |message: String| ReadError::Invalid {
        path: path.to_string(),
        message,
    };
    let root = doc.root_element();
    if root.tag_name().name() != "commonRoad" {
        return Err(invalid(format!(
            "root element is <{}>, not <commonRoad>",
            root.tag_name().name()
        )));
    }
    let set_based =
        dynamic_obstacles(root).any(|o| child(o, "occupancySet").is_some() && child(o, "trajectory").is_none());
    if set_based || name.contains("_S-") {
        return Err(ReadError::Unsupported {
            path: path.to_string(),
            message: "set-based CommonRoad scenario (occupancy sets, no recorded trajectories)".into(),
        });
    }
    let dt: f64 = root
        .attribute("timeStepSize")
        .ok_or_else(|| invalid("<commonRoad> has no timeStepSize".into()))?
        .trim()
        .parse()
        .map_err(|_| invalid("timeStepSize is not a number".into()))?;
    // `NaN` parses as a number and compares false with everything.
    if !dt.is_finite() || dt <= 0.0 {
        return Err(invalid(format!("timeStepSize {dt} is not a positive finite number")));
    }
    if (dt - SUPPORTED_DT).abs() > 1e-9 {
        return Err(ReadError::Unsupported {
            path: path.to_string(),
            message: format!("time step {dt} s (harness simulates at {SUPPORTED_DT} s)"),
        });
    }
    let tracks = read_tracks(root).map_err(invalid)?;
    if tracks.is_empty() {
        return Err(invalid("the scenario has no recorded dynamic obstacle".into()));
    }
    let num_steps = tracks
        .iter()
        .flat_map(|t| t.states.iter().map(|s| s.0 + 1))
        .max()
        .unwrap_or(0);
    if num_steps == 0 || num_steps > MAX_STEPS {
        return Err(invalid(format!("{num_steps} time steps (1..={MAX_STEPS} supported)")));
    }
    let mut objects = Vec::with_capacity(tracks.len());
    let mut log = Trajectories::new(tracks.len(), num_steps);
    for (i, t) in tracks.iter().enumerate() {
        objects.push(t.info.clone());
        for &(step, s) in &t.states {
            log.set(i, step, s);
        }
    }
    let (map, traffic_lights) = if with_map {
        read_map(root, num_steps).map_err(invalid)?
    } else {
        // Without the map (indexing ego candidates, so also `check`), the
        // lanelets are still read and their extent checked: what would
        // fail when a scene is built fails here, before anything runs.
        check_map_extent(&read_lanelets(root).map_err(invalid)?).map_err(invalid)?;
        (Vec::new(), Vec::new())
    };
    Ok(Recording {
        name: name.to_string(),
        objects,
        log,
        current_index: NGSIM_CURRENT_INDEX.min(num_steps - 1),
        sdc: None,
        map,
        traffic_lights,
        tags: vec!["commonroad".into()],
    })
}

/// `<dynamicObstacle>` (2020a) and `<obstacle>` with role `dynamic` (2018b).
fn dynamic_obstacles<'a, 'i>(root: Node<'a, 'i>) -> impl Iterator<Item = Node<'a, 'i>> {
    root.children().filter(|c| {
        c.is_element()
            && match c.tag_name().name() {
                "dynamicObstacle" => true,
                "obstacle" => child(*c, "role").and_then(|r| r.text()).map(str::trim) == Some("dynamic"),
                _ => false,
            }
    })
}

fn children<'a, 'i>(node: Node<'a, 'i>, tag: &'static str) -> impl Iterator<Item = Node<'a, 'i>> {
    node.children()
        .filter(move |c| c.is_element() && c.tag_name().name() == tag)
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &'static str) -> Option<Node<'a, 'i>> {
    children(node, tag).next()
}

fn number(node: Node<'_, '_>) -> Option<f64> {
    node.text()
        .and_then(|t| t.trim().parse::<f64>().ok())
        .filter(|v| super::is_plausible(*v))
}

/// `<tag><exact>v</exact></tag>`, or the middle of an interval.
fn exact_value(node: Node<'_, '_>, tag: &'static str) -> Option<f64> {
    let n = child(node, tag)?;
    if let Some(e) = child(n, "exact") {
        return number(e);
    }
    let (a, b) = (number(child(n, "intervalStart")?)?, number(child(n, "intervalEnd")?)?);
    Some(0.5 * (a + b))
}

fn point(node: Node<'_, '_>) -> Option<[f64; 2]> {
    Some([number(child(node, "x")?)?, number(child(node, "y")?)?])
}

/// A coordinate that parses as a number but lies beyond the readers'
/// plausibility limit, as an error saying so (`point` alone would make it
/// look missing).
fn implausible_coordinate(node: Node<'_, '_>) -> Option<String> {
    ["x", "y"].into_iter().find_map(|axis| {
        let v: f64 = child(node, axis)?.text()?.trim().parse().ok()?;
        (!super::is_plausible(v)).then(|| {
            format!(
                "{axis} = {v} is outside the plausible range |{axis}| <= {} m (line {})",
                super::MAX_ABS_VALUE,
                line_of(node)
            )
        })
    })
}

struct Track {
    info: ObjectInfo,
    states: Vec<(usize, ObjectState)>,
}

fn object_type(kind: &str) -> ObjectType {
    match kind {
        "car" | "truck" | "bus" | "motorcycle" | "priorityVehicle" | "taxi" | "parkedVehicle" | "constructionZone"
        | "train" => ObjectType::Vehicle,
        "bicycle" => ObjectType::Cyclist,
        "pedestrian" => ObjectType::Pedestrian,
        _ => ObjectType::Other,
    }
}

fn read_tracks(root: Node<'_, '_>) -> Result<Vec<Track>, String> {
    let mut tracks = Vec::new();
    let mut ids = std::collections::BTreeMap::new();
    for o in dynamic_obstacles(root) {
        let id: i64 = o
            .attribute("id")
            .and_then(|v| v.trim().parse().ok())
            .ok_or_else(|| format!("a dynamicObstacle has no integer id (line {})", line_of(o)))?;
        // Two obstacles of one id would overwrite each other downstream.
        if let Some(first) = ids.insert(id, line_of(o)) {
            return Err(format!(
                "dynamicObstacle id {id} is used twice (lines {first} and {})",
                line_of(o)
            ));
        }
        let what = |m: &str| format!("dynamicObstacle {id}: {m}");
        let kind = child(o, "type")
            .and_then(|t| t.text())
            .unwrap_or("unknown")
            .trim()
            .to_string();
        let rect = child(o, "shape")
            .and_then(|s| child(s, "rectangle"))
            .ok_or_else(|| what("no rectangle shape"))?;
        let length = child(rect, "length")
            .and_then(number)
            .ok_or_else(|| what("no rectangle length"))?;
        let width = child(rect, "width")
            .and_then(number)
            .ok_or_else(|| what("no rectangle width"))?;
        if length <= 0.0 || width <= 0.0 {
            return Err(what(&format!("size {length} x {width}")));
        }
        let mut states = Vec::new();
        let initial = child(o, "initialState").ok_or_else(|| what("no initialState"))?;
        let trajectory = child(o, "trajectory")
            .map(|t| children(t, "state").collect::<Vec<_>>())
            .unwrap_or_default();
        for s in std::iter::once(initial).chain(trajectory) {
            let time =
                exact_value(s, "time").ok_or_else(|| what(&format!("a state without time (line {})", line_of(s))))?;
            if time < 0.0 || time.fract() != 0.0 || time >= MAX_STEPS as f64 {
                return Err(what(&format!("time step {time} (line {})", line_of(s))));
            }
            let pnode = child(s, "position").and_then(|p| child(p, "point"));
            if let Some(m) = pnode.and_then(implausible_coordinate) {
                return Err(what(&format!("a state's position: {m}")));
            }
            let p = pnode
                .and_then(point)
                .ok_or_else(|| what(&format!("a state without a position point (line {})", line_of(s))))?;
            let yaw = exact_value(s, "orientation").ok_or_else(|| what("a state without orientation"))?;
            let speed = exact_value(s, "velocity").unwrap_or(0.0);
            states.push((
                time as usize,
                ObjectState::along(p[0], p[1], harness_core::geometry::wrap_angle(yaw), speed),
            ));
        }
        tracks.push(Track {
            info: ObjectInfo {
                id,
                kind: object_type(&kind),
                length,
                width,
                height: 0.0,
            },
            states,
        });
    }
    Ok(tracks)
}

fn line_of(node: Node<'_, '_>) -> u32 {
    node.document().text_pos_at(node.range().start).row
}

struct Lanelet {
    id: i64,
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
    left_marking: Option<String>,
    right_marking: Option<String>,
    predecessors: Vec<i64>,
    successors: Vec<i64>,
    left_same: Vec<i64>,
    right_same: Vec<i64>,
    drivable: bool,
    kind: MapFeatureKind,
    sign_refs: Vec<i64>,
    light_refs: Vec<i64>,
    /// 2018b's `<speedLimit>` element, m/s.
    speed_limit: Option<f64>,
}

fn refs(node: Node<'_, '_>, tag: &'static str) -> Vec<i64> {
    children(node, tag)
        .filter_map(|c| c.attribute("ref").and_then(|r| r.trim().parse().ok()))
        .collect()
}

fn bound(l: Node<'_, '_>, tag: &'static str, id: i64) -> Result<(Vec<[f64; 2]>, Option<String>), String> {
    let b = child(l, tag).ok_or_else(|| format!("lanelet {id} has no <{tag}>"))?;
    if let Some(m) = children(b, "point").find_map(implausible_coordinate) {
        return Err(format!("lanelet {id}: <{tag}>: {m}"));
    }
    let pts: Vec<[f64; 2]> = children(b, "point").filter_map(point).collect();
    if pts.len() < 2 {
        return Err(format!("lanelet {id}: <{tag}> has fewer than two points"));
    }
    let marking = child(b, "lineMarking")
        .and_then(|m| m.text())
        .map(|t| t.trim().to_string());
    Ok((pts, marking))
}

fn read_lanelets(root: Node<'_, '_>) -> Result<Vec<Lanelet>, String> {
    let mut out = Vec::new();
    for l in children(root, "lanelet") {
        let id: i64 = l
            .attribute("id")
            .and_then(|v| v.trim().parse().ok())
            .ok_or_else(|| format!("a lanelet has no integer id (line {})", line_of(l)))?;
        let (left, left_marking) = bound(l, "leftBound", id)?;
        let (right, right_marking) = bound(l, "rightBound", id)?;
        let same = |tag: &'static str| -> Vec<i64> {
            children(l, tag)
                .filter(|a| a.attribute("drivingDir") == Some("same"))
                .filter_map(|a| a.attribute("ref").and_then(|r| r.trim().parse().ok()))
                .collect()
        };
        let types: Vec<String> = children(l, "laneletType")
            .filter_map(|t| t.text().map(|s| s.trim().to_string()))
            .collect();
        let has = |t: &str| types.iter().any(|x| x == t);
        let kind = if has("crosswalk") {
            MapFeatureKind::Crosswalk
        } else if has("bicycleLane") {
            MapFeatureKind::LaneBikeLane
        } else if has("highway") || has("interstate") {
            MapFeatureKind::LaneFreeway
        } else {
            MapFeatureKind::LaneSurfaceStreet
        };
        let drivable = !(has("sidewalk") || has("crosswalk") || has("bicycleLane"));
        out.push(Lanelet {
            id,
            left,
            right,
            left_marking,
            right_marking,
            predecessors: refs(l, "predecessor"),
            successors: refs(l, "successor"),
            left_same: same("adjacentLeft"),
            right_same: same("adjacentRight"),
            drivable,
            kind,
            sign_refs: refs(l, "trafficSignRef"),
            light_refs: refs(l, "trafficLightRef"),
            speed_limit: child(l, "speedLimit").and_then(number),
        });
    }
    Ok(out)
}

/// `pts` resampled to `n` points at equal arc-length fractions.
fn resample_count(pts: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let mut s = vec![0.0];
    for w in pts.windows(2) {
        s.push(s.last().unwrap_or(&0.0) + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
    }
    let total = *s.last().unwrap_or(&0.0);
    if total <= 0.0 || n < 2 {
        return vec![pts[0]; n.max(1)];
    }
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    for i in 0..n {
        let target = total * i as f64 / (n - 1) as f64;
        while k + 2 < s.len() && s[k + 1] < target {
            k += 1;
        }
        let seg = s[k + 1] - s[k];
        let t = if seg > 0.0 {
            ((target - s[k]) / seg).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push([
            pts[k][0] + t * (pts[k + 1][0] - pts[k][0]),
            pts[k][1] + t * (pts[k + 1][1] - pts[k][1]),
        ]);
    }
    out
}

/// Points every `spacing` m along `pts` (ends kept).
fn densify(pts: &[[f64; 2]], spacing: f64) -> Vec<[f64; 2]> {
    let mut out = vec![pts[0]];
    for w in pts.windows(2) {
        let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        let n = (len / spacing).ceil().max(1.0) as usize;
        for i in 1..=n {
            let t = i as f64 / n as f64;
            out.push([w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])]);
        }
    }
    out
}

/// Checks that the drivable lanelets fit within `MAX_MAP_EXTENT_M` each way.
fn check_map_extent(lanelets: &[Lanelet]) -> Result<(), String> {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in lanelets
        .iter()
        .filter(|l| l.drivable)
        .flat_map(|l| l.left.iter().chain(&l.right))
    {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = [hi[0] - lo[0], hi[1] - lo[1]];
    if span.iter().any(|s| *s > MAX_MAP_EXTENT_M) {
        return Err(format!(
            "the drivable lanelets span {:.0} m x {:.0} m, more than the {MAX_MAP_EXTENT_M:.0} m road edges are traced over",
            span[0], span[1]
        ));
    }
    Ok(())
}

/// Road edges: the outer boundary of the drivable lanelet union, road on
/// their left (see the module doc), every `EDGE_SPACING_M`.
fn road_edges(lanelets: &[Lanelet]) -> Vec<Vec<[f64; 2]>> {
    let drivable: Vec<&Lanelet> = lanelets.iter().filter(|l| l.drivable).collect();
    let rings: Vec<Vec<[f64; 2]>> = drivable
        .iter()
        .map(|l| l.left.iter().chain(l.right.iter().rev()).copied().collect())
        .collect();
    let Some(mut raster) = Raster::covering(&rings, CLOSING_RADIUS_M) else {
        return Vec::new();
    };
    for r in &rings {
        raster.fill(r);
    }
    raster.close(CLOSING_RADIUS_M);
    // Every lanelet's start and end joint (left bound end to right bound
    // end): where the contour runs along one, the map stops, not the road.
    let joints: Vec<[[f64; 2]; 2]> = drivable
        .iter()
        .flat_map(|l| {
            [
                [l.left[0], l.right[0]],
                [l.left[l.left.len() - 1], l.right[l.right.len() - 1]],
            ]
        })
        .collect();
    let tol = OPEN_END_TOL_CELLS * raster.cell;
    let mut edges = Vec::new();
    for ring in raster.contours() {
        if ring_area(&ring).abs() < MIN_RING_AREA_M2 {
            continue;
        }
        let n = ring.len();
        let on_joint = |k: usize| {
            // The contour's direction over a few cells (smooths the staircase).
            let (a, b) = (ring[(k + n - 2) % n], ring[(k + 2) % n]);
            let dir = [b[0] - a[0], b[1] - a[1]];
            joints.iter().any(|j| {
                let (dist, t) = segment_distance(ring[k], j[0], j[1]);
                let jd = [j[1][0] - j[0][0], j[1][1] - j[0][1]];
                let cos = (dir[0] * jd[0] + dir[1] * jd[1]).abs() / (dir[0].hypot(dir[1]) * jd[0].hypot(jd[1]));
                dist < tol && (0.0..=1.0).contains(&t) && cos > OPEN_END_MIN_COS
            })
        };
        let open: Vec<bool> = (0..n).map(on_joint).collect();
        match open.iter().position(|&o| o) {
            None => {
                // A closed ring: start it in the middle of its longest
                // simplified segment, where the nearest-point rule (which
                // sees no previous direction at a polyline's first point)
                // is unambiguous, and repeat that point at the end.
                let far = (0..n)
                    .max_by(|&a, &b| {
                        let d = |k: usize| (ring[k][0] - ring[0][0]).hypot(ring[k][1] - ring[0][1]);
                        d(a).total_cmp(&d(b)).then(b.cmp(&a))
                    })
                    .unwrap_or(0);
                let mut pts = simplify(&ring[..=far], SIMPLIFY_TOL_M);
                let back: Vec<[f64; 2]> = ring[far..].iter().chain(std::iter::once(&ring[0])).copied().collect();
                pts.pop();
                pts.extend(simplify(&back, SIMPLIFY_TOL_M));
                pts.pop();
                if pts.len() < 3 {
                    continue;
                }
                let m = pts.len();
                let longest = (0..m)
                    .max_by(|&a, &b| {
                        let l = |k: usize| (pts[(k + 1) % m][0] - pts[k][0]).hypot(pts[(k + 1) % m][1] - pts[k][1]);
                        l(a).total_cmp(&l(b)).then(b.cmp(&a))
                    })
                    .unwrap_or(0);
                let (a, b) = (pts[longest], pts[(longest + 1) % m]);
                let mid = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
                let mut closed = vec![mid];
                closed.extend((1..=m).map(|k| pts[(longest + k) % m]));
                closed.push(mid);
                edges.push(densify(&closed, EDGE_SPACING_M));
            }
            Some(first) => {
                // Runs of the ring between open stretches, in ring order
                // from the first open point.
                let mut run: Vec<[f64; 2]> = Vec::new();
                for k in (0..n).map(|k| (first + k) % n).chain(std::iter::once(first)) {
                    if !open[k] {
                        run.push(ring[k]);
                    } else if !run.is_empty() {
                        let r = simplify(&std::mem::take(&mut run), SIMPLIFY_TOL_M);
                        if path_length(&r) >= MIN_EDGE_M {
                            edges.push(densify(&r, EDGE_SPACING_M));
                        }
                    }
                }
            }
        }
    }
    edges
}

fn line_kind(marking: &str) -> Option<MapFeatureKind> {
    match marking {
        "dashed" => Some(MapFeatureKind::RoadLineBrokenSingleWhite),
        "solid" => Some(MapFeatureKind::RoadLineSolidSingleWhite),
        "broad_dashed" => Some(MapFeatureKind::RoadLineBrokenSingleWhite),
        "broad_solid" => Some(MapFeatureKind::RoadLineSolidDoubleWhite),
        _ => None,
    }
}

fn signal_state(color: &str) -> SignalState {
    match color {
        "red" | "redYellow" => SignalState::Stop,
        "yellow" => SignalState::Caution,
        "green" => SignalState::Go,
        _ => SignalState::Unknown,
    }
}

/// Per-step states of one `<trafficLight>` (CommonRoad 2020a cycle
/// semantics: the cycle starts at `timeOffset` and repeats).
fn light_states(light: Node<'_, '_>, num_steps: usize) -> Option<Vec<SignalState>> {
    if child(light, "active").and_then(|a| a.text()).map(str::trim) == Some("false") {
        return None;
    }
    let cycle = child(light, "cycle")?;
    let elements: Vec<(i64, SignalState)> = children(cycle, "cycleElement")
        .filter_map(|e| {
            let d = child(e, "duration").and_then(number)? as i64;
            let c = child(e, "color").and_then(|c| c.text())?.trim().to_string();
            Some((d, signal_state(&c)))
        })
        .filter(|(d, _)| *d > 0)
        .collect();
    let total: i64 = elements.iter().map(|e| e.0).sum();
    if total <= 0 {
        return None;
    }
    let offset = child(cycle, "timeOffset").and_then(number).unwrap_or(0.0) as i64;
    Some(
        (0..num_steps as i64)
            .map(|t| {
                let mut m = (t - offset).rem_euclid(total);
                for &(d, s) in &elements {
                    if m < d {
                        return s;
                    }
                    m -= d;
                }
                SignalState::Unknown
            })
            .collect(),
    )
}

type MapAndLights = (Vec<MapPolyline>, Vec<TrafficLight>);

fn read_map(root: Node<'_, '_>, num_steps: usize) -> Result<MapAndLights, String> {
    let lanelets = read_lanelets(root)?;
    check_map_extent(&lanelets)?;
    let speed_signs: BTreeMap<i64, f64> = children(root, "trafficSign")
        .filter_map(|s| {
            let id: i64 = s.attribute("id")?.trim().parse().ok()?;
            let e = children(s, "trafficSignElement")
                .find(|e| child(*e, "trafficSignID").and_then(|i| i.text()).map(str::trim) == Some("R2-1"))?;
            Some((id, child(e, "additionalValue").and_then(number)?))
        })
        .collect();
    let lights: BTreeMap<i64, (Vec<SignalState>, String)> = children(root, "trafficLight")
        .filter_map(|l| {
            let id: i64 = l.attribute("id")?.trim().parse().ok()?;
            let direction = child(l, "direction")
                .and_then(|d| d.text())
                .unwrap_or("all")
                .trim()
                .to_string();
            Some((id, (light_states(l, num_steps)?, direction)))
        })
        .collect();
    let mut map = Vec::new();
    let mut traffic_lights = Vec::new();
    let mut lines_seen = std::collections::BTreeSet::new();
    for l in &lanelets {
        let n = l.left.len().max(l.right.len());
        let (left, right) = if l.left.len() == l.right.len() {
            (l.left.clone(), l.right.clone())
        } else {
            (resample_count(&l.left, n), resample_count(&l.right, n))
        };
        let centre: Vec<[f64; 2]> = left
            .iter()
            .zip(&right)
            .map(|(a, b)| [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])])
            .collect();
        if l.kind == MapFeatureKind::Crosswalk {
            let ring: Vec<[f64; 2]> = l.left.iter().chain(l.right.iter().rev()).copied().collect();
            map.push(MapPolyline::new(l.id, MapFeatureKind::Crosswalk, ring));
            continue;
        }
        let mut lane = MapPolyline::new(l.id, l.kind, centre.clone());
        lane.entry_lanes = l.predecessors.clone();
        lane.exit_lanes = l.successors.clone();
        lane.left_neighbors = l.left_same.clone();
        lane.right_neighbors = l.right_same.clone();
        lane.speed_limit = l
            .speed_limit
            .or_else(|| l.sign_refs.iter().find_map(|r| speed_signs.get(r).copied()));
        map.push(lane);
        // Shared bounds appear in both neighbours: keep one line per bound.
        for (pts, marking) in [(&l.left, &l.left_marking), (&l.right, &l.right_marking)] {
            let Some(kind) = marking.as_deref().and_then(line_kind) else {
                continue;
            };
            let (a, b) = (pts[0], pts[pts.len() - 1]);
            let q = |p: [f64; 2]| ((p[0] * 100.0).round() as i64, (p[1] * 100.0).round() as i64);
            let key = if q(a) <= q(b) { (q(a), q(b)) } else { (q(b), q(a)) };
            if lines_seen.insert(key) {
                map.push(MapPolyline::new(-1, kind, pts.clone()));
            }
        }
        // The straight-ahead light of the lanelet when it has several.
        let light = l
            .light_refs
            .iter()
            .filter_map(|r| lights.get(r))
            .min_by_key(|(_, dir)| !dir.to_lowercase().contains("straight") && dir != "all");
        if let (Some((states, _)), Some(&stop_point)) = (light, centre.last()) {
            traffic_lights.push(TrafficLight {
                lane_id: l.id,
                stop_point,
                states: states.clone(),
            });
        }
    }
    // Ids: lanelets keep theirs; road lines and edges follow the largest.
    let mut next_id = lanelets.iter().map(|l| l.id).max().unwrap_or(0) + 1;
    for p in map.iter_mut().filter(|p| p.id == -1) {
        p.id = next_id;
        next_id += 1;
    }
    for edge in road_edges(&lanelets) {
        map.push(MapPolyline::new(next_id, MapFeatureKind::RoadEdgeBoundary, edge));
        next_id += 1;
    }
    // Files list successors explicitly; endpoint joins fill the gaps where
    // a lanelet continues without a declared successor.
    connect_lanes_by_endpoints(&mut map, 0.05);
    Ok((map, traffic_lights))
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::roadgraph::RoadEdgeIndex;

    fn bound(tag: &str, pts: &[[f64; 2]]) -> String {
        let p: String = pts
            .iter()
            .map(|p| format!("<point><x>{}</x><y>{}</y></point>", p[0], p[1]))
            .collect();
        format!("<{tag}>{p}</{tag}>")
    }

    fn lanelet(id: i64, left: &[[f64; 2]], right: &[[f64; 2]], extra: &str) -> String {
        format!(
            "<lanelet id=\"{id}\">{}{}{extra}<laneletType>urban</laneletType></lanelet>",
            bound("leftBound", left),
            bound("rightBound", right)
        )
    }

    fn scenario(lanelets: &[String]) -> String {
        format!(
            "<commonRoad timeStepSize=\"0.1\">{}<dynamicObstacle id=\"9\"><type>car</type><shape><rectangle>\
             <length>4</length><width>2</width></rectangle></shape><initialState><position><point><x>5</x>\
             <y>1</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time>\
             <velocity><exact>1</exact></velocity></initialState></dynamicObstacle></commonRoad>",
            lanelets.concat()
        )
    }

    /// Reliability item 17: timeStepSize NaN was accepted (NaN compares
    /// false with the supported step), and two obstacles of one id were
    /// read and overwrote each other; both are now errors.
    #[test]
    fn a_nan_time_step_and_duplicate_obstacle_ids_are_errors() {
        let lane = lanelet(1, &[[0.0, 3.5], [20.0, 3.5]], &[[0.0, 0.0], [20.0, 0.0]], "");
        let good = scenario(std::slice::from_ref(&lane));
        assert!(parse_str(&good, "t", "t.xml", true).is_ok());
        let nan = good.replace("timeStepSize=\"0.1\"", "timeStepSize=\"NaN\"");
        let e = parse_str(&nan, "t", "t.xml", true).err().unwrap().to_string();
        assert!(e.contains("timeStepSize NaN is not a positive finite number"), "{e}");
        let start = good.find("<dynamicObstacle").unwrap();
        let end = good.find("</dynamicObstacle>").unwrap() + "</dynamicObstacle>".len();
        let twice = format!("{}{}{}", &good[..end], &good[start..end], &good[end..]);
        let e = parse_str(&twice, "t", "t.xml", true).err().unwrap().to_string();
        assert!(e.contains("dynamicObstacle id 9 is used twice"), "{e}");
    }

    fn edges(xml: &str) -> Vec<MapPolyline> {
        let rec = parse_str(xml, "t", "t.xml", true).unwrap();
        rec.map.into_iter().filter(|p| p.kind.is_road_edge()).collect()
    }

    /// Two lanelets side by side (1 left of 2): the union's boundary is the
    /// two outer bounds; the shared bound (y = 0) gives no edge; the ends
    /// (no predecessor / successor) stay open; the road is on each edge's
    /// left.
    #[test]
    fn two_lanelets_give_their_outer_boundary_only() {
        let xml = scenario(&[
            lanelet(
                1,
                &[[0.0, 3.5], [20.0, 3.5]],
                &[[0.0, 0.0], [20.0, 0.0]],
                "<adjacentRight ref=\"2\" drivingDir=\"same\"/>",
            ),
            // Its left bound is lanelet 1's right bound, listed backwards and
            // 5 cm off: still one shared boundary.
            lanelet(
                2,
                &[[0.0, 0.05], [10.0, 0.0], [20.0, 0.05]],
                &[[0.0, -3.5], [20.0, -3.5]],
                "<adjacentLeft ref=\"1\" drivingDir=\"same\"/>",
            ),
        ]);
        let e = edges(&xml);
        assert_eq!(e.len(), 2, "{e:?}");
        for pl in &e {
            let ys: Vec<f64> = pl.points.iter().map(|p| p[1]).collect();
            let y = ys[0];
            assert!(ys.iter().all(|v| (v - y).abs() < 0.2), "a straight outer edge: {ys:?}");
            assert!((y.abs() - 3.5).abs() < 0.2, "at the outer bound: {y}");
            let (a, b) = (pl.points[0], pl.points[pl.points.len() - 1]);
            assert!((b[0] - a[0]).abs() > 18.0, "spans the road: {a:?} -> {b:?}");
            // Road on the left: the top edge runs -x, the bottom one +x.
            assert_eq!(y > 0.0, b[0] < a[0]);
            assert!(
                pl.points
                    .windows(2)
                    .all(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) <= 0.5 + 1e-9)
            );
        }
        let idx = RoadEdgeIndex::new(&e);
        for (q, on) in [
            ([10.0, 0.0], true),
            ([10.0, 2.5], true),
            ([10.0, -2.5], true),
            ([10.0, 4.5], false),
            ([10.0, -4.5], false),
        ] {
            let d = idx.signed_distance(q).unwrap();
            assert_eq!(d < 0.0, on, "{q:?}: {d}");
        }
    }

    /// Lanelets in a row (predecessor / successor) with a joint in the
    /// middle and a 0.4 m unmapped sliver between two of them: no edge at
    /// the joint or along the sliver; a lane that widens leaves a notch
    /// whose edges join (no dangling end inside the road).
    #[test]
    fn joints_and_slivers_are_road() {
        let xml = scenario(&[
            lanelet(
                1,
                &[[0.0, 3.5], [20.0, 3.5]],
                &[[0.0, 0.0], [20.0, 0.0]],
                "<successor ref=\"2\"/>",
            ),
            lanelet(
                2,
                &[[20.0, 3.5], [40.0, 3.5]],
                &[[20.0, 0.0], [40.0, 0.0]],
                "<predecessor ref=\"1\"/>",
            ),
            lanelet(3, &[[0.0, -0.4], [40.0, -0.4]], &[[0.0, -3.9], [40.0, -3.9]], ""),
        ]);
        let e = edges(&xml);
        assert_eq!(e.len(), 2, "{e:?}");
        for pl in &e {
            assert!(pl.points.iter().all(|p| p[1].abs() > 3.0), "only outer bounds: {pl:?}");
        }
        let idx = RoadEdgeIndex::new(&e);
        for x in [1.0, 19.9, 20.0, 20.1, 39.0] {
            for y in [-3.0, -0.2, 0.0, 3.0] {
                assert!(idx.signed_distance([x, y]).unwrap() < 0.0, "({x}, {y}) is on the road");
            }
        }
    }

    /// A ring of four lanelets around a block: the union has a hole (the
    /// block), whose edge is closed and clockwise (road on its left), and
    /// an outer closed counter-clockwise edge.
    #[test]
    fn a_block_gives_two_closed_rings_oriented_road_left() {
        // Lanelets 4 m wide along the sides of a 30 m square, corners shared.
        let (a, b) = (0.0, 30.0);
        let (i, o) = (4.0, 0.0);
        let xml = scenario(&[
            lanelet(
                1,
                &[[a + i, a + i], [b - i, a + i]],
                &[[a + o, a + o], [b - o, a + o]],
                "",
            ),
            lanelet(
                2,
                &[[b - i, a + i], [b - i, b - i]],
                &[[b - o, a + o], [b - o, b - o]],
                "",
            ),
            lanelet(
                3,
                &[[b - i, b - i], [a + i, b - i]],
                &[[b - o, b - o], [a + o, b - o]],
                "",
            ),
            lanelet(
                4,
                &[[a + i, b - i], [a + i, a + i]],
                &[[a + o, b - o], [a + o, a + o]],
                "",
            ),
        ]);
        let e = edges(&xml);
        assert_eq!(e.len(), 2, "{e:?}");
        let mut areas: Vec<f64> = e
            .iter()
            .map(|pl| {
                assert_eq!(pl.points[0], pl.points[pl.points.len() - 1], "closed");
                ring_area(&pl.points)
            })
            .collect();
        areas.sort_by(f64::total_cmp);
        assert!((areas[0] + 22.0 * 22.0).abs() < 15.0, "hole clockwise: {areas:?}");
        assert!(
            (areas[1] - 30.0 * 30.0).abs() < 20.0,
            "outer counter-clockwise: {areas:?}"
        );
        let idx = RoadEdgeIndex::new(&e);
        assert!(idx.signed_distance([2.0, 15.0]).unwrap() < 0.0);
        assert!(
            idx.signed_distance([15.0, 15.0]).unwrap() > 0.0,
            "the block is off the road"
        );
        assert!(idx.signed_distance([-2.0, 15.0]).unwrap() > 0.0);
    }
}
