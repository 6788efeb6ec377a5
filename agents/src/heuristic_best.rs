//! `heuristic-best`: picks the lane-lattice candidate of lowest cost, a
//! sanity row for the motion priors. Cost = - progress along the route
//! + collision with constant-velocity predictions of the other objects
//! (earlier is worse) + offroad + running a red light + distance from the
//! route at the end + a small lane-change penalty. It sees only the
//! present (no logged future), as every non-expert agent must.

use crate::lattice::{LaneLattice, LatticeParams};
use crate::motion::{Candidate, MotionGenerator};
use harness_core::geometry::{OrientedBox, boxes_overlap};
use harness_core::metrics::is_offroad;
use harness_core::roadgraph::ArcPolyline;
use harness_core::{Action, Agent, AgentError, BicycleAction, DT, Decision, Observation, SignalState};
use serde::{Deserialize, Serialize};

/// Cost weights (suite `params:`), plus the lattice's own settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeuristicBestParams {
    pub lattice: LatticeParams,
    /// Cost of a predicted collision (scaled down the later it happens).
    pub collision: f64,
    /// Cost of a box corner off the road.
    pub offroad: f64,
    /// Cost of crossing a red stop line.
    pub red_light: f64,
    /// Cost per metre of lateral distance from the route at the end.
    pub route_offset: f64,
    /// Cost of a lane change.
    pub lane_change: f64,
    /// Cost of coming closer than `buffer` to a predicted object.
    pub near_miss: f64,
    /// Clearance kept around other objects, m (added to their length and,
    /// halved, to their width).
    pub buffer: f64,
    /// Extra clearance ahead per m/s of ego speed, s (a time headway).
    pub headway: f64,
    /// Reward per metre of progress along the route.
    pub progress: f64,
}

impl Default for HeuristicBestParams {
    fn default() -> Self {
        Self {
            lattice: LatticeParams::default(),
            collision: 1000.0,
            offroad: 300.0,
            red_light: 300.0,
            route_offset: 3.0,
            lane_change: 2.0,
            near_miss: 200.0,
            buffer: 2.0,
            headway: 0.8,
            progress: 0.5,
        }
    }
}

pub struct HeuristicBestAgent {
    name: String,
    params: HeuristicBestParams,
    lattice: LaneLattice,
}

impl HeuristicBestAgent {
    pub fn new(name: &str, params: HeuristicBestParams) -> Result<Self, crate::lattice::LatticeParamError> {
        params.lattice.validate()?;
        Ok(Self {
            name: name.to_string(),
            lattice: LaneLattice::new(params.lattice.clone()),
            params,
        })
    }

    /// The cost of one candidate (lower is better).
    pub fn cost(&self, obs: &Observation<'_>, cand: &Candidate) -> f64 {
        cost_terms(&self.params, obs, cand).map_or(f64::INFINITY, |t| t.cost)
    }

    fn choose(&self, obs: &Observation<'_>, set: &[Candidate]) -> Action {
        let best = set
            .iter()
            .map(|c| (self.cost(obs, c), c))
            .filter(|(cost, _)| cost.is_finite())
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((_, c)) => c.to_action(),
            None => Action::Bicycle(BicycleAction::default()),
        }
    }
}

impl Agent for HeuristicBestAgent {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let obs: Vec<Observation> = batch.iter().map(|d| d.obs).collect();
        let sets = self.lattice.propose(&obs)?;
        Ok(obs.iter().zip(&sets).map(|(o, s)| self.choose(o, s)).collect())
    }

    fn candidates(&self, obs: &Observation<'_>) -> Result<Vec<Vec<[f64; 3]>>, AgentError> {
        let sets = self.lattice.propose(std::slice::from_ref(obs))?;
        Ok(sets.into_iter().flatten().map(|c| c.waypoints).collect())
    }
}

/// What the rule scores of one candidate, term by term, and its cost
/// (lower is better); `None` for a candidate without waypoints. CIMRL's
/// trajectory encoder reads these terms as candidate features, so the
/// learned selector sees everything the rule does.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostTerms {
    /// Progress along the route to the last waypoint, m.
    pub progress: f64,
    /// Lateral distance from the route at the last waypoint, m (signed).
    pub lateral_end: f64,
    /// A lattice candidate that leaves the current lane (`keep*` / `route` do not).
    pub lane_change: bool,
    /// Waypoint index of the first overlap with a constant-velocity object.
    pub first_hit: Option<usize>,
    /// Waypoint index of the first near miss (the padded box, headway included).
    pub first_near_miss: Option<usize>,
    /// A checked box (every 0.5 s and the last) off the road.
    pub offroad: bool,
    /// Red stop lines the path crosses.
    pub red_lights: u32,
    /// The rule's cost of these terms with `HeuristicBestParams`' weights.
    pub cost: f64,
}

