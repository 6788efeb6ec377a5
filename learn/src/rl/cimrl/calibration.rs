//! How far CIMRL's risk critic can be read as a probability. Q_risk
//! estimates the discounted chance of a violation ahead (SPEC's risk value:
//! `G_risk = C` on a violating decision, else `gamma_risk` times the next
//! decision's value), and eps_risk is a threshold on it, so a filter set
//! at 0.1 means something only when Q_risk is calibrated. This module
//! rolls the trained policy out on held-out scenes exactly as a suite runs
//! it (the combined policy, most probable candidate), pairs each
//! decision's Q_risk of the chosen candidate with the value it stood for
//! (the realised `gamma_risk^k` of the first violation k decisions ahead,
//! 0 without one), and summarises: a 10-bin reliability table, the
//! expected calibration error, the AUROC of Q_risk for "a violation
//! follows in this episode", and how often the filter removed a candidate
//! or left none (recovery acted). The registry writes it beside the
//! checkpoint (`cimrl-<key>.calib.json`) and the suite report shows it.
//!
//! The realised value is cut at the episode's end, where Q_risk would
//! bootstrap; at `gamma_risk` 0.8 a decision k steps before the end loses
//! at most 0.8^k of it, so the last few decisions of clean episodes read
//! slightly low.

use super::{CimrlPolicy, argmax};
use crate::LearnError;
use crate::rl::env::Env;
use crate::rl::scenes::PreparedScene;
use crate::rl::targets::{Acting, safe_actions};
use harness_core::{Scene, SimConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Bins of the reliability table (equal width over [0, 1]).
pub const BINS: usize = 10;

/// One bin of the reliability table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReliabilityBin {
    pub lo: f64,
    pub hi: f64,
    pub decisions: usize,
    /// Mean Q_risk of the chosen candidate (clamped into [0, 1]); absent
    /// for an empty bin.
    pub mean_predicted: Option<f64>,
    /// Mean realised discounted violation; absent for an empty bin.
    pub mean_realised: Option<f64>,
}

/// The calibration of one trained network on held-out rollouts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub eps_risk: f64,
    pub gamma_risk: f64,
    pub scenes: usize,
    pub decisions: usize,
    /// Episodes that ended in (or contained) a violation.
    pub violating_episodes: usize,
    pub mean_predicted: f64,
    pub mean_realised: f64,
    /// Expected calibration error: the decision-weighted mean over bins of
    /// |mean predicted - mean realised|.
    pub ece: f64,
    /// Probability that a decision followed by a violation in its episode
    /// has a higher Q_risk than one that is not (ties count half); absent
    /// when either kind is missing.
    pub auroc: Option<f64>,
    /// Share of decisions where the filter removed at least one candidate
    /// and kept at least one (the task policy chose among fewer).
    pub filter_removed_share: f64,
    /// Share of decisions where no candidate was within eps_risk (the
    /// recovery policy acted).
    pub recovery_share: f64,
    pub bins: Vec<ReliabilityBin>,
}

/// One decision of a rollout.
#[derive(Clone, Copy, Debug)]
struct Decided {
    q_risk: f64,
    cost: f64,
    filtered: bool,
    recovery: bool,
}

/// Rolls `policy` out on `scenes` as the suite agent acts and measures
/// its risk critic (see the module doc). Chunks of 8 scenes on rayon,
/// results in scene order: the same bytes at any thread count.
pub fn calibrate(policy: &CimrlPolicy, scenes: &[Scene], sim: SimConfig) -> Result<Calibration, LearnError> {
    let per_chunk: Result<Vec<Vec<Vec<Decided>>>, LearnError> =
        scenes.par_chunks(8).map(|chunk| rollout(policy, chunk, sim)).collect();
    let episodes: Vec<Vec<Decided>> = per_chunk?.into_iter().flatten().collect();
    Ok(summarise(&episodes, policy.cfg.eps_risk, policy.cfg.gamma_risk))
}

