//! Active calibration (§9b): a grid posterior over beta with a known reward,
//! its grid, prior, update and quantiles. The grid, its defaults and the
//! quantile rule are `fit`'s (§7b): one definition of each.

use crate::error::{check_beta, Error};
use crate::feedback::{self, Observation};
use crate::fit::grid_quantile;
use crate::fit::{BetaGrid, BetaRange, BETA_PRIOR_MEAN, BETA_PRIOR_SD};
use crate::math::{self, Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::posterior::MAX_HYPOTHESES;
use crate::world::World;
use glam::Vec4;

/// `out.len() >= 2` log-spaced betas from [`BETA_MIN`](crate::fit::BETA_MIN)
/// to [`BETA_MAX`](crate::fit::BETA_MAX): the points of the [`BetaGrid`] of
/// that many points over [`BetaRange::DEFAULT`] (at
/// [`BETA_GRID_POINTS`](crate::fit::BETA_GRID_POINTS) points,
/// [`BetaGrid::DEFAULT`]'s).
pub fn beta_grid(out: &mut [f32]) -> Result<(), Error> {
    let n = out.len();
    if !(2..=MAX_HYPOTHESES).contains(&n) {
        return Err(Error::HypothesisCount { count: n });
    }
    let grid = BetaGrid::new(BetaRange::DEFAULT, n, BETA_PRIOR_MEAN, BETA_PRIOR_SD)?;
    for (i, b) in out.iter_mut().enumerate() {
        *b = grid.beta(i);
    }
    Ok(())
}

/// Normalised log-prior of a grid: normal on `ln beta` with mean 0 and
/// standard deviation `sd`.
pub fn beta_log_prior(grid: &[f32], sd: f32, out: &mut [f32]) -> Result<(), Error> {
    if out.len() != grid.len() {
        return Err(Error::LengthMismatch {
            expected: grid.len(),
            got: out.len(),
        });
    }
    if !(sd.is_finite() && sd > 0.0) {
        return Err(Error::Parameter {
            what: "sd must be finite and > 0",
        });
    }
    if grid.iter().any(|&b| !(b.is_finite() && b > 0.0)) {
        return Err(Error::Parameter {
            what: "every grid point must be finite and > 0",
        });
    }
    for (o, &b) in out.iter_mut().zip(grid) {
        let z = math::ln(b) / sd;
        *o = -0.5 * z * z;
    }
    crate::posterior::normalise(out);
    Ok(())
}

/// Add the log-likelihood of a calibration observation of reward `theta` to
/// every grid point and renormalise. `ws` is a planning workspace (only
/// demonstrations use it). On error nothing has changed.
pub fn beta_grid_update(
    world: &World,
    theta: Vec4,
    grid: &[f32],
    logp: &mut [f32],
    obs: &Observation<'_>,
    ws: &mut [Lanes],
) -> Result<(), Error> {
    if logp.len() != grid.len() {
        return Err(Error::LengthMismatch {
            expected: grid.len(),
            got: logp.len(),
        });
    }
    for &b in grid {
        check_beta(b)?;
    }
    if !theta.is_finite() {
        return Err(Error::NotFinite);
    }
    obs.check(world)?;
    // Every grid point's scale before any is added to (what
    // `add_log_likelihoods` would reject at one of them, midway).
    for &b in grid {
        feedback::check_scale(world, &[theta], b, obs)?;
    }
    if let Observation::Demonstrations(demos) = *obs {
        let needed = plan::workspace_len(world);
        if ws.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "ws",
                needed,
                got: ws.len(),
            });
        }
        for (betas, out) in grid.chunks(LANES).zip(logp.chunks_mut(LANES)) {
            let params = LaneParams::new(&[theta; LANES][..betas.len()], betas)?;
            let ll = feedback::demonstrations_lanes(world, &params, &PlanSpec::UNBIASED, demos, ws);
            for (o, v) in out.iter_mut().zip(ll) {
                *o += v;
            }
        }
    } else {
        for (&b, o) in grid.iter().zip(logp.iter_mut()) {
            let mut v = [0.0f32];
            feedback::add_log_likelihoods(world, &[theta], b, obs, ws, &mut v)?;
            *o += v[0];
        }
    }
    crate::posterior::normalise(logp);
    Ok(())
}

