//! Planning (MODEL.md §4): soft value iteration for blocks of hypotheses that
//! travel together in SIMD lanes, hard value iteration, policy evaluation.
//!
//! One backward pass plans [`LANES`] reward hypotheses (or beta values) at
//! once with `3 * S` lanes of workspace: the value `V_{t+1}`, the backed-up
//! successor values `Y`. A visitor sees every time step `t` after `Y` is
//! known and before `V_t` overwrites `V_{t+1}`, so that a likelihood can read
//! `log pi_t(.|s)` at the cells it needs without any table over time.
//!
//! The files: [`PlanSpec`] and [`Agent`] (`spec.rs`), [`LaneParams`]
//! (`lanes.rs`), workspaces (`workspace.rs`), the per-cell backups
//! (`backup.rs`), what a visitor sees ([`StepView`], `step.rs`), the cells a
//! pass needs (`rows.rs`), the soft backward pass and its dispatch
//! (`soft.rs`) with its row stencils (`stencil.rs`), value tables
//! (`table.rs`) and hard value iteration (`hard.rs`).

mod backup;
mod hard;
mod lanes;
mod rows;
mod soft;
mod spec;
mod stencil;
mod step;
mod table;
mod workspace;

pub use hard::{greedy_action, hard_backward, tie_tolerance, HardValues};
pub use lanes::LaneParams;
pub(crate) use rows::RowSpans;
pub(crate) use soft::{backward_rows, soft_backward_rows};
pub use soft::{soft_backward, soft_backward_portable};
pub use spec::{Agent, Bias, PlanSpec};
pub use step::StepView;
pub use table::{log_policy_from_table, soft_value_table, value_table_len};
pub use workspace::{workspace, workspace_len, Workspace, WORKSPACE_LANES};

use crate::math::{Lanes, LANES};

/// Zero in every lane.
const ZERO: Lanes = [0.0; LANES];

#[cfg(test)]
mod tests {
    use crate::world::{World, WorldConfig};

    pub(super) fn line_config() -> WorldConfig<'static> {
        // 3 x 1: colours red, blue, goal; T = 2.
        WorldConfig {
            width: 3,
            height: 1,
            colours: &[0, 1, 0],
            goal: 2,
            eps: 0.0,
            horizon: 2,
            goal_reward: 0.0,
        }
    }

    pub(super) fn line_world() -> World {
        World::new(&line_config()).unwrap()
    }
}
