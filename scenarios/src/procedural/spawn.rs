//! Initial traffic: vehicle bodies (cars, vans, trucks with realistic
//! sizes), driver personalities, routes through the lane graph, placement
//! at the requested density around reserved stretches (the SDC's and the
//! event vehicles'), and initial speeds close to IDM equilibrium (and able
//! to stop for red lights and lane ends) so that burn-in settles quickly
//! instead of starting with shock waves.

use crate::draw::{chance, normal_clipped, uniform, weighted};
use crate::path::LanePos;
use crate::road::{Movement, Road};
use crate::traffic::{Control, Driver, Vehicle};
use harness_core::dynamics::ObjectState;
use harness_core::idm::IdmParams;
use harness_core::rng::HarnessRng;
use harness_core::scene::{ObjectType, SignalState};

/// Size and type of a vehicle.
#[derive(Clone, Copy, Debug)]
pub struct Body {
    pub kind: ObjectType,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub truck: bool,
}

pub fn draw_body(rng: &mut HarnessRng, truck_fraction: f64) -> Body {
    if chance(rng, truck_fraction) {
        Body {
            kind: ObjectType::Vehicle,
            length: uniform(rng, 7.0, 12.0),
            width: uniform(rng, 2.35, 2.55),
            height: uniform(rng, 2.8, 4.0),
            truck: true,
        }
    } else if chance(rng, 0.15) {
        Body {
            kind: ObjectType::Vehicle,
            length: uniform(rng, 5.0, 6.2),
            width: uniform(rng, 1.95, 2.1),
            height: uniform(rng, 1.9, 2.6),
            truck: false,
        }
    } else {
        Body {
            kind: ObjectType::Vehicle,
            length: normal_clipped(rng, 4.6, 0.3, 3.8, 5.3),
            width: uniform(rng, 1.75, 1.98),
            height: uniform(rng, 1.4, 1.75),
            truck: false,
        }
    }
}

pub fn draw_driver(rng: &mut HarnessRng, body: &Body) -> Driver {
    let heavy = body.truck;
    let idm = IdmParams {
        desired_speed: 30.0,
        min_gap: uniform(rng, 1.5, 3.0),
        headway: uniform(rng, 1.0, 1.9) + if heavy { 0.4 } else { 0.0 },
        max_accel: if heavy {
            uniform(rng, 0.7, 1.2)
        } else {
            uniform(rng, 1.2, 2.3)
        },
        comfort_decel: uniform(rng, 1.8, 3.0),
        delta: 4.0,
    };
    let factor = normal_clipped(rng, 1.0, 0.07, 0.85, 1.18) * if heavy { 0.9 } else { 1.0 };
    Driver {
        idm,
        speed_factor: factor,
        politeness: uniform(rng, 0.0, 0.6),
        change_threshold: uniform(rng, 0.1, 0.35),
        safe_decel: uniform(rng, 2.5, 4.0),
        lateral_accel: uniform(rng, 1.6, 2.8),
        lane_change_rate: uniform(rng, 0.8, 1.4),
    }
}

/// Walks arc length `s` on `route[0]` forward along the route: the lane
/// index and arc length on it. None when `s` is beyond the route's end.
pub fn normalize(road: &Road, route: &[u32], mut s: f64) -> Option<(usize, f64)> {
    for (pos, &l) in route.iter().enumerate() {
        let len = road.lanes[l as usize].path.length();
        if s <= len {
            return Some((pos, s));
        }
        s -= len;
    }
    None
}

/// A random route starting on `lane`: at each fork straight is twice as
/// likely as each turn.
pub fn random_route(road: &Road, lane: u32, rng: &mut HarnessRng) -> Vec<u32> {
    let mut route = vec![lane];
    while route.len() < 8 {
        let succ = &road.lanes[*route.last().unwrap() as usize].successors;
        if succ.is_empty() {
            break;
        }
        let weights: Vec<f64> = succ
            .iter()
            .map(|&m| {
                if road.lanes[m as usize].movement == Movement::Straight {
                    2.0
                } else {
                    1.0
                }
            })
            .collect();
        route.push(succ[weighted(rng, &weights)]);
    }
    route
}

/// A vehicle on the centre of `route[pos]` at arc length `s`, heading along the lane.
pub fn make_vehicle(
    road: &Road,
    body: Body,
    driver: Driver,
    route: Vec<u32>,
    pos: usize,
    s: f64,
    speed: f64,
) -> Vehicle {
    let path = &road.lanes[route[pos] as usize].path;
    let seg = path.segment_at(s, 0);
    let p = path.point_at(s, seg);
    let yaw = path.heading[seg];
    Vehicle {
        kind: body.kind,
        length: body.length,
        width: body.width,
        height: body.height,
        driver,
        state: ObjectState::along(p[0], p[1], yaw, speed),
        route,
        pos,
        at: LanePos { s, lateral: 0.0, seg },
        leaving: None,
        cooldown: 0,
        mobil: true,
        mobil_from: 0,
        active: true,
        control: Control::Idm,
        forced_change: None,
        pass: None,
        yellow: None,
        lane_changes: 0,
        last_gap: None,
        log: Vec::new(),
    }
}

