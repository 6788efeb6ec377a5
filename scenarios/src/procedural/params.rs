//! The user-facing parameters of the procedural corpus, as they appear under
//! `kind: procedural` in a suite YAML, and their validation. This module owns
//! the YAML key names, their defaults (a mixed corpus of the four road
//! families with occasional hard events) and the error messages, so that a
//! bad suite fails early with the offending key named instead of producing
//! odd scenes.
//!
//! Ranges are written either as `{min: a, max: b}` (a value is drawn
//! uniformly per scene, or per lane for densities) or as a plain value
//! (`lanes: 3` means exactly three).

use serde::{Deserialize, Serialize};
use std::fmt::Display;

/// An inclusive range of a numeric parameter. YAML: `{min: 2, max: 4}` or a
/// plain value `3` (min = max = 3). Always serialised as `{min, max}`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Range<T> {
    pub min: T,
    pub max: T,
}

impl<T: Copy> Range<T> {
    pub const fn new(min: T, max: T) -> Self {
        Self { min, max }
    }

    pub const fn fixed(v: T) -> Self {
        Self { min: v, max: v }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Bounds<T> {
    min: T,
    max: T,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RangeRepr<T> {
    Fixed(T),
    Bounds(Bounds<T>),
}

impl<'de, T: Deserialize<'de> + Copy> Deserialize<'de> for Range<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match RangeRepr::<T>::deserialize(d) {
            Ok(RangeRepr::Fixed(v)) => Ok(Range::fixed(v)),
            Ok(RangeRepr::Bounds(b)) => Ok(Range::new(b.min, b.max)),
            Err(_) => Err(serde::de::Error::custom(
                "expected a number or a map `{min: <number>, max: <number>}`",
            )),
        }
    }
}

/// Relative weights of the road families; a scene's family is drawn with
/// probability weight / sum of weights. A zero weight disables a family.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FamilyWeights {
    /// Multi-lane straight freeway.
    pub straight: f64,
    /// Multi-lane freeway with constant-curvature arcs joined by clothoid
    /// transitions (single bends and S-bends, radii 80-600 m).
    pub curved: f64,
    /// Freeway with an on-ramp joining an acceleration lane on the right,
    /// which ends with a taper: ramp traffic has to merge.
    pub merge: f64,
    /// Signalised 4-way intersection of surface streets with straight,
    /// left- and right-turning traffic on protected phases.
    pub intersection: f64,
}

impl Default for FamilyWeights {
    fn default() -> Self {
        Self {
            straight: 1.0,
            curved: 1.0,
            merge: 1.0,
            intersection: 1.0,
        }
    }
}

/// Probability of each injected hard event per scene. A scene has at most
/// one event, so the probabilities must sum to at most 1; each value is the
/// marginal rate of that event among scenes where it applies.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EventProbabilities {
    /// The SDC's leader brakes hard (4-6 m/s^2) for 1.5-3.5 s during the
    /// logged future.
    pub hard_brake: f64,
    /// A faster vehicle from an adjacent lane cuts in front of the SDC with
    /// a small gap (1.5-8 m) and then slows down. Needs >= 2 lanes.
    pub cut_in: f64,
    /// A stopped vehicle blocks the SDC's lane 30-90 m ahead of it at the
    /// current step. Freeway families only.
    pub stalled: f64,
    /// A stalled car or a crawler close ahead of a slow SDC, which passes it
    /// by changing into an open neighbour lane (the stuck test; see
    /// `BlockedLaneParams`). Straight and curved freeways with >= 2 lanes.
    /// Off by default and then left out of the serialised form, so the
    /// checkpoint keys of configs that embed these parameters stay as they were.
    #[serde(skip_serializing_if = "is_zero")]
    pub blocked_lane: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for EventProbabilities {
    fn default() -> Self {
        Self {
            hard_brake: 0.1,
            cut_in: 0.1,
            stalled: 0.05,
            blocked_lane: 0.0,
        }
    }
}

/// Which neighbour lane the SDC of a `blocked_lane` event passes through.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PassSide {
    Left,
    Right,
    /// Drawn per scene among the usable neighbours.
    Either,
}

/// The `blocked_lane` event (`event_probability.blocked_lane`): a scene
/// where stopping is the easy wrong answer. At the current index the SDC
/// drives slowly (`ego_speed`) towards a stalled car or a crawler in its
/// lane (`distance` ahead), the neighbour lane it passes through is open,
/// and no vehicle follows it in its lane; `pass_delay` after the current
/// index the logged SDC changes into the neighbour lane and drives on, so
/// the log moves far while an ego that stops makes almost no progress.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlockedLaneParams {
    /// SDC front to the blocker's rear at the current index, m (7-60: the
    /// logged pass needs ~5 m of travel to move across).
    pub distance: Range<f64>,
    /// SDC speed at the current index, m/s (0-15).
    pub ego_speed: Range<f64>,
    /// Constant deceleration of the SDC before the current index (burn-in
    /// and logged history), m/s^2 (0-3): a driver braking behind the blocker,
    /// so the history says "slow down", as a logged driver's would.
    pub approach_decel: Range<f64>,
    /// Share of blockers that crawl instead of standing still (0-1).
    pub crawler_fraction: f64,
    /// Speed of a crawling blocker, m/s (0.5-5).
    pub crawler_speed: Range<f64>,
    /// The logged SDC starts its lane change this long after the current
    /// index, s (0-5), but no later than with 7 m left to the blocker.
    pub pass_delay: Range<f64>,
    /// The neighbour lane used to pass.
    pub side: PassSide,
}

