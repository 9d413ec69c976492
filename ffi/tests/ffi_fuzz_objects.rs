//! Proptest stand-ins for the cargo-fuzz target `fuzz/fuzz_targets/objects.rs`:
//! arbitrary call sequences with arbitrary values through the C ABI's other
//! objects. A `bf_marginal`: a failed call leaves its words and storage as
//! they were, the reward log-weights never hold a NaN or +inf, every beta
//! marginal's quantiles are finite and on the grid. A `bf_person` with
//! arbitrary biases: a failed call changes nothing (words and outputs), every
//! demonstration passes `bf_world_check` and every answer is in range. A
//! `bf_calibration` receiving arbitrary records: a failed call changes
//! nothing, every selection has a finite EIG > -1e-4 and names an offered design.

use betafit::world::{World, WorldConfig};
use betafit_ffi::*;
use proptest::prelude::*;

mod common;
use common::*;

const CELLS: usize = 9;
const HORIZON: usize = 10;
const COLOURS: [u8; CELLS] = [0, 1, 2, 3, 0, 1, 2, 3, 0];

fn config() -> bf_world_config {
    bf_world_config {
        width: 3,
        height: 3,
        colours: COLOURS.as_ptr(),
        n_colours: CELLS,
        goal: 8,
        eps: 0.2,
        horizon: HORIZON as u32,
        goal_reward: 0.5,
    }
}

fn c_world() -> Box<bf_world> {
    // SAFETY: a zeroed object is valid (not initialised); the config is live.
    let mut w: Box<bf_world> = Box::new(unsafe { std::mem::zeroed() });
    assert_eq!(unsafe { bf_world_init(&mut *w, &config()) }, bf_status::Ok);
    w
}

/// The same world in the core, to lay out walks that are valid on it.
fn core_world() -> World {
    World::new(&WorldConfig {
        width: 3,
        height: 3,
        colours: &COLOURS,
        goal: 8,
        eps: 0.2,
        horizon: HORIZON,
        goal_reward: 0.5,
    })
    .unwrap()
}

fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        -3.0f32..3.0,
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(-f32::INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(1.0e-7),
        Just(BF_MAX_MAGNITUDE),
        Just(-BF_MAX_MAGNITUDE),
        Just(2.0e6),
        Just(-1.0e30),
        any::<f32>(),
    ]
}

/// Mostly small finite values, sometimes any of [`value`].
fn mostly_small() -> impl Strategy<Value = f32> {
    prop_oneof![6 => -2.0f32..2.0, 1 => value()]
}

/// A walk: a start and (intended action, landing direction) steps through
/// the noisy dynamics, stopped at the goal, then sometimes broken in one way.
#[derive(Clone, Debug)]
struct WalkSpec {
    start: u16,
    steps: Vec<(u8, u8)>,
    flaw: Flaw,
}

#[derive(Clone, Debug)]
enum Flaw {
    None,
    /// Cell `i` (mod the length) replaced.
    Cell(usize, u16),
    /// Action `i` replaced.
    Action(usize, u8),
    /// One action too many or too few.
    Lengths(bool),
    /// Steps continue from the goal.
    PastGoal,
}

fn walk() -> impl Strategy<Value = WalkSpec> {
    (
        prop_oneof![12 => 0u16..8, 1 => Just(8u16), 1 => any::<u16>()],
        prop::collection::vec((0u8..4, 0u8..4), 0..(HORIZON + 3)),
        prop_oneof![
            12 => Just(Flaw::None),
            1 => (any::<usize>(), any::<u16>()).prop_map(|(i, c)| Flaw::Cell(i, c)),
            1 => (any::<usize>(), any::<u8>()).prop_map(|(i, a)| Flaw::Action(i, a)),
            1 => any::<bool>().prop_map(Flaw::Lengths),
            1 => Just(Flaw::PastGoal),
        ],
    )
        .prop_map(|(start, steps, flaw)| WalkSpec { start, steps, flaw })
}

