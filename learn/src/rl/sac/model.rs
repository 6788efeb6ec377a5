//! The SAC networks, small MLPs over the compact route features of
//! `rl::route_features`: twin Q critics over (features, action), and an
//! actor that outputs the mean and log standard deviation of a Gaussian
//! squashed by tanh into the normalized action box `[-1, 1]^2` (`squash`).
//! It also owns the mapping from that box to the bicycle action
//! (`to_bicycle`, `from_bicycle`): acceleration over the full +-6 m/s^2,
//! curvature over +-`max_curvature` (0.15 1/m by default, not the
//! dynamics' 0.3: the same normalized noise then turns the car half as
//! much, and the logged drivers' curvatures, up to ~0.12 1/m in the
//! intersections' right turns, still fit).
//!
//! Why separate actor and critic trunks (the PointNet version shared the
//! critic's encoder): with ~90 input features there is nothing expensive to
//! share, and the actor's behaviour-cloning term then shapes no critic
//! features. The critics are 96 wide, the actor 64 (as good as 128 / 128
//! in our runs, and the update's matrix products are most of its cost). Each Q
//! network's first layer is split into state and action columns
//! (`QNet`, the same function as one layer over the concatenation): an
//! update computes the state part once for the buffer's actions and the
//! actor's.
//!
//! # Shapes
//! Features `[B, F]` (`F = route_features::FEATURE_DIM`); actions `[B, 2]`
//! (normalized acceleration, normalized curvature); Q values and log
//! probabilities `[B, 1]`.

use super::super::nn::init;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, softplus};
use harness_core::BicycleAction;
use harness_core::dynamics::{MAX_ACCEL, MAX_CURVATURE};

/// Action dimensions (acceleration, curvature).
pub const ACTION_DIM: usize = 2;
/// Bounds of the actor's log standard deviation (in tanh pre-activation
/// space), reached smoothly through a tanh rescaling so the gradient never
/// dies at a clamp.
pub const LOG_STD_MIN: f64 = -5.0;
pub const LOG_STD_MAX: f64 = -1.0;
/// The untrained policy's log standard deviation: std 0.05 in the
/// normalized box (0.3 m/s^2, 0.015 1/m). With the middle of the range
/// (std 0.22) the untrained policy's curvature noise alone sends most
/// training episodes off the road within a few decisions, and the early
/// buffer holds little but crashes; the temperature then raises the
/// entropy toward its target as the critics learn.
pub const INITIAL_LOG_STD: f64 = -3.0;

/// A normalized action in `[-1, 1]^2` as the bicycle action it stands for:
/// acceleration `* MAX_ACCEL` (6 m/s^2, the limit of
/// `harness_core::dynamics`), curvature `* max_curvature` (at most the
/// dynamics' 0.3 1/m). Non-finite inputs become 0 (the simulator would
/// replace them anyway).
pub fn to_bicycle(a: [f32; ACTION_DIM], max_curvature: f64) -> BicycleAction {
    let c = |v: f32| {
        if v.is_finite() {
            (v as f64).clamp(-1.0, 1.0)
        } else {
            0.0
        }
    };
    BicycleAction {
        accel: c(a[0]) * MAX_ACCEL,
        curvature: c(a[1]) * max_curvature.min(MAX_CURVATURE),
    }
}

/// The inverse of `to_bicycle`, clamped into the box (labels).
pub fn from_bicycle(a: BicycleAction, max_curvature: f64) -> [f32; ACTION_DIM] {
    let k = max_curvature.min(MAX_CURVATURE).max(1e-9);
    let c = |v: f64| if v.is_finite() { v.clamp(-1.0, 1.0) as f32 } else { 0.0 };
    [c(a.accel / MAX_ACCEL), c(a.curvature / k)]
}

/// Network sizes.
#[derive(Clone, Debug)]
pub struct SacNetConfig {
    /// Input features per state.
    pub features: usize,
    /// Hidden width of the critics.
    pub hidden: usize,
    /// Hidden width of the actor.
    pub actor_hidden: usize,
}

/// A two-hidden-layer MLP with a scalar or small output.
#[derive(Module, Debug)]
pub struct Mlp {
    l1: Linear,
    l2: Linear,
    out: Linear,
}

