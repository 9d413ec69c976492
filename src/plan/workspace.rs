//! Workspaces of a backward pass: `3 * S` lanes in caller memory.

use crate::math::{Lanes, LANES};
use crate::world::{World, MAX_CELLS};

/// Lanes of workspace a backward pass needs for a world: `3 * S` (the value,
/// the backed-up successor values, and their exponentials).
pub fn workspace_len(world: &World) -> usize {
    3 * world.cells()
}

/// Lanes of a workspace large enough for any world.
pub const WORKSPACE_LANES: usize = 3 * MAX_CELLS;

/// A workspace large enough for any world (24 KiB at 8 lanes); a firmware that knows its
/// world passes a slice of [`workspace_len`] lanes instead.
pub type Workspace = [Lanes; WORKSPACE_LANES];

/// A zeroed [`Workspace`].
pub const fn workspace() -> Workspace {
    [[0.0; LANES]; WORKSPACE_LANES]
}
