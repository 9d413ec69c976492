//! One cell's Bellman backup per lane: the backed-up landing value (with the
//! extremal bias), Q-values from the four moves (with optimism), and the
//! soft maximum over actions.

use super::{Bias, PlanSpec, ZERO};
use crate::math::{self, load, store, Lanes, LANES};
use crate::world::{World, ACTIONS};

/// Max over the actions, and `ln sum_a exp(beta (q_a - max))`, per lane.
#[inline(always)]
pub(super) fn max_and_log_sum_exp(q: &[Lanes; ACTIONS], beta: &Lanes) -> (Lanes, Lanes) {
    let mut m = q[0];
    for qa in &q[1..] {
        for l in 0..LANES {
            m[l] = math::fmax(m[l], qa[l]);
        }
    }
    let mut sum = [0.0; LANES];
    for qa in q {
        let mut x = [0.0; LANES];
        for l in 0..LANES {
            x[l] = beta[l] * (qa[l] - m[l]);
        }
        let e = math::exp_lanes(&x);
        for l in 0..LANES {
            sum[l] += e[l];
        }
    }
    (m, math::ln_lanes(&sum))
}

/// Q-values of one cell from the backed-up successor values.
#[inline(always)]
pub(super) fn q_values(
    world: &World,
    spec: &PlanSpec,
    backup: &[Lanes],
    goal_backup: &Lanes,
    cell: usize,
) -> [Lanes; ACTIONS] {
    if cell == world.goal() {
        return [*goal_backup; ACTIONS];
    }
    let y = world
        .moves(cell)
        .map(|n| backup.get(n).copied().unwrap_or(ZERO));
    q_from_moves(world, spec, &y)
}

/// Q-values of a non-goal cell from the backed-up values `y[b]` of its four
/// move destinations (walls need no merging: the sum over moves is the same).
#[inline(always)]
pub(super) fn q_from_moves(
    world: &World,
    spec: &PlanSpec,
    y: &[Lanes; ACTIONS],
) -> [Lanes; ACTIONS] {
    let mut q = [[0.0; LANES]; ACTIONS];
    match spec.bias {
        Bias::Optimism(tau) => q = optimism_q(world, tau, y),
        Bias::None | Bias::Extremal(_) => {
            let eps = world.eps();
            let c2 = eps / 3.0;
            let c1 = 1.0 - eps - c2;
            let mut sum = [0.0; LANES];
            for yb in y {
                for l in 0..LANES {
                    sum[l] += yb[l];
                }
            }
            for (qa, ya) in q.iter_mut().zip(y) {
                for l in 0..LANES {
                    qa[l] = c1 * ya[l] + c2 * sum[l];
                }
            }
        }
    }
    q
}

/// Q-values under optimism / pessimism `tau` (§8): the rarely used branch of
/// [`q_from_moves`], kept out of line so that its arrays do not enlarge the
/// stack frame of every backward pass.
#[inline(never)]
fn optimism_q(world: &World, tau: f32, y: &[Lanes; ACTIONS]) -> [Lanes; ACTIONS] {
    let mut q = [[0.0; LANES]; ACTIONS];
    // Tilted probabilities p_ab * exp(tau * y_b), normalised per action
    // over the destinations it can reach (p_ab > 0): the largest of those
    // has weight exactly 1, so the denominator is at least its probability
    // and never 0 / 0 (a shift by the maximum over every destination let
    // the reachable ones underflow when eps = 0). When every move has a
    // positive probability (0 < eps < 1, and eps / 3 not rounded to 0) every
    // destination is reachable and this is the global shift.
    let t: [Lanes; ACTIONS] = y.map(|yb| yb.map(|v| tau * v));
    if world.every_move_possible() {
        // Every destination reachable by every action: one shift, four weights.
        let mut mx = [f32::NEG_INFINITY; LANES];
        for tb in &t {
            for l in 0..LANES {
                mx[l] = math::fmax(mx[l], tb[l]);
            }
        }
        let w: [Lanes; ACTIONS] =
            t.map(|tb| exp_lanes_exact(&core::array::from_fn(|l| tb[l] - mx[l])));
        for (a, qa) in q.iter_mut().enumerate() {
            let mut num = [0.0; LANES];
            let mut den = [0.0; LANES];
            for (b, (wb, yb)) in w.iter().zip(y).enumerate() {
                let p = world.move_prob(a, b);
                for l in 0..LANES {
                    num[l] += p * wb[l] * yb[l];
                    den[l] += p * wb[l];
                }
            }
            for l in 0..LANES {
                qa[l] = num[l] / den[l];
            }
        }
        return q;
    }
    for (a, qa) in q.iter_mut().enumerate() {
        let mut mx = [f32::NEG_INFINITY; LANES];
        for (b, tb) in t.iter().enumerate() {
            if world.move_prob(a, b) > 0.0 {
                for l in 0..LANES {
                    mx[l] = math::fmax(mx[l], tb[l]);
                }
            }
        }
        let mut num = [0.0; LANES];
        let mut den = [0.0; LANES];
        for (b, (tb, yb)) in t.iter().zip(y).enumerate() {
            let p = world.move_prob(a, b);
            if p > 0.0 {
                let mut x = [0.0; LANES];
                for l in 0..LANES {
                    x[l] = tb[l] - mx[l];
                }
                let wb = exp_lanes_exact(&x);
                for l in 0..LANES {
                    num[l] += p * wb[l] * yb[l];
                    den[l] += p * wb[l];
                }
            }
        }
        for l in 0..LANES {
            qa[l] = num[l] / den[l];
        }
    }
    q
}

