//! Runs one benchmark operation a given number of times, for instruction
//! counting: `valgrind --tool=callgrind target/release/examples/profile demo 3`.
//! Built with `--features std` it runs one thread, and `demo` then counts the
//! run-time selected (AVX2) copy of the pass.
//! Operations (same inputs as examples/bench.rs): demo, demo1t, comparison,
//! estop, fit_demos, fit_comparisons, eig_comparisons, eig_estops, eig_demos,
//! demo_cached (the demo update through a `PolicyCache` built before the
//! measured loop).

use betafit::active::{
    blocks_needed, eig_comparisons, eig_demonstrations, eig_estops, Belief, HypBlock,
};
use betafit::feedback::Observation;
use betafit::fit::{fit_mle, BetaRange};
use betafit::posterior::Posterior;
use betafit::{plan, Preference};

#[path = "shared/bench_inputs.rs"]
mod bench_inputs;
use bench_inputs::{inputs, DemoBuffers, Inputs};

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
    let mut ws = Box::new(plan::workspace());
    let Inputs {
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
        mut rng,
        ..
    } = inputs(&mut ws[..]);
    let mut logw = vec![0.0f32; 1000];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let demos = [demo];
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(1000)];
    let belief = Belief::rewards(&thetas, &uniform, &mut blocks).unwrap();
    let starts: Vec<u16> = (0..100).collect();
    let mut buffers = DemoBuffers::new(&world);
    let mut estop_eigs = vec![0.0f32; full.len()];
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
            let mut scratch = buffers.scratch();
            eig_demonstrations(&world, &belief, 1.0, &starts, 8, &mut scratch, &mut rng).unwrap()
        }
        other => panic!("unknown operation {other}"),
    });
    println!("entropy {}", post.summary().entropy);
}
