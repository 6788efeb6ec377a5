//! Injected hard events around the SDC: a leader braking hard, a faster
//! neighbour cutting in with a small gap, a stalled vehicle blocking the
//! lane ahead, and a blocked lane that a slow SDC passes through the open
//! neighbour lane (the stuck test). Each is planned before burn-in by
//! placing the event vehicle relative to the SDC's planned start so that
//! the event happens in the logged future (after the current index),
//! reserving the stretches of lane the manoeuvre needs so generated traffic
//! does not start there.

use crate::draw::{chance, int_in, uniform};
use crate::params::{BlockedLaneParams, PassSide, Range};
use crate::road::Road;
use crate::spawn::{Reserved, draw_body, draw_driver, make_vehicle, normalize};
use crate::traffic::{Control, ForcedChange, Pass, Vehicle};
use harness_core::DT;
use harness_core::rng::HarnessRng;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProceduralEvent {
    HardBrake,
    CutIn,
    Stalled,
    BlockedLane,
}

impl ProceduralEvent {
    pub fn tag(self) -> &'static str {
        match self {
            ProceduralEvent::HardBrake => "event:hard_brake",
            ProceduralEvent::CutIn => "event:cut_in",
            ProceduralEvent::Stalled => "event:stalled",
            ProceduralEvent::BlockedLane => "event:blocked_lane",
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
    /// A scripted SDC (speed, control, pass) replacing its planned one.
    pub sdc_script: Option<SdcScript>,
    /// Lanes other vehicles may not change into (`Traffic::closed_lanes`).
    pub closed_lanes: Vec<u32>,
}

/// How an event overrides the SDC's planned motion.
#[derive(Clone, Copy, Debug)]
pub struct SdcScript {
    /// Initial speed, m/s.
    pub speed: f64,
    pub control: Control,
    pub pass: Option<Pass>,
}

/// Heading cap of the SDC's pass around a blocker relative to the lane, rad
/// (~26 degrees: at 2-5 m/s the SDC clears the blocker's width within about
/// 2 s, i.e. 5-10 m of travel).
const PASS_HEADING: f64 = 0.45;

/// Gap to the blocker left when the logged SDC starts its pass, at least, m.
const PASS_ROOM: f64 = 7.0;

fn draw_range(rng: &mut HarnessRng, r: Range<f64>) -> f64 {
    uniform(rng, r.min, r.max)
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
    kind: ProceduralEvent,
    road: &Road,
    sdc: &Vehicle,
    rng: &mut HarnessRng,
    timing: Timing,
    truck_fraction: f64,
    blocked: &BlockedLaneParams,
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
        ProceduralEvent::HardBrake => {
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
                sdc_script: None,
                closed_lanes: Vec::new(),
            })
        }
        ProceduralEvent::CutIn => {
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
                sdc_script: None,
                closed_lanes: Vec::new(),
            })
        }
        ProceduralEvent::Stalled => {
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
                sdc_script: None,
                closed_lanes: Vec::new(),
            })
        }
        ProceduralEvent::BlockedLane => plan_blocked_lane(road, sdc, rng, timing, truck_fraction, blocked),
    }
}

