//! Soft value iteration backwards for one block of lanes (MODEL.md §4): the
//! pass, its run-time AVX2 dispatch and its form restricted to rows.

use super::backup::{backup_value, max_and_log_sum_exp, q_from_moves};
use super::rows::{segments, RowSpans};
use super::stencil::{local_rows_called, stencil_rows, Factored, LocalShift};
use super::{workspace_len, Bias, LaneParams, PlanSpec, StepView, ZERO};
use crate::error::Error;
use crate::math::{per_lane, KernelBlock, Lanes, Quads, LANES};
use crate::world::{World, ACTIONS, COLOURS, MAX_CELLS};

/// Largest `|beta c1 Y|` whose exponential is used unshifted.
const EXP_SAFE: f32 = 80.0;

/// Largest spread of `beta * c1 * Y` over the cells for which the factored
/// update is used: every `E = exp(z - shift)` is then at least `exp(-80) =
/// 1.8e-35`, a normal f32 (full precision; denormals start below 1.2e-38),
/// inside the `[-87, 88]` that [`Block::exp_in_range`](crate::math::Block::exp_in_range) serves.
const FACTORED_SPREAD: f32 = 80.0;

/// Run soft value iteration backwards from `V_T = 0` for one block of lanes,
/// calling `visit(t, view)` at every `t = T-1 .. 0`. On return the first `S`
/// lanes of `ws` hold `V_0`. `ws` holds [`workspace_len`] lanes.
///
/// Without optimism, `Q_t(s, a) = c1 Y(m_a) + c2 sum_b Y(m_b)` with
/// `c1 = 1 - 4 eps / 3`, `c2 = eps / 3`, where `m_b` is the cell that move `b`
/// reaches and `Y(n)` the backed-up value of landing on `n`. Then
/// `sum_a exp(beta Q_a) = exp(beta c2 sum_b Y(m_b)) * sum_a exp(beta c1 Y(m_a))`,
/// so one exponential per cell (not four per cell) and one logarithm per cell
/// give `V_t`. This factored form is used while `beta c1 Y` spans less than
/// `FACTORED_SPREAD` over the grid in every lane (no underflow); otherwise
/// each cell shifts by its own best move (three exponentials
/// per cell, none when the other moves are far below the best). Optimism
/// takes the max-subtracted log-sum-exp over the four actions' Q-values.
///
/// With the `std` feature on x86_64, the pass runs on one 256-bit AVX register
/// per block when the CPU has AVX2 (checked at run time); the results are the
/// same bit for bit, since every operation is element-wise and nothing is
/// fused or reordered.
pub fn soft_backward<F>(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    ws: &mut [Lanes],
    visit: F,
) -> Result<(), Error>
where
    F: FnMut(usize, &StepView<'_>),
{
    soft_backward_rows(world, params, spec, ws, &RowSpans::full(world), visit)
}

/// [`soft_backward`] restricted to rows (see [`backward_rows`]), with the
/// same run-time dispatch.
pub(crate) fn soft_backward_rows<F>(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    ws: &mut [Lanes],
    rows: &RowSpans,
    visit: F,
) -> Result<(), Error>
where
    F: FnMut(usize, &StepView<'_>),
{
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    {
        if simd::has_avx2() {
            return simd::soft_backward_avx2(world, params, spec, ws, rows, visit);
        }
    }
    backward_rows(world, params, spec, ws, rows, visit)
}

/// The run-time selected copy of the backward pass for AVX2: a block of
/// [`LANES`] = 8 lanes fills one 256-bit register, so an AVX-512 copy would run
/// the same instructions (it would pay with 16 lanes per block).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod simd {
    use super::*;
    use crate::math::avx::Avx;

    /// Whether the CPU runs AVX2 (cached by std).
    pub(super) fn has_avx2() -> bool {
        std::is_x86_feature_detected!("avx2")
    }

    #[target_feature(enable = "avx2")]
    fn avx2<F>(
        world: &World,
        params: &LaneParams,
        spec: &PlanSpec,
        ws: &mut [Lanes],
        rows: &RowSpans,
        visit: F,
    ) -> Result<(), Error>
    where
        F: FnMut(usize, &StepView<'_>),
    {
        backward_rows_in::<Avx, F>(world, params, spec, ws, rows, visit)
    }

    /// The AVX2 copy; the caller has checked [`has_avx2`].
    #[allow(unsafe_code)]
    pub(super) fn soft_backward_avx2<F>(
        world: &World,
        params: &LaneParams,
        spec: &PlanSpec,
        ws: &mut [Lanes],
        rows: &RowSpans,
        visit: F,
    ) -> Result<(), Error>
    where
        F: FnMut(usize, &StepView<'_>),
    {
        debug_assert!(has_avx2());
        // SAFETY: only called after `has_avx2()` returned true.
        unsafe { avx2(world, params, spec, ws, rows, visit) }
    }
}

/// [`soft_backward`] for the target's default features, with no run-time
/// dispatch: what a C host or a firmware gets.
#[doc(hidden)]
#[inline(always)]
pub fn soft_backward_portable<F>(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    ws: &mut [Lanes],
    visit: F,
) -> Result<(), Error>
where
    F: FnMut(usize, &StepView<'_>),
{
    backward_rows(world, params, spec, ws, &RowSpans::full(world), visit)
}

/// [`soft_backward_portable`] computing `V_t` only on the rows `rows` names:
/// elsewhere the values, and the log-policies the visitor could read, are
/// stale. For visitors that read only the cells `rows` was built from.
#[inline(always)]
pub(crate) fn backward_rows<F>(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    ws: &mut [Lanes],
    rows: &RowSpans,
    visit: F,
) -> Result<(), Error>
where
    F: FnMut(usize, &StepView<'_>),
{
    backward_rows_in::<Quads, F>(world, params, spec, ws, rows, visit)
}

/// The backward pass with its hot loops on the SIMD block type `B` (see
/// [`math::Block`](crate::math::Block)): the same bits for every `B`.
#[inline(always)]
fn backward_rows_in<B: KernelBlock, F>(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    ws: &mut [Lanes],
    rows: &RowSpans,
    mut visit: F,
) -> Result<(), Error>
where
    F: FnMut(usize, &StepView<'_>),
{
    let s = world.cells();
    let needed = workspace_len(world);
    if ws.len() < needed {
        return Err(Error::BufferTooSmall {
            buffer: "ws",
            needed,
            got: ws.len(),
        });
    }
    let too_small = Error::BufferTooSmall {
        buffer: "ws",
        needed,
        got: ws.len(),
    };
    // Checked splits: `3 * S` lanes were checked above, but the optimiser
    // need not see that, and must not keep a panic path.
    let Some((value, rest)) = ws.split_at_mut_checked(s) else {
        return Err(too_small);
    };
    let Some((backup, rest)) = rest.split_at_mut_checked(s) else {
        return Err(too_small);
    };
    let Some(expo) = rest.get_mut(..s) else {
        return Err(too_small);
    };
    value.fill(ZERO);
    let goal = world.goal();
    let gamma = spec.gamma;
    let goal_reward = world.goal_reward();
    // The move table (2 KiB, a division per cell to build) only for the
    // optimism update, which most passes never reach.
    let mut moves: Option<[[u16; ACTIONS]; MAX_CELLS]> = None;
    let colours = world.colours();
    let eps = world.eps();
    let c2 = eps / 3.0;
    let c1 = 1.0 - eps - c2;
    let factorable = !matches!(spec.bias, Bias::Optimism(_));
    let unbiased = matches!(spec.bias, Bias::None);
    let beta_c1: Lanes = per_lane!(l => params.beta[l] * c1);
    let bc1 = B::load(&beta_c1);
    let gamma_b = B::splat(gamma);
    // Landing rewards: one of the four colours' weights, or R_goal (index 4).
    let mut reward_lanes = [[goal_reward; LANES]; COLOURS + 1];
    reward_lanes[..COLOURS].copy_from_slice(&params.theta);
    // Padded to eight so that `k & 7` indexes it without a check.
    let mut rewards = [B::splat(0.0); 8];
    for (r, l) in rewards.iter_mut().zip(&reward_lanes) {
        *r = B::load(l);
    }
    let mut reward_of = [0u8; MAX_CELLS];
    for (k, &c) in reward_of.iter_mut().zip(colours) {
        *k = c & 3;
    }
    if let Some(k) = reward_of.get_mut(goal) {
        *k = COLOURS as u8;
    }
    let reward_of = reward_of.get(..s).unwrap_or_default();
    let ln4: Lanes = per_lane!(l => params.inv_beta[l] * core::f32::consts::LN_2 * 2.0);
    let w = world.width().max(1);
    let h = s / w;
    // Whether exp(z) is taken in the backup loop: it is, unless the previous
    // step needed a shift or the per-cell shift (then it would be wasted, and
    // z itself is kept). Either way the same values result.
    let mut fuse = factorable;
    for t in (0..world.horizon()).rev() {
        // Cells where V_{t+1} is known (`next`) and where V_t is wanted (`cur`).
        let next = rows.at(t + 1);
        let cur = rows.at(t);
        // Y(n) = what landing on n is worth from a non-goal cell, z = beta c1 Y
        // with its range per lane. Without optimism, E = exp(z) (or, when the
        // last step was not factored unshifted, z) goes into `expo` in the
        // same loop; below, E is recomputed when z must be shifted first, and
        // z taken again when a factored step is followed by a wide one.
        let mut z_max = B::splat(f32::NEG_INFINITY);
        let mut z_min = B::splat(f32::INFINITY);
        for (_, x0, x1, base) in segments(next, w, h) {
            let (lo, hi) = (base + x0, (base + x1).min(s));
            let bk = backup.get_mut(lo..hi).unwrap_or_default();
            let ex = expo.get_mut(lo..hi).unwrap_or_default();
            let va = value.get(lo..hi).unwrap_or_default();
            let kinds = reward_of.get(lo..hi).unwrap_or_default();
            let cells = bk.iter_mut().zip(ex.iter_mut()).zip(va).zip(kinds);
            if unbiased && fuse {
                for (((yn, en), vn), &k) in cells {
                    let y = rewards[usize::from(k & 7)].add(gamma_b.mul(B::load(vn)));
                    y.store(yn);
                    let z = bc1.mul(y);
                    z_max = z_max.max(z);
                    z_min = z_min.min(z);
                    // Lanes out of range are recomputed with a shift below.
                    z.exp_in_range().store(en);
                }
            } else if unbiased {
                for (((yn, en), vn), &k) in cells {
                    let y = rewards[usize::from(k & 7)].add(gamma_b.mul(B::load(vn)));
                    y.store(yn);
                    let z = bc1.mul(y);
                    z_max = z_max.max(z);
                    z_min = z_min.min(z);
                    // Kept for the local-shift update (a shifted factored
                    // update recomputes E from `backup`).
                    z.store(en);
                }
            } else {
                for (((yn, en), vn), &k) in cells {
                    let r = reward_lanes.get(usize::from(k)).unwrap_or(&ZERO);
                    *yn = backup_value(spec, r, vn, gamma);
                    let z = bc1.mul(B::load(yn));
                    z_max = z_max.max(z);
                    z_min = z_min.min(z);
                    if fuse {
                        // Lanes out of range are recomputed with a shift below.
                        z.exp_in_range().store(en);
                    } else {
                        z.store(en);
                    }
                }
            }
        }
        let (mut zmax, mut zmin) = (ZERO, ZERO);
        z_max.store(&mut zmax);
        z_min.store(&mut zmin);
        let vg = value.get(goal).copied().unwrap_or(ZERO);
        let goal_backup = backup_value(spec, &ZERO, &vg, gamma);
        visit(
            t,
            &StepView {
                world,
                params,
                spec,
                value_next: value,
                backup,
                goal_backup,
            },
        );
        let range = zmax.iter().zip(&zmin);
        let spread_ok = range.clone().all(|(hi, lo)| hi - lo <= FACTORED_SPREAD);
        // Shift z only when exp(z) could leave the normal f32 range.
        let needs_shift = { range }.any(|(&hi, &lo)| hi > EXP_SAFE || lo < -EXP_SAFE);
        let fused = fuse;
        fuse = factorable && spread_ok && !needs_shift;
        if segments(cur, w, h).next().is_none() {
            continue;
        }
        if factorable {
            let (inv_beta, c2) = (B::load(&params.inv_beta), B::splat(c2));
            if spread_ok {
                let shift = if needs_shift { zmax } else { ZERO };
                let shift = B::load(&shift);
                if needs_shift || !fused {
                    for (_, x0, x1, base) in segments(next, w, h) {
                        let (lo, hi) = (base + x0, (base + x1).min(s));
                        let ex = expo.get_mut(lo..hi).unwrap_or_default();
                        for (e, y) in ex.iter_mut().zip(backup.get(lo..hi).unwrap_or_default()) {
                            // z - shift lies in [-80, 0], or z in [-80, 80].
                            bc1.mul(B::load(y)).sub(shift).exp_in_range().store(e);
                        }
                    }
                }
                let rule = Factored {
                    shift,
                    inv_beta,
                    c2,
                };
                stencil_rows::<B, _>((w, h), expo, backup, value, cur, rule);
            } else {
                if fused {
                    // `expo` holds E: take z again.
                    for (_, x0, x1, base) in segments(next, w, h) {
                        let (lo, hi) = (base + x0, (base + x1).min(s));
                        let ex = expo.get_mut(lo..hi).unwrap_or_default();
                        for (e, y) in ex.iter_mut().zip(backup.get(lo..hi).unwrap_or_default()) {
                            bc1.mul(B::load(y)).store(e);
                        }
                    }
                }
                if B::OUT_OF_LINE {
                    let inv_beta = params.inv_beta;
                    local_rows_called((w, h), expo, backup, value, cur, (inv_beta, eps));
                } else {
                    let rule = LocalShift { inv_beta, c2 };
                    stencil_rows::<B, _>((w, h), expo, backup, value, cur, rule);
                }
            }
            if let Some(v) = value
                .get_mut(goal)
                .filter(|_| rows.contains(t, world, goal))
            {
                // Four equal actions: V = Q + ln(4) / beta.
                *v = per_lane!(l => goal_backup[l] + ln4[l]);
            }
        } else {
            for (_, x0, x1, base) in segments(cur, w, h) {
                let (lo, hi) = (base + x0, base + x1);
                let vals = value.get_mut(lo..hi).unwrap_or_default();
                let table = moves.get_or_insert_with(|| world.move_table());
                let cells = vals.iter_mut().zip(table.get(lo..hi).unwrap_or_default());
                for (i, (v, m)) in cells.enumerate() {
                    let cell = lo + i;
                    let q = if cell == goal {
                        [goal_backup; ACTIONS]
                    } else {
                        let y = m.map(|n| backup.get(n as usize).copied().unwrap_or(ZERO));
                        q_from_moves(world, spec, &y)
                    };
                    let (mx, lse) = max_and_log_sum_exp(&q, &params.beta);
                    *v = per_lane!(l => mx[l] + params.inv_beta[l] * lse[l]);
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::tests::line_world;
    use crate::plan::{hard_backward, workspace, HardValues};
    use glam::Vec4;

    fn soft_values(world: &World, theta: Vec4, beta: f32) -> ([f32; 3], [[f32; 4]; 3]) {
        let params = LaneParams::new(&[theta], &[beta]).unwrap();
        let mut ws = workspace();
        let mut pi0 = [[0.0; 4]; 3];
        soft_backward(world, &params, &PlanSpec::UNBIASED, &mut ws, |t, view| {
            if t == 0 {
                for (c, p) in pi0.iter_mut().enumerate() {
                    let lp = view.log_policy(c);
                    for a in 0..4 {
                        p[a] = lp[a][0].exp();
                    }
                }
            }
        })
        .unwrap();
        ([ws[0][0], ws[1][0], ws[2][0]], pi0)
    }

    #[test]
    fn soft_values_on_a_3x1_line_match_a_hand_computation() {
        // No noise, beta = 1, theta = (1, -1, ..). From cell 0 the moves are
        // Up/Down/Left -> 0 (reward 1) and Right -> 1 (reward -1). From cell 1:
        // Up/Down -> 1 (-1), Left -> 0 (+1), Right -> goal (0).
        let w = line_world();
        let theta = Vec4::new(1.0, -1.0, 0.0, 0.0);
        let ln4 = 4f64.ln();
        // t = 1 (last step): V_2 = 0.
        let v1_0 = (3.0 * 1f64.exp() + (-1f64).exp()).ln();
        let v1_1 = (2.0 * (-1f64).exp() + 1f64.exp() + 1.0).ln();
        let v1_g = ln4;
        // t = 0.
        let v0_0 = (3.0 * (1.0 + v1_0).exp() + (-1.0 + v1_1).exp()).ln();
        let v0_1 = (2.0 * (-1.0 + v1_1).exp() + (1.0 + v1_0).exp() + v1_g.exp()).ln();
        let v0_g = v1_g + ln4;
        let (v, pi) = soft_values(&w, theta, 1.0);
        for (got, want) in v.iter().zip([v0_0, v0_1, v0_g]) {
            assert!((f64::from(*got) - want).abs() < 1e-5, "{got} vs {want}");
        }
        let p_right = (-1.0 + v1_1 - v0_0).exp();
        assert!((f64::from(pi[0][3]) - p_right).abs() < 1e-5);
    }

    #[test]
    fn goal_value_carries_log4_over_beta_per_remaining_step() {
        let w = line_world();
        for beta in [0.001f32, 0.5, 1.0, 1000.0] {
            let (v, _) = soft_values(&w, Vec4::new(1.0, -1.0, 0.0, 0.0), beta);
            let want = 2.0 * 4f32.ln() / beta;
            assert!((v[2] - want).abs() <= 1e-5 * want.max(1.0), "beta {beta}");
        }
    }

    #[test]
    fn soft_policy_tends_to_uniform_as_beta_goes_to_zero_and_to_greedy_as_it_grows() {
        let w = line_world();
        let theta = Vec4::new(1.0, -1.0, 0.0, 0.0);
        let (_, pi) = soft_values(&w, theta, 1.0e-4);
        for p in pi.iter().flatten() {
            assert!((p - 0.25).abs() < 1e-3);
        }
        let (_, pi0) = soft_values(&w, theta, 0.0);
        for p in pi0.iter().flatten() {
            assert!((p - 0.25).abs() < 1e-6);
        }
        // At beta = 1000 the soft policy puts its mass on the hard greedy set:
        // from cell 1 the best move is Left (back to red, +1) at t = 0.
        let (_, pi) = soft_values(&w, theta, 1000.0);
        assert!(pi[1][2] > 0.999);
        let mut ws = workspace();
        let (mut v, mut g, mut gr, mut ur) = ([0.0; 3], [0u8; 3], [0.0; 3], [0.0; 3]);
        hard_backward(
            &w,
            theta,
            theta,
            &mut ws,
            HardValues {
                value: &mut v,
                greedy: &mut g,
                greedy_return: &mut gr,
                uniform_return: &mut ur,
            },
        )
        .unwrap();
        assert_eq!(g[1], 2);
        assert_eq!(v[1], 2.0);
        assert_eq!(gr[1], 2.0);
    }

    /// `V_0` of every cell by soft value iteration in f64, straight from
    /// MODEL.md §4: `Q(s, a) = sum_b P(b | a) (R(m_b) + gamma V'(m_b))` with
    /// the backup of `spec`, and the goal's self-loop earning 0.
    fn soft_v0_f64(w: &World, theta: Vec4, beta: f64, spec: &PlanSpec) -> std::vec::Vec<f64> {
        let s = w.cells();
        let reward = |n: usize| -> f64 {
            if n == w.goal() {
                f64::from(w.goal_reward())
            } else {
                f64::from(theta[usize::from(w.colours()[n] & 3)])
            }
        };
        let gamma = f64::from(spec.gamma);
        let backup = |r: f64, v: f64| match spec.bias {
            Bias::Extremal(alpha) => {
                let alpha = f64::from(alpha);
                r.max((1.0 - alpha) * r + alpha * gamma * v)
            }
            _ => r + gamma * v,
        };
        let mut v = std::vec![0.0f64; s];
        for _ in 0..w.horizon() {
            let next = v.clone();
            for (c, vc) in v.iter_mut().enumerate() {
                let q: [f64; 4] = if c == w.goal() {
                    [backup(0.0, next[c]); 4]
                } else {
                    let m = w.moves(c);
                    core::array::from_fn(|a| {
                        (0..4)
                            .map(|b| {
                                f64::from(w.move_prob(a, b)) * backup(reward(m[b]), next[m[b]])
                            })
                            .sum()
                    })
                };
                let mx = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let lse: f64 = q.iter().map(|x| (beta * (x - mx)).exp()).sum::<f64>().ln();
                *vc = mx + lse / beta;
            }
        }
        v
    }

    #[test]
    fn wide_spread_passes_match_f64_value_iteration() {
        // A block whose beta * c1 * Y spans more than FACTORED_SPREAD takes
        // the per-cell shift (three exponentials per cell); mixing beta =
        // 0.5 with 1000 sends the low lanes through it too, and a block of
        // low betas stays factored. Every lane against f64 value iteration.
        let mut colours = [0u8; 100];
        crate::world::random_colours(5, &mut colours);
        let w = World::paper(&colours);
        let thetas: [Vec4; 8] = core::array::from_fn(|i| {
            Vec4::new(0.3 * i as f32 - 1.0, 0.5, -0.25 * i as f32, 0.8).normalize()
        });
        let blocks: [[f32; 8]; 3] = [
            [0.5, 2.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 5.0],
            [0.001, 0.01, 0.1, 0.3, 0.5, 1.0, 1.5, 2.0],
            [1000.0; 8],
        ];
        let specs = [
            PlanSpec::UNBIASED,
            PlanSpec::new(0.8, Bias::Extremal(0.5)).unwrap(),
        ];
        let mut ws = std::boxed::Box::new(workspace());
        for spec in &specs {
            for betas in &blocks {
                let params = LaneParams::new(&thetas, betas).unwrap();
                soft_backward_portable(&w, &params, spec, &mut ws[..], |_, _| {}).unwrap();
                for (l, (&theta, &beta)) in thetas.iter().zip(betas).enumerate() {
                    let want = soft_v0_f64(&w, theta, f64::from(beta), spec);
                    for (c, &vw) in want.iter().enumerate() {
                        let got = f64::from(ws[c][l]);
                        // f32 rounding of Y (~25 steps of |V| <= 30) plus
                        // the log-sum-exp's, relative to the value's size.
                        let tol = 2e-5 * vw.abs().max(1.0);
                        assert!(
                            (got - vw).abs() <= tol,
                            "beta {beta} lane {l} cell {c}: {got} vs {vw}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn dispatched_pass_equals_the_portable_pass_bit_for_bit() {
        let mut colours = [0u8; 100];
        crate::world::random_colours(9, &mut colours);
        let w = World::paper(&colours);
        let thetas: [Vec4; 8] =
            core::array::from_fn(|i| Vec4::new(1.0, -0.5, 0.25 * i as f32, -1.0).normalize());
        // 30 and 1000 take the per-cell shift, the others the factored form.
        for beta in [0.001f32, 0.7, 30.0, 1000.0] {
            let params = LaneParams::new(&thetas, &[beta]).unwrap();
            let mut a = std::boxed::Box::new(workspace());
            let mut b = std::boxed::Box::new(workspace());
            let mut lp_a = std::vec::Vec::new();
            let mut lp_b = std::vec::Vec::new();
            soft_backward(&w, &params, &PlanSpec::UNBIASED, &mut a[..], |_, v| {
                lp_a.push(v.log_policy(42))
            })
            .unwrap();
            soft_backward_portable(&w, &params, &PlanSpec::UNBIASED, &mut b[..], |_, v| {
                lp_b.push(v.log_policy(42))
            })
            .unwrap();
            assert_eq!(lp_a, lp_b);
            assert_eq!(a[..100], b[..100]);
        }
    }

    #[test]
    fn backward_pass_rejects_a_short_workspace() {
        let w = line_world();
        let params = LaneParams::new(&[Vec4::ONE], &[1.0]).unwrap();
        let mut ws = [[0.0; LANES]; 8];
        let r = soft_backward(&w, &params, &PlanSpec::UNBIASED, &mut ws, |_, _| {});
        assert_eq!(
            r,
            Err(Error::BufferTooSmall {
                buffer: "ws",
                needed: 9,
                got: 8
            })
        );
    }
}
