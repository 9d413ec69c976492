//! Threads for hosts (`std` feature only): the process-wide thread count and
//! two ways to run blocks of work on scoped threads. This is the bottom
//! layer: it knows no domain type; the domain modules hand it their blocks
//! (feedback: demonstration likelihoods over hypothesis blocks; active: the
//! demonstration EIG's likelihood pass over fixed chunks of blocks).
//!
//! Every block is computed by the same code whichever thread runs it, and
//! results come back in block order, so the callers' results are identical
//! bit for bit to the single-threaded ones for any number of threads. std's
//! threads allocate their stacks; the core without this feature never
//! allocates.

use core::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::vec::Vec;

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

/// Run `work` on matching chunks of `per` items of `input` and `out`, each
/// pair on a thread of its own; the calling thread only waits (running a
/// share on it instead was tried and made the demonstration benchmark bimodal
/// here, 3.5 or 6.8 ms, the spawned thread often staying on the caller's CPU).
pub(crate) fn zip_chunks<A: Sync, B: Send>(
    input: &[A],
    out: &mut [B],
    per: usize,
    work: impl Fn(&[A], &mut [B]) + Sync,
) {
    let work = &work;
    std::thread::scope(|scope| {
        for (a, b) in input.chunks(per.max(1)).zip(out.chunks_mut(per.max(1))) {
            scope.spawn(move || work(a, b));
        }
    });
}

/// Run `work` on the consecutive ranges of `per` indices that cover `0..n`,
/// each on a thread of its own, and return their results in range order
/// (`None` for a thread that panicked).
pub(crate) fn map_ranges<R: Send>(
    n: usize,
    per: usize,
    work: impl Fn(Range<usize>) -> R + Sync,
) -> Vec<Option<R>> {
    let work = &work;
    let per = per.max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..n)
            .step_by(per)
            .map(|start| scope.spawn(move || work(start..(start + per).min(n))))
            .collect();
        handles.into_iter().map(|h| h.join().ok()).collect()
    })
}

#[cfg(test)]
pub(crate) mod tests {
    /// The thread count is global: tests that set it hold this lock, so that
    /// one test's "serial" run is not threaded by another test meanwhile.
    static THREAD_COUNT: std::sync::Mutex<()> = std::sync::Mutex::new(());

    pub(crate) fn hold_thread_count() -> std::sync::MutexGuard<'static, ()> {
        THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner())
    }

    #[test]
    fn ranges_cover_every_index_once_in_order() {
        for (n, per) in [(0, 3), (1, 3), (7, 3), (9, 3), (5, 1), (4, 10)] {
            let got = super::map_ranges(n, per, |r| r);
            let flat: std::vec::Vec<usize> = got.into_iter().flatten().flatten().collect();
            assert_eq!(
                flat,
                (0..n).collect::<std::vec::Vec<_>>(),
                "n {n} per {per}"
            );
        }
        let mut out = [0usize; 10];
        let input: std::vec::Vec<usize> = (0..10).collect();
        super::zip_chunks(&input, &mut out, 4, |a, b| {
            for (x, y) in a.iter().zip(b) {
                *y = 2 * x;
            }
        });
        assert_eq!(out, [0, 2, 4, 6, 8, 10, 12, 14, 16, 18]);
    }
}
