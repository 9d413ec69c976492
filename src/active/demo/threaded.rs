//! The demonstration estimator's passes on threads (feature `std`): the
//! sampling pass with every other value table computed on a second thread,
//! and the likelihood pass over contiguous runs of the fixed chunks of
//! blocks. Both give the serial passes' results bit for bit.

use super::likelihood::{likelihood_chunk, likelihood_lanes, Visited, CHUNK_BLOCKS};
use super::sampling::{record_values, SampleGroup};
use super::{demo_lanes_len, DemoSample, Online};
use crate::active::{Belief, HypBlock, ZERO};
use crate::error::Error;
use crate::math::{Lanes, LANES};
use crate::world::{World, MAX_CELLS, MAX_HORIZON};
use rand_core::RngCore;

/// [`sampling_pass`](super::sampling::sampling_pass) with the value tables
/// of every other group computed on a second thread while this one computes
/// the others and draws every group in order: the same tables and the same
/// use of `rng`, so the same samples bit for bit.
#[allow(clippy::too_many_arguments)]
pub(super) fn sampling_pass_threaded(
    world: &World,
    belief: &Belief<'_>,
    beta: f32,
    ws: &mut [Lanes],
    table: &mut [Lanes],
    samples: &mut [DemoSample],
    rng: &mut dyn RngCore,
    mut emit: impl FnMut(usize, usize, usize, usize, usize, usize),
) -> Result<(), Error> {
    use std::sync::mpsc::sync_channel;
    use std::vec::Vec;
    let mut groups = Vec::new();
    let mut k0 = 0usize;
    while k0 < samples.len() {
        let g = SampleGroup::new(belief, beta, samples, k0)?;
        k0 = g.k1;
        groups.push(g);
    }
    let table_len = table.len();
    let ws_len = ws.len();
    std::thread::scope(|scope| {
        let (tx, rx) = sync_channel::<Result<Vec<Lanes>, Error>>(1);
        let (back_tx, back_rx) = sync_channel::<Vec<Lanes>>(2);
        let odd: Vec<&SampleGroup> = groups.iter().skip(1).step_by(2).collect();
        scope.spawn(move || {
            let mut ws2: Vec<Lanes> = std::vec![ZERO; ws_len];
            for g in odd {
                let mut t = back_rx
                    .try_recv()
                    .unwrap_or_else(|_| std::vec![ZERO; table_len]);
                let r = record_values(world, &g.params, &mut ws2, &mut t).map(|_| t);
                if tx.send(r).is_err() {
                    break;
                }
            }
        });
        for (i, g) in groups.iter().enumerate() {
            if i % 2 == 0 {
                record_values(world, &g.params, ws, table)?;
                g.draw(world, table, samples, rng, &mut emit);
            } else {
                let t = rx.recv().map_err(|_| Error::Parameter {
                    what: "a sampling helper thread ended early",
                })??;
                g.draw(world, &t, samples, rng, &mut emit);
                let _ = back_tx.try_send(t);
            }
        }
        Ok(())
    })
}

/// The demonstration EIG's likelihood pass on several threads: contiguous
/// runs of the fixed chunks of blocks per thread, each thread with its own
/// lanes and copy of the samples; the per-chunk states are merged into the
/// samples' totals in chunk order, as the serial pass does. Returns `None`
/// (and does nothing) when one thread would do.
pub(super) fn demo_likelihood_threaded(
    world: &World,
    blocks: &[HypBlock],
    beta: f32,
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &[[u64; MAX_CELLS / 64]; MAX_HORIZON],
) -> Option<Result<(), Error>> {
    use std::vec::Vec;
    let chunks = blocks.len().div_ceil(CHUNK_BLOCKS);
    let n_threads = crate::parallel::threads().min(chunks);
    if n_threads <= 1 {
        return None;
    }
    let shared: &[DemoSample] = samples;
    let results = crate::parallel::map_ranges(chunks, chunks.div_ceil(n_threads), |range| {
        let mut lanes: Vec<Lanes> = std::vec![[0.0; LANES]; demo_lanes_len(world)];
        let mut mine = shared.to_vec();
        let mut out = Vec::new();
        for c in range {
            let mut states = Vec::new();
            demo_chunk_states(
                world,
                blocks,
                c,
                beta,
                &mut lanes,
                &mut mine,
                steps,
                visited,
                &mut states,
            )?;
            out.push(states);
        }
        Ok::<_, Error>(out)
    });
    for r in results {
        match r {
            Some(Ok(states)) => {
                for st in &states {
                    demo_merge(samples, st);
                }
            }
            Some(Err(e)) => return Some(Err(e)),
            None => {
                return Some(Err(Error::Parameter {
                    what: "a helper thread panicked",
                }))
            }
        }
    }
    Some(Ok(()))
}

