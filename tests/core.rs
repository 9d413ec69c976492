//! Integration tests of the core against values computed another way: an
//! independent f64 transcription of MODEL.md §1, §4, §5 and §8 (module
//! `reference`, which stores full `Q_t(s, a)` tables), closed forms, limits and
//! brute-force enumeration. Unit tests in `src/` cover the hand-computed 3 x 1
//! line without noise; these extend them.
#![allow(clippy::needless_range_loop)] // indices name cells, actions and times here

use betafit::feedback::{
    add_log_likelihoods, choice_log_prob, comparison_log_prob, demonstrations_lanes,
};
use betafit::metrics::{regret, reward_mse};
use betafit::plan::{self, Agent, Bias, HardValues, LaneParams, PlanSpec};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rand_core::RngCore;
use betafit::rng::{uniform64, SplitMix64};
use betafit::world::{random_colours, Features, Trajectory, World, WorldConfig};
use betafit::{sample, Error, Observation, Preference, Vec4, LANES, MAX_HORIZON};
use proptest::prelude::*;

/// MODEL.md transcribed in f64, independently of the core's code paths: merged
/// successor lists from grid coordinates, full time-indexed tables.
mod reference {
    /// A world in f64.
    #[derive(Clone)]
    pub struct RefWorld {
        pub w: usize,
        pub h: usize,
        pub colours: Vec<u8>,
        pub goal: usize,
        pub eps: f64,
        pub horizon: usize,
        pub r_goal: f64,
    }

    /// How a reference planner departs from §4 (MODEL.md §8).
    #[derive(Clone, Copy)]
    pub enum RefBias {
        None,
        Extremal(f64),
        Optimism(f64),
    }

    impl RefWorld {
        pub fn cells(&self) -> usize {
            self.w * self.h
        }

        /// Destination of move `b` from `s` (§1): off the grid stays put.
        pub fn dest(&self, s: usize, b: usize) -> usize {
            let (x, y) = ((s % self.w) as i64, (s / self.w) as i64);
            let (dx, dy) = [(0, -1), (0, 1), (-1, 0), (1, 0)][b];
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= self.w as i64 || ny >= self.h as i64 {
                s
            } else {
                (ny * self.w as i64 + nx) as usize
            }
        }

        /// `P(. | s, a)` as a merged list; the goal is absorbing.
        pub fn succ(&self, s: usize, a: usize) -> Vec<(usize, f64)> {
            if s == self.goal {
                return vec![(s, 1.0)];
            }
            let mut out: Vec<(usize, f64)> = Vec::new();
            for b in 0..4 {
                let p = if a == b {
                    1.0 - self.eps
                } else {
                    self.eps / 3.0
                };
                let n = self.dest(s, b);
                match out.iter_mut().find(|(c, _)| *c == n) {
                    Some(e) => e.1 += p,
                    None => out.push((n, p)),
                }
            }
            out
        }

        /// `r(s, s')` (§2).
        pub fn reward(&self, theta: [f64; 4], s: usize, n: usize) -> f64 {
            if s == self.goal {
                0.0
            } else if n == self.goal {
                self.r_goal
            } else {
                theta[self.colours[n] as usize]
            }
        }

        /// Return of a trajectory given as states, with discount `gamma`.
        pub fn ret(&self, theta: [f64; 4], states: &[u16], gamma: f64) -> f64 {
            let mut r = 0.0;
            let mut w = 1.0;
            for st in states.windows(2) {
                r += w * self.reward(theta, st[0] as usize, st[1] as usize);
                w *= gamma;
            }
            r
        }
    }

    /// Full soft value iteration (§4, §8): `q[t][s][a]`, `v[t][s]` for t = 0..=T.
    pub struct SoftTables {
        pub q: Vec<Vec<[f64; 4]>>,
        pub v: Vec<Vec<f64>>,
        pub beta: f64,
    }

    impl SoftTables {
        /// `log pi_t(a | s)`, max-subtracted; uniform at beta = 0.
        pub fn log_pi(&self, t: usize, s: usize) -> [f64; 4] {
            let q = self.q[t][s];
            if self.beta == 0.0 {
                return [-(4f64.ln()); 4];
            }
            let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = q
                .iter()
                .map(|x| (self.beta * (x - m)).exp())
                .sum::<f64>()
                .ln();
            q.map(|x| self.beta * (x - m) - lse)
        }
    }

    pub fn soft(w: &RefWorld, theta: [f64; 4], beta: f64, gamma: f64, bias: RefBias) -> SoftTables {
        let (s_n, t_n) = (w.cells(), w.horizon);
        let mut v = vec![vec![0.0; s_n]; t_n + 1];
        let mut q = vec![vec![[0.0; 4]; s_n]; t_n];
        for t in (0..t_n).rev() {
            for s in 0..s_n {
                for a in 0..4 {
                    let succ = w.succ(s, a);
                    let backed = |n: usize| w.reward(theta, s, n) + gamma * v[t + 1][n];
                    q[t][s][a] = match bias {
                        RefBias::None => succ.iter().map(|&(n, p)| p * backed(n)).sum(),
                        // MODEL.md §8 writes alpha V_{t+1}; the vectors and these tests use gamma = 1.
                        RefBias::Extremal(al) => succ
                            .iter()
                            .map(|&(n, p)| {
                                let r = w.reward(theta, s, n);
                                p * r.max((1.0 - al) * r + al * gamma * v[t + 1][n])
                            })
                            .sum(),
                        RefBias::Optimism(tau) => {
                            let m = succ
                                .iter()
                                .map(|&(n, _)| tau * backed(n))
                                .fold(f64::NEG_INFINITY, f64::max);
                            let z: f64 = succ
                                .iter()
                                .map(|&(n, p)| p * (tau * backed(n) - m).exp())
                                .sum();
                            succ.iter()
                                .map(|&(n, p)| p * (tau * backed(n) - m).exp() / z * backed(n))
                                .sum()
                        }
                    };
                }
                let qs = q[t][s];
                let m = qs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                v[t][s] = if beta == 0.0 {
                    f64::INFINITY
                } else {
                    m + qs.iter().map(|x| (beta * (x - m)).exp()).sum::<f64>().ln() / beta
                };
            }
        }
        SoftTables { q, v, beta }
    }

    /// Hard value iteration: `q[t][s][a]` and `V_t = max_a Q_t` (goal: 0).
    pub fn hard(w: &RefWorld, theta: [f64; 4]) -> Vec<Vec<[f64; 4]>> {
        let (s_n, t_n) = (w.cells(), w.horizon);
        let mut v_next = vec![0.0; s_n];
        let mut q = vec![vec![[0.0; 4]; s_n]; t_n];
        for t in (0..t_n).rev() {
            let mut v = vec![0.0; s_n];
            for s in 0..s_n {
                for a in 0..4 {
                    q[t][s][a] = w
                        .succ(s, a)
                        .iter()
                        .map(|&(n, p)| p * (w.reward(theta, s, n) + v_next[n]))
                        .sum();
                }
                v[s] = q[t][s].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            }
            v_next = v;
        }
        q
    }

    /// `log sigma(x)`, stable.
    pub fn log_sigmoid(x: f64) -> f64 {
        if x >= 0.0 {
            -(-x).exp().ln_1p()
        } else {
            x - x.exp().ln_1p()
        }
    }

    /// `log softmax(x)_j`.
    pub fn log_softmax(x: &[f64], j: usize) -> f64 {
        let m = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        x[j] - m - x.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
    }
}

use reference::{RefBias, RefWorld};

fn cfg_world(
    w: usize,
    h: usize,
    colours: &[u8],
    goal: usize,
    eps: f32,
    horizon: usize,
    r_goal: f32,
) -> (World, RefWorld) {
    let world = World::new(&WorldConfig {
        width: w,
        height: h,
        colours,
        goal,
        eps,
        horizon,
        goal_reward: r_goal,
    })
    .unwrap();
    let rw = RefWorld {
        w,
        h,
        colours: colours.to_vec(),
        goal,
        eps: f64::from(eps),
        horizon,
        r_goal: f64::from(r_goal),
    };
    (world, rw)
}

fn paper(seed: u64) -> (World, RefWorld) {
    let mut c = [0u8; 100];
    random_colours(seed, &mut c);
    let (w, rw) = cfg_world(10, 10, &c, 99, 0.1, 25, 0.0);
    assert_eq!(w, World::paper(&c));
    (w, rw)
}

