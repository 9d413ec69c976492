//! Benchmarks of the hot operations on the paper's configuration (MODEL.md §11).
//!
//! `cargo run --release --features std --example bench -- --json` prints one
//! JSON object of median milliseconds (after a warm-up, at least 5 repeats);
//! without `--json` a readable table. `--record` also appends `key,value,commit`
//! lines to `benches/trend.csv`. The path used (threads, SIMD copy) goes to
//! stderr. `demo_update_1t_ms` is always one thread on the portable pass.
//! `demo_update_cached_ms` is the same update through a built
//! `PolicyCache` (the build is `policy_cache_build_ms`, not included).
//! `--dump PATH` writes the inputs and the library's results on them as JSON
//! instead of timing anything (for `tools/numpy_reference.py`).

use betafit::active::{
    blocks_needed, eig_comparisons, eig_demonstrations, eig_estops, Belief, HypBlock,
};
use betafit::feedback::Observation;
use betafit::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, CalibrationObservation};
use betafit::posterior::Posterior;
use betafit::{plan, Preference, Trajectory, Vec4};
use std::time::Instant;

#[path = "shared/bench_inputs.rs"]
mod bench_inputs;
use bench_inputs::{inputs, DemoBuffers, Inputs};

/// Median milliseconds of `f` over repeats lasting at least ~0.3 s (>= 5).
fn median_ms(mut f: impl FnMut()) -> f64 {
    for _ in 0..3 {
        f();
    }
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 5 || (start.elapsed().as_secs_f64() < 0.3 && times.len() < 10_000) {
        let t = Instant::now();
        f();
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    times[times.len() / 2]
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    let record = std::env::args().any(|a| a == "--record");
    let dump_path = std::env::args().skip_while(|a| a != "--dump").nth(1);
    eprintln!("path: {}", path_description());
    let mut ws = Box::new(plan::workspace());
    let inputs = inputs(&mut ws[..]);
    if let Some(path) = dump_path {
        dump(&path, &inputs, &mut ws[..]);
        return;
    }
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
    } = inputs;
    let mut logw = vec![0.0f32; 1000];

    let mut results: Vec<(&str, f64)> = Vec::new();

    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let demos = [demo];
    results.push((
        "demo_update_ms",
        median_ms(|| {
            post.reset();
            post.update(
                &world,
                1.0,
                &Observation::Demonstrations(&demos),
                &mut ws[..],
            )
            .unwrap();
        }),
    ));
    {
        // One thread, no run-time dispatch: the portable pass a C host or a
        // firmware gets, block by block as the serial update runs it.
        let mut out = vec![0.0f32; thetas.len()];
        results.push((
            "demo_update_1t_ms",
            median_ms(|| {
                out.fill(0.0);
                betafit::feedback::demonstrations_portable(
                    &world,
                    &thetas,
                    1.0,
                    &demos,
                    &mut ws[..],
                    &mut out,
                );
                let mut logw = out.clone();
                betafit::posterior::normalise(&mut logw);
                std::hint::black_box(&logw);
            }),
        ));
    }
    {
        // Host-side cache of log-policies at the demonstration beta (40 MB
        // here): built once, then each 25-step update is a sum of cached rows
        // and the renormalisation.
        let mut cache_table = vec![0.0f32; betafit::policy_cache_len(&world, thetas.len())];
        let mut build = || {
            betafit::PolicyCache::build(&world, &thetas, 1.0, &mut cache_table, &mut ws[..])
                .map(|_| ())
                .unwrap();
        };
        let t = Instant::now();
        build();
        let first = t.elapsed().as_secs_f64() * 1e3;
        // Builds are slow (tens of ms): a median of 5 after the first.
        let mut times = vec![first];
        for _ in 0..5 {
            let t = Instant::now();
            build();
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(|a, b| a.total_cmp(b));
        results.push(("policy_cache_build_ms", times[times.len() / 2]));
        let cache =
            betafit::PolicyCache::build(&world, &thetas, 1.0, &mut cache_table, &mut ws[..])
                .unwrap();
        results.push((
            "demo_update_cached_ms",
            median_ms(|| {
                post.reset();
                post.update_cached(&world, 1.0, &demos, &cache).unwrap();
            }),
        ));
    }
    results.push((
        "comparison_update_ms",
        median_ms(|| {
            post.update(
                &world,
                1.0,
                &Observation::Comparison {
                    a: &demo,
                    b: &other,
                    preferred: Preference::A,
                },
                &mut ws[..],
            )
            .unwrap();
        }),
    ));
    results.push((
        "estop_update_ms",
        median_ms(|| {
            post.update(
                &world,
                1.0,
                &Observation::EStop {
                    traj: &demo,
                    stop: 12,
                },
                &mut ws[..],
            )
            .unwrap();
        }),
    ));

    // Beta fitting (§7a): 4 calibration rewards x 5 answers of a person with beta = 1.
    results.push((
        "fit_demos_20_ms",
        median_ms(|| {
            fit_mle(&world, &demo_cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
        }),
    ));
    results.push((
        "fit_comparisons_20_ms",
        median_ms(|| {
            fit_mle(&world, &comp_cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
        }),
    ));
    let mut logp = [0.0f32; 61];
    results.push((
        "fit_demos_bayes_20_ms",
        median_ms(|| {
            fit_bayes(
                &world,
                &demo_cal,
                &BetaGrid::DEFAULT,
                &mut ws[..],
                &mut logp,
            )
            .unwrap();
        }),
    ));

    // Expected information gain (MODEL.md §9) under the uniform prior over the
    // 1000 hypotheses, beta = 1; the belief is prepared once (it is shared by
    // every type in a round).
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(1000)];
    let belief = Belief::rewards(&thetas, &uniform, &mut blocks).unwrap();
    let starts: Vec<u16> = (0..100).collect();
    let mut buffers = DemoBuffers::new(&world);
    let mut estop_eigs = vec![0.0f32; full.len()];
    let mut comp = vec![0.0f32; 100];
    results.push((
        "eig_comparisons_100_ms",
        median_ms(|| {
            eig_comparisons(&world, &belief, 1.0, &pool, &pairs, &mut comp).unwrap();
        }),
    ));
    results.push((
        "eig_estops_50_ms",
        median_ms(|| {
            eig_estops(&world, &belief, 1.0, &full, &mut estop_eigs).unwrap();
            std::hint::black_box(&estop_eigs);
        }),
    ));
    results.push((
        "eig_demos_100x8_ms",
        median_ms(|| {
            let mut scratch = buffers.scratch();
            eig_demonstrations(&world, &belief, 1.0, &starts, 8, &mut scratch, &mut rng).unwrap();
        }),
    ));

    if record {
        let commit = std::process::Command::new("git")
            .args(["rev-parse", "--short", "HEAD"])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "unknown".to_string());
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/trend.csv");
        let _ = std::fs::create_dir_all(path.parent().unwrap());
        let new_file = !path.exists();
        let mut text = String::new();
        if new_file {
            text.push_str("key,value,commit\n");
        }
        for (k, v) in &results {
            text.push_str(&format!("{k},{v:.6},{commit}\n"));
        }
        use std::io::Write;
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .and_then(|mut f| f.write_all(text.as_bytes()))
            .expect("cannot append to benches/trend.csv");
    }
    if json {
        let body: Vec<String> = results
            .iter()
            .map(|(k, v)| format!("\"{k}\": {v:.6}"))
            .collect();
        println!("{{{}}}", body.join(", "));
    } else {
        println!("{:<28} {:>12}", "operation", "median ms");
        for (k, v) in &results {
            println!("{k:<28} {v:>12.4}");
        }
    }
}

/// `--dump PATH`: write every benchmark input and the library's results on
/// them as JSON, so that another implementation (`tools/numpy_reference.py`)
/// can time the same work and check that it computes the same values.
fn dump(path: &str, inputs: &Inputs, ws: &mut [betafit::Lanes]) {
    use betafit::fit::{Bound, CalibrationAnswer};
    use serde_json::{json, Value};
    let world = &inputs.world;
    let traj = |t: &Trajectory| json!({"states": t.states(), "actions": t.actions()});
    let trajs = |ts: &[Trajectory]| Value::Array(ts.iter().map(traj).collect());
    let reward = |r: Vec4| json!(r.to_array());
    let calibration = |cal: &[CalibrationObservation]| -> Value {
        let rows = cal.iter().map(|c| match &c.answer {
            CalibrationAnswer::Demonstration(d) => {
                json!({"reward": reward(c.reward), "demo": traj(d)})
            }
            CalibrationAnswer::Comparison { a, b, preferred } => json!({
                "reward": reward(c.reward),
                "a": traj(a),
                "b": traj(b),
                "preferred_a": *preferred == Preference::A,
            }),
            _ => unreachable!("the benchmark calibrates demonstrations and comparisons"),
        });
        Value::Array(rows.collect())
    };
    // The updates and EIGs of one (beta, prior): the benchmark's own case, and
    // one with another beta and a non-uniform prior, so that a check on the
    // dump sees beta's factors and the weights at work.
    let case = |beta: f32, prior: &[f32], ws: &mut [betafit::Lanes]| -> Value {
        let mut after = |obs: &Observation<'_>| -> Vec<f32> {
            let mut logw = prior.to_vec();
            let mut post = Posterior::with_prior(&inputs.thetas, &mut logw).unwrap();
            post.update(world, beta, obs, ws).unwrap();
            post.log_weights().to_vec()
        };
        let demos = [inputs.demo];
        let demo_logw = after(&Observation::Demonstrations(&demos));
        let comp_logw = after(&Observation::Comparison {
            a: &inputs.demo,
            b: &inputs.other,
            preferred: Preference::A,
        });
        let estop_logw = after(&Observation::EStop {
            traj: &inputs.demo,
            stop: 12,
        });
        let mut blocks = vec![HypBlock::EMPTY; blocks_needed(inputs.thetas.len())];
        let belief = Belief::rewards(&inputs.thetas, prior, &mut blocks).unwrap();
        let mut comps = vec![0.0f32; inputs.pairs.len()];
        eig_comparisons(
            world,
            &belief,
            beta,
            &inputs.pool,
            &inputs.pairs,
            &mut comps,
        )
        .unwrap();
        let mut estops = vec![0.0f32; inputs.full.len()];
        eig_estops(world, &belief, beta, &inputs.full, &mut estops).unwrap();
        // The demonstrations' EIG from a generator of its own, so that the
        // file is the same on every run.
        let starts: Vec<u16> = (0..world.cells() as u16).collect();
        let mut buffers = DemoBuffers::new(world);
        let mut rng = betafit::rng::SplitMix64::new(11);
        let mut scratch = buffers.scratch();
        eig_demonstrations(world, &belief, beta, &starts, 8, &mut scratch, &mut rng).unwrap();
        json!({
            "beta": beta,
            "prior_logw": prior,
            "demo_update_logw": demo_logw,
            "comparison_update_logw": comp_logw,
            "estop_update_logw": estop_logw,
            "eig_comparisons": comps,
            "eig_estops": estops,
            "eig_demos": buffers.results.iter().map(|d| d.eig).collect::<Vec<_>>(),
            "eig_demos_std_error": buffers.results.iter().map(|d| d.std_error).collect::<Vec<_>>(),
        })
    };
    let bench_case = case(1.0, &inputs.uniform, ws);
    let mut prior = inputs.uniform.clone();
    let mut post = Posterior::with_prior(&inputs.thetas, &mut prior).unwrap();
    let demos = [inputs.other];
    post.update(world, 0.5, &Observation::Demonstrations(&demos), ws)
        .unwrap();
    let other_case = case(2.5, &prior, ws);
    let fit = |cal: &[CalibrationObservation], ws: &mut [betafit::Lanes]| {
        let f = fit_mle(world, cal, BetaRange::DEFAULT, ws).unwrap();
        let bound = f.bound.map(|b| match b {
            Bound::Lower => "lower",
            Bound::Upper => "upper",
        });
        json!({"beta": f.beta, "log_likelihood": f.log_likelihood, "bound": bound})
    };
    let doc = json!({
        "about": "inputs and results of examples/bench.rs (MODEL.md §11 configuration); see tools/numpy_reference.py",
        "world": {
            "width": world.width(),
            "height": world.height(),
            "eps": world.eps(),
            "horizon": world.horizon(),
            "goal": world.goal(),
            "goal_reward": world.goal_reward(),
        },
        "colours": world.colours(),
        "thetas": inputs.thetas.iter().map(|t| t.to_array()).collect::<Vec<_>>(),
        "demo": traj(&inputs.demo),
        "other": traj(&inputs.other),
        "estop_stop": 12,
        "cases": [bench_case, other_case],
        "demo_cal": calibration(&inputs.demo_cal),
        "comp_cal": calibration(&inputs.comp_cal),
        "fit_demos": fit(&inputs.demo_cal, ws),
        "fit_comparisons": fit(&inputs.comp_cal, ws),
        "pool": trajs(&inputs.pool),
        "pairs": &inputs.pairs,
        "estop_trajectories": trajs(&inputs.full),
        "demo_samples": 8,
    });
    std::fs::write(path, serde_json::to_string(&doc).unwrap()).expect("cannot write the dump");
    eprintln!("wrote {path}");
}

/// Which threads and SIMD copy the `std` build uses for demonstration updates.
fn path_description() -> String {
    #[cfg(feature = "std")]
    {
        let simd = if cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("avx2") {
            "avx2 copy"
        } else {
            "portable"
        };
        format!(
            "std feature: {} threads, {simd} (run-time dispatch); demo_update_1t_ms: 1 thread, portable",
            betafit::parallel::threads()
        )
    }
    #[cfg(not(feature = "std"))]
    {
        "no std feature: 1 thread, portable pass for every key".to_string()
    }
}
