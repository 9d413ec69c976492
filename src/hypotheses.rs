//! The hypothesis space (MODEL.md §6): how many hypotheses a posterior may
//! hold, the check of a hypothesis list, and the super-Fibonacci spiral that
//! spreads them over the unit sphere in R^4. Below [`crate::posterior`] and
//! [`crate::policy_cache`], which both check hypotheses (re-exported from
//! [`crate::posterior`], where they lived).

use crate::error::Error;
use crate::math;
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
