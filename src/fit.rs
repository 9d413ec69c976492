//! Fitting each feedback type's rationality `beta` (MODEL.md §7).
//!
//! - [`fit_mle`]: maximum likelihood from calibration feedback (§7a), with the
//!   61-point scan, golden-section refinement and bound rule of the spec;
//! - [`fit_bayes`]: the grid posterior with a normal prior on `log beta`
//!   (§7b), summarised by quantiles of its piecewise-linear CDF;
//! - [`MarginalLearner`]: no calibration at all (§7c): per type an `N x B`
//!   table of summed log-likelihoods, and the reward posterior with each
//!   type's beta marginalised exactly.
//!
//! Calibration observations are owned, `Copy` records ([`CalibrationObservation`]):
//! the caller keeps them in any slice. Demonstrations evaluate up to [`LANES`]
//! beta values in one backward pass (beta is the lane dimension), and
//! demonstrations given under the same calibration reward share that pass.

use crate::error::Error;
use crate::feedback::{self, FeedbackType, Observation, Preference};
use crate::math::{self, Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::posterior::{self, Summary};
use crate::world::{Features, Trajectory, World, MAX_HORIZON};
use glam::Vec4;

/// Number of points of the §7a scan.
pub const SCAN_POINTS: usize = 61;

/// Golden-section stopping width in `log beta`: `ln(1 + 1e-4)`.
const GOLDEN_TOL: f64 = 9.999_500_033_330_834e-5;
/// `1 / phi = (sqrt(5) - 1) / 2`.
const INV_PHI: f64 = 0.618_033_988_749_894_8;

/// Largest number of options of a calibration choice (kept small so that a
/// [`CalibrationAnswer`] stays a few hundred bytes).
pub const MAX_CALIBRATION_OPTIONS: usize = 8;

/// The interval `[beta_min, beta_max]` searched for beta.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaRange {
    min: f32,
    max: f32,
}

impl Default for BetaRange {
    fn default() -> Self {
        BetaRange::DEFAULT
    }
}

impl BetaRange {
    /// The spec's default `[0.001, 1000]`.
    pub const DEFAULT: BetaRange = BetaRange {
        min: 0.001,
        max: 1000.0,
    };

    /// A range with finite `0 < min < max`.
    pub fn new(min: f32, max: f32) -> Result<Self, Error> {
        if !(min.is_finite() && max.is_finite() && min > 0.0 && min < max) {
            return Err(Error::BetaBounds);
        }
        Ok(BetaRange { min, max })
    }

    /// `beta_min`.
    pub fn min(&self) -> f32 {
        self.min
    }

    /// `beta_max`.
    pub fn max(&self) -> f32 {
        self.max
    }

    /// `log beta` of point `k` of an `n`-point log-spaced grid over the range.
    fn log_point(&self, k: usize, n: usize) -> f64 {
        let lo = math::ln64(f64::from(self.min));
        let hi = math::ln64(f64::from(self.max));
        if k + 1 >= n {
            hi
        } else {
            lo + (hi - lo) * k as f64 / (n - 1) as f64
        }
    }
}

/// What the person answered to one calibration query, owned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalibrationAnswer {
    /// A demonstration.
    Demonstration(Trajectory),
    /// A comparison of two trajectories and the preferred one.
    Comparison {
        /// First trajectory.
        a: Trajectory,
        /// Second trajectory.
        b: Trajectory,
        /// The preferred one.
        preferred: Preference,
    },
    /// An e-stop: the robot's trajectory and the stop time `0..=L`.
    EStop {
        /// The robot's trajectory.
        traj: Trajectory,
        /// Transitions completed before the stop.
        stop: usize,
    },
    /// A general choice among up to [`MAX_CALIBRATION_OPTIONS`] options (build
    /// it with [`CalibrationAnswer::choice`]).
    Choice {
        /// The options; the first `len` are used.
        options: [Features; MAX_CALIBRATION_OPTIONS],
        /// Number of options.
        len: usize,
        /// Index of the chosen option.
        chosen: usize,
    },
}

impl CalibrationAnswer {
    /// A general choice; fails on an empty or too large set or an index out of range.
    pub fn choice(options: &[Features], chosen: usize) -> Result<Self, Error> {
        if options.is_empty() || options.len() > MAX_CALIBRATION_OPTIONS {
            return Err(Error::OptionCount {
                options: options.len(),
                max: MAX_CALIBRATION_OPTIONS,
            });
        }
        if chosen >= options.len() {
            return Err(Error::ChoiceOutOfRange {
                choice: chosen,
                options: options.len(),
            });
        }
        let mut o = [Features::ZERO; MAX_CALIBRATION_OPTIONS];
        o[..options.len()].copy_from_slice(options);
        Ok(CalibrationAnswer::Choice {
            options: o,
            len: options.len(),
            chosen,
        })
    }

    /// The feedback type of this answer.
    pub fn kind(&self) -> FeedbackType {
        match self {
            CalibrationAnswer::Demonstration(_) => FeedbackType::Demonstration,
            CalibrationAnswer::Comparison { .. } => FeedbackType::Comparison,
            CalibrationAnswer::EStop { .. } => FeedbackType::EStop,
            CalibrationAnswer::Choice { .. } => FeedbackType::Choice,
        }
    }

    /// The answer as a borrowed [`Observation`] (for the likelihoods of §5).
    pub fn as_observation(&self) -> Observation<'_> {
        match self {
            CalibrationAnswer::Demonstration(t) => {
                Observation::Demonstrations(core::slice::from_ref(t))
            }
            CalibrationAnswer::Comparison { a, b, preferred } => Observation::Comparison {
                a,
                b,
                preferred: *preferred,
            },
            CalibrationAnswer::EStop { traj, stop } => Observation::EStop { traj, stop: *stop },
            CalibrationAnswer::Choice {
                options,
                len,
                chosen,
            } => Observation::Choice {
                options: options.get(..*len).unwrap_or(&[]),
                chosen: *chosen,
            },
        }
    }
}

/// One calibration observation: the answer and the known reward `theta'` the
/// person was asked to optimise (it need not be in the hypothesis space).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationObservation {
    /// The calibration reward.
    pub reward: Vec4,
    /// What the person answered.
    pub answer: CalibrationAnswer,
}

/// Validate a calibration set: non-empty, one feedback type, finite rewards,
/// every answer possible in `world`. Returns the type.
pub fn check_calibration(
    world: &World,
    calibration: &[CalibrationObservation],
) -> Result<FeedbackType, Error> {
    let first = calibration.first().ok_or(Error::EmptyCalibration)?;
    let kind = first.answer.kind();
    for c in calibration {
        if c.answer.kind() != kind {
            return Err(Error::MixedFeedback);
        }
        if !c.reward.is_finite() {
            return Err(Error::NotFinite);
        }
        c.answer.as_observation().check(world)?;
    }
    Ok(kind)
}

/// Reject calibration whose scaled returns could overflow at a beta in
/// `[lo, hi]`: what [`crate::feedback::add_log_likelihoods`] rejects for an
/// observation ([`Error::NotFinite`], or [`Error::Beta`]). The bound grows
/// with beta (and, for demonstrations, as beta goes to 0), so the ends of the
/// range cover it.
fn check_calibration_scale(
    world: &World,
    calibration: &[CalibrationObservation],
    lo: f32,
    hi: f32,
) -> Result<(), Error> {
    for c in calibration {
        let obs = c.answer.as_observation();
        crate::feedback::check_scale(world, &[c.reward], hi, &obs)?;
        if matches!(obs, Observation::Demonstrations(_)) {
            crate::feedback::check_scale(world, &[c.reward], lo, &obs)?;
        }
    }
    Ok(())
}

fn check_workspace(world: &World, kind: FeedbackType, ws: &[Lanes]) -> Result<(), Error> {
    let needed = plan::workspace_len(world);
    if kind == FeedbackType::Demonstration && ws.len() < needed {
        return Err(Error::BufferTooSmall {
            buffer: "ws",
            needed,
            got: ws.len(),
        });
    }
    Ok(())
}

/// Comparisons whose return difference a [`Returns`] keeps; later ones are
/// recomputed per block (fixed capacity: no heap, 1 KiB on the stack).
const CACHED_COMPARISONS: usize = 256;

/// What does not depend on beta, computed once per fit: the return
/// difference `r_win - r_lose` of the first [`CACHED_COMPARISONS`]
/// calibration observations that are comparisons (by index), so that a
/// scan or golden-section step costs one log-sigmoid per comparison and
/// beta instead of two feature sums of trajectories.
struct Returns {
    diffs: [f32; CACHED_COMPARISONS],
    /// Observations `0..len` are covered (`diffs[i]` is used for comparisons).
    len: usize,
    /// Every covered observation is a comparison.
    comparisons_only: bool,
}

impl Returns {
    /// Nothing cached: every block recomputes (for one-off evaluations).
    const NONE: Returns = Returns {
        diffs: [0.0; CACHED_COMPARISONS],
        len: 0,
        comparisons_only: true,
    };

    fn new(world: &World, calibration: &[CalibrationObservation]) -> Returns {
        let mut r = Returns::NONE;
        for (d, c) in r.diffs.iter_mut().zip(calibration) {
            if let CalibrationAnswer::Comparison { a, b, preferred } = &c.answer {
                *d = comparison_difference(world, c.reward, a, b, *preferred);
            } else {
                r.comparisons_only = false;
            }
            r.len += 1;
        }
        r
    }

    /// The differences of every observation of `calibration` (the set this
    /// was built from), when all of them are comparisons and all are cached.
    fn all_comparisons(&self, calibration: &[CalibrationObservation]) -> Option<&[f32]> {
        let all = calibration.len() == self.len && self.comparisons_only;
        all.then(|| self.diffs.get(..self.len)).flatten()
    }

