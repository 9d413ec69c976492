//! Candidate designs: trajectories sampled from the belief's soft policies,
//! and pairs of them to compare.

use super::demo::{assign_hypotheses, sampling_pass};
use super::{Belief, DemoSample, DemoScratch};
use crate::error::{check_beta, Error};
use crate::rng::uniform64;
use crate::world::{Trajectory, World};
use rand_core::RngCore;

/// Fill `out` with trajectories sampled from the soft policies (rationality
/// `beta_gen`) of hypotheses drawn from the belief, from `start` or, when
/// `None`, from a uniformly drawn non-goal cell each (in a world of one
/// cell, the goal: trajectories of no transitions). Uses the first
/// `out.len()` samples of `scratch` and its lanes.
pub fn generate_trajectories(
    world: &World,
    belief: &Belief<'_>,
    beta_gen: f32,
    start: Option<usize>,
    scratch: &mut DemoScratch<'_>,
    rng: &mut dyn RngCore,
    out: &mut [Trajectory],
) -> Result<(), Error> {
    check_beta(beta_gen)?;
    if let Some(s) = start {
        if s >= world.cells() {
            return Err(Error::StartOutOfRange { cell: s });
        }
    }
    let k = out.len();
    if k > u16::MAX as usize {
        return Err(Error::Capacity {
            max: u16::MAX as usize,
        });
    }
    scratch.check(world, k)?;
    let samples = &mut scratch.samples[..k];
    for (j, smp) in samples.iter_mut().enumerate() {
        *smp = DemoSample::EMPTY;
        smp.slot = j as u16;
        smp.cell = match start {
            Some(s) => s as u16,
            None => random_non_goal(world, rng) as u16,
        };
        smp.key = uniform64(rng);
    }
    assign_hypotheses(belief, samples);
    for smp in samples.iter() {
        if let Some(o) = out.get_mut(smp.slot as usize) {
            *o = Trajectory::at(smp.cell);
        }
    }
    sampling_pass(
        world,
        belief,
        beta_gen,
        scratch.lanes,
        samples,
        rng,
        |_, slot, _, _, a, next| {
            if let Some(o) = out.get_mut(slot) {
                let _ = o.push(a as u8, next as u16);
            }
        },
    )
}

fn random_non_goal(world: &World, rng: &mut dyn RngCore) -> usize {
    let cells = world.cells();
    if cells <= 1 {
        return 0;
    }
    // Uniform over the cells other than the goal.
    let r = (uniform64(rng) * (cells - 1) as f64) as usize;
    let r = r.min(cells - 2);
    if r >= world.goal() {
        r + 1
    } else {
        r
    }
}

/// Pairs `(0,1), (2,3), ...` of `k` trajectories into `out`; returns the count.
pub fn consecutive_pairs(k: usize, out: &mut [[u16; 2]]) -> usize {
    let mut n = 0;
    for (o, i) in out.iter_mut().zip((0..k.saturating_sub(1)).step_by(2)) {
        *o = [i as u16, (i + 1) as u16];
        n += 1;
    }
    n
}

/// All pairs `i < j` of `k` trajectories into `out` (as many as fit);
/// returns the count.
pub fn all_pairs(k: usize, out: &mut [[u16; 2]]) -> usize {
    let mut it = out.iter_mut();
    let mut n = 0;
    for i in 0..k {
        for j in i + 1..k {
            match it.next() {
                Some(o) => {
                    *o = [i as u16, j as u16];
                    n += 1;
                }
                None => return n,
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::rng::SplitMix64;

    #[test]
    fn pair_helpers_enumerate_the_expected_pairs_and_stop_when_full() {
        let mut out = [[0u16; 2]; 10];
        assert_eq!(consecutive_pairs(5, &mut out), 2);
        assert_eq!(&out[..2], &[[0, 1], [2, 3]]);
        assert_eq!(all_pairs(4, &mut out), 6);
        assert_eq!(&out[..6], &[[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]);
        let mut small = [[0u16; 2]; 2];
        assert_eq!(all_pairs(4, &mut small), 2);
    }

    #[test]
    fn random_starts_are_uniform_over_the_cells_other_than_the_goal() {
        let colours = [0u8; 100];
        let mut world = World::paper(&colours);
        let mut rng = SplitMix64::new(5);
        let mut counts = [0usize; 100];
        for _ in 0..99_000 {
            counts[random_non_goal(&world, &mut rng)] += 1;
        }
        assert_eq!(counts[99], 0);
        assert!(counts[..99].iter().all(|&c| (800..1200).contains(&c)));
        world = World::new(&crate::world::WorldConfig {
            width: 3,
            height: 1,
            colours: &[0, 0, 0],
            goal: 0,
            eps: 0.0,
            horizon: 2,
            goal_reward: 0.0,
        })
        .unwrap();
        assert!((0..100).all(|_| random_non_goal(&world, &mut rng) != 0));
    }
}
