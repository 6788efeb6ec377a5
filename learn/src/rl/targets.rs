//! The CIMRL decision rules and critic targets as plain arithmetic over
//! per-candidate values, with no tensors, so each equation of SPEC "CIMRL"
//! can be checked by hand: the quantized-exponential suppression of the
//! task value, the safe set and the combined policy, and the Tree Backup
//! targets of both critics over one stored episode (with the one-step
//! variant used by the "no Tree Backup" ablation). The trainer calls these
//! on values read back from the target network.
//!
//! # The risk target, as implemented
//! SPEC leaves the reading of the risk case open. Here the risk cost of a
//! step is `C > 0` exactly when the step ended in a violation (collision or
//! offroad), and a violation ends the training episode, so:
//! - the transition that violated: `G_risk^t = C_t`;
//! - any other transition: `G_risk^t = g_risk * (pi_c(a_{t+1}|s_{t+1})
//!   G_risk^{t+1} + sum_{a != a_{t+1}} pi_c(a|s_{t+1}) Q_risk(s_{t+1}, a))`,
//!   where `pi_c` is the combined policy at `s_{t+1}` (the policy that acts
//!   there): `pi_task` restricted to `{a : Q_risk(s_{t+1}, a) <= eps_risk}`
//!   and renormalized when that set is not empty, else `pi_recov`. That is
//!   where `eps_risk` switches the backup.
//! - the bootstrap row of an episode cut by the time limit: `G^T = Q(s_T,
//!   a_T)` with `a_T` the action the behaviour policy drew there.
//!
//! The task target follows SPEC literally, with `pi_task` over all
//! candidates and the suppressed value `Q_task_down`; after a violation
//! there is nothing to bootstrap (`G_task^t = r_t`).

/// How one stored episode step's targets are formed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BackupParams {
    pub gamma_task: f64,
    pub gamma_risk: f64,
    pub eps_risk: f64,
    /// Suppression strength tau (0 turns suppression off).
    pub suppress_tau: f64,
    /// Suppression quantum rho.
    pub suppress_rho: f64,
    /// Tree Backup over the whole episode; false = one-step targets.
    pub tree_backup: bool,
}

/// `Q_task_down = Q_task / exp(tau * floor(Q_risk / rho))`.
pub fn suppressed(q_task: f64, q_risk: f64, tau: f64, rho: f64) -> f64 {
    if tau == 0.0 || rho <= 0.0 {
        return q_task;
    }
    let level = (q_risk.max(0.0) / rho).floor();
    q_task / (tau * level).exp()
}

/// Softmax of `logits` over the candidates where `allowed`; 0 elsewhere.
/// With nothing allowed, the result is all zeros.
pub fn masked_softmax(logits: &[f64], allowed: &[bool]) -> Vec<f64> {
    let max = logits
        .iter()
        .zip(allowed)
        .filter(|(_, a)| **a)
        .fold(f64::NEG_INFINITY, |m, (l, _)| m.max(*l));
    if !max.is_finite() {
        return vec![0.0; logits.len()];
    }
    let e: Vec<f64> = logits
        .iter()
        .zip(allowed)
        .map(|(l, a)| if *a { (l - max).exp() } else { 0.0 })
        .collect();
    let z: f64 = e.iter().sum();
    e.into_iter().map(|v| v / z).collect()
}

/// The candidates with `Q_risk <= eps_risk`.
pub fn safe_actions(q_risk: &[f64], eps_risk: f64) -> Vec<bool> {
    q_risk.iter().map(|q| *q <= eps_risk).collect()
}

/// Which head acts in a state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Acting {
    Task,
    Recovery,
}

/// The combined policy at one state: `(who acts, distribution over the
/// candidates)`. Safe (some candidate within `eps_risk`): `pi_task`
/// restricted to the safe candidates; otherwise `pi_recov` over all.
/// `use_recovery = false` (ablation) always acts with `pi_task` over all.
pub fn combined_policy(
    task_logits: &[f64],
    recov_logits: &[f64],
    q_risk: &[f64],
    eps_risk: f64,
    use_recovery: bool,
) -> (Acting, Vec<f64>) {
    let all = vec![true; task_logits.len()];
    if !use_recovery {
        return (Acting::Task, masked_softmax(task_logits, &all));
    }
    let safe = safe_actions(q_risk, eps_risk);
    if safe.iter().any(|s| *s) {
        (Acting::Task, masked_softmax(task_logits, &safe))
    } else {
        (Acting::Recovery, masked_softmax(recov_logits, &all))
    }
}

