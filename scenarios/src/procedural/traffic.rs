//! The traffic model that produces the logs: per-driver IDM car following
//! (`harness_core::idm::idm_accel`) against vehicles, red/yellow stop lines,
//! dead-end lanes and merging vehicles ahead on the route; MOBIL lane
//! changes (incentive with politeness, safety criterion on the new
//! follower) and scripted ones (cut-ins, a slow SDC's pass around a
//! blocker) executed as smooth lateral motion; and a path-tracking
//! steering law (curvature feed-forward plus heading/lateral feedback).
//! Every state after a vehicle's first is produced by
//! `harness_core::dynamics::bicycle_step` from a sanitized action, with the
//! curvature zeroed where inverse dynamics cannot observe it (below
//! `LOW_SPEED`), so logs are exactly bicycle-consistent.

use crate::path::{CURVATURE_BIN, LanePos};
use crate::road::{Lane, Road};
use harness_core::DT;
use harness_core::dynamics::{BicycleAction, LOW_SPEED, MAX_ACCEL, MAX_CURVATURE, ObjectState, bicycle_step};
use harness_core::geometry::wrap_angle;
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::scene::{ObjectType, SignalState};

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
    Brake {
        from: usize,
        until: usize,
        decel: f64,
    },
    /// Constant acceleration `accel` before sim step `until` whatever is
    /// ahead, IDM from then on: brings the SDC of a `blocked_lane` event to
    /// a chosen speed and distance behind the blocker at the current index
    /// (the lane between them is kept free, so nothing else is in the way).
    Scripted {
        accel: f64,
        until: usize,
    },
}

/// A scripted pass around an obstacle in the own lane (the SDC of a
/// `blocked_lane` event): a lane change into `target` from sim step
/// `earliest` on, as soon as the target lane has room. A slow car swerves
/// more sharply than a MOBIL lane change at speed, so the heading relative
/// to the lane may reach `max_heading` (MOBIL changes: 0.25 rad); and while
/// it moves across, the leader of the lane it leaves constrains it only as
/// long as their bodies still overlap laterally, otherwise a car 10 m
/// behind a stalled one would stop half-way across and never finish.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pass {
    pub target: u32,
    pub earliest: usize,
    pub max_heading: f64,
    /// Set when the lane change starts.
    pub started: bool,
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
    pub pass: Option<Pass>,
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
const MOBIL_PERIOD: usize = 10;
/// Vehicles with no obstacle closer than this do not consider lane changes, m.
const FREE_ROAD_GAP: f64 = 80.0;
/// Steps after a lane change before the next.
const CHANGE_COOLDOWN: u32 = 40;
/// Heading cap relative to the lane during MOBIL and scripted cut-in lane changes, rad.
const CHANGE_HEADING: f64 = 0.25;
/// Lateral clearance between bodies at which a passing vehicle no longer
/// treats the leader of the lane it leaves as an obstacle, m.
const PASS_CLEARANCE: f64 = 0.3;
/// Bumper gap a passing vehicle may close in to behind the obstacle it
/// passes while still overlapping it laterally, m.
const PASS_STOP_GAP: f64 = 0.5;

/// IDM against several obstacles: the free-road term (decelerating at most
/// `FREE_DECEL` above the desired speed) plus the interaction term of the
/// most constraining obstacle, both from `idm_accel`. Obstacles are ranked
/// by IDM's own (s*/s)^2 so `idm_accel` runs twice per vehicle and step,
/// not once per obstacle.
struct Obstacles {
    p: IdmParams,
    speed: f64,
    worst: Option<(f64, Leader)>,
    nearest: Option<f64>,
}

impl Obstacles {
    fn new(p: IdmParams, speed: f64) -> Self {
        Self {
            p,
            speed,
            worst: None,
            nearest: None,
        }
    }

    fn consider(&mut self, gap: f64, lead_speed: f64) {
        let (p, v) = (&self.p, self.speed.max(0.0));
        let s_star = p.min_gap
            + (v * p.headway + v * (v - lead_speed) / (2.0 * (p.max_accel * p.comfort_decel).sqrt())).max(0.0);
        let ratio = s_star / gap.max(0.1);
        if self.worst.is_none_or(|w| ratio > w.0) {
            self.worst = Some((ratio, Leader { gap, speed: lead_speed }));
        }
        self.nearest = Some(self.nearest.map_or(gap, |n| n.min(gap)));
    }

    fn accel(&self) -> f64 {
        let free = idm_accel(&self.p, self.speed, None);
        let interaction = self
            .worst
            .map_or(0.0, |(_, l)| idm_accel(&self.p, self.speed, Some(l)) - free);
        free.max(-FREE_DECEL).min(self.p.max_accel) + interaction
    }
}

