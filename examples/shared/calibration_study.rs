//! The calibration study of `examples/calibration.rs` and of the last part of
//! `examples/quickstart.rs`, for one seed: a simulated person with beta_demo =
//! 0.1, beta_comp = 10, beta_estop = 1 answers 4 calibration rewards x 5
//! queries per type; each type's beta is fitted (MLE, and the Bayesian median
//! with its 90 % interval); then 5 queries of each type about the person's own
//! reward are answered, and the posterior is built from the same answers under
//! each of the [`MODELS`]: the fitted betas, the default beta = 1 for every
//! type, and the default for one type only (demonstrations: 10 times too high;
//! comparisons: 10 times too low).

#[path = "stats.rs"]
pub mod stats;

use betafit::feedback::Observation;
use betafit::fit::{fit_bayes, fit_mle, BetaGrid, BetaRange, CalibrationObservation};
use betafit::metrics::{regret, reward_mse};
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

/// The betas the learner assumes when it infers the reward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    /// Each type's fitted beta (the Bayesian median).
    Fitted,
    /// beta = 1 for every type (the paper's default).
    Default,
    /// beta = 1 for demonstrations (10 times the true 0.1: over-estimated),
    /// the fitted beta for the other types.
    DefaultDemonstrations,
    /// beta = 1 for comparisons (a tenth of the true 10: under-estimated),
    /// the fitted beta for the other types.
    DefaultComparisons,
}

/// Every model, in the order of [`Outcome`]'s arrays.
pub const MODELS: [Model; 4] = [
    Model::Fitted,
    Model::Default,
    Model::DefaultDemonstrations,
    Model::DefaultComparisons,
];

impl Model {
    /// The betas it assumes, given the fitted ones.
    pub fn betas(self, fitted: [f32; 4]) -> [f32; 4] {
        let mut b = fitted;
        match self {
            Model::Fitted => {}
            Model::Default => b = [1.0; 4],
            Model::DefaultDemonstrations => b[FeedbackType::Demonstration.index()] = 1.0,
            Model::DefaultComparisons => b[FeedbackType::Comparison.index()] = 1.0,
        }
        b
    }
}

/// What one seed of the study gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Each type's fitted beta (the Bayesian median; 1 for choices, never asked).
    pub fitted: [f32; 4],
    /// Normalised regret of the posterior mean under each of [`MODELS`].
    pub regret: [f32; 4],
    /// Reward MSE of the posterior mean under each of [`MODELS`].
    pub mse: [f32; 4],
}

/// Run the study for `seed` on `thetas` (1000 super-Fibonacci rewards).
/// Prints the fits and the fitted and default regrets when `verbose`.
pub fn calibration_study(seed: u64, thetas: &[Vec4], verbose: bool) -> Outcome {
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
    let mut run = |betas: [f32; 4]| -> (f32, f32) {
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
        let r = regret(&world, truth, mean, 0, &mut ws[..]).unwrap();
        (r.normalised, reward_mse(truth, mean))
    };
    let mut out = Outcome {
        fitted,
        regret: [0.0; 4],
        mse: [0.0; 4],
    };
    for (i, model) in MODELS.into_iter().enumerate() {
        (out.regret[i], out.mse[i]) = run(model.betas(fitted));
    }
    if verbose {
        println!(
            "regret, seed {seed}: fitted {:.4}, default (beta = 1) {:.4}",
            out.regret[0], out.regret[1]
        );
    }
    out
}

/// How [`summary`] labels a model.
pub fn model_name(model: Model) -> &'static str {
    match model {
        Model::Fitted => "fitted",
        Model::Default => "default (beta = 1)",
        Model::DefaultDemonstrations => "fitted, demonstrations 1 (over-estimated)",
        Model::DefaultComparisons => "fitted, comparisons 1 (under-estimated)",
    }
}

/// A mean with its standard error (`mean ± s.e.`, or the mean alone for one
/// value), signed for differences.
fn mean_pm(xs: &[f64], signed: bool) -> String {
    let (m, se) = stats::mean_se(xs);
    let m = if signed {
        format!("{m:+.4}")
    } else {
        format!("{m:.4}")
    };
    if se.is_finite() {
        format!("{m:>8} ± {se:.4}")
    } else {
        format!("{m:>8}         ")
    }
}

/// `mean ± s.e.` to two decimals, for the sentence.
fn short(xs: &[f64]) -> String {
    let (m, se) = stats::mean_se(xs);
    if se.is_finite() {
        format!("{m:+.2} ± {se:.2}")
    } else {
        format!("{m:+.2}")
    }
}

/// Whether the paired differences `xs` have a mean more than two standard
/// errors above zero.
fn clearly_positive(xs: &[f64]) -> bool {
    let (m, se) = stats::mean_se(xs);
    se.is_finite() && m > 2.0 * se
}

