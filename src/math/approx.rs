//! Branch-free polynomial approximations of `exp` and `ln` (Cephes style) on
//! one value, a few ulp from `libm` (tested here), and their constants.

use super::{fmax, fmin};

pub(crate) const LOG2E: f32 = core::f32::consts::LOG2_E;
pub(crate) const LN2_HI: f32 = 0.693_359_4;
pub(crate) const LN2_LO: f32 = -2.121_944_4e-4;
/// Adding and subtracting 1.5 * 2^23 rounds an f32 of magnitude < 2^22 to an integer.
pub(crate) const ROUND_MAGIC: f32 = 12_582_912.0;

/// `exp(x)` for one value, branch-free, relative error below 3 ulp on
/// `[-87, 88]`; inputs below -87 give a value near `e^-87` rather than a
/// denormal (callers only add such values to terms of order one). NaN input
/// gives an unspecified value: callers validate their inputs.
#[doc(hidden)]
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = fmin(fmax(x, -87.0), 88.0);
    // n = round(x / ln 2), read from the low mantissa bits of `shifted`, so that
    // no float-to-int conversion is needed.
    let shifted = x * LOG2E + ROUND_MAGIC;
    let n = shifted - ROUND_MAGIC;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = EXP_POLY[0];
    for c in &EXP_POLY[1..] {
        p = p * r + c;
    }
    let y = p * (r * r) + r + 1.0;
    let n_bits = shifted.to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
    let scale = f32::from_bits(n_bits.wrapping_add(127).wrapping_shl(23));
    y * scale
}

/// `ln(x)` for one positive normal value, branch-free, error below 3 ulp
/// (absolute 1e-7 near `x = 1`). Zero, negative, denormal or NaN input gives
/// an unspecified value: callers pass sums of exponentials that include a 1.
#[doc(hidden)]
#[inline(always)]
pub fn fast_ln(x: f32) -> f32 {
    let bits = x.to_bits();
    // Split x = m * 2^e with m in [sqrt(1/2), sqrt(2)).
    let shifted = bits.wrapping_sub(0x3f35_04f3);
    let e = ((shifted as i32) >> 23) as f32;
    let m = f32::from_bits((shifted & 0x007f_ffff).wrapping_add(0x3f35_04f3)) - 1.0;
    let z = m * m;
    let mut p = LN_POLY[0];
    for c in &LN_POLY[1..] {
        p = p * m + c;
    }
    let y = p * m * z - 0.5 * z + m;
    y + e * core::f32::consts::LN_2
}

/// `exp(r) = 1 + r + r^2 p(r)` on `|r| <= ln(2) / 2`: a minimax fit of `p`
/// (degree 4) for relative error (`python3 tools/fit_poly.py`, Lawson's
/// algorithm); 0.67 ulp at most over `[-87, 88]` in f32, the same as the
/// degree-5 Cephes polynomial it replaced, with two operations fewer.
pub(crate) const EXP_POLY: [f32; 5] = [
    1.381_459_9e-3,
    8.368_717e-3,
    4.166_839e-2,
    1.666_652_1e-1,
    4.999_999_4e-1,
];

/// `ln(1 + m) = m - m^2 / 2 + m^3 q(m)` on `sqrt(1/2) - 1 <= m < sqrt(2) - 1`:
/// a minimax fit of `q` (degree 6) for relative error (`tools/fit_poly.py`);
/// 0.95 ulp at most where the error exceeds `1e-7` absolute, the same as the
/// degree-8 Cephes polynomial it replaced, with four operations fewer.
pub(crate) const LN_POLY: [f32; 7] = [
    8.700_438_6e-2,
    -1.426_748_8e-1,
    1.491_476_7e-1,
    -1.657_758_5e-1,
    1.996_306_3e-1,
    -2.500_133_8e-1,
    3.333_391e-1,
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::tests::ulp_error;

    #[test]
    fn fast_exp_is_within_3_ulp_of_f64_exp_on_the_hot_loop_range() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = -87.0 + 175.0 * (i as f32) / (n as f32);
            worst = worst.max(ulp_error(fast_exp(x), libm::exp(f64::from(x))));
        }
        assert!(worst < 3.0, "worst error {worst} ulp");
    }

    #[test]
    fn fast_exp_of_zero_is_one_and_clamps_large_negative_inputs() {
        assert_eq!(fast_exp(0.0), 1.0);
        let tiny = fast_exp(-1.0e6);
        assert!(tiny > 0.0 && tiny < 1.0e-37);
    }

    #[test]
    fn fast_ln_is_within_3_ulp_or_1e7_absolute_of_f64_ln() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 1..=n {
            // 1e-30 .. 1e30, log-spaced, and densely around the hot loop's [1, 4].
            let x = libm::exp10f(-30.0 + 60.0 * (i as f32) / (n as f32));
            let y = 1.0 + 3.0 * (i as f32) / (n as f32);
            for v in [x, y] {
                let exact = libm::log(f64::from(v));
                let err = (f64::from(fast_ln(v)) - exact).abs();
                if err > 1.0e-7 {
                    worst = worst.max(ulp_error(fast_ln(v), exact));
                }
            }
        }
        assert!(worst < 3.0, "worst error {worst} ulp");
    }
}
