//! Reward learning without calibration (§7c): each type's beta
//! marginalised exactly over a grid.

use super::calibration::check_workspace;
use super::{BetaGrid, BetaPosterior};
use crate::error::Error;
use crate::feedback::{self, FeedbackType, Observation};
use crate::math::{self, Lanes};
use crate::posterior::{self, Summary};
use crate::world::World;
use glam::Vec4;

/// Reward learning without calibration (§7c): per feedback type an `N x B`
/// table `L_k[b][i]` of summed log-likelihoods (caller storage, laid out
/// type-major, then grid point, then hypothesis), and the reward posterior
/// with each type's beta marginalised exactly over the grid.
///
/// # Example
///
/// 64 reward hypotheses, a person with one of them and rationality 4 who
/// compares one-step trajectories onto each colour; nobody calibrated their
/// beta. The reward posterior finds their reward, and the marginal
/// posterior of the comparisons' beta holds 4 in its 90 % interval.
///
/// ```
/// use betafit::feedback::{FeedbackType, Observation};
/// use betafit::fit::{BetaGrid, MarginalLearner};
/// use betafit::posterior::super_fibonacci;
/// use betafit::rng::SplitMix64;
/// use betafit::{plan, sample, Trajectory, Vec4, World, WorldConfig, LANES};
///
/// let world = World::new(&WorldConfig {
///     width: 3,
///     height: 2,
///     colours: &[0, 1, 2, 3, 0, 1],
///     goal: 5,
///     eps: 0.1,
///     horizon: 4,
///     goal_reward: 0.0,
/// })?;
/// // One step onto red, blue, green and yellow.
/// let pool = [
///     Trajectory::new(&[0, 0], &[0])?,
///     Trajectory::new(&[0, 1], &[3])?,
///     Trajectory::new(&[1, 2], &[3])?,
///     Trajectory::new(&[0, 3], &[1])?,
/// ];
/// let mut thetas = vec![Vec4::ZERO; 64];
/// super_fibonacci(&mut thetas);
/// let truth = 17;
/// let ret = |t: &Trajectory| world.features(t, 1.0).ret(thetas[truth], world.goal_reward());
///
/// let grid = BetaGrid::DEFAULT;
/// let mut tables = vec![0.0f32; MarginalLearner::table_len(thetas.len(), &grid)];
/// let mut learner = MarginalLearner::new(&thetas, grid, &mut tables)?;
/// let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(&world)];
/// let mut rng = SplitMix64::new(7);
/// for k in 0..120 {
///     let (a, b) = (&pool[k % 4], &pool[(k + 1 + k / 4) % 4]);
///     if a != b {
///         let preferred = sample::comparison(4.0, ret(a), ret(b), &mut rng)?;
///         learner.update(&world, &Observation::Comparison { a, b, preferred }, &mut ws)?;
///     }
/// }
///
/// let mut logw = vec![0.0f32; thetas.len()];
/// let rewards = learner.reward_posterior(&mut logw)?;
/// assert_eq!(rewards.map, truth);
/// let mut logp = vec![0.0f32; grid.len()];
/// let beta = learner.beta_posterior(FeedbackType::Comparison, &mut logp)?.summary();
/// assert!(beta.q05 < 4.0 && 4.0 < beta.q95, "{beta:?}");
/// # Ok::<(), betafit::Error>(())
/// ```
#[derive(Debug)]
pub struct MarginalLearner<'a> {
    thetas: &'a [Vec4],
    log_prior: Option<&'a [f32]>,
    tables: &'a mut [f32],
    grid: BetaGrid,
    observed: [bool; FeedbackType::COUNT],
}

impl<'a> MarginalLearner<'a> {
    /// Length of the table storage: `FeedbackType::COUNT * B * N`.
    pub fn table_len(hypotheses: usize, grid: &BetaGrid) -> usize {
        // Saturating: a length no buffer can have is then refused by `new`.
        FeedbackType::COUNT
            .saturating_mul(grid.len())
            .saturating_mul(hypotheses)
    }

    /// A learner with the uniform prior over `thetas`; `tables` holds
    /// [`MarginalLearner::table_len`] values and is zeroed.
    pub fn new(thetas: &'a [Vec4], grid: BetaGrid, tables: &'a mut [f32]) -> Result<Self, Error> {
        Self::build(thetas, None, grid, tables)
    }

