//! Hypothesis space and the exact posterior over it (MODEL.md §6).
//!
//! The posterior borrows caller storage: the hypotheses (`&[Vec4]`) and one
//! log-weight per hypothesis (`&mut [f32]`). An update validates its whole
//! input first, so a failed update leaves the weights exactly as they were.
//!
//! The hypothesis space itself (the super-Fibonacci spiral, the check of a
//! hypothesis list) is [`crate::hypotheses`] and normalisation is
//! [`crate::math::normalise`], below both this module and
//! [`crate::policy_cache`]; both are re-exported here.

use crate::error::{check_beta, Error};
use crate::feedback::{self, Observation};
pub use crate::hypotheses::{
    check_hypotheses, super_fibonacci, super_fibonacci_point, MAX_HYPOTHESES,
};
use crate::math::{self, Lanes};
pub use crate::math::{log_sum_exp_lanes, normalise};
use crate::policy_cache::PolicyCache;
use crate::world::{Trajectory, World};
use glam::Vec4;

/// An exact posterior over a finite hypothesis space, in caller storage.
///
/// ```
/// use betafit::posterior::super_fibonacci;
/// use betafit::{Observation, Posterior, Preference, Trajectory, Vec4, World};
///
/// let mut colours = [0u8; 100];
/// colours[1] = 1; // cell 1 blue, the rest red
/// let world = World::paper(&colours);
///
/// // 64 reward hypotheses on the unit sphere, and a uniform prior over them.
/// let mut thetas = [Vec4::ZERO; 64];
/// super_fibonacci(&mut thetas);
/// let mut logw = [0.0f32; 64];
/// let mut post = Posterior::uniform(&thetas, &mut logw)?;
/// let prior = post.summary();
/// assert!((prior.entropy - 64f32.ln()).abs() < 1e-4);
///
/// // The person prefers landing on red (down to cell 10) to blue (right to 1),
/// // five times; only demonstrations need a planning workspace.
/// let red = Trajectory::new(&[0, 10], &[1])?;
/// let blue = Trajectory::new(&[0, 1], &[3])?;
/// let obs = Observation::Comparison { a: &red, b: &blue, preferred: Preference::A };
/// for _ in 0..5 {
///     post.update(&world, 2.0, &obs, &mut [])?;
/// }
/// let after = post.summary();
/// assert!(after.entropy < prior.entropy);
/// assert!(after.mean.x > after.mean.y); // red's weight above blue's
/// let total: f32 = post.log_weights().iter().map(|w| w.exp()).sum();
/// assert!((total - 1.0).abs() < 1e-4);
///
/// // A failed update (here a negative beta) leaves the weights as they were.
/// let before = post.log_weights().to_vec();
/// assert!(post.update(&world, -1.0, &obs, &mut []).is_err());
/// assert_eq!(post.log_weights(), &before[..]);
/// # Ok::<(), betafit::Error>(())
/// ```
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

    #[test]
    fn uniform_prior_has_entropy_log_n() {
        let mut pts = [Vec4::ZERO; 64];
        super_fibonacci(&mut pts);
        let mut w = [0.0; 64];
        let p = Posterior::uniform(&pts, &mut w).unwrap();
        assert!((p.summary().entropy - 64f32.ln()).abs() < 1e-5);
    }
}
