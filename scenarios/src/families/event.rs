//! Event families (`kind: event`, `event: hard_brake | stalled |
//! merge_conflict | pedestrian_crossing`), injected into the scenes of a
//! base source with the cut-in mechanism (ego-path Frenet plan, bicycle
//! realisation, overlap checks against the log, retries, bucketed tags):
//!
//! - `hard_brake`: a new leader in the ego lane `initial_gap` ahead of the
//!   ego's front at the current index, at the ego speed plus
//!   `relative_speed`, following the logged traffic ahead with IDM, brakes
//!   at `decel` for `duration` from `start_time` on.
//! - `stalled`: a stopped car in the ego lane, its rear `distance` ahead of
//!   the ego's front at the current index (the stuck test).
//! - `merge_conflict`: a car from the adjacent lane on `side` that ends its
//!   lane change over `lateral_duration` exactly where the logged ego is
//!   `time_to_conflict` after the current index (centre offset
//!   `longitudinal_offset` along the path).
//! - `pedestrian_crossing`: a 0.8 x 0.8 m pedestrian that walks across the
//!   ego path `distance` ahead of the ego's front at `walk_speed`, from
//!   `start_offset` on `side`, reaching the path centre `time_to_conflict`
//!   after the current index.
//!
//! Each scene is tagged `injected:<event>`, `<event>:unavoidable` or
//! `<event>:avoidable` (an ego on its logged motion, braking at 6 m/s^2
//! from the moment the event starts, still reaches the object), and with
//! its parameters bucketed (`hard_brake_decel:4-5`, ...). RNG:
//! `derive_rng(seed, base scene id, index, "event:<event>")`.

use super::cut_in::plan_lateral_move;
use super::{
    ConflictCheck, EGO_LANE_HALF_WIDTH, EgoPath, FrenetPlan, Side, add_object, bucket, cannot_stop_before, check_range,
    ego_along, lane_occupants, overlaps_log, push_tags, realize, sample,
};
use crate::params::Range;
use crate::source::{ScenarioSource, SourceContext, SourceError};
use harness_core::DT;
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::rng::{HarnessRng, derive_rng};
use harness_core::scene::{ObjectType, Scene};
use serde::{Deserialize, Serialize};

/// The event kinds of `kind: event`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    HardBrake,
    Stalled,
    MergeConflict,
    PedestrianCrossing,
}

impl EventKind {
    pub fn name(self) -> &'static str {
        match self {
            EventKind::HardBrake => "hard_brake",
            EventKind::Stalled => "stalled",
            EventKind::MergeConflict => "merge_conflict",
            EventKind::PedestrianCrossing => "pedestrian_crossing",
        }
    }
}

fn default_attempts() -> u32 {
    8
}

/// `event: hard_brake`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct HardBrakeParams {
    /// Ego front to leader rear at the current index, m (2-100).
    pub initial_gap: Range<f64>,
    /// Leader speed minus ego speed at the current index, m/s (-15-15).
    pub relative_speed: Range<f64>,
    /// Braking deceleration, m/s^2 (0.5-6).
    pub decel: Range<f64>,
    /// Braking starts this long after the current index, s (0-8).
    pub start_time: Range<f64>,
    /// Braking lasts this long (or until stopped), s (0.1-8).
    pub duration: Range<f64>,
    pub max_attempts: u32,
}

impl Default for HardBrakeParams {
    fn default() -> Self {
        Self {
            initial_gap: Range::new(8.0, 25.0),
            relative_speed: Range::new(-1.0, 1.0),
            decel: Range::new(4.0, 6.0),
            start_time: Range::new(0.5, 3.0),
            duration: Range::new(1.5, 4.0),
            max_attempts: default_attempts(),
        }
    }
}

/// `event: stalled`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct StalledParams {
    /// Ego front to the stalled car's rear at the current index, m (2-200).
    pub distance: Range<f64>,
    /// Lateral offset of the stalled car from the ego path, m (-1.5-1.5).
    pub lateral_offset: Range<f64>,
    pub max_attempts: u32,
}

impl Default for StalledParams {
    fn default() -> Self {
        Self {
            distance: Range::new(20.0, 80.0),
            lateral_offset: Range::new(-0.3, 0.3),
            max_attempts: default_attempts(),
        }
    }
}