/// A set of worlds with walls, corners, strips, a goal in the middle, goal
/// rewards, no noise and full noise.
fn test_worlds() -> Vec<(World, RefWorld)> {
    let mut out = vec![paper(1), paper(2)];
    let mut c = vec![0u8; 256];
    random_colours(3, &mut c);
    out.push(cfg_world(4, 3, &c[..12], 11, 0.1, 6, 0.5));
    out.push(cfg_world(3, 1, &[0, 1, 2], 2, 0.3, 3, 0.0));
    out.push(cfg_world(1, 5, &c[..5], 2, 0.2, 7, -0.4));
    out.push(cfg_world(16, 16, &c, 136, 0.05, 64, 1.0));
    out.push(cfg_world(5, 4, &c[..20], 0, 0.0, 9, 0.0));
    out.push(cfg_world(2, 2, &c[..4], 3, 1.0, 4, 0.0));
    out.push(cfg_world(1, 1, &[2], 0, 0.1, 3, 0.0));
    out
}

fn th64(t: Vec4) -> [f64; 4] {
    [t.x, t.y, t.z, t.w].map(f64::from)
}

/// A random unit vector in R^4 (normalised Gaussian-ish from uniforms).
fn random_unit(rng: &mut SplitMix64) -> Vec4 {
    loop {
        let v = Vec4::new(
            (2.0 * uniform64(rng) - 1.0) as f32,
            (2.0 * uniform64(rng) - 1.0) as f32,
            (2.0 * uniform64(rng) - 1.0) as f32,
            (2.0 * uniform64(rng) - 1.0) as f32,
        );
        let n = v.length();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// A random walk through the noisy dynamics: random actions, `len` steps at
/// most, ending early at the goal.
fn random_walk(w: &World, start: usize, len: usize, rng: &mut SplitMix64) -> Trajectory {
    let mut tr = Trajectory::at(start as u16);
    let mut s = start;
    for _ in 0..len {
        if s == w.goal() {
            break;
        }
        let a = (rng.next_u32() % 4) as u8;
        // A move that `a` makes with positive probability (any of the four
        // when 0 < eps < 1; only `a` itself when eps = 0).
        let possible: Vec<usize> = (0..4)
            .filter(|&b| w.move_prob(a as usize, b) > 0.0)
            .collect();
        let b = possible[rng.next_u32() as usize % possible.len()];
        let next = w.moves(s)[b];
        tr.push(a, next as u16).unwrap();
        s = next;
    }
    tr
}

fn log_uniform_beta(rng: &mut SplitMix64) -> f32 {
    // [1e-3, 1e3], log-uniform.
    10f64.powf(-3.0 + 6.0 * uniform64(rng)) as f32
}

// ---------------------------------------------------------------- §1 dynamics

#[test]
fn transition_rows_sum_to_one_and_match_merged_reference_rows_for_every_cell_and_action() {
    for (w, rw) in test_worlds() {
        for s in 0..w.cells() {
            for a in 0..4 {
                let succ = w.successors(s, a);
                let want = rw.succ(s, a);
                let total: f64 = succ.iter().map(|(_, p)| f64::from(p)).sum();
                assert!((total - 1.0).abs() < 1e-6, "row ({s}, {a}) sums to {total}");
                assert_eq!(succ.len(), want.len(), "distinct successors of ({s}, {a})");
                let cells: Vec<usize> = succ.iter().map(|(c, _)| c).collect();
                for (i, c) in cells.iter().enumerate() {
                    assert!(*c < w.cells());
                    assert!(
                        !cells[..i].contains(c),
                        "cell {c} listed twice for ({s}, {a})"
                    );
                }
                for (c, p) in want {
                    assert!(
                        (f64::from(succ.prob(c)) - p).abs() < 1e-6,
                        "P({c} | {s}, {a})"
                    );
                    // The move list and move_prob give the same merged row.
                    let via_moves: f64 = (0..4)
                        .filter(|&b| w.moves(s)[b] == c)
                        .map(|b| {
                            if s == w.goal() {
                                0.25
                            } else {
                                f64::from(w.move_prob(a, b))
                            }
                        })
                        .sum();
                    assert!((via_moves - p).abs() < 1e-6);
                }
            }
        }
    }
}

// ---------------------------------------------------------------- §4 planning

/// Soft pass of one agent in lane 0: `V_0` and `log pi_t` at every (t, s).
fn core_soft(w: &World, theta: Vec4, beta: f32, spec: &PlanSpec) -> (Vec<f32>, Vec<Vec<[f32; 4]>>) {
    let params = LaneParams::new(&[theta], &[beta]).unwrap();
    let mut ws = Box::new(plan::workspace());
    let mut lp = vec![vec![[0.0f32; 4]; w.cells()]; w.horizon()];
    plan::soft_backward(w, &params, spec, &mut ws[..], |t, view| {
        for s in 0..w.cells() {
            let l = view.log_policy(s);
            lp[t][s] = [l[0][0], l[1][0], l[2][0], l[3][0]];
        }
    })
    .unwrap();
    ((0..w.cells()).map(|s| ws[s][0]).collect(), lp)
}

#[test]
fn soft_values_on_a_noisy_3x1_line_match_a_hand_computation_at_beta_1() {
    // 3 x 1, colours (red, blue, goal), eps = 0.3, T = 1, theta = (1, -1, ., .).
    // From cell 0 the moves are Up/Down/Left -> 0 (+1) and Right -> 1 (-1):
    //   Q(0, a) = (1 - eps) r(m_a) + eps/3 * sum_{b != a} r(m_b)
    //   Q(0, Right) = 0.7 * (-1) + 0.1 * 3 = -0.4; the others 0.7 + 0.1 * (1 + 1 - 1) = 0.8.
    // From cell 1: Up/Down -> 1 (-1), Left -> 0 (+1), Right -> goal (0):
    //   Q(1, Up) = Q(1, Down) = -0.7 + 0.1 * (-1 + 1 + 0) = -0.7
    //   Q(1, Left) = 0.7 + 0.1 * (-2) = 0.5;  Q(1, Right) = 0 + 0.1 * (-1) = -0.1.
    let (w, _) = cfg_world(3, 1, &[0, 1, 0], 2, 0.3, 1, 0.0);
    let theta = Vec4::new(1.0, -1.0, 0.0, 0.0);
    let (v, lp) = core_soft(&w, theta, 1.0, &PlanSpec::UNBIASED);
    let v0 = (3.0 * 0.8f64.exp() + (-0.4f64).exp()).ln();
    let v1 = (2.0 * (-0.7f64).exp() + 0.5f64.exp() + (-0.1f64).exp()).ln();
    assert!((f64::from(v[0]) - v0).abs() < 1e-5, "{} vs {v0}", v[0]);
    assert!((f64::from(v[1]) - v1).abs() < 1e-5, "{} vs {v1}", v[1]);
    assert!((f64::from(v[2]) - 4f64.ln()).abs() < 1e-5);
    assert!((f64::from(lp[0][1][2]) - (0.5 - v1)).abs() < 1e-5);
    assert!((f64::from(lp[0][0][3]) - (-0.4 - v0)).abs() < 1e-5);
}

#[test]
fn goal_value_is_the_discounted_sum_of_log4_over_beta() {
    // V_t(g) = gamma V_{t+1}(g) + ln(4)/beta: sum_{k < T - t} gamma^k ln(4)/beta.
    let (w, _) = paper(5);
    let theta = Vec4::new(0.3, -0.2, 0.9, 0.1);
    for gamma in [1.0f32, 0.9, 0.5, 0.0] {
        for beta in [1e-3f32, 0.5, 1.0, 7.0, 1e3] {
            let spec = PlanSpec::new(gamma, Bias::None).unwrap();
            let params = LaneParams::new(&[theta], &[beta]).unwrap();
            let mut ws = Box::new(plan::workspace());
            let mut seen = vec![f32::NAN; w.horizon() + 1];
            plan::soft_backward(&w, &params, &spec, &mut ws[..], |t, view| {
                seen[t + 1] = view.next_value(w.goal())[0];
            })
            .unwrap();
            seen[0] = ws[w.goal()][0];
            for (t, got) in seen.iter().enumerate() {
                let k = (w.horizon() - t) as i32;
                let geo: f64 = (0..k).map(|i| f64::from(gamma).powi(i)).sum();
                let want = geo * 4f64.ln() / f64::from(beta);
                assert!(
                    (f64::from(*got) - want).abs() <= 2e-6 * want.max(1.0),
                    "gamma {gamma} beta {beta} t {t}: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn soft_values_and_policies_match_the_f64_reference_in_every_world_and_bias() {
    let mut rng = SplitMix64::new(11);
    for (w, rw) in test_worlds() {
        let theta = random_unit(&mut rng);
        let specs = [
            (1.0, Bias::None, RefBias::None),
            (0.7, Bias::None, RefBias::None),
            (1.0, Bias::Extremal(0.4), RefBias::Extremal(0.4)),
            (1.0, Bias::Optimism(0.8), RefBias::Optimism(0.8)),
            (1.0, Bias::Optimism(-1.5), RefBias::Optimism(-1.5)),
        ];
        for (gamma, bias, rbias) in specs {
            for beta in [0.0f32, 1e-3, 0.3, 1.0, 10.0] {
                let spec = PlanSpec::new(gamma, bias).unwrap();
                let (v, lp) = core_soft(&w, theta, beta, &spec);
                let r = reference::soft(&rw, th64(theta), f64::from(beta), f64::from(gamma), rbias);
                for s in 0..w.cells() {
                    if beta > 0.0 {
                        let want = r.v[0][s];
                        assert!(
                            (f64::from(v[s]) - want).abs() <= 1e-5 * want.abs().max(1.0),
                            "{}x{} bias {bias:?} beta {beta} V0({s}): {} vs {want}",
                            w.width(),
                            w.height(),
                            v[s]
                        );
                    }
                    // beta times a few ulp of Q-values of order T (ln 4 / beta + |r|):
                    // at low beta the entropy term dominates Q, at high beta the returns.
                    let lp_tol = 1e-5
                        + 8.0
                            * f64::from(f32::EPSILON)
                            * w.horizon() as f64
                            * (4f64.ln() + f64::from(beta) * (1.0 + rw.r_goal.abs()));
                    for t in 0..w.horizon() {
                        let want = r.log_pi(t, s);
                        for a in 0..4 {
                            assert!(
                                (f64::from(lp[t][s][a]) - want[a]).abs() <= lp_tol,
                                "{}x{} bias {bias:?} beta {beta} log pi_{t}({a}|{s}): {} vs {}",
                                w.width(),
                                w.height(),
                                lp[t][s][a],
                                want[a]
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn soft_policy_tends_to_uniform_within_the_beta_times_return_spread_bound() {
    // V_t(s) lies in (T - t) ln4/beta + (T - t) [r_min, r_max] (the entropy
    // bonus of any policy is at most, and the uniform policy's exactly,
    // (T - t) ln 4 / beta), so Q_t(s, .) spreads by at most T (r_max - r_min)
    // and |log pi + ln 4| <= beta T (r_max - r_min).
    for (w, _) in test_worlds() {
        let theta = Vec4::new(0.8, -0.6, 0.1, -0.3);
        let r_max = [0.8f64, 0.0, f64::from(w.goal_reward())]
            .into_iter()
            .fold(f64::MIN, f64::max);
        let r_min = [-0.6f64, 0.0, f64::from(w.goal_reward())]
            .into_iter()
            .fold(f64::MAX, f64::min);
        for beta in [1e-2f32, 1e-3, 1e-4, 1e-6, 0.0] {
            let (_, lp) = core_soft(&w, theta, beta, &PlanSpec::UNBIASED);
            let bound = f64::from(beta) * w.horizon() as f64 * (r_max - r_min) + 1e-6;
            for row in lp.iter().flatten() {
                for &l in row {
                    assert!(
                        (f64::from(l) + 4f64.ln()).abs() <= bound,
                        "beta {beta}: {l}"
                    );
                }
            }
        }
    }
}

#[test]
fn soft_policy_concentrates_on_the_hard_greedy_action_as_beta_grows() {
    // Soft Q differs from hard Q by at most T ln4 / beta (the entropy bonus),
    // so where the hard gap g between the best and second action satisfies
    // beta g > 2 T ln 4 + 10, the soft policy puts at least
    // 1 - 3 exp(-(beta g - 2 T ln 4)) on the hard best action, which is also
    // the core's greedy action.
    let mut rng = SplitMix64::new(5);
    for (w, rw) in [paper(1), paper(9)] {
        for _ in 0..3 {
            let theta = random_unit(&mut rng);
            let hq = reference::hard(&rw, th64(theta));
            let mut ws = Box::new(plan::workspace());
            let s_n = w.cells();
            let (mut v, mut g, mut gr, mut ur) = (
                vec![0.0; s_n],
                vec![0u8; s_n],
                vec![0.0; s_n],
                vec![0.0; s_n],
            );
            plan::hard_backward(
                &w,
                theta,
                theta,
                &mut ws[..],
                HardValues {
                    value: &mut v,
                    greedy: &mut g,
                    greedy_return: &mut gr,
                    uniform_return: &mut ur,
                },
            )
            .unwrap();
            let mut covered = Vec::new();
            for beta in [10.0f32, 1e2, 1e3, 1e4] {
                let (_, lp) = core_soft(&w, theta, beta, &PlanSpec::UNBIASED);
                let slack = 2.0 * w.horizon() as f64 * 4f64.ln();
                let mut n = 0;
                for s in (0..s_n).filter(|&s| s != w.goal()) {
                    let q = hq[0][s];
                    let best = (0..4).fold(0, |b, a| if q[a] > q[b] { a } else { b });
                    let gap = (0..4)
                        .filter(|&a| a != best)
                        .map(|a| q[best] - q[a])
                        .fold(f64::INFINITY, f64::min);
                    let margin = f64::from(beta) * gap - slack;
                    if margin > 10.0 {
                        n += 1;
                        let p_best = f64::from(lp[0][s][best]).exp();
                        assert!(
                            p_best >= 1.0 - 3.0 * (-margin).exp() - 1e-5,
                            "beta {beta} cell {s}: {p_best}"
                        );
                        assert_eq!(g[s] as usize, best, "greedy action of cell {s}");
                    }
                }
                covered.push(n);
            }
            // As beta grows, the bound covers more and more cells, eventually most.
            assert!(covered.windows(2).all(|c| c[0] <= c[1]), "{covered:?}");
            assert!(*covered.last().unwrap() >= 80, "{covered:?}");
        }
    }
}

#[test]
fn greedy_action_takes_the_lowest_index_within_the_relative_tie_tolerance() {
    // Tolerance 1e-5 * max(1, |max Q|) (§4).
    assert_eq!(plan::greedy_action(&[1.0, 1.0 + 0.9e-5, 0.0, 0.0]), 0);
    assert_eq!(plan::greedy_action(&[1.0, 1.0 + 2.0e-5, 0.0, 0.0]), 1);
    assert_eq!(plan::greedy_action(&[-3.0, 1000.0, 1000.009, 999.0]), 1);
    assert_eq!(plan::greedy_action(&[-3.0, 1000.0, 1000.02, 999.0]), 2);
    assert_eq!(plan::greedy_action(&[0.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(plan::greedy_action(&[-5.0, -4.0, -4.0, -6.0]), 1);
}

#[test]
fn hard_values_and_policy_returns_match_the_f64_reference() {
    let mut rng = SplitMix64::new(8);
    for (w, rw) in test_worlds() {
        let (plan_theta, eval_theta) = (random_unit(&mut rng), random_unit(&mut rng));
        let s_n = w.cells();
        let mut ws = Box::new(plan::workspace());
        let (mut v, mut g, mut gr, mut ur) = (
            vec![0.0; s_n],
            vec![0u8; s_n],
            vec![0.0; s_n],
            vec![0.0; s_n],
        );
        plan::hard_backward(
            &w,
            plan_theta,
            eval_theta,
            &mut ws[..],
            HardValues {
                value: &mut v,
                greedy: &mut g,
                greedy_return: &mut gr,
                uniform_return: &mut ur,
            },
        )
        .unwrap();
        let hq = reference::hard(&rw, th64(plan_theta));
        // Policy evaluation of the reference greedy policy and of the uniform policy.
        let e = th64(eval_theta);
        let (mut vg, mut vu) = (vec![0.0f64; s_n], vec![0.0f64; s_n]);
        for t in (0..w.horizon()).rev() {
            let (mut ng, mut nu) = (vec![0.0; s_n], vec![0.0; s_n]);
            for s in 0..s_n {
                let q = hq[t][s];
                let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let a = (0..4)
                    .find(|&a| q[a] >= m - 1e-5 * m.abs().max(1.0))
                    .unwrap();
                let eval = |a: usize, vn: &[f64]| -> f64 {
                    rw.succ(s, a)
                        .iter()
                        .map(|&(n, p)| p * (rw.reward(e, s, n) + vn[n]))
                        .sum()
                };
                ng[s] = eval(a, &vg);
                nu[s] = (0..4).map(|a| eval(a, &vu)).sum::<f64>() / 4.0;
            }
            vg = ng;
            vu = nu;
        }
        for s in 0..s_n {
            let m = hq[0][s].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(
                (f64::from(v[s]) - m).abs() <= 1e-5 * m.abs().max(1.0),
                "V0({s})"
            );
            assert!(
                (f64::from(ur[s]) - vu[s]).abs() <= 1e-5 * vu[s].abs().max(1.0),
                "uniform({s})"
            );
            // Tie-sensitive cells (gap near the threshold) may pick another action.
            let mut sorted = hq[0][s];
            sorted.sort_by(|a, b| b.total_cmp(a));
            let thr = 1e-5 * m.abs().max(1.0);
            let gap = sorted[0] - sorted[1];
            if !(gap > 0.5 * thr && gap < 2.0 * thr) {
                assert!(
                    (f64::from(gr[s]) - vg[s]).abs() <= 1e-4 * vg[s].abs().max(1.0),
                    "greedy({s})"
                );
            }
        }
    }
}

// ---------------------------------------------------------------- §5 likelihoods

fn core_log_liks(w: &World, thetas: &[Vec4], beta: f32, obs: &Observation<'_>) -> Vec<f32> {
    let mut ws = Box::new(plan::workspace());
    let mut out = vec![0.0f32; thetas.len()];
    add_log_likelihoods(w, thetas, beta, obs, &mut ws[..], &mut out).unwrap();
    out
}

/// Tolerance of an f32 log-probability of scaled returns: the f32 rounding of
/// a return of magnitude `mag` (a few ulp) times beta, plus the rounding of
/// the log itself.
fn scaled_tol(beta: f32, mag: f64, want: f64) -> f64 {
    1e-5 + 1e-6 * want.abs() + 8.0 * f64::from(f32::EPSILON) * f64::from(beta) * mag
}

#[test]
fn comparison_likelihoods_match_the_closed_form_and_sum_to_one() {
    let mut rng = SplitMix64::new(21);
    let mut thetas = vec![Vec4::ZERO; 37];
    super_fibonacci(&mut thetas);
    for (w, rw) in test_worlds() {
        for _ in 0..6 {
            let s0 = rng.next_u32() as usize % w.cells();
            let s1 = rng.next_u32() as usize % w.cells();
            let a = random_walk(&w, s0, w.horizon(), &mut rng);
            let b = random_walk(&w, s1, w.horizon(), &mut rng);
            let beta = log_uniform_beta(&mut rng);
            let la = core_log_liks(
                &w,
                &thetas,
                beta,
                &Observation::Comparison {
                    a: &a,
                    b: &b,
                    preferred: Preference::A,
                },
            );
            let lb = core_log_liks(
                &w,
                &thetas,
                beta,
                &Observation::Comparison {
                    a: &a,
                    b: &b,
                    preferred: Preference::B,
                },
            );
            for (i, th) in thetas.iter().enumerate() {
                let (ra, rb) = (
                    rw.ret(th64(*th), a.states(), 1.0),
                    rw.ret(th64(*th), b.states(), 1.0),
                );
                let x = f64::from(beta) * (ra - rb);
                let want_a = reference::log_sigmoid(x);
                let want_b = reference::log_sigmoid(-x);
                let mag = (a.len() + b.len()) as f64 * (1.0 + rw.r_goal.abs());
                assert!(
                    (f64::from(la[i]) - want_a).abs() <= scaled_tol(beta, mag, want_a),
                    "A: {} vs {want_a}",
                    la[i]
                );
                assert!(
                    (f64::from(lb[i]) - want_b).abs() <= scaled_tol(beta, mag, want_b),
                    "B: {} vs {want_b}",
                    lb[i]
                );
                // P(A) + P(B) = 1.
                let total = f64::from(la[i]).exp() + f64::from(lb[i]).exp();
                assert!((total - 1.0).abs() < 1e-5, "{total}");
                // The scalar reference agrees.
                let scalar = comparison_log_prob(beta, ra as f32, rb as f32);
                assert!((f64::from(scalar) - want_a).abs() <= scaled_tol(beta, mag, want_a));
            }
        }
    }
}

#[test]
fn comparison_likelihood_is_finite_at_beta_1000_with_return_gap_25() {
    // §5: beta = 1000 with return differences of 25 gives finite values.
    let (w, _) = cfg_world(16, 2, &[0; 32], 31, 0.0, 25, 0.0);
    let a = Trajectory::new(&[0; 26], &[0; 25]).unwrap(); // 25 landings on red
    let b = Trajectory::at(0);
    let th = [Vec4::new(1.0, 0.0, 0.0, 0.0)];
    let lb = core_log_liks(
        &w,
        &th,
        1000.0,
        &Observation::Comparison {
            a: &a,
            b: &b,
            preferred: Preference::B,
        },
    );
    assert!((lb[0] + 25000.0).abs() <= 1e-2, "{}", lb[0]);
    let la = core_log_liks(
        &w,
        &th,
        1000.0,
        &Observation::Comparison {
            a: &a,
            b: &b,
            preferred: Preference::A,
        },
    );
    assert!(la[0].abs() <= 1e-6, "{}", la[0]);
}

#[test]
fn estop_likelihoods_match_the_closed_form_and_sum_to_one_over_stop_times() {
    let mut rng = SplitMix64::new(22);
    let mut thetas = vec![Vec4::ZERO; 19];
    super_fibonacci(&mut thetas);
    for (w, rw) in test_worlds() {
        for _ in 0..4 {
            let s0 = rng.next_u32() as usize % w.cells();
            let tr = random_walk(&w, s0, w.horizon(), &mut rng);
            let beta = log_uniform_beta(&mut rng);
            let mut per_stop = Vec::new();
            for stop in 0..=tr.len() {
                per_stop.push(core_log_liks(
                    &w,
                    &thetas,
                    beta,
                    &Observation::EStop { traj: &tr, stop },
                ));
            }
            for (i, th) in thetas.iter().enumerate() {
                let x: Vec<f64> = (0..=tr.len())
                    .map(|t| f64::from(beta) * rw.ret(th64(*th), &tr.states()[..=t], 1.0))
                    .collect();
                let mag = tr.len() as f64 * (1.0 + rw.r_goal.abs());
                let mut total = 0.0;
                for stop in 0..=tr.len() {
                    let want = reference::log_softmax(&x, stop);
                    let got = f64::from(per_stop[stop][i]);
                    assert!(
                        (got - want).abs() <= scaled_tol(beta, mag, want),
                        "stop {stop}: {got} vs {want}"
                    );
                    total += got.exp();
                }
                assert!((total - 1.0).abs() < 1e-5, "{total}");
            }
        }
    }
}

#[test]
fn general_choice_likelihoods_match_log_softmax_and_the_scalar_reference() {
    let mut rng = SplitMix64::new(23);
    let (w, _) = paper(4);
    let mut thetas = vec![Vec4::ZERO; 21];
    super_fibonacci(&mut thetas);
    for m in [1usize, 2, 5, 65] {
        let options: Vec<Features> = (0..m)
            .map(|_| Features {
                phi: Vec4::new(
                    (rng.next_u32() % 26) as f32,
                    (rng.next_u32() % 26) as f32,
                    (rng.next_u32() % 26) as f32,
                    (rng.next_u32() % 26) as f32,
                ),
                goal: (rng.next_u32() % 2) as f32,
            })
            .collect();
        let beta = log_uniform_beta(&mut rng);
        for chosen in [0, m / 2, m - 1] {
            let got = core_log_liks(
                &w,
                &thetas,
                beta,
                &Observation::Choice {
                    options: &options,
                    chosen,
                },
            );
            for (i, th) in thetas.iter().enumerate() {
                let r: Vec<f64> = options.iter().map(|o| f64::from(th.dot(o.phi))).collect();
                let x: Vec<f64> = r.iter().map(|r| f64::from(beta) * r).collect();
                let want = reference::log_softmax(&x, chosen);
                assert!(
                    (f64::from(got[i]) - want).abs() <= scaled_tol(beta, 100.0, want),
                    "{} vs {want}",
                    got[i]
                );
                let r32: Vec<f32> = r.iter().map(|&r| r as f32).collect();
                let scalar = choice_log_prob(beta, &r32, chosen);
                assert!((f64::from(scalar) - want).abs() <= scaled_tol(beta, 100.0, want));
            }
        }
    }
}

/// Brute force: `sum_d sum_t log pi_t(a_t | s_t)` from stored full tables.
fn brute_force_demo_loglik(
    rw: &RefWorld,
    theta: Vec4,
    beta: f32,
    gamma: f64,
    bias: RefBias,
    demos: &[Trajectory],
) -> f64 {
    let tables = reference::soft(rw, th64(theta), f64::from(beta), gamma, bias);
    demos
        .iter()
        .map(|d| {
            (0..d.len())
                .map(|t| {
                    let (s, _, a) = d.step(t);
                    tables.log_pi(t, s)[a]
                })
                .sum::<f64>()
        })
        .sum()
}

fn demo_tol(beta: f32, steps: usize, want: f64) -> f64 {
    // Per step, beta times a few ulp of the Q-values of order T (tolerance_hints.demo_loglik).
    1e-4 * want.abs() + 1e-4 + steps as f64 * 1e-6 * f64::from(beta).max(1.0)
}

#[test]
fn streaming_demonstration_likelihood_matches_brute_force_tables() {
    let mut rng = SplitMix64::new(31);
    for (w, rw) in test_worlds() {
        let mut thetas = vec![Vec4::ZERO; 11];
        super_fibonacci(&mut thetas);
        // Several demonstrations of mixed lengths share one pass: sampled from a
        // soft agent, random walks, cut short, and one starting in the goal.
        let truth = random_unit(&mut rng);
        let mut ws = Box::new(plan::workspace());
        let mut table = vec![0.0f32; plan::value_table_len(&w)];
        let mut demos = Vec::new();
        for k in 0..3 {
            let start = rng.next_u32() as usize % w.cells();
            let d = sample::demonstration(
                &w,
                &Agent::new(truth, 1.0),
                start,
                &mut ws[..],
                &mut table,
                &mut rng,
            )
            .unwrap();
            demos.push(if k == 2 { d.prefix(d.len() / 2) } else { d });
        }
        demos.push(random_walk(
            &w,
            rng.next_u32() as usize % w.cells(),
            w.horizon(),
            &mut rng,
        ));
        demos.push(Trajectory::at(w.goal() as u16));
        let steps: usize = demos.iter().map(|d| d.len()).sum();
        for beta in [0.0f32, 1e-3, 0.3, 1.0, 10.0, 1e3] {
            let got = core_log_liks(&w, &thetas, beta, &Observation::Demonstrations(&demos));
            // One demonstration at a time adds up to the same.
            let mut one_by_one = vec![0.0f32; thetas.len()];
            for d in &demos {
                let l = core_log_liks(
                    &w,
                    &thetas,
                    beta,
                    &Observation::Demonstrations(core::slice::from_ref(d)),
                );
                for (o, x) in one_by_one.iter_mut().zip(l) {
                    *o += x;
                }
            }
            for (i, th) in thetas.iter().enumerate() {
                let want = brute_force_demo_loglik(&rw, *th, beta, 1.0, RefBias::None, &demos);
                let tol = demo_tol(beta, steps, want);
                assert!(
                    (f64::from(got[i]) - want).abs() <= tol,
                    "{}x{} beta {beta} theta {i}: {} vs {want}",
                    w.width(),
                    w.height(),
                    got[i]
                );
                assert!((f64::from(one_by_one[i]) - want).abs() <= tol);
            }
        }
    }
}

#[test]
fn demonstration_lanes_with_per_lane_beta_and_biased_planners_match_brute_force() {
    // One hypothesis, eight betas in the lanes (the layout of beta fitting),
    // under each bias of §8.
    let mut rng = SplitMix64::new(32);
    let betas = [1e-3f32, 0.01, 0.1, 0.5, 1.0, 2.0, 10.0, 100.0];
    for (w, rw) in [paper(3), test_worlds().swap_remove(2)] {
        let theta = random_unit(&mut rng);
        let demos: Vec<Trajectory> = (0..2)
            .map(|_| {
                random_walk(
                    &w,
                    rng.next_u32() as usize % w.cells(),
                    w.horizon(),
                    &mut rng,
                )
            })
            .collect();
        let steps: usize = demos.iter().map(|d| d.len()).sum();
        for (gamma, bias, rbias) in [
            (1.0f32, Bias::None, RefBias::None),
            (0.5, Bias::None, RefBias::None),
            (1.0, Bias::Extremal(0.5), RefBias::Extremal(0.5)),
            (1.0, Bias::Extremal(1.0), RefBias::Extremal(1.0)),
            (1.0, Bias::Optimism(1.0), RefBias::Optimism(1.0)),
            (1.0, Bias::Optimism(-1.0), RefBias::Optimism(-1.0)),
        ] {
            let spec = PlanSpec::new(gamma, bias).unwrap();
            let params = LaneParams::new(&[theta; LANES], &betas).unwrap();
            let mut ws = Box::new(plan::workspace());
            let got = demonstrations_lanes(&w, &params, &spec, &demos, &mut ws[..]);
            for (l, &beta) in betas.iter().enumerate() {
                let want =
                    brute_force_demo_loglik(&rw, theta, beta, f64::from(gamma), rbias, &demos);
                assert!(
                    (f64::from(got[l]) - want).abs() <= demo_tol(beta, steps, want),
                    "bias {bias:?} gamma {gamma} beta {beta}: {} vs {want}",
                    got[l]
                );
            }
        }
    }
}

// ---------------------------------------------------------------- §6 posterior

fn assert_normalised(logw: &[f32], what: &str) {
    assert!(
        logw.iter().all(|w| w.is_finite()),
        "{what}: a log-weight is not finite"
    );
    let sum: f64 = logw.iter().map(|&w| f64::from(w).exp()).sum();
    assert!((sum - 1.0).abs() <= 1e-4, "{what}: weights sum to {sum}");
}

#[test]
fn posterior_stays_normalised_and_finite_after_1000_mixed_updates() {
    let (w, _) = paper(7);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut rng = SplitMix64::new(2024);
    let truth = random_unit(&mut rng);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&w)];
    let mut kinds = [0usize; 4];
    for k in 0..1000 {
        // The person answers with one beta, the learner assumes another: both
        // log-uniform in [1e-3, 1e3], so answers often contradict the posterior.
        let beta_person = log_uniform_beta(&mut rng);
        let beta = log_uniform_beta(&mut rng);
        let kind = (rng.next_u32() % 8) as usize;
        let s0 = rng.next_u32() as usize % w.cells();
        let r = match kind {
            0 => {
                let agent = Agent::new(truth, beta_person);
                let d = sample::demonstration(&w, &agent, s0, &mut ws[..], &mut table, &mut rng)
                    .unwrap();
                post.update(&w, beta, &Observation::Demonstrations(&[d]), &mut ws[..])
            }
            1..=3 => {
                let a = random_walk(&w, s0, 25, &mut rng);
                let b = random_walk(&w, rng.next_u32() as usize % 100, 25, &mut rng);
                let (fa, fb) = (w.features(&a, 1.0), w.features(&b, 1.0));
                let preferred = sample::comparison(
                    beta_person,
                    fa.ret(truth, 0.0),
                    fb.ret(truth, 0.0),
                    &mut rng,
                )
                .unwrap();
                post.update(
                    &w,
                    beta,
                    &Observation::Comparison {
                        a: &a,
                        b: &b,
                        preferred,
                    },
                    &mut ws[..],
                )
            }
            4..=6 => {
                let tr = random_walk(&w, s0, 25, &mut rng);
                let stop = sample::estop(&w, &tr, truth, beta_person, 1.0, &mut rng).unwrap();
                post.update(
                    &w,
                    beta,
                    &Observation::EStop { traj: &tr, stop },
                    &mut ws[..],
                )
            }
            _ => {
                let options: Vec<Features> = (0..5)
                    .map(|_| w.features(&random_walk(&w, s0, 25, &mut rng), 1.0))
                    .collect();
                let chosen = sample::choice(beta_person, &options, truth, 0.0, &mut rng).unwrap();
                post.update(
                    &w,
                    beta,
                    &Observation::Choice {
                        options: &options,
                        chosen,
                    },
                    &mut ws[..],
                )
            }
        };
        r.unwrap();
        kinds[match kind {
            0 => 0,
            1..=3 => 1,
            4..=6 => 2,
            _ => 3,
        }] += 1;
        assert_normalised(
            post.log_weights(),
            &format!("after update {k} (kind {kind}, beta {beta})"),
        );
        let s = post.summary();
        assert!(
            s.entropy >= 0.0 && s.entropy <= 1000f32.ln() + 1e-4,
            "entropy {}",
            s.entropy
        );
        assert!(s.mean.length() <= 1.0 + 1e-4);
    }
    assert!(
        kinds.iter().all(|&k| k > 50),
        "every kind was used: {kinds:?}"
    );
}

#[test]
fn super_fibonacci_points_have_unit_norm_and_are_distinct_for_n_up_to_4096() {
    for n in [1usize, 2, 3, 7, 100, 1000, 4095, 4096] {
        let mut p = vec![Vec4::ZERO; n];
        super_fibonacci(&mut p);
        for (i, x) in p.iter().enumerate() {
            let norm = f64::from(x.x)
                .hypot(f64::from(x.y))
                .hypot(f64::from(x.z).hypot(f64::from(x.w)));
            assert!((norm - 1.0).abs() < 1e-6, "N {n} point {i}: norm {norm}");
        }
        // No two points coincide (f64 recomputation of the spiral in §6 is the
        // conformance test's job; here: a well-spread set has no duplicates).
        if n <= 1000 {
            for i in 0..n {
                for j in 0..i {
                    assert!(
                        (p[i] - p[j]).length() > 1e-3,
                        "N {n}: points {i} and {j} coincide"
                    );
                }
            }
        }
    }
}

#[test]
fn regret_is_zero_for_the_true_reward_and_mse_is_zero() {
    let mut rng = SplitMix64::new(41);
    let mut ws = Box::new(plan::workspace());
    let mut sf = vec![Vec4::ZERO; 50];
    super_fibonacci(&mut sf);
    for (w, _) in test_worlds() {
        for k in 0..8 {
            let theta = if k % 2 == 0 {
                random_unit(&mut rng)
            } else {
                sf[rng.next_u32() as usize % 50]
            };
            let start = rng.next_u32() as usize % w.cells();
            let r = regret(&w, theta, theta, start, &mut ws[..]).unwrap();
            assert_eq!(
                r.normalised,
                0.0,
                "{}x{} start {start}: {r:?}",
                w.width(),
                w.height()
            );
            assert_eq!(r.r_hat, r.r_true);
            assert_eq!(reward_mse(theta, theta), 0.0);
        }
    }
}

#[test]
fn regret_is_one_for_a_reward_whose_optimal_policy_is_as_good_as_random_and_positive_for_the_opposite(
) {
    // theta_hat = 0: every action ties, the greedy policy always takes Up.
    // Its return is that of "always Up", computed here directly.
    let (w, rw) = paper(12);
    let theta = Vec4::new(0.5, -0.5, 0.5, -0.5);
    let mut ws = Box::new(plan::workspace());
    let r = regret(&w, theta, Vec4::ZERO, 0, &mut ws[..]).unwrap();
    let e = th64(theta);
    let mut v = vec![0.0f64; 100];
    for _ in 0..w.horizon() {
        v = (0..100)
            .map(|s| {
                rw.succ(s, 0)
                    .iter()
                    .map(|&(n, p)| p * (rw.reward(e, s, n) + v[n]))
                    .sum()
            })
            .collect();
    }
    assert!(
        (f64::from(r.r_hat) - v[0]).abs() < 1e-4,
        "{} vs {}",
        r.r_hat,
        v[0]
    );
    let want = 1.0 - (v[0] - f64::from(r.r_rand)) / f64::from(r.r_true - r.r_rand);
    assert!((f64::from(r.normalised) - want).abs() < 1e-4);
    let opposite = regret(&w, theta, -theta, 0, &mut ws[..]).unwrap();
    assert!(
        opposite.normalised > 1.0,
        "the opposite reward is worse than random: {opposite:?}"
    );
}

// ---------------------------------------------------------------- errors

/// A posterior that has already seen data, so that "unchanged" is not "uniform".
fn trained<'a>(w: &World, thetas: &'a [Vec4], logw: &'a mut [f32]) -> Posterior<'a> {
    let mut post = Posterior::uniform(thetas, logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    let a = Trajectory::new(&[0, 1, 2, 12], &[3, 3, 1]).unwrap();
    let b = Trajectory::new(&[0, 10, 20], &[1, 1]).unwrap();
    post.update(
        w,
        1.0,
        &Observation::Comparison {
            a: &a,
            b: &b,
            preferred: Preference::A,
        },
        &mut ws[..],
    )
    .unwrap();
    post.update(w, 0.7, &Observation::Demonstrations(&[a]), &mut ws[..])
        .unwrap();
    post
}

fn bits(post: &Posterior<'_>) -> Vec<u32> {
    post.log_weights().iter().map(|w| w.to_bits()).collect()
}

#[test]
fn every_invalid_update_gives_its_error_and_leaves_the_log_weights_bit_identical() {
    let (w, _) = paper(1);
    let mut thetas = vec![Vec4::ZERO; 100];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 100];
    let mut post = trained(&w, &thetas, &mut logw);
    let before = bits(&post);
    let mut ws = Box::new(plan::workspace());
    let goal = w.goal() as u16;

    let ok = Trajectory::new(&[0, 1, 11], &[3, 1]).unwrap();
    let long = Trajectory::new(&[0; 27], &[0; 26]).unwrap(); // 26 > T = 25
    let cell_out = Trajectory::new(&[0, 1, 100], &[3, 1]).unwrap();
    let action_out = Trajectory::new(&[0, 1, 11], &[3, 4]).unwrap();
    let impossible = Trajectory::new(&[0, 1, 22], &[3, 1]).unwrap();
    let after_goal = Trajectory::new(&[98, goal, 98], &[3, 2]).unwrap();
    let nan_opt = [Features {
        phi: Vec4::new(f32::NAN, 0.0, 0.0, 0.0),
        goal: 0.0,
    }];
    let inf_opt = [Features {
        phi: Vec4::ZERO,
        goal: f32::INFINITY,
    }];
    let many = [Features::ZERO; 66];
    let short_ws = plan::workspace_len(&w) - 1;
    let (d_ok, d_long, d_imp) = ([ok], [long], [impossible]);
    let d_mixed = [ok, ok, impossible];

    let cmp = |a, b| Observation::Comparison {
        a,
        b,
        preferred: Preference::B,
    };
    let cases: Vec<(String, f32, Observation<'_>, usize, Error)> = vec![
        ("NaN beta".into(), f32::NAN, cmp(&ok, &ok), 300, Error::Beta),
        (
            "negative beta".into(),
            -1.0,
            cmp(&ok, &ok),
            300,
            Error::Beta,
        ),
        (
            "infinite beta".into(),
            f32::INFINITY,
            Observation::EStop { traj: &ok, stop: 0 },
            300,
            Error::Beta,
        ),
        (
            "-inf beta".into(),
            f32::NEG_INFINITY,
            Observation::Demonstrations(&d_ok),
            300,
            Error::Beta,
        ),
        (
            "too long".into(),
            1.0,
            Observation::Demonstrations(&d_long),
            300,
            Error::TrajectoryTooLong {
                transitions: 26,
                horizon: 25,
            },
        ),
        (
            "cell out of range".into(),
            1.0,
            cmp(&ok, &cell_out),
            300,
            Error::CellOutOfRange {
                index: 2,
                cell: 100,
            },
        ),
        (
            "action out of range".into(),
            1.0,
            Observation::EStop {
                traj: &action_out,
                stop: 1,
            },
            300,
            Error::ActionOutOfRange { step: 1, action: 4 },
        ),
        (
            "impossible transition".into(),
            1.0,
            Observation::Demonstrations(&d_imp),
            300,
            Error::ImpossibleTransition {
                step: 1,
                from: 1,
                action: 1,
                to: 22,
            },
        ),
        (
            "step after goal".into(),
            1.0,
            cmp(&after_goal, &ok),
            300,
            Error::StepAfterGoal { step: 1 },
        ),
        (
            "stop index out of range".into(),
            1.0,
            Observation::EStop { traj: &ok, stop: 3 },
            300,
            Error::StopOutOfRange {
                stop: 3,
                transitions: 2,
            },
        ),
        (
            "chosen option out of range".into(),
            1.0,
            Observation::Choice {
                options: &many[..3],
                chosen: 3,
            },
            300,
            Error::ChoiceOutOfRange {
                choice: 3,
                options: 3,
            },
        ),
        (
            "empty choice set".into(),
            1.0,
            Observation::Choice {
                options: &[],
                chosen: 0,
            },
            300,
            Error::OptionCount {
                options: 0,
                max: 65,
            },
        ),
        (
            "oversized choice set".into(),
            1.0,
            Observation::Choice {
                options: &many,
                chosen: 0,
            },
            300,
            Error::OptionCount {
                options: 66,
                max: 65,
            },
        ),
        (
            "NaN feature".into(),
            1.0,
            Observation::Choice {
                options: &nan_opt,
                chosen: 0,
            },
            300,
            Error::NotFinite,
        ),
        (
            "infinite goal flag".into(),
            1.0,
            Observation::Choice {
                options: &inf_opt,
                chosen: 0,
            },
            300,
            Error::NotFinite,
        ),
        (
            "short workspace".into(),
            1.0,
            Observation::Demonstrations(&d_ok),
            short_ws,
            Error::BufferTooSmall {
                buffer: "ws",
                needed: 300,
                got: 299,
            },
        ),
        (
            "bad second demonstration".into(),
            1.0,
            Observation::Demonstrations(&d_mixed),
            300,
            Error::ImpossibleTransition {
                step: 1,
                from: 1,
                action: 1,
                to: 22,
            },
        ),
    ];
    for (what, beta, obs, ws_len, err) in &cases {
        assert_eq!(
            post.update(&w, *beta, obs, &mut ws[..*ws_len]),
            Err(*err),
            "{what}"
        );
        assert_eq!(bits(&post), before, "{what}: the log-weights changed");
        // The free accumulation function validates the same way and leaves `out` alone.
        let mut out = vec![1.5f32; thetas.len()];
        assert_eq!(
            add_log_likelihoods(&w, &thetas, *beta, obs, &mut ws[..*ws_len], &mut out),
            Err(*err),
            "{what}"
        );
        assert!(out.iter().all(|&x| x == 1.5), "{what}: out changed");
    }
    // Arbitrary log-likelihoods: wrong length, NaN, +inf, or ruling out everything.
    let n = thetas.len();
    let mut all_neg_inf = vec![f32::NEG_INFINITY; n];
    assert_eq!(
        post.add_log_likelihoods(&all_neg_inf),
        Err(Error::NotFinite)
    );
    all_neg_inf[7] = f32::NAN;
    assert_eq!(
        post.add_log_likelihoods(&all_neg_inf),
        Err(Error::NotFinite)
    );
    let mut plus_inf = vec![0.0f32; n];
    plus_inf[3] = f32::INFINITY;
    assert_eq!(post.add_log_likelihoods(&plus_inf), Err(Error::NotFinite));
    assert_eq!(
        post.add_log_likelihoods(&vec![0.0; n - 1]),
        Err(Error::LengthMismatch {
            expected: n,
            got: n - 1
        })
    );
    assert_eq!(
        bits(&post),
        before,
        "add_log_likelihoods changed the weights on error"
    );
    // A comparison needs no workspace at all.
    post.update(&w, 1.0, &cmp(&ok, &ok), &mut []).unwrap();
}

#[test]
fn free_accumulation_rejects_an_output_of_the_wrong_length() {
    let (w, _) = paper(1);
    let thetas = [Vec4::X, Vec4::Y];
    let mut out = [0.25f32; 3];
    let t = Trajectory::at(0);
    let obs = Observation::EStop { traj: &t, stop: 0 };
    let mut ws = Box::new(plan::workspace());
    assert_eq!(
        add_log_likelihoods(&w, &thetas, 1.0, &obs, &mut ws[..], &mut out),
        Err(Error::LengthMismatch {
            expected: 2,
            got: 3
        })
    );
    assert_eq!(out, [0.25; 3]);
}

#[test]
fn posterior_construction_rejects_bad_hypotheses_and_weights() {
    let thetas = [Vec4::X, Vec4::Y, Vec4::Z];
    let mut w3 = [0.0f32; 3];
    let mut w2 = [0.0f32; 2];
    assert_eq!(
        Posterior::uniform(&[], &mut []).err(),
        Some(Error::HypothesisCount { count: 0 })
    );
    let big = vec![Vec4::X; 4097];
    let mut wbig = vec![0.0f32; 4097];
    assert_eq!(
        Posterior::uniform(&big, &mut wbig).err(),
        Some(Error::HypothesisCount { count: 4097 })
    );
    assert_eq!(
        Posterior::uniform(&thetas, &mut w2).err(),
        Some(Error::LengthMismatch {
            expected: 3,
            got: 2
        })
    );
    let nan = [Vec4::X, Vec4::new(0.0, f32::NAN, 0.0, 0.0)];
    assert_eq!(
        Posterior::uniform(&nan, &mut w2).err(),
        Some(Error::NotFinite)
    );
    let mut prior = [0.0, f32::NAN, 0.0];
    assert_eq!(
        Posterior::with_prior(&thetas, &mut prior).err(),
        Some(Error::NotFinite)
    );
    let mut prior = [f32::NEG_INFINITY; 3];
    assert_eq!(
        Posterior::with_prior(&thetas, &mut prior).err(),
        Some(Error::NotFinite)
    );
    // A valid unnormalised prior is normalised: weights (1, 2, 1) / 4.
    let mut prior = [0.0, 2f32.ln(), 0.0];
    let p = Posterior::with_prior(&thetas, &mut prior).unwrap();
    let wts: Vec<f32> = p.log_weights().iter().map(|l| l.exp()).collect();
    for (got, want) in wts.iter().zip([0.25, 0.5, 0.25]) {
        assert!((got - want).abs() < 1e-6);
    }
    assert_eq!(
        Posterior::uniform(&thetas, &mut w3).unwrap().summary().map,
        0
    );
}

#[test]
fn world_construction_rejects_every_invalid_configuration() {
    let c = [0u8; 256];
    let base = WorldConfig {
        width: 4,
        height: 3,
        colours: &c[..12],
        goal: 11,
        eps: 0.1,
        horizon: 6,
        goal_reward: 0.0,
    };
    let bad = |f: &dyn Fn(&mut WorldConfig<'_>)| {
        let mut cfg = base;
        f(&mut cfg);
        World::new(&cfg).err()
    };
    assert!(World::new(&base).is_ok());
    assert_eq!(
        bad(&|c| c.width = 0),
        Some(Error::GridSize {
            width: 0,
            height: 3
        })
    );
    assert_eq!(
        bad(&|c| c.height = 17),
        Some(Error::GridSize {
            width: 4,
            height: 17
        })
    );
    assert_eq!(
        bad(&|c| c.colours = &[0; 11]),
        Some(Error::ColourMapLength {
            expected: 12,
            got: 11
        })
    );
    assert_eq!(
        bad(&|c| c.colours = &[0, 0, 0, 0, 0, 4, 0, 0, 0, 0, 0, 0]),
        Some(Error::Colour { cell: 5, colour: 4 })
    );
    assert_eq!(
        bad(&|c| c.goal = 12),
        Some(Error::GoalOutOfRange {
            goal: 12,
            cells: 12
        })
    );
    for eps in [f32::NAN, -0.01, 1.01, f32::INFINITY] {
        assert_eq!(bad(&|c| c.eps = eps), Some(Error::Noise), "eps {eps}");
    }
    assert_eq!(bad(&|c| c.horizon = 0), Some(Error::Horizon { horizon: 0 }));
    assert_eq!(
        bad(&|c| c.horizon = 65),
        Some(Error::Horizon { horizon: 65 })
    );
    assert_eq!(bad(&|c| c.goal_reward = f32::NAN), Some(Error::NotFinite));
    assert_eq!(
        bad(&|c| c.goal_reward = f32::NEG_INFINITY),
        Some(Error::NotFinite)
    );
    // The largest grid and horizon are accepted.
    assert!(World::new(&WorldConfig {
        width: 16,
        height: 16,
        colours: &c,
        goal: 0,
        eps: 1.0,
        horizon: 64,
        goal_reward: 0.0
    })
    .is_ok());
}

#[test]
fn trajectory_construction_rejects_bad_shapes_and_lengths() {
    assert_eq!(
        Trajectory::new(&[], &[]).err(),
        Some(Error::TrajectoryShape {
            states: 0,
            actions: 0
        })
    );
    assert_eq!(
        Trajectory::new(&[0, 1], &[]).err(),
        Some(Error::TrajectoryShape {
            states: 2,
            actions: 0
        })
    );
    assert_eq!(
        Trajectory::new(&[0], &[1]).err(),
        Some(Error::TrajectoryShape {
            states: 1,
            actions: 1
        })
    );
    let s = [0u16; MAX_HORIZON + 2];
    let a = [0u8; MAX_HORIZON + 1];
    assert_eq!(
        Trajectory::new(&s, &a).err(),
        Some(Error::TrajectoryTooLong {
            transitions: 65,
            horizon: 64
        })
    );
    let mut t = Trajectory::new(&s[..MAX_HORIZON + 1], &a[..MAX_HORIZON]).unwrap();
    assert_eq!(t.push(0, 0), Err(Error::Capacity { max: MAX_HORIZON }));
    assert_eq!(t.len(), MAX_HORIZON);
}

#[test]
fn metrics_reject_bad_start_short_workspace_and_non_finite_rewards() {
    let (w, _) = paper(1);
    let mut ws = Box::new(plan::workspace());
    assert_eq!(
        regret(&w, Vec4::X, Vec4::Y, 100, &mut ws[..]),
        Err(Error::StartOutOfRange { cell: 100 })
    );
    assert_eq!(
        regret(&w, Vec4::X, Vec4::Y, 0, &mut ws[..199]),
        Err(Error::BufferTooSmall {
            buffer: "ws",
            needed: 200,
            got: 199
        })
    );
    assert_eq!(
        regret(&w, Vec4::X, Vec4::splat(f32::NAN), 0, &mut ws[..]),
        Err(Error::NotFinite)
    );
    assert_eq!(
        regret(&w, Vec4::splat(f32::INFINITY), Vec4::X, 0, &mut ws[..]),
        Err(Error::NotFinite)
    );
    assert!(regret(&w, Vec4::X, Vec4::Y, 0, &mut ws[..200]).is_ok());
}

// ---------------------------------------------------------------- properties

/// A world from proptest parameters (colours from a seed).
fn prop_world(w: usize, h: usize, seed: u64, goal_frac: f64, horizon: usize) -> World {
    let mut c = vec![0u8; w * h];
    random_colours(seed, &mut c);
    let goal = ((w * h) as f64 * goal_frac) as usize % (w * h);
    World::new(&WorldConfig {
        width: w,
        height: h,
        colours: &c,
        goal,
        eps: 0.1,
        horizon,
        goal_reward: 0.0,
    })
    .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn random_valid_trajectories_pass_check_and_single_mutations_give_the_right_error(
        w in 1usize..=16, h in 1usize..=16, seed in any::<u64>(), goal_frac in 0.0f64..1.0,
        horizon in 1usize..=64, start_frac in 0.0f64..1.0, walk_seed in any::<u64>(),
        pick in any::<u64>(), mutation in 0u8..5,
    ) {
        let world = prop_world(w, h, seed, goal_frac, horizon);
        let cells = world.cells();
        let mut rng = SplitMix64::new(walk_seed);
        let start = ((cells as f64 * start_frac) as usize).min(cells - 1);
        let tr = random_walk(&world, start, horizon, &mut rng);
        prop_assert_eq!(world.check(&tr), Ok(()));
        let (mut states, mut actions) = (tr.states().to_vec(), tr.actions().to_vec());
        let l = tr.len();
        match mutation {
            0 => {
                // A cell beyond the grid at some position.
                let i = pick as usize % (l + 1);
                states[i] = (cells + (pick as usize >> 8) % 1000) as u16;
                let t = Trajectory::new(&states, &actions).unwrap();
                prop_assert_eq!(world.check(&t), Err(Error::CellOutOfRange { index: i, cell: states[i] as usize }));
            }
            1 if l > 0 => {
                let i = pick as usize % l;
                actions[i] = 4 + (pick >> 8) as u8 % 200;
                let t = Trajectory::new(&states, &actions).unwrap();
                prop_assert_eq!(world.check(&t), Err(Error::ActionOutOfRange { step: i, action: actions[i] }));
            }
            2 if l > 0 => {
                // Replace s_{i+1} by a cell that no move of s_i reaches.
                let i = pick as usize % l;
                let from = states[i] as usize;
                let far: Vec<usize> = (0..cells).filter(|c| !world.moves(from).contains(c)).collect();
                if !far.is_empty() {
                    let to = far[(pick >> 8) as usize % far.len()];
                    states[i + 1] = to as u16;
                    let t = Trajectory::new(&states, &actions).unwrap();
                    prop_assert_eq!(
                        world.check(&t),
                        Err(Error::ImpossibleTransition { step: i, from, action: actions[i], to })
                    );
                }
            }
            3 if *states.last().unwrap() as usize == world.goal() => {
                // Any step out of the goal.
                states.push(world.moves(world.goal())[0] as u16);
                actions.push((pick % 4) as u8);
                let t = Trajectory::new(&states, &actions).unwrap();
                let want = if l + 1 > horizon {
                    Error::TrajectoryTooLong { transitions: l + 1, horizon }
                } else {
                    Error::StepAfterGoal { step: l }
                };
                prop_assert_eq!(world.check(&t), Err(want));
            }
            4 if l == horizon && horizon < MAX_HORIZON => {
                // One step more than the horizon (even a possible one).
                let last = *states.last().unwrap() as usize;
                states.push(world.moves(last)[0] as u16);
                actions.push(0);
                let t = Trajectory::new(&states, &actions).unwrap();
                prop_assert_eq!(world.check(&t), Err(Error::TrajectoryTooLong { transitions: horizon + 1, horizon }));
            }
            _ => {}
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn posterior_stays_normalised_under_random_comparisons_estops_and_choices(
        seed in any::<u64>(), n in 1usize..300, steps in 1usize..40,
    ) {
        let (w, _) = paper(seed % 5);
        let mut thetas = vec![Vec4::ZERO; n];
        super_fibonacci(&mut thetas);
        let mut logw = vec![0.0f32; n];
        let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
        let mut rng = SplitMix64::new(seed);
        for _ in 0..steps {
            let beta = log_uniform_beta(&mut rng);
            let a = random_walk(&w, rng.next_u32() as usize % 100, 25, &mut rng);
            let b = random_walk(&w, rng.next_u32() as usize % 100, 25, &mut rng);
            match rng.next_u32() % 3 {
                0 => {
                    let preferred = if rng.next_u32() & 1 == 0 { Preference::A } else { Preference::B };
                    post.update(&w, beta, &Observation::Comparison { a: &a, b: &b, preferred }, &mut []).unwrap();
                }
                1 => {
                    let stop = rng.next_u32() as usize % (a.len() + 1);
                    post.update(&w, beta, &Observation::EStop { traj: &a, stop }, &mut []).unwrap();
                }
                _ => {
                    let options = [w.features(&a, 1.0), w.features(&b, 1.0), Features::ZERO];
                    let chosen = rng.next_u32() as usize % 3;
                    post.update(&w, beta, &Observation::Choice { options: &options, chosen }, &mut []).unwrap();
                }
            }
            let lw = post.log_weights();
            prop_assert!(lw.iter().all(|x| x.is_finite()));
            let sum: f64 = lw.iter().map(|&x| f64::from(x).exp()).sum();
            prop_assert!((sum - 1.0).abs() <= 1e-4, "sum {}", sum);
        }
    }
}

#[test]
fn normalisation_stays_exact_when_every_log_likelihood_is_large() {
    // A batch of demonstrations at beta = 1000 or a marginal likelihood of §7c
    // easily puts every hypothesis below -1e4; the weights must still sum to 1
    // (subtracting max + ln(sum) in one step would round ln(sum) to the ulp of max).
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    for offset in [-1e3f32, -2e4, -1e5, -3e6] {
        let mut logw = vec![0.0f32; 1000];
        let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
        let ll: Vec<f32> = (0..1000).map(|i| offset - 0.01 * i as f32).collect();
        post.add_log_likelihoods(&ll).unwrap();
        assert_normalised(post.log_weights(), &format!("offset {offset}"));
    }
    // Eight long demonstrations in one update at beta = 1000.
    let (w, _) = paper(6);
    let mut rng = SplitMix64::new(77);
    let demos: Vec<Trajectory> = (0..8)
        .map(|_| random_walk(&w, rng.next_u32() as usize % 99, 25, &mut rng))
        .collect();
    let mut logw = vec![0.0f32; 1000];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    post.update(
        &w,
        1000.0,
        &Observation::Demonstrations(&demos),
        &mut ws[..],
    )
    .unwrap();
    let top = post
        .log_weights()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    assert!(top > -1e-3, "the MAP weight is about 1 here: {top}");
    assert_normalised(post.log_weights(), "eight demonstrations at beta 1000");
}

#[test]
fn finite_inputs_whose_scaled_returns_would_overflow_are_rejected_and_change_nothing() {
    // Every input below is finite, yet beta * return (or T ln 4 / beta) would
    // overflow f32 inside the likelihood and give NaN or all -inf weights.
    let (w, _) = paper(1);
    let mut thetas = vec![Vec4::ZERO; 64];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 64];
    let mut post = trained(&w, &thetas, &mut logw);
    let before = bits(&post);
    let mut ws = Box::new(plan::workspace());
    let d = [Trajectory::new(&[0, 1, 11, 21], &[3, 1, 1]).unwrap()];
    let big = [
        Features {
            phi: Vec4::splat(1e36),
            goal: 0.0,
        },
        Features {
            phi: Vec4::new(1e36, 0.0, 0.0, 0.0),
            goal: 0.0,
        },
    ];
    let cases: [(&str, f32, Observation<'_>, Error); 5] = [
        (
            "demonstration at beta 1e38",
            1e38,
            Observation::Demonstrations(&d),
            Error::NotFinite,
        ),
        (
            "demonstration at beta 1e-38",
            1e-38,
            Observation::Demonstrations(&d),
            Error::Beta,
        ),
        (
            "comparison at beta 1e38",
            1e38,
            Observation::Comparison {
                a: &d[0],
                b: &d[0].prefix(1),
                preferred: Preference::B,
            },
            Error::NotFinite,
        ),
        (
            "e-stop at beta 3e38",
            3e38,
            Observation::EStop {
                traj: &d[0],
                stop: 1,
            },
            Error::NotFinite,
        ),
        (
            "choice of features 1e36 at beta 1000",
            1000.0,
            Observation::Choice {
                options: &big,
                chosen: 1,
            },
            Error::NotFinite,
        ),
    ];
    for (what, beta, obs, err) in &cases {
        assert_eq!(
            post.update(&w, *beta, obs, &mut ws[..]),
            Err(*err),
            "{what}"
        );
        assert_eq!(bits(&post), before, "{what}: the log-weights changed");
    }
    // Huge but harmless: beta 1e20 on a comparison stays finite and normalised.
    let obs = Observation::Comparison {
        a: &d[0],
        b: &d[0].prefix(1),
        preferred: Preference::B,
    };
    post.update(&w, 1e20, &obs, &mut ws[..]).unwrap();
    assert_normalised(post.log_weights(), "beta 1e20");
    // A hypothesis space of huge rewards is refused at the same bound.
    let huge = [Vec4::splat(1e38); 3];
    let mut lw = [0.0f32; 3];
    let mut p = Posterior::uniform(&huge, &mut lw).unwrap();
    assert_eq!(
        p.update(
            &w,
            1.0,
            &Observation::EStop {
                traj: &d[0],
                stop: 1
            },
            &mut ws[..]
        ),
        Err(Error::NotFinite)
    );
    assert_normalised(p.log_weights(), "huge hypotheses");
}
