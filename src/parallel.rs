//! Threads for hosts (`std` feature only): demonstration likelihoods split
//! over hypothesis blocks, the demonstration EIG's likelihood pass split
//! over fixed chunks of blocks.
//!
//! Every hypothesis' log-likelihood is computed by the same code whichever
//! thread runs it, and partial results are combined in a fixed order, so the
//! results are identical bit for bit to the single-threaded ones for any
//! number of threads. std's threads allocate their stacks (and here their
//! workspaces); the core without this feature never allocates.

use crate::active::{self, DemoSample, HypBlock, Online};
use crate::error::Error;
use crate::feedback::demonstrations_serial;
use crate::math::{Lanes, LANES};
use crate::plan;
use crate::world::{Trajectory, World, MAX_CELLS, MAX_HORIZON};
use glam::Vec4;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::vec::Vec;

/// Hypotheses below which one thread is faster than spawning more.
const MIN_PARALLEL_HYPOTHESES: usize = 64;

/// Requested number of threads; 0 = all available cores.
static THREADS: AtomicUsize = AtomicUsize::new(0);

/// Set the number of threads of every threaded operation: demonstration
/// updates, beta fits, batches of comparison and e-stop EIGs, the
/// demonstration EIG's passes and the trajectory generator's sampling pass
/// (0 = all cores, 1 = the calling thread only).
pub fn set_threads(n: usize) {
    THREADS.store(n, Ordering::Relaxed);
}

