//! E-stops: a softmax over the prefix returns, as running products of
//! per-colour exponentials while they cannot overflow.

use super::{choice_lanes, MAX_OPTIONS};
use crate::math::{self, BlockKernel, KernelBlock, LANES};
use crate::world::{Features, Trajectory, World, MAX_HORIZON};
use glam::Vec4;

/// Largest `|beta r|` of a prefix return for which e-stops use products of
/// per-colour exponentials (no overflow or denormals in f32).
const ESTOP_PRODUCT_LIMIT: f32 = 80.0;

/// E-stop: `beta r(xi_{0:stop}) - log sum_t exp(beta r(xi_{0:t}))`.
///
/// Prefix returns grow by one landing per step, so with `z_c = exp(beta theta_c)`
/// every term is the previous one times the `z` of the colour landed on: four
/// exponentials per hypothesis instead of `L + 1`, four blocks of [`LANES`]
/// hypotheses (colours transposed into rows) at a time, on the best block
/// type the CPU has ([`math::run_kernel`]; the same bits on each). Used while
/// `beta * sum_c n_c |theta_c|` (`n_c` the landings on `c`, a bound on every
/// prefix return) stays below [`ESTOP_PRODUCT_LIMIT`] for the whole group;
/// otherwise the max-subtracted general choice. Inputs validated by the caller.
pub(crate) fn estop(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    traj: &Trajectory,
    stop: usize,
    out: &mut [f32],
) {
    let mut prefix = [Features::ZERO; MAX_OPTIONS];
    let Ok(n) = world.prefix_features(traj, 1.0, &mut prefix) else {
        return;
    };
    let Some(pick) = prefix.get(stop).copied() else {
        return;
    };
    let goal_reward = world.goal_reward();
    // Landing code per step: colour 0..4, or 4 for the goal; and the counts.
    let mut codes = [0u8; MAX_HORIZON];
    let mut counts = [0.0f32; 5];
    for (t, c) in codes.iter_mut().enumerate().take(traj.len()) {
        let (_, to, _) = traj.step(t);
        *c = if to == world.goal() {
            4
        } else {
            world.colour(to) as u8 & 3
        };
        if let Some(k) = counts.get_mut(*c as usize) {
            *k += 1.0;
        }
    }
    let codes = &codes[..traj.len()];
    let n_colours = Vec4::new(counts[0], counts[1], counts[2], counts[3]);
    let goal_bound = counts[4] * (beta * goal_reward).abs();
    let z_goal = Vec4::splat(math::exp(beta * goal_reward));
    let pick_goal = Vec4::splat(beta * goal_reward * pick.goal);
    let pick_phi = pick.phi * beta;
    let ctx = EstopLanes {
        beta,
        goal_reward,
        codes,
        counts,
        n_colours,
        goal_bound,
        z_goal,
        pick_phi,
        pick_goal,
        prefix: prefix.get(..n).unwrap_or(&[]),
        pick,
    };
    math::run_kernel(EstopLik {
        ctx: &ctx,
        thetas,
        out,
    });
}

/// Blocks per group of [`EstopLik`]: four independent chains of running
/// products in flight (a multiply's latency is three cycles).
const ESTOP_BLOCKS: usize = 4;

/// [`estop`]'s kernel, written once over [`KernelBlock`]: groups of
/// [`ESTOP_BLOCKS`] blocks of [`LANES`] hypotheses, a last partial group
/// padded with copies of its first block, a partial last block with zero
/// rewards (their results are not written).
struct EstopLik<'a> {
    ctx: &'a EstopLanes<'a>,
    thetas: &'a [Vec4],
    out: &'a mut [f32],
}

