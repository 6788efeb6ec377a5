//! The Intelligent Driver Model, shared by the IDM ego agent, reactive
//! non-ego objects and the procedural traffic generator, so that all three
//! use one formula. Defaults are Waymax's.

use serde::{Deserialize, Serialize};

/// IDM parameters (SI units).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdmParams {
    /// Desired speed v0, m/s.
    pub desired_speed: f64,
    /// Minimum gap s0, m.
    pub min_gap: f64,
    /// Time headway T, s.
    pub headway: f64,
    /// Maximum acceleration a_max, m/s^2.
    pub max_accel: f64,
    /// Comfortable deceleration b, m/s^2.
    pub comfort_decel: f64,
    /// Acceleration exponent delta.
    pub delta: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        Self {
            desired_speed: 30.0,
            min_gap: 2.0,
            headway: 2.0,
            max_accel: 2.0,
            comfort_decel: 4.0,
            delta: 4.0,
        }
    }
}

impl IdmParams {
    /// Checks the physical meaning of every parameter (all finite; v0, a_max,
    /// b and delta positive; s0 and T not negative): a negative headway
    /// would otherwise run, shrinking every desired gap, and change results.
    pub fn validate(&self) -> Result<(), IdmParamError> {
        check_idm_value("desired_speed", self.desired_speed, Bound::Positive)?;
        check_idm_value("min_gap", self.min_gap, Bound::NonNegative)?;
        check_idm_value("headway", self.headway, Bound::NonNegative)?;
        check_idm_value("max_accel", self.max_accel, Bound::Positive)?;
        check_idm_value("comfort_decel", self.comfort_decel, Bound::Positive)?;
        check_idm_value("delta", self.delta, Bound::Positive)
    }
}

/// What an IDM parameter must be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bound {
    Positive,
    NonNegative,
}

impl std::fmt::Display for Bound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Bound::Positive => "a positive number",
            Bound::NonNegative => "a number at least 0",
        })
    }
}

/// An IDM parameter outside its bound. The message starts with the
/// parameter's name in backticks (so suites can point at its key).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{name}` must be {bound}, got {value}")]
pub struct IdmParamError {
    pub name: &'static str,
    pub value: f64,
    pub bound: Bound,
}

/// One IDM parameter against its bound.
pub fn check_idm_value(name: &'static str, value: f64, bound: Bound) -> Result<(), IdmParamError> {
    let ok = value.is_finite()
        && match bound {
            Bound::Positive => value > 0.0,
            Bound::NonNegative => value >= 0.0,
        };
    if ok {
        Ok(())
    } else {
        Err(IdmParamError { name, value, bound })
    }
}

/// A vehicle ahead: bumper-to-bumper gap (m) and its speed (m/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leader {
    pub gap: f64,
    pub speed: f64,
}

/// IDM acceleration: a_max (1 - (v/v0)^delta - (s*/s)^2) with
/// s* = s0 + max(0, v T + v (v - v_lead) / (2 sqrt(a_max b))).
/// Free road when `leader` is None. Gaps at or below zero give the
/// strongest braking the formula allows, never NaN.
pub fn idm_accel(p: &IdmParams, speed: f64, leader: Option<Leader>) -> f64 {
    let v = speed.max(0.0);
    let v0 = p.desired_speed.max(0.1);
    let ratio = v / v0;
    // delta = 4 (the default) without powf: the generator calls this for
    // every vehicle every step.
    let free = 1.0
        - if p.delta == 4.0 {
            (ratio * ratio) * (ratio * ratio)
        } else {
            ratio.powf(p.delta)
        };
    let interaction = match leader {
        None => 0.0,
        Some(l) => {
            let s_star = p.min_gap
                + (v * p.headway + v * (v - l.speed) / (2.0 * (p.max_accel * p.comfort_decel).sqrt())).max(0.0);
            let s = l.gap.max(0.1);
            (s_star / s).powi(2)
        }
    };
    p.max_accel * (free - interaction)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_road_accelerates_to_desired_speed() {
        let p = IdmParams::default();
        assert!((idm_accel(&p, 0.0, None) - 2.0).abs() < 1e-12);
        assert!(idm_accel(&p, 30.0, None).abs() < 1e-12);
    }

    #[test]
    fn close_leader_brakes() {
        let p = IdmParams::default();
        let a = idm_accel(&p, 15.0, Some(Leader { gap: 5.0, speed: 0.0 }));
        assert!(a < -4.0);
        assert!(idm_accel(&p, 15.0, Some(Leader { gap: -3.0, speed: 0.0 })).is_finite());
    }
}
