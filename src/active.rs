//! Choosing the next question (MODEL.md §9, §9b): the expected information
//! gain (EIG) of a design under the current belief, for every feedback type,
//! with each type's own rationality; candidate designs; a selector across
//! types; active calibration of `beta`; and a select → ask → update loop.
//!
//! A [`Belief`] is a weighted set of hypotheses `(theta_i, beta_i)` laid out
//! in [`LANES`]-wide blocks (structure of arrays), prepared once per round
//! from a posterior (rewards, one beta per type) or from a grid posterior
//! over `beta` with a known reward (calibration, §9b). Every EIG streams over
//! the blocks:
//!
//! - comparisons, e-stops and general choices are exact, one pass over the
//!   hypotheses with `O(outcomes)` accumulators:
//!   `EIG = H(sum_i w_i P_i) - sum_i w_i H(P_i)`;
//! - demonstrations use the Rao–Blackwellised Monte Carlo estimator of §9:
//!   `M` draws `i_m ~ w`, `xi_m ~ pi_{theta_{i_m}}`, and the average of
//!   `KL(p(.|xi_m) || w)`. One backward pass per block of hypotheses serves
//!   every start state and every sample; each sample's KL is accumulated
//!   online (a running log-sum-exp and a weighted sum of log-likelihoods,
//!   rescaled like an online softmax), so nothing of size `N x samples` exists.

/// `starts.len() * samples` (or its steps) does not fit a `usize`.
const OVERFLOW: Error = Error::Parameter {
    what: "starts.len() * samples overflows",
};

use crate::error::{check_beta, Error};
use crate::feedback::{self, FeedbackType, Observation, MAX_OPTIONS};
pub use crate::feedback::{Answer, Query};
use crate::math::{
    self, load, per_lane, Block, BlockKernel, KernelBlock, Lanes, Quads, LANES, QUADS,
};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::posterior::{check_hypotheses, log_sum_exp_lanes, Posterior, MAX_HYPOTHESES};
use crate::rng::{sample_weights, uniform64, SplitMix64};
use crate::world::{Features, Trajectory, World, ACTIONS, COLOURS, MAX_CELLS, MAX_HORIZON};
use glam::Vec4;
use rand_core::RngCore;

/// Samples per start state of the demonstration estimator unless told (§9).
pub const DEFAULT_SAMPLES: usize = 8;

/// Blocks whose lane accumulators are summed before they are added to the
/// `f64` totals (keeps the f32 sums short).
const FLUSH_BLOCKS: usize = 16;

const ZERO: Lanes = [0.0; LANES];

// ---------------------------------------------------------------------------
// Belief
// ---------------------------------------------------------------------------

/// [`LANES`] hypotheses in the layout the EIG kernels read: per-lane reward
/// weights, rationality, weight and log-weight. Padding lanes have weight 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HypBlock {
    theta: [Lanes; COLOURS],
    beta: Lanes,
    w: Lanes,
    logw: Lanes,
}

impl HypBlock {
    /// An empty block (storage initialiser).
    pub const EMPTY: HypBlock = HypBlock {
        theta: [ZERO; COLOURS],
        beta: ZERO,
        w: ZERO,
        logw: [f32::NEG_INFINITY; LANES],
    };

    fn thetas(&self) -> [Vec4; LANES] {
        core::array::from_fn(|l| {
            Vec4::new(
                self.theta[0][l],
                self.theta[1][l],
                self.theta[2][l],
                self.theta[3][l],
            )
        })
    }

    /// Lane parameters with rationality `scale * beta_l` (all finite, >= 0).
    fn params(&self, scale: f32) -> Result<LaneParams, Error> {
        let betas: [f32; LANES] = per_lane!(l => scale * self.beta[l]);
        LaneParams::new(&self.thetas(), &betas)
    }
}

/// Blocks needed for `n` hypotheses.
pub const fn blocks_needed(n: usize) -> usize {
    n.div_ceil(LANES)
}

/// A normalised weighted set of hypotheses `(theta_i, beta_i)`, prepared in
/// caller storage. The rationality used for a feedback type is
/// `betas[type] * beta_i`: a reward belief ([`Belief::rewards`]) has
/// `beta_i = 1`, so the type's beta applies; a calibration belief
/// ([`Belief::betas`]) carries the grid's betas and is used with
/// [`UNIT_BETAS`].
#[derive(Clone, Copy, Debug)]
pub struct Belief<'a> {
    blocks: &'a [HypBlock],
    len: usize,
    total: f64,
}

/// Type betas that leave a calibration belief's per-hypothesis betas as they are.
pub const UNIT_BETAS: [f32; FeedbackType::COUNT] = [1.0; FeedbackType::COUNT];

impl<'a> Belief<'a> {
    /// A belief over reward hypotheses with log-weights `logw` (need not be
    /// normalised), e.g. a [`Posterior`]'s. `storage` holds at least
    /// [`blocks_needed`]`(thetas.len())` blocks.
    pub fn rewards(
        thetas: &[Vec4],
        logw: &[f32],
        storage: &'a mut [HypBlock],
    ) -> Result<Self, Error> {
        check_hypotheses(thetas)?;
        prepare(
            thetas.len(),
            |i| thetas.get(i).copied().unwrap_or(Vec4::ZERO),
            |_| 1.0,
            logw,
            storage,
        )
    }

    /// A belief over rationality values `betas` with a known reward `theta`
    /// (calibration, §9b), e.g. the grid of [`beta_grid`] with a grid posterior.
    pub fn betas(
        theta: Vec4,
        betas: &[f32],
        logw: &[f32],
        storage: &'a mut [HypBlock],
    ) -> Result<Self, Error> {
        if betas.is_empty() || betas.len() > MAX_HYPOTHESES {
            return Err(Error::HypothesisCount { count: betas.len() });
        }
        if !theta.is_finite() {
            return Err(Error::NotFinite);
        }
        for &b in betas {
            check_beta(b)?;
        }
        prepare(
            betas.len(),
            |_| theta,
            |i| betas.get(i).copied().unwrap_or(0.0),
            logw,
            storage,
        )
    }

    /// Number of hypotheses.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never true: a belief has at least one hypothesis.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The prepared blocks.
    pub fn blocks(&self) -> &[HypBlock] {
        self.blocks
    }

    /// Reward and rationality of hypothesis `i` (zero outside the range).
    pub fn hypothesis(&self, i: usize) -> (Vec4, f32) {
        self.blocks.get(i / LANES).map_or((Vec4::ZERO, 0.0), |b| {
            let l = i % LANES;
            (
                Vec4::new(b.theta[0][l], b.theta[1][l], b.theta[2][l], b.theta[3][l]),
                b.beta[l],
            )
        })
    }

    /// Weight of hypothesis `i` (0 outside the range).
    pub fn weight(&self, i: usize) -> f32 {
        self.blocks.get(i / LANES).map_or(0.0, |b| b.w[i % LANES])
    }
}

fn prepare<'a>(
    n: usize,
    theta_of: impl Fn(usize) -> Vec4,
    beta_of: impl Fn(usize) -> f32,
    logw: &[f32],
    storage: &'a mut [HypBlock],
) -> Result<Belief<'a>, Error> {
    if logw.len() != n {
        return Err(Error::LengthMismatch {
            expected: n,
            got: logw.len(),
        });
    }
    if logw.iter().any(|w| w.is_nan() || *w == f32::INFINITY)
        || logw.iter().all(|w| *w == f32::NEG_INFINITY)
    {
        return Err(Error::NotFinite);
    }
    let nb = blocks_needed(n);
    let got = storage.len();
    let blocks = storage.get_mut(..nb).ok_or(Error::BufferTooSmall {
        buffer: "storage",
        needed: nb,
        got,
    })?;
    let z = log_sum_exp_lanes(logw);
    let mut total = 0.0f64;
    for (bi, block) in blocks.iter_mut().enumerate() {
        *block = HypBlock::EMPTY;
        for l in 0..LANES {
            let i = bi * LANES + l;
            let src = i.min(n - 1);
            let th = theta_of(src);
            for c in 0..COLOURS {
                block.theta[c][l] = th[c];
            }
            block.beta[l] = beta_of(src);
            if i < n {
                let lw = logw.get(i).copied().unwrap_or(f32::NEG_INFINITY) - z;
                block.logw[l] = lw;
                block.w[l] = math::exp(lw);
                total += f64::from(block.w[l]);
            }
        }
    }
    Ok(Belief {
        blocks,
        len: n,
        total: if total > 0.0 { total } else { 1.0 },
    })
}

// ---------------------------------------------------------------------------
// Exact EIG: comparisons, e-stops, general choices
// ---------------------------------------------------------------------------

/// `H(q) - hbar` for mixture masses `q` (scaled by `total`), clipped at 0.
fn finish(mix: &[f64], hbar: f64, total: f64) -> f32 {
    let mut h = 0.0f64;
    for &q in mix {
        let q = q / total;
        if q > 0.0 {
            h -= q * math::ln64(q);
        }
    }
    ((h - hbar / total).max(0.0)) as f32
}