/// What the trainer knows about one stored step, read from the target
/// network (`q_task` already suppressed is computed here from both).
#[derive(Clone, Debug, PartialEq)]
pub struct StepValues {
    pub q_task: Vec<f64>,
    pub q_risk: Vec<f64>,
    pub task_logits: Vec<f64>,
    pub recov_logits: Vec<f64>,
    /// The candidate the behaviour policy took (or drew, on a bootstrap row).
    pub action: usize,
    /// Normalized progress reward of the transition (0 on a bootstrap row).
    pub reward: f64,
    /// Risk cost of the transition, > 0 only on a violation.
    pub cost: f64,
}

/// How a stored episode ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum EpisodeEnd {
    /// The last transition violated (collision / offroad): no bootstrap.
    Violation,
    /// Cut by the time limit: the last row is the bootstrap state s_T.
    TimeLimit,
}

/// The rows of an episode of `steps` stored steps that get a target: all
/// of them after a violation, all but the bootstrap state s_T at the
/// time limit.
pub fn target_rows(steps: usize, end: EpisodeEnd) -> usize {
    match end {
        EpisodeEnd::Violation => steps,
        EpisodeEnd::TimeLimit => steps.saturating_sub(1),
    }
}

/// Targets `(G_task, G_risk)` for every transition row of one episode
/// (`steps.len() - 1` rows for `TimeLimit`, all rows for `Violation`).
pub fn episode_targets(steps: &[StepValues], end: EpisodeEnd, p: &BackupParams) -> Vec<(f64, f64)> {
    let n = steps.len();
    if n == 0 {
        return Vec::new();
    }
    let down = |s: &StepValues, a: usize| suppressed(s.q_task[a], s.q_risk[a], p.suppress_tau, p.suppress_rho);
    let rows = target_rows(n, end);
    let mut out = vec![(0.0, 0.0); rows];
    // (G_task, G_risk) of the row after the current one.
    let mut next: (f64, f64) = match end {
        EpisodeEnd::TimeLimit => {
            let s = &steps[n - 1];
            (down(s, s.action), s.q_risk[s.action])
        }
        EpisodeEnd::Violation => (0.0, 0.0),
    };
    for t in (0..rows).rev() {
        let s = &steps[t];
        let last_violation = end == EpisodeEnd::Violation && t == n - 1;
        let g = if last_violation {
            (s.reward, s.cost)
        } else {
            let nx = &steps[t + 1];
            let all = vec![true; nx.task_logits.len()];
            let pi_task = masked_softmax(&nx.task_logits, &all);
            let (_, pi_c) = combined_policy(&nx.task_logits, &nx.recov_logits, &nx.q_risk, p.eps_risk, true);
            // Tree Backup follows the stored next action with the running
            // return; one-step targets use the critic's own value there.
            let (follow_task, follow_risk) = if p.tree_backup {
                next
            } else {
                (down(nx, nx.action), nx.q_risk[nx.action])
            };
            let mut task = pi_task[nx.action] * follow_task;
            let mut risk = pi_c[nx.action] * follow_risk;
            for a in 0..pi_task.len() {
                if a != nx.action {
                    task += pi_task[a] * down(nx, a);
                    risk += pi_c[a] * nx.q_risk[a];
                }
            }
            let g_risk = if s.cost > 0.0 { s.cost } else { p.gamma_risk * risk };
            (s.reward + p.gamma_task * task, g_risk)
        };
        out[t] = g;
        next = g;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn suppression_is_a_quantized_exponential() {
        // rho = 0.1: Q_risk in [0, 0.1) is not suppressed, [0.1, 0.2) by e^tau, ...
        assert!(close(suppressed(10.0, 0.0, 1.0, 0.1), 10.0));
        assert!(close(suppressed(10.0, 0.0999, 1.0, 0.1), 10.0));
        assert!(close(suppressed(10.0, 0.1, 1.0, 0.1), 10.0 / 1f64.exp()));
        assert!(close(suppressed(10.0, 0.199, 1.0, 0.1), 10.0 / 1f64.exp()));
        assert!(close(suppressed(10.0, 0.35, 2.0, 0.1), 10.0 / 6f64.exp()));
        assert!(close(suppressed(10.0, 0.35, 0.0, 0.1), 10.0), "tau 0 = off");
        // Piecewise constant in Q_risk, non-increasing.
        let mut prev = f64::INFINITY;
        for k in 0..100 {
            let v = suppressed(5.0, k as f64 * 0.01, 0.7, 0.05);
            assert!(v <= prev);
            prev = v;
        }
    }

    #[test]
    fn safe_set_and_combined_policy_on_fixed_values() {
        let task = [2.0, 1.0, 0.0, 3.0];
        let recov = [0.0, 0.0, 5.0, 0.0];
        // Candidate 3 has the best task logit but is unsafe.
        let risk = [0.05, 0.3, 0.6, 0.25];
        let (who, pi) = combined_policy(&task, &recov, &risk, 0.2, true);
        assert_eq!(who, Acting::Task);
        assert_eq!(safe_actions(&risk, 0.2), vec![true, false, false, false]);
        assert_eq!(pi, vec![1.0, 0.0, 0.0, 0.0]);
        // A looser eps admits 1 and 3: softmax over {2, 1, 3} restricted.
        let (_, pi) = combined_policy(&task, &recov, &risk, 0.3, true);
        let z = 2f64.exp() + 1f64.exp() + 3f64.exp();
        assert!(close(pi[0], 2f64.exp() / z) && close(pi[1], 1f64.exp() / z) && close(pi[3], 3f64.exp() / z));
        assert_eq!(pi[2], 0.0);
        // Nothing within 0.01: the recovery policy acts over every candidate.
        let (who, pi) = combined_policy(&task, &recov, &risk, 0.01, true);
        assert_eq!(who, Acting::Recovery);
        let z = 5f64.exp() + 3.0;
        assert!(close(pi[2], 5f64.exp() / z) && close(pi[0], 1.0 / z));
        // Ablation: no recovery policy, task over all.
        let (who, pi) = combined_policy(&task, &recov, &risk, 0.01, false);
        assert_eq!(who, Acting::Task);
        assert!(pi.iter().all(|p| *p > 0.0));
    }

    #[test]
    fn masking_handles_variable_candidate_counts() {
        // Padding candidates (not allowed) get exactly zero, whatever their logit.
        let pi = masked_softmax(&[0.0, 1e9, 0.0], &[true, false, true]);
        assert_eq!(pi, vec![0.5, 0.0, 0.5]);
        assert_eq!(masked_softmax(&[1.0], &[false]), vec![0.0]);
        assert_eq!(masked_softmax(&[3.0], &[true]), vec![1.0]);
    }

    fn step(
        q_task: [f64; 2],
        q_risk: [f64; 2],
        task: [f64; 2],
        recov: [f64; 2],
        a: usize,
        r: f64,
        c: f64,
    ) -> StepValues {
        StepValues {
            q_task: q_task.to_vec(),
            q_risk: q_risk.to_vec(),
            task_logits: task.to_vec(),
            recov_logits: recov.to_vec(),
            action: a,
            reward: r,
            cost: c,
        }
    }

    /// A 4-step episode cut by the time limit (3 transitions + the
    /// bootstrap state), two candidates everywhere, computed by hand with
    /// logits chosen so the softmaxes are simple: logits (ln 3, 0) give
    /// (3/4, 1/4); equal logits give (1/2, 1/2).
    #[test]
    fn tree_backup_targets_on_a_hand_computed_episode() {
        let l3 = 3f64.ln();
        let p = BackupParams {
            gamma_task: 0.5,
            gamma_risk: 0.8,
            eps_risk: 0.2,
            suppress_tau: 2f64.ln(), // exp(tau * level) = 2^level
            suppress_rho: 0.25,
            tree_backup: true,
        };
        let steps = vec![
            step([4.0, 2.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], 0, 1.0, 0.0),
            // s1: candidate 0 is safe (0.1), candidate 1 is not (0.3): the
            // combined policy is the task policy restricted to {0}.
            step([8.0, 4.0], [0.1, 0.3], [l3, 0.0], [0.0, 0.0], 1, 0.5, 0.0),
            // s2: nothing within eps: the recovery policy (3/4, 1/4) acts.
            step([2.0, 6.0], [0.3, 0.6], [0.0, 0.0], [l3, 0.0], 0, 0.25, 0.0),
            // s3 = s_T, a_T = 1.
            step([10.0, 12.0], [0.0, 0.4], [0.0, 0.0], [0.0, 0.0], 1, 0.0, 0.0),
        ];
        // Suppressed values: level = floor(q_risk / 0.25), divide by 2^level.
        // s3: Qd = (10, 12 / 2) = (10, 6); s2: (2 / 2, 6 / 4) = (1, 1.5); s1: (8, 4 / 2) = (8, 2).
        // Bootstrap: G_task^3 = Qd(s3, 1) = 6, G_risk^3 = 0.4.
        // t = 2, next s3 (a = 1), pi_task(s3) = (1/2, 1/2); s3 is safe
        //   (0.0 <= 0.2) so pi_c = (1, 0): follows a_T = 1 with weight 0.
        //   G_task^2 = 0.25 + 0.5 * (0.5 * 6 + 0.5 * 10) = 4.25
        //   G_risk^2 = 0.8 * (0 * 0.4 + 1 * 0.0) = 0.0
        // t = 1, next s2 (a = 0), pi_task(s2) = (1/2, 1/2); s2 unsafe -> pi_recov (3/4, 1/4).
        //   G_task^1 = 0.5 + 0.5 * (0.5 * 4.25 + 0.5 * 1.5) = 1.9375
        //   G_risk^1 = 0.8 * (0.75 * 0.0 + 0.25 * 0.6) = 0.12
        // t = 0, next s1 (a = 1), pi_task(s1) = (3/4, 1/4); s1 safe -> pi_c = (1, 0).
        //   G_task^0 = 1 + 0.5 * (0.25 * 1.9375 + 0.75 * 8) = 4.2421875
        //   G_risk^0 = 0.8 * (0 * 0.12 + 1 * 0.1) = 0.08
        let g = episode_targets(&steps, EpisodeEnd::TimeLimit, &p);
        let want = [(4.2421875, 0.08), (1.9375, 0.12), (4.25, 0.0)];
        assert_eq!(g.len(), 3);
        for (k, (got, w)) in g.iter().zip(want).enumerate() {
            assert!(close(got.0, w.0) && close(got.1, w.1), "row {k}: {got:?} vs {w:?}");
        }
        // The eps_risk switch: with eps 0.35, s2 becomes safe for its
        // candidate 0 (0.3) and pi_c(s2) = (1, 0) instead of pi_recov:
        //   G_risk^1 = 0.8 * (1 * G_risk^2 + 0 * 0.6) = 0.0
        //   and s1 is now safe on both (0.1, 0.3): pi_c(s1) = pi_task(s1) = (3/4, 1/4):
        //   G_risk^0 = 0.8 * (0.25 * 0.0 + 0.75 * 0.1) = 0.06
        let g = episode_targets(&steps, EpisodeEnd::TimeLimit, &BackupParams { eps_risk: 0.35, ..p });
        assert!(close(g[1].1, 0.0) && close(g[0].1, 0.06), "{g:?}");
        assert!(close(g[2].1, 0.0));
        // One-step targets replace the followed return by the critic.
        // t = 1: G_task = 0.5 + 0.5 * (0.5 * Qd(s2, 0) + 0.5 * Qd(s2, 1)) = 0.5 + 0.5 * 1.25 = 1.125
        let g = episode_targets(
            &steps,
            EpisodeEnd::TimeLimit,
            &BackupParams {
                tree_backup: false,
                ..p
            },
        );
        assert!(close(g[1].0, 1.125), "{g:?}");
        //   G_risk^1 = 0.8 * (0.75 * 0.3 + 0.25 * 0.6) = 0.3
        assert!(close(g[1].1, 0.3), "{g:?}");
    }

    #[test]
    fn a_violation_ends_the_backup_with_its_cost() {
        let p = BackupParams {
            gamma_task: 0.9,
            gamma_risk: 0.5,
            eps_risk: 0.2,
            suppress_tau: 0.0,
            suppress_rho: 0.1,
            tree_backup: true,
        };
        let steps = vec![
            step([1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], 0, 0.5, 0.0),
            step([3.0, 1.0], [0.5, 0.1], [0.0, 0.0], [0.0, 0.0], 0, 0.2, 1.0),
        ];
        let g = episode_targets(&steps, EpisodeEnd::Violation, &p);
        assert_eq!(g.len(), 2);
        assert!(close(g[1].0, 0.2) && close(g[1].1, 1.0));
        // s1 is safe through candidate 1 only: pi_c = (0, 1), so the
        // violating action 0 gets weight 0 in the risk backup:
        // G_risk^0 = 0.5 * (0 * 1.0 + 1 * 0.1) = 0.05.
        // pi_task(s1) = (1/2, 1/2): G_task^0 = 0.5 + 0.9 * (0.5 * 0.2 + 0.5 * 1.0) = 1.04.
        assert!(close(g[0].1, 0.05) && close(g[0].0, 1.04), "{g:?}");
    }
}
