//! Fitting beta (MODEL.md §7) against computations done another way: an f64
//! soft value iteration written here from §4, brute-force grids and
//! enumeration of (theta, beta_1, beta_2).

// Index loops mirror the formulas of MODEL.md here.
#![allow(clippy::needless_range_loop)]

use betafit::feedback::{FeedbackType, Observation, Preference};
use betafit::fit::{
    fit_bayes, fit_mle, log_likelihood, BetaGrid, BetaPosterior, BetaRange, Bound,
    CalibrationAnswer, CalibrationObservation, MarginalLearner,
};
use betafit::plan;
use betafit::rng::SplitMix64;
use betafit::sample;
use betafit::world::random_colours;
use betafit::{Trajectory, Vec4, World, WorldConfig};

/// `log pi_t(a | s)` for every `(t, s, a)` by §4 in f64: `[t][s][a]`.
fn reference_log_policy(world: &World, theta: Vec4, beta: f64) -> Vec<Vec<[f64; 4]>> {
    let s_n = world.cells();
    let t_n = world.horizon();
    let mut v = vec![0.0f64; s_n];
    let mut out = vec![vec![[0.0; 4]; s_n]; t_n];
    for t in (0..t_n).rev() {
        let mut v_new = vec![0.0; s_n];
        for s in 0..s_n {
            let moves = world.moves(s);
            let mut q = [0.0f64; 4];
            for (a, qa) in q.iter_mut().enumerate() {
                for (b, &n) in moves.iter().enumerate() {
                    let p = f64::from(world.move_prob(a, b));
                    *qa += p * (f64::from(world.landing_reward(theta, s, n)) + v[n]);
                }
            }
            let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = q.iter().map(|&x| (beta * (x - m)).exp()).sum::<f64>().ln();
            v_new[s] = m + lse / beta;
            for a in 0..4 {
                out[t][s][a] = beta * (q[a] - m) - lse;
            }
        }
        v = v_new;
    }
    out
}

fn reference_f(world: &World, cal: &[CalibrationObservation], beta: f64) -> f64 {
    let mut f = 0.0;
    for c in cal {
        match &c.answer {
            CalibrationAnswer::Demonstration(d) => {
                let lp = reference_log_policy(world, c.reward, beta);
                for t in 0..d.len() {
                    let (s, _, a) = d.step(t);
                    f += lp[t][s][a];
                }
            }
            CalibrationAnswer::Comparison { a, b, preferred } => {
                let ra = f64::from(world.features(a, 1.0).ret(c.reward, world.goal_reward()));
                let rb = f64::from(world.features(b, 1.0).ret(c.reward, world.goal_reward()));
                let x = match preferred {
                    Preference::A => beta * (ra - rb),
                    Preference::B => beta * (rb - ra),
                };
                f += -(1.0 + (-x).exp()).ln();
            }
            _ => unreachable!(),
        }
    }
    f
}

fn tiny_world() -> World {
    World::new(&WorldConfig {
        width: 3,
        height: 2,
        colours: &[0, 1, 2, 3, 0, 1],
        goal: 5,
        eps: 0.1,
        horizon: 4,
        goal_reward: 0.5,
    })
    .unwrap()
}

/// Demonstrations of an agent with `beta` under a few rewards.
fn demo_set(world: &World, beta: f32, seed: u64, per_reward: usize) -> Vec<CalibrationObservation> {
    let rewards = [
        Vec4::new(0.8, -0.4, 0.2, -0.4),
        Vec4::new(-0.5, 0.5, 0.5, -0.5),
        Vec4::new(0.1, 0.3, -0.9, 0.3),
    ];
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(world)];
    let mut rng = SplitMix64::new(seed);
    let mut out = Vec::new();
    for r in rewards {
        for j in 0..per_reward {
            let d = sample::demonstration(
                world,
                &plan::Agent::new(r, beta),
                j % 5,
                &mut ws[..],
                &mut table,
                &mut rng,
            )
            .unwrap();
            out.push(CalibrationObservation {
                reward: r,
                answer: CalibrationAnswer::Demonstration(d),
            });
        }
    }
    out
}