/// The cells and actions of a walk (lengths as they come out, even when
/// inconsistent).
fn realise(world: &World, w: &WalkSpec) -> (Vec<u16>, Vec<u8>) {
    let mut cells = vec![w.start];
    let mut actions = Vec::new();
    let past_goal = matches!(w.flaw, Flaw::PastGoal);
    for &(a, dir) in &w.steps {
        let cell = *cells.last().unwrap() as usize;
        if cell >= world.cells() || (cell == world.goal() && !past_goal) {
            break;
        }
        let next = if cell == world.goal() {
            (cell - 1) as u16
        } else {
            world.moves(cell)[dir as usize] as u16
        };
        cells.push(next);
        actions.push(a);
    }
    match w.flaw {
        Flaw::Cell(i, c) => {
            let n = cells.len();
            cells[i % n] = c;
        }
        Flaw::Action(i, a) if !actions.is_empty() => {
            let n = actions.len();
            actions[i % n] = a;
        }
        Flaw::Lengths(true) => actions.push(0),
        Flaw::Lengths(false) => {
            if actions.is_empty() {
                actions.push(1);
            } else {
                actions.pop();
            }
        }
        _ => {}
    }
    (cells, actions)
}

fn options() -> impl Strategy<Value = Vec<[f32; 5]>> {
    prop_oneof![
        4 => prop::collection::vec(prop::array::uniform5(mostly_small()), 1..6),
        1 => prop::collection::vec(prop::array::uniform5(value()), 0..70),
    ]
}

fn features(o: &[[f32; 5]]) -> Vec<bf_features> {
    o.iter()
        .map(|v| bf_features {
            phi: [v[0], v[1], v[2], v[3]],
            goal: v[4],
        })
        .collect()
}

fn words<T>(x: &T, n: usize) -> Vec<u64> {
    // SAFETY: every bf_ object is `n` u64 words.
    unsafe { std::slice::from_raw_parts((x as *const T).cast::<u64>(), n) }.to_vec()
}

/// Successful calls per entry point over the whole run, printed with
/// `BETAFIT_FUZZ_COVERAGE=1` (`--nocapture`): a check that the strategies
/// reach the OK paths, not only the refusals.
struct Reached;

static REACHED: std::sync::Mutex<std::collections::BTreeMap<&'static str, usize>> =
    std::sync::Mutex::new(std::collections::BTreeMap::new());

impl Reached {
    fn ok(&mut self, name: &'static str, s: bf_status) {
        let mut m = REACHED.lock().unwrap_or_else(|e| e.into_inner());
        *m.entry(name).or_default() += usize::from(s == bf_status::Ok);
    }
}

impl Drop for Reached {
    fn drop(&mut self) {
        if std::env::var_os("BETAFIT_FUZZ_COVERAGE").is_some() {
            eprintln!(
                "OK calls so far: {:?}",
                REACHED.lock().unwrap_or_else(|e| e.into_inner())
            );
        }
    }
}

// ---------------------------------------------------------------------------
// bf_marginal

#[derive(Clone, Debug)]
enum MOp {
    Demos(Vec<WalkSpec>),
    Demo(WalkSpec),
    Compare(WalkSpec, WalkSpec, u32),
    EStop(WalkSpec, usize),
    Choice(Vec<[f32; 5]>, usize),
    Summary,
    Beta(u32, f32),
    BetaLogProbs(u32, usize),
    Count(u32),
    Reset,
    /// Fibonacci hypotheses (count) on the default grid.
    Init(usize),
    /// Given hypotheses (floats, any length) on a given grid.
    InitCustom(Vec<f32>, bf_beta_grid),
}

/// Storage of the marginal fuzz: room for 16 hypotheses on 48 grid points.
const M_STORAGE: usize = 8 + 20 * 16 + 16 * 16 * 48 + 96 * CELLS;

fn grid() -> impl Strategy<Value = bf_beta_grid> {
    let beta = || prop_oneof![4 => 1.0e-6f32..10.0, 4 => 1.0f32..1.0e6, 1 => value()];
    (
        beta(),
        beta(),
        prop_oneof![6 => 2u32..20, 1 => 20u32..60, 1 => Just(256u32), 1 => any::<u32>()],
        mostly_small(),
        prop_oneof![6 => 0.1f32..5.0, 1 => value()],
    )
        .prop_map(|(a, b, points, prior_mean, prior_sd)| bf_beta_grid {
            beta_min: a.min(b),
            beta_max: a.max(b),
            points,
            prior_mean,
            prior_sd,
        })
}

fn kind() -> impl Strategy<Value = u32> {
    prop_oneof![8 => 0u32..4, 1 => any::<u32>()]
}

