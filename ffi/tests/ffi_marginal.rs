//! `bf_marginal` (MODEL.md §7c through the C ABI) against `fit::MarginalLearner`
//! called directly: the same observations give the same reward log-weights,
//! summaries and beta marginals bit for bit; every bad input gives its status
//! and leaves the object's words and storage as they were.

use betafit::feedback::{FeedbackType, Observation, Preference};
use betafit::fit::{BetaGrid, BetaRange, MarginalLearner};
use betafit::plan;
use betafit::posterior::super_fibonacci;
use betafit::rand_core::RngCore;
use betafit::world::{random_colours, Features, Trajectory, World, WorldConfig};
use betafit::Vec4;
use betafit_ffi::*;
use std::ptr;

mod common;
use common::*;

/// The small world, as a C object and as the core's.
fn small_world() -> (Box<bf_world>, World) {
    let config = bf_world_config {
        width: W,
        height: H,
        colours: COLOURS.as_ptr(),
        n_colours: CELLS,
        goal: (CELLS - 1) as u32,
        eps: 0.1,
        horizon: 8,
        goal_reward: 0.5,
    };
    let mut world: Box<bf_world> = Box::new(zeroed());
    assert_eq!(
        unsafe { bf_world_init(&mut *world, &config) },
        bf_status::Ok
    );
    let core = World::new(&WorldConfig {
        width: W as usize,
        height: H as usize,
        colours: &COLOURS,
        goal: CELLS - 1,
        eps: 0.1,
        horizon: 8,
        goal_reward: 0.5,
    })
    .unwrap();
    (world, core)
}

/// The paper's 10 x 10 world with colours from `seed`.
fn paper_world(seed: u64) -> (Box<bf_world>, World) {
    let mut colours = [0u8; 100];
    random_colours(seed, &mut colours);
    let mut world: Box<bf_world> = Box::new(zeroed());
    assert_eq!(
        unsafe { bf_world_init_paper(&mut *world, colours.as_ptr(), 100) },
        bf_status::Ok
    );
    (world, World::paper(&colours))
}

/// A marginal learner with its own storage, heap-pinned so that it never moves.
struct Fixture {
    world: Box<bf_world>,
    m: Box<bf_marginal>,
    storage: Vec<u64>,
    n: usize,
    points: usize,
}

impl Fixture {
    /// Super-Fibonacci hypotheses and the default grid (`bf_marginal_init`).
    fn new(world: Box<bf_world>, n: usize) -> Self {
        let points = BF_BETA_GRID_POINTS;
        let bytes = storage_size(&world, n, points);
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut m: Box<bf_marginal> = Box::new(zeroed());
        let s =
            unsafe { bf_marginal_init(&mut *m, &*world, n, storage.as_mut_ptr().cast(), bytes) };
        assert_eq!(s, bf_status::Ok);
        Fixture {
            world,
            m,
            storage,
            n,
            points,
        }
    }

    /// Given hypotheses and grid (`bf_marginal_init_custom`).
    fn custom(world: Box<bf_world>, hypotheses: &[f32], grid: &bf_beta_grid) -> Self {
        let (n, points) = (hypotheses.len() / 4, grid.points as usize);
        let bytes = storage_size(&world, n, points);
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut m: Box<bf_marginal> = Box::new(zeroed());
        let s = unsafe {
            bf_marginal_init_custom(
                &mut *m,
                &*world,
                hypotheses.as_ptr(),
                hypotheses.len(),
                grid,
                storage.as_mut_ptr().cast(),
                bytes,
            )
        };
        assert_eq!(s, bf_status::Ok);
        Fixture {
            world,
            m,
            storage,
            n,
            points,
        }
    }

    fn m(&mut self) -> *mut bf_marginal {
        &mut *self.m
    }

    fn log_weights(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.n];
        assert_eq!(
            unsafe { bf_marginal_log_weights(&*self.m, out.as_mut_ptr(), out.len()) },
            bf_status::Ok
        );
        out
    }

    fn beta_log_probs(&self, kind: FeedbackType) -> Vec<f32> {
        let mut out = vec![0.0; self.points];
        let s = unsafe {
            bf_marginal_beta_log_probs(&*self.m, kind.index() as u32, out.as_mut_ptr(), out.len())
        };
        assert_eq!(s, bf_status::Ok);
        out
    }

    fn beta(&self, kind: FeedbackType, q: f32) -> bf_beta_bayes {
        let mut out = bf_beta_bayes::default();
        assert_eq!(
            unsafe { bf_marginal_beta(&*self.m, kind.index() as u32, q, &mut out) },
            bf_status::Ok
        );
        out
    }

    /// Everything the caller could observe: the object's words and its storage.
    fn snapshot(&self) -> (Vec<u64>, Vec<u64>) {
        let words: &[u64] = unsafe {
            std::slice::from_raw_parts((&*self.m as *const bf_marginal).cast(), BF_MARGINAL_WORDS)
        };
        (words.to_vec(), self.storage.clone())
    }
}

fn storage_size(world: &bf_world, n: usize, points: usize) -> usize {
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_marginal_storage_size(world, n, points, &mut bytes) },
        bf_status::Ok
    );
    bytes
}

type Walk = (Vec<u16>, Vec<u8>);

/// Random walks of intended moves (valid under any noise), from non-goal cells.
fn walks(world: &World, k: usize, seed: u64) -> Vec<Walk> {
    let mut rng = betafit::rng::SplitMix64::new(seed);
    (0..k)
        .map(|_| {
            let mut cell = (rng.next_u32() as usize) % (world.cells() - 1);
            let (mut cells, mut actions) = (vec![cell as u16], vec![]);
            let len = 1 + (rng.next_u32() as usize) % world.horizon();
            for _ in 0..len {
                if cell == world.goal() {
                    break;
                }
                let a = (rng.next_u32() % 4) as usize;
                cell = world.moves(cell)[a];
                cells.push(cell as u16);
                actions.push(a as u8);
            }
            (cells, actions)
        })
        .collect()
}

