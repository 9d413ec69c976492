//! The belief: a normalised weighted set of hypotheses `(theta_i, beta_i)`
//! in [`LANES`]-wide blocks, prepared once per round (from a posterior, or
//! from a grid posterior over beta with a known reward).

use super::ZERO;
use crate::error::{check_beta, Error};
use crate::feedback::FeedbackType;
use crate::math::{self, per_lane, Lanes, LANES};
use crate::plan::LaneParams;
use crate::posterior::{check_hypotheses, log_sum_exp_lanes, MAX_HYPOTHESES};
use crate::world::COLOURS;
use glam::Vec4;

/// [`LANES`] hypotheses in the layout the EIG kernels read: per-lane reward
/// weights, rationality, weight and log-weight. Padding lanes have weight 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HypBlock {
    pub(super) theta: [Lanes; COLOURS],
    pub(super) beta: Lanes,
    pub(super) w: Lanes,
    pub(super) logw: Lanes,
}

impl HypBlock {
    /// An empty block (storage initialiser).
    pub const EMPTY: HypBlock = HypBlock {
        theta: [ZERO; COLOURS],
        beta: ZERO,
        w: ZERO,
        logw: [f32::NEG_INFINITY; LANES],
    };

    pub(super) fn thetas(&self) -> [Vec4; LANES] {
        core::array::from_fn(|l| {
            Vec4::new(
                self.theta[0][l],
                self.theta[1][l],
                self.theta[2][l],
                self.theta[3][l],
            )
        })
    }

    /// Lane parameters with rationality `scale * beta_l` (all finite, >= 0).
    pub(super) fn params(&self, scale: f32) -> Result<LaneParams, Error> {
        let betas: [f32; LANES] = per_lane!(l => scale * self.beta[l]);
        LaneParams::new(&self.thetas(), &betas)
    }
}

/// Blocks needed for `n` hypotheses.
pub const fn blocks_needed(n: usize) -> usize {
    n.div_ceil(LANES)
}

/// A normalised weighted set of hypotheses `(theta_i, beta_i)`, prepared in
/// caller storage. The rationality used for a feedback type is
/// `betas[type] * beta_i`: a reward belief ([`Belief::rewards`]) has
/// `beta_i = 1`, so the type's beta applies; a calibration belief
/// ([`Belief::betas`]) carries the grid's betas and is used with
/// [`UNIT_BETAS`].
#[derive(Clone, Copy, Debug)]
pub struct Belief<'a> {
    pub(super) blocks: &'a [HypBlock],
    pub(super) len: usize,
    pub(super) total: f64,
}

/// Type betas that leave a calibration belief's per-hypothesis betas as they are.
pub const UNIT_BETAS: [f32; FeedbackType::COUNT] = [1.0; FeedbackType::COUNT];

impl<'a> Belief<'a> {
    /// A belief over reward hypotheses with log-weights `logw` (need not be
    /// normalised), e.g. a [`Posterior`](crate::posterior::Posterior)'s. `storage` holds at least
    /// [`blocks_needed`]`(thetas.len())` blocks.
    pub fn rewards(
        thetas: &[Vec4],
        logw: &[f32],
        storage: &'a mut [HypBlock],
    ) -> Result<Self, Error> {
        check_hypotheses(thetas)?;
        prepare(
            thetas.len(),
            |i| thetas.get(i).copied().unwrap_or(Vec4::ZERO),
            |_| 1.0,
            logw,
            storage,
        )
    }

    /// A belief over rationality values `betas` with a known reward `theta`
    /// (calibration, §9b), e.g. the grid of [`beta_grid`](fn@super::beta_grid)
    /// with a grid posterior.
    pub fn betas(
        theta: Vec4,
        betas: &[f32],
        logw: &[f32],
        storage: &'a mut [HypBlock],
    ) -> Result<Self, Error> {
        if betas.is_empty() || betas.len() > MAX_HYPOTHESES {
            return Err(Error::HypothesisCount { count: betas.len() });
        }
        if !theta.is_finite() {
            return Err(Error::NotFinite);
        }
        for &b in betas {
            check_beta(b)?;
        }
        prepare(
            betas.len(),
            |_| theta,
            |i| betas.get(i).copied().unwrap_or(0.0),
            logw,
            storage,
        )
    }

