//! [`Block`] as one 256-bit AVX register, for the run-time selected AVX2 copy
//! of the backward pass (`std` on x86_64 only).

use super::approx::{EXP_POLY, LN2_HI, LN2_LO, LN_POLY, LOG2E, ROUND_MAGIC};
use super::{Block, BlockKernel, Lanes, LANES};
use core::arch::x86_64::*;

/// Eight lanes in one AVX register. A value is only created and used in
/// code compiled with AVX2 that runs after the CPU was found to have it
/// (`plan`'s run-time dispatch): that is what makes the calls below sound.
#[derive(Clone, Copy)]
pub(crate) struct Avx(__m256);

// Each method calls an `#[target_feature(enable = "avx2")]` function: the
// intrinsics inline into it, and it inlines into the AVX2 copy of the pass
// that calls the method (intrinsics called from the method itself would
// stay out-of-line calls, the method having no AVX2).
//
// SAFETY (every `unsafe` below): the CPU has AVX2 wherever an `Avx` exists
// (see the type); `load`/`store` go through `&Lanes` / `&mut Lanes`, valid
// for eight unaligned f32.
/// A lane-wise operation of two blocks as one intrinsic.
macro_rules! binary {
    ($name:ident, $op:ident) => {
        #[inline(always)]
        fn $name(self, b: Self) -> Self {
            #[target_feature(enable = "avx2")]
            #[inline]
            fn f(a: __m256, b: __m256) -> __m256 {
                $op(a, b)
            }
            Avx(unsafe { f(self.0, b.0) })
        }
    };
}

impl Block for Avx {
    #[inline(always)]
    fn load(a: &Lanes) -> Self {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(a: &Lanes) -> __m256 {
            unsafe { _mm256_loadu_ps(a.as_ptr()) }
        }
        Avx(unsafe { f(a) })
    }
    #[inline(always)]
    fn store(self, a: &mut Lanes) {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(v: __m256, a: &mut Lanes) {
            unsafe { _mm256_storeu_ps(a.as_mut_ptr(), v) }
        }
        unsafe { f(self.0, a) }
    }
    #[inline(always)]
    fn splat(x: f32) -> Self {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(x: f32) -> __m256 {
            _mm256_set1_ps(x)
        }
        Avx(unsafe { f(x) })
    }
    binary!(add, _mm256_add_ps);
    binary!(sub, _mm256_sub_ps);
    binary!(mul, _mm256_mul_ps);
    binary!(min, _mm256_min_ps);
    binary!(max, _mm256_max_ps);
    #[inline(always)]
    fn exp_in_range(self) -> Self {
        Avx(unsafe { exp8_in_range(self.0) })
    }
    #[inline(always)]
    fn ln(self) -> Self {
        Avx(unsafe { ln8(self.0) })
    }
}