#[test]
fn log_likelihood_of_demonstrations_matches_f64_soft_value_iteration() {
    let w = tiny_world();
    let cal = demo_set(&w, 1.5, 3, 4);
    let betas = [0.001f32, 0.1, 0.7, 1.0, 3.0, 10.0, 100.0, 1000.0, 2.0];
    let mut out = [0.0f32; 9];
    let mut ws = Box::new(plan::workspace());
    log_likelihood(&w, &cal, &betas, &mut ws[..], &mut out).unwrap();
    for (&b, &got) in betas.iter().zip(&out) {
        let want = reference_f(&w, &cal, f64::from(b));
        // f32 planning: beta multiplies the rounding of Q (MODEL.md tolerance hints).
        let tol = 1e-4 * want.abs().max(1.0) * f64::from(b).max(1.0);
        assert!(
            (f64::from(got) - want).abs() < tol,
            "beta {b}: {got} vs {want}"
        );
    }
}

#[test]
fn log_likelihood_of_many_demonstrations_per_reward_matches_f64_soft_value_iteration() {
    // 20 demonstrations per reward (the rows of 20 walks at once), against
    // f64 at the tolerance MODEL.md's hints give for demonstrations.
    let w = tiny_world();
    let cal = demo_set(&w, 0.8, 5, 20);
    let steps: usize = cal
        .iter()
        .map(|c| match &c.answer {
            CalibrationAnswer::Demonstration(d) => d.len(),
            _ => 0,
        })
        .sum();
    let betas = [0.01f32, 1.0, 30.0, 1000.0];
    let mut out = [0.0f32; 4];
    let mut ws = Box::new(plan::workspace());
    log_likelihood(&w, &cal, &betas, &mut ws[..], &mut out).unwrap();
    for (&b, &got) in betas.iter().zip(&out) {
        let want = reference_f(&w, &cal, f64::from(b));
        // MODEL's tolerance hints: relative 1e-4, or 1e-2 per 25 steps at
        // beta = 1000 (beta times the f32 rounding of Q).
        let tol = 1e-4 * want.abs().max(1.0) + 1e-2 * (steps as f64 / 25.0) * f64::from(b) / 1000.0;
        assert!(
            (f64::from(got) - want).abs() < tol,
            "beta {b}: {got} vs {want}"
        );
    }
}

#[test]
fn demonstration_mle_is_the_maximum_of_a_dense_f64_grid() {
    let w = tiny_world();
    let cal = demo_set(&w, 2.0, 11, 5);
    let mut ws = Box::new(plan::workspace());
    let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
    assert_eq!(fit.bound, None);
    // Dense scan in log beta over [0.01, 100] with 4001 points, then refine.
    let (mut best_x, mut best_f) = (0.0, f64::NEG_INFINITY);
    for k in 0..=4000 {
        let x = (0.01f64).ln() + (1e4f64).ln() * k as f64 / 4000.0;
        let f = reference_f(&w, &cal, x.exp());
        if f > best_f {
            best_f = f;
            best_x = x;
        }
    }
    // The grid step is 2.3e-3 in log beta; the likelihood is flat near its
    // maximum, so compare log-likelihoods (and beta within a few grid steps).
    assert!(
        (f64::from(fit.beta).ln() - best_x).abs() < 0.02,
        "{} vs {}",
        fit.beta,
        best_x.exp()
    );
    assert!(f64::from(fit.log_likelihood) >= best_f - 1e-3);
    let f_at_fit = reference_f(&w, &cal, f64::from(fit.beta));
    assert!((f_at_fit - f64::from(fit.log_likelihood)).abs() < 1e-3);
}

fn comparison_set(
    reward: Vec4,
    diffs_ok: &[(Trajectory, Trajectory, bool)],
) -> Vec<CalibrationObservation> {
    diffs_ok
        .iter()
        .map(|&(a, b, pref_a)| CalibrationObservation {
            reward,
            answer: CalibrationAnswer::Comparison {
                a,
                b,
                preferred: if pref_a { Preference::A } else { Preference::B },
            },
        })
        .collect()
}

