//! The exact EIG of e-stops: the outcomes are the prefixes of the robot's
//! trajectory, their unnormalised probabilities running products.

use super::{finish, hsum, over_designs, Belief, HypBlock, FLUSH_BLOCKS, ZERO};
use crate::error::{check_beta, Error};
use crate::feedback::MAX_OPTIONS;
use crate::math::{self, load, BlockKernel, KernelBlock, Lanes, QUADS};
use crate::world::{Trajectory, World, COLOURS, MAX_HORIZON};
use glam::Vec4;

/// Landing codes of a trajectory's steps: the colour, or 4 for the goal.
fn landing_codes(world: &World, traj: &Trajectory, out: &mut [u8; MAX_HORIZON]) -> usize {
    let l = traj.len().min(MAX_HORIZON);
    for (t, c) in out.iter_mut().enumerate().take(l) {
        let (_, to, _) = traj.step(t);
        *c = if to == world.goal() {
            COLOURS as u8
        } else {
            world.colour(to) as u8
        };
    }
    l
}

/// Four lanes of a block: what the e-stop kernel reads per hypothesis.
#[derive(Clone, Copy)]
struct Quad {
    theta: [Vec4; COLOURS],
    beta: Vec4,
    w: Vec4,
}

/// Quads of hypotheses in flight in the e-stop kernel: independent chains
/// that hide the latency of the running products.
const GROUP: usize = 4;
const _: () = assert!(
    GROUP == 4,
    "the e-stop kernel's sums are written for four quads"
);

/// Quads per flush chunk.
const CHUNK_QUADS: usize = FLUSH_BLOCKS * QUADS;

/// The quads of `blocks` (at most [`FLUSH_BLOCKS`]) into `out`; returns their number.
fn quads_of(blocks: &[HypBlock], out: &mut [Quad; CHUNK_QUADS]) -> usize {
    let mut n = 0;
    for b in blocks.iter().take(FLUSH_BLOCKS) {
        let th = b.theta.map(|t| load(&t));
        let (beta, w) = (load(&b.beta), load(&b.w));
        for q in 0..QUADS {
            if let Some(o) = out.get_mut(n) {
                *o = Quad {
                    theta: th.map(|t| t[q]),
                    beta: beta[q],
                    w: w[q],
                };
                n += 1;
            }
        }
    }
    n
}

/// Bound on `beta * sum_c n_c |v_c|` (every prefix logit's magnitude) under
/// which an e-stop group uses running products shifted by `max(0, x_L)`
/// without a pass for the maximum: the shifted logits then lie in
/// `[-2 * bound, bound]`, so no product over- or underflows.
const SHIFT_FREE_BOUND: f32 = 40.0;

/// Largest `|beta * v_c|` and logit spread for which the products, shifted by
/// the exact maximum, stay in range.
const PRODUCT_STEP: f32 = 40.0;
const PRODUCT_SPREAD: f32 = 80.0;

/// EIG of an e-stop on a validated trajectory. The outcomes are prefixes:
/// with `z_c = exp(beta v_c)` (`v_c` the landing reward of code `c`) the
/// unnormalised probabilities are running products
/// `e_{j+1} = e_j * z_{c_j}` from `e_0 = exp(-shift)`, five exponentials per
/// hypothesis instead of `L + 1`; `H_i = ln S_i - sum_j e_j y_j / S_i` with
/// `y_j` the shifted logits. The shift is `max(0, x_L)` when a bound on the
/// logits allows it, otherwise the exact maximum (one more pass), otherwise
/// (huge `beta`) one exponential per outcome.
pub(super) fn estop_kernel(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    traj: &Trajectory,
) -> f32 {
    let mut codes = [0u8; MAX_HORIZON];
    let l = landing_codes(world, traj, &mut codes);
    let n = l + 1;
    if n < 2 {
        return 0.0;
    }
    let codes = &codes[..l];
    let mut counts = [0.0f32; COLOURS + 1];
    for &c in codes {
        if let Some(k) = counts.get_mut(c as usize) {
            *k += 1.0;
        }
    }
    let ctx = EstopCtx {
        beta,
        goal_reward: world.goal_reward(),
        codes,
        counts,
    };
    let (mix, tot_h) = math::run_kernel(EstopEig {
        ctx: &ctx,
        blocks: belief.blocks,
        n,
    });
    finish(&mix[..n], tot_h, belief.total)
}

