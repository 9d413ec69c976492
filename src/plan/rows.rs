//! The cells of the grid a backward pass must compute, per time step, so
//! that a pass serving only demonstrations skips the others.

use crate::world::{Trajectory, World, MAX_HEIGHT, MAX_HORIZON, MAX_WIDTH};

/// Cells of the grid on which each `V_t` is needed, as one column span per
/// row, `t = 0..=T`: a demonstration's likelihood reads `log pi_t` at its own
/// `s_t`, which depends on `V_{t+1}` at the cells the four moves reach from
/// `s_t`, on `V_{t+2}` two moves around, and so on. The needed cells therefore
/// grow by one move per step backwards from the states, and a backward pass
/// that serves only demonstrations can skip the others (the same cell values
/// bit for bit where they are computed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RowSpans {
    /// `spans[t][y] = (first, end)` columns of row `y` of `V_t`; `first >= end`
    /// is empty.
    spans: [[Span; MAX_HEIGHT]; MAX_HORIZON + 1],
}

/// Columns `first .. end` of one row.
pub(super) type Span = (u8, u8);

const EMPTY_SPAN: Span = (0, 0);

/// The smallest span holding both.
fn hull(a: Span, b: Span) -> Span {
    if a.0 >= a.1 {
        b
    } else if b.0 >= b.1 {
        a
    } else {
        (a.0.min(b.0), a.1.max(b.1))
    }
}

impl RowSpans {
    /// No cells needed at any time.
    pub(crate) const fn empty() -> Self {
        RowSpans {
            spans: [[EMPTY_SPAN; MAX_HEIGHT]; MAX_HORIZON + 1],
        }
    }

    /// Every cell at every time: the full pass.
    pub(crate) fn full(world: &World) -> Self {
        let w = world.width().min(MAX_WIDTH) as u8;
        let mut row = [EMPTY_SPAN; MAX_HEIGHT];
        for sp in row.iter_mut().take(world.height()) {
            *sp = (0, w);
        }
        RowSpans {
            spans: [row; MAX_HORIZON + 1],
        }
    }

    /// Add the cells a (validated) trajectory's log-policies need.
    #[cfg(test)]
    pub(crate) fn add(&mut self, world: &World, traj: &Trajectory) {
        self.add_all(world, core::slice::from_ref(traj).iter());
    }

    /// Add the cells several (validated) trajectories' log-policies need,
    /// propagated together: growing the union of their states by one move is
    /// the union of growing each (a row's span of a union is the span of the
    /// rows' spans, and moves keep columns or rows), so this gives the spans
    /// of adding each in turn, in one pass over time instead of one each.
    pub(crate) fn add_all<'t>(
        &mut self,
        world: &World,
        trajs: impl Iterator<Item = &'t Trajectory> + Clone,
    ) {
        let w = world.width().clamp(1, MAX_WIDTH);
        let h = world.height().min(MAX_HEIGHT);
        // Cells of V_t needed (with every s_t), as spans per row.
        let mut cur = [EMPTY_SPAN; MAX_HEIGHT];
        for t in 0..world.horizon() {
            for traj in trajs.clone().filter(|d| t < d.len()) {
                let s = usize::from(traj.states().get(t).copied().unwrap_or(0));
                let (x, y) = ((s % w) as u8, s / w);
                if let Some(sp) = cur.get_mut(y) {
                    *sp = hull(*sp, (x, x + 1));
                }
            }
            if cur.iter().all(|sp| sp.0 >= sp.1) {
                continue;
            }
            // V_{t+1} is needed one move further out: left and right in the
            // same row (or the cell itself at a wall), and the rows above and below.
            let mut next = [EMPTY_SPAN; MAX_HEIGHT];
            for (y, n) in next.iter_mut().enumerate().take(h) {
                let c = cur[y];
                let mut sp = if c.0 < c.1 {
                    (c.0.saturating_sub(1), (c.1 + 1).min(w as u8))
                } else {
                    EMPTY_SPAN
                };
                if y > 0 {
                    sp = hull(sp, cur[y - 1]);
                }
                if let Some(&below) = cur.get(y + 1).filter(|_| y + 1 < h) {
                    sp = hull(sp, below);
                }
                *n = sp;
            }
            if let Some(row) = self.spans.get_mut(t + 1) {
                for (r, &n) in row.iter_mut().zip(&next) {
                    *r = hull(*r, n);
                }
            }
            cur = next;
        }
    }

    /// Column spans per row of `V_t`.
    #[inline]
    pub(super) fn at(&self, t: usize) -> &[Span; MAX_HEIGHT] {
        self.spans.get(t).unwrap_or(&[EMPTY_SPAN; MAX_HEIGHT])
    }

    /// Whether `cell` is in the spans of `V_t`.
    #[inline]
    pub(super) fn contains(&self, t: usize, world: &World, cell: usize) -> bool {
        let w = world.width().max(1);
        let (x, y) = (cell % w, cell / w);
        self.at(t)
            .get(y)
            .is_some_and(|sp| usize::from(sp.0) <= x && x < usize::from(sp.1))
    }
}

