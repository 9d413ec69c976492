//! The vectorised likelihood, EIG and fitting paths of comparisons and
//! e-stops against straightforward f64 computations (brute force), on random
//! hypotheses, extreme rationality (beta = 1e-3 and 1e3), return differences
//! of 25 and more, and a world whose goal carries a reward.

use betafit::active::{
    blocks_needed, eig_comparison, eig_comparisons, eig_estop, eig_estops, Belief, HypBlock,
};
use betafit::feedback::add_log_likelihoods;
use betafit::fit::{fit_mle, log_likelihood, BetaRange, CalibrationAnswer, CalibrationObservation};
use betafit::rng::{uniform64, SplitMix64};
use betafit::world::{random_colours, Features, WorldConfig};
use betafit::{plan, Observation, Preference, Trajectory, Vec4, World};

/// 10 x 10, horizon 25, goal 99 with reward 2 (so that e-stops see a goal landing).
fn goal_world() -> World {
    let mut colours = [0u8; 100];
    random_colours(8, &mut colours);
    World::new(&WorldConfig {
        width: 10,
        height: 10,
        colours: &colours,
        goal: 99,
        eps: 0.1,
        horizon: 25,
        goal_reward: 2.0,
    })
    .unwrap()
}

/// Follow actions from `start` with the intended moves (stops at the goal).
fn walk(world: &World, start: usize, actions: &[u8]) -> Trajectory {
    let mut t = Trajectory::at(start as u16);
    let mut s = start;
    for &a in actions {
        if s == world.goal() {
            break;
        }
        s = world.moves(s)[a as usize];
        t.push(a, s as u16).unwrap();
    }
    world.check(&t).unwrap();
    t
}

/// Action indices: find right (+x) and down (+y) from the moves of cell 0.
fn right_down(world: &World) -> (u8, u8) {
    let m = world.moves(0);
    let right = (0..4).find(|&a| m[a] == 1).unwrap() as u8;
    let down = (0..4).find(|&a| m[a] == 10).unwrap() as u8;
    (right, down)
}

/// Trajectories: two 25-step walks that never reach the goal, one that does
/// (18 steps), and a back-and-forth walk over few colours.
fn trajectories(world: &World) -> Vec<Trajectory> {
    let (r, d) = right_down(world);
    let (l, u) = (
        (0..4u8).find(|&a| world.moves(5)[a as usize] == 4).unwrap(),
        (0..4u8)
            .find(|&a| world.moves(50)[a as usize] == 40)
            .unwrap(),
    );
    let zigzag: Vec<u8> = (0..25).map(|i| if i % 2 == 0 { r } else { l }).collect();
    let updown: Vec<u8> = (0..25).map(|i| if i % 2 == 0 { d } else { u }).collect();
    let to_goal: Vec<u8> = (0..9).flat_map(|_| [r, d]).collect();
    let mut snake = Vec::new();
    for row in 0..3 {
        snake.extend(std::iter::repeat_n(if row % 2 == 0 { r } else { l }, 7));
        snake.push(d);
    }
    snake.push(r);
    vec![
        walk(world, 0, &zigzag),
        walk(world, 23, &updown),
        walk(world, 0, &to_goal),
        walk(world, 0, &snake),
    ]
}

/// Random unit rewards and the corners `(+-1, +-1, +-1, +-1)` (norm 2: the
/// largest return differences), 53 in all (not a multiple of 4, 8 or 16).
fn thetas(seed: u64) -> Vec<Vec4> {
    let mut rng = SplitMix64::new(seed);
    let mut out: Vec<Vec4> = (0..16)
        .map(|k| {
            Vec4::from_array(core::array::from_fn(|c| {
                if (k >> c) & 1 == 0 {
                    1.0
                } else {
                    -1.0
                }
            }))
        })
        .collect();
    while out.len() < 53 {
        let v = Vec4::from_array(core::array::from_fn(|_| {
            (2.0 * uniform64(&mut rng) - 1.0) as f32
        }));
        if v.length() > 0.1 {
            out.push(v / v.length());
        }
    }
    out
}

fn ret64(f: &Features, theta: Vec4, goal_reward: f32) -> f64 {
    (0..4)
        .map(|c| f64::from(theta[c]) * f64::from(f.phi[c]))
        .sum::<f64>()
        + f64::from(goal_reward) * f64::from(f.goal)
}

