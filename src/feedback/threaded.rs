//! The demonstration likelihood on several threads (`std`): whole lane
//! blocks per thread, the same bits as on one.

use super::demonstrations_serial;
use crate::math::LANES;
use crate::plan;
use crate::world::{Trajectory, World};
use glam::Vec4;

/// Hypotheses below which one thread is faster than spawning more.
#[cfg(feature = "std")]
const MIN_PARALLEL_HYPOTHESES: usize = 64;

/// [`demonstrations`](super::likelihood::demonstrations) on several
/// threads, whole lane blocks per thread (so that each hypothesis sits in the
/// same block arrangement as in the serial pass), each with its own workspace
/// on its stack. Returns false (and does nothing) when one thread would do.
#[cfg(feature = "std")]
pub(super) fn demonstrations_threaded(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    out: &mut [f32],
) -> bool {
    let n_threads = crate::parallel::threads().min(thetas.len() / MIN_PARALLEL_HYPOTHESES);
    if n_threads <= 1 {
        return false;
    }
    let blocks = thetas.len().div_ceil(LANES);
    let per_thread = blocks.div_ceil(n_threads) * LANES;
    crate::parallel::zip_chunks(thetas, out, per_thread, |th, o| {
        let mut ws = plan::workspace();
        demonstrations_serial(world, th, beta, demos, &mut ws, o);
    });
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parallel::set_threads;
    use crate::parallel::tests::hold_thread_count;
    use crate::posterior::super_fibonacci;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;
    use crate::{plan::Agent, sample};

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
            assert!(demonstrations_threaded(
                &world, &thetas, 1.5, &demos, &mut par
            ));
            for (a, b) in serial.iter().zip(&par) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }
}
