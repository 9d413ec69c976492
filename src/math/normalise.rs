//! Normalisation of log-weights (`ln sum exp` subtracted), in two precisions
//! ([`normalise`], the posterior's SIMD kernel; [`normalise_accurate`], f64
//! sums for the fits' grids), and the lane-wise log-sum-exp: below the
//! posterior, the policy cache and the fits, which all normalise (re-exported
//! from [`crate::posterior`], where they lived).

use super::{BlockKernel, KernelBlock, Lanes, LANES};
use crate::math;

/// `ln sum_i exp(x_i)` over a slice, with the maximum subtracted, using the
/// lane-wise exponential. `-inf` for an empty slice.
pub fn log_sum_exp_lanes(xs: &[f32]) -> f32 {
    let m = xs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !m.is_finite() {
        return m;
    }
    let (chunks, rest) = xs.as_chunks::<LANES>();
    let mut acc = [0.0f32; LANES];
    for c in chunks {
        let mut x: Lanes = [0.0; LANES];
        for l in 0..LANES {
            x[l] = c[l] - m;
        }
        let e = math::exp_lanes(&x);
        for l in 0..LANES {
            acc[l] += e[l];
        }
    }
    let mut total: f32 = acc.iter().sum();
    for &r in rest {
        total += math::fast_exp(r - m);
    }
    m + math::ln(total)
}

/// Subtract `ln sum exp(logw)` so that the weights sum to one.
///
/// The maximum is subtracted first (exactly, for the largest weights), then
/// the small `ln sum exp(logw - max)`: subtracting `max + ln sum` in one step
/// would round the `ln sum` to the ulp of `max` (2e-3 at `max = -2e4`, which a
/// batch of demonstrations at `beta = 1000` reaches).
///
/// Runs on the best block type the CPU has (`math::run_kernel`); every
/// copy performs the same operations per lane in the same order, so the
/// result is the same bits on each.
pub fn normalise(logw: &mut [f32]) {
    math::run_kernel(Normalise { logw });
}

/// [`normalise`]'s kernel: the maximum, then `exp` and the sum per lane
/// (lanes added in order, then the tail), then the subtraction.
struct Normalise<'a> {
    logw: &'a mut [f32],
}

impl BlockKernel for Normalise<'_> {
    type Output = ();

    #[inline(always)]
    fn run<B: KernelBlock>(self) {
        let logw = self.logw;
        let m = {
            let (chunks, rest) = logw.as_chunks::<LANES>();
            let mut acc = B::splat(f32::NEG_INFINITY);
            for c in chunks {
                acc = acc.max(B::load(c));
            }
            let mut lanes = [0.0f32; LANES];
            acc.store(&mut lanes);
            lanes
                .iter()
                .chain(rest)
                .copied()
                .fold(f32::NEG_INFINITY, math::fmax)
        };
        if !m.is_finite() {
            return;
        }
        let (chunks, rest) = logw.as_chunks_mut::<LANES>();
        let mb = B::splat(m);
        let mut acc = B::splat(0.0);
        for c in chunks.iter_mut() {
            let x = B::load(c).sub(mb);
            x.store(c);
            acc = acc.add(math::exp_block(x));
        }
        let mut lanes = [0.0f32; LANES];
        acc.store(&mut lanes);
        let mut total: f32 = lanes.iter().sum();
        for r in rest.iter_mut() {
            *r -= m;
            total += math::fast_exp(*r);
        }
        let z = math::ln(total);
        let zb = B::splat(z);
        for c in chunks.iter_mut() {
            B::load(c).sub(zb).store(c);
        }
        for w in rest.iter_mut() {
            *w -= z;
        }
    }
}

/// Normalise log values in place: subtract `ln sum exp(logp)`, summed in f64
/// with `libm`'s exponential (the fits' grid posteriors and the marginal
/// learner's reward posterior).
///
/// Not [`normalise`], which computes the same quantity but
/// not the same bits: that is the reward posterior's SIMD kernel (the
/// polynomial `exp` of `math`, f32 lane sums, the maximum and the log-sum
/// subtracted in two f32 steps), made for thousands of weights after every
/// update; this one runs once per fit over a grid of at most a few hundred
/// points, so its sum is the accurate one. On random inputs the two agree to
/// within 4e-6 but differ in the last bits of about one value in eight, so
/// one in place of the other would change every `fit_bayes`, `BetaPosterior`
/// and `MarginalLearner` result (and their C ABI counterparts).
pub fn normalise_accurate(logp: &mut [f32]) {
    let m = logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !m.is_finite() {
        return;
    }
    let s: f64 = logp.iter().map(|&l| math::exp64(f64::from(l - m))).sum();
    let z = f64::from(m) + math::ln64(s);
    for l in logp.iter_mut() {
        *l = (f64::from(*l) - z) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `normalise` on the run-time selected block equals the portable copy
    /// bit for bit (tails of every length, `-inf` weights), and the weights
    /// then sum to one against an f64 log-sum-exp.
    #[test]
    fn normalise_gives_the_same_bits_on_every_block_type_and_sums_to_one() {
        for n in [1usize, 7, 8, 9, 63, 1000, 1003] {
            let logw: std::vec::Vec<f32> = (0..n)
                .map(|i| {
                    if i % 11 == 5 {
                        f32::NEG_INFINITY
                    } else {
                        -30.0 + 0.37 * (i % 97) as f32 - 1e-3 * i as f32
                    }
                })
                .collect();
            let (mut a, mut p) = (logw.clone(), logw.clone());
            math::run_kernel(Normalise { logw: &mut a });
            math::run_kernel_portable(Normalise { logw: &mut p });
            for (x, y) in a.iter().zip(&p) {
                assert_eq!(x.to_bits(), y.to_bits(), "n {n}");
            }
            let sum: f64 = a.iter().map(|&w| f64::from(w).exp()).sum();
            assert!((sum - 1.0).abs() < 1e-5, "n {n}: {sum}");
        }
    }

    #[test]
    fn log_sum_exp_lanes_matches_f64_sum_on_odd_lengths() {
        let xs: [f32; 13] = core::array::from_fn(|i| (i as f32) * 0.7 - 3.0);
        let exact = xs.iter().map(|&x| f64::from(x).exp()).sum::<f64>().ln();
        assert!((f64::from(log_sum_exp_lanes(&xs)) - exact).abs() < 1e-5);
    }
}
