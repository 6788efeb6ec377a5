//! The traffic model that produces the logs: per-driver IDM car following
//! (`harness_core::idm::idm_accel`) against vehicles, red/yellow stop lines,
//! dead-end lanes and merging vehicles ahead on the route; MOBIL lane
//! changes (incentive with politeness, safety criterion on the new
//! follower) executed as smooth lateral motion; and a path-tracking
//! steering law (curvature feed-forward plus heading/lateral feedback).
//! Every state after a vehicle's first is produced by
//! `harness_core::dynamics::bicycle_step` from a sanitized action, with the
//! curvature zeroed where inverse dynamics cannot observe it (below
//! `LOW_SPEED`), so logs are exactly bicycle-consistent.

use crate::path::LanePos;
use crate::road::{Lane, Road};
use harness_core::dynamics::{BicycleAction, LOW_SPEED, MAX_ACCEL, MAX_CURVATURE, ObjectState, bicycle_step};
use harness_core::geometry::wrap_angle;
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::scene::{ObjectType, SignalState};
use harness_core::DT;

/// A driver's personality, drawn per vehicle.
#[derive(Clone, Copy, Debug)]
pub struct Driver {
    /// IDM parameters; `desired_speed` is recomputed every step from
    /// `speed_factor`, the lane's limit and the curves ahead.
    pub idm: IdmParams,
    /// Desired speed relative to the posted limit.
    pub speed_factor: f64,
    /// MOBIL politeness p.
    pub politeness: f64,
    /// MOBIL switching threshold, m/s^2.
    pub change_threshold: f64,
    /// MOBIL safety: the new follower may have to brake at most this, m/s^2.
    pub safe_decel: f64,
    /// Comfortable lateral acceleration in curves, m/s^2.
    pub lateral_accel: f64,
    /// Lateral speed of lane changes, m/s.
    pub lane_change_rate: f64,
}

/// Longitudinal control mode (events override IDM).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Control {
    Idm,
    /// Stopped for good (stalled vehicle).
    Stalled,
    /// Brakes at `decel` during sim steps [from, until), IDM otherwise.
    Brake { from: usize, until: usize, decel: f64 },
}

/// A scripted lane change into `target` once the gap from this vehicle's
/// rear to `behind`'s front is in [min_gap, max_gap] (any gap >= min_gap
/// after `deadline`), from sim step `earliest` on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForcedChange {
    pub behind: usize,
    pub earliest: usize,
    pub deadline: usize,
    pub min_gap: f64,
    pub max_gap: f64,
    /// Desired speed factor after cutting in.
    pub speed_factor_after: f64,
}

/// One simulated vehicle.
#[derive(Clone, Debug)]
pub struct Vehicle {
    pub kind: ObjectType,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub driver: Driver,
    pub state: ObjectState,
    /// Lanes it will drive; `route[pos]` is the current lane.
    pub route: Vec<u32>,
    pub pos: usize,
    /// Projection on the current lane.
    pub at: LanePos,
    /// The lane being left during a lane change and the projection on it.
    pub leaving: Option<(u32, LanePos)>,
    /// Steps before another lane change may start.
    pub cooldown: u32,
    pub mobil: bool,
    /// MOBIL only from this sim step on (the SDC keeps its lane during
    /// burn-in so the planned interaction is still there at the current step).
    pub mobil_from: usize,
    pub active: bool,
    pub control: Control,
    pub forced_change: Option<ForcedChange>,
    /// Stop decision taken at the onset of a yellow: (signal, stop?).
    pub yellow: Option<(u32, bool)>,
    /// Lane changes completed or started (for tags).
    pub lane_changes: u32,
    /// Gap to the nearest obstacle ahead at the last step, m.
    pub last_gap: Option<f64>,
    /// Logged states (from the first logged step while active).
    pub log: Vec<ObjectState>,
}

impl Vehicle {
    #[inline]
    pub fn lane(&self) -> u32 {
        self.route[self.pos]
    }
}

