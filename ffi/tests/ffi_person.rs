//! The C person (`bf_person`) against the Rust `SimulatedHuman`: for every
//! bias, the same seed gives the same demonstrations, comparisons, e-stops and
//! choices bit for bit; a neutral bias is the unbiased person; each bias
//! reaches exactly the feedback types MODEL.md §8 gives it; and every bad bias
//! value is refused with its status and the person left byte for byte alone.

use betafit::plan::{self, Agent, Bias, PlanSpec};
use betafit::rng::SplitMix64;
use betafit::sample;
use betafit::sim::SimulatedHuman;
use betafit::world::{Features, Trajectory, World};
use betafit::{Preference, Vec4, LANES};
use betafit_ffi::*;

mod common;
use common::*;

const THETA: [f32; 4] = [0.9, -0.6, 0.3, -1.2];
const BETAS: [f32; 4] = [2.0, 1.5, 3.0, 0.7];
const SEED: u64 = 0x5eed_0fbe;
const ROUNDS: usize = 40;

fn colours() -> [u8; 100] {
    let mut c = [0u8; 100];
    betafit::world::random_colours(11, &mut c);
    c
}

fn c_world() -> bf_world {
    let c = colours();
    let mut w: bf_world = zeroed();
    assert_eq!(
        unsafe { bf_world_init_paper(&mut w, c.as_ptr(), c.len()) },
        bf_status::Ok
    );
    w
}

/// The biases exercised: (gamma_h, BF_BIAS_*, param) and the core's `Bias`.
fn biases() -> Vec<(f32, bf_bias_kind, f32, Bias)> {
    vec![
        (1.0, BF_BIAS_NONE, 0.0, Bias::None),
        (0.7, BF_BIAS_NONE, 0.0, Bias::None),
        (1.0, BF_BIAS_EXTREMAL, 0.4, Bias::Extremal(0.4)),
        (0.85, BF_BIAS_EXTREMAL, 1.0, Bias::Extremal(1.0)),
        (1.0, BF_BIAS_OPTIMISM, 2.5, Bias::Optimism(2.5)),
        (0.9, BF_BIAS_OPTIMISM, -1.5, Bias::Optimism(-1.5)),
        (1.0, BF_BIAS_OPTIMISM, 0.0, Bias::Optimism(0.0)),
    ]
}

/// A C person with the test's reward, betas and seed, and a bias.
fn c_person(world: &bf_world, gamma_h: f32, kind: bf_bias_kind, param: f32) -> bf_person {
    let mut p: bf_person = zeroed();
    let theta = bf_reward { w: THETA };
    assert_eq!(
        unsafe { bf_person_init(&mut p, world, theta, BETAS.as_ptr(), 4, SEED) },
        bf_status::Ok
    );
    assert_eq!(
        unsafe { bf_person_set_bias(&mut p, gamma_h, kind, param) },
        bf_status::Ok
    );
    p
}

fn words(p: &bf_person) -> [u64; BF_PERSON_WORDS] {
    // SAFETY: bf_person is exactly BF_PERSON_WORDS u64 words (repr(C) array).
    unsafe { std::mem::transmute::<bf_person, [u64; BF_PERSON_WORDS]>(*p) }
}

fn c_traj(t: &Trajectory) -> bf_trajectory {
    bf_trajectory {
        cells: t.states().as_ptr(),
        n_cells: t.states().len(),
        actions: t.actions().as_ptr(),
        n_actions: t.actions().len(),
    }
}

/// Robot trajectories to compare and stop, from an unbiased planner with
/// another reward (independent of both people's streams).
fn robot_paths(world: &World, n: usize) -> Vec<Trajectory> {
    let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(world)];
    let mut table = vec![0.0f32; plan::value_table_len(world)];
    let mut rng = SplitMix64::new(99);
    let agent = Agent::new(Vec4::new(-0.2, 0.5, 0.8, -0.4), 1.0);
    (0..n)
        .map(|i| {
            let start = (i * 37) % (world.cells() - 1);
            sample::demonstration(world, &agent, start, &mut ws, &mut table, &mut rng).unwrap()
        })
        .collect()
}

/// Everything a person said in one session, in order.
#[derive(Debug, PartialEq)]
struct Transcript {
    demos: Vec<(Vec<u16>, Vec<u8>)>,
    prefs: Vec<u32>,
    stops: Vec<usize>,
    choices: Vec<usize>,
}

/// Which questions a session asks each round.
#[derive(Clone, Copy)]
struct Ask {
    demo: bool,
    compare: bool,
    estop: bool,
    choose: bool,
}
const ALL: Ask = Ask {
    demo: true,
    compare: true,
    estop: true,
    choose: true,
};