    fn get(&self, i: usize) -> Option<f32> {
        if i < self.len {
            self.diffs.get(i).copied()
        } else {
            None
        }
    }
}

/// Comparisons per stage of [`ComparisonSum`]: independent log-sigmoids in
/// flight (one is a dependency chain of about a hundred cycles).
const COMPARISON_FIT_STAGE: usize = 16;

/// [`ComparisonSum`] out of line: its stage arrays (1 KiB in the portable
/// copy) stay off the frame of [`eval_block_with`], which is also on the
/// deepest path of a demonstration fit (a firmware's stack high-water mark).
#[inline(never)]
fn comparison_sum(diffs: &[f32], betas: &Lanes) -> [f64; LANES] {
    math::run_kernel(ComparisonSum {
        diffs,
        betas: *betas,
    })
}

/// `f(beta)` of a comparison set from its return differences: per lane
/// (one beta each) the sum over comparisons, in order, of
/// `ln sigma(beta d)` in f32 added into f64 (the same bits as
/// [`math::log_sigmoid4`] per quad).
struct ComparisonSum<'a> {
    diffs: &'a [f32],
    betas: Lanes,
}

impl math::BlockKernel for ComparisonSum<'_> {
    type Output = [f64; LANES];

    #[inline(always)]
    fn run<B: math::KernelBlock>(self) -> [f64; LANES] {
        let beta = B::load(&self.betas);
        let mut total = [0.0f64; LANES];
        let mut x = [beta; COMPARISON_FIT_STAGE];
        let mut e = [beta; COMPARISON_FIT_STAGE];
        for chunk in self.diffs.chunks(COMPARISON_FIT_STAGE) {
            for (xi, &d) in x.iter_mut().zip(chunk) {
                *xi = beta.mul(B::splat(d));
            }
            for (ei, xi) in e.iter_mut().zip(x.iter()).take(chunk.len()) {
                *ei = math::exp_neg_abs_block(*xi);
            }
            for (xi, ei) in x.iter().zip(e.iter()).take(chunk.len()) {
                let mut v = [0.0f32; LANES];
                math::log_sigmoid_tail_block(*xi, *ei).store(&mut v);
                for (t, v) in total.iter_mut().zip(v) {
                    *t += f64::from(v);
                }
            }
        }
        total
    }
}

/// `r_win - r_lose` of a comparison under the calibration reward.
fn comparison_difference(
    world: &World,
    reward: Vec4,
    a: &Trajectory,
    b: &Trajectory,
    preferred: Preference,
) -> f32 {
    let goal_reward = world.goal_reward();
    let (fa, fb) = (world.features(a, 1.0), world.features(b, 1.0));
    let (win, lose) = match preferred {
        Preference::A => (fa, fb),
        Preference::B => (fb, fa),
    };
    win.ret(reward, goal_reward) - lose.ret(reward, goal_reward)
}

/// `f(beta)` of a validated set for one block of lanes of beta values, in f64.
fn eval_block(
    world: &World,
    calibration: &[CalibrationObservation],
    betas: &Lanes,
    ws: &mut [Lanes],
    helper: &Helper<'_>,
) -> [f64; LANES] {
    eval_block_with(world, calibration, &Returns::NONE, betas, ws, helper)
}

/// [`eval_block`] with the comparisons' return differences of `cached`.
fn eval_block_with(
    world: &World,
    calibration: &[CalibrationObservation],
    cached: &Returns,
    betas: &Lanes,
    ws: &mut [Lanes],
    helper: &Helper<'_>,
) -> [f64; LANES] {
    #[cfg(not(feature = "std"))]
    let _ = helper;
    if let Some(diffs) = cached.all_comparisons(calibration) {
        // The common case of a comparison set: every difference is cached,
        // so the whole sum is one kernel on the best block type.
        return comparison_sum(diffs, betas);
    }
    let mut total = [0.0f64; LANES];
    // Comparisons: log-sigmoids summed in f32 per observation, into f64.
    let beta4 = math::load(betas);
    let goal_reward = world.goal_reward();
    #[cfg(feature = "std")]
    if let Some(pair) = helper.pair {
        // Every distinct reward's pass, shared with the helper thread; the
        // sums are added in reward order, as below without a helper. Only
        // demonstrations: a calibration set holds one feedback type
        // (`check_calibration`), and a helper exists only for demonstrations.
        let mut out = [[0.0f64; LANES]];
        pair.run(
            world,
            calibration,
            core::slice::from_ref(betas),
            ws,
            &mut out,
        );
        return out[0];
    }
    for (i, c) in calibration.iter().enumerate() {
        match &c.answer {
            CalibrationAnswer::Demonstration(_) => {
                // One backward pass per distinct reward: the first
                // observation of each reward stands for its pass.
                let r = c.reward;
                if calibration.iter().take(i).any(|e| same_reward(e.reward, r)) {
                    continue;
                }
                let acc = demo_reward_pass(world, calibration, i, betas, ws);
                for (t, a) in total.iter_mut().zip(acc) {
                    *t += f64::from(a);
                }
            }
            CalibrationAnswer::Comparison { a, b, preferred } => {
                let d = cached
                    .get(i)
                    .unwrap_or_else(|| comparison_difference(world, c.reward, a, b, *preferred));
                for (q, bq) in beta4.iter().enumerate() {
                    let v = math::log_sigmoid4(*bq * d).to_array();
                    for (t, v) in total.iter_mut().skip(4 * q).zip(v) {
                        *t += f64::from(v);
                    }
                }
            }
            CalibrationAnswer::EStop { traj, stop } => {
                let mut prefix = [Features::ZERO; MAX_HORIZON + 1];
                let n = world.prefix_features(traj, 1.0, &mut prefix).unwrap_or(0);
                let mut returns = [0.0f32; MAX_HORIZON + 1];
                for (r, p) in returns.iter_mut().zip(&prefix[..n]) {
                    *r = p.ret(c.reward, goal_reward);
                }
                for (t, &beta) in total.iter_mut().zip(betas) {
                    *t += f64::from(feedback::choice_log_prob(beta, &returns[..n], *stop));
                }
            }
            CalibrationAnswer::Choice {
                options,
                len,
                chosen,
            } => {
                let mut returns = [0.0f32; MAX_CALIBRATION_OPTIONS];
                for (r, o) in returns.iter_mut().zip(options.iter().take(*len)) {
                    *r = o.ret(c.reward, goal_reward);
                }
                let n = (*len).min(MAX_CALIBRATION_OPTIONS);
                for (t, &beta) in total.iter_mut().zip(betas) {
                    *t += f64::from(feedback::choice_log_prob(beta, &returns[..n], *chosen));
                }
            }
        }
    }
    total
}

/// [`eval_block_with`] for several blocks at once, into `out` (one per
/// block): with a helper thread, one shared batch, so that the two threads
/// meet once rather than once per block. The same values as block by block.
fn eval_blocks(
    world: &World,
    calibration: &[CalibrationObservation],
    cached: &Returns,
    betas: &[Lanes],
    ws: &mut [Lanes],
    helper: &Helper<'_>,
    out: &mut [[f64; LANES]],
) {
    #[cfg(feature = "std")]
    if let Some(pair) = helper
        .pair
        .filter(|_| cached.all_comparisons(calibration).is_none())
    {
        for (b, o) in betas
            .chunks(pair::MAX_BLOCKS)
            .zip(out.chunks_mut(pair::MAX_BLOCKS))
        {
            pair.run(world, calibration, b, ws, o);
        }
        return;
    }
    for (b, o) in betas.iter().zip(out.iter_mut()) {
        *o = eval_block_with(world, calibration, cached, b, ws, helper);
    }
}

/// Whether observation `i` is a demonstration and the first of its reward.
#[cfg(feature = "std")]
fn is_first_demo_reward(calibration: &[CalibrationObservation], i: usize) -> bool {
    let Some(c) = calibration.get(i) else {
        return false;
    };
    matches!(c.answer, CalibrationAnswer::Demonstration(_))
        && !calibration
            .iter()
            .take(i)
            .any(|e| same_reward(e.reward, c.reward))
}

/// The summed log-policies, per lane of `betas`, of every demonstration
/// under the reward of observation `i`: one backward pass restricted to the
/// rows those demonstrations' log-policies need.
fn demo_reward_pass(
    world: &World,
    calibration: &[CalibrationObservation],
    i: usize,
    betas: &Lanes,
    ws: &mut [Lanes],
) -> [f32; LANES] {
    let mut acc = [0.0f32; LANES];
    let Some(r) = calibration.get(i).map(|c| c.reward) else {
        return acc;
    };
    let Ok(params) = LaneParams::new(&[r; LANES], betas) else {
        return acc;
    };
    let demos = || {
        calibration
            .iter()
            .skip(i)
            .filter_map(move |e| match &e.answer {
                CalibrationAnswer::Demonstration(d) if same_reward(e.reward, r) => Some(d),
                _ => None,
            })
    };
    // Plan only the rows these demonstrations' log-policies need.
    let mut rows = plan::RowSpans::empty();
    rows.add_all(world, demos());
    let spec = &PlanSpec::UNBIASED;
    let _ = plan::soft_backward_rows(world, &params, spec, ws, &rows, |t, view| {
        for d in demos().filter(|d| t < d.len()) {
            let (s, _, a) = d.step(t);
            let la = view.log_policy_action(s, a & 3);
            for l in 0..LANES {
                acc[l] += la[l];
            }
        }
    });
    acc
}

