//! Open-loop quality of a BC model on a dataset: the best mode's ADE and
//! FDE, the miss rate (best FDE above `MISS_THRESHOLD`) and the top-1 ADE.

use super::{config::*, data::*};
use crate::bc::model::{BcModel, BcModelConfig, BcRows, EncodedBatch};
use crate::encoding::Encoded;
use crate::error::LearnError;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Open-loop quality on a dataset.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopMetrics {
    pub examples: usize,
    /// Mean over examples of the best mode's ADE, m.
    pub min_ade: f64,
    /// Mean over examples of the best mode's FDE, m.
    pub min_fde: f64,
    /// Fraction of examples whose best FDE exceeds `MISS_THRESHOLD`.
    pub miss_rate: f64,
    /// Mean ADE of the most probable mode, m.
    pub top1_ade: f64,
}

/// Per-mode ADE and FDE of one example (`traj`: `M * T * 2`, `target`: `T * 2`).
pub(crate) fn mode_errors(traj: &[f32], target: &[f32], modes: usize, horizon: usize) -> Vec<(f64, f64)> {
    (0..modes)
        .map(|m| {
            let mut ade = 0.0;
            let mut fde = 0.0;
            for k in 0..horizon {
                let p = &traj[(m * horizon + k) * 2..(m * horizon + k) * 2 + 2];
                let q = &target[k * 2..k * 2 + 2];
                let d = ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64);
                ade += d;
                fde = d;
            }
            (ade / horizon as f64, fde)
        })
        .collect()
}

pub(crate) fn tensor_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, LearnError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| LearnError::Tensor(format!("{e:?}")))
}

/// Open-loop metrics of `model` over `data` (through its fused inference
/// form, whose outputs are its `forward`'s, bit for bit).
pub fn evaluate(model: &BcModel, cfg: &BcModelConfig, data: &Dataset) -> Result<OpenLoopMetrics, LearnError> {
    let (m, t) = (cfg.modes, cfg.horizon);
    let fused = model.fused();
    let mut sum = OpenLoopMetrics::default();
    for chunk in (0..data.len()).collect::<Vec<_>>().chunks(256) {
        let refs: Vec<&Encoded> = chunk.iter().map(|&i| &data.examples[i]).collect();
        let BcRows { traj, logits } = fused.forward(&EncodedBatch::new(&cfg.encoder, &refs));
        for (r, &i) in chunk.iter().enumerate() {
            let errs = mode_errors(&traj[r * m * t * 2..(r + 1) * m * t * 2], &data.targets[i], m, t);
            let best = errs
                .iter()
                .copied()
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((f64::NAN, f64::NAN));
            let min_fde = errs.iter().map(|e| e.1).fold(f64::INFINITY, f64::min);
            let top = argmax(&logits[r * m..(r + 1) * m]);
            sum.examples += 1;
            sum.min_ade += best.0;
            sum.min_fde += min_fde;
            sum.miss_rate += f64::from(u8::from(min_fde > MISS_THRESHOLD));
            sum.top1_ade += errs[top].0;
        }
    }
    let n = sum.examples.max(1) as f64;
    Ok(OpenLoopMetrics {
        examples: sum.examples,
        min_ade: sum.min_ade / n,
        min_fde: sum.min_fde / n,
        miss_rate: sum.miss_rate / n,
        top1_ade: sum.top1_ade / n,
    })
}

/// Index of the largest finite value (the first on ties; 0 when none).
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if x.is_finite() && (!v[best].is_finite() || *x > v[best]) {
            best = i;
        }
    }
    best
}