#[inline(always)]
fn hsum(x: &Lanes) -> f32 {
    x.iter().sum()
}

/// `fast_exp` over a flat slice. The loop vectoriser handles the clamp and
/// selects that an eight-lane straight-line block would leave scalar on
/// baseline x86-64, so every exponential of the kernels goes through here.
fn exp_flat(xs: &mut [f32]) {
    for x in xs {
        *x = math::fast_exp(*x);
    }
}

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

/// Exact EIG of a softmax choice among `n` outcomes whose per-lane logits
/// `fill` writes into its slice (`2 <= n <= MAX_OPTIONS`).
fn softmax_kernel(
    belief: &Belief<'_>,
    n: usize,
    mut fill: impl FnMut(&HypBlock, &mut [Lanes]),
) -> f32 {
    if n < 2 {
        return 0.0;
    }
    let n = n.min(MAX_OPTIONS);
    let mut x = [ZERO; MAX_OPTIONS];
    let mut mix = [0.0f64; MAX_OPTIONS];
    let mut tot_h = 0.0f64;
    for chunk in belief.blocks.chunks(FLUSH_BLOCKS) {
        let mut acc = [ZERO; MAX_OPTIONS];
        let mut acc_h = ZERO;
        for b in chunk {
            let xs = &mut x[..n];
            fill(b, xs);
            let mut m = [f32::NEG_INFINITY; LANES];
            for xj in xs.iter() {
                for l in 0..LANES {
                    m[l] = m[l].max(xj[l]);
                }
            }
            // z_j = x_j - m (kept in x), e_j = exp(z_j) in a flat pass.
            let mut e = [ZERO; MAX_OPTIONS];
            let es = &mut e[..n];
            for (ej, xj) in es.iter_mut().zip(xs.iter_mut()) {
                *xj = per_lane!(l => xj[l] - m[l]);
                *ej = *xj;
            }
            exp_flat(es.as_flattened_mut());
            let mut s = ZERO;
            let mut sz = ZERO;
            for (ej, zj) in es.iter().zip(xs.iter()) {
                for l in 0..LANES {
                    s[l] += ej[l];
                    sz[l] += ej[l] * zj[l];
                }
            }
            let lns = s.map(math::fast_ln);
            let scale = per_lane!(l => b.w[l] / s[l]);
            for l in 0..LANES {
                // H(P_i) = ln S - sum_j e_j z_j / S.
                acc_h[l] += b.w[l] * (lns[l] - sz[l] / s[l]);
            }
            for (a, ej) in acc.iter_mut().zip(es.iter()) {
                for l in 0..LANES {
                    a[l] += scale[l] * ej[l];
                }
            }
        }
        for (t, a) in mix.iter_mut().zip(acc.iter()).take(n) {
            *t += f64::from(hsum(a));
        }
        tot_h += f64::from(hsum(&acc_h));
    }
    finish(&mix[..n], tot_h, belief.total)
}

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
fn estop_kernel(world: &World, belief: &Belief<'_>, beta: f32, traj: &Trajectory) -> f32 {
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

/// EIG of a general choice among validated options.
fn choice_kernel(belief: &Belief<'_>, beta: f32, options: &[Features], goal_reward: f32) -> f32 {
    softmax_kernel(belief, options.len(), |b, xs| {
        let eb = per_lane!(i => beta * b.beta[i]);
        for (xj, o) in xs.iter_mut().zip(options) {
            let g = goal_reward * o.goal;
            *xj = per_lane!(i => eb[i] * (b.theta[0][i] * o.phi.x
                + b.theta[1][i] * o.phi.y
                + b.theta[2][i] * o.phi.z
                + b.theta[3][i] * o.phi.w
                + g));
        }
    })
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

fn comparison_eig(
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

/// Run `f` on `designs` and their outputs `out`: on the calling thread, or
/// under `std`, when `designs x blocks` evaluations give each thread at least
/// `min_per_thread`, on contiguous shares, one per thread (the calling thread
/// takes the first). Each design's value comes from the same code either way,
/// so the results are the same bits for any number of threads.
fn over_designs<D: Sync, O: Send>(
    designs: &[D],
    out: &mut [O],
    blocks: usize,
    min_per_thread: usize,
    f: impl Fn(&[D], &mut [O]) + Sync,
) {
    #[cfg(feature = "std")]
    {
        let work = designs.len().saturating_mul(blocks);
        let threads = crate::parallel::threads().min(work / min_per_thread.max(1));
        if threads > 1 {
            let per = designs.len().div_ceil(threads).max(1);
            let f = &f;
            std::thread::scope(|scope| {
                let mut parts = out.chunks_mut(per).zip(designs.chunks(per));
                let first = parts.next();
                for (o, d) in parts {
                    scope.spawn(move || f(d, o));
                }
                if let Some((o, d)) = first {
                    f(d, o);
                }
            });
            return;
        }
    }
    #[cfg(not(feature = "std"))]
    let _ = (blocks, min_per_thread);
    f(designs, out);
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

fn check_pairs(world: &World, pool: &[Trajectory], pairs: &[[u16; 2]]) -> Result<(), Error> {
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

/// Exact EIG of a general choice among `options` with rationality `beta`.
pub fn eig_choice(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    options: &[Features],
) -> Result<f32, Error> {
    check_beta(beta)?;
    check_options(options)?;
    Ok(choice_kernel(belief, beta, options, world.goal_reward()))
}

fn check_options(options: &[Features]) -> Result<(), Error> {
    if options.is_empty() || options.len() > MAX_OPTIONS {
        return Err(Error::OptionCount {
            options: options.len(),
            max: MAX_OPTIONS,
        });
    }
    if options.iter().any(|o| !o.is_finite()) {
        return Err(Error::NotFinite);
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Demonstrations: the Rao–Blackwellised Monte Carlo estimator
// ---------------------------------------------------------------------------

/// Online log-sum-exp state of one sample's `KL(p(.|xi) || w)` over a run
/// of hypothesis blocks: with `x_i = log w_i + ll_i - ref`,
/// `s = sum_i exp(x_i - mx)` and `u = sum_i exp(x_i - mx) (ll_i - ref)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Online {
    s: f64,
    u: f64,
    /// Running maximum of `x_i`.
    mx: f32,
}

impl Online {
    const EMPTY: Online = Online {
        s: 0.0,
        u: 0.0,
        mx: f32::NEG_INFINITY,
    };

    /// Take in the state of a later run of blocks (exact up to rounding:
    /// both sums are rescaled to the larger maximum).
    fn merge(&mut self, o: &Online) {
        if o.mx == f32::NEG_INFINITY {
            return;
        }
        if self.mx == f32::NEG_INFINITY {
            *self = *o;
            return;
        }
        if o.mx > self.mx {
            let scale = math::exp64(f64::from(self.mx) - f64::from(o.mx));
            self.s = self.s * scale + o.s;
            self.u = self.u * scale + o.u;
            self.mx = o.mx;
        } else {
            let scale = math::exp64(f64::from(o.mx) - f64::from(self.mx));
            self.s += o.s * scale;
            self.u += o.u * scale;
        }
    }
}

/// One Monte Carlo sample of the demonstration estimator (or one generated
/// candidate): its hypothesis, start, length, and the running online-softmax
/// state of its `KL(p(.|xi) || w)`. Caller storage; contents are scratch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DemoSample {
    /// Log-likelihood of the trajectory for the lanes of the current block
    /// (during the pass: `sum_t Q_t(s_t, a_t) - V_{t+1}(s_{t+1})`).
    ll: Lanes,
    /// State over the blocks of the current chunk.
    chunk: Online,
    /// State over every chunk so far, merged in chunk order.
    total: Online,
    /// The uniform that draws the hypothesis (the sort key).
    key: f64,
    /// Log-likelihood under the generating hypothesis (a shift that keeps
    /// the sums near 1 and makes `beta = 0` give exactly 0).
    reference: f32,
    hyp: u32,
    slot: u16,
    cell: u16,
    len: u16,
}

impl DemoSample {
    /// An empty sample (storage initialiser).
    pub const EMPTY: DemoSample = DemoSample {
        ll: ZERO,
        chunk: Online::EMPTY,
        total: Online::EMPTY,
        key: 0.0,
        reference: 0.0,
        hyp: 0,
        slot: 0,
        cell: 0,
        len: 0,
    };
}

/// EIG estimate of one start state, with its Monte Carlo standard error
/// (`sd / sqrt(M)`; infinite when `M = 1`).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct DemoEig {
    /// Mean of `KL(p(.|xi_m) || w)` over the samples, nats.
    pub eig: f32,
    /// Standard error of that mean.
    pub std_error: f32,
}

/// Caller storage of the demonstration estimator and the trajectory generator.
#[derive(Debug)]
pub struct DemoScratch<'a> {
    /// [`demo_lanes_len`] lanes: planning workspace, a lane value table, a
    /// `Q` cache, rewards and backed-up values.
    pub lanes: &'a mut [Lanes],
    /// One per sample: `starts * M` for the estimator, `K` for the generator.
    pub samples: &'a mut [DemoSample],
    /// `T` per sample: the sampled steps, sample-major (`steps[j * T + t]`),
    /// each as `s_t * 4 + a_t`.
    pub steps: &'a mut [u16],
    /// One per start state: the estimates (also read by [`select`]).
    pub results: &'a mut [DemoEig],
}

/// Lanes a [`DemoScratch`] needs for a world: `3 S` (planning) `+ T S` (the
/// values `V_{t+1}` of one block, for forward sampling) `+ 4 S` (`Q_t` of
/// one time step, per cell and action) `+ 4 S` (one block's rewards,
/// the backed-up values `Y = r + V_{t+1}` of one time step, and `V` at two
/// consecutive times).
pub fn demo_lanes_len(world: &World) -> usize {
    plan::workspace_len(world) + (world.horizon() + ACTIONS + 4) * world.cells()
}

/// Bytes of caller storage for demonstration EIG of `starts` start states
/// with `m` samples each (what [`DemoScratch`] must hold), excluding the belief.
/// Saturates at `usize::MAX` (no storage is that large).
pub fn demo_scratch_bytes(world: &World, starts: usize, m: usize) -> usize {
    let k = starts.saturating_mul(m);
    let per_sample =
        core::mem::size_of::<DemoSample>() + world.horizon() * core::mem::size_of::<u16>();
    (demo_lanes_len(world) * core::mem::size_of::<Lanes>())
        .saturating_add(k.saturating_mul(per_sample))
        .saturating_add(starts.saturating_mul(core::mem::size_of::<DemoEig>()))
}

impl DemoScratch<'_> {
    fn check(&self, world: &World, k: usize) -> Result<(), Error> {
        let needed = demo_lanes_len(world);
        if self.lanes.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "scratch.lanes",
                needed,
                got: self.lanes.len(),
            });
        }
        if self.samples.len() < k {
            return Err(Error::BufferTooSmall {
                buffer: "scratch.samples",
                needed: k,
                got: self.samples.len(),
            });
        }
        Ok(())
    }
}

