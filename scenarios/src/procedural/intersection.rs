//! The signalised 4-way intersection family. Two crossing surface streets
//! (1-3 lanes per direction each) meet in a box with rounded curb returns;
//! every incoming lane continues straight through a connector lane, the
//! rightmost also turns right and the leftmost left (line-arc-line
//! connectors, radii 7-20 m). Signals sit on the connector lanes (as in
//! WOMD, where lights are per lane) with their stop points on the stop
//! line, and cycle through four protected phases (N-S through+right, N-S
//! left, E-W through+right, E-W left) with yellow and all-red clearance, so
//! signal-obeying traffic never has conflicting movements.

use crate::draw::{chance, int_in, uniform, weighted};
use crate::freeway::RoadSpec;
use crate::path::{Frame, LanePath, SampledCurve};
use crate::road::{Family, FeatureBuilder, Lane, Movement, Road, SdcPlan, Signal, SpawnZone};
use harness_core::rng::HarnessRng;
use harness_core::scene::{MapFeatureKind as K, SignalState};
use std::f64::consts::{FRAC_PI_2, PI};

/// Straight length before and after each turning arc (m).
const TURN_STRAIGHT: f64 = 1.5;
const YELLOW: f64 = 3.0;
/// Length of legs the SDC does not use, from the centre, m.
const SHORT_LEG: f64 = 130.0;
/// Incoming traffic starts within this distance of the stop line, m.
const INCOMING_TRAFFIC: f64 = 100.0;
/// Outgoing traffic starts within this distance of the box, m.
const OUTGOING_TRAFFIC: f64 = 70.0;
const ALL_RED: f64 = 2.0;

#[inline]
fn unit_dir(k: usize) -> [f64; 2] {
    let a = k as f64 * FRAC_PI_2;
    [a.cos().round(), a.sin().round()]
}

#[inline]
fn add(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    [a[0] + t * b[0], a[1] + t * b[1]]
}

/// A 90-degree turn from pose (p0, d0) to pose (p1, d1): straight to the
/// arc, the arc, straight to p1. The radius is the shorter distance to the
/// corner minus `TURN_STRAIGHT`.
fn turn_connector(p0: [f64; 2], d0: [f64; 2], p1: [f64; 2], d1: [f64; 2]) -> SampledCurve {
    // Corner = p0 + a d0 = p1 - b d1 (d0 is perpendicular to d1).
    let a = (p1[0] - p0[0]) * d0[0] + (p1[1] - p0[1]) * d0[1];
    let b = -((p0[0] - p1[0]) * d1[0] + (p0[1] - p1[1]) * d1[1]);
    let r = a.min(b) - TURN_STRAIGHT;
    let left = d0[0] * d1[1] - d0[1] * d1[0] > 0.0;
    let normal = if left { [-d0[1], d0[0]] } else { [d0[1], -d0[0]] };
    let arc_start = add(p0, d0, a - r);
    let center = add(arc_start, normal, r);
    let angle0 = (arc_start[1] - center[1]).atan2(arc_start[0] - center[0]);
    let mut c = SampledCurve::line(p0, arc_start);
    c.extend(&SampledCurve::arc(
        center,
        r,
        angle0,
        if left { FRAC_PI_2 } else { -FRAC_PI_2 },
    ));
    let arc_end = *c.pts.last().unwrap();
    c.extend(&SampledCurve::line(arc_end, p1));
    c
}

/// Signal phase of a movement from leg k: N-S legs are 1 and 3.
fn phase_of(leg: usize, movement: Movement) -> usize {
    let ns = leg % 2 == 1;
    match (ns, movement == Movement::Left) {
        (true, false) => 0,
        (true, true) => 1,
        (false, false) => 2,
        (false, true) => 3,
    }
}

/// Signal state of `phase` at time `t` for the cycle `greens` whose phase
/// `first` turns green at `t0`.
fn signal_state(greens: &[f64; 4], first: usize, t0: f64, phase: usize, t: f64) -> SignalState {
    let cycle: f64 = greens.iter().map(|g| g + YELLOW + ALL_RED).sum();
    let mut tau = (t - t0).rem_euclid(cycle);
    for k in 0..4 {
        let p = (first + k) % 4;
        let g = greens[p];
        if tau < g + YELLOW + ALL_RED {
            if p != phase {
                return SignalState::Stop;
            }
            return if tau < g {
                SignalState::Go
            } else if tau < g + YELLOW {
                SignalState::Caution
            } else {
                SignalState::Stop
            };
        }
        tau -= g + YELLOW + ALL_RED;
    }
    SignalState::Stop
}

