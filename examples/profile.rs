//! Runs one benchmark operation a given number of times, for instruction
//! counting: `valgrind --tool=callgrind target/release/examples/profile demo 3`.
//! Built with `--features std` it runs one thread, and `demo` then counts the
//! run-time selected (AVX2) copy of the pass.
//! Operations (same inputs as examples/bench.rs): demo, demo1t, comparison,
//! estop, fit_demos, fit_comparisons, eig_comparisons, eig_estops, eig_demos,
//! demo_cached (the demo update through a `PolicyCache` built before the
//! measured loop).

use betafit::active::{
    blocks_needed, consecutive_pairs, demo_lanes_len, eig_comparisons, eig_demonstrations,
    eig_estops, generate_trajectories, Belief, DemoEig, DemoSample, DemoScratch, HypBlock,
};
use betafit::feedback::Observation;
use betafit::fit::{fit_mle, BetaRange, CalibrationObservation};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rng::SplitMix64;
use betafit::sim::{Query, SimulatedHuman};
use betafit::world::random_colours;
use betafit::{plan, sample, Preference, Trajectory, Vec4, World, LANES};

/// The measured loop, kept out of line so that callgrind can count it alone:
/// `--toggle-collect='*run_ops*'`.
#[inline(never)]
fn run_ops(reps: usize, mut f: impl FnMut()) {
    for _ in 0..reps {
        f();
    }
}

fn main() {
    // With `--features std`, one thread, so that callgrind counts the
    // run-time selected SIMD copy of the pass in the measured loop.
    #[cfg(feature = "std")]
    betafit::parallel::set_threads(1);
    let args: Vec<String> = std::env::args().collect();
    let op = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("demo")
        .to_string();
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut colours = [0u8; 100];
    random_colours(1, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut rng = SplitMix64::new(7);
    let truth = thetas[123];
    let demo = loop {
        let d = sample::demonstration(
            &world,
            &plan::Agent::new(truth, 1.0),
            0,
            &mut ws[..],
            &mut table,
            &mut rng,
        )
        .unwrap();
        if d.len() == 25 {
            break d;
        }
    };
    let other = sample::demonstration(
        &world,
        &plan::Agent::new(thetas[7], 1.0),
        0,
        &mut ws[..],
        &mut table,
        &mut rng,
    )
    .unwrap();
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let demos = [demo];
    let person = SimulatedHuman::rational(truth, [1.0; 4]).unwrap();
    let rewards = [thetas[11], thetas[222], thetas[433], thetas[644]];
    let mut demo_cal: Vec<CalibrationObservation> = Vec::new();
    let mut comp_cal: Vec<CalibrationObservation> = Vec::new();
    for (r, &reward) in rewards.iter().enumerate() {
        for j in 0..5 {
            let d = Query::Demonstration {
                start: (r * 5 + j) * 4,
            };
            demo_cal.push(
                person
                    .calibrate(&world, reward, &d, &mut ws[..], &mut table, &mut rng)
                    .unwrap(),
            );
            let c = Query::Comparison {
                a: &demo,
                b: &other,
            };
            comp_cal.push(
                person
                    .calibrate(&world, reward, &c, &mut ws[..], &mut table, &mut rng)
                    .unwrap(),
            );
        }
    }
    let uniform = vec![-(1000f32).ln(); 1000];
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(1000)];
    let belief = Belief::rewards(&thetas, &uniform, &mut blocks).unwrap();
    let starts: Vec<u16> = (0..100).collect();
    let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
    let mut samples = vec![DemoSample::EMPTY; 800];
    let mut steps = vec![0u16; 800 * world.horizon()];
    let mut demo_results = vec![DemoEig::default(); 100];
    let mut scratch = DemoScratch {
        lanes: &mut lanes,
        samples: &mut samples,
        steps: &mut steps,
        results: &mut demo_results,
    };
    let mut pool = vec![Trajectory::at(0); 400];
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
    let mut estop_eigs = vec![0.0f32; full.len()];
    let mut pairs = vec![[0u16; 2]; 100];
    consecutive_pairs(200, &mut pairs);
    let mut comp = vec![0.0f32; 100];
    #[cfg(feature = "std")]
    if op == "demo1t" {
        betafit::parallel::set_threads(1);
    }
    let mut cache_table = if op == "demo_cached" {
        vec![0.0f32; betafit::policy_cache_len(&world, thetas.len())]
    } else {
        Vec::new()
    };
    let cache = (op == "demo_cached").then(|| {
        betafit::PolicyCache::build(&world, &thetas, 1.0, &mut cache_table, &mut ws[..]).unwrap()
    });
    run_ops(reps, || match op.as_str() {
        "demo_cached" => post
            .update_cached(&world, 1.0, &demos, cache.as_ref().unwrap())
            .unwrap(),
        "demo" | "demo1t" => post
            .update(
                &world,
                1.0,
                &Observation::Demonstrations(&demos),
                &mut ws[..],
            )
            .unwrap(),
        "comparison" => post
            .update(
                &world,
                1.0,
                &Observation::Comparison {
                    a: &demos[0],
                    b: &other,
                    preferred: Preference::A,
                },
                &mut ws[..],
            )
            .unwrap(),
        "estop" => post
            .update(
                &world,
                1.0,
                &Observation::EStop {
                    traj: &demos[0],
                    stop: 12,
                },
                &mut ws[..],
            )
            .unwrap(),
        "fit_demos" => {
            std::hint::black_box(
                fit_mle(&world, &demo_cal, BetaRange::DEFAULT, &mut ws[..]).unwrap(),
            );
        }
        "fit_comparisons" => {
            std::hint::black_box(
                fit_mle(&world, &comp_cal, BetaRange::DEFAULT, &mut ws[..]).unwrap(),
            );
        }
        "eig_comparisons" => {
            eig_comparisons(&world, &belief, 1.0, &pool, &pairs, &mut comp).unwrap()
        }
        "eig_estops" => {
            eig_estops(&world, &belief, 1.0, &full, &mut estop_eigs).unwrap();
            std::hint::black_box(&estop_eigs);
        }
        "eig_demos" => {
            eig_demonstrations(&world, &belief, 1.0, &starts, 8, &mut scratch, &mut rng).unwrap()
        }
        other => panic!("unknown operation {other}"),
    });
    println!("entropy {}", post.summary().entropy);
}
