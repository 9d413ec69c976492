//! The sampling pass of the demonstration estimator: per block of sampled
//! hypotheses one backward pass that records `V_{t+1}`, then each sample
//! drawn forward through the noisy dynamics.

use super::likelihood::split_lanes;
#[cfg(feature = "std")]
use super::threaded::sampling_pass_threaded;
use super::DemoSample;
use crate::active::Belief;
use crate::error::Error;
use crate::math::{self, Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::rng::sample_weights;
use crate::world::{World, ACTIONS};
use glam::Vec4;
use rand_core::RngCore;

/// Run one sampling pass: for every block that holds sampled hypotheses, a
/// backward pass that records `V_{t+1}`, then every sample of that block
/// drawn forward through the noisy dynamics; `emit(k, slot, t, s, a, next)`
/// for every step of sample `k`. Samples must be sorted by hypothesis.
pub(in crate::active) fn sampling_pass(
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

/// Up to [`LANES`] distinct sampled hypotheses, packed densely into lanes
/// (at most `ceil(distinct / LANES)` backward passes), and their samples
/// `k0..k1`.
pub(super) struct SampleGroup {
    k0: usize,
    pub(super) k1: usize,
    hyps: [u32; LANES],
    count: usize,
    thetas: [Vec4; LANES],
    betas: [f32; LANES],
    pub(super) params: LaneParams,
}

impl SampleGroup {
    pub(super) fn new(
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
    pub(super) fn draw(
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
pub(super) fn record_values(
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
