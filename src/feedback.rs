//! Likelihoods of the feedback types (MODEL.md §5), in log space, for blocks of
//! hypotheses in SIMD lanes.
//!
//! Each function adds `log P(observation | theta_i, beta)` to `out[i]` for every
//! hypothesis `i`; the inputs must have been validated (see
//! [`Observation::check`]). Nothing here allocates or builds a table over
//! time: a demonstration streams over hypotheses, one backward pass per block.

use crate::error::{check_beta, Error};
use crate::math::{self, load, map2, store, BlockKernel, KernelBlock, Lanes, Quads, LANES, QUADS};
use crate::plan::{self, LaneParams, PlanSpec};
use crate::world::{Features, Trajectory, World, MAX_HORIZON};
use glam::Vec4;

/// Largest number of options of a general choice (an e-stop has `L + 1`).
pub const MAX_OPTIONS: usize = MAX_HORIZON + 1;

/// Which of the two trajectories of a comparison was preferred.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Preference {
    /// The first trajectory (`xi_A`).
    A = 0,
    /// The second trajectory (`xi_B`).
    B = 1,
}

/// The feedback types, used to key per-type rationality.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum FeedbackType {
    /// A demonstration from a start state.
    Demonstration = 0,
    /// A choice between two trajectories.
    Comparison = 1,
    /// Stopping a robot's trajectory.
    EStop = 2,
    /// A choice among a set of options.
    Choice = 3,
}

impl FeedbackType {
    /// Number of feedback types.
    pub const COUNT: usize = 4;
    /// All types, in index order.
    pub const ALL: [FeedbackType; 4] = [
        FeedbackType::Demonstration,
        FeedbackType::Comparison,
        FeedbackType::EStop,
        FeedbackType::Choice,
    ];
    /// The type's index `0..COUNT`.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One observation of a person's feedback.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Observation<'a> {
    /// Demonstrations from their start states (they share one backward pass).
    Demonstrations(&'a [Trajectory]),
    /// A comparison of two trajectories and the preferred one.
    Comparison {
        /// First trajectory.
        a: &'a Trajectory,
        /// Second trajectory.
        b: &'a Trajectory,
        /// The preferred one.
        preferred: Preference,
    },
    /// An e-stop: the robot's trajectory and the stop time `t in 0..=L`.
    EStop {
        /// The robot's trajectory.
        traj: &'a Trajectory,
        /// Number of transitions completed before the stop.
        stop: usize,
    },
    /// A general choice among options given by their features.
    Choice {
        /// The options.
        options: &'a [Features],
        /// Index of the chosen option.
        chosen: usize,
    },
}

impl Observation<'_> {
    /// The feedback type of this observation.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Observation::Demonstrations(_) => FeedbackType::Demonstration,
            Observation::Comparison { .. } => FeedbackType::Comparison,
            Observation::EStop { .. } => FeedbackType::EStop,
            Observation::Choice { .. } => FeedbackType::Choice,
        }
    }

    /// Validate against a world: every trajectory possible, every index in
    /// range, every feature finite.
    pub fn check(&self, world: &World) -> Result<(), Error> {
        match *self {
            Observation::Demonstrations(demos) => {
                for d in demos {
                    world.check(d)?;
                }
                Ok(())
            }
            Observation::Comparison { a, b, .. } => {
                world.check(a)?;
                world.check(b)
            }
            Observation::EStop { traj, stop } => {
                world.check(traj)?;
                if stop > traj.len() {
                    return Err(Error::StopOutOfRange {
                        stop,
                        transitions: traj.len(),
                    });
                }
                Ok(())
            }
            Observation::Choice { options, chosen } => {
                if options.is_empty() || options.len() > MAX_OPTIONS {
                    return Err(Error::OptionCount {
                        options: options.len(),
                        max: MAX_OPTIONS,
                    });
                }
                if chosen >= options.len() {
                    return Err(Error::ChoiceOutOfRange {
                        choice: chosen,
                        options: options.len(),
                    });
                }
                if options.iter().any(|o| !o.is_finite()) {
                    return Err(Error::NotFinite);
                }
                Ok(())
            }
        }
    }
}

/// A question to put to the person.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Query<'a> {
    /// Show how to do the task from this start cell.
    Demonstration {
        /// The start cell.
        start: usize,
    },
    /// Which of the two trajectories is better?
    Comparison {
        /// First trajectory.
        a: &'a Trajectory,
        /// Second trajectory.
        b: &'a Trajectory,
    },
    /// Stop the robot (or not) as it executes this trajectory.
    EStop {
        /// The robot's trajectory.
        traj: &'a Trajectory,
    },
    /// Which of these options?
    Choice {
        /// The options.
        options: &'a [Features],
    },
}

impl Query<'_> {
    /// The feedback type of the question.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Query::Demonstration { .. } => FeedbackType::Demonstration,
            Query::Comparison { .. } => FeedbackType::Comparison,
            Query::EStop { .. } => FeedbackType::EStop,
            Query::Choice { .. } => FeedbackType::Choice,
        }
    }
}

