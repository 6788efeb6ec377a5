//! The CIMRL network (SPEC "CIMRL"): a shared state encoder, a trajectory
//! (action) encoder applied to every candidate with the same weights, and
//! one joint MLP per (state, candidate) pair with four outputs: `Q_task`,
//! `Q_risk`, and the logits of `pi_task` and `pi_recov`. Nothing mixes
//! candidates before the masked softmax, so permuting the candidate set
//! permutes every output the same way (order-equivariant), and padding
//! rows never leak into real ones.
//!
//! The two policy logits read the joint features detached (their own
//! last layer, `policy_head`): the policy losses then never reshape the
//! features the critics regress on, as SAC-AE / DrQ detach their actor's
//! input and as our SAC does.
//!
//! Output bounds: `Q_task = R_max * sigmoid(.)` with `R_max = 1 / (1 -
//! gamma_task)` (the normalized progress reward is at most 1 per
//! decision); `Q_risk = softplus(. + b)` with `b` chosen so that an
//! untrained network predicts `q_risk_init` everywhere (the softplus
//! initialisation).
//!
//! # Shapes
//! State as `BcInput` (batch `B`); candidates `[B, N, CAND_DIM]` and their
//! mask `[B, N]` (1 real, 0 padding). Outputs `[B, N]` each.

use super::super::candidates::{CAND_DIM, PROB_FEATURE, RULE_FEATURES};
use super::super::nn::{FusedState, StateEncoder, init};
use crate::bc::model::{BcInput, EncodedBatch};
use crate::encoding::EncoderConfig;
use crate::infer::Dense;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, softplus};

/// Network sizes and output bounds.
#[derive(Clone, Debug)]
pub struct CimrlNetConfig {
    pub encoder: EncoderConfig,
    pub hidden: usize,
    pub r_max: f64,
    pub q_risk_init: f64,
    /// Weight of the motion prior's log-probability added to the task
    /// logits (0 = none).
    pub prior_weight: f64,
    /// The probability standing for candidates without one (the lattice).
    pub prior_floor: f64,
    /// Weight of the rule's cost (heuristic-best's, candidate feature
    /// `RULE_FEATURES + 7`) subtracted from the task logits (0 = none).
    pub rule_weight: f64,
    /// Factor on the policy head's task output: the learned part of the
    /// task logits moves this much faster per step (1 = as before).
    pub task_logit_scale: f64,
}

#[derive(Module, Debug)]
pub struct CimrlNet {
    state: StateEncoder,
    action1: Linear,
    action2: Linear,
    joint1: Linear,
    joint2: Linear,
    head: Linear,
    policy_head: Linear,
    r_max: f64,
    risk_bias: f64,
    prior_weight: f64,
    prior_floor: f64,
    rule_weight: f64,
    task_logit_scale: f64,
}

/// The four per-candidate outputs.
#[derive(Clone, Debug)]
pub struct CimrlOutput {
    pub q_task: Tensor<2>,
    pub q_risk: Tensor<2>,
    pub task_logits: Tensor<2>,
    pub recov_logits: Tensor<2>,
}

impl CimrlNetConfig {
    pub fn init(&self, seed: u64, device: &Device) -> CimrlNet {
        let mut i = init(seed, device);
        let h = self.hidden;
        let q = self.q_risk_init.max(1e-4);
        // A small last layer: the untrained critics start at their
        // initial values (R_max / 2 and q_risk_init) and the policies
        // near uniform.
        // (Scaled on the host: an op on the parameter would make it a
        // non-leaf node of the autodiff graph.)
        let small = |i: &mut crate::bc::model::Init| {
            let mut head = i.linear(h, 2);
            let w: Vec<f32> = head
                .weight
                .val()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap_or_default()
                .iter()
                .map(|v| v * 0.01)
                .collect();
            head.weight = i.param(TensorData::new(w, [h, 2]));
            head
        };
        let head = small(&mut i);
        let policy_head = small(&mut i);
        CimrlNet {
            state: StateEncoder::new(&mut i, &self.encoder, h),
            action1: i.linear(CAND_DIM, h),
            action2: i.linear(h, h),
            joint1: i.linear(2 * h, h),
            joint2: i.linear(h, h),
            head,
            policy_head,
            r_max: self.r_max,
            prior_weight: self.prior_weight,
            prior_floor: self.prior_floor,
            rule_weight: self.rule_weight,
            task_logit_scale: self.task_logit_scale,
            // softplus(b) = q  <=>  b = ln(e^q - 1)
            risk_bias: q.exp_m1().ln(),
        }
    }
}