/// Assign hypotheses to samples by inverse-CDF sampling of sorted uniforms
/// (`samples[..].key` holds the uniforms); on return the samples are sorted by
/// hypothesis, i.e. grouped by block.
fn assign_hypotheses(belief: &Belief<'_>, samples: &mut [DemoSample]) {
    samples.sort_unstable_by(|a, b| a.key.total_cmp(&b.key));
    let mut it = samples.iter_mut().peekable();
    let mut cum = 0.0f64;
    let mut last_positive = 0u32;
    'outer: for (bi, b) in belief.blocks.iter().enumerate() {
        for l in 0..LANES {
            let w = f64::from(b.w[l]);
            if w <= 0.0 {
                continue;
            }
            let i = (bi * LANES + l) as u32;
            last_positive = i;
            cum += w / belief.total;
            while let Some(s) = it.peek_mut() {
                if s.key < cum {
                    s.hyp = i;
                    it.next();
                } else {
                    break;
                }
            }
            if it.peek().is_none() {
                break 'outer;
            }
        }
    }
    // Rounding left the last uniforms above the cumulative sum.
    for s in it {
        s.hyp = last_positive;
    }
}

/// Run one sampling pass: for every block that holds sampled hypotheses, a
/// backward pass that records `V_{t+1}`, then every sample of that block
/// drawn forward through the noisy dynamics; `emit(k, slot, t, s, a, next)`
/// for every step of sample `k`. Samples must be sorted by hypothesis.
fn sampling_pass(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    lanes: &mut [Lanes],
    samples: &mut [DemoSample],
    rng: &mut dyn RngCore,
    mut emit: impl FnMut(usize, usize, usize, usize, usize, usize),
) -> Result<(), Error> {
    let s_cells = world.cells();
    let horizon = world.horizon();
    let (ws, rest) = split_lanes(lanes, plan::workspace_len(world))?;
    let table = rest
        .get_mut(..horizon * s_cells)
        .ok_or(Error::BufferTooSmall {
            buffer: "lanes",
            needed: horizon * s_cells,
            got: 0,
        })?;
    #[cfg(feature = "std")]
    if crate::parallel::threads() > 1 {
        return sampling_pass_threaded(world, belief, beta, ws, table, samples, rng, emit);
    }
    let mut k0 = 0usize;
    while k0 < samples.len() {
        let g = SampleGroup::new(belief, beta, samples, k0)?;
        record_values(world, &g.params, ws, table)?;
        g.draw(world, table, samples, rng, &mut emit);
        k0 = g.k1;
    }
    Ok(())
}

/// [`sampling_pass`] with the value tables of every other group computed
/// on a second thread while this one computes the others and draws every
/// group in order: the same tables and the same use of `rng`, so the same
/// samples bit for bit.
#[cfg(feature = "std")]
#[allow(clippy::too_many_arguments)]
fn sampling_pass_threaded(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    ws: &mut [Lanes],
    table: &mut [Lanes],
    samples: &mut [DemoSample],
    rng: &mut dyn RngCore,
    mut emit: impl FnMut(usize, usize, usize, usize, usize, usize),
) -> Result<(), Error> {
    use std::sync::mpsc::sync_channel;
    use std::vec::Vec;
    let mut groups = Vec::new();
    let mut k0 = 0usize;
    while k0 < samples.len() {
        let g = SampleGroup::new(belief, beta, samples, k0)?;
        k0 = g.k1;
        groups.push(g);
    }
    let table_len = table.len();
    let ws_len = ws.len();
    std::thread::scope(|scope| {
        let (tx, rx) = sync_channel::<Result<Vec<Lanes>, Error>>(1);
        let (back_tx, back_rx) = sync_channel::<Vec<Lanes>>(2);
        let odd: Vec<&SampleGroup> = groups.iter().skip(1).step_by(2).collect();
        scope.spawn(move || {
            let mut ws2: Vec<Lanes> = std::vec![ZERO; ws_len];
            for g in odd {
                let mut t = back_rx
                    .try_recv()
                    .unwrap_or_else(|_| std::vec![ZERO; table_len]);
                let r = record_values(world, &g.params, &mut ws2, &mut t).map(|_| t);
                if tx.send(r).is_err() {
                    break;
                }
            }
        });
        for (i, g) in groups.iter().enumerate() {
            if i % 2 == 0 {
                record_values(world, &g.params, ws, table)?;
                g.draw(world, table, samples, rng, &mut emit);
            } else {
                let t = rx.recv().map_err(|_| Error::Parameter {
                    what: "a sampling helper thread ended early",
                })??;
                g.draw(world, &t, samples, rng, &mut emit);
                let _ = back_tx.try_send(t);
            }
        }
        Ok(())
    })
}

/// Up to [`LANES`] distinct sampled hypotheses, packed densely into lanes
/// (at most `ceil(distinct / LANES)` backward passes), and their samples
/// `k0..k1`.
struct SampleGroup {
    k0: usize,
    k1: usize,
    hyps: [u32; LANES],
    count: usize,
    thetas: [Vec4; LANES],
    betas: [f32; LANES],
    params: LaneParams,
}

impl SampleGroup {
    fn new(
        belief: &Belief<'_>,
        beta: f32,
        samples: &[DemoSample],
        k0: usize,
    ) -> Result<Self, Error> {
        let mut hyps = [0u32; LANES];
        let mut count = 0usize;
        let mut k1 = k0;
        for smp in samples.iter().skip(k0) {
            if count == 0 || hyps.get(count - 1) != Some(&smp.hyp) {
                if count == LANES {
                    break;
                }
                if let Some(h) = hyps.get_mut(count) {
                    *h = smp.hyp;
                }
                count += 1;
            }
            k1 += 1;
        }
        let count = count.max(1);
        let mut thetas = [Vec4::ZERO; LANES];
        let mut betas = [0.0f32; LANES];
        for ((t, b), &h) in thetas
            .iter_mut()
            .zip(betas.iter_mut())
            .zip(&hyps)
            .take(count)
        {
            (*t, *b) = belief.hypothesis(h as usize);
            *b *= beta;
        }
        let given = thetas.get(..count).zip(betas.get(..count));
        let (th, bs) = given.ok_or(Error::Parameter {
            what: "count exceeds the hypothesis buffers",
        })?;
        let params = LaneParams::new(th, bs)?;
        Ok(SampleGroup {
            k0,
            k1: k1.max(k0 + 1),
            hyps,
            count,
            thetas,
            betas,
            params,
        })
    }

