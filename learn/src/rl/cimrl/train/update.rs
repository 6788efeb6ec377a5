//! One gradient update on a batch of whole episodes: the batch tensors,
//! the target network's values and the Tree Backup targets, the critic and
//! policy losses, the temperature steps, Adam and the Polyak step.
//!
//! `update_shards` > 1 splits the batch into that many groups of whole
//! episodes: each group runs its target pass, forward, losses and
//! backward on its own (on its own core when there is one), with the
//! whole batch's normalizers, so the summed gradients are those of the
//! whole-batch loss up to float summation order; Adam then takes one
//! step. The groups are fixed by the batch, never by the thread count, so
//! the bytes do not depend on the pool size. With 1 (the default) the
//! update is the single pass it always was, byte for byte.

use super::super::model::CimrlNet;
use super::{StoredEpisode, StoredStep, Trainer};
use crate::LearnError;
use crate::bc::model::{BcInput, EncodedBatch};
use crate::encoding::Encoded;
use crate::rl::cimrl::{CimrlConfig, RiskData, candidate_tensor};
use crate::rl::nn::{polyak, scalar, values};
use crate::rl::targets::{Acting, StepValues, episode_targets, suppressed, target_rows};
use burn::optim::{GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use rayon::prelude::*;
use std::time::Instant;

/// Losses of one update, for the curve.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateStats {
    pub task: f64,
    pub risk: f64,
    pub pi_task: f64,
    pub pi_recov: f64,
    /// The imitation term (mean cross-entropy of pi_task to the labels,
    /// before `imitation_weight`); 0 when the weight is 0.
    pub imitation: f64,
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
        let b = rows.len();
        let weights = loss_weights(episodes, &cfg);
        let norms = Norms {
            rows: b as f64,
            task: weights.task.iter().sum::<f32>().max(1.0) as f64,
            risk: weights.risk.iter().sum::<f32>().max(1.0) as f64,
            alpha_task: self.log_alpha_task.exp(),
            alpha_recov: self.log_alpha_recov.exp(),
            labelled: rows.iter().filter(|r| r.label.is_some()).count().max(1) as f64,
        };
        let groups = episode_groups(episodes.len(), cfg.update_shards);
        let d = &self.device;
        let (shards, grads) = if groups.len() <= 1 {
            // The target network's pass (for the targets) and the online
            // forward with gradients are independent: on two cores they
            // run side by side, the target pass in a one-thread pool of its
            // own (`pools::in_group`) so its matmuls do not split across
            // the online pass's core. Each is the same computation on its
            // own thread as it would be alone, so the bytes do not depend
            // on the pool size.
            let (target, online) = rayon::join(
                || crate::pools::in_group(1, || target_values(&self.target, &rows, &cfg)),
                || {
                    let ob = batch_tensors(&rows, &cfg, d);
                    let out = online_forward(&self.online, &ob, &cfg);
                    (ob, out)
                },
            );
            let (total, shard) = shard_objective(episodes, &rows, &target?, online, &weights, 0, &norms, &cfg, d)?;
            let grads = GradientsParams::from_grads(total.backward(), &self.online);
            (vec![shard], grads)
        } else {
            let online = &self.online;
            let target_net = &self.target;
            let (cfg_ref, weights_ref, norms_ref) = (&cfg, &weights, &norms);
            let run = |g: &std::ops::Range<usize>| -> Result<(ShardResult, GradientsParams), LearnError> {
                let eps = &episodes[g.clone()];
                let first_row: usize = episodes[..g.start].iter().map(|e| e.steps.len()).sum();
                let rows: Vec<&StoredStep> = eps.iter().flat_map(|e| e.steps.iter()).collect();
                // Its own autodiff graph (new leaves, same parameter ids),
                // so the groups' backward passes do not share one graph.
                let net = online.clone().fork(d);
                let target = target_values(target_net, &rows, cfg_ref)?;
                let ob = batch_tensors(&rows, cfg_ref, d);
                let out = online_forward(&net, &ob, cfg_ref);
                let (total, shard) = shard_objective(
                    eps,
                    &rows,
                    &target,
                    (ob, out),
                    weights_ref,
                    first_row,
                    norms_ref,
                    cfg_ref,
                    d,
                )?;
                let grads = GradientsParams::from_grads(total.backward(), &net);
                Ok((shard, grads))
            };
            let parts: Vec<Result<(ShardResult, GradientsParams), LearnError>> = groups
                .par_iter()
                .enumerate()
                .map(|(k, g)| crate::pools::in_group(k, || run(g)))
                .collect();
            let mut acc = GradientsAccumulator::<CimrlNet>::new();
            let mut shards = Vec::with_capacity(parts.len());
            for part in parts {
                let (shard, grads) = part?;
                acc.accumulate(&self.online, grads);
                shards.push(shard);
            }
            (shards, acc.grads())
        };
        let mut sum = ShardResult::default();
        for s in &shards {
            sum.task += s.task;
            sum.risk += s.risk;
            sum.pi_task += s.pi_task;
            sum.pi_recov += s.pi_recov;
            sum.imitation += s.imitation;
            sum.risk_v += s.risk_v;
            sum.n_v += s.n_v;
            sum.risk_o += s.risk_o;
            sum.n_o += s.n_o;
        }
        if !(sum.task.is_finite() && sum.risk.is_finite() && sum.pi_task.is_finite() && sum.pi_recov.is_finite()) {
            return Err(LearnError::NonFiniteLoss {
                step: self.updates as usize,
            });
        }
        let h_task: Vec<f32> = shards.iter().flat_map(|s| s.h_task.iter().copied()).collect();
        let h_recov: Vec<f32> = shards.iter().flat_map(|s| s.h_recov.iter().copied()).collect();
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

        // The networks are taken by value; what stands in their place
        // meanwhile is a clone (shared buffers, dropped at once), not a
        // freshly initialised network (drawing its weights was 4% of an
        // update).
        let stand_in = self.online.clone();
        let online = std::mem::replace(&mut self.online, stand_in);
        self.online = optim.step(cfg.lr, online, grads);
        let stand_in = self.target.clone();
        let target = std::mem::replace(&mut self.target, stand_in);
        self.target = polyak(target, &self.online.valid(), cfg.polyak);
        self.updates += 1;
        self.update_secs += started.elapsed().as_secs_f64();
        Ok(UpdateStats {
            task: sum.task,
            risk: sum.risk,
            pi_task: sum.pi_task,
            pi_recov: sum.pi_recov,
            imitation: sum.imitation,
            entropy_task: h_task.iter().map(|v| *v as f64).sum::<f64>() / b as f64,
            entropy_recov: h_recov.iter().map(|v| *v as f64).sum::<f64>() / b as f64,
            risk_violations: if sum.n_v > 0 {
                sum.risk_v / sum.n_v as f64
            } else {
                f64::NAN
            },
            risk_others: sum.risk_o / sum.n_o.max(1) as f64,
        })
    }
}

