//! The calibration study of `examples/calibration.rs` for one seed: a
//! simulated person with beta_demo = 0.1, beta_comp = 10, beta_estop = 1
//! answers 4 calibration rewards x 5 queries per type; each type's beta is
//! fitted (MLE, and the Bayesian median with its 90 % interval); then 5 queries
//! of each type about the person's own reward are answered, and the posterior
//! is built with the fitted betas and with the default beta = 1.

use betafit::feedback::Observation;
use betafit::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, CalibrationObservation};
use betafit::metrics::regret;
use betafit::posterior::Posterior;
use betafit::rand_core::RngCore;
use betafit::rng::SplitMix64;
use betafit::sim::{Answer, Query, SimulatedHuman};
use betafit::world::random_colours;
use betafit::{plan, sample, FeedbackType, Trajectory, Vec4, World};

const TYPES: [FeedbackType; 3] = [
    FeedbackType::Demonstration,
    FeedbackType::Comparison,
    FeedbackType::EStop,
];

/// The true betas of the simulated person (demonstration, comparison, e-stop, choice).
pub const TRUE_BETA: [f32; 4] = [0.1, 10.0, 1.0, 1.0];

/// Run the study for `seed` on `thetas` (1000 super-Fibonacci rewards) and
/// return the normalised regrets (fitted, default). Prints the fits and the
/// regrets when `verbose`.
pub fn calibration_study(seed: u64, thetas: &[Vec4], verbose: bool) -> (f32, f32) {
    let true_beta = TRUE_BETA;
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&World::paper(&[0; 100]))];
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
    if verbose {
        println!("calibration, seed {seed} (4 rewards x 5 queries per type):");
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
        if verbose {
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
        let mut post = Posterior::uniform(thetas, &mut logw).unwrap();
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
    if verbose {
        println!("regret, seed {seed}: fitted {r_fit:.4}, default (beta = 1) {r_def:.4}");
    }

    (r_fit, r_def)
}
