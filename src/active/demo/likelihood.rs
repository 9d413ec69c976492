//! The likelihood pass of the demonstration estimator: one backward pass
//! per block of hypotheses, every sample's log-likelihood read from the
//! `Q_t - V_t` tables of the times and cells it visits, and taken into its
//! online softmax over hypotheses (chunk by chunk, merged in chunk order).

#[cfg(feature = "std")]
use super::threaded::demo_likelihood_threaded;
use super::{demo_lanes_len, DemoSample, Online};
use crate::active::{hsum, Belief, HypBlock, ZERO};
use crate::error::Error;
use crate::math::{self, per_lane, Block, Lanes, Quads, LANES};
use crate::plan::{self, PlanSpec};
use crate::world::{World, ACTIONS, MAX_CELLS, MAX_HORIZON};

/// A block's contribution is skipped for a sample when it lies this many nats
/// below the running maximum of its chunk (its weight would be below `e^-40`
/// of the largest one, under the f64 rounding of the sums).
const KL_SKIP: f32 = 40.0;

/// The step table's entry past a sample's end (out of range of the tables).
pub(super) const NO_STEP: u16 = u16::MAX;

/// `Q_t - V_t` tables (4 S lanes each) the likelihood pass buffers before it
/// adds them to the samples: as many as fit in the value table's and the `Q`
/// cache's lanes, `(T + 4) S`.
pub(super) fn step_slots(world: &World) -> usize {
    ((world.horizon() + ACTIONS) / ACTIONS).max(1)
}

/// A step in the step table: its index in the buffered tables, `slot(t) 4 S
/// + 4 s + a`, where time `t`'s table is slot `(T - 1 - t) mod slots` (the
/// pass fills the slots from `T - 1` down). At most `(T + 4) S` lanes,
/// below `u16::MAX` for `T <= 64`, `S <= 256`.
pub(super) fn step_code(world: &World, slots: usize, t: usize, s: usize, a: usize) -> u16 {
    let slot = (world.horizon().saturating_sub(1 + t)) % slots.max(1);
    (slot * ACTIONS * world.cells() + (s % MAX_CELLS) * ACTIONS + (a & 3)) as u16
}

/// Hypothesis blocks per chunk of the likelihood pass. Each chunk keeps its
/// own online-softmax state per sample, merged into the total in chunk
/// order; the chunks are fixed by the belief alone, so the result is the
/// same bit for bit whether they run on one thread or several.
pub(super) const CHUNK_BLOCKS: usize = 16;

/// Cells that some sample occupies at each time.
pub(super) type Visited = [[u64; MAX_CELLS / 64]; MAX_HORIZON];

/// Slices of the likelihood pass's lanes.
pub(super) struct LikLanes<'l> {
    /// Planning workspace.
    ws: &'l mut [Lanes],
    /// `Q_t - V_t` per cell and action (4 S each) for several consecutive
    /// times (the sampling pass's value table and the `Q` cache).
    bufs: &'l mut [Lanes],
    /// One block's landing rewards (S).
    rew: &'l mut [Lanes],
    /// `Y = r + V_{t+1}` (S).
    y: &'l mut [Lanes],
    /// `V` at two consecutive times (S each).
    v: &'l mut [Lanes],
    w: &'l mut [Lanes],
}

/// The first `n` lanes and the rest (checked: no panic path, which the C ABI
/// must not reach).
pub(super) fn split_lanes(
    lanes: &mut [Lanes],
    n: usize,
) -> Result<(&mut [Lanes], &mut [Lanes]), Error> {
    let got = lanes.len();
    lanes.split_at_mut_checked(n).ok_or(Error::BufferTooSmall {
        buffer: "lanes",
        needed: n,
        got,
    })
}

/// The likelihood pass's part of the lanes.
pub(super) fn likelihood_lanes<'l>(
    world: &World,
    lanes: &'l mut [Lanes],
) -> Result<LikLanes<'l>, Error> {
    let s = world.cells();
    let w = plan::workspace_len(world);
    let needed = demo_lanes_len(world);
    let got = lanes.len();
    let lanes = lanes.get_mut(..needed).ok_or(Error::BufferTooSmall {
        buffer: "lanes",
        needed,
        got,
    })?;
    let (ws, rest) = split_lanes(lanes, w)?;
    let (bufs, rest) = split_lanes(rest, (world.horizon() + ACTIONS) * s)?;
    let (rew, rest) = split_lanes(rest, s)?;
    let (y, rest) = split_lanes(rest, s)?;
    let (v, w) = split_lanes(rest, s)?;
    Ok(LikLanes {
        ws,
        bufs,
        rew,
        y,
        v,
        w,
    })
}

