//! Scalar and lane-wise elementary functions: the only caller of `libm`.
//!
//! The hot loops evaluate `exp` and `log` on [`LANES`] hypotheses at once. The
//! lane-wise versions here are branch-free polynomial approximations (Cephes
//! style) that the compiler turns into SIMD code on any target; their maximum
//! relative error against `libm` is tested in this module (a few ulp).

use glam::Vec4;

/// Number of hypotheses (or beta values) that travel together through a hot loop.
pub const LANES: usize = 8;

const _: () = assert!(LANES.is_multiple_of(4), "LANES must be a multiple of 4");

/// One value per lane.
pub type Lanes = [f32; LANES];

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
#[inline(always)]
pub fn fmax(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// `min(a, b)` as one SIMD instruction (`minps`); see [`fmax`].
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

pub(crate) const LOG2E: f32 = core::f32::consts::LOG2_E;
pub(crate) const LN2_HI: f32 = 0.693_359_4;
pub(crate) const LN2_LO: f32 = -2.121_944_4e-4;
/// Adding and subtracting 1.5 * 2^23 rounds an f32 of magnitude < 2^22 to an integer.
pub(crate) const ROUND_MAGIC: f32 = 12_582_912.0;

/// `exp(x)` for one value, branch-free, relative error below 3 ulp on
/// `[-87, 88]`; inputs below -87 give a value near `e^-87` rather than a
/// denormal (callers only add such values to terms of order one). NaN input
/// gives an unspecified value: callers validate their inputs.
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

/// Number of `glam::Vec4` in one [`Lanes`].
pub const QUADS: usize = LANES / 4;

/// [`Lanes`] as `Vec4`s, so that element-wise arithmetic on a block is explicit
/// SIMD (SSE2 on x86_64, scalar on targets without SIMD) instead of whatever the
/// auto-vectoriser picks: left alone it vectorises across cells with strided
/// loads, which costs more than it saves.
pub type Quads = [glam::Vec4; QUADS];

/// Load a block into [`Quads`].
#[inline(always)]
pub fn load(a: &Lanes) -> Quads {
    core::array::from_fn(|q| glam::Vec4::new(a[4 * q], a[4 * q + 1], a[4 * q + 2], a[4 * q + 3]))
}

/// Store [`Quads`] into a block.
#[inline(always)]
pub fn store(a: &mut Lanes, v: &Quads) {
    for (q, x) in v.iter().enumerate() {
        let arr = x.to_array();
        a[4 * q..4 * q + 4].copy_from_slice(&arr);
    }
}

/// Apply `f` to each `Vec4` of a block: `f(a)`.
#[inline(always)]
pub fn map1(a: &Quads, f: impl Fn(glam::Vec4) -> glam::Vec4) -> Quads {
    core::array::from_fn(|q| f(a[q]))
}

/// Apply `f` to each pair of `Vec4` of two blocks.
#[inline(always)]
pub fn map2(a: &Quads, b: &Quads, f: impl Fn(glam::Vec4, glam::Vec4) -> glam::Vec4) -> Quads {
    core::array::from_fn(|q| f(a[q], b[q]))
}

/// One block of [`LANES`] values held in SIMD registers, so that a hot loop is
/// written once and compiled for the portable [`Quads`] and, under `std` on
/// x86_64, for one 256-bit AVX register. Every implementation performs the same
/// IEEE operations in the same order (nothing fused), so the results are the
/// same bits whichever block type runs.
pub(crate) trait Block: Copy {
    /// Load a block.
    fn load(a: &Lanes) -> Self;
    /// Store a block.
    fn store(self, a: &mut Lanes);
    /// Every lane `x`.
    fn splat(x: f32) -> Self;
    /// Lane-wise `self + b`.
    fn add(self, b: Self) -> Self;
    /// Lane-wise `self - b`.
    fn sub(self, b: Self) -> Self;
    /// Lane-wise `self * b`.
    fn mul(self, b: Self) -> Self;
    /// Lane-wise [`fmin`].
    fn min(self, b: Self) -> Self;
    /// Lane-wise [`fmax`].
    fn max(self, b: Self) -> Self;
    /// Lane-wise [`fast_exp`] for lanes known to be in `[-87, 88]` (the same
    /// bits there, without the clamp); other lanes give unspecified values.
    fn exp_in_range(self) -> Self;
    /// Lane-wise [`fast_ln`], bit for bit.
    fn ln(self) -> Self;
    /// Whether the block's rarely used large kernels are better called than
    /// inlined into every copy of a hot loop (flash on a microcontroller).
    const OUT_OF_LINE: bool = false;
}

impl Block for Quads {
    const OUT_OF_LINE: bool = true;
    #[inline(always)]
    fn load(a: &Lanes) -> Self {
        load(a)
    }
    #[inline(always)]
    fn store(self, a: &mut Lanes) {
        store(a, &self)
    }
    #[inline(always)]
    fn splat(x: f32) -> Self {
        [glam::Vec4::splat(x); QUADS]
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        map2(&self, &b, |x, y| x + y)
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        map2(&self, &b, |x, y| x - y)
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        map2(&self, &b, |x, y| x * y)
    }
    #[inline(always)]
    fn min(self, b: Self) -> Self {
        map2(&self, &b, glam::Vec4::min)
    }
    #[inline(always)]
    fn max(self, b: Self) -> Self {
        map2(&self, &b, glam::Vec4::max)
    }
    #[inline(always)]
    fn exp_in_range(self) -> Self {
        #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
        {
            map1(&self, exp4_in_range)
        }
        #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
        {
            map1(&self, |x| {
                glam::Vec4::from_array(x.to_array().map(fast_exp))
            })
        }
    }
    #[inline(always)]
    fn ln(self) -> Self {
        map1(&self, ln_quad)
    }
}

/// What the cheap kernels (comparisons, e-stops: likelihoods and EIG) need
/// of a [`Block`] beyond the backward pass's operations. As for [`Block`],
/// every implementation performs the same IEEE operations, so a kernel
/// written once over `KernelBlock` gives the same bits on the portable
/// [`Quads`] and on the AVX block.
pub(crate) trait KernelBlock: Block {
    /// Lane-wise `self / b` (correctly rounded).
    fn div(self, b: Self) -> Self;
    /// Lane-wise `|self|` (the sign bit cleared).
    fn abs(self) -> Self;
    /// `yes` in the lanes where `self >= b`, else `no`.
    fn select_ge(self, b: Self, yes: Self, no: Self) -> Self;
    /// `yes` in the lanes where `self > b`, else `no`.
    fn select_gt(self, b: Self, yes: Self, no: Self) -> Self;
    /// Whether every lane has `self <= b`.
    fn all_le(self, b: Self) -> bool;
    /// Colour rows of [`LANES`] reward vectors: `rows[c]` lane `l` is
    /// `th[l][c]` (a transpose; no arithmetic).
    fn rows(th: &[glam::Vec4; LANES]) -> [Self; 4];
}

impl KernelBlock for Quads {
    #[inline(always)]
    fn div(self, b: Self) -> Self {
        map2(&self, &b, |x, y| x / y)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        map1(&self, glam::Vec4::abs)
    }
    #[inline(always)]
    fn select_ge(self, b: Self, yes: Self, no: Self) -> Self {
        core::array::from_fn(|q| glam::Vec4::select(self[q].cmpge(b[q]), yes[q], no[q]))
    }
    #[inline(always)]
    fn select_gt(self, b: Self, yes: Self, no: Self) -> Self {
        core::array::from_fn(|q| glam::Vec4::select(self[q].cmpgt(b[q]), yes[q], no[q]))
    }
    #[inline(always)]
    fn all_le(self, b: Self) -> bool {
        self.iter().zip(b.iter()).all(|(x, y)| x.cmple(*y).all())
    }
    #[inline(always)]
    fn rows(th: &[glam::Vec4; LANES]) -> [Self; 4] {
        let m: [glam::Mat4; QUADS] = core::array::from_fn(|q| {
            glam::Mat4::from_cols(th[4 * q], th[4 * q + 1], th[4 * q + 2], th[4 * q + 3])
                .transpose()
        });
        core::array::from_fn(|c| core::array::from_fn(|q| m[q].col(c)))
    }
}

/// A computation written once over [`KernelBlock`], run by [`run_kernel`]
/// on the best block type the CPU has.
pub(crate) trait BlockKernel {
    /// What the computation returns.
    type Output;
    /// Run on block type `B`. Implementations are `#[inline(always)]` (and
    /// so is everything they call that uses `B`), so that the AVX copy is
    /// compiled inside the AVX2 function that calls it.
    fn run<B: KernelBlock>(self) -> Self::Output;
}

/// Run `k` on the AVX block when the CPU has AVX2 (`std` on x86_64), else on
/// the portable [`Quads`]; the same bits either way.
#[inline]
pub(crate) fn run_kernel<K: BlockKernel>(k: K) -> K::Output {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    let k = match avx::run(k) {
        Ok(out) => return out,
        Err(k) => k,
    };
    k.run::<Quads>()
}

/// [`run_kernel`] without run-time dispatch: the portable [`Quads`] (what a
/// C host or a firmware runs), for tests that compare the copies.
#[cfg(test)]
pub(crate) fn run_kernel_portable<K: BlockKernel>(k: K) -> K::Output {
    k.run::<Quads>()
}

/// [`exp4`] on a block: clamp to `[-87, 88]`, then [`Block::exp_in_range`].
#[inline(always)]
pub(crate) fn exp_block<B: Block>(x: B) -> B {
    x.max(B::splat(-87.0)).min(B::splat(88.0)).exp_in_range()
}

/// [`exp_neg_abs4`] on a block.
#[inline(always)]
pub(crate) fn exp_neg_abs_block<B: KernelBlock>(x: B) -> B {
    exp_block(B::splat(0.0).sub(x.abs().min(B::splat(TAIL_CLAMP))))
}

/// [`atanh_series`] on a block.
#[inline(always)]
fn atanh_series_block<B: KernelBlock>(t: B) -> B {
    let u = t.mul(t);
    let mut p = B::splat(ATANH_SERIES[6]);
    for &c in ATANH_SERIES[..6].iter().rev() {
        p = p.mul(u).add(B::splat(c));
    }
    p.mul(t)
}

/// [`log_sigmoid_tail4`] on a block.
#[inline(always)]
pub(crate) fn log_sigmoid_tail_block<B: KernelBlock>(x: B, e: B) -> B {
    let t = e.div(B::splat(2.0).add(e));
    x.min(B::splat(0.0)).sub(atanh_series_block(t))
}

/// [`sigmoid_entropy_tail4`] on a block.
#[inline(always)]
pub(crate) fn sigmoid_entropy_tail_block<B: KernelBlock>(x: B, e: B) -> (B, B) {
    let a = x.abs();
    let (s1, s2) = (B::splat(1.0).add(e), B::splat(2.0).add(e));
    let r = B::splat(1.0).div(s1.mul(s2));
    let d = s2.mul(r);
    let ed = e.mul(d);
    let p = x.select_ge(B::splat(0.0), d, ed);
    let h = atanh_series_block(e.mul(s1).mul(r)).add(a.mul(ed));
    (p, h)
}

/// [`fast_ln`] on one `Vec4`.
#[inline(always)]
fn ln_quad(x: glam::Vec4) -> glam::Vec4 {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    {
        ln4(x)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    {
        glam::Vec4::from_array(x.to_array().map(fast_ln))
    }
}

/// Evaluate an expression for every lane; a loop the compiler vectorises.
macro_rules! per_lane {
    ($l:ident => $e:expr) => {{
        let mut out = [0.0f32; LANES];
        for $l in 0..LANES {
            out[$l] = $e;
        }
        out
    }};
}
pub(crate) use per_lane;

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

/// Lane-wise [`fast_exp`], written stage by stage so that every stage is one
/// vector operation (same results as [`fast_exp`] bit for bit).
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

/// [`fast_exp`] four lanes at a time: float steps as `glam::Vec4` (SSE2 on
/// x86_64), integer steps on `[u32; 4]`, which LLVM vectorises as one quad.
/// The same operations in the same order as [`fast_exp`], hence the same
/// results bit for bit.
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

/// [`fast_ln`] four lanes at a time (same results bit for bit).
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
const ATANH_SERIES: [f32; 7] = [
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
/// `ln(1 + e)` through [`fast_ln`], which loses the low bits of `e` in the
/// sum `1 + e`, this keeps a small relative error for tiny `e` (tested below
/// 4 ulp against f64 over `[0, 1]`); one division, no bit manipulation.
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
const TAIL_CLAMP: f32 = 60.0;

/// `e^-|x|` with `|x|` clamped to `TAIL_CLAMP` (60).
#[inline(always)]
pub fn exp_neg_abs4(x: Vec4) -> Vec4 {
    exp4(-x.abs().min(Vec4::splat(TAIL_CLAMP)))
}

/// `ln sigma(x) = min(x, 0) - ln(1 + e^-|x|)`, four lanes ([`exp4`] and
/// [`ln_1p_unit4`]): within 4 ulp or `2e-7` absolute of f64 for any finite `x`.
#[inline(always)]
pub fn log_sigmoid4(x: Vec4) -> Vec4 {
    log_sigmoid_tail4(x, exp_neg_abs4(x))
}

/// [`log_sigmoid4`] given `e = exp_neg_abs4(x)`.
#[inline(always)]
pub fn log_sigmoid_tail4(x: Vec4, e: Vec4) -> Vec4 {
    x.min(Vec4::ZERO) - ln_1p_unit4(e)
}

/// Quads per stage of [`log_sigmoid_quads`] and the staged kernels.
pub const STAGE_QUADS: usize = 16;

/// `x -> ln sigma(x)` in place, stage by stage over [`STAGE_QUADS`] quads:
/// one quad's exponential, division and polynomial form a dependency chain
/// of ~100 cycles, so a loop of independent iterations per stage keeps many
/// quads in flight where a fused loop is bound by that latency.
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
#[inline(always)]
pub fn sigmoid_entropy4(x: Vec4) -> (Vec4, Vec4) {
    sigmoid_entropy_tail4(x, exp_neg_abs4(x))
}

/// [`sigmoid_entropy4`] given `e = exp_neg_abs4(x)`.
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

/// Lane blocks as SSE quads: [`exp4`] and [`ln4`] applied quad by quad.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod sse {
    use super::Lanes;
    use glam::Vec4;

    /// Apply a four-lane function to each quad of a block.
    #[inline(always)]
    pub(super) fn map_quads(x: &Lanes, f: impl Fn(Vec4) -> Vec4) -> Lanes {
        let mut out = [0.0f32; super::LANES];
        // Fixed-size quads: no length check left for the optimiser to prove.
        let (outs, _) = out.as_chunks_mut::<4>();
        let (ins, _) = x.as_chunks::<4>();
        for (o, i) in outs.iter_mut().zip(ins) {
            *o = f(Vec4::from_array(*i)).to_array();
        }
        out
    }
}

/// [`Block`] as one 256-bit AVX register, for the run-time selected AVX2 copy
/// of the backward pass (`std` on x86_64 only).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(unsafe_code)]
pub(crate) mod avx {
    use super::{
        Block, BlockKernel, Lanes, EXP_POLY, LANES, LN2_HI, LN2_LO, LN_POLY, LOG2E, ROUND_MAGIC,
    };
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
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulp_error(approx: f32, exact: f64) -> f64 {
        let ulp = f64::from(f32::EPSILON) * exact.abs().max(f64::from(f32::MIN_POSITIVE));
        (f64::from(approx) - exact).abs() / ulp
    }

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
