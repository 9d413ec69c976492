//! Comparisons: `log sigma(beta (r_win - r_lose))` per hypothesis, a block
//! kernel over colour rows.

use crate::math::{self, load, store, BlockKernel, KernelBlock, Lanes, LANES};
use crate::world::Features;
use glam::Vec4;

/// Comparison: `log sigma(beta (r_win - r_lose))` per hypothesis, a block of
/// [`LANES`] hypotheses at a time: their thetas transposed into colour rows
/// (one multiply-add per colour for the block's dot products), then the
/// log-sigmoid of [`math::log_sigmoid4`] on the block, staged over chunks
/// (see [`math::log_sigmoid_quads`]). Runs on the best block type the CPU
/// has ([`math::run_kernel`]; the same bits on each).
pub(crate) fn comparison(
    thetas: &[Vec4],
    beta: f32,
    win: &Features,
    lose: &Features,
    goal_reward: f32,
    out: &mut [f32],
) {
    math::run_kernel(ComparisonLik {
        thetas,
        d: (win.phi - lose.phi) * beta,
        d_goal: beta * (goal_reward * (win.goal - lose.goal)),
        out,
    });
}

/// Blocks per stage of the comparison likelihood.
const COMPARISON_STAGE: usize = 16;

/// [`comparison`]'s kernel: adds `log sigma(theta_i . d + d_goal)` to `out[i]`.
struct ComparisonLik<'a> {
    thetas: &'a [Vec4],
    d: Vec4,
    d_goal: f32,
    out: &'a mut [f32],
}

impl BlockKernel for ComparisonLik<'_> {
    type Output = ();

    #[inline(always)]
    fn run<B: KernelBlock>(self) {
        let d: [B; 4] = core::array::from_fn(|c| B::splat(self.d[c]));
        let dg = B::splat(self.d_goal);
        let x_of = |th: &[Vec4; LANES]| {
            let r = B::rows(th);
            r[0].mul(d[0])
                .add(r[1].mul(d[1]))
                .add(r[2].mul(d[2]))
                .add(r[3].mul(d[3]))
                .add(dg)
        };
        let (blocks, rest) = self.thetas.as_chunks::<LANES>();
        let (out_blocks, out_rest) = self.out.as_chunks_mut::<LANES>();
        let mut x = [B::splat(0.0); COMPARISON_STAGE];
        let mut e = [B::splat(0.0); COMPARISON_STAGE];
        for (t, o) in blocks
            .chunks(COMPARISON_STAGE)
            .zip(out_blocks.chunks_mut(COMPARISON_STAGE))
        {
            for (xi, th) in x.iter_mut().zip(t) {
                *xi = x_of(th);
            }
            for (ei, xi) in e.iter_mut().zip(x.iter()).take(t.len()) {
                *ei = math::exp_neg_abs_block(*xi);
            }
            for ((ob, xi), ei) in o.iter_mut().zip(x.iter()).zip(e.iter()) {
                B::load(ob)
                    .add(math::log_sigmoid_tail_block(*xi, *ei))
                    .store(ob);
            }
        }
        if !rest.is_empty() {
            let th: [Vec4; LANES] =
                core::array::from_fn(|i| rest.get(i).copied().unwrap_or(Vec4::ZERO));
            let xi = x_of(&th);
            let mut ls = [0.0f32; LANES];
            math::log_sigmoid_tail_block(xi, math::exp_neg_abs_block(xi)).store(&mut ls);
            for (o, v) in out_rest.iter_mut().zip(ls) {
                *o += v;
            }
        }
    }
}

/// `log sigma(x) = -softplus(-x) = min(x, 0) - ln(1 + e^{-|x|})`, per lane
/// ([`math::log_sigmoid4`] on each quad).
#[doc(hidden)]
#[inline]
pub fn log_sigmoid_lanes(x: &Lanes) -> Lanes {
    let mut out = [0.0f32; LANES];
    store(&mut out, &math::map1(&load(x), math::log_sigmoid4));
    out
}

/// Scalar reference: `log P(A preferred)` for one hypothesis.
pub fn comparison_log_prob(beta: f32, r_a: f32, r_b: f32) -> f32 {
    math::log_sigmoid(beta * (r_a - r_b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posterior::super_fibonacci;

    /// The comparison likelihood on the run-time selected block equals the
    /// portable copy bit for bit (a partial last block included) and the
    /// f64 log-sigmoid.
    #[test]
    fn comparison_kernel_gives_the_same_bits_on_every_block_type() {
        let mut thetas = [Vec4::ZERO; 203];
        super_fibonacci(&mut thetas);
        let win = Features {
            phi: Vec4::new(3.0, 9.0, 1.0, 6.0),
            goal: 1.0,
        };
        let lose = Features {
            phi: Vec4::new(7.0, 2.0, 5.0, 4.0),
            goal: 0.0,
        };
        for beta in [1e-3f32, 0.5, 4.0, 1e3] {
            let kernel = |out| ComparisonLik {
                thetas: &thetas,
                d: (win.phi - lose.phi) * beta,
                d_goal: beta * (0.7 * (win.goal - lose.goal)),
                out,
            };
            let (mut a, mut p) = ([0.25f32; 203], [0.25f32; 203]);
            math::run_kernel(kernel(&mut a));
            math::run_kernel_portable(kernel(&mut p));
            for ((x, y), th) in a.iter().zip(&p).zip(&thetas) {
                assert_eq!(x.to_bits(), y.to_bits(), "beta {beta}");
                let r = f64::from(th.dot(win.phi - lose.phi)) + 0.7;
                let z = f64::from(beta) * r;
                let want = 0.25 + z.min(0.0) - (-z.abs()).exp().ln_1p();
                assert!((f64::from(*y) - want).abs() < 1e-5 * want.abs().max(1.0));
            }
        }
    }
}
