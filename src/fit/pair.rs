//! Two threads sharing a batch's passes (one per distinct demonstration
//! reward): each claims the next reward until none is left, so a slow pass
//! (a wide-spread beta block, or more rows) does not leave the other thread
//! idle as a fixed split did, and the waits spin briefly instead of sleeping
//! (a batch is 50 to 300 microseconds; a futex wake-up is a sizeable part of
//! that). The sums are added in reward order, so the result does not depend
//! on which thread ran which pass.

use super::reward_pass::{demo_reward_pass, is_first_demo_reward};
use super::CalibrationObservation;
use crate::math::{Lanes, LANES};
use crate::plan;
use crate::world::World;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Most distinct demonstration rewards a fit shares between threads.
pub(super) const MAX_REWARDS: usize = 64;
/// Most blocks of betas shared as one batch (a scan: 61 points).
pub(super) const MAX_BLOCKS: usize = 8;

pub(super) struct Pair {
    /// Observation index of each distinct reward's first demonstration.
    firsts: heapless::Vec<usize, MAX_REWARDS>,
    /// `epoch << 32 | next pass to claim` (pass `k` is block `k / n`,
    /// reward `k % n`): a claim is a compare-and-swap that fails once
    /// the batch is over or a new one has begun.
    claim: AtomicU64,
    /// Passes finished in the current batch.
    done: AtomicUsize,
    /// The current batch's epoch, blocks of betas and their number
    /// (written before the epoch is published in `claim`; a helper that
    /// finds another epoch here has missed that batch).
    betas: Mutex<(u64, [Lanes; MAX_BLOCKS], usize)>,
    /// Each pass's sums in the current batch, at `block * n + reward`.
    sums: Mutex<[[f32; LANES]; MAX_REWARDS * MAX_BLOCKS]>,
    quit: AtomicBool,
}

/// Spin, then yield, until `ready()`.
fn wait(ready: impl Fn() -> bool) {
    let mut spins = 0u32;
    while !ready() {
        if spins < 1_000 {
            spins += 1;
            core::hint::spin_loop();
        } else {
            std::thread::yield_now();
        }
    }
}

impl Pair {
    pub(super) fn new(calibration: &[CalibrationObservation]) -> Pair {
        let mut firsts = heapless::Vec::new();
        for i in (0..calibration.len()).filter(|&i| is_first_demo_reward(calibration, i)) {
            let _ = firsts.push(i);
        }
        Pair {
            firsts,
            claim: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            betas: Mutex::new((0, [[1.0; LANES]; MAX_BLOCKS], 0)),
            sums: Mutex::new([[0.0; LANES]; MAX_REWARDS * MAX_BLOCKS]),
            quit: AtomicBool::new(false),
        }
    }

    /// Claim and run passes of batch `epoch` until none is left.
    fn work(
        &self,
        epoch: u64,
        world: &World,
        calibration: &[CalibrationObservation],
        betas: &[Lanes],
        ws: &mut [Lanes],
    ) {
        let n = self.firsts.len().max(1);
        let total = (n * betas.len()) as u64;
        loop {
            let v = self.claim.load(Ordering::Acquire);
            if v >> 32 != epoch || (v & 0xffff_ffff) >= total {
                return;
            }
            if self
                .claim
                .compare_exchange(v, v + 1, Ordering::AcqRel, Ordering::Acquire)
                .is_err()
            {
                continue;
            }
            let k = (v & 0xffff_ffff) as usize;
            let (Some(&i), Some(b)) = (self.firsts.get(k % n), betas.get(k / n)) else {
                return;
            };
            let acc = demo_reward_pass(world, calibration, i, b, ws);
            if let Ok(mut sums) = self.sums.lock() {
                if let Some(s) = sums.get_mut(k) {
                    *s = acc;
                }
            }
            self.done.fetch_add(1, Ordering::AcqRel);
        }
    }

    /// One batch of up to [`MAX_BLOCKS`] blocks of betas on this thread
    /// and the helper: into `out[j]`, block `j`'s sums added in reward
    /// order.
    pub(super) fn run(
        &self,
        world: &World,
        calibration: &[CalibrationObservation],
        betas: &[Lanes],
        ws: &mut [Lanes],
        out: &mut [[f64; LANES]],
    ) {
        let betas = betas.get(..betas.len().min(MAX_BLOCKS)).unwrap_or_default();
        let epoch = (self.claim.load(Ordering::Acquire) >> 32) + 1;
        if let Ok(mut b) = self.betas.lock() {
            b.0 = epoch;
            for (d, s) in b.1.iter_mut().zip(betas) {
                *d = *s;
            }
            b.2 = betas.len();
        }
        self.done.store(0, Ordering::Release);
        self.claim.store(epoch << 32, Ordering::Release);
        self.work(epoch, world, calibration, betas, ws);
        let n = self.firsts.len();
        wait(|| self.done.load(Ordering::Acquire) >= n * betas.len());
        let Ok(sums) = self.sums.lock() else {
            // A poisoned lock (the helper cannot panic) would leave the
            // sums incomplete: report -inf.
            for o in out.iter_mut() {
                *o = [f64::NEG_INFINITY; LANES];
            }
            return;
        };
        for (o, block) in out.iter_mut().zip(sums.chunks(n.max(1))).take(betas.len()) {
            let mut total = [0.0f64; LANES];
            for acc in block {
                for (t, a) in total.iter_mut().zip(acc) {
                    *t += f64::from(*a);
                }
            }
            *o = total;
        }
    }

    /// The helper thread's loop: wait for a new batch, share it, repeat.
    pub(super) fn serve(&self, world: &World, calibration: &[CalibrationObservation]) {
        let mut ws = std::vec![[0.0f32; LANES]; plan::workspace_len(world)];
        let mut seen = 0u64;
        loop {
            wait(|| {
                self.quit.load(Ordering::Acquire)
                    || self.claim.load(Ordering::Acquire) >> 32 != seen
            });
            if self.quit.load(Ordering::Acquire) {
                return;
            }
            seen = self.claim.load(Ordering::Acquire) >> 32;
            let (epoch, betas, m) =
                self.betas
                    .lock()
                    .map(|b| *b)
                    .unwrap_or((0, [[1.0; LANES]; MAX_BLOCKS], 0));
            if epoch != seen {
                // The main thread finished batch `seen` alone and has
                // begun another: wait for that one's epoch.
                continue;
            }
            // If the batch ends meanwhile, `work` claims nothing (its
            // compare-and-swap checks the epoch).
            let betas = betas.get(..m).unwrap_or_default();
            self.work(seen, world, calibration, betas, &mut ws);
        }
    }

    pub(super) fn stop(&self) {
        self.quit.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parallel::set_threads;
    use crate::parallel::tests::hold_thread_count;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;
    use glam::Vec4;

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