/// 20 comparisons on the paper's world: random trajectory pairs, 4 rewards.
fn paper_comparisons(all_optimal: bool, seed: u64) -> (World, Vec<CalibrationObservation>) {
    let mut colours = [0u8; 100];
    random_colours(5, &mut colours);
    let w = World::paper(&colours);
    let mut rng = SplitMix64::new(seed);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(&w)];
    let mut cal = Vec::new();
    for r in 0..4 {
        let reward = Vec4::new(
            [0.7, -0.3, 0.1, -0.6][r],
            [0.2, 0.8, -0.5, 0.1][r],
            [-0.6, 0.4, 0.7, 0.3][r],
            [0.3, -0.3, -0.5, 0.7][r],
        )
        .normalize();
        let mut pairs = Vec::new();
        for _ in 0..5 {
            let mut draw = |rng: &mut SplitMix64| {
                sample::demonstration(
                    &w,
                    &plan::Agent::new(reward, 0.0),
                    0,
                    &mut ws[..],
                    &mut table,
                    rng,
                )
                .unwrap()
            };
            let a = draw(&mut rng);
            let b = draw(&mut rng);
            let ra = w.features(&a, 1.0).ret(reward, 0.0);
            let rb = w.features(&b, 1.0).ret(reward, 0.0);
            let pref_a = if all_optimal {
                ra >= rb
            } else {
                sample::comparison(1.0, ra, rb, &mut rng).unwrap() == Preference::A
            };
            pairs.push((a, b, pref_a));
        }
        cal.extend(comparison_set(reward, &pairs));
    }
    (w, cal)
}

#[test]
fn all_optimal_comparisons_give_the_upper_bound_and_a_finite_bayesian_median_below_it() {
    let (w, cal) = paper_comparisons(true, 21);
    let mut ws = Box::new(plan::workspace());
    let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
    assert_eq!(fit.bound, Some(Bound::Upper));
    assert_eq!(fit.beta, 1000.0);
    let mut logp = [0.0f32; 61];
    let post = fit_bayes(&w, &cal, &BetaGrid::DEFAULT, &mut ws[..], &mut logp).unwrap();
    let s = post.summary();
    assert!(s.median.is_finite() && s.median < 1000.0, "{s:?}");
    assert!(s.q05 < fit.beta && s.q05 <= s.median && s.median <= s.q95);
    // Every answer optimal: f rises with beta, so the posterior is the prior
    // tilted upwards; its median is above the prior's (beta = 1).
    assert!(s.median > 1.0, "{s:?}");
}

/// Quantile of a density that is piecewise constant in log beta, by fine
/// numerical integration (1000 sub-steps per cell), independently of the
/// library's closed-form inversion.
fn brute_quantile(log_beta: &[f64], p: &[f64], q: f64) -> f64 {
    let h = log_beta[1] - log_beta[0];
    let sub = 1000;
    let mut cum = 0.0;
    for (b, &pb) in p.iter().enumerate() {
        for j in 0..sub {
            let x = log_beta[b] - 0.5 * h + h * (j as f64 + 1.0) / sub as f64;
            cum += pb / sub as f64;
            if cum >= q {
                return x.clamp(log_beta[0], *log_beta.last().unwrap());
            }
        }
    }
    *log_beta.last().unwrap()
}

#[test]
fn bayesian_beta_matches_a_brute_force_grid_posterior() {
    let (w, cal) = paper_comparisons(false, 8);
    let grid = BetaGrid::new(BetaRange::new(0.01, 100.0).unwrap(), 21, 0.5, 1.5).unwrap();
    let mut logp = [0.0f32; 21];
    let mut ws = Box::new(plan::workspace());
    let post = fit_bayes(&w, &cal, &grid, &mut ws[..], &mut logp).unwrap();
    // Brute force: f64 prior and likelihood at each grid point, normalised.
    let xs: Vec<f64> = (0..21)
        .map(|b| (0.01f64).ln() + (1e4f64).ln() * b as f64 / 20.0)
        .collect();
    let raw: Vec<f64> = xs
        .iter()
        .map(|&x| -0.5 * ((x - 0.5) / 1.5).powi(2) + reference_f(&w, &cal, x.exp()))
        .collect();
    let m = raw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = raw.iter().map(|r| (r - m).exp()).sum();
    let p: Vec<f64> = raw.iter().map(|r| (r - m).exp() / z).collect();
    for (b, (&lp, &pb)) in post.log_probs().iter().zip(&p).enumerate() {
        assert!((f64::from(lp).exp() - pb).abs() < 1e-5, "point {b}");
    }
    for q in [0.05f32, 0.25, 0.5, 0.75, 0.95] {
        let got = f64::from(post.quantile(q).unwrap()).ln();
        let want = brute_quantile(&xs, &p, f64::from(q));
        // Integration resolution: a thousandth of a cell (0.46 / 1000).
        assert!((got - want).abs() < 1e-3, "q {q}: {got} vs {want}");
    }
    assert_eq!(post.median(), post.quantile(0.5).unwrap());
    assert!(post.quantile(1.5).is_err());
}