/// The person's answer to a [`Query`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Answer {
    /// A demonstration from the query's start cell.
    Demonstration(Trajectory),
    /// The preferred trajectory.
    Comparison(Preference),
    /// The stop time `t in 0..=L` (`L`: not stopped).
    EStop(usize),
    /// The chosen option.
    Choice(usize),
}

impl Answer {
    /// The observation this answer makes of `query`; an answer of another
    /// type, or a demonstration from another start, is an error.
    pub fn observation<'a>(
        &'a self,
        query: &Query<'a>,
        demo: &'a mut [Trajectory; 1],
    ) -> Result<Observation<'a>, Error> {
        match (*query, self) {
            (Query::Demonstration { start }, Answer::Demonstration(t)) => {
                if t.start() != start {
                    return Err(Error::AnswerMismatch);
                }
                demo[0] = *t;
                Ok(Observation::Demonstrations(&demo[..]))
            }
            (Query::Comparison { a, b }, Answer::Comparison(p)) => Ok(Observation::Comparison {
                a,
                b,
                preferred: *p,
            }),
            (Query::EStop { traj }, Answer::EStop(stop)) => {
                Ok(Observation::EStop { traj, stop: *stop })
            }
            (Query::Choice { options }, Answer::Choice(c)) => Ok(Observation::Choice {
                options,
                chosen: *c,
            }),
            _ => Err(Error::AnswerMismatch),
        }
    }
}

/// Add `log P(obs | theta_i, beta)` to `out[i]` for every hypothesis.
/// Validates everything first; on error `out` is unchanged.
pub fn add_log_likelihoods(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    obs: &Observation<'_>,
    ws: &mut [Lanes],
    out: &mut [f32],
) -> Result<(), Error> {
    add_with_bound(world, thetas, theta_max(thetas), beta, obs, ws, out)
}

/// [`add_log_likelihoods`] given `theta_max` = [`theta_max`]`(thetas)`, for
/// callers that keep the bound between calls (the C ABI's learner).
#[doc(hidden)]
pub fn add_with_bound(
    world: &World,
    thetas: &[Vec4],
    theta_max: f32,
    beta: f32,
    obs: &Observation<'_>,
    ws: &mut [Lanes],
    out: &mut [f32],
) -> Result<(), Error> {
    check_beta(beta)?;
    obs.check(world)?;
    check_scale_with(world, theta_max, beta, obs)?;
    if out.len() != thetas.len() {
        return Err(Error::LengthMismatch {
            expected: thetas.len(),
            got: out.len(),
        });
    }
    if matches!(obs, Observation::Demonstrations(_)) {
        let needed = plan::workspace_len(world);
        if ws.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "ws",
                needed,
                got: ws.len(),
            });
        }
    }
    add_validated(world, thetas, beta, obs, ws, out);
    Ok(())
}

/// [`add_log_likelihoods`] after its checks passed for these arguments (or
/// for the same observation, lengths and workspace at a beta that
/// [`check_scale`] accepted): the accumulation alone, for callers that add
/// one observation several times (a beta grid) or validated it already.
/// Inlined, so that a checked update keeps one stack frame (the checks' and
/// the kernels' locals share it) as before the split.
#[inline(always)]
pub(crate) fn add_validated(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    obs: &Observation<'_>,
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    match *obs {
        Observation::Demonstrations(demos) => {
            demonstrations(world, thetas, beta, demos, ws, out);
        }
        Observation::Comparison { a, b, preferred } => {
            let (fa, fb) = (world.features(a, 1.0), world.features(b, 1.0));
            let (win, lose) = match preferred {
                Preference::A => (fa, fb),
                Preference::B => (fb, fa),
            };
            comparison(thetas, beta, &win, &lose, world.goal_reward(), out);
        }
        Observation::EStop { traj, stop } => estop(world, thetas, beta, traj, stop, out),
        Observation::Choice { options, chosen } => {
            choice(thetas, beta, options, chosen, world.goal_reward(), out);
        }
    }
}

/// Largest `beta * |return|` (and, for demonstrations, `T ln 4 / beta`) that
/// [`add_log_likelihoods`] accepts. Beyond it, f32 sums of scaled returns or
/// soft values may overflow to infinity and `inf - inf` gives NaN weights.
/// Sensible inputs (`beta <= 1e3`, unit rewards, `T <= 64`) stay below 1e6.
pub const MAX_SCALED_RETURN: f32 = 1.0e30;

/// Reject finite inputs whose scaled returns could overflow: a bound on
/// `|return|` of anything the observation compares, times beta.
pub(crate) fn check_scale(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    obs: &Observation<'_>,
) -> Result<(), Error> {
    check_scale_with(world, theta_max(thetas), beta, obs)
}