    /// Number of hypotheses.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never true: a belief has at least one hypothesis.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The prepared blocks.
    pub fn blocks(&self) -> &[HypBlock] {
        self.blocks
    }

    /// Reward and rationality of hypothesis `i` (zero outside the range).
    pub fn hypothesis(&self, i: usize) -> (Vec4, f32) {
        self.blocks.get(i / LANES).map_or((Vec4::ZERO, 0.0), |b| {
            let l = i % LANES;
            (
                Vec4::new(b.theta[0][l], b.theta[1][l], b.theta[2][l], b.theta[3][l]),
                b.beta[l],
            )
        })
    }

    /// Weight of hypothesis `i` (0 outside the range).
    pub fn weight(&self, i: usize) -> f32 {
        self.blocks.get(i / LANES).map_or(0.0, |b| b.w[i % LANES])
    }
}

fn prepare<'a>(
    n: usize,
    theta_of: impl Fn(usize) -> Vec4,
    beta_of: impl Fn(usize) -> f32,
    logw: &[f32],
    storage: &'a mut [HypBlock],
) -> Result<Belief<'a>, Error> {
    if logw.len() != n {
        return Err(Error::LengthMismatch {
            expected: n,
            got: logw.len(),
        });
    }
    if logw.iter().any(|w| w.is_nan() || *w == f32::INFINITY)
        || logw.iter().all(|w| *w == f32::NEG_INFINITY)
    {
        return Err(Error::NotFinite);
    }
    let nb = blocks_needed(n);
    let got = storage.len();
    let blocks = storage.get_mut(..nb).ok_or(Error::BufferTooSmall {
        buffer: "storage",
        needed: nb,
        got,
    })?;
    let z = log_sum_exp_lanes(logw);
    let mut total = 0.0f64;
    for (bi, block) in blocks.iter_mut().enumerate() {
        *block = HypBlock::EMPTY;
        for l in 0..LANES {
            let i = bi * LANES + l;
            let src = i.min(n - 1);
            let th = theta_of(src);
            for c in 0..COLOURS {
                block.theta[c][l] = th[c];
            }
            block.beta[l] = beta_of(src);
            if i < n {
                let lw = logw.get(i).copied().unwrap_or(f32::NEG_INFINITY) - z;
                block.logw[l] = lw;
                block.w[l] = math::exp(lw);
                total += f64::from(block.w[l]);
            }
        }
    }
    Ok(Belief {
        blocks,
        len: n,
        total: if total > 0.0 { total } else { 1.0 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn belief_normalises_weights_and_rejects_bad_log_weights() {
        let thetas = [Vec4::X, Vec4::Y, Vec4::Z];
        let mut storage = [HypBlock::EMPTY; 1];
        let b = Belief::rewards(&thetas, &[0.0, 1.0, 2.0], &mut storage).unwrap();
        let total: f32 = (0..3).map(|i| b.weight(i)).sum();
        assert!((total - 1.0).abs() < 1e-6);
        assert_eq!(b.hypothesis(1), (Vec4::Y, 1.0));
        assert_eq!(b.weight(3), 0.0);
        let mut storage = [HypBlock::EMPTY; 1];
        assert_eq!(
            Belief::rewards(&thetas, &[0.0, f32::NAN, 0.0], &mut storage).err(),
            Some(Error::NotFinite)
        );
        assert_eq!(
            Belief::rewards(&thetas, &[f32::NEG_INFINITY; 3], &mut storage).err(),
            Some(Error::NotFinite)
        );
        let mut none: [HypBlock; 0] = [];
        assert!(matches!(
            Belief::rewards(&thetas, &[0.0; 3], &mut none),
            Err(Error::BufferTooSmall { .. })
        ));
        assert_eq!(
            Belief::betas(Vec4::X, &[1.0, -1.0], &[0.0, 0.0], &mut storage).err(),
            Some(Error::Beta)
        );
    }
}
