//! The expert's action labels for BC-regularised SAC: the constant bicycle
//! action `(a, kappa)` that best takes the ego from its state at a decision
//! to the logged ego's states over the decision's steps (inverse dynamics
//! over a decision, not one step). Why a fit and not
//! `harness_core::dynamics::inverse_from_states`: the logged drivers change
//! their action every 0.1 s while a SAC action is held for 5 steps, and the
//! label must also exist where the policy has drifted off the log (the
//! states the replay buffer holds), where it says "steer and accelerate
//! back onto the log" (a DAgger-style label from the log-tracking expert).
//!
//! The fit minimises, over the box `|a| <= MAX_ACCEL`,
//! `|kappa| <= max_curvature`, the squared position error at every step of
//! the decision, plus `YAW_LENGTH` m per radian of heading error and
//! `SPEED_TIME` s times the speed error at its last step, by projected
//! Gauss-Newton (Levenberg damping) from the closed-form inverse of the
//! bicycle model over the whole decision. On a bicycle-consistent log whose
//! action is constant over the decision it returns that action.

use harness_core::dynamics::{BicycleAction, LOW_SPEED, MAX_ACCEL, ObjectState, bicycle_step};
use harness_core::geometry::wrap_angle;
use harness_core::{DT, Scene};

/// Metres of position error one radian of final heading error costs.
const YAW_LENGTH: f64 = 3.0;
/// Seconds that turn the final speed error into metres.
const SPEED_TIME: f64 = 0.5;
const ITERATIONS: usize = 8;

/// The label at `from` (the ego's state at `step`), for a decision of
/// `repeat` steps, or None when the log is invalid over the whole decision.
pub fn log_tracking_action(
    scene: &Scene,
    from: &ObjectState,
    step: usize,
    repeat: usize,
    max_curvature: f64,
) -> Option<BicycleAction> {
    let log = &scene.log;
    let targets: Vec<(usize, ObjectState)> = (1..=repeat)
        .filter(|k| step + k < log.num_steps && log.is_valid(scene.sdc, step + k))
        .map(|k| (k, log.state(scene.sdc, step + k)))
        .collect();
    let &(n, last) = targets.last()?;
    if !from.is_finite() {
        return None;
    }
    let kmax = max_curvature.max(1e-6);
    let bounds = |u: [f64; 2]| [u[0].clamp(-1.0, 1.0), u[1].clamp(-1.0, 1.0)];
    let action = |u: [f64; 2]| BicycleAction::new(u[0] * MAX_ACCEL, u[1] * kmax);
    let residuals = |u: [f64; 2]| -> Vec<f64> {
        let a = action(u);
        let mut s = *from;
        let mut r = Vec::with_capacity(2 * targets.len() + 2);
        let mut next = targets.iter().peekable();
        for k in 1..=n {
            s = bicycle_step(&s, a, DT);
            if let Some(&&(tk, t)) = next.peek()
                && tk == k
            {
                r.push(s.x - t.x);
                r.push(s.y - t.y);
                next.next();
            }
        }
        r.push(YAW_LENGTH * wrap_angle(s.yaw - last.yaw));
        r.push(SPEED_TIME * (s.speed() - last.speed()));
        r
    };
    // Closed form over the whole decision: a from the speed change, kappa
    // from the heading change over the distance travelled.
    let t = n as f64 * DT;
    let a0 = (last.speed() - from.speed()) / t;
    let travel = from.speed() * t + 0.5 * a0 * t * t;
    let k0 = if from.speed() > LOW_SPEED && travel > 0.3 {
        wrap_angle(last.yaw - from.yaw) / travel
    } else {
        0.0
    };
    let mut u = bounds([a0 / MAX_ACCEL, k0 / kmax]);
    let cost = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut r = residuals(u);
    let mut best = cost(&r);
    let h = 1e-5;
    for _ in 0..ITERATIONS {
        // Jacobian by central differences (2 columns).
        let mut jac = [vec![0.0; r.len()], vec![0.0; r.len()]];
        for (i, col) in jac.iter_mut().enumerate() {
            let mut up = u;
            let mut dn = u;
            up[i] += h;
            dn[i] -= h;
            let (ru, rd) = (residuals(up), residuals(dn));
            for (k, v) in col.iter_mut().enumerate() {
                *v = (ru[k] - rd[k]) / (2.0 * h);
            }
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let (j00, j01, j11) = (dot(&jac[0], &jac[0]), dot(&jac[0], &jac[1]), dot(&jac[1], &jac[1]));
        let (g0, g1) = (dot(&jac[0], &r), dot(&jac[1], &r));
        // Levenberg damping keeps kappa put where it is unobservable (standstill).
        let (m00, m11) = (j00 * 1.001 + 1e-6, j11 * 1.001 + 1e-6);
        let det = m00 * m11 - j01 * j01;
        if !(det.is_finite() && det > 0.0) {
            break;
        }
        let du = [-(m11 * g0 - j01 * g1) / det, -(m00 * g1 - j01 * g0) / det];
        let cand = bounds([u[0] + du[0], u[1] + du[1]]);
        let rc = residuals(cand);
        let cc = cost(&rc);
        if !(cc < best) {
            break;
        }
        let done = (cand[0] - u[0]).abs() + (cand[1] - u[1]).abs() < 1e-7;
        (u, r, best) = (cand, rc, cc);
        if done {
            break;
        }
    }
    Some(action(u))
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};

    #[test]
    fn a_constant_action_log_is_recovered_and_drift_is_corrected() {
        // A log made by a constant (a, kappa): the fit returns it.
        let mut scene = straight_road_scene(
            1,
            300.0,
            1.0,
            &[SyntheticVehicle {
                lane: 0,
                x: 0.0,
                speed: 10.0,
                accel: 0.0,
            }],
        );
        let truth = BicycleAction::new(1.5, 0.02);
        let mut s = scene.log.state(0, 10);
        for t in 11..scene.log.num_steps {
            s = bicycle_step(&s, truth, DT);
            scene.log.set(0, t, s);
        }
        let from = scene.log.state(0, 20);
        let a = log_tracking_action(&scene, &from, 20, 5, 0.1).unwrap();
        assert!(
            (a.accel - 1.5).abs() < 1e-4 && (a.curvature - 0.02).abs() < 1e-5,
            "{a:?}"
        );
        // One metre right of the log: the label steers left (kappa up).
        let off = ObjectState {
            x: from.x + from.yaw.sin(),
            y: from.y - from.yaw.cos(),
            ..from
        };
        let b = log_tracking_action(&scene, &off, 20, 5, 0.1).unwrap();
        assert!(b.curvature > a.curvature + 1e-3, "{b:?}");
        // Behind the log: accelerate harder.
        let behind = ObjectState {
            x: from.x - 3.0 * from.yaw.cos(),
            y: from.y - 3.0 * from.yaw.sin(),
            ..from
        };
        let c = log_tracking_action(&scene, &behind, 20, 5, 0.1).unwrap();
        assert!(c.accel > a.accel + 1.0, "{c:?}");
        // The box bounds the label; past the log's end there is none.
        let far = ObjectState {
            y: from.y + 30.0,
            ..from
        };
        let d = log_tracking_action(&scene, &far, 20, 5, 0.1).unwrap();
        assert!(d.curvature.abs() <= 0.1 + 1e-12 && d.accel.abs() <= MAX_ACCEL);
        assert!(log_tracking_action(&scene, &from, scene.log.num_steps - 1, 5, 0.1).is_none());
    }
}