/// A helper thread for the demonstration passes of [`eval_block`] (under
/// `std`, when more than one thread is allowed); without one every pass
/// runs on the calling thread. The result is the same bit for bit.
struct Helper<'h> {
    #[cfg(feature = "std")]
    pair: Option<&'h pair::Pair>,
    _life: core::marker::PhantomData<&'h ()>,
}

impl Helper<'_> {
    const NONE: Helper<'static> = Helper {
        #[cfg(feature = "std")]
        pair: None,
        _life: core::marker::PhantomData,
    };
}

/// Two threads sharing a batch's passes (one per distinct demonstration
/// reward): each claims the next reward until none is left, so a slow pass
/// (a wide-spread beta block, or more rows) does not leave the other thread
/// idle as a fixed split did, and the waits spin briefly instead of sleeping
/// (a batch is 50 to 300 microseconds; a futex wake-up is a sizeable part of
/// that). The sums are added in reward order, so the result does not depend
/// on which thread ran which pass.
#[cfg(feature = "std")]
mod pair {
    use super::*;
    use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
    use std::sync::Mutex;

    /// Most distinct demonstration rewards a fit shares between threads.
    pub(super) const MAX_REWARDS: usize = 64;
    /// Most blocks of betas shared as one batch (a scan: 61 points).
    pub(super) const MAX_BLOCKS: usize = 8;

    pub(super) struct Pair {
        /// Observation index of each distinct reward's first demonstration.
        firsts: heapless::Vec<usize, MAX_REWARDS>,
        /// `epoch << 32 | next pass to claim` (pass `k` is block `k / n`,
        /// reward `k % n`): a claim is a compare-and-swap that fails once
        /// the batch is over or a new one has begun.
        claim: AtomicU64,
        /// Passes finished in the current batch.
        done: AtomicUsize,
        /// The current batch's epoch, blocks of betas and their number
        /// (written before the epoch is published in `claim`; a helper that
        /// finds another epoch here has missed that batch).
        betas: Mutex<(u64, [Lanes; MAX_BLOCKS], usize)>,
        /// Each pass's sums in the current batch, at `block * n + reward`.
        sums: Mutex<[[f32; LANES]; MAX_REWARDS * MAX_BLOCKS]>,
        quit: AtomicBool,
    }

