//! What every experiment does: worlds and people per seed, random designs,
//! calibration and beta fitting, and the posterior under a chosen beta (and,
//! for the Oracle, under the person's true, possibly biased, model).

use super::{derive, Config};
use betafit::feedback::{self, Observation, Preference};
use betafit::feedback::{Answer, Query};
use betafit::fit::{
    fit_bayes, fit_mle, BayesFit, BetaGrid, BetaRange, CalibrationObservation, MleFit,
};
use betafit::metrics::{regret, reward_mse};
use betafit::plan::{self, LaneParams, PlanSpec};
use betafit::posterior::{normalise, summarise, super_fibonacci};
use betafit::rand_core::RngCore;
use betafit::rng::{uniform, SplitMix64};
use betafit::sim::SimulatedHuman;
use betafit::world::{random_colours, Features};
use betafit::{sample, FeedbackType, Lanes, Trajectory, Vec4, World, MAX_OPTIONS};

/// The three feedback types of the paper's experiments.
pub const TYPES: [FeedbackType; 3] = [
    FeedbackType::Demonstration,
    FeedbackType::Comparison,
    FeedbackType::EStop,
];

/// The assumed beta when none is fitted (§11).
pub const DEFAULT_BETA: f32 = 1.0;

/// Calibration rewards and observations per reward (§11: 4 x 5).
pub const CAL_REWARDS: usize = 4;
/// Calibration observations per reward.
pub const CAL_PER_REWARD: usize = 5;
/// Observations for inference (§11: 5).
pub const INFER_OBS: usize = 5;

/// Part of the seed of a scenario's world.
const WORLD: u64 = 0x0077_6f72_6c64;
/// Part of the seed of a scenario's true reward.
const TRUTH: u64 = 0x0074_7275_7468;

/// Short name of a feedback type (CSV label).
pub fn type_name(kind: FeedbackType) -> &'static str {
    match kind {
        FeedbackType::Demonstration => "demonstration",
        FeedbackType::Comparison => "comparison",
        FeedbackType::EStop => "e-stop",
        FeedbackType::Choice => "choice",
    }
}

/// A number as a label (`0.1`, `10`).
pub fn label(x: f32) -> String {
    format!("{x}")
}

/// Per-thread state: the hypothesis space and planning storage.
pub struct Ctx {
    /// The reward hypotheses (super-Fibonacci, §6).
    pub thetas: Vec<Vec4>,
    /// A planning workspace.
    pub ws: Box<plan::Workspace>,
    /// A value table for sampling demonstrations.
    pub table: Vec<f32>,
}

impl Ctx {
    /// Storage for a run at `cfg`'s scale.
    pub fn new(cfg: &Config) -> Self {
        let mut thetas = vec![Vec4::ZERO; cfg.scale.hypotheses];
        super_fibonacci(&mut thetas);
        let probe = World::paper(&[0; 100]);
        Ctx {
            thetas,
            ws: Box::new(plan::workspace()),
            table: vec![0.0; plan::value_table_len(&probe)],
        }
    }
}

/// The world and true reward of seed index `j` (the same in every cell and experiment).
pub struct Scenario {
    /// The paper's 10 x 10 world with random colours.
    pub world: World,
    /// The true reward, drawn from the hypothesis space.
    pub truth: Vec4,
}

impl Scenario {
    /// Scenario `j` of base seed `seed`.
    pub fn new(ctx: &Ctx, seed: u64, j: usize) -> Self {
        let mut colours = [0u8; 100];
        random_colours(derive(&[seed, WORLD, j as u64]), &mut colours);
        let world = World::paper(&colours);
        let n = ctx.thetas.len() as u64;
        let truth = ctx.thetas[(derive(&[seed, TRUTH, j as u64]) % n) as usize];
        Scenario { world, truth }
    }
}

