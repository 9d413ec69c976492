//! Bayesian beta (§7b): the grid posterior of a calibration set, and its
//! quantiles.

use super::calibration::{check_calibration, check_calibration_scale, check_workspace};
use super::grid::grid_quantile;
use super::likelihood::{eval_blocks, with_helper, Returns};
use super::{BetaGrid, CalibrationObservation};
use crate::error::Error;
use crate::math::{self, Lanes, LANES};
use crate::world::World;

/// Estimates from a beta posterior.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BayesFit {
    /// The posterior median.
    pub median: f32,
    /// The 5 % quantile.
    pub q05: f32,
    /// The 95 % quantile.
    pub q95: f32,
}

/// A normalised posterior over a beta grid, in caller storage (§7b).
#[derive(Debug)]
pub struct BetaPosterior<'a> {
    grid: BetaGrid,
    logp: &'a [f32],
}

impl<'a> BetaPosterior<'a> {
    /// A view of normalised log-probabilities over `grid` (one per point).
    pub fn new(grid: BetaGrid, logp: &'a [f32]) -> Result<Self, Error> {
        if logp.len() != grid.len() {
            return Err(Error::LengthMismatch {
                expected: grid.len(),
                got: logp.len(),
            });
        }
        if logp.iter().any(|x| x.is_nan() || *x == f32::INFINITY)
            || logp.iter().all(|x| *x == f32::NEG_INFINITY)
        {
            return Err(Error::NotFinite);
        }
        Ok(BetaPosterior { grid, logp })
    }

    /// The grid.
    pub fn grid(&self) -> &BetaGrid {
        &self.grid
    }

    /// Log-probabilities of the grid points.
    pub fn log_probs(&self) -> &[f32] {
        self.logp
    }

    /// The `q`-quantile, `q in [0, 1]`: each point's mass spread uniformly in
    /// `log beta` over its cell (edges halfway between points, outer cells
    /// half a step beyond the ends), the piecewise-linear CDF inverted, the
    /// result clipped to the first and last grid points.
    pub fn quantile(&self, q: f32) -> Result<f32, Error> {
        if !(0.0..=1.0).contains(&q) {
            return Err(Error::Parameter {
                what: "q must be in [0, 1]",
            });
        }
        Ok(self.quantile_unchecked(f64::from(q)))
    }

    /// [`super::grid::grid_quantile`] on the grid's cells: `h` wide, centred
    /// on the points.
    fn quantile_unchecked(&self, q: f64) -> f32 {
        let g = &self.grid;
        let h = g.step();
        let cell = |b: usize| (g.log_beta(b) - 0.5 * h, h);
        let x = grid_quantile(self.logp, q, cell, g.log_beta(0), g.log_beta(g.len() - 1));
        math::exp64(x) as f32
    }

    /// The median.
    pub fn median(&self) -> f32 {
        self.quantile_unchecked(0.5)
    }

    /// Median and the 5 % / 95 % quantiles.
    pub fn summary(&self) -> BayesFit {
        BayesFit {
            median: self.quantile_unchecked(0.5),
            q05: self.quantile_unchecked(0.05),
            q95: self.quantile_unchecked(0.95),
        }
    }
}

