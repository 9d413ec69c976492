//! Hypothesis space and the exact posterior over it (MODEL.md §6).
//!
//! The posterior borrows caller storage: the hypotheses (`&[Vec4]`) and one
//! log-weight per hypothesis (`&mut [f32]`). An update validates its whole
//! input first, so a failed update leaves the weights exactly as they were.

use crate::error::{check_beta, Error};
use crate::feedback::{self, Observation};
use crate::math::{self, BlockKernel, KernelBlock, Lanes, LANES};
use crate::policy_cache::PolicyCache;
use crate::world::{Trajectory, World};
use glam::Vec4;

/// Largest number of hypotheses.
pub const MAX_HYPOTHESES: usize = 4096;

/// `phi` of the super-Fibonacci spiral: `sqrt(2)`.
const SF_PHI: f64 = core::f64::consts::SQRT_2;
/// `psi` of the super-Fibonacci spiral: the root of `x^4 = x + 4`.
const SF_PSI: f64 = 1.533_751_168_755_204_3;

/// Fill `out` with the `N = out.len()` points of the super-Fibonacci spiral on
/// the unit sphere in R^4 (Alexa, CVPR 2022), computed in f64, rounded to f32.
pub fn super_fibonacci(out: &mut [Vec4]) {
    let n = out.len();
    for (i, p) in out.iter_mut().enumerate() {
        *p = super_fibonacci_point(i, n);
    }
}

/// Point `i` of the `n`-point super-Fibonacci spiral (see [`super_fibonacci`]),
/// for callers that fill a hypothesis space piece by piece.
pub fn super_fibonacci_point(i: usize, n: usize) -> Vec4 {
    let n = n as f64;
    let two_pi = 2.0 * core::f64::consts::PI;
    let s = i as f64 + 0.5;
    let r = math::sqrt64(s / n);
    let big_r = math::sqrt64(1.0 - s / n);
    let alpha = two_pi * s / SF_PHI;
    let psi = two_pi * s / SF_PSI;
    Vec4::new(
        (r * math::sin64(alpha)) as f32,
        (r * math::cos64(alpha)) as f32,
        (big_r * math::sin64(psi)) as f32,
        (big_r * math::cos64(psi)) as f32,
    )
}

/// Check a hypothesis list: `1..=MAX_HYPOTHESES` finite vectors.
pub fn check_hypotheses(thetas: &[Vec4]) -> Result<(), Error> {
    if thetas.is_empty() || thetas.len() > MAX_HYPOTHESES {
        return Err(Error::HypothesisCount {
            count: thetas.len(),
        });
    }
    if thetas.iter().any(|t| !t.is_finite()) {
        return Err(Error::NotFinite);
    }
    Ok(())
}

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

/// An exact posterior over a finite hypothesis space, in caller storage.
#[derive(Debug)]
pub struct Posterior<'a> {
    thetas: &'a [Vec4],
    logw: &'a mut [f32],
    /// Largest `|theta_c|` (bounds every return in an update's scale check;
    /// found once, as the hypotheses are borrowed for the posterior's life).
    theta_max: f32,
}

impl<'a> Posterior<'a> {
    /// A posterior with the uniform prior `log w_i = -log N`.
    pub fn uniform(thetas: &'a [Vec4], logw: &'a mut [f32]) -> Result<Self, Error> {
        check_hypotheses(thetas)?;
        if logw.len() != thetas.len() {
            return Err(Error::LengthMismatch {
                expected: thetas.len(),
                got: logw.len(),
            });
        }
        let v = -math::ln(thetas.len() as f32);
        logw.fill(v);
        Ok(Posterior {
            thetas,
            logw,
            theta_max: feedback::theta_max(thetas),
        })
    }

    /// A posterior with a given prior (log-weights, normalised here).
    pub fn with_prior(thetas: &'a [Vec4], logw: &'a mut [f32]) -> Result<Self, Error> {
        check_hypotheses(thetas)?;
        if logw.len() != thetas.len() {
            return Err(Error::LengthMismatch {
                expected: thetas.len(),
                got: logw.len(),
            });
        }
        if logw.iter().any(|w| w.is_nan() || *w == f32::INFINITY)
            || logw.iter().all(|w| *w == f32::NEG_INFINITY)
        {
            return Err(Error::NotFinite);
        }
        normalise(logw);
        Ok(Posterior {
            thetas,
            logw,
            theta_max: feedback::theta_max(thetas),
        })
    }

    /// The hypotheses.
    pub fn hypotheses(&self) -> &[Vec4] {
        self.thetas
    }

    /// The normalised log-weights.
    pub fn log_weights(&self) -> &[f32] {
        self.logw
    }

    /// Number of hypotheses.
    pub fn len(&self) -> usize {
        self.thetas.len()
    }

    /// Never true: a posterior has at least one hypothesis.
    pub fn is_empty(&self) -> bool {
        self.thetas.is_empty()
    }