fn c_traj(t: &Walk) -> bf_trajectory {
    bf_trajectory {
        cells: t.0.as_ptr(),
        n_cells: t.0.len(),
        actions: t.1.as_ptr(),
        n_actions: t.1.len(),
    }
}

fn core_traj(t: &Walk) -> Trajectory {
    Trajectory::new(&t.0, &t.1).unwrap()
}

/// An observation given both ways.
enum Obs {
    Demos(Vec<Walk>),
    Comparison(Walk, Walk, u32),
    EStop(Walk, usize),
    Choice(Vec<[f32; 5]>, usize),
}

impl Obs {
    fn kind(&self) -> FeedbackType {
        match self {
            Obs::Demos(_) => FeedbackType::Demonstration,
            Obs::Comparison(..) => FeedbackType::Comparison,
            Obs::EStop(..) => FeedbackType::EStop,
            Obs::Choice(..) => FeedbackType::Choice,
        }
    }

    fn apply_c(&self, m: *mut bf_marginal) -> bf_status {
        unsafe {
            match self {
                Obs::Demos(d) => {
                    let ts: Vec<bf_trajectory> = d.iter().map(c_traj).collect();
                    if ts.len() == 1 {
                        bf_marginal_observe_demonstration(m, &ts[0])
                    } else {
                        bf_marginal_observe_demonstrations(m, ts.as_ptr(), ts.len())
                    }
                }
                Obs::Comparison(a, b, p) => {
                    bf_marginal_observe_comparison(m, &c_traj(a), &c_traj(b), *p)
                }
                Obs::EStop(t, stop) => bf_marginal_observe_estop(m, &c_traj(t), *stop),
                Obs::Choice(opts, chosen) => {
                    let o: Vec<bf_features> = opts
                        .iter()
                        .map(|f| bf_features {
                            phi: [f[0], f[1], f[2], f[3]],
                            goal: f[4],
                        })
                        .collect();
                    bf_marginal_observe_choice(m, o.as_ptr(), o.len(), *chosen)
                }
            }
        }
    }

