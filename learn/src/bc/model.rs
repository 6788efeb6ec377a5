//! The BC network (the paper's MTR role, much smaller): PointNet-style
//! encoders for the object set and the map-chunk set (a shared two-layer
//! MLP per element, then a masked max-pool, so the result does not depend
//! on the order of the elements), an MLP for the ego's own features, fused
//! into M trajectory modes of T steps plus one logit per mode. Each mode is
//! a residual over the constant-velocity prior (the ego's current
//! velocity times t), which makes the untrained net already sensible.
//! Weights are initialised from `harness_core::rng` (no burn RNG, no
//! random parameter ids) so a seed fixes the checkpoint bytes.
//!
//! # Shapes
//! Inputs (`BcInput`), batch `B`, sizes from `EncoderConfig`:
//! - `ego`: `[B, EGO_DIM]`
//! - `agents`: `[B, K, AGENT_DIM]`, `agent_mask`: `[B, K, 1]`
//! - `map`: `[B, L, MAP_DIM]`, `map_mask`: `[B, L, 1]`
//! - `cv`: `[B, 2]` (m/s, ego frame)
//!
//! Outputs (`BcOutput`): `traj` `[B, M, T, 2]` (x, y in m, ego frame, step
//! k at (k + 1) * 0.1 s) and `logits` `[B, M]`.

use crate::encoding::{Encoded, EncoderConfig};
use crate::infer::{Dense, SceneSets};
use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;
use harness_core::rng::rng_from_seed;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Network sizes (part of every checkpoint key).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcModelConfig {
    pub encoder: EncoderConfig,
    /// Width of every hidden layer.
    pub hidden: usize,
    /// Trajectory modes M.
    pub modes: usize,
    /// Steps per mode T (0.1 s each).
    pub horizon: usize,
    /// Scale of the decoder's residual, m.
    pub residual_scale: f64,
}

impl Default for BcModelConfig {
    fn default() -> Self {
        Self {
            encoder: EncoderConfig::default(),
            hidden: 128,
            modes: 6,
            horizon: 30,
            residual_scale: 4.0,
        }
    }
}

impl BcModelConfig {
    pub fn validate(&self) -> Result<(), crate::error::ConfigError> {
        use crate::error::ConfigError::Rule;
        self.encoder.validate()?;
        if !(8..=1024).contains(&self.hidden) {
            return Err(Rule("model.hidden must be in 8..=1024"));
        }
        if !(1..=64).contains(&self.modes) || !(1..=200).contains(&self.horizon) {
            return Err(Rule("model.modes must be in 1..=64 and model.horizon in 1..=200"));
        }
        if !(self.residual_scale.is_finite() && self.residual_scale > 0.0) {
            return Err(Rule("model.residual_scale must be > 0"));
        }
        Ok(())
    }

    /// A freshly initialised model (weights from `seed`).
    pub fn init(&self, seed: u64, device: &Device) -> BcModel {
        let mut init = Init {
            rng: rng_from_seed(seed),
            next_id: 1,
            device: device.clone(),
        };
        let e = &self.encoder;
        let h = self.hidden;
        BcModel {
            ego1: init.linear(e.ego_dim(), h),
            ego2: init.linear(h, h),
            agent1: init.linear(e.agent_dim(), h),
            agent2: init.linear(h, h),
            map1: init.linear(e.map_dim(), h),
            map2: init.linear(h, h),
            fuse1: init.linear(3 * h, 2 * h),
            fuse2: init.linear(2 * h, 2 * h),
            head: init.linear(2 * h, self.modes * (self.horizon * 2 + 1)),
            modes: self.modes,
            horizon: self.horizon,
            residual_scale: self.residual_scale,
        }
    }
}

/// Deterministic weight initialisation from our RNG (shared with the RL
/// networks).
pub(crate) struct Init {
    pub(crate) rng: harness_core::rng::HarnessRng,
    pub(crate) next_id: u64,
    pub(crate) device: Device,
}

impl Init {
    pub(crate) fn new(seed: u64, device: &Device) -> Self {
        Self {
            rng: rng_from_seed(seed),
            next_id: 1,
            device: device.clone(),
        }
    }