fn options(world: &World, paths: &[Trajectory], r: usize) -> Vec<Features> {
    (0..5)
        .map(|j| world.features(&paths[(r + 3 * j) % paths.len()], 0.95))
        .collect()
}

fn start_of(r: usize, world: &World) -> usize {
    (r * 13 + 5) % (world.cells() - 1)
}

/// A session with the C person.
fn c_session(p: &mut bf_person, world: &World, paths: &[Trajectory], ask: Ask) -> Transcript {
    let cw = c_world();
    let mut n = 0;
    assert_eq!(unsafe { bf_person_scratch_len(&cw, &mut n) }, bf_status::Ok);
    let mut scratch = vec![0.0f32; n];
    let mut out = Transcript {
        demos: vec![],
        prefs: vec![],
        stops: vec![],
        choices: vec![],
    };
    for r in 0..ROUNDS {
        if ask.demo {
            let (mut cells, mut actions, mut len) = ([0u16; 65], [0u8; 64], 0usize);
            let s = unsafe {
                bf_person_demonstrate(
                    p,
                    start_of(r, world) as bf_cell,
                    scratch.as_mut_ptr(),
                    n,
                    cells.as_mut_ptr(),
                    cells.len(),
                    actions.as_mut_ptr(),
                    actions.len(),
                    &mut len,
                )
            };
            assert_eq!(s, bf_status::Ok);
            out.demos
                .push((cells[..=len].to_vec(), actions[..len].to_vec()));
        }
        let (a, b) = (&paths[r % paths.len()], &paths[(r + 1) % paths.len()]);
        if ask.compare {
            let mut pref = 9;
            let s = unsafe { bf_person_compare(p, &c_traj(a), &c_traj(b), &mut pref) };
            assert_eq!(s, bf_status::Ok);
            out.prefs.push(pref);
        }
        if ask.estop {
            let mut stop = usize::MAX;
            assert_eq!(
                unsafe { bf_person_estop(p, &c_traj(b), &mut stop) },
                bf_status::Ok
            );
            out.stops.push(stop);
        }
        if ask.choose {
            let opts: Vec<bf_features> = options(world, paths, r)
                .iter()
                .map(|f| bf_features {
                    phi: f.phi.to_array(),
                    goal: f.goal,
                })
                .collect();
            let mut j = usize::MAX;
            let s = unsafe { bf_person_choose(p, opts.as_ptr(), opts.len(), &mut j) };
            assert_eq!(s, bf_status::Ok);
            out.choices.push(j);
        }
    }
    out
}

/// The same session with the Rust `SimulatedHuman`, computed without the FFI.
fn rust_session(h: &SimulatedHuman, world: &World, paths: &[Trajectory], ask: Ask) -> Transcript {
    let mut rng = SplitMix64::new(SEED);
    let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(world)];
    let mut table = vec![0.0f32; plan::value_table_len(world)];
    let mut out = Transcript {
        demos: vec![],
        prefs: vec![],
        stops: vec![],
        choices: vec![],
    };
    for r in 0..ROUNDS {
        if ask.demo {
            let t = h
                .demonstration(world, start_of(r, world), &mut ws, &mut table, &mut rng)
                .unwrap();
            out.demos.push((t.states().to_vec(), t.actions().to_vec()));
        }
        let (a, b) = (&paths[r % paths.len()], &paths[(r + 1) % paths.len()]);
        if ask.compare {
            out.prefs
                .push(match h.comparison(world, a, b, &mut rng).unwrap() {
                    Preference::A => BF_PREFER_A,
                    Preference::B => BF_PREFER_B,
                });
        }
        if ask.estop {
            out.stops.push(h.estop(world, b, &mut rng).unwrap());
        }
        if ask.choose {
            let opts = options(world, paths, r);
            out.choices.push(h.choice(world, &opts, &mut rng).unwrap());
        }
    }
    out
}

fn core_world() -> World {
    World::paper(&colours())
}

#[test]
fn c_person_answers_as_the_simulated_human_with_the_same_bias_bit_for_bit() {
    let world = core_world();
    let paths = robot_paths(&world, 16);
    let cw = c_world();
    for (g, kind, param, bias) in biases() {
        let spec = PlanSpec::new(g, bias).unwrap();
        let human = SimulatedHuman::new(Vec4::from_array(THETA), BETAS, spec).unwrap();
        let expected = rust_session(&human, &world, &paths, ALL);
        let mut p = c_person(&cw, g, kind, param);
        let got = c_session(&mut p, &world, &paths, ALL);
        assert_eq!(got, expected, "gamma_h {g}, kind {kind}, param {param}");
        // The answers vary (a session that always said the same would match trivially).
        assert!(got.prefs.contains(&BF_PREFER_A) && got.prefs.contains(&BF_PREFER_B));
        assert!(got.stops.iter().any(|&s| s != got.stops[0]));
        assert!(got.demos.iter().any(|d| d.1.len() > 2));
    }
}

