//! The exact EIG of comparisons: one pass over the hypotheses with a
//! log-sigmoid and a binary entropy per hypothesis.

use super::{finish, hsum, over_designs, Belief, HypBlock, FLUSH_BLOCKS, ZERO};
use crate::error::{check_beta, Error};
use crate::math::{self, BlockKernel, KernelBlock};
use crate::world::{Trajectory, World, COLOURS};
use glam::Vec4;

/// Exact EIG of a comparison whose return difference is
/// `theta . d_phi + d_goal` (already multiplied by the goal reward): per quad
/// of hypotheses four multiply-adds for the logits, then
/// [`math::sigmoid_entropy4`] (one exponential, two divisions, one
/// polynomial) for `P(A)` and the binary entropy.
fn comparison_kernel(belief: &Belief<'_>, beta: f32, d_phi: Vec4, d_goal: f32) -> f32 {
    let (tot_p, tot_h) = math::run_kernel(ComparisonEig {
        blocks: belief.blocks,
        beta,
        d_phi,
        d_goal,
    });
    let total = belief.total;
    // max/min, not clamp: clamp asserts `0 <= total` (a panic path the C ABI reaches).
    #[allow(clippy::manual_clamp)]
    let pa = tot_p.max(0.0).min(total);
    finish(&[pa, total - pa], tot_h, belief.total)
}

/// The comparison EIG's sums `sum_i w_i P_i(A)` and `sum_i w_i H(P_i)` over
/// a belief's blocks, written once over [`KernelBlock`], stage by stage over
/// chunks of [`FLUSH_BLOCKS`] blocks (independent iterations per stage keep
/// many exponential and division chains in flight; see
/// `math::log_sigmoid_quads`).
struct ComparisonEig<'b> {
    blocks: &'b [HypBlock],
    beta: f32,
    d_phi: Vec4,
    d_goal: f32,
}

impl BlockKernel for ComparisonEig<'_> {
    type Output = (f64, f64);

    #[inline(always)]
    fn run<B: KernelBlock>(self) -> (f64, f64) {
        let mut tot_p = 0.0f64;
        let mut tot_h = 0.0f64;
        let d: [B; COLOURS] = core::array::from_fn(|c| B::splat(self.d_phi[c]));
        let (dg, beta) = (B::splat(self.d_goal), B::splat(self.beta));
        let mut x = [B::splat(0.0); FLUSH_BLOCKS];
        let mut e = [B::splat(0.0); FLUSH_BLOCKS];
        for chunk in self.blocks.chunks(FLUSH_BLOCKS) {
            for (xi, b) in x.iter_mut().zip(chunk) {
                let th = b.theta.map(|t| B::load(&t));
                let r = th[0]
                    .mul(d[0])
                    .add(th[1].mul(d[1]))
                    .add(th[2].mul(d[2]))
                    .add(th[3].mul(d[3]))
                    .add(dg);
                *xi = r.mul(B::load(&b.beta).mul(beta));
            }
            let m = chunk.len().min(FLUSH_BLOCKS);
            for (ei, xi) in e.iter_mut().zip(x.iter()).take(m) {
                *ei = math::exp_neg_abs_block(*xi);
            }
            let mut acc_p = B::splat(0.0);
            let mut acc_h = B::splat(0.0);
            for ((xi, ei), b) in x.iter().zip(e.iter()).zip(chunk) {
                let (p, h) = math::sigmoid_entropy_tail_block(*xi, *ei);
                let w = B::load(&b.w);
                acc_p = acc_p.add(w.mul(p));
                acc_h = acc_h.add(w.mul(h));
            }
            let (mut sp, mut sh) = (ZERO, ZERO);
            acc_p.store(&mut sp);
            acc_h.store(&mut sh);
            tot_p += f64::from(hsum(&sp));
            tot_h += f64::from(hsum(&sh));
        }
        (tot_p, tot_h)
    }
}

