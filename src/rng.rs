//! A small seeded PRNG and the sampling helpers built on it.
//!
//! The library owns no entropy: every sampler takes a `rand_core::RngCore`.
//! [`SplitMix64`] is provided so that firmware and tests have a deterministic,
//! dependency-free generator seeded from a `u64`.

use rand_core::{impls, RngCore, SeedableRng};

/// SplitMix64 (Steele, Lea, Flood 2014): 64 bits of state, passes BigCrush,
/// one multiply-xorshift chain per output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded from a `u64`.
    pub const fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }
}

impl RngCore for SplitMix64 {
    fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn fill_bytes(&mut self, dest: &mut [u8]) {
        impls::fill_bytes_via_next(self, dest)
    }
}

impl SeedableRng for SplitMix64 {
    type Seed = [u8; 8];
    fn from_seed(seed: Self::Seed) -> Self {
        SplitMix64::new(u64::from_le_bytes(seed))
    }
    fn seed_from_u64(state: u64) -> Self {
        SplitMix64::new(state)
    }
}

/// A uniform `f32` in `[0, 1)` with 24 random bits.
#[inline]
pub fn uniform(rng: &mut dyn RngCore) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// A uniform `f64` in `[0, 1)` with 53 random bits.
#[inline]
pub fn uniform64(rng: &mut dyn RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// Sample an index with probability proportional to `exp(logits[i])`. The
/// logits need not be normalised; the maximum is subtracted. Returns 0 for an
/// empty slice.
pub fn sample_log_weights(logits: &[f32], rng: &mut dyn RngCore) -> usize {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !m.is_finite() {
        return 0;
    }
    let total: f64 = logits
        .iter()
        .map(|&l| crate::math::exp64(f64::from(l - m)))
        .sum();
    let mut u = uniform64(rng) * total;
    for (i, &l) in logits.iter().enumerate() {
        u -= crate::math::exp64(f64::from(l - m));
        if u < 0.0 {
            return i;
        }
    }
    // Rounding left a sliver: return the last index of positive weight.
    logits.iter().rposition(|&l| l - m > -1.0e30).unwrap_or(0)
}

/// Sample an index with probability proportional to `weights[i] >= 0`.
pub fn sample_weights(weights: &[f32], rng: &mut dyn RngCore) -> usize {
    let total: f64 = weights.iter().map(|&w| f64::from(w.max(0.0))).sum();
    let mut u = uniform64(rng) * total;
    for (i, &w) in weights.iter().enumerate() {
        u -= f64::from(w.max(0.0));
        if u < 0.0 {
            return i;
        }
    }
    weights.iter().rposition(|&w| w > 0.0).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_the_reference_sequence_for_seed_zero() {
        // Reference values of SplitMix64 from seed 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next_u64(), 0x6e78_9e6a_a1b9_65f4);
        assert_eq!(r.next_u64(), 0x06c4_5d18_8009_454f);
    }

    #[test]
    fn uniform_mean_and_variance_match_the_uniform_distribution() {
        let mut r = SplitMix64::new(42);
        let n = 100_000;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let u = f64::from(uniform(&mut r));
            assert!((0.0..1.0).contains(&u));
            s += u;
            s2 += u * u;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        // Standard error of the mean: sqrt(1/12 / n) = 9.1e-4.
        assert!((mean - 0.5).abs() < 4.0e-3);
        assert!((var - 1.0 / 12.0).abs() < 2.0e-3);
    }

    #[test]
    fn sample_log_weights_frequencies_match_softmax_probabilities() {
        let logits = [0.0f32, 1.0, -1.0, 2.0];
        let z: f64 = logits.iter().map(|&l| f64::from(l).exp()).sum();
        let mut counts = [0usize; 4];
        let mut r = SplitMix64::new(7);
        let n = 200_000;
        for _ in 0..n {
            counts[sample_log_weights(&logits, &mut r)] += 1;
        }
        for (i, &c) in counts.iter().enumerate() {
            let p = f64::from(logits[i]).exp() / z;
            let sd = (p * (1.0 - p) / n as f64).sqrt();
            assert!((c as f64 / n as f64 - p).abs() < 5.0 * sd, "index {i}");
        }
    }
}