/// Largest `|theta_c|` over hypotheses and colours (what [`check_scale`]
/// bounds returns with; a [`crate::Posterior`] keeps it, since its
/// hypotheses cannot change).
pub(crate) fn theta_max(thetas: &[Vec4]) -> f32 {
    // Four independent accumulators so that the maximum vectorises.
    let mut acc = [Vec4::ZERO; 4];
    let (quads, rest) = thetas.as_chunks::<4>();
    for q in quads {
        for (a, t) in acc.iter_mut().zip(q) {
            *a = a.max(t.abs());
        }
    }
    for t in rest {
        acc[0] = acc[0].max(t.abs());
    }
    acc[0].max(acc[1]).max(acc[2].max(acc[3])).max_element()
}

/// [`check_scale`] given [`theta_max`] of the hypotheses.
pub(crate) fn check_scale_with(
    world: &World,
    theta_max: f32,
    beta: f32,
    obs: &Observation<'_>,
) -> Result<(), Error> {
    let per_landing = theta_max + world.goal_reward().abs();
    let ret = match *obs {
        Observation::Demonstrations(_) => world.horizon() as f32 * per_landing,
        Observation::Comparison { a, b, .. } => (a.len() + b.len()) as f32 * per_landing,
        Observation::EStop { traj, .. } => traj.len() as f32 * per_landing,
        Observation::Choice { options, .. } => options
            .iter()
            .map(|o| {
                o.phi.abs().element_sum() * theta_max + o.goal.abs() * world.goal_reward().abs()
            })
            .fold(0.0f32, f32::max),
    };
    let scaled = beta * ret;
    if scaled.is_nan() || scaled > MAX_SCALED_RETURN {
        return Err(Error::NotFinite);
    }
    if matches!(obs, Observation::Demonstrations(_))
        && beta > 0.0
        && world.horizon() as f32 * core::f32::consts::LN_2 * 2.0 / beta > MAX_SCALED_RETURN
    {
        return Err(Error::Beta);
    }
    Ok(())
}

/// Demonstrations: one backward pass per block of [`LANES`] hypotheses; at
/// each time `t` the log-policy is read at the demonstrations' own `s_t`.
/// Inputs validated by the caller; `ws` holds `3 * S` lanes.
pub(crate) fn demonstrations(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    #[cfg(feature = "std")]
    {
        if demonstrations_threaded(world, thetas, beta, demos, out) {
            return;
        }
    }
    demonstrations_serial(world, thetas, beta, demos, ws, out);
}

/// Hypotheses below which one thread is faster than spawning more.
#[cfg(feature = "std")]
const MIN_PARALLEL_HYPOTHESES: usize = 64;

/// [`demonstrations`] on several threads, whole lane blocks per thread (so
/// that each hypothesis sits in the same block arrangement as in the serial
/// pass), each with its own workspace on its stack. Returns false (and does
/// nothing) when one thread would do.
#[cfg(feature = "std")]
fn demonstrations_threaded(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    out: &mut [f32],
) -> bool {
    let n_threads = crate::parallel::threads().min(thetas.len() / MIN_PARALLEL_HYPOTHESES);
    if n_threads <= 1 {
        return false;
    }
    let blocks = thetas.len().div_ceil(LANES);
    let per_thread = blocks.div_ceil(n_threads) * LANES;
    crate::parallel::zip_chunks(thetas, out, per_thread, |th, o| {
        let mut ws = plan::workspace();
        demonstrations_serial(world, th, beta, demos, &mut ws, o);
    });
    true
}

/// [`demonstrations`] on the calling thread.
pub(crate) fn demonstrations_serial(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    demonstrations_blocks(world, thetas, beta, demos, ws, out, true);
}

/// Add the summed log-likelihood of validated demonstrations under each of
/// `thetas` (one rationality `beta`) to `out`, block by block on the calling
/// thread with the portable pass: no run-time SIMD dispatch even with the
/// `std` feature, so what a C host or a firmware runs (the same bits as the
/// dispatched pass). `ws` holds [`plan::workspace_len`] lanes.
pub fn demonstrations_portable(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
) {
    demonstrations_blocks(world, thetas, beta, demos, ws, out, false);
}

/// The blocks of one update share the cells their passes need: found once.
fn demonstrations_blocks(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    demos: &[Trajectory],
    ws: &mut [Lanes],
    out: &mut [f32],
    dispatch: bool,
) {
    let rows = demo_rows(world, demos);
    for (block, out_block) in thetas.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let params = LaneParams::block(block, beta);
        let spec = &PlanSpec::UNBIASED;
        let acc = demo_lanes(world, &params, spec, demos, &rows, ws, dispatch);
        for (o, a) in out_block.iter_mut().zip(acc) {
            *o += a;
        }
    }
}

/// Summed log-likelihood of validated demonstrations for one block of lanes
/// (hypotheses, or beta values of one hypothesis) under a planner. The pass
/// plans only the rows of the grid the demonstrations' log-policies depend on,
/// so `ws` holds no meaningful `V_0` afterwards.
pub fn demonstrations_lanes(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    demos: &[Trajectory],
    ws: &mut [Lanes],
) -> Lanes {
    let rows = demo_rows(world, demos);
    demo_lanes(world, params, spec, demos, &rows, ws, true)
}