#[test]
fn quantiles_are_clipped_to_the_grid_ends() {
    // All mass on the first point: every quantile below its midpoint would lie
    // in the outer half cell; it is clipped to beta_min.
    let grid = BetaGrid::new(BetaRange::new(0.1, 10.0).unwrap(), 3, 0.0, 2.0).unwrap();
    let logp = [0.0f32, f32::NEG_INFINITY, f32::NEG_INFINITY];
    let post = BetaPosterior::new(grid, &logp).unwrap();
    assert!((post.quantile(0.2).unwrap() - 0.1).abs() < 1e-6);
    // Uniform mass: the CDF is linear over [x0 - h/2, x2 + h/2]; the median is x1.
    let logp = [-(3f32.ln()); 3];
    let post = BetaPosterior::new(grid, &logp).unwrap();
    assert!((post.median() - 1.0).abs() < 1e-5);
    // q = 1/6 is the first cell's midpoint; q = 0.1 lies inside the clipped half cell.
    assert!((post.quantile(1.0 / 6.0).unwrap() - 0.1).abs() < 1e-5);
    assert!((post.quantile(0.1).unwrap() - 0.1).abs() < 1e-6);
    // q = 0.5 + 1/6 is the middle cell's upper edge, sqrt(10) in beta.
    let q = post.quantile(0.5 + 1.0 / 6.0).unwrap();
    assert!((q - 10f32.sqrt()).abs() < 1e-4, "{q}");
}