/// The e-stop EIG's sums over a belief's blocks (`n` outcomes), written
/// once over [`KernelBlock`]: the mixture masses `sum_i w_i p_i(t)` and
/// `sum_i w_i H(p_i)`, in `f64` per chunk of [`FLUSH_BLOCKS`] blocks.
struct EstopEig<'c> {
    ctx: &'c EstopCtx<'c>,
    blocks: &'c [HypBlock],
    n: usize,
}

impl BlockKernel for EstopEig<'_> {
    type Output = ([f64; MAX_OPTIONS], f64);

    #[inline(always)]
    fn run<B: KernelBlock>(self) -> Self::Output {
        let n = self.n.min(MAX_OPTIONS);
        let mut mix = [0.0f64; MAX_OPTIONS];
        let mut tot_h = 0.0f64;
        let mut acc = [ZERO; MAX_OPTIONS];
        // Blocks beyond the products' range: the quad kernel's sums.
        let mut acc_q = [Vec4::ZERO; MAX_OPTIONS];
        for chunk in self.blocks.chunks(FLUSH_BLOCKS) {
            let mut acc_h = B::splat(0.0);
            let mut acc_hq = Vec4::ZERO;
            let mut general = false;
            // Pairs of blocks share the mixture pass (one accumulator update
            // per outcome for both).
            for pair in chunk.chunks(2) {
                let (zero, one) = (B::splat(0.0), B::splat(1.0));
                let mut st = [[zero; 8]; 2];
                let mut z = [[one; 8]; 2];
                let mut last = [zero; 2];
                let mut ok = [false; 2];
                for (k, b) in pair.iter().enumerate().take(2) {
                    ok[k] = estop_setup::<B>(self.ctx, b, &mut st[k], &mut z[k], &mut last[k]);
                    if !ok[k] {
                        // Neutral factors: the pair's passes run on, unused.
                        (st[k], z[k]) = ([zero; 8], [one; 8]);
                        if !general {
                            for a in acc_q.iter_mut().take(n) {
                                *a = Vec4::ZERO;
                            }
                            general = true;
                        }
                        estop_block_quads(self.ctx, b, &mut acc_q[..n], &mut acc_hq);
                    }
                }
                if !(ok[0] || ok[1]) {
                    continue;
                }
                let sums = estop_pass2::<B>(self.ctx.codes, &st, &z);
                let mut terms = [zero; 2];
                for (k, b) in pair.iter().enumerate().take(2) {
                    if ok[k] {
                        terms[k] = estop_entropy::<B>(b, sums[k], last[k], &mut acc_h);
                    }
                }
                let [z0, z1] = &z;
                estop_mixture2(self.ctx.codes, z0, terms[0], z1, terms[1], &mut acc[..n]);
            }
            let mut h = ZERO;
            acc_h.store(&mut h);
            for (t, a) in mix.iter_mut().zip(acc.iter_mut()).take(n) {
                *t += f64::from(hsum(a));
                *a = ZERO;
            }
            tot_h += f64::from(hsum(&h));
            if general {
                for (t, a) in mix.iter_mut().zip(acc_q.iter()).take(n) {
                    *t += f64::from(a.element_sum());
                }
                tot_h += f64::from(acc_hq.element_sum());
            }
        }
        (mix, tot_h)
    }
}

