//! Maximum-likelihood beta (§7a): the scan, then golden section with
//! batches of points evaluated ahead (one backward pass serves [`LANES`]).

use super::calibration::{check_calibration, check_calibration_scale, check_workspace};
use super::likelihood::{eval_block_with, eval_blocks, with_helper, Helper, Returns};
use super::{BetaRange, CalibrationObservation};
use crate::error::Error;
use crate::math::{self, Lanes, LANES};
use crate::world::World;

/// Number of points of the §7a scan.
pub const SCAN_POINTS: usize = 61;

/// Golden-section stopping width in `log beta`: `ln(1 + 1e-4)`.
const GOLDEN_TOL: f64 = 9.999_500_033_330_834e-5;
/// `1 / phi = (sqrt(5) - 1) / 2`.
const INV_PHI: f64 = 0.618_033_988_749_894_8;

/// Which bound an estimate sits at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bound {
    /// `beta_min`: the calibration answers look random.
    Lower,
    /// `beta_max`: every answer was (near) optimal; the MLE does not exist.
    Upper,
}

/// The result of [`fit_mle`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MleFit {
    /// The estimate `beta_hat`.
    pub beta: f32,
    /// `f(beta_hat)`.
    pub log_likelihood: f32,
    /// `Some` when the estimate is a bound of the range (§7a's bound rule).
    pub bound: Option<Bound>,
}

/// Golden-section geometry: bracket `[lo, hi]` and its interior points `c < d`.
#[derive(Clone, Copy)]
struct Golden {
    lo: f64,
    hi: f64,
    c: f64,
    d: f64,
}

impl Golden {
    fn new(lo: f64, hi: f64) -> Self {
        Golden {
            lo,
            hi,
            c: hi - (hi - lo) * INV_PHI,
            d: lo + (hi - lo) * INV_PHI,
        }
    }

    /// Shrink towards the upper part (`keep_upper`, when `f(d) >= f(c)`) or the
    /// lower part; returns the new geometry and the one new point to evaluate.
    fn step(&self, keep_upper: bool) -> (Golden, f64) {
        if keep_upper {
            let lo = self.c;
            let d = lo + (self.hi - lo) * INV_PHI;
            (
                Golden {
                    lo,
                    hi: self.hi,
                    c: self.d,
                    d,
                },
                d,
            )
        } else {
            let hi = self.d;
            let c = hi - (hi - self.lo) * INV_PHI;
            (
                Golden {
                    lo: self.lo,
                    hi,
                    c,
                    d: self.c,
                },
                c,
            )
        }
    }

    fn open(&self) -> bool {
        self.hi - self.lo >= GOLDEN_TOL
    }
}

/// `f` at points of `log beta`, with a cache filled [`LANES`] points per pass.
struct Evaluator<'w, 'c, 's, 'h> {
    world: &'w World,
    calibration: &'c [CalibrationObservation],
    cached: Returns,
    ws: &'s mut [Lanes],
    helper: &'h Helper<'h>,
    keys: [f64; LANES],
    vals: [f64; LANES],
    filled: usize,
    passes: usize,
    /// The three highest `(x, f(x))` evaluated so far, best first.
    best: [(f64, f64); 3],
}

impl Evaluator<'_, '_, '_, '_> {
    /// Up to [`LANES`] points of `xs` as one block (the last repeated to fill
    /// it): the points, their betas, and how many are real.
    fn block_of(xs: &[f64]) -> ([f64; LANES], Lanes, usize) {
        let n = xs.len().clamp(1, LANES);
        let keys: [f64; LANES] =
            core::array::from_fn(|l| xs.get(l.min(n - 1)).copied().unwrap_or(0.0));
        (keys, keys.map(|x| math::exp64(x) as f32), n)
    }

    /// Make an evaluated block the cached one and note its real points.
    fn record(&mut self, keys: [f64; LANES], vals: [f64; LANES], n: usize) {
        self.keys = keys;
        self.vals = vals;
        self.filled = n;
        self.passes += 1;
        for (&x, &f) in keys.iter().zip(&vals).take(n) {
            self.note(x, f);
        }
    }

    fn batch(&mut self, xs: &[f64]) {
        let (keys, betas, n) = Self::block_of(xs);
        let vals = eval_block_with(
            self.world,
            self.calibration,
            &self.cached,
            &betas,
            self.ws,
            self.helper,
        );
        self.record(keys, vals, n);
    }