/// The `blocked_lane` event. The SDC brakes at `approach_decel` from the
/// first sim step to the current one, so at the current index it is
/// exactly `ego_speed` slow and its front is `distance` behind the
/// blocker's rear (a stalled car, or a crawler at constant speed under IDM). The lane between them
/// and everything behind the SDC in its lane and in the passing lane is
/// kept free at spawn, and no vehicle may change into either lane, so no
/// logged vehicle follows the SDC there; the logged SDC then passes through
/// the neighbour lane `pass_delay` after the current index and drives on at
/// its planned desired speed.
fn plan_blocked_lane(
    road: &Road,
    sdc: &Vehicle,
    rng: &mut HarnessRng,
    timing: Timing,
    truck_fraction: f64,
    p: &BlockedLaneParams,
) -> Option<EventSetup> {
    let sdc_lane = sdc.lane();
    let lane = &road.lanes[sdc_lane as usize];
    if road.street || sdc.route.len() != 1 || lane.dead_end || !lane.changes_out {
        return None;
    }
    let usable = |n: Option<u32>| {
        n.filter(|&c| {
            let l = &road.lanes[c as usize];
            l.changes_in && !l.dead_end && l.successors.is_empty()
        })
    };
    let (left, right) = (usable(lane.left), usable(lane.right));
    let target = match (p.side, left, right) {
        (PassSide::Left, l, _) => l?,
        (PassSide::Right, _, r) => r?,
        (PassSide::Either, Some(l), Some(r)) => {
            if chance(rng, 0.5) {
                l
            } else {
                r
            }
        }
        (PassSide::Either, l, r) => l.or(r)?,
    };
    let ego_speed = draw_range(rng, p.ego_speed);
    let decel = draw_range(rng, p.approach_decel);
    let distance = draw_range(rng, p.distance);
    let blocker_speed = if chance(rng, p.crawler_fraction) {
        draw_range(rng, p.crawler_speed)
    } else {
        0.0
    };
    // The pass must start with room to move across before reaching the
    // blocker (~5 m of travel at the steering cap): at most PASS_ROOM of the
    // gap is used up at constant speed before it starts.
    let delay = draw_range(rng, p.pass_delay).min(((distance - PASS_ROOM) / ego_speed.max(0.1)).max(0.0));
    let body = draw_body(rng, truck_fraction);
    let mut driver = draw_driver(rng, &body);
    let t_current = timing.current_step as f64 * DT;
    let t_total = timing.total_steps as f64 * DT;
    // Arc length of the blocker's centre at the current index, and at the
    // start; the SDC covers v T + a T^2 / 2 while braking to `ego_speed`.
    let approach = ego_speed * t_current + 0.5 * decel * t_current * t_current;
    let s_current = sdc.at.s + approach + 0.5 * (sdc.length + body.length) + distance;
    let s0 = s_current - blocker_speed * t_current;
    if s_current + blocker_speed * (t_total - t_current) > lane.path.length() - 30.0 {
        return None;
    }
    let mut v = make_vehicle(road, body, driver, vec![sdc_lane], 0, s0, blocker_speed);
    v.mobil = false;
    if blocker_speed > 0.0 {
        // IDM at a desired speed equal to its own: it crawls at constant speed.
        driver.speed_factor = blocker_speed / lane.speed_limit;
        v.driver = driver;
    } else {
        v.control = Control::Stalled;
    }
    let reserved = vec![
        // Nothing behind the blocker in its lane: the SDC's approach is free
        // and no logged follower would run into an ego that stops.
        Reserved {
            lane: sdc_lane,
            s_lo: 0.0,
            s_hi: s0 + 0.5 * body.length + 10.0,
        },
        // The passing lane is open next to and behind the SDC (traffic
        // starting ahead of it is faster and moves away).
        Reserved {
            lane: target,
            s_lo: 0.0,
            s_hi: sdc.at.s + 0.5 * sdc.length + 20.0,
        },
    ];
    let pass = Pass {
        target,
        // Strictly after the current index: the history stays in lane.
        earliest: timing.current_step + ((delay / DT).round() as usize).max(1),
        max_heading: PASS_HEADING,
        started: false,
    };
    Some(EventSetup {
        vehicles: vec![v],
        reserved,
        sdc_mobil: false,
        sdc_script: Some(SdcScript {
            speed: ego_speed + decel * t_current,
            control: Control::Scripted {
                accel: -decel,
                until: timing.current_step,
            },
            pass: Some(pass),
        }),
        closed_lanes: vec![sdc_lane, target],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assemble::{Simulated, simulate};
    use crate::params::{EventProbabilities, FamilyWeights, ProceduralParams};
    use harness_core::dynamics::ObjectState;
    use harness_core::geometry::{OrientedBox, boxes_overlap};

    fn blocked_lane_params() -> ProceduralParams {
        ProceduralParams {
            families: FamilyWeights {
                straight: 1.0,
                curved: 1.0,
                merge: 0.0,
                intersection: 0.0,
            },
            event_probability: EventProbabilities {
                hard_brake: 0.0,
                cut_in: 0.0,
                stalled: 0.0,
                blocked_lane: 1.0,
            },
            ..Default::default()
        }
    }

    fn logged_box(v: &Vehicle, t: usize) -> Option<OrientedBox> {
        v.log
            .get(t)
            .map(|s| OrientedBox::new(s.x, s.y, v.length, v.width, s.yaw))
    }

    /// Checks one simulated blocked-lane scene; returns the blocker's speed.
    fn check_scene(sim: &Simulated, p: &BlockedLaneParams, what: &str) -> f64 {
        assert_eq!(sim.event, Some(ProceduralEvent::BlockedLane), "{what}");
        assert_eq!(sim.sdc_vehicle, 0, "{what}: the planned SDC is the ego");
        for tag in ["event:blocked_lane", "maneuver:lane_change"] {
            assert!(sim.tags.iter().any(|t| t == tag), "{what}: {:?}", sim.tags);
        }
        let (sdc, blocker) = (&sim.vehicles[0], &sim.vehicles[1]);
        let n = sim.num_steps;
        let ci = sim.current_index;
        assert_eq!(sdc.log.len(), n, "{what}");
        assert_eq!(
            blocker.log.len(),
            n,
            "{what}: the blocker is logged throughout (visible in history)"
        );
        // The blocked lane is the blocker's; project everything on it.
        let lane_i = blocker.route[0];
        let lane = &sim.road.lanes[lane_i as usize].path;
        let on_lane = |s: &ObjectState| lane.project([s.x, s.y], 0);
        // A slow SDC braking in the blocked lane over its whole history.
        let v_ci = sdc.log[ci].speed();
        assert!(
            v_ci >= p.ego_speed.min - 1e-6 && v_ci <= p.ego_speed.max + 1e-6,
            "{what}: ego speed {v_ci} at the current index"
        );
        for t in 0..=ci {
            let e = &sdc.log[t];
            assert!(
                on_lane(e).lateral.abs() < 0.05,
                "{what}: ego off its lane before the pass"
            );
            if t > 0 {
                let dv = e.speed() - sdc.log[t - 1].speed();
                assert!(
                    dv <= -p.approach_decel.min * DT + 1e-9 && dv >= -p.approach_decel.max * DT - 1e-9,
                    "{what}: speed change {dv} at {t}"
                );
            }
        }
        // The blocker `distance` ahead at the current index.
        let (e, b) = (on_lane(&sdc.log[ci]), on_lane(&blocker.log[ci]));
        let gap = (b.s - 0.5 * blocker.length) - (e.s + 0.5 * sdc.length);
        assert!(
            gap >= p.distance.min - 0.3 && gap <= p.distance.max + 0.3,
            "{what}: gap {gap} at the current index"
        );
        // Stalled or crawling at constant speed.
        let speed = blocker.log[0].speed();
        assert!(
            speed == 0.0 || (speed >= p.crawler_speed.min - 0.02 && speed <= p.crawler_speed.max + 0.02),
            "{what}: blocker speed {speed}"
        );
        assert!(
            blocker.log.iter().all(|s| (s.speed() - speed).abs() < 0.05),
            "{what}: the blocker keeps its speed"
        );
        // The log passes it in the neighbour lane and moves far.
        let (e_end, b_end) = (on_lane(&sdc.log[n - 1]), on_lane(&blocker.log[n - 1]));
        assert_ne!(sdc.lane(), lane_i, "{what}: the SDC ends in another lane");
        assert!(e_end.lateral.abs() > 3.0, "{what}: lateral {}", e_end.lateral);
        assert!(
            e_end.s - 0.5 * sdc.length > b_end.s + 0.5 * blocker.length,
            "{what}: the SDC ends past the blocker"
        );
        assert!(
            e_end.s - e.s > 25.0,
            "{what}: the log moves {} m from the current index",
            e_end.s - e.s
        );
        // Nothing logged in the blocked lane behind the blocker (no follower
        // that would run into an ego that stops), and no logged overlap.
        for (k, v) in sim.vehicles.iter().enumerate().skip(2) {
            for (t, st) in v.log.iter().enumerate() {
                let q = on_lane(st);
                let b_s = on_lane(&blocker.log[t.min(n - 1)]).s;
                assert!(
                    !(q.lateral.abs() < 2.5 && q.s < b_s && q.s > 0.0),
                    "{what}: vehicle {k} in the blocked lane behind the blocker at step {t}"
                );
            }
        }
        for t in 0..n {
            let me = logged_box(sdc, t).unwrap();
            for (k, v) in sim.vehicles.iter().enumerate().skip(1) {
                if let Some(o) = logged_box(v, t) {
                    assert!(!boxes_overlap(&me, &o), "{what}: SDC overlaps vehicle {k} at step {t}");
                }
            }
        }
        speed
    }

    #[test]
    fn blocked_lane_scenes_block_a_slow_sdc_that_passes_through_an_open_lane() {
        let p = blocked_lane_params();
        let (mut stalled, mut crawling) = (0, 0);
        for i in 0..80 {
            let sim = simulate(&p, 21, i, None);
            let speed = check_scene(&sim, &p.blocked_lane, &format!("scene {i}"));
            if speed == 0.0 {
                stalled += 1;
            } else {
                crawling += 1;
            }
            assert!(sim.tags.iter().any(|t| t
                == if speed == 0.0 {
                    "blocked_lane:stalled"
                } else {
                    "blocked_lane:crawler"
                }));
        }
        assert!(stalled > 40 && crawling > 10, "stalled {stalled}, crawling {crawling}");
    }

    #[test]
    fn blocked_lane_settings_are_honoured() {
        let mut p = blocked_lane_params();
        p.lanes = Range::new(3, 3);
        p.blocked_lane = BlockedLaneParams {
            distance: Range::fixed(12.0),
            ego_speed: Range::new(1.0, 2.0),
            approach_decel: Range::fixed(0.0),
            crawler_fraction: 1.0,
            crawler_speed: Range::fixed(1.0),
            pass_delay: Range::fixed(0.5),
            side: PassSide::Left,
        };
        let mut planned = 0;
        for i in 0..30 {
            let sim = simulate(&p, 4, i, None);
            let what = format!("scene {i}");
            // A one-sided request cannot be planned from the leftmost lane:
            // those scenes fall back to plain scenes.
            if sim.event.is_none() {
                continue;
            }
            planned += 1;
            let speed = check_scene(&sim, &p.blocked_lane, &what);
            assert!((speed - 1.0).abs() < 0.02, "{what}");
            let lane = &sim.road.lanes[sim.vehicles[1].route[0] as usize];
            assert_eq!(Some(sim.vehicles[0].lane()), lane.left, "{what}: passes on the left");
            // The pass starts 0.5 s after the current index, not before.
            let pass_step = sim.vehicles[0].pass.unwrap().earliest;
            assert_eq!(pass_step, sim.burn_in + sim.current_index + 5, "{what}");
        }
        assert!(planned >= 10, "{planned} of 30 planned");
        p.blocked_lane.side = PassSide::Right;
        for i in 0..30 {
            let sim = simulate(&p, 4, i, None);
            if sim.event.is_some() {
                let lane = &sim.road.lanes[sim.vehicles[1].route[0] as usize];
                assert_eq!(Some(sim.vehicles[0].lane()), lane.right);
            }
        }
    }

    /// The point of the scene: an ego that brakes to a stop at the current
    /// index is stuck by SPEC's rule (log moved >= 5 m, progress ratio < 0.2,
    /// no collision), under log playback and under reactive traffic.
    #[test]
    fn an_ego_that_stops_is_stuck() {
        use harness_core::{Action, BicycleAction, OtherAgents, SceneGeometry, SimConfig, Simulation};
        let p = blocked_lane_params();
        let mut stuck = 0;
        for i in 0..20 {
            let scene = crate::generate_scene(&p, 5, i);
            let geo = SceneGeometry::new(&scene);
            for other in [OtherAgents::LogPlayback, OtherAgents::Idm(Default::default())] {
                let cfg = SimConfig {
                    other_agents: other,
                    ..SimConfig::default()
                };
                let mut sim = Simulation::new(&scene, &geo, cfg);
                while !sim.done() {
                    sim.apply(&Action::Bicycle(BicycleAction::new(-6.0, 0.0)));
                }
                let (m, _) = sim.finish();
                assert!(!m.collision, "{}: a stopped ego is hit", scene.id);
                assert!(
                    m.progress_ratio.is_some_and(|r| r < 0.05),
                    "{}: {:?}",
                    scene.id,
                    m.progress_ratio
                );
                stuck += (m.stuck == Some(true)) as u32;
            }
        }
        assert_eq!(stuck, 40);
    }

    #[test]
    fn blocked_lane_scenes_are_deterministic_and_off_by_default() {
        let p = blocked_lane_params();
        for i in 0..10 {
            let (a, b) = (crate::generate_scene(&p, 9, i), crate::generate_scene(&p, 9, i));
            assert_eq!(
                serde_json::to_vec(&a).unwrap(),
                serde_json::to_vec(&b).unwrap(),
                "scene {i}"
            );
            assert!(a.log.x.iter().zip(&b.log.x).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        // Defaults: never drawn, and absent from the serialised parameters
        // (configs embedding them keep their checkpoint keys).
        let d = ProceduralParams::default();
        assert_eq!(d.event_probability.blocked_lane, 0.0);
        let json = serde_json::to_value(&d).unwrap();
        assert!(json.get("blocked_lane").is_none(), "{json}");
        assert!(json["event_probability"].get("blocked_lane").is_none(), "{json}");
        let json = serde_json::to_value(&p).unwrap();
        assert_eq!(json["event_probability"]["blocked_lane"], 1.0);
        let back: ProceduralParams = serde_json::from_value(json).unwrap();
        assert_eq!(back, p);
    }
}
