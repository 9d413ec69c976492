//! Scalar and lane-wise elementary functions: the only caller of `libm`.
//!
//! The hot loops evaluate `exp` and `log` on [`LANES`] hypotheses at once. The
//! lane-wise versions here are branch-free polynomial approximations (Cephes
//! style) that the compiler turns into SIMD code on any target; their maximum
//! relative error against `libm` is tested in this module (a few ulp).
//!
//! The files: the `libm` facade and scalar helpers (`facade.rs`), the
//! branch-free approximations on one value (`approx.rs`), on `glam::Vec4`
//! quads (`quad.rs`) and on [`Lanes`] (`lanes.rs`), the SIMD block types
//! (`block.rs`) and the kernels written once over them with their run-time
//! dispatch (`kernel.rs`), normalisation of log-weights (`normalise.rs`);
//! the SSE2 (`sse.rs`) and AVX2 (`avx.rs`) backends.

mod approx;
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(unsafe_code)]
pub(crate) mod avx;
mod block;
mod facade;
mod kernel;
mod lanes;
mod normalise;
mod quad;
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod sse;

pub use approx::{fast_exp, fast_ln};
pub use block::{load, map1, map2, store, Quads, QUADS};
pub(crate) use block::{Block, BlockKernel, KernelBlock};
pub use facade::{
    cos64, exp, exp64, fmax, fmin, ln, ln64, ln_1p, log_sigmoid, log_sum_exp, sin64, softplus,
    sqrt, sqrt64,
};
#[cfg(test)]
pub(crate) use kernel::run_kernel_portable;
pub(crate) use kernel::{
    exp_block, exp_neg_abs_block, log_sigmoid_tail_block, run_kernel, sigmoid_entropy_tail_block,
};
pub use lanes::{exp_lanes, ln_lanes};
pub use normalise::{log_sum_exp_lanes, normalise, normalise_accurate};
pub use quad::{
    exp4, exp_neg_abs4, ln4, ln_1p_unit4, log_sigmoid4, log_sigmoid_quads, log_sigmoid_tail4,
    sigmoid_entropy4, sigmoid_entropy_tail4, STAGE_QUADS,
};

/// Number of hypotheses (or beta values) that travel together through a hot loop.
pub const LANES: usize = 8;

const _: () = assert!(LANES.is_multiple_of(4), "LANES must be a multiple of 4");

/// One value per lane.
pub type Lanes = [f32; LANES];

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

#[cfg(test)]
mod tests {
    pub(super) fn ulp_error(approx: f32, exact: f64) -> f64 {
        let ulp = f64::from(f32::EPSILON) * exact.abs().max(f64::from(f32::MIN_POSITIVE));
        (f64::from(approx) - exact).abs() / ulp
    }
}
