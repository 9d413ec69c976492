//! Active calibration (§9b): a grid posterior over beta with a known reward,
//! its grid, prior, update and quantiles.

use crate::error::{check_beta, Error};
use crate::feedback::{self, Observation};
use crate::math::{self, Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::posterior::MAX_HYPOTHESES;
use crate::world::World;
use glam::Vec4;

/// Smallest beta of the default grid (§7b).
pub const BETA_MIN: f32 = 1.0e-3;
/// Largest beta of the default grid (§7b).
pub const BETA_MAX: f32 = 1.0e3;
/// Points of the default grid (§7b).
pub const BETA_GRID_POINTS: usize = 61;
/// Standard deviation of the default prior on `ln beta` (§7b), mean `ln 1`.
pub const BETA_PRIOR_SD: f32 = 2.0;

/// `out.len() >= 2` log-spaced betas over `[BETA_MIN, BETA_MAX]`.
pub fn beta_grid(out: &mut [f32]) -> Result<(), Error> {
    let n = out.len();
    if !(2..=MAX_HYPOTHESES).contains(&n) {
        return Err(Error::HypothesisCount { count: n });
    }
    let (lo, hi) = (
        math::ln64(f64::from(BETA_MIN)),
        math::ln64(f64::from(BETA_MAX)),
    );
    for (i, b) in out.iter_mut().enumerate() {
        *b = math::exp64(lo + (hi - lo) * i as f64 / (n - 1) as f64) as f32;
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
    // Shifted by the largest log-probability, so that log-probabilities
    // that are not normalised (all near -800, say) do not underflow to 0.
    let top = logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !top.is_finite() || logp.iter().any(|l| l.is_nan()) {
        return Err(Error::NotFinite);
    }
    let top = f64::from(top);
    let total: f64 = logp.iter().map(|&l| math::exp64(f64::from(l) - top)).sum();
    let target = f64::from(q) * total;
    let mut cum = 0.0f64;
    for i in 0..n {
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
        let p = math::exp64(f64::from(logp.get(i).copied().unwrap_or(f32::NEG_INFINITY)) - top);
        if cum + p >= target && p > 0.0 {
            let v = lo + (hi - lo) * ((target - cum) / p).clamp(0.0, 1.0);
            // max/min, not clamp, which asserts its bounds' order (a panic
            // path, should the grid check above ever be weakened).
            #[allow(clippy::manual_clamp)]
            let v = v.max(x(0)).min(x(n - 1));
            return Ok(math::exp64(v) as f32);
        }
        cum += p;
    }
    Ok(grid.last().copied().unwrap_or(1.0))
}
