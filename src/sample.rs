//! Sampling answers from the choice models of §5 (and the dynamics of §1), for
//! simulated people and Monte Carlo estimates. Every sampler takes the
//! caller's `rand_core::RngCore`, so results are deterministic for a seed.

use crate::error::{check_beta, Error};
use crate::feedback::{Preference, MAX_OPTIONS};
use crate::math::Lanes;
use crate::plan::{self, Agent};
use crate::rng::{sample_log_weights, sample_weights};
use crate::world::{Features, Trajectory, World, ACTIONS};
use glam::Vec4;
use rand_core::RngCore;

/// Sample a demonstration of up to `T` transitions from `start` with the soft
/// policy of an agent through the noisy dynamics. It ends when it
/// enters the goal. `table` is filled by [`plan::soft_value_table`] first; use
/// [`demonstration_from_table`] to draw several from one table.
pub fn demonstration(
    world: &World,
    agent: &Agent,
    start: usize,
    ws: &mut [Lanes],
    table: &mut [f32],
    rng: &mut dyn RngCore,
) -> Result<Trajectory, Error> {
    if start >= world.cells() {
        return Err(Error::StartOutOfRange { cell: start });
    }
    plan::soft_value_table(world, agent, ws, table)?;
    Ok(demonstration_from_table(world, agent, table, start, rng))
}

/// Sample a demonstration from a filled value table (see [`demonstration`]).
/// `start` must be a cell of the world.
pub fn demonstration_from_table(
    world: &World,
    agent: &Agent,
    table: &[f32],
    start: usize,
    rng: &mut dyn RngCore,
) -> Trajectory {
    let mut traj = Trajectory::at(start as u16);
    let mut s = start;
    for t in 0..world.horizon() {
        if s == world.goal() {
            break;
        }
        let lp = plan::log_policy_from_table(world, agent, table, t, s);
        let a = sample_log_weights(&lp, rng);
        let moves = world.moves(s);
        let mut probs = [0.0f32; ACTIONS];
        for (b, p) in probs.iter_mut().enumerate() {
            *p = world.move_prob(a, b);
        }
        let next = moves[sample_weights(&probs, rng) & 3];
        if traj.push(a as u8, next as u16).is_err() {
            break;
        }
        s = next;
    }
    traj
}

/// Sample a comparison answer: A with probability `sigma(beta (r_A - r_B))`.
pub fn comparison(
    beta: f32,
    r_a: f32,
    r_b: f32,
    rng: &mut dyn RngCore,
) -> Result<Preference, Error> {
    check_beta(beta)?;
    if !(r_a.is_finite() && r_b.is_finite()) {
        return Err(Error::NotFinite);
    }
    let lp = [beta * r_a, beta * r_b];
    Ok(if sample_log_weights(&lp, rng) == 0 {
        Preference::A
    } else {
        Preference::B
    })
}

/// Sample a general choice: option `j` with probability `softmax(beta r)_j`.
pub fn choice(
    beta: f32,
    options: &[Features],
    theta: Vec4,
    goal_reward: f32,
    rng: &mut dyn RngCore,
) -> Result<usize, Error> {
    check_beta(beta)?;
    if options.is_empty() || options.len() > MAX_OPTIONS {
        return Err(Error::OptionCount {
            options: options.len(),
            max: MAX_OPTIONS,
        });
    }
    let mut logits = [0.0f32; MAX_OPTIONS];
    for (l, o) in logits.iter_mut().zip(options) {
        *l = beta * o.ret(theta, goal_reward);
        if !l.is_finite() {
            return Err(Error::NotFinite);
        }
    }
    Ok(sample_log_weights(&logits[..options.len()], rng))
}

/// Sample an e-stop time for a robot trajectory: `t` with probability
/// `softmax(beta r(xi_{0:t}))`, prefix returns discounted by `gamma`.
pub fn estop(
    world: &World,
    traj: &Trajectory,
    theta: Vec4,
    beta: f32,
    gamma: f32,
    rng: &mut dyn RngCore,
) -> Result<usize, Error> {
    world.check(traj)?;
    let mut prefix = [Features::ZERO; MAX_OPTIONS];
    let n = world.prefix_features(traj, gamma, &mut prefix)?;
    choice(beta, &prefix[..n], theta, world.goal_reward(), rng)
}