/// The rule's terms and cost of one candidate (see [`CostTerms`]).
pub fn cost_terms(p: &HeuristicBestParams, obs: &Observation<'_>, cand: &Candidate) -> Option<CostTerms> {
    let ego = obs.ego();
    let (sy, cy) = ego.yaw.sin_cos();
    let obj = &obs.scene.objects[obs.scene.sdc];
    let world: Vec<[f64; 3]> = cand
        .waypoints
        .iter()
        .map(|w| {
            [
                ego.x + cy * w[0] - sy * w[1],
                ego.y + sy * w[0] + cy * w[1],
                ego.yaw + w[2],
            ]
        })
        .collect();
    let last = world.last()?;
    let route = &obs.geometry.route;
    let s_now = route.project([ego.x, ego.y]).map_or(0.0, |q| q.s);
    let (s_end, lateral_end) = route
        .project([last[0], last[1]])
        .map_or((s_now, 0.0), |q| (q.s, q.lateral));
    let mut cost = -p.progress * (s_end - s_now) + p.route_offset * lateral_end.abs();
    let lane_change = !cand.label.starts_with("keep") && cand.label != "route";
    if lane_change {
        cost += p.lane_change;
    }
    let (mut first_hit, mut first_near_miss) = (None, None);
    let n = world.len() as f64;
    let speed_at = |k: usize| {
        let prev = if k == 0 {
            [ego.x, ego.y]
        } else {
            [world[k - 1][0], world[k - 1][1]]
        };
        (world[k][0] - prev[0]).hypot(world[k][1] - prev[1]) / DT
    };
    for (k, w) in world.iter().enumerate() {
        let t = (k + 1) as f64 * DT;
        let me = OrientedBox::new(w[0], w[1], obj.length, obj.width, w[2]);
        for j in 0..obs.scene.num_objects() {
            if j == obs.scene.sdc {
                continue;
            }
            let Some(o) = obs.object(j) else { continue };
            let oj = &obs.scene.objects[j];
            let (x, y) = (o.x + o.vx * t, o.y + o.vy * t);
            if (x - me.x).abs() > 15.0 || (y - me.y).abs() > 15.0 {
                continue;
            }
            if first_hit.is_none() && boxes_overlap(&me, &OrientedBox::new(x, y, oj.length, oj.width, o.yaw)) {
                first_hit = Some(k);
                cost += p.collision * (1.0 - 0.5 * k as f64 / n);
            }
            let pad = p.buffer + p.headway * speed_at(k);
            let padded = OrientedBox::new(x, y, oj.length + pad, oj.width + 0.5 * p.buffer, o.yaw);
            if first_near_miss.is_none() && boxes_overlap(&me, &padded) {
                first_near_miss = Some(k);
                cost += p.near_miss * (1.0 - 0.5 * k as f64 / n);
            }
        }
        if first_hit.is_some() {
            break;
        }
    }
    let checks = world
        .iter()
        .enumerate()
        .filter(|(k, _)| k % 5 == 4 || *k + 1 == world.len());
    let offroad = checks
        .map(|(_, w)| OrientedBox::new(w[0], w[1], obj.length, obj.width, w[2]))
        .any(|b| is_offroad(&obs.geometry.edges, &b));
    if offroad {
        cost += p.offroad;
    }
    let mut red_lights = 0;
    let path = ArcPolyline::new(&world.iter().map(|w| [w[0], w[1]]).collect::<Vec<_>>());
    for light in &obs.scene.traffic_lights {
        if light.states.get(obs.step) == Some(&SignalState::Stop)
            && let Some(q) = path.project(light.stop_point)
            && q.lateral.abs() < 2.0
            && q.s > 0.5 * obj.length
            && q.s < path.length()
        {
            cost += p.red_light;
            red_lights += 1;
        }
    }
    Some(CostTerms {
        progress: s_end - s_now,
        lateral_end,
        lane_change,
        first_hit,
        first_near_miss,
        offroad,
        red_lights,
        cost,
    })
}