    /// Update with one observation under the rationality `beta` of its type:
    /// `log w_i += log P(obs | theta_i, beta)`, then renormalise. `ws` is the
    /// planning workspace ([`crate::plan::workspace_len`] lanes, only used by demonstrations). On
    /// error nothing has changed.
    pub fn update(
        &mut self,
        world: &World,
        beta: f32,
        obs: &Observation<'_>,
        ws: &mut [Lanes],
    ) -> Result<(), Error> {
        // Validates everything before it adds anything.
        feedback::add_with_bound(world, self.thetas, self.theta_max, beta, obs, ws, self.logw)?;
        normalise(self.logw);
        Ok(())
    }

    /// Update with demonstrations through a [`PolicyCache`] built for this
    /// posterior's hypotheses, `world` and `beta`: the same result as
    /// [`update`](Self::update) with [`Observation::Demonstrations`] (within
    /// f32 rounding of the log-policies), in `O(N L)` additions for `L`
    /// demonstrated steps. Checks the cache matches
    /// ([`Error::CacheMismatch`]) and every demonstration is valid; on error
    /// nothing has changed.
    pub fn update_cached(
        &mut self,
        world: &World,
        beta: f32,
        demos: &[Trajectory],
        cache: &PolicyCache<'_>,
    ) -> Result<(), Error> {
        check_beta(beta)?;
        cache.check_update(world, self.thetas, beta, demos, self.logw.len())?;
        // Valid, and every added term finite: the largest weight stays finite.
        cache.accumulate(demos, self.logw);
        normalise(self.logw);
        Ok(())
    }

    /// Add arbitrary log-likelihoods (one per hypothesis) and renormalise.
    pub fn add_log_likelihoods(&mut self, loglik: &[f32]) -> Result<(), Error> {
        if loglik.len() != self.logw.len() {
            return Err(Error::LengthMismatch {
                expected: self.logw.len(),
                got: loglik.len(),
            });
        }
        if loglik.iter().any(|x| x.is_nan() || *x == f32::INFINITY) {
            return Err(Error::NotFinite);
        }
        // Every hypothesis ruled out: refuse before touching the weights (an
        // undo by subtraction is not exact, and -inf - -inf is NaN).
        if self
            .logw
            .iter()
            .zip(loglik)
            .all(|(w, l)| *w + *l == f32::NEG_INFINITY)
        {
            return Err(Error::NotFinite);
        }
        for (w, l) in self.logw.iter_mut().zip(loglik) {
            *w += l;
        }
        normalise(self.logw);
        Ok(())
    }

    /// Reset to the uniform prior.
    pub fn reset(&mut self) {
        let v = -math::ln(self.thetas.len() as f32);
        self.logw.fill(v);
    }

    /// Summaries of the posterior.
    pub fn summary(&self) -> Summary {
        summarise(self.thetas, self.logw)
    }
}

/// Posterior mean, MAP index and entropy (§6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// `sum_i w_i theta_i` (not renormalised).
    pub mean: Vec4,
    /// Index of the largest weight (lowest index on ties).
    pub map: usize,
    /// Shannon entropy in nats, with `0 log 0 = 0`.
    pub entropy: f32,
}

/// Summaries of normalised log-weights over hypotheses (equal lengths).
pub fn summarise(thetas: &[Vec4], logw: &[f32]) -> Summary {
    let mut mean = Vec4::ZERO;
    let mut entropy = 0.0f32;
    let mut map = 0usize;
    let mut best = f32::NEG_INFINITY;
    for (i, (&th, &lw)) in thetas.iter().zip(logw).enumerate() {
        let w = math::exp(lw);
        mean += w * th;
        if w > 0.0 {
            entropy -= w * lw;
        }
        if lw > best {
            best = lw;
            map = i;
        }
    }
    Summary {
        mean,
        map,
        entropy: entropy.max(0.0),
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
    fn super_fibonacci_points_have_unit_norm_and_mean_near_zero() {
        let mut pts = [Vec4::ZERO; 1000];
        super_fibonacci(&mut pts);
        let mut mean = Vec4::ZERO;
        for p in &pts {
            assert!((p.length() - 1.0).abs() < 1e-6);
            mean += *p / 1000.0;
        }
        assert!(mean.length() < 2e-3);
    }

    #[test]
    fn uniform_prior_has_entropy_log_n() {
        let mut pts = [Vec4::ZERO; 64];
        super_fibonacci(&mut pts);
        let mut w = [0.0; 64];
        let p = Posterior::uniform(&pts, &mut w).unwrap();
        assert!((p.summary().entropy - 64f32.ln()).abs() < 1e-5);
    }

    #[test]
    fn log_sum_exp_lanes_matches_f64_sum_on_odd_lengths() {
        let xs: [f32; 13] = core::array::from_fn(|i| (i as f32) * 0.7 - 3.0);
        let exact = xs.iter().map(|&x| f64::from(x).exp()).sum::<f64>().ln();
        assert!((f64::from(log_sum_exp_lanes(&xs)) - exact).abs() < 1e-5);
    }
}
