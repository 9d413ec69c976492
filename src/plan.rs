//! Planning (MODEL.md §4): soft value iteration for blocks of hypotheses that
//! travel together in SIMD lanes, hard value iteration, policy evaluation.
//!
//! One backward pass plans [`LANES`] reward hypotheses (or beta values) at
//! once with `3 * S` lanes of workspace: the value `V_{t+1}`, the backed-up
//! successor values `Y`. A visitor sees every time step `t` after `Y` is
//! known and before `V_t` overwrites `V_{t+1}`, so that a likelihood can read
//! `log pi_t(.|s)` at the cells it needs without any table over time.

use crate::error::{check_beta, check_discount, Error};
use crate::math::{self, load, per_lane, store, Block, KernelBlock, Lanes, Quads, LANES};
use crate::world::{
    Trajectory, World, ACTIONS, COLOURS, MAX_CELLS, MAX_HEIGHT, MAX_HORIZON, MAX_WIDTH,
};
use glam::Vec4;

/// How a planner departs from the unbiased soft-optimal agent (§8).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Bias {
    /// The agent of §4.
    #[default]
    None,
    /// Extremal with weight `alpha in [0, 1]`: backs up
    /// `max(r, (1 - alpha) r + alpha * gamma * V')`.
    Extremal(f32),
    /// Optimism (`tau > 0`) or pessimism (`tau < 0`): transition
    /// probabilities tilted by `exp(tau * (r + gamma V'))`.
    Optimism(f32),
}

/// Discount and bias of a planner; the rationality is per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanSpec {
    gamma: f32,
    bias: Bias,
}

impl Default for PlanSpec {
    fn default() -> Self {
        PlanSpec::UNBIASED
    }
}

impl PlanSpec {
    /// The learner's planner: `gamma = 1`, no bias.
    pub const UNBIASED: PlanSpec = PlanSpec {
        gamma: 1.0,
        bias: Bias::None,
    };

    /// A planner with discount `gamma in [0, 1]` and a bias.
    pub fn new(gamma: f32, bias: Bias) -> Result<Self, Error> {
        check_discount(gamma)?;
        match bias {
            Bias::None => {}
            Bias::Extremal(a) => check_discount(a)?,
            Bias::Optimism(t) => {
                if !t.is_finite() {
                    return Err(Error::Bias);
                }
            }
        }
        Ok(PlanSpec { gamma, bias })
    }

    /// The discount.
    pub fn gamma(&self) -> f32 {
        self.gamma
    }
    /// The bias.
    pub fn bias(&self) -> Bias {
        self.bias
    }
}

/// One planning agent: a reward, a rationality and a planner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agent {
    /// Reward weights, one per colour.
    pub theta: Vec4,
    /// Rationality `beta >= 0`.
    pub beta: f32,
    /// Discount and bias.
    pub spec: PlanSpec,
}

impl Agent {
    /// The unbiased agent of §4 with reward `theta` and rationality `beta`.
    pub fn new(theta: Vec4, beta: f32) -> Self {
        Agent {
            theta,
            beta,
            spec: PlanSpec::UNBIASED,
        }
    }
}

/// Per-lane reward weights and rationality of one block.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaneParams {
    /// `theta[c][l]`: weight of colour `c` in lane `l`.
    theta: [Lanes; COLOURS],
    beta: Lanes,
    inv_beta: Lanes,
}

impl LaneParams {
    /// Lanes from up to [`LANES`] hypotheses with one beta each; missing lanes
    /// repeat the last given one (their results are to be ignored).
    pub fn new(thetas: &[Vec4], betas: &[f32]) -> Result<Self, Error> {
        if thetas.is_empty() || thetas.len() > LANES {
            return Err(Error::LengthMismatch {
                expected: LANES,
                got: thetas.len(),
            });
        }
        if betas.len() != thetas.len() && betas.len() != 1 {
            return Err(Error::LengthMismatch {
                expected: thetas.len(),
                got: betas.len(),
            });
        }
        for &b in betas {
            check_beta(b)?;
        }
        if thetas.iter().any(|t| !t.is_finite()) {
            return Err(Error::NotFinite);
        }
        let mut p = LaneParams {
            theta: [[0.0; LANES]; COLOURS],
            beta: [0.0; LANES],
            inv_beta: [0.0; LANES],
        };
        // get(): no panic path (the C ABI reaches this through demonstration EIG).
        let (last_theta, last_beta) = (thetas.len() - 1, betas.len().saturating_sub(1));
        for l in 0..LANES {
            let th = thetas.get(l.min(last_theta)).copied().unwrap_or(Vec4::ZERO);
            let b = betas.get(l.min(last_beta)).copied().unwrap_or(0.0);
            for (row, w) in p.theta.iter_mut().zip(th.to_array()) {
                if let Some(x) = row.get_mut(l) {
                    *x = w;
                }
            }
            p.set_beta(l, b);
        }
        Ok(p)
    }