impl super::KernelBlock for Avx {
    binary!(div, _mm256_div_ps);
    #[inline(always)]
    fn abs(self) -> Self {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(a: __m256) -> __m256 {
            _mm256_andnot_ps(_mm256_set1_ps(-0.0), a)
        }
        Avx(unsafe { f(self.0) })
    }
    #[inline(always)]
    fn select_ge(self, b: Self, yes: Self, no: Self) -> Self {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(a: __m256, b: __m256, yes: __m256, no: __m256) -> __m256 {
            _mm256_blendv_ps(no, yes, _mm256_cmp_ps::<_CMP_GE_OQ>(a, b))
        }
        Avx(unsafe { f(self.0, b.0, yes.0, no.0) })
    }
    #[inline(always)]
    fn select_gt(self, b: Self, yes: Self, no: Self) -> Self {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(a: __m256, b: __m256, yes: __m256, no: __m256) -> __m256 {
            _mm256_blendv_ps(no, yes, _mm256_cmp_ps::<_CMP_GT_OQ>(a, b))
        }
        Avx(unsafe { f(self.0, b.0, yes.0, no.0) })
    }
    #[inline(always)]
    fn all_le(self, b: Self) -> bool {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(a: __m256, b: __m256) -> bool {
            _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(a, b)) == 0xff
        }
        unsafe { f(self.0, b.0) }
    }
    #[inline(always)]
    fn rows(th: &[glam::Vec4; LANES]) -> [Self; 4] {
        #[target_feature(enable = "avx2")]
        #[inline]
        fn f(th: &[glam::Vec4; LANES]) -> [__m256; 4] {
            // Row k: reward vectors k and k + 4 in the two halves, then
            // a 4 x 4 transpose within each half.
            let v: [__m256; 4] = core::array::from_fn(|k| {
                let (lo, hi): (__m128, __m128) = (th[k].into(), th[k + 4].into());
                _mm256_set_m128(hi, lo)
            });
            let t0 = _mm256_unpacklo_ps(v[0], v[1]);
            let t1 = _mm256_unpacklo_ps(v[2], v[3]);
            let t2 = _mm256_unpackhi_ps(v[0], v[1]);
            let t3 = _mm256_unpackhi_ps(v[2], v[3]);
            let (d0, d1) = (_mm256_castps_pd(t0), _mm256_castps_pd(t1));
            let (d2, d3) = (_mm256_castps_pd(t2), _mm256_castps_pd(t3));
            [
                _mm256_castpd_ps(_mm256_unpacklo_pd(d0, d1)),
                _mm256_castpd_ps(_mm256_unpackhi_pd(d0, d1)),
                _mm256_castpd_ps(_mm256_unpacklo_pd(d2, d3)),
                _mm256_castpd_ps(_mm256_unpackhi_pd(d2, d3)),
            ]
        }
        unsafe { f(th) }.map(Avx)
    }
}

/// Whether the CPU runs AVX2 (cached by std).
fn has_avx2() -> bool {
    std::is_x86_feature_detected!("avx2")
}

/// `k` on [`Avx`] blocks, compiled with AVX2 (`k.run` is inline(always)).
#[target_feature(enable = "avx2")]
fn run_avx2<K: BlockKernel>(k: K) -> K::Output {
    k.run::<Avx>()
}

/// `k` on [`Avx`] blocks when the CPU has AVX2; otherwise `k` back.
#[inline]
pub(crate) fn run<K: BlockKernel>(k: K) -> Result<K::Output, K> {
    if has_avx2() {
        // SAFETY: the CPU has AVX2 (checked just above).
        Ok(unsafe { run_avx2(k) })
    } else {
        Err(k)
    }
}

/// The steps of [`super::fast_exp`] after its clamp, in its order, on
/// eight lanes in `[-87, 88]`.
#[target_feature(enable = "avx2")]
#[inline]
fn exp8_in_range(x: __m256) -> __m256 {
    let magic = _mm256_set1_ps(ROUND_MAGIC);
    let shifted = _mm256_add_ps(_mm256_mul_ps(x, _mm256_set1_ps(LOG2E)), magic);
    let n = _mm256_sub_ps(shifted, magic);
    let r = _mm256_sub_ps(
        _mm256_sub_ps(x, _mm256_mul_ps(n, _mm256_set1_ps(LN2_HI))),
        _mm256_mul_ps(n, _mm256_set1_ps(LN2_LO)),
    );
    let mut p = _mm256_set1_ps(EXP_POLY[0]);
    for &c in &EXP_POLY[1..] {
        p = _mm256_add_ps(_mm256_mul_ps(p, r), _mm256_set1_ps(c));
    }
    let y = _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(p, _mm256_mul_ps(r, r)), r),
        _mm256_set1_ps(1.0),
    );
    let bits = _mm256_castps_si256(shifted);
    let nb = _mm256_sub_epi32(bits, _mm256_set1_epi32(ROUND_MAGIC.to_bits() as i32));
    let scale = _mm256_slli_epi32(_mm256_add_epi32(nb, _mm256_set1_epi32(127)), 23);
    _mm256_mul_ps(y, _mm256_castsi256_ps(scale))
}