    fn apply_core(&self, world: &World, learner: &mut MarginalLearner<'_>) {
        let mut ws = Box::new(plan::workspace());
        let ws = &mut ws[..];
        match self {
            Obs::Demos(d) => {
                let ts: Vec<Trajectory> = d.iter().map(core_traj).collect();
                learner.update(world, &Observation::Demonstrations(&ts), ws)
            }
            Obs::Comparison(a, b, p) => {
                let (a, b) = (core_traj(a), core_traj(b));
                let preferred = if *p == BF_PREFER_A {
                    Preference::A
                } else {
                    Preference::B
                };
                learner.update(
                    world,
                    &Observation::Comparison {
                        a: &a,
                        b: &b,
                        preferred,
                    },
                    ws,
                )
            }
            Obs::EStop(t, stop) => {
                let t = core_traj(t);
                learner.update(
                    world,
                    &Observation::EStop {
                        traj: &t,
                        stop: *stop,
                    },
                    ws,
                )
            }
            Obs::Choice(opts, chosen) => {
                let o: Vec<Features> = opts
                    .iter()
                    .map(|f| Features {
                        phi: Vec4::new(f[0], f[1], f[2], f[3]),
                        goal: f[4],
                    })
                    .collect();
                learner.update(
                    world,
                    &Observation::Choice {
                        options: &o,
                        chosen: *chosen,
                    },
                    ws,
                )
            }
        }
        .unwrap();
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The C object and the core learner agree bit for bit on everything they report.
fn assert_same(f: &Fixture, learner: &MarginalLearner<'_>, thetas: &[Vec4], what: &str) {
    let mut want = vec![0.0f32; thetas.len()];
    let s = learner.reward_posterior(&mut want).unwrap();
    assert_eq!(bits(&f.log_weights()), bits(&want), "{what}: log-weights");
    let mut got = bf_summary::default();
    assert_eq!(
        unsafe { bf_marginal_summary(&*f.m, &mut got) },
        bf_status::Ok
    );
    assert_eq!(bits(&got.mean), bits(&s.mean.to_array()), "{what}: mean");
    assert_eq!(
        got.entropy.to_bits(),
        s.entropy.to_bits(),
        "{what}: entropy"
    );
    assert_eq!(got.map_index as usize, s.map, "{what}: MAP");
    assert_eq!(got.map_theta, thetas[s.map].to_array(), "{what}: MAP theta");
    for kind in FeedbackType::ALL {
        let mut lp = vec![0.0f32; learner.grid().len()];
        let p = learner.beta_posterior(kind, &mut lp).unwrap();
        assert_eq!(
            bits(&f.beta_log_probs(kind)),
            bits(p.log_probs()),
            "{what}: {kind:?} beta marginal"
        );
        let q = 0.3;
        let got = f.beta(kind, q);
        let want = p.summary();
        assert_eq!(
            [got.median, got.q05, got.q95, got.quantile].map(f32::to_bits),
            [want.median, want.q05, want.q95, p.quantile(q).unwrap()].map(f32::to_bits),
            "{what}: {kind:?} beta estimates"
        );
        assert_eq!(got.q, q);
    }
}

/// Observations of every type on the small world.
fn small_observations(world: &World) -> Vec<Obs> {
    let w = walks(world, 8, 11);
    vec![
        Obs::Demos(vec![w[0].clone()]),
        Obs::Comparison(w[1].clone(), w[2].clone(), BF_PREFER_B),
        Obs::EStop(w[3].clone(), w[3].1.len() / 2),
        Obs::Choice(
            vec![
                [1.0, 0.0, 2.0, 0.0, 1.0],
                [0.0, 3.0, 0.0, 1.0, 0.0],
                [0.5; 5],
            ],
            1,
        ),
        Obs::Demos(vec![w[4].clone(), w[5].clone()]),
        Obs::Comparison(w[6].clone(), w[7].clone(), BF_PREFER_A),
    ]
}

#[test]
fn c_calls_equal_the_rust_marginal_learner_bit_for_bit_on_a_small_world() {
    let (cw, world) = small_world();
    let n = 24;
    let mut f = Fixture::new(cw, n);
    let mut thetas = vec![Vec4::ZERO; n];
    super_fibonacci(&mut thetas);
    let mut tables = vec![0.0f32; MarginalLearner::table_len(n, &BetaGrid::DEFAULT)];
    let mut learner = MarginalLearner::new(&thetas, BetaGrid::DEFAULT, &mut tables).unwrap();
    assert_same(&f, &learner, &thetas, "fresh");
    let prior = f.beta_log_probs(FeedbackType::Demonstration);
    for (j, obs) in small_observations(&world).iter().enumerate() {
        assert_eq!(obs.apply_c(f.m()), bf_status::Ok);
        obs.apply_core(&world, &mut learner);
        assert_same(&f, &learner, &thetas, &format!("after observation {j}"));
    }
    // The data moved the demonstration beta off its prior, and the counts add up.
    let post = f.beta_log_probs(FeedbackType::Demonstration);
    assert!(prior.iter().zip(&post).any(|(a, b)| (a - b).abs() > 1e-3));
    for (kind, want) in [(BF_FEEDBACK_DEMONSTRATION, 2), (BF_FEEDBACK_CHOICE, 1)] {
        let mut c = 0;
        let s = unsafe { bf_marginal_observation_count(&*f.m, kind, &mut c) };
        assert_eq!((s, c), (bf_status::Ok, want));
    }
}

#[test]
fn c_calls_equal_the_rust_marginal_learner_with_caller_hypotheses_and_grid() {
    let (cw, world) = small_world();
    let thetas: Vec<Vec4> = (0..13)
        .map(|i| {
            let x = i as f32 * 0.7;
            Vec4::new(
                x.sin(),
                (1.3 * x).cos(),
                0.5 - 0.1 * x,
                (0.4 * x).sin() * 2.0,
            )
        })
        .collect();
    let flat: Vec<f32> = thetas.iter().flat_map(|t| t.to_array()).collect();
    let grid = bf_beta_grid {
        beta_min: 0.05,
        beta_max: 20.0,
        points: 9,
        prior_mean: 0.5,
        prior_sd: 1.5,
    };
    let core_grid = BetaGrid::new(BetaRange::new(0.05, 20.0).unwrap(), 9, 0.5, 1.5).unwrap();
    let mut f = Fixture::custom(cw, &flat, &grid);
    let mut got_grid = bf_beta_grid::DEFAULT;
    assert_eq!(
        unsafe { bf_marginal_grid(&*f.m, &mut got_grid) },
        bf_status::Ok
    );
    assert_eq!(got_grid, grid);
    let mut betas = [0.0f32; 9];
    assert_eq!(
        unsafe { bf_marginal_grid_betas(&*f.m, betas.as_mut_ptr(), 9) },
        bf_status::Ok
    );
    for (b, beta) in betas.iter().enumerate() {
        let want = 0.05f64 * (400.0f64).powf(b as f64 / 8.0);
        assert!(
            (f64::from(*beta) / want - 1.0).abs() < 1e-5,
            "{b}: {beta} {want}"
        );
    }
    let mut tables = vec![0.0f32; MarginalLearner::table_len(13, &core_grid)];
    let mut learner = MarginalLearner::new(&thetas, core_grid, &mut tables).unwrap();
    for (j, obs) in small_observations(&world).iter().enumerate() {
        assert_eq!(obs.apply_c(f.m()), bf_status::Ok);
        obs.apply_core(&world, &mut learner);
        assert_same(&f, &learner, &thetas, &format!("after observation {j}"));
    }
}

#[test]
fn c_calls_equal_the_rust_marginal_learner_bit_for_bit_on_the_paper_world() {
    let (cw, world) = paper_world(3);
    let n = 64;
    let mut f = Fixture::new(cw, n);
    let mut thetas = vec![Vec4::ZERO; n];
    super_fibonacci(&mut thetas);
    let mut tables = vec![0.0f32; MarginalLearner::table_len(n, &BetaGrid::DEFAULT)];
    let mut learner = MarginalLearner::new(&thetas, BetaGrid::DEFAULT, &mut tables).unwrap();
    let w = walks(&world, 8, 5);
    let observations = [
        Obs::Demos(vec![w[0].clone()]),
        Obs::Comparison(w[1].clone(), w[2].clone(), BF_PREFER_A),
        Obs::Comparison(w[3].clone(), w[4].clone(), BF_PREFER_B),
        Obs::Demos(vec![w[5].clone()]),
        Obs::Comparison(w[6].clone(), w[7].clone(), BF_PREFER_B),
    ];
    for obs in &observations {
        assert_eq!(obs.apply_c(f.m()), bf_status::Ok, "{:?}", obs.kind());
        obs.apply_core(&world, &mut learner);
    }
    assert_same(&f, &learner, &thetas, "paper world");
}

#[test]
fn reset_returns_to_the_uniform_posterior_and_the_grid_prior() {
    let (cw, world) = small_world();
    let mut f = Fixture::new(cw, 16);
    let fresh = f.snapshot();
    for obs in small_observations(&world) {
        assert_eq!(obs.apply_c(f.m()), bf_status::Ok);
    }
    assert_ne!(f.snapshot(), fresh);
    assert_eq!(unsafe { bf_marginal_reset(f.m()) }, bf_status::Ok);
    // The same words and storage as right after init (the workspace aside).
    let (words, storage) = f.snapshot();
    assert_eq!(words, fresh.0);
    // The workspace is the last 96 S bytes, up to 8 bytes before the end.
    let ws_words = BF_MARGINAL_STORAGE_PER_CELL * CELLS / 8;
    let end = storage.len() - ws_words - 1;
    assert_eq!(storage[..end], fresh.1[..end]);
    for w in f.log_weights() {
        assert!((w + 16f32.ln()).abs() < 1e-6);
    }
    // Each beta marginal is the grid's normal prior on log beta (computed here in f64).
    let z: Vec<f64> = (0..61)
        .map(|b| {
            let lb = (0.001f64).ln() + (1.0e6f64).ln() * b as f64 / 60.0;
            -0.5 * (lb / 2.0).powi(2)
        })
        .collect();
    let norm = z.iter().map(|x| x.exp()).sum::<f64>().ln();
    for kind in FeedbackType::ALL {
        for (b, lp) in f.beta_log_probs(kind).iter().enumerate() {
            assert!(
                (f64::from(*lp) - (z[b] - norm)).abs() < 1e-5,
                "{kind:?} {b}"
            );
        }
        let mut c = 7;
        unsafe { bf_marginal_observation_count(&*f.m, kind.index() as u32, &mut c) };
        assert_eq!(c, 0);
    }
}

type Case<'a> = (&'static str, bf_status, Box<dyn Fn() -> bf_status + 'a>);

#[test]
fn each_invalid_call_returns_its_own_status_and_changes_nothing() {
    let (cw, world) = small_world();
    let mut f = Fixture::new(cw, 24);
    for obs in small_observations(&world).iter().take(4) {
        assert_eq!(obs.apply_c(f.m()), bf_status::Ok);
    }
    let before = f.snapshot();
    let m = f.m();
    let wp: *const bf_world = &*f.world;
    let path: Walk = (vec![0, 1, 2, 3, 7, 11], vec![3, 3, 3, 1, 1]);
    let good = c_traj(&path);
    let t = |cells: &'static [u16], actions: &'static [u8]| bf_trajectory {
        cells: cells.as_ptr(),
        n_cells: cells.len(),
        actions: actions.as_ptr(),
        n_actions: actions.len(),
    };
    let nan = bf_features {
        phi: [f32::NAN, 0.0, 0.0, 0.0],
        goal: 0.0,
    };
    let huge = bf_features {
        phi: [1.0e7, 0.0, 0.0, 0.0],
        goal: 0.0,
    };
    let opts = [bf_features::default(); 66];
    static LONG_CELLS: [u16; 66] = [0; 66];
    static LONG_ACTIONS: [u8; 65] = [0; 65];
    // Other buffers for failed re-initialisations: none of them may touch the object.
    let hyps: Vec<f32> = (0..8).map(|i| i as f32 * 0.1).collect();
    let mut other = vec![0u64; 1 << 14];
    let o = other.as_mut_ptr().cast::<std::ffi::c_void>();
    let hp = hyps.as_ptr();
    let grid = |g: bf_beta_grid| {
        move || -> bf_status { unsafe { bf_marginal_init_custom(m, wp, hp, 8, &g, o, 1 << 17) } }
    };
    let d = bf_beta_grid::DEFAULT;
    let mut learner_words = vec![0u64; 4096];
    let mut learner: Box<bf_learner> = Box::new(zeroed());
    assert_eq!(
        unsafe {
            bf_learner_init(
                &mut *learner,
                wp,
                8,
                learner_words.as_mut_ptr().cast(),
                32768,
            )
        },
        bf_status::Ok
    );
    let lp: *mut bf_learner = &mut *learner;
    let learner_before =
        unsafe { std::slice::from_raw_parts(lp.cast::<u64>(), BF_LEARNER_WORDS) }.to_vec();
    let mut zero: Box<bf_marginal> = Box::new(zeroed());
    let zp: *mut bf_marginal = &mut *zero;
    let cases: Vec<Case> = vec![
        (
            "null object",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_marginal_observe_demonstration(ptr::null_mut(), &good) }),
        ),
        (
            "null trajectory",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_marginal_observe_demonstration(m, ptr::null()) }),
        ),
        (
            "null summary",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_marginal_summary(m, ptr::null_mut()) }),
        ),
        (
            "null beta out",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_marginal_beta(m, BF_FEEDBACK_ESTOP, 0.5, ptr::null_mut()) }),
        ),
        (
            "misaligned object",
            bf_status::Misaligned,
            Box::new(|| unsafe { bf_marginal_reset(m.cast::<u8>().add(4).cast()) }),
        ),
        (
            "zeroed object",
            bf_status::NotInitialised,
            Box::new(|| unsafe { bf_marginal_reset(zp) }),
        ),
        (
            "a learner as a marginal",
            bf_status::WrongKind,
            Box::new(|| unsafe { bf_marginal_reset(lp.cast()) }),
        ),
        (
            "a marginal as a learner",
            bf_status::WrongKind,
            Box::new(|| unsafe { bf_learner_reset(m.cast()) }),
        ),
        (
            "a world as a marginal",
            bf_status::WrongKind,
            Box::new(|| unsafe { bf_marginal_observe_demonstration(wp.cast_mut().cast(), &good) }),
        ),
        (
            "feedback type",
            bf_status::BadFeedbackType,
            Box::new(|| unsafe { bf_marginal_beta(m, 4, 0.5, &mut bf_beta_bayes::default()) }),
        ),
        (
            "feedback type of log-probs",
            bf_status::BadFeedbackType,
            Box::new(|| unsafe { bf_marginal_beta_log_probs(m, 9, [0.0f32; 61].as_mut_ptr(), 61) }),
        ),
        (
            "quantile",
            bf_status::Parameter,
            Box::new(|| unsafe {
                bf_marginal_beta(m, BF_FEEDBACK_ESTOP, 1.5, &mut bf_beta_bayes::default())
            }),
        ),
        (
            "NaN quantile",
            bf_status::Parameter,
            Box::new(|| unsafe {
                bf_marginal_beta(
                    m,
                    BF_FEEDBACK_ESTOP,
                    f32::NAN,
                    &mut bf_beta_bayes::default(),
                )
            }),
        ),
        (
            "cell",
            bf_status::CellOutOfRange,
            Box::new(|| unsafe { bf_marginal_observe_demonstration(m, &t(&[0, 1, 99], &[3, 3])) }),
        ),
        (
            "action",
            bf_status::ActionOutOfRange,
            Box::new(|| unsafe { bf_marginal_observe_demonstration(m, &t(&[0, 1], &[4])) }),
        ),
        (
            "impossible",
            bf_status::ImpossibleTransition,
            Box::new(|| unsafe { bf_marginal_observe_demonstration(m, &t(&[0, 5], &[3])) }),
        ),
        (
            "after goal",
            bf_status::StepAfterGoal,
            Box::new(|| unsafe {
                bf_marginal_observe_comparison(m, &good, &t(&[7, 11, 10], &[1, 2]), BF_PREFER_A)
            }),
        ),
        (
            "too long",
            bf_status::TrajectoryTooLong,
            Box::new(|| unsafe { bf_marginal_observe_estop(m, &t(&[0; 10], &[0; 9]), 0) }),
        ),
        (
            "beyond capacity",
            bf_status::TrajectoryTooLong,
            Box::new(|| unsafe { bf_marginal_observe_estop(m, &t(&LONG_CELLS, &LONG_ACTIONS), 0) }),
        ),
        (
            "shape",
            bf_status::TrajectoryShape,
            Box::new(|| unsafe { bf_marginal_observe_estop(m, &t(&[0, 1, 2], &[3]), 0) }),
        ),
        (
            "no cells",
            bf_status::TrajectoryShape,
            Box::new(|| unsafe { bf_marginal_observe_estop(m, &t(&[], &[]), 0) }),
        ),
        (
            "stop",
            bf_status::ChoiceOutOfRange,
            Box::new(|| unsafe { bf_marginal_observe_estop(m, &good, 6) }),
        ),
        (
            "preference",
            bf_status::ChoiceOutOfRange,
            Box::new(|| unsafe { bf_marginal_observe_comparison(m, &good, &good, 2) }),
        ),
        (
            "chosen",
            bf_status::ChoiceOutOfRange,
            Box::new(|| unsafe { bf_marginal_observe_choice(m, opts.as_ptr(), 3, 3) }),
        ),
        (
            "no options",
            bf_status::OptionCount,
            Box::new(|| unsafe { bf_marginal_observe_choice(m, opts.as_ptr(), 0, 0) }),
        ),
        (
            "66 options",
            bf_status::OptionCount,
            Box::new(|| unsafe { bf_marginal_observe_choice(m, opts.as_ptr(), 66, 0) }),
        ),
        (
            "NaN option",
            bf_status::NotFinite,
            Box::new(|| unsafe { bf_marginal_observe_choice(m, &nan, 1, 0) }),
        ),
        (
            "huge option",
            bf_status::Magnitude,
            Box::new(|| unsafe { bf_marginal_observe_choice(m, &huge, 1, 0) }),
        ),
        (
            "9 demonstrations",
            bf_status::Capacity,
            Box::new(|| unsafe { bf_marginal_observe_demonstrations(m, [good; 9].as_ptr(), 9) }),
        ),
        (
            "no demonstrations",
            bf_status::Parameter,
            Box::new(|| unsafe { bf_marginal_observe_demonstrations(m, [good; 1].as_ptr(), 0) }),
        ),
        (
            "second demonstration of a batch",
            bf_status::ImpossibleTransition,
            Box::new(|| unsafe {
                bf_marginal_observe_demonstrations(m, [good, t(&[0, 5], &[3])].as_ptr(), 2)
            }),
        ),
        (
            "short log-weights",
            bf_status::BufferTooSmall,
            Box::new(|| unsafe { bf_marginal_log_weights(m, [0.0f32; 23].as_mut_ptr(), 23) }),
        ),
        (
            "short beta log-probs",
            bf_status::BufferTooSmall,
            Box::new(|| unsafe {
                bf_marginal_beta_log_probs(m, BF_FEEDBACK_CHOICE, [0.0f32; 60].as_mut_ptr(), 60)
            }),
        ),
        (
            "short grid betas",
            bf_status::BufferTooSmall,
            Box::new(|| unsafe { bf_marginal_grid_betas(m, [0.0f32; 60].as_mut_ptr(), 60) }),
        ),
        // Re-initialisations that fail leave the initialised object as it was.
        (
            "grid bounds",
            bf_status::BetaBounds,
            Box::new(grid(bf_beta_grid {
                beta_min: 2.0,
                beta_max: 1.0,
                ..d
            })),
        ),
        (
            "NaN grid bound",
            bf_status::BetaBounds,
            Box::new(grid(bf_beta_grid {
                beta_max: f32::NAN,
                ..d
            })),
        ),
        (
            "grid below BF_BETA_MIN",
            bf_status::BadBeta,
            Box::new(grid(bf_beta_grid {
                beta_min: 1.0e-9,
                ..d
            })),
        ),
        (
            "grid above BF_BETA_MAX",
            bf_status::BadBeta,
            Box::new(grid(bf_beta_grid {
                beta_max: 1.0e7,
                ..d
            })),
        ),
        (
            "one grid point",
            bf_status::BetaGridPoints,
            Box::new(grid(bf_beta_grid { points: 1, ..d })),
        ),
        (
            "257 grid points",
            bf_status::Capacity,
            Box::new(grid(bf_beta_grid { points: 257, ..d })),
        ),
        (
            "prior sd 0",
            bf_status::Parameter,
            Box::new(grid(bf_beta_grid { prior_sd: 0.0, ..d })),
        ),
        (
            "NaN prior mean",
            bf_status::NotFinite,
            Box::new(grid(bf_beta_grid {
                prior_mean: f32::NAN,
                ..d
            })),
        ),
        (
            "huge prior sd",
            bf_status::Magnitude,
            Box::new(grid(bf_beta_grid {
                prior_sd: 1.0e7,
                ..d
            })),
        ),
        (
            "null grid",
            bf_status::NullPointer,
            Box::new(|| unsafe {
                bf_marginal_init_custom(m, wp, hyps.as_ptr(), 8, ptr::null(), o, 1 << 17)
            }),
        ),
        (
            "hypothesis length",
            bf_status::LengthMismatch,
            Box::new(|| unsafe {
                bf_marginal_init_custom(m, wp, hyps.as_ptr(), 6, &d, o, 1 << 17)
            }),
        ),
        (
            "no hypotheses",
            bf_status::HypothesisCount,
            Box::new(|| unsafe { bf_marginal_init(m, wp, 0, o, 1 << 17) }),
        ),
        (
            "4097 hypotheses",
            bf_status::HypothesisCount,
            Box::new(|| unsafe { bf_marginal_init(m, wp, 4097, o, 1 << 17) }),
        ),
        (
            "NaN hypothesis",
            bf_status::NotFinite,
            Box::new(|| unsafe {
                bf_marginal_init_hypotheses(m, wp, [f32::NAN; 4].as_ptr(), 4, o, 1 << 17)
            }),
        ),
        (
            "huge hypothesis",
            bf_status::Magnitude,
            Box::new(|| unsafe {
                bf_marginal_init_hypotheses(m, wp, [2.0e6f32; 4].as_ptr(), 4, o, 1 << 17)
            }),
        ),
        (
            "small storage",
            bf_status::BufferTooSmall,
            Box::new(|| unsafe {
                let need = BF_MARGINAL_STORAGE_SLACK + 20 * 2 + 16 * 2 * 61 + 96 * CELLS;
                bf_marginal_init_hypotheses(m, wp, hyps.as_ptr(), 8, o, need - 1)
            }),
        ),
        (
            "misaligned storage",
            bf_status::Misaligned,
            Box::new(|| unsafe {
                bf_marginal_init(m, wp, 2, o.cast::<u8>().add(4).cast(), 1 << 16)
            }),
        ),
        (
            "null storage",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_marginal_init(m, wp, 2, ptr::null_mut(), 1 << 16) }),
        ),
        (
            "null world",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_marginal_init(m, ptr::null(), 2, o, 1 << 16) }),
        ),
        (
            "storage over the object",
            bf_status::Parameter,
            Box::new(|| unsafe {
                bf_marginal_init(
                    m,
                    wp,
                    2,
                    m.cast::<u8>().wrapping_sub(1 << 13).cast(),
                    1 << 14,
                )
            }),
        ),
    ];
    for (what, want, call) in &cases {
        assert_eq!(call(), *want, "{what}");
        assert_eq!(f.snapshot(), before, "{what} changed the object");
    }
    let after = unsafe { std::slice::from_raw_parts(lp.cast::<u64>(), BF_LEARNER_WORDS) };
    assert_eq!(
        after,
        &learner_before[..],
        "a marginal call changed a learner"
    );
    assert!(
        other.iter().all(|w| *w == 0),
        "a failed init wrote into its storage"
    );
    assert!(
        unsafe { std::slice::from_raw_parts(zp.cast::<u64>(), BF_MARGINAL_WORDS) }
            .iter()
            .all(|w| *w == 0)
    );
}