/// `event: merge_conflict`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MergeConflictParams {
    pub side: Side,
    /// The merge completes this long after the current index, s (0.5-8).
    pub time_to_conflict: Range<f64>,
    /// Duration of the lateral move, s (0.5-8).
    pub lateral_duration: Range<f64>,
    /// Merger speed minus logged ego speed at the conflict, m/s (-15-15).
    pub relative_speed: Range<f64>,
    /// Merger centre minus logged ego centre along the path at the conflict, m (-10-10).
    pub longitudinal_offset: Range<f64>,
    pub max_attempts: u32,
}

impl Default for MergeConflictParams {
    fn default() -> Self {
        Self {
            side: Side::Either,
            time_to_conflict: Range::new(2.5, 5.0),
            lateral_duration: Range::new(2.0, 3.5),
            relative_speed: Range::new(-1.0, 1.0),
            longitudinal_offset: Range::new(-2.0, 2.0),
            max_attempts: default_attempts(),
        }
    }
}

/// `event: pedestrian_crossing`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PedestrianCrossingParams {
    /// Side the pedestrian starts on.
    pub side: Side,
    /// Ego front at the current index to the crossing line, m (2-150).
    pub distance: Range<f64>,
    /// The pedestrian reaches the path centre this long after the current index, s (0-8).
    pub time_to_conflict: Range<f64>,
    /// Walking speed, m/s (0.3-4).
    pub walk_speed: Range<f64>,
    /// Lateral start (and end) distance from the path centre, m (2-15).
    pub start_offset: Range<f64>,
    pub max_attempts: u32,
}

impl Default for PedestrianCrossingParams {
    fn default() -> Self {
        Self {
            side: Side::Either,
            distance: Range::new(15.0, 40.0),
            time_to_conflict: Range::new(1.5, 4.0),
            walk_speed: Range::new(1.0, 1.8),
            start_offset: Range::new(4.0, 7.0),
            max_attempts: default_attempts(),
        }
    }
}

/// The parameters of one event family.
#[derive(Clone, Debug, PartialEq)]
pub enum EventParams {
    HardBrake(HardBrakeParams),
    Stalled(StalledParams),
    MergeConflict(MergeConflictParams),
    PedestrianCrossing(PedestrianCrossingParams),
}

fn check_attempts(n: u32) -> Result<(), SourceError> {
    if (1..=64).contains(&n) {
        Ok(())
    } else {
        Err(SourceError::BadParams {
            field: Some("max_attempts".into()),
            message: format!("`max_attempts` must be between 1 and 64, got {n}"),
        })
    }
}

impl EventParams {
    pub fn kind(&self) -> EventKind {
        match self {
            EventParams::HardBrake(_) => EventKind::HardBrake,
            EventParams::Stalled(_) => EventKind::Stalled,
            EventParams::MergeConflict(_) => EventKind::MergeConflict,
            EventParams::PedestrianCrossing(_) => EventKind::PedestrianCrossing,
        }
    }

    /// Parses the keys besides `base`: `event` and that event's parameters.
    pub fn parse(rest: serde_json::Value) -> Result<Self, SourceError> {
        let mut map = match rest {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        };
        let kind = map.remove("event").ok_or_else(|| SourceError::BadParams {
            field: Some("event".into()),
            message: "an `event` source needs `event: hard_brake | stalled | merge_conflict | pedestrian_crossing`"
                .into(),
        })?;
        let kind: EventKind = serde_json::from_value(kind).map_err(|e| SourceError::BadParams {
            field: Some("event".into()),
            message: format!("`event`: {e}"),
        })?;
        let rest = serde_json::Value::Object(map);
        let bad = |e| super::bad_serde(e, &format!("event {}: ", kind.name()));
        let p = match kind {
            EventKind::HardBrake => EventParams::HardBrake(serde_json::from_value(rest).map_err(bad)?),
            EventKind::Stalled => EventParams::Stalled(serde_json::from_value(rest).map_err(bad)?),
            EventKind::MergeConflict => EventParams::MergeConflict(serde_json::from_value(rest).map_err(bad)?),
            EventKind::PedestrianCrossing => {
                EventParams::PedestrianCrossing(serde_json::from_value(rest).map_err(bad)?)
            }
        };
        p.validate()?;
        Ok(p)
    }