/// The online network's outputs on a batch, with the imitation logits
/// (`CimrlNet::forward_imitation`) when the imitation term is on.
fn online_forward(
    net: &CimrlNet,
    ob: &Batch,
    cfg: &CimrlConfig,
) -> (crate::rl::cimrl::model::CimrlOutput, Option<Tensor<2>>) {
    if cfg.imitation_weight > 0.0 {
        let (out, im) = net.forward_imitation(&ob.state, ob.cands.clone());
        (out, Some(im))
    } else {
        (net.forward(&ob.state, ob.cands.clone()), None)
    }
}

/// `shards` contiguous groups of whole episodes out of `n`, as equal in
/// episode count as they can be (empty groups left out).
fn episode_groups(n: usize, shards: usize) -> Vec<std::ops::Range<usize>> {
    let s = shards.clamp(1, n.max(1));
    (0..s)
        .map(|k| k * n / s..(k + 1) * n / s)
        .filter(|r| !r.is_empty())
        .collect()
}

/// The target network's four outputs per (row, candidate slot).
struct TargetValues {
    q_task: Vec<f32>,
    q_risk: Vec<f32>,
    task_logits: Vec<f32>,
    recov_logits: Vec<f32>,
    n_max: usize,
}

fn target_values(target: &CimrlNet, rows: &[&StoredStep], cfg: &CimrlConfig) -> Result<TargetValues, LearnError> {
    let refs: Vec<&Encoded> = rows.iter().map(|r| &r.state).collect();
    let state = EncodedBatch::new(&cfg.encoder, &refs);
    let frefs: Vec<&[f32]> = rows.iter().map(|r| r.features.as_slice()).collect();
    // The fused form: the target network's outputs of `forward` on every
    // real candidate, bit for bit, without its per-op tensors or padding.
    let (out, n_max) = target.fused().forward(&state, &frefs);
    Ok(TargetValues {
        q_task: values(out.q_task)?,
        q_risk: values(out.q_risk)?,
        task_logits: values(out.task_logits)?,
        recov_logits: values(out.recov_logits)?,
        n_max,
    })
}