/// The cell ranges `y * w + first .. y * w + end` of the non-empty spans.
#[inline(always)]
pub(super) fn segments(
    spans: &[Span; MAX_HEIGHT],
    w: usize,
    h: usize,
) -> impl Iterator<Item = (usize, usize, usize, usize)> + '_ {
    spans
        .iter()
        .enumerate()
        .take(h)
        .filter(|(_, sp)| sp.0 < sp.1)
        .map(move |(y, sp)| (y, usize::from(sp.0), usize::from(sp.1).min(w), y * w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Lanes;
    use crate::plan::{
        backward_rows, soft_backward_portable, value_table_len, workspace, Agent, LaneParams,
        PlanSpec, StepView,
    };
    use glam::Vec4;

    #[test]
    fn row_restricted_pass_gives_the_full_pass_log_policies_at_the_demo_states() {
        let mut colours = [0u8; 100];
        crate::world::random_colours(5, &mut colours);
        let w = World::paper(&colours);
        let thetas: [Vec4; 8] =
            core::array::from_fn(|i| Vec4::new(0.5, -1.0, 0.2 * i as f32, 0.7).normalize());
        // Short walks from a corner and from the middle: few rows needed early on.
        let mut a = Trajectory::at(0);
        for _ in 0..6 {
            let s = a.states()[a.len()] as usize;
            a.push(3, w.step_cell(s, 3) as u16).unwrap();
        }
        let mut b = Trajectory::at(55);
        for _ in 0..3 {
            let s = b.states()[b.len()] as usize;
            b.push(1, w.step_cell(s, 1) as u16).unwrap();
        }
        let mut rows = RowSpans::empty();
        rows.add(&w, &a);
        rows.add(&w, &b);
        let cells_at = |t: usize| (0..w.cells()).filter(|&c| rows.contains(t, &w, c)).count();
        assert!(
            cells_at(1) < 12 && cells_at(3) < w.cells(),
            "{}",
            cells_at(1)
        );
        for beta in [0.3f32, 1.0, 30.0] {
            let params = LaneParams::new(&thetas, &[beta]).unwrap();
            let read = |ws: &mut [Lanes], restricted: bool| {
                let mut out = std::vec::Vec::new();
                let visit = |t: usize, v: &StepView<'_>| {
                    for d in [&a, &b] {
                        if t < d.len() {
                            out.push(v.log_policy(d.step(t).0));
                        }
                    }
                };
                if restricted {
                    backward_rows(&w, &params, &PlanSpec::UNBIASED, ws, &rows, visit).unwrap();
                } else {
                    soft_backward_portable(&w, &params, &PlanSpec::UNBIASED, ws, visit).unwrap();
                }
                out
            };
            let mut ws = std::boxed::Box::new(workspace());
            let full = read(&mut ws[..], false);
            let part = read(&mut ws[..], true);
            assert_eq!(full.len(), part.len());
            for (f, p) in full
                .iter()
                .flatten()
                .flatten()
                .zip(part.iter().flatten().flatten())
            {
                // Same operations per cell; only the update chosen over
                // fewer cells (large beta: factored over the rows, a
                // per-cell shift over the grid) may round differently, by
                // what log pi carries anyway: beta times the f32 rounding
                // of Q (|Q| < 32 here, so 1.9e-6 per unit of beta).
                if beta <= 1.0 {
                    assert_eq!(f.to_bits(), p.to_bits(), "beta {beta}");
                } else {
                    assert!(
                        (f - p).abs() <= 1e-5 * f.abs().max(1.0) + 2e-6 * beta,
                        "beta {beta}: {f} {p}"
                    );
                }
            }
        }
    }

    #[test]
    fn span_restricted_passes_match_the_full_pass_and_walks_added_together_give_the_same_spans() {
        use crate::rng::SplitMix64;
        use rand_core::RngCore;
        let mut rng = SplitMix64::new(11);
        let thetas: [Vec4; 8] =
            core::array::from_fn(|i| Vec4::new(-0.3, 0.9, 0.4 - 0.1 * i as f32, -0.6).normalize());
        for (width, height, horizon) in
            [(10, 10, 25), (7, 5, 12), (1, 6, 9), (9, 1, 9), (16, 16, 30)]
        {
            let cells = width * height;
            let colours: std::vec::Vec<u8> =
                (0..cells).map(|_| (rng.next_u32() % 4) as u8).collect();
            let w = World::new(&crate::world::WorldConfig {
                width,
                height,
                colours: &colours,
                goal: cells - 1,
                eps: 0.1,
                horizon,
                goal_reward: 0.5,
            })
            .unwrap();
            for _ in 0..6 {
                // One to three random walks, of random lengths, from random starts.
                let mut demos = std::vec::Vec::new();
                for _ in 0..1 + rng.next_u32() % 3 {
                    let mut d = Trajectory::at((rng.next_u32() as usize % cells) as u16);
                    let len = rng.next_u32() as usize % (horizon + 1);
                    while d.len() < len && d.states()[d.len()] as usize != w.goal() {
                        let s = d.states()[d.len()] as usize;
                        let a = (rng.next_u32() % 4) as usize;
                        d.push(a as u8, w.step_cell(s, a) as u16).unwrap();
                    }
                    demos.push(d);
                }
                let mut spans = RowSpans::empty();
                for d in &demos {
                    spans.add(&w, d);
                }
                // Propagated together, the trajectories need the same cells.
                let mut together = RowSpans::empty();
                together.add_all(&w, demos.iter());
                assert_eq!(together, spans);
                for beta in [0.05f32, 1.0] {
                    let params = LaneParams::new(&thetas, &[beta]).unwrap();
                    let read = |ws: &mut [Lanes], restricted: bool| {
                        let mut out = std::vec::Vec::new();
                        let visit = |t: usize, v: &StepView<'_>| {
                            for d in &demos {
                                if t < d.len() {
                                    out.push(v.log_policy(d.step(t).0));
                                }
                            }
                        };
                        let all = RowSpans::full(&w);
                        let sp = if restricted { &spans } else { &all };
                        backward_rows(&w, &params, &PlanSpec::UNBIASED, ws, sp, visit).unwrap();
                        out
                    };
                    let mut ws = std::boxed::Box::new(workspace());
                    let full = read(&mut ws[..], false);
                    let part = read(&mut ws[..], true);
                    // Same operations per cell and no shift at these betas: same bits.
                    assert_eq!(full, part, "{width}x{height}, beta {beta}");
                }
            }
        }
    }

    /// The cells each `log pi_t(. | s_t)` depends on, by brute force: `V_{t+1}`
    /// at the moves from `s_t` and from every cell `V_t` was needed on.
    fn needed_cells(w: &World, demo: &Trajectory) -> std::vec::Vec<std::vec::Vec<bool>> {
        let mut need = std::vec![std::vec![false; w.cells()]; w.horizon() + 1];
        for t in 0..w.horizon() {
            let mut from: std::vec::Vec<usize> = (0..w.cells()).filter(|&c| need[t][c]).collect();
            if t < demo.len() {
                from.push(demo.step(t).0);
            }
            for c in from {
                for n in w.moves(c) {
                    need[t + 1][n] = true;
                }
            }
        }
        need
    }

    #[test]
    fn spans_hold_every_cell_the_demonstration_needs_and_fewer_than_whole_rows() {
        // The bench's demonstration (examples/bench.rs): 25 steps from cell 0
        // under hypothesis 123 of the paper space, seed 7.
        let mut colours = [0u8; 100];
        crate::world::random_colours(1, &mut colours);
        let world = World::paper(&colours);
        let mut thetas = [Vec4::ZERO; 1000];
        crate::posterior::super_fibonacci(&mut thetas);
        let mut ws = std::boxed::Box::new(workspace());
        let mut table = std::vec![0.0f32; value_table_len(&world)];
        let mut rng = crate::rng::SplitMix64::new(7);
        let agent = Agent::new(thetas[123], 1.0);
        let demo = loop {
            let d =
                crate::sample::demonstration(&world, &agent, 0, &mut ws[..], &mut table, &mut rng)
                    .unwrap();
            if d.len() == 25 {
                break d;
            }
        };
        let mut spans = RowSpans::empty();
        spans.add(&world, &demo);
        let need = needed_cells(&world, &demo);
        let (mut exact, mut in_spans, mut whole_rows) = (0, 0, 0);
        // Cell-steps V_t, t = 0 .. T-1, the pass computes.
        for (t, need_t) in need.iter().enumerate().take(world.horizon()) {
            for (c, &needed) in need_t.iter().enumerate() {
                assert!(!needed || spans.contains(t, &world, c), "t {t} cell {c}");
            }
            exact += need_t.iter().filter(|&&n| n).count();
            in_spans += (0..world.cells())
                .filter(|&c| spans.contains(t, &world, c))
                .count();
            let rows = (0..world.height())
                .filter(|&y| {
                    (0..world.width()).any(|x| spans.contains(t, &world, y * world.width() + x))
                })
                .count();
            whole_rows += rows * world.width();
        }
        std::println!(
            "cell-steps per block: exact {exact}, spans {in_spans}, whole rows {whole_rows}"
        );
        assert!(exact <= in_spans && in_spans < whole_rows);
    }
}