/// One block's scaled landing rewards `st[c] = beta beta_i v_c` (code 4 the
/// goal; padded to 8 so that `code & 7` indexes without a check), the
/// factors `z_c = exp(st[c])` of the codes that occur, and the last prefix
/// logit `x_L = sum_c n_c st[c]`. False when a lane's bound on its prefix
/// logits `sum_c n_c |st[c]|` exceeds [`SHIFT_FREE_BOUND`] (then the running
/// products of [`estop_pass2`] could leave the range of f32). `z` holds
/// ones on entry.
#[inline(always)]
fn estop_setup<B: KernelBlock>(
    ctx: &EstopCtx<'_>,
    b: &HypBlock,
    st: &mut [B; 8],
    z: &mut [B; 8],
    last: &mut B,
) -> bool {
    let zero = B::splat(0.0);
    let eb = B::load(&b.beta).mul(B::splat(ctx.beta));
    for (s, th) in st.iter_mut().zip(&b.theta) {
        *s = eb.mul(B::load(th));
    }
    st[COLOURS] = eb.mul(B::splat(ctx.goal_reward));
    let mut bound = zero;
    let mut x_l = zero;
    for (c, &k) in ctx.counts.iter().enumerate() {
        let (nk, v) = (B::splat(k), st[c & 7]);
        bound = bound.add(nk.mul(v.abs()));
        x_l = x_l.add(nk.mul(v));
    }
    *last = x_l;
    if !bound.all_le(B::splat(SHIFT_FREE_BOUND)) {
        return false;
    }
    for (c, &k) in ctx.counts.iter().enumerate() {
        if k > 0.0 {
            z[c & 7] = math::exp_block(st[c & 7]);
        }
    }
    true
}

/// Two blocks' running products from `e_0 = 1` (unshifted, within
/// `e^+-SHIFT_FREE_BOUND`), interleaved (independent chains): per block
/// `S' = sum_j e_j`, `Q = sum_k st[c_k] P_k` with `P_k = sum_{j<=k} e_j`,
/// and `e_L`. `Q` gives `sum_j e_j x_j = S' x_L - Q` (each step's logit
/// increment weighs the terms after it) without a running logit: two
/// multiplies and two additions per step.
#[inline(always)]
fn estop_pass2<B: KernelBlock>(codes: &[u8], st: &[[B; 8]; 2], z: &[[B; 8]; 2]) -> [(B, B, B); 2] {
    let one = B::splat(1.0);
    let (mut s0, mut q0, mut t0) = (one, B::splat(0.0), one);
    let (mut s1, mut q1, mut t1) = (one, B::splat(0.0), one);
    let [st0, st1] = st;
    let [z0, z1] = z;
    for &c in codes {
        let i = (c & 7) as usize;
        q0 = q0.add(st0[i].mul(s0));
        q1 = q1.add(st1[i].mul(s1));
        t0 = t0.mul(z0[i]);
        t1 = t1.mul(z1[i]);
        s0 = s0.add(t0);
        s1 = s1.add(t1);
    }
    [(s0, q0, t0), (s1, q1, t1)]
}

/// Add a block's `w_i H(p_i)` to `acc_h` from its sums `(S', Q, e_L)` and
/// `x_L`; returns `w_i / S'_i`. With the shift `max(0, x_L)`: `H = ln S -
/// sum_j e_j y_j / S'` for the shifted logits `y_j = x_j - shift`, whose
/// normaliser `S` is `S' / e_L` when the shift is `x_L`, and
/// `sum_j e_j y_j = S' (x_L - shift) - Q`.
#[inline(always)]
fn estop_entropy<B: KernelBlock>(b: &HypBlock, sums: (B, B, B), last: B, acc_h: &mut B) -> B {
    let (s, q, end) = sums;
    let zero = B::splat(0.0);
    let w = B::load(&b.w);
    let inv = B::splat(1.0).div(s);
    let shift = last.max(zero);
    let shifted = last.select_gt(zero, s.div(end), s);
    let sy = s.mul(last.sub(shift)).sub(q);
    *acc_h = acc_h.add(w.mul(shifted.ln().sub(sy.mul(inv))));
    w.mul(inv)
}

/// Add two blocks' `w_i p_i(t) = (w_i / S'_i) prod_{j<t} z_{c_j}` to `acc[t]`.
#[inline(always)]
fn estop_mixture2<B: KernelBlock>(
    codes: &[u8],
    z0: &[B; 8],
    mut t0: B,
    z1: &[B; 8],
    mut t1: B,
    acc: &mut [Lanes],
) {
    let mut slots = acc.iter_mut();
    if let Some(a0) = slots.next() {
        B::load(a0).add(t0.add(t1)).store(a0);
    }
    for (a, &c) in slots.zip(codes) {
        let i = (c & 7) as usize;
        t0 = t0.mul(z0[i]);
        t1 = t1.mul(z1[i]);
        B::load(a).add(t0.add(t1)).store(a);
    }
}