/// Lane-wise libm `exp`, for the rarely used optimism path.
fn exp_lanes_exact(x: &Lanes) -> Lanes {
    x.map(math::exp)
}

#[inline(always)]
pub(super) fn backup_value(spec: &PlanSpec, r: &Lanes, v: &Lanes, gamma: f32) -> Lanes {
    let mut y = [0.0; LANES];
    match spec.bias {
        Bias::Extremal(alpha) => {
            for l in 0..LANES {
                y[l] = math::fmax(r[l], (1.0 - alpha) * r[l] + alpha * gamma * v[l]);
            }
        }
        Bias::None | Bias::Optimism(_) => {
            store(
                &mut y,
                &math::map2(&load(r), &load(v), |r, v| r + gamma * v),
            );
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::tests::{line_config, line_world};
    use crate::plan::{soft_value_table, value_table_len, workspace, Agent};
    use crate::world::WorldConfig;
    use glam::Vec4;

    #[test]
    fn optimism_without_transition_noise_plans_as_the_unbiased_agent() {
        // eps = 0: each action has one destination, so the tilted dynamics are
        // the plain ones for any tau and the values must be the unbiased ones.
        // (A tilt normalised over all destinations used to give 0 / 0 here once
        // tau * (y_max - y_a) underflowed the reachable weight.)
        let w = line_world();
        let theta = Vec4::new(1.0, -1.0, 0.0, 0.0);
        let mut ws = workspace();
        assert_eq!(value_table_len(&w), 9);
        let mut plain = [0.0f32; 9];
        let agent = Agent::new(theta, 2.0);
        soft_value_table(&w, &agent, &mut ws, &mut plain).unwrap();
        for tau in [1.0f32, 50.0, 200.0, -200.0] {
            let spec = PlanSpec::new(1.0, Bias::Optimism(tau)).unwrap();
            let tilted_agent = Agent { spec, ..agent };
            let mut tilted = [0.0f32; 9];
            soft_value_table(&w, &tilted_agent, &mut ws, &mut tilted).unwrap();
            for (a, b) in tilted.iter().zip(&plain) {
                assert!(a.is_finite(), "tau {tau}: {a}");
                assert!(
                    (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                    "tau {tau}: {a} vs {b}"
                );
            }
        }
    }

    /// Optimism where some moves have probability 0 but eps > 0: eps = 1 (the
    /// intended move never happens) and an eps whose third rounds to 0. The
    /// tilt must normalise over the reachable destinations only (it once
    /// divided 0 by 0 there); checked against MODEL.md §8 in f64.
    #[test]
    fn optimism_with_impossible_moves_matches_an_f64_recursion() {
        let theta = Vec4::new(-10.0, 10.0, 0.0, 0.0);
        let (beta, tau) = (1.0f64, 10.0f64);
        for eps in [1.0f32, 1e-45] {
            let w = World::new(&WorldConfig {
                eps,
                ..line_config()
            })
            .unwrap();
            let spec = PlanSpec::new(1.0, Bias::Optimism(tau as f32)).unwrap();
            let agent = Agent {
                spec,
                ..Agent::new(theta, beta as f32)
            };
            let mut ws = workspace();
            let mut table = [0.0f32; 9];
            soft_value_table(&w, &agent, &mut ws, &mut table).unwrap();
            // V_T = 0; V_t(goal) = V_{t+1}(goal) + ln 4 / beta; elsewhere the
            // tilted Q of each action over its destinations of positive
            // probability, then the soft maximum.
            let mut v = [[0.0f64; 3]; 3];
            for t in (0..2).rev() {
                for s in 0..3 {
                    if s == 2 {
                        v[t][s] = v[t + 1][s] + 4f64.ln() / beta;
                        continue;
                    }
                    let y = w.moves(s).map(|n| {
                        let r = if n == 2 {
                            0.0
                        } else {
                            f64::from(theta[w.colour(n)])
                        };
                        r + v[t + 1][n]
                    });
                    let q: [f64; 4] = core::array::from_fn(|a| {
                        let (mut num, mut den) = (0.0, 0.0);
                        for (b, &yb) in y.iter().enumerate() {
                            let p = f64::from(w.move_prob(a, b));
                            if p > 0.0 {
                                let e = (tau * (yb - 20.0)).exp();
                                num += p * e * yb;
                                den += p * e;
                            }
                        }
                        num / den
                    });
                    v[t][s] = q.iter().map(|qa| (beta * qa).exp()).sum::<f64>().ln() / beta;
                }
            }
            for t in 0..2 {
                for s in 0..3 {
                    let got = table[t * 3 + s];
                    assert!(got.is_finite(), "eps {eps} V_{t}({s}) = {got}");
                    let want = v[t][s];
                    assert!(
                        (f64::from(got) - want).abs() <= 1e-4 * want.abs().max(1.0),
                        "eps {eps} V_{t}({s}): {got} vs {want}"
                    );
                }
            }
        }
    }
}