impl Default for BlockedLaneParams {
    fn default() -> Self {
        Self {
            distance: Range::new(10.0, 20.0),
            ego_speed: Range::new(0.0, 0.5),
            approach_decel: Range::new(1.0, 2.0),
            crawler_fraction: 0.3,
            crawler_speed: Range::new(0.5, 1.2),
            pass_delay: Range::new(0.0, 1.0),
            side: PassSide::Either,
        }
    }
}

impl BlockedLaneParams {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Parameters of the procedural generator (`kind: procedural` in a suite).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProceduralParams {
    /// Relative weights of the road families.
    pub families: FamilyWeights,
    /// Lanes per travel direction, drawn per scene (1-6). Intersections use
    /// the draw clamped to 1-3 lanes per direction on each leg.
    pub lanes: Range<i64>,
    /// Traffic density in vehicles per lane-km (0-120), drawn per lane.
    pub density: Range<f64>,
    /// Freeway speed limit in m/s, drawn per scene (straight, curved and
    /// merge; the ramp is posted 20% lower).
    pub freeway_speed_limit: Range<f64>,
    /// Surface-street speed limit in m/s, drawn per scene (intersections).
    pub street_speed_limit: Range<f64>,
    /// Fraction of vehicles that are trucks or buses (7-12 m long) on
    /// freeways; surface streets get half of it. The rest are cars and vans.
    pub truck_fraction: f64,
    /// Per-scene probabilities of the injected events.
    pub event_probability: EventProbabilities,
    /// Settings of the `blocked_lane` event (left out of the serialised
    /// form while default, as `event_probability.blocked_lane`).
    #[serde(skip_serializing_if = "BlockedLaneParams::is_default")]
    pub blocked_lane: BlockedLaneParams,
    /// Logged steps per scene at 10 Hz (WOMD: 91).
    pub num_steps: i64,
    /// The step the closed loop starts from (WOMD: 10); < num_steps - 1.
    pub current_index: i64,
    /// Unlogged steps simulated before the log starts so traffic settles.
    pub burn_in_steps: i64,
}

impl Default for ProceduralParams {
    fn default() -> Self {
        Self {
            families: FamilyWeights::default(),
            lanes: Range::new(2, 4),
            density: Range::new(10.0, 30.0),
            freeway_speed_limit: Range::new(24.6, 31.3),
            street_speed_limit: Range::new(11.2, 15.6),
            truck_fraction: 0.08,
            event_probability: EventProbabilities::default(),
            blocked_lane: BlockedLaneParams::default(),
            num_steps: 91,
            current_index: 10,
            burn_in_steps: 50,
        }
    }
}

/// Why a parameter set was rejected; every message names the YAML key.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("`{key}` must be a finite number, got {value}")]
    NotFinite { key: &'static str, value: f64 },
    #[error("`{key}` must be between {lo} and {hi}, got {value}")]
    OutOfRange {
        key: &'static str,
        value: String,
        lo: String,
        hi: String,
    },
    #[error("`{key}`: min ({min}) is larger than max ({max})")]
    InvertedRange {
        key: &'static str,
        min: String,
        max: String,
    },
    #[error("`families`: at least one family weight must be positive")]
    NoFamily,
    #[error("`event_probability`: the probabilities sum to {sum}, more than 1 (a scene has at most one event)")]
    EventSumAboveOne { sum: f64 },
    #[error(
        "`current_index` ({current_index}) must be smaller than `num_steps` - 1 ({num_steps} - 1): the closed loop needs \
         at least one step"
    )]
    CurrentIndexBeyondLog { current_index: i64, num_steps: i64 },
}

/// Longest log we accept: 10 minutes at 10 Hz keeps a scene's memory bounded.
pub const MAX_STEPS: i64 = 6000;
/// Upper bound on lanes per direction.
pub const MAX_LANES: i64 = 6;
/// Upper bound on density, well above jam density of mixed traffic.
pub const MAX_DENSITY: f64 = 120.0;
/// Speed limits above this (162 km/h) are not road traffic.
pub const MAX_SPEED_LIMIT: f64 = 45.0;
/// Speed limits below this make scenes whose SDC hardly moves.
pub const MIN_SPEED_LIMIT: f64 = 3.0;

fn check<T: PartialOrd + Display + Copy>(key: &'static str, v: T, lo: T, hi: T) -> Result<(), ParamError> {
    if v < lo || v > hi {
        return Err(ParamError::OutOfRange {
            key,
            value: v.to_string(),
            lo: lo.to_string(),
            hi: hi.to_string(),
        });
    }
    Ok(())
}