/// Lookahead for obstacles, m.
const LOOKAHEAD: f64 = 160.0;
/// Vehicles count as still occupying the lane they leave until they are
/// this close to the new lane's centre, m.
const LEAVING_RELEASE: f64 = 1.2;
/// Vehicles on a diverging sibling connector overlap ours this far, m.
const DIVERGE_OVERLAP: f64 = 14.0;
/// Free-road deceleration cap when above the desired speed (curves ahead,
/// lower limits), m/s^2: IDM's free term alone would brake very hard.
const FREE_DECEL: f64 = 2.0;
/// Deceleration used to look ahead for curves, m/s^2.
const CURVE_DECEL: f64 = 1.5;
/// Paved room past the end of a dead-end lane usable to finish a lane change, m.
const TAPER_ROOM: f64 = 30.0;
/// Steps between MOBIL evaluations of one vehicle.
const MOBIL_PERIOD: usize = 5;
/// Steps after a lane change before the next.
const CHANGE_COOLDOWN: u32 = 40;

/// IDM against several obstacles: the free-road term once (decelerating
/// at most `FREE_DECEL` above the desired speed) plus the most negative
/// interaction term over the obstacles, each from `idm_accel`.
struct Obstacles {
    p: IdmParams,
    speed: f64,
    free: f64,
    interaction: f64,
    nearest: Option<f64>,
}

impl Obstacles {
    fn new(p: IdmParams, speed: f64) -> Self {
        Self { p, speed, free: idm_accel(&p, speed, None), interaction: 0.0, nearest: None }
    }

    fn consider(&mut self, gap: f64, lead_speed: f64) {
        let a = idm_accel(&self.p, self.speed, Some(Leader { gap, speed: lead_speed })) - self.free;
        self.interaction = self.interaction.min(a);
        self.nearest = Some(self.nearest.map_or(gap, |n| n.min(gap)));
    }

    fn accel(&self) -> f64 {
        self.free.max(-FREE_DECEL).min(self.p.max_accel) + self.interaction
    }
}

/// The traffic simulation over one road.
pub struct Traffic<'r> {
    pub road: &'r Road,
    pub vehicles: Vec<Vehicle>,
    /// Per lane, (arc length on that lane, vehicle) sorted by arc length.
    buckets: Vec<Vec<(f64, u32)>>,
    accel: Vec<f64>,
}

impl<'r> Traffic<'r> {
    pub fn new(road: &'r Road, vehicles: Vec<Vehicle>) -> Self {
        let n = vehicles.len();
        Self { road, vehicles, buckets: vec![Vec::new(); road.lanes.len()], accel: vec![0.0; n] }
    }

