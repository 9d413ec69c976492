//! A host-side cache of log-policies for one beta (MODEL.md §4–5): build once,
//! then every demonstration update is a sum of cached numbers.
//!
//! A demonstration's log-likelihood under hypothesis `i` is
//! `sum_t log pi_t(a_t | s_t; theta_i, beta)`. For a fixed beta (a fitted
//! `beta_hat`) the log-policies do not depend on the demonstration, so a host
//! that updates with many demonstrations can run the backward pass once per
//! block of hypotheses, store `log pi_t(a | s)` for every `(t, s, a)`, and then
//! update in `O(N L)` additions instead of `O(N T S)` planning work.
//!
//! The table lives in caller memory: [`policy_cache_len`] floats, `N T S 4`,
//! indexed `[t][s][a][i]` so that one step reads `N` consecutive floats. For
//! the paper's configuration (`N = 1000`, `T = 25`, `S = 100`) that is
//! 10 M floats, **40 MB**: a host feature, not for a microcontroller (which
//! streams with [`Posterior::update`](crate::Posterior::update) instead).
//!
//! The cache remembers the world (a copy), the hypotheses (a shared borrow,
//! so they cannot change while the cache lives) and beta, and refuses
//! ([`Error::CacheMismatch`]) a use with any other.
//!
//! ```
//! use betafit::policy_cache::{policy_cache_len, PolicyCache};
//! use betafit::posterior::{super_fibonacci, Posterior};
//! use betafit::world::random_colours;
//! use betafit::{plan, Trajectory, Vec4, World};
//!
//! let mut colours = [0u8; 100];
//! random_colours(1, &mut colours);
//! let world = World::paper(&colours);
//! let mut thetas = vec![Vec4::ZERO; 64];
//! super_fibonacci(&mut thetas);
//! let beta_hat = 2.0;
//!
//! // Build once (caller memory: N T S 4 floats).
//! let mut table = vec![0.0f32; policy_cache_len(&world, thetas.len())];
//! let mut ws = Box::new(plan::workspace());
//! let cache = PolicyCache::build(&world, &thetas, beta_hat, &mut table, &mut ws[..])?;
//!
//! // Update with demonstrations: two steps right from cell 0.
//! let demo = Trajectory::new(&[0, 1, 2], &[3, 3])?;
//! let mut logw = vec![0.0f32; thetas.len()];
//! let mut post = Posterior::uniform(&thetas, &mut logw)?;
//! post.update_cached(&world, beta_hat, &[demo], &cache)?;
//!
//! // Another beta is refused, and the posterior is unchanged.
//! let before = post.log_weights().to_vec();
//! assert!(post.update_cached(&world, 1.0, &[demo], &cache).is_err());
//! assert_eq!(post.log_weights(), &before[..]);
//! # Ok::<(), betafit::Error>(())
//! ```

use crate::error::{check_beta, Error};
use crate::feedback::{self, Observation};
use crate::hypotheses::check_hypotheses;
use crate::math::{self, Lanes, LANES};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::world::{Trajectory, World, ACTIONS};
use glam::Vec4;

/// Floats of a policy cache for `n` hypotheses on `world`: `n T S 4`
/// (saturating; 40 MB of f32 for the paper's `N = 1000`, `T = 25`, `S = 100`).
pub fn policy_cache_len(world: &World, n: usize) -> usize {
    n.saturating_mul(world.horizon())
        .saturating_mul(world.cells())
        .saturating_mul(ACTIONS)
}

/// Largest `(total demonstration steps) * (most negative cached entry)` an
/// update accepts, so that summed log-likelihoods stay finite in f32 (whose
/// largest value is 3.4e38). Realistic inputs are below 1e6.
const MAX_SUMMED: f32 = 1.0e37;

/// Hypotheses summed per stack accumulator of an update (1 KiB).
const CHUNK: usize = 256;

/// Log-policies `log pi_t(a | s; theta_i, beta)` of every hypothesis at every
/// `(t, s, a)` for one world and one beta, unbiased planner (§4), in caller
/// memory. Build with [`PolicyCache::build`]; use with
/// [`Posterior::update_cached`](crate::Posterior::update_cached) or
/// [`PolicyCache::add_log_likelihoods`].
#[derive(Debug)]
pub struct PolicyCache<'a> {
    world: World,
    thetas: &'a [Vec4],
    beta: f32,
    /// Most negative entry, negated (`>= 0`): bounds what a step can add.
    worst: f32,
    table: &'a [f32],
}