    /// Spin, then yield, until `ready()`.
    fn wait(ready: impl Fn() -> bool) {
        let mut spins = 0u32;
        while !ready() {
            if spins < 1_000 {
                spins += 1;
                core::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    impl Pair {
        pub(super) fn new(calibration: &[CalibrationObservation]) -> Pair {
            let mut firsts = heapless::Vec::new();
            for i in (0..calibration.len()).filter(|&i| is_first_demo_reward(calibration, i)) {
                let _ = firsts.push(i);
            }
            Pair {
                firsts,
                claim: AtomicU64::new(0),
                done: AtomicUsize::new(0),
                betas: Mutex::new((0, [[1.0; LANES]; MAX_BLOCKS], 0)),
                sums: Mutex::new([[0.0; LANES]; MAX_REWARDS * MAX_BLOCKS]),
                quit: AtomicBool::new(false),
            }
        }

        /// Claim and run passes of batch `epoch` until none is left.
        fn work(
            &self,
            epoch: u64,
            world: &World,
            calibration: &[CalibrationObservation],
            betas: &[Lanes],
            ws: &mut [Lanes],
        ) {
            let n = self.firsts.len().max(1);
            let total = (n * betas.len()) as u64;
            loop {
                let v = self.claim.load(Ordering::Acquire);
                if v >> 32 != epoch || (v & 0xffff_ffff) >= total {
                    return;
                }
                if self
                    .claim
                    .compare_exchange(v, v + 1, Ordering::AcqRel, Ordering::Acquire)
                    .is_err()
                {
                    continue;
                }
                let k = (v & 0xffff_ffff) as usize;
                let (Some(&i), Some(b)) = (self.firsts.get(k % n), betas.get(k / n)) else {
                    return;
                };
                let acc = demo_reward_pass(world, calibration, i, b, ws);
                if let Ok(mut sums) = self.sums.lock() {
                    if let Some(s) = sums.get_mut(k) {
                        *s = acc;
                    }
                }
                self.done.fetch_add(1, Ordering::AcqRel);
            }
        }

        /// One batch of up to [`MAX_BLOCKS`] blocks of betas on this thread
        /// and the helper: into `out[j]`, block `j`'s sums added in reward
        /// order.
        pub(super) fn run(
            &self,
            world: &World,
            calibration: &[CalibrationObservation],
            betas: &[Lanes],
            ws: &mut [Lanes],
            out: &mut [[f64; LANES]],
        ) {
            let betas = betas.get(..betas.len().min(MAX_BLOCKS)).unwrap_or_default();
            let epoch = (self.claim.load(Ordering::Acquire) >> 32) + 1;
            if let Ok(mut b) = self.betas.lock() {
                b.0 = epoch;
                for (d, s) in b.1.iter_mut().zip(betas) {
                    *d = *s;
                }
                b.2 = betas.len();
            }
            self.done.store(0, Ordering::Release);
            self.claim.store(epoch << 32, Ordering::Release);
            self.work(epoch, world, calibration, betas, ws);
            let n = self.firsts.len();
            wait(|| self.done.load(Ordering::Acquire) >= n * betas.len());
            let Ok(sums) = self.sums.lock() else {
                // A poisoned lock (the helper cannot panic) would leave the
                // sums incomplete: report -inf.
                for o in out.iter_mut() {
                    *o = [f64::NEG_INFINITY; LANES];
                }
                return;
            };
            for (o, block) in out.iter_mut().zip(sums.chunks(n.max(1))).take(betas.len()) {
                let mut total = [0.0f64; LANES];
                for acc in block {
                    for (t, a) in total.iter_mut().zip(acc) {
                        *t += f64::from(*a);
                    }
                }
                *o = total;
            }
        }

        /// The helper thread's loop: wait for a new batch, share it, repeat.
        pub(super) fn serve(&self, world: &World, calibration: &[CalibrationObservation]) {
            let mut ws = std::vec![[0.0f32; LANES]; plan::workspace_len(world)];
            let mut seen = 0u64;
            loop {
                wait(|| {
                    self.quit.load(Ordering::Acquire)
                        || self.claim.load(Ordering::Acquire) >> 32 != seen
                });
                if self.quit.load(Ordering::Acquire) {
                    return;
                }
                seen = self.claim.load(Ordering::Acquire) >> 32;
                let (epoch, betas, m) =
                    self.betas
                        .lock()
                        .map(|b| *b)
                        .unwrap_or((0, [[1.0; LANES]; MAX_BLOCKS], 0));
                if epoch != seen {
                    // The main thread finished batch `seen` alone and has
                    // begun another: wait for that one's epoch.
                    continue;
                }
                // If the batch ends meanwhile, `work` claims nothing (its
                // compare-and-swap checks the epoch).
                let betas = betas.get(..m).unwrap_or_default();
                self.work(seen, world, calibration, betas, &mut ws);
            }
        }

        pub(super) fn stop(&self) {
            self.quit.store(true, Ordering::Release);
        }
    }
}

/// Run `f` with a [`Helper`] thread when it can help: `std`, more than one
/// thread allowed, and at least two distinct demonstration rewards.
fn with_helper<R>(
    world: &World,
    calibration: &[CalibrationObservation],
    f: impl FnOnce(&Helper<'_>) -> R,
) -> R {
    #[cfg(feature = "std")]
    {
        let distinct = (0..calibration.len())
            .filter(|&i| is_first_demo_reward(calibration, i))
            .count();
        if (2..=pair::MAX_REWARDS).contains(&distinct) && crate::parallel::threads() > 1 {
            let shared = pair::Pair::new(calibration);
            return std::thread::scope(|scope| {
                let helper_side = &shared;
                scope.spawn(move || helper_side.serve(world, calibration));
                let h = Helper {
                    pair: Some(&shared),
                    _life: core::marker::PhantomData,
                };
                let r = f(&h);
                shared.stop();
                r
            });
        }
    }
    let _ = (world, calibration);
    f(&Helper::NONE)
}

fn same_reward(a: Vec4, b: Vec4) -> bool {
    a.to_array()
        .iter()
        .zip(b.to_array().iter())
        .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// `f(beta) = sum log P(answer | theta', beta)` of a calibration set at each of
/// `betas` (any number, evaluated [`LANES`] at a time), into `out`.
/// `ws` is a [`plan::workspace_len`] workspace (used by demonstrations only).
pub fn log_likelihood(
    world: &World,
    calibration: &[CalibrationObservation],
    betas: &[f32],
    ws: &mut [Lanes],
    out: &mut [f32],
) -> Result<(), Error> {
    let kind = check_calibration(world, calibration)?;
    check_workspace(world, kind, ws)?;
    if out.len() != betas.len() {
        return Err(Error::LengthMismatch {
            expected: betas.len(),
            got: out.len(),
        });
    }
    for &b in betas {
        crate::error::check_beta(b)?;
    }
    let lo = betas.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = betas.iter().copied().fold(0.0, f32::max);
    check_calibration_scale(world, calibration, lo.min(hi), hi)?;
    for (bs, os) in betas.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let lanes: Lanes =
            core::array::from_fn(|l| bs.get(l.min(bs.len() - 1)).copied().unwrap_or(1.0));
        let f = eval_block(world, calibration, &lanes, ws, &Helper::NONE);
        for (o, v) in os.iter_mut().zip(f) {
            *o = v as f32;
        }
    }
    Ok(())
}

/// Which bound an estimate sits at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bound {
    /// `beta_min`: the calibration answers look random.
    Lower,
    /// `beta_max`: every answer was (near) optimal; the MLE does not exist.
    Upper,
}

/// The result of [`fit_mle`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MleFit {
    /// The estimate `beta_hat`.
    pub beta: f32,
    /// `f(beta_hat)`.
    pub log_likelihood: f32,
    /// `Some` when the estimate is a bound of the range (§7a's bound rule).
    pub bound: Option<Bound>,
}

/// Golden-section geometry: bracket `[lo, hi]` and its interior points `c < d`.
#[derive(Clone, Copy)]
struct Golden {
    lo: f64,
    hi: f64,
    c: f64,
    d: f64,
}

impl Golden {
    fn new(lo: f64, hi: f64) -> Self {
        Golden {
            lo,
            hi,
            c: hi - (hi - lo) * INV_PHI,
            d: lo + (hi - lo) * INV_PHI,
        }
    }

    /// Shrink towards the upper part (`keep_upper`, when `f(d) >= f(c)`) or the
    /// lower part; returns the new geometry and the one new point to evaluate.
    fn step(&self, keep_upper: bool) -> (Golden, f64) {
        if keep_upper {
            let lo = self.c;
            let d = lo + (self.hi - lo) * INV_PHI;
            (
                Golden {
                    lo,
                    hi: self.hi,
                    c: self.d,
                    d,
                },
                d,
            )
        } else {
            let hi = self.d;
            let c = hi - (hi - self.lo) * INV_PHI;
            (
                Golden {
                    lo: self.lo,
                    hi,
                    c,
                    d: self.c,
                },
                c,
            )
        }
    }

    fn open(&self) -> bool {
        self.hi - self.lo >= GOLDEN_TOL
    }
}

/// `f` at points of `log beta`, with a cache filled [`LANES`] points per pass.
struct Evaluator<'w, 'c, 's, 'h> {
    world: &'w World,
    calibration: &'c [CalibrationObservation],
    cached: Returns,
    ws: &'s mut [Lanes],
    helper: &'h Helper<'h>,
    keys: [f64; LANES],
    vals: [f64; LANES],
    filled: usize,
    passes: usize,
    /// The three highest `(x, f(x))` evaluated so far, best first.
    best: [(f64, f64); 3],
}

impl Evaluator<'_, '_, '_, '_> {
    /// Up to [`LANES`] points of `xs` as one block (the last repeated to fill
    /// it): the points, their betas, and how many are real.
    fn block_of(xs: &[f64]) -> ([f64; LANES], Lanes, usize) {
        let n = xs.len().clamp(1, LANES);
        let keys: [f64; LANES] =
            core::array::from_fn(|l| xs.get(l.min(n - 1)).copied().unwrap_or(0.0));
        (keys, keys.map(|x| math::exp64(x) as f32), n)
    }

    /// Make an evaluated block the cached one and note its real points.
    fn record(&mut self, keys: [f64; LANES], vals: [f64; LANES], n: usize) {
        self.keys = keys;
        self.vals = vals;
        self.filled = n;
        self.passes += 1;
        for (&x, &f) in keys.iter().zip(&vals).take(n) {
            self.note(x, f);
        }
    }

    fn batch(&mut self, xs: &[f64]) {
        let (keys, betas, n) = Self::block_of(xs);
        let vals = eval_block_with(
            self.world,
            self.calibration,
            &self.cached,
            &betas,
            self.ws,
            self.helper,
        );
        self.record(keys, vals, n);
    }

    /// `f` at every point of `xs` (the scan), [`LANES`] per block, all blocks
    /// in one shared batch; `fs[k]` is `f(xs[k])`. The evaluator ends as if
    /// the blocks had been [`Evaluator::batch`]ed one after another.
    fn scan(&mut self, xs: &[f64; SCAN_POINTS], fs: &mut [f64; SCAN_POINTS]) {
        const BLOCKS: usize = SCAN_POINTS.div_ceil(LANES);
        let mut blocks = [([0.0f64; LANES], [1.0f32; LANES], 0usize); BLOCKS];
        for (b, xc) in blocks.iter_mut().zip(xs.chunks(LANES)) {
            *b = Self::block_of(xc);
        }
        let betas: [Lanes; BLOCKS] = blocks.map(|b| b.1);
        let mut vals = [[0.0f64; LANES]; BLOCKS];
        eval_blocks(
            self.world,
            self.calibration,
            &self.cached,
            &betas,
            self.ws,
            self.helper,
            &mut vals,
        );
        for ((&(keys, _, n), v), fc) in blocks.iter().zip(&vals).zip(fs.chunks_mut(LANES)) {
            for (f, &val) in fc.iter_mut().zip(v) {
                *f = val;
            }
            self.record(keys, *v, n);
        }
    }

    /// Keep `(x, f)` among the three best points if it is one.
    fn note(&mut self, x: f64, f: f64) {
        if !f.is_finite() || self.best.iter().any(|b| b.0.to_bits() == x.to_bits()) {
            return;
        }
        let mut item = (x, f);
        for b in self.best.iter_mut() {
            if item.1 > b.1 {
                core::mem::swap(b, &mut item);
            }
        }
    }

    /// Where the search is heading, from the points evaluated so far.
    fn forecast(&self) -> Option<Forecast> {
        Forecast::through(&self.best)
    }

    fn cached(&self, x: f64) -> Option<f64> {
        self.keys
            .iter()
            .zip(&self.vals)
            .take(self.filled)
            .find(|(k, _)| k.to_bits() == x.to_bits())
            .map(|(_, v)| *v)
    }

    /// `f(x)` of a point the search needs next, from the last batch, or
    /// else from a new batch of `ahead` (see [`lookahead`]).
    fn need(&mut self, x: f64, ahead: &[f64]) -> f64 {
        if let Some(v) = self.cached(x) {
            return v;
        }
        self.batch(ahead);
        self.cached(x).unwrap_or(f64::NEG_INFINITY)
    }

    /// [`Evaluator::need`] for the golden-section `node`, planning the batch
    /// ([`lookahead`], which costs more than a cached point) only on a miss.
    fn need_node(&mut self, node: &Node) -> f64 {
        if let Some(v) = self.cached(node.x) {
            return v;
        }
        let (pts, n) = lookahead(&[], &[(*node, 1.0)], self.forecast());
        self.need(node.x, pts.get(..n).unwrap_or(&pts))
    }
}

/// A point the golden-section search may need: `x` with the bracket after
/// the step that chose it, or (`end`) the final bracket's midpoint.
#[derive(Clone, Copy)]
struct Node {
    g: Golden,
    x: f64,
    end: bool,
}

impl Node {
    /// The point needed after bracket `g` was chosen: a new interior point,
    /// or the midpoint once `g` is narrow enough.
    fn after(g: Golden, x: f64) -> Node {
        if g.open() {
            Node { g, x, end: false }
        } else {
            Node {
                g,
                x: 0.5 * (g.lo + g.hi),
                end: true,
            }
        }
    }

    /// The two points that may be needed next (for either outcome of the
    /// comparison that `f(x)` takes part in).
    fn children(&self) -> [Node; 2] {
        [true, false].map(|up| {
            let (g2, x) = self.g.step(up);
            Node::after(g2, x)
        })
    }
}

/// Where the golden-section search is heading: the vertex of the parabola
/// through the three best points evaluated so far, and a guess at how far
/// off it may be. Only used to choose which points to evaluate ahead; the
/// search itself compares evaluated values, so a bad forecast costs passes,
/// never a different result.
#[derive(Clone, Copy)]
struct Forecast {
    peak: f64,
    spread: f64,
}

impl Forecast {
    /// `None` when the three points do not bound a concave parabola.
    fn through(best: &[(f64, f64); 3]) -> Option<Forecast> {
        let [(x1, f1), (x2, f2), (x3, f3)] = *best;
        let d12 = (f2 - f1) / (x2 - x1);
        let d23 = (f3 - f2) / (x3 - x2);
        let a = (d23 - d12) / (x3 - x1);
        let peak = 0.5 * (x1 + x2) - d12 / (2.0 * a);
        let width = x1.max(x2).max(x3) - x1.min(x2).min(x3);
        let spread = 0.1 * width;
        (a < 0.0 && peak.is_finite() && spread > 0.0).then_some(Forecast { peak, spread })
    }

    /// Probability that the comparison of `f(c)` with `f(d)` keeps the upper
    /// part: it does when the peak lies above their midpoint (an algebraic
    /// sigmoid standing in for the normal CDF of the forecast's error, 7/8 at
    /// one spread above, with no exponential to pay per node).
    fn keeps_upper(forecast: Option<Forecast>, g: &Golden) -> f64 {
        forecast.map_or(0.5, |fc| {
            let z = 3.0 * (fc.peak - 0.5 * (g.c + g.d)) / fc.spread;
            0.5 + 0.5 * z / (1.0 + z.abs())
        })
    }
}

/// Up to [`LANES`] points the search may need: `first` (the points it needs
/// now, e.g. `c` and `d`), then the possible successors `next` (each with
/// the probability that the search reaches it) and theirs, most probable
/// first. Without a forecast every outcome is even and this is breadth
/// first; with one the batch follows the likely path deeper. One batch then
/// serves several iterations with exactly the points the sequential search
/// visits.
fn lookahead(
    first: &[f64],
    next: &[(Node, f64)],
    forecast: Option<Forecast>,
) -> ([f64; LANES], usize) {
    let mut pts = [0.0f64; LANES];
    let mut n = 0;
    let add = |x: f64, pts: &mut [f64; LANES], n: &mut usize| {
        let seen = pts.iter().take(*n).any(|p| p.to_bits() == x.to_bits());
        if let Some(p) = pts.get_mut(*n).filter(|_| !seen) {
            *p = x;
            *n += 1;
        }
    };
    for &x in first {
        add(x, &mut pts, &mut n);
    }
    // Each node taken adds at most two: the frontier never exceeds this.
    let mut frontier: heapless::Vec<(Node, f64), { 3 * LANES }> = heapless::Vec::new();
    for nd in next.iter().take(2) {
        let _ = frontier.push(*nd);
    }
    while n < LANES {
        // The most probable node; the earliest on ties (breadth first).
        let mut pick = None::<(usize, f64)>;
        for (i, (_, p)) in frontier.iter().enumerate() {
            if pick.is_none_or(|(_, q)| *p > q) {
                pick = Some((i, *p));
            }
        }
        let Some((node, p)) = pick.and_then(|(i, _)| frontier.get(i).copied()) else {
            break;
        };
        // Take it out, keeping the others' order (no index that can panic).
        let mut j = 0;
        frontier.retain(|_| {
            j += 1;
            j - 1 != pick.map_or(usize::MAX, |(i, _)| i)
        });
        add(node.x, &mut pts, &mut n);
        if !node.end {
            let up = Forecast::keeps_upper(forecast, &node.g);
            for (child, q) in node.children().into_iter().zip([up, 1.0 - up]) {
                let _ = frontier.push((child, p * q));
            }
        }
    }
    (pts, n.max(1))
}

/// Golden section from bracket `g` (§7a): keep the upper part when
/// `f(d) >= f(c)`, stop once the bracket is narrower than the tolerance;
/// returns the final midpoint and `f` there. Each batch holds the points
/// of the next iterations for every outcome (see [`lookahead`]); the point
/// that the sequential search evaluates after its last comparison, whose
/// value it never uses, is not evaluated.
fn golden_search(ev: &mut Evaluator<'_, '_, '_, '_>, g: Golden) -> (f64, f64) {
    if !g.open() {
        let mid = 0.5 * (g.lo + g.hi);
        return (mid, ev.need(mid, &[mid]));
    }
    let root = Node {
        g,
        x: g.c,
        end: false,
    };
    let up = Forecast::keeps_upper(ev.forecast(), &g);
    let [upper, lower] = root.children();
    let (pts, n) = lookahead(
        &[g.c, g.d],
        &[(upper, up), (lower, 1.0 - up)],
        ev.forecast(),
    );
    ev.batch(pts.get(..n).unwrap_or(&pts));
    let mut fc = ev.cached(g.c).unwrap_or(f64::NEG_INFINITY);
    let mut fd = ev.cached(g.d).unwrap_or(f64::NEG_INFINITY);
    let mut g = g;
    // At most about 40 iterations for any range; the bound only guards.
    for _ in 0..200 {
        let up = fd >= fc;
        let (g2, x) = g.step(up);
        let node = Node::after(g2, x);
        let fx = ev.need_node(&node);
        if node.end {
            return (node.x, fx);
        }
        if up {
            fc = fd;
            fd = fx;
        } else {
            fd = fc;
            fc = fx;
        }
        g = g2;
    }
    let mid = 0.5 * (g.lo + g.hi);
    (mid, ev.need(mid, &[mid]))
}

/// Maximum-likelihood beta of a calibration set (§7a): the scan of
/// [`SCAN_POINTS`] log-spaced points over `range` (ties to the larger beta),
/// golden section on `[x_{k-1}, x_{k+1}]` (clipped to the grid) until the
/// bracket is narrower than `ln(1 + 1e-4)`, its midpoint, then the bound rule
/// (upper bound tested first). Demonstrations take about 13 backward passes
/// per distinct calibration reward at the default range (8 for the scan, 4
/// to 6 for the golden section and the midpoint, fewer when the likelihood's
/// peak is well forecast), split over two threads under
/// `std` with the same result bit for bit. `ws` is a [`plan::workspace_len`]
/// workspace. Calibration whose scaled returns could overflow somewhere in
/// `range` is refused as [`crate::feedback::add_log_likelihoods`] refuses an
/// observation ([`Error::NotFinite`], or [`Error::Beta`] for demonstrations
/// and a `range.min` so small that `T ln 4 / beta` passes
/// [`crate::feedback::MAX_SCALED_RETURN`]).
pub fn fit_mle(
    world: &World,
    calibration: &[CalibrationObservation],
    range: BetaRange,
    ws: &mut [Lanes],
) -> Result<MleFit, Error> {
    let kind = check_calibration(world, calibration)?;
    check_workspace(world, kind, ws)?;
    BetaRange::new(range.min, range.max)?;
    check_calibration_scale(world, calibration, range.min, range.max)?;
    with_helper(world, calibration, |helper| {
        mle_search(world, calibration, range, ws, helper)
    })
}

/// The §7a search of [`fit_mle`] on validated input.
fn mle_search(
    world: &World,
    calibration: &[CalibrationObservation],
    range: BetaRange,
    ws: &mut [Lanes],
    helper: &Helper<'_>,
) -> Result<MleFit, Error> {
    let mut ev = Evaluator {
        world,
        calibration,
        cached: Returns::new(world, calibration),
        ws,
        helper,
        keys: [0.0; LANES],
        vals: [0.0; LANES],
        filled: 0,
        passes: 0,
        best: [(0.0, f64::NEG_INFINITY); 3],
    };
    let xs: [f64; SCAN_POINTS] = core::array::from_fn(|k| range.log_point(k, SCAN_POINTS));
    let mut fs = [0.0f64; SCAN_POINTS];
    // No indexing below (get() with fallbacks that cannot occur): the C ABI
    // reaches this function and must contain no panic path.
    ev.scan(&xs, &mut fs);
    let mut best = 0;
    let mut f_best = f64::NEG_INFINITY;
    for (k, &f) in fs.iter().enumerate() {
        if k == 0 || f >= f_best {
            best = k;
            f_best = f;
        }
    }
    let point = |k: usize| xs.get(k).copied().unwrap_or(0.0);
    let lo = point(best.saturating_sub(1));
    let hi = point((best + 1).min(SCAN_POINTS - 1));
    let (mid, f_mid) = golden_search(&mut ev, Golden::new(lo, hi));
    let (f_min, f_max) = (fs.first().copied(), fs.last().copied());
    let (f_min, f_max) = (
        f_min.unwrap_or(f64::NEG_INFINITY),
        f_max.unwrap_or(f64::NEG_INFINITY),
    );
    Ok(if f_max >= f_mid {
        MleFit {
            beta: range.max,
            log_likelihood: f_max as f32,
            bound: Some(Bound::Upper),
        }
    } else if f_min >= f_mid {
        MleFit {
            beta: range.min,
            log_likelihood: f_min as f32,
            bound: Some(Bound::Lower),
        }
    } else {
        MleFit {
            beta: math::exp64(mid) as f32,
            log_likelihood: f_mid as f32,
            bound: None,
        }
    })
}

/// A log-spaced beta grid with a normal prior on `log beta` (§7b, §7c).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaGrid {
    range: BetaRange,
    points: usize,
    prior_mean: f32,
    prior_sd: f32,
}

impl Default for BetaGrid {
    fn default() -> Self {
        BetaGrid::DEFAULT
    }
}

impl BetaGrid {
    /// 61 points over `[0.001, 1000]`, prior mean `log 1`, sd 2.
    pub const DEFAULT: BetaGrid = BetaGrid {
        range: BetaRange::DEFAULT,
        points: 61,
        prior_mean: 0.0,
        prior_sd: 2.0,
    };