    /// Draw the group's samples forward from `table` (see [`record_values`]).
    fn draw(
        &self,
        world: &World,
        table: &[Lanes],
        samples: &mut [DemoSample],
        rng: &mut dyn RngCore,
        emit: &mut impl FnMut(usize, usize, usize, usize, usize, usize),
    ) {
        let mut lane = 0usize;
        for (k, smp) in samples.iter_mut().enumerate().take(self.k1).skip(self.k0) {
            while lane + 1 < self.count && self.hyps.get(lane) != Some(&smp.hyp) {
                lane += 1;
            }
            let (theta, b) = (
                self.thetas.get(lane).copied().unwrap_or(Vec4::ZERO),
                self.betas.get(lane).copied().unwrap_or(0.0),
            );
            let slot = smp.slot as usize;
            let (len, lp) = sample_forward(
                world,
                table,
                lane,
                theta,
                b,
                smp.cell as usize,
                rng,
                |t, s, a, n| emit(k, slot, t, s, a, n),
            );
            smp.len = len as u16;
            smp.reference = lp;
        }
    }
}

/// One backward pass recording `V_{t+1}` into row `t` of `table` (`T S` lanes).
fn record_values(
    world: &World,
    params: &LaneParams,
    ws: &mut [Lanes],
    table: &mut [Lanes],
) -> Result<(), Error> {
    let s_cells = world.cells();
    plan::soft_backward(world, params, &PlanSpec::UNBIASED, ws, |t, view| {
        if let Some(row) = table.get_mut(t * s_cells..(t + 1) * s_cells) {
            for (cell, v) in row.iter_mut().enumerate() {
                *v = view.next_value(cell);
            }
        }
    })
}

/// Draw one trajectory of lane `lane` from `start` with the soft policy whose
/// `V_{t+1}` is row `t` of `table`; returns its length and the summed
/// `log pi_t(a_t | s_t)`.
#[allow(clippy::too_many_arguments)]
fn sample_forward(
    world: &World,
    table: &[Lanes],
    lane: usize,
    theta: Vec4,
    beta: f32,
    start: usize,
    rng: &mut dyn RngCore,
    mut emit: impl FnMut(usize, usize, usize, usize),
) -> (usize, f32) {
    let s_cells = world.cells();
    let eps = world.eps();
    let c2 = eps / 3.0;
    let c1 = 1.0 - eps - c2;
    let lane = lane % LANES;
    let mut s = start;
    let mut logp = 0.0f32;
    let mut len = 0usize;
    for t in 0..world.horizon() {
        if s == world.goal() {
            break;
        }
        let moves = world.moves(s);
        let y = moves.map(|n| {
            let v = table.get(t * s_cells + n).map_or(0.0, |v| v[lane]);
            world.landing_reward(theta, s, n) + v
        });
        let sum_y: f32 = y.iter().sum();
        let q = y.map(|ya| c1 * ya + c2 * sum_y);
        let m = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let z = q.map(|qa| beta * (qa - m));
        let e = z.map(math::exp);
        let lse = math::ln(e.iter().sum::<f32>());
        let a = sample_weights(&e, rng) & 3;
        let probs: [f32; ACTIONS] = core::array::from_fn(|b| world.move_prob(a, b));
        let next = moves[sample_weights(&probs, rng) & 3];
        emit(t, s, a, next);
        logp += z[a] - lse;
        len += 1;
        s = next;
    }
    (len, logp)
}

/// Estimated EIG of a demonstration from each of `starts` (§9), with `m`
/// samples per start state, into `scratch.results[j]` for `starts[j]`.
/// `beta` is the demonstration type's rationality (it multiplies the
/// belief's per-hypothesis betas). Deterministic for a seeded `rng`.
pub fn eig_demonstrations(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    starts: &[u16],
    m: usize,
    scratch: &mut DemoScratch<'_>,
    rng: &mut dyn RngCore,
) -> Result<(), Error> {
    check_beta(beta)?;
    if m == 0 {
        return Err(Error::Parameter {
            what: "samples must be at least 1",
        });
    }
    if starts.is_empty() || starts.len() > u16::MAX as usize {
        return Err(Error::Parameter {
            what: "starts must hold 1..=65535 start cells",
        });
    }
    for &s in starts {
        if s as usize >= world.cells() {
            return Err(Error::StartOutOfRange { cell: s as usize });
        }
    }
    let k = starts.len().checked_mul(m).ok_or(OVERFLOW)?;
    scratch.check(world, k)?;
    let horizon = world.horizon();
    let steps_needed = k.checked_mul(horizon).ok_or(OVERFLOW)?;
    if scratch.steps.len() < steps_needed {
        return Err(Error::BufferTooSmall {
            buffer: "scratch.steps",
            needed: steps_needed,
            got: scratch.steps.len(),
        });
    }
    if scratch.results.len() < starts.len() {
        return Err(Error::BufferTooSmall {
            buffer: "scratch.results",
            needed: starts.len(),
            got: scratch.results.len(),
        });
    }
    // Everything is valid from here on.
    let samples = &mut scratch.samples[..k];
    for (j, &start) in starts.iter().enumerate() {
        for smp in samples.iter_mut().skip(j * m).take(m) {
            *smp = DemoSample::EMPTY;
            smp.slot = j as u16;
            smp.cell = start;
            smp.key = uniform64(rng);
        }
    }
    assign_hypotheses(belief, samples);
    // Sample-major steps: `steps[j * T + t]` is step t of sample j as its
    // index in the likelihood pass's buffered tables (see [`step_code`]), or
    // NO_STEP past its end (never read: that pass stops at each sample's
    // length). Cells visited at each time by some sample: only their Q is read.
    let steps = &mut scratch.steps[..steps_needed];
    steps.fill(NO_STEP);
    let mut visited = [[0u64; MAX_CELLS / 64]; MAX_HORIZON];
    let slots = step_slots(world);
    sampling_pass(
        world,
        belief,
        beta,
        scratch.lanes,
        samples,
        rng,
        |j, _, t, s, a, _| {
            if let Some(x) = steps.get_mut(j * horizon + t) {
                *x = step_code(world, slots, t, s, a);
            }
            let cell = s % MAX_CELLS;
            if let Some(word) = visited.get_mut(t).and_then(|v| v.get_mut(cell / 64)) {
                *word |= 1 << (cell % 64);
            }
        },
    )?;
    let steps = &scratch.steps[..steps_needed];
    likelihood_pass(world, belief, beta, scratch.lanes, samples, steps, &visited)?;
    // Per start: mean and standard error of the KL terms.
    samples.sort_unstable_by_key(|s| s.slot);
    let results = &mut scratch.results[..starts.len()];
    let mut k0 = 0usize;
    for (j, r) in results.iter_mut().enumerate() {
        let (mut sum, mut sum2, mut count) = (0.0f64, 0.0f64, 0usize);
        for smp in samples.iter().skip(k0).take_while(|s| s.slot as usize == j) {
            let kl = sample_kl(smp, belief.total);
            sum += kl;
            sum2 += kl * kl;
            count += 1;
        }
        k0 += count;
        let n = count.max(1) as f64;
        let mean = sum / n;
        let se = if count > 1 {
            math::sqrt64(((sum2 - n * mean * mean) / (n - 1.0)).max(0.0) / n)
        } else {
            f64::INFINITY
        };
        *r = DemoEig {
            eig: mean.max(0.0) as f32,
            std_error: se as f32,
        };
    }
    Ok(())
}

/// `KL(p(.|xi) || w) = E_p[ll - ref] - log sum_i w_i exp(ll_i - ref)` with
/// the weights normalised: `total` is their sum (1 up to f32 rounding, which
/// at `beta` near 0 is as large as the KL itself and would bias it).
fn sample_kl(s: &DemoSample, total: f64) -> f64 {
    let o = &s.total;
    if s.len == 0 || o.s <= 0.0 {
        return 0.0;
    }
    (o.u / o.s - f64::from(o.mx) - math::ln64(o.s) + math::ln64(total)).max(0.0)
}

/// A block's contribution is skipped for a sample when it lies this many nats
/// below the running maximum of its chunk (its weight would be below `e^-40`
/// of the largest one, under the f64 rounding of the sums).
const KL_SKIP: f32 = 40.0;

/// The step table's entry past a sample's end (out of range of the tables).
const NO_STEP: u16 = u16::MAX;

/// `Q_t - V_t` tables (4 S lanes each) the likelihood pass buffers before it
/// adds them to the samples: as many as fit in the value table's and the `Q`
/// cache's lanes, `(T + 4) S`.
fn step_slots(world: &World) -> usize {
    ((world.horizon() + ACTIONS) / ACTIONS).max(1)
}