impl CimrlNet {
    pub fn forward(&self, state: &BcInput, cands: Tensor<3>) -> CimrlOutput {
        let (x, heads, prior) = self.trunk(state, cands);
        let q = self.head.forward(x.clone());
        let pi = self.policy_head.forward(x.detach());
        heads.outputs(q, pi, prior)
    }

    /// `forward`, plus the task logits of the policy head on the trunk's
    /// features not detached: the imitation term's gradient through them
    /// shapes the shared representation too (an auxiliary task), where
    /// the policy losses reach the head alone.
    pub fn forward_imitation(&self, state: &BcInput, cands: Tensor<3>) -> (CimrlOutput, Tensor<2>) {
        let (x, heads, prior) = self.trunk(state, cands);
        let attached = heads.task_logits(&self.policy_head.forward(x.clone()), prior.clone());
        let q = self.head.forward(x.clone());
        let pi = self.policy_head.forward(x.detach());
        (heads.outputs(q, pi, prior), attached)
    }

    /// The joint features `[B, N, h]` both heads read, the output
    /// constants and the prior's logits.
    fn trunk(&self, state: &BcInput, cands: Tensor<3>) -> (Tensor<3>, Heads, Option<Tensor<2>>) {
        let s = self.state.forward(state);
        let [b, _, _] = cands.dims();
        let heads = self.heads();
        let prior = heads.prior_logits(&cands);
        let h = s.dims()[1];
        let a = relu(self.action2.forward(relu(self.action1.forward(cands))));
        let x = relu(self.joint_first(s, a, b, h));
        (relu(self.joint2.forward(x)), heads, prior)
    }

    fn heads(&self) -> Heads {
        Heads {
            r_max: self.r_max,
            risk_bias: self.risk_bias,
            prior_weight: self.prior_weight,
            prior_floor: self.prior_floor,
            rule_weight: self.rule_weight,
            task_logit_scale: self.task_logit_scale,
        }
    }

    /// The weights as they are now, in the fused inference form.
    pub fn fused(&self) -> FusedCimrl {
        let h = self.joint1.weight.dims()[1];
        let joint1 = Dense::new(&self.joint1);
        FusedCimrl {
            state: self.state.fused(),
            action1: Dense::new(&self.action1),
            action2: Dense::new(&self.action2),
            joint_state: joint1.rows(0, h, true),
            joint_cand: joint1.rows(h, 2 * h, false),
            joint2: Dense::new(&self.joint2),
            head: Dense::new(&self.head),
            policy_head: Dense::new(&self.policy_head),
            heads: self.heads(),
        }
    }

    /// `joint1(cat(s, a))` without building the `[B, N, 2H]` concatenation:
    /// the state half of the weight multiplies the `B` state rows once and
    /// is broadcast over the `N` candidates, the candidate half multiplies
    /// the `B * N` rows. The same function and the same parameter (so the
    /// same checkpoints), a third fewer multiply-adds in the joint layer's
    /// forward and backward; only the float summation order differs.
    fn joint_first(&self, s: Tensor<2>, a: Tensor<3>, b: usize, h: usize) -> Tensor<3> {
        let w = self.joint1.weight.val();
        let w_state = w.clone().slice([0..h, 0..h]);
        let w_cand = w.slice([h..2 * h, 0..h]);
        let mut s = s.matmul(w_state);
        if let Some(bias) = &self.joint1.bias {
            s = s + bias.val().unsqueeze::<2>();
        }
        burn::tensor::module::linear(a, w_cand, None) + s.reshape([b, 1, h])
    }
}

/// The output transforms' constants: what turns the two heads into the
/// four outputs, shared by `forward` and the fused form.
#[derive(Clone, Copy, Debug)]
struct Heads {
    r_max: f64,
    risk_bias: f64,
    prior_weight: f64,
    prior_floor: f64,
    rule_weight: f64,
    task_logit_scale: f64,
}

