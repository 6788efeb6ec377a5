//! Pieces every RL network and trainer here shares: the state encoder
//! (the same PointNet-style set encoders as the BC network, over the
//! observation encoding of `crate::encoding`), Polyak averaging of target
//! networks, checkpoint bytes for any burn module, and the learning-curve
//! CSV. Kept apart from the algorithms so SAC and CIMRL see the state the
//! same way and save the same way.

use crate::LearnError;
use crate::bc::model::{BcInput, EncodedBatch, Init};
use crate::encoding::EncoderConfig;
use crate::infer::{Dense, SceneSets};
use burn::module::{ModuleMapper, ModuleVisitor, Param};
use burn::nn::Linear;
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::activation::relu;
use harness_core::fsio::{MAX_CHECKPOINT_BYTES, read_bounded};
use std::collections::VecDeque;

/// Set encoders for the ego, the objects and the map chunks, fused into
/// one state embedding `[B, H]`. Order-invariant over objects and chunks
/// (shared per-element MLP, masked max-pool).
#[derive(Module, Debug)]
pub struct StateEncoder {
    ego1: Linear,
    ego2: Linear,
    agent1: Linear,
    agent2: Linear,
    map1: Linear,
    map2: Linear,
    fuse: Linear,
}

impl StateEncoder {
    pub(crate) fn new(init: &mut Init, cfg: &EncoderConfig, hidden: usize) -> Self {
        Self {
            ego1: init.linear(cfg.ego_dim(), hidden),
            ego2: init.linear(hidden, hidden),
            agent1: init.linear(cfg.agent_dim(), hidden),
            agent2: init.linear(hidden, hidden),
            map1: init.linear(cfg.map_dim(), hidden),
            map2: init.linear(hidden, hidden),
            fuse: init.linear(3 * hidden, hidden),
        }
    }

    fn pool(l1: &Linear, l2: &Linear, x: Tensor<3>, mask: Tensor<3>) -> Tensor<2> {
        let h = relu(l2.forward(relu(l1.forward(x)))) * mask;
        let [b, _, d] = h.dims();
        h.max_dim(1).reshape([b, d])
    }

    pub fn forward(&self, input: &BcInput) -> Tensor<2> {
        let ego = relu(self.ego2.forward(relu(self.ego1.forward(input.ego.clone()))));
        let agents = Self::pool(
            &self.agent1,
            &self.agent2,
            input.agents.clone(),
            input.agent_mask.clone(),
        );
        let map = Self::pool(&self.map1, &self.map2, input.map.clone(), input.map_mask.clone());
        relu(self.fuse.forward(Tensor::cat(vec![ego, agents, map], 1)))
    }

    /// The weights as they are now, in the fused inference form.
    pub fn fused(&self) -> FusedState {
        FusedState {
            sets: SceneSets::new(
                (&self.ego1, &self.ego2),
                (&self.agent1, &self.agent2),
                (&self.map1, &self.map2),
            ),
            fuse: Dense::new(&self.fuse),
        }
    }
}

/// `StateEncoder::forward` for inference (`crate::infer`): the same
/// embedding, bit for bit, as `B x H` host rows.
#[derive(Clone, Debug)]
pub struct FusedState {
    sets: SceneSets,
    fuse: Dense,
}

impl FusedState {
    pub fn forward(&self, e: &EncodedBatch) -> Vec<f32> {
        self.fuse.forward(&self.sets.forward(e), e.b, true)
    }
}

/// The parameters of a module as flat f32 vectors, in visiting order.
struct Collect(VecDeque<TensorData>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push_back(param.val().into_data());
    }
}

/// Replaces each parameter by `(1 - tau) * own + tau * source`.
struct Blend {
    source: VecDeque<TensorData>,
    tau: f64,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(src) = self.source.pop_front() else {
            return param;
        };
        let tau = self.tau;
        param.map(|t| {
            let s = Tensor::<D>::from_data(src, &t.device());
            t.mul_scalar(1.0 - tau) + s.mul_scalar(tau)
        })
    }
}

/// Polyak update of a target network toward `online` (same architecture;
/// `online` may live on the autodiff device, values are copied).
pub fn polyak<M: Module>(target: M, online: &M, tau: f64) -> M {
    let mut c = Collect(VecDeque::new());
    online.visit(&mut c);
    target.map(&mut Blend { source: c.0, tau })
}

/// Any module as burnpack bytes.
pub fn module_bytes<M: Module>(m: &M) -> Result<Vec<u8>, LearnError> {
    let mut store = BurnpackStore::from_bytes(None);
    m.save_into(&mut store)
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    let bytes = store.get_bytes().map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(bytes.to_vec())
}

