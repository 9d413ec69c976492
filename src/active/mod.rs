//! Choosing the next question (MODEL.md §9, §9b): the expected information
//! gain (EIG) of a design under the current belief, for every feedback type,
//! with each type's own rationality; candidate designs; a selector across
//! types; active calibration of `beta`; and a select → ask → update loop.
//!
//! A [`Belief`] is a weighted set of hypotheses `(theta_i, beta_i)` laid out
//! in [`LANES`]-wide blocks (structure of arrays), prepared once per round
//! from a posterior (rewards, one beta per type) or from a grid posterior
//! over `beta` with a known reward (calibration, §9b). Every EIG streams over
//! the blocks:
//!
//! - comparisons, e-stops and general choices are exact, one pass over the
//!   hypotheses with `O(outcomes)` accumulators:
//!   `EIG = H(sum_i w_i P_i) - sum_i w_i H(P_i)`;
//! - demonstrations use the Rao–Blackwellised Monte Carlo estimator of §9:
//!   `M` draws `i_m ~ w`, `xi_m ~ pi_{theta_{i_m}}`, and the average of
//!   `KL(p(.|xi_m) || w)`. One backward pass per block of hypotheses serves
//!   every start state and every sample; each sample's KL is accumulated
//!   online (a running log-sum-exp and a weighted sum of log-likelihoods,
//!   rescaled like an online softmax), so nothing of size `N x samples` exists.
//!
//! One job per file: `belief` (the weighted hypotheses in blocks), the exact
//! EIGs `comparison`, `estop` and `choice`, the demonstration estimator
//! `demo` (its sampling and likelihood passes, and their threaded copies),
//! `candidates` (generated trajectories and pairs), `select` (offers and the
//! selector), `learner` (the select → ask → update loop) and `beta_grid`
//! (active calibration of beta on a grid, §9b). Everything public is
//! re-exported here: the paths are `betafit::active::X`.

mod belief;
mod beta_grid;
mod candidates;
mod choice;
mod comparison;
mod demo;
mod estop;
mod learner;
mod select;

pub use crate::feedback::{Answer, Query};
/// The default beta grid's constants, defined once in [`crate::fit`] (§7b).
pub use crate::fit::{BETA_GRID_POINTS, BETA_MAX, BETA_MIN, BETA_PRIOR_SD};
pub use belief::{blocks_needed, Belief, HypBlock, UNIT_BETAS};
pub use beta_grid::{beta_grid, beta_grid_quantile, beta_grid_update, beta_log_prior};
pub use candidates::{all_pairs, consecutive_pairs, generate_trajectories};
pub use choice::eig_choice;
pub use comparison::{eig_comparison, eig_comparisons};
pub use demo::{
    demo_lanes_len, demo_scratch_bytes, eig_demonstrations, DemoEig, DemoSample, DemoScratch,
};
pub use estop::{eig_estop, eig_estops};
pub use learner::{ActiveLearner, Respondent, Round, RoundScratch};
pub use select::{select, Best, Candidates, Offer, Selection};

use crate::error::Error;
use crate::math::{self, Lanes, LANES};

/// `starts.len() * samples` (or its steps) does not fit a `usize`.
const OVERFLOW: Error = Error::Parameter {
    what: "starts.len() * samples overflows",
};

/// Samples per start state of the demonstration estimator unless told (§9).
pub const DEFAULT_SAMPLES: usize = 8;

/// Blocks whose lane accumulators are summed before they are added to the
/// `f64` totals (keeps the f32 sums short).
const FLUSH_BLOCKS: usize = 16;

const ZERO: Lanes = [0.0; LANES];

/// `H(q) - hbar` for mixture masses `q` (scaled by `total`), clipped at 0.
fn finish(mix: &[f64], hbar: f64, total: f64) -> f32 {
    let mut h = 0.0f64;
    for &q in mix {
        let q = q / total;
        if q > 0.0 {
            h -= q * math::ln64(q);
        }
    }
    ((h - hbar / total).max(0.0)) as f32
}

#[inline(always)]
fn hsum(x: &Lanes) -> f32 {
    x.iter().sum()
}

/// Run `f` on `designs` and their outputs `out`: on the calling thread, or
/// under `std`, when `designs x blocks` evaluations give each thread at least
/// `min_per_thread`, on contiguous shares, one per thread (the calling thread
/// takes the first). Each design's value comes from the same code either way,
/// so the results are the same bits for any number of threads.
fn over_designs<D: Sync, O: Send>(
    designs: &[D],
    out: &mut [O],
    blocks: usize,
    min_per_thread: usize,
    f: impl Fn(&[D], &mut [O]) + Sync,
) {
    #[cfg(feature = "std")]
    {
        let work = designs.len().saturating_mul(blocks);
        let threads = crate::parallel::threads().min(work / min_per_thread.max(1));
        if threads > 1 {
            let per = designs.len().div_ceil(threads).max(1);
            let f = &f;
            std::thread::scope(|scope| {
                let mut parts = out.chunks_mut(per).zip(designs.chunks(per));
                let first = parts.next();
                for (o, d) in parts {
                    scope.spawn(move || f(d, o));
                }
                if let Some((o, d)) = first {
                    f(d, o);
                }
            });
            return;
        }
    }
    #[cfg(not(feature = "std"))]
    let _ = (blocks, min_per_thread);
    f(designs, out);
}

#[cfg(test)]
mod tests {
    use crate::rng::SplitMix64;
    use crate::world::{Trajectory, World};
    use glam::Vec4;
    use rand_core::RngCore;

    /// A paper world, 203 hypotheses with uneven weights (a padded last
    /// block, odd block count), and full-length trajectories.
    pub(super) fn kernel_case() -> (
        World,
        std::vec::Vec<Vec4>,
        std::vec::Vec<f32>,
        std::vec::Vec<Trajectory>,
    ) {
        let mut colours = [0u8; 100];
        crate::world::random_colours(9, &mut colours);
        let world = World::paper(&colours);
        let n = 203;
        let mut thetas = std::vec![Vec4::ZERO; n];
        crate::posterior::super_fibonacci(&mut thetas);
        let logw: std::vec::Vec<f32> = (0..n).map(|i| -0.05 * (i % 23) as f32).collect();
        let mut rng = SplitMix64::new(5);
        let trajs = (0..6)
            .map(|k| {
                let mut t = Trajectory::at((k * 7) as u16);
                let mut s = k * 7;
                while t.len() < world.horizon() && s != world.goal() {
                    let a = (rng.next_u32() % 4) as usize;
                    s = world.moves(s)[a];
                    t.push(a as u8, s as u16).unwrap();
                }
                t
            })
            .collect();
        (world, thetas, logw, trajs)
    }
}
