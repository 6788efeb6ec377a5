//! Random draws used by the generator, written out here (instead of
//! relying on a distribution crate's algorithms) so a scene depends only on
//! the ChaCha stream of `harness_core::rng` and these formulas: the corpus
//! stays bit-identical across dependency upgrades.

use harness_core::rng::HarnessRng;
use rand::Rng;

/// Uniform in [0, 1) with 53 random bits.
#[inline]
pub fn unit(rng: &mut HarnessRng) -> f64 {
    harness_core::rng::unit_f64(rng)
}

/// Uniform in [lo, hi) (lo when the interval is empty).
#[inline]
pub fn uniform(rng: &mut HarnessRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo).max(0.0) * unit(rng)
}

/// True with probability p.
#[inline]
pub fn chance(rng: &mut HarnessRng, p: f64) -> bool {
    unit(rng) < p
}

/// Uniform integer in [lo, hi] (lo when hi < lo).
#[inline]
pub fn int_in(rng: &mut HarnessRng, lo: i64, hi: i64) -> i64 {
    if hi <= lo {
        return lo;
    }
    let span = (hi - lo) as u64 + 1;
    lo + (rng.next_u64() % span) as i64
}

/// Standard normal (Box-Muller).
pub fn normal(rng: &mut HarnessRng) -> f64 {
    let u1 = unit(rng).max(1e-300);
    let u2 = unit(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Normal with mean and standard deviation, clipped to [lo, hi].
pub fn normal_clipped(rng: &mut HarnessRng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    (mean + sd * normal(rng)).clamp(lo, hi)
}

/// Index drawn with probability proportional to `weights` (non-negative,
/// positive sum); the last positive index absorbs rounding.
pub fn weighted(rng: &mut HarnessRng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = unit(rng) * total;
    let mut last = 0;
    for (i, w) in weights.iter().enumerate() {
        if *w > 0.0 {
            last = i;
            if u < *w {
                return i;
            }
            u -= w;
        }
    }
    last
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::rng::rng_from_seed;

    #[test]
    fn draws_stay_in_range() {
        let mut rng = rng_from_seed(3);
        for _ in 0..1000 {
            let u = uniform(&mut rng, 2.0, 3.0);
            assert!((2.0..3.0).contains(&u));
            let k = int_in(&mut rng, -2, 2);
            assert!((-2..=2).contains(&k));
            assert_ne!(weighted(&mut rng, &[0.0, 1.0, 0.0, 2.0]), 0);
        }
        assert_eq!(int_in(&mut rng, 5, 5), 5);
    }
}
