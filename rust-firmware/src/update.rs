//! The posterior update the firmware runs; `tests/rust_firmware.rs` includes
//! this file to run the same update on the host and compare.

use betafit::posterior::{super_fibonacci, Summary};
use betafit::{plan, Error, Observation, Posterior, Trajectory, Vec4, World, WorldConfig, LANES};

/// The 5 x 5 world's colours, row by row; the goal is cell 24.
const COLOURS: [u8; 25] = [
    0, 1, 2, 3, 0, //
    1, 2, 3, 0, 1, //
    2, 3, 0, 1, 2, //
    3, 0, 1, 2, 3, //
    0, 1, 2, 3, 0,
];
const HYPOTHESES: usize = 64;
const CELLS: usize = 25;

/// 64 super-Fibonacci rewards, a uniform prior, then one demonstration
/// (right, right, down, down from the top-left corner) at beta = 2; every
/// buffer on the stack (about 4 KiB).
pub fn one_update() -> Result<Summary, Error> {
    let world = World::new(&WorldConfig {
        width: 5,
        height: 5,
        colours: &COLOURS,
        goal: 24,
        eps: 0.1,
        horizon: 12,
        goal_reward: 1.0,
    })?;
    let mut thetas = [Vec4::ZERO; HYPOTHESES];
    super_fibonacci(&mut thetas);
    let mut logw = [0.0f32; HYPOTHESES];
    let mut ws = [[0.0f32; LANES]; 3 * CELLS];
    let ws = ws
        .get_mut(..plan::workspace_len(&world))
        .ok_or(Error::BufferTooSmall {
            buffer: "ws",
            needed: plan::workspace_len(&world),
            got: 3 * CELLS,
        })?;
    let mut post = Posterior::uniform(&thetas, &mut logw)?;
    let demo = Trajectory::new(&[0, 1, 2, 7, 12], &[3, 3, 1, 1])?;
    post.update(&world, 2.0, &Observation::Demonstrations(&[demo]), ws)?;
    Ok(post.summary())
}
