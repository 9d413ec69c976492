//! Soft values of one agent at every time, and its policy read from them
//! (what a forward sampler needs).

use super::backup::{backup_value, max_and_log_sum_exp, q_from_moves};
use super::{soft_backward, Agent, LaneParams, ZERO};
use crate::error::Error;
use crate::math::{Lanes, LANES};
use crate::world::{World, ACTIONS};

/// Length of a value table for [`soft_value_table`]: `(T + 1) * S`.
pub fn value_table_len(world: &World) -> usize {
    (world.horizon() + 1) * world.cells()
}

/// Soft values of one hypothesis at every time: `table[t * S + s] = V_t(s)`
/// for `t = 0..=T`. With it, [`log_policy_from_table`] gives `pi_t` at any
/// `(t, s)`, which a forward sampler needs. `ws` is a
/// [`workspace_len`](super::workspace_len) workspace.
pub fn soft_value_table(
    world: &World,
    agent: &Agent,
    ws: &mut [Lanes],
    table: &mut [f32],
) -> Result<(), Error> {
    let spec = &agent.spec;
    let s = world.cells();
    let needed = value_table_len(world);
    if table.len() < needed {
        return Err(Error::BufferTooSmall {
            buffer: "table",
            needed,
            got: table.len(),
        });
    }
    let params = LaneParams::new(&[agent.theta], &[agent.beta])?;
    let horizon = world.horizon();
    if let Some(last) = table.get_mut(horizon * s..(horizon + 1) * s) {
        last.fill(0.0);
    }
    soft_backward(world, &params, spec, ws, |t, view| {
        // V_{t+1} is what the view holds; V_0 is copied after the pass.
        if t + 1 < horizon {
            if let Some(row) = table.get_mut((t + 1) * s..(t + 2) * s) {
                for (cell, v) in row.iter_mut().enumerate() {
                    *v = view.next_value(cell)[0];
                }
            }
        }
    })?;
    if let Some(row) = table.get_mut(..s) {
        for (v, w) in row.iter_mut().zip(ws.iter()) {
            *v = w[0];
        }
    }
    Ok(())
}

/// `log pi_t(. | cell)` for one agent from a table of [`soft_value_table`]
/// (same agent). `t < T`, `cell < S`.
pub fn log_policy_from_table(
    world: &World,
    agent: &Agent,
    table: &[f32],
    t: usize,
    cell: usize,
) -> [f32; ACTIONS] {
    let (theta, beta, spec) = (agent.theta, agent.beta, &agent.spec);
    let s = world.cells();
    let v_next = |n: usize| table.get((t + 1) * s + n).copied().unwrap_or(0.0);
    let q: [Lanes; ACTIONS] = if cell == world.goal() {
        let vg = [v_next(cell); LANES];
        [backup_value(spec, &ZERO, &vg, spec.gamma); ACTIONS]
    } else {
        let y = world.moves(cell).map(|n| {
            let r = if n == world.goal() {
                world.goal_reward()
            } else {
                theta[world.colour(n) & 3]
            };
            backup_value(spec, &[r; LANES], &[v_next(n); LANES], spec.gamma)
        });
        q_from_moves(world, spec, &y)
    };
    let (m, lse) = max_and_log_sum_exp(&q, &[beta; LANES]);
    q.map(|qa| beta * (qa[0] - m[0]) - lse[0])
}
