//! One gradient update on a batch of whole episodes: the batch tensors,
//! the target network's values and the Tree Backup targets, the critic and
//! policy losses, the temperature steps, Adam and the Polyak step.

use super::{StoredEpisode, StoredStep, Trainer};
use crate::LearnError;
use crate::bc::model::BcInput;
use crate::encoding::Encoded;
use crate::rl::cimrl::{CimrlConfig, RiskData, candidate_tensor};
use crate::rl::nn::{polyak, scalar, values};
use crate::rl::targets::{Acting, StepValues, episode_targets, suppressed};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use std::time::Instant;

/// Losses of one update, for the curve.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateStats {
    pub task: f64,
    pub risk: f64,
    pub pi_task: f64,
    pub pi_recov: f64,
    pub entropy_task: f64,
    pub entropy_recov: f64,
    /// Mean Q_risk of the taken action on rows that violated / did not.
    pub risk_violations: f64,
    pub risk_others: f64,
}

struct Batch {
    n_max: usize,
    state: BcInput,
    cands: Tensor<3>,
    mask: Vec<f32>,
}

fn batch_tensors(rows: &[&StoredStep], cfg: &CimrlConfig, device: &Device) -> Batch {
    let refs: Vec<&Encoded> = rows.iter().map(|r| &r.state).collect();
    let state = BcInput::from_encoded(&cfg.encoder, &refs, device);
    let frefs: Vec<&[f32]> = rows.iter().map(|r| r.features.as_slice()).collect();
    let (cands, n_max) = candidate_tensor(&frefs, device);
    let mut mask = vec![0f32; rows.len() * n_max];
    for (r, row) in rows.iter().enumerate() {
        for a in 0..row.candidates() {
            mask[r * n_max + a] = 1.0;
        }
    }
    Batch {
        n_max,
        state,
        cands,
        mask,
    }
}