    /// A learner with a given log prior over `thetas` (normalisation not needed).
    pub fn with_prior(
        thetas: &'a [Vec4],
        log_prior: &'a [f32],
        grid: BetaGrid,
        tables: &'a mut [f32],
    ) -> Result<Self, Error> {
        if log_prior.len() != thetas.len() {
            return Err(Error::LengthMismatch {
                expected: thetas.len(),
                got: log_prior.len(),
            });
        }
        if log_prior.iter().any(|x| x.is_nan() || *x == f32::INFINITY)
            || log_prior.iter().all(|x| *x == f32::NEG_INFINITY)
        {
            return Err(Error::NotFinite);
        }
        Self::build(thetas, Some(log_prior), grid, tables)
    }

    /// A learner with the uniform prior over tables that already hold
    /// observations (kept in caller storage between calls, as the C ABI
    /// does): `observed[k]` says whether type `k` has data. The tables are
    /// taken as they are, not zeroed; the same tables and flags give the same
    /// posteriors bit for bit as the learner that filled them.
    pub fn resume(
        thetas: &'a [Vec4],
        grid: BetaGrid,
        tables: &'a mut [f32],
        observed: [bool; FeedbackType::COUNT],
    ) -> Result<Self, Error> {
        let (tables, grid) = Self::check(thetas, grid, tables)?;
        Ok(MarginalLearner {
            thetas,
            log_prior: None,
            tables,
            grid,
            observed,
        })
    }

    /// The table region of `tables` and the validated grid.
    fn check(
        thetas: &[Vec4],
        grid: BetaGrid,
        tables: &'a mut [f32],
    ) -> Result<(&'a mut [f32], BetaGrid), Error> {
        posterior::check_hypotheses(thetas)?;
        let grid = BetaGrid::new(grid.range, grid.points, grid.prior_mean, grid.prior_sd)?;
        let needed = Self::table_len(thetas.len(), &grid);
        let got = tables.len();
        match tables.get_mut(..needed) {
            Some(t) => Ok((t, grid)),
            None => Err(Error::BufferTooSmall {
                buffer: "tables",
                needed,
                got,
            }),
        }
    }

    fn build(
        thetas: &'a [Vec4],
        log_prior: Option<&'a [f32]>,
        grid: BetaGrid,
        tables: &'a mut [f32],
    ) -> Result<Self, Error> {
        let (tables, grid) = Self::check(thetas, grid, tables)?;
        tables.fill(0.0);
        Ok(MarginalLearner {
            thetas,
            log_prior,
            tables,
            grid,
            observed: [false; FeedbackType::COUNT],
        })
    }

    /// The grid.
    pub fn grid(&self) -> &BetaGrid {
        &self.grid
    }

    /// Whether type `kind` has data.
    pub fn observed(&self, kind: FeedbackType) -> bool {
        self.observed.get(kind.index()).copied().unwrap_or(false)
    }

    /// Forget all observations.
    pub fn reset(&mut self) {
        self.tables.fill(0.0);
        self.observed = [false; FeedbackType::COUNT];
    }

    fn table(&self, k: usize) -> &[f32] {
        let n = self.thetas.len() * self.grid.len();
        self.tables.get(k * n..(k + 1) * n).unwrap_or(&[])
    }

    /// `L_k[b][i]` for type `kind`, grid point `b`, hypothesis `i`.
    pub fn log_likelihood(&self, kind: FeedbackType, b: usize, i: usize) -> Option<f32> {
        self.table(kind.index())
            .get(b * self.thetas.len() + i)
            .copied()
    }

    /// Add one observation: `L_k[b][i] += log P(obs | theta_i, beta_b)` for
    /// every grid point (a demonstration costs `B` value iterations per block
    /// of hypotheses). On error nothing has changed.
    pub fn update(
        &mut self,
        world: &World,
        obs: &Observation<'_>,
        ws: &mut [Lanes],
    ) -> Result<(), Error> {
        obs.check(world)?;
        let k = obs.kind().index();
        check_workspace(world, obs.kind(), ws)?;
        let n = self.thetas.len();
        let per_type = n * self.grid.len();
        let grid = self.grid;
        // The overflow bounds of the likelihoods depend on beta monotonically
        // (beta * |return| grows with it, T ln 4 / beta shrinks): checked at
        // both ends of the grid, no row below can fail after others were added.
        let theta_max = feedback::theta_max(self.thetas);
        for beta in [grid.beta(0), grid.beta(grid.len() - 1)] {
            crate::error::check_beta(beta)?;
            feedback::check_scale_with(world, theta_max, beta, obs)?;
        }
        let Some(table) = self.tables.get_mut(k * per_type..(k + 1) * per_type) else {
            return Err(Error::BufferTooSmall {
                buffer: "tables",
                needed: (k + 1) * per_type,
                got: 0,
            });
        };
        // n >= 1 (checked at construction); max(1) drops chunks_mut's zero-size assert.
        // Everything add_log_likelihoods would check is checked above: the
        // observation, the workspace, every grid beta (positive, finite, and
        // within the scale bound at both ends); each row holds n values.
        for (b, row) in table.chunks_mut(n.max(1)).enumerate() {
            feedback::add_validated(world, self.thetas, grid.beta(b), obs, ws, row);
        }
        if let Some(o) = self.observed.get_mut(k) {
            *o = true;
        }
        Ok(())
    }