fn rollout(policy: &CimrlPolicy, scenes: &[Scene], sim: SimConfig) -> Result<Vec<Vec<Decided>>, LearnError> {
    let cfg = &policy.cfg;
    let prepared: Vec<PreparedScene> = scenes.iter().cloned().map(PreparedScene::new).collect();
    let mut envs: Vec<Env> = prepared
        .iter()
        .map(|p| Env::new(&p.scene, &p.geometry, sim, cfg.reward.clone()))
        .collect();
    let mut out: Vec<Vec<Decided>> = vec![Vec::new(); envs.len()];
    let mut finished: Vec<bool> = envs.iter().map(|e| e.done()).collect();
    loop {
        let live: Vec<usize> = (0..envs.len()).filter(|&k| !finished[k]).collect();
        if live.is_empty() {
            break;
        }
        let obs: Vec<_> = live.iter().map(|&k| envs[k].observation()).collect();
        let scored = policy.score(&obs).map_err(|e| LearnError::Config(e.to_string()))?;
        drop(obs);
        for (s, &k) in scored.into_iter().zip(&live) {
            let n = s.candidates.len();
            if n == 0 {
                finished[k] = true;
                continue;
            }
            let (acting, pi) = s.policy(cfg.eps_risk, cfg.recovery);
            let a = argmax(&pi);
            let safe = safe_actions(&s.q_risk, cfg.eps_risk).iter().filter(|v| **v).count();
            let o = envs[k].step(&s.candidates[a].to_action());
            out[k].push(Decided {
                q_risk: s.q_risk[a],
                cost: o.cost,
                filtered: acting == Acting::Task && safe < n,
                recovery: acting == Acting::Recovery,
            });
            if o.done || envs[k].done() {
                finished[k] = true;
            }
        }
    }
    Ok(out)
}

/// The summary of rolled-out episodes (pure; the tests feed it directly).
fn summarise(episodes: &[Vec<Decided>], eps_risk: f64, gamma_risk: f64) -> Calibration {
    // (predicted, realised, a violation follows)
    let mut rows: Vec<(f64, f64, bool)> = Vec::new();
    let mut violating = 0;
    let (mut filtered, mut recovery) = (0usize, 0usize);
    for ep in episodes {
        let mut realised = vec![0.0; ep.len()];
        let mut follows = vec![false; ep.len()];
        let (mut next, mut later) = (0.0, false);
        for t in (0..ep.len()).rev() {
            let d = &ep[t];
            (next, later) = if d.cost > 0.0 {
                (d.cost, true)
            } else {
                (gamma_risk * next, later)
            };
            realised[t] = next;
            follows[t] = later;
        }
        violating += ep.iter().any(|d| d.cost > 0.0) as usize;
        for (t, d) in ep.iter().enumerate() {
            rows.push((d.q_risk.clamp(0.0, 1.0), realised[t], follows[t]));
            filtered += d.filtered as usize;
            recovery += d.recovery as usize;
        }
    }
    let n = rows.len();
    let mean = |v: &mut dyn Iterator<Item = f64>, n: usize| if n == 0 { 0.0 } else { v.sum::<f64>() / n as f64 };
    let mut bins = Vec::with_capacity(BINS);
    let mut ece = 0.0;
    for b in 0..BINS {
        let (lo, hi) = (b as f64 / BINS as f64, (b + 1) as f64 / BINS as f64);
        let members: Vec<&(f64, f64, bool)> = rows
            .iter()
            .filter(|(p, _, _)| ((p * BINS as f64).floor() as usize).min(BINS - 1) == b)
            .collect();
        let k = members.len();
        let mp = mean(&mut members.iter().map(|r| r.0), k);
        let mr = mean(&mut members.iter().map(|r| r.1), k);
        if n > 0 {
            ece += k as f64 / n as f64 * (mp - mr).abs();
        }
        bins.push(ReliabilityBin {
            lo,
            hi,
            decisions: k,
            mean_predicted: (k > 0).then_some(mp),
            mean_realised: (k > 0).then_some(mr),
        });
    }
    Calibration {
        eps_risk,
        gamma_risk,
        scenes: episodes.len(),
        decisions: n,
        violating_episodes: violating,
        mean_predicted: mean(&mut rows.iter().map(|r| r.0), n),
        mean_realised: mean(&mut rows.iter().map(|r| r.1), n),
        ece,
        auroc: auroc(&rows.iter().map(|r| (r.0, r.2)).collect::<Vec<_>>()),
        filter_removed_share: filtered as f64 / n.max(1) as f64,
        recovery_share: recovery as f64 / n.max(1) as f64,
        bins,
    }
}