    /// `f` at every point of `xs` (the scan), [`LANES`] per block, all blocks
    /// in one shared batch; `fs[k]` is `f(xs[k])`. The evaluator ends as if
    /// the blocks had been [`Evaluator::batch`]ed one after another.
    fn scan(&mut self, xs: &[f64; SCAN_POINTS], fs: &mut [f64; SCAN_POINTS]) {
        const BLOCKS: usize = SCAN_POINTS.div_ceil(LANES);
        let mut blocks = [([0.0f64; LANES], [1.0f32; LANES], 0usize); BLOCKS];
        for (b, xc) in blocks.iter_mut().zip(xs.chunks(LANES)) {
            *b = Self::block_of(xc);
        }
        let betas: [Lanes; BLOCKS] = blocks.map(|b| b.1);
        let mut vals = [[0.0f64; LANES]; BLOCKS];
        eval_blocks(
            self.world,
            self.calibration,
            &self.cached,
            &betas,
            self.ws,
            self.helper,
            &mut vals,
        );
        for ((&(keys, _, n), v), fc) in blocks.iter().zip(&vals).zip(fs.chunks_mut(LANES)) {
            for (f, &val) in fc.iter_mut().zip(v) {
                *f = val;
            }
            self.record(keys, *v, n);
        }
    }

    /// Keep `(x, f)` among the three best points if it is one.
    fn note(&mut self, x: f64, f: f64) {
        if !f.is_finite() || self.best.iter().any(|b| b.0.to_bits() == x.to_bits()) {
            return;
        }
        let mut item = (x, f);
        for b in self.best.iter_mut() {
            if item.1 > b.1 {
                core::mem::swap(b, &mut item);
            }
        }
    }

    /// Where the search is heading, from the points evaluated so far.
    fn forecast(&self) -> Option<Forecast> {
        Forecast::through(&self.best)
    }

    fn cached(&self, x: f64) -> Option<f64> {
        self.keys
            .iter()
            .zip(&self.vals)
            .take(self.filled)
            .find(|(k, _)| k.to_bits() == x.to_bits())
            .map(|(_, v)| *v)
    }

    /// `f(x)` of a point the search needs next, from the last batch, or
    /// else from a new batch of `ahead` (see [`lookahead`]).
    fn need(&mut self, x: f64, ahead: &[f64]) -> f64 {
        if let Some(v) = self.cached(x) {
            return v;
        }
        self.batch(ahead);
        self.cached(x).unwrap_or(f64::NEG_INFINITY)
    }

    /// [`Evaluator::need`] for the golden-section `node`, planning the batch
    /// ([`lookahead`], which costs more than a cached point) only on a miss.
    fn need_node(&mut self, node: &Node) -> f64 {
        if let Some(v) = self.cached(node.x) {
            return v;
        }
        let (pts, n) = lookahead(&[], &[(*node, 1.0)], self.forecast());
        self.need(node.x, pts.get(..n).unwrap_or(&pts))
    }
}

/// A point the golden-section search may need: `x` with the bracket after
/// the step that chose it, or (`end`) the final bracket's midpoint.
#[derive(Clone, Copy)]
struct Node {
    g: Golden,
    x: f64,
    end: bool,
}

impl Node {
    /// The point needed after bracket `g` was chosen: a new interior point,
    /// or the midpoint once `g` is narrow enough.
    fn after(g: Golden, x: f64) -> Node {
        if g.open() {
            Node { g, x, end: false }
        } else {
            Node {
                g,
                x: 0.5 * (g.lo + g.hi),
                end: true,
            }
        }
    }

    /// The two points that may be needed next (for either outcome of the
    /// comparison that `f(x)` takes part in).
    fn children(&self) -> [Node; 2] {
        [true, false].map(|up| {
            let (g2, x) = self.g.step(up);
            Node::after(g2, x)
        })
    }
}

/// Where the golden-section search is heading: the vertex of the parabola
/// through the three best points evaluated so far, and a guess at how far
/// off it may be. Only used to choose which points to evaluate ahead; the
/// search itself compares evaluated values, so a bad forecast costs passes,
/// never a different result.
#[derive(Clone, Copy)]
struct Forecast {
    peak: f64,
    spread: f64,
}