/// [`demonstrations_lanes`] on the portable pass: no run-time SIMD dispatch
/// even with the `std` feature (what a C host or a firmware runs; same bits).
pub fn demonstrations_lanes_portable(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    demos: &[Trajectory],
    ws: &mut [Lanes],
) -> Lanes {
    let rows = demo_rows(world, demos);
    demo_lanes(world, params, spec, demos, &rows, ws, false)
}

/// The cells each `V_t` is needed on for the demonstrations' likelihood.
fn demo_rows(world: &World, demos: &[Trajectory]) -> plan::RowSpans {
    let mut rows = plan::RowSpans::empty();
    rows.add_all(world, demos.iter());
    rows
}

#[inline(always)]
fn demo_lanes(
    world: &World,
    params: &LaneParams,
    spec: &PlanSpec,
    demos: &[Trajectory],
    rows: &plan::RowSpans,
    ws: &mut [Lanes],
    dispatch: bool,
) -> Lanes {
    let mut acc = [0.0f32; LANES];
    let visit = |t: usize, view: &plan::StepView<'_>| {
        for d in demos.iter().filter(|d| t < d.len()) {
            let (s, _, a) = d.step(t);
            let lp = view.log_policy(s);
            let la = lp[a & 3];
            for l in 0..LANES {
                acc[l] += la[l];
            }
        }
    };
    let _ = if dispatch {
        plan::soft_backward_rows(world, params, spec, ws, rows, visit)
    } else {
        plan::backward_rows(world, params, spec, ws, rows, visit)
    };
    acc
}

/// Comparison: `log sigma(beta (r_win - r_lose))` per hypothesis, a block of
/// [`LANES`] hypotheses at a time: their thetas transposed into colour rows
/// (one multiply-add per colour for the block's dot products), then the
/// log-sigmoid of [`math::log_sigmoid4`] on the block, staged over chunks
/// (see [`math::log_sigmoid_quads`]). Runs on the best block type the CPU
/// has ([`math::run_kernel`]; the same bits on each).
pub(crate) fn comparison(
    thetas: &[Vec4],
    beta: f32,
    win: &Features,
    lose: &Features,
    goal_reward: f32,
    out: &mut [f32],
) {
    math::run_kernel(ComparisonLik {
        thetas,
        d: (win.phi - lose.phi) * beta,
        d_goal: beta * (goal_reward * (win.goal - lose.goal)),
        out,
    });
}

/// Blocks per stage of the comparison likelihood.
const COMPARISON_STAGE: usize = 16;

/// [`comparison`]'s kernel: adds `log sigma(theta_i . d + d_goal)` to `out[i]`.
struct ComparisonLik<'a> {
    thetas: &'a [Vec4],
    d: Vec4,
    d_goal: f32,
    out: &'a mut [f32],
}

impl BlockKernel for ComparisonLik<'_> {
    type Output = ();

    #[inline(always)]
    fn run<B: KernelBlock>(self) {
        let d: [B; 4] = core::array::from_fn(|c| B::splat(self.d[c]));
        let dg = B::splat(self.d_goal);
        let x_of = |th: &[Vec4; LANES]| {
            let r = B::rows(th);
            r[0].mul(d[0])
                .add(r[1].mul(d[1]))
                .add(r[2].mul(d[2]))
                .add(r[3].mul(d[3]))
                .add(dg)
        };
        let (blocks, rest) = self.thetas.as_chunks::<LANES>();
        let (out_blocks, out_rest) = self.out.as_chunks_mut::<LANES>();
        let mut x = [B::splat(0.0); COMPARISON_STAGE];
        let mut e = [B::splat(0.0); COMPARISON_STAGE];
        for (t, o) in blocks
            .chunks(COMPARISON_STAGE)
            .zip(out_blocks.chunks_mut(COMPARISON_STAGE))
        {
            for (xi, th) in x.iter_mut().zip(t) {
                *xi = x_of(th);
            }
            for (ei, xi) in e.iter_mut().zip(x.iter()).take(t.len()) {
                *ei = math::exp_neg_abs_block(*xi);
            }
            for ((ob, xi), ei) in o.iter_mut().zip(x.iter()).zip(e.iter()) {
                B::load(ob)
                    .add(math::log_sigmoid_tail_block(*xi, *ei))
                    .store(ob);
            }
        }
        if !rest.is_empty() {
            let th: [Vec4; LANES] =
                core::array::from_fn(|i| rest.get(i).copied().unwrap_or(Vec4::ZERO));
            let xi = x_of(&th);
            let mut ls = [0.0f32; LANES];
            math::log_sigmoid_tail_block(xi, math::exp_neg_abs_block(xi)).store(&mut ls);
            for (o, v) in out_rest.iter_mut().zip(ls) {
                *o += v;
            }
        }
    }
}