/// Exact EIG (nats) of a comparison of `a` and `b` with rationality `beta`.
pub fn eig_comparison(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    a: &Trajectory,
    b: &Trajectory,
) -> Result<f32, Error> {
    check_beta(beta)?;
    world.check(a)?;
    world.check(b)?;
    Ok(comparison_eig(world, belief, beta, a, b))
}

pub(super) fn comparison_eig(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    a: &Trajectory,
    b: &Trajectory,
) -> f32 {
    let (fa, fb) = (world.features(a, 1.0), world.features(b, 1.0));
    comparison_kernel(
        belief,
        beta,
        fa.phi - fb.phi,
        world.goal_reward() * (fa.goal - fb.goal),
    )
}

/// Exact EIG of every pair `pairs[j] = [a, b]` of trajectories of `pool`, into `out[j]`.
pub fn eig_comparisons(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    pool: &[Trajectory],
    pairs: &[[u16; 2]],
    out: &mut [f32],
) -> Result<(), Error> {
    check_beta(beta)?;
    check_pairs(world, pool, pairs)?;
    let got = out.len();
    let out = out.get_mut(..pairs.len()).ok_or(Error::BufferTooSmall {
        buffer: "out",
        needed: pairs.len(),
        got,
    })?;
    let blocks = belief.blocks.len();
    over_designs(pairs, out, blocks, MIN_BLOCKS_PER_THREAD, |p, o| {
        comparisons_serial(world, belief, beta, pool, p, o)
    });
    Ok(())
}

/// Pair-block evaluations per thread below which [`eig_comparisons`] stays
/// on one thread: one evaluation (a pair's EIG terms for 8 hypotheses) takes
/// about 35 ns on the AVX2 copy, a thread's start-up 20-50 us, so a thread
/// needs ~150 us of work to pay (100 pairs over 1000 hypotheses: 12 500
/// evaluations, two threads; 100 pairs over 64 hypotheses: one).
const MIN_BLOCKS_PER_THREAD: usize = 4096;

/// [`eig_comparisons`] of validated pairs on the calling thread.
fn comparisons_serial(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    pool: &[Trajectory],
    pairs: &[[u16; 2]],
    out: &mut [f32],
) {
    for (o, p) in out.iter_mut().zip(pairs) {
        if let (Some(a), Some(b)) = (pool.get(p[0] as usize), pool.get(p[1] as usize)) {
            *o = comparison_eig(world, belief, beta, a, b);
        }
    }
}

pub(super) fn check_pairs(
    world: &World,
    pool: &[Trajectory],
    pairs: &[[u16; 2]],
) -> Result<(), Error> {
    for t in pool {
        world.check(t)?;
    }
    for p in pairs {
        for &i in p {
            if i as usize >= pool.len() {
                return Err(Error::ChoiceOutOfRange {
                    choice: i as usize,
                    options: pool.len(),
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::active::blocks_needed;
    use crate::active::tests::kernel_case;

    /// The comparison EIG sums on the run-time selected block equal the
    /// portable ones bit for bit, from tiny to saturated logits.
    #[test]
    fn comparison_eig_kernel_gives_the_same_bits_on_every_block_type() {
        let (world, thetas, logw, trajs) = kernel_case();
        let mut storage = std::vec![HypBlock::EMPTY; blocks_needed(thetas.len())];
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        for pair in trajs.windows(2) {
            let (fa, fb) = (world.features(&pair[0], 1.0), world.features(&pair[1], 1.0));
            for beta in [1e-3f32, 0.3, 1.0, 10.0, 1e3] {
                let kernel = || ComparisonEig {
                    blocks: belief.blocks,
                    beta,
                    d_phi: fa.phi - fb.phi,
                    d_goal: 0.5,
                };
                let (pa, ha) = math::run_kernel(kernel());
                let (pp, hp) = math::run_kernel_portable(kernel());
                assert_eq!(pa.to_bits(), pp.to_bits(), "beta {beta}");
                assert_eq!(ha.to_bits(), hp.to_bits(), "beta {beta}");
                assert!(pp > 0.0 && hp > 0.0);
            }
        }
    }
}