impl Forecast {
    /// `None` when the three points do not bound a concave parabola.
    fn through(best: &[(f64, f64); 3]) -> Option<Forecast> {
        let [(x1, f1), (x2, f2), (x3, f3)] = *best;
        let d12 = (f2 - f1) / (x2 - x1);
        let d23 = (f3 - f2) / (x3 - x2);
        let a = (d23 - d12) / (x3 - x1);
        let peak = 0.5 * (x1 + x2) - d12 / (2.0 * a);
        let width = x1.max(x2).max(x3) - x1.min(x2).min(x3);
        let spread = 0.1 * width;
        (a < 0.0 && peak.is_finite() && spread > 0.0).then_some(Forecast { peak, spread })
    }

    /// Probability that the comparison of `f(c)` with `f(d)` keeps the upper
    /// part: it does when the peak lies above their midpoint (an algebraic
    /// sigmoid standing in for the normal CDF of the forecast's error, 7/8 at
    /// one spread above, with no exponential to pay per node).
    fn keeps_upper(forecast: Option<Forecast>, g: &Golden) -> f64 {
        forecast.map_or(0.5, |fc| {
            let z = 3.0 * (fc.peak - 0.5 * (g.c + g.d)) / fc.spread;
            0.5 + 0.5 * z / (1.0 + z.abs())
        })
    }
}

/// Up to [`LANES`] points the search may need: `first` (the points it needs
/// now, e.g. `c` and `d`), then the possible successors `next` (each with
/// the probability that the search reaches it) and theirs, most probable
/// first. Without a forecast every outcome is even and this is breadth
/// first; with one the batch follows the likely path deeper. One batch then
/// serves several iterations with exactly the points the sequential search
/// visits.
fn lookahead(
    first: &[f64],
    next: &[(Node, f64)],
    forecast: Option<Forecast>,
) -> ([f64; LANES], usize) {
    let mut pts = [0.0f64; LANES];
    let mut n = 0;
    let add = |x: f64, pts: &mut [f64; LANES], n: &mut usize| {
        let seen = pts.iter().take(*n).any(|p| p.to_bits() == x.to_bits());
        if let Some(p) = pts.get_mut(*n).filter(|_| !seen) {
            *p = x;
            *n += 1;
        }
    };
    for &x in first {
        add(x, &mut pts, &mut n);
    }
    // Each node taken adds at most two: the frontier never exceeds this.
    let mut frontier: heapless::Vec<(Node, f64), { 3 * LANES }> = heapless::Vec::new();
    for nd in next.iter().take(2) {
        let _ = frontier.push(*nd);
    }
    while n < LANES {
        // The most probable node; the earliest on ties (breadth first).
        let mut pick = None::<(usize, f64)>;
        for (i, (_, p)) in frontier.iter().enumerate() {
            if pick.is_none_or(|(_, q)| *p > q) {
                pick = Some((i, *p));
            }
        }
        let Some((node, p)) = pick.and_then(|(i, _)| frontier.get(i).copied()) else {
            break;
        };
        // Take it out, keeping the others' order (no index that can panic).
        let mut j = 0;
        frontier.retain(|_| {
            j += 1;
            j - 1 != pick.map_or(usize::MAX, |(i, _)| i)
        });
        add(node.x, &mut pts, &mut n);
        if !node.end {
            let up = Forecast::keeps_upper(forecast, &node.g);
            for (child, q) in node.children().into_iter().zip([up, 1.0 - up]) {
                let _ = frontier.push((child, p * q));
            }
        }
    }
    (pts, n.max(1))
}