    /// `points >= 2` log-spaced values over `range`; the prior on `log beta`
    /// is normal with mean `prior_mean` and standard deviation `prior_sd > 0`.
    pub fn new(
        range: BetaRange,
        points: usize,
        prior_mean: f32,
        prior_sd: f32,
    ) -> Result<Self, Error> {
        BetaRange::new(range.min, range.max)?;
        if points < 2 {
            return Err(Error::BetaGridPoints { points });
        }
        if !(prior_mean.is_finite() && prior_sd.is_finite() && prior_sd > 0.0) {
            return Err(Error::Parameter {
                what: "prior_mean must be finite, prior_sd finite and > 0",
            });
        }
        Ok(BetaGrid {
            range,
            points,
            prior_mean,
            prior_sd,
        })
    }

    /// Number of grid points `B`.
    pub fn len(&self) -> usize {
        self.points
    }

    /// Never true: a grid has at least two points.
    pub fn is_empty(&self) -> bool {
        self.points == 0
    }

    /// The range.
    pub fn range(&self) -> BetaRange {
        self.range
    }

    /// `log beta_b`.
    pub fn log_beta(&self, b: usize) -> f64 {
        self.range.log_point(b, self.points)
    }

    /// `beta_b`.
    pub fn beta(&self, b: usize) -> f32 {
        math::exp64(self.log_beta(b)) as f32
    }

    /// Log of the grid spacing in `log beta`.
    fn step(&self) -> f64 {
        (self.log_beta(self.points - 1) - self.log_beta(0)) / (self.points - 1) as f64
    }

    /// Unnormalised log prior of point `b`: `-0.5 ((log beta_b - mean) / sd)^2`.
    fn raw_log_prior(&self, b: usize) -> f64 {
        let z = (self.log_beta(b) - f64::from(self.prior_mean)) / f64::from(self.prior_sd);
        -0.5 * z * z
    }

    /// `ln sum_b exp(raw_log_prior(b))`.
    fn prior_norm(&self) -> f64 {
        let m = (0..self.points)
            .map(|b| self.raw_log_prior(b))
            .fold(f64::NEG_INFINITY, f64::max);
        let s: f64 = (0..self.points)
            .map(|b| math::exp64(self.raw_log_prior(b) - m))
            .sum();
        m + math::ln64(s)
    }