    /// Lanes for a block of hypotheses sharing one beta. Inputs must be
    /// validated; the caller guarantees `1 <= thetas.len() <= LANES`.
    pub(crate) fn block(thetas: &[Vec4], beta: f32) -> Self {
        let mut p = LaneParams {
            theta: [[0.0; LANES]; COLOURS],
            beta: [beta; LANES],
            inv_beta: [if beta > 0.0 { 1.0 / beta } else { 0.0 }; LANES],
        };
        let last = thetas.len().saturating_sub(1);
        for l in 0..LANES {
            let th = thetas.get(l.min(last)).copied().unwrap_or(Vec4::ZERO);
            for c in 0..COLOURS {
                p.theta[c][l] = th[c];
            }
        }
        p
    }

    fn set_beta(&mut self, l: usize, b: f32) {
        if let (Some(beta), Some(inv)) = (self.beta.get_mut(l), self.inv_beta.get_mut(l)) {
            *beta = b;
            *inv = if b > 0.0 { 1.0 / b } else { 0.0 };
        }
    }

    /// The rationality of each lane.
    pub fn beta(&self) -> &Lanes {
        &self.beta
    }
}

/// Lanes of workspace a backward pass needs for a world: `3 * S` (the value,
/// the backed-up successor values, and their exponentials).
pub fn workspace_len(world: &World) -> usize {
    3 * world.cells()
}

/// Lanes of a workspace large enough for any world.
pub const WORKSPACE_LANES: usize = 3 * MAX_CELLS;

/// A workspace large enough for any world (24 KiB at 8 lanes); a firmware that knows its
/// world passes a slice of [`workspace_len`] lanes instead.
pub type Workspace = [Lanes; WORKSPACE_LANES];

/// A zeroed [`Workspace`].
pub const fn workspace() -> Workspace {
    [[0.0; LANES]; WORKSPACE_LANES]
}

/// What a visitor sees at time `t` of a backward pass.
pub struct StepView<'a> {
    world: &'a World,
    params: &'a LaneParams,
    spec: &'a PlanSpec,
    value_next: &'a [Lanes],
    backup: &'a [Lanes],
    goal_backup: Lanes,
}

const ZERO: Lanes = [0.0; LANES];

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