/// `text` broken into lines of at most `width` characters at spaces.
fn wrap(text: &str, width: usize) -> String {
    let mut out = String::new();
    let mut line = String::new();
    // "a ± b" stays on one line.
    let mut words: Vec<String> = Vec::new();
    let mut glue = false;
    for word in text.split_whitespace() {
        match words.last_mut() {
            Some(last) if glue || word == "±" => {
                *last += " ";
                *last += word;
            }
            _ => words.push(word.to_string()),
        }
        glue = word == "±";
    }
    for word in &words {
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            out += &line;
            out.push('\n');
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line += word;
    }
    out += &line;
    out.push('\n');
    out
}

/// The text after the seeds' outcomes: each model's mean regret and reward
/// MSE (± s.e. over the seeds), each model's change against the fitted
/// betas paired by seed, and what that means, in one sentence that follows
/// the numbers (a difference counts when its mean exceeds two standard
/// errors).
pub fn summary(first_seed: u64, outcomes: &[Outcome]) -> String {
    use std::fmt::Write;
    let n = outcomes.len();
    if n == 0 {
        return String::from("no seeds\n");
    }
    let regret =
        |i: usize| -> Vec<f64> { outcomes.iter().map(|o| f64::from(o.regret[i])).collect() };
    let mse = |i: usize| -> Vec<f64> { outcomes.iter().map(|o| f64::from(o.mse[i])).collect() };
    let diff = |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x - y).collect() };
    let mut s = String::new();
    let last = first_seed + n as u64 - 1;
    if n < 2 {
        let _ = writeln!(s, "the same study for seed {first_seed}:");
    } else {
        let _ = writeln!(
            s,
            "the same study over {n} seeds ({first_seed} to {last}), mean ± s.e.:"
        );
    }
    let _ = writeln!(
        s,
        "{:<42} {:>17} {:>17}",
        "betas assumed", "regret", "reward MSE"
    );
    for (i, model) in MODELS.into_iter().enumerate() {
        let (r, m) = (mean_pm(&regret(i), false), mean_pm(&mse(i), false));
        let _ = writeln!(s, "{:<42} {r} {m}", model_name(model));
    }
    let _ = writeln!(s, "change against fitted, paired by seed:");
    for (i, model) in MODELS.into_iter().enumerate().skip(1) {
        let r = mean_pm(&diff(&regret(i), &regret(0)), true);
        let m = mean_pm(&diff(&mse(i), &mse(0)), true);
        let _ = writeln!(s, "{:<42} {r} {m}", model_name(model));
    }
    let d_regret = diff(&regret(1), &regret(0));
    let d_mse = diff(&mse(1), &mse(0));
    let over = diff(&mse(2), &mse(0));
    let under = diff(&mse(3), &mse(0));
    let sentence = if n < 2 {
        String::from(
            "What it means: one seed carries no standard error and cannot tell fitted from \
             default beta; run more seeds (--seeds).",
        )
    } else if clearly_positive(&d_regret) || clearly_positive(&d_mse) {
        let asymmetry = if clearly_positive(&diff(&over, &under)) {
            "over-estimating the noisy demonstrations' beta alone cost more than \
             under-estimating the careful comparisons'"
        } else if clearly_positive(&diff(&under, &over)) {
            "under-estimating the careful comparisons' beta alone cost more than \
             over-estimating the noisy demonstrations'"
        } else {
            "over-estimating the demonstrations' beta and under-estimating the comparisons' \
             could not be told apart"
        };
        let evidence = match (clearly_positive(&d_regret), clearly_positive(&d_mse)) {
            (true, true) => format!("regret {}, reward MSE {}", short(&d_regret), short(&d_mse)),
            (true, false) => format!(
                "regret {}; reward MSE {} is within noise",
                short(&d_regret),
                short(&d_mse)
            ),
            _ => format!(
                "reward MSE {}; regret {} is within noise",
                short(&d_mse),
                short(&d_regret)
            ),
        };
        format!(
            "What it means: assuming beta = 1 for a person whose betas are far from 1 made \
             the learned reward worse than fitting each type's beta ({evidence}, over {n} \
             seeds), and {asymmetry} (MSE {} against {}).",
            short(&over),
            short(&under)
        )
    } else {
        format!(
            "What it means: over these {n} seeds the default beta's cost (regret {}, reward \
             MSE {}) is within two standard errors of zero, so they cannot tell fitted from \
             default beta; run more seeds (--seeds) before concluding anything.",
            short(&d_regret),
            short(&d_mse)
        )
    };
    s += &wrap(&sentence, 88);
    s.lines().map(|l| l.trim_end().to_string() + "\n").collect()
}
