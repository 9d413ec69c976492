//! A calibration study end to end (MODEL.md §7, §8, §10): a simulated person
//! with beta_demo = 0.1, beta_comp = 10, beta_estop = 1 answers 4 calibration
//! rewards x 5 queries per feedback type; each type's beta is fitted (MLE and
//! Bayesian median with its 90 % interval); then the person answers 5 queries
//! of each type about their own reward, and the posterior is built once with
//! the fitted betas and once with the default beta = 1. Prints both regrets.
//!
//! `cargo run --release --example calibration [-- --seeds N]` (default 10).

use betafit::feedback::Observation;
use betafit::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, CalibrationObservation};
use betafit::metrics::regret;
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rng::SplitMix64;
use betafit::sim::{Answer, Query, SimulatedHuman};
use betafit::world::random_colours;
use betafit::{plan, sample, FeedbackType, Trajectory, Vec4, World};
use rand_core::RngCore;

const TYPES: [FeedbackType; 3] = [
    FeedbackType::Demonstration,
    FeedbackType::Comparison,
    FeedbackType::EStop,
];

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args
        .iter()
        .position(|a| a == "--seeds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let true_beta = [0.1f32, 10.0, 1.0, 1.0];
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&World::paper(&[0; 100]))];
    let (mut sum_fit, mut sum_def) = (0.0f64, 0.0f64);
    for seed in 0..seeds {
        let mut colours = [0u8; 100];
        random_colours(seed, &mut colours);
        let world = World::paper(&colours);
        let mut rng = SplitMix64::new(1_000 + seed);
        let truth = thetas[(rng.next_u32() % 1000) as usize];
        let person = SimulatedHuman::rational(truth, true_beta).unwrap();
        let walk = |rng: &mut SplitMix64, ws: &mut [betafit::Lanes], table: &mut [f32]| {
            let start = (rng.next_u32() % 99) as usize;
            let agent = plan::Agent::new(Vec4::ZERO, 0.0);
            sample::demonstration(&world, &agent, start, ws, table, rng).unwrap()
        };

        // Calibration: 4 known rewards x 5 queries per type.
        let mut fitted = [1.0f32; 4];
        if seed == 0 {
            println!("seed 0 calibration (4 rewards x 5 queries per type):");
            println!(
                "{:<14} {:>6} {:>10} {:>8} {:>18}",
                "type", "true", "MLE", "median", "90% interval"
            );
        }
        for kind in TYPES {
            let mut cal: Vec<CalibrationObservation> = Vec::new();
            for r in 0..4 {
                let reward = thetas[(rng.next_u32() % 1000) as usize];
                for _ in 0..5 {
                    let (a, b) = (
                        walk(&mut rng, &mut ws[..], &mut table),
                        walk(&mut rng, &mut ws[..], &mut table),
                    );
                    let design = match kind {
                        FeedbackType::Demonstration => Query::Demonstration { start: r * 20 },
                        FeedbackType::Comparison => Query::Comparison { a: &a, b: &b },
                        _ => Query::EStop { traj: &a },
                    };
                    cal.push(
                        person
                            .calibrate(&world, reward, &design, &mut ws[..], &mut table, &mut rng)
                            .unwrap(),
                    );
                }
            }
            let mle = fit_mle(&world, &cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
            let mut logp = [0.0f32; 61];
            let post = fit_bayes(&world, &cal, &BetaGrid::DEFAULT, &mut ws[..], &mut logp).unwrap();
            let s = post.summary();
            fitted[kind.index()] = s.median;
            if seed == 0 {
                let bound = match mle.bound {
                    Some(b) => format!(" ({b:?})"),
                    None => String::new(),
                };
                println!(
                    "{:<14} {:>6} {:>10} {:>8.3} {:>8.3} .. {:<8.3}",
                    format!("{kind:?}"),
                    person.beta(kind),
                    format!("{:.3}{bound}", mle.beta),
                    s.median,
                    s.q05,
                    s.q95
                );
            }
        }

        // Inference: 5 queries per type about the person's own reward.
        let mut answers: Vec<(FeedbackType, Trajectory, Trajectory, Answer)> = Vec::new();
        for kind in TYPES {
            for j in 0..5 {
                let (a, b) = (
                    walk(&mut rng, &mut ws[..], &mut table),
                    walk(&mut rng, &mut ws[..], &mut table),
                );
                let design = match kind {
                    FeedbackType::Demonstration => Query::Demonstration { start: j * 7 },
                    FeedbackType::Comparison => Query::Comparison { a: &a, b: &b },
                    _ => Query::EStop { traj: &a },
                };
                let ans = person
                    .answer(&world, &design, &mut ws[..], &mut table, &mut rng)
                    .unwrap();
                answers.push((kind, a, b, ans));
            }
        }
        let mut run = |betas: [f32; 4]| -> f32 {
            let mut logw = vec![0.0f32; thetas.len()];
            let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
            for (kind, a, b, ans) in &answers {
                let beta = betas[kind.index()];
                let demo;
                let obs = match *ans {
                    Answer::Demonstration(d) => {
                        demo = [d];
                        Observation::Demonstrations(&demo)
                    }
                    Answer::Comparison(p) => Observation::Comparison { a, b, preferred: p },
                    Answer::EStop(t) => Observation::EStop { traj: a, stop: t },
                    Answer::Choice(_) => unreachable!(),
                };
                post.update(&world, beta, &obs, &mut ws[..]).unwrap();
            }
            let mean = post.summary().mean;
            regret(&world, truth, mean, 0, &mut ws[..])
                .unwrap()
                .normalised
        };
        let r_fit = run(fitted);
        let r_def = run([1.0; 4]);
        sum_fit += f64::from(r_fit);
        sum_def += f64::from(r_def);
        if seed == 0 {
            println!("seed 0 regret: fitted {r_fit:.4}, default (beta = 1) {r_def:.4}");
        }
    }
    println!(
        "mean normalised regret over {seeds} seeds: fitted {:.4}, default (beta = 1) {:.4}",
        sum_fit / seeds as f64,
        sum_def / seeds as f64
    );
}
