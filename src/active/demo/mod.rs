//! The demonstration EIG: the Rao–Blackwellised Monte Carlo estimator of
//! §9 (draws `i_m ~ w`, `xi_m ~ pi_{theta_{i_m}}`, the average of
//! `KL(p(.|xi_m) || w)`). `sampling` draws the trajectories, `likelihood`
//! takes every sample's log-likelihood under every hypothesis into an online
//! softmax, and `threaded` runs both passes on threads with the same bits.

mod likelihood;
mod sampling;
#[cfg(feature = "std")]
mod threaded;

pub(super) use sampling::sampling_pass;

use super::{Belief, OVERFLOW, ZERO};
use crate::error::{check_beta, Error};
use crate::math::{self, Lanes, LANES};
use crate::plan;
use crate::rng::uniform64;
use crate::world::{World, ACTIONS, MAX_CELLS, MAX_HORIZON};
use likelihood::{likelihood_pass, step_code, step_slots, NO_STEP};
use rand_core::RngCore;

/// Online log-sum-exp state of one sample's `KL(p(.|xi) || w)` over a run
/// of hypothesis blocks: with `x_i = log w_i + ll_i - ref`,
/// `s = sum_i exp(x_i - mx)` and `u = sum_i exp(x_i - mx) (ll_i - ref)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Online {
    s: f64,
    u: f64,
    /// Running maximum of `x_i`.
    mx: f32,
}

impl Online {
    const EMPTY: Online = Online {
        s: 0.0,
        u: 0.0,
        mx: f32::NEG_INFINITY,
    };

    /// Take in the state of a later run of blocks (exact up to rounding:
    /// both sums are rescaled to the larger maximum).
    fn merge(&mut self, o: &Online) {
        if o.mx == f32::NEG_INFINITY {
            return;
        }
        if self.mx == f32::NEG_INFINITY {
            *self = *o;
            return;
        }
        if o.mx > self.mx {
            let scale = math::exp64(f64::from(self.mx) - f64::from(o.mx));
            self.s = self.s * scale + o.s;
            self.u = self.u * scale + o.u;
            self.mx = o.mx;
        } else {
            let scale = math::exp64(f64::from(o.mx) - f64::from(self.mx));
            self.s += o.s * scale;
            self.u += o.u * scale;
        }
    }
}

/// One Monte Carlo sample of the demonstration estimator (or one generated
/// candidate): its hypothesis, start, length, and the running online-softmax
/// state of its `KL(p(.|xi) || w)`. Caller storage; contents are scratch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DemoSample {
    /// Log-likelihood of the trajectory for the lanes of the current block
    /// (during the pass: `sum_t Q_t(s_t, a_t) - V_{t+1}(s_{t+1})`).
    ll: Lanes,
    /// State over the blocks of the current chunk.
    chunk: Online,
    /// State over every chunk so far, merged in chunk order.
    total: Online,
    /// The uniform that draws the hypothesis (the sort key).
    pub(in crate::active) key: f64,
    /// Log-likelihood under the generating hypothesis (a shift that keeps
    /// the sums near 1 and makes `beta = 0` give exactly 0).
    reference: f32,
    hyp: u32,
    pub(in crate::active) slot: u16,
    pub(in crate::active) cell: u16,
    len: u16,
}

impl DemoSample {
    /// An empty sample (storage initialiser).
    pub const EMPTY: DemoSample = DemoSample {
        ll: ZERO,
        chunk: Online::EMPTY,
        total: Online::EMPTY,
        key: 0.0,
        reference: 0.0,
        hyp: 0,
        slot: 0,
        cell: 0,
        len: 0,
    };
}

/// EIG estimate of one start state, with its Monte Carlo standard error
/// (`sd / sqrt(M)`; infinite when `M = 1`).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct DemoEig {
    /// Mean of `KL(p(.|xi_m) || w)` over the samples, nats.
    pub eig: f32,
    /// Standard error of that mean.
    pub std_error: f32,
}

/// Caller storage of the demonstration estimator and the trajectory generator.
#[derive(Debug)]
pub struct DemoScratch<'a> {
    /// [`demo_lanes_len`] lanes: planning workspace, a lane value table, a
    /// `Q` cache, rewards and backed-up values.
    pub lanes: &'a mut [Lanes],
    /// One per sample: `starts * M` for the estimator, `K` for the generator.
    pub samples: &'a mut [DemoSample],
    /// `T` per sample: the sampled steps, sample-major (`steps[j * T + t]`),
    /// each as `s_t * 4 + a_t`.
    pub steps: &'a mut [u16],
    /// One per start state: the estimates (also read by [`select`](fn@crate::active::select)).
    pub results: &'a mut [DemoEig],
}

