//! Synthetic cut-ins (`kind: cut_in`): every scene of the base source gets
//! one injected car that drives in the lane next to the ego (the ego's
//! logged path offset by a lane width), then, `start_time` after the
//! current index and `initial_gap` metres ahead of the ego's front, moves
//! into the ego lane over `lateral_duration` at `relative_speed` relative
//! to the ego, and brakes at `brake_after` once in. After the cut it
//! follows the logged traffic ahead with IDM, so it does not drive through
//! the ego's logged leader. Parameters are fixed values or `{min, max}`
//! ranges drawn per scene from `derive_rng(seed, base scene id, index,
//! "cut_in")`.
//!
//! The trajectory is the bicycle model driven by sanitized actions (see
//! `families::realize`), so it is feasible by construction, and an attempt
//! is kept only if the car overlaps no logged object (other objects over
//! the whole log, the ego over its history up to the current index); up
//! to `max_attempts` draws are tried. When none is clean, the first draw
//! that is clean until the cut completes is kept with tag
//! `cut_in:log_conflict`; when not even that exists the base scene is
//! returned with tag `cut_in:not_injected`.
//!
//! Labels: `cut_in:unavoidable` when an ego on its logged motion, braking
//! at 6 m/s^2 from the step the cutter's body crosses into the ego lane,
//! still reaches the cutter's rear; `cut_in:avoidable` otherwise. Sampled
//! parameters are tagged in buckets (`cut_in_gap:5-10`, `cut_in_dv:-2..0`,
//! `cut_in_lateral:2-3`, `cut_in_brake:1-3`, `cut_in_start:1-2`,
//! `cut_in_side:left`).

use super::{
    ConflictCheck, EGO_LANE_HALF_WIDTH, EgoPath, FrenetPlan, Side, add_object, bucket, cannot_stop_before, check_range,
    ego_along, lane_occupants, overlaps_log, push_tags, realize, sample,
};
use crate::params::Range;
use crate::source::{ScenarioSource, SourceError};
use harness_core::DT;
use harness_core::dynamics::ObjectState;
use harness_core::idm::{IdmParams, Leader, idm_accel};
use harness_core::rng::{HarnessRng, derive_rng};
use harness_core::scene::{ObjectType, Scene};
use harness_core::synthetic::LANE_WIDTH;
use serde::{Deserialize, Serialize};

/// Parameters of `kind: cut_in` (besides `base`).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct CutInParams {
    /// Side the cutter comes from: `left`, `right` or `either` (drawn).
    pub side: Side,
    /// Gap from the ego's front to the cutter's rear along the ego path at
    /// the start of the manoeuvre, m (0-100).
    pub initial_gap: Range<f64>,
    /// Cutter speed minus ego speed at the start of the manoeuvre, m/s
    /// (-15-15); the cutter drives at least 2 m/s.
    pub relative_speed: Range<f64>,
    /// Duration of the lateral move into the ego lane, s (0.5-8).
    pub lateral_duration: Range<f64>,
    /// Deceleration once the cut is complete, m/s^2 (0-6; 0 = none).
    pub brake_after: Range<f64>,
    /// Start of the manoeuvre after the current index, s (0-8).
    pub start_time: Range<f64>,
    /// Draws tried per scene before giving up on a clean one (1-64).
    pub max_attempts: u32,
}

impl Default for CutInParams {
    fn default() -> Self {
        Self {
            side: Side::Either,
            initial_gap: Range::new(2.0, 15.0),
            relative_speed: Range::new(-3.0, 2.0),
            lateral_duration: Range::new(1.5, 3.5),
            brake_after: Range::new(0.0, 3.0),
            start_time: Range::new(0.5, 3.0),
            max_attempts: 8,
        }
    }
}

impl CutInParams {
    pub fn validate(&self) -> Result<(), SourceError> {
        check_range("initial_gap", &self.initial_gap, 0.0, 100.0)?;
        check_range("relative_speed", &self.relative_speed, -15.0, 15.0)?;
        check_range("lateral_duration", &self.lateral_duration, 0.5, 8.0)?;
        check_range("brake_after", &self.brake_after, 0.0, 6.0)?;
        check_range("start_time", &self.start_time, 0.0, 8.0)?;
        if !(1..=64).contains(&self.max_attempts) {
            return Err(SourceError::BadParams {
                field: Some("max_attempts".into()),
                message: format!("`max_attempts` must be between 1 and 64, got {}", self.max_attempts),
            });
        }
        Ok(())
    }
}

/// One draw of the cut-in parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CutInDraw {
    /// +1 left, -1 right.
    pub side: f64,
    pub initial_gap: f64,
    pub relative_speed: f64,
    pub lateral_duration: f64,
    pub brake_after: f64,
    pub start_time: f64,
    pub length: f64,
    pub width: f64,
}