    fn prior(&self, i: usize) -> f32 {
        match self.log_prior {
            Some(p) => p.get(i).copied().unwrap_or(f32::NEG_INFINITY),
            None => 0.0,
        }
    }

    /// `log sum_b exp(log p(b) + L_k[b][i])` (0 for a type without data).
    fn marginal_term(&self, k: usize, i: usize, log_prior_b: &dyn Fn(usize) -> f32) -> f32 {
        if !self.observed.get(k).copied().unwrap_or(false) {
            return 0.0;
        }
        let n = self.thetas.len();
        let t = self.table(k);
        let mut m = f32::NEG_INFINITY;
        for b in 0..self.grid.len() {
            m = m.max(log_prior_b(b) + t.get(b * n + i).copied().unwrap_or(0.0));
        }
        if m == f32::NEG_INFINITY {
            // Impossible at every grid point: -inf, not -inf - -inf = NaN.
            return m;
        }
        let mut s = 0.0f32;
        for b in 0..self.grid.len() {
            s += math::exp(log_prior_b(b) + t.get(b * n + i).copied().unwrap_or(0.0) - m);
        }
        m + math::ln(s)
    }

    fn prior_fn(&self) -> impl Fn(usize) -> f32 {
        let grid = self.grid;
        let norm = grid.prior_norm();
        move |b| (grid.raw_log_prior(b) - norm) as f32
    }

    /// The reward posterior with every type's beta marginalised:
    /// `log w_i = log prior_i + sum_k log sum_b exp(log p(b) + L_k[b][i])`,
    /// normalised, into `logw` (one per hypothesis); returns its summary.
    pub fn reward_posterior(&self, logw: &mut [f32]) -> Result<Summary, Error> {
        if logw.len() != self.thetas.len() {
            return Err(Error::LengthMismatch {
                expected: self.thetas.len(),
                got: logw.len(),
            });
        }
        let lp = self.prior_fn();
        for (i, w) in logw.iter_mut().enumerate() {
            let mut acc = self.prior(i);
            for k in 0..FeedbackType::COUNT {
                acc += self.marginal_term(k, i, &lp);
            }
            *w = acc;
        }
        crate::math::normalise_accurate(logw);
        Ok(posterior::summarise(self.thetas, logw))
    }

    /// The marginal posterior of one type's beta over the grid, into `logp`
    /// (one per grid point):
    /// `p(b) ∝ p(b) * sum_i exp(log prior_i + L_k[b][i] + M_i)`, where `M_i` is the
    /// sum over the other types `k'` of `log sum_b' exp(log p(b') + L_k'[b'][i])`.
    pub fn beta_posterior<'b>(
        &self,
        kind: FeedbackType,
        logp: &'b mut [f32],
    ) -> Result<BetaPosterior<'b>, Error> {
        if logp.len() != self.grid.len() {
            return Err(Error::LengthMismatch {
                expected: self.grid.len(),
                got: logp.len(),
            });
        }
        let k = kind.index();
        let n = self.thetas.len();
        let lp = self.prior_fn();
        let others = |i: usize| -> f32 {
            let mut acc = self.prior(i);
            for k2 in (0..FeedbackType::COUNT).filter(|&k2| k2 != k) {
                acc += self.marginal_term(k2, i, &lp);
            }
            acc
        };
        let t = self.table(k);
        // Pass 1: the global maximum of the summands; pass 2: sums per point.
        let mut m = f32::NEG_INFINITY;
        for i in 0..n {
            let s = others(i);
            for b in 0..self.grid.len() {
                m = m.max(s + t.get(b * n + i).copied().unwrap_or(0.0));
            }
        }
        logp.fill(0.0);
        for i in 0..n {
            let s = others(i);
            for (b, o) in logp.iter_mut().enumerate() {
                *o += math::exp(s + t.get(b * n + i).copied().unwrap_or(0.0) - m);
            }
        }
        for (b, o) in logp.iter_mut().enumerate() {
            *o = math::ln(*o) + m + lp(b);
        }
        crate::math::normalise_accurate(logp);
        BetaPosterior::new(self.grid, logp)
    }
}