/// A block through the quad kernel [`estop_group`] (exact maximum, or one
/// exponential per outcome), padded with weightless copies of its first quad.
fn estop_block_quads(ctx: &EstopCtx<'_>, b: &HypBlock, acc: &mut [Vec4], acc_h: &mut Vec4) {
    let mut quads = [PAD_QUAD; CHUNK_QUADS];
    let nq = quads_of(core::slice::from_ref(b), &mut quads);
    let first = quads[0];
    let pad = Quad {
        w: Vec4::ZERO,
        ..first
    };
    let grp: [Quad; GROUP] = core::array::from_fn(|k| if k < nq { quads[k] } else { pad });
    estop_group(ctx, &grp, acc, acc_h);
}

const PAD_QUAD: Quad = Quad {
    theta: [Vec4::ZERO; COLOURS],
    beta: Vec4::ZERO,
    w: Vec4::ZERO,
};

/// What every group of an e-stop shares.
struct EstopCtx<'c> {
    beta: f32,
    goal_reward: f32,
    codes: &'c [u8],
    counts: [f32; COLOURS + 1],
}

/// Add one group's `w_i p_i(t)` to `acc[t]` (`L + 1` entries) and
/// `w_i H(p_i)` to `acc_h`.
#[inline(always)]
fn estop_group(ctx: &EstopCtx<'_>, q: &[Quad; GROUP], acc: &mut [Vec4], acc_h: &mut Vec4) {
    let codes = ctx.codes;
    // Scaled landing rewards per code (0..4 colours, 4 the goal), padded to 8
    // so that `code & 7` indexes without a check.
    let mut st = [[Vec4::ZERO; GROUP]; 8];
    for k in 0..GROUP {
        let eb = q[k].beta * ctx.beta;
        for (row, th) in st.iter_mut().zip(q[k].theta) {
            row[k] = eb * th;
        }
        st[COLOURS][k] = eb * ctx.goal_reward;
    }
    let mut bound = [Vec4::ZERO; GROUP];
    let mut last = [Vec4::ZERO; GROUP];
    for (c, &n) in ctx.counts.iter().enumerate() {
        for k in 0..GROUP {
            bound[k] += n * st[c & 7][k].abs();
            last[k] += n * st[c & 7][k];
        }
    }
    let shift_free = bound
        .iter()
        .all(|b| b.cmple(Vec4::splat(SHIFT_FREE_BOUND)).all());
    let shift: [Vec4; GROUP] = if shift_free {
        last.map(|x| x.max(Vec4::ZERO))
    } else {
        // The exact maximum (and minimum) of the prefix logits.
        let mut r = [Vec4::ZERO; GROUP];
        let mut m = [Vec4::ZERO; GROUP];
        let mut lo = [Vec4::ZERO; GROUP];
        for &c in codes {
            let s = &st[(c & 7) as usize];
            for k in 0..GROUP {
                r[k] += s[k];
                m[k] = m[k].max(r[k]);
                lo[k] = lo[k].min(r[k]);
            }
        }
        let steps_ok = st.iter().all(|s| {
            s.iter()
                .all(|v| v.abs().cmple(Vec4::splat(PRODUCT_STEP)).all())
        });
        let spread_ok = (0..GROUP).all(|k| (m[k] - lo[k]).cmple(Vec4::splat(PRODUCT_SPREAD)).all());
        if !(steps_ok && spread_ok) {
            estop_group_general(q, &st, codes, m, acc, acc_h);
            return;
        }
        m
    };
    let mut z = [[Vec4::ONE; GROUP]; 8];
    for (c, &n) in ctx.counts.iter().enumerate() {
        if n > 0.0 {
            z[c & 7] = st[c & 7].map(math::exp4);
        }
    }
    // Without the exact maximum the products start at 1 (unshifted, within
    // e^+-SHIFT_FREE_BOUND) and only the logits y are shifted; the shifted
    // sum is then S' / e_L when the shift is x_L, so no exponential of the
    // shift is needed. With it, they start at exp(-max).
    let term0 = if shift_free {
        [Vec4::ONE; GROUP]
    } else {
        shift.map(|c| math::exp4(-c))
    };
    // Pass 1: S' = sum_j e_j, SY = sum_j e_j y_j and e_L, two quads at a time
    // (four would need more than the 16 SSE registers).
    let mut s = term0;
    let mut sy: [Vec4; GROUP] = core::array::from_fn(|k| term0[k] * -shift[k]);
    let mut end = term0;
    for h in 0..GROUP / 2 {
        let (k0, k1) = (2 * h, 2 * h + 1);
        let (mut t0, mut t1) = (term0[k0], term0[k1]);
        let (mut y0, mut y1) = (-shift[k0], -shift[k1]);
        let (mut s0, mut s1) = (s[k0], s[k1]);
        let (mut a0, mut a1) = (sy[k0], sy[k1]);
        for &c in codes {
            let (zc, sc) = (&z[(c & 7) as usize], &st[(c & 7) as usize]);
            t0 *= zc[k0];
            t1 *= zc[k1];
            y0 += sc[k0];
            y1 += sc[k1];
            s0 += t0;
            s1 += t1;
            a0 += t0 * y0;
            a1 += t1 * y1;
        }
        (s[k0], s[k1], sy[k0], sy[k1]) = (s0, s1, a0, a1);
        (end[k0], end[k1]) = (t0, t1);
    }
    // Pass 2: the mixture, recomputing the products from w_i e_0 / S'_i.
    let mut term = [Vec4::ZERO; GROUP];
    for k in 0..GROUP {
        let inv = Vec4::ONE / s[k];
        // The normaliser of the shifted logits (>= 1: it includes e_L or e_0).
        let shifted = if shift_free {
            Vec4::select(last[k].cmpgt(Vec4::ZERO), s[k] / end[k], s[k])
        } else {
            s[k]
        };
        *acc_h += q[k].w * (math::ln4(shifted) - sy[k] * inv);
        term[k] = q[k].w * inv * term0[k];
    }
    let mut it = acc.iter_mut();
    if let Some(a0) = it.next() {
        *a0 += (term[0] + term[1]) + (term[2] + term[3]);
    }
    for (a, &c) in it.zip(codes) {
        let zc = &z[(c & 7) as usize];
        for k in 0..GROUP {
            term[k] *= zc[k];
        }
        *a += (term[0] + term[1]) + (term[2] + term[3]);
    }
}

