//! General choices: `beta r_j - log sum_k exp(beta r_k)` per hypothesis,
//! and the scalar references.

use super::MAX_OPTIONS;
use crate::math::{self, load, map2, store, Lanes, Quads, LANES, QUADS};
use crate::world::Features;
use glam::Vec4;

/// General choice: `beta r_j - log sum_k exp(beta r_k)` per hypothesis.
pub(crate) fn choice(
    thetas: &[Vec4],
    beta: f32,
    options: &[Features],
    chosen: usize,
    goal_reward: f32,
    out: &mut [f32],
) {
    let Some(pick) = options.get(chosen) else {
        return;
    };
    for (block, out_block) in thetas.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let mut th = [Vec4::ZERO; LANES];
        for (t, b) in th.iter_mut().zip(block) {
            *t = *b;
        }
        let lp = choice_lanes(&th, beta, options, pick, goal_reward);
        for (o, v) in out_block.iter_mut().zip(lp) {
            *o += v;
        }
    }
}

/// Log-probability of option `pick` among `options` (at most
/// [`MAX_OPTIONS`]; more are ignored) for a block of hypotheses.
#[doc(hidden)]
#[inline]
pub fn choice_lanes(
    th: &[Vec4; LANES],
    beta: f32,
    options: &[Features],
    pick: &Features,
    goal_reward: f32,
) -> Lanes {
    // Colour weights as rows over the block (structure of arrays).
    let mut rows = [[0.0f32; LANES]; 4];
    for (l, t) in th.iter().enumerate() {
        for (c, row) in rows.iter_mut().enumerate() {
            row[l] = t[c];
        }
    }
    let rows = rows.map(|r| load(&r));
    let ret = |f: &Features| -> Quads {
        let g = beta * goal_reward * f.goal;
        let mut acc = [Vec4::splat(g); QUADS];
        for (c, row) in rows.iter().enumerate() {
            let w = beta * f.phi[c];
            acc = map2(&acc, row, |a, r| a + r * w);
        }
        acc
    };
    let n = options.len().min(MAX_OPTIONS);
    let mut scaled = [[0.0f32; LANES]; MAX_OPTIONS];
    let mut m = [Vec4::NEG_INFINITY; QUADS];
    for (slot, f) in scaled.iter_mut().zip(options) {
        let r = ret(f);
        m = map2(&m, &r, Vec4::max);
        store(slot, &r);
    }
    for slot in scaled.iter_mut().take(n) {
        store(slot, &map2(&load(slot), &m, |r, m| r - m));
    }
    let flat = scaled.as_flattened_mut();
    let used = flat.len().min(n * LANES);
    for x in flat.iter_mut().take(used) {
        *x = math::fast_exp(*x);
    }
    let mut sum = [Vec4::ZERO; QUADS];
    for slot in scaled.iter().take(n) {
        sum = map2(&sum, &load(slot), |a, b| a + b);
    }
    let mut sum_l = [0.0f32; LANES];
    store(&mut sum_l, &sum);
    let lse = load(&math::ln_lanes(&sum_l));
    let rp = ret(pick);
    let lp = map2(&map2(&rp, &m, |a, b| a - b), &lse, |a, b| a - b);
    let mut out = [0.0f32; LANES];
    store(&mut out, &lp);
    out
}

/// Scalar reference: `log P(j)` of a softmax choice over returns `r`.
pub fn choice_log_prob(beta: f32, returns: &[f32], j: usize) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for &r in returns {
        m = m.max(beta * r);
    }
    let s: f32 = returns.iter().map(|&r| math::exp(beta * r - m)).sum();
    returns
        .get(j)
        .map_or(f32::NEG_INFINITY, |&r| beta * r - m - math::ln(s))
}