impl Mlp {
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.out.forward(relu(self.l2.forward(relu(self.l1.forward(x)))))
    }
}

/// One Q network: `Mlp` over (features, action) with the first layer
/// split into its state and action columns, so an update computes the
/// state part once for the buffer's actions and the actor's.
#[derive(Module, Debug)]
pub struct QNet {
    state: Linear,
    action: Linear,
    l2: Linear,
    out: Linear,
}

impl QNet {
    /// From an `Mlp` over `[features, action]` (the same function).
    fn split(mlp: Mlp, features: usize, i: &mut crate::bc::model::Init) -> Self {
        let [d_in, h] = mlp.l1.weight.dims();
        let w = mlp
            .l1
            .weight
            .val()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap_or_else(|_| vec![0.0; d_in * h]);
        let (ws, wa) = w.split_at(features * h);
        Self {
            state: Linear {
                weight: i.param(TensorData::new(ws.to_vec(), [features, h])),
                bias: mlp.l1.bias,
            },
            action: Linear {
                weight: i.param(TensorData::new(wa.to_vec(), [d_in - features, h])),
                bias: None,
            },
            l2: mlp.l2,
            out: mlp.out,
        }
    }

    fn finish(&self, state_part: Tensor<2>, action: Tensor<2>) -> Tensor<2> {
        let h1 = relu(state_part + self.action.forward(action));
        self.out.forward(relu(self.l2.forward(h1)))
    }
}

/// The twin Q networks.
#[derive(Module, Debug)]
pub struct Critic {
    q1: QNet,
    q2: QNet,
}

/// The policy network over the state features.
#[derive(Module, Debug)]
pub struct Actor {
    head: Mlp,
}

/// Everything a SAC agent needs (and what its checkpoint holds).
#[derive(Module, Debug)]
pub struct SacNet {
    pub critic: Critic,
    pub actor: Actor,
}

/// The actor's Gaussian in pre-tanh space.
#[derive(Clone, Debug)]
pub struct PolicyOutput {
    pub mean: Tensor<2>,
    pub log_std: Tensor<2>,
}

impl SacNetConfig {
    /// Deterministic weights from `seed` (one `Init`, so every parameter
    /// has a distinct id for the optimizers).
    pub fn init(&self, seed: u64, device: &Device) -> SacNet {
        let mut i = init(seed, device);
        let (h, f) = (self.hidden, self.features);
        let mlp = |i: &mut crate::bc::model::Init, d_in: usize, h: usize, d_out: usize, scale: f32| {
            let l1 = i.linear(d_in, h);
            let l2 = i.linear(h, h);
            let out = i.linear(h, d_out);
            // A small last layer: critics start near 0 and the policy's
            // mean near 0 (its log std is set below). Scaled on the host: a tensor
            // op on the parameter would make it a non-leaf autodiff node.
            let w: Vec<f32> = out
                .weight
                .val()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap_or_else(|_| vec![0.0; h * d_out])
                .iter()
                .map(|v| v * scale)
                .collect();
            let out = Linear {
                weight: i.param(TensorData::new(w, [h, d_out])),
                bias: out.bias,
            };
            Mlp { l1, l2, out }
        };
        let q1 = mlp(&mut i, f + ACTION_DIM, h, 1, 0.1);
        let q2 = mlp(&mut i, f + ACTION_DIM, h, 1, 0.1);
        let (q1, q2) = (QNet::split(q1, f, &mut i), QNet::split(q2, f, &mut i));
        let mut head = mlp(&mut i, f, self.actor_hidden, 2 * ACTION_DIM, 0.01);
        // The log-std outputs' bias inverts the tanh rescaling at
        // INITIAL_LOG_STD (host data, for the same reason as above).
        let half = 0.5 * (LOG_STD_MAX - LOG_STD_MIN);
        let raw = (((INITIAL_LOG_STD - LOG_STD_MIN) / half) - 1.0).atanh() as f32;
        let bias: Vec<f32> = (0..2 * ACTION_DIM)
            .map(|k| if k < ACTION_DIM { 0.0 } else { raw })
            .collect();
        head.out.bias = Some(i.param(TensorData::new(bias, [2 * ACTION_DIM])));
        SacNet {
            critic: Critic { q1, q2 },
            actor: Actor { head },
        }
    }
}