#[test]
fn marginal_learner_matches_brute_force_enumeration_of_theta_and_both_betas() {
    let w = tiny_world();
    let thetas = [
        Vec4::new(0.8, -0.4, 0.2, -0.4).normalize(),
        Vec4::new(-0.5, 0.5, 0.5, -0.5),
        Vec4::new(0.1, 0.3, -0.9, 0.3).normalize(),
        Vec4::new(0.0, -0.6, 0.0, 0.8),
        Vec4::new(0.6, 0.0, -0.8, 0.0),
    ];
    let log_prior = [0.1f32, -0.3, 0.0, 0.4, -0.2];
    let grid = BetaGrid::new(BetaRange::new(0.1, 10.0).unwrap(), 3, 0.0, 2.0).unwrap();
    let betas = [0.1f64, 1.0, 10.0];
    let mut tables = vec![0.0f32; MarginalLearner::table_len(thetas.len(), &grid)];
    let mut learner = MarginalLearner::with_prior(&thetas, &log_prior, grid, &mut tables).unwrap();
    let mut ws = Box::new(plan::workspace());
    // Observations of two types from a person with theta_1: demos and comparisons.
    let demos = demo_set(&w, 3.0, 4, 1);
    let demos: Vec<Trajectory> = demos
        .iter()
        .map(|c| match c.answer {
            CalibrationAnswer::Demonstration(d) => d,
            _ => unreachable!(),
        })
        .collect();
    let ta = Trajectory::new(&[0, 1, 2], &[3, 1]).unwrap();
    let tb = Trajectory::new(&[0, 3, 4, 5], &[1, 3, 3]).unwrap();
    let tc = Trajectory::new(&[0, 0], &[0]).unwrap();
    let comparisons = [
        (ta, tb, Preference::B),
        (tc, ta, Preference::A),
        (tb, tc, Preference::A),
    ];
    learner
        .update(&w, &Observation::Demonstrations(&demos), &mut ws[..])
        .unwrap();
    for (a, b, p) in &comparisons {
        learner
            .update(
                &w,
                &Observation::Comparison {
                    a,
                    b,
                    preferred: *p,
                },
                &mut ws[..],
            )
            .unwrap();
    }
    // Brute force over (i, b1, b2), all in f64.
    let lp: Vec<f64> = {
        let raw: Vec<f64> = betas
            .iter()
            .map(|b: &f64| -0.5 * (b.ln() / 2.0).powi(2))
            .collect();
        let z = raw.iter().map(|r| r.exp()).sum::<f64>().ln();
        raw.iter().map(|r| r - z).collect()
    };
    let demo_ll = |i: usize, beta: f64| -> f64 {
        let pol = reference_log_policy(&w, thetas[i], beta);
        demos
            .iter()
            .map(|d| {
                (0..d.len())
                    .map(|t| {
                        let (s, _, a) = d.step(t);
                        pol[t][s][a]
                    })
                    .sum::<f64>()
            })
            .sum()
    };
    let comp_ll = |i: usize, beta: f64| -> f64 {
        comparisons
            .iter()
            .map(|(a, b, p)| {
                let ra = f64::from(w.features(a, 1.0).ret(thetas[i], 0.5));
                let rb = f64::from(w.features(b, 1.0).ret(thetas[i], 0.5));
                let x = if *p == Preference::A {
                    beta * (ra - rb)
                } else {
                    beta * (rb - ra)
                };
                -(1.0 + (-x).exp()).ln()
            })
            .sum()
    };
    let mut joint = vec![[[0.0f64; 3]; 3]; thetas.len()];
    for i in 0..thetas.len() {
        for b1 in 0..3 {
            for b2 in 0..3 {
                joint[i][b1][b2] = f64::from(log_prior[i])
                    + lp[b1]
                    + lp[b2]
                    + demo_ll(i, betas[b1])
                    + comp_ll(i, betas[b2]);
            }
        }
    }
    let m = joint
        .iter()
        .flatten()
        .flatten()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = joint
        .iter()
        .flatten()
        .flatten()
        .map(|x| (x - m).exp())
        .sum();
    let p = |i: usize, b1: usize, b2: usize| (joint[i][b1][b2] - m).exp() / z;
    let mut logw = [0.0f32; 5];
    learner.reward_posterior(&mut logw).unwrap();
    for i in 0..thetas.len() {
        let want: f64 = (0..3)
            .flat_map(|b1| (0..3).map(move |b2| (b1, b2)))
            .map(|(b1, b2)| p(i, b1, b2))
            .sum();
        assert!(
            (f64::from(logw[i]).exp() - want).abs() < 1e-4,
            "theta {i}: {} vs {want}",
            logw[i].exp()
        );
    }
    let mut lb = [0.0f32; 3];
    let demo_post = learner
        .beta_posterior(FeedbackType::Demonstration, &mut lb)
        .unwrap();
    for b1 in 0..3 {
        let want: f64 = (0..thetas.len())
            .flat_map(|i| (0..3).map(move |b2| (i, b2)))
            .map(|(i, b2)| p(i, b1, b2))
            .sum();
        assert!(
            (f64::from(demo_post.log_probs()[b1]).exp() - want).abs() < 1e-4,
            "b1 {b1}"
        );
    }
    let mut lb2 = [0.0f32; 3];
    let comp_post = learner
        .beta_posterior(FeedbackType::Comparison, &mut lb2)
        .unwrap();
    for b2 in 0..3 {
        let want: f64 = (0..thetas.len())
            .flat_map(|i| (0..3).map(move |b1| (i, b1)))
            .map(|(i, b1)| p(i, b1, b2))
            .sum();
        assert!(
            (f64::from(comp_post.log_probs()[b2]).exp() - want).abs() < 1e-4,
            "b2 {b2}"
        );
    }
    // A type without observations keeps its prior.
    let mut lb3 = [0.0f32; 3];
    let estop_post = learner
        .beta_posterior(FeedbackType::EStop, &mut lb3)
        .unwrap();
    for b in 0..3 {
        assert!((f64::from(estop_post.log_probs()[b]) - lp[b]).abs() < 1e-5);
    }
}