    pub fn validate(&self) -> Result<(), SourceError> {
        match self {
            EventParams::HardBrake(p) => {
                check_range("initial_gap", &p.initial_gap, 2.0, 100.0)?;
                check_range("relative_speed", &p.relative_speed, -15.0, 15.0)?;
                check_range("decel", &p.decel, 0.5, 6.0)?;
                check_range("start_time", &p.start_time, 0.0, 8.0)?;
                check_range("duration", &p.duration, 0.1, 8.0)?;
                check_attempts(p.max_attempts)
            }
            EventParams::Stalled(p) => {
                check_range("distance", &p.distance, 2.0, 200.0)?;
                check_range("lateral_offset", &p.lateral_offset, -1.5, 1.5)?;
                check_attempts(p.max_attempts)
            }
            EventParams::MergeConflict(p) => {
                check_range("time_to_conflict", &p.time_to_conflict, 0.5, 8.0)?;
                check_range("lateral_duration", &p.lateral_duration, 0.5, 8.0)?;
                check_range("relative_speed", &p.relative_speed, -15.0, 15.0)?;
                check_range("longitudinal_offset", &p.longitudinal_offset, -10.0, 10.0)?;
                check_attempts(p.max_attempts)
            }
            EventParams::PedestrianCrossing(p) => {
                check_range("distance", &p.distance, 2.0, 150.0)?;
                check_range("time_to_conflict", &p.time_to_conflict, 0.0, 8.0)?;
                check_range("walk_speed", &p.walk_speed, 0.3, 4.0)?;
                check_range("start_offset", &p.start_offset, 2.0, 15.0)?;
                check_attempts(p.max_attempts)
            }
        }
    }

    fn max_attempts(&self) -> u32 {
        match self {
            EventParams::HardBrake(p) => p.max_attempts,
            EventParams::Stalled(p) => p.max_attempts,
            EventParams::MergeConflict(p) => p.max_attempts,
            EventParams::PedestrianCrossing(p) => p.max_attempts,
        }
    }
}

/// One planned event object before the overlap checks.
struct Planned {
    plan: FrenetPlan,
    kind: ObjectType,
    length: f64,
    width: f64,
    /// Non-ego objects are only checked up to here when no clean draw exists.
    relaxed_until: usize,
    /// Step the event starts (braking, crossing into the lane, ...).
    event_step: usize,
    tags: Vec<String>,
}

fn car(rng: &mut HarnessRng) -> (f64, f64) {
    (crate::draw::uniform(rng, 4.3, 5.0), crate::draw::uniform(rng, 1.8, 2.0))
}

/// Arc lengths of a vehicle at `s0` with speed `v0` at step `anchor`:
/// constant speed before, then IDM behind the logged ego-lane traffic
/// ahead (desired speed `v0`), never accelerating beyond `cap(t)`.
fn follow(
    scene: &Scene,
    path: &EgoPath,
    anchor: usize,
    (s0, v0): (f64, f64),
    length: f64,
    cap: impl Fn(usize) -> f64,
) -> Vec<f64> {
    let n = scene.num_steps();
    let idm = IdmParams {
        desired_speed: v0.max(0.1),
        ..IdmParams::default()
    };
    let mut out = Vec::with_capacity(n);
    let (mut s, mut v) = (s0, v0);
    for t in 0..n {
        if t <= anchor {
            out.push(s0 - v0 * (anchor - t) as f64 * DT);
            continue;
        }
        let leader = lane_occupants(scene, path, t - 1)
            .into_iter()
            .filter(|o| o.0 > s)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(so, vo, lo)| Leader {
                gap: so - s - 0.5 * (lo + length),
                speed: vo.max(0.0),
            });
        let accel = cap(t).min(idm_accel(&idm, v, leader)).max(-v / DT);
        s += v * DT + 0.5 * accel * DT * DT;
        v = (v + accel * DT).max(0.0);
        out.push(s);
    }
    out
}

fn side_name(side: f64) -> &'static str {
    if side > 0.0 { "left" } else { "right" }
}