/// The state columns' share of both Q networks' first layers (with the
/// bias), `[B, H]` each.
#[derive(Clone, Debug)]
pub struct StatePart(pub Tensor<2>, pub Tensor<2>);

impl StatePart {
    pub fn detach(&self) -> Self {
        Self(self.0.clone().detach(), self.1.clone().detach())
    }
}

impl Critic {
    pub fn state_part(&self, features: Tensor<2>) -> StatePart {
        StatePart(self.q1.state.forward(features.clone()), self.q2.state.forward(features))
    }

    /// Both Q values `[B, 1]` of (the states of `part`, normalized action).
    pub fn q_from(&self, part: &StatePart, action: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        (
            self.q1.finish(part.0.clone(), action.clone()),
            self.q2.finish(part.1.clone(), action),
        )
    }

    /// Both Q values `[B, 1]` of (features, normalized action).
    pub fn q(&self, features: Tensor<2>, action: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        self.q_from(&self.state_part(features), action)
    }
}

impl Actor {
    pub fn forward(&self, features: Tensor<2>) -> PolicyOutput {
        let out = self.head.forward(features);
        let b = out.dims()[0];
        let mean = out.clone().slice([0..b, 0..ACTION_DIM]);
        let raw = out.slice([0..b, ACTION_DIM..2 * ACTION_DIM]);
        let log_std = raw
            .tanh()
            .add_scalar(1.0)
            .mul_scalar(0.5 * (LOG_STD_MAX - LOG_STD_MIN))
            .add_scalar(LOG_STD_MIN);
        PolicyOutput { mean, log_std }
    }
}

impl SacNet {
    /// The deterministic (evaluation) action `tanh(mean)` in `[-1, 1]^2`, `[B, 2]`.
    pub fn mean_action(&self, features: Tensor<2>) -> Tensor<2> {
        self.actor.forward(features).mean.tanh()
    }
}