impl BlockKernel for EstopLik<'_> {
    type Output = ();

    #[inline(always)]
    fn run<B: KernelBlock>(self) {
        let (blocks, rest) = self.thetas.as_chunks::<LANES>();
        let (out_blocks, out_rest) = self.out.as_chunks_mut::<LANES>();
        for (g, o) in blocks
            .chunks(ESTOP_BLOCKS)
            .zip(out_blocks.chunks_mut(ESTOP_BLOCKS))
        {
            // A whole group is read in place; only the last, partial one
            // is copied out and padded.
            let padded;
            let group = match <&[[Vec4; LANES]; ESTOP_BLOCKS]>::try_from(g) {
                Ok(group) => group,
                Err(_) => {
                    let first = g.first().copied().unwrap_or([Vec4::ZERO; LANES]);
                    padded = core::array::from_fn(|k| g.get(k).copied().unwrap_or(first));
                    &padded
                }
            };
            let lp = estop_blocks::<B>(self.ctx, group);
            for (ob, v) in o.iter_mut().zip(lp) {
                B::load(ob).add(v).store(ob);
            }
        }
        if !rest.is_empty() {
            let th: [Vec4; LANES] =
                core::array::from_fn(|i| rest.get(i).copied().unwrap_or(Vec4::ZERO));
            let lp = estop_blocks::<B>(self.ctx, &[th; ESTOP_BLOCKS]);
            let mut v = [0.0f32; LANES];
            lp[0].store(&mut v);
            for (o, x) in out_rest.iter_mut().zip(v) {
                *o += x;
            }
        }
    }
}

/// Log-likelihoods of an e-stop for [`ESTOP_BLOCKS`] blocks of hypotheses:
/// running products while every lane's bound `beta sum_c n_c |theta_c|`
/// stays below [`ESTOP_PRODUCT_LIMIT`], else the general choice per block.
#[inline(always)]
fn estop_blocks<B: KernelBlock>(
    ctx: &EstopLanes<'_>,
    group: &[[Vec4; LANES]; ESTOP_BLOCKS],
) -> [B; ESTOP_BLOCKS] {
    // Loops, not closures (`from_fn`, `all`): a closure that is not inlined
    // would be compiled without AVX2 and call every block operation.
    let beta = B::splat(ctx.beta);
    let zero = B::splat(0.0);
    let mut rows = [[zero; 4]; ESTOP_BLOCKS];
    for (r, th) in rows.iter_mut().zip(group) {
        *r = B::rows(th);
    }
    let (limit, goal_bound) = (B::splat(ESTOP_PRODUCT_LIMIT), B::splat(ctx.goal_bound));
    let mut safe = true;
    for r in &rows {
        let mut bound = zero;
        for (c, (rc, nc)) in r.iter().zip(ctx.n_colours.to_array()).enumerate() {
            let term = rc.abs().mul(B::splat(nc));
            bound = if c == 0 { term } else { bound.add(term) };
        }
        safe &= bound.mul(beta).add(goal_bound).all_le(limit);
    }
    if !safe {
        let mut out = [zero; ESTOP_BLOCKS];
        for (o, th) in out.iter_mut().zip(group) {
            let lp = choice_lanes(th, ctx.beta, ctx.prefix, &ctx.pick, ctx.goal_reward);
            *o = B::load(&lp);
        }
        return out;
    }
    // z[code][block], code 4 the goal; colours that never occur stay 1.
    let one = B::splat(1.0);
    let mut z = [[one; ESTOP_BLOCKS]; 8];
    for (c, zc) in z.iter_mut().enumerate().take(4) {
        if ctx.counts.get(c).is_some_and(|&k| k > 0.0) {
            for (zk, r) in zc.iter_mut().zip(&rows) {
                *zk = math::exp_block(r[c].mul(beta));
            }
        }
    }
    z[4] = [B::splat(ctx.z_goal.x); ESTOP_BLOCKS];
    // Scalars, not arrays: LLVM keeps these eight chains in registers.
    let (mut t0, mut t1, mut t2, mut t3) = (one, one, one, one);
    let (mut s0, mut s1, mut s2, mut s3) = (one, one, one, one);
    for &c in ctx.codes {
        let zc = &z[(c & 7) as usize];
        t0 = t0.mul(zc[0]);
        t1 = t1.mul(zc[1]);
        t2 = t2.mul(zc[2]);
        t3 = t3.mul(zc[3]);
        s0 = s0.add(t0);
        s1 = s1.add(t1);
        s2 = s2.add(t2);
        s3 = s3.add(t3);
    }
    let sum = [s0, s1, s2, s3];
    let pick_goal = B::splat(ctx.pick_goal.x);
    let mut out = [zero; ESTOP_BLOCKS];
    for ((o, r), sk) in out.iter_mut().zip(&rows).zip(sum) {
        let mut ret = pick_goal;
        for (rc, pc) in r.iter().zip(ctx.pick_phi.to_array()) {
            ret = rc.mul(B::splat(pc)).add(ret);
        }
        *o = ret.sub(sk.ln());
    }
    out
}

