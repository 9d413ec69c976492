//! Metrics of an estimate against the true reward (MODEL.md §10).

use crate::error::Error;
use crate::math::Lanes;
use crate::plan::{self, HardValues};
use crate::world::{World, MAX_CELLS};
use glam::Vec4;

/// Expected returns from the start cell and the derived metrics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Regret {
    /// Return of the hard-optimal policy for the true reward.
    pub r_true: f32,
    /// Return, under the true reward, of the hard-optimal policy for the estimate.
    pub r_hat: f32,
    /// Return of the uniform random policy.
    pub r_rand: f32,
    /// `1 - (R_hat - R_rand) / (R_true - R_rand)`, 0 for a degenerate reward.
    pub normalised: f32,
}

/// Normalised regret of `theta_hat` against `theta_star` from `start`, with a
/// `2 * S` lane workspace.
pub fn regret(
    world: &World,
    theta_star: Vec4,
    theta_hat: Vec4,
    start: usize,
    ws: &mut [Lanes],
) -> Result<Regret, Error> {
    if start >= world.cells() {
        return Err(Error::StartOutOfRange { cell: start });
    }
    let mut value = [0.0f32; MAX_CELLS];
    let mut greedy = [0u8; MAX_CELLS];
    let mut greedy_return = [0.0f32; MAX_CELLS];
    let mut uniform_return = [0.0f32; MAX_CELLS];
    plan::hard_backward(
        world,
        theta_star,
        theta_star,
        ws,
        HardValues {
            value: &mut value,
            greedy: &mut greedy,
            greedy_return: &mut greedy_return,
            uniform_return: &mut uniform_return,
        },
    )?;
    // The return of the greedy policy itself (not max_a Q): R_true and R_hat are
    // then the same computation, so theta_hat = theta_star gives regret 0 exactly.
    let r_true = greedy_return[start % MAX_CELLS];
    let r_rand = uniform_return[start % MAX_CELLS];
    plan::hard_backward(
        world,
        theta_hat,
        theta_star,
        ws,
        HardValues {
            value: &mut value,
            greedy: &mut greedy,
            greedy_return: &mut greedy_return,
            uniform_return: &mut uniform_return,
        },
    )?;
    let r_hat = greedy_return[start % MAX_CELLS];
    let span = r_true - r_rand;
    let normalised = if span.abs() <= 1.0e-6 * r_true.abs().max(1.0) {
        0.0
    } else {
        1.0 - (r_hat - r_rand) / span
    };
    Ok(Regret {
        r_true,
        r_hat,
        r_rand,
        normalised,
    })
}

/// Reward MSE `|theta_hat - theta_star|^2`.
pub fn reward_mse(theta_star: Vec4, theta_hat: Vec4) -> f32 {
    (theta_hat - theta_star).length_squared()
}