/// The number of threads the threaded operations will use.
pub fn threads() -> usize {
    match THREADS.load(Ordering::Relaxed) {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
}

/// Add demonstration log-likelihoods on several threads, each with its own
/// workspace on its stack. Returns false (and does nothing) when one thread
/// would do; inputs are validated by the caller. The calling thread only
/// waits: running a share on it instead was tried and made the benchmark
/// bimodal here (3.5 or 6.8 ms, the spawned thread often staying on the
/// caller's CPU for the whole update).
pub(crate) fn demonstrations(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    out: &mut [f32],
) -> bool {
    let n_threads = threads().min(thetas.len() / MIN_PARALLEL_HYPOTHESES.max(1));
    if n_threads <= 1 {
        return false;
    }
    // Whole blocks per thread, so that each hypothesis sits in the same lane
    // block arrangement as in the serial pass.
    let blocks = thetas.len().div_ceil(LANES);
    let per_thread = blocks.div_ceil(n_threads) * LANES;
    std::thread::scope(|scope| {
        for (th, o) in thetas.chunks(per_thread).zip(out.chunks_mut(per_thread)) {
            scope.spawn(move || {
                let mut ws = plan::workspace();
                demonstrations_serial(world, th, beta, demos, &mut ws, o);
            });
        }
    });
    true
}

/// The demonstration EIG's likelihood pass on several threads: contiguous
/// runs of the fixed chunks of blocks per thread, each thread with its own
/// lanes and copy of the samples; the per-chunk states are merged into the
/// samples' totals in chunk order, as the serial pass does. Returns `None`
/// (and does nothing) when one thread would do.
pub(crate) fn demo_likelihood(
    world: &World,
    blocks: &[HypBlock],
    beta: f32,
    samples: &mut [DemoSample],
    steps: &[u16],
    visited: &[[u64; MAX_CELLS / 64]; MAX_HORIZON],
) -> Option<Result<(), Error>> {
    let chunks = active::demo_chunks(blocks.len());
    let n_threads = threads().min(chunks);
    if n_threads <= 1 {
        return None;
    }
    let per_thread = chunks.div_ceil(n_threads);
    let shared: &[DemoSample] = samples;
    let results: Vec<Result<Vec<Vec<Online>>, Error>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..chunks)
            .step_by(per_thread)
            .map(|c0| {
                scope.spawn(move || {
                    let mut lanes: Vec<Lanes> =
                        std::vec![[0.0; LANES]; active::demo_thread_lanes(world)];
                    let mut mine = shared.to_vec();
                    let mut out = Vec::new();
                    for c in c0..(c0 + per_thread).min(chunks) {
                        let mut states = Vec::new();
                        active::demo_chunk_states(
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
                    Ok(out)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or(Err(Error::Parameter {
                    what: "a helper thread panicked",
                }))
            })
            .collect()
    });
    for r in results {
        match r {
            Ok(states) => {
                for st in &states {
                    active::demo_merge(samples, st);
                }
            }
            Err(e) => return Some(Err(e)),
        }
    }
    Some(Ok(()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Lanes;
    use crate::posterior::super_fibonacci;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;
    use crate::{plan::Agent, sample};

    /// The thread count is global: tests that set it hold this lock, so that
    /// one test's "serial" run is not threaded by another test meanwhile.
    static THREAD_COUNT: std::sync::Mutex<()> = std::sync::Mutex::new(());

    fn hold_thread_count() -> std::sync::MutexGuard<'static, ()> {
        THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner())
    }

    #[test]
    fn threaded_demonstration_likelihoods_equal_the_serial_ones_bit_for_bit() {
        let _held = hold_thread_count();
        let mut colours = [0u8; 100];
        random_colours(3, &mut colours);
        let world = World::paper(&colours);
        let mut thetas = std::vec![Vec4::ZERO; 203];
        super_fibonacci(&mut thetas);
        let mut ws = std::boxed::Box::new(plan::workspace());
        let mut table = std::vec![0.0f32; plan::value_table_len(&world)];
        let mut rng = SplitMix64::new(11);
        let demo = sample::demonstration(
            &world,
            &Agent::new(thetas[5], 2.0),
            17,
            &mut ws[..],
            &mut table,
            &mut rng,
        )
        .unwrap();
        let demos = [demo];
        let mut serial = std::vec![0.0f32; thetas.len()];
        demonstrations_serial(&world, &thetas, 1.5, &demos, &mut ws[..], &mut serial);
        for n in [2, 3, 4] {
            set_threads(n);
            let mut par = std::vec![0.0f32; thetas.len()];
            assert!(demonstrations(&world, &thetas, 1.5, &demos, &mut par));
            for (a, b) in serial.iter().zip(&par) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }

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

    #[test]
    fn threaded_beta_fits_equal_the_serial_ones_bit_for_bit() {
        let _held = hold_thread_count();
        use crate::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, CalibrationObservation};
        use crate::sim::{Query, SimulatedHuman};
        let mut colours = [0u8; 100];
        random_colours(8, &mut colours);
        let world = World::paper(&colours);
        let mut ws = std::boxed::Box::new(plan::workspace());
        let mut table = std::vec![0.0f32; plan::value_table_len(&world)];
        let mut rng = SplitMix64::new(4);
        let person = SimulatedHuman::rational(Vec4::X, [2.0; 4]).unwrap();
        let rewards = [
            Vec4::new(0.5, -0.5, 0.5, -0.5),
            Vec4::new(-0.2, 0.9, 0.1, -0.3),
            Vec4::new(0.7, 0.1, -0.6, 0.2),
        ];
        let mut cal: std::vec::Vec<CalibrationObservation> = std::vec::Vec::new();
        for (r, &reward) in rewards.iter().enumerate() {
            for j in 0..3 {
                let q = Query::Demonstration {
                    start: (r * 3 + j) * 7,
                };
                cal.push(
                    person
                        .calibrate(&world, reward, &q, &mut ws[..], &mut table, &mut rng)
                        .unwrap(),
                );
            }
        }
        let grid = BetaGrid::default();
        let run = |threads: usize, ws: &mut [Lanes]| {
            set_threads(threads);
            let mle = fit_mle(&world, &cal, BetaRange::DEFAULT, ws).unwrap();
            let mut logp = std::vec![0.0f32; grid.len()];
            fit_bayes(&world, &cal, &grid, ws, &mut logp).unwrap();
            (mle, logp)
        };
        let (mle1, logp1) = run(1, &mut ws[..]);
        assert!(mle1.bound.is_none(), "{mle1:?}");
        for n in [2, 3] {
            let (mle, logp) = run(n, &mut ws[..]);
            assert_eq!(mle.beta.to_bits(), mle1.beta.to_bits(), "{n} threads");
            assert_eq!(mle.log_likelihood.to_bits(), mle1.log_likelihood.to_bits());
            for (a, b) in logp.iter().zip(&logp1) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }
}