impl<'a> PolicyCache<'a> {
    /// Fill `table` (at least [`policy_cache_len`]`(world, thetas.len())`
    /// floats; only that many are used) with the log-policies of `thetas`
    /// under `beta`, one backward pass ([`plan::soft_backward`]) per block of
    /// [`LANES`] hypotheses. `ws` is a planning workspace
    /// ([`plan::workspace_len`] lanes). The same inputs give the same bits.
    ///
    /// Inputs are checked as [`Posterior::update`](crate::Posterior::update)
    /// checks a demonstration (beta, hypotheses, scale) before anything is
    /// written. Time: about 0.1 s for the paper's configuration (some twenty
    /// streaming demonstration updates): the `T S` log-policies of every block
    /// dominate, and the 40 MB written. Single-threaded.
    pub fn build(
        world: &World,
        thetas: &'a [Vec4],
        beta: f32,
        table: &'a mut [f32],
        ws: &mut [Lanes],
    ) -> Result<Self, Error> {
        check_beta(beta)?;
        check_hypotheses(thetas)?;
        feedback::check_scale(world, thetas, beta, &Observation::Demonstrations(&[]))?;
        let needed = policy_cache_len(world, thetas.len());
        if table.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "table",
                needed,
                got: table.len(),
            });
        }
        let lanes = plan::workspace_len(world);
        if ws.len() < lanes {
            return Err(Error::BufferTooSmall {
                buffer: "ws",
                needed: lanes,
                got: ws.len(),
            });
        }
        let table = table.get_mut(..needed).unwrap_or_default();
        let n = thetas.len();
        let cells = world.cells();
        for (b, block) in thetas.chunks(LANES).enumerate() {
            let i0 = b * LANES;
            let params = LaneParams::block(block, beta);
            plan::soft_backward(world, &params, &PlanSpec::UNBIASED, ws, |t, view| {
                for cell in 0..cells {
                    let lp = view.log_policy(cell);
                    for (a, lane) in lp.iter().enumerate() {
                        let base = ((t * cells + cell) * ACTIONS + a) * n + i0;
                        let dst = table.get_mut(base..base + block.len()).unwrap_or_default();
                        for (d, &x) in dst.iter_mut().zip(lane) {
                            *d = x;
                        }
                    }
                }
            })?;
        }
        // Log-probabilities are <= 0 and, with the scale check above, finite;
        // refuse rather than hand out a table that could give NaN weights.
        let worst = most_negative(table).ok_or(Error::NotFinite)?;
        Ok(PolicyCache {
            world: *world,
            thetas,
            beta,
            worst: -worst,
            table,
        })
    }

    /// A cache over a table that [`PolicyCache::build`] filled earlier for
    /// exactly these `world`, `thetas` and `beta`, with `worst` the negated
    /// most negative entry it found (the C ABI keeps those in its own handle
    /// between calls). The caller vouches for the table's contents.
    #[doc(hidden)]
    pub fn from_parts(
        world: World,
        thetas: &'a [Vec4],
        beta: f32,
        worst: f32,
        table: &'a [f32],
    ) -> Self {
        PolicyCache {
            world,
            thetas,
            beta,
            worst,
            table,
        }
    }

    /// The negated most negative entry (`>= 0`), for [`Self::from_parts`].
    #[doc(hidden)]
    pub fn worst(&self) -> f32 {
        self.worst
    }

    /// The world the cache was built for.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The hypotheses the cache was built for.
    pub fn hypotheses(&self) -> &[Vec4] {
        self.thetas
    }

    /// The rationality the cache was built for.
    pub fn beta(&self) -> f32 {
        self.beta
    }

    /// `log pi_t(a | s)` of every hypothesis (`N` floats, hypothesis order),
    /// or `None` outside `t < T`, `s < S`, `a < 4`.
    pub fn log_policy(&self, t: usize, s: usize, a: usize) -> Option<&[f32]> {
        let cells = self.world.cells();
        if t >= self.world.horizon() || s >= cells || a >= ACTIONS {
            return None;
        }
        let n = self.thetas.len();
        let base = ((t * cells + s) * ACTIONS + a) * n;
        self.table.get(base..base + n)
    }

    /// Check that `(world, thetas, beta)` is what the cache was built for:
    /// the same world, the same hypotheses (the same slice, or equal
    /// contents), and the same beta.
    pub fn check_use(&self, world: &World, thetas: &[Vec4], beta: f32) -> Result<(), Error> {
        let same_thetas = core::ptr::eq(thetas, self.thetas) || thetas == self.thetas;
        if beta == self.beta && *world == self.world && same_thetas {
            Ok(())
        } else {
            Err(Error::CacheMismatch)
        }
    }

    /// Check everything an update needs: the use matches ([`Self::check_use`]),
    /// `out` has one entry per hypothesis, every demonstration passes
    /// [`World::check`], and their summed log-likelihoods stay finite.
    pub(crate) fn check_update(
        &self,
        world: &World,
        thetas: &[Vec4],
        beta: f32,
        demos: &[Trajectory],
        out_len: usize,
    ) -> Result<(), Error> {
        self.check_use(world, thetas, beta)?;
        if out_len != self.thetas.len() {
            return Err(Error::LengthMismatch {
                expected: self.thetas.len(),
                got: out_len,
            });
        }
        let mut steps = 0usize;
        for d in demos {
            world.check(d)?;
            steps = steps.saturating_add(d.len());
        }
        if steps as f32 * self.worst > MAX_SUMMED {
            return Err(Error::NotFinite);
        }
        Ok(())
    }

    /// Add `sum_d sum_t log pi_t(a_t | s_t)` of the demonstrations to `out[i]`
    /// for every hypothesis `i`, as
    /// [`feedback::add_log_likelihoods`] does for
    /// [`Observation::Demonstrations`] (the same sums in the same order, from
    /// log-policies of the full backward pass). `world`, `thetas` and `beta`
    /// must be those the cache was built for. On error `out` is unchanged.
    pub fn add_log_likelihoods(
        &self,
        world: &World,
        thetas: &[Vec4],
        beta: f32,
        demos: &[Trajectory],
        out: &mut [f32],
    ) -> Result<(), Error> {
        self.check_update(world, thetas, beta, demos, out.len())?;
        self.accumulate(demos, out);
        Ok(())
    }

    /// Add validated demonstrations' log-likelihoods to `out` (`N` entries):
    /// per chunk of hypotheses, a stack sum over `t = T-1 .. 0` and the
    /// demonstrations in order (the streaming pass's order), then into `out`.
    pub(crate) fn accumulate(&self, demos: &[Trajectory], out: &mut [f32]) {
        let n = self.thetas.len();
        let cells = self.world.cells();
        for (c, out_chunk) in out.chunks_mut(CHUNK).enumerate() {
            let i0 = c * CHUNK;
            let mut acc = [0.0f32; CHUNK];
            let acc = acc.get_mut(..out_chunk.len()).unwrap_or_default();
            for t in (0..self.world.horizon()).rev() {
                for d in demos.iter().filter(|d| t < d.len()) {
                    let (s, _, a) = d.step(t);
                    let base = ((t * cells + s) * ACTIONS + (a & 3)) * n + i0;
                    let row = self.table.get(base..base + acc.len()).unwrap_or_default();
                    for (x, &r) in acc.iter_mut().zip(row) {
                        *x += r;
                    }
                }
            }
            for (o, &x) in out_chunk.iter_mut().zip(acc.iter()) {
                *o += x;
            }
        }
    }
}

