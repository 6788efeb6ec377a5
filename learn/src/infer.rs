//! Forward passes for inference (collection, suite evaluation, the target
//! network's values in an update) on plain f32 rows instead of burn
//! tensors. Nothing there needs gradients, and at these sizes (batches of
//! 1 to 200 decisions, layers of 64 to 256 units) burn's per-op tensors,
//! allocations and one-pass-per-op elementwise work are a fifth to a
//! quarter of a pass (callgrind, issue 15: the BC prior's forward -18%,
//! CIMRL's scoring -29%, the target network's values -26%).
//!
//! Each layer is the gemm product burn's Flex backend runs for it (same
//! crate, same row-major operands, the summed dimension never split), then
//! the bias and the ReLU in one pass over the output: the same floats in
//! the same order as `Linear::forward` followed by `relu`. A set encoder's
//! masked max-pool is one pass over its rows. So a module's `fused()` form
//! gives bit for bit the outputs of its `forward` (each network's tests
//! compare the two), and swapping one for the other changes no episode and
//! no checkpoint.

use burn::nn::Linear;
use burn::prelude::*;

/// `x W` for row-major `x` (`rows x k`) and `w` (`k x n`), into a new
/// row-major `rows x n` buffer.
pub fn matmul(x: &[f32], rows: usize, k: usize, w: &[f32], n: usize) -> Vec<f32> {
    assert_eq!(x.len(), rows * k, "matmul: lhs is not rows x k");
    assert_eq!(w.len(), k * n, "matmul: rhs is not k x n");
    let mut out = vec![0f32; rows * n];
    if rows == 0 || n == 0 || k == 0 {
        return out;
    }
    // SAFETY: the three buffers hold rows*k, k*n and rows*n elements (checked
    // above), and the strides describe row-major layouts inside them.
    unsafe {
        gemm::gemm(
            rows,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            false,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr(),
            1,
            n as isize,
            0.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    out
}

/// The values of a tensor as row-major f32.
fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap_or_default()
}

/// A `Linear` layer's weight (`d_in x d_out`, row-major) and bias.
#[derive(Clone, Debug)]
pub struct Dense {
    weight: Vec<f32>,
    bias: Option<Vec<f32>>,
    d_in: usize,
    d_out: usize,
}

impl Dense {
    pub fn new(l: &Linear) -> Self {
        let [d_in, d_out] = l.weight.dims();
        let weight = host(l.weight.val());
        assert_eq!(weight.len(), d_in * d_out, "Dense: weight is not d_in x d_out");
        Self {
            weight,
            bias: l.bias.as_ref().map(|b| host(b.val())),
            d_in,
            d_out,
        }
    }

    pub fn d_out(&self) -> usize {
        self.d_out
    }

    /// Rows `from..to` of the weight as a layer of its own, with this
    /// layer's bias when `keep_bias` (a layer over a concatenated input,
    /// taken apart by input block).
    pub fn rows(&self, from: usize, to: usize, keep_bias: bool) -> Dense {
        Dense {
            weight: self.weight[from * self.d_out..to * self.d_out].to_vec(),
            bias: if keep_bias { self.bias.clone() } else { None },
            d_in: to - from,
            d_out: self.d_out,
        }
    }

    /// `x W + b` over `rows` rows of `d_in`, ReLU'd when `relu`.
    pub fn forward(&self, x: &[f32], rows: usize, relu: bool) -> Vec<f32> {
        let mut y = matmul(x, rows, self.d_in, &self.weight, self.d_out);
        // One branch-free pass (a select per element, so it vectorizes):
        // the bias added as burn adds it, then burn's ReLU.
        match (&self.bias, relu) {
            (Some(b), true) => {
                for row in y.chunks_exact_mut(self.d_out) {
                    for (v, b) in row.iter_mut().zip(b) {
                        *v = relu_of(*v + *b);
                    }
                }
            }
            (Some(b), false) => {
                for row in y.chunks_exact_mut(self.d_out) {
                    for (v, b) in row.iter_mut().zip(b) {
                        *v += *b;
                    }
                }
            }
            (None, true) => relu_in_place(&mut y),
            (None, false) => {}
        }
        y
    }
}

/// burn Flex's ReLU of one value: NaN stays NaN, everything not above 0
/// becomes +0.
#[inline(always)]
fn relu_of(x: f32) -> f32 {
    if x.is_nan() || x > 0.0 { x } else { 0.0 }
}

/// burn Flex's ReLU over a buffer.
pub fn relu_in_place(v: &mut [f32]) {
    for x in v {
        *x = relu_of(*x);
    }
}

/// A set encoder: the same two-layer ReLU MLP on every element, zeroed
/// where masked, max over the elements.
#[derive(Clone, Debug)]
pub struct SetPool {
    first: Dense,
    second: Dense,
}

impl SetPool {
    pub fn new(first: &Linear, second: &Linear) -> Self {
        Self {
            first: Dense::new(first),
            second: Dense::new(second),
        }
    }

    /// `x`: `b x n` elements of `d_in`; `mask`: `b x n` (1 real, 0
    /// padding). Returns `b x d_out`. ReLU outputs are >= 0 and the
    /// masked ones are 0, so the max does not depend on the order of the
    /// elements (as burn's `max_dim` over the same values).
    pub fn forward(&self, x: &[f32], mask: &[f32], b: usize, n: usize) -> Vec<f32> {
        let h = self.second.forward(&self.first.forward(x, b * n, true), b * n, true);
        let d = self.second.d_out;
        let mut out = vec![0f32; b * d];
        for r in 0..b {
            let pooled = &mut out[r * d..(r + 1) * d];
            for e in 0..n {
                let m = mask[r * n + e];
                let row = &h[(r * n + e) * d..(r * n + e + 1) * d];
                if e == 0 {
                    for (p, v) in pooled.iter_mut().zip(row) {
                        *p = *v * m;
                    }
                } else {
                    for (p, v) in pooled.iter_mut().zip(row) {
                        let v = *v * m;
                        *p = if v > *p { v } else { *p };
                    }
                }
            }
        }
        out
    }
}

/// The three set encoders every network here starts with: the ego's
/// two-layer MLP, the object set and the map-chunk set, their outputs
/// side by side per decision (`[ego | objects | map]`, `3 x H` wide), as
/// `Tensor::cat` of the three lays them out.
#[derive(Clone, Debug)]
pub struct SceneSets {
    ego1: Dense,
    ego2: Dense,
    agents: SetPool,
    map: SetPool,
}

impl SceneSets {
    pub fn new(ego: (&Linear, &Linear), agents: (&Linear, &Linear), map: (&Linear, &Linear)) -> Self {
        Self {
            ego1: Dense::new(ego.0),
            ego2: Dense::new(ego.1),
            agents: SetPool::new(agents.0, agents.1),
            map: SetPool::new(map.0, map.1),
        }
    }

    pub fn forward(&self, e: &crate::bc::model::EncodedBatch) -> Vec<f32> {
        let b = e.b;
        let h = self.ego2.d_out();
        let ego = self.ego2.forward(&self.ego1.forward(&e.ego, b, true), b, true);
        let agents = self.agents.forward(&e.agents, &e.agent_mask, b, e.k);
        let map = self.map.forward(&e.map, &e.map_mask, b, e.l);
        concat_rows(&[(&ego, h), (&agents, h), (&map, h)], b)
    }
}

/// Rows of a batch side by side: each output row is one row of each part
/// (`(values, width)`), in order.
fn concat_rows(parts: &[(&[f32], usize)], rows: usize) -> Vec<f32> {
    let width: usize = parts.iter().map(|(_, w)| w).sum();
    let mut out = Vec::with_capacity(rows * width);
    for r in 0..rows {
        for (v, w) in parts {
            out.extend_from_slice(&v[r * w..(r + 1) * w]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::relu;

    fn layer(d_in: usize, d_out: usize, seed: u64) -> Linear {
        crate::bc::model::Init::new(seed, &Device::flex()).linear(d_in, d_out)
    }

    fn values(rows: usize, width: usize, seed: u64) -> Vec<f32> {
        (0..rows * width)
            .map(|k| (((k as u64 * 2654435761 + seed * 97) % 2001) as f32 / 1000.0) - 1.0)
            .collect()
    }

    #[test]
    fn a_dense_layer_is_burns_linear_and_relu_bit_for_bit() {
        let d = Device::flex();
        for (rows, d_in, d_out) in [(1, 25, 64), (7, 64, 64), (185, 192, 64), (512, 20, 128), (3, 256, 366)] {
            let l = layer(d_in, d_out, rows as u64);
            // A nonzero bias, so its addition is checked too.
            let mut l = l;
            let bias: Vec<f32> = values(1, d_out, 5);
            l.bias = Some(crate::bc::model::Init::new(1, &d).param(TensorData::new(bias, [d_out])));
            let x = values(rows, d_in, rows as u64);
            let burn = host(relu(
                l.forward(Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, d_in]), &d)),
            ));
            let ours = Dense::new(&l).forward(&x, rows, true);
            assert_eq!(
                burn.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                ours.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{rows}x{d_in}x{d_out}"
            );
        }
    }

    #[test]
    fn a_set_pool_is_the_masked_max_of_its_elements() {
        let pool = SetPool::new(&layer(4, 8, 1), &layer(8, 8, 2));
        let (b, n) = (2, 3);
        let x = values(b * n, 4, 3);
        let mask = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let out = pool.forward(&x, &mask, b, n);
        let one = |e: usize| {
            pool.second
                .forward(&pool.first.forward(&x[e * 4..(e + 1) * 4], 1, true), 1, true)
        };
        let (e0, e2) = (one(0), one(2));
        for j in 0..8 {
            assert_eq!(out[j], e0[j].max(e2[j]));
            // A set with no real element pools to 0.
            assert_eq!(out[8 + j], 0.0);
        }
    }
}
