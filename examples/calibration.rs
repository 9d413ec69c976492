//! A calibration study end to end (MODEL.md §7, §8, §10): a simulated person
//! with beta_demo = 0.1, beta_comp = 10, beta_estop = 1 answers 4 calibration
//! rewards x 5 queries per feedback type; each type's beta is fitted (MLE and
//! Bayesian median with its 90 % interval); then the person answers 5 queries
//! of each type about their own reward, and the posterior is built from those
//! answers with the fitted betas, with the default beta = 1, and with the
//! default for one type only. Prints, over the seeds, each model's mean
//! normalised regret and reward MSE with their standard errors (the last part
//! of `examples/quickstart.rs` is this study over 50 seeds).
//!
//! `cargo run --release --example calibration [-- --seeds N]` (default 10;
//! seeds 0 to N - 1, the first printed in detail).

#[path = "shared/calibration_study.rs"]
mod calibration_study;

use betafit::posterior::super_fibonacci;
use betafit::Vec4;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args
        .iter()
        .position(|a| a == "--seeds")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let outcomes: Vec<_> = (0..seeds)
        .map(|seed| calibration_study::calibration_study(seed, &thetas, seed == 0))
        .collect();
    print!("{}", calibration_study::summary(0, &outcomes));
}
