//! The invertible bicycle model with Waymax semantics (acceleration and
//! curvature actions, |a| <= 6 m/s^2, |kappa| <= 0.3 1/m), its inverse from
//! two logged states (expert labels), and the waypoint tracker that turns a
//! trajectory action into feasible (a, kappa) steps. One deviation from
//! Waymax, documented in ARCHITECTURE.md: braking never reverses the
//! vehicle (the acceleration is bounded below by -speed/dt), so a stopped
//! car stays stopped instead of driving backwards along its heading.

use crate::geometry::wrap_angle;
use serde::{Deserialize, Serialize};

pub const MAX_ACCEL: f64 = 6.0;
pub const MAX_CURVATURE: f64 = 0.3;
/// Below this speed curvature is not estimated (Waymax's 0.6 m/s filter).
pub const LOW_SPEED: f64 = 0.6;

/// Kinematic state of one object at one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectState {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub vx: f64,
    pub vy: f64,
}

impl ObjectState {
    #[inline]
    pub fn speed(&self) -> f64 {
        (self.vx * self.vx + self.vy * self.vy).sqrt()
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite() && self.vx.is_finite() && self.vy.is_finite()
    }

    /// A state moving at `speed` along `yaw`.
    pub fn along(x: f64, y: f64, yaw: f64, speed: f64) -> Self {
        let (s, c) = yaw.sin_cos();
        Self {
            x,
            y,
            yaw,
            vx: speed * c,
            vy: speed * s,
        }
    }
}

/// A bicycle-model action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BicycleAction {
    /// Longitudinal acceleration, m/s^2.
    pub accel: f64,
    /// Path curvature, 1/m.
    pub curvature: f64,
}

/// What `sanitize` did to an action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sanitized {
    /// The action was not finite and was replaced.
    pub replaced: bool,
    /// The action was outside the limits and was clipped.
    pub clipped: bool,
}

impl BicycleAction {
    pub fn new(accel: f64, curvature: f64) -> Self {
        Self { accel, curvature }
    }

    /// Clips to the action limits; non-finite components become 0 (which
    /// is constant velocity along the current heading: the fallback).
    pub fn sanitize(self) -> (Self, Sanitized) {
        let mut flags = Sanitized::default();
        let mut fix = |v: f64, lim: f64| {
            if !v.is_finite() {
                flags.replaced = true;
                0.0
            } else if v.abs() > lim {
                flags.clipped = true;
                v.clamp(-lim, lim)
            } else {
                v
            }
        };
        let accel = fix(self.accel, MAX_ACCEL);
        let curvature = fix(self.curvature, MAX_CURVATURE);
        (Self { accel, curvature }, flags)
    }
}

/// One forward step (Waymax InvertibleBicycleModel.compute_update), with
/// the no-reverse bound on braking. The action must already be sanitized.
#[inline]
pub fn bicycle_step(s: &ObjectState, a: BicycleAction, dt: f64) -> ObjectState {
    let speed = s.speed();
    let accel = a.accel.max(-speed / dt);
    let (sy, cy) = s.yaw.sin_cos();
    let x = s.x + s.vx * dt + 0.5 * accel * cy * dt * dt;
    let y = s.y + s.vy * dt + 0.5 * accel * sy * dt * dt;
    let yaw = wrap_angle(s.yaw + a.curvature * (speed * dt + 0.5 * accel * dt * dt));
    let v = (speed + accel * dt).max(0.0);
    let (sn, cn) = yaw.sin_cos();
    ObjectState {
        x,
        y,
        yaw,
        vx: v * cn,
        vy: v * sn,
    }
}

/// Inverse dynamics from two consecutive states (Waymax compute_inverse with
/// the yaw estimated from the velocity above the low-speed threshold):
/// a = (|v1| - |v0|)/dt, kappa = wrap(yaw1 - yaw0) / (|v0| dt + a dt^2/2).
/// The result is clipped to the limits.
pub fn inverse_from_states(s0: &ObjectState, s1: &ObjectState, dt: f64) -> BicycleAction {
    let v0 = s0.speed();
    let v1 = s1.speed();
    let accel = (v1 - v0) / dt;
    let new_yaw = if v1 <= LOW_SPEED { s1.yaw } else { s1.vy.atan2(s1.vx) };
    let dyaw = wrap_angle(new_yaw - s0.yaw);
    let denom = v0 * dt + 0.5 * accel * dt * dt;
    let curvature = if v0 < LOW_SPEED || v1 < LOW_SPEED || denom.abs() < 1e-9 {
        0.0
    } else {
        dyaw / denom
    };
    BicycleAction::new(accel, curvature).sanitize().0
}

/// The action that moves `s` towards the waypoint (x, y, yaw) in one step:
/// the acceleration that matches the waypoint's advance along the current
/// heading (the bicycle step moves along it) and the curvature that matches
/// its yaw. Clipped, so the executed motion is always feasible.
pub fn track_waypoint(s: &ObjectState, target: [f64; 3], dt: f64) -> BicycleAction {
    let (sy, cy) = s.yaw.sin_cos();
    let speed = s.speed();
    // Advance along the heading not explained by the current velocity.
    let ex = target[0] - s.x - s.vx * dt;
    let ey = target[1] - s.y - s.vy * dt;
    let accel = (2.0 * (ex * cy + ey * sy) / (dt * dt))
        .clamp(-MAX_ACCEL, MAX_ACCEL)
        .max(-speed / dt);
    let travel = speed * dt + 0.5 * accel * dt * dt;
    let dyaw = wrap_angle(target[2] - s.yaw);
    let curvature = if travel.abs() < 1e-6 { 0.0 } else { dyaw / travel };
    BicycleAction::new(accel, curvature).sanitize().0
}

