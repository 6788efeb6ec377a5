//! Scene assembly: draws a scene's family and sizes from the parameters,
//! builds the road, places the SDC, the event and the traffic, runs burn-in
//! and the logged steps, then converts everything into a `Scene` (objects
//! and their logs, WOMD map polylines with connectivity, traffic lights at
//! the logged steps, the SDC route extended 50 m along the lane graph, and
//! sorted tags). All randomness comes from one ChaCha stream seeded by
//! `mix(&[seed, index])`, consumed in a fixed order.

use crate::draw::{chance, int_in, uniform, unit, weighted};
use crate::events::{self, ProceduralEvent, Timing};
use crate::freeway::{self, RoadSpec};
use crate::intersection;
use crate::params::{MAX_LANES, MAX_STEPS, ProceduralParams};
use crate::road::{Family, Road};
use crate::spawn::{Reserved, assign_speeds, draw_body, draw_driver, make_vehicle, normalize, populate};
use crate::traffic::{Control, Traffic, Vehicle};
use harness_core::DT;
use harness_core::dynamics::ObjectState;
use harness_core::rng::{mix, rng_from_seed};
use harness_core::scene::{MapPolyline, ObjectInfo, Scene, TrafficLight, Trajectories};

/// WOMD scenes hold at most 128 objects.
pub const MAX_OBJECTS: usize = 128;
/// Route extension beyond the end of the log, m.
pub const ROUTE_EXTENSION: f64 = 50.0;
/// Share of scenes without an event whose SDC starts behind a leader.
const LEADER_PROBABILITY: f64 = 0.92;
/// The SDC must move at least this far over the log, m.
const SDC_MIN_TRAVEL: f64 = 5.0;
/// A leader closer than this at the current index counts as interaction, m.
const INTERACTION_GAP: f64 = 40.0;

/// Generates scene `index` of the corpus with `seed`. Deterministic:
/// the same arguments give a bitwise identical scene. Parameters are
/// expected to pass `validate()`; out-of-range values are clamped.
pub fn generate_scene(params: &ProceduralParams, seed: u64, index: u64) -> Scene {
    let sim = simulate(params, seed, index, None);
    build_scene(
        &sim.road,
        &sim.vehicles,
        &sim.logged,
        sim.sdc_vehicle,
        sim.current_index,
        sim.num_steps,
        sim.burn_in,
        seed,
        index,
        sim.tags,
    )
}

/// A simulated scene before conversion (kept for white-box tests).
pub(crate) struct Simulated {
    pub road: Road,
    pub vehicles: Vec<Vehicle>,
    pub logged: Vec<usize>,
    pub sdc_vehicle: usize,
    pub current_index: usize,
    pub num_steps: usize,
    pub burn_in: usize,
    pub tags: Vec<String>,
    /// The event that fired, if any (tests and future per-event reports).
    #[allow(dead_code)]
    pub event: Option<ProceduralEvent>,
}

/// Observer called after each simulated step (white-box tests).
pub(crate) type StepHook<'a> = &'a mut dyn FnMut(usize, &Traffic);