#[test]
fn neutral_bias_reproduces_the_unbiased_person_exactly() {
    let world = core_world();
    let paths = robot_paths(&world, 16);
    let cw = c_world();
    // Never given a bias.
    let mut plain: bf_person = zeroed();
    let theta = bf_reward { w: THETA };
    assert_eq!(
        unsafe { bf_person_init(&mut plain, &cw, theta, BETAS.as_ptr(), 4, SEED) },
        bf_status::Ok
    );
    let plain_words = words(&plain);
    let reference = c_session(&mut plain, &world, &paths, ALL);
    // The unbiased Rust person (PlanSpec::UNBIASED, built without the FFI).
    let rational = SimulatedHuman::rational(Vec4::from_array(THETA), BETAS).unwrap();
    assert_eq!(rust_session(&rational, &world, &paths, ALL), reference);

    // gamma_h = 1 with no bias: the same words as never setting one, whatever param says.
    let mut none = c_person(&cw, 1.0, BF_BIAS_NONE, 123.0);
    assert_eq!(words(&none), plain_words);
    assert_eq!(c_session(&mut none, &world, &paths, ALL), reference);
    // Optimism with tau = 0 tilts nothing.
    let mut tau0 = c_person(&cw, 1.0, BF_BIAS_OPTIMISM, 0.0);
    assert_eq!(c_session(&mut tau0, &world, &paths, ALL), reference);
    // A biased person set back to neutral is the plain person again.
    let mut back = c_person(&cw, 0.5, BF_BIAS_EXTREMAL, 0.5);
    assert_eq!(
        unsafe { bf_person_set_bias(&mut back, 1.0, BF_BIAS_NONE, 0.0) },
        bf_status::Ok
    );
    assert_eq!(words(&back), plain_words);
}

#[test]
fn each_bias_changes_exactly_the_feedback_types_it_applies_to() {
    let world = core_world();
    let paths = robot_paths(&world, 16);
    let cw = c_world();
    let only = |demo, compare, estop, choose| Ask {
        demo,
        compare,
        estop,
        choose,
    };
    let session = |g, kind, param, ask| {
        let mut p = c_person(&cw, g, kind, param);
        c_session(&mut p, &world, &paths, ask)
    };
    let unbiased = |ask| session(1.0, BF_BIAS_NONE, 0.0, ask);
    let (demos, cmps) = (
        only(true, false, false, false),
        only(false, true, false, false),
    );
    let (stops, choices) = (
        only(false, false, true, false),
        only(false, false, false, true),
    );
    let base = [
        unbiased(demos),
        unbiased(cmps),
        unbiased(stops),
        unbiased(choices),
    ];

    // Myopia: demonstrations, comparisons and e-stops, not choices.
    let myopic = [demos, cmps, stops, choices].map(|a| session(0.5, BF_BIAS_NONE, 0.0, a));
    assert_ne!(myopic[0], base[0]);
    assert_ne!(myopic[1], base[1]);
    assert_ne!(myopic[2], base[2]);
    assert_eq!(myopic[3], base[3]);
    // Extremal and optimism: demonstrations only.
    for (kind, param) in [(BF_BIAS_EXTREMAL, 0.3), (BF_BIAS_OPTIMISM, 3.0)] {
        let s = [demos, cmps, stops, choices].map(|a| session(1.0, kind, param, a));
        assert_ne!(s[0], base[0], "kind {kind}");
        assert_eq!(s[1..], base[1..], "kind {kind}");
    }
}