fn plan_event(scene: &Scene, path: &EgoPath, params: &EventParams, rng: &mut HarnessRng) -> Option<Planned> {
    let n = scene.num_steps();
    let ci = scene.current_index;
    let ego_len = scene.objects[scene.sdc].length;
    let steps_of = |secs: f64| (secs / DT).round() as usize;
    match params {
        EventParams::HardBrake(p) => {
            let (gap, dv, decel) = (
                sample(rng, &p.initial_gap),
                sample(rng, &p.relative_speed),
                sample(rng, &p.decel),
            );
            let (start, duration) = (sample(rng, &p.start_time), sample(rng, &p.duration));
            let (length, width) = car(rng);
            let (s_e, v_e) = ego_along(scene, path, ci)?;
            let v0 = (v_e + dv).max(0.0);
            let s0 = s_e + 0.5 * ego_len + gap + 0.5 * length;
            let (b0, b1) = (ci + steps_of(start), ci + steps_of(start + duration));
            let s = follow(scene, path, ci, (s0, v0), length, |t| {
                if t > b0 && t <= b1 { -decel } else { 0.0 }
            });
            Some(Planned {
                plan: FrenetPlan { d: vec![0.0; n], s },
                kind: ObjectType::Vehicle,
                length,
                width,
                relaxed_until: ci,
                event_step: b0.min(n - 1),
                tags: vec![
                    format!("hard_brake_gap:{}", bucket(gap, &[0.0, 10.0, 20.0, 40.0])),
                    format!("hard_brake_decel:{}", bucket(decel, &[0.0, 3.0, 4.0, 5.0])),
                    format!("hard_brake_duration:{}", bucket(duration, &[0.0, 2.0, 3.0])),
                    format!("hard_brake_start:{}", bucket(start, &[0.0, 1.0, 2.0, 4.0])),
                ],
            })
        }
        EventParams::Stalled(p) => {
            let (distance, offset) = (sample(rng, &p.distance), sample(rng, &p.lateral_offset));
            let (length, width) = car(rng);
            let (s_e, _) = ego_along(scene, path, ci)?;
            let s = s_e + 0.5 * ego_len + distance + 0.5 * length;
            Some(Planned {
                plan: FrenetPlan {
                    s: vec![s; n],
                    d: vec![offset; n],
                },
                kind: ObjectType::Vehicle,
                length,
                width,
                relaxed_until: ci,
                event_step: ci,
                tags: vec![format!(
                    "stalled_distance:{}",
                    bucket(distance, &[0.0, 20.0, 40.0, 80.0])
                )],
            })
        }
        EventParams::MergeConflict(p) => {
            let side = p.side.draw(rng);
            let ttc = sample(rng, &p.time_to_conflict);
            let lateral = sample(rng, &p.lateral_duration);
            let (dv, offset) = (sample(rng, &p.relative_speed), sample(rng, &p.longitudinal_offset));
            let (length, width) = car(rng);
            let conflict = ci + steps_of(ttc);
            if conflict >= n {
                return None;
            }
            let (s_e, v_e) = ego_along(scene, path, conflict)?;
            let speed = (v_e + dv).max(2.0);
            let steps = steps_of(lateral).clamp(1, conflict);
            let start = conflict - steps;
            let s_start = s_e + offset - speed * steps as f64 * DT;
            let mv = plan_lateral_move(scene, path, (start, steps), (s_start, speed), side, 0.0, length);
            Some(Planned {
                plan: mv.plan,
                kind: ObjectType::Vehicle,
                length,
                width,
                relaxed_until: start,
                event_step: start,
                tags: vec![
                    format!("merge_conflict_side:{}", side_name(side)),
                    format!("merge_conflict_time:{}", bucket(ttc, &[0.0, 2.0, 3.0, 4.0, 6.0])),
                    format!("merge_conflict_lateral:{}", bucket(lateral, &[0.0, 1.0, 2.0, 3.0])),
                ],
            })
        }
        EventParams::PedestrianCrossing(p) => {
            let side = p.side.draw(rng);
            let distance = sample(rng, &p.distance);
            let ttc = sample(rng, &p.time_to_conflict);
            let (walk, offset) = (sample(rng, &p.walk_speed), sample(rng, &p.start_offset));
            let (s_e, _) = ego_along(scene, path, ci)?;
            let size = 0.8;
            let s = s_e + 0.5 * ego_len + distance + 0.5 * size;
            // Time (s, relative to step 0) at which it reaches the path centre.
            let arrive = ci as f64 * DT + ttc;
            let d = (0..n)
                .map(|t| {
                    let walked = walk * (t as f64 * DT - (arrive - offset / walk));
                    side * (offset - walked.clamp(0.0, 2.0 * offset))
                })
                .collect();
            // The pedestrian enters the ego lane (its near edge crosses the lane edge).
            let enter = arrive - (EGO_LANE_HALF_WIDTH + 0.5 * size) / walk;
            let event_step = ((enter / DT).max(ci as f64) as usize).min(n - 1);
            Some(Planned {
                plan: FrenetPlan { s: vec![s; n], d },
                kind: ObjectType::Pedestrian,
                length: size,
                width: size,
                relaxed_until: event_step,
                event_step,
                tags: vec![
                    format!("pedestrian_crossing_side:{}", side_name(side)),
                    format!(
                        "pedestrian_crossing_distance:{}",
                        bucket(distance, &[0.0, 15.0, 25.0, 40.0])
                    ),
                    format!("pedestrian_crossing_time:{}", bucket(ttc, &[0.0, 1.0, 2.0, 3.0, 5.0])),
                ],
            })
        }
    }
}