fn marginal_op() -> impl Strategy<Value = MOp> {
    prop_oneof![
        2 => prop::collection::vec(walk(), 0..10).prop_map(MOp::Demos),
        2 => walk().prop_map(MOp::Demo),
        3 => (walk(), walk(), prop_oneof![4 => 0u32..2, 1 => any::<u32>()])
            .prop_map(|(a, b, p)| MOp::Compare(a, b, p)),
        3 => (walk(), 0usize..14).prop_map(|(t, s)| MOp::EStop(t, s)),
        3 => (options(), 0usize..7).prop_map(|(o, c)| MOp::Choice(o, c)),
        1 => Just(MOp::Summary),
        2 => (kind(), prop_oneof![4 => 0.0f32..=1.0, 1 => value()])
            .prop_map(|(k, q)| MOp::Beta(k, q)),
        1 => (kind(), prop_oneof![4 => Just(0usize), 1 => 1usize..4])
            .prop_map(|(k, s)| MOp::BetaLogProbs(k, s)),
        1 => kind().prop_map(MOp::Count),
        1 => Just(MOp::Reset),
        1 => prop_oneof![4 => 1usize..17, 1 => Just(0usize), 1 => 17usize..5000].prop_map(MOp::Init),
        1 => (
            prop_oneof![
                4 => prop::collection::vec(-3.0f32..3.0, 4..48).prop_map(|mut v| {
                    v.truncate(v.len() / 4 * 4);
                    v
                }),
                1 => prop::collection::vec(value(), 0..70),
            ],
            grid()
        )
            .prop_map(|(h, g)| MOp::InitCustom(h, g)),
    ]
}

/// The grid's betas (for bounds) and the hypothesis count.
fn marginal_shape(m: &bf_marginal) -> (Vec<f32>, usize) {
    let mut g = bf_beta_grid::DEFAULT;
    let mut n = 0;
    // SAFETY: a live, initialised marginal learner; live outputs.
    unsafe {
        assert_eq!(bf_marginal_grid(m, &mut g), bf_status::Ok);
        assert_eq!(bf_marginal_hypothesis_count(m, &mut n), bf_status::Ok);
        let mut betas = vec![0.0; g.points as usize];
        assert_eq!(
            bf_marginal_grid_betas(m, betas.as_mut_ptr(), betas.len()),
            bf_status::Ok
        );
        (betas, n)
    }
}