/// Per-row loss weights of the whole batch. They depend on the stored
/// transitions only, not on any network; the bootstrap row of a
/// time-limited episode has no target and weighs 0 in both critic losses.
struct LossWeights {
    task: Vec<f32>,
    risk: Vec<f32>,
}

fn loss_weights(episodes: &[&StoredEpisode], cfg: &CimrlConfig) -> LossWeights {
    let mut w = LossWeights {
        task: Vec::new(),
        risk: Vec::new(),
    };
    for e in episodes {
        let targets = target_rows(e.steps.len(), e.end);
        for (k, s) in e.steps.iter().enumerate() {
            let has_target = (k < targets) as u8 as f32;
            let weight = if s.cost > 0.0 { cfg.violation_weight as f32 } else { 1.0 };
            let risk = weight
                * match cfg.risk_data {
                    RiskData::All => 1.0,
                    RiskData::Recovery => (s.acting == Acting::Recovery) as u8 as f32,
                };
            w.task.push(has_target * (s.acting == Acting::Task) as u8 as f32);
            w.risk.push(has_target * risk);
        }
    }
    w
}

/// The whole batch's normalizers and temperatures, shared by every group.
struct Norms {
    rows: f64,
    task: f64,
    risk: f64,
    alpha_task: f64,
    alpha_recov: f64,
    /// Rows with an imitation label (at least 1).
    labelled: f64,
}

/// One group's objective and what the update reports of it.
#[derive(Default)]
struct ShardResult {
    task: f64,
    risk: f64,
    pi_task: f64,
    pi_recov: f64,
    imitation: f64,
    h_task: Vec<f32>,
    h_recov: Vec<f32>,
    risk_v: f64,
    n_v: usize,
    risk_o: f64,
    n_o: usize,
}