#[test]
fn a_copy_reports_moved_and_changed_storage_reports_corrupt() {
    let (cw, world) = small_world();
    let mut f = Fixture::new(cw, 8);
    assert_eq!(small_observations(&world)[1].apply_c(f.m()), bf_status::Ok);
    let before = f.snapshot();
    let copy: Box<bf_marginal> = Box::new(unsafe { ptr::read(&*f.m) });
    let mut s = bf_summary::default();
    assert_eq!(
        unsafe { bf_marginal_summary(&*copy, &mut s) },
        bf_status::Moved
    );
    let good: Walk = (vec![0, 1], vec![3]);
    let copy_ptr = Box::into_raw(copy);
    assert_eq!(
        unsafe { bf_marginal_observe_demonstration(copy_ptr, &c_traj(&good)) },
        bf_status::Moved
    );
    drop(unsafe { Box::from_raw(copy_ptr) });
    assert_eq!(f.snapshot(), before);
    assert_eq!(unsafe { bf_marginal_summary(&*f.m, &mut s) }, bf_status::Ok);
    // A NaN written into a table entry (past the 16-aligned hypotheses and weights).
    let base = f.storage.as_ptr() as usize;
    let pad = base.next_multiple_of(16) - base;
    let entry = (pad + 20 * 8) / 4 + 5;
    let words = f.storage.as_mut_ptr().cast::<f32>();
    unsafe { *words.add(entry) = f32::NAN };
    let corrupt = f.snapshot();
    assert_eq!(
        unsafe { bf_marginal_summary(&*f.m, &mut s) },
        bf_status::StorageCorrupt
    );
    assert_eq!(
        unsafe { bf_marginal_reset(f.m()) },
        bf_status::StorageCorrupt
    );
    assert_eq!(f.snapshot(), corrupt);
    unsafe { *words.add(entry) = 0.0 };
    // A NaN in any weight of a stored hypothesis (the first one's four).
    for lane in 0..4 {
        let at = pad / 4 + lane;
        let kept = unsafe { *words.add(at) };
        unsafe { *words.add(at) = f32::NAN };
        assert_eq!(
            unsafe { bf_marginal_summary(&*f.m, &mut s) },
            bf_status::StorageCorrupt,
            "NaN in lane {lane}"
        );
        unsafe { *words.add(at) = kept };
    }
    assert_eq!(unsafe { bf_marginal_summary(&*f.m, &mut s) }, bf_status::Ok);
    // A handle whose grid was changed outside the library.
    let grid_word = f.m().cast::<u64>();
    unsafe { *grid_word.add(5) = u64::MAX };
    assert_eq!(
        unsafe { bf_marginal_summary(&*f.m, &mut s) },
        bf_status::StorageCorrupt
    );
}

