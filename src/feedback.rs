//! Likelihoods of the feedback types (MODEL.md §5), in log space, for blocks of
//! hypotheses in SIMD lanes.
//!
//! Each function adds `log P(observation | theta_i, beta)` to `out[i]` for every
//! hypothesis `i`; the inputs must have been validated (see
//! [`Observation::check`]). Nothing here allocates or builds a table over
//! time: a demonstration streams over hypotheses, one backward pass per block.

use crate::error::{check_beta, Error};
use crate::math::{self, load, map2, store, Lanes, Quads, LANES, QUADS};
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
                    return Err(Error::ChoiceOutOfRange {
                        choice: stop,
                        options: traj.len() + 1,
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
    check_beta(beta)?;
    obs.check(world)?;
    check_scale(world, thetas, beta, obs)?;
    if out.len() != thetas.len() {
        return Err(Error::LengthMismatch {
            expected: thetas.len(),
            got: out.len(),
        });
    }
    match *obs {
        Observation::Demonstrations(demos) => {
            let needed = plan::workspace_len(world);
            if ws.len() < needed {
                return Err(Error::BufferTooSmall {
                    needed,
                    got: ws.len(),
                });
            }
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
    Ok(())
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
    let theta_max = acc[0].max(acc[1]).max(acc[2].max(acc[3])).max_element();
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
        if crate::parallel::demonstrations(world, thetas, beta, demos, out) {
            return;
        }
    }
    demonstrations_serial(world, thetas, beta, demos, ws, out);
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

/// Comparison: `log sigma(beta (r_win - r_lose))` per hypothesis, four
/// hypotheses at a time: their thetas transposed into colour rows (one
/// multiply-add per colour for four dot products), then [`math::log_sigmoid4`].
pub(crate) fn comparison(
    thetas: &[Vec4],
    beta: f32,
    win: &Features,
    lose: &Features,
    goal_reward: f32,
    out: &mut [f32],
) {
    let d = (win.phi - lose.phi) * beta;
    let d_goal = Vec4::splat(beta * (goal_reward * (win.goal - lose.goal)));
    let x_of = |t: &[Vec4; 4]| {
        let rows = glam::Mat4::from_cols(t[0], t[1], t[2], t[3]).transpose();
        rows.x_axis * d.x + rows.y_axis * d.y + rows.z_axis * d.z + rows.w_axis * d.w + d_goal
    };
    let (quads, rest) = thetas.as_chunks::<4>();
    let (out_quads, out_rest) = out.as_chunks_mut::<4>();
    let mut x = [Vec4::ZERO; math::STAGE_QUADS];
    for (t, o) in quads
        .chunks(math::STAGE_QUADS)
        .zip(out_quads.chunks_mut(math::STAGE_QUADS))
    {
        for (xq, tq) in x.iter_mut().zip(t) {
            *xq = x_of(tq);
        }
        let xs = x.get_mut(..t.len()).unwrap_or(&mut []);
        math::log_sigmoid_quads(xs);
        for (oq, v) in o.iter_mut().zip(xs.iter()) {
            *oq = (Vec4::from_array(*oq) + *v).to_array();
        }
    }
    if !rest.is_empty() {
        let t: [Vec4; 4] = core::array::from_fn(|i| rest.get(i).copied().unwrap_or(Vec4::ZERO));
        let ls = math::log_sigmoid4(x_of(&t)).to_array();
        for (o, v) in out_rest.iter_mut().zip(ls) {
            *o += v;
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

/// Hypotheses per group of the e-stop likelihood: four quads whose running
/// products are independent chains.
const ESTOP_GROUP: usize = 16;

/// E-stop: `beta r(xi_{0:stop}) - log sum_t exp(beta r(xi_{0:t}))`.
///
/// Prefix returns grow by one landing per step, so with `z_c = exp(beta theta_c)`
/// every term is the previous one times the `z` of the colour landed on: four
/// exponentials per hypothesis instead of `L + 1`, sixteen hypotheses (four
/// quads, colours transposed into rows) at a time. Used while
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
    // Whole quads in groups of four, then the last (padded) quad.
    let (quads, rest) = thetas.as_chunks::<4>();
    let (out_quads, out_rest) = out.as_chunks_mut::<4>();
    for (g, o) in quads
        .chunks(ESTOP_GROUP / 4)
        .zip(out_quads.chunks_mut(ESTOP_GROUP / 4))
    {
        let first = g.first().copied().unwrap_or([Vec4::ZERO; 4]);
        let group: [[Vec4; 4]; 4] = core::array::from_fn(|q| g.get(q).copied().unwrap_or(first));
        let lp = estop_group(&ctx, &group);
        for (oq, v) in o.iter_mut().zip(lp) {
            *oq = (Vec4::from_array(*oq) + v).to_array();
        }
    }
    if let Some(&t0) = rest.first() {
        let quad: [Vec4; 4] = core::array::from_fn(|i| rest.get(i).copied().unwrap_or(t0));
        let lp = estop_group(&ctx, &[quad; 4]);
        for (o, v) in out_rest.iter_mut().zip(lp[0].to_array()) {
            *o += v;
        }
    }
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

/// Log-likelihoods of an e-stop for four quads of hypotheses.
#[inline(always)]
fn estop_group(ctx: &EstopLanes<'_>, group: &[[Vec4; 4]; 4]) -> [Vec4; 4] {
    let beta = ctx.beta;
    let rows: [glam::Mat4; 4] = core::array::from_fn(|q| {
        let t = &group[q];
        glam::Mat4::from_cols(t[0], t[1], t[2], t[3]).transpose()
    });
    let n = ctx.n_colours;
    let safe = rows.iter().all(|r| {
        let bound = (r.x_axis.abs() * n.x
            + r.y_axis.abs() * n.y
            + r.z_axis.abs() * n.z
            + r.w_axis.abs() * n.w)
            * beta
            + ctx.goal_bound;
        bound.cmple(Vec4::splat(ESTOP_PRODUCT_LIMIT)).all()
    });
    if !safe {
        return core::array::from_fn(|q| {
            let t = &group[q];
            let tb: [Vec4; LANES] = core::array::from_fn(|l| t[l % 4]);
            let lp = choice_lanes(&tb, beta, ctx.prefix, &ctx.pick, ctx.goal_reward);
            Vec4::new(lp[0], lp[1], lp[2], lp[3])
        });
    }
    // z[code][quad], code 4 the goal; colours that never occur stay 1.
    let mut z = [[Vec4::ONE; 4]; 8];
    for (c, zc) in z.iter_mut().enumerate().take(4) {
        if ctx.counts.get(c).is_some_and(|&k| k > 0.0) {
            for (q, r) in rows.iter().enumerate() {
                zc[q] = math::exp4(r.col(c) * beta);
            }
        }
    }
    z[4] = [ctx.z_goal; 4];
    // Scalars, not arrays: LLVM keeps these eight chains in registers.
    let (mut t0, mut t1, mut t2, mut t3) = (Vec4::ONE, Vec4::ONE, Vec4::ONE, Vec4::ONE);
    let (mut s0, mut s1, mut s2, mut s3) = (Vec4::ONE, Vec4::ONE, Vec4::ONE, Vec4::ONE);
    for &c in ctx.codes {
        let zc = &z[(c & 7) as usize];
        t0 *= zc[0];
        t1 *= zc[1];
        t2 *= zc[2];
        t3 *= zc[3];
        s0 += t0;
        s1 += t1;
        s2 += t2;
        s3 += t3;
    }
    let sum = [s0, s1, s2, s3];
    let p = ctx.pick_phi;
    core::array::from_fn(|q| {
        let r = &rows[q];
        let ret = r.x_axis * p.x + r.y_axis * p.y + r.z_axis * p.z + r.w_axis * p.w + ctx.pick_goal;
        ret - math::ln4(sum[q])
    })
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