fn log_sigmoid64(x: f64) -> f64 {
    x.min(0.0) - (-x.abs()).exp().ln_1p()
}

fn log_softmax64(x: &[f64], j: usize) -> f64 {
    let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    x[j] - m - x.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

fn prefix_features(world: &World, t: &Trajectory) -> Vec<Features> {
    let mut p = vec![Features::ZERO; t.len() + 1];
    world.prefix_features(t, 1.0, &mut p).unwrap();
    p
}

const BETAS: [f32; 6] = [1.0e-3, 0.05, 1.0, 3.0, 40.0, 1.0e3];

/// The thread count is global: tests that set it hold this lock, so that
/// each runs at the counts it asks for.
static THREAD_COUNT: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn hold_thread_count() -> std::sync::MutexGuard<'static, ()> {
    THREAD_COUNT.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn comparison_likelihoods_equal_f64_log_sigmoids_of_scaled_return_differences() {
    let world = goal_world();
    let trajs = trajectories(&world);
    let th = thetas(1);
    let g = world.goal_reward();
    let mut ws = Box::new(plan::workspace());
    let mut largest: f64 = 0.0;
    for &beta in &BETAS {
        for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)] {
            for preferred in [Preference::A, Preference::B] {
                let (ta, tb) = (&trajs[a], &trajs[b]);
                let mut out = vec![0.0f32; th.len()];
                let obs = Observation::Comparison {
                    a: ta,
                    b: tb,
                    preferred,
                };
                add_log_likelihoods(&world, &th, beta, &obs, &mut ws[..], &mut out).unwrap();
                let (fa, fb) = (world.features(ta, 1.0), world.features(tb, 1.0));
                for (t, got) in th.iter().zip(&out) {
                    let d = ret64(&fa, *t, g) - ret64(&fb, *t, g);
                    let d = if preferred == Preference::A { d } else { -d };
                    largest = largest.max(d.abs());
                    let want = log_sigmoid64(f64::from(beta) * d);
                    let err = (f64::from(*got) - want).abs();
                    // An f32 return difference carries the rounding of its
                    // terms: 4 ulp of beta * sum |theta_c dphi_c|.
                    let terms: f64 = (0..4)
                        .map(|c| f64::from(t[c]) * f64::from(fa.phi[c] - fb.phi[c]))
                        .map(f64::abs)
                        .sum::<f64>()
                        + f64::from(g * (fa.goal - fb.goal)).abs();
                    let input = 4.0 * f64::from(f32::EPSILON) * f64::from(beta) * terms;
                    assert!(
                        err <= 1e-6 * want.abs().max(1.0) + input,
                        "beta {beta} pair ({a},{b}): {got} vs {want}"
                    );
                }
            }
        }
    }
    assert!(largest >= 25.0, "largest return difference {largest}");
}

#[test]
fn estop_likelihoods_equal_the_f64_softmax_over_prefix_returns() {
    let world = goal_world();
    let trajs = trajectories(&world);
    let th = thetas(2);
    let g = world.goal_reward();
    let mut ws = Box::new(plan::workspace());
    for &beta in &BETAS {
        for t in &trajs {
            let prefix = prefix_features(&world, t);
            for stop in [0, t.len() / 2, t.len()] {
                let mut out = vec![0.0f32; th.len()];
                let obs = Observation::EStop { traj: t, stop };
                add_log_likelihoods(&world, &th, beta, &obs, &mut ws[..], &mut out).unwrap();
                for (theta, got) in th.iter().zip(&out) {
                    let x: Vec<f64> = prefix
                        .iter()
                        .map(|f| f64::from(beta) * ret64(f, *theta, g))
                        .collect();
                    let want = log_softmax64(&x, stop);
                    assert!(
                        (f64::from(*got) - want).abs() <= 2e-5 * want.abs().max(1.0),
                        "beta {beta} stop {stop} len {}: {got} vs {want}",
                        t.len()
                    );
                }
            }
        }
    }
}

/// Mutual information from the definition, in f64.
fn brute_force_eig(w: &[f64], p: &[Vec<f64>]) -> f64 {
    let outcomes = p[0].len();
    let mut eig = 0.0;
    for y in 0..outcomes {
        let py: f64 = w.iter().zip(p).map(|(wi, pi)| wi * pi[y]).sum();
        if py <= 0.0 {
            continue;
        }
        for (wi, pi) in w.iter().zip(p) {
            let post = wi * pi[y] / py;
            if post > 0.0 {
                eig += py * post * (post / wi).ln();
            }
        }
    }
    eig
}

