//! The paper's Fig. 4a: which feedback type is most informative depends on
//! the person's rationality. On the paper's configuration (MODEL.md §11, the
//! colour map of the conformance vectors) with a uniform prior over 1000
//! rewards and one beta for every type, print the best expected information
//! gain of a comparison, an e-stop and a demonstration for each beta, and the
//! workspace the demonstration estimator needs.
//!
//! `cargo run --release --example infogain`

use betafit::active::{
    all_pairs, blocks_needed, demo_lanes_len, demo_scratch_bytes, eig_comparisons,
    eig_demonstrations, eig_estop, generate_trajectories, Belief, DemoEig, DemoSample, DemoScratch,
    HypBlock, DEFAULT_SAMPLES,
};
use betafit::posterior::super_fibonacci;
use betafit::rng::SplitMix64;
use betafit::{Lanes, Trajectory, Vec4, World, LANES};

/// The paper world's colour map of `tests/model-vectors.json`.
const PAPER_COLOURS: [u8; 100] = [
    1, 0, 0, 0, 1, 0, 2, 1, 1, 2, 0, 2, 1, 3, 0, 2, 1, 3, 0, 0, 0, 2, 1, 3, 0, 0, 2, 2, 0, 1, 0, 3,
    1, 2, 2, 1, 1, 1, 3, 3, 3, 3, 2, 1, 0, 3, 2, 1, 3, 0, 2, 3, 0, 3, 2, 3, 3, 0, 2, 3, 3, 3, 0, 3,
    3, 2, 0, 3, 1, 1, 0, 1, 3, 3, 0, 3, 2, 1, 3, 1, 0, 3, 0, 1, 3, 3, 1, 1, 1, 0, 0, 0, 3, 0, 1, 3,
    1, 3, 2, 1,
];

fn main() {
    let world = World::paper(&PAPER_COLOURS);
    let n = 1000;
    let mut thetas = vec![Vec4::ZERO; n];
    super_fibonacci(&mut thetas);
    let logw = vec![-(n as f32).ln(); n];
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(n)];
    let belief = Belief::rewards(&thetas, &logw, &mut blocks).unwrap();

    let starts: Vec<u16> = (0..world.cells() as u16).collect();
    let m = DEFAULT_SAMPLES;
    let k = starts.len() * m;
    let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
    let mut samples = vec![DemoSample::EMPTY; k];
    let mut steps = vec![0u16; k * world.horizon()];
    let mut results = vec![DemoEig::default(); starts.len()];
    let mut scratch = DemoScratch {
        lanes: &mut lanes,
        samples: &mut samples,
        steps: &mut steps,
        results: &mut results,
    };

    // Candidates: 40 trajectories from the soft policies (beta_gen = 1) of
    // rewards drawn from the prior, from random start cells; all 780 pairs.
    let mut pool = vec![Trajectory::at(0); 40];
    let mut rng = SplitMix64::new(2023);
    generate_trajectories(
        &world,
        &belief,
        1.0,
        None,
        &mut scratch,
        &mut rng,
        &mut pool,
    )
    .unwrap();
    let mut pairs = vec![[0u16; 2]; 780];
    all_pairs(pool.len(), &mut pairs);
    let mut comp = vec![0.0f32; pairs.len()];

    println!("Best EIG (nats) on the paper configuration, uniform prior over {n} rewards,");
    println!("one beta for all types; 780 comparison pairs and 40 e-stop trajectories");
    println!("from 40 generated trajectories; demonstrations from all 100 start cells, M = {m}.");
    println!();
    println!("| beta | comparison | e-stop | demonstration (+- s.e.) | best type |");
    println!("|-----:|-----------:|-------:|------------------------:|-----------|");
    for beta in [0.01f32, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0] {
        eig_comparisons(&world, &belief, beta, &pool, &pairs, &mut comp).unwrap();
        let c = comp.iter().copied().fold(0.0f32, f32::max);
        let e = pool
            .iter()
            .map(|t| eig_estop(&world, &belief, beta, t).unwrap())
            .fold(0.0f32, f32::max);
        eig_demonstrations(&world, &belief, beta, &starts, m, &mut scratch, &mut rng).unwrap();
        let d = scratch
            .results
            .iter()
            .copied()
            .fold(DemoEig::default(), |a, r| if r.eig > a.eig { r } else { a });
        let best = if c >= e && c >= d.eig {
            "comparison"
        } else if e >= d.eig {
            "e-stop"
        } else {
            "demonstration"
        };
        println!(
            "| {beta} | {c:.4} | {e:.4} | {:.4} +- {:.4} | {best} |",
            d.eig, d.std_error
        );
    }
    println!();
    let lanes_bytes = demo_lanes_len(&world) * core::mem::size_of::<Lanes>();
    println!(
        "Workspace of the demonstration estimator, 100 starts x M = {m} on the paper world: {} bytes",
        demo_scratch_bytes(&world, starts.len(), m)
    );
    println!(
        "  lanes {lanes_bytes} ({} lanes of {} B), samples {k} x {} B, steps {k} x {} x 2 B, results {} x {} B",
        demo_lanes_len(&world),
        core::mem::size_of::<Lanes>(),
        core::mem::size_of::<DemoSample>(),
        world.horizon(),
        starts.len(),
        core::mem::size_of::<DemoEig>()
    );
    println!(
        "  plus the belief: {} blocks x {} B = {} bytes",
        blocks_needed(n),
        core::mem::size_of::<HypBlock>(),
        blocks_needed(n) * core::mem::size_of::<HypBlock>()
    );
}