impl Heads {
    /// The four outputs from the two heads' `[B, N, 2]` pre-activations
    /// and the prior's logits.
    fn outputs(&self, q: Tensor<3>, pi: Tensor<3>, prior: Option<Tensor<2>>) -> CimrlOutput {
        let [b, n, _] = q.dims();
        let part = |t: &Tensor<3>, k: usize| t.clone().slice([0..b, 0..n, k..k + 1]).reshape([b, n]);
        CimrlOutput {
            q_task: sigmoid(part(&q, 0)).mul_scalar(self.r_max),
            q_risk: softplus(part(&q, 1).add_scalar(self.risk_bias), 1.0),
            task_logits: self.task_logits(&pi, prior),
            recov_logits: part(&pi, 1),
        }
    }

    /// The task logits from the policy head's `[B, N, 2]` output: its
    /// first channel times `task_logit_scale`, plus the prior's logits.
    fn task_logits(&self, pi: &Tensor<3>, prior: Option<Tensor<2>>) -> Tensor<2> {
        let [b, n, _] = pi.dims();
        let own = pi.clone().slice([0..b, 0..n, 0..1]).reshape([b, n]);
        let own = if self.task_logit_scale == 1.0 {
            own
        } else {
            own.mul_scalar(self.task_logit_scale)
        };
        match prior {
            Some(p) => own + p,
            None => own,
        }
    }

    /// `prior_weight * ln p` per candidate, `p` the prior's probability
    /// (candidate feature 18) for BC modes (feature 19) and `prior_floor`
    /// for the others; None when the weight is 0. The task policy then
    /// starts at the prior (an untrained network's logits are near 0) and
    /// learns a residual over it, which is how CIMRL starts from BC's
    /// choice instead of a uniform draw over the candidates.
    ///
    /// With `rule_weight` w > 0, `- w * tanh(cost / 300)` of the rule's
    /// cost is added too: the rule's Boltzmann preference over every
    /// candidate (tanh is monotone, so the most preferred candidate is the
    /// rule's lowest-cost one), and the task policy starts at the rule's
    /// choice over the whole set and learns a residual over it.
    fn prior_logits(&self, cands: &Tensor<3>) -> Option<Tensor<2>> {
        if self.prior_weight == 0.0 && self.rule_weight == 0.0 {
            return None;
        }
        let [b, n, _] = cands.dims();
        let col = |k: usize| cands.clone().slice([0..b, 0..n, k..k + 1]).reshape([b, n]);
        let bc = (self.prior_weight != 0.0).then(|| {
            let (p, is_bc) = (col(PROB_FEATURE), col(PROB_FEATURE + 1));
            let floor = self.prior_floor.max(1e-6);
            let ln_p = p.clamp_min(floor).log();
            let mixed = ln_p.clone() * is_bc.clone() + is_bc.neg().add_scalar(1.0).mul_scalar(floor.ln());
            mixed.mul_scalar(self.prior_weight)
        });
        let rule = (self.rule_weight != 0.0).then(|| col(RULE_FEATURES + 7).mul_scalar(-self.rule_weight));
        match (bc, rule) {
            (Some(a), Some(r)) => Some(a + r),
            (a, r) => a.or(r),
        }
    }
}

/// `CimrlNet::forward` for inference (`crate::infer`): the layers on host
/// rows, the output transforms (`Heads`) on the small `[B, N]` tensors as
/// `forward` runs them, so every output is the same, bit for bit.
#[derive(Clone, Debug)]
pub struct FusedCimrl {
    state: FusedState,
    action1: Dense,
    action2: Dense,
    joint_state: Dense,
    joint_cand: Dense,
    joint2: Dense,
    head: Dense,
    policy_head: Dense,
    heads: Heads,
}