/// `log sigma(x) = -softplus(-x) = min(x, 0) - ln(1 + e^{-|x|})`, per lane
/// ([`math::log_sigmoid4`] on each quad).
#[inline]
pub fn log_sigmoid_lanes(x: &Lanes) -> Lanes {
    let mut out = [0.0f32; LANES];
    store(&mut out, &math::map1(&load(x), math::log_sigmoid4));
    out
}

/// Largest `|beta r|` of a prefix return for which e-stops use products of
/// per-colour exponentials (no overflow or denormals in f32).
const ESTOP_PRODUCT_LIMIT: f32 = 80.0;

/// E-stop: `beta r(xi_{0:stop}) - log sum_t exp(beta r(xi_{0:t}))`.
///
/// Prefix returns grow by one landing per step, so with `z_c = exp(beta theta_c)`
/// every term is the previous one times the `z` of the colour landed on: four
/// exponentials per hypothesis instead of `L + 1`, four blocks of [`LANES`]
/// hypotheses (colours transposed into rows) at a time, on the best block
/// type the CPU has ([`math::run_kernel`]; the same bits on each). Used while
/// `beta * sum_c n_c |theta_c|` (`n_c` the landings on `c`, a bound on every
/// prefix return) stays below [`ESTOP_PRODUCT_LIMIT`] for the whole group;
/// otherwise the max-subtracted general choice. Inputs validated by the caller.
pub(crate) fn estop(
    world: &World,
    thetas: &[Vec4],
    beta: f32,
    traj: &Trajectory,
    stop: usize,
    out: &mut [f32],
) {
    let mut prefix = [Features::ZERO; MAX_OPTIONS];
    let Ok(n) = world.prefix_features(traj, 1.0, &mut prefix) else {
        return;
    };
    let Some(pick) = prefix.get(stop).copied() else {
        return;
    };
    let goal_reward = world.goal_reward();
    // Landing code per step: colour 0..4, or 4 for the goal; and the counts.
    let mut codes = [0u8; MAX_HORIZON];
    let mut counts = [0.0f32; 5];
    for (t, c) in codes.iter_mut().enumerate().take(traj.len()) {
        let (_, to, _) = traj.step(t);
        *c = if to == world.goal() {
            4
        } else {
            world.colour(to) as u8 & 3
        };
        if let Some(k) = counts.get_mut(*c as usize) {
            *k += 1.0;
        }
    }
    let codes = &codes[..traj.len()];
    let n_colours = Vec4::new(counts[0], counts[1], counts[2], counts[3]);
    let goal_bound = counts[4] * (beta * goal_reward).abs();
    let z_goal = Vec4::splat(math::exp(beta * goal_reward));
    let pick_goal = Vec4::splat(beta * goal_reward * pick.goal);
    let pick_phi = pick.phi * beta;
    let ctx = EstopLanes {
        beta,
        goal_reward,
        codes,
        counts,
        n_colours,
        goal_bound,
        z_goal,
        pick_phi,
        pick_goal,
        prefix: prefix.get(..n).unwrap_or(&[]),
        pick,
    };
    math::run_kernel(EstopLik {
        ctx: &ctx,
        thetas,
        out,
    });
}

/// Blocks per group of [`EstopLik`]: four independent chains of running
/// products in flight (a multiply's latency is three cycles).
const ESTOP_BLOCKS: usize = 4;

/// [`estop`]'s kernel, written once over [`KernelBlock`]: groups of
/// [`ESTOP_BLOCKS`] blocks of [`LANES`] hypotheses, a last partial group
/// padded with copies of its first block, a partial last block with zero
/// rewards (their results are not written).
struct EstopLik<'a> {
    ctx: &'a EstopLanes<'a>,
    thetas: &'a [Vec4],
    out: &'a mut [f32],
}

impl BlockKernel for EstopLik<'_> {
    type Output = ();

    #[inline(always)]
    fn run<B: KernelBlock>(self) {
        let (blocks, rest) = self.thetas.as_chunks::<LANES>();
        let (out_blocks, out_rest) = self.out.as_chunks_mut::<LANES>();
        for (g, o) in blocks
            .chunks(ESTOP_BLOCKS)
            .zip(out_blocks.chunks_mut(ESTOP_BLOCKS))
        {
            // A whole group is read in place; only the last, partial one
            // is copied out and padded.
            let padded;
            let group = match <&[[Vec4; LANES]; ESTOP_BLOCKS]>::try_from(g) {
                Ok(group) => group,
                Err(_) => {
                    let first = g.first().copied().unwrap_or([Vec4::ZERO; LANES]);
                    padded = core::array::from_fn(|k| g.get(k).copied().unwrap_or(first));
                    &padded
                }
            };
            let lp = estop_blocks::<B>(self.ctx, group);
            for (ob, v) in o.iter_mut().zip(lp) {
                B::load(ob).add(v).store(ob);
            }
        }
        if !rest.is_empty() {
            let th: [Vec4; LANES] =
                core::array::from_fn(|i| rest.get(i).copied().unwrap_or(Vec4::ZERO));
            let lp = estop_blocks::<B>(self.ctx, &[th; ESTOP_BLOCKS]);
            let mut v = [0.0f32; LANES];
            lp[0].store(&mut v);
            for (o, x) in out_rest.iter_mut().zip(v) {
                *o += x;
            }
        }
    }
}