fn belief_weights(n: usize, seed: u64) -> (Vec<f32>, Vec<f64>) {
    let mut rng = SplitMix64::new(seed);
    let logw: Vec<f32> = (0..n).map(|_| (4.0 * uniform64(&mut rng)) as f32).collect();
    let m = logw
        .iter()
        .fold(f64::NEG_INFINITY, |a, &b| a.max(f64::from(b)));
    let w: Vec<f64> = logw.iter().map(|&l| (f64::from(l) - m).exp()).collect();
    let z: f64 = w.iter().sum();
    (logw, w.into_iter().map(|x| x / z).collect())
}

#[test]
fn comparison_and_estop_eig_equal_brute_force_at_extreme_beta_with_a_goal_reward() {
    let world = goal_world();
    let trajs = trajectories(&world);
    let th = thetas(3);
    let g = world.goal_reward();
    let (logw, w) = belief_weights(th.len(), 4);
    let mut storage = vec![HypBlock::EMPTY; blocks_needed(th.len())];
    let belief = Belief::rewards(&th, &logw, &mut storage).unwrap();
    for &beta in &BETAS {
        let b = f64::from(beta);
        for (a, bb) in [(0, 1), (1, 2), (2, 3), (3, 0)] {
            let (fa, fb) = (
                world.features(&trajs[a], 1.0),
                world.features(&trajs[bb], 1.0),
            );
            let p: Vec<Vec<f64>> = th
                .iter()
                .map(|t| {
                    let pa = log_sigmoid64(b * (ret64(&fa, *t, g) - ret64(&fb, *t, g))).exp();
                    vec![pa, 1.0 - pa]
                })
                .collect();
            let want = brute_force_eig(&w, &p);
            let got =
                f64::from(eig_comparison(&world, &belief, beta, &trajs[a], &trajs[bb]).unwrap());
            assert!(
                (got - want).abs() < 3e-6,
                "comparison beta {beta}: {got} vs {want}"
            );
        }
        for t in &trajs {
            let prefix = prefix_features(&world, t);
            let p: Vec<Vec<f64>> = th
                .iter()
                .map(|theta| {
                    let x: Vec<f64> = prefix.iter().map(|f| b * ret64(f, *theta, g)).collect();
                    (0..x.len()).map(|j| log_softmax64(&x, j).exp()).collect()
                })
                .collect();
            let want = brute_force_eig(&w, &p);
            let got = f64::from(eig_estop(&world, &belief, beta, t).unwrap());
            assert!(
                (got - want).abs() < 5e-6,
                "e-stop beta {beta} len {}: {got} vs {want}",
                t.len()
            );
        }
    }
}

#[test]
fn batched_comparison_eig_is_the_same_for_any_thread_count() {
    let _held = hold_thread_count();
    let world = goal_world();
    let trajs = trajectories(&world);
    // 200 blocks x 70 pairs: enough work for three threads (the threshold
    // counts pair-block evaluations).
    let th: Vec<Vec4> = thetas(5).into_iter().cycle().take(1600).collect();
    let (logw, _) = belief_weights(th.len(), 6);
    let mut storage = vec![HypBlock::EMPTY; blocks_needed(th.len())];
    let belief = Belief::rewards(&th, &logw, &mut storage).unwrap();
    let pairs: Vec<[u16; 2]> = (0..70)
        .map(|k| [(k % 4) as u16, ((k / 4) % 4) as u16])
        .collect();
    let single: Vec<f32> = pairs
        .iter()
        .map(|p| {
            eig_comparison(
                &world,
                &belief,
                0.8,
                &trajs[p[0] as usize],
                &trajs[p[1] as usize],
            )
            .unwrap()
        })
        .collect();
    for threads in [1, 2, 3] {
        #[cfg(feature = "std")]
        betafit::parallel::set_threads(threads);
        let mut out = vec![0.0f32; pairs.len()];
        eig_comparisons(&world, &belief, 0.8, &trajs, &pairs, &mut out).unwrap();
        for (a, b) in out.iter().zip(&single) {
            assert_eq!(a.to_bits(), b.to_bits(), "{threads} threads");
        }
    }
    #[cfg(feature = "std")]
    betafit::parallel::set_threads(0);
}

