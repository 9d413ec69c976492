//! One backward pass per distinct calibration reward: the summed
//! log-policies of every demonstration given under that reward, for a block
//! of betas. The likelihood passes run it on the calling thread, and the
//! helper-thread pair shares a batch of them.

use super::{CalibrationAnswer, CalibrationObservation};
use crate::math::{Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::world::World;
use glam::Vec4;

/// Whether observation `i` is a demonstration and the first of its reward.
#[cfg(feature = "std")]
pub(super) fn is_first_demo_reward(calibration: &[CalibrationObservation], i: usize) -> bool {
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
pub(super) fn demo_reward_pass(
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

/// Whether two rewards are the same bit for bit (a calibration reward is
/// given, not computed, so equal rewards are equal bits).
pub(super) fn same_reward(a: Vec4, b: Vec4) -> bool {
    a.to_array()
        .iter()
        .zip(b.to_array().iter())
        .all(|(x, y)| x.to_bits() == y.to_bits())
}
