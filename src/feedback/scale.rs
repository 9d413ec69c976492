//! Scale checks: refuse finite inputs whose scaled returns could overflow in
//! f32.

use super::Observation;
use crate::error::Error;
use crate::world::World;
use glam::Vec4;

/// Largest `beta * |return|` (and, for demonstrations, `T ln 4 / beta`) that
/// [`add_log_likelihoods`](super::add_log_likelihoods) accepts. Beyond it,
/// f32 sums of scaled returns or soft values may overflow to infinity and
/// `inf - inf` gives NaN weights.
/// Sensible inputs (`beta <= 1e3`, unit rewards, `T <= 64`) stay below 1e6.
pub const MAX_SCALED_RETURN: f32 = 1.0e30;

/// Reject finite inputs whose scaled returns could overflow: a bound on
/// `|return|` of anything the observation compares, times beta.
pub(crate) fn check_scale(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    obs: &Observation<'_>,
) -> Result<(), Error> {
    check_scale_with(world, theta_max(thetas), beta, obs)
}

/// Largest `|theta_c|` over hypotheses and colours (what [`check_scale`]
/// bounds returns with; a [`crate::Posterior`] keeps it, since its
/// hypotheses cannot change).
pub(crate) fn theta_max(thetas: &[Vec4]) -> f32 {
    // Four independent accumulators so that the maximum vectorises.
    let mut acc = [Vec4::ZERO; 4];
    let (quads, rest) = thetas.as_chunks::<4>();
    for q in quads {
        for (a, t) in acc.iter_mut().zip(q) {
            *a = a.max(t.abs());
        }
    }
    for t in rest {
        acc[0] = acc[0].max(t.abs());
    }
    acc[0].max(acc[1]).max(acc[2].max(acc[3])).max_element()
}

/// [`check_scale`] given [`theta_max`] of the hypotheses.
pub(crate) fn check_scale_with(
    world: &World,
    theta_max: f32,
    beta: f32,
    obs: &Observation<'_>,
) -> Result<(), Error> {
    let per_landing = theta_max + world.goal_reward().abs();
    let ret = match *obs {
        Observation::Demonstrations(_) => world.horizon() as f32 * per_landing,
        Observation::Comparison { a, b, .. } => (a.len() + b.len()) as f32 * per_landing,
        Observation::EStop { traj, .. } => traj.len() as f32 * per_landing,
        Observation::Choice { options, .. } => options
            .iter()
            .map(|o| {
                o.phi.abs().element_sum() * theta_max + o.goal.abs() * world.goal_reward().abs()
            })
            .fold(0.0f32, f32::max),
    };
    let scaled = beta * ret;
    if scaled.is_nan() || scaled > MAX_SCALED_RETURN {
        return Err(Error::NotFinite);
    }
    if matches!(obs, Observation::Demonstrations(_))
        && beta > 0.0
        && world.horizon() as f32 * core::f32::consts::LN_2 * 2.0 / beta > MAX_SCALED_RETURN
    {
        return Err(Error::Beta);
    }
    Ok(())
}