/// Loads burnpack bytes into `m` (same architecture).
pub fn load_module<M: Module>(mut m: M, bytes: Vec<u8>) -> Result<M, LearnError> {
    let mut store = BurnpackStore::from_bytes(Some(burn::tensor::Bytes::from_bytes_vec(bytes)));
    m.load_from(&mut store)
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    Ok(m)
}

/// The first value of a tensor as f64 (losses).
pub fn scalar<const D: usize>(t: Tensor<D>) -> Result<f64, LearnError> {
    let v = t
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| LearnError::Checkpoint(format!("reading a tensor: {e:?}")))?;
    Ok(v.first().copied().unwrap_or(f32::NAN) as f64)
}

/// A tensor's values as f32.
pub fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, LearnError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| LearnError::Checkpoint(format!("reading a tensor: {e:?}")))
}

/// A learning curve: a header and rows of numbers (None = not measured
/// at that point), written as CSV (and as PNG where a plotting backend is
/// available).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Curve {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Option<f64>>>,
}

impl Curve {
    pub fn new(columns: &[&str]) -> Self {
        Self {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row; non-finite values become missing.
    pub fn push(&mut self, row: Vec<f64>) {
        self.rows
            .push(row.into_iter().map(|v| v.is_finite().then_some(v)).collect());
    }

    /// The values of one column with their x (the first column).
    pub fn series(&self, column: &str) -> Vec<(f64, f64)> {
        let Some(c) = self.columns.iter().position(|n| n == column) else {
            return Vec::new();
        };
        self.rows
            .iter()
            .filter_map(|r| Some((r.first().copied().flatten()?, r.get(c).copied().flatten()?)))
            .collect()
    }

    /// Draws the named columns against the first as a PNG.
    pub fn write_png(&self, path: &std::path::Path, title: &str, columns: &[&str]) -> Result<(), LearnError> {
        let x = self.columns.first().map_or("iteration", |c| c.as_str());
        let chart = columns
            .iter()
            .map(|c| harness_plots::Series::new(*c, self.series(c)))
            .filter(|s| !s.points.is_empty())
            .fold(harness_plots::Chart::new(title, x, "value"), |chart, s| chart.series(s));
        harness_plots::write_png(path, &chart).map_err(|e| match e {
            harness_plots::PlotError::Io { path, source } => LearnError::Io { path, source },
            other => LearnError::Checkpoint(format!("learning curve plot: {other}")),
        })
    }

    pub fn csv(&self) -> String {
        let mut s = self.columns.join(",");
        s.push('\n');
        for r in &self.rows {
            let cells: Vec<String> = r
                .iter()
                .map(|v| v.map_or(String::new(), |v| format!("{v:.6}")))
                .collect();
            s.push_str(&cells.join(","));
            s.push('\n');
        }
        s
    }
}

/// The three files of a resumable RL checkpoint beside the final one
/// (`<stem>.partial.<net>.bpk`, `<stem>.partial.target.bpk`,
/// `<stem>.partial.json`), written atomically and read back together:
/// SAC and CIMRL keep their own metadata type, the file handling is here.
/// What `PartialFiles` writes as its metadata file.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PartialEnvelope<M> {
    meta: M,
    net_sha256: String,
    target_sha256: String,
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    harness_core::fsio::hex(&Sha256::digest(bytes))
}

pub struct PartialFiles {
    net: std::path::PathBuf,
    target: std::path::PathBuf,
    meta: std::path::PathBuf,
}

impl PartialFiles {
    /// The partial files of `final_path`; `net` names the online network's file.
    pub fn beside(final_path: &std::path::Path, net: &str) -> Self {
        let base = final_path.with_extension("").to_string_lossy().to_string();
        Self {
            net: format!("{base}.partial.{net}.bpk").into(),
            target: format!("{base}.partial.target.bpk").into(),
            meta: format!("{base}.partial.json").into(),
        }
    }

    pub fn save<A: Module, B: Module, M: serde::Serialize>(
        &self,
        net: &A,
        target: &B,
        meta: &M,
    ) -> Result<(), LearnError> {
        let (net, target) = (module_bytes(net)?, module_bytes(target)?);
        crate::bc::train::write_atomic(&self.net, &net)?;
        crate::bc::train::write_atomic(&self.target, &target)?;
        // The metadata, written last, carries the digests of both weight
        // files, so a damaged or edited partial is not resumed from.
        let json = serde_json::to_vec(&serde_json::json!({
            "meta": meta,
            "net_sha256": sha256_hex(&net),
            "target_sha256": sha256_hex(&target),
        }))
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
        crate::bc::train::write_atomic(&self.meta, &json)
    }

