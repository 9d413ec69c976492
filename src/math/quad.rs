//! The approximations four lanes at a time on `glam::Vec4` (SSE2 on x86_64):
//! `exp`, `ln`, `ln(1 + e)`, the log-sigmoid and the binary entropy.

use super::approx::{EXP_POLY, LN2_HI, LN2_LO, LN_POLY, LOG2E, ROUND_MAGIC};
use glam::Vec4;

/// [`fast_exp`](super::fast_exp) four lanes at a time: float steps as `glam::Vec4` (SSE2 on
/// x86_64), integer steps on `[u32; 4]`, which LLVM vectorises as one quad.
/// The same operations in the same order as [`fast_exp`](super::fast_exp), hence the same
/// results bit for bit.
#[doc(hidden)]
#[inline(always)]
pub fn exp4(x: Vec4) -> Vec4 {
    exp4_in_range(x.max(Vec4::splat(-87.0)).min(Vec4::splat(88.0)))
}

/// [`exp4`] for inputs in `[-87, 88]` (the same bits there, without the clamp).
#[inline(always)]
pub(crate) fn exp4_in_range(x: Vec4) -> Vec4 {
    let shifted = x * LOG2E + Vec4::splat(ROUND_MAGIC);
    let n = shifted - Vec4::splat(ROUND_MAGIC);
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = Vec4::splat(EXP_POLY[0]);
    for &c in &EXP_POLY[1..] {
        p = p * r + Vec4::splat(c);
    }
    let y = p * (r * r) + r + Vec4::ONE;
    let sb = bits4(shifted);
    let scale: [u32; 4] = core::array::from_fn(|i| {
        sb[i]
            .wrapping_sub(ROUND_MAGIC.to_bits())
            .wrapping_add(127)
            .wrapping_shl(23)
    });
    y * from_bits4(scale)
}

/// [`fast_ln`](super::fast_ln) four lanes at a time (same results bit for bit).
#[doc(hidden)]
#[inline(always)]
pub fn ln4(x: Vec4) -> Vec4 {
    let xb = bits4(x);
    let shifted: [u32; 4] = core::array::from_fn(|i| xb[i].wrapping_sub(0x3f35_04f3));
    let e = Vec4::from_array(shifted.map(|s| ((s as i32) >> 23) as f32));
    let mant: [u32; 4] =
        core::array::from_fn(|i| (shifted[i] & 0x007f_ffff).wrapping_add(0x3f35_04f3));
    let m = from_bits4(mant) - Vec4::ONE;
    let z = m * m;
    let mut p = Vec4::splat(LN_POLY[0]);
    for &c in &LN_POLY[1..] {
        p = p * m + Vec4::splat(c);
    }
    let y = p * m * z - 0.5 * z + m;
    y + e * core::f32::consts::LN_2
}

#[inline(always)]
fn bits4(v: Vec4) -> [u32; 4] {
    v.to_array().map(f32::to_bits)
}

#[inline(always)]
fn from_bits4(b: [u32; 4]) -> Vec4 {
    Vec4::from_array(b.map(f32::from_bits))
}

/// `2 / (2k + 1)`, `k = 0..7`: the series `ln(1 + e) = 2 atanh(t)
/// = sum_k 2 t^(2k+1) / (2k + 1)` with `t = e / (2 + e)`.
pub(super) const ATANH_SERIES: [f32; 7] = [
    2.0,
    2.0 / 3.0,
    2.0 / 5.0,
    2.0 / 7.0,
    2.0 / 9.0,
    2.0 / 11.0,
    2.0 / 13.0,
];

