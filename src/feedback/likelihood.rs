//! The checked entry points: validate an observation, its scale and the
//! buffers, then add its log-likelihood under every hypothesis (for
//! demonstrations, on threads under `std` or on the calling thread).

#[cfg(feature = "std")]
use super::threaded::demonstrations_threaded;
use super::{
    check_scale_with, choice, comparison, demonstrations_serial, estop, theta_max, Observation,
    Preference,
};
use crate::error::{check_beta, Error};
use crate::math::Lanes;
use crate::plan;
use crate::world::{Trajectory, World};
use glam::Vec4;

/// Add `log P(obs | theta_i, beta)` to `out[i]` for every hypothesis.
/// Validates everything first; on error `out` is unchanged.
pub fn add_log_likelihoods(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    obs: &Observation<'_>,
    ws: &mut [Lanes],
    out: &mut [f32],
) -> Result<(), Error> {
    add_with_bound(world, thetas, theta_max(thetas), beta, obs, ws, out)
}

/// [`add_log_likelihoods`] given `theta_max` = [`theta_max`]`(thetas)`, for
/// callers that keep the bound between calls (the C ABI's learner).
#[doc(hidden)]
pub fn add_with_bound(
    world: &World,
    thetas: &[Vec4],
    theta_max: f32,
    beta: f32,
    obs: &Observation<'_>,
    ws: &mut [Lanes],
    out: &mut [f32],
) -> Result<(), Error> {
    check_beta(beta)?;
    obs.check(world)?;
    check_scale_with(world, theta_max, beta, obs)?;
    if out.len() != thetas.len() {
        return Err(Error::LengthMismatch {
            expected: thetas.len(),
            got: out.len(),
        });
    }
    if matches!(obs, Observation::Demonstrations(_)) {
        let needed = plan::workspace_len(world);
        if ws.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "ws",
                needed,
                got: ws.len(),
            });
        }
    }
    add_validated(world, thetas, beta, obs, ws, out);
    Ok(())
}

/// [`add_log_likelihoods`] after its checks passed for these arguments (or
/// for the same observation, lengths and workspace at a beta that
/// [`check_scale`](super::check_scale) accepted): the accumulation alone,
/// for callers that add one observation several times (a beta grid) or
/// validated it already.
/// Inlined, so that a checked update keeps one stack frame (the checks' and
/// the kernels' locals share it) as before the split.
#[inline(always)]
pub(crate) fn add_validated(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    obs: &Observation<'_>,
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    match *obs {
        Observation::Demonstrations(demos) => {
            demonstrations(world, thetas, beta, demos, ws, out);
        }
        Observation::Comparison { a, b, preferred } => {
            let (fa, fb) = (world.features(a, 1.0), world.features(b, 1.0));
            let (win, lose) = match preferred {
                Preference::A => (fa, fb),
                Preference::B => (fb, fa),
            };
            comparison(thetas, beta, &win, &lose, world.goal_reward(), out);
        }
        Observation::EStop { traj, stop } => estop(world, thetas, beta, traj, stop, out),
        Observation::Choice { options, chosen } => {
            choice(thetas, beta, options, chosen, world.goal_reward(), out);
        }
    }
}

/// Demonstrations: one backward pass per block of [`LANES`](crate::math::LANES) hypotheses; at
/// each time `t` the log-policy is read at the demonstrations' own `s_t`.
/// Inputs validated by the caller; `ws` holds `3 * S` lanes.
pub(crate) fn demonstrations(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    #[cfg(feature = "std")]
    {
        if demonstrations_threaded(world, thetas, beta, demos, out) {
            return;
        }
    }
    demonstrations_serial(world, thetas, beta, demos, ws, out);
}