/// [`estop_group`] with one exponential per outcome, shifted by the exact
/// maximum `m` of the prefix logits (any `beta`).
#[cold]
fn estop_group_general(
    q: &[Quad; GROUP],
    st: &[[Vec4; GROUP]; 8],
    codes: &[u8],
    m: [Vec4; GROUP],
    acc: &mut [Vec4],
    acc_h: &mut Vec4,
) {
    let mut e = [[Vec4::ZERO; GROUP]; MAX_OPTIONS];
    // The prefix logits summed in the same order as `m` was found, then
    // shifted: y = x - m <= 0 exactly. (Summing from -m instead rounds
    // differently; at |x| ~ 1e9 a y of +256 made exp overflow to +inf.)
    let mut x = [Vec4::ZERO; GROUP];
    let mut s = [Vec4::ZERO; GROUP];
    let mut sy = [Vec4::ZERO; GROUP];
    let mut steps = core::iter::once(None).chain(codes.iter().map(Some));
    for ej in e.iter_mut().take(acc.len()) {
        if let Some(Some(&c)) = steps.next() {
            let sc = &st[(c & 7) as usize];
            for k in 0..GROUP {
                x[k] += sc[k];
            }
        }
        let y: [Vec4; GROUP] = core::array::from_fn(|k| x[k] - m[k]);
        *ej = y.map(math::exp4);
        for k in 0..GROUP {
            s[k] += ej[k];
            sy[k] += ej[k] * y[k];
        }
    }
    let mut scale = [Vec4::ZERO; GROUP];
    for k in 0..GROUP {
        let inv = Vec4::ONE / s[k];
        scale[k] = q[k].w * inv;
        *acc_h += q[k].w * (math::ln4(s[k]) - sy[k] * inv);
    }
    for (a, ej) in acc.iter_mut().zip(e.iter()) {
        for k in 0..GROUP {
            *a += scale[k] * ej[k];
        }
    }
}