/// A uniformly random unit vector (a calibration reward).
pub fn random_unit(rng: &mut dyn RngCore) -> Vec4 {
    loop {
        let v = Vec4::new(
            uniform(rng) * 2.0 - 1.0,
            uniform(rng) * 2.0 - 1.0,
            uniform(rng) * 2.0 - 1.0,
            uniform(rng) * 2.0 - 1.0,
        );
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    }
}

/// A uniformly random cell other than the goal.
pub fn random_start(world: &World, rng: &mut dyn RngCore) -> usize {
    let r = (rng.next_u32() as usize) % (world.cells() - 1);
    if r >= world.goal() {
        r + 1
    } else {
        r
    }
}

/// A random walk (the uniform policy, beta = 0) from a random start: the
/// robot trajectories shown for comparisons and e-stops.
pub fn random_walk(ctx: &mut Ctx, world: &World, rng: &mut dyn RngCore) -> Trajectory {
    let start = random_start(world, rng);
    let agent = plan::Agent::new(Vec4::ZERO, 0.0);
    sample::demonstration(world, &agent, start, &mut ctx.ws[..], &mut ctx.table, rng)
        .unwrap_or(Trajectory::at(start as u16))
}

/// One answered query, owned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Item {
    /// A demonstration.
    Demo(Trajectory),
    /// A comparison and its answer.
    Comp {
        /// First trajectory.
        a: Trajectory,
        /// Second trajectory.
        b: Trajectory,
        /// The preferred one.
        preferred: Preference,
    },
    /// An e-stop and its stop time.
    EStop {
        /// The robot's trajectory.
        traj: Trajectory,
        /// The stop time.
        stop: usize,
    },
}

impl Item {
    /// Its feedback type.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Item::Demo(_) => FeedbackType::Demonstration,
            Item::Comp { .. } => FeedbackType::Comparison,
            Item::EStop { .. } => FeedbackType::EStop,
        }
    }
}

/// A random design of `kind` (random start; random walks to compare or stop).
pub enum OwnedDesign {
    /// Demonstrate from a start.
    Demo(usize),
    /// Compare two trajectories.
    Comp(Trajectory, Trajectory),
    /// Stop a trajectory.
    EStop(Trajectory),
}

impl OwnedDesign {
    /// A random design of `kind`.
    pub fn random(ctx: &mut Ctx, world: &World, kind: FeedbackType, rng: &mut dyn RngCore) -> Self {
        match kind {
            FeedbackType::Demonstration => OwnedDesign::Demo(random_start(world, rng)),
            FeedbackType::Comparison => {
                let a = random_walk(ctx, world, rng);
                let b = random_walk(ctx, world, rng);
                OwnedDesign::Comp(a, b)
            }
            _ => OwnedDesign::EStop(random_walk(ctx, world, rng)),
        }
    }

    /// As a query.
    pub fn design(&self) -> Query<'_> {
        match self {
            OwnedDesign::Demo(s) => Query::Demonstration { start: *s },
            OwnedDesign::Comp(a, b) => Query::Comparison { a, b },
            OwnedDesign::EStop(t) => Query::EStop { traj: t },
        }
    }
}

/// `person` answers a random design of `kind` about their own reward.
pub fn ask(
    ctx: &mut Ctx,
    world: &World,
    person: &SimulatedHuman,
    kind: FeedbackType,
    rng: &mut dyn RngCore,
) -> Item {
    let d = OwnedDesign::random(ctx, world, kind, rng);
    answer(ctx, world, person, &d, rng)
}

/// `person` answers design `d`.
pub fn answer(
    ctx: &mut Ctx,
    world: &World,
    person: &SimulatedHuman,
    d: &OwnedDesign,
    rng: &mut dyn RngCore,
) -> Item {
    let ans = person
        .answer(world, &d.design(), &mut ctx.ws[..], &mut ctx.table, rng)
        .expect("a valid design");
    match (d, ans) {
        (_, Answer::Demonstration(t)) => Item::Demo(t),
        (OwnedDesign::Comp(a, b), Answer::Comparison(p)) => Item::Comp {
            a: *a,
            b: *b,
            preferred: p,
        },
        (OwnedDesign::EStop(t), Answer::EStop(stop)) => Item::EStop { traj: *t, stop },
        _ => unreachable!("answer of another type"),
    }
}