/// The losses of the rows of `episodes` (batch rows `first_row..`), from
/// the target values `tv` and the online outputs, over the whole batch's
/// normalizers: the groups' objectives sum to the whole batch's.
#[allow(clippy::too_many_arguments)]
fn shard_objective(
    episodes: &[&StoredEpisode],
    rows: &[&StoredStep],
    tv: &TargetValues,
    (ob, (out, imitation_logits)): (Batch, (crate::rl::cimrl::model::CimrlOutput, Option<Tensor<2>>)),
    weights: &LossWeights,
    first_row: usize,
    norms: &Norms,
    cfg: &CimrlConfig,
    d: &Device,
) -> Result<(Tensor<1>, ShardResult), LearnError> {
    let n_max = ob.n_max;
    let tn = tv.n_max;
    let b = rows.len();
    let mut g_task = vec![0f32; b];
    let mut g_risk = vec![0f32; b];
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
                let row = |v: &[f32]| v[r * tn..r * tn + n].iter().map(|x| *x as f64).collect::<Vec<f64>>();
                StepValues {
                    q_task: row(&tv.q_task),
                    q_risk: row(&tv.q_risk),
                    task_logits: row(&tv.task_logits),
                    recov_logits: row(&tv.recov_logits),
                    action: s.action,
                    reward: s.reward as f64,
                    cost: s.cost as f64,
                }
            })
            .collect();
        let g = episode_targets(&steps, e.end, &backup);
        for (k, (gt, gr)) in g.iter().enumerate() {
            g_task[r0 + k] = *gt as f32;
            g_risk[r0 + k] = *gr as f32;
        }
        r0 += e.steps.len();
    }
    let w_task = weights.task[first_row..first_row + b].to_vec();
    let w_risk = weights.risk[first_row..first_row + b].to_vec();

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
    let task_err = (q_sel - t2(g_task, 1)).div_scalar(r_max);
    let loss_task = (task_err.clone() * task_err * t2(w_task, 1))
        .sum()
        .div_scalar(norms.task);
    let risk_err = risk_sel - t2(g_risk, 1);
    let loss_risk = (risk_err.clone() * risk_err * t2(w_risk, 1))
        .sum()
        .div_scalar(norms.risk);

    // Policy targets from the online critics, detached.
    let oqt = values(out.q_task.clone().detach())?;
    let oqr = values(out.q_risk.clone().detach())?;
    // How the risk critic separates the taken actions that violated
    // from the rest (a learning-curve diagnostic).
    let (mut risk_v, mut n_v, mut risk_o, mut n_o) = (0.0, 0usize, 0.0, 0usize);
    for (r, s) in rows.iter().enumerate() {
        let q = oqr[r * n_max + s.action] as f64;
        if s.cost > 0.0 {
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
    let logp_recov = log_softmax(out.recov_logits + neg.clone(), 1);
    let p_task = logp_task.clone().exp() * mask.clone();
    let p_recov = logp_recov.clone().exp() * mask.clone();
    let loss_pi_task = (p_task.clone() * (logp_task.clone().mul_scalar(norms.alpha_task) - qd.div_scalar(r_max)))
        .sum()
        .div_scalar(norms.rows);
    let loss_pi_recov = (p_recov.clone() * (logp_recov.clone().mul_scalar(norms.alpha_recov) + q_risk_detached))
        .sum()
        .div_scalar(norms.rows);
    let mut total = loss_task.clone() + loss_risk.clone() + loss_pi_task.clone() + loss_pi_recov.clone();
    // The imitation term (`CimrlConfig::imitation_weight`): -log pi_task
    // of each labelled row's label, over the whole batch's labelled rows.
    let mut imitation = 0.0;
    if let Some(logits) = imitation_logits {
        let logp_im = log_softmax(logits + neg.clone(), 1);
        let mut label_hot = vec![0f32; b * n_max];
        for (r, s) in rows.iter().enumerate() {
            if let Some(l) = s.label {
                label_hot[r * n_max + l] = 1.0;
            }
        }
        let loss_imitation = (logp_im * t2(label_hot, n_max)).sum().neg().div_scalar(norms.labelled);
        imitation = scalar(loss_imitation.clone().detach())?;
        total = total + loss_imitation.mul_scalar(cfg.imitation_weight);
    }
    let ent = |logp: Tensor<2>, p: Tensor<2>| -> Result<Vec<f32>, LearnError> {
        values((p * logp.clamp_min(-1e4)).sum_dim(1).neg())
    };
    let result = ShardResult {
        task: scalar(loss_task.detach())?,
        risk: scalar(loss_risk.detach())?,
        pi_task: scalar(loss_pi_task.detach())?,
        pi_recov: scalar(loss_pi_recov.detach())?,
        imitation,
        h_task: ent(logp_task.detach(), p_task.detach())?,
        h_recov: ent(logp_recov.detach(), p_recov.detach())?,
        risk_v,
        n_v,
        risk_o,
        n_o,
    };
    Ok((total, result))
}