/// A step in the step table: its index in the buffered tables, `slot(t) 4 S
/// + 4 s + a`, where time `t`'s table is slot `(T - 1 - t) mod slots` (the
/// pass fills the slots from `T - 1` down). At most `(T + 4) S` lanes,
/// below `u16::MAX` for `T <= 64`, `S <= 256`.
fn step_code(world: &World, slots: usize, t: usize, s: usize, a: usize) -> u16 {
    let slot = (world.horizon().saturating_sub(1 + t)) % slots.max(1);
    (slot * ACTIONS * world.cells() + (s % MAX_CELLS) * ACTIONS + (a & 3)) as u16
}

/// Hypothesis blocks per chunk of the likelihood pass. Each chunk keeps its
/// own online-softmax state per sample, merged into the total in chunk
/// order; the chunks are fixed by the belief alone, so the result is the
/// same bit for bit whether they run on one thread or several.
const CHUNK_BLOCKS: usize = 16;

/// Cells that some sample occupies at each time.
type Visited = [[u64; MAX_CELLS / 64]; MAX_HORIZON];

/// Slices of the likelihood pass's lanes.
struct LikLanes<'l> {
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
fn split_lanes(lanes: &mut [Lanes], n: usize) -> Result<(&mut [Lanes], &mut [Lanes]), Error> {
    let got = lanes.len();
    lanes.split_at_mut_checked(n).ok_or(Error::BufferTooSmall {
        buffer: "lanes",
        needed: n,
        got,
    })
}

/// The likelihood pass's part of the lanes.
fn likelihood_lanes<'l>(world: &World, lanes: &'l mut [Lanes]) -> Result<LikLanes<'l>, Error> {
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
fn likelihood_pass(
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

/// The demonstration EIG's likelihood pass on several threads: contiguous
/// runs of the fixed chunks of blocks per thread, each thread with its own
/// lanes and copy of the samples; the per-chunk states are merged into the
/// samples' totals in chunk order, as the serial pass does. Returns `None`
/// (and does nothing) when one thread would do.
#[cfg(feature = "std")]
fn demo_likelihood_threaded(
    world: &World,
    blocks: &[HypBlock],
    beta: f32,
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &[[u64; MAX_CELLS / 64]; MAX_HORIZON],
) -> Option<Result<(), Error>> {
    use std::vec::Vec;
    let chunks = blocks.len().div_ceil(CHUNK_BLOCKS);
    let n_threads = crate::parallel::threads().min(chunks);
    if n_threads <= 1 {
        return None;
    }
    let shared: &[DemoSample] = samples;
    let results = crate::parallel::map_ranges(chunks, chunks.div_ceil(n_threads), |range| {
        let mut lanes: Vec<Lanes> = std::vec![[0.0; LANES]; demo_lanes_len(world)];
        let mut mine = shared.to_vec();
        let mut out = Vec::new();
        for c in range {
            let mut states = Vec::new();
            demo_chunk_states(
                world,
                blocks,
                c,
                beta,
                &mut lanes,
                &mut mine,
                steps,
                visited,
                &mut states,
            )?;
            out.push(states);
        }
        Ok::<_, Error>(out)
    });
    for r in results {
        match r {
            Some(Ok(states)) => {
                for st in &states {
                    demo_merge(samples, st);
                }
            }
            Some(Err(e)) => return Some(Err(e)),
            None => {
                return Some(Err(Error::Parameter {
                    what: "a helper thread panicked",
                }))
            }
        }
    }
    Some(Ok(()))
}

/// Run chunk `c` of the blocks into `samples[..].chunk` and return those
/// states (a thread's share of [`likelihood_pass`]).
#[cfg(feature = "std")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn demo_chunk_states(
    world: &World,
    blocks: &[HypBlock],
    c: usize,
    beta: f32,
    lanes: &mut [Lanes],
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &Visited,
    out: &mut std::vec::Vec<Online>,
) -> Result<(), Error> {
    let mut lanes = likelihood_lanes(world, lanes)?;
    let chunk = blocks.chunks(CHUNK_BLOCKS).nth(c).unwrap_or_default();
    likelihood_chunk(world, chunk, beta, &mut lanes, samples, steps, visited)?;
    out.clear();
    out.extend(samples.iter().map(|s| s.chunk));
    Ok(())
}

/// Merge per-chunk states (in chunk order) into the samples' totals.
#[cfg(feature = "std")]
pub(crate) fn demo_merge(samples: &mut [DemoSample], states: &[Online]) {
    for (smp, c) in samples.iter_mut().zip(states) {
        smp.total.merge(c);
    }
}

/// The blocks of one chunk into `samples[..].chunk`. A sample's
/// log-likelihood needs no exponential: `log pi_t(a|s) = beta (Q_t(s,a) -
/// V_t(s))` (and `-ln 4` where `beta = 0`). The visitor at `t` sees
/// `V_{t+1}`; with the copy of `V_{t+2}` kept from the visit before, it forms
/// time `t + 1`'s terms (see [`step_terms`]); time 0's come after the pass,
/// from `V_0` in the workspace. Then each sample's online softmax takes in
/// the block.
#[allow(clippy::too_many_arguments)]
fn likelihood_chunk(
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

// ---------------------------------------------------------------------------
// Candidates
// ---------------------------------------------------------------------------

/// Fill `out` with trajectories sampled from the soft policies (rationality
/// `beta_gen`) of hypotheses drawn from the belief, from `start` or, when
/// `None`, from a uniformly drawn non-goal cell each (in a world of one
/// cell, the goal: trajectories of no transitions). Uses the first
/// `out.len()` samples of `scratch` and its lanes.
pub fn generate_trajectories(
    world: &World,
    belief: &Belief<'_>,
    beta_gen: f32,
    start: Option<usize>,
    scratch: &mut DemoScratch<'_>,
    rng: &mut dyn RngCore,
    out: &mut [Trajectory],
) -> Result<(), Error> {
    check_beta(beta_gen)?;
    if let Some(s) = start {
        if s >= world.cells() {
            return Err(Error::StartOutOfRange { cell: s });
        }
    }
    let k = out.len();
    if k > u16::MAX as usize {
        return Err(Error::Capacity {
            max: u16::MAX as usize,
        });
    }
    scratch.check(world, k)?;
    let samples = &mut scratch.samples[..k];
    for (j, smp) in samples.iter_mut().enumerate() {
        *smp = DemoSample::EMPTY;
        smp.slot = j as u16;
        smp.cell = match start {
            Some(s) => s as u16,
            None => random_non_goal(world, rng) as u16,
        };
        smp.key = uniform64(rng);
    }
    assign_hypotheses(belief, samples);
    for smp in samples.iter() {
        if let Some(o) = out.get_mut(smp.slot as usize) {
            *o = Trajectory::at(smp.cell);
        }
    }
    sampling_pass(
        world,
        belief,
        beta_gen,
        scratch.lanes,
        samples,
        rng,
        |_, slot, _, _, a, next| {
            if let Some(o) = out.get_mut(slot) {
                let _ = o.push(a as u8, next as u16);
            }
        },
    )
}

fn random_non_goal(world: &World, rng: &mut dyn RngCore) -> usize {
    let cells = world.cells();
    if cells <= 1 {
        return 0;
    }
    // Uniform over the cells other than the goal.
    let r = (uniform64(rng) * (cells - 1) as f64) as usize;
    let r = r.min(cells - 2);
    if r >= world.goal() {
        r + 1
    } else {
        r
    }
}

/// Pairs `(0,1), (2,3), ...` of `k` trajectories into `out`; returns the count.
pub fn consecutive_pairs(k: usize, out: &mut [[u16; 2]]) -> usize {
    let mut n = 0;
    for (o, i) in out.iter_mut().zip((0..k.saturating_sub(1)).step_by(2)) {
        *o = [i as u16, (i + 1) as u16];
        n += 1;
    }
    n
}

/// All pairs `i < j` of `k` trajectories into `out` (as many as fit);
/// returns the count.
pub fn all_pairs(k: usize, out: &mut [[u16; 2]]) -> usize {
    let mut it = out.iter_mut();
    let mut n = 0;
    for i in 0..k {
        for j in i + 1..k {
            match it.next() {
                Some(o) => {
                    *o = [i as u16, j as u16];
                    n += 1;
                }
                None => return n,
            }
        }
    }
    n
}

// ---------------------------------------------------------------------------
// Selector
// ---------------------------------------------------------------------------

/// The candidate designs of one feedback type.
#[derive(Clone, Copy, Debug)]
pub enum Candidates<'a> {
    /// Demonstrations from these start states, `samples` Monte Carlo draws
    /// each ([`DEFAULT_SAMPLES`] is the spec's default).
    Demonstrations {
        /// Start cells.
        starts: &'a [u16],
        /// Samples per start state (`M`).
        samples: usize,
    },
    /// Comparisons of pairs of trajectories of a pool.
    Comparisons {
        /// The trajectories.
        pool: &'a [Trajectory],
        /// Index pairs into `pool`.
        pairs: &'a [[u16; 2]],
    },
    /// E-stops of robot trajectories.
    EStops {
        /// The trajectories.
        trajs: &'a [Trajectory],
    },
    /// General choices among option sets.
    Choices {
        /// The option sets.
        sets: &'a [&'a [Features]],
    },
}