/// Lanes a [`DemoScratch`] needs for a world: `3 S` (planning) `+ T S` (the
/// values `V_{t+1}` of one block, for forward sampling) `+ 4 S` (`Q_t` of
/// one time step, per cell and action) `+ 4 S` (one block's rewards,
/// the backed-up values `Y = r + V_{t+1}` of one time step, and `V` at two
/// consecutive times).
pub fn demo_lanes_len(world: &World) -> usize {
    plan::workspace_len(world) + (world.horizon() + ACTIONS + 4) * world.cells()
}

/// Bytes of caller storage for demonstration EIG of `starts` start states
/// with `m` samples each (what [`DemoScratch`] must hold), excluding the belief.
/// Saturates at `usize::MAX` (no storage is that large).
pub fn demo_scratch_bytes(world: &World, starts: usize, m: usize) -> usize {
    let k = starts.saturating_mul(m);
    let per_sample =
        core::mem::size_of::<DemoSample>() + world.horizon() * core::mem::size_of::<u16>();
    (demo_lanes_len(world) * core::mem::size_of::<Lanes>())
        .saturating_add(k.saturating_mul(per_sample))
        .saturating_add(starts.saturating_mul(core::mem::size_of::<DemoEig>()))
}

impl DemoScratch<'_> {
    pub(in crate::active) fn check(&self, world: &World, k: usize) -> Result<(), Error> {
        let needed = demo_lanes_len(world);
        if self.lanes.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "scratch.lanes",
                needed,
                got: self.lanes.len(),
            });
        }
        if self.samples.len() < k {
            return Err(Error::BufferTooSmall {
                buffer: "scratch.samples",
                needed: k,
                got: self.samples.len(),
            });
        }
        Ok(())
    }
}

/// Assign hypotheses to samples by inverse-CDF sampling of sorted uniforms
/// (`samples[..].key` holds the uniforms); on return the samples are sorted by
/// hypothesis, i.e. grouped by block.
pub(in crate::active) fn assign_hypotheses(belief: &Belief<'_>, samples: &mut [DemoSample]) {
    samples.sort_unstable_by(|a, b| a.key.total_cmp(&b.key));
    let mut it = samples.iter_mut().peekable();
    let mut cum = 0.0f64;
    let mut last_positive = 0u32;
    'outer: for (bi, b) in belief.blocks.iter().enumerate() {
        for l in 0..LANES {
            let w = f64::from(b.w[l]);
            if w <= 0.0 {
                continue;
            }
            let i = (bi * LANES + l) as u32;
            last_positive = i;
            cum += w / belief.total;
            while let Some(s) = it.peek_mut() {
                if s.key < cum {
                    s.hyp = i;
                    it.next();
                } else {
                    break;
                }
            }
            if it.peek().is_none() {
                break 'outer;
            }
        }
    }
    // Rounding left the last uniforms above the cumulative sum.
    for s in it {
        s.hyp = last_positive;
    }
}