/// Quantile `q` of a grid posterior over beta (§7b): each point's mass spread
/// uniformly in `ln beta` over its cell (edges halfway between neighbours, the
/// outer cells half a step beyond the ends), clipped to the grid's ends. The
/// grid must be ascending ([`Error::Parameter`] otherwise); `logp` need not
/// be normalised, but needs a finite maximum and no NaN
/// ([`Error::NotFinite`]).
///
/// The rule of [`BetaPosterior::quantile`](crate::fit::BetaPosterior::quantile)
/// (one implementation), on the cells of any ascending grid.
pub fn beta_grid_quantile(grid: &[f32], logp: &[f32], q: f32) -> Result<f32, Error> {
    let n = grid.len();
    if n == 0 || logp.len() != n {
        return Err(Error::LengthMismatch {
            expected: n,
            got: logp.len(),
        });
    }
    if !(0.0..=1.0).contains(&q) {
        return Err(Error::Parameter {
            what: "q must be in [0, 1]",
        });
    }
    if grid.iter().any(|&b| !(b.is_finite() && b > 0.0)) || grid.windows(2).any(|p| p[0] > p[1]) {
        return Err(Error::Parameter {
            what: "the grid must be ascending, finite and > 0",
        });
    }
    let x = |i: usize| math::ln64(f64::from(grid.get(i).copied().unwrap_or(1.0)));
    if n == 1 {
        return Ok(grid.first().copied().unwrap_or(1.0));
    }
    let top = logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !top.is_finite() || logp.iter().any(|l| l.is_nan()) {
        return Err(Error::NotFinite);
    }
    // Cell edges halfway between neighbours, the outer cells half a step
    // beyond the ends.
    let cell = |i: usize| {
        let lo = if i == 0 {
            x(0) - 0.5 * (x(1) - x(0))
        } else {
            0.5 * (x(i - 1) + x(i))
        };
        let hi = if i + 1 == n {
            x(n - 1) + 0.5 * (x(n - 1) - x(n - 2))
        } else {
            0.5 * (x(i) + x(i + 1))
        };
        (lo, hi - lo)
    };
    let v = grid_quantile(logp, f64::from(q), cell, x(0), x(n - 1));
    Ok(math::exp64(v) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{BETA_GRID_POINTS, BETA_MAX, BETA_MIN};

    /// One grid: the active grid of the default size is `fit`'s default grid
    /// bit for bit, from exactly `BETA_MIN` to exactly `BETA_MAX`.
    #[test]
    fn beta_grid_is_the_default_fit_grid_bit_for_bit() {
        let mut grid = [0.0f32; BETA_GRID_POINTS];
        beta_grid(&mut grid).unwrap();
        let fit = BetaGrid::DEFAULT;
        assert_eq!(fit.len(), grid.len());
        for (b, x) in grid.iter().enumerate() {
            assert_eq!(x.to_bits(), fit.beta(b).to_bits(), "point {b}");
        }
        assert_eq!((grid[0], grid[BETA_GRID_POINTS - 1]), (BETA_MIN, BETA_MAX));
        // Ten points per decade: beta = 1 is the middle point.
        assert!((grid[30] - 1.0).abs() < 1e-6);
    }

    /// One quantile rule: on the default grid the quantiles of
    /// [`beta_grid_quantile`] are those of a [`crate::fit::BetaPosterior`]
    /// (whose cells come from the exact log-spaced points rather than the
    /// f32 betas: a few ulps apart at most).
    #[test]
    fn beta_grid_quantile_agrees_with_the_fit_posterior_quantile() {
        let mut grid = [0.0f32; BETA_GRID_POINTS];
        beta_grid(&mut grid).unwrap();
        let mut rng = crate::rng::SplitMix64::new(3);
        for case in 0..200 {
            let mut logp = [0.0f32; BETA_GRID_POINTS];
            for l in logp.iter_mut() {
                let u = crate::rng::uniform64(&mut rng);
                *l = if u < 0.1 {
                    f32::NEG_INFINITY
                } else {
                    (-30.0 * crate::rng::uniform64(&mut rng)) as f32
                };
            }
            logp[case % BETA_GRID_POINTS] = 0.0;
            let post = crate::fit::BetaPosterior::new(BetaGrid::DEFAULT, &logp).unwrap();
            for q in [0.0f32, 0.05, 0.3, 0.5, 0.95, 1.0] {
                let a = beta_grid_quantile(&grid, &logp, q).unwrap();
                let b = post.quantile(q).unwrap();
                assert!((a / b - 1.0).abs() < 1e-5, "case {case} q {q}: {a} vs {b}");
            }
        }
    }
}