impl<'a> Candidates<'a> {
    /// The feedback type of these designs.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Candidates::Demonstrations { .. } => FeedbackType::Demonstration,
            Candidates::Comparisons { .. } => FeedbackType::Comparison,
            Candidates::EStops { .. } => FeedbackType::EStop,
            Candidates::Choices { .. } => FeedbackType::Choice,
        }
    }

    /// Number of designs.
    pub fn len(&self) -> usize {
        match self {
            Candidates::Demonstrations { starts, .. } => starts.len(),
            Candidates::Comparisons { pairs, .. } => pairs.len(),
            Candidates::EStops { trajs } => trajs.len(),
            Candidates::Choices { sets } => sets.len(),
        }
    }

    /// True when there is no design.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Design `index` as a question to ask.
    pub fn query(&self, index: usize) -> Option<Query<'a>> {
        match *self {
            Candidates::Demonstrations { starts, .. } => starts
                .get(index)
                .map(|&s| Query::Demonstration { start: s as usize }),
            Candidates::Comparisons { pool, pairs } => {
                let p = pairs.get(index)?;
                Some(Query::Comparison {
                    a: pool.get(p[0] as usize)?,
                    b: pool.get(p[1] as usize)?,
                })
            }
            Candidates::EStops { trajs } => trajs.get(index).map(|t| Query::EStop { traj: t }),
            Candidates::Choices { sets } => sets.get(index).map(|o| Query::Choice { options: o }),
        }
    }

    fn check(&self, world: &World) -> Result<(), Error> {
        match *self {
            Candidates::Demonstrations { starts, samples } => {
                if samples == 0 {
                    return Err(Error::Parameter {
                        what: "samples must be at least 1",
                    });
                }
                if starts.len() > u16::MAX as usize {
                    return Err(Error::Parameter {
                        what: "starts must hold at most 65535 start cells",
                    });
                }
                for &s in starts {
                    if s as usize >= world.cells() {
                        return Err(Error::StartOutOfRange { cell: s as usize });
                    }
                }
                Ok(())
            }
            Candidates::Comparisons { pool, pairs } => check_pairs(world, pool, pairs),
            Candidates::EStops { trajs } => {
                for t in trajs {
                    world.check(t)?;
                }
                Ok(())
            }
            Candidates::Choices { sets } => {
                for o in sets {
                    check_options(o)?;
                }
                Ok(())
            }
        }
    }
}

/// The designs of one type offered to the selector, and what asking one costs
/// (seconds or effort of the person; EIG per unit cost is maximised).
#[derive(Clone, Copy, Debug)]
pub struct Offer<'a> {
    /// The designs.
    pub candidates: Candidates<'a>,
    /// Cost of one question, `> 0` (default 1).
    pub cost: f32,
}

impl<'a> Offer<'a> {
    /// An offer of unit cost.
    pub fn new(candidates: Candidates<'a>) -> Self {
        Offer {
            candidates,
            cost: 1.0,
        }
    }
}

/// The best design of one feedback type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Best {
    /// Index of the offer.
    pub offer: usize,
    /// Index of the design within the offer.
    pub index: usize,
    /// Its EIG, nats.
    pub eig: f32,
}

/// What the selector chose, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selection {
    /// Feedback type of the chosen design.
    pub kind: FeedbackType,
    /// Index of the offer it came from.
    pub offer: usize,
    /// Index of the design within the offer.
    pub index: usize,
    /// Its EIG, nats.
    pub eig: f32,
    /// Its EIG divided by the offer's cost (what was maximised, compared in
    /// f64: this f32 may be +inf for a tiny cost).
    pub score: f32,
    /// Each type's best design by EIG (`None` when the type was not offered).
    pub best: [Option<Best>; FeedbackType::COUNT],
}

impl Selection {
    /// The chosen design as a question, from the offers it was chosen among.
    pub fn query<'a>(&self, offers: &[Offer<'a>]) -> Option<Query<'a>> {
        offers.get(self.offer)?.candidates.query(self.index)
    }
}