/// `ln(1 + e)` for `e` in `[0, 1]`, four lanes: `2 atanh(e / (2 + e))` as the
/// series to `t^13` (`t <= 1/3`, truncation below `2e-8` relative). Unlike
/// `ln(1 + e)` through [`fast_ln`](super::fast_ln), which loses the low bits of `e` in the
/// sum `1 + e`, this keeps a small relative error for tiny `e` (tested below
/// 4 ulp against f64 over `[0, 1]`); one division, no bit manipulation.
#[doc(hidden)]
#[inline(always)]
pub fn ln_1p_unit4(e: Vec4) -> Vec4 {
    atanh_series(e / (Vec4::splat(2.0) + e))
}

/// `2 atanh(t)` for `t` in `[0, 1/3]`: the series of [`ATANH_SERIES`].
#[inline(always)]
fn atanh_series(t: Vec4) -> Vec4 {
    let u = t * t;
    let mut p = Vec4::splat(ATANH_SERIES[6]);
    for &c in ATANH_SERIES[..6].iter().rev() {
        p = p * u + Vec4::splat(c);
    }
    p * t
}

/// Largest `|x|` whose `e^-|x|` the log-sigmoid and entropy helpers use;
/// beyond it `e^-60 < 1e-26` stands in (an absolute error below 1e-26 in
/// `ln sigma`, `sigma` and `H / |x|`), so that no step meets a denormal,
/// which costs a microcode assist per operation on x86.
pub(super) const TAIL_CLAMP: f32 = 60.0;

/// `e^-|x|` with `|x|` clamped to `TAIL_CLAMP` (60).
#[doc(hidden)]
#[inline(always)]
pub fn exp_neg_abs4(x: Vec4) -> Vec4 {
    exp4(-x.abs().min(Vec4::splat(TAIL_CLAMP)))
}

/// `ln sigma(x) = min(x, 0) - ln(1 + e^-|x|)`, four lanes ([`exp4`] and
/// [`ln_1p_unit4`]): within 4 ulp or `2e-7` absolute of f64 for any finite `x`.
#[doc(hidden)]
#[inline(always)]
pub fn log_sigmoid4(x: Vec4) -> Vec4 {
    log_sigmoid_tail4(x, exp_neg_abs4(x))
}

/// [`log_sigmoid4`] given `e = exp_neg_abs4(x)`.
#[doc(hidden)]
#[inline(always)]
pub fn log_sigmoid_tail4(x: Vec4, e: Vec4) -> Vec4 {
    x.min(Vec4::ZERO) - ln_1p_unit4(e)
}

/// Quads per stage of [`log_sigmoid_quads`] and the staged kernels.
#[doc(hidden)]
pub const STAGE_QUADS: usize = 16;

/// `x -> ln sigma(x)` in place, stage by stage over [`STAGE_QUADS`] quads:
/// one quad's exponential, division and polynomial form a dependency chain
/// of ~100 cycles, so a loop of independent iterations per stage keeps many
/// quads in flight where a fused loop is bound by that latency.
#[doc(hidden)]
pub fn log_sigmoid_quads(x: &mut [Vec4]) {
    let mut e = [Vec4::ZERO; STAGE_QUADS];
    for chunk in x.chunks_mut(STAGE_QUADS) {
        for (ei, xi) in e.iter_mut().zip(chunk.iter()) {
            *ei = exp_neg_abs4(*xi);
        }
        for (xi, ei) in chunk.iter_mut().zip(e.iter()) {
            *xi = log_sigmoid_tail4(*xi, *ei);
        }
    }
}

/// `(sigma(x), H(sigma(x)))` four lanes, with `H` the binary entropy in nats:
/// with `a = |x|`, `e = exp(-a)` and `d = 1 / (1 + e)`,
/// `sigma(x) = d` for `x >= 0` and `e d` otherwise (relative accuracy in the
/// small tail), and `H = ln(1 + e) + a e d`. One [`exp4`], one division and a
/// degree-7 polynomial per lane; absolute error below `2e-7` on both (tested).
#[doc(hidden)]
#[inline(always)]
pub fn sigmoid_entropy4(x: Vec4) -> (Vec4, Vec4) {
    sigmoid_entropy_tail4(x, exp_neg_abs4(x))
}