/// Golden section from bracket `g` (§7a): keep the upper part when
/// `f(d) >= f(c)`, stop once the bracket is narrower than the tolerance;
/// returns the final midpoint and `f` there. Each batch holds the points
/// of the next iterations for every outcome (see [`lookahead`]); the point
/// that the sequential search evaluates after its last comparison, whose
/// value it never uses, is not evaluated.
fn golden_search(ev: &mut Evaluator<'_, '_, '_, '_>, g: Golden) -> (f64, f64) {
    if !g.open() {
        let mid = 0.5 * (g.lo + g.hi);
        return (mid, ev.need(mid, &[mid]));
    }
    let root = Node {
        g,
        x: g.c,
        end: false,
    };
    let up = Forecast::keeps_upper(ev.forecast(), &g);
    let [upper, lower] = root.children();
    let (pts, n) = lookahead(
        &[g.c, g.d],
        &[(upper, up), (lower, 1.0 - up)],
        ev.forecast(),
    );
    ev.batch(pts.get(..n).unwrap_or(&pts));
    let mut fc = ev.cached(g.c).unwrap_or(f64::NEG_INFINITY);
    let mut fd = ev.cached(g.d).unwrap_or(f64::NEG_INFINITY);
    let mut g = g;
    // At most about 40 iterations for any range; the bound only guards.
    for _ in 0..200 {
        let up = fd >= fc;
        let (g2, x) = g.step(up);
        let node = Node::after(g2, x);
        let fx = ev.need_node(&node);
        if node.end {
            return (node.x, fx);
        }
        if up {
            fc = fd;
            fd = fx;
        } else {
            fd = fc;
            fc = fx;
        }
        g = g2;
    }
    let mid = 0.5 * (g.lo + g.hi);
    (mid, ev.need(mid, &[mid]))
}

/// Maximum-likelihood beta of a calibration set (§7a): the scan of
/// [`SCAN_POINTS`] log-spaced points over `range` (ties to the larger beta),
/// golden section on `[x_{k-1}, x_{k+1}]` (clipped to the grid) until the
/// bracket is narrower than `ln(1 + 1e-4)`, its midpoint, then the bound rule
/// (upper bound tested first). Demonstrations take about 13 backward passes
/// per distinct calibration reward at the default range (8 for the scan, 4
/// to 6 for the golden section and the midpoint, fewer when the likelihood's
/// peak is well forecast), split over two threads under `std` with the same
/// result bit for bit. `ws` is a
/// [`plan::workspace_len`](crate::plan::workspace_len) workspace.
/// Calibration whose scaled returns could overflow somewhere in `range` is
/// refused as [`crate::feedback::add_log_likelihoods`] refuses an
/// observation ([`Error::NotFinite`], or [`Error::Beta`] for demonstrations
/// and a `range.min` so small that `T ln 4 / beta` passes
/// [`crate::feedback::MAX_SCALED_RETURN`]).
///
/// # Example
///
/// A person whose rationality is 2 compares staying on a red cell (worth
/// 0.5) with stepping onto a blue one (worth -0.5) 400 times; the fit
/// recovers their beta.
///
/// ```
/// use betafit::fit::{fit_mle, BetaRange, CalibrationAnswer, CalibrationObservation};
/// use betafit::rng::SplitMix64;
/// use betafit::{plan, sample, Trajectory, Vec4, World, WorldConfig, LANES};
///
/// let world = World::new(&WorldConfig {
///     width: 3,
///     height: 1,
///     colours: &[0, 1, 2],
///     goal: 2,
///     eps: 0.0,
///     horizon: 4,
///     goal_reward: 0.0,
/// })?;
/// let stay = Trajectory::new(&[0, 0], &[2])?; // left into the wall: red again
/// let step = Trajectory::new(&[0, 1], &[3])?; // right: onto blue
/// let reward = Vec4::new(0.5, -0.5, 0.0, 0.0); // the calibration reward
/// let ret = |t: &Trajectory| world.features(t, 1.0).ret(reward, world.goal_reward());
///
/// let beta_true = 2.0;
/// let mut rng = SplitMix64::new(7);
/// let mut calibration = Vec::new();
/// for _ in 0..400 {
///     let preferred = sample::comparison(beta_true, ret(&stay), ret(&step), &mut rng)?;
///     let answer = CalibrationAnswer::Comparison { a: stay, b: step, preferred };
///     calibration.push(CalibrationObservation { reward, answer });
/// }
///
/// let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(&world)];
/// let fit = fit_mle(&world, &calibration, BetaRange::DEFAULT, &mut ws)?;
/// assert_eq!(fit.bound, None);
/// assert!((fit.beta / beta_true - 1.0).abs() < 0.1, "beta_hat {}", fit.beta);
/// # Ok::<(), betafit::Error>(())
/// ```
pub fn fit_mle(
    world: &World,
    calibration: &[CalibrationObservation],
    range: BetaRange,
    ws: &mut [Lanes],
) -> Result<MleFit, Error> {
    let kind = check_calibration(world, calibration)?;
    check_workspace(world, kind, ws)?;
    BetaRange::new(range.min, range.max)?;
    check_calibration_scale(world, calibration, range.min, range.max)?;
    with_helper(world, calibration, |helper| {
        mle_search(world, calibration, range, ws, helper)
    })
}