/// Builds an intersection scene road.
#[allow(clippy::needless_range_loop)] // legs and lanes index several parallel tables
pub fn build(rng: &mut HarnessRng, spec: &RoadSpec, lanes_ns: usize, lanes_ew: usize, total_steps: usize) -> Road {
    let w = uniform(rng, 3.2, 3.7);
    let curb_radius = uniform(rng, 6.0, 10.0);
    let curb_margin = uniform(rng, 0.3, 0.8);
    let limit = spec.speed_limit;
    let lanes_of = |leg: usize| if leg % 2 == 1 { lanes_ns } else { lanes_ew };
    // Half-width of the road a leg belongs to, to its curb.
    let half = |leg: usize| lanes_of(leg) as f64 * w + curb_margin;
    let stop_dist = |leg: usize| half(leg + 1) + curb_radius + TURN_STRAIGHT;

    // SDC: approach leg, lane, movement and distance to its stop line.
    let sdc_leg = int_in(rng, 0, 3) as usize;
    let n_sdc = lanes_of(sdc_leg);
    let sdc_lane_i = int_in(rng, 0, n_sdc as i64 - 1) as usize;
    let mut options = vec![(Movement::Straight, 0.5)];
    if sdc_lane_i == 0 {
        options.push((Movement::Left, 0.6));
    }
    if sdc_lane_i == n_sdc - 1 {
        options.push((Movement::Right, 0.6));
    }
    let sdc_move = options[weighted(rng, &options.iter().map(|o| o.1).collect::<Vec<_>>())].0;
    let sdc_speed = limit * uniform(rng, 0.7, 1.0);
    let sdc_dist = uniform(rng, 10.0, 50.0) + sdc_speed * spec.t_current * uniform(rng, 0.3, 0.9);
    // Only the SDC's approach and exit legs need to be long.
    let sdc_exit_leg = match sdc_move {
        Movement::Left => (sdc_leg + 3) % 4,
        Movement::Right => (sdc_leg + 1) % 4,
        _ => (sdc_leg + 2) % 4,
    };
    let exit_len = (spec.max_speed() * spec.t_total - sdc_dist + 90.0).max(SHORT_LEG);
    let leg_lens: [f64; 4] = std::array::from_fn(|leg| {
        let mut len: f64 = SHORT_LEG;
        if leg == sdc_leg {
            len = len.max(stop_dist(leg) + sdc_dist + 60.0);
        }
        if leg == sdc_exit_leg {
            len = len.max(exit_len);
        }
        len
    });
    let leg_len = |leg: usize| leg_lens[leg % 4];

    let frame = Frame::new(
        [uniform(rng, -300.0, 300.0), uniform(rng, -300.0, 300.0)],
        uniform(rng, -PI, PI),
    );
    let kind = K::LaneSurfaceStreet;
    let mut lanes: Vec<Lane> = Vec::new();
    let mut incoming = [[0u32; 3]; 4];
    let mut outgoing = [[0u32; 3]; 4];
    let place = |pts: &mut Vec<[f64; 2]>| frame.apply_all(pts);
    for leg in 0..4 {
        let u = unit_dir(leg);
        let v = [-u[1], u[0]];
        for i in 0..lanes_of(leg) {
            let lat = (i as f64 + 0.5) * w;
            let mut pts = SampledCurve::line(
                add(add([0.0, 0.0], u, leg_len(leg)), v, lat),
                add(add([0.0, 0.0], u, stop_dist(leg)), v, lat),
            )
            .pts;
            place(&mut pts);
            incoming[leg][i] = lanes.len() as u32;
            let mut lane = Lane::new(LanePath::new(&pts), kind, limit);
            lane.changes_out = false;
            lane.changes_in = false;
            lanes.push(lane);
            let mut pts = SampledCurve::line(
                add(add([0.0, 0.0], u, stop_dist(leg)), v, -lat),
                add(add([0.0, 0.0], u, leg_len(leg)), v, -lat),
            )
            .pts;
            place(&mut pts);
            outgoing[leg][i] = lanes.len() as u32;
            let mut lane = Lane::new(LanePath::new(&pts), kind, limit);
            lane.changes_out = false;
            lane.changes_in = false;
            lanes.push(lane);
        }
        for i in 1..lanes_of(leg) {
            // Incoming lanes are numbered from the centre line: i - 1 is left of i.
            Road::neighbours(&mut lanes, incoming[leg][i - 1], incoming[leg][i]);
            Road::neighbours(&mut lanes, outgoing[leg][i - 1], outgoing[leg][i]);
        }
    }

    // Connectors with their signals.
    let t_current = spec.t_current;
    let mut greens = [
        uniform(rng, 8.0, 16.0),
        uniform(rng, 4.0, 8.0),
        uniform(rng, 8.0, 16.0),
        uniform(rng, 4.0, 8.0),
    ];
    if chance(rng, 0.5) {
        greens.swap(0, 2);
        greens.swap(1, 3);
    }
    let sdc_phase = phase_of(sdc_leg, sdc_move);
    let green_at = uniform(rng, 0.0, t_current + 2.0);
    let mut signals = Vec::new();
    let mut sdc_connector = 0;
    for leg in 0..4 {
        let n = lanes_of(leg);
        let u = unit_dir(leg);
        let v = [-u[1], u[0]];
        for i in 0..n {
            let lat = (i as f64 + 0.5) * w;
            let p0 = add(add([0.0, 0.0], u, stop_dist(leg)), v, lat);
            let d0 = [-u[0], -u[1]];
            let mut moves = vec![(Movement::Straight, (leg + 2) % 4, i)];
            if i + 1 == n {
                moves.push((Movement::Right, (leg + 1) % 4, lanes_of((leg + 1) % 4) - 1));
            }
            if i == 0 {
                moves.push((Movement::Left, (leg + 3) % 4, 0));
            }
            for (mv, to_leg, to_i) in moves {
                let u1 = unit_dir(to_leg);
                let v1 = [-u1[1], u1[0]];
                let p1 = add(add([0.0, 0.0], u1, stop_dist(to_leg)), v1, -(to_i as f64 + 0.5) * w);
                let mut curve = match mv {
                    Movement::Straight => SampledCurve::line(p0, p1),
                    _ => turn_connector(p0, d0, p1, u1),
                };
                place(&mut curve.pts);
                let id = lanes.len() as u32;
                let mut lane = Lane::new(LanePath::new(&curve.pts), kind, limit);
                lane.changes_out = false;
                lane.changes_in = false;
                lane.movement = mv;
                lane.signal = Some(signals.len() as u32);
                lanes.push(lane);
                Road::connect(&mut lanes, incoming[leg][i], id);
                Road::connect(&mut lanes, id, outgoing[to_leg][to_i]);
                let phase = phase_of(leg, mv);
                let states = (0..total_steps)
                    .map(|t| signal_state(&greens, sdc_phase, green_at, phase, t as f64 * harness_core::DT))
                    .collect();
                signals.push(Signal {
                    lane: id,
                    stop_point: curve.pts[0],
                    states,
                });
                if leg == sdc_leg && i == sdc_lane_i && mv == sdc_move {
                    sdc_connector = id;
                }
            }
        }
    }

    // Map features: centre lines, lane lines, curb returns, crosswalks.
    let mut fb = FeatureBuilder::new(lanes.len());
    for leg in 0..4 {
        let u = unit_dir(leg);
        let v = [-u[1], u[0]];
        let d = stop_dist(leg);
        let line = |lat: f64| {
            let mut pts = SampledCurve::line(
                add(add([0.0, 0.0], u, d), v, lat),
                add(add([0.0, 0.0], u, leg_len(leg)), v, lat),
            )
            .pts;
            place(&mut pts);
            pts
        };
        fb.push(K::RoadLineSolidDoubleYellow, line(0.0));
        for i in 1..lanes_of(leg) {
            fb.push(K::RoadLineBrokenSingleWhite, line(i as f64 * w));
            fb.push(K::RoadLineBrokenSingleWhite, line(-(i as f64) * w));
        }
        // Curb between this leg and the next (counter-clockwise), road on its left:
        // in the basis (u, u_next) it runs in along this leg's edge, round the
        // corner arc, and out along the next leg's edge.
        let un = unit_dir(leg + 1);
        let (ha, hb) = (half(leg + 1), half(leg));
        let to_world = |p: [f64; 2]| [p[0] * u[0] + p[1] * un[0], p[0] * u[1] + p[1] * un[1]];
        let mut curb = SampledCurve::line([leg_len(leg), hb], [ha + curb_radius, hb]);
        curb.extend(&SampledCurve::arc(
            [ha + curb_radius, hb + curb_radius],
            curb_radius,
            -FRAC_PI_2,
            -FRAC_PI_2,
        ));
        curb.extend(&SampledCurve::line([ha, hb + curb_radius], [ha, leg_len(leg + 1)]));
        let mut pts: Vec<[f64; 2]> = curb.pts.iter().map(|p| to_world(*p)).collect();
        place(&mut pts);
        fb.push(K::RoadEdgeBoundary, pts);
        // Crosswalk across this leg between the box and the stop line.
        let hw = half(leg);
        let c0 = half(leg + 1) + 0.5;
        let c1 = c0 + 3.0;
        let mut cw = vec![
            add(add([0.0, 0.0], u, c0), v, -hw),
            add(add([0.0, 0.0], u, c0), v, hw),
            add(add([0.0, 0.0], u, c1), v, hw),
            add(add([0.0, 0.0], u, c1), v, -hw),
            add(add([0.0, 0.0], u, c0), v, -hw),
        ];
        place(&mut cw);
        fb.push(K::Crosswalk, cw);
    }

    let mut spawn = Vec::new();
    for leg in 0..4 {
        for i in 0..lanes_of(leg) {
            // Traffic near the box only: far away it would never interact.
            let li = incoming[leg][i];
            let len = lanes[li as usize].path.length();
            let reach = if leg == sdc_leg {
                sdc_dist + 60.0
            } else {
                INCOMING_TRAFFIC
            };
            spawn.push(SpawnZone {
                lane: li,
                s_lo: (len - reach).max(3.0),
                s_hi: len - 4.0,
            });
            let lo = outgoing[leg][i];
            let len = lanes[lo as usize].path.length();
            spawn.push(SpawnZone {
                lane: lo,
                s_lo: 3.0,
                s_hi: OUTGOING_TRAFFIC.min(len - 30.0),
            });
        }
    }
    let approach = incoming[sdc_leg][sdc_lane_i];
    let exit = lanes[sdc_connector as usize].successors[0];
    let sdc_s = lanes[approach as usize].path.length() - sdc_dist;
    let tag = match sdc_move {
        Movement::Left => "maneuver:left_turn",
        Movement::Right => "maneuver:right_turn",
        _ => "maneuver:straight_through",
    };
    let sdc = SdcPlan {
        route: vec![approach, sdc_connector, exit],
        s: sdc_s,
        speed: sdc_speed,
        tags: vec![tag],
    };
    Road {
        family: Family::Intersection,
        lanes,
        features: fb.features,
        signals,
        spawn,
        sdc,
        street: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::rng::rng_from_seed;
    use harness_core::roadgraph::RoadEdgeIndex;

    #[test]
    fn connectors_stay_on_road_and_phases_never_conflict() {
        for seed in 0..20 {
            let mut rng = rng_from_seed(seed);
            let spec = RoadSpec {
                lanes: 2,
                speed_limit: 13.0,
                t_current: 6.0,
                t_total: 14.0,
            };
            let (a, b) = (1 + seed as usize % 3, 1 + (seed as usize / 3) % 3);
            let road = build(&mut rng, &spec, a, b, 141);
            let edges = RoadEdgeIndex::new(&road.features);
            for lane in &road.lanes {
                for p in &lane.path.pts {
                    let d = edges.signed_distance(*p).unwrap();
                    assert!(d < -1.4, "lane point {p:?} signed distance {d}");
                }
                assert!(lane.path.max_abs_curvature < 0.2);
            }
            // Connectors that may be entered at the same time never cross
            // (unless they leave the same incoming lane).
            for t in (0..141).step_by(5) {
                let open: Vec<&Lane> = road
                    .signals
                    .iter()
                    .filter(|s| s.states[t] != SignalState::Stop)
                    .map(|s| &road.lanes[s.lane as usize])
                    .collect();
                for (a, la) in open.iter().enumerate() {
                    for lb in &open[a + 1..] {
                        if la.predecessors == lb.predecessors {
                            continue;
                        }
                        let close = la
                            .path
                            .pts
                            .iter()
                            .any(|p| lb.path.pts.iter().any(|q| (p[0] - q[0]).hypot(p[1] - q[1]) < 2.5));
                        assert!(!close, "seed {seed}: conflicting connectors open together at step {t}");
                    }
                }
            }
        }
    }
}
