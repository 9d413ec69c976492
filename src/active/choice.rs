//! The exact EIG of general choices (a softmax over the options), also the
//! softmax kernel of any choice among at most [`MAX_OPTIONS`] outcomes.

use super::{finish, hsum, Belief, HypBlock, FLUSH_BLOCKS, ZERO};
use crate::error::{check_beta, Error};
use crate::feedback::MAX_OPTIONS;
use crate::math::{self, per_lane, Lanes, LANES};
use crate::world::{Features, World};

/// `fast_exp` over a flat slice. The loop vectoriser handles the clamp and
/// selects that an eight-lane straight-line block would leave scalar on
/// baseline x86-64, so every exponential of the kernels goes through here.
fn exp_flat(xs: &mut [f32]) {
    for x in xs {
        *x = math::fast_exp(*x);
    }
}

/// Exact EIG of a softmax choice among `n` outcomes whose per-lane logits
/// `fill` writes into its slice (`2 <= n <= MAX_OPTIONS`).
fn softmax_kernel(
    belief: &Belief<'_>,
    n: usize,
    mut fill: impl FnMut(&HypBlock, &mut [Lanes]),
) -> f32 {
    if n < 2 {
        return 0.0;
    }
    let n = n.min(MAX_OPTIONS);
    let mut x = [ZERO; MAX_OPTIONS];
    let mut mix = [0.0f64; MAX_OPTIONS];
    let mut tot_h = 0.0f64;
    for chunk in belief.blocks.chunks(FLUSH_BLOCKS) {
        let mut acc = [ZERO; MAX_OPTIONS];
        let mut acc_h = ZERO;
        for b in chunk {
            let xs = &mut x[..n];
            fill(b, xs);
            let mut m = [f32::NEG_INFINITY; LANES];
            for xj in xs.iter() {
                for l in 0..LANES {
                    m[l] = m[l].max(xj[l]);
                }
            }
            // z_j = x_j - m (kept in x), e_j = exp(z_j) in a flat pass.
            let mut e = [ZERO; MAX_OPTIONS];
            let es = &mut e[..n];
            for (ej, xj) in es.iter_mut().zip(xs.iter_mut()) {
                *xj = per_lane!(l => xj[l] - m[l]);
                *ej = *xj;
            }
            exp_flat(es.as_flattened_mut());
            let mut s = ZERO;
            let mut sz = ZERO;
            for (ej, zj) in es.iter().zip(xs.iter()) {
                for l in 0..LANES {
                    s[l] += ej[l];
                    sz[l] += ej[l] * zj[l];
                }
            }
            let lns = s.map(math::fast_ln);
            let scale = per_lane!(l => b.w[l] / s[l]);
            for l in 0..LANES {
                // H(P_i) = ln S - sum_j e_j z_j / S.
                acc_h[l] += b.w[l] * (lns[l] - sz[l] / s[l]);
            }
            for (a, ej) in acc.iter_mut().zip(es.iter()) {
                for l in 0..LANES {
                    a[l] += scale[l] * ej[l];
                }
            }
        }
        for (t, a) in mix.iter_mut().zip(acc.iter()).take(n) {
            *t += f64::from(hsum(a));
        }
        tot_h += f64::from(hsum(&acc_h));
    }
    finish(&mix[..n], tot_h, belief.total)
}

/// EIG of a general choice among validated options.
pub(super) fn choice_kernel(
    belief: &Belief<'_>,
    beta: f32,
    options: &[Features],
    goal_reward: f32,
) -> f32 {
    softmax_kernel(belief, options.len(), |b, xs| {
        let eb = per_lane!(i => beta * b.beta[i]);
        for (xj, o) in xs.iter_mut().zip(options) {
            let g = goal_reward * o.goal;
            *xj = per_lane!(i => eb[i] * (b.theta[0][i] * o.phi.x
                + b.theta[1][i] * o.phi.y
                + b.theta[2][i] * o.phi.z
                + b.theta[3][i] * o.phi.w
                + g));
        }
    })
}

/// Exact EIG of a general choice among `options` with rationality `beta`.
pub fn eig_choice(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    options: &[Features],
) -> Result<f32, Error> {
    check_beta(beta)?;
    check_options(options)?;
    Ok(choice_kernel(belief, beta, options, world.goal_reward()))
}

pub(super) fn check_options(options: &[Features]) -> Result<(), Error> {
    if options.is_empty() || options.len() > MAX_OPTIONS {
        return Err(Error::OptionCount {
            options: options.len(),
            max: MAX_OPTIONS,
        });
    }
    if options.iter().any(|o| !o.is_finite()) {
        return Err(Error::NotFinite);
    }
    Ok(())
}
