//! Deterministic random streams. Every random draw in harness comes from an
//! RNG derived here from (suite seed, scenario key, episode, purpose), never
//! from a thread-local or OS RNG, so that results do not depend on thread
//! count or scheduling. The mixing is SplitMix64 over a stable FNV-1a hash of
//! the scenario key: both are fixed algorithms, unlike std's hasher.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

/// The RNG type used everywhere in harness.
pub type HarnessRng = ChaCha8Rng;

/// SplitMix64 finaliser: a bijective 64-bit mix.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Stable 64-bit FNV-1a hash of a string (scenario ids, agent names).
pub fn stable_hash(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.as_bytes() {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Combines seed material into one 64-bit seed.
pub fn mix(parts: &[u64]) -> u64 {
    parts
        .iter()
        .fold(0x005E_ED0F_4A55_u64, |acc, p| splitmix64(acc ^ splitmix64(*p)))
}

/// The RNG of one (suite seed, scenario, episode) for one purpose
/// (e.g. "agent", "scene"): independent streams that never overlap in use.
pub fn derive_rng(suite_seed: u64, scenario_key: &str, episode: u64, purpose: &str) -> HarnessRng {
    HarnessRng::seed_from_u64(mix(&[
        suite_seed,
        stable_hash(scenario_key),
        episode,
        stable_hash(purpose),
    ]))
}

/// An RNG from a plain 64-bit seed (generators keyed by (seed, index)).
pub fn rng_from_seed(seed: u64) -> HarnessRng {
    HarnessRng::seed_from_u64(splitmix64(seed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn derived_streams_are_reproducible_and_distinct() {
        let mut a = derive_rng(7, "proc/0001", 0, "agent");
        let mut b = derive_rng(7, "proc/0001", 0, "agent");
        let mut c = derive_rng(7, "proc/0001", 1, "agent");
        let xa: u64 = a.next_u64();
        assert_eq!(xa, b.next_u64());
        assert_ne!(xa, c.next_u64());
    }

    #[test]
    fn stable_hash_is_fixed() {
        // FNV-1a of "a" is a published constant; pinning it catches accidental changes.
        assert_eq!(stable_hash("a"), 0xaf63_dc4c_8601_ec8c);
    }
}

/// Uniform in [0, 1) from the top 53 bits of one draw: the one formula
/// every seeded uniform in harness uses (a distribution crate's algorithm
/// could change between versions and with it every result).
#[inline]
pub fn unit_f64(rng: &mut HarnessRng) -> f64 {
    use rand::Rng as _;
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// An index uniform in `0..n` (n > 0) from one draw, by the multiply-shift
/// map (no modulo bias worth the name at the sizes resampled here); the one
/// formula resampling in the reports uses.
#[inline]
pub fn index_below(rng: &mut HarnessRng, n: usize) -> usize {
    use rand::Rng as _;
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}
