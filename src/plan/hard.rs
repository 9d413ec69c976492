//! Hard value iteration (MODEL.md §4): the greedy policy with its tie
//! tolerance, evaluated with the uniform policy in one backward pass.

use super::ZERO;
use crate::error::Error;
use crate::math::Lanes;
use crate::world::{World, ACTIONS};
use glam::Vec4;

/// Tie tolerance of the hard greedy policy (§4).
#[inline]
pub fn tie_tolerance(max_q: f32) -> f32 {
    1.0e-5 * max_q.abs().max(1.0)
}

/// The greedy action: the lowest index with `Q >= max Q - tolerance`.
#[inline]
pub fn greedy_action(q: &[f32; ACTIONS]) -> usize {
    let m = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let tol = tie_tolerance(m);
    q.iter().position(|&x| x >= m - tol).unwrap_or(0)
}

/// Results of a hard planning pass at time 0, per cell.
pub struct HardValues<'a> {
    /// Hard-optimal values `V_0` under the planning reward.
    pub value: &'a mut [f32],
    /// Greedy action at time 0.
    pub greedy: &'a mut [u8],
    /// Expected return of the greedy policy, under the evaluation reward.
    pub greedy_return: &'a mut [f32],
    /// Expected return of the uniform policy, under the evaluation reward.
    pub uniform_return: &'a mut [f32],
}

/// Hard value iteration for `plan_theta` (§4), evaluating its greedy policy
/// and the uniform policy under `eval_theta` in the same backward pass.
/// Uses lanes 0..4 of a `2 * S` workspace. Output slices must hold `S` cells.
pub fn hard_backward(
    world: &World,
    plan_theta: Vec4,
    eval_theta: Vec4,
    ws: &mut [Lanes],
    out: HardValues<'_>,
) -> Result<(), Error> {
    let s = world.cells();
    if ws.len() < 2 * s {
        return Err(Error::BufferTooSmall {
            buffer: "ws",
            needed: 2 * s,
            got: ws.len(),
        });
    }
    for (buffer, len) in [
        ("out.value", out.value.len()),
        ("out.greedy", out.greedy.len()),
        ("out.greedy_return", out.greedy_return.len()),
        ("out.uniform_return", out.uniform_return.len()),
    ] {
        if len < s {
            return Err(Error::BufferTooSmall {
                buffer,
                needed: s,
                got: len,
            });
        }
    }
    if !plan_theta.is_finite() || !eval_theta.is_finite() {
        return Err(Error::NotFinite);
    }
    // Lane 0: V_plan; lane 1: greedy policy under eval; lane 2: uniform under eval.
    let (cur, rest) = ws.split_at_mut(s);
    let next = &mut rest[..s];
    next.fill(ZERO);
    for t in (0..world.horizon()).rev() {
        for (cell, c) in cur.iter_mut().enumerate() {
            let moves = world.moves(cell);
            let mut q_plan = [0.0f32; ACTIONS];
            let mut q_eval = [0.0f32; ACTIONS];
            for a in 0..ACTIONS {
                for (b, &n) in moves.iter().enumerate() {
                    let p = world.move_prob(a, b);
                    let vn = next.get(n).copied().unwrap_or(ZERO);
                    q_plan[a] += p * (world.landing_reward(plan_theta, cell, n) + vn[0]);
                    q_eval[a] += p * (world.landing_reward(eval_theta, cell, n) + vn[1]);
                }
            }
            let mut q_rand = [0.0f32; ACTIONS];
            for (a, qr) in q_rand.iter_mut().enumerate() {
                for (b, &n) in moves.iter().enumerate() {
                    let vn = next.get(n).copied().unwrap_or(ZERO);
                    *qr +=
                        world.move_prob(a, b) * (world.landing_reward(eval_theta, cell, n) + vn[2]);
                }
            }
            let g = greedy_action(&q_plan);
            c[0] = q_plan.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            c[1] = q_eval[g];
            c[2] = q_rand.iter().sum::<f32>() * 0.25;
            if t == 0 {
                if let Some(x) = out.greedy.get_mut(cell) {
                    *x = g as u8;
                }
            }
        }
        next.copy_from_slice(cur);
    }
    for cell in 0..s {
        let v = next.get(cell).copied().unwrap_or(ZERO);
        if let (Some(a), Some(b), Some(c)) = (
            out.value.get_mut(cell),
            out.greedy_return.get_mut(cell),
            out.uniform_return.get_mut(cell),
        ) {
            *a = v[0];
            *b = v[1];
            *c = v[2];
        }
    }
    Ok(())
}
