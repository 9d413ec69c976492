//! Per-lane reward weights and rationality of one block of hypotheses.

use crate::error::{check_beta, Error};
use crate::math::{Lanes, LANES};
use crate::world::COLOURS;
use glam::Vec4;

/// Per-lane reward weights and rationality of one block.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaneParams {
    /// `theta[c][l]`: weight of colour `c` in lane `l`.
    pub(super) theta: [Lanes; COLOURS],
    pub(super) beta: Lanes,
    pub(super) inv_beta: Lanes,
}

impl LaneParams {
    /// Lanes from up to [`LANES`] hypotheses with one beta each; missing lanes
    /// repeat the last given one (their results are to be ignored).
    pub fn new(thetas: &[Vec4], betas: &[f32]) -> Result<Self, Error> {
        if thetas.is_empty() || thetas.len() > LANES {
            return Err(Error::LengthMismatch {
                expected: LANES,
                got: thetas.len(),
            });
        }
        if betas.len() != thetas.len() && betas.len() != 1 {
            return Err(Error::LengthMismatch {
                expected: thetas.len(),
                got: betas.len(),
            });
        }
        for &b in betas {
            check_beta(b)?;
        }
        if thetas.iter().any(|t| !t.is_finite()) {
            return Err(Error::NotFinite);
        }
        let mut p = LaneParams {
            theta: [[0.0; LANES]; COLOURS],
            beta: [0.0; LANES],
            inv_beta: [0.0; LANES],
        };
        // get(): no panic path (the C ABI reaches this through demonstration EIG).
        let (last_theta, last_beta) = (thetas.len() - 1, betas.len().saturating_sub(1));
        for l in 0..LANES {
            let th = thetas.get(l.min(last_theta)).copied().unwrap_or(Vec4::ZERO);
            let b = betas.get(l.min(last_beta)).copied().unwrap_or(0.0);
            for (row, w) in p.theta.iter_mut().zip(th.to_array()) {
                if let Some(x) = row.get_mut(l) {
                    *x = w;
                }
            }
            p.set_beta(l, b);
        }
        Ok(p)
    }

    /// Lanes for a block of hypotheses sharing one beta. Inputs must be
    /// validated; the caller guarantees `1 <= thetas.len() <= LANES`.
    pub(crate) fn block(thetas: &[Vec4], beta: f32) -> Self {
        let mut p = LaneParams {
            theta: [[0.0; LANES]; COLOURS],
            beta: [beta; LANES],
            inv_beta: [if beta > 0.0 { 1.0 / beta } else { 0.0 }; LANES],
        };
        let last = thetas.len().saturating_sub(1);
        for l in 0..LANES {
            let th = thetas.get(l.min(last)).copied().unwrap_or(Vec4::ZERO);
            for c in 0..COLOURS {
                p.theta[c][l] = th[c];
            }
        }
        p
    }

    fn set_beta(&mut self, l: usize, b: f32) {
        if let (Some(beta), Some(inv)) = (self.beta.get_mut(l), self.inv_beta.get_mut(l)) {
            *beta = b;
            *inv = if b > 0.0 { 1.0 / b } else { 0.0 };
        }
    }

    /// The rationality of each lane.
    pub fn beta(&self) -> &Lanes {
        &self.beta
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_params_reject_negative_and_nan_beta() {
        assert_eq!(LaneParams::new(&[Vec4::ONE], &[-1.0]), Err(Error::Beta));
        assert_eq!(LaneParams::new(&[Vec4::ONE], &[f32::NAN]), Err(Error::Beta));
        assert_eq!(
            LaneParams::new(&[Vec4::ONE], &[f32::INFINITY]),
            Err(Error::Beta)
        );
    }
}
