//! The inputs of `examples/bench.rs` and `examples/profile.rs` on the paper's
//! configuration (MODEL.md §11), made in one place so that the wall-clock
//! figures and the instruction counts measure the same work.

use betafit::active::{
    blocks_needed, consecutive_pairs, demo_lanes_len, generate_trajectories, Belief, DemoEig,
    DemoSample, DemoScratch, HypBlock,
};
use betafit::fit::CalibrationObservation;
use betafit::posterior::super_fibonacci;
use betafit::rng::SplitMix64;
use betafit::sim::{Query, SimulatedHuman};
use betafit::world::random_colours;
use betafit::{plan, sample, Trajectory, Vec4, World, LANES};

/// Everything the benchmarked operations read.
pub struct Inputs {
    /// The 10 x 10 world (colour map of seed 1).
    pub world: World,
    /// 1000 super-Fibonacci hypotheses.
    pub thetas: Vec<Vec4>,
    /// The uniform prior's log-weights.
    pub uniform: Vec<f32>,
    /// A 25-step demonstration from cell 0 under hypothesis 123 (beta = 1).
    pub demo: Trajectory,
    /// A demonstration under hypothesis 7, the comparison's other side.
    pub other: Trajectory,
    /// 4 calibration rewards x 5 demonstrations of a person with beta = 1.
    pub demo_cal: Vec<CalibrationObservation>,
    /// 4 calibration rewards x 5 answers to the comparison (demo, other).
    pub comp_cal: Vec<CalibrationObservation>,
    /// 400 candidate trajectories from the uniform belief's soft policies.
    pub pool: Vec<Trajectory>,
    /// 100 pairs of the pool's first 200 trajectories.
    pub pairs: Vec<[u16; 2]>,
    /// The pool's first 50 trajectories of 25 steps (e-stop designs).
    pub full: Vec<Trajectory>,
    /// The generator after making all of the above (the demonstration EIG
    /// draws its samples from it).
    pub rng: SplitMix64,
}

/// Lanes and buffers of the demonstration estimator for 100 starts x 8 samples.
pub struct DemoBuffers {
    lanes: Vec<[f32; LANES]>,
    samples: Vec<DemoSample>,
    steps: Vec<u16>,
    /// The per-start results of the last estimate.
    pub results: Vec<DemoEig>,
}

impl DemoBuffers {
    /// Buffers for `world`.
    pub fn new(world: &World) -> Self {
        DemoBuffers {
            lanes: vec![[0.0; LANES]; demo_lanes_len(world)],
            samples: vec![DemoSample::EMPTY; 800],
            steps: vec![0; 800 * world.horizon()],
            results: vec![DemoEig::default(); 100],
        }
    }

    /// The estimator's view of the buffers.
    pub fn scratch(&mut self) -> DemoScratch<'_> {
        DemoScratch {
            lanes: &mut self.lanes,
            samples: &mut self.samples,
            steps: &mut self.steps,
            results: &mut self.results,
        }
    }
}

/// The inputs, from fixed seeds (the same values on every run).
pub fn inputs(ws: &mut [betafit::Lanes]) -> Inputs {
    let mut colours = [0u8; 100];
    random_colours(1, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let uniform = vec![-(1000f32).ln(); 1000];
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut rng = SplitMix64::new(7);
    let truth = thetas[123];
    let mut demonstration = |theta: Vec4, rng: &mut SplitMix64| {
        let agent = plan::Agent::new(theta, 1.0);
        sample::demonstration(&world, &agent, 0, ws, &mut table, rng).unwrap()
    };
    let demo = loop {
        let d = demonstration(truth, &mut rng);
        if d.len() == 25 {
            break d;
        }
    };
    let other = demonstration(thetas[7], &mut rng);

    let person = SimulatedHuman::rational(truth, [1.0; 4]).unwrap();
    let rewards = [thetas[11], thetas[222], thetas[433], thetas[644]];
    let (mut demo_cal, mut comp_cal) = (Vec::new(), Vec::new());
    for (r, &reward) in rewards.iter().enumerate() {
        for j in 0..5 {
            let d = Query::Demonstration {
                start: (r * 5 + j) * 4,
            };
            let c = Query::Comparison {
                a: &demo,
                b: &other,
            };
            for (query, cal) in [(d, &mut demo_cal), (c, &mut comp_cal)] {
                let answer = person.calibrate(&world, reward, &query, ws, &mut table, &mut rng);
                cal.push(answer.unwrap());
            }
        }
    }

    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(1000)];
    let belief = Belief::rewards(&thetas, &uniform, &mut blocks).unwrap();
    let mut buffers = DemoBuffers::new(&world);
    let mut pool = vec![Trajectory::at(0); 400];
    let mut scratch = buffers.scratch();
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
    let full: Vec<Trajectory> = pool
        .iter()
        .filter(|t| t.len() == 25)
        .take(50)
        .copied()
        .collect();
    assert_eq!(full.len(), 50, "not enough trajectories of 25 steps");
    let mut pairs = vec![[0u16; 2]; 100];
    consecutive_pairs(200, &mut pairs);
    Inputs {
        world,
        thetas,
        uniform,
        demo,
        other,
        demo_cal,
        comp_cal,
        pool,
        pairs,
        full,
        rng,
    }
}