/// `n` answers of `kind` to random designs.
pub fn ask_many(
    ctx: &mut Ctx,
    world: &World,
    person: &SimulatedHuman,
    kind: FeedbackType,
    n: usize,
    rng: &mut dyn RngCore,
) -> Vec<Item> {
    (0..n).map(|_| ask(ctx, world, person, kind, rng)).collect()
}

/// Calibration (§11): `CAL_REWARDS` random rewards x `CAL_PER_REWARD`
/// random designs of `kind`, answered by `person` under each reward.
pub fn calibration_set(
    ctx: &mut Ctx,
    world: &World,
    person: &SimulatedHuman,
    kind: FeedbackType,
    rng: &mut dyn RngCore,
) -> Vec<CalibrationObservation> {
    let mut cal = Vec::with_capacity(CAL_REWARDS * CAL_PER_REWARD);
    for _ in 0..CAL_REWARDS {
        let reward = random_unit(rng);
        for _ in 0..CAL_PER_REWARD {
            let d = OwnedDesign::random(ctx, world, kind, rng);
            cal.push(
                person
                    .calibrate(
                        world,
                        reward,
                        &d.design(),
                        &mut ctx.ws[..],
                        &mut ctx.table,
                        rng,
                    )
                    .expect("a valid calibration design"),
            );
        }
    }
    cal
}

/// The MLE (§7a) and the Bayesian estimate (§7b) of a calibration set.
pub fn fit(ctx: &mut Ctx, world: &World, cal: &[CalibrationObservation]) -> (MleFit, BayesFit) {
    let mle = fit_mle(world, cal, BetaRange::DEFAULT, &mut ctx.ws[..]).expect("fit");
    let mut logp = [0.0f32; 61];
    let post = fit_bayes(world, cal, &BetaGrid::DEFAULT, &mut ctx.ws[..], &mut logp).expect("fit");
    (mle, post.summary())
}

/// The fitted beta of `kind` for `person`: the Bayesian median (§7b) of a
/// fresh calibration set. (The median, not the MLE: the MLE of easy
/// comparisons often sits at the bound 1000, see the beta-fit experiment.)
pub fn fitted_beta(
    ctx: &mut Ctx,
    world: &World,
    person: &SimulatedHuman,
    kind: FeedbackType,
    rng: &mut dyn RngCore,
) -> f32 {
    let cal = calibration_set(ctx, world, person, kind, rng);
    fit(ctx, world, &cal).1.median
}