    /// Normalised log prior of point `b` over the grid.
    pub fn log_prior(&self, b: usize) -> f32 {
        (self.raw_log_prior(b) - self.prior_norm()) as f32
    }
}

/// Estimates from a beta posterior.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BayesFit {
    /// The posterior median.
    pub median: f32,
    /// The 5 % quantile.
    pub q05: f32,
    /// The 95 % quantile.
    pub q95: f32,
}

/// A normalised posterior over a beta grid, in caller storage (§7b).
#[derive(Debug)]
pub struct BetaPosterior<'a> {
    grid: BetaGrid,
    logp: &'a [f32],
}

impl<'a> BetaPosterior<'a> {
    /// A view of normalised log-probabilities over `grid` (one per point).
    pub fn new(grid: BetaGrid, logp: &'a [f32]) -> Result<Self, Error> {
        if logp.len() != grid.len() {
            return Err(Error::LengthMismatch {
                expected: grid.len(),
                got: logp.len(),
            });
        }
        if logp.iter().any(|x| x.is_nan() || *x == f32::INFINITY)
            || logp.iter().all(|x| *x == f32::NEG_INFINITY)
        {
            return Err(Error::NotFinite);
        }
        Ok(BetaPosterior { grid, logp })
    }

    /// The grid.
    pub fn grid(&self) -> &BetaGrid {
        &self.grid
    }

    /// Log-probabilities of the grid points.
    pub fn log_probs(&self) -> &[f32] {
        self.logp
    }

    /// The `q`-quantile, `q in [0, 1]`: each point's mass spread uniformly in
    /// `log beta` over its cell (edges halfway between points, outer cells
    /// half a step beyond the ends), the piecewise-linear CDF inverted, the
    /// result clipped to the first and last grid points.
    pub fn quantile(&self, q: f32) -> Result<f32, Error> {
        if !(0.0..=1.0).contains(&q) {
            return Err(Error::Parameter {
                what: "q must be in [0, 1]",
            });
        }
        Ok(self.quantile_unchecked(f64::from(q)))
    }

    // max/min instead of clamp on purpose: clamp asserts its bounds (a panic path).
    #[allow(clippy::manual_clamp)]
    fn quantile_unchecked(&self, q: f64) -> f32 {
        let m = self.logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let total: f64 = self
            .logp
            .iter()
            .map(|&l| math::exp64(f64::from(l - m)))
            .sum();
        let h = self.grid.step();
        let (x0, xl) = (
            self.grid.log_beta(0),
            self.grid.log_beta(self.grid.len() - 1),
        );
        let mut cum = 0.0f64;
        let mut x = xl;
        for (b, &l) in self.logp.iter().enumerate() {
            let p = math::exp64(f64::from(l - m)) / total;
            if p > 0.0 && cum + p >= q {
                x = self.grid.log_beta(b) - 0.5 * h + h * ((q - cum) / p).max(0.0).min(1.0);
                break;
            }
            cum += p;
        }
        math::exp64(x.max(x0).min(xl)) as f32
    }

    /// The median.
    pub fn median(&self) -> f32 {
        self.quantile_unchecked(0.5)
    }

    /// Median and the 5 % / 95 % quantiles.
    pub fn summary(&self) -> BayesFit {
        BayesFit {
            median: self.quantile_unchecked(0.5),
            q05: self.quantile_unchecked(0.05),
            q95: self.quantile_unchecked(0.95),
        }
    }
}

/// Normalise log values in place (f64 accumulation).
fn normalise_f32(logp: &mut [f32]) {
    let m = logp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !m.is_finite() {
        return;
    }
    let s: f64 = logp.iter().map(|&l| math::exp64(f64::from(l - m))).sum();
    let z = f64::from(m) + math::ln64(s);
    for l in logp.iter_mut() {
        *l = (f64::from(*l) - z) as f32;
    }
}

/// Bayesian beta of a calibration set (§7b): `log p(b) = log prior(b) +
/// f(beta_b)`, normalised, into `logp` (one per grid point). Always defined,
/// also when every calibration answer was optimal and the MLE does not exist.
/// Calibration whose scaled returns could overflow on the grid is refused, as
/// by [`fit_mle`].
pub fn fit_bayes<'a>(
    world: &World,
    calibration: &[CalibrationObservation],
    grid: &BetaGrid,
    ws: &mut [Lanes],
    logp: &'a mut [f32],
) -> Result<BetaPosterior<'a>, Error> {
    let kind = check_calibration(world, calibration)?;
    check_workspace(world, kind, ws)?;
    let grid = BetaGrid::new(grid.range, grid.points, grid.prior_mean, grid.prior_sd)?;
    check_calibration_scale(world, calibration, grid.range.min, grid.range.max)?;
    if logp.len() != grid.len() {
        return Err(Error::LengthMismatch {
            expected: grid.len(),
            got: logp.len(),
        });
    }
    let norm = grid.prior_norm();
    let cached = Returns::new(world, calibration);
    // Up to GROUP blocks of grid points per shared batch (one meeting of
    // the two threads instead of one per block).
    const GROUP: usize = 8;
    with_helper(world, calibration, |helper| {
        for (g, outs) in logp.chunks_mut(LANES * GROUP).enumerate() {
            let base = g * LANES * GROUP;
            let blocks = outs.len().div_ceil(LANES).min(GROUP);
            let mut betas = [[1.0f32; LANES]; GROUP];
            for (j, b) in betas.iter_mut().enumerate() {
                *b =
                    core::array::from_fn(|l| grid.beta((base + j * LANES + l).min(grid.len() - 1)));
            }
            let mut vals = [[0.0f64; LANES]; GROUP];
            eval_blocks(
                world,
                calibration,
                &cached,
                betas.get(..blocks).unwrap_or_default(),
                ws,
                helper,
                vals.get_mut(..blocks).unwrap_or_default(),
            );
            for (j, (out, v)) in outs.chunks_mut(LANES).zip(&vals).enumerate() {
                for (l, (o, f)) in out.iter_mut().zip(v).enumerate() {
                    *o = (grid.raw_log_prior(base + j * LANES + l) - norm + f) as f32;
                }
            }
        }
    });
    normalise_f32(logp);
    BetaPosterior::new(grid, logp)
}

/// Reward learning without calibration (§7c): per feedback type an `N x B`
/// table `L_k[b][i]` of summed log-likelihoods (caller storage, laid out
/// type-major, then grid point, then hypothesis), and the reward posterior
/// with each type's beta marginalised exactly over the grid.
#[derive(Debug)]
pub struct MarginalLearner<'a> {
    thetas: &'a [Vec4],
    log_prior: Option<&'a [f32]>,
    tables: &'a mut [f32],
    grid: BetaGrid,
    observed: [bool; FeedbackType::COUNT],
}

impl<'a> MarginalLearner<'a> {
    /// Length of the table storage: `FeedbackType::COUNT * B * N`.
    pub fn table_len(hypotheses: usize, grid: &BetaGrid) -> usize {
        // Saturating: a length no buffer can have is then refused by `new`.
        FeedbackType::COUNT
            .saturating_mul(grid.len())
            .saturating_mul(hypotheses)
    }

    /// A learner with the uniform prior over `thetas`; `tables` holds
    /// [`MarginalLearner::table_len`] values and is zeroed.
    pub fn new(thetas: &'a [Vec4], grid: BetaGrid, tables: &'a mut [f32]) -> Result<Self, Error> {
        Self::build(thetas, None, grid, tables)
    }

    /// A learner with a given log prior over `thetas` (normalisation not needed).
    pub fn with_prior(
        thetas: &'a [Vec4],
        log_prior: &'a [f32],
        grid: BetaGrid,
        tables: &'a mut [f32],
    ) -> Result<Self, Error> {
        if log_prior.len() != thetas.len() {
            return Err(Error::LengthMismatch {
                expected: thetas.len(),
                got: log_prior.len(),
            });
        }
        if log_prior.iter().any(|x| x.is_nan() || *x == f32::INFINITY)
            || log_prior.iter().all(|x| *x == f32::NEG_INFINITY)
        {
            return Err(Error::NotFinite);
        }
        Self::build(thetas, Some(log_prior), grid, tables)
    }

    /// A learner with the uniform prior over tables that already hold
    /// observations (kept in caller storage between calls, as the C ABI
    /// does): `observed[k]` says whether type `k` has data. The tables are
    /// taken as they are, not zeroed; the same tables and flags give the same
    /// posteriors bit for bit as the learner that filled them.
    pub fn resume(
        thetas: &'a [Vec4],
        grid: BetaGrid,
        tables: &'a mut [f32],
        observed: [bool; FeedbackType::COUNT],
    ) -> Result<Self, Error> {
        let (tables, grid) = Self::check(thetas, grid, tables)?;
        Ok(MarginalLearner {
            thetas,
            log_prior: None,
            tables,
            grid,
            observed,
        })
    }

    /// The table region of `tables` and the validated grid.
    fn check(
        thetas: &[Vec4],
        grid: BetaGrid,
        tables: &'a mut [f32],
    ) -> Result<(&'a mut [f32], BetaGrid), Error> {
        posterior::check_hypotheses(thetas)?;
        let grid = BetaGrid::new(grid.range, grid.points, grid.prior_mean, grid.prior_sd)?;
        let needed = Self::table_len(thetas.len(), &grid);
        let got = tables.len();
        match tables.get_mut(..needed) {
            Some(t) => Ok((t, grid)),
            None => Err(Error::BufferTooSmall {
                buffer: "tables",
                needed,
                got,
            }),
        }
    }

    fn build(
        thetas: &'a [Vec4],
        log_prior: Option<&'a [f32]>,
        grid: BetaGrid,
        tables: &'a mut [f32],
    ) -> Result<Self, Error> {
        let (tables, grid) = Self::check(thetas, grid, tables)?;
        tables.fill(0.0);
        Ok(MarginalLearner {
            thetas,
            log_prior,
            tables,
            grid,
            observed: [false; FeedbackType::COUNT],
        })
    }

