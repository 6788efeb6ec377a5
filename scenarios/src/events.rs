//! Injected hard events around the SDC: a leader braking hard, a faster
//! neighbour cutting in with a small gap, a stalled vehicle blocking the
//! lane ahead. Each is planned before burn-in by placing the event vehicle
//! relative to the SDC's planned start so that the event happens in the
//! logged future (after the current index), reserving the stretches of
//! lane the manoeuvre needs so generated traffic does not start there.

use crate::draw::{int_in, uniform};
use crate::road::Road;
use crate::spawn::{Reserved, draw_body, draw_driver, make_vehicle, normalize};
use crate::traffic::{Control, ForcedChange, Vehicle};
use harness_core::DT;
use harness_core::rng::HarnessRng;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventKind {
    HardBrake,
    CutIn,
    Stalled,
}

impl EventKind {
    pub fn tag(self) -> &'static str {
        match self {
            EventKind::HardBrake => "event:hard_brake",
            EventKind::CutIn => "event:cut_in",
            EventKind::Stalled => "event:stalled",
        }
    }
}

/// What an event adds to the scene.
pub struct EventSetup {
    pub vehicles: Vec<Vehicle>,
    pub reserved: Vec<Reserved>,
    /// Whether the SDC keeps MOBIL lane changes (off when a change would
    /// let it escape the event before it happens).
    pub sdc_mobil: bool,
}

/// Sim steps: burn-in plus the current index.
#[derive(Clone, Copy, Debug)]
pub struct Timing {
    pub current_step: usize,
    pub total_steps: usize,
}

/// A leader for the SDC on its route at a car-following gap (interaction
/// in scenes without an event, and the hard-braking vehicle). None when it
/// would start beyond a signal ahead of the SDC or past the route's end.
pub fn place_leader(
    road: &Road,
    sdc: &Vehicle,
    rng: &mut HarnessRng,
    truck_fraction: f64,
) -> Option<(Vehicle, Reserved)> {
    let body = draw_body(rng, truck_fraction);
    let mut driver = draw_driver(rng, &body);
    driver.speed_factor = sdc.driver.speed_factor * uniform(rng, 0.9, 1.0);
    let sdc_speed = sdc.state.speed();
    let gap = (2.0 + sdc_speed * uniform(rng, 0.9, 1.6)).max(8.0);
    let s = sdc.at.s + 0.5 * (sdc.length + body.length) + gap;
    let route = sdc.route[sdc.pos..].to_vec();
    let (pos, s_on) = normalize(road, &route, s)?;
    if route[..=pos]
        .iter()
        .skip(1)
        .any(|&l| road.lanes[l as usize].signal.is_some())
    {
        return None;
    }
    let v = make_vehicle(road, body, driver, route, pos, s_on, sdc_speed);
    let reserved = Reserved {
        lane: sdc.lane(),
        s_lo: sdc.at.s - 8.0,
        s_hi: s + 0.5 * body.length + 8.0,
    };
    Some((v, reserved))
}