impl CutInDraw {
    pub fn draw(params: &CutInParams, rng: &mut HarnessRng) -> Self {
        Self {
            side: params.side.draw(rng),
            initial_gap: sample(rng, &params.initial_gap),
            relative_speed: sample(rng, &params.relative_speed),
            lateral_duration: sample(rng, &params.lateral_duration),
            brake_after: sample(rng, &params.brake_after),
            start_time: sample(rng, &params.start_time),
            length: crate::draw::uniform(rng, 4.3, 5.0),
            width: crate::draw::uniform(rng, 1.8, 2.0),
        }
    }
}

/// A planned lateral manoeuvre into the ego lane, shared with the merge
/// conflict: Frenet plan plus the steps where the move starts and ends.
pub(crate) struct LateralMove {
    pub plan: FrenetPlan,
    pub end: usize,
}

/// Quintic smoothstep: zero slope and curvature at both ends.
pub(crate) fn smootherstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (u * (6.0 * u - 15.0) + 10.0)
}

/// Plans a vehicle at arc length `s_start` with speed `speed` in the lane
/// `side` of the ego at step `start`, moving into the ego lane over
/// `steps`, then braking at `brake` (never below 0) while following the
/// logged ego-lane traffic with IDM. Before `start` it cruises at `speed`.
pub(crate) fn plan_lateral_move(
    scene: &Scene,
    path: &EgoPath,
    (start, steps): (usize, usize),
    (s_start, speed): (f64, f64),
    side: f64,
    brake: f64,
    length: f64,
) -> LateralMove {
    let n = scene.num_steps();
    let end = start + steps.max(1);
    let d0 = side * LANE_WIDTH;
    let idm = IdmParams {
        desired_speed: speed.max(0.1),
        ..IdmParams::default()
    };
    let mut plan = FrenetPlan {
        s: Vec::with_capacity(n),
        d: Vec::with_capacity(n),
    };
    let (mut s, mut v) = (s_start, speed);
    for t in 0..n {
        if t <= start {
            plan.s.push(s_start - speed * (start - t) as f64 * DT);
            plan.d.push(d0);
            continue;
        }
        if t <= end {
            s += speed * DT;
            plan.s.push(s);
            plan.d
                .push(d0 * (1.0 - smootherstep((t - start) as f64 / (end - start) as f64)));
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
        let accel = (-brake).min(idm_accel(&idm, v, leader)).max(-v / DT);
        s += v * DT + 0.5 * accel * DT * DT;
        v = (v + accel * DT).max(0.0);
        plan.s.push(s);
        plan.d.push(0.0);
    }
    LateralMove { plan, end }
}

/// The outcome of one cut-in draw on a scene.
pub struct CutInAttempt {
    pub draw: CutInDraw,
    pub states: Vec<ObjectState>,
    /// Step the cut is complete.
    pub end: usize,
    /// Step the cutter's body first enters the ego lane (None: not within the log).
    pub crossing: Option<usize>,
    pub unavoidable: bool,
}

/// Plans and realises one draw; None when the scene cannot host it (the
/// manoeuvre starts after the log or where the ego is not logged).
pub fn attempt_cut_in(scene: &Scene, path: &EgoPath, draw: &CutInDraw) -> Option<CutInAttempt> {
    let n = scene.num_steps();
    let start = scene.current_index + (draw.start_time / DT).round() as usize;
    if start + 1 >= n {
        return None;
    }
    let (s_ego, v_ego) = ego_along(scene, path, start)?;
    let ego_len = scene.objects[scene.sdc].length;
    let speed = (v_ego + draw.relative_speed).max(2.0);
    let s_cutter = s_ego + 0.5 * ego_len + draw.initial_gap + 0.5 * draw.length;
    let steps = (draw.lateral_duration / DT).round() as usize;
    let mv = plan_lateral_move(
        scene,
        path,
        (start, steps),
        (s_cutter, speed),
        draw.side,
        draw.brake_after,
        draw.length,
    );
    let states = realize(path, &mv.plan);
    let frenet: Vec<(f64, f64)> = states.iter().map(|s| path.frenet([s.x, s.y])).collect();
    let crossing = (start..n).find(|&t| frenet[t].1.abs() - 0.5 * draw.width < EGO_LANE_HALF_WIDTH);
    let unavoidable = crossing.is_some_and(|tx| match ego_along(scene, path, tx) {
        Some((s_e, v_e)) => {
            let rear: Vec<f64> = frenet.iter().map(|f| f.0 - 0.5 * draw.length).collect();
            cannot_stop_before(&rear, tx, s_e + 0.5 * ego_len, v_e)
        }
        None => false,
    });
    Some(CutInAttempt {
        draw: *draw,
        states,
        end: mv.end.min(n - 1),
        crossing,
        unavoidable,
    })
}

/// Injects a cut-in into `scene` (see the module doc); the returned scene
/// carries the cutter as its last object and the labels as tags.
pub fn inject_cut_in(scene: &Scene, params: &CutInParams, rng: &mut HarnessRng) -> Scene {
    let path = EgoPath::from_scene(scene);
    let n = scene.num_steps();
    let mut fallback = None;
    let mut chosen = None;
    for _ in 0..params.max_attempts.max(1) {
        let draw = CutInDraw::draw(params, rng);
        let Some(a) = attempt_cut_in(scene, &path, &draw) else {
            continue;
        };
        let strict = ConflictCheck {
            others_until: n - 1,
            ego_until: scene.current_index,
        };
        if !overlaps_log(scene, &a.states, draw.length, draw.width, strict) {
            chosen = Some(a);
            break;
        }
        let relaxed = ConflictCheck {
            others_until: a.end,
            ego_until: scene.current_index,
        };
        if fallback.is_none() && !overlaps_log(scene, &a.states, draw.length, draw.width, relaxed) {
            fallback = Some(a);
        }
    }
    let mut out = scene.clone();
    let conflict = chosen.is_none() && fallback.is_some();
    let Some(a) = chosen.or(fallback) else {
        push_tags(&mut out, ["cut_in:not_injected".to_string()]);
        return out;
    };
    add_object(&mut out, ObjectType::Vehicle, a.draw.length, a.draw.width, &a.states);
    push_tags(&mut out, cut_in_tags(&a, conflict));
    out
}

fn cut_in_tags(a: &CutInAttempt, conflict: bool) -> Vec<String> {
    let d = &a.draw;
    let mut tags = vec![
        "injected:cut_in".to_string(),
        format!("cut_in:{}", if a.unavoidable { "unavoidable" } else { "avoidable" }),
        format!("cut_in_side:{}", if d.side > 0.0 { "left" } else { "right" }),
        format!("cut_in_gap:{}", bucket(d.initial_gap, &[0.0, 5.0, 10.0, 20.0])),
        format!("cut_in_dv:{}", bucket(d.relative_speed, &[-4.0, -2.0, 0.0, 2.0, 4.0])),
        format!("cut_in_lateral:{}", bucket(d.lateral_duration, &[0.0, 1.0, 2.0, 3.0])),
        format!(
            "cut_in_brake:{}",
            if d.brake_after <= 0.0 {
                "none".to_string()
            } else {
                bucket(d.brake_after, &[0.0, 1.0, 3.0])
            }
        ),
        format!("cut_in_start:{}", bucket(d.start_time, &[0.0, 1.0, 2.0, 4.0])),
    ];
    if conflict {
        tags.push("cut_in:log_conflict".to_string());
    }
    if a.crossing.is_none() {
        tags.push("cut_in:incomplete".to_string());
    }
    tags
}

/// `kind: cut_in` as a source: scene i is base scene i with a cut-in.
pub struct CutInSource {
    pub base: Box<dyn ScenarioSource>,
    pub params: CutInParams,
    pub seed: u64,
    pub count: u64,
    /// Distinguishes the scene ids of differently parameterised sources.
    pub digest: String,
}

impl ScenarioSource for CutInSource {
    /// The base source's notices (this source builds it).
    fn warnings(&self) -> Vec<String> {
        self.base.warnings()
    }

    fn len(&self) -> u64 {
        self.count
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        let base = self.base.scene(index)?;
        let mut rng = derive_rng(self.seed, &base.id, index, "cut_in");
        let mut scene = inject_cut_in(&base, &self.params, &mut rng);
        scene.id = format!("cut_in-{}/{}", self.digest, base.id);
        Ok(scene)
    }
}

/// Builds `kind: cut_in` from its params (`base` plus `CutInParams`).
pub fn build(
    count: Option<u64>,
    params: &serde_json::Value,
    ctx: &crate::SourceContext,
) -> Result<Box<dyn ScenarioSource>, SourceError> {
    let (base_spec, rest) = super::split_base(params, "cut_in")?;
    let parsed: CutInParams = serde_json::from_value(rest).map_err(|e| super::bad_serde(e, ""))?;
    parsed.validate()?;
    let base = super::build_base(&base_spec, count, ctx)?;
    let count = count.map_or(base.len(), |c| c.min(base.len()));
    Ok(Box::new(CutInSource {
        base,
        params: parsed,
        seed: ctx.seed,
        count,
        digest: super::params_digest(params),
    }))
}