/// Log-likelihoods of an e-stop for [`ESTOP_BLOCKS`] blocks of hypotheses:
/// running products while every lane's bound `beta sum_c n_c |theta_c|`
/// stays below [`ESTOP_PRODUCT_LIMIT`], else the general choice per block.
#[inline(always)]
fn estop_blocks<B: KernelBlock>(
    ctx: &EstopLanes<'_>,
    group: &[[Vec4; LANES]; ESTOP_BLOCKS],
) -> [B; ESTOP_BLOCKS] {
    // Loops, not closures (`from_fn`, `all`): a closure that is not inlined
    // would be compiled without AVX2 and call every block operation.
    let beta = B::splat(ctx.beta);
    let zero = B::splat(0.0);
    let mut rows = [[zero; 4]; ESTOP_BLOCKS];
    for (r, th) in rows.iter_mut().zip(group) {
        *r = B::rows(th);
    }
    let (limit, goal_bound) = (B::splat(ESTOP_PRODUCT_LIMIT), B::splat(ctx.goal_bound));
    let mut safe = true;
    for r in &rows {
        let mut bound = zero;
        for (c, (rc, nc)) in r.iter().zip(ctx.n_colours.to_array()).enumerate() {
            let term = rc.abs().mul(B::splat(nc));
            bound = if c == 0 { term } else { bound.add(term) };
        }
        safe &= bound.mul(beta).add(goal_bound).all_le(limit);
    }
    if !safe {
        let mut out = [zero; ESTOP_BLOCKS];
        for (o, th) in out.iter_mut().zip(group) {
            let lp = choice_lanes(th, ctx.beta, ctx.prefix, &ctx.pick, ctx.goal_reward);
            *o = B::load(&lp);
        }
        return out;
    }
    // z[code][block], code 4 the goal; colours that never occur stay 1.
    let one = B::splat(1.0);
    let mut z = [[one; ESTOP_BLOCKS]; 8];
    for (c, zc) in z.iter_mut().enumerate().take(4) {
        if ctx.counts.get(c).is_some_and(|&k| k > 0.0) {
            for (zk, r) in zc.iter_mut().zip(&rows) {
                *zk = math::exp_block(r[c].mul(beta));
            }
        }
    }
    z[4] = [B::splat(ctx.z_goal.x); ESTOP_BLOCKS];
    // Scalars, not arrays: LLVM keeps these eight chains in registers.
    let (mut t0, mut t1, mut t2, mut t3) = (one, one, one, one);
    let (mut s0, mut s1, mut s2, mut s3) = (one, one, one, one);
    for &c in ctx.codes {
        let zc = &z[(c & 7) as usize];
        t0 = t0.mul(zc[0]);
        t1 = t1.mul(zc[1]);
        t2 = t2.mul(zc[2]);
        t3 = t3.mul(zc[3]);
        s0 = s0.add(t0);
        s1 = s1.add(t1);
        s2 = s2.add(t2);
        s3 = s3.add(t3);
    }
    let sum = [s0, s1, s2, s3];
    let pick_goal = B::splat(ctx.pick_goal.x);
    let mut out = [zero; ESTOP_BLOCKS];
    for ((o, r), sk) in out.iter_mut().zip(&rows).zip(sum) {
        let mut ret = pick_goal;
        for (rc, pc) in r.iter().zip(ctx.pick_phi.to_array()) {
            ret = rc.mul(B::splat(pc)).add(ret);
        }
        *o = ret.sub(sk.ln());
    }
    out
}

/// What every group of an e-stop likelihood shares.
struct EstopLanes<'c> {
    beta: f32,
    goal_reward: f32,
    codes: &'c [u8],
    counts: [f32; 5],
    n_colours: Vec4,
    goal_bound: f32,
    z_goal: Vec4,
    pick_phi: Vec4,
    pick_goal: Vec4,
    prefix: &'c [Features],
    pick: Features,
}

/// General choice: `beta r_j - log sum_k exp(beta r_k)` per hypothesis.
pub(crate) fn choice(
    thetas: &[Vec4],
    beta: f32,
    options: &[Features],
    chosen: usize,
    goal_reward: f32,
    out: &mut [f32],
) {
    let Some(pick) = options.get(chosen) else {
        return;
    };
    for (block, out_block) in thetas.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let mut th = [Vec4::ZERO; LANES];
        for (t, b) in th.iter_mut().zip(block) {
            *t = *b;
        }
        let lp = choice_lanes(&th, beta, options, pick, goal_reward);
        for (o, v) in out_block.iter_mut().zip(lp) {
            *o += v;
        }
    }
}