    /// The grid.
    pub fn grid(&self) -> &BetaGrid {
        &self.grid
    }

    /// Whether type `kind` has data.
    pub fn observed(&self, kind: FeedbackType) -> bool {
        self.observed.get(kind.index()).copied().unwrap_or(false)
    }

    /// Forget all observations.
    pub fn reset(&mut self) {
        self.tables.fill(0.0);
        self.observed = [false; FeedbackType::COUNT];
    }

    fn table(&self, k: usize) -> &[f32] {
        let n = self.thetas.len() * self.grid.len();
        self.tables.get(k * n..(k + 1) * n).unwrap_or(&[])
    }

    /// `L_k[b][i]` for type `kind`, grid point `b`, hypothesis `i`.
    pub fn log_likelihood(&self, kind: FeedbackType, b: usize, i: usize) -> Option<f32> {
        self.table(kind.index())
            .get(b * self.thetas.len() + i)
            .copied()
    }

    /// Add one observation: `L_k[b][i] += log P(obs | theta_i, beta_b)` for
    /// every grid point (a demonstration costs `B` value iterations per block
    /// of hypotheses). On error nothing has changed.
    pub fn update(
        &mut self,
        world: &World,
        obs: &Observation<'_>,
        ws: &mut [Lanes],
    ) -> Result<(), Error> {
        obs.check(world)?;
        let k = obs.kind().index();
        check_workspace(world, obs.kind(), ws)?;
        let n = self.thetas.len();
        let per_type = n * self.grid.len();
        let grid = self.grid;
        // The overflow bounds of the likelihoods depend on beta monotonically
        // (beta * |return| grows with it, T ln 4 / beta shrinks): checked at
        // both ends of the grid, no row below can fail after others were added.
        let theta_max = feedback::theta_max(self.thetas);
        for beta in [grid.beta(0), grid.beta(grid.len() - 1)] {
            crate::error::check_beta(beta)?;
            feedback::check_scale_with(world, theta_max, beta, obs)?;
        }
        let Some(table) = self.tables.get_mut(k * per_type..(k + 1) * per_type) else {
            return Err(Error::BufferTooSmall {
                buffer: "tables",
                needed: (k + 1) * per_type,
                got: 0,
            });
        };
        // n >= 1 (checked at construction); max(1) drops chunks_mut's zero-size assert.
        // Everything add_log_likelihoods would check is checked above: the
        // observation, the workspace, every grid beta (positive, finite, and
        // within the scale bound at both ends); each row holds n values.
        for (b, row) in table.chunks_mut(n.max(1)).enumerate() {
            feedback::add_validated(world, self.thetas, grid.beta(b), obs, ws, row);
        }
        if let Some(o) = self.observed.get_mut(k) {
            *o = true;
        }
        Ok(())
    }

    fn prior(&self, i: usize) -> f32 {
        match self.log_prior {
            Some(p) => p.get(i).copied().unwrap_or(f32::NEG_INFINITY),
            None => 0.0,
        }
    }

    /// `log sum_b exp(log p(b) + L_k[b][i])` (0 for a type without data).
    fn marginal_term(&self, k: usize, i: usize, log_prior_b: &dyn Fn(usize) -> f32) -> f32 {
        if !self.observed.get(k).copied().unwrap_or(false) {
            return 0.0;
        }
        let n = self.thetas.len();
        let t = self.table(k);
        let mut m = f32::NEG_INFINITY;
        for b in 0..self.grid.len() {
            m = m.max(log_prior_b(b) + t.get(b * n + i).copied().unwrap_or(0.0));
        }
        if m == f32::NEG_INFINITY {
            // Impossible at every grid point: -inf, not -inf - -inf = NaN.
            return m;
        }
        let mut s = 0.0f32;
        for b in 0..self.grid.len() {
            s += math::exp(log_prior_b(b) + t.get(b * n + i).copied().unwrap_or(0.0) - m);
        }
        m + math::ln(s)
    }

    fn prior_fn(&self) -> impl Fn(usize) -> f32 {
        let grid = self.grid;
        let norm = grid.prior_norm();
        move |b| (grid.raw_log_prior(b) - norm) as f32
    }

    /// The reward posterior with every type's beta marginalised:
    /// `log w_i = log prior_i + sum_k log sum_b exp(log p(b) + L_k[b][i])`,
    /// normalised, into `logw` (one per hypothesis); returns its summary.
    pub fn reward_posterior(&self, logw: &mut [f32]) -> Result<Summary, Error> {
        if logw.len() != self.thetas.len() {
            return Err(Error::LengthMismatch {
                expected: self.thetas.len(),
                got: logw.len(),
            });
        }
        let lp = self.prior_fn();
        for (i, w) in logw.iter_mut().enumerate() {
            let mut acc = self.prior(i);
            for k in 0..FeedbackType::COUNT {
                acc += self.marginal_term(k, i, &lp);
            }
            *w = acc;
        }
        normalise_f32(logw);
        Ok(posterior::summarise(self.thetas, logw))
    }