pub(crate) fn simulate(params: &ProceduralParams, seed: u64, index: u64, mut hook: Option<StepHook>) -> Simulated {
    let mut rng = rng_from_seed(mix(&[seed, index]));
    let num_steps = params.num_steps.clamp(2, MAX_STEPS) as usize;
    let current_index = params.current_index.clamp(0, num_steps as i64 - 1) as usize;
    let burn_in = params.burn_in_steps.clamp(0, MAX_STEPS) as usize;
    let total_steps = burn_in + num_steps;
    let current_step = burn_in + current_index;

    let f = &params.families;
    let weights: Vec<f64> = [f.straight, f.curved, f.merge, f.intersection]
        .iter()
        .map(|w| if w.is_finite() { w.max(0.0) } else { 0.0 })
        .collect();
    let family = if weights.iter().sum::<f64>() > 0.0 {
        [Family::Straight, Family::Curved, Family::Merge, Family::Intersection][weighted(&mut rng, &weights)]
    } else {
        Family::Straight
    };
    let lanes_lo = params.lanes.min.clamp(1, MAX_LANES);
    let lanes_hi = params.lanes.max.clamp(lanes_lo, MAX_LANES);
    let lanes = int_in(&mut rng, lanes_lo, lanes_hi) as usize;
    let street = family == Family::Intersection;
    let limit_range = if street {
        params.street_speed_limit
    } else {
        params.freeway_speed_limit
    };
    let speed_limit = finite_clamp(uniform(&mut rng, limit_range.min, limit_range.max), 3.0, 45.0, 13.0);
    let truck_fraction = finite_clamp(params.truck_fraction, 0.0, 1.0, 0.0) * if street { 0.5 } else { 1.0 };
    let density = (
        finite_clamp(params.density.min, 0.0, 120.0, 0.0),
        finite_clamp(params.density.max, 0.0, 120.0, 0.0),
    );
    let spec = RoadSpec {
        lanes,
        speed_limit,
        t_current: current_step as f64 * DT,
        t_total: (total_steps - 1) as f64 * DT,
    };
    let road = match family {
        Family::Intersection => {
            let other = int_in(&mut rng, lanes_lo, lanes_hi) as usize;
            intersection::build(&mut rng, &spec, lanes.min(3), other.min(3), total_steps)
        }
        _ => freeway::build(family, &mut rng, &spec),
    };

    // The planned SDC: always a car, desired speed matching its planned speed.
    let plan = &road.sdc;
    let body = draw_body(&mut rng, 0.0);
    let mut driver = draw_driver(&mut rng, &body);
    // A short headway keeps a planned leader within ~40 m at freeway speed.
    driver.idm.headway = driver.idm.headway.min(1.0 + 0.5 * unit(&mut rng));
    let (pos, s) = normalize(&road, &plan.route, plan.s).unwrap_or((0, 1.0));
    driver.speed_factor = (plan.speed / road.lanes[plan.route[pos] as usize].speed_limit).clamp(0.7, 1.15);
    let mut vehicles = vec![make_vehicle(
        &road,
        body,
        driver,
        plan.route.clone(),
        pos,
        s,
        plan.speed,
    )];
    vehicles[0].mobil_from = current_step;
    let sdc_speed = plan.speed;
    let mut reserved = vec![Reserved {
        lane: vehicles[0].lane(),
        s_lo: s - 0.5 * body.length - 6.0,
        s_hi: s + 0.5 * body.length + 4.0 + 1.2 * sdc_speed,
    }];

    // At most one event: the probabilities partition [0, 1).
    let e = &params.event_probability;
    let u = unit(&mut rng);
    let kind = if u < e.hard_brake {
        Some(ProceduralEvent::HardBrake)
    } else if u < e.hard_brake + e.cut_in {
        Some(ProceduralEvent::CutIn)
    } else if u < e.hard_brake + e.cut_in + e.stalled {
        Some(ProceduralEvent::Stalled)
    } else if u < e.hard_brake + e.cut_in + e.stalled + e.blocked_lane {
        Some(ProceduralEvent::BlockedLane)
    } else {
        None
    };
    let timing = Timing {
        current_step,
        total_steps,
    };
    let mut event = None;
    let mut closed_lanes = Vec::new();
    if let Some(kind) = kind
        && let Some(setup) = events::plan(
            kind,
            &road,
            &vehicles[0],
            &mut rng,
            timing,
            truck_fraction,
            &params.blocked_lane,
        )
    {
        vehicles[0].mobil = setup.sdc_mobil;
        if let Some(script) = setup.sdc_script {
            let v = &mut vehicles[0];
            v.state = ObjectState::along(v.state.x, v.state.y, v.state.yaw, script.speed);
            v.control = script.control;
            v.pass = script.pass;
        }
        vehicles.extend(setup.vehicles);
        reserved.extend(setup.reserved);
        closed_lanes = setup.closed_lanes;
        event = Some(kind);
    }
    // Most scenes without an event start the SDC behind a leader.
    if event.is_none()
        && chance(&mut rng, LEADER_PROBABILITY)
        && let Some((mut leader, r)) = events::place_leader(&road, &vehicles[0], &mut rng, truck_fraction)
    {
        // It stays in lane so the interaction survives burn-in.
        leader.mobil = false;
        vehicles.push(leader);
        reserved.push(r);
    }
    let fixed = vehicles.len();
    populate(
        &road,
        &mut rng,
        density,
        truck_fraction,
        &mut vehicles,
        &reserved,
        MAX_OBJECTS,
    );
    assign_speeds(&road, &mut vehicles, fixed);

    // Burn-in, then the logged steps.
    for v in &mut vehicles {
        v.log.reserve_exact(num_steps);
    }
    let mut traffic = Traffic::new(&road, vehicles);
    traffic.closed_lanes = closed_lanes;
    let mut gap_at_current = Vec::new();
    let mut changes_at_current = Vec::new();
    for t in 0..total_steps {
        if t >= burn_in {
            for v in traffic.vehicles.iter_mut().filter(|v| v.active) {
                v.log.push(v.state);
            }
        }
        if t + 1 == total_steps {
            break;
        }
        traffic.step(t);
        if let Some(h) = hook.as_mut() {
            h(t, &traffic);
        }
        if t == current_step {
            gap_at_current = traffic.vehicles.iter().map(|v| v.last_gap).collect();
            changes_at_current = traffic.vehicles.iter().map(|v| v.lane_changes).collect();
        }
    }
    let vehicles = traffic.vehicles;
    if gap_at_current.len() != vehicles.len() {
        gap_at_current = vec![None; vehicles.len()];
        changes_at_current = vec![0; vehicles.len()];
    }

    // Logged objects: everything on the map at the first logged step.
    let logged: Vec<usize> = (0..vehicles.len()).filter(|&i| !vehicles[i].log.is_empty()).collect();
    let travelled = |v: &Vehicle| {
        let (a, b) = (v.log[0], *v.log.last().unwrap());
        (b.x - a.x).hypot(b.y - a.y)
    };
    let full = |v: &Vehicle| v.log.len() == num_steps;
    let planned_ok = full(&vehicles[0]) && travelled(&vehicles[0]) >= SDC_MIN_TRAVEL;
    let sdc_vehicle = if planned_ok {
        0
    } else {
        let candidates: Vec<usize> = logged
            .iter()
            .copied()
            .filter(|&i| {
                full(&vehicles[i]) && travelled(&vehicles[i]) >= SDC_MIN_TRAVEL && vehicles[i].control == Control::Idm
            })
            .collect();
        candidates
            .iter()
            .copied()
            .find(|&i| gap_at_current[i].is_some_and(|g| g < INTERACTION_GAP))
            .or(candidates.first().copied())
            .unwrap_or(0)
    };
    let sdc_vehicle = if vehicles[sdc_vehicle].log.is_empty() {
        logged.first().copied().unwrap_or(0)
    } else {
        sdc_vehicle
    };

    let mut tags = vec![family.tag().to_string()];
    if sdc_vehicle == 0 {
        tags.extend(road.sdc.tags.iter().map(|t| t.to_string()));
        if let Some(kind) = event {
            let happened = match kind {
                ProceduralEvent::CutIn => vehicles[1].forced_change.is_none() && !vehicles[1].log.is_empty(),
                ProceduralEvent::BlockedLane => {
                    !vehicles[1].log.is_empty() && vehicles[0].pass.is_some_and(|p| p.started)
                }
                _ => !vehicles[1].log.is_empty(),
            };
            if happened {
                tags.push(kind.tag().to_string());
                if kind == ProceduralEvent::BlockedLane {
                    let crawls = vehicles[1].control != Control::Stalled;
                    tags.push(format!("blocked_lane:{}", if crawls { "crawler" } else { "stalled" }));
                }
            }
        }
    }
    if vehicles[sdc_vehicle].lane_changes > changes_at_current.get(sdc_vehicle).copied().unwrap_or(0) {
        tags.push("maneuver:lane_change".to_string());
    }
    tags.sort();
    tags.dedup();

    Simulated {
        road,
        vehicles,
        logged,
        sdc_vehicle,
        current_index,
        num_steps,
        burn_in,
        tags,
        event,
    }
}