/// Log-probability of option `pick` among `options` (at most
/// [`MAX_OPTIONS`]; more are ignored) for a block of hypotheses.
#[inline]
pub fn choice_lanes(
    th: &[Vec4; LANES],
    beta: f32,
    options: &[Features],
    pick: &Features,
    goal_reward: f32,
) -> Lanes {
    // Colour weights as rows over the block (structure of arrays).
    let mut rows = [[0.0f32; LANES]; 4];
    for (l, t) in th.iter().enumerate() {
        for (c, row) in rows.iter_mut().enumerate() {
            row[l] = t[c];
        }
    }
    let rows = rows.map(|r| load(&r));
    let ret = |f: &Features| -> Quads {
        let g = beta * goal_reward * f.goal;
        let mut acc = [Vec4::splat(g); QUADS];
        for (c, row) in rows.iter().enumerate() {
            let w = beta * f.phi[c];
            acc = map2(&acc, row, |a, r| a + r * w);
        }
        acc
    };
    let n = options.len().min(MAX_OPTIONS);
    let mut scaled = [[0.0f32; LANES]; MAX_OPTIONS];
    let mut m = [Vec4::NEG_INFINITY; QUADS];
    for (slot, f) in scaled.iter_mut().zip(options) {
        let r = ret(f);
        m = map2(&m, &r, Vec4::max);
        store(slot, &r);
    }
    for slot in scaled.iter_mut().take(n) {
        store(slot, &map2(&load(slot), &m, |r, m| r - m));
    }
    let flat = scaled.as_flattened_mut();
    let used = flat.len().min(n * LANES);
    for x in flat.iter_mut().take(used) {
        *x = math::fast_exp(*x);
    }
    let mut sum = [Vec4::ZERO; QUADS];
    for slot in scaled.iter().take(n) {
        sum = map2(&sum, &load(slot), |a, b| a + b);
    }
    let mut sum_l = [0.0f32; LANES];
    store(&mut sum_l, &sum);
    let lse = load(&math::ln_lanes(&sum_l));
    let rp = ret(pick);
    let lp = map2(&map2(&rp, &m, |a, b| a - b), &lse, |a, b| a - b);
    let mut out = [0.0f32; LANES];
    store(&mut out, &lp);
    out
}

/// Scalar reference: `log P(A preferred)` for one hypothesis.
pub fn comparison_log_prob(beta: f32, r_a: f32, r_b: f32) -> f32 {
    math::log_sigmoid(beta * (r_a - r_b))
}