fn check_f(key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    if !v.is_finite() {
        return Err(ParamError::NotFinite { key, value: v });
    }
    check(key, v, lo, hi)
}

fn check_range_f(key: &'static str, r: &Range<f64>, lo: f64, hi: f64) -> Result<(), ParamError> {
    check_f(key, r.min, lo, hi)?;
    check_f(key, r.max, lo, hi)?;
    if r.min > r.max {
        return Err(ParamError::InvertedRange {
            key,
            min: r.min.to_string(),
            max: r.max.to_string(),
        });
    }
    Ok(())
}

impl ProceduralParams {
    /// Checks every key; the first problem found is returned.
    pub fn validate(&self) -> Result<(), ParamError> {
        let f = &self.families;
        for (key, w) in [
            ("families.straight", f.straight),
            ("families.curved", f.curved),
            ("families.merge", f.merge),
            ("families.intersection", f.intersection),
        ] {
            check_f(key, w, 0.0, 1e9)?;
        }
        if f.straight + f.curved + f.merge + f.intersection <= 0.0 {
            return Err(ParamError::NoFamily);
        }
        check("lanes", self.lanes.min, 1, MAX_LANES)?;
        check("lanes", self.lanes.max, 1, MAX_LANES)?;
        if self.lanes.min > self.lanes.max {
            return Err(ParamError::InvertedRange {
                key: "lanes",
                min: self.lanes.min.to_string(),
                max: self.lanes.max.to_string(),
            });
        }
        check_range_f("density", &self.density, 0.0, MAX_DENSITY)?;
        check_range_f(
            "freeway_speed_limit",
            &self.freeway_speed_limit,
            MIN_SPEED_LIMIT,
            MAX_SPEED_LIMIT,
        )?;
        check_range_f(
            "street_speed_limit",
            &self.street_speed_limit,
            MIN_SPEED_LIMIT,
            MAX_SPEED_LIMIT,
        )?;
        check_f("truck_fraction", self.truck_fraction, 0.0, 1.0)?;
        let e = &self.event_probability;
        for (key, p) in [
            ("event_probability.hard_brake", e.hard_brake),
            ("event_probability.cut_in", e.cut_in),
            ("event_probability.stalled", e.stalled),
            ("event_probability.blocked_lane", e.blocked_lane),
        ] {
            check_f(key, p, 0.0, 1.0)?;
        }
        let sum = e.hard_brake + e.cut_in + e.stalled + e.blocked_lane;
        if sum > 1.0 + 1e-12 {
            return Err(ParamError::EventSumAboveOne { sum });
        }
        let b = &self.blocked_lane;
        check_range_f("blocked_lane.distance", &b.distance, 7.0, 60.0)?;
        check_range_f("blocked_lane.ego_speed", &b.ego_speed, 0.0, 15.0)?;
        check_range_f("blocked_lane.approach_decel", &b.approach_decel, 0.0, 3.0)?;
        check_f("blocked_lane.crawler_fraction", b.crawler_fraction, 0.0, 1.0)?;
        check_range_f("blocked_lane.crawler_speed", &b.crawler_speed, 0.5, 5.0)?;
        check_range_f("blocked_lane.pass_delay", &b.pass_delay, 0.0, 5.0)?;
        check("num_steps", self.num_steps, 2, MAX_STEPS)?;
        check("current_index", self.current_index, 0, MAX_STEPS)?;
        if self.current_index + 1 >= self.num_steps {
            return Err(ParamError::CurrentIndexBeyondLog {
                current_index: self.current_index,
                num_steps: self.num_steps,
            });
        }
        check("burn_in_steps", self.burn_in_steps, 0, MAX_STEPS)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        ProceduralParams::default().validate().unwrap();
    }

    #[test]
    fn errors_name_the_key() {
        let mut p = ProceduralParams {
            num_steps: 10,
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("current_index"));
        p = ProceduralParams {
            burn_in_steps: -1,
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("burn_in_steps"));
        p = ProceduralParams {
            lanes: Range::new(3, 2),
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("lanes"));
        p = ProceduralParams {
            lanes: Range::new(-1, 2),
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("lanes"));
        p = ProceduralParams::default();
        p.event_probability.cut_in = 1.5;
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .contains("event_probability.cut_in")
        );
        p = ProceduralParams::default();
        p.event_probability = EventProbabilities {
            hard_brake: 0.5,
            cut_in: 0.4,
            stalled: 0.3,
            blocked_lane: 0.0,
        };
        assert!(matches!(p.validate(), Err(ParamError::EventSumAboveOne { .. })));
        p = ProceduralParams::default();
        p.families = FamilyWeights {
            straight: 0.0,
            curved: 0.0,
            merge: 0.0,
            intersection: 0.0,
        };
        assert_eq!(p.validate(), Err(ParamError::NoFamily));
        p = ProceduralParams::default();
        p.density.max = f64::NAN;
        assert!(p.validate().unwrap_err().to_string().contains("density"));
    }
}