    /// `(net bytes, target bytes, metadata)` when all three files exist.
    pub fn load<M: serde::de::DeserializeOwned>(&self) -> Result<Option<(Vec<u8>, Vec<u8>, M)>, LearnError> {
        let (Ok(net), Ok(target), Ok(meta)) = (
            read_bounded(&self.net, MAX_CHECKPOINT_BYTES),
            read_bounded(&self.target, MAX_CHECKPOINT_BYTES),
            read_bounded(&self.meta, MAX_CHECKPOINT_BYTES),
        ) else {
            return Ok(None);
        };
        // A damaged partial is removed, and the caller trains from scratch
        // with a notice (`LearnError::DamagedPartial`).
        let bad = |why: String| {
            self.remove();
            LearnError::DamagedPartial(format!(
                "partial checkpoint {} {why}: removed, training from scratch",
                self.meta.display()
            ))
        };
        let wrapped: PartialEnvelope<M> =
            serde_json::from_slice(&meta).map_err(|e| bad(format!("does not parse: {e}")))?;
        if wrapped.net_sha256 != sha256_hex(&net) || wrapped.target_sha256 != sha256_hex(&target) {
            return Err(bad("does not match its weight files (damaged or edited)".into()));
        }
        Ok(Some((net, target, wrapped.meta)))
    }

    pub fn remove(&self) {
        for p in [&self.net, &self.target, &self.meta] {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// What a finished RL training (SAC or CIMRL) produced.
pub struct Trained<N> {
    /// On the inference device.
    pub net: N,
    pub curve: Curve,
    pub env_steps: u64,
    pub updates: u64,
    pub env_steps_per_second: f64,
    pub updates_per_second: f64,
    pub resumed_from: Option<usize>,
}

/// How a learning curve is drawn: the title and the columns plotted.
pub struct CurvePlot {
    pub title: &'static str,
    pub columns: &'static [&'static str],
}

impl<N: Module> Trained<N> {
    /// Writes the checkpoint at `path` and the learning curve beside it
    /// (`.curve.csv`, `.curve.png`), each atomically; returns the CSV path.
    pub fn write(&self, path: &std::path::Path, plot: &CurvePlot) -> Result<std::path::PathBuf, LearnError> {
        crate::bc::train::write_atomic(path, &module_bytes(&self.net)?)?;
        let csv = path.with_extension("curve.csv");
        crate::bc::train::write_atomic(&csv, self.curve.csv().as_bytes())?;
        self.curve
            .write_png(&path.with_extension("curve.png"), plot.title, plot.columns)?;
        Ok(csv)
    }

    /// The one stderr line after a training of `what` that took `secs`.
    pub fn summary(&self, what: &str, path: &std::path::Path, secs: f64, curve: &std::path::Path) -> String {
        format!(
            "{what}: trained {} in {secs:.0} s ({} env steps, {:.0} env steps/s; {} updates, {:.1} updates/s{}); curve {}",
            path.display(),
            self.env_steps,
            self.env_steps_per_second,
            self.updates,
            self.updates_per_second,
            self.resumed_from
                .map_or(String::new(), |i| format!("; resumed at iteration {i}")),
            curve.display()
        )
    }
}

pub(crate) fn init(seed: u64, device: &Device) -> Init {
    Init::new(seed, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Module, Debug)]
    struct Tiny {
        a: Linear,
    }

    #[test]
    fn polyak_blends_and_bytes_round_trip() {
        let d = Device::flex();
        let mut i1 = init(1, &d);
        let mut i2 = init(2, &d);
        let x = Tiny { a: i1.linear(3, 2) };
        let y = Tiny { a: i2.linear(3, 2) };
        let xv = values(x.a.weight.val()).unwrap();
        let yv = values(y.a.weight.val()).unwrap();
        let z = polyak(y.clone(), &x, 0.25);
        let zv = values(z.a.weight.val()).unwrap();
        for k in 0..6 {
            assert!((zv[k] - (0.75 * yv[k] + 0.25 * xv[k])).abs() < 1e-6);
        }
        let bytes = module_bytes(&z).unwrap();
        let back = load_module(
            Tiny {
                a: init(9, &d).linear(3, 2),
            },
            bytes,
        )
        .unwrap();
        assert_eq!(values(back.a.weight.val()).unwrap(), zv);
    }
}

#[cfg(test)]
mod slice_tests {
    use super::*;

    #[test]
    fn values_of_a_column_slice_are_the_slice() {
        let d = Device::flex();
        let t = Tensor::<2>::from_data(
            TensorData::new((0..8).map(|v| v as f32).collect::<Vec<_>>(), [2, 4]),
            &d,
        );
        assert_eq!(values(t.clone().slice([0..2, 0..2])).unwrap(), vec![0.0, 1.0, 4.0, 5.0]);
        assert_eq!(values(t.slice([0..2, 2..4])).unwrap(), vec![2.0, 3.0, 6.0, 7.0]);
    }
}