    /// The marginal posterior of one type's beta over the grid, into `logp`
    /// (one per grid point):
    /// `p(b) ∝ p(b) * sum_i exp(log prior_i + L_k[b][i] + M_i)`, where `M_i` is the
    /// sum over the other types `k'` of `log sum_b' exp(log p(b') + L_k'[b'][i])`.
    pub fn beta_posterior<'b>(
        &self,
        kind: FeedbackType,
        logp: &'b mut [f32],
    ) -> Result<BetaPosterior<'b>, Error> {
        if logp.len() != self.grid.len() {
            return Err(Error::LengthMismatch {
                expected: self.grid.len(),
                got: logp.len(),
            });
        }
        let k = kind.index();
        let n = self.thetas.len();
        let lp = self.prior_fn();
        let others = |i: usize| -> f32 {
            let mut acc = self.prior(i);
            for k2 in (0..FeedbackType::COUNT).filter(|&k2| k2 != k) {
                acc += self.marginal_term(k2, i, &lp);
            }
            acc
        };
        let t = self.table(k);
        // Pass 1: the global maximum of the summands; pass 2: sums per point.
        let mut m = f32::NEG_INFINITY;
        for i in 0..n {
            let s = others(i);
            for b in 0..self.grid.len() {
                m = m.max(s + t.get(b * n + i).copied().unwrap_or(0.0));
            }
        }
        logp.fill(0.0);
        for i in 0..n {
            let s = others(i);
            for (b, o) in logp.iter_mut().enumerate() {
                *o += math::exp(s + t.get(b * n + i).copied().unwrap_or(0.0) - m);
            }
        }
        for (b, o) in logp.iter_mut().enumerate() {
            *o = math::ln(*o) + m + lp(b);
        }
        normalise_f32(logp);
        BetaPosterior::new(self.grid, logp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line() -> World {
        World::new(&crate::world::WorldConfig {
            width: 3,
            height: 1,
            colours: &[0, 1, 0],
            goal: 2,
            eps: 0.0,
            horizon: 2,
            goal_reward: 0.0,
        })
        .unwrap()
    }

    fn traj(states: &[u16], actions: &[u8]) -> Trajectory {
        Trajectory::new(states, actions).unwrap()
    }

    fn comparison(reward: Vec4, preferred: Preference) -> CalibrationObservation {
        CalibrationObservation {
            reward,
            answer: CalibrationAnswer::Comparison {
                a: traj(&[0, 0], &[0]),
                b: traj(&[0, 1], &[3]),
                preferred,
            },
        }
    }

    #[test]
    fn comparison_sum_kernel_equals_the_per_observation_sum_bit_for_bit() {
        // 37 comparisons (two full stages and a partial one) under rewards
        // that give return differences of both signs and of up to 2; betas
        // across the whole default range. The cached kernel, on each block
        // type, must equal the per-observation path exactly.
        let w = line();
        let cal: std::vec::Vec<_> = (0..37)
            .map(|k| {
                let r = Vec4::new((k as f32 * 0.37).sin(), (k as f32 * 0.91).cos(), 0.0, 0.0);
                comparison(
                    r,
                    if k % 3 == 0 {
                        Preference::B
                    } else {
                        Preference::A
                    },
                )
            })
            .collect();
        let cached = Returns::new(&w, &cal);
        let diffs = cached.all_comparisons(&cal).unwrap();
        assert_eq!(diffs.len(), 37);
        let mut ws = [[0.0; LANES]; 9];
        for x0 in [-7.0f64, -2.0, 0.0, 1.5, 6.9] {
            let betas: Lanes = core::array::from_fn(|l| math::exp64(x0 + 0.01 * l as f64) as f32);
            let each = eval_block(&w, &cal, &betas, &mut ws, &Helper::NONE);
            let fast = eval_block_with(&w, &cal, &cached, &betas, &mut ws, &Helper::NONE);
            let portable = math::run_kernel_portable(ComparisonSum { diffs, betas });
            for l in 0..LANES {
                assert_eq!(fast[l].to_bits(), each[l].to_bits(), "beta {}", betas[l]);
                assert_eq!(
                    portable[l].to_bits(),
                    each[l].to_bits(),
                    "beta {}",
                    betas[l]
                );
            }
        }
    }

    #[test]
    fn bad_calibration_input_is_rejected_and_leaves_outputs_unchanged() {
        let w = line();
        let mut ws = [[0.0; LANES]; 9];
        assert_eq!(
            fit_mle(&w, &[], BetaRange::DEFAULT, &mut ws),
            Err(Error::EmptyCalibration)
        );
        let bad = [comparison(
            Vec4::new(f32::NAN, 0.0, 0.0, 0.0),
            Preference::A,
        )];
        assert_eq!(
            fit_mle(&w, &bad, BetaRange::DEFAULT, &mut ws),
            Err(Error::NotFinite)
        );
        assert_eq!(BetaRange::new(1.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(BetaRange::new(0.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(BetaRange::new(-1.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(BetaRange::new(2.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(
            BetaGrid::new(BetaRange::DEFAULT, 1, 0.0, 2.0),
            Err(Error::BetaGridPoints { points: 1 })
        );
        let good = [comparison(Vec4::X, Preference::A)];
        let mut logp = [7.0f32; 61];
        let grid = BetaGrid::DEFAULT;
        assert!(matches!(
            fit_bayes(&w, &[], &grid, &mut ws, &mut logp),
            Err(Error::EmptyCalibration)
        ));
        assert_eq!(logp, [7.0; 61]);
        let mut short = [7.0f32; 60];
        assert!(matches!(
            fit_bayes(&w, &good, &grid, &mut ws, &mut short),
            Err(Error::LengthMismatch { .. })
        ));
        assert_eq!(short, [7.0; 60]);
        let mixed = [
            good[0],
            CalibrationObservation {
                reward: Vec4::X,
                answer: CalibrationAnswer::EStop {
                    traj: traj(&[0, 1], &[3]),
                    stop: 1,
                },
            },
        ];
        assert_eq!(
            fit_mle(&w, &mixed, BetaRange::DEFAULT, &mut ws),
            Err(Error::MixedFeedback)
        );
    }

    /// §7a evaluated one point at a time, without speculation or caching.
    fn fit_mle_sequential(
        world: &World,
        cal: &[CalibrationObservation],
        range: BetaRange,
        ws: &mut [Lanes],
    ) -> (f64, f64) {
        let mut f = |x: f64| {
            eval_block(
                world,
                cal,
                &[math::exp64(x) as f32; LANES],
                ws,
                &Helper::NONE,
            )[0]
        };
        let xs: [f64; SCAN_POINTS] = core::array::from_fn(|k| range.log_point(k, SCAN_POINTS));
        let fs: [f64; SCAN_POINTS] = core::array::from_fn(|k| f(xs[k]));
        let best = (0..SCAN_POINTS).fold(0, |b, k| if fs[k] >= fs[b] { k } else { b });
        let mut g = Golden::new(xs[best.saturating_sub(1)], xs[(best + 1).min(60)]);
        let (mut fc, mut fd) = (f(g.c), f(g.d));
        while g.open() {
            let up = fd >= fc;
            let (g2, x) = g.step(up);
            if up {
                fc = fd;
                fd = f(x);
            } else {
                fd = fc;
                fc = f(x);
            }
            g = g2;
        }
        let mid = 0.5 * (g.lo + g.hi);
        (mid, f(mid))
    }

    #[test]
    fn speculative_golden_section_equals_the_sequential_search_exactly() {
        // Demonstrations under two rewards on the 3 x 1 line: both searches
        // must end on the same midpoint, bit for bit.
        let w = line();
        // Under r1 = (1, -1) staying on red is optimal: d1 is, d2 is not.
        let d1 = traj(&[0, 0, 0], &[0, 1]);
        let d2 = traj(&[0, 0, 1], &[2, 3]);
        let r1 = Vec4::new(1.0, -1.0, 0.0, 0.0);
        let r2 = Vec4::new(0.5, 0.2, 0.0, 0.0);
        let cal = [
            CalibrationObservation {
                reward: r1,
                answer: CalibrationAnswer::Demonstration(d1),
            },
            CalibrationObservation {
                reward: r2,
                answer: CalibrationAnswer::Demonstration(d2),
            },
            CalibrationObservation {
                reward: r1,
                answer: CalibrationAnswer::Demonstration(d2),
            },
        ];
        let mut ws = [[0.0; LANES]; 9];
        let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws).unwrap();
        let (mid, f_mid) = fit_mle_sequential(&w, &cal, BetaRange::DEFAULT, &mut ws);
        assert_eq!(fit.bound, None, "{fit:?}");
        assert_eq!(fit.beta, math::exp64(mid) as f32);
        assert_eq!(fit.log_likelihood, f_mid as f32);
    }

    #[test]
    fn forecast_batches_end_on_the_sequential_search_result_on_the_paper_world() {
        // Sampled demonstrations on the paper world, where the forecast makes
        // the batches follow the likely path: the result must still be the
        // sequential search's, bit for bit, at each rationality.
        use crate::sim::{Query, SimulatedHuman};
        let mut colours = [0u8; 100];
        crate::world::random_colours(3, &mut colours);
        let w = World::paper(&colours);
        let mut ws = std::boxed::Box::new(plan::workspace());
        let mut table = std::vec![0.0f32; plan::value_table_len(&w) * LANES];
        let rewards = [
            Vec4::new(0.6, -0.2, 0.7, 0.3),
            Vec4::new(-0.5, 0.5, 0.1, -0.7),
        ];
        for (seed, beta) in [(1u64, 0.3f32), (2, 2.0), (3, 20.0)] {
            let person = SimulatedHuman::rational(rewards[0], [beta; 4]).unwrap();
            let mut rng = crate::rng::SplitMix64::new(seed);
            let mut cal = std::vec::Vec::new();
            for (r, &reward) in rewards.iter().enumerate() {
                for j in 0..3 {
                    let d = Query::Demonstration {
                        start: 7 * r + 31 * j,
                    };
                    let c = person.calibrate(&w, reward, &d, &mut ws[..], &mut table, &mut rng);
                    cal.push(c.unwrap());
                }
            }
            let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
            let (mid, f_mid) = fit_mle_sequential(&w, &cal, BetaRange::DEFAULT, &mut ws[..]);
            assert_eq!(fit.bound, None, "{fit:?}");
            assert_eq!(fit.beta, math::exp64(mid) as f32, "beta* {beta}");
            assert_eq!(fit.log_likelihood, f_mid as f32, "beta* {beta}");
        }
    }

    #[test]
    fn comparison_mle_matches_the_closed_form_logit_solution() {
        // k of n answers prefer A with return difference d under one reward:
        // f(beta) = k log sigma(beta d) + (n - k) log sigma(-beta d), maximised
        // where sigma(beta d) = k / n, i.e. beta = logit(k / n) / d.
        let w = line();
        let reward = Vec4::new(1.0, -1.0, 0.0, 0.0); // r(A) - r(B) = 1 - (-1) = 2
        let mut cal = [comparison(reward, Preference::A); 4];
        cal[3] = comparison(reward, Preference::B);
        let mut ws = [[0.0; LANES]; 9];
        let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws).unwrap();
        let want = (3.0f64).ln() / 2.0;
        assert_eq!(fit.bound, None);
        // f is flat at its maximum: an f32 rounding delta ~ 5e-7 of f moves the
        // argmax by sqrt(2 delta / I) ~ 1e-3 in log beta (I = -f'' ~ 0.9 here).
        assert!(
            (f64::from(fit.beta) / want - 1.0).abs() < 2e-3,
            "{} vs {want}",
            fit.beta
        );
        let ll = 3.0 * (0.75f64).ln() + (0.25f64).ln();
        assert!((f64::from(fit.log_likelihood) - ll).abs() < 1e-5);
    }
}

#[cfg(all(test, feature = "std"))]
mod threaded_tests {
    use super::*;
    use crate::parallel::set_threads;
    use crate::parallel::tests::hold_thread_count;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;

    #[test]
    fn threaded_beta_fits_equal_the_serial_ones_bit_for_bit() {
        let _held = hold_thread_count();
        use crate::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, CalibrationObservation};
        use crate::sim::{Query, SimulatedHuman};
        let mut colours = [0u8; 100];
        random_colours(8, &mut colours);
        let world = World::paper(&colours);
        let mut ws = std::boxed::Box::new(plan::workspace());
        let mut table = std::vec![0.0f32; plan::value_table_len(&world)];
        let mut rng = SplitMix64::new(4);
        let person = SimulatedHuman::rational(Vec4::X, [2.0; 4]).unwrap();
        let rewards = [
            Vec4::new(0.5, -0.5, 0.5, -0.5),
            Vec4::new(-0.2, 0.9, 0.1, -0.3),
            Vec4::new(0.7, 0.1, -0.6, 0.2),
        ];
        let mut cal: std::vec::Vec<CalibrationObservation> = std::vec::Vec::new();
        for (r, &reward) in rewards.iter().enumerate() {
            for j in 0..3 {
                let q = Query::Demonstration {
                    start: (r * 3 + j) * 7,
                };
                cal.push(
                    person
                        .calibrate(&world, reward, &q, &mut ws[..], &mut table, &mut rng)
                        .unwrap(),
                );
            }
        }
        let grid = BetaGrid::default();
        let run = |threads: usize, ws: &mut [Lanes]| {
            set_threads(threads);
            let mle = fit_mle(&world, &cal, BetaRange::DEFAULT, ws).unwrap();
            let mut logp = std::vec![0.0f32; grid.len()];
            fit_bayes(&world, &cal, &grid, ws, &mut logp).unwrap();
            (mle, logp)
        };
        let (mle1, logp1) = run(1, &mut ws[..]);
        assert!(mle1.bound.is_none(), "{mle1:?}");
        for n in [2, 3] {
            let (mle, logp) = run(n, &mut ws[..]);
            assert_eq!(mle.beta.to_bits(), mle1.beta.to_bits(), "{n} threads");
            assert_eq!(mle.log_likelihood.to_bits(), mle1.log_likelihood.to_bits());
            for (a, b) in logp.iter().zip(&logp1) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }
}
