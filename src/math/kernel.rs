//! Computations written once over [`KernelBlock`] and run on the best block
//! type the CPU has, and the approximations they share on a block.

#[cfg(all(feature = "std", target_arch = "x86_64"))]
use super::avx;
use super::quad::{ATANH_SERIES, TAIL_CLAMP};
use super::{Block, BlockKernel, KernelBlock, Quads};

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

/// [`exp4`](super::exp4) on a block: clamp to `[-87, 88]`, then [`Block::exp_in_range`].
#[inline(always)]
pub(crate) fn exp_block<B: Block>(x: B) -> B {
    x.max(B::splat(-87.0)).min(B::splat(88.0)).exp_in_range()
}

/// [`exp_neg_abs4`](super::exp_neg_abs4) on a block.
#[inline(always)]
pub(crate) fn exp_neg_abs_block<B: KernelBlock>(x: B) -> B {
    exp_block(B::splat(0.0).sub(x.abs().min(B::splat(TAIL_CLAMP))))
}

/// `atanh_series` (`quad.rs`) on a block.
#[inline(always)]
fn atanh_series_block<B: KernelBlock>(t: B) -> B {
    let u = t.mul(t);
    let mut p = B::splat(ATANH_SERIES[6]);
    for &c in ATANH_SERIES[..6].iter().rev() {
        p = p.mul(u).add(B::splat(c));
    }
    p.mul(t)
}

/// [`log_sigmoid_tail4`](super::log_sigmoid_tail4) on a block.
#[inline(always)]
pub(crate) fn log_sigmoid_tail_block<B: KernelBlock>(x: B, e: B) -> B {
    let t = e.div(B::splat(2.0).add(e));
    x.min(B::splat(0.0)).sub(atanh_series_block(t))
}

/// [`sigmoid_entropy_tail4`](super::sigmoid_entropy_tail4) on a block.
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