/// Exact EIG of an e-stop on `traj` (`L + 1` outcomes) with rationality `beta`.
pub fn eig_estop(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    traj: &Trajectory,
) -> Result<f32, Error> {
    check_beta(beta)?;
    world.check(traj)?;
    Ok(estop_kernel(world, belief, beta, traj))
}

/// Exact EIG of an e-stop on each of `trajs`, into `out[j]`. Under `std`
/// the designs are shared out over threads when the work pays (whole designs
/// per thread: the same bits as [`eig_estop`] one at a time).
pub fn eig_estops(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    trajs: &[Trajectory],
    out: &mut [f32],
) -> Result<(), Error> {
    check_beta(beta)?;
    for t in trajs {
        world.check(t)?;
    }
    let got = out.len();
    let out = out.get_mut(..trajs.len()).ok_or(Error::BufferTooSmall {
        buffer: "out",
        needed: trajs.len(),
        got,
    })?;
    let blocks = belief.blocks.len();
    over_designs(trajs, out, blocks, MIN_ESTOP_BLOCKS_PER_THREAD, |t, o| {
        estops_serial(world, belief, beta, t, o)
    });
    Ok(())
}

/// Design-block evaluations per thread below which [`eig_estops`] stays on
/// one thread: one (an e-stop's terms for 8 hypotheses at L = 25) takes
/// about 0.1 us on the AVX2 copy, so 2048 of them are ~200 us, several
/// times a thread's start-up (50 e-stops over 1000 hypotheses: two threads).
const MIN_ESTOP_BLOCKS_PER_THREAD: usize = 2048;

/// [`eig_estops`] of validated trajectories on the calling thread.
fn estops_serial(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    trajs: &[Trajectory],
    out: &mut [f32],
) {
    for (o, t) in out.iter_mut().zip(trajs) {
        *o = estop_kernel(world, belief, beta, t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::active::blocks_needed;
    use crate::active::tests::kernel_case;

    /// The e-stop EIG sums on the run-time selected block (AVX2 where the
    /// CPU has it) equal the portable ones bit for bit, on the product path
    /// and (large beta) the quad fallbacks.
    #[test]
    fn estop_eig_kernel_gives_the_same_bits_on_every_block_type() {
        let (world, thetas, logw, trajs) = kernel_case();
        let mut storage = std::vec![HypBlock::EMPTY; blocks_needed(thetas.len())];
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        for traj in &trajs {
            let mut codes = [0u8; MAX_HORIZON];
            let l = landing_codes(&world, traj, &mut codes);
            let mut counts = [0.0f32; COLOURS + 1];
            for &c in &codes[..l] {
                counts[c as usize] += 1.0;
            }
            for beta in [0.3f32, 1.0, 2.5, 40.0] {
                let ctx = EstopCtx {
                    beta,
                    goal_reward: world.goal_reward(),
                    codes: &codes[..l],
                    counts,
                };
                let kernel = || EstopEig {
                    ctx: &ctx,
                    blocks: belief.blocks,
                    n: l + 1,
                };
                let (mix_a, h_a) = math::run_kernel(kernel());
                let (mix_p, h_p) = math::run_kernel_portable(kernel());
                assert_eq!(h_a.to_bits(), h_p.to_bits(), "beta {beta}");
                for (a, p) in mix_a.iter().zip(&mix_p) {
                    assert_eq!(a.to_bits(), p.to_bits(), "beta {beta}");
                }
                assert!(h_p > 0.0 && mix_p[..l + 1].iter().all(|&m| m >= 0.0));
            }
        }
    }
}
