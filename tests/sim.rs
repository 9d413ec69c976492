//! Simulated humans (MODEL.md §8): neutral biases, the extremal/myopia
//! identity, and sampled frequencies against their probabilities (chi-square).

// Index loops mirror the formulas of MODEL.md here.
#![allow(clippy::needless_range_loop)]

use betafit::plan::{self, Bias, LaneParams, PlanSpec};
use betafit::rng::SplitMix64;
use betafit::sim::{Answer, Query, SimulatedHuman};
use betafit::{Preference, Trajectory, Vec4, World, WorldConfig};

fn world() -> World {
    World::new(&WorldConfig {
        width: 3,
        height: 3,
        colours: &[0, 1, 2, 3, 0, 1, 2, 3, 0],
        goal: 8,
        eps: 0.2,
        horizon: 5,
        goal_reward: 0.3,
    })
    .unwrap()
}

const THETA: Vec4 = Vec4::new(0.6, -0.5, 0.4, -0.3);

fn policy_table(w: &World, human: &SimulatedHuman) -> Vec<[f32; 4]> {
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(w)];
    let agent = human.agent();
    plan::soft_value_table(w, &agent, &mut ws[..], &mut table).unwrap();
    let mut out = Vec::new();
    for t in 0..w.horizon() {
        for s in 0..w.cells() {
            out.push(plan::log_policy_from_table(w, &agent, &table, t, s));
        }
    }
    out
}

fn demos(w: &World, human: &SimulatedHuman, seed: u64, n: usize) -> Vec<Trajectory> {
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(w)];
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|i| {
            human
                .demonstration(w, i % 8, &mut ws[..], &mut table, &mut rng)
                .unwrap()
        })
        .collect()
}