/// `x` is finite and within `[lo, hi]` up to f32 rounding.
fn on_grid(x: f32, lo: f32, hi: f32) -> bool {
    x.is_finite() && x >= lo * (1.0 - 1e-5) && x <= hi * (1.0 + 1e-5)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn marginal_calls_keep_a_finite_posterior_and_failures_change_nothing(
        ops in prop::collection::vec(marginal_op(), 1..25)
    ) {
        let world = c_world();
        let core = core_world();
        let mut storage = vec![0u64; M_STORAGE.div_ceil(8)];
        let mut m: Box<bf_marginal> = Box::new(unsafe { std::mem::zeroed() });
        let mp: *mut bf_marginal = &mut *m;
        let sp = storage.as_mut_ptr();
        // SAFETY: all pointers are live boxes and vectors for the whole test;
        // the storage stays lent to the marginal learner.
        prop_assert_eq!(
            unsafe { bf_marginal_init(mp, &*world, 10, sp.cast(), M_STORAGE) },
            bf_status::Ok
        );
        let mut reached = Reached;
        let snapshot = |storage: &[u64]| {
            (words(unsafe { &*mp }, BF_MARGINAL_WORDS), storage.to_vec())
        };
        for op in &ops {
            let before = snapshot(&storage);
            let (betas, n) = marginal_shape(unsafe { &*mp });
            let (lo, hi) = (betas[0], betas[betas.len() - 1]);
            let mut read_only = false;
            let status = unsafe {
                match op {
                    MOp::Demos(ws) => {
                        let walks: Vec<_> = ws.iter().map(|w| realise(&core, w)).collect();
                        let ts: Vec<_> = walks.iter().map(|(c, a)| traj(c, a)).collect();
                        let s = bf_marginal_observe_demonstrations(mp, ts.as_ptr(), ts.len());
                        reached.ok("observe_demonstrations", s);
                        s
                    }
                    MOp::Demo(w) => {
                        let (c, a) = realise(&core, w);
                        let s = bf_marginal_observe_demonstration(mp, &traj(&c, &a));
                        reached.ok("observe_demonstration", s);
                        s
                    }
                    MOp::Compare(x, y, p) => {
                        let ((c, a), (d, b)) = (realise(&core, x), realise(&core, y));
                        let s = bf_marginal_observe_comparison(mp, &traj(&c, &a), &traj(&d, &b), *p);
                        reached.ok("observe_comparison", s);
                        s
                    }
                    MOp::EStop(x, stop) => {
                        let (c, a) = realise(&core, x);
                        let s = bf_marginal_observe_estop(mp, &traj(&c, &a), *stop);
                        reached.ok("observe_estop", s);
                        s
                    }
                    MOp::Choice(o, chosen) => {
                        let opts = features(o);
                        let s = bf_marginal_observe_choice(mp, opts.as_ptr(), opts.len(), *chosen);
                        reached.ok("observe_choice", s);
                        s
                    }
                    MOp::Summary => {
                        read_only = true;
                        let mut sum = bf_summary::default();
                        let s = bf_marginal_summary(mp, &mut sum);
                        prop_assert_eq!(s, bf_status::Ok);
                        prop_assert!(sum.entropy.is_finite() && sum.entropy > -1e-4);
                        prop_assert!(sum.mean.iter().all(|x| x.is_finite()));
                        prop_assert!((sum.map_index as usize) < n);
                        s
                    }
                    MOp::Beta(k, q) => {
                        read_only = true;
                        let mut out = bf_beta_bayes::default();
                        let s = bf_marginal_beta(mp, *k, *q, &mut out);
                        reached.ok("beta", s);
                        if s == bf_status::Ok {
                            for x in [out.q05, out.median, out.q95, out.quantile] {
                                prop_assert!(on_grid(x, lo, hi), "{:?} outside [{}, {}]", out, lo, hi);
                            }
                            prop_assert!(out.q05 <= out.median && out.median <= out.q95, "{:?}", out);
                            prop_assert_eq!(out.q.to_bits(), q.to_bits());
                        } else {
                            prop_assert_eq!(out, bf_beta_bayes::default());
                        }
                        s
                    }
                    MOp::BetaLogProbs(k, short) => {
                        read_only = true;
                        let mut out = vec![7.0f32; betas.len()];
                        let len = betas.len() - short.min(&betas.len());
                        let s = bf_marginal_beta_log_probs(mp, *k, out.as_mut_ptr(), len);
                        reached.ok("beta_log_probs", s);
                        if s == bf_status::Ok {
                            prop_assert!(out.iter().all(|x| !x.is_nan() && *x <= 1e-4), "{:?}", out);
                            let total: f64 = out.iter().map(|&x| f64::from(x).exp()).sum();
                            prop_assert!((total - 1.0).abs() < 1e-3, "{:?}", out);
                        } else {
                            prop_assert!(out.iter().all(|&x| x == 7.0));
                        }
                        s
                    }
                    MOp::Count(k) => {
                        read_only = true;
                        let mut c = 0;
                        bf_marginal_observation_count(mp, *k, &mut c)
                    }
                    MOp::Reset => bf_marginal_reset(mp),
                    MOp::Init(n) => {
                        let s = bf_marginal_init(mp, &*world, *n, sp.cast(), M_STORAGE);
                        reached.ok("init", s);
                        s
                    }
                    MOp::InitCustom(h, g) => {
                        let s = bf_marginal_init_custom(mp, &*world, h.as_ptr(), h.len(), g, sp.cast(), M_STORAGE);
                        reached.ok("init_custom", s);
                        s
                    }
                }
            };
            if status != bf_status::Ok || read_only {
                prop_assert_eq!(&snapshot(&storage), &before, "{:?} gave {:?}", op, status);
            }
            let (_, n) = marginal_shape(unsafe { &*mp });
            let mut w = vec![0.0f32; n];
            prop_assert_eq!(unsafe { bf_marginal_log_weights(mp, w.as_mut_ptr(), n) }, bf_status::Ok);
            prop_assert!(w.iter().all(|x| !x.is_nan() && *x != f32::INFINITY), "{:?} after {:?}", w, op);
            let total: f64 = w.iter().map(|&x| f64::from(x).exp()).sum();
            prop_assert!((total - 1.0).abs() < 1e-3, "{:?} after {:?}", w, op);
        }
    }
}

