//! The beta range searched by the fits and the log-spaced beta grid with a
//! normal prior on `log beta` (§7a, §7b, §7c): the defaults of the spec and
//! the grid's points. These are their only definitions: [`BetaRange::DEFAULT`],
//! [`BetaGrid::DEFAULT`], the grid of [`crate::active::beta_grid`] and the C
//! ABI's `BF_BETA_GRID_*` are made of them.

use crate::error::Error;
use crate::math;

/// Smallest beta of the default range and grid (§7a, §7b): `0.001`.
pub const BETA_MIN: f32 = 1.0e-3;
/// Largest beta of the default range and grid (§7a, §7b): `1000`.
pub const BETA_MAX: f32 = 1.0e3;
/// Points of the default grid (§7b): 61, ten per decade.
pub const BETA_GRID_POINTS: usize = 61;
/// Mean of the default prior on `ln beta` (§7b): `ln 1`.
pub const BETA_PRIOR_MEAN: f32 = 0.0;
/// Standard deviation of the default prior on `ln beta` (§7b).
pub const BETA_PRIOR_SD: f32 = 2.0;

/// The interval `[beta_min, beta_max]` searched for beta.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaRange {
    pub(super) min: f32,
    pub(super) max: f32,
}

impl Default for BetaRange {
    fn default() -> Self {
        BetaRange::DEFAULT
    }
}

impl BetaRange {
    /// The spec's default `[0.001, 1000]`: [`BETA_MIN`], [`BETA_MAX`].
    pub const DEFAULT: BetaRange = BetaRange {
        min: BETA_MIN,
        max: BETA_MAX,
    };

    /// A range with finite `0 < min < max`.
    pub fn new(min: f32, max: f32) -> Result<Self, Error> {
        if !(min.is_finite() && max.is_finite() && min > 0.0 && min < max) {
            return Err(Error::BetaBounds);
        }
        Ok(BetaRange { min, max })
    }

    /// `beta_min`.
    pub fn min(&self) -> f32 {
        self.min
    }

    /// `beta_max`.
    pub fn max(&self) -> f32 {
        self.max
    }

    /// `log beta` of point `k` of an `n`-point log-spaced grid over the range
    /// (the last point is `ln max` exactly).
    pub(super) fn log_point(&self, k: usize, n: usize) -> f64 {
        let lo = math::ln64(f64::from(self.min));
        let hi = math::ln64(f64::from(self.max));
        if k + 1 >= n {
            hi
        } else {
            lo + (hi - lo) * k as f64 / (n - 1) as f64
        }
    }
}

/// A log-spaced beta grid with a normal prior on `log beta` (§7b, §7c).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaGrid {
    pub(super) range: BetaRange,
    pub(super) points: usize,
    pub(super) prior_mean: f32,
    pub(super) prior_sd: f32,
}

impl Default for BetaGrid {
    fn default() -> Self {
        BetaGrid::DEFAULT
    }
}

impl BetaGrid {
    /// 61 points over `[0.001, 1000]`, prior mean `log 1`, sd 2:
    /// [`BETA_GRID_POINTS`] over [`BetaRange::DEFAULT`], [`BETA_PRIOR_MEAN`],
    /// [`BETA_PRIOR_SD`].
    pub const DEFAULT: BetaGrid = BetaGrid {
        range: BetaRange::DEFAULT,
        points: BETA_GRID_POINTS,
        prior_mean: BETA_PRIOR_MEAN,
        prior_sd: BETA_PRIOR_SD,
    };

    /// `points >= 2` log-spaced values over `range`; the prior on `log beta`
    /// is normal with mean `prior_mean` and standard deviation `prior_sd > 0`.
    pub fn new(
        range: BetaRange,
        points: usize,
        prior_mean: f32,
        prior_sd: f32,
    ) -> Result<Self, Error> {
        BetaRange::new(range.min, range.max)?;
        if points < 2 {
            return Err(Error::BetaGridPoints { points });
        }
        if !(prior_mean.is_finite() && prior_sd.is_finite() && prior_sd > 0.0) {
            return Err(Error::Parameter {
                what: "prior_mean must be finite, prior_sd finite and > 0",
            });
        }
        Ok(BetaGrid {
            range,
            points,
            prior_mean,
            prior_sd,
        })
    }

    /// Number of grid points `B`.
    pub fn len(&self) -> usize {
        self.points
    }

    /// Never true: a grid has at least two points.
    pub fn is_empty(&self) -> bool {
        self.points == 0
    }

    /// The range.
    pub fn range(&self) -> BetaRange {
        self.range
    }