#[test]
fn neutral_biases_reproduce_the_unbiased_human() {
    let w = world();
    let betas = [1.3, 0.7, 2.0, 1.0];
    let plain = SimulatedHuman::rational(THETA, betas).unwrap();
    let neutral = SimulatedHuman::new(
        THETA,
        betas,
        PlanSpec::new(1.0, Bias::Optimism(0.0)).unwrap(),
    )
    .unwrap();
    for (a, b) in policy_table(&w, &plain)
        .iter()
        .zip(policy_table(&w, &neutral))
    {
        for k in 0..4 {
            assert!((a[k] - b[k]).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }
    assert_eq!(demos(&w, &plain, 9, 300), demos(&w, &neutral, 9, 300));
    // Comparisons and e-stops with gamma_h = 1 (explicit) are the same draws.
    let myopia_one =
        SimulatedHuman::new(THETA, betas, PlanSpec::new(1.0, Bias::None).unwrap()).unwrap();
    let (ta, tb) = (demos(&w, &plain, 1, 1)[0], demos(&w, &plain, 2, 1)[0]);
    let (mut r1, mut r2) = (SplitMix64::new(5), SplitMix64::new(5));
    let mut empty_ws: [betafit::Lanes; 0] = [];
    for _ in 0..200 {
        for d in [
            Query::Comparison { a: &ta, b: &tb },
            Query::EStop { traj: &ta },
        ] {
            assert_eq!(
                plain
                    .answer(&w, &d, &mut empty_ws, &mut [], &mut r1)
                    .unwrap(),
                myopia_one
                    .answer(&w, &d, &mut empty_ws, &mut [], &mut r2)
                    .unwrap()
            );
        }
    }
}

#[test]
fn extremal_alpha_zero_equals_myopia_zero_and_maximises_immediate_reward() {
    let w = world();
    let betas = [2.0, 1.0, 1.0, 1.0];
    let extremal = SimulatedHuman::new(
        THETA,
        betas,
        PlanSpec::new(1.0, Bias::Extremal(0.0)).unwrap(),
    )
    .unwrap();
    let myopic =
        SimulatedHuman::new(THETA, betas, PlanSpec::new(0.0, Bias::None).unwrap()).unwrap();
    let pe = policy_table(&w, &extremal);
    let pm = policy_table(&w, &myopic);
    assert_eq!(pe, pm);
    assert_eq!(demos(&w, &extremal, 3, 300), demos(&w, &myopic, 3, 300));
    // Closed form: pi(a|s) = softmax_a(beta * r(s, a)), r the expected landing reward.
    for (idx, lp) in pm.iter().enumerate() {
        let s = idx % w.cells();
        let moves = w.moves(s);
        let r: Vec<f64> = (0..4)
            .map(|a| {
                (0..4)
                    .map(|b| {
                        f64::from(w.move_prob(a, b))
                            * f64::from(w.landing_reward(THETA, s, moves[b]))
                    })
                    .sum()
            })
            .collect();
        let z: f64 = r.iter().map(|x| (2.0 * x).exp()).sum();
        for a in 0..4 {
            let want = 2.0 * r[a] - z.ln();
            assert!(
                (f64::from(lp[a]) - want).abs() < 1e-5,
                "cell {s} action {a}"
            );
        }
    }
}

#[test]
fn myopia_and_extremal_combine_as_the_discounted_extremal_backup() {
    // f64 reference of Q = sum P * max(r, (1 - alpha) r + alpha * gamma * V').
    let w = world();
    let (alpha, gamma, beta) = (0.6f64, 0.7f64, 1.5f64);
    let human = SimulatedHuman::new(
        THETA,
        [beta as f32, 1.0, 1.0, 1.0],
        PlanSpec::new(gamma as f32, Bias::Extremal(alpha as f32)).unwrap(),
    )
    .unwrap();
    let got = policy_table(&w, &human);
    let n = w.cells();
    let mut v = vec![0.0f64; n];
    let mut want = vec![[0.0f64; 4]; n * w.horizon()];
    for t in (0..w.horizon()).rev() {
        let mut v_new = vec![0.0; n];
        for s in 0..n {
            let moves = w.moves(s);
            let q: Vec<f64> = (0..4)
                .map(|a| {
                    (0..4)
                        .map(|b| {
                            let r = f64::from(w.landing_reward(THETA, s, moves[b]));
                            let y = r.max((1.0 - alpha) * r + alpha * gamma * v[moves[b]]);
                            f64::from(w.move_prob(a, b)) * y
                        })
                        .sum()
                })
                .collect();
            let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = q.iter().map(|x| (beta * (x - m)).exp()).sum::<f64>().ln();
            v_new[s] = m + lse / beta;
            for a in 0..4 {
                want[t * n + s][a] = beta * (q[a] - m) - lse;
            }
        }
        v = v_new;
    }
    for (g, wv) in got.iter().zip(&want) {
        for a in 0..4 {
            assert!((f64::from(g[a]) - wv[a]).abs() < 1e-4, "{g:?} vs {wv:?}");
        }
    }
}

/// Chi-square bound for `df` degrees of freedom: mean + 4 sd of the
/// chi-square distribution (p ~ 1e-4 in its normal approximation).
fn chi2_bound(df: usize) -> f64 {
    df as f64 + 4.0 * (2.0 * df as f64).sqrt()
}

#[test]
fn sampled_demonstration_actions_and_transitions_match_the_policy_and_dynamics() {
    let w = world();
    let human = SimulatedHuman::new(
        THETA,
        [1.2, 1.0, 1.0, 1.0],
        PlanSpec::new(0.9, Bias::None).unwrap(),
    )
    .unwrap();
    // pi_t from a backward pass's view (not the table path the sampler uses).
    let n = w.cells();
    let mut pi = vec![[0.0f64; 4]; n * w.horizon()];
    let params = LaneParams::new(&[THETA], &[1.2]).unwrap();
    let mut ws = Box::new(plan::workspace());
    plan::soft_backward(&w, &params, &human.spec(), &mut ws[..], |t, view| {
        for s in 0..n {
            let lp = view.log_policy(s);
            for a in 0..4 {
                pi[t * n + s][a] = f64::from(lp[a][0]).exp();
            }
        }
    })
    .unwrap();
    let mut counts = vec![[0usize; 4]; n * w.horizon()];
    let mut trans = vec![[0usize; 9]; n * 4];
    for d in demos(&w, &human, 77, 20_000) {
        for t in 0..d.len() {
            let (s, next, a) = d.step(t);
            counts[t * n + s][a] += 1;
            trans[s * 4 + a][next] += 1;
        }
    }
    let (mut chi2, mut df) = (0.0, 0);
    for (c, p) in counts.iter().zip(&pi) {
        let total: usize = c.iter().sum();
        if p.iter().any(|&pa| pa * (total as f64) < 5.0) {
            continue;
        }
        for a in 0..4 {
            let e = p[a] * total as f64;
            chi2 += (c[a] as f64 - e).powi(2) / e;
        }
        df += 3;
    }
    assert!(df >= 30, "df {df}");
    assert!(chi2 < chi2_bound(df), "actions: chi2 {chi2} df {df}");
    let (mut chi2, mut df) = (0.0, 0);
    for s in 0..n {
        for a in 0..4 {
            let c = &trans[s * 4 + a];
            let total: usize = c.iter().sum();
            let succ = w.successors(s, a);
            if total < 100
                || succ
                    .iter()
                    .any(|(_, p)| f64::from(p) * (total as f64) < 5.0)
            {
                continue;
            }
            for (cell, p) in succ.iter() {
                let e = f64::from(p) * total as f64;
                chi2 += (c[cell] as f64 - e).powi(2) / e;
            }
            assert_eq!(succ.iter().map(|(cell, _)| c[cell]).sum::<usize>(), total);
            df += succ.len() - 1;
        }
    }
    assert!(df >= 20, "df {df}");
    assert!(chi2 < chi2_bound(df), "transitions: chi2 {chi2} df {df}");
}

#[test]
fn sampled_comparisons_and_estops_match_their_myopic_boltzmann_probabilities() {
    let w = world();
    let gamma = 0.8f64;
    let human = SimulatedHuman::new(
        THETA,
        [1.0, 1.7, 0.9, 1.0],
        PlanSpec::new(gamma as f32, Bias::None).unwrap(),
    )
    .unwrap();
    let traj_a = Trajectory::new(&[0, 1, 4, 7, 8], &[3, 1, 1, 3]).unwrap();
    let traj_b = Trajectory::new(&[0, 3, 3, 6, 7], &[1, 2, 1, 3]).unwrap();
    // Discounted return by hand: landing at step t weighted gamma^t.
    let ret = |t: &Trajectory, upto: usize| -> f64 {
        (0..upto)
            .map(|k| {
                let (s, next, _) = t.step(k);
                gamma.powi(k as i32) * f64::from(w.landing_reward(THETA, s, next))
            })
            .sum()
    };
    let p_a = 1.0 / (1.0 + (-1.7 * (ret(&traj_a, 4) - ret(&traj_b, 4))).exp());
    let n = 40_000;
    let mut rng = SplitMix64::new(123);
    let wins = (0..n)
        .filter(|_| human.comparison(&w, &traj_a, &traj_b, &mut rng).unwrap() == Preference::A)
        .count();
    let sd = (p_a * (1.0 - p_a) / n as f64).sqrt();
    assert!(
        (wins as f64 / n as f64 - p_a).abs() < 4.0 * sd,
        "{wins} vs {p_a}"
    );
    // E-stop: t in 0..=4 with probability softmax(0.9 * r(xi_{0:t})).
    let logits: Vec<f64> = (0..=4).map(|t| 0.9 * ret(&traj_a, t)).collect();
    let z: f64 = logits.iter().map(|l| l.exp()).sum();
    let mut counts = [0usize; 5];
    for _ in 0..n {
        match human
            .answer(
                &w,
                &Query::EStop { traj: &traj_a },
                &mut [],
                &mut [],
                &mut rng,
            )
            .unwrap()
        {
            Answer::EStop(t) => counts[t] += 1,
            other => panic!("{other:?}"),
        }
    }
    let chi2: f64 = counts
        .iter()
        .zip(&logits)
        .map(|(&c, l)| {
            let e = l.exp() / z * n as f64;
            (c as f64 - e).powi(2) / e
        })
        .sum();
    assert!(chi2 < chi2_bound(4), "chi2 {chi2}");
}

#[test]
fn a_simulated_human_is_deterministic_for_a_seed() {
    let w = world();
    let human = SimulatedHuman::new(
        THETA,
        [0.5, 1.0, 1.0, 1.0],
        PlanSpec::new(0.9, Bias::Optimism(0.5)).unwrap(),
    )
    .unwrap();
    assert_eq!(demos(&w, &human, 4, 50), demos(&w, &human, 4, 50));
    assert_ne!(demos(&w, &human, 4, 50), demos(&w, &human, 5, 50));
    assert!(SimulatedHuman::rational(THETA, [1.0, -1.0, 1.0, 1.0]).is_err());
    assert!(SimulatedHuman::rational(Vec4::splat(f32::NAN), [1.0; 4]).is_err());
}
