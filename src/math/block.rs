//! Blocks of [`LANES`] values in SIMD registers: the portable [`Quads`], the
//! [`Block`] and [`KernelBlock`] operations every block type provides, and
//! [`BlockKernel`], a computation written once over them.

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
use super::{fast_exp, fast_ln};
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
use super::{quad::exp4_in_range, quad::ln4};
use super::{Lanes, LANES};

/// Number of `glam::Vec4` in one [`Lanes`].
#[doc(hidden)]
pub const QUADS: usize = LANES / 4;

/// [`Lanes`] as `Vec4`s, so that element-wise arithmetic on a block is explicit
/// SIMD (SSE2 on x86_64, scalar on targets without SIMD) instead of whatever the
/// auto-vectoriser picks: left alone it vectorises across cells with strided
/// loads, which costs more than it saves.
#[doc(hidden)]
pub type Quads = [glam::Vec4; QUADS];

/// Load a block into [`Quads`].
#[doc(hidden)]
#[inline(always)]
pub fn load(a: &Lanes) -> Quads {
    core::array::from_fn(|q| glam::Vec4::new(a[4 * q], a[4 * q + 1], a[4 * q + 2], a[4 * q + 3]))
}

/// Store [`Quads`] into a block.
#[doc(hidden)]
#[inline(always)]
pub fn store(a: &mut Lanes, v: &Quads) {
    for (q, x) in v.iter().enumerate() {
        let arr = x.to_array();
        a[4 * q..4 * q + 4].copy_from_slice(&arr);
    }
}

/// Apply `f` to each `Vec4` of a block: `f(a)`.
#[doc(hidden)]
#[inline(always)]
pub fn map1(a: &Quads, f: impl Fn(glam::Vec4) -> glam::Vec4) -> Quads {
    core::array::from_fn(|q| f(a[q]))
}

/// Apply `f` to each pair of `Vec4` of two blocks.
#[doc(hidden)]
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
    /// Lane-wise [`fmin`](super::fmin).
    fn min(self, b: Self) -> Self;
    /// Lane-wise [`fmax`](super::fmax).
    fn max(self, b: Self) -> Self;
    /// Lane-wise [`fast_exp`](super::fast_exp) for lanes known to be in `[-87, 88]` (the same
    /// bits there, without the clamp); other lanes give unspecified values.
    fn exp_in_range(self) -> Self;
    /// Lane-wise [`fast_ln`](super::fast_ln), bit for bit.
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

/// [`fast_ln`](super::fast_ln) on one `Vec4`.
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

/// A computation written once over [`KernelBlock`], run by [`run_kernel`](super::run_kernel)
/// on the best block type the CPU has.
pub(crate) trait BlockKernel {
    /// What the computation returns.
    type Output;
    /// Run on block type `B`. Implementations are `#[inline(always)]` (and
    /// so is everything they call that uses `B`), so that the AVX copy is
    /// compiled inside the AVX2 function that calls it.
    fn run<B: KernelBlock>(self) -> Self::Output;
}