/// Max over the actions, and `ln sum_a exp(beta (q_a - max))`, per lane.
#[inline(always)]
fn max_and_log_sum_exp(q: &[Lanes; ACTIONS], beta: &Lanes) -> (Lanes, Lanes) {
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
fn q_values(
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
fn q_from_moves(world: &World, spec: &PlanSpec, y: &[Lanes; ACTIONS]) -> [Lanes; ACTIONS] {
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

/// Largest `|beta c1 Y|` whose exponential is used unshifted.
const EXP_SAFE: f32 = 80.0;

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
type Span = (u8, u8);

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
    fn at(&self, t: usize) -> &[Span; MAX_HEIGHT] {
        self.spans.get(t).unwrap_or(&[EMPTY_SPAN; MAX_HEIGHT])
    }

    /// Whether `cell` is in the spans of `V_t`.
    #[inline]
    fn contains(&self, t: usize, world: &World, cell: usize) -> bool {
        let w = world.width().max(1);
        let (x, y) = (cell % w, cell / w);
        self.at(t)
            .get(y)
            .is_some_and(|sp| usize::from(sp.0) <= x && x < usize::from(sp.1))
    }
}

/// The cell ranges `y * w + first .. y * w + end` of the non-empty spans.
#[inline(always)]
fn segments(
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

/// Largest spread of `beta * c1 * Y` over the cells for which the factored
/// update is used: every `E = exp(z - shift)` is then at least `exp(-80) =
/// 1.8e-35`, a normal f32 (full precision; denormals start below 1.2e-38),
/// inside the `[-87, 88]` that [`Block::exp_in_range`] serves.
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
/// [`math::Block`]): the same bits for every `B`.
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

/// How one cell's `V_t` follows from the four-move neighbours of the
/// per-cell buffer (`expo`) and of `Y` (`backup`).
trait CellRule<B: Block>: Copy {
    /// `V_t` of a cell whose moves reach `e[b]` and `y[b]` (up, down, left, right).
    fn value(self, e: [&Lanes; ACTIONS], y: [&Lanes; ACTIONS]) -> B;
}

/// Four-move sum of one buffer.
#[inline(always)]
fn sum4<B: Block>(v: [&Lanes; ACTIONS]) -> B {
    (B::load(v[0]).add(B::load(v[1]))).add(B::load(v[2]).add(B::load(v[3])))
}

/// The factored update: the buffer holds `E = exp(z - shift)`, so
/// `V = (ln sum_a E(m_a) + shift) / beta + c2 sum_b Y(m_b)`: one exponential
/// per cell, shared by the four cells that move onto it.
#[derive(Clone, Copy)]
struct Factored<B> {
    shift: B,
    inv_beta: B,
    c2: B,
}

impl<B: Block> CellRule<B> for Factored<B> {
    #[inline(always)]
    fn value(self, e: [&Lanes; ACTIONS], y: [&Lanes; ACTIONS]) -> B {
        let lg = sum4::<B>(e).ln().add(self.shift);
        lg.mul(self.inv_beta).add(sum4::<B>(y).mul(self.c2))
    }
}

/// A difference below which `exp` is less than half an f32 ulp of 1
/// (`exp(-17) = 4.1e-8 < 2^-24 = 6.0e-8`, with room for the approximation's
/// few ulp).
const FAR_BELOW: f32 = -17.0;

/// The update when `z` spans too much for one shift per lane: the buffer
/// holds `z = beta c1 Y` itself, and each cell subtracts its own largest
/// neighbour, `V = (m + ln sum_a exp(z(m_a) - m)) / beta + c2 sum_b Y(m_b)`
/// with `m = max_a z(m_a)`. The sum is taken in pairs, `(1 + exp(-|z_0 -
/// z_1|))` and the same for moves 2 and 3, the pair with the lower maximum
/// scaled by `exp` of the maxima's difference: three exponentials per cell,
/// none above 1, so nothing overflows and the sum lies in `[1, 4]`. (A term
/// below `exp(-87)` is taken as `exp(-87)`, which adds nothing in f32 to a
/// sum of at least 1.)
#[derive(Clone, Copy)]
struct LocalShift<B> {
    inv_beta: B,
    c2: B,
}

impl<B: KernelBlock> CellRule<B> for LocalShift<B> {
    #[inline(always)]
    fn value(self, z: [&Lanes; ACTIONS], y: [&Lanes; ACTIONS]) -> B {
        let z = z.map(|v| B::load(v));
        let below = |v: B| v.max(B::splat(-87.0)).exp_in_range();
        let (m01, m23) = (z[0].max(z[1]), z[2].max(z[3]));
        let m = m01.max(m23);
        let (d01, d23) = (z[0].min(z[1]).sub(m01), z[2].min(z[3]).sub(m23));
        let dd = m01.min(m23).sub(m);
        let y_term = sum4::<B>(y).mul(self.c2);
        if d01.max(d23).max(dd).all_le(B::splat(FAR_BELOW)) {
            // Every other move is at least 17 below the best: each term is
            // under half an f32 ulp of 1, so the sum rounds to exactly 1 and
            // its log to +0, which is what the full path computes.
            return B::splat(0.0).add(m).mul(self.inv_beta).add(y_term);
        }
        let one = B::splat(1.0);
        let (e01, e23) = (one.add(below(d01)), one.add(below(d23)));
        let x = below(dd);
        let s = m01.select_ge(m23, e01.add(e23.mul(x)), e23.add(e01.mul(x)));
        let lg = s.ln().add(m);
        lg.mul(self.inv_beta).add(y_term)
    }
}

/// The [`LocalShift`] update on the portable block, out of line: one copy of
/// its three exponentials per cell, rather than one per backward pass
/// instantiated (each visitor type makes one), saves about 14 KiB of flash
/// per instance on a Cortex-M4; a wide-spread step costs one call.
#[inline(never)]
fn local_rows_called(
    dims: (usize, usize),
    z: &[Lanes],
    backup: &[Lanes],
    value: &mut [Lanes],
    spans: &[Span; MAX_HEIGHT],
    (inv_beta, eps): (Lanes, f32),
) {
    let rule = LocalShift {
        inv_beta: Quads::load(&inv_beta),
        c2: Quads::splat(eps / 3.0),
    };
    stencil_rows::<Quads, _>(dims, z, backup, value, spans, rule);
}

/// `V_t` on the cells of `spans` by `rule`, from `buf` and `Y` known one move
/// around, the four-move neighbours taken as a row stencil (a move off the
/// grid lands on the cell itself), so no index is computed per cell. The
/// goal's entry is not meaningful and is overwritten by the caller.
#[inline(always)]
fn stencil_rows<B: Block, R: CellRule<B>>(
    (w, h): (usize, usize),
    buf: &[Lanes],
    backup: &[Lanes],
    value: &mut [Lanes],
    spans: &[Span; MAX_HEIGHT],
    rule: R,
) {
    fn row_of(a: &[Lanes], y: usize, w: usize) -> &[Lanes] {
        a.get(y * w..(y + 1) * w).unwrap_or_default()
    }
    fn at(a: &[Lanes], x: usize) -> &Lanes {
        a.get(x).unwrap_or(&ZERO)
    }
    fn tail(a: &[Lanes], from: usize) -> &[Lanes] {
        a.get(from..).unwrap_or_default()
    }
    for (y, x0, x1, base) in segments(spans, w, h) {
        let (re, ry) = (row_of(buf, y, w), row_of(backup, y, w));
        let (ue, uy) = if y > 0 {
            (row_of(buf, y - 1, w), row_of(backup, y - 1, w))
        } else {
            (re, ry)
        };
        let (de, dy) = if y + 1 < h {
            (row_of(buf, y + 1, w), row_of(backup, y + 1, w))
        } else {
            (re, ry)
        };
        let out = value.get_mut(base..base + w).unwrap_or_default();
        if w == 1 {
            if let Some(o) = out.first_mut() {
                let (xe, xy) = (at(re, 0), at(ry, 0));
                rule.value(
                    [at(ue, 0), at(de, 0), xe, xe],
                    [at(uy, 0), at(dy, 0), xy, xy],
                )
                .store(o);
            }
            continue;
        }
        // Interior columns: left is x - 1, right is x + 1.
        let (i0, i1) = (x0.max(1), x1.min(w - 1));
        if i0 < i1 {
            let interior = out
                .get_mut(i0..i1)
                .unwrap_or_default()
                .iter_mut()
                .zip(tail(ue, i0).iter().zip(tail(de, i0)))
                .zip(tail(re, i0 - 1).iter().zip(tail(re, i0 + 1)))
                .zip(tail(uy, i0).iter().zip(tail(dy, i0)))
                .zip(tail(ry, i0 - 1).iter().zip(tail(ry, i0 + 1)));
            for ((((o, (ue, de)), (le, rie)), (uy, dy)), (ly, riy)) in interior {
                rule.value([ue, de, le, rie], [uy, dy, ly, riy]).store(o);
            }
        }
        // Edges: a move off the grid stays on the cell itself.
        if x0 == 0 {
            let v = rule.value(
                [at(ue, 0), at(de, 0), at(re, 0), at(re, 1)],
                [at(uy, 0), at(dy, 0), at(ry, 0), at(ry, 1)],
            );
            if let Some(o) = out.first_mut() {
                v.store(o);
            }
        }
        let last = w - 1;
        if x1 == w {
            let v = rule.value(
                [at(ue, last), at(de, last), at(re, last - 1), at(re, last)],
                [at(uy, last), at(dy, last), at(ry, last - 1), at(ry, last)],
            );
            if let Some(o) = out.get_mut(last) {
                v.store(o);
            }
        }
    }
}

#[inline(always)]
fn backup_value(spec: &PlanSpec, r: &Lanes, v: &Lanes, gamma: f32) -> Lanes {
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

/// Length of a value table for [`soft_value_table`]: `(T + 1) * S`.
pub fn value_table_len(world: &World) -> usize {
    (world.horizon() + 1) * world.cells()
}

/// Soft values of one hypothesis at every time: `table[t * S + s] = V_t(s)`
/// for `t = 0..=T`. With it, [`log_policy_from_table`] gives `pi_t` at any
/// `(t, s)`, which a forward sampler needs. `ws` is a [`workspace_len`] workspace.
pub fn soft_value_table(
    world: &World,
    agent: &Agent,
    ws: &mut [Lanes],
    table: &mut [f32],
) -> Result<(), Error> {
    let spec = &agent.spec;
    let s = world.cells();
    let needed = value_table_len(world);
    if table.len() < needed {
        return Err(Error::BufferTooSmall {
            buffer: "table",
            needed,
            got: table.len(),
        });
    }
    let params = LaneParams::new(&[agent.theta], &[agent.beta])?;
    let horizon = world.horizon();
    if let Some(last) = table.get_mut(horizon * s..(horizon + 1) * s) {
        last.fill(0.0);
    }
    soft_backward(world, &params, spec, ws, |t, view| {
        // V_{t+1} is what the view holds; V_0 is copied after the pass.
        if t + 1 < horizon {
            if let Some(row) = table.get_mut((t + 1) * s..(t + 2) * s) {
                for (cell, v) in row.iter_mut().enumerate() {
                    *v = view.next_value(cell)[0];
                }
            }
        }
    })?;
    if let Some(row) = table.get_mut(..s) {
        for (v, w) in row.iter_mut().zip(ws.iter()) {
            *v = w[0];
        }
    }
    Ok(())
}

/// `log pi_t(. | cell)` for one agent from a table of [`soft_value_table`]
/// (same agent). `t < T`, `cell < S`.
pub fn log_policy_from_table(
    world: &World,
    agent: &Agent,
    table: &[f32],
    t: usize,
    cell: usize,
) -> [f32; ACTIONS] {
    let (theta, beta, spec) = (agent.theta, agent.beta, &agent.spec);
    let s = world.cells();
    let v_next = |n: usize| table.get((t + 1) * s + n).copied().unwrap_or(0.0);
    let q: [Lanes; ACTIONS] = if cell == world.goal() {
        let vg = [v_next(cell); LANES];
        [backup_value(spec, &ZERO, &vg, spec.gamma); ACTIONS]
    } else {
        let y = world.moves(cell).map(|n| {
            let r = if n == world.goal() {
                world.goal_reward()
            } else {
                theta[world.colour(n) & 3]
            };
            backup_value(spec, &[r; LANES], &[v_next(n); LANES], spec.gamma)
        });
        q_from_moves(world, spec, &y)
    };
    let (m, lse) = max_and_log_sum_exp(&q, &[beta; LANES]);
    q.map(|qa| beta * (qa[0] - m[0]) - lse[0])
}

/// Tie tolerance of the hard greedy policy (§4).
#[inline]
pub fn tie_tolerance(max_q: f32) -> f32 {
    1.0e-5 * max_q.abs().max(1.0)
}

/// The greedy action: the lowest index with `Q >= max Q - tolerance`.
#[inline]
pub fn greedy_action(q: &[f32; ACTIONS]) -> usize {
    let m = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let tol = tie_tolerance(m);
    q.iter().position(|&x| x >= m - tol).unwrap_or(0)
}

/// Results of a hard planning pass at time 0, per cell.
pub struct HardValues<'a> {
    /// Hard-optimal values `V_0` under the planning reward.
    pub value: &'a mut [f32],
    /// Greedy action at time 0.
    pub greedy: &'a mut [u8],
    /// Expected return of the greedy policy, under the evaluation reward.
    pub greedy_return: &'a mut [f32],
    /// Expected return of the uniform policy, under the evaluation reward.
    pub uniform_return: &'a mut [f32],
}

/// Hard value iteration for `plan_theta` (§4), evaluating its greedy policy
/// and the uniform policy under `eval_theta` in the same backward pass.
/// Uses lanes 0..4 of a `2 * S` workspace. Output slices must hold `S` cells.
pub fn hard_backward(
    world: &World,
    plan_theta: Vec4,
    eval_theta: Vec4,
    ws: &mut [Lanes],
    out: HardValues<'_>,
) -> Result<(), Error> {
    let s = world.cells();
    if ws.len() < 2 * s {
        return Err(Error::BufferTooSmall {
            buffer: "ws",
            needed: 2 * s,
            got: ws.len(),
        });
    }
    for (buffer, len) in [
        ("out.value", out.value.len()),
        ("out.greedy", out.greedy.len()),
        ("out.greedy_return", out.greedy_return.len()),
        ("out.uniform_return", out.uniform_return.len()),
    ] {
        if len < s {
            return Err(Error::BufferTooSmall {
                buffer,
                needed: s,
                got: len,
            });
        }
    }
    if !plan_theta.is_finite() || !eval_theta.is_finite() {
        return Err(Error::NotFinite);
    }
    // Lane 0: V_plan; lane 1: greedy policy under eval; lane 2: uniform under eval.
    let (cur, rest) = ws.split_at_mut(s);
    let next = &mut rest[..s];
    next.fill(ZERO);
    for t in (0..world.horizon()).rev() {
        for (cell, c) in cur.iter_mut().enumerate() {
            let moves = world.moves(cell);
            let mut q_plan = [0.0f32; ACTIONS];
            let mut q_eval = [0.0f32; ACTIONS];
            for a in 0..ACTIONS {
                for (b, &n) in moves.iter().enumerate() {
                    let p = world.move_prob(a, b);
                    let vn = next.get(n).copied().unwrap_or(ZERO);
                    q_plan[a] += p * (world.landing_reward(plan_theta, cell, n) + vn[0]);
                    q_eval[a] += p * (world.landing_reward(eval_theta, cell, n) + vn[1]);
                }
            }
            let mut q_rand = [0.0f32; ACTIONS];
            for (a, qr) in q_rand.iter_mut().enumerate() {
                for (b, &n) in moves.iter().enumerate() {
                    let vn = next.get(n).copied().unwrap_or(ZERO);
                    *qr +=
                        world.move_prob(a, b) * (world.landing_reward(eval_theta, cell, n) + vn[2]);
                }
            }
            let g = greedy_action(&q_plan);
            c[0] = q_plan.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            c[1] = q_eval[g];
            c[2] = q_rand.iter().sum::<f32>() * 0.25;
            if t == 0 {
                if let Some(x) = out.greedy.get_mut(cell) {
                    *x = g as u8;
                }
            }
        }
        next.copy_from_slice(cur);
    }
    for cell in 0..s {
        let v = next.get(cell).copied().unwrap_or(ZERO);
        if let (Some(a), Some(b), Some(c)) = (
            out.value.get_mut(cell),
            out.greedy_return.get_mut(cell),
            out.uniform_return.get_mut(cell),
        ) {
            *a = v[0];
            *b = v[1];
            *c = v[2];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::WorldConfig;

    fn line_config() -> WorldConfig<'static> {
        // 3 x 1: colours red, blue, goal; T = 2.
        WorldConfig {
            width: 3,
            height: 1,
            colours: &[0, 1, 0],
            goal: 2,
            eps: 0.0,
            horizon: 2,
            goal_reward: 0.0,
        }
    }

    fn line_world() -> World {
        World::new(&line_config()).unwrap()
    }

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

    #[test]
    fn lane_params_reject_negative_and_nan_beta() {
        assert_eq!(LaneParams::new(&[Vec4::ONE], &[-1.0]), Err(Error::Beta));
        assert_eq!(LaneParams::new(&[Vec4::ONE], &[f32::NAN]), Err(Error::Beta));
        assert_eq!(
            LaneParams::new(&[Vec4::ONE], &[f32::INFINITY]),
            Err(Error::Beta)
        );
    }
}