/// The traffic simulation over one road.
pub struct Traffic<'r> {
    pub road: &'r Road,
    pub vehicles: Vec<Vehicle>,
    /// Per lane, (arc length on that lane, vehicle) sorted by arc length.
    buckets: Vec<Vec<(f64, u32)>>,
    accel: Vec<f64>,
    /// Lanes no vehicle may enter by MOBIL (the blocked and the passing lane
    /// of a `blocked_lane` event, so nobody ends up following the SDC there).
    pub closed_lanes: Vec<u32>,
}

impl<'r> Traffic<'r> {
    pub fn new(road: &'r Road, vehicles: Vec<Vehicle>) -> Self {
        let n = vehicles.len();
        Self {
            road,
            vehicles,
            buckets: vec![Vec::new(); road.lanes.len()],
            accel: vec![0.0; n],
            closed_lanes: Vec::new(),
        }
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
            // Scripted cut-ins check their gap every step: the window is short.
            let v = &self.vehicles[i];
            let scripted = v.forced_change.is_some() || v.pass.is_some_and(|p| !p.started);
            if v.active && ((t + i).is_multiple_of(MOBIL_PERIOD) || scripted) {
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
                let gap = sj - at.s - half - 0.5 * o.length;
                if v.pass.is_some_and(|p| p.started) {
                    // Passing: an obstacle only until laterally clear, and one
                    // it may close in on to PASS_STOP_GAP (IDM would stop at
                    // its min_gap) while it moves across.
                    if at.lateral.abs() <= 0.5 * (v.width + o.width) + PASS_CLEARANCE {
                        acc.consider(gap + (p.min_gap - PASS_STOP_GAP).max(0.0), o.state.speed());
                    }
                } else {
                    acc.consider(gap, o.state.speed());
                }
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
                // Binned curvature maxima: conservative and cheap.
                let bins = &lane.path.curvature_bins;
                let first = ((-base).max(0.0) / CURVATURE_BIN) as usize;
                let last = (((horizon - base) / CURVATURE_BIN) as usize + 1).min(bins.len());
                for (b, kappa) in bins.iter().enumerate().take(last).skip(first) {
                    if *kappa > threshold {
                        let dist = (base + b as f64 * CURVATURE_BIN).max(0.0);
                        v0 = v0.min((d.lateral_accel / kappa + 2.0 * CURVE_DECEL * dist).sqrt());
                    }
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
            Control::Scripted { accel, until } if t < until => {
                let (_, y, g) = self.idm_on_route(i, &v.route, v.pos, v.at.s, Some(t), v.leaving);
                (accel, y, g)
            }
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
                    if ok && self.gap_ahead_on(target, at.s, i) >= fc.min_gap {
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
        if let Some(pass) = v.pass {
            if !pass.started && t >= pass.earliest {
                let at = self.project_neighbour(i, pass.target);
                if self.has_room(i, pass.target, at) {
                    let rate = v.driver.lane_change_rate;
                    self.start_change(i, pass.target, at);
                    let v = &mut self.vehicles[i];
                    v.driver.lane_change_rate = rate.max(2.0);
                    v.pass = Some(Pass { started: true, ..pass });
                }
            }
            return;
        }
        // Lateral motion needs speed, except when the lane ends anyway.
        if !v.mobil || t < v.mobil_from || !lane.changes_out || (speed < 3.0 && !lane.dead_end) {
            return;
        }
        // Nothing ahead to escape from: no incentive worth evaluating.
        if !lane.dead_end && v.last_gap.is_none_or(|g| g > FREE_ROAD_GAP) {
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
                    idm_accel(
                        &o.driver.idm,
                        o.state.speed(),
                        Some(Leader {
                            gap,
                            speed: l.state.speed(),
                        }),
                    )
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
            if !tl.changes_in || self.closed_lanes.contains(&target) {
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
                        idm_accel(
                            &n.driver.idm,
                            n.state.speed(),
                            Some(Leader {
                                gap,
                                speed: l.state.speed(),
                            }),
                        )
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

    /// Whether `me` can move into `lane` at `at` now: 2 m of bumper room
    /// ahead and behind, and the new follower needs to brake less than both
    /// drivers' safe deceleration (MOBIL's safety criterion).
    fn has_room(&self, me: usize, lane: u32, at: LanePos) -> bool {
        let v = &self.vehicles[me];
        if self.gap_ahead_on(lane, at.s, me) < 2.0 {
            return false;
        }
        match self.follower(lane, at.s, me) {
            Some((j, sj)) => {
                let n = &self.vehicles[j];
                let gap = at.s - sj - 0.5 * (v.length + n.length);
                let leader = Leader {
                    gap,
                    speed: v.state.speed(),
                };
                idm_accel(&n.driver.idm, n.state.speed(), Some(leader)) >= -v.driver.safe_decel.min(n.driver.safe_decel)
            }
            None => true,
        }
    }

    /// First vehicle ahead of `s` on `lane` (not `me`).
    fn leader_in(&self, lane: u32, s: f64, me: usize) -> Option<(usize, f64)> {
        self.buckets[lane as usize]
            .iter()
            .find(|(sj, j)| *sj > s && *j as usize != me)
            .map(|(sj, j)| (*j as usize, *sj))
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
        if self.buckets[lane as usize]
            .iter()
            .any(|(sj, j)| *sj == s && *j as usize != me)
        {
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
        // A pass around a blocker close ahead tightens both loops (same
        // damping) so the lateral move is done within a few metres at low speed.
        let passing = v.leaving.is_some() && v.pass.is_some_and(|p| p.started);
        let l_heading = if passing {
            (0.25 * speed).max(1.0)
        } else {
            (0.4 * speed).max(2.0)
        };
        let l_lateral = 4.0 * l_heading;
        let change_cap = if passing {
            v.pass.map_or(CHANGE_HEADING, |p| p.max_heading)
        } else {
            CHANGE_HEADING
        };
        let max_rel_heading = if v.leaving.is_some() {
            (v.driver.lane_change_rate / speed.max(1.0)).atan().min(change_cap)
        } else {
            CHANGE_HEADING
        };
        let desired_rel = (-v.at.lateral / l_lateral).clamp(-max_rel_heading, max_rel_heading);
        let seg = lane.segment_at(v.at.s, v.at.seg);
        let feed_forward = lane.curvature_at(v.at.s + 0.5 * travel_ds, seg);
        // A bicycle step moves along the yaw at the start of the step, so
        // compare it with the lane tangent half a step ahead (the segment
        // heading is the tangent at the segment's middle); otherwise the
        // vehicle settles outside every curve.
        let seg_middle = 0.5 * (lane.s[seg] + lane.s[seg + 1]);
        let lane_heading = lane.heading[seg] + feed_forward * (v.at.s + 0.5 * travel_ds - seg_middle);
        let rel_heading = wrap_angle(v.state.yaw - lane_heading);
        let mut curvature =
            (feed_forward + (desired_rel - rel_heading) / l_heading).clamp(-MAX_CURVATURE, MAX_CURVATURE);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::{LanePath, SampledCurve};
    use crate::road::{Family, SdcPlan};
    use crate::spawn::{Body, draw_driver, make_vehicle};
    use harness_core::rng::rng_from_seed;
    use harness_core::scene::MapFeatureKind;

    fn one_lane_road(path: LanePath, dead_end: bool) -> Road {
        let mut lane = Lane::new(path, MapFeatureKind::LaneFreeway, 20.0);
        lane.dead_end = dead_end;
        Road {
            family: Family::Straight,
            lanes: vec![lane],
            features: Vec::new(),
            signals: Vec::new(),
            spawn: Vec::new(),
            sdc: SdcPlan {
                route: vec![0],
                s: 0.0,
                speed: 0.0,
                tags: Vec::new(),
            },
            street: false,
        }
    }

    fn car() -> Body {
        Body {
            kind: ObjectType::Vehicle,
            length: 4.5,
            width: 1.9,
            height: 1.5,
            truck: false,
        }
    }

    #[test]
    fn stops_before_a_dead_end() {
        let road = one_lane_road(LanePath::new(&SampledCurve::line([0.0, 0.0], [200.0, 0.0]).pts), true);
        let driver = draw_driver(&mut rng_from_seed(1), &car());
        let v = make_vehicle(&road, car(), driver, vec![0], 0, 10.0, 18.0);
        let mut traffic = Traffic::new(&road, vec![v]);
        for t in 0..400 {
            traffic.step(t);
        }
        let v = &traffic.vehicles[0];
        assert!(v.active && v.state.speed() < 0.1, "speed {}", v.state.speed());
        assert!(
            v.state.x + 0.5 * v.length < 200.0 && v.state.x > 185.0,
            "stopped at {}",
            v.state.x
        );
    }

    #[test]
    fn tracks_a_tight_curve_with_feed_forward() {
        // Radius 25 m arc after a straight, as a turning connector would be.
        let mut c = SampledCurve::line([-30.0, -25.0], [0.0, -25.0]);
        c.extend(&SampledCurve::arc([0.0, 0.0], 25.0, -0.5 * std::f64::consts::PI, 2.5));
        let road = one_lane_road(LanePath::new(&c.pts), false);
        let driver = draw_driver(&mut rng_from_seed(2), &car());
        let mut v = make_vehicle(&road, car(), driver, vec![0], 0, 2.0, 7.0);
        v.state.y += 0.4; // start off-centre
        let mut traffic = Traffic::new(&road, vec![v]);
        let mut worst: f64 = 0.0;
        for t in 0..100 {
            traffic.step(t);
            let v = &traffic.vehicles[0];
            if t > 60 && v.active {
                worst = worst.max(v.at.lateral.abs());
            }
        }
        assert!(worst < 0.03, "lateral tracking error {worst}");
    }
}