/// Injects one event into `scene` (see the module doc).
pub fn inject_event(scene: &Scene, params: &EventParams, rng: &mut HarnessRng) -> Scene {
    let name = params.kind().name();
    let path = EgoPath::from_scene(scene);
    let n = scene.num_steps();
    let ego_len = scene.objects[scene.sdc].length;
    let mut chosen = None;
    let mut fallback = None;
    for _ in 0..params.max_attempts().max(1) {
        let Some(p) = plan_event(scene, &path, params, rng) else {
            continue;
        };
        let states = realize(&path, &p.plan);
        let strict = ConflictCheck {
            others_until: n - 1,
            ego_until: scene.current_index,
        };
        if !overlaps_log(scene, &states, p.length, p.width, strict) {
            chosen = Some((p, states));
            break;
        }
        let relaxed = ConflictCheck {
            others_until: p.relaxed_until,
            ego_until: scene.current_index,
        };
        if fallback.is_none() && !overlaps_log(scene, &states, p.length, p.width, relaxed) {
            fallback = Some((p, states));
        }
    }
    let mut out = scene.clone();
    let conflict = chosen.is_none() && fallback.is_some();
    let Some((p, states)) = chosen.or(fallback) else {
        push_tags(&mut out, [format!("{name}:not_injected")]);
        return out;
    };
    let rear: Vec<f64> = states
        .iter()
        .map(|s| path.frenet([s.x, s.y]).0 - 0.5 * p.length)
        .collect();
    let unavoidable = match ego_along(&out, &path, p.event_step) {
        Some((s_e, v_e)) => cannot_stop_before(&rear, p.event_step, s_e + 0.5 * ego_len, v_e),
        None => false,
    };
    add_object(&mut out, p.kind, p.length, p.width, &states);
    let mut tags = p.tags;
    tags.push(format!("injected:{name}"));
    tags.push(format!(
        "{name}:{}",
        if unavoidable { "unavoidable" } else { "avoidable" }
    ));
    if conflict {
        tags.push(format!("{name}:log_conflict"));
    }
    push_tags(&mut out, tags);
    out
}

/// `kind: event` as a source: scene i is base scene i with the event.
pub struct EventSource {
    pub base: Box<dyn ScenarioSource>,
    pub params: EventParams,
    pub seed: u64,
    pub count: u64,
    pub digest: String,
}

impl ScenarioSource for EventSource {
    /// The base source's notices (this source builds it).
    fn warnings(&self) -> Vec<String> {
        self.base.warnings()
    }

    fn len(&self) -> u64 {
        self.count
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        let base = self.base.scene(index)?;
        let name = self.params.kind().name();
        let mut rng = derive_rng(self.seed, &base.id, index, &format!("event:{name}"));
        let mut scene = inject_event(&base, &self.params, &mut rng);
        scene.id = format!("{name}-{}/{}", self.digest, base.id);
        Ok(scene)
    }
}

/// Builds `kind: event` from its params (`base`, `event` and the event's keys).
pub fn build(
    count: Option<u64>,
    params: &serde_json::Value,
    ctx: &SourceContext,
) -> Result<Box<dyn ScenarioSource>, SourceError> {
    let (base_spec, rest) = super::split_base(params, "event")?;
    let parsed = EventParams::parse(rest)?;
    let base = super::build_base(&base_spec, count, ctx)?;
    let count = count.map_or(base.len(), |c| c.min(base.len()));
    Ok(Box::new(EventSource {
        base,
        params: parsed,
        seed: ctx.seed,
        count,
        digest: super::params_digest(params),
    }))
}