/// The smallest entry of a table, or `None` if any entry is NaN or infinite
/// (then `x * 0` is NaN, and so is its sum); lane-wise so that the scan of
/// the whole cache vectorises. At most 0.
fn most_negative(table: &[f32]) -> Option<f32> {
    let (chunks, rest) = table.as_chunks::<LANES>();
    let mut lo = [0.0f32; LANES];
    let mut zero = [0.0f32; LANES];
    for c in chunks {
        for l in 0..LANES {
            lo[l] = math::fmin(c[l], lo[l]);
            zero[l] += c[l] * 0.0;
        }
    }
    for &x in rest {
        lo[0] = math::fmin(x, lo[0]);
        zero[0] += x * 0.0;
    }
    if zero.iter().any(|&z| z != 0.0) {
        return None;
    }
    Some(lo.iter().copied().fold(0.0, math::fmin))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn most_negative_is_the_minimum_and_refuses_nan_and_infinities() {
        let mut xs = [0.0f32; 37];
        for (i, x) in xs.iter_mut().enumerate() {
            *x = -((i * 7 % 37) as f32) * 0.5;
        }
        assert_eq!(most_negative(&xs), Some(-18.0));
        for bad in [f32::NAN, f32::NEG_INFINITY, f32::INFINITY] {
            for at in [3, 36] {
                let mut ys = xs;
                ys[at] = bad;
                assert_eq!(most_negative(&ys), None, "{bad} at {at}");
            }
        }
        assert_eq!(most_negative(&[]), Some(0.0));
    }
}