/// Choose the design of largest EIG per unit cost among all offers (§9),
/// with rationality `betas[type]` for each type (times the belief's
/// per-hypothesis betas). Ties go to the earlier offer and design.
/// Demonstration offers need `scratch`; its `results` then hold the last
/// demonstration offer's estimates. Deterministic for a seeded `rng`.
pub fn select(
    world: &World,
    belief: &Belief<'_>,
    betas: &[f32; FeedbackType::COUNT],
    offers: &[Offer<'_>],
    mut scratch: Option<&mut DemoScratch<'_>>,
    rng: &mut dyn RngCore,
) -> Result<Selection, Error> {
    for &b in betas {
        check_beta(b)?;
    }
    for o in offers {
        if !(o.cost.is_finite() && o.cost > 0.0) {
            return Err(Error::Parameter {
                what: "cost must be finite and > 0",
            });
        }
        o.candidates.check(world)?;
        if let Candidates::Demonstrations { starts, samples } = o.candidates {
            let k = starts.len().checked_mul(samples).ok_or(OVERFLOW)?;
            let s = scratch.as_deref().ok_or(Error::BufferTooSmall {
                buffer: "scratch",
                needed: k,
                got: 0,
            })?;
            s.check(world, k)?;
            if s.steps.len() < k * world.horizon() {
                return Err(Error::BufferTooSmall {
                    buffer: "scratch.steps",
                    needed: k * world.horizon(),
                    got: s.steps.len(),
                });
            }
            if s.results.len() < starts.len() {
                return Err(Error::BufferTooSmall {
                    buffer: "scratch.results",
                    needed: starts.len(),
                    got: s.results.len(),
                });
            }
        }
    }
    let mut best: [Option<Best>; FeedbackType::COUNT] = [None; FeedbackType::COUNT];
    let mut chosen: Option<Selection> = None;
    // EIG per unit cost compared in f64: in f32 a tiny positive cost makes
    // every design of its type +inf, all tied, and the first would win.
    let mut chosen_score = f64::NEG_INFINITY;
    for (oi, o) in offers.iter().enumerate() {
        let kind = o.candidates.kind();
        let beta = betas.get(kind.index()).copied().unwrap_or(1.0);
        let mut consider = |index: usize, eig: f32| {
            let slot = &mut best[kind.index() & 3];
            if slot.is_none_or(|b| eig > b.eig) {
                *slot = Some(Best {
                    offer: oi,
                    index,
                    eig,
                });
            }
            let score = f64::from(eig) / f64::from(o.cost);
            if chosen.is_none() || score > chosen_score {
                chosen_score = score;
                chosen = Some(Selection {
                    kind,
                    offer: oi,
                    index,
                    eig,
                    score: eig / o.cost,
                    best: [None; FeedbackType::COUNT],
                });
            }
        };
        match o.candidates {
            Candidates::Demonstrations { starts, samples } => {
                if starts.is_empty() {
                    continue;
                }
                if let Some(s) = scratch.as_deref_mut() {
                    eig_demonstrations(world, belief, beta, starts, samples, s, rng)?;
                    for (j, r) in s.results.iter().take(starts.len()).enumerate() {
                        consider(j, r.eig);
                    }
                }
            }
            Candidates::Comparisons { pool, pairs } => {
                for (j, p) in pairs.iter().enumerate() {
                    if let (Some(a), Some(b)) = (pool.get(p[0] as usize), pool.get(p[1] as usize)) {
                        consider(j, comparison_eig(world, belief, beta, a, b));
                    }
                }
            }
            Candidates::EStops { trajs } => {
                for (j, t) in trajs.iter().enumerate() {
                    consider(j, estop_kernel(world, belief, beta, t));
                }
            }
            Candidates::Choices { sets } => {
                for (j, opts) in sets.iter().enumerate() {
                    consider(j, choice_kernel(belief, beta, opts, world.goal_reward()));
                }
            }
        }
    }
    let mut sel = chosen.ok_or(Error::NoCandidates)?;
    sel.best = best;
    Ok(sel)
}

// ---------------------------------------------------------------------------
// Asking: queries, answers, respondents
// ---------------------------------------------------------------------------

/// Whoever answers the questions: a person behind a callback, or a simulated human.
pub trait Respondent {
    /// Answer one question.
    fn answer(&mut self, world: &World, query: &Query<'_>) -> Result<Answer, Error>;
}

impl<F> Respondent for F
where
    F: FnMut(&World, &Query<'_>) -> Result<Answer, Error>,
{
    fn answer(&mut self, world: &World, query: &Query<'_>) -> Result<Answer, Error> {
        self(world, query)
    }
}

// ---------------------------------------------------------------------------
// The loop
// ---------------------------------------------------------------------------

/// Caller storage of one round: the belief's blocks and the demonstration
/// scratch (whose lanes also serve as the planning workspace of the update).
#[derive(Debug)]
pub struct RoundScratch<'a> {
    /// At least [`blocks_needed`]`(N)` blocks.
    pub blocks: &'a mut [HypBlock],
    /// Demonstration storage (its lanes: at least [`demo_lanes_len`]).
    pub demo: DemoScratch<'a>,
}

/// One completed round.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Round {
    /// What was asked, and each type's best EIG.
    pub selection: Selection,
    /// What the person answered.
    pub answer: Answer,
}

/// Select → ask → update for a fixed number of rounds, one round per call
/// to [`ActiveLearner::round`] (so that a firmware loop can interleave it
/// with other work). Queries are scored with `select_betas` and answers are
/// folded into the posterior with `infer_betas` (usually the same: the
/// fitted betas of each type).
#[derive(Clone, Copy, Debug)]
pub struct ActiveLearner {
    select_betas: [f32; FeedbackType::COUNT],
    infer_betas: [f32; FeedbackType::COUNT],
    rounds: usize,
    done: usize,
    rng: SplitMix64,
}

impl ActiveLearner {
    /// A learner for `rounds` questions, deterministic for `seed`.
    pub fn new(
        rounds: usize,
        select_betas: [f32; FeedbackType::COUNT],
        infer_betas: [f32; FeedbackType::COUNT],
        seed: u64,
    ) -> Result<Self, Error> {
        for &b in select_betas.iter().chain(&infer_betas) {
            check_beta(b)?;
        }
        Ok(ActiveLearner {
            select_betas,
            infer_betas,
            rounds,
            done: 0,
            rng: SplitMix64::new(seed),
        })
    }

    /// Rounds still to run.
    pub fn remaining(&self) -> usize {
        self.rounds - self.done
    }

    /// Run one round: choose among `offers` under the posterior, ask, update
    /// the posterior. `Ok(None)` once every round has run. On error the
    /// posterior and the learner's generator are unchanged and the round is
    /// not counted.
    pub fn round(
        &mut self,
        world: &World,
        posterior: &mut Posterior<'_>,
        offers: &[Offer<'_>],
        scratch: &mut RoundScratch<'_>,
        respondent: &mut dyn Respondent,
    ) -> Result<Option<Round>, Error> {
        if self.done >= self.rounds {
            return Ok(None);
        }
        // So that a retry asks what a run without the failure would have asked.
        let rng = self.rng;
        let result = self.try_round(world, posterior, offers, scratch, respondent);
        if result.is_err() {
            self.rng = rng;
        }
        result
    }

    fn try_round(
        &mut self,
        world: &World,
        posterior: &mut Posterior<'_>,
        offers: &[Offer<'_>],
        scratch: &mut RoundScratch<'_>,
        respondent: &mut dyn Respondent,
    ) -> Result<Option<Round>, Error> {
        let selection = {
            let belief = Belief::rewards(
                posterior.hypotheses(),
                posterior.log_weights(),
                scratch.blocks,
            )?;
            select(
                world,
                &belief,
                &self.select_betas,
                offers,
                Some(&mut scratch.demo),
                &mut self.rng,
            )?
        };
        let query = selection.query(offers).ok_or(Error::NoCandidates)?;
        let answer = respondent.answer(world, &query)?;
        let mut demo = [Trajectory::at(0)];
        let obs = answer.observation(&query, &mut demo)?;
        let beta = self
            .infer_betas
            .get(query.kind().index())
            .copied()
            .unwrap_or(1.0);
        posterior.update(world, beta, &obs, scratch.demo.lanes)?;
        self.done += 1;
        Ok(Some(Round { selection, answer }))
    }
}

// ---------------------------------------------------------------------------
// Active calibration (§9b): a grid posterior over beta with a known reward
// ---------------------------------------------------------------------------

/// Smallest beta of the default grid (§7b).
pub const BETA_MIN: f32 = 1.0e-3;
/// Largest beta of the default grid (§7b).
pub const BETA_MAX: f32 = 1.0e3;
/// Points of the default grid (§7b).
pub const BETA_GRID_POINTS: usize = 61;
/// Standard deviation of the default prior on `ln beta` (§7b), mean `ln 1`.
pub const BETA_PRIOR_SD: f32 = 2.0;

/// `out.len() >= 2` log-spaced betas over `[BETA_MIN, BETA_MAX]`.
pub fn beta_grid(out: &mut [f32]) -> Result<(), Error> {
    let n = out.len();
    if !(2..=MAX_HYPOTHESES).contains(&n) {
        return Err(Error::HypothesisCount { count: n });
    }
    let (lo, hi) = (
        math::ln64(f64::from(BETA_MIN)),
        math::ln64(f64::from(BETA_MAX)),
    );
    for (i, b) in out.iter_mut().enumerate() {
        *b = math::exp64(lo + (hi - lo) * i as f64 / (n - 1) as f64) as f32;
    }
    Ok(())
}

/// Normalised log-prior of a grid: normal on `ln beta` with mean 0 and
/// standard deviation `sd`.
pub fn beta_log_prior(grid: &[f32], sd: f32, out: &mut [f32]) -> Result<(), Error> {
    if out.len() != grid.len() {
        return Err(Error::LengthMismatch {
            expected: grid.len(),
            got: out.len(),
        });
    }
    if !(sd.is_finite() && sd > 0.0) {
        return Err(Error::Parameter {
            what: "sd must be finite and > 0",
        });
    }
    if grid.iter().any(|&b| !(b.is_finite() && b > 0.0)) {
        return Err(Error::Parameter {
            what: "every grid point must be finite and > 0",
        });
    }
    for (o, &b) in out.iter_mut().zip(grid) {
        let z = math::ln(b) / sd;
        *o = -0.5 * z * z;
    }
    crate::posterior::normalise(out);
    Ok(())
}

/// Add the log-likelihood of a calibration observation of reward `theta` to
/// every grid point and renormalise. `ws` is a planning workspace (only
/// demonstrations use it). On error nothing has changed.
pub fn beta_grid_update(
    world: &World,
    theta: Vec4,
    grid: &[f32],
    logp: &mut [f32],
    obs: &Observation<'_>,
    ws: &mut [Lanes],
) -> Result<(), Error> {
    if logp.len() != grid.len() {
        return Err(Error::LengthMismatch {
            expected: grid.len(),
            got: logp.len(),
        });
    }
    for &b in grid {
        check_beta(b)?;
    }
    if !theta.is_finite() {
        return Err(Error::NotFinite);
    }
    obs.check(world)?;
    // Every grid point's scale before any is added to (what
    // `add_log_likelihoods` would reject at one of them, midway).
    for &b in grid {
        feedback::check_scale(world, &[theta], b, obs)?;
    }
    if let Observation::Demonstrations(demos) = *obs {
        let needed = plan::workspace_len(world);
        if ws.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "ws",
                needed,
                got: ws.len(),
            });
        }
        for (betas, out) in grid.chunks(LANES).zip(logp.chunks_mut(LANES)) {
            let params = LaneParams::new(&[theta; LANES][..betas.len()], betas)?;
            let ll = feedback::demonstrations_lanes(world, &params, &PlanSpec::UNBIASED, demos, ws);
            for (o, v) in out.iter_mut().zip(ll) {
                *o += v;
            }
        }
    } else {
        for (&b, o) in grid.iter().zip(logp.iter_mut()) {
            let mut v = [0.0f32];
            feedback::add_log_likelihoods(world, &[theta], b, obs, ws, &mut v)?;
            *o += v[0];
        }
    }
    crate::posterior::normalise(logp);
    Ok(())
}