/// One backward pass per block with positive weight; each sample's
/// online-softmax state takes in the blocks chunk by chunk, on threads
/// under the `std` feature (same result bit for bit).
pub(super) fn likelihood_pass(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    lanes: &mut [Lanes],
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &Visited,
) -> Result<(), Error> {
    for smp in samples.iter_mut() {
        smp.total = Online::EMPTY;
    }
    #[cfg(feature = "std")]
    if let Some(r) = demo_likelihood_threaded(world, belief.blocks, beta, samples, steps, visited) {
        return r;
    }
    let mut lanes = likelihood_lanes(world, lanes)?;
    for chunk in belief.blocks.chunks(CHUNK_BLOCKS) {
        likelihood_chunk(world, chunk, beta, &mut lanes, samples, steps, visited)?;
        for smp in samples.iter_mut() {
            let c = smp.chunk;
            smp.total.merge(&c);
        }
    }
    Ok(())
}

/// The blocks of one chunk into `samples[..].chunk`. A sample's
/// log-likelihood needs no exponential: `log pi_t(a|s) = beta (Q_t(s,a) -
/// V_t(s))` (and `-ln 4` where `beta = 0`). The visitor at `t` sees
/// `V_{t+1}`; with the copy of `V_{t+2}` kept from the visit before, it forms
/// time `t + 1`'s terms (see [`StepTerms`]); time 0's come after the pass,
/// from `V_0` in the workspace. Then each sample's online softmax takes in
/// the block.
#[allow(clippy::too_many_arguments)]
pub(super) fn likelihood_chunk(
    world: &World,
    blocks: &[HypBlock],
    beta: f32,
    lanes: &mut LikLanes<'_>,
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &Visited,
) -> Result<(), Error> {
    let LikLanes {
        ws,
        bufs,
        rew,
        y,
        v: va,
        w: vb,
    } = lanes;
    let horizon = world.horizon();
    let goal = world.goal();
    let mut terms = StepTerms::new(world, steps, visited);
    for smp in samples.iter_mut() {
        smp.chunk = Online::EMPTY;
    }
    for block in blocks {
        if block.w.iter().all(|&w| w <= 0.0) {
            continue;
        }
        let params = block.params(beta)?;
        // log pi = beta (Q - V) + c, with c = -ln 4 where beta = 0 (the
        // uniform policy; there the product is 0 since V is finite).
        let lane_beta = *params.beta();
        let c0: Lanes =
            per_lane!(l => if lane_beta[l] > 0.0 { 0.0 } else { -2.0 * core::f32::consts::LN_2 });
        let valid: Lanes =
            per_lane!(l => if block.logw[l] > f32::NEG_INFINITY { 1.0 } else { 0.0 });
        for (n, r) in rew.iter_mut().enumerate() {
            *r = if n == goal {
                [world.goal_reward(); LANES]
            } else {
                block.theta[world.colour(n) & 3]
            };
        }
        for smp in samples.iter_mut() {
            smp.ll = ZERO;
        }
        // `later` holds V_{t+2}, `now` receives V_{t+1} (swapped each visit).
        let (mut now, mut later) = (&mut **va, &mut **vb);
        plan::soft_backward(world, &params, &PlanSpec::UNBIASED, ws, |t, view| {
            for (n, v) in now.iter_mut().enumerate() {
                *v = view.next_value(n);
            }
            if t + 1 < horizon {
                terms.add(t + 1, now, later, rew, y, bufs, samples);
            }
            core::mem::swap(&mut now, &mut later);
        })?;
        // After the swap `later` holds V_1; V_0 is in the workspace.
        let v0 = ws.get(..now.len()).unwrap_or_default();
        terms.add(0, v0, later, rew, y, bufs, samples);
        // Scale by beta, then the online softmax over hypotheses.
        take_block(samples, &lane_beta, &c0, &valid, &block.logw);
    }
    Ok(())
}

/// Each sample's log-likelihoods under one block (`beta ll + c0 len`) into
/// its online softmax over hypotheses: the lane-wise steps on SIMD blocks,
/// the horizontal sums in lane order (the same values as lane by lane).
#[inline(never)]
fn take_block(
    samples: &mut [DemoSample],
    lane_beta: &Lanes,
    c0: &Lanes,
    valid: &Lanes,
    logw: &Lanes,
) {
    type B = Quads;
    let (beta, c0, valid, logw) = (
        B::load(lane_beta),
        B::load(c0),
        B::load(valid),
        B::load(logw),
    );
    for smp in samples.iter_mut() {
        if smp.len == 0 {
            continue;
        }
        let len = B::splat(f32::from(smp.len));
        let ll = beta.mul(B::load(&smp.ll)).add(c0.mul(len));
        let d = ll.sub(B::splat(smp.reference));
        // Padding lanes have log w = -inf: they never set the maximum
        // and `valid` removes their clamped exponential.
        let x = logw.add(d);
        let bm = x[0].max(x[1]).max_element();
        let st = &mut smp.chunk;
        if bm == f32::NEG_INFINITY || bm < st.mx - KL_SKIP {
            continue;
        }
        if bm > st.mx {
            let scale = if st.mx == f32::NEG_INFINITY {
                0.0
            } else {
                math::exp64(f64::from(st.mx - bm))
            };
            st.s *= scale;
            st.u *= scale;
            st.mx = bm;
        }
        let z = x.sub(B::splat(st.mx));
        let e = z
            .max(B::splat(-87.0))
            .min(B::splat(88.0))
            .exp_in_range()
            .mul(valid);
        let eu = e.mul(d);
        let (mut ea, mut eua) = (ZERO, ZERO);
        e.store(&mut ea);
        eu.store(&mut eua);
        st.s += f64::from(hsum(&ea));
        st.u += f64::from(hsum(&eua));
    }
}

