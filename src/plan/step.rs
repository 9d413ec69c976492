//! What a visitor of a backward pass sees at one time step: values, Q-values
//! and log-policies per lane.

use super::backup::{max_and_log_sum_exp, q_values};
use super::{Bias, LaneParams, PlanSpec, ZERO};
use crate::math::{self, load, per_lane, store, Lanes, LANES};
use crate::world::{World, ACTIONS};
use glam::Vec4;

/// What a visitor sees at time `t` of a backward pass.
pub struct StepView<'a> {
    pub(super) world: &'a World,
    pub(super) params: &'a LaneParams,
    pub(super) spec: &'a PlanSpec,
    pub(super) value_next: &'a [Lanes],
    pub(super) backup: &'a [Lanes],
    pub(super) goal_backup: Lanes,
}

impl StepView<'_> {
    /// `V_{t+1}(cell)` per lane.
    pub fn next_value(&self, cell: usize) -> Lanes {
        self.value_next.get(cell).copied().unwrap_or(ZERO)
    }

    /// `Q_t(cell, a)` per lane for the four actions.
    #[inline]
    pub fn q(&self, cell: usize) -> [Lanes; ACTIONS] {
        q_values(self.world, self.spec, self.backup, &self.goal_backup, cell)
    }

    /// `log pi_t(a | cell)` per lane for one action: MODEL.md §4's
    /// `beta (Q_a - max Q) - ln sum_b exp(beta (Q_b - max Q))`, with
    /// `Q_b - Q_c = c1 (Y(m_b) - Y(m_c))` (the shared `c2 sum Y` term cancels
    /// exactly, so it is not formed and its rounding does not enter); at
    /// most 0, and 0 exactly for the best action when the others are far
    /// below (for any `eps` in `[0, 1]`). Optimism and the goal take
    /// [`StepView::log_policy`].
    #[inline]
    pub fn log_policy_action(&self, cell: usize, a: usize) -> Lanes {
        if matches!(self.spec.bias, Bias::Optimism(_)) || cell == self.world.goal() {
            return self.log_policy(cell).get(a).copied().unwrap_or(ZERO);
        }
        let y = self
            .world
            .moves(cell)
            .map(|n| load(self.backup.get(n).unwrap_or(&ZERO)));
        let eps = self.world.eps();
        let c1 = 1.0 - eps - eps / 3.0;
        let bc1 = load(&per_lane!(l => self.params.beta[l] * c1));
        // The shift is the move of largest beta c1 Y: the largest Y, or for
        // eps > 3/4 (c1 < 0: the intended move is the least likely) the
        // smallest, so that every beta c1 (Y_b - top) is at most 0.
        let top_of = |u: Vec4, v: Vec4| if c1 >= 0.0 { u.max(v) } else { u.min(v) };
        let top = math::map2(
            &math::map2(&y[0], &y[1], top_of),
            &math::map2(&y[2], &y[3], top_of),
            top_of,
        );
        let x = y.map(|yb| math::map2(&math::map2(&yb, &top, |u, v| u - v), &bc1, |d, k| d * k));
        let e = x.map(|xb| math::map1(&xb, math::exp4));
        let sum = math::map2(
            &math::map2(&e[0], &e[1], |u, v| u + v),
            &math::map2(&e[2], &e[3], |u, v| u + v),
            |u, v| u + v,
        );
        let lse = math::map1(&sum, math::ln4);
        let xa = x.get(a).copied().unwrap_or(x[0]);
        let mut out = ZERO;
        store(&mut out, &math::map2(&xa, &lse, |u, v| u - v));
        out
    }

    /// `log pi_t(a | cell)` per lane for the four actions.
    #[inline]
    pub fn log_policy(&self, cell: usize) -> [Lanes; ACTIONS] {
        let q = self.q(cell);
        let (m, lse) = max_and_log_sum_exp(&q, &self.params.beta);
        let mut out = [[0.0; LANES]; ACTIONS];
        for (o, qa) in out.iter_mut().zip(&q) {
            for l in 0..LANES {
                o[l] = self.params.beta[l] * (qa[l] - m[l]) - lse[l];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{soft_backward_portable, workspace};
    use crate::world::WorldConfig;

    #[test]
    fn one_action_log_policy_matches_the_four_action_one_and_never_exceeds_zero() {
        // log_policy_action forms beta c1 (Y_b - max Y) without the shared
        // c2 sum; log_policy forms beta (Q_b - max Q) with it. The same
        // quantity: equal to beta times the f32 rounding of Q (|Q| < 32:
        // 4e-6 per unit of beta), and the one-action form is never above 0:
        // for every eps, including eps > 3/4, where c1 < 0 and the intended
        // move is the least likely one.
        let mut colours = [0u8; 100];
        crate::world::random_colours(4, &mut colours);
        let thetas: [Vec4; 8] =
            core::array::from_fn(|i| Vec4::new(0.6, -0.3 * i as f32, 0.4, -0.7).normalize());
        let mut ws = std::boxed::Box::new(workspace());
        let worlds = [0.1f32, 0.0, 0.75, 0.9, 1.0].map(|eps| {
            World::new(&WorldConfig {
                width: 10,
                height: 10,
                colours: &colours,
                goal: 99,
                eps,
                horizon: 25,
                goal_reward: 0.0,
            })
            .unwrap()
        });
        for (w, beta) in worlds
            .iter()
            .flat_map(|w| [0.001f32, 1.0, 30.0, 1000.0].map(|b| (w, b)))
        {
            let eps = w.eps();
            let params = LaneParams::new(&thetas, &[beta]).unwrap();
            soft_backward_portable(w, &params, &PlanSpec::UNBIASED, &mut ws[..], |_, v| {
                for cell in (0..w.cells()).filter(|&c| c != w.goal()) {
                    let four = v.log_policy(cell);
                    for (a, fa) in four.iter().enumerate() {
                        let one = v.log_policy_action(cell, a);
                        for l in 0..LANES {
                            assert!(one[l] <= 0.0, "eps {eps} beta {beta}: {}", one[l]);
                            let tol = 1e-5 * fa[l].abs().max(1.0) + 4e-6 * beta;
                            assert!(
                                (one[l] - fa[l]).abs() <= tol,
                                "eps {eps} beta {beta}: {} {}",
                                one[l],
                                fa[l]
                            );
                        }
                    }
                }
            })
            .unwrap();
        }
    }
}