/// Quantile `q` of a grid posterior over beta (§7b): each point's mass spread
/// uniformly in `ln beta` over its cell (edges halfway between neighbours, the
/// outer cells half a step beyond the ends), clipped to the grid's ends. The
/// grid must be ascending ([`Error::Parameter`] otherwise); `logp` need not
/// be normalised, but needs a finite maximum and no NaN
/// ([`Error::NotFinite`]).
pub fn beta_grid_quantile(grid: &[f32], logp: &[f32], q: f32) -> Result<f32, Error> {
    let n = grid.len();
    if n == 0 || logp.len() != n {
        return Err(Error::LengthMismatch {
            expected: n,
            got: logp.len(),
        });
    }
    if !(0.0..=1.0).contains(&q) {
        return Err(Error::Parameter {
            what: "q must be in [0, 1]",
        });
    }
    if grid.iter().any(|&b| !(b.is_finite() && b > 0.0)) || grid.windows(2).any(|p| p[0] > p[1]) {
        return Err(Error::Parameter {
            what: "the grid must be ascending, finite and > 0",
        });
    }
    let x = |i: usize| math::ln64(f64::from(grid.get(i).copied().unwrap_or(1.0)));
    if n == 1 {
        return Ok(grid.first().copied().unwrap_or(1.0));
    }
    // Shifted by the largest log-probability, so that log-probabilities
    // that are not normalised (all near -800, say) do not underflow to 0.
    let top = logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !top.is_finite() || logp.iter().any(|l| l.is_nan()) {
        return Err(Error::NotFinite);
    }
    let top = f64::from(top);
    let total: f64 = logp.iter().map(|&l| math::exp64(f64::from(l) - top)).sum();
    let target = f64::from(q) * total;
    let mut cum = 0.0f64;
    for i in 0..n {
        let lo = if i == 0 {
            x(0) - 0.5 * (x(1) - x(0))
        } else {
            0.5 * (x(i - 1) + x(i))
        };
        let hi = if i + 1 == n {
            x(n - 1) + 0.5 * (x(n - 1) - x(n - 2))
        } else {
            0.5 * (x(i) + x(i + 1))
        };
        let p = math::exp64(f64::from(logp.get(i).copied().unwrap_or(f32::NEG_INFINITY)) - top);
        if cum + p >= target && p > 0.0 {
            let v = lo + (hi - lo) * ((target - cum) / p).clamp(0.0, 1.0);
            // max/min, not clamp, which asserts its bounds' order (a panic
            // path, should the grid check above ever be weakened).
            #[allow(clippy::manual_clamp)]
            let v = v.max(x(0)).min(x(n - 1));
            return Ok(math::exp64(v) as f32);
        }
        cum += p;
    }
    Ok(grid.last().copied().unwrap_or(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A paper world, 203 hypotheses with uneven weights (a padded last
    /// block, odd block count), and full-length trajectories.
    fn kernel_case() -> (
        World,
        std::vec::Vec<Vec4>,
        std::vec::Vec<f32>,
        std::vec::Vec<Trajectory>,
    ) {
        let mut colours = [0u8; 100];
        crate::world::random_colours(9, &mut colours);
        let world = World::paper(&colours);
        let n = 203;
        let mut thetas = std::vec![Vec4::ZERO; n];
        crate::posterior::super_fibonacci(&mut thetas);
        let logw: std::vec::Vec<f32> = (0..n).map(|i| -0.05 * (i % 23) as f32).collect();
        let mut rng = SplitMix64::new(5);
        let trajs = (0..6)
            .map(|k| {
                let mut t = Trajectory::at((k * 7) as u16);
                let mut s = k * 7;
                while t.len() < world.horizon() && s != world.goal() {
                    let a = (rng.next_u32() % 4) as usize;
                    s = world.moves(s)[a];
                    t.push(a as u8, s as u16).unwrap();
                }
                t
            })
            .collect();
        (world, thetas, logw, trajs)
    }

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

    #[test]
    fn pair_helpers_enumerate_the_expected_pairs_and_stop_when_full() {
        let mut out = [[0u16; 2]; 10];
        assert_eq!(consecutive_pairs(5, &mut out), 2);
        assert_eq!(&out[..2], &[[0, 1], [2, 3]]);
        assert_eq!(all_pairs(4, &mut out), 6);
        assert_eq!(&out[..6], &[[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]);
        let mut small = [[0u16; 2]; 2];
        assert_eq!(all_pairs(4, &mut small), 2);
    }

    #[test]
    fn hypotheses_are_drawn_with_their_weights() {
        let thetas = [Vec4::X, Vec4::Y, Vec4::Z, Vec4::W, Vec4::ONE];
        let w = [0.1f32, 0.0, 0.5, 0.15, 0.25];
        let logw = w.map(|x| {
            if x > 0.0 {
                math::ln(x)
            } else {
                f32::NEG_INFINITY
            }
        });
        let mut storage = [HypBlock::EMPTY; 1];
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        let mut rng = SplitMix64::new(3);
        let mut samples = [DemoSample::EMPTY; 4000];
        for s in samples.iter_mut() {
            s.key = uniform64(&mut rng);
        }
        assign_hypotheses(&belief, &mut samples);
        let mut counts = [0usize; 5];
        for s in &samples {
            counts[s.hyp as usize] += 1;
        }
        assert_eq!(counts[1], 0);
        for (c, p) in counts.iter().zip(w) {
            let p = f64::from(p);
            let sd = (p * (1.0 - p) / 4000.0).sqrt();
            assert!((*c as f64 / 4000.0 - p).abs() <= 5.0 * sd + 1e-12);
        }
        assert!(samples.windows(2).all(|p| p[0].hyp <= p[1].hyp));
    }

    #[test]
    fn random_starts_are_uniform_over_the_cells_other_than_the_goal() {
        let colours = [0u8; 100];
        let mut world = World::paper(&colours);
        let mut rng = SplitMix64::new(5);
        let mut counts = [0usize; 100];
        for _ in 0..99_000 {
            counts[random_non_goal(&world, &mut rng)] += 1;
        }
        assert_eq!(counts[99], 0);
        assert!(counts[..99].iter().all(|&c| (800..1200).contains(&c)));
        world = World::new(&crate::world::WorldConfig {
            width: 3,
            height: 1,
            colours: &[0, 0, 0],
            goal: 0,
            eps: 0.0,
            horizon: 2,
            goal_reward: 0.0,
        })
        .unwrap();
        assert!((0..100).all(|_| random_non_goal(&world, &mut rng) != 0));
    }

    #[test]
    fn belief_normalises_weights_and_rejects_bad_log_weights() {
        let thetas = [Vec4::X, Vec4::Y, Vec4::Z];
        let mut storage = [HypBlock::EMPTY; 1];
        let b = Belief::rewards(&thetas, &[0.0, 1.0, 2.0], &mut storage).unwrap();
        let total: f32 = (0..3).map(|i| b.weight(i)).sum();
        assert!((total - 1.0).abs() < 1e-6);
        assert_eq!(b.hypothesis(1), (Vec4::Y, 1.0));
        assert_eq!(b.weight(3), 0.0);
        let mut storage = [HypBlock::EMPTY; 1];
        assert_eq!(
            Belief::rewards(&thetas, &[0.0, f32::NAN, 0.0], &mut storage).err(),
            Some(Error::NotFinite)
        );
        assert_eq!(
            Belief::rewards(&thetas, &[f32::NEG_INFINITY; 3], &mut storage).err(),
            Some(Error::NotFinite)
        );
        let mut none: [HypBlock; 0] = [];
        assert!(matches!(
            Belief::rewards(&thetas, &[0.0; 3], &mut none),
            Err(Error::BufferTooSmall { .. })
        ));
        assert_eq!(
            Belief::betas(Vec4::X, &[1.0, -1.0], &[0.0, 0.0], &mut storage).err(),
            Some(Error::Beta)
        );
    }
}

#[cfg(all(test, feature = "std"))]
mod threaded_tests {
    use super::*;
    use crate::parallel::set_threads;
    use crate::parallel::tests::hold_thread_count;
    use crate::posterior::super_fibonacci;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;

    #[test]
    fn threaded_demonstration_eig_equals_the_serial_one_bit_for_bit() {
        let _held = hold_thread_count();
        use crate::active::{
            blocks_needed, demo_lanes_len, eig_demonstrations, Belief, DemoEig, DemoScratch,
        };
        let mut colours = [0u8; 100];
        random_colours(5, &mut colours);
        let world = World::paper(&colours);
        // 41 blocks: three chunks, the last one short.
        let n = 321;
        let mut thetas = std::vec![Vec4::ZERO; n];
        super_fibonacci(&mut thetas);
        let logw: std::vec::Vec<f32> = (0..n).map(|i| -0.01 * (i % 17) as f32).collect();
        let mut storage = std::vec![HypBlock::EMPTY; blocks_needed(n)];
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        let starts = [0u16, 17, 45, 98];
        let m = 6;
        let k = starts.len() * m;
        let run = |threads: usize| {
            set_threads(threads);
            let mut lanes = std::vec![[0.0f32; LANES]; demo_lanes_len(&world)];
            let mut samples = std::vec![DemoSample::EMPTY; k];
            let mut steps = std::vec![0u16; k * world.horizon()];
            let mut results = std::vec![DemoEig::default(); starts.len()];
            let mut scratch = DemoScratch {
                lanes: &mut lanes,
                samples: &mut samples,
                steps: &mut steps,
                results: &mut results,
            };
            let mut rng = SplitMix64::new(99);
            eig_demonstrations(&world, &belief, 1.3, &starts, m, &mut scratch, &mut rng).unwrap();
            results
        };
        let serial = run(1);
        assert!(serial.iter().take(3).all(|r| r.eig > 0.0), "{serial:?}");
        for n in [2, 3, 5] {
            let par = run(n);
            for (a, b) in serial.iter().zip(&par) {
                assert_eq!(a.eig.to_bits(), b.eig.to_bits(), "{n} threads");
                assert_eq!(a.std_error.to_bits(), b.std_error.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }
}
