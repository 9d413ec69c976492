//! Beta recovery as in the paper's Table 2: for beta* in {0.1, 0.5, 1, 2, 5}
//! and each feedback type, 4 calibration rewards x 5 observations on the
//! paper's world, over 50 seeds. Prints the mean and median absolute and
//! relative errors of the §7a and §7b estimates
//! (`cargo test --release --test recovery -- --nocapture`) and asserts a bound
//! on the median relative error derived from the observed Fisher information.
//!
//! The bound. Near the truth, `x = log beta`, the MLE of seed `j` is
//! approximately `x_hat_j ~ N(x*, s_j^2)` with `s_j = 1 / sqrt(I_j)`, where
//! `I_j = -f_j''(x_hat_j)` is that seed's observed Fisher information (a
//! central second difference of `f` in `log beta`). Over seeds, `|x_hat - x*|`
//! then follows the mixture of half-normals `(1/n) sum_j |N(0, s_j^2)|`, whose
//! median `m` solves `(1/n) sum_j (2 Phi(m / s_j) - 1) = 1/2`. The sample
//! median of `n` draws has standard deviation `1 / (2 g(m) sqrt(n))`, with
//! `g(m) = (1/n) sum_j 2 phi(m / s_j) / s_j` the mixture density at `m`; we
//! allow 4 of these. A seed whose MLE sits at a bound has `I_j = 0`
//! (`s_j = inf`): it counts as an error larger than any `m`, so when half the
//! seeds sit at a bound the bound is infinite and nothing is asserted (the
//! MLE does not exist there, which is the point of §7b). The Bayesian median
//! is pulled towards the prior mean `mu` by about `(1 - w_j) |mu - x*|`,
//! `w_j = sigma^2 / (sigma^2 + s_j^2)` (normal likelihood times normal prior);
//! its bound adds the median over seeds of that pull. Finally
//! `|beta_hat / beta* - 1| <= exp(|x_hat - x*|) - 1`, increasing in the log error,
//! so the median relative error is bounded by `exp(bound) - 1`.

// Index loops mirror the formulas of MODEL.md here.
#![allow(clippy::needless_range_loop)]

use betafit::fit::{
    fit_bayes, fit_mle, log_likelihood, BetaGrid, BetaRange, CalibrationObservation,
};
use betafit::plan;
use betafit::rand_core::RngCore;
use betafit::rng::SplitMix64;
use betafit::sim::{Query, SimulatedHuman};
use betafit::world::random_colours;
use betafit::{sample, FeedbackType, Trajectory, Vec4, World};

const BETAS: [f32; 5] = [0.1, 0.5, 1.0, 2.0, 5.0];
const SEEDS: u64 = 50;
const PRIOR_SD: f64 = 2.0;

fn unit(rng: &mut SplitMix64) -> Vec4 {
    loop {
        let v = Vec4::new(
            betafit::rng::uniform(rng) * 2.0 - 1.0,
            betafit::rng::uniform(rng) * 2.0 - 1.0,
            betafit::rng::uniform(rng) * 2.0 - 1.0,
            betafit::rng::uniform(rng) * 2.0 - 1.0,
        );
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    }
}

struct Study {
    world: World,
    cal: Vec<CalibrationObservation>,
}

/// One seed's calibration study: 4 random rewards x 5 answers of `kind`.
fn study(kind: FeedbackType, beta: f32, seed: u64) -> Study {
    let mut colours = [0u8; 100];
    random_colours(1000 + seed, &mut colours);
    let world = World::paper(&colours);
    let mut rng = SplitMix64::new(seed * 7919 + kind.index() as u64);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(&world)];
    let person = SimulatedHuman::rational(unit(&mut rng), [beta; 4]).unwrap();
    let random_walk =
        |rng: &mut SplitMix64, ws: &mut [betafit::Lanes], table: &mut [f32]| -> Trajectory {
            let start = (rng.next_u32() % 99) as usize;
            sample::demonstration(
                &world,
                &plan::Agent::new(Vec4::ZERO, 0.0),
                start,
                ws,
                table,
                rng,
            )
            .unwrap()
        };
    let mut cal = Vec::new();
    for _ in 0..4 {
        let reward = unit(&mut rng);
        for _ in 0..5 {
            let (ta, tb) = (
                random_walk(&mut rng, &mut ws[..], &mut table),
                random_walk(&mut rng, &mut ws[..], &mut table),
            );
            let start = (rng.next_u32() % 99) as usize;
            let design = match kind {
                FeedbackType::Demonstration => Query::Demonstration { start },
                FeedbackType::Comparison => Query::Comparison { a: &ta, b: &tb },
                _ => Query::EStop { traj: &ta },
            };
            cal.push(
                person
                    .calibrate(&world, reward, &design, &mut ws[..], &mut table, &mut rng)
                    .unwrap(),
            );
        }
    }
    Study { world, cal }
}