    /// `log beta_b`.
    pub fn log_beta(&self, b: usize) -> f64 {
        self.range.log_point(b, self.points)
    }

    /// `beta_b`.
    pub fn beta(&self, b: usize) -> f32 {
        math::exp64(self.log_beta(b)) as f32
    }

    /// Log of the grid spacing in `log beta`.
    pub(super) fn step(&self) -> f64 {
        (self.log_beta(self.points - 1) - self.log_beta(0)) / (self.points - 1) as f64
    }

    /// Unnormalised log prior of point `b`: `-0.5 ((log beta_b - mean) / sd)^2`.
    pub(super) fn raw_log_prior(&self, b: usize) -> f64 {
        let z = (self.log_beta(b) - f64::from(self.prior_mean)) / f64::from(self.prior_sd);
        -0.5 * z * z
    }

    /// `ln sum_b exp(raw_log_prior(b))`.
    pub(super) fn prior_norm(&self) -> f64 {
        let m = (0..self.points)
            .map(|b| self.raw_log_prior(b))
            .fold(f64::NEG_INFINITY, f64::max);
        let s: f64 = (0..self.points)
            .map(|b| math::exp64(self.raw_log_prior(b) - m))
            .sum();
        m + math::ln64(s)
    }

    /// Normalised log prior of point `b` over the grid.
    pub fn log_prior(&self, b: usize) -> f32 {
        (self.raw_log_prior(b) - self.prior_norm()) as f32
    }
}

/// The quantile rule of a grid posterior (§7b), in `log beta`: each point's
/// mass spread uniformly over its cell `[lo, lo + width)` (`cell(b)` gives
/// `(lo, width)`; cells in ascending order), the piecewise-linear CDF
/// inverted at `q`, the result clipped to `[first, last]` (the first and last
/// points). When rounding leaves the summed masses short of `q` (`q` at or
/// near 1) the answer is the CDF's end: the upper edge of the last cell with
/// mass, clipped. `logp` need not be normalised but needs a finite maximum
/// (callers check). The one implementation of the rule: a [`BetaGrid`]'s
/// posterior ([`super::BetaPosterior::quantile`]) passes its equal cells, and
/// [`crate::active::beta_grid_quantile`] the cells of any ascending grid.
// max/min instead of clamp on purpose: clamp asserts its bounds (a panic path).
#[allow(clippy::manual_clamp)]
pub(crate) fn grid_quantile(
    logp: &[f32],
    q: f64,
    cell: impl Fn(usize) -> (f64, f64),
    first: f64,
    last: f64,
) -> f64 {
    let m = logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f64 = logp.iter().map(|&l| math::exp64(f64::from(l - m))).sum();
    let mut cum = 0.0f64;
    let mut last_with_mass = None;
    for (b, &l) in logp.iter().enumerate() {
        let p = math::exp64(f64::from(l - m)) / total;
        if p > 0.0 {
            if cum + p >= q {
                let (lo, width) = cell(b);
                let x = lo + width * ((q - cum) / p).max(0.0).min(1.0);
                return x.max(first).min(last);
            }
            last_with_mass = Some(b);
        }
        cum += p;
    }
    // The CDF reaches 1 at the upper edge of the last cell with mass.
    let x = last_with_mass.map_or(last, |b| {
        let (lo, width) = cell(b);
        lo + width
    });
    x.max(first).min(last)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::BetaPosterior;

    /// The mass ends at point 29 of the default grid: every quantile, `q = 1`
    /// included, lies at or below the upper edge of its cell. (With the
    /// normalised masses summing to just under 1 in f64, `q = 1` used to run
    /// past the last point with mass and return the grid's end, 1000.)
    #[test]
    fn the_top_quantile_stays_in_the_last_cell_with_mass() {
        let grid = BetaGrid::DEFAULT;
        let h = grid.step();
        let edge = math::exp64(grid.log_beta(29) + 0.5 * h) as f32;
        let mut reached_the_edge = 0;
        for k in 0..2000 {
            let mut logp = [f32::NEG_INFINITY; BETA_GRID_POINTS];
            for (i, l) in logp.iter_mut().enumerate().take(30).skip(10) {
                *l = -(((i * 7 + k * 13) % 17) as f32) * 0.37;
            }
            let post = BetaPosterior::new(grid, &logp).unwrap();
            let top = post.quantile(1.0).unwrap();
            assert!(top <= edge, "pattern {k}: {top} above {edge}");
            assert!(post.quantile(0.999).unwrap() <= top);
            if top == edge {
                reached_the_edge += 1;
            }
        }
        assert!(reached_the_edge > 0);
    }
}