#[test]
fn storage_size_is_the_documented_formula_and_exactly_enough_at_either_alignment() {
    let (cw, _) = small_world();
    for (n, points) in [(1usize, 2usize), (7, 61), (100, 256)] {
        let bytes = storage_size(&cw, n, points);
        assert_eq!(
            bytes,
            BF_MARGINAL_STORAGE_SLACK
                + BF_MARGINAL_STORAGE_PER_HYPOTHESIS * n
                + BF_MARGINAL_STORAGE_PER_HYPOTHESIS_POINT * n * points
                + BF_MARGINAL_STORAGE_PER_CELL * CELLS
        );
        let grid = bf_beta_grid {
            points: points as u32,
            ..bf_beta_grid::DEFAULT
        };
        let hyps = vec![0.25f32; 4 * n];
        let mut buf = vec![0u64; bytes.div_ceil(8) + 2];
        for shift in [0usize, 1] {
            let p = unsafe {
                buf.as_mut_ptr()
                    .add(shift + !(buf.as_ptr() as usize).is_multiple_of(16) as usize)
            };
            let mut m: Box<bf_marginal> = Box::new(zeroed());
            let mut init = |len| unsafe {
                bf_marginal_init_custom(
                    &mut *m,
                    &*cw,
                    hyps.as_ptr(),
                    hyps.len(),
                    &grid,
                    p.cast(),
                    len,
                )
            };
            assert_eq!(init(bytes - 1), bf_status::BufferTooSmall);
            assert_eq!(init(bytes), bf_status::Ok);
            let mut s = bf_summary::default();
            assert_eq!(unsafe { bf_marginal_summary(&*m, &mut s) }, bf_status::Ok);
            assert!((s.entropy - (n as f32).ln()).abs() < 1e-4 * (n as f32).ln().max(1.0));
            let mut count = 0;
            assert_eq!(
                unsafe { bf_marginal_hypothesis_count(&*m, &mut count) },
                bf_status::Ok
            );
            assert_eq!(count, n);
        }
    }
    let mut bytes = 0;
    for (n, points, want) in [
        (0, 61, bf_status::HypothesisCount),
        (4097, 61, bf_status::HypothesisCount),
        (8, 1, bf_status::BetaGridPoints),
        (8, 257, bf_status::Capacity),
    ] {
        assert_eq!(
            unsafe { bf_marginal_storage_size(&*cw, n, points, &mut bytes) },
            want
        );
    }
}