/// The §7a search of [`fit_mle`] on validated input.
fn mle_search(
    world: &World,
    calibration: &[CalibrationObservation],
    range: BetaRange,
    ws: &mut [Lanes],
    helper: &Helper<'_>,
) -> Result<MleFit, Error> {
    let mut ev = Evaluator {
        world,
        calibration,
        cached: Returns::new(world, calibration),
        ws,
        helper,
        keys: [0.0; LANES],
        vals: [0.0; LANES],
        filled: 0,
        passes: 0,
        best: [(0.0, f64::NEG_INFINITY); 3],
    };
    let xs: [f64; SCAN_POINTS] = core::array::from_fn(|k| range.log_point(k, SCAN_POINTS));
    let mut fs = [0.0f64; SCAN_POINTS];
    // No indexing below (get() with fallbacks that cannot occur): the C ABI
    // reaches this function and must contain no panic path.
    ev.scan(&xs, &mut fs);
    let mut best = 0;
    let mut f_best = f64::NEG_INFINITY;
    for (k, &f) in fs.iter().enumerate() {
        if k == 0 || f >= f_best {
            best = k;
            f_best = f;
        }
    }
    let point = |k: usize| xs.get(k).copied().unwrap_or(0.0);
    let lo = point(best.saturating_sub(1));
    let hi = point((best + 1).min(SCAN_POINTS - 1));
    let (mid, f_mid) = golden_search(&mut ev, Golden::new(lo, hi));
    let (f_min, f_max) = (fs.first().copied(), fs.last().copied());
    let (f_min, f_max) = (
        f_min.unwrap_or(f64::NEG_INFINITY),
        f_max.unwrap_or(f64::NEG_INFINITY),
    );
    Ok(if f_max >= f_mid {
        MleFit {
            beta: range.max,
            log_likelihood: f_max as f32,
            bound: Some(Bound::Upper),
        }
    } else if f_min >= f_mid {
        MleFit {
            beta: range.min,
            log_likelihood: f_min as f32,
            bound: Some(Bound::Lower),
        }
    } else {
        MleFit {
            beta: math::exp64(mid) as f32,
            log_likelihood: f_mid as f32,
            bound: None,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::super::likelihood::eval_block;
    use crate::feedback::Preference;
    use crate::fit::tests::{comparison, line, traj};
    use crate::fit::CalibrationAnswer;
    use crate::plan;
    use glam::Vec4;

    /// §7a evaluated one point at a time, without speculation or caching.
    fn fit_mle_sequential(
        world: &World,
        cal: &[CalibrationObservation],
        range: BetaRange,
        ws: &mut [Lanes],
    ) -> (f64, f64) {
        let mut f = |x: f64| {
            eval_block(
                world,
                cal,
                &[math::exp64(x) as f32; LANES],
                ws,
                &Helper::NONE,
            )[0]
        };
        let xs: [f64; SCAN_POINTS] = core::array::from_fn(|k| range.log_point(k, SCAN_POINTS));
        let fs: [f64; SCAN_POINTS] = core::array::from_fn(|k| f(xs[k]));
        let best = (0..SCAN_POINTS).fold(0, |b, k| if fs[k] >= fs[b] { k } else { b });
        let mut g = Golden::new(xs[best.saturating_sub(1)], xs[(best + 1).min(60)]);
        let (mut fc, mut fd) = (f(g.c), f(g.d));
        while g.open() {
            let up = fd >= fc;
            let (g2, x) = g.step(up);
            if up {
                fc = fd;
                fd = f(x);
            } else {
                fd = fc;
                fc = f(x);
            }
            g = g2;
        }
        let mid = 0.5 * (g.lo + g.hi);
        (mid, f(mid))
    }

    #[test]
    fn speculative_golden_section_equals_the_sequential_search_exactly() {
        // Demonstrations under two rewards on the 3 x 1 line: both searches
        // must end on the same midpoint, bit for bit.
        let w = line();
        // Under r1 = (1, -1) staying on red is optimal: d1 is, d2 is not.
        let d1 = traj(&[0, 0, 0], &[0, 1]);
        let d2 = traj(&[0, 0, 1], &[2, 3]);
        let r1 = Vec4::new(1.0, -1.0, 0.0, 0.0);
        let r2 = Vec4::new(0.5, 0.2, 0.0, 0.0);
        let cal = [
            CalibrationObservation {
                reward: r1,
                answer: CalibrationAnswer::Demonstration(d1),
            },
            CalibrationObservation {
                reward: r2,
                answer: CalibrationAnswer::Demonstration(d2),
            },
            CalibrationObservation {
                reward: r1,
                answer: CalibrationAnswer::Demonstration(d2),
            },
        ];
        let mut ws = [[0.0; LANES]; 9];
        let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws).unwrap();
        let (mid, f_mid) = fit_mle_sequential(&w, &cal, BetaRange::DEFAULT, &mut ws);
        assert_eq!(fit.bound, None, "{fit:?}");
        assert_eq!(fit.beta, math::exp64(mid) as f32);
        assert_eq!(fit.log_likelihood, f_mid as f32);
    }

    #[test]
    fn forecast_batches_end_on_the_sequential_search_result_on_the_paper_world() {
        // Sampled demonstrations on the paper world, where the forecast makes
        // the batches follow the likely path: the result must still be the
        // sequential search's, bit for bit, at each rationality.
        use crate::sim::{Query, SimulatedHuman};
        let mut colours = [0u8; 100];
        crate::world::random_colours(3, &mut colours);
        let w = World::paper(&colours);
        let mut ws = std::boxed::Box::new(plan::workspace());
        let mut table = std::vec![0.0f32; plan::value_table_len(&w) * LANES];
        let rewards = [
            Vec4::new(0.6, -0.2, 0.7, 0.3),
            Vec4::new(-0.5, 0.5, 0.1, -0.7),
        ];
        for (seed, beta) in [(1u64, 0.3f32), (2, 2.0), (3, 20.0)] {
            let person = SimulatedHuman::rational(rewards[0], [beta; 4]).unwrap();
            let mut rng = crate::rng::SplitMix64::new(seed);
            let mut cal = std::vec::Vec::new();
            for (r, &reward) in rewards.iter().enumerate() {
                for j in 0..3 {
                    let d = Query::Demonstration {
                        start: 7 * r + 31 * j,
                    };
                    let c = person.calibrate(&w, reward, &d, &mut ws[..], &mut table, &mut rng);
                    cal.push(c.unwrap());
                }
            }
            let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws[..]).unwrap();
            let (mid, f_mid) = fit_mle_sequential(&w, &cal, BetaRange::DEFAULT, &mut ws[..]);
            assert_eq!(fit.bound, None, "{fit:?}");
            assert_eq!(fit.beta, math::exp64(mid) as f32, "beta* {beta}");
            assert_eq!(fit.log_likelihood, f_mid as f32, "beta* {beta}");
        }
    }

    #[test]
    fn comparison_mle_matches_the_closed_form_logit_solution() {
        // k of n answers prefer A with return difference d under one reward:
        // f(beta) = k log sigma(beta d) + (n - k) log sigma(-beta d), maximised
        // where sigma(beta d) = k / n, i.e. beta = logit(k / n) / d.
        let w = line();
        let reward = Vec4::new(1.0, -1.0, 0.0, 0.0); // r(A) - r(B) = 1 - (-1) = 2
        let mut cal = [comparison(reward, Preference::A); 4];
        cal[3] = comparison(reward, Preference::B);
        let mut ws = [[0.0; LANES]; 9];
        let fit = fit_mle(&w, &cal, BetaRange::DEFAULT, &mut ws).unwrap();
        let want = (3.0f64).ln() / 2.0;
        assert_eq!(fit.bound, None);
        // f is flat at its maximum: an f32 rounding delta ~ 5e-7 of f moves the
        // argmax by sqrt(2 delta / I) ~ 1e-3 in log beta (I = -f'' ~ 0.9 here).
        assert!(
            (f64::from(fit.beta) / want - 1.0).abs() < 2e-3,
            "{} vs {want}",
            fit.beta
        );
        let ll = 3.0 * (0.75f64).ln() + (0.25f64).ln();
        assert!((f64::from(fit.log_likelihood) - ll).abs() < 1e-5);
    }
}