/// The Mann-Whitney AUROC of `(score, positive)` pairs, ties counting half.
fn auroc(rows: &[(f64, bool)]) -> Option<f64> {
    let pos = rows.iter().filter(|r| r.1).count();
    let neg = rows.len() - pos;
    if pos == 0 || neg == 0 {
        return None;
    }
    let mut sorted: Vec<(f64, bool)> = rows.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Sum of the positives' average ranks (1-based) over tie groups.
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j < sorted.len() && sorted[j].0 == sorted[i].0 {
            j += 1;
        }
        let avg_rank = (i + 1 + j) as f64 / 2.0;
        rank_sum += avg_rank * sorted[i..j].iter().filter(|r| r.1).count() as f64;
        i = j;
    }
    Some((rank_sum - (pos * (pos + 1)) as f64 / 2.0) / (pos * neg) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(q_risk: f64, cost: f64) -> Decided {
        Decided {
            q_risk,
            cost,
            filtered: false,
            recovery: false,
        }
    }

    #[test]
    fn realised_values_discount_to_the_first_violation_ahead() {
        let eps = vec![
            vec![d(0.5, 0.0), d(0.7, 0.0), d(0.9, 1.0)],
            vec![d(0.0, 0.0), d(0.0, 0.0)],
        ];
        let c = summarise(&eps, 0.1, 0.5);
        assert_eq!(c.decisions, 5);
        assert_eq!(c.violating_episodes, 1);
        // Realised: 0.25, 0.5, 1 and 0, 0; the mean is 1.75 / 5.
        assert!((c.mean_realised - 0.35).abs() < 1e-12);
        // Bin 0 holds the two zeros (predicted 0, realised 0), bin 5 the
        // 0.5 (realised 0.25), bin 7 the 0.7 (0.5), bin 9 the 0.9 (1).
        assert_eq!(c.bins[0].decisions, 2);
        assert_eq!(c.bins[5].decisions, 1);
        assert!((c.bins[5].mean_realised.unwrap() - 0.25).abs() < 1e-12);
        assert_eq!(c.bins[1].mean_predicted, None, "an empty bin has no mean");
        let ece = (0.25 + 0.2 + 0.1) / 5.0;
        assert!((c.ece - ece).abs() < 1e-12, "{}", c.ece);
        // Every decision of the violating episode outranks every clean one.
        assert_eq!(c.auroc, Some(1.0));
    }

    #[test]
    fn auroc_counts_ties_half_and_needs_both_kinds() {
        assert_eq!(auroc(&[(0.2, true), (0.2, false)]), Some(0.5));
        assert_eq!(auroc(&[(0.1, true), (0.3, false), (0.2, true)]), Some(0.0));
        assert_eq!(auroc(&[(0.1, true)]), None);
        assert_eq!(auroc(&[]), None);
    }

    #[test]
    fn a_perfect_critic_has_no_calibration_error() {
        let eps = vec![vec![d(0.8, 0.0), d(1.0, 1.0)], vec![d(0.0, 0.0)]];
        let c = summarise(&eps, 0.1, 0.8);
        assert!(c.ece < 1e-12, "{}", c.ece);
        assert_eq!(c.bins.len(), BINS);
        assert_eq!(c.bins.iter().map(|b| b.decisions).sum::<usize>(), 3);
    }
}