/// Estimated EIG of a demonstration from each of `starts` (§9), with `m`
/// samples per start state, into `scratch.results[j]` for `starts[j]`.
/// `beta` is the demonstration type's rationality (it multiplies the
/// belief's per-hypothesis betas). Deterministic for a seeded `rng`.
pub fn eig_demonstrations(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    starts: &[u16],
    m: usize,
    scratch: &mut DemoScratch<'_>,
    rng: &mut dyn RngCore,
) -> Result<(), Error> {
    check_beta(beta)?;
    if m == 0 {
        return Err(Error::Parameter {
            what: "samples must be at least 1",
        });
    }
    if starts.is_empty() || starts.len() > u16::MAX as usize {
        return Err(Error::Parameter {
            what: "starts must hold 1..=65535 start cells",
        });
    }
    for &s in starts {
        if s as usize >= world.cells() {
            return Err(Error::StartOutOfRange { cell: s as usize });
        }
    }
    let k = starts.len().checked_mul(m).ok_or(OVERFLOW)?;
    scratch.check(world, k)?;
    let horizon = world.horizon();
    let steps_needed = k.checked_mul(horizon).ok_or(OVERFLOW)?;
    if scratch.steps.len() < steps_needed {
        return Err(Error::BufferTooSmall {
            buffer: "scratch.steps",
            needed: steps_needed,
            got: scratch.steps.len(),
        });
    }
    if scratch.results.len() < starts.len() {
        return Err(Error::BufferTooSmall {
            buffer: "scratch.results",
            needed: starts.len(),
            got: scratch.results.len(),
        });
    }
    // Everything is valid from here on.
    let samples = &mut scratch.samples[..k];
    for (j, &start) in starts.iter().enumerate() {
        for smp in samples.iter_mut().skip(j * m).take(m) {
            *smp = DemoSample::EMPTY;
            smp.slot = j as u16;
            smp.cell = start;
            smp.key = uniform64(rng);
        }
    }
    assign_hypotheses(belief, samples);
    // Sample-major steps: `steps[j * T + t]` is step t of sample j as its
    // index in the likelihood pass's buffered tables (see [`step_code`]), or
    // NO_STEP past its end (never read: that pass stops at each sample's
    // length). Cells visited at each time by some sample: only their Q is read.
    let steps = &mut scratch.steps[..steps_needed];
    steps.fill(NO_STEP);
    let mut visited = [[0u64; MAX_CELLS / 64]; MAX_HORIZON];
    let slots = step_slots(world);
    sampling_pass(
        world,
        belief,
        beta,
        scratch.lanes,
        samples,
        rng,
        |j, _, t, s, a, _| {
            if let Some(x) = steps.get_mut(j * horizon + t) {
                *x = step_code(world, slots, t, s, a);
            }
            let cell = s % MAX_CELLS;
            if let Some(word) = visited.get_mut(t).and_then(|v| v.get_mut(cell / 64)) {
                *word |= 1 << (cell % 64);
            }
        },
    )?;
    let steps = &scratch.steps[..steps_needed];
    likelihood_pass(world, belief, beta, scratch.lanes, samples, steps, &visited)?;
    // Per start: mean and standard error of the KL terms.
    samples.sort_unstable_by_key(|s| s.slot);
    let results = &mut scratch.results[..starts.len()];
    let mut k0 = 0usize;
    for (j, r) in results.iter_mut().enumerate() {
        let (mut sum, mut sum2, mut count) = (0.0f64, 0.0f64, 0usize);
        for smp in samples.iter().skip(k0).take_while(|s| s.slot as usize == j) {
            let kl = sample_kl(smp, belief.total);
            sum += kl;
            sum2 += kl * kl;
            count += 1;
        }
        k0 += count;
        let n = count.max(1) as f64;
        let mean = sum / n;
        let se = if count > 1 {
            math::sqrt64(((sum2 - n * mean * mean) / (n - 1.0)).max(0.0) / n)
        } else {
            f64::INFINITY
        };
        *r = DemoEig {
            eig: mean.max(0.0) as f32,
            std_error: se as f32,
        };
    }
    Ok(())
}

/// `KL(p(.|xi) || w) = E_p[ll - ref] - log sum_i w_i exp(ll_i - ref)` with
/// the weights normalised: `total` is their sum (1 up to f32 rounding, which
/// at `beta` near 0 is as large as the KL itself and would bias it).
fn sample_kl(s: &DemoSample, total: f64) -> f64 {
    let o = &s.total;
    if s.len == 0 || o.s <= 0.0 {
        return 0.0;
    }
    (o.u / o.s - f64::from(o.mx) - math::ln64(o.s) + math::ln64(total)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::active::HypBlock;
    use crate::rng::SplitMix64;
    use glam::Vec4;

    #[test]
    fn hypotheses_are_drawn_with_their_weights() {
        let thetas = [Vec4::X, Vec4::Y, Vec4::Z, Vec4::W, Vec4::ONE];
        let w = [0.1f32, 0.0, 0.5, 0.15, 0.25];
        let logw = w.map(|x| {
            if x > 0.0 {
                math::ln(x)
            } else {
                f32::NEG_INFINITY
            }
        });
        let mut storage = [HypBlock::EMPTY; 1];
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        let mut rng = SplitMix64::new(3);
        let mut samples = [DemoSample::EMPTY; 4000];
        for s in samples.iter_mut() {
            s.key = uniform64(&mut rng);
        }
        assign_hypotheses(&belief, &mut samples);
        let mut counts = [0usize; 5];
        for s in &samples {
            counts[s.hyp as usize] += 1;
        }
        assert_eq!(counts[1], 0);
        for (c, p) in counts.iter().zip(w) {
            let p = f64::from(p);
            let sd = (p * (1.0 - p) / 4000.0).sqrt();
            assert!((*c as f64 / 4000.0 - p).abs() <= 5.0 * sd + 1e-12);
        }
        assert!(samples.windows(2).all(|p| p[0].hyp <= p[1].hyp));
    }
}