    fn uniform(&mut self) -> f32 {
        ((self.rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    pub(crate) fn param<const D: usize>(&mut self, data: TensorData) -> Param<Tensor<D>> {
        let mut p = Param::from_tensor(Tensor::from_data(data, &self.device));
        p.id = ParamId::from(self.next_id);
        self.next_id += 1;
        p
    }

    /// `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` weights, zero bias (as burn's
    /// default, but drawn from our RNG).
    pub(crate) fn linear(&mut self, d_in: usize, d_out: usize) -> Linear {
        let k = 1.0 / (d_in as f32).sqrt();
        let w: Vec<f32> = (0..d_in * d_out).map(|_| self.uniform() * k).collect();
        Linear {
            weight: self.param(TensorData::new(w, [d_in, d_out])),
            bias: Some(self.param(TensorData::new(vec![0.0f32; d_out], [d_out]))),
        }
    }
}

/// The network.
#[derive(Module, Debug)]
pub struct BcModel {
    ego1: Linear,
    ego2: Linear,
    agent1: Linear,
    agent2: Linear,
    map1: Linear,
    map2: Linear,
    fuse1: Linear,
    fuse2: Linear,
    head: Linear,
    modes: usize,
    horizon: usize,
    residual_scale: f64,
}

/// A batch of encoded decisions as tensors (see `# Shapes`).
#[derive(Clone, Debug)]
pub struct BcInput {
    pub ego: Tensor<2>,
    pub agents: Tensor<3>,
    pub agent_mask: Tensor<3>,
    pub map: Tensor<3>,
    pub map_mask: Tensor<3>,
    pub cv: Tensor<2>,
}

/// A batch of encoded decisions as row-major host arrays, the object and
/// map-chunk sets cut after the batch's last real element (at least one
/// row): the rows dropped are padding in every element of the batch, whose
/// masked outputs are 0, and the max-pool over non-negative ReLU outputs
/// is the same with or without them. `BcInput` is these arrays as
/// tensors; the fused inference passes (`crate::infer`) read them as they
/// are.
#[derive(Clone, Debug)]
pub struct EncodedBatch {
    pub b: usize,
    /// Object rows kept per decision (`K' <= K`).
    pub k: usize,
    /// Map-chunk rows kept per decision (`L' <= L`).
    pub l: usize,
    pub ego: Vec<f32>,
    pub agents: Vec<f32>,
    pub agent_mask: Vec<f32>,
    pub map: Vec<f32>,
    pub map_mask: Vec<f32>,
    pub cv: Vec<f32>,
}

impl EncodedBatch {
    pub fn new(cfg: &EncoderConfig, batch: &[&Encoded]) -> Self {
        let used = |mask: fn(&Encoded) -> &[f32], cap: usize| -> usize {
            batch
                .iter()
                .map(|e| mask(e).iter().rposition(|m| *m != 0.0).map_or(0, |i| i + 1))
                .max()
                .unwrap_or(0)
                .clamp(1, cap.max(1))
        };
        let k = used(|e| &e.agent_mask, cfg.max_agents);
        let l = used(|e| &e.map_mask, cfg.max_polylines);
        let cat = |part: fn(&Encoded) -> &[f32], rows: usize, width: usize| -> Vec<f32> {
            let n = rows * width;
            let mut v = Vec::with_capacity(batch.len() * n);
            for e in batch {
                v.extend_from_slice(&part(e)[..n]);
            }
            v
        };
        Self {
            b: batch.len(),
            k,
            l,
            ego: cat(|e| &e.ego, 1, cfg.ego_dim()),
            agents: cat(|e| &e.agents, k, cfg.agent_dim()),
            agent_mask: cat(|e| &e.agent_mask, k, 1),
            map: cat(|e| &e.map, l, cfg.map_dim()),
            map_mask: cat(|e| &e.map_mask, l, 1),
            cv: cat(|e| &e.cv, 1, 2),
        }
    }
}

impl BcInput {
    /// Stacks encodings into the batch tensors (shapes `[B, K', _]` and
    /// `[B, L', _]`, see `EncodedBatch`).
    pub fn from_encoded(cfg: &EncoderConfig, batch: &[&Encoded], device: &Device) -> Self {
        let e = EncodedBatch::new(cfg, batch);
        let b = e.b;
        let t2 = |v: Vec<f32>, d: usize| Tensor::<2>::from_data(TensorData::new(v, [b, d]), device);
        let t3 = |v: Vec<f32>, n: usize, d: usize| Tensor::<3>::from_data(TensorData::new(v, [b, n, d]), device);
        Self {
            ego: t2(e.ego, cfg.ego_dim()),
            agents: t3(e.agents, e.k, cfg.agent_dim()),
            agent_mask: t3(e.agent_mask, e.k, 1),
            map: t3(e.map, e.l, cfg.map_dim()),
            map_mask: t3(e.map_mask, e.l, 1),
            cv: t2(e.cv, 2),
        }
    }
}

/// The network's output (see `# Shapes`).
#[derive(Clone, Debug)]
pub struct BcOutput {
    pub traj: Tensor<4>,
    pub logits: Tensor<2>,
}

impl BcModel {
    pub fn modes(&self) -> usize {
        self.modes
    }

    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Shared MLP per element, zeroed where masked, max over elements.
    /// ReLU outputs are >= 0, so zeroed padding never wins the max and an
    /// empty set pools to 0. `[B, N, D]`, `[B, N, 1]` -> `[B, H]`.
    fn pool(l1: &Linear, l2: &Linear, x: Tensor<3>, mask: Tensor<3>) -> Tensor<2> {
        let h = relu(l2.forward(relu(l1.forward(x)))) * mask;
        let [b, _, d] = h.dims();
        h.max_dim(1).reshape([b, d])
    }

    pub fn forward(&self, input: BcInput) -> BcOutput {
        let [b, _] = input.ego.dims();
        let (m, t) = (self.modes, self.horizon);
        let ego = relu(self.ego2.forward(relu(self.ego1.forward(input.ego))));
        let agents = Self::pool(&self.agent1, &self.agent2, input.agents, input.agent_mask);
        let map = Self::pool(&self.map1, &self.map2, input.map, input.map_mask);
        let x = Tensor::cat(vec![ego, agents, map], 1);
        let x = relu(self.fuse2.forward(relu(self.fuse1.forward(x))));
        let out = self.head.forward(x);
        let device = out.device();
        let traj = out
            .clone()
            .slice([0..b, 0..m * t * 2])
            .reshape([b, m, t, 2])
            .mul_scalar(self.residual_scale);
        let logits = out.slice([0..b, m * t * 2..m * (t * 2 + 1)]);
        let times: Vec<f32> = (1..=t).map(|k| k as f32 * harness_core::DT as f32).collect();
        let times = Tensor::<4>::from_data(TensorData::new(times, [1, 1, t, 1]), &device);
        let prior = input.cv.reshape([b, 1, 1, 2]) * times;
        BcOutput {
            traj: traj + prior,
            logits,
        }
    }
}

/// The network's output for a batch as host arrays: `traj` is `B x (M * T
/// * 2)` (mode-major, then step, then x/y), `logits` is `B x M`.
#[derive(Clone, Debug)]
pub struct BcRows {
    pub traj: Vec<f32>,
    pub logits: Vec<f32>,
}

/// `BcModel::forward` for inference (`crate::infer`): the same outputs,
/// bit for bit, without burn tensors.
#[derive(Clone, Debug)]
pub struct FusedBc {
    sets: SceneSets,
    fuse1: Dense,
    fuse2: Dense,
    head: Dense,
    modes: usize,
    horizon: usize,
    residual_scale: f32,
}

impl BcModel {
    /// The weights as they are now, in the fused inference form.
    pub fn fused(&self) -> FusedBc {
        FusedBc {
            sets: SceneSets::new(
                (&self.ego1, &self.ego2),
                (&self.agent1, &self.agent2),
                (&self.map1, &self.map2),
            ),
            fuse1: Dense::new(&self.fuse1),
            fuse2: Dense::new(&self.fuse2),
            head: Dense::new(&self.head),
            modes: self.modes,
            horizon: self.horizon,
            residual_scale: self.residual_scale as f32,
        }
    }
}

impl FusedBc {
    pub fn forward(&self, e: &EncodedBatch) -> BcRows {
        let b = e.b;
        let x = self.fuse1.forward(&self.sets.forward(e), b, true);
        let x = self.fuse2.forward(&x, b, true);
        let out = self.head.forward(&x, b, false);
        let (m, t) = (self.modes, self.horizon);
        let width = m * (2 * t + 1);
        let times: Vec<f32> = (1..=t).map(|k| k as f32 * harness_core::DT as f32).collect();
        let mut traj = Vec::with_capacity(b * m * t * 2);
        let mut logits = Vec::with_capacity(b * m);
        for r in 0..b {
            let row = &out[r * width..(r + 1) * width];
            for (j, v) in row[..m * t * 2].iter().enumerate() {
                let prior = e.cv[r * 2 + j % 2] * times[(j / 2) % t];
                traj.push(*v * self.residual_scale + prior);
            }
            logits.extend_from_slice(&row[m * t * 2..]);
        }
        BcRows { traj, logits }
    }
}

#[cfg(test)]
mod fused_tests {
    use super::*;
    use crate::encoding::encode_observation;
    use harness_core::{SceneGeometry, SimConfig, Simulation};
    use harness_scenarios::{ProceduralParams, generate_scene};

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
    }

    #[test]
    fn the_fused_forward_is_the_burn_forward_bit_for_bit() {
        let cfg = BcModelConfig::default();
        let model = cfg.init(7, &Device::flex());
        let fused = model.fused();
        let scenes: Vec<_> = (0..9)
            .map(|k| generate_scene(&ProceduralParams::default(), 3, k))
            .collect();
        let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
        let mut sims: Vec<Simulation> = scenes
            .iter()
            .zip(&geos)
            .map(|(s, g)| Simulation::new(s, g, SimConfig::default()))
            .collect();
        for s in &mut sims {
            for _ in 0..12 {
                s.apply(&harness_core::Action::Bicycle(harness_core::BicycleAction::default()));
            }
        }
        let enc: Vec<Encoded> = sims
            .iter()
            .map(|s| encode_observation(&cfg.encoder, &s.observation()))
            .collect();
        for batch in [1usize, 2, 5, 9] {
            let refs: Vec<&Encoded> = enc[..batch].iter().collect();
            let out = model.forward(BcInput::from_encoded(&cfg.encoder, &refs, &Device::flex()));
            let [b, m, t, _] = out.traj.dims();
            let rows = fused.forward(&EncodedBatch::new(&cfg.encoder, &refs));
            assert_eq!(
                bits(&host(out.traj.reshape([b, m * t * 2]))),
                bits(&rows.traj),
                "batch {batch}"
            );
            assert_eq!(bits(&host(out.logits)), bits(&rows.logits), "batch {batch}");
        }
    }
}
