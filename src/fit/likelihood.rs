//! `f(beta) = sum log P(answer | theta', beta)` of a calibration set, for a
//! block of [`LANES`] betas per pass: comparisons from cached return
//! differences, demonstrations one backward pass per distinct calibration
//! reward (shared with a helper thread under `std`).

use super::calibration::{check_calibration, check_calibration_scale, check_workspace};
#[cfg(feature = "std")]
use super::pair;
use super::reward_pass::demo_reward_pass;
#[cfg(feature = "std")]
use super::reward_pass::is_first_demo_reward;
use super::reward_pass::same_reward;
use super::{CalibrationAnswer, CalibrationObservation, MAX_CALIBRATION_OPTIONS};
use crate::error::Error;
use crate::feedback::{self, Preference};
use crate::math::{self, Lanes, LANES};
use crate::world::{Features, Trajectory, World, MAX_HORIZON};
use glam::Vec4;

/// Comparisons whose return difference a [`Returns`] keeps; later ones are
/// recomputed per block (fixed capacity: no heap, 1 KiB on the stack).
const CACHED_COMPARISONS: usize = 256;

/// What does not depend on beta, computed once per fit: the return
/// difference `r_win - r_lose` of the first [`CACHED_COMPARISONS`]
/// calibration observations that are comparisons (by index), so that a
/// scan or golden-section step costs one log-sigmoid per comparison and
/// beta instead of two feature sums of trajectories.
pub(super) struct Returns {
    diffs: [f32; CACHED_COMPARISONS],
    /// Observations `0..len` are covered (`diffs[i]` is used for comparisons).
    len: usize,
    /// Every covered observation is a comparison.
    comparisons_only: bool,
}

impl Returns {
    /// Nothing cached: every block recomputes (for one-off evaluations).
    pub(super) const NONE: Returns = Returns {
        diffs: [0.0; CACHED_COMPARISONS],
        len: 0,
        comparisons_only: true,
    };

    pub(super) fn new(world: &World, calibration: &[CalibrationObservation]) -> Returns {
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
    pub(super) fn all_comparisons(&self, calibration: &[CalibrationObservation]) -> Option<&[f32]> {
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
pub(super) fn eval_block(
    world: &World,
    calibration: &[CalibrationObservation],
    betas: &Lanes,
    ws: &mut [Lanes],
    helper: &Helper<'_>,
) -> [f64; LANES] {
    eval_block_with(world, calibration, &Returns::NONE, betas, ws, helper)
}

/// [`eval_block`] with the comparisons' return differences of `cached`.
pub(super) fn eval_block_with(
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
pub(super) fn eval_blocks(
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

/// A helper thread for the demonstration passes of [`eval_block`] (under
/// `std`, when more than one thread is allowed); without one every pass
/// runs on the calling thread. The result is the same bit for bit.
pub(super) struct Helper<'h> {
    #[cfg(feature = "std")]
    pair: Option<&'h pair::Pair>,
    _life: core::marker::PhantomData<&'h ()>,
}

impl Helper<'_> {
    pub(super) const NONE: Helper<'static> = Helper {
        #[cfg(feature = "std")]
        pair: None,
        _life: core::marker::PhantomData,
    };
}

/// Run `f` with a [`Helper`] thread when it can help: `std`, more than one
/// thread allowed, and at least two distinct demonstration rewards.
pub(super) fn with_helper<R>(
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

/// `f(beta) = sum log P(answer | theta', beta)` of a calibration set at each of
/// `betas` (any number, evaluated [`LANES`] at a time), into `out`.
/// `ws` is a [`crate::plan::workspace_len`] workspace (used by demonstrations only).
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

#[cfg(test)]
mod tests {
    use super::*;

    use crate::fit::tests::{comparison, line};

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
}