/// Plans `kind` around `sdc` (vehicle 0). None when the road cannot host it
/// (no adjacent lane for a cut-in, no room ahead, a signal in the way).
pub fn plan(
    kind: EventKind,
    road: &Road,
    sdc: &Vehicle,
    rng: &mut HarnessRng,
    timing: Timing,
    truck_fraction: f64,
) -> Option<EventSetup> {
    let sdc_lane = sdc.lane();
    let sdc_speed = sdc.state.speed();
    let limit = road.lanes[sdc_lane as usize].speed_limit;
    // The event fires 0.5-4 s into the logged future.
    let latest = timing.total_steps.saturating_sub(15);
    let fire = (timing.current_step as i64 + int_in(rng, 5, 40))
        .min(latest as i64)
        .max(timing.current_step as i64) as usize;
    match kind {
        EventKind::HardBrake => {
            let (mut v, reserved) = place_leader(road, sdc, rng, truck_fraction * 0.5)?;
            v.mobil = false;
            let duration = int_in(rng, 15, 35) as usize;
            v.control = Control::Brake {
                from: fire,
                until: fire + duration,
                decel: uniform(rng, 4.0, 6.0),
            };
            Some(EventSetup {
                vehicles: vec![v],
                reserved: vec![reserved],
                sdc_mobil: false,
            })
        }
        EventKind::CutIn => {
            let lane = &road.lanes[sdc_lane as usize];
            if !lane.changes_in || sdc.route.len() != 1 {
                return None;
            }
            let usable = |n: Option<u32>| {
                n.filter(|&c| {
                    let l = &road.lanes[c as usize];
                    l.changes_out && !l.dead_end && l.successors.is_empty()
                })
            };
            let cutter_lane = usable(lane.left).or(usable(lane.right))?;
            let body = draw_body(rng, 0.0);
            let mut driver = draw_driver(rng, &body);
            // Slightly ahead in the next lane and a little faster, so that the
            // gap at the firing step barely depends on the traffic around.
            let dv = uniform(rng, 0.0, 1.0);
            let gap = uniform(rng, 2.0, 8.0);
            let t_fire = fire as f64 * DT;
            let s_along = sdc.at.s + 0.5 * (sdc.length + body.length) + gap - 0.5 * dv * t_fire;
            let cl = &road.lanes[cutter_lane as usize];
            // Same arc length on the neighbour, through the shared reference samples.
            let p = lane.path.point_at(s_along, sdc.at.seg);
            let hint =
                (lane.path.segment_at(s_along, sdc.at.seg) as i64 + lane.ref_index0 - cl.ref_index0).max(0) as usize;
            let at = cl.path.project(p, hint);
            if at.s < 5.0 || at.s > cl.path.length() - 80.0 {
                return None;
            }
            let speed = sdc_speed + dv;
            driver.speed_factor = sdc.driver.speed_factor * (1.0 + dv / sdc_speed.max(1.0));
            let mut v = make_vehicle(road, body, driver, vec![cutter_lane], 0, at.s, speed);
            v.mobil = false;
            v.forced_change = Some(ForcedChange {
                behind: 0,
                earliest: fire.saturating_sub(5),
                deadline: fire + 30,
                min_gap: 1.5,
                max_gap: gap + 10.0,
                speed_factor_after: (sdc_speed - uniform(rng, 1.0, 4.0)).max(3.0) / limit,
            });
            let reserved = vec![
                Reserved {
                    lane: sdc_lane,
                    s_lo: sdc.at.s - 8.0,
                    s_hi: sdc.at.s + 90.0,
                },
                // Room for the cutter to overtake: it is faster than the traffic ahead of it.
                Reserved {
                    lane: cutter_lane,
                    s_lo: at.s - 25.0,
                    s_hi: at.s + 80.0 + 0.8 * speed * t_fire,
                },
            ];
            Some(EventSetup {
                vehicles: vec![v],
                reserved,
                sdc_mobil: false,
            })
        }
        EventKind::Stalled => {
            if road.street || sdc.route.len() != 1 || road.lanes[sdc_lane as usize].dead_end {
                return None;
            }
            let ahead = sdc_speed * timing.current_step as f64 * DT + uniform(rng, 30.0, 90.0);
            let s = sdc.at.s + ahead;
            let lane = &road.lanes[sdc_lane as usize];
            if s > lane.path.length() - 30.0 {
                return None;
            }
            let body = draw_body(rng, truck_fraction);
            let driver = draw_driver(rng, &body);
            let mut v = make_vehicle(road, body, driver, vec![sdc_lane], 0, s, 0.0);
            v.mobil = false;
            v.control = Control::Stalled;
            let reserved = vec![Reserved {
                lane: sdc_lane,
                s_lo: s - 45.0,
                s_hi: s + 10.0,
            }];
            Some(EventSetup {
                vehicles: vec![v],
                reserved,
                sdc_mobil: true,
            })
        }
    }
}