#[test]
fn batched_estop_eig_equals_one_design_at_a_time_for_any_thread_count() {
    let _held = hold_thread_count();
    let world = goal_world();
    let trajs = trajectories(&world);
    // 200 blocks x 40 designs: enough work for three threads (the threshold
    // counts design-block evaluations).
    let th: Vec<Vec4> = thetas(5).into_iter().cycle().take(1600).collect();
    let (logw, _) = belief_weights(th.len(), 6);
    let mut storage = vec![HypBlock::EMPTY; blocks_needed(th.len())];
    let belief = Belief::rewards(&th, &logw, &mut storage).unwrap();
    let designs: Vec<Trajectory> = trajs.iter().cycle().take(40).cloned().collect();
    let single: Vec<f32> = designs
        .iter()
        .map(|t| eig_estop(&world, &belief, 0.8, t).unwrap())
        .collect();
    for threads in [1, 2, 3] {
        #[cfg(feature = "std")]
        betafit::parallel::set_threads(threads);
        let mut out = vec![0.0f32; designs.len()];
        eig_estops(&world, &belief, 0.8, &designs, &mut out).unwrap();
        for (a, b) in out.iter().zip(&single) {
            assert_eq!(a.to_bits(), b.to_bits(), "{threads} threads");
        }
    }
    #[cfg(feature = "std")]
    betafit::parallel::set_threads(0);
    let mut short = vec![0.0f32; 3];
    assert_eq!(
        eig_estops(&world, &belief, 0.8, &designs, &mut short),
        Err(betafit::Error::BufferTooSmall {
            buffer: "out",
            needed: 40,
            got: 3
        })
    );
}

#[test]
fn comparison_fits_beyond_the_cached_differences_match_f64_sums() {
    // 300 comparisons: the first 256 use the per-fit cache, the rest are
    // recomputed; both must give the f64 log-likelihood.
    let world = goal_world();
    let trajs = trajectories(&world);
    let g = world.goal_reward();
    let mut rng = SplitMix64::new(9);
    let reward = Vec4::new(0.6, -0.3, 0.5, -0.55);
    let cal: Vec<CalibrationObservation> = (0..300)
        .map(|k| {
            let (a, b) = (k % 4, (k / 4 + 1 + k % 4) % 4);
            let preferred = if uniform64(&mut rng) < 0.7 {
                Preference::A
            } else {
                Preference::B
            };
            CalibrationObservation {
                reward,
                answer: CalibrationAnswer::Comparison {
                    a: trajs[a],
                    b: trajs[b],
                    preferred,
                },
            }
        })
        .collect();
    let f64_f = |beta: f64| -> f64 {
        cal.iter()
            .map(|c| {
                let CalibrationAnswer::Comparison { a, b, preferred } = &c.answer else {
                    unreachable!()
                };
                let (fa, fb) = (world.features(a, 1.0), world.features(b, 1.0));
                let d = ret64(&fa, reward, g) - ret64(&fb, reward, g);
                let d = if *preferred == Preference::A { d } else { -d };
                log_sigmoid64(beta * d)
            })
            .sum()
    };
    let mut ws = Box::new(plan::workspace());
    let betas = [1.0e-3f32, 0.3, 1.0, 7.0, 1.0e3];
    let mut out = [0.0f32; 5];
    log_likelihood(&world, &cal, &betas, &mut ws[..], &mut out).unwrap();
    for (b, got) in betas.iter().zip(out) {
        let want = f64_f(f64::from(*b));
        assert!(
            (f64::from(got) - want).abs() <= 1e-5 * want.abs().max(1.0),
            "beta {b}: {got} vs {want}"
        );
    }
    let fit = fit_mle(&world, &cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
    let want = f64_f(f64::from(fit.beta));
    assert!(
        (f64::from(fit.log_likelihood) - want).abs() <= 1e-5 * want.abs().max(1.0),
        "f(beta_hat = {}): {} vs {want}",
        fit.beta,
        fit.log_likelihood
    );
    // The estimate maximises the f64 likelihood on a fine grid around it.
    let b = f64::from(fit.beta);
    for r in [0.98, 0.99, 1.01, 1.02] {
        assert!(f64_f(b * r) <= want + 1e-6 * want.abs(), "ratio {r}");
    }
}