// ---------------------------------------------------------------------------
// bf_person

#[derive(Clone, Debug)]
enum POp {
    SetBias(f32, u32, f32),
    /// Start, scratch floats short, cells short, actions short.
    Demonstrate(u16, usize, usize, usize),
    Compare(WalkSpec, WalkSpec),
    EStop(WalkSpec),
    Choose(Vec<[f32; 5]>),
    /// Re-initialise with any reward, betas and seed.
    Init([f32; 4], Vec<f32>, u64),
}

fn beta() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => 0.01f32..20.0,
        1 => Just(BF_BETA_MIN),
        1 => Just(BF_BETA_MAX),
        1 => value(),
    ]
}

fn person_op() -> impl Strategy<Value = POp> {
    let unit =
        || prop_oneof![4 => 0.0f32..=1.0, 1 => Just(0.0f32), 1 => Just(1.0f32), 1 => value()];
    let param = prop_oneof![
        3 => -1.0f32..=1.0,
        1 => -20.0f32..20.0,
        1 => Just(BF_MAX_MAGNITUDE),
        1 => Just(-BF_MAX_MAGNITUDE),
        1 => value(),
    ];
    let short = || prop_oneof![6 => Just(0usize), 1 => 1usize..20];
    prop_oneof![
        3 => (unit(), prop_oneof![6 => 0u32..3, 1 => any::<u32>()], param)
            .prop_map(|(g, k, p)| POp::SetBias(g, k, p)),
        4 => (prop_oneof![8 => 0u16..9, 1 => any::<u16>()], short(), short(), short())
            .prop_map(|(s, a, b, c)| POp::Demonstrate(s, a, b, c)),
        3 => (walk(), walk()).prop_map(|(a, b)| POp::Compare(a, b)),
        3 => walk().prop_map(POp::EStop),
        2 => options().prop_map(POp::Choose),
        1 => (
            prop::array::uniform4(prop_oneof![4 => -3.0f32..3.0, 1 => value()]),
            prop::collection::vec(beta(), 3..6),
            any::<u64>()
        )
            .prop_map(|(t, b, s)| POp::Init(t, b, s)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn person_answers_are_valid_under_any_bias_and_failures_change_nothing(
        theta in prop::array::uniform4(prop_oneof![
            6 => -3.0f32..3.0,
            1 => Just(BF_MAX_MAGNITUDE),
            1 => Just(-BF_MAX_MAGNITUDE),
        ]),
        betas in prop::array::uniform4(prop_oneof![
            6 => 0.01f32..20.0,
            1 => Just(BF_BETA_MIN),
            1 => Just(BF_BETA_MAX),
        ]),
        seed in any::<u64>(),
        ops in prop::collection::vec(person_op(), 1..25),
    ) {
        let world = c_world();
        let core = core_world();
        let mut p: Box<bf_person> = Box::new(unsafe { std::mem::zeroed() });
        let pp: *mut bf_person = &mut *p;
        // SAFETY: live boxes and arrays.
        prop_assert_eq!(
            unsafe { bf_person_init(pp, &*world, bf_reward { w: theta }, betas.as_ptr(), 4, seed) },
            bf_status::Ok
        );
        let mut need = 0;
        prop_assert_eq!(unsafe { bf_person_scratch_len(&*world, &mut need) }, bf_status::Ok);
        let mut scratch = vec![0.0f32; need];
        let mut reached = Reached;
        for op in &ops {
            let before = words(unsafe { &*pp }, BF_PERSON_WORDS);
            // Every output starts as a sentinel that a failed call must leave.
            let status = unsafe {
                match op {
                    POp::SetBias(g, k, param) => {
                        let s = bf_person_set_bias(pp, *g, *k, *param);
                        reached.ok("set_bias", s);
                        s
                    }
                    POp::Demonstrate(start, ss, cs, as_) => {
                        let mut cells = vec![u16::MAX; HORIZON + 1];
                        let mut acts = vec![u8::MAX; HORIZON];
                        let mut n = usize::MAX;
                        let s = bf_person_demonstrate(
                            pp, *start, scratch.as_mut_ptr(), need - ss.min(&need),
                            cells.as_mut_ptr(), cells.len() - cs.min(&cells.len()),
                            acts.as_mut_ptr(), acts.len() - as_.min(&acts.len()), &mut n,
                        );
                        reached.ok("demonstrate", s);
                        if s == bf_status::Ok {
                            prop_assert!(n <= HORIZON);
                            let t = traj(&cells[..n + 1], &acts[..n]);
                            prop_assert_eq!(bf_world_check(&*world, &t), bf_status::Ok, "{:?} {:?}", &cells[..n + 1], &acts[..n]);
                            prop_assert_eq!(cells[0], *start);
                        } else {
                            prop_assert!(n == usize::MAX && cells.iter().all(|&c| c == u16::MAX) && acts.iter().all(|&a| a == u8::MAX));
                        }
                        s
                    }
                    POp::Compare(x, y) => {
                        let ((c, a), (d, b)) = (realise(&core, x), realise(&core, y));
                        let mut pref = 7;
                        let s = bf_person_compare(pp, &traj(&c, &a), &traj(&d, &b), &mut pref);
                        reached.ok("compare", s);
                        if s == bf_status::Ok {
                            prop_assert!(pref == BF_PREFER_A || pref == BF_PREFER_B);
                        } else {
                            prop_assert_eq!(pref, 7);
                        }
                        s
                    }
                    POp::EStop(x) => {
                        let (c, a) = realise(&core, x);
                        let mut stop = usize::MAX;
                        let s = bf_person_estop(pp, &traj(&c, &a), &mut stop);
                        reached.ok("estop", s);
                        if s == bf_status::Ok {
                            prop_assert!(stop <= a.len());
                        } else {
                            prop_assert_eq!(stop, usize::MAX);
                        }
                        s
                    }
                    POp::Choose(o) => {
                        let opts = features(o);
                        let mut chosen = usize::MAX;
                        let s = bf_person_choose(pp, opts.as_ptr(), opts.len(), &mut chosen);
                        reached.ok("choose", s);
                        if s == bf_status::Ok {
                            prop_assert!(chosen < opts.len());
                        } else {
                            prop_assert_eq!(chosen, usize::MAX);
                        }
                        s
                    }
                    POp::Init(t, b, seed) => {
                        let s = bf_person_init(pp, &*world, bf_reward { w: *t }, b.as_ptr(), b.len(), *seed);
                        reached.ok("init", s);
                        s
                    }
                }
            };
            if status != bf_status::Ok {
                prop_assert_eq!(&words(unsafe { &*pp }, BF_PERSON_WORDS), &before, "{:?} gave {:?}", op, status);
            }
        }
    }
}

// ---------------------------------------------------------------------------
// bf_calibration

/// Designs of every type for `bf_calibration_select`, of which `pick` offers some.
#[derive(Clone, Debug)]
struct OfferSpec {
    starts: Vec<u16>,
    samples: usize,
    comparisons: Vec<(WalkSpec, WalkSpec)>,
    estops: Vec<WalkSpec>,
    choices: Vec<Vec<[f32; 5]>>,
    costs: [f32; 4],
    pick: Pick,
}

/// Which types are offered: a calibration set takes one type, its own once
/// it has records.
#[derive(Clone, Copy, Debug)]
enum Pick {
    /// The set's own type (any one type while it is empty).
    Own(usize),
    /// One type.
    One(usize),
    /// Two types (refused).
    Two(usize, usize),
}

impl Pick {
    /// The offered types, for a set whose records are of type `own`.
    fn types(self, own: Option<usize>) -> [bool; 4] {
        let mut t = [false; 4];
        match self {
            Pick::Own(k) => t[own.unwrap_or(k)] = true,
            Pick::One(k) => t[k] = true,
            Pick::Two(j, k) => (t[j], t[k]) = (true, true),
        }
        t
    }
}

#[derive(Clone, Debug)]
enum COp {
    AddDemo([f32; 4], WalkSpec),
    AddCompare([f32; 4], WalkSpec, WalkSpec, u32),
    AddEStop([f32; 4], WalkSpec, usize),
    AddChoice([f32; 4], Vec<[f32; 5]>, usize),
    Clear,
    /// Known reward, offers, seed, scratch bytes short of the need.
    Select([f32; 4], OfferSpec, u64, usize),
    FitBayes(f32),
}

const CAPACITY: usize = 6;

fn offers() -> impl Strategy<Value = OfferSpec> {
    (
        prop::collection::vec(prop_oneof![9 => 0u16..9, 1 => any::<u16>()], 1..3),
        prop_oneof![6 => 1usize..3, 1 => Just(0usize)],
        prop::collection::vec((walk(), walk()), 1..3),
        prop::collection::vec(walk(), 1..3),
        prop::collection::vec(options(), 1..3),
        prop::array::uniform4(prop_oneof![6 => 0.1f32..5.0, 1 => value()]),
        prop_oneof![
            6 => (0usize..4).prop_map(Pick::Own),
            3 => (0usize..4).prop_map(Pick::One),
            1 => (0usize..4, 0usize..4).prop_map(|(j, k)| Pick::Two(j, k)),
        ],
    )
        .prop_map(
            |(starts, samples, comparisons, estops, choices, costs, pick)| OfferSpec {
                starts,
                samples,
                comparisons,
                estops,
                choices,
                costs,
                pick,
            },
        )
}

fn calibration_op() -> impl Strategy<Value = COp> {
    let theta = || {
        prop_oneof![
            6 => prop::array::uniform4(-2.0f32..2.0),
            1 => prop::array::uniform4(mostly_small()),
        ]
    };
    prop_oneof![
        2 => (theta(), walk()).prop_map(|(t, w)| COp::AddDemo(t, w)),
        2 => (theta(), walk(), walk(), prop_oneof![4 => 0u32..2, 1 => any::<u32>()])
            .prop_map(|(t, a, b, p)| COp::AddCompare(t, a, b, p)),
        2 => (theta(), walk(), 0usize..14).prop_map(|(t, w, s)| COp::AddEStop(t, w, s)),
        2 => (theta(), options(), 0usize..6).prop_map(|(t, o, c)| COp::AddChoice(t, o, c)),
        1 => Just(COp::Clear),
        5 => (theta(), offers(), any::<u64>(), prop_oneof![8 => Just(0usize), 1 => 1usize..64])
            .prop_map(|(t, o, seed, short)| COp::Select(t, o, seed, short)),
        1 => prop_oneof![4 => 0.0f32..=1.0, 1 => value()].prop_map(COp::FitBayes),
    ]
}

fn reward(t: &[f32; 4]) -> bf_reward {
    bf_reward { w: *t }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 150, ..ProptestConfig::default() })]

    #[test]
    fn calibration_selection_names_an_offered_design_and_failures_change_nothing(
        ops in prop::collection::vec(calibration_op(), 1..25)
    ) {
        let world = c_world();
        let core = core_world();
        let mut bytes = 0;
        prop_assert_eq!(unsafe { bf_calibration_storage_size(&*world, CAPACITY, &mut bytes) }, bf_status::Ok);
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut cal: Box<bf_calibration> = Box::new(unsafe { std::mem::zeroed() });
        let cp: *mut bf_calibration = &mut *cal;
        prop_assert_eq!(
            unsafe { bf_calibration_init(cp, &*world, CAPACITY, storage.as_mut_ptr().cast(), bytes) },
            bf_status::Ok
        );
        // The records end where the workspace (scratch of fits and selections)
        // begins: after the alignment pad and CAPACITY records.
        let pad = storage.as_ptr().cast::<u8>().align_offset(16).min(8);
        let records_end = (pad + BF_CALIBRATION_STORAGE_PER_RECORD * CAPACITY).div_ceil(8);
        let mut reached = Reached;
        for op in &ops {
            let before = (words(unsafe { &*cp }, BF_CALIBRATION_WORDS), storage.clone());
            let mut scratch_only = false;
            let status = unsafe {
                match op {
                    COp::AddDemo(t, w) => {
                        let (c, a) = realise(&core, w);
                        let s = bf_calibration_add_demonstration(cp, reward(t), &traj(&c, &a));
                        reached.ok("add_demonstration", s);
                        s
                    }
                    COp::AddCompare(t, x, y, p) => {
                        let ((c, a), (d, b)) = (realise(&core, x), realise(&core, y));
                        let s = bf_calibration_add_comparison(cp, reward(t), &traj(&c, &a), &traj(&d, &b), *p);
                        reached.ok("add_comparison", s);
                        s
                    }
                    COp::AddEStop(t, w, stop) => {
                        let (c, a) = realise(&core, w);
                        let s = bf_calibration_add_estop(cp, reward(t), &traj(&c, &a), *stop);
                        reached.ok("add_estop", s);
                        s
                    }
                    COp::AddChoice(t, o, chosen) => {
                        let opts = features(o);
                        let s = bf_calibration_add_choice(cp, reward(t), opts.as_ptr(), opts.len(), *chosen);
                        reached.ok("add_choice", s);
                        s
                    }
                    COp::Clear => bf_calibration_clear(cp),
                    COp::Select(t, o, seed, short) => {
                        scratch_only = true;
                        let mut own = 0;
                        let own = (bf_calibration_feedback(cp, &mut own) == bf_status::Ok).then_some(own as usize);
                        let offered = o.pick.types(own);
                        let n = |k: usize, len: usize| if offered[k] { len } else { 0 };
                        let walks: Vec<_> = o.comparisons.iter().map(|(x, y)| (realise(&core, x), realise(&core, y))).collect();
                        let designs: Vec<bf_comparison> = walks.iter().map(|((c, a), (d, b))| bf_comparison { a: traj(c, a), b: traj(d, b) }).collect();
                        let estop_walks: Vec<_> = o.estops.iter().map(|w| realise(&core, w)).collect();
                        let estops: Vec<bf_trajectory> = estop_walks.iter().map(|(c, a)| traj(c, a)).collect();
                        let feats: Vec<Vec<bf_features>> = o.choices.iter().map(|c| features(c)).collect();
                        let sets: Vec<bf_choice_set> = feats.iter().map(|f| bf_choice_set { options: f.as_ptr(), n_options: f.len() }).collect();
                        let counts = [n(0, o.starts.len()), n(1, designs.len()), n(2, estops.len()), n(3, sets.len())];
                        let offers = bf_offers {
                            starts: o.starts.as_ptr(), n_starts: counts[0], samples: o.samples, demonstration_cost: o.costs[0],
                            comparisons: designs.as_ptr(), n_comparisons: counts[1], comparison_cost: o.costs[1],
                            estops: estops.as_ptr(), n_estops: counts[2], estop_cost: o.costs[2],
                            choices: sets.as_ptr(), n_choices: counts[3], choice_cost: o.costs[3],
                        };
                        let mut need = 0;
                        let _ = bf_calibration_select_scratch_size(cp, &offers, &mut need);
                        let mut scratch = vec![0u64; need.div_ceil(8) + 1];
                        let untouched = bf_selection { index: 77, ..Default::default() };
                        let mut sel = untouched;
                        let s = bf_calibration_select(cp, reward(t), &offers, *seed, scratch.as_mut_ptr().cast(), need.saturating_sub(*short), &mut sel);
                        reached.ok("select", s);
                        if s == bf_status::Ok {
                            prop_assert!(sel.kind < 4, "{:?}", sel);
                            prop_assert!(sel.eig.is_finite() && sel.eig > -1e-4, "{:?}", sel);
                            prop_assert!((sel.index as usize) < counts[sel.kind as usize], "{:?} for {:?}", sel, counts);
                            prop_assert_eq!(sel.best_eig[sel.kind as usize].to_bits(), sel.eig.to_bits());
                        } else {
                            prop_assert_eq!(sel, untouched);
                        }
                        s
                    }
                    COp::FitBayes(q) => {
                        scratch_only = true;
                        let mut out = bf_beta_bayes::default();
                        let s = bf_calibration_fit_bayes(cp, *q, &mut out);
                        reached.ok("fit_bayes", s);
                        if s == bf_status::Ok {
                            for x in [out.q05, out.median, out.q95, out.quantile] {
                                prop_assert!(on_grid(x, BF_BETA_GRID_MIN, BF_BETA_GRID_MAX), "{:?}", out);
                            }
                        }
                        s
                    }
                }
            };
            if status != bf_status::Ok {
                prop_assert_eq!(&(words(unsafe { &*cp }, BF_CALIBRATION_WORDS), storage.clone()), &before, "{:?} gave {:?}", op, status);
            } else if scratch_only {
                // Records and words unchanged; the workspace is scratch.
                prop_assert_eq!(&words(unsafe { &*cp }, BF_CALIBRATION_WORDS), &before.0);
                prop_assert_eq!(&storage[..records_end], &before.1[..records_end]);
            }
            let mut count = usize::MAX;
            prop_assert_eq!(unsafe { bf_calibration_count(cp, &mut count) }, bf_status::Ok);
            prop_assert!(count <= CAPACITY);
        }
    }
}
