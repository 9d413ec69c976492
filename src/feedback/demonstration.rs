//! Demonstrations: one backward pass per block of hypotheses, the
//! log-policy read at the demonstrated states.

use crate::math::{Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::world::{Trajectory, World};
use glam::Vec4;

/// [`demonstrations`](super::likelihood::demonstrations) on the calling
/// thread.
pub(crate) fn demonstrations_serial(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    demonstrations_blocks(world, thetas, beta, demos, ws, out, true);
}

/// Add the summed log-likelihood of validated demonstrations under each of
/// `thetas` (one rationality `beta`) to `out`, block by block on the calling
/// thread with the portable pass: no run-time SIMD dispatch even with the
/// `std` feature, so what a C host or a firmware runs (the same bits as the
/// dispatched pass). `ws` holds [`plan::workspace_len`] lanes.
#[doc(hidden)]
pub fn demonstrations_portable(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    demonstrations_blocks(world, thetas, beta, demos, ws, out, false);
}

/// The blocks of one update share the cells their passes need: found once.
fn demonstrations_blocks(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
    dispatch: bool,
) {
    let rows = demo_rows(world, demos);
    for (block, out_block) in thetas.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let params = LaneParams::block(block, beta);
        let spec = &PlanSpec::UNBIASED;
        let acc = demo_lanes(world, &params, spec, demos, &rows, ws, dispatch);
        for (o, a) in out_block.iter_mut().zip(acc) {
            *o += a;
        }
    }
}

/// Summed log-likelihood of validated demonstrations for one block of lanes
/// (hypotheses, or beta values of one hypothesis) under a planner. The pass
/// plans only the rows of the grid the demonstrations' log-policies depend on,
/// so `ws` holds no meaningful `V_0` afterwards.
#[doc(hidden)]
pub fn demonstrations_lanes(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    demos: &[Trajectory],
    ws: &mut [Lanes],
) -> Lanes {
    let rows = demo_rows(world, demos);
    demo_lanes(world, params, spec, demos, &rows, ws, true)
}

/// [`demonstrations_lanes`] on the portable pass: no run-time SIMD dispatch
/// even with the `std` feature (what a C host or a firmware runs; same bits).
#[doc(hidden)]
pub fn demonstrations_lanes_portable(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    demos: &[Trajectory],
    ws: &mut [Lanes],
) -> Lanes {
    let rows = demo_rows(world, demos);
    demo_lanes(world, params, spec, demos, &rows, ws, false)
}

/// The cells each `V_t` is needed on for the demonstrations' likelihood.
fn demo_rows(world: &World, demos: &[Trajectory]) -> plan::RowSpans {
    let mut rows = plan::RowSpans::empty();
    rows.add_all(world, demos.iter());
    rows
}

#[inline(always)]
fn demo_lanes(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    demos: &[Trajectory],
    rows: &plan::RowSpans,
    ws: &mut [Lanes],
    dispatch: bool,
) -> Lanes {
    let mut acc = [0.0f32; LANES];
    let visit = |t: usize, view: &plan::StepView<'_>| {
        for d in demos.iter().filter(|d| t < d.len()) {
            let (s, _, a) = d.step(t);
            let lp = view.log_policy(s);
            let la = lp[a & 3];
            for l in 0..LANES {
                acc[l] += la[l];
            }
        }
    };
    let _ = if dispatch {
        plan::soft_backward_rows(world, params, spec, ws, rows, visit)
    } else {
        plan::backward_rows(world, params, spec, ws, rows, visit)
    };
    acc
}