#[test]
fn bad_bias_values_give_their_status_and_leave_the_person_unchanged() {
    let world = core_world();
    let paths = robot_paths(&world, 16);
    let cw = c_world();
    let mut p = c_person(&cw, 0.9, BF_BIAS_EXTREMAL, 0.5);
    // Advance the stream so that the words are not those of a fresh person.
    let _ = c_session(&mut p, &world, &paths, ALL);
    let before = words(&p);
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    let cases: &[(f32, bf_bias_kind, f32, bf_status)] = &[
        (-0.01, BF_BIAS_NONE, 0.0, bf_status::BadDiscount),
        (1.01, BF_BIAS_NONE, 0.0, bf_status::BadDiscount),
        (nan, BF_BIAS_NONE, 0.0, bf_status::BadDiscount),
        (inf, BF_BIAS_EXTREMAL, 0.5, bf_status::BadDiscount),
        (-inf, BF_BIAS_OPTIMISM, 1.0, bf_status::BadDiscount),
        (1.0, BF_BIAS_EXTREMAL, -0.01, bf_status::BadDiscount),
        (1.0, BF_BIAS_EXTREMAL, 1.01, bf_status::BadDiscount),
        (1.0, BF_BIAS_EXTREMAL, nan, bf_status::BadDiscount),
        (1.0, BF_BIAS_EXTREMAL, inf, bf_status::BadDiscount),
        (1.0, BF_BIAS_OPTIMISM, nan, bf_status::BadDiscount),
        (1.0, BF_BIAS_OPTIMISM, inf, bf_status::BadDiscount),
        (1.0, BF_BIAS_OPTIMISM, -inf, bf_status::BadDiscount),
        (1.0, BF_BIAS_OPTIMISM, 1.0e6 * 1.01, bf_status::Magnitude),
        (1.0, BF_BIAS_OPTIMISM, -1.0e6 * 1.01, bf_status::Magnitude),
        (1.0, 3, 0.0, bf_status::Parameter),
        (1.0, u32::MAX, 0.0, bf_status::Parameter),
    ];
    for &(g, kind, param, want) in cases {
        let s = unsafe { bf_person_set_bias(&mut p, g, kind, param) };
        assert_eq!(s, want, "gamma_h {g}, kind {kind}, param {param}");
        assert_eq!(words(&p), before, "gamma_h {g}, kind {kind}, param {param}");
    }
    // The edges of each range are accepted (on a copy).
    for (g, kind, param) in [
        (0.0, BF_BIAS_NONE, nan),
        (1.0, BF_BIAS_EXTREMAL, 0.0),
        (0.0, BF_BIAS_EXTREMAL, 1.0),
        (1.0, BF_BIAS_OPTIMISM, BF_MAX_MAGNITUDE),
        (1.0, BF_BIAS_OPTIMISM, -BF_MAX_MAGNITUDE),
    ] {
        let mut q = p;
        let s = unsafe { bf_person_set_bias(&mut q, g, kind, param) };
        assert_eq!(s, bf_status::Ok, "gamma_h {g}, kind {kind}, param {param}");
    }
    // Objects that are not a person.
    let s = unsafe { bf_person_set_bias(std::ptr::null_mut(), 1.0, BF_BIAS_NONE, 0.0) };
    assert_eq!(s, bf_status::NullPointer);
    let mut fresh: bf_person = zeroed();
    let s = unsafe { bf_person_set_bias(&mut fresh, 1.0, BF_BIAS_NONE, 0.0) };
    assert_eq!(s, bf_status::NotInitialised);
    assert!(words(&fresh).iter().all(|&w| w == 0));
    // A world's words where a person should be.
    let mut as_person = [0u64; BF_PERSON_WORDS];
    // SAFETY: bf_world is exactly BF_WORLD_WORDS u64 words.
    let wb = unsafe { std::mem::transmute::<bf_world, [u64; BF_WORLD_WORDS]>(cw) };
    as_person[..wb.len()].copy_from_slice(&wb);
    let before = as_person;
    let s = unsafe { bf_person_set_bias(as_person.as_mut_ptr().cast(), 1.0, BF_BIAS_NONE, 0.0) };
    assert_eq!(s, bf_status::WrongKind);
    assert_eq!(as_person, before);
}

#[test]
fn optimism_within_the_magnitude_bound_plans_finite_values_and_beyond_it_does_not() {
    // The largest rewards the ABI accepts, tau at +-BF_MAX_MAGNITUDE: every soft
    // value and log-policy the demonstrations sample from is finite. Far beyond
    // the bound the tilt tau (r + gamma_h V') overflows, which is why
    // bf_person_set_bias refuses it with BF_STATUS_MAGNITUDE.
    let world = core_world();
    let theta = Vec4::new(BF_MAX_MAGNITUDE, -BF_MAX_MAGNITUDE, 0.5, -0.5);
    let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(&world)];
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let finite = |tau: f32, ws: &mut [[f32; LANES]], table: &mut [f32]| {
        let spec = PlanSpec::new(0.95, Bias::Optimism(tau)).unwrap();
        let agent = SimulatedHuman::new(theta, BETAS, spec).unwrap().agent();
        plan::soft_value_table(&world, &agent, ws, table).unwrap();
        table.iter().all(|v| v.is_finite())
            && (0..world.horizon()).all(|t| {
                (0..world.cells()).all(|c| {
                    plan::log_policy_from_table(&world, &agent, table, t, c)
                        .iter()
                        .all(|l| l.is_finite())
                })
            })
    };
    for tau in [BF_MAX_MAGNITUDE, -BF_MAX_MAGNITUDE, 1.0, -1.0] {
        assert!(finite(tau, &mut ws, &mut table), "tau {tau}");
    }
    assert!(!finite(1.0e35, &mut ws, &mut table));
}