/// Run chunk `c` of the blocks into `samples[..].chunk` and return those
/// states (a thread's share of [`likelihood_pass`](super::likelihood::likelihood_pass)).
#[allow(clippy::too_many_arguments)]
fn demo_chunk_states(
    world: &World,
    blocks: &[HypBlock],
    c: usize,
    beta: f32,
    lanes: &mut [Lanes],
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &Visited,
    out: &mut std::vec::Vec<Online>,
) -> Result<(), Error> {
    let mut lanes = likelihood_lanes(world, lanes)?;
    let chunk = blocks.chunks(CHUNK_BLOCKS).nth(c).unwrap_or_default();
    likelihood_chunk(world, chunk, beta, &mut lanes, samples, steps, visited)?;
    out.clear();
    out.extend(samples.iter().map(|s| s.chunk));
    Ok(())
}

/// Merge per-chunk states (in chunk order) into the samples' totals.
fn demo_merge(samples: &mut [DemoSample], states: &[Online]) {
    for (smp, c) in samples.iter_mut().zip(states) {
        smp.total.merge(c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parallel::set_threads;
    use crate::parallel::tests::hold_thread_count;
    use crate::posterior::super_fibonacci;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;
    use glam::Vec4;

    #[test]
    fn threaded_demonstration_eig_equals_the_serial_one_bit_for_bit() {
        let _held = hold_thread_count();
        use crate::active::{
            blocks_needed, demo_lanes_len, eig_demonstrations, Belief, DemoEig, DemoScratch,
        };
        let mut colours = [0u8; 100];
        random_colours(5, &mut colours);
        let world = World::paper(&colours);
        // 41 blocks: three chunks, the last one short.
        let n = 321;
        let mut thetas = std::vec![Vec4::ZERO; n];
        super_fibonacci(&mut thetas);
        let logw: std::vec::Vec<f32> = (0..n).map(|i| -0.01 * (i % 17) as f32).collect();
        let mut storage = std::vec![HypBlock::EMPTY; blocks_needed(n)];
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        let starts = [0u16, 17, 45, 98];
        let m = 6;
        let k = starts.len() * m;
        let run = |threads: usize| {
            set_threads(threads);
            let mut lanes = std::vec![[0.0f32; LANES]; demo_lanes_len(&world)];
            let mut samples = std::vec![DemoSample::EMPTY; k];
            let mut steps = std::vec![0u16; k * world.horizon()];
            let mut results = std::vec![DemoEig::default(); starts.len()];
            let mut scratch = DemoScratch {
                lanes: &mut lanes,
                samples: &mut samples,
                steps: &mut steps,
                results: &mut results,
            };
            let mut rng = SplitMix64::new(99);
            eig_demonstrations(&world, &belief, 1.3, &starts, m, &mut scratch, &mut rng).unwrap();
            results
        };
        let serial = run(1);
        assert!(serial.iter().take(3).all(|r| r.eig > 0.0), "{serial:?}");
        for n in [2, 3, 5] {
            let par = run(n);
            for (a, b) in serial.iter().zip(&par) {
                assert_eq!(a.eig.to_bits(), b.eig.to_bits(), "{n} threads");
                assert_eq!(a.std_error.to_bits(), b.std_error.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }
}