#[test]
fn marginal_learner_rejects_bad_input_and_changes_nothing() {
    let w = tiny_world();
    let thetas = [Vec4::X, Vec4::Y];
    let grid = BetaGrid::new(BetaRange::new(0.1, 10.0).unwrap(), 3, 0.0, 2.0).unwrap();
    let mut small = vec![0.0f32; 5];
    assert!(MarginalLearner::new(&thetas, grid, &mut small).is_err());
    let mut tables = vec![0.0f32; MarginalLearner::table_len(2, &grid)];
    let mut learner = MarginalLearner::new(&thetas, grid, &mut tables).unwrap();
    let mut ws = Box::new(plan::workspace());
    let bad = Trajectory::new(&[0, 5], &[3]).unwrap(); // 0 -> 5 is not a move
    let ok = Trajectory::new(&[0, 1], &[3]).unwrap();
    let r = learner.update(
        &w,
        &Observation::Comparison {
            a: &bad,
            b: &ok,
            preferred: Preference::A,
        },
        &mut ws[..],
    );
    assert!(r.is_err());
    for b in 0..3 {
        for i in 0..2 {
            assert_eq!(
                learner.log_likelihood(FeedbackType::Comparison, b, i),
                Some(0.0)
            );
        }
    }
}

#[test]
fn marginal_update_whose_top_grid_beta_overflows_is_refused_before_any_row_changes() {
    let w = tiny_world();
    let thetas = [Vec4::new(1.0, 0.0, 0.0, 0.0), Vec4::new(0.0, 1.0, 0.0, 0.0)];
    // beta 0.1 scales this choice's returns far below the overflow bound, 1e30 beyond it.
    let grid = BetaGrid::new(BetaRange::new(0.1, 1.0e30).unwrap(), 4, 0.0, 2.0).unwrap();
    let mut tables = vec![0.0f32; MarginalLearner::table_len(2, &grid)];
    let mut learner = MarginalLearner::new(&thetas, grid, &mut tables).unwrap();
    let mut ws = Box::new(plan::workspace());
    let options = [
        betafit::Features {
            phi: Vec4::new(3.0, 0.0, 0.0, 0.0),
            goal: 0.0,
        },
        betafit::Features {
            phi: Vec4::new(0.0, 3.0, 0.0, 0.0),
            goal: 0.0,
        },
    ];
    let obs = Observation::Choice {
        options: &options,
        chosen: 0,
    };
    // The smallest grid beta alone is a valid likelihood (the row that used to be added).
    let mut row = [0.0f32; 2];
    betafit::feedback::add_log_likelihoods(&w, &thetas, grid.beta(0), &obs, &mut ws[..], &mut row)
        .unwrap();
    assert!(row[0] < 0.0);
    assert!(learner.update(&w, &obs, &mut ws[..]).is_err());
    assert!(!learner.observed(FeedbackType::Choice));
    for b in 0..4 {
        for i in 0..2 {
            assert_eq!(
                learner.log_likelihood(FeedbackType::Choice, b, i),
                Some(0.0)
            );
        }
    }
}

#[test]
fn a_resumed_marginal_learner_gives_the_posteriors_of_the_one_that_filled_its_tables() {
    let w = tiny_world();
    let mut thetas = vec![Vec4::ZERO; 16];
    betafit::posterior::super_fibonacci(&mut thetas);
    let grid = BetaGrid::new(BetaRange::new(0.1, 10.0).unwrap(), 5, 0.0, 2.0).unwrap();
    let mut tables = vec![0.0f32; MarginalLearner::table_len(16, &grid)];
    let mut ws = Box::new(plan::workspace());
    let a = Trajectory::new(&[0, 1, 2], &[3, 3]).unwrap();
    let b = Trajectory::new(&[0, 3, 4], &[1, 3]).unwrap();
    let (mut want_w, mut want_b) = (vec![0.0f32; 16], vec![0.0f32; 5]);
    {
        let mut learner = MarginalLearner::new(&thetas, grid, &mut tables).unwrap();
        learner
            .update(&w, &Observation::Demonstrations(&[a]), &mut ws[..])
            .unwrap();
        learner
            .update(
                &w,
                &Observation::Comparison {
                    a: &a,
                    b: &b,
                    preferred: Preference::B,
                },
                &mut ws[..],
            )
            .unwrap();
        learner.reward_posterior(&mut want_w).unwrap();
        learner
            .beta_posterior(FeedbackType::Comparison, &mut want_b)
            .unwrap();
    }
    let observed = [true, true, false, false];
    let resumed = MarginalLearner::resume(&thetas, grid, &mut tables, observed).unwrap();
    let (mut got_w, mut got_b) = (vec![0.0f32; 16], vec![0.0f32; 5]);
    resumed.reward_posterior(&mut got_w).unwrap();
    resumed
        .beta_posterior(FeedbackType::Comparison, &mut got_b)
        .unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&got_w), bits(&want_w));
    assert_eq!(bits(&got_b), bits(&want_b));
    // The tables were taken as they are: the observations moved the posterior.
    assert!(got_w.iter().any(|x| (x + 16f32.ln()).abs() > 1e-3));
}