/// Per-step kinematic feasibility (Waymax): a = (|v_t| - |v_t-1|)/dt,
/// kappa = wrap(yaw_t - yaw_t-1) / (|v_t-1| dt + a dt^2/2) (0 below 0.6 m/s);
/// infeasible iff |a| > 10.4 or |kappa| > 0.3, each plus 1e-3.
pub fn is_kinematically_infeasible(s0: &ObjectState, s1: &ObjectState, dt: f64) -> bool {
    const ACCEL_LIMIT: f64 = 10.4;
    const TOL: f64 = 1e-3;
    let v0 = s0.speed();
    let v1 = s1.speed();
    let accel = (v1 - v0) / dt;
    let denom = v0 * dt + 0.5 * accel * dt * dt;
    let kappa = if v0 < LOW_SPEED || v1 < LOW_SPEED || denom.abs() < 1e-12 {
        0.0
    } else {
        wrap_angle(s1.yaw - s0.yaw) / denom
    };
    accel.abs() > ACCEL_LIMIT + TOL || kappa.abs() > MAX_CURVATURE + TOL
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DT;
    use proptest::prelude::*;

    #[test]
    fn non_finite_actions_are_replaced() {
        let (a, f) = BicycleAction::new(f64::NAN, 0.1).sanitize();
        assert!(f.replaced && a.accel == 0.0 && a.curvature == 0.1);
        let (a, f) = BicycleAction::new(20.0, -1.0).sanitize();
        assert!(f.clipped && a.accel == MAX_ACCEL && a.curvature == -MAX_CURVATURE);
    }

    #[test]
    fn braking_never_reverses() {
        let s = ObjectState::along(0.0, 0.0, 0.0, 0.3);
        let n = bicycle_step(&s, BicycleAction::new(-6.0, 0.0), DT);
        assert!(n.speed() == 0.0 && n.x >= 0.0);
    }

    #[test]
    fn infeasible_step_detected() {
        let s0 = ObjectState::along(0.0, 0.0, 0.0, 10.0);
        // Speed jump of 1.2 m/s in 0.1 s = 12 m/s^2 > 10.4.
        let s1 = ObjectState::along(1.0, 0.0, 0.0, 11.2);
        assert!(is_kinematically_infeasible(&s0, &s1, DT));
        let s2 = ObjectState::along(1.0, 0.0, 0.0, 11.0);
        assert!(!is_kinematically_infeasible(&s0, &s2, DT));
        // Yaw jump of 0.5 rad over ~1 m: kappa ~0.5 > 0.3.
        let s3 = ObjectState::along(1.0, 0.0, 0.5, 10.0);
        assert!(is_kinematically_infeasible(&s0, &s3, DT));
        // The same yaw jump below 0.6 m/s is not judged.
        let s4 = ObjectState::along(0.0, 0.0, 0.0, 0.5);
        let s5 = ObjectState::along(0.05, 0.0, 0.5, 0.5);
        assert!(!is_kinematically_infeasible(&s4, &s5, DT));
    }

    proptest! {
        /// Inverse then forward reproduces a bicycle-generated log.
        #[test]
        fn inverse_then_forward_reproduces(
            x in -100.0..100.0f64, y in -100.0..100.0f64, yaw in -3.1..3.1f64,
            v in 1.0..30.0f64,
            acts in proptest::collection::vec((-5.9..5.9f64, -0.29..0.29f64), 1..40),
        ) {
            let mut log = vec![ObjectState::along(x, y, yaw, v)];
            for (a, k) in &acts {
                let s = *log.last().unwrap();
                // Keep the generated speed above the low-speed filter.
                let a = if s.speed() + a * DT < 1.0 { a.abs() } else { *a };
                log.push(bicycle_step(&s, BicycleAction::new(a, *k), DT));
            }
            // Expert labels from consecutive logged states.
            let mut sim = log[0];
            let mut sim_tracked = log[0];
            for t in 1..log.len() {
                let act = inverse_from_states(&log[t - 1], &log[t], DT);
                sim = bicycle_step(&sim, act, DT);
                let target = [log[t].x, log[t].y, log[t].yaw];
                sim_tracked = bicycle_step(&sim_tracked, track_waypoint(&sim_tracked, target, DT), DT);
            }
            let last = log.last().unwrap();
            prop_assert!((sim.x - last.x).hypot(sim.y - last.y) < 1e-6);
            prop_assert!((sim_tracked.x - last.x).hypot(sim_tracked.y - last.y) < 1e-6);
            prop_assert!(wrap_angle(sim_tracked.yaw - last.yaw).abs() < 1e-6);
        }

        /// Tracked motion is always kinematically feasible, whatever the targets.
        #[test]
        fn tracking_is_always_feasible(
            v in 0.0..30.0f64,
            targets in proptest::collection::vec((-5.0..5.0f64, -5.0..5.0f64, -3.1..3.1f64), 1..20),
        ) {
            let mut s = ObjectState::along(0.0, 0.0, 0.0, v);
            for (dx, dy, yaw) in targets {
                let a = track_waypoint(&s, [s.x + dx, s.y + dy, yaw], DT);
                prop_assert!(a.accel.abs() <= MAX_ACCEL && a.curvature.abs() <= MAX_CURVATURE);
                let n = bicycle_step(&s, a, DT);
                prop_assert!(!is_kinematically_infeasible(&s, &n, DT));
                s = n;
            }
        }
    }
}