/// Scalar reference: `log P(j)` of a softmax choice over returns `r`.
pub fn choice_log_prob(beta: f32, returns: &[f32], j: usize) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for &r in returns {
        m = m.max(beta * r);
    }
    let s: f32 = returns.iter().map(|&r| math::exp(beta * r - m)).sum();
    returns
        .get(j)
        .map_or(f32::NEG_INFINITY, |&r| beta * r - m - math::ln(s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posterior::super_fibonacci;
    use crate::world::random_colours;

    fn paper() -> World {
        let mut colours = [0u8; 100];
        random_colours(5, &mut colours);
        World::paper(&colours)
    }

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
        t
    }

    /// The comparison likelihood on the run-time selected block equals the
    /// portable copy bit for bit (a partial last block included) and the
    /// f64 log-sigmoid.
    #[test]
    fn comparison_kernel_gives_the_same_bits_on_every_block_type() {
        let mut thetas = [Vec4::ZERO; 203];
        super_fibonacci(&mut thetas);
        let win = Features {
            phi: Vec4::new(3.0, 9.0, 1.0, 6.0),
            goal: 1.0,
        };
        let lose = Features {
            phi: Vec4::new(7.0, 2.0, 5.0, 4.0),
            goal: 0.0,
        };
        for beta in [1e-3f32, 0.5, 4.0, 1e3] {
            let kernel = |out| ComparisonLik {
                thetas: &thetas,
                d: (win.phi - lose.phi) * beta,
                d_goal: beta * (0.7 * (win.goal - lose.goal)),
                out,
            };
            let (mut a, mut p) = ([0.25f32; 203], [0.25f32; 203]);
            math::run_kernel(kernel(&mut a));
            math::run_kernel_portable(kernel(&mut p));
            for ((x, y), th) in a.iter().zip(&p).zip(&thetas) {
                assert_eq!(x.to_bits(), y.to_bits(), "beta {beta}");
                let r = f64::from(th.dot(win.phi - lose.phi)) + 0.7;
                let z = f64::from(beta) * r;
                let want = 0.25 + z.min(0.0) - (-z.abs()).exp().ln_1p();
                assert!((f64::from(*y) - want).abs() < 1e-5 * want.abs().max(1.0));
            }
        }
    }

    /// The e-stop likelihood on the run-time selected block equals the
    /// portable copy bit for bit, on the products and (large beta) the
    /// general choice, with partial groups and a partial last block.
    #[test]
    fn estop_kernel_gives_the_same_bits_on_every_block_type() {
        let world = paper();
        let mut thetas = [Vec4::ZERO; 203];
        super_fibonacci(&mut thetas);
        let traj = walk(
            &world,
            0,
            &[3, 1, 3, 3, 1, 1, 2, 3, 1, 1, 3, 3, 1, 3, 3, 1, 1, 3],
        );
        let mut prefix = [Features::ZERO; MAX_OPTIONS];
        let n = world.prefix_features(&traj, 1.0, &mut prefix).unwrap();
        let mut codes = [0u8; MAX_HORIZON];
        let mut counts = [0.0f32; 5];
        for (t, c) in codes.iter_mut().enumerate().take(traj.len()) {
            *c = world.colour(traj.step(t).1) as u8;
            counts[*c as usize] += 1.0;
        }
        for beta in [0.4f32, 2.0, 50.0] {
            let pick = prefix[7];
            let ctx = EstopLanes {
                beta,
                goal_reward: 0.0,
                codes: &codes[..traj.len()],
                counts,
                n_colours: Vec4::new(counts[0], counts[1], counts[2], counts[3]),
                goal_bound: 0.0,
                z_goal: Vec4::ONE,
                pick_phi: pick.phi * beta,
                pick_goal: Vec4::ZERO,
                prefix: &prefix[..n],
                pick,
            };
            let (mut a, mut p) = ([0.0f32; 203], [0.0f32; 203]);
            math::run_kernel(EstopLik {
                ctx: &ctx,
                thetas: &thetas,
                out: &mut a,
            });
            math::run_kernel_portable(EstopLik {
                ctx: &ctx,
                thetas: &thetas,
                out: &mut p,
            });
            for (x, y) in a.iter().zip(&p) {
                assert_eq!(x.to_bits(), y.to_bits(), "beta {beta}");
                assert!(*y < 0.0);
            }
        }
    }

    #[test]
    fn estop_products_equal_the_f64_softmax_over_prefix_returns() {
        let world = paper();
        let mut thetas = [Vec4::ZERO; 37];
        super_fibonacci(&mut thetas);
        let traj = walk(
            &world,
            0,
            &[3, 1, 3, 3, 1, 1, 2, 3, 1, 1, 3, 3, 1, 3, 3, 1, 1, 3],
        );
        for beta in [0.0f32, 0.4, 2.0, 50.0] {
            for stop in [0, 7, traj.len()] {
                let mut out = [0.0f32; 37];
                estop(&world, &thetas, beta, &traj, stop, &mut out);
                for (th, got) in thetas.iter().zip(out) {
                    let mut r = [0.0f64; MAX_OPTIONS];
                    let mut acc = 0.0f64;
                    for t in 0..traj.len() {
                        let (from, to, _) = traj.step(t);
                        acc += f64::from(world.landing_reward(*th, from, to));
                        r[t + 1] = acc;
                    }
                    let r = &r[..traj.len() + 1];
                    let b = f64::from(beta);
                    let m = r.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(b * x));
                    let lse = m + r.iter().map(|&x| (b * x - m).exp()).sum::<f64>().ln();
                    let want = b * r[stop] - lse;
                    assert!(
                        (f64::from(got) - want).abs() < 1e-4 * want.abs().max(1.0),
                        "beta {beta} stop {stop}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

#[cfg(all(test, feature = "std"))]
mod threaded_tests {
    use super::*;
    use crate::parallel::set_threads;
    use crate::parallel::tests::hold_thread_count;
    use crate::posterior::super_fibonacci;
    use crate::rng::SplitMix64;
    use crate::world::random_colours;
    use crate::{plan::Agent, sample};

    #[test]
    fn threaded_demonstration_likelihoods_equal_the_serial_ones_bit_for_bit() {
        let _held = hold_thread_count();
        let mut colours = [0u8; 100];
        random_colours(3, &mut colours);
        let world = World::paper(&colours);
        let mut thetas = std::vec![Vec4::ZERO; 203];
        super_fibonacci(&mut thetas);
        let mut ws = std::boxed::Box::new(plan::workspace());
        let mut table = std::vec![0.0f32; plan::value_table_len(&world)];
        let mut rng = SplitMix64::new(11);
        let demo = sample::demonstration(
            &world,
            &Agent::new(thetas[5], 2.0),
            17,
            &mut ws[..],
            &mut table,
            &mut rng,
        )
        .unwrap();
        let demos = [demo];
        let mut serial = std::vec![0.0f32; thetas.len()];
        demonstrations_serial(&world, &thetas, 1.5, &demos, &mut ws[..], &mut serial);
        for n in [2, 3, 4] {
            set_threads(n);
            let mut par = std::vec![0.0f32; thetas.len()];
            assert!(demonstrations_threaded(
                &world, &thetas, 1.5, &demos, &mut par
            ));
            for (a, b) in serial.iter().zip(&par) {
                assert_eq!(a.to_bits(), b.to_bits(), "{n} threads");
            }
        }
        set_threads(0);
    }
}
