//! A calibration study end to end (MODEL.md §7, §8, §10): a simulated person
//! with beta_demo = 0.1, beta_comp = 10, beta_estop = 1 answers 4 calibration
//! rewards x 5 queries per feedback type; each type's beta is fitted (MLE and
//! Bayesian median with its 90 % interval); then the person answers 5 queries
//! of each type about their own reward, and the posterior is built once with
//! the fitted betas and once with the default beta = 1. Prints both regrets.
//!
//! `cargo run --release --example calibration [-- --seeds N]` (default 10).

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
    let (mut sum_fit, mut sum_def) = (0.0f64, 0.0f64);
    for seed in 0..seeds {
        let (r_fit, r_def) = calibration_study::calibration_study(seed, &thetas, seed == 0);
        sum_fit += f64::from(r_fit);
        sum_def += f64::from(r_def);
    }
    println!(
        "mean normalised regret over {seeds} seeds: fitted {:.4}, default (beta = 1) {:.4}",
        sum_fit / seeds as f64,
        sum_def / seeds as f64
    );
}