/// The reparameterised tanh-Gaussian sample `a = tanh(mean + std * eps)`
/// and its log density in the normalized action box:
/// `log N(u; mean, std) - sum_i log(1 - tanh(u_i)^2)`, with the Jacobian
/// term in the stable form `2 (ln 2 - u - softplus(-2u))`. The density is
/// taken in `[-1, 1]^2`, not in physical units (a constant shift of
/// `-ln(6 * 0.3)` per action), so the target entropy `-|A|` means what it
/// means in the SAC paper. Returns (`[B, 2]`, `[B, 1]`).
pub fn squash(policy: &PolicyOutput, eps: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
    let std = policy.log_std.clone().exp();
    let u = policy.mean.clone() + std * eps.clone();
    let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let gauss = (eps.square().mul_scalar(-0.5) - policy.log_std.clone()).sub_scalar(half_ln_2pi);
    let ln2 = std::f64::consts::LN_2;
    let log_jac = (u.clone().neg().add_scalar(ln2) - softplus(u.clone().mul_scalar(-2.0), 1.0)).mul_scalar(2.0);
    let log_prob = (gauss - log_jac).sum_dim(1);
    (u.tanh(), log_prob)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::nn::values;

    /// The standard normal CDF, from an erf accurate to ~1e-12 (the
    /// usual 1e-7 approximations are too coarse for a finite difference).
    fn phi(x: f64) -> f64 {
        0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2))
    }

    /// Taylor series for |x| <= 3, the erfc continued fraction beyond.
    fn erf(x: f64) -> f64 {
        if x.abs() > 3.0 {
            // Continued fraction for erfc.
            let t = x.abs();
            let mut f = 0.0;
            for k in (1..60).rev() {
                f = (k as f64 / 2.0) / (t + f);
            }
            let erfc = (-t * t).exp() / std::f64::consts::PI.sqrt() / (t + f);
            return x.signum() * (1.0 - erfc);
        }
        let mut sum = 0.0;
        let mut term = x;
        for n in 0..200 {
            sum += term / (2 * n + 1) as f64;
            term *= -x * x / (n + 1) as f64;
        }
        2.0 / std::f64::consts::PI.sqrt() * sum
    }

    #[test]
    fn the_squashed_log_prob_matches_a_numeric_density() {
        let d = Device::flex();
        let means = [0.3f32, -1.2, 0.0, 2.0];
        let log_stds = [-0.5f32, 0.2, -2.0, -1.0];
        let eps = [0.7f32, -1.1, 0.4, -0.3];
        let t = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [2, 2]), &d);
        let pol = PolicyOutput {
            mean: t(&means),
            log_std: t(&log_stds),
        };
        let (a, lp) = squash(&pol, t(&eps));
        let a = values(a).unwrap();
        let lp = values(lp).unwrap();
        for r in 0..2 {
            // The density of a = tanh(u), u ~ N(m, s), per dimension is the
            // derivative of P(tanh(U) <= a) = Phi((atanh(a) - m) / s).
            let mut numeric = 0.0;
            for c in 0..2 {
                let k = r * 2 + c;
                let (m, s) = (means[k] as f64, (log_stds[k] as f64).exp());
                let x = a[k] as f64;
                let h = 1e-5 * (1.0 - x * x).max(1e-3);
                let cdf = |y: f64| phi((y.atanh() - m) / s);
                numeric += ((cdf(x + h) - cdf(x - h)) / (2.0 * h)).ln();
                assert!(x.abs() < 1.0);
            }
            assert!(
                (lp[r] as f64 - numeric).abs() < 2e-3 * numeric.abs().max(1.0),
                "row {r}: {} vs numeric {numeric}",
                lp[r]
            );
        }
    }

    #[test]
    fn actions_stay_within_the_dynamics_limits() {
        for a in [[-1.0f32, 1.0], [5.0, -9.0], [f32::NAN, f32::INFINITY], [0.5, -0.25]] {
            let b = to_bicycle(a, 0.1);
            assert!(b.accel.abs() <= MAX_ACCEL && b.curvature.abs() <= 0.1);
            assert!(b.accel.is_finite() && b.curvature.is_finite());
            assert!(to_bicycle(a, 9.0).curvature.abs() <= MAX_CURVATURE);
        }
        assert_eq!(to_bicycle([0.5, -0.25], 0.3).accel, 3.0);
        assert!((to_bicycle([0.5, -0.25], 0.3).curvature + 0.075).abs() < 1e-12);
        assert_eq!(from_bicycle(to_bicycle([0.5, -0.25], 0.1), 0.1), [0.5, -0.25]);
        assert_eq!(from_bicycle(BicycleAction::new(-9.0, 0.2), 0.1), [-1.0, 1.0]);
        // Extreme pre-activations squash into the open box with finite
        // log-probabilities, and the log std stays within its bounds.
        let d = Device::flex();
        let cfg = SacNetConfig {
            features: 8,
            hidden: 8,
            actor_hidden: 8,
        };
        let net = cfg.init(1, &d);
        let pol = net
            .actor
            .forward(Tensor::<2>::from_data(TensorData::new(vec![50.0f32; 8], [1, 8]), &d));
        let ls = values(pol.log_std.clone()).unwrap();
        assert!(ls.iter().all(|v| (LOG_STD_MIN as f32..=LOG_STD_MAX as f32).contains(v)));
        // Zero features read the initial log std and a zero mean.
        let pol0 = net.actor.forward(Tensor::<2>::zeros([1, 8], &d));
        assert!(
            values(pol0.log_std)
                .unwrap()
                .iter()
                .all(|v| (*v as f64 - INITIAL_LOG_STD).abs() < 1e-5)
        );
        assert!(values(pol0.mean).unwrap().iter().all(|v| *v == 0.0));
        let big = PolicyOutput {
            mean: Tensor::<2>::from_data(TensorData::new(vec![30.0f32, -30.0], [1, 2]), &d),
            log_std: Tensor::<2>::from_data(TensorData::new(vec![-5.0f32, -5.0], [1, 2]), &d),
        };
        let (a, lp) = squash(&big, Tensor::<2>::zeros([1, 2], &d));
        assert!(values(a).unwrap().iter().all(|v| v.abs() <= 1.0));
        assert!(values(lp).unwrap()[0].is_finite());
    }
}