/// [`sigmoid_entropy4`] given `e = exp_neg_abs4(x)`.
#[doc(hidden)]
#[inline(always)]
pub fn sigmoid_entropy_tail4(x: Vec4, e: Vec4) -> (Vec4, Vec4) {
    let a = x.abs();
    // One division for both 1 / (1 + e) and 1 / (2 + e).
    let (s1, s2) = (Vec4::ONE + e, Vec4::splat(2.0) + e);
    let r = Vec4::ONE / (s1 * s2);
    let d = s2 * r;
    let ed = e * d;
    let p = Vec4::select(x.cmpge(Vec4::ZERO), d, ed);
    let h = atanh_series(e * s1 * r) + a * ed;
    (p, h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::tests::ulp_error;

    /// Log-spaced and uniform points of `[0, 1]`, four at a time.
    fn unit_points() -> impl Iterator<Item = Vec4> {
        (0..50_000).map(|i| {
            let f = i as f32 / 50_000.0;
            Vec4::new(
                libm::exp10f(-30.0 * f),
                f,
                1.0 - f * 1e-3,
                (f * 7.0).fract(),
            )
        })
    }

    #[test]
    fn ln_1p_unit4_is_within_4_ulp_of_f64_log1p_on_zero_to_one() {
        let mut worst: f64 = 0.0;
        for e in unit_points() {
            let got = ln_1p_unit4(e).to_array();
            for (g, x) in got.iter().zip(e.to_array()) {
                worst = worst.max(ulp_error(*g, libm::log1p(f64::from(x))));
            }
        }
        assert!(worst < 4.0, "worst error {worst} ulp");
        assert_eq!(ln_1p_unit4(Vec4::ZERO), Vec4::ZERO);
    }

    /// Arguments of log-sigmoids and entropies: returns differences up to 25
    /// times beta from 1e-3 to 1e3, both signs, and zero.
    fn logits() -> impl Iterator<Item = Vec4> {
        (0..20_000).map(|i| {
            let f = i as f32 / 20_000.0;
            let big = 25.0e3 * f;
            let small = libm::exp10f(-6.0 + 8.0 * f);
            Vec4::new(big, -big, small, -40.0 + 80.0 * f)
        })
    }

    #[test]
    fn log_sigmoid4_matches_f64_to_4_ulp_or_2e_7() {
        for x in logits() {
            let got = log_sigmoid4(x).to_array();
            for (g, x) in got.iter().zip(x.to_array()) {
                let x = f64::from(x);
                let want = -(1.0 + (-x.abs()).exp()).ln() + x.min(0.0);
                let err = (f64::from(*g) - want).abs();
                assert!(
                    err <= 2e-7 || ulp_error(*g, want) < 4.0,
                    "x {x}: {g} vs {want}"
                );
            }
        }
    }

    #[test]
    fn sigmoid_entropy4_matches_f64_to_2e_7_absolute() {
        for x in logits() {
            let (p, h) = sigmoid_entropy4(x);
            for ((p, h), x) in p.to_array().iter().zip(h.to_array()).zip(x.to_array()) {
                let x = f64::from(x);
                let q = 1.0 / (1.0 + (-x).exp());
                let hq = if q <= 0.0 || q >= 1.0 {
                    0.0
                } else {
                    -q * q.ln() - (1.0 - q) * (1.0 - q).ln()
                };
                // f64's own 1 - q loses ~1e-16 absolute: compare absolutely.
                assert!((f64::from(*p) - q).abs() < 2e-7, "p at {x}: {p} vs {q}");
                assert!((f64::from(h) - hq).abs() < 2e-7, "H at {x}: {h} vs {hq}");
                if x < -1.0 && x > -60.0 {
                    // The small tail keeps its relative accuracy.
                    assert!(ulp_error(*p, q) < 8.0, "p tail at {x}");
                }
            }
        }
    }
}