    #[inline]
    fn lane(&self, i: u32) -> &'r Lane {
        &self.road.lanes[i as usize]
    }

    fn rebuild_buckets(&mut self) {
        for b in &mut self.buckets {
            b.clear();
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            if !v.active {
                continue;
            }
            self.buckets[v.lane() as usize].push((v.at.s, i as u32));
            if let Some((lane, at)) = v.leaving {
                self.buckets[lane as usize].push((at.s, i as u32));
            }
        }
        for b in &mut self.buckets {
            b.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
    }

    /// One simulation step at sim step `t`.
    pub fn step(&mut self, t: usize) {
        self.rebuild_buckets();
        for i in 0..self.vehicles.len() {
            if self.vehicles[i].active && (t + i) % MOBIL_PERIOD == 0 {
                self.consider_lane_change(i, t);
            }
        }
        for i in 0..self.vehicles.len() {
            if !self.vehicles[i].active {
                continue;
            }
            let (a, yellow, gap) = self.longitudinal(i, t);
            self.accel[i] = a;
            let v = &mut self.vehicles[i];
            v.yellow = yellow;
            v.last_gap = gap;
        }
        for i in 0..self.vehicles.len() {
            if self.vehicles[i].active {
                self.advance(i);
            }
        }
    }

    /// IDM acceleration against the obstacles on `route` from (pos, s),
    /// the stop decision at a yellow light and the gap to the nearest
    /// obstacle.
    fn idm_on_route(
        &self,
        me: usize,
        route: &[u32],
        pos: usize,
        s: f64,
        t: Option<usize>,
        leaving: Option<(u32, LanePos)>,
    ) -> (f64, Option<(u32, bool)>, Option<f64>) {
        let v = &self.vehicles[me];
        let speed = v.state.speed();
        let mut p = v.driver.idm;
        p.desired_speed = self.desired_speed(me, route, pos, s).max(0.5);
        let mut acc = Obstacles::new(p, speed);
        let half = 0.5 * v.length;
        let mut yellow = None;
        let mut base = -s;
        for k in pos..route.len() {
            let lane_i = route[k];
            let lane = self.lane(lane_i);
            if k > pos {
                let prev = route[k - 1];
                if let (Some(sig), Some(t)) = (lane.signal, t) {
                    let front_to_line = base - half;
                    if front_to_line > -0.5 {
                        let stop = match self.road.signals[sig as usize].states[t] {
                            SignalState::Go | SignalState::Unknown => false,
                            SignalState::Stop => true,
                            SignalState::Caution => {
                                let decided = v.yellow.filter(|y| y.0 == sig).map(|y| y.1);
                                let stop = decided.unwrap_or(front_to_line > speed * speed / (2.0 * 3.5) + 0.5);
                                yellow = Some((sig, stop));
                                stop
                            }
                        };
                        if stop {
                            acc.consider((front_to_line - 1.0 + p.min_gap).max(0.1), 0.0);
                        }
                    }
                }
                // Vehicles about to merge into our next lane from other lanes.
                for &m in &lane.predecessors {
                    if m == prev {
                        continue;
                    }
                    let len_m = self.lane(m).path.length();
                    for &(sj, j) in &self.buckets[m as usize] {
                        let d = base - (len_m - sj);
                        if d > 0.0 && j as usize != me {
                            let o = &self.vehicles[j as usize];
                            acc.consider(d - half - 0.5 * o.length, o.state.speed());
                        }
                    }
                }
                // Vehicles that just took a sibling lane diverging from ours.
                for &m in &self.lane(prev).successors {
                    if m == lane_i {
                        continue;
                    }
                    for &(sj, j) in &self.buckets[m as usize] {
                        if sj < DIVERGE_OVERLAP && j as usize != me {
                            let o = &self.vehicles[j as usize];
                            acc.consider(base + sj - half - 0.5 * o.length, o.state.speed());
                        }
                    }
                }
            }
            for &(sj, j) in &self.buckets[lane_i as usize] {
                if j as usize == me || (k == pos && sj <= s) {
                    continue;
                }
                let o = &self.vehicles[j as usize];
                acc.consider(base + sj - half - 0.5 * o.length, o.state.speed());
                break;
            }
            base += lane.path.length();
            if lane.dead_end && k + 1 == route.len() {
                acc.consider((base - half - 1.0).max(0.1), 0.0);
            }
            if base - half > LOOKAHEAD || acc.nearest.is_some_and(|g| base - half > g) {
                break;
            }
        }
        // Mid lane change the vehicle still occupies the lane it leaves: it
        // must not pass through that lane's leader or its dead end.
        if let Some((lane_i, at)) = leaving {
            if let Some((j, sj)) = self.leader_in(lane_i, at.s, me) {
                let o = &self.vehicles[j];
                acc.consider(sj - at.s - half - 0.5 * o.length, o.state.speed());
            }
            let lane = self.lane(lane_i);
            if lane.dead_end {
                // The taper after a dead end is paved: room to finish the change.
                acc.consider((lane.path.length() + TAPER_ROOM - at.s - half).max(0.1), 0.0);
            }
        }
        (acc.accel(), yellow, acc.nearest)
    }

    /// Desired speed at (route, pos, s): the driver's factor times the
    /// lane's limit, lowered ahead of curves so that lateral acceleration
    /// stays comfortable, with a constant-deceleration look-ahead.
    fn desired_speed(&self, me: usize, route: &[u32], pos: usize, s: f64) -> f64 {
        let v = &self.vehicles[me];
        let d = &v.driver;
        let mut v0 = d.speed_factor * self.lane(route[pos]).speed_limit;
        let speed = v.state.speed().max(v0);
        let horizon = (speed * speed / (2.0 * CURVE_DECEL) + 10.0).min(150.0);
        let threshold = d.lateral_accel / (v0 * v0);
        let mut base = -s;
        for &li in &route[pos..] {
            let lane = self.lane(li);
            let len = lane.path.length();
            if lane.path.max_abs_curvature > threshold {
                let mut ds = (-base).max(0.0);
                let mut hint = 0;
                while ds < len && base + ds < horizon {
                    hint = lane.path.segment_at(ds, hint);
                    let kappa = lane.path.curvature_at(ds, hint).abs().max(1e-6);
                    let v_curve2 = d.lateral_accel / kappa;
                    let dist = (base + ds).max(0.0);
                    v0 = v0.min((v_curve2 + 2.0 * CURVE_DECEL * dist).sqrt());
                    ds += 3.0;
                }
            }
            base += len;
            if base > horizon {
                break;
            }
        }
        v0
    }

    fn longitudinal(&self, i: usize, t: usize) -> (f64, Option<(u32, bool)>, Option<f64>) {
        let v = &self.vehicles[i];
        match v.control {
            Control::Stalled => (-MAX_ACCEL, None, None),
            Control::Brake { from, until, decel } if t >= from && t < until => {
                let (_, y, g) = self.idm_on_route(i, &v.route, v.pos, v.at.s, Some(t), v.leaving);
                (-decel, y, g)
            }
            _ => self.idm_on_route(i, &v.route, v.pos, v.at.s, Some(t), v.leaving),
        }
    }

    /// Last vehicle behind arc length `s` on lane `lane` (not `me`).
    fn follower(&self, lane: u32, s: f64, me: usize) -> Option<(usize, f64)> {
        self.buckets[lane as usize]
            .iter()
            .rev()
            .find(|(sj, j)| *sj < s && *j as usize != me)
            .map(|(sj, j)| (*j as usize, *sj))
    }

    /// MOBIL (and scripted cut-ins): maybe start a lane change of `i`.
    fn consider_lane_change(&mut self, i: usize, t: usize) {
        let v = &self.vehicles[i];
        if v.leaving.is_some() || v.cooldown > 0 || v.control == Control::Stalled {
            return;
        }
        let cur = v.lane();
        let lane = self.lane(cur);
        let speed = v.state.speed();
        if let Some(fc) = v.forced_change {
            if t >= fc.earliest {
                let target = self.vehicles[fc.behind].lane();
                if lane.left == Some(target) || lane.right == Some(target) {
                    let at = self.project_neighbour(i, target);
                    let b = &self.vehicles[fc.behind];
                    let gap = (at.s - 0.5 * v.length) - (b.at.s + 0.5 * b.length);
                    let ok = gap >= fc.min_gap && (gap <= fc.max_gap || t >= fc.deadline);
                    if ok && self.gap_ahead_on(target, at.s, i) > 2.0 {
                        let rate = v.driver.lane_change_rate;
                        self.start_change(i, target, at);
                        let v = &mut self.vehicles[i];
                        v.driver.speed_factor = fc.speed_factor_after;
                        v.driver.lane_change_rate = rate.max(2.0);
                        v.forced_change = None;
                    }
                }
            }
            return;
        }
        // Lateral motion needs speed, except when the lane ends anyway.
        if !v.mobil || t < v.mobil_from || !lane.changes_out || (speed < 3.0 && !lane.dead_end) {
            return;
        }
        let (a_me, _, _) = self.idm_on_route(i, &v.route, v.pos, v.at.s, None, None);
        // Old follower: with me ahead now, with my leader ahead after I leave.
        let old = self.follower(cur, v.at.s, i);
        let (mut a_old, mut a_old_after) = (0.0, 0.0);
        if let Some((j, sj)) = old {
            let o = &self.vehicles[j];
            let gap = v.at.s - sj - 0.5 * (v.length + o.length);
            a_old = idm_accel(&o.driver.idm, o.state.speed(), Some(Leader { gap, speed }));
            a_old_after = match self.leader_in(cur, v.at.s, i) {
                Some((k, sk)) => {
                    let l = &self.vehicles[k];
                    let gap = sk - sj - 0.5 * (l.length + o.length);
                    idm_accel(&o.driver.idm, o.state.speed(), Some(Leader { gap, speed: l.state.speed() }))
                }
                None => idm_accel(&o.driver.idm, o.state.speed(), None),
            };
        }
        let urgency = if lane.dead_end {
            // Must leave: strong bias growing towards the end of the lane.
            let to_end = lane.path.length() - v.at.s;
            1.0 + 3.0 * (1.0 - (to_end / 150.0).min(1.0))
        } else {
            0.0
        };
        let mut best: Option<(f64, u32, LanePos)> = None;
        for (target, bias) in [(lane.left, 0.0), (lane.right, 0.1)] {
            let Some(target) = target else { continue };
            let tl = self.lane(target);
            if !tl.changes_in {
                continue;
            }
            let at = self.project_neighbour(i, target);
            if at.s < 0.0 || at.s > tl.path.length() - 40.0 {
                continue;
            }
            // Physical room on the target lane.
            if self.gap_ahead_on(target, at.s, i) < 2.0 {
                continue;
            }
            let route = [target];
            let (a_me_after, _, _) = self.idm_on_route(i, &route, 0, at.s, None, None);
            let mut follower_gain = 0.0;
            if let Some((j, sj)) = self.follower(target, at.s, i) {
                let n = &self.vehicles[j];
                let gap = at.s - sj - 0.5 * (v.length + n.length);
                if gap < 2.0 {
                    continue;
                }
                let a_new = idm_accel(&n.driver.idm, n.state.speed(), Some(Leader { gap, speed }));
                let safe = v.driver.safe_decel.min(n.driver.safe_decel);
                if a_new < -safe {
                    continue;
                }
                let a_before = match self.leader_in(target, sj, j) {
                    Some((k, sk)) => {
                        let l = &self.vehicles[k];
                        let gap = sk - sj - 0.5 * (l.length + n.length);
                        idm_accel(&n.driver.idm, n.state.speed(), Some(Leader { gap, speed: l.state.speed() }))
                    }
                    None => idm_accel(&n.driver.idm, n.state.speed(), None),
                };
                follower_gain = a_new - a_before;
            }
            let incentive = a_me_after - a_me + v.driver.politeness * (follower_gain + a_old_after - a_old)
                - v.driver.change_threshold
                + bias
                + urgency;
            if incentive > 0.0 && best.as_ref().is_none_or(|b| incentive > b.0) {
                best = Some((incentive, target, at));
            }
        }
        if let Some((_, target, at)) = best {
            self.start_change(i, target, at);
        }
    }

    /// First vehicle ahead of `s` on `lane` (not `me`).
    fn leader_in(&self, lane: u32, s: f64, me: usize) -> Option<(usize, f64)> {
        self.buckets[lane as usize].iter().find(|(sj, j)| *sj > s && *j as usize != me).map(|(sj, j)| (*j as usize, *sj))
    }

    /// Bumper gap from `me` (at arc length s of `lane`) to the next vehicle
    /// ahead on that lane, and to the vehicle behind, whichever is smaller.
    fn gap_ahead_on(&self, lane: u32, s: f64, me: usize) -> f64 {
        let v = &self.vehicles[me];
        let mut gap = f64::INFINITY;
        if let Some((j, sj)) = self.leader_in(lane, s, me) {
            gap = gap.min(sj - s - 0.5 * (v.length + self.vehicles[j].length));
        }
        if let Some((j, sj)) = self.follower(lane, s, me) {
            gap = gap.min(s - sj - 0.5 * (v.length + self.vehicles[j].length));
        }
        // Side by side at the same arc length.
        if self.buckets[lane as usize].iter().any(|(sj, j)| *sj == s && *j as usize != me) {
            gap = 0.0;
        }
        gap
    }

    /// Projection of vehicle `i` on a neighbouring lane, hinted through the
    /// shared reference samples.
    fn project_neighbour(&self, i: usize, target: u32) -> LanePos {
        let v = &self.vehicles[i];
        let cur = self.lane(v.lane());
        let tl = self.lane(target);
        let hint = (v.at.seg as i64 + cur.ref_index0 - tl.ref_index0).max(0) as usize;
        tl.path.project([v.state.x, v.state.y], hint)
    }

    fn start_change(&mut self, i: usize, target: u32, at: LanePos) {
        let v = &mut self.vehicles[i];
        let cur = v.lane();
        v.leaving = Some((cur, v.at));
        v.route = vec![target];
        v.pos = 0;
        v.at = at;
        v.cooldown = CHANGE_COOLDOWN;
        v.lane_changes += 1;
        // Make the change visible to vehicles deciding later this step.
        let b = &mut self.buckets[target as usize];
        let k = b.partition_point(|e| e.0 < at.s);
        b.insert(k, (at.s, i as u32));
    }

    /// Steering and the bicycle step for vehicle `i`, then its new lane position.
    fn advance(&mut self, i: usize) {
        let accel = self.accel[i];
        let road = self.road;
        let v = &mut self.vehicles[i];
        let lane = &road.lanes[v.lane() as usize].path;
        let speed = v.state.speed();
        let travel_ds = speed * DT;
        // Heading loop length ~0.4 s of travel; lateral loop 4x longer (critical damping).
        let l_heading = (0.4 * speed).max(2.0);
        let l_lateral = 4.0 * l_heading;
        let max_rel_heading =
            if v.leaving.is_some() { (v.driver.lane_change_rate / speed.max(1.0)).atan().min(0.25) } else { 0.25 };
        let desired_rel = (-v.at.lateral / l_lateral).clamp(-max_rel_heading, max_rel_heading);
        let seg = lane.segment_at(v.at.s, v.at.seg);
        let rel_heading = wrap_angle(v.state.yaw - lane.heading[seg]);
        let feed_forward = lane.curvature_at(v.at.s + 0.5 * travel_ds, seg);
        let mut curvature = (feed_forward + (desired_rel - rel_heading) / l_heading).clamp(-MAX_CURVATURE, MAX_CURVATURE);
        // Curvature is unobservable by inverse dynamics at low speed: do not use it there.
        let effective_accel = accel.clamp(-MAX_ACCEL, MAX_ACCEL).max(-speed / DT);
        let next_speed = speed + effective_accel * DT;
        let travel = speed * DT + 0.5 * effective_accel * DT * DT;
        if speed < LOW_SPEED || next_speed < LOW_SPEED || travel < 1e-4 {
            curvature = 0.0;
        }
        let (action, _) = BicycleAction::new(accel, curvature).sanitize();
        v.state = bicycle_step(&v.state, action, DT);
        if v.cooldown > 0 {
            v.cooldown -= 1;
        }
        // New lane position; move on along the route past lane ends.
        let q = [v.state.x, v.state.y];
        v.at = lane.project(q, v.at.seg);
        loop {
            let lane = &road.lanes[v.lane() as usize];
            let len = lane.path.length();
            if v.at.s <= len {
                break;
            }
            if v.pos + 1 < v.route.len() {
                v.pos += 1;
                v.at = road.lanes[v.lane() as usize].path.project(q, 0);
            } else {
                if !lane.dead_end {
                    v.active = false;
                }
                break;
            }
        }
        if let Some((lane_i, at)) = v.leaving {
            let at = road.lanes[lane_i as usize].path.project(q, at.seg);
            v.leaving = if v.at.lateral.abs() < LEAVING_RELEASE || at.s > road.lanes[lane_i as usize].path.length() {
                None
            } else {
                Some((lane_i, at))
            };
        }
    }
}