impl Trainer {
    /// One gradient update on `episodes` (whole episodes).
    pub fn update(
        &mut self,
        episodes: &[&StoredEpisode],
        optim: &mut ModuleOptimizer,
    ) -> Result<UpdateStats, LearnError> {
        let started = Instant::now();
        let cfg = self.cfg.clone();
        let rows: Vec<&StoredStep> = episodes.iter().flat_map(|e| e.steps.iter()).collect();
        let inner = Device::flex();
        // The target network's pass (for the targets) and the online
        // forward with gradients are independent: on two cores they run
        // side by side. Each is the same computation on its own thread as
        // it would be alone, so the bytes do not depend on the pool size.
        let d = &self.device;
        let (target_side, ob) = rayon::join(
            || -> Result<_, LearnError> {
                let tb = batch_tensors(&rows, &cfg, &inner);
                let t_out = self.target.forward(&tb.state, tb.cands);
                Ok((
                    values(t_out.q_task)?,
                    values(t_out.q_risk)?,
                    values(t_out.task_logits)?,
                    values(t_out.recov_logits)?,
                ))
            },
            || {
                let ob = batch_tensors(&rows, &cfg, d);
                let out = self.online.forward(&ob.state, ob.cands.clone());
                (ob, out)
            },
        );
        let (qt, qr, lt, lr) = target_side?;
        let (ob, out) = ob;
        let n_max = ob.n_max;
        let mut g_task = vec![0f32; rows.len()];
        let mut g_risk = vec![0f32; rows.len()];
        let mut w_task = vec![0f32; rows.len()];
        let mut w_risk = vec![0f32; rows.len()];
        let mut violation_rows = vec![false; rows.len()];
        let mut r0 = 0;
        let backup = cfg.backup();
        for e in episodes {
            let steps: Vec<StepValues> = e
                .steps
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    let r = r0 + k;
                    let n = s.candidates();
                    let row = |v: &[f32]| {
                        v[r * n_max..r * n_max + n]
                            .iter()
                            .map(|x| *x as f64)
                            .collect::<Vec<f64>>()
                    };
                    StepValues {
                        q_task: row(&qt),
                        q_risk: row(&qr),
                        task_logits: row(&lt),
                        recov_logits: row(&lr),
                        action: s.action,
                        reward: s.reward as f64,
                        cost: s.cost as f64,
                    }
                })
                .collect();
            let g = episode_targets(&steps, e.end, &backup);
            for (k, (gt, gr)) in g.iter().enumerate() {
                let r = r0 + k;
                g_task[r] = *gt as f32;
                g_risk[r] = *gr as f32;
                let s = &e.steps[k];
                w_task[r] = (s.acting == Acting::Task) as u8 as f32;
                let weight = if s.cost > 0.0 { cfg.violation_weight as f32 } else { 1.0 };
                w_risk[r] = weight
                    * match cfg.risk_data {
                        RiskData::All => 1.0,
                        RiskData::Recovery => (s.acting == Acting::Recovery) as u8 as f32,
                    };
                violation_rows[r] = s.cost > 0.0;
            }
            r0 += e.steps.len();
        }

        let b = rows.len();
        let mut onehot = vec![0f32; b * n_max];
        for (r, s) in rows.iter().enumerate() {
            onehot[r * n_max + s.action] = 1.0;
        }
        let t2 = |v: Vec<f32>, c: usize| Tensor::<2>::from_data(TensorData::new(v, [b, c]), d);
        let onehot = t2(onehot, n_max);
        let mask = t2(ob.mask.clone(), n_max);
        let r_max = cfg.r_max();
        let q_sel = (out.q_task.clone() * onehot.clone()).sum_dim(1);
        let risk_sel = (out.q_risk.clone() * onehot).sum_dim(1);
        let wt_sum = w_task.iter().sum::<f32>().max(1.0) as f64;
        let wr_sum = w_risk.iter().sum::<f32>().max(1.0) as f64;
        let task_err = (q_sel - t2(g_task, 1)).div_scalar(r_max);
        let loss_task = (task_err.clone() * task_err * t2(w_task, 1)).sum().div_scalar(wt_sum);
        let risk_err = risk_sel - t2(g_risk, 1);
        let loss_risk = (risk_err.clone() * risk_err * t2(w_risk, 1)).sum().div_scalar(wr_sum);

        // Policy targets from the online critics, detached.
        let oqt = values(out.q_task.clone().detach())?;
        let oqr = values(out.q_risk.clone().detach())?;
        // How the risk critic separates the taken actions that violated
        // from the rest (a learning-curve diagnostic).
        let (mut risk_v, mut n_v, mut risk_o, mut n_o) = (0.0, 0usize, 0.0, 0usize);
        for (r, s) in rows.iter().enumerate() {
            let q = oqr[r * n_max + s.action] as f64;
            if violation_rows[r] {
                (risk_v, n_v) = (risk_v + q, n_v + 1);
            } else {
                (risk_o, n_o) = (risk_o + q, n_o + 1);
            }
        }
        let qd: Vec<f32> = oqt
            .iter()
            .zip(&oqr)
            .map(|(t, r)| suppressed(*t as f64, *r as f64, cfg.suppress_tau, cfg.suppress_rho) as f32)
            .collect();
        let qd = t2(qd, n_max);
        let q_risk_detached = out.q_risk.clone().detach();
        let neg = (mask.clone() - 1.0).mul_scalar(1e9);
        let logp_task = log_softmax(out.task_logits + neg.clone(), 1);
        let logp_recov = log_softmax(out.recov_logits + neg, 1);
        let p_task = logp_task.clone().exp() * mask.clone();
        let p_recov = logp_recov.clone().exp() * mask.clone();
        let alpha_t = self.log_alpha_task.exp();
        let alpha_r = self.log_alpha_recov.exp();
        let loss_pi_task = (p_task.clone() * (logp_task.clone().mul_scalar(alpha_t) - qd.div_scalar(r_max)))
            .sum()
            .div_scalar(b as f64);
        let loss_pi_recov = (p_recov.clone() * (logp_recov.clone().mul_scalar(alpha_r) + q_risk_detached))
            .sum()
            .div_scalar(b as f64);
        let total = loss_task.clone() + loss_risk.clone() + loss_pi_task.clone() + loss_pi_recov.clone();
        let stats_task = scalar(loss_task.detach())?;
        let stats_risk = scalar(loss_risk.detach())?;
        let stats_pt = scalar(loss_pi_task.detach())?;
        let stats_pr = scalar(loss_pi_recov.detach())?;
        if !(stats_task.is_finite() && stats_risk.is_finite() && stats_pt.is_finite() && stats_pr.is_finite()) {
            return Err(LearnError::NonFiniteLoss {
                step: self.updates as usize,
            });
        }
        // Entropies and the temperature updates.
        let ent = |logp: Tensor<2>, p: Tensor<2>| -> Result<Vec<f32>, LearnError> {
            values((p * logp.clamp_min(-1e4)).sum_dim(1).neg())
        };
        let h_task = ent(logp_task.detach(), p_task.detach())?;
        let h_recov = ent(logp_recov.detach(), p_recov.detach())?;
        let mut gap_t = 0.0;
        let mut gap_r = 0.0;
        for (r, row) in rows.iter().enumerate() {
            let target = cfg.target_entropy_ratio * (row.candidates().max(1) as f64).ln();
            gap_t += h_task[r] as f64 - target;
            gap_r += h_recov[r] as f64 - target;
        }
        gap_t /= b as f64;
        gap_r /= b as f64;
        // dJ/dlog(alpha) = alpha * (H - H_target): too random -> cooler.
        // The step on log(alpha) drops the factor alpha so small
        // temperatures still move.
        self.log_alpha_task = (self.log_alpha_task - cfg.alpha_lr * gap_t).clamp(-12.0, 3.0);
        self.log_alpha_recov = (self.log_alpha_recov - cfg.alpha_lr * gap_r).clamp(-12.0, 3.0);

        let grads = GradientsParams::from_grads(total.backward(), &self.online);
        let online = std::mem::replace(&mut self.online, cfg.net().init(0, d));
        self.online = optim.step(cfg.lr, online, grads);
        let target = std::mem::replace(&mut self.target, cfg.net().init(0, &inner));
        self.target = polyak(target, &self.online.valid(), cfg.polyak);
        self.updates += 1;
        self.update_secs += started.elapsed().as_secs_f64();
        Ok(UpdateStats {
            task: stats_task,
            risk: stats_risk,
            pi_task: stats_pt,
            pi_recov: stats_pr,
            entropy_task: h_task.iter().map(|v| *v as f64).sum::<f64>() / b as f64,
            entropy_recov: h_recov.iter().map(|v| *v as f64).sum::<f64>() / b as f64,
            risk_violations: if n_v > 0 { risk_v / n_v as f64 } else { f64::NAN },
            risk_others: risk_o / n_o.max(1) as f64,
        })
    }
}