/// A learner beside the marginal learner, on its own storage.
struct Learner {
    l: Box<bf_learner>,
    storage: Vec<u64>,
}

impl Learner {
    fn new(world: &bf_world, n: usize) -> Self {
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_learner_storage_size(world, n, &mut bytes) },
            bf_status::Ok
        );
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut l: Box<bf_learner> = Box::new(zeroed());
        let s = unsafe { bf_learner_init(&mut *l, world, n, storage.as_mut_ptr().cast(), bytes) };
        assert_eq!(s, bf_status::Ok);
        Learner { l, storage }
    }

    fn snapshot(&self) -> (Vec<u64>, Vec<u64>) {
        let words: &[u64] = unsafe {
            std::slice::from_raw_parts((&*self.l as *const bf_learner).cast(), BF_LEARNER_WORDS)
        };
        (words.to_vec(), self.storage.clone())
    }
}

#[test]
fn the_mirrored_entry_points_refuse_the_same_calls_with_the_same_status() {
    let (cw, _) = small_world();
    let n = 8;
    let mut f = Fixture::new(small_world().0, n);
    let mut lf = Learner::new(&cw, n);
    let (l, m) = (&mut *lf.l as *mut bf_learner, f.m());
    let (lz, mz): (*mut bf_learner, *mut bf_marginal) = (
        Box::into_raw(Box::new(zeroed())),
        Box::into_raw(Box::new(zeroed())),
    );
    let before = (lf.snapshot(), f.snapshot());
    let (t, jump) = (traj(&PATH, &MOVES), traj(&[0, 2], &[3]));
    let opts = [bf_features::default(); 2];
    let mut out = [0.0f32; 64];
    let (mut count, mut k, mut s) = (0usize, 0u32, bf_summary::default());
    let nan = [f32::NAN; 8];
    let fib = {
        let mut v = vec![0.0f32; 4 * n];
        assert_eq!(
            unsafe { bf_hypotheses_fibonacci(v.as_mut_ptr(), v.len()) },
            bf_status::Ok
        );
        v
    };
    let mut st = vec![0u64; 1 << 16];
    let (sp, sn) = (st.as_mut_ptr().cast::<u8>(), st.len() * 8);
    let odd = unsafe { sp.add(4) }.cast();
    let (lnew, mnew): (*mut bf_learner, *mut bf_marginal) = (
        Box::into_raw(Box::new(zeroed())),
        Box::into_raw(Box::new(zeroed())),
    );
    let cells = BF_BETA_GRID_POINTS;
    let null = ptr::null_mut::<f32>();
    let inside = f.storage.as_mut_ptr().cast::<bf_summary>();
    let linside = lf.storage.as_mut_ptr().cast::<bf_summary>();
    let cases: Vec<(&str, bf_status, bf_status)> = unsafe {
        vec![
            (
                "storage_size: no hypotheses",
                bf_learner_storage_size(&*cw, 0, &mut count),
                bf_marginal_storage_size(&*cw, 0, cells, &mut count),
            ),
            (
                "storage_size: NULL world",
                bf_learner_storage_size(ptr::null(), n, &mut count),
                bf_marginal_storage_size(ptr::null(), n, cells, &mut count),
            ),
            (
                "storage_size: NULL out",
                bf_learner_storage_size(&*cw, n, ptr::null_mut()),
                bf_marginal_storage_size(&*cw, n, cells, ptr::null_mut()),
            ),
            (
                "init: NULL object",
                bf_learner_init(ptr::null_mut(), &*cw, n, sp.cast(), sn),
                bf_marginal_init(ptr::null_mut(), &*cw, n, sp.cast(), sn),
            ),
            (
                "init: a learner passed as the world",
                bf_learner_init(lnew, l.cast(), n, sp.cast(), sn),
                bf_marginal_init(mnew, l.cast(), n, sp.cast(), sn),
            ),
            (
                "init: too many hypotheses",
                bf_learner_init(lnew, &*cw, BF_MAX_HYPOTHESES + 1, sp.cast(), sn),
                bf_marginal_init(mnew, &*cw, BF_MAX_HYPOTHESES + 1, sp.cast(), sn),
            ),
            (
                "init: storage too small",
                bf_learner_init(lnew, &*cw, n, sp.cast(), 64),
                bf_marginal_init(mnew, &*cw, n, sp.cast(), 64),
            ),
            (
                "init: misaligned storage",
                bf_learner_init(lnew, &*cw, n, odd, sn - 8),
                bf_marginal_init(mnew, &*cw, n, odd, sn - 8),
            ),
            (
                "init: storage over the object",
                bf_learner_init(sp.cast(), &*cw, n, sp.cast(), sn),
                bf_marginal_init(sp.cast(), &*cw, n, sp.cast(), sn),
            ),
            (
                "init_hypotheses: not whole 4-vectors",
                bf_learner_init_hypotheses(lnew, &*cw, fib.as_ptr(), 7, sp.cast(), sn),
                bf_marginal_init_hypotheses(mnew, &*cw, fib.as_ptr(), 7, sp.cast(), sn),
            ),
            (
                "init_hypotheses: NaN",
                bf_learner_init_hypotheses(lnew, &*cw, nan.as_ptr(), 8, sp.cast(), sn),
                bf_marginal_init_hypotheses(mnew, &*cw, nan.as_ptr(), 8, sp.cast(), sn),
            ),
            (
                "init_hypotheses: inside the storage",
                bf_learner_init_hypotheses(lnew, &*cw, sp.cast(), 8, sp.cast(), sn),
                bf_marginal_init_hypotheses(mnew, &*cw, sp.cast(), 8, sp.cast(), sn),
            ),
            (
                "hypothesis_count: NULL out",
                bf_learner_hypothesis_count(l, ptr::null_mut()),
                bf_marginal_hypothesis_count(m, ptr::null_mut()),
            ),
            (
                "hypothesis_count: zeroed",
                bf_learner_hypothesis_count(lz, &mut count),
                bf_marginal_hypothesis_count(mz, &mut count),
            ),
            (
                "observation_count: unknown type",
                bf_learner_observation_count(l, 4, &mut k),
                bf_marginal_observation_count(m, 4, &mut k),
            ),
            (
                "observation_count: the other kind",
                bf_learner_observation_count(m.cast(), 0, &mut k),
                bf_marginal_observation_count(l.cast(), 0, &mut k),
            ),
            (
                "observe_demonstration: NULL",
                bf_learner_observe_demonstration(l, ptr::null()),
                bf_marginal_observe_demonstration(m, ptr::null()),
            ),
            (
                "observe_demonstrations: none",
                bf_learner_observe_demonstrations(l, &t, 0),
                bf_marginal_observe_demonstrations(m, &t, 0),
            ),
            (
                "observe_demonstrations: too many",
                bf_learner_observe_demonstrations(l, &t, BF_MAX_DEMONSTRATIONS + 1),
                bf_marginal_observe_demonstrations(m, &t, BF_MAX_DEMONSTRATIONS + 1),
            ),
            (
                "observe_demonstrations: impossible",
                bf_learner_observe_demonstrations(l, &jump, 1),
                bf_marginal_observe_demonstrations(m, &jump, 1),
            ),
            (
                "observe_comparison: preferred 2",
                bf_learner_observe_comparison(l, &t, &t, 2),
                bf_marginal_observe_comparison(m, &t, &t, 2),
            ),
            (
                "observe_comparison: zeroed",
                bf_learner_observe_comparison(lz, &t, &t, BF_PREFER_A),
                bf_marginal_observe_comparison(mz, &t, &t, BF_PREFER_A),
            ),
            (
                "observe_estop: past the end",
                bf_learner_observe_estop(l, &t, 6),
                bf_marginal_observe_estop(m, &t, 6),
            ),
            (
                "observe_choice: no options",
                bf_learner_observe_choice(l, opts.as_ptr(), 0, 0),
                bf_marginal_observe_choice(m, opts.as_ptr(), 0, 0),
            ),
            (
                "observe_choice: chosen out of range",
                bf_learner_observe_choice(l, opts.as_ptr(), 2, 2),
                bf_marginal_observe_choice(m, opts.as_ptr(), 2, 2),
            ),
            (
                "summary: NULL out",
                bf_learner_summary(l, ptr::null_mut()),
                bf_marginal_summary(m, ptr::null_mut()),
            ),
            (
                "summary: out in the storage",
                bf_learner_summary(l, linside),
                bf_marginal_summary(m, inside),
            ),
            (
                "summary: zeroed",
                bf_learner_summary(lz, &mut s),
                bf_marginal_summary(mz, &mut s),
            ),
            (
                "log_weights: short",
                bf_learner_log_weights(l, out.as_mut_ptr(), n - 1),
                bf_marginal_log_weights(m, out.as_mut_ptr(), n - 1),
            ),
            (
                "log_weights: NULL",
                bf_learner_log_weights(l, null, n),
                bf_marginal_log_weights(m, null, n),
            ),
            (
                "reset: NULL",
                bf_learner_reset(ptr::null_mut()),
                bf_marginal_reset(ptr::null_mut()),
            ),
            (
                "reset: the other kind",
                bf_learner_reset(m.cast()),
                bf_marginal_reset(l.cast()),
            ),
        ]
    };
    let differ: Vec<String> = cases
        .iter()
        .filter(|(_, a, b)| a != b || *a == bf_status::Ok)
        .map(|(what, a, b)| format!("{what}: learner {a:?}, marginal {b:?}"))
        .collect();
    assert!(differ.is_empty(), "{differ:#?}");
    assert_eq!((lf.snapshot(), f.snapshot()), before);
    assert!(out.iter().all(|&x| x == 0.0) && s == bf_summary::default());
    unsafe {
        for p in [lz, lnew] {
            drop(Box::from_raw(p));
        }
        for p in [mz, mnew] {
            drop(Box::from_raw(p));
        }
    }
}