/// What [`likelihood_chunk`] needs to add the time steps' terms, and the
/// times whose `Q_t - V_t` tables wait in the buffers to be added.
struct StepTerms<'a> {
    moves: [[u16; ACTIONS]; MAX_CELLS],
    c1: f32,
    c2: f32,
    horizon: usize,
    /// Lanes of one time's table (`4 S`).
    stride: usize,
    /// Tables the buffers hold.
    slots: usize,
    steps: &'a [u16],
    visited: &'a Visited,
    /// Tables filled since the last flush, for times `t_hi, t_hi - 1, ...`.
    pending: usize,
    t_hi: usize,
}

impl<'a> StepTerms<'a> {
    fn new(world: &World, steps: &'a [u16], visited: &'a Visited) -> Self {
        let eps = world.eps();
        let c2 = eps / 3.0;
        let stride = ACTIONS * world.cells();
        StepTerms {
            moves: world.move_table(),
            c1: 1.0 - eps - c2,
            c2,
            horizon: world.horizon(),
            stride,
            slots: step_slots(world),
            steps,
            visited,
            pending: 0,
            t_hi: 0,
        }
    }

    /// Form time `t`'s table `Q_t(s, a) - V_t(s)` from `V_t` (`vt`) and
    /// `V_{t+1}` (`vn`): `Y(n) = r(n) + V_{t+1}(n)` once per cell, then for the
    /// cells visited at `t`, `Q_t(s, a) = c1 Y(m_a) + c2 sum_b Y(m_b)` (the
    /// unbiased planner of §4). Times come in descending order, ending at 0;
    /// when the buffers are full, or at `t = 0`, the waiting tables are
    /// added to the samples (see [`StepTerms::flush`]).
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    fn add(
        &mut self,
        t: usize,
        vt: &[Lanes],
        vn: &[Lanes],
        rew: &[Lanes],
        y: &mut [Lanes],
        bufs: &mut [Lanes],
        samples: &mut [DemoSample],
    ) {
        if self.pending == 0 {
            self.t_hi = t;
        }
        let (c1, c2) = (self.c1, self.c2);
        for ((yn, rn), v) in y.iter_mut().zip(rew).zip(vn) {
            *yn = per_lane!(l => rn[l] + v[l]);
        }
        let stride = self.stride;
        let at = self.pending * stride;
        let cache = bufs.get_mut(at..at + stride).unwrap_or_default();
        let mask = self.visited.get(t).copied().unwrap_or_default();
        for (word, &bits) in mask.iter().enumerate() {
            let mut bits = bits;
            while bits != 0 {
                let cell = word * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let m = self.moves.get(cell).copied().unwrap_or([0; ACTIONS]);
                let ya = m.map(|n| *y.get(n as usize).unwrap_or(&ZERO));
                let v = *vt.get(cell).unwrap_or(&ZERO);
                let sum = per_lane!(l => ((ya[0][l] + ya[1][l]) + ya[2][l]) + ya[3][l]);
                if let Some(c) = cache.get_mut(cell * ACTIONS..cell * ACTIONS + ACTIONS) {
                    for (ca, yb) in c.iter_mut().zip(&ya) {
                        *ca = per_lane!(l => (c1 * yb[l] + c2 * sum[l]) - v[l]);
                    }
                }
            }
        }
        self.pending += 1;
        if self.pending >= self.slots || t == 0 {
            self.flush(bufs, samples);
        }
    }

    /// Add the waiting tables' terms to every sample, in descending time
    /// (the order of one add per time, so the same sums bit for bit): each
    /// sample's accumulator stays in registers over its steps `t_lo ..= t_hi`
    /// below its length, one table read per step.
    #[inline(never)]
    fn flush(&mut self, bufs: &[Lanes], samples: &mut [DemoSample]) {
        let t_end = self.t_hi + 1;
        let t_lo = t_end.saturating_sub(self.pending);
        self.pending = 0;
        let horizon = self.horizon.max(1);
        for (smp, row) in samples.iter_mut().zip(self.steps.chunks_exact(horizon)) {
            let end = usize::from(smp.len).min(t_end);
            if end <= t_lo {
                continue;
            }
            let codes = row.get(t_lo..end).unwrap_or_default();
            let mut ll = <Quads as Block>::load(&smp.ll);
            for &x in codes.iter().rev() {
                let q = bufs.get(usize::from(x)).unwrap_or(&ZERO);
                ll = ll.add(<Quads as Block>::load(q));
            }
            ll.store(&mut smp.ll);
        }
    }
}