/// What every group of an e-stop likelihood shares.
struct EstopLanes<'c> {
    beta: f32,
    goal_reward: f32,
    codes: &'c [u8],
    counts: [f32; 5],
    n_colours: Vec4,
    goal_bound: f32,
    z_goal: Vec4,
    pick_phi: Vec4,
    pick_goal: Vec4,
    prefix: &'c [Features],
    pick: Features,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posterior::super_fibonacci;
    use crate::world::random_colours;

    fn paper() -> World {
        let mut colours = [0u8; 100];
        random_colours(5, &mut colours);
        World::paper(&colours)
    }

    fn walk(world: &World, start: usize, actions: &[u8]) -> Trajectory {
        let mut t = Trajectory::at(start as u16);
        let mut s = start;
        for &a in actions {
            if s == world.goal() {
                break;
            }
            s = world.moves(s)[a as usize];
            t.push(a, s as u16).unwrap();
        }
        t
    }

    /// The e-stop likelihood on the run-time selected block equals the
    /// portable copy bit for bit, on the products and (large beta) the
    /// general choice, with partial groups and a partial last block.
    #[test]
    fn estop_kernel_gives_the_same_bits_on_every_block_type() {
        let world = paper();
        let mut thetas = [Vec4::ZERO; 203];
        super_fibonacci(&mut thetas);
        let traj = walk(
            &world,
            0,
            &[3, 1, 3, 3, 1, 1, 2, 3, 1, 1, 3, 3, 1, 3, 3, 1, 1, 3],
        );
        let mut prefix = [Features::ZERO; MAX_OPTIONS];
        let n = world.prefix_features(&traj, 1.0, &mut prefix).unwrap();
        let mut codes = [0u8; MAX_HORIZON];
        let mut counts = [0.0f32; 5];
        for (t, c) in codes.iter_mut().enumerate().take(traj.len()) {
            *c = world.colour(traj.step(t).1) as u8;
            counts[*c as usize] += 1.0;
        }
        for beta in [0.4f32, 2.0, 50.0] {
            let pick = prefix[7];
            let ctx = EstopLanes {
                beta,
                goal_reward: 0.0,
                codes: &codes[..traj.len()],
                counts,
                n_colours: Vec4::new(counts[0], counts[1], counts[2], counts[3]),
                goal_bound: 0.0,
                z_goal: Vec4::ONE,
                pick_phi: pick.phi * beta,
                pick_goal: Vec4::ZERO,
                prefix: &prefix[..n],
                pick,
            };
            let (mut a, mut p) = ([0.0f32; 203], [0.0f32; 203]);
            math::run_kernel(EstopLik {
                ctx: &ctx,
                thetas: &thetas,
                out: &mut a,
            });
            math::run_kernel_portable(EstopLik {
                ctx: &ctx,
                thetas: &thetas,
                out: &mut p,
            });
            for (x, y) in a.iter().zip(&p) {
                assert_eq!(x.to_bits(), y.to_bits(), "beta {beta}");
                assert!(*y < 0.0);
            }
        }
    }

    #[test]
    fn estop_products_equal_the_f64_softmax_over_prefix_returns() {
        let world = paper();
        let mut thetas = [Vec4::ZERO; 37];
        super_fibonacci(&mut thetas);
        let traj = walk(
            &world,
            0,
            &[3, 1, 3, 3, 1, 1, 2, 3, 1, 1, 3, 3, 1, 3, 3, 1, 1, 3],
        );
        for beta in [0.0f32, 0.4, 2.0, 50.0] {
            for stop in [0, 7, traj.len()] {
                let mut out = [0.0f32; 37];
                estop(&world, &thetas, beta, &traj, stop, &mut out);
                for (th, got) in thetas.iter().zip(out) {
                    let mut r = [0.0f64; MAX_OPTIONS];
                    let mut acc = 0.0f64;
                    for t in 0..traj.len() {
                        let (from, to, _) = traj.step(t);
                        acc += f64::from(world.landing_reward(*th, from, to));
                        r[t + 1] = acc;
                    }
                    let r = &r[..traj.len() + 1];
                    let b = f64::from(beta);
                    let m = r.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(b * x));
                    let lse = m + r.iter().map(|&x| (b * x - m).exp()).sum::<f64>().ln();
                    let want = b * r[stop] - lse;
                    assert!(
                        (f64::from(got) - want).abs() < 1e-4 * want.abs().max(1.0),
                        "beta {beta} stop {stop}: {got} vs {want}"
                    );
                }
            }
        }
    }
}