impl FusedCimrl {
    /// `state` for `B` decisions and `sets` their candidates' features
    /// (`n_r x CAND_DIM` each). Returns the outputs as `[B, N_max]`
    /// tensors and `N_max`. Only the real candidates go through the
    /// layers (each row of a product is computed on its own, so a real
    /// slot's value does not depend on the padding beside it): the
    /// padding slots hold the heads' values at zero, not what `forward`
    /// computes from zero features, and no caller reads them.
    pub fn forward(&self, state: &EncodedBatch, sets: &[&[f32]]) -> (CimrlOutput, usize) {
        let b = state.b;
        let counts: Vec<usize> = sets.iter().map(|f| f.len() / CAND_DIM).collect();
        let real: usize = counts.iter().sum();
        let s = self.joint_state.forward(&self.state.forward(state), b, false);
        let feats: Vec<f32> = sets.iter().flat_map(|f| f.iter().copied()).collect();
        let a = self.action1.forward(&feats, real, true);
        let a = self.action2.forward(&a, real, true);
        let mut x = self.joint_cand.forward(&a, real, false);
        let h = self.joint_cand.d_out();
        let mut rows = x.chunks_exact_mut(h);
        for (r, &n) in counts.iter().enumerate() {
            let s = &s[r * h..(r + 1) * h];
            for row in rows.by_ref().take(n) {
                for (v, s) in row.iter_mut().zip(s) {
                    *v += *s;
                }
            }
        }
        crate::infer::relu_in_place(&mut x);
        let x = self.joint2.forward(&x, real, true);
        let (q, pi) = (
            self.head.forward(&x, real, false),
            self.policy_head.forward(&x, real, false),
        );
        let (padded, n_max) = super::candidate_rows(sets);
        let spread = |compact: Vec<f32>| -> Vec<f32> {
            let mut out = vec![0f32; b * n_max * 2];
            let mut from = 0;
            for (r, &n) in counts.iter().enumerate() {
                out[r * n_max * 2..(r * n_max + n) * 2].copy_from_slice(&compact[from * 2..(from + n) * 2]);
                from += n;
            }
            out
        };
        let d = Device::flex();
        let t3 = |v: Vec<f32>, w: usize| Tensor::<3>::from_data(TensorData::new(v, [b, n_max, w]), &d);
        let (q, pi) = (t3(spread(q), 2), t3(spread(pi), 2));
        let prior = self.heads.prior_logits(&t3(padded, CAND_DIM));
        (self.heads.outputs(q, pi, prior), n_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoding::{Encoded, encode_observation};
    use crate::rl::nn::values;
    use harness_core::{SceneGeometry, SimConfig, Simulation};
    use harness_scenarios::{ProceduralParams, generate_scene};

    fn net() -> (CimrlNet, CimrlNetConfig) {
        let cfg = CimrlNetConfig {
            encoder: EncoderConfig {
                max_agents: 4,
                max_polylines: 8,
                ..EncoderConfig::default()
            },
            hidden: 16,
            r_max: 20.0,
            q_risk_init: 0.05,
            prior_weight: 0.0,
            prior_floor: 0.02,
            rule_weight: 0.0,
            task_logit_scale: 1.0,
        };
        (cfg.init(3, &Device::flex()), cfg)
    }

    #[test]
    fn outputs_are_bounded_equivariant_and_padding_free() {
        let (net, cfg) = net();
        let d = Device::flex();
        let scene = generate_scene(&ProceduralParams::default(), 5, 1);
        let geo = SceneGeometry::new(&scene);
        let sim = Simulation::new(&scene, &geo, SimConfig::default());
        let enc: Encoded = encode_observation(&cfg.encoder, &sim.observation());
        let state = BcInput::from_encoded(&cfg.encoder, &[&enc], &d);
        let n = 5;
        let feats: Vec<f32> = (0..n * CAND_DIM)
            .map(|k| ((k * 7919) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let run = |f: Vec<f32>, n: usize| {
            let out = net.forward(&state, Tensor::<3>::from_data(TensorData::new(f, [1, n, CAND_DIM]), &d));
            (
                values(out.q_task).unwrap(),
                values(out.q_risk).unwrap(),
                values(out.task_logits).unwrap(),
                values(out.recov_logits).unwrap(),
            )
        };
        let (qt, qr, lt, lr) = run(feats.clone(), n);
        assert!(qt.iter().all(|v| *v > 0.0 && *v < 20.0));
        assert!(qr.iter().all(|v| *v > 0.0));
        // Reverse the candidate order: every output reverses.
        let mut rev = Vec::new();
        for k in (0..n).rev() {
            rev.extend_from_slice(&feats[k * CAND_DIM..(k + 1) * CAND_DIM]);
        }
        let (qt2, qr2, lt2, lr2) = run(rev, n);
        for k in 0..n {
            assert_eq!(qt[k], qt2[n - 1 - k]);
            assert_eq!(qr[k], qr2[n - 1 - k]);
            assert_eq!(lt[k], lt2[n - 1 - k]);
            assert_eq!(lr[k], lr2[n - 1 - k]);
        }
        // Fewer candidates (a variable set): the shared ones are unchanged.
        let (qt3, ..) = run(feats[..3 * CAND_DIM].to_vec(), 3);
        assert_eq!(&qt3[..], &qt[..3]);
    }

    #[test]
    fn the_fused_forward_is_the_burn_forward_bit_for_bit() {
        let d = Device::flex();
        let cfg = CimrlNetConfig {
            encoder: EncoderConfig::default(),
            hidden: 64,
            r_max: 10.0,
            q_risk_init: 0.02,
            prior_weight: 2.0,
            prior_floor: 0.005,
            rule_weight: 30.0,
            task_logit_scale: 1.0,
        };
        let net = cfg.init(4, &d);
        let fused = net.fused();
        let encs: Vec<Encoded> = (0..6)
            .map(|k| {
                let scene = generate_scene(&ProceduralParams::default(), 8, k);
                let geo = SceneGeometry::new(&scene);
                let sim = Simulation::new(&scene, &geo, SimConfig::default());
                encode_observation(&cfg.encoder, &sim.observation())
            })
            .collect();
        for b in [1usize, 3, 6] {
            let refs: Vec<&Encoded> = encs[..b].iter().collect();
            // Sets of 3 to 8 candidates, some probabilities and BC flags.
            let sets: Vec<Vec<f32>> = (0..b)
                .map(|r| {
                    (0..(3 + r) * CAND_DIM)
                        .map(|k| match k % CAND_DIM {
                            PROB_FEATURE => ((k * 31 + r) % 97) as f32 / 97.0,
                            f if f == PROB_FEATURE + 1 => (k % 2) as f32,
                            _ => ((k * 7919 + r) % 101) as f32 / 50.0 - 1.0,
                        })
                        .collect()
                })
                .collect();
            let frefs: Vec<&[f32]> = sets.iter().map(|f| f.as_slice()).collect();
            let (cands, n) = crate::rl::cimrl::candidate_tensor(&frefs, &d);
            let burn = net.forward(&BcInput::from_encoded(&cfg.encoder, &refs, &d), cands);
            let (ours, n2) = fused.forward(&EncodedBatch::new(&cfg.encoder, &refs), &frefs);
            assert_eq!(n, n2);
            // Every real slot, bit for bit (padding is never read).
            let real = |t: Tensor<2>| -> Vec<u32> {
                let v = values(t).unwrap();
                sets.iter()
                    .enumerate()
                    .flat_map(|(r, f)| v[r * n..r * n + f.len() / CAND_DIM].to_vec())
                    .map(|x| x.to_bits())
                    .collect()
            };
            assert_eq!(real(burn.q_task), real(ours.q_task), "q_task, batch {b}");
            assert_eq!(real(burn.q_risk), real(ours.q_risk), "q_risk, batch {b}");
            assert_eq!(real(burn.task_logits), real(ours.task_logits), "task_logits, batch {b}");
            assert_eq!(
                real(burn.recov_logits),
                real(ours.recov_logits),
                "recov_logits, batch {b}"
            );
        }
    }

    #[test]
    fn the_untrained_risk_critic_starts_at_its_initial_value() {
        let (net, cfg) = net();
        let d = Device::flex();
        let scene = generate_scene(&ProceduralParams::default(), 5, 2);
        let geo = SceneGeometry::new(&scene);
        let sim = Simulation::new(&scene, &geo, SimConfig::default());
        let enc = encode_observation(&cfg.encoder, &sim.observation());
        let state = BcInput::from_encoded(&cfg.encoder, &[&enc], &d);
        let zeros = Tensor::<3>::zeros([1, 2, CAND_DIM], &d);
        let out = net.forward(&state, zeros);
        // The small last layer keeps the pre-activations near 0, so Q_risk
        // sits at softplus(b) = 0.05 and Q_task at R_max / 2.
        let qr = values(out.q_risk).unwrap();
        assert!(qr.iter().all(|v| (*v - 0.05).abs() < 0.01), "{qr:?}");
        let qt = values(out.q_task).unwrap();
        assert!(qt.iter().all(|v| (*v - 10.0).abs() < 0.5), "{qt:?}");
    }
}
