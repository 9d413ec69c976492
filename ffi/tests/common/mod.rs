//! What the C ABI tests share: the small 4 x 3 world most of them run on, two
//! trajectories across it, and the C forms they pass. Each test file uses
//! part of it (`mod common;`), hence `dead_code` allowed here.
#![allow(dead_code)]

use betafit_ffi::bf_trajectory;

/// Width of the small world.
pub const W: u32 = 4;
/// Height of the small world.
pub const H: u32 = 3;
/// Cells of the small world.
pub const CELLS: usize = (W * H) as usize;
/// Its colour map: every colour three times.
pub const COLOURS: [u8; CELLS] = [0, 1, 2, 3, 1, 2, 3, 0, 2, 3, 0, 1];

/// Path right along the top row, then down the last column, to the goal.
pub const PATH: [u16; 6] = [0, 1, 2, 3, 7, 11];
/// The moves of [`PATH`] (Right x 3, Down x 2).
pub const MOVES: [u8; 5] = [3, 3, 3, 1, 1];
/// Path down the first column, then right along the bottom row, to the goal.
pub const PATH_B: [u16; 6] = [0, 4, 8, 9, 10, 11];
/// The moves of [`PATH_B`] (Down x 2, Right x 3).
pub const MOVES_B: [u8; 5] = [1, 1, 3, 3, 3];

/// The C view of a trajectory's arrays.
pub fn traj(cells: &[u16], actions: &[u8]) -> bf_trajectory {
    bf_trajectory {
        cells: cells.as_ptr(),
        n_cells: cells.len(),
        actions: actions.as_ptr(),
        n_actions: actions.len(),
    }
}

/// An all-zero C object, as a caller declares one before its `_init`.
pub fn zeroed<T>() -> T {
    // SAFETY: every bf_ object is an array of u64 words; all-zero is a valid value.
    unsafe { std::mem::zeroed() }
}