/// The steps of [`super::fast_ln`], in its order, on eight lanes.
#[target_feature(enable = "avx2")]
#[inline]
fn ln8(x: __m256) -> __m256 {
    let bits = _mm256_castps_si256(x);
    let shifted = _mm256_sub_epi32(bits, _mm256_set1_epi32(0x3f35_04f3));
    let e = _mm256_cvtepi32_ps(_mm256_srai_epi32(shifted, 23));
    let mant = _mm256_add_epi32(
        _mm256_and_si256(shifted, _mm256_set1_epi32(0x007f_ffff)),
        _mm256_set1_epi32(0x3f35_04f3),
    );
    let m = _mm256_sub_ps(_mm256_castsi256_ps(mant), _mm256_set1_ps(1.0));
    let z = _mm256_mul_ps(m, m);
    let mut p = _mm256_set1_ps(LN_POLY[0]);
    for &c in &LN_POLY[1..] {
        p = _mm256_add_ps(_mm256_mul_ps(p, m), _mm256_set1_ps(c));
    }
    let y = _mm256_add_ps(
        _mm256_sub_ps(
            _mm256_mul_ps(_mm256_mul_ps(p, m), z),
            _mm256_mul_ps(_mm256_set1_ps(0.5), z),
        ),
        m,
    );
    _mm256_add_ps(y, _mm256_mul_ps(e, _mm256_set1_ps(core::f32::consts::LN_2)))
}

#[cfg(test)]
mod tests {
    use super::super::{fast_exp, fast_ln, Block, Lanes, Quads};
    use super::Avx;

    #[test]
    fn avx_block_equals_the_portable_block_bit_for_bit() {
        if !std::is_x86_feature_detected!("avx2") {
            return; // nothing to compare on this CPU
        }
        for i in 0..4000 {
            let x: Lanes = core::array::from_fn(|l| -100.0 + 0.05 * (8 * i + l) as f32);
            let pos: Lanes =
                core::array::from_fn(|l| 1.0e-30 * 1.02f32.powi((8 * i + l) as i32 / 4));
            let b: Lanes = core::array::from_fn(|l| 0.3 - 0.1 * l as f32);
            let (mut a, mut q) = ([[0.0f32; 8]; 7], [[0.0f32; 8]; 7]);
            let clamped = Quads::load(&x)
                .max(Quads::splat(-87.0))
                .min(Quads::splat(88.0));
            let (xa, xq, ba, bq) = (
                Avx::load(&x),
                Quads::load(&x),
                Avx::load(&b),
                Quads::load(&b),
            );
            for (k, (va, vq)) in [
                (
                    xa.max(Avx::splat(-87.0))
                        .min(Avx::splat(88.0))
                        .exp_in_range(),
                    clamped.exp_in_range(),
                ),
                (Avx::load(&pos).ln(), Quads::load(&pos).ln()),
                (xa.add(ba), xq.add(bq)),
                (xa.sub(ba), xq.sub(bq)),
                (xa.mul(ba), xq.mul(bq)),
                (xa.min(ba), xq.min(bq)),
                (xa.max(ba), xq.max(bq)),
            ]
            .into_iter()
            .enumerate()
            {
                va.store(&mut a[k]);
                vq.store(&mut q[k]);
            }
            for l in 0..8 {
                assert_eq!(a[0][l].to_bits(), fast_exp(x[l]).to_bits(), "exp({})", x[l]);
                assert_eq!(
                    a[1][l].to_bits(),
                    fast_ln(pos[l]).to_bits(),
                    "ln({})",
                    pos[l]
                );
            }
            for k in 0..7 {
                let (ab, qb) = (a[k].map(f32::to_bits), q[k].map(f32::to_bits));
                assert_eq!(ab, qb, "operation {k}");
            }
        }
    }
}