/// Bayesian beta of a calibration set (§7b): `log p(b) = log prior(b) +
/// f(beta_b)`, normalised, into `logp` (one per grid point). Always defined,
/// also when every calibration answer was optimal and the MLE does not exist.
/// Calibration whose scaled returns could overflow on the grid is refused, as
/// by [`fit_mle`](super::fit_mle).
///
/// # Example
///
/// Thirty comparisons answered with rationality 3 move the posterior from
/// the prior's median (beta = 1) to near 3, inside its 90 % interval; five
/// answers that are all optimal leave the MLE at its upper bound, while the
/// posterior stays finite.
///
/// ```
/// use betafit::feedback::Preference;
/// use betafit::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, Bound};
/// use betafit::fit::{CalibrationAnswer, CalibrationObservation};
/// use betafit::rng::SplitMix64;
/// use betafit::{plan, sample, Trajectory, Vec4, World, WorldConfig, LANES};
///
/// let world = World::new(&WorldConfig {
///     width: 3,
///     height: 1,
///     colours: &[0, 1, 2],
///     goal: 2,
///     eps: 0.0,
///     horizon: 4,
///     goal_reward: 0.0,
/// })?;
/// let (stay, step) = (Trajectory::new(&[0, 0], &[2])?, Trajectory::new(&[0, 1], &[3])?);
/// let reward = Vec4::new(0.5, -0.5, 0.0, 0.0);
/// let ret = |t: &Trajectory| world.features(t, 1.0).ret(reward, world.goal_reward());
/// let observe = |preferred| CalibrationObservation {
///     reward,
///     answer: CalibrationAnswer::Comparison { a: stay, b: step, preferred },
/// };
/// let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(&world)];
/// let mut logp = [0.0f32; 61]; // one per point of the default grid
///
/// let mut rng = SplitMix64::new(7);
/// let mut calibration = Vec::new();
/// for _ in 0..30 {
///     calibration.push(observe(sample::comparison(3.0, ret(&stay), ret(&step), &mut rng)?));
/// }
/// let fit = fit_bayes(&world, &calibration, &BetaGrid::DEFAULT, &mut ws, &mut logp)?.summary();
/// assert!(fit.q05 < 3.0 && 3.0 < fit.q95, "{fit:?}");
/// assert!(fit.median > 2.0 && fit.median < 4.0, "{fit:?}");
///
/// let optimal = [observe(Preference::A); 5];
/// let mle = fit_mle(&world, &optimal, BetaRange::DEFAULT, &mut ws)?;
/// assert_eq!(mle.bound, Some(Bound::Upper));
/// let post = fit_bayes(&world, &optimal, &BetaGrid::DEFAULT, &mut ws, &mut logp)?;
/// assert!(post.median() > 1.0 && post.median() < 100.0);
/// # Ok::<(), betafit::Error>(())
/// ```
pub fn fit_bayes<'a>(
    world: &World,
    calibration: &[CalibrationObservation],
    grid: &BetaGrid,
    ws: &mut [Lanes],
    logp: &'a mut [f32],
) -> Result<BetaPosterior<'a>, Error> {
    let kind = check_calibration(world, calibration)?;
    check_workspace(world, kind, ws)?;
    let grid = BetaGrid::new(grid.range, grid.points, grid.prior_mean, grid.prior_sd)?;
    check_calibration_scale(world, calibration, grid.range.min, grid.range.max)?;
    if logp.len() != grid.len() {
        return Err(Error::LengthMismatch {
            expected: grid.len(),
            got: logp.len(),
        });
    }
    let norm = grid.prior_norm();
    let cached = Returns::new(world, calibration);
    // Up to GROUP blocks of grid points per shared batch (one meeting of
    // the two threads instead of one per block).
    const GROUP: usize = 8;
    with_helper(world, calibration, |helper| {
        for (g, outs) in logp.chunks_mut(LANES * GROUP).enumerate() {
            let base = g * LANES * GROUP;
            let blocks = outs.len().div_ceil(LANES).min(GROUP);
            let mut betas = [[1.0f32; LANES]; GROUP];
            for (j, b) in betas.iter_mut().enumerate() {
                *b =
                    core::array::from_fn(|l| grid.beta((base + j * LANES + l).min(grid.len() - 1)));
            }
            let mut vals = [[0.0f64; LANES]; GROUP];
            eval_blocks(
                world,
                calibration,
                &cached,
                betas.get(..blocks).unwrap_or_default(),
                ws,
                helper,
                vals.get_mut(..blocks).unwrap_or_default(),
            );
            for (j, (out, v)) in outs.chunks_mut(LANES).zip(&vals).enumerate() {
                for (l, (o, f)) in out.iter_mut().zip(v).enumerate() {
                    *o = (grid.raw_log_prior(base + j * LANES + l) - norm + f) as f32;
                }
            }
        }
    });
    math::normalise_accurate(logp);
    BetaPosterior::new(grid, logp)
}