/// Add `log P(item | theta_i, beta)` under planner `spec` to `out[i]`.
/// With [`PlanSpec::UNBIASED`] this is the library's likelihood; otherwise
/// demonstrations are planned with the biased planner (myopia and bias) and
/// comparisons and e-stops weight landing `t` by `gamma_h^t` (§8) — the
/// true model of a biased person, used by the Oracle.
pub fn add_log_likelihoods(
    ctx: &mut Ctx,
    world: &World,
    beta: f32,
    spec: &PlanSpec,
    items: &[Item],
    out: &mut [f32],
) {
    let thetas = &ctx.thetas;
    let demos: Vec<Trajectory> = items
        .iter()
        .filter_map(|i| match i {
            Item::Demo(t) => Some(*t),
            _ => None,
        })
        .collect();
    if !demos.is_empty() {
        if *spec == PlanSpec::UNBIASED {
            feedback::add_log_likelihoods(
                world,
                thetas,
                beta,
                &Observation::Demonstrations(&demos),
                &mut ctx.ws[..],
                out,
            )
            .expect("valid demonstrations");
        } else {
            for (block, o) in thetas
                .chunks(betafit::math::LANES)
                .zip(out.chunks_mut(betafit::math::LANES))
            {
                let params = LaneParams::new(block, &vec![beta; block.len()]).expect("lanes");
                let ll: Lanes =
                    feedback::demonstrations_lanes(world, &params, spec, &demos, &mut ctx.ws[..]);
                for (x, l) in o.iter_mut().zip(ll) {
                    *x += l;
                }
            }
        }
    }
    let g = spec.gamma();
    let gr = world.goal_reward();
    for item in items {
        match *item {
            Item::Demo(_) => {}
            Item::Comp { a, b, preferred } => {
                if g == 1.0 {
                    let obs = Observation::Comparison {
                        a: &a,
                        b: &b,
                        preferred,
                    };
                    feedback::add_log_likelihoods(world, thetas, beta, &obs, &mut ctx.ws[..], out)
                        .expect("valid comparison");
                } else {
                    let (fa, fb) = (world.features(&a, g), world.features(&b, g));
                    let (win, lose) = match preferred {
                        Preference::A => (fa, fb),
                        Preference::B => (fb, fa),
                    };
                    for (o, th) in out.iter_mut().zip(thetas) {
                        *o += feedback::comparison_log_prob(
                            beta,
                            win.ret(*th, gr),
                            lose.ret(*th, gr),
                        );
                    }
                }
            }
            Item::EStop { traj, stop } => {
                if g == 1.0 {
                    let obs = Observation::EStop { traj: &traj, stop };
                    feedback::add_log_likelihoods(world, thetas, beta, &obs, &mut ctx.ws[..], out)
                        .expect("valid e-stop");
                } else {
                    let mut prefix = [Features::ZERO; MAX_OPTIONS];
                    let n = world
                        .prefix_features(&traj, g, &mut prefix)
                        .expect("prefixes");
                    let mut r = [0.0f32; MAX_OPTIONS];
                    for (o, th) in out.iter_mut().zip(thetas) {
                        for (x, p) in r.iter_mut().zip(&prefix[..n]) {
                            *x = p.ret(*th, gr);
                        }
                        *o += feedback::choice_log_prob(beta, &r[..n], stop);
                    }
                }
            }
        }
    }
}

/// How the learner models the person when it infers the reward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    /// Beta per feedback type (indexed by [`FeedbackType::index`]).
    pub betas: [f32; FeedbackType::COUNT],
    /// The planner (the Oracle of a biased person: the person's own).
    pub spec: PlanSpec,
}

impl Model {
    /// The unbiased model with one beta for every type.
    pub fn unbiased(beta: f32) -> Self {
        Model {
            betas: [beta; FeedbackType::COUNT],
            spec: PlanSpec::UNBIASED,
        }
    }
}

/// Normalised log-weights of the posterior after `items` under `model`.
pub fn posterior(ctx: &mut Ctx, world: &World, items: &[Item], model: &Model) -> Vec<f32> {
    let mut logw = vec![0.0f32; ctx.thetas.len()];
    for kind in TYPES {
        let of_kind: Vec<Item> = items.iter().copied().filter(|i| i.kind() == kind).collect();
        if !of_kind.is_empty() {
            let beta = model.betas[kind.index()];
            add_log_likelihoods(ctx, world, beta, &model.spec, &of_kind, &mut logw);
        }
    }
    normalise(&mut logw);
    logw
}

/// Normalised regret and reward MSE of a posterior's mean (§10).
pub fn score(ctx: &mut Ctx, world: &World, truth: Vec4, logw: &[f32]) -> (f64, f64) {
    let mean = summarise(&ctx.thetas, logw).mean;
    let r = regret(world, truth, mean, 0, &mut ctx.ws[..]).expect("regret");
    (f64::from(r.normalised), f64::from(reward_mse(truth, mean)))
}

/// Regret and MSE after `items` under `model`.
pub fn infer(
    ctx: &mut Ctx,
    world: &World,
    truth: Vec4,
    items: &[Item],
    model: &Model,
) -> (f64, f64) {
    let logw = posterior(ctx, world, items, model);
    score(ctx, world, truth, &logw)
}

/// A job's random numbers.
pub fn job_rng(seed: u64) -> SplitMix64 {
    SplitMix64::new(seed)
}