fn phi(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

fn big_phi(z: f64) -> f64 {
    0.5 * (1.0 + libm::erf(z / std::f64::consts::SQRT_2))
}

/// Median of the half-normal mixture and the sd of a sample median (see top).
fn mixture_median(s: &[f64]) -> (f64, f64) {
    let n = s.len() as f64;
    let cdf = |m: f64| {
        s.iter()
            .map(|&sj| {
                if sj.is_finite() {
                    2.0 * big_phi(m / sj) - 1.0
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            / n
    };
    if cdf(1e6) < 0.5 {
        return (f64::INFINITY, 0.0);
    }
    let (mut lo, mut hi) = (0.0, 1e6);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < 0.5 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let m = 0.5 * (lo + hi);
    let g = s
        .iter()
        .map(|&sj| {
            if sj.is_finite() {
                2.0 * phi(m / sj) / sj
            } else {
                0.0
            }
        })
        .sum::<f64>()
        / n;
    (m, 1.0 / (2.0 * g * n.sqrt()))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn beta_recovery_median_relative_error_is_within_the_fisher_information_bound() {
    let mut ws = Box::new(plan::workspace());
    println!(
        "{:<6} {:>5} | {:>8} {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} {:>8} | {:>5} {:>8}",
        "type",
        "beta*",
        "mle_mAE",
        "mle_mdAE",
        "mle_mRE",
        "mle_mdRE",
        "bay_mAE",
        "bay_mdAE",
        "bay_mRE",
        "bay_mdRE",
        "bound",
        "RE_bound"
    );
    for kind in [
        FeedbackType::Demonstration,
        FeedbackType::Comparison,
        FeedbackType::EStop,
    ] {
        for &beta_star in &BETAS {
            let x_star = f64::from(beta_star).ln();
            let (mut mle, mut bay, mut s, mut pull) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let mut at_bound = 0;
            for seed in 0..SEEDS {
                let st = study(kind, beta_star, seed);
                let fit = fit_mle(&st.world, &st.cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
                let mut logp = [0.0f32; 61];
                let post = fit_bayes(
                    &st.world,
                    &st.cal,
                    &BetaGrid::DEFAULT,
                    &mut ws[..],
                    &mut logp,
                )
                .unwrap();
                mle.push(f64::from(fit.beta));
                bay.push(f64::from(post.median()));
                let sj = if fit.bound.is_some() {
                    at_bound += 1;
                    f64::INFINITY
                } else {
                    let x = f64::from(fit.beta).ln();
                    let h = 0.05;
                    let betas = [(x - h).exp() as f32, fit.beta, (x + h).exp() as f32];
                    let mut f = [0.0f32; 3];
                    log_likelihood(&st.world, &st.cal, &betas, &mut ws[..], &mut f).unwrap();
                    let info =
                        -(f64::from(f[0]) - 2.0 * f64::from(f[1]) + f64::from(f[2])) / (h * h);
                    if info > 0.0 {
                        1.0 / info.sqrt()
                    } else {
                        f64::INFINITY
                    }
                };
                s.push(sj);
                let w = if sj.is_finite() {
                    PRIOR_SD * PRIOR_SD / (PRIOR_SD * PRIOR_SD + sj * sj)
                } else {
                    0.0
                };
                pull.push((1.0 - w) * x_star.abs());
            }
            let abs_err = |v: &[f64]| {
                v.iter()
                    .map(|b| (b - f64::from(beta_star)).abs())
                    .collect::<Vec<_>>()
            };
            let rel_err = |v: &[f64]| {
                v.iter()
                    .map(|b| (b / f64::from(beta_star) - 1.0).abs())
                    .collect::<Vec<_>>()
            };
            let (mut ma, mr, mut ba, br) =
                (abs_err(&mle), rel_err(&mle), abs_err(&bay), rel_err(&bay));
            let (m, sd_med) = mixture_median(&s);
            let bound_mle = m + 4.0 * sd_med;
            let bound_bay = bound_mle + median(&mut pull.clone());
            let re_mle = bound_mle.exp() - 1.0;
            let re_bay = bound_bay.exp() - 1.0;
            let (md_mr, md_br) = (median(&mut mr.clone()), median(&mut br.clone()));
            println!(
                "{:<6} {:>5} | {:>8.3} {:>8.3} {:>8.3} {:>8.3} | {:>8.3} {:>8.3} {:>8.3} {:>8.3} | {:>2}/{:<2} {:>8.3}",
                format!("{kind:?}").chars().take(6).collect::<String>(),
                beta_star,
                mean(&ma),
                median(&mut ma),
                mean(&mr),
                md_mr,
                mean(&ba),
                median(&mut ba),
                mean(&br),
                md_br,
                at_bound,
                SEEDS,
                re_mle
            );
            if bound_mle.is_finite() {
                assert!(
                    md_mr <= re_mle,
                    "{kind:?} beta* {beta_star}: MLE median rel err {md_mr} > {re_mle}"
                );
                assert!(
                    md_br <= re_bay,
                    "{kind:?} beta* {beta_star}: Bayes median rel err {md_br} > {re_bay}"
                );
            }
        }
    }
}