/// The two-thread fits (a helper thread sharing each batch's passes, one per
/// distinct reward, claimed in whatever order the threads get to them) give
/// the one-thread results bit for bit, run after run: the sums are added in
/// reward order whoever computed them. Grids of 61 points (8 blocks shared at
/// once) and of 70 (two shared batches).
#[cfg(feature = "std")]
#[test]
fn two_thread_fits_equal_one_thread_fits_bit_for_bit() {
    let w = tiny_world();
    let cal = demo_set(&w, 1.5, 21, 3);
    let mut ws = Box::new(plan::workspace());
    let grid70 = BetaGrid::new(BetaRange::DEFAULT, 70, 0.0, 2.0).unwrap();
    let run = |ws: &mut [betafit::Lanes]| {
        let mle = fit_mle(&w, &cal, BetaRange::DEFAULT, ws).unwrap();
        let mut a = vec![0.0f32; BetaGrid::DEFAULT.len()];
        fit_bayes(&w, &cal, &BetaGrid::DEFAULT, ws, &mut a).unwrap();
        let mut b = vec![0.0f32; 70];
        fit_bayes(&w, &cal, &grid70, ws, &mut b).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        (
            mle.beta.to_bits(),
            mle.log_likelihood.to_bits(),
            mle.bound,
            bits(&a),
            bits(&b),
        )
    };
    betafit::parallel::set_threads(1);
    let one = run(&mut ws[..]);
    betafit::parallel::set_threads(2);
    for _ in 0..20 {
        assert_eq!(run(&mut ws[..]), one);
    }
    betafit::parallel::set_threads(0);
}

/// A finite calibration reward whose scaled returns overflow is refused by
/// every fit, as `add_log_likelihoods` refuses it for one observation (the
/// fits used to compute `inf - inf` and report the upper bound).
#[test]
fn fits_refuse_calibration_rewards_whose_returns_overflow() {
    let (world, cal) = paper_comparisons(false, 3);
    let huge: Vec<CalibrationObservation> = cal
        .iter()
        .map(|c| CalibrationObservation {
            reward: Vec4::new(3e38, 0.0, 0.0, 0.0),
            ..*c
        })
        .collect();
    let mut ws = Box::new(plan::workspace());
    assert_eq!(
        fit_mle(&world, &huge, BetaRange::DEFAULT, &mut ws[..]).map(|f| f.beta),
        Err(betafit::Error::NotFinite)
    );
    let mut logp = vec![0.0; BetaGrid::DEFAULT.len()];
    assert!(matches!(
        fit_bayes(&world, &huge, &BetaGrid::DEFAULT, &mut ws[..], &mut logp),
        Err(betafit::Error::NotFinite)
    ));
    let mut out = [0.0f32; 2];
    assert_eq!(
        log_likelihood(&world, &huge, &[0.5, 2.0], &mut ws[..], &mut out),
        Err(betafit::Error::NotFinite)
    );
    // The same answers under a unit reward are fitted.
    assert!(fit_mle(&world, &cal, BetaRange::DEFAULT, &mut ws[..]).is_ok());
}

/// Storage sizes of absurd requests saturate instead of wrapping to a small
/// length that a buffer could then pass (2^62 + 1 grid points wrapped to 4).
#[test]
fn marginal_table_length_saturates_and_a_learner_then_refuses_any_buffer() {
    let grid = BetaGrid::new(BetaRange::new(0.1, 10.0).unwrap(), (1 << 62) + 1, 0.0, 2.0).unwrap();
    assert_eq!(MarginalLearner::table_len(1, &grid), usize::MAX);
    let theta = [Vec4::new(1.0, 0.0, 0.0, 0.0)];
    let mut tables = [0.0f32; 4];
    assert!(MarginalLearner::new(&theta, grid, &mut tables).is_err());
}