/// Extends the route `ROUTE_EXTENSION` metres along the SDC's lanes from
/// its last logged position. A dead-end lane (acceleration lane) hands over
/// to its left neighbour with a smooth lateral blend, as a merge would.
fn extend_route(road: &Road, v: &Vehicle, route: &mut Vec<[f64; 2]>) {
    const BLEND: f64 = 30.0;
    let mut s = v.at.s;
    let mut pos = v.pos;
    let mut hint = v.at.seg;
    let lanes = &road.lanes;
    let mut extended = 0.0;
    while extended < ROUTE_EXTENSION {
        s += 1.0;
        extended += 1.0;
        let lane = &lanes[v.route[pos] as usize];
        let path = &lane.path;
        if lane.dead_end
            && pos + 1 == v.route.len()
            && let Some(left) = lane.left
        {
            let target = &lanes[left as usize];
            let p_here = path.point_at(s, hint);
            let h = (hint as i64 + lane.ref_index0 - target.ref_index0).max(0) as usize;
            let on = target.path.project(p_here, h);
            let w = (extended / BLEND).min(1.0);
            let w = w * w * (3.0 - 2.0 * w);
            let p_target = target.path.point_at(on.s, on.seg);
            route.push([
                p_here[0] + w * (p_target[0] - p_here[0]),
                p_here[1] + w * (p_target[1] - p_here[1]),
            ]);
            hint = path.segment_at(s, hint);
            continue;
        }
        if s > path.length() {
            if pos + 1 < v.route.len() {
                s -= path.length();
                pos += 1;
                hint = 0;
                continue;
            }
            break;
        }
        hint = path.segment_at(s, hint);
        route.push(path.point_at(s, hint));
    }
}