/// A stretch of a lane where no generated traffic may start.
#[derive(Clone, Copy, Debug)]
pub struct Reserved {
    pub lane: u32,
    pub s_lo: f64,
    pub s_hi: f64,
}

/// Clearance kept between initial vehicles (bumper to bumper), m.
const SPAWN_CLEARANCE: f64 = 4.0;

/// Adds traffic to every spawn zone at `density` (vehicles per lane-km,
/// drawn per lane) around the vehicles already present and the reserved
/// stretches.
pub fn populate(
    road: &Road,
    rng: &mut HarnessRng,
    density: (f64, f64),
    truck_fraction: f64,
    vehicles: &mut Vec<Vehicle>,
    reserved: &[Reserved],
    max_vehicles: usize,
) {
    let mut blocked: Vec<Vec<(f64, f64)>> = vec![Vec::new(); road.lanes.len()];
    for v in vehicles.iter() {
        blocked[v.lane() as usize].push((v.at.s - 0.5 * v.length, v.at.s + 0.5 * v.length));
    }
    for r in reserved {
        blocked[r.lane as usize].push((r.s_lo, r.s_hi));
    }
    for zone in &road.spawn {
        let rho = uniform(rng, density.0, density.1);
        if rho <= 0.0 || zone.s_hi <= zone.s_lo {
            continue;
        }
        let mean = 1000.0 / rho;
        let mut s = zone.s_lo + uniform(rng, 0.0, mean);
        while s < zone.s_hi && vehicles.len() < max_vehicles {
            let body = draw_body(rng, truck_fraction);
            let lo = s - 0.5 * body.length - SPAWN_CLEARANCE;
            let hi = s + 0.5 * body.length + SPAWN_CLEARANCE;
            let free = blocked[zone.lane as usize].iter().all(|b| hi <= b.0 || lo >= b.1);
            if free {
                let driver = draw_driver(rng, &body);
                let route = random_route(road, zone.lane, rng);
                vehicles.push(make_vehicle(road, body, driver, route, 0, s, 0.0));
                blocked[zone.lane as usize].push((s - 0.5 * body.length, s + 0.5 * body.length));
            }
            // Spacing centre to centre, at least a car length plus clearance.
            s += (mean * uniform(rng, 0.4, 1.6)).max(body.length + 2.0 * SPAWN_CLEARANCE + 1.0);
        }
    }
}

/// Initial speeds: the desired speed, capped so each vehicle can follow its
/// leader on the same lane at IDM equilibrium and can stop comfortably for
/// a red light or a lane end ahead. The first `fixed` vehicles keep their
/// planned speed except for the stop caps.
pub fn assign_speeds(road: &Road, vehicles: &mut [Vehicle], fixed: usize) {
    let mut order: Vec<usize> = (0..vehicles.len()).collect();
    // Front to back within each lane.
    order.sort_by(|&a, &b| {
        let (va, vb) = (&vehicles[a], &vehicles[b]);
        va.lane()
            .cmp(&vb.lane())
            .then(vb.at.s.total_cmp(&va.at.s))
            .then(a.cmp(&b))
    });
    let mut prev: Option<usize> = None;
    for &i in &order {
        let lane_i = vehicles[i].lane();
        let leader = prev.filter(|&p| vehicles[p].lane() == lane_i);
        let v = &vehicles[i];
        let lane = &road.lanes[lane_i as usize];
        let desired = v.driver.speed_factor * lane.speed_limit;
        let mut speed = if i < fixed { v.state.speed() } else { desired * 0.95 };
        let half = 0.5 * v.length;
        // Obstacle at the end of this lane: red light on the next lane or a dead end.
        let to_end = lane.path.length() - v.at.s - half;
        let next = v.route.get(v.pos + 1).map(|&n| &road.lanes[n as usize]);
        let stop_ahead = lane.dead_end
            || next
                .and_then(|n| n.signal)
                .is_some_and(|sig| road.signals[sig as usize].states[0] != SignalState::Go);
        if stop_ahead {
            speed = speed.min((2.0 * 2.0 * (to_end - 2.0).max(0.0)).sqrt());
        }
        if let Some(p) = leader
            && i >= fixed
        {
            let l = &vehicles[p];
            let gap = l.at.s - v.at.s - 0.5 * (l.length + v.length);
            let lead_speed = l.state.speed();
            let equilibrium = ((gap - v.driver.idm.min_gap) / v.driver.idm.headway).max(0.0);
            let stoppable = lead_speed + (2.0 * 2.5 * (gap - v.driver.idm.min_gap).max(0.0)).sqrt();
            speed = speed.min(equilibrium).min(stoppable);
        }
        let v = &mut vehicles[i];
        let yaw = v.state.yaw;
        v.state = ObjectState::along(v.state.x, v.state.y, yaw, speed.max(0.0));
        prev = Some(i);
    }
}
