//! The approximations on one block of [`Lanes`]: stage by stage, each stage
//! one vector operation, or quad by quad with SSE2 (the same bits as on one
//! value).

use super::approx::{EXP_POLY, LN2_HI, LN2_LO, LN_POLY, LOG2E, ROUND_MAGIC};
use super::{fmax, fmin, per_lane, Lanes, LANES};
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
use super::{quad::exp4, quad::ln4, sse};

/// Lane-wise [`fast_exp`], written stage by stage so that every stage is one
/// vector operation (same results as [`fast_exp`] bit for bit).
#[doc(hidden)]
#[inline(always)]
pub fn exp_lanes(x: &Lanes) -> Lanes {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    {
        sse::map_quads(x, exp4)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    {
        exp_lanes_generic(x)
    }
}

/// [`exp_lanes`] in portable Rust (the auto-vectoriser's version).
#[inline(always)]
#[allow(dead_code)]
fn exp_lanes_generic(x: &Lanes) -> Lanes {
    let x = per_lane!(l => fmin(fmax(x[l], -87.0), 88.0));
    let shifted = per_lane!(l => x[l] * LOG2E + ROUND_MAGIC);
    let n = per_lane!(l => shifted[l] - ROUND_MAGIC);
    let r = per_lane!(l => x[l] - n[l] * LN2_HI - n[l] * LN2_LO);
    let mut p = [EXP_POLY[0]; LANES];
    for c in &EXP_POLY[1..] {
        p = per_lane!(l => p[l] * r[l] + c);
    }
    let y = per_lane!(l => p[l] * (r[l] * r[l]) + r[l] + 1.0);
    per_lane!(l => {
        let n_bits = shifted[l].to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
        y[l] * f32::from_bits(n_bits.wrapping_add(127).wrapping_shl(23))
    })
}

/// Lane-wise [`fast_ln`], stage by stage (same results bit for bit).
#[doc(hidden)]
#[inline(always)]
pub fn ln_lanes(x: &Lanes) -> Lanes {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    {
        sse::map_quads(x, ln4)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    {
        ln_lanes_generic(x)
    }
}

/// [`ln_lanes`] in portable Rust. On x86_64 the auto-vectoriser turns it into
/// a mix of vector and scalar code (the integer steps defeat it), hence the
/// explicit SSE2 version there.
#[inline(always)]
#[allow(dead_code)]
fn ln_lanes_generic(x: &Lanes) -> Lanes {
    let mut shifted = [0u32; LANES];
    for l in 0..LANES {
        shifted[l] = x[l].to_bits().wrapping_sub(0x3f35_04f3);
    }
    let e = per_lane!(l => ((shifted[l] as i32) >> 23) as f32);
    let m =
        per_lane!(l => f32::from_bits((shifted[l] & 0x007f_ffff).wrapping_add(0x3f35_04f3)) - 1.0);
    let mut p = [LN_POLY[0]; LANES];
    for c in &LN_POLY[1..] {
        p = per_lane!(l => p[l] * m[l] + c);
    }
    per_lane!(l => {
        let z = m[l] * m[l];
        let y = p[l] * m[l] * z - 0.5 * z + m[l];
        y + e[l] * core::f32::consts::LN_2
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{fast_exp, fast_ln};

    #[test]
    fn lane_versions_equal_the_scalar_versions_bit_for_bit() {
        for i in 0..1000 {
            let base = -80.0 + 0.16 * i as f32;
            let x: Lanes = core::array::from_fn(|l| base + 0.01 * l as f32);
            let e = exp_lanes(&x);
            let pos: Lanes = core::array::from_fn(|l| 1.0e-3 * (i * LANES + l + 1) as f32);
            let g = ln_lanes(&pos);
            let (eg, gg) = (exp_lanes_generic(&x), ln_lanes_generic(&pos));
            for l in 0..LANES {
                assert_eq!(e[l].to_bits(), fast_exp(x[l]).to_bits());
                assert_eq!(g[l].to_bits(), fast_ln(pos[l]).to_bits());
                assert_eq!(eg[l].to_bits(), e[l].to_bits());
                assert_eq!(gg[l].to_bits(), g[l].to_bits());
            }
        }
    }
}