fn finite_clamp(v: f64, lo: f64, hi: f64, fallback: f64) -> f64 {
    if v.is_finite() { v.clamp(lo, hi) } else { fallback }
}

#[allow(clippy::too_many_arguments)]
fn build_scene(
    road: &Road,
    vehicles: &[Vehicle],
    logged: &[usize],
    sdc_vehicle: usize,
    current_index: usize,
    num_steps: usize,
    burn_in: usize,
    seed: u64,
    index: u64,
    tags: Vec<String>,
) -> Scene {
    let mut objects = Vec::with_capacity(logged.len());
    let mut log = Trajectories::new(logged.len(), num_steps);
    let mut sdc = 0;
    for (k, &i) in logged.iter().enumerate() {
        let v = &vehicles[i];
        if i == sdc_vehicle {
            sdc = k;
        }
        objects.push(ObjectInfo {
            id: k as i64 + 1,
            kind: v.kind,
            length: v.length,
            width: v.width,
            height: v.height,
        });
        for (t, st) in v.log.iter().enumerate() {
            log.set(k, t, *st);
        }
    }

    let mut map = Vec::with_capacity(road.lanes.len() + road.features.len());
    for (i, lane) in road.lanes.iter().enumerate() {
        let mut pl = MapPolyline::new(Road::lane_id(i as u32), lane.kind, lane.path.pts.clone());
        pl.speed_limit = Some(lane.speed_limit);
        pl.entry_lanes = lane.predecessors.iter().map(|&l| Road::lane_id(l)).collect();
        pl.exit_lanes = lane.successors.iter().map(|&l| Road::lane_id(l)).collect();
        pl.left_neighbors = lane.left.iter().map(|&l| Road::lane_id(l)).collect();
        pl.right_neighbors = lane.right.iter().map(|&l| Road::lane_id(l)).collect();
        map.push(pl);
    }
    map.extend(road.features.iter().cloned());

    let traffic_lights = road
        .signals
        .iter()
        .map(|s| TrafficLight {
            lane_id: Road::lane_id(s.lane),
            stop_point: s.stop_point,
            states: s.states[burn_in..burn_in + num_steps].to_vec(),
        })
        .collect();

    // Route: logged xy from the current index on, then along the lane graph.
    let v = &vehicles[sdc_vehicle];
    let mut route: Vec<[f64; 2]> = v.log[current_index.min(v.log.len() - 1)..]
        .iter()
        .map(|s| [s.x, s.y])
        .collect();
    if v.log.len() == num_steps {
        extend_route(road, v, &mut route);
    }

    Scene {
        id: format!("procedural/s{seed}/{index:06}"),
        source: "procedural".to_string(),
        objects,
        log,
        sdc,
        current_index,
        map,
        traffic_lights,
        route,
        tags,
    }
}
