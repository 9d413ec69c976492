//! The `libm` facade (the crate's only calls of `libm`) and the scalar
//! helpers built on it.

/// `exp(x)` (libm).
#[inline]
pub fn exp(x: f32) -> f32 {
    libm::expf(x)
}

/// `ln(x)` (libm).
#[inline]
pub fn ln(x: f32) -> f32 {
    libm::logf(x)
}

/// `ln(1 + x)` (libm).
#[inline]
pub fn ln_1p(x: f32) -> f32 {
    libm::log1pf(x)
}

/// Square root (libm).
#[inline]
pub fn sqrt(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// `sin` in f64 (libm), for the hypothesis spiral.
#[inline]
pub fn sin64(x: f64) -> f64 {
    libm::sin(x)
}

/// `cos` in f64 (libm), for the hypothesis spiral.
#[inline]
pub fn cos64(x: f64) -> f64 {
    libm::cos(x)
}

/// Square root in f64 (libm).
#[inline]
pub fn sqrt64(x: f64) -> f64 {
    libm::sqrt(x)
}

/// `ln` in f64 (libm).
#[inline]
pub fn ln64(x: f64) -> f64 {
    libm::log(x)
}

/// `exp` in f64 (libm).
#[inline]
pub fn exp64(x: f64) -> f64 {
    libm::exp(x)
}

/// `max(a, b)` as one SIMD instruction (`maxps`): unlike `f32::max` it makes
/// no promise for NaN, which the hot loops never see (inputs are validated).
#[doc(hidden)]
#[inline(always)]
pub fn fmax(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// `min(a, b)` as one SIMD instruction (`minps`); see [`fmax`].
#[doc(hidden)]
#[inline(always)]
pub fn fmin(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// `softplus(x) = ln(1 + e^x)`, computed without overflow.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 0.0 {
        x + ln_1p(exp(-x))
    } else {
        ln_1p(exp(x))
    }
}

/// `ln(sigma(x)) = -softplus(-x)`: the log-probability of a logistic choice.
#[inline]
pub fn log_sigmoid(x: f32) -> f32 {
    -softplus(-x)
}

/// `ln sum_j exp(x_j)` with the maximum subtracted; `-inf` for an empty slice.
pub fn log_sum_exp(xs: &[f32]) -> f32 {
    let m = xs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !m.is_finite() {
        return m;
    }
    let s: f32 = xs.iter().map(|&x| exp(x - m)).sum();
    m + ln(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softplus_and_log_sigmoid_match_their_closed_forms_and_stay_finite() {
        for x in [-30.0f32, -2.0, 0.0, 0.5, 3.0, 30.0] {
            let exact = (1.0 + f64::from(x).exp()).ln();
            assert!((f64::from(softplus(x)) - exact).abs() < 1e-6 * exact.max(1.0));
        }
        assert_eq!(log_sigmoid(0.0), -core::f32::consts::LN_2);
        assert!(log_sigmoid(-25_000.0).is_finite());
        assert!((log_sigmoid(-25_000.0) + 25_000.0).abs() < 1e-3);
    }

    #[test]
    fn log_sum_exp_handles_large_values_and_matches_direct_sum() {
        let xs = [1.0f32, 2.0, 3.0];
        let direct = (1f64.exp() + 2f64.exp() + 3f64.exp()).ln();
        assert!((f64::from(log_sum_exp(&xs)) - direct).abs() < 1e-6);
        let big = [25_000.0f32, 24_990.0];
        assert!((log_sum_exp(&big) - 25_000.0).abs() < 1e-2);
        assert_eq!(log_sum_exp(&[]), f32::NEG_INFINITY);
    }
}
