//! Demonstration EIG selection and candidate generation through the C ABI:
//! the same estimates, choice and trajectories as the Rust `active` API for
//! the same seed, a status for every bad input, and the learner unchanged.

use betafit::active::{
    blocks_needed, demo_lanes_len, eig_demonstrations, generate_trajectories, Belief, DemoEig,
    DemoSample, DemoScratch, HypBlock,
};
use betafit::rng::SplitMix64;
use betafit::world::{Trajectory, World, WorldConfig};
use betafit::{Vec4, LANES};
use betafit_ffi::*;
use std::ptr;

mod common;
use common::*;

const HORIZON: usize = 6;
const N: usize = 37;

fn core_world() -> World {
    World::new(&WorldConfig {
        width: W as usize,
        height: H as usize,
        colours: &COLOURS,
        goal: CELLS - 1,
        eps: 0.1,
        horizon: HORIZON,
        goal_reward: 0.5,
    })
    .unwrap()
}

/// A learner (heap-pinned, never moved) that has seen one comparison, so
/// that its posterior is not uniform; demonstration beta 1.3.
struct Fixture {
    _world: Box<bf_world>,
    learner: Box<bf_learner>,
    storage: Vec<u64>,
}

impl Fixture {
    fn new() -> Self {
        let mut world: Box<bf_world> = Box::new(unsafe { std::mem::zeroed() });
        let config = bf_world_config {
            width: W,
            height: H,
            colours: COLOURS.as_ptr(),
            n_colours: CELLS,
            goal: (CELLS - 1) as u32,
            eps: 0.1,
            horizon: HORIZON as u32,
            goal_reward: 0.5,
        };
        assert_eq!(
            unsafe { bf_world_init(&mut *world, &config) },
            bf_status::Ok
        );
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_learner_storage_size(&*world, N, &mut bytes) },
            bf_status::Ok
        );
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut learner: Box<bf_learner> = Box::new(unsafe { std::mem::zeroed() });
        let l = &mut *learner as *mut bf_learner;
        unsafe {
            assert_eq!(
                bf_learner_init(l, &*world, N, storage.as_mut_ptr().cast(), bytes),
                bf_status::Ok
            );
            assert_eq!(
                bf_learner_set_beta(l, BF_FEEDBACK_DEMONSTRATION, 1.3),
                bf_status::Ok
            );
            let (top, left) = ([0u16, 1, 2, 3, 7, 11], [0u16, 4, 8, 9, 10, 11]);
            let (right_down, down_right) = ([3u8, 3, 3, 1, 1], [1u8, 1, 3, 3, 3]);
            let a = traj(&top, &right_down);
            let b = traj(&left, &down_right);
            assert_eq!(
                bf_learner_observe_comparison(l, &a, &b, BF_PREFER_B),
                bf_status::Ok
            );
        }
        Fixture {
            _world: world,
            learner,
            storage,
        }
    }

    fn l(&self) -> *const bf_learner {
        &*self.learner
    }

    /// The hypotheses and log-weights, read back through the ABI.
    fn posterior(&self) -> (Vec<Vec4>, Vec<f32>) {
        let mut flat = vec![0.0f32; 4 * N];
        let mut logw = vec![0.0f32; N];
        unsafe {
            assert_eq!(
                bf_learner_hypotheses(self.l(), flat.as_mut_ptr(), flat.len()),
                bf_status::Ok
            );
            assert_eq!(
                bf_learner_log_weights(self.l(), logw.as_mut_ptr(), N),
                bf_status::Ok
            );
        }
        let thetas = flat.chunks(4).map(Vec4::from_slice).collect();
        (thetas, logw)
    }

    /// Everything a caller could observe: the learner's words and storage.
    fn snapshot(&self) -> (Vec<u64>, Vec<u64>) {
        let words: &[u64] =
            unsafe { std::slice::from_raw_parts(self.l().cast(), BF_LEARNER_WORDS) };
        (words.to_vec(), self.storage.clone())
    }
}

/// The demonstration EIG of `starts` through the Rust API on the learner's
/// posterior, with `SplitMix64::new(seed)`.
fn rust_demo_eigs(f: &Fixture, starts: &[u16], m: usize, seed: u64) -> Vec<DemoEig> {
    let world = core_world();
    let (thetas, logw) = f.posterior();
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(N)];
    let belief = Belief::rewards(&thetas, &logw, &mut blocks).unwrap();
    let k = starts.len() * m;
    let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
    let mut samples = vec![DemoSample::EMPTY; k];
    let mut steps = vec![0u16; k * world.horizon()];
    let mut results = vec![DemoEig::default(); starts.len()];
    let mut scratch = DemoScratch {
        lanes: &mut lanes,
        samples: &mut samples,
        steps: &mut steps,
        results: &mut results,
    };
    let mut rng = SplitMix64::new(seed);
    eig_demonstrations(&world, &belief, 1.3, starts, m, &mut scratch, &mut rng).unwrap();
    results
}

fn demo_scratch(f: &Fixture, n_starts: usize, m: usize) -> (Vec<u64>, usize) {
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_demo_selection_scratch_size(f.l(), n_starts, m, &mut bytes) },
        bf_status::Ok
    );
    assert_eq!(bytes % 8, 0);
    (vec![0u64; bytes / 8], bytes)
}

#[test]
fn demonstration_selection_matches_the_rust_estimator_and_picks_the_first_largest() {
    let f = Fixture::new();
    let starts: Vec<u16> = (0..CELLS as u16 - 1).collect();
    for (m, seed) in [(8, 3u64), (3, 11), (1, 5)] {
        let want = rust_demo_eigs(&f, &starts, m, seed);
        let (mut scratch, bytes) = demo_scratch(&f, starts.len(), m);
        let mut eigs = vec![bf_demo_eig::default(); starts.len()];
        let mut sel = bf_selection::default();
        let before = f.snapshot();
        let s = unsafe {
            bf_learner_select_demonstration(
                f.l(),
                starts.as_ptr(),
                starts.len(),
                m,
                seed,
                scratch.as_mut_ptr().cast(),
                bytes,
                eigs.as_mut_ptr(),
                eigs.len(),
                &mut sel,
            )
        };
        assert_eq!(s, bf_status::Ok);
        assert_eq!(f.snapshot(), before, "selection changed the learner");
        for (got, w) in eigs.iter().zip(&want) {
            assert_eq!(got.eig.to_bits(), w.eig.to_bits());
            assert_eq!(got.std_error.to_bits(), w.std_error.to_bits());
        }
        // The first of the largest, by a plain scan of the Rust estimates.
        let best = (0..want.len()).fold(0, |b, j| if want[j].eig > want[b].eig { j } else { b });
        assert_eq!(sel.kind, BF_FEEDBACK_DEMONSTRATION);
        assert_eq!(sel.index as usize, best, "m = {m}");
        assert_eq!(sel.eig.to_bits(), want[best].eig.to_bits());
        assert_eq!(sel.best_eig, [want[best].eig, -1.0, -1.0, -1.0]);
        assert!(sel.eig > 0.0);
        if m == 1 {
            assert!(eigs.iter().all(|e| e.std_error.is_infinite()));
        }
        // Without the per-start estimates, the same choice.
        let mut again = bf_selection::default();
        let s = unsafe {
            bf_learner_select_demonstration(
                f.l(),
                starts.as_ptr(),
                starts.len(),
                m,
                seed,
                scratch.as_mut_ptr().cast(),
                bytes,
                ptr::null_mut(),
                0,
                &mut again,
            )
        };
        assert_eq!((s, again), (bf_status::Ok, sel));
    }
}

#[test]
fn demonstration_selection_refuses_bad_input_and_changes_nothing() {
    let f = Fixture::new();
    let starts = [0u16, 4, 9];
    let (mut scratch, bytes) = demo_scratch(&f, 3, 4);
    let mut eigs = [bf_demo_eig {
        eig: 9.0,
        std_error: 9.0,
    }; 3];
    let untouched = bf_selection {
        index: 77,
        ..Default::default()
    };
    let mut sel = untouched;
    let before = f.snapshot();
    let s = scratch.as_mut_ptr().cast::<core::ffi::c_void>();
    let far = [0u16, CELLS as u16];
    let (ep, sp, out) = (
        eigs.as_mut_ptr(),
        starts.as_ptr(),
        &mut sel as *mut bf_selection,
    );
    let cases = unsafe {
        [
            (
                bf_learner_select_demonstration(f.l(), sp, 0, 4, 1, s, bytes, ep, 3, out),
                bf_status::NoCandidates,
            ),
            (
                bf_learner_select_demonstration(f.l(), sp, 3, 0, 1, s, bytes, ep, 3, out),
                bf_status::Parameter,
            ),
            (
                bf_learner_select_demonstration(f.l(), far.as_ptr(), 2, 4, 1, s, bytes, ep, 3, out),
                bf_status::StartOutOfRange,
            ),
            (
                bf_learner_select_demonstration(f.l(), sp, 3, 4, 1, s, bytes - 8, ep, 3, out),
                bf_status::BufferTooSmall,
            ),
            (
                bf_learner_select_demonstration(f.l(), sp, 3, 4, 1, s, bytes, ep, 2, out),
                bf_status::BufferTooSmall,
            ),
            (
                bf_learner_select_demonstration(
                    f.l(),
                    sp,
                    3,
                    4,
                    1,
                    s.cast::<u8>().add(4).cast(),
                    bytes,
                    ep,
                    3,
                    out,
                ),
                bf_status::Misaligned,
            ),
            (
                bf_learner_select_demonstration(
                    f.l(),
                    sp,
                    3,
                    4,
                    1,
                    ptr::null_mut(),
                    bytes,
                    ep,
                    3,
                    out,
                ),
                bf_status::NullPointer,
            ),
            (
                bf_learner_select_demonstration(f.l(), ptr::null(), 3, 4, 1, s, bytes, ep, 3, out),
                bf_status::NullPointer,
            ),
            (
                bf_learner_select_demonstration(
                    f.l(),
                    sp,
                    3,
                    4,
                    1,
                    s,
                    bytes,
                    ep,
                    3,
                    ptr::null_mut(),
                ),
                bf_status::NullPointer,
            ),
            (
                bf_learner_select_demonstration(ptr::null(), sp, 3, 4, 1, s, bytes, ep, 3, out),
                bf_status::NullPointer,
            ),
            // The estimates' buffer inside the scratch.
            (
                bf_learner_select_demonstration(f.l(), sp, 3, 4, 1, s, bytes, s.cast(), 3, out),
                bf_status::Parameter,
            ),
            // Scratch that is the learner's own storage.
            (
                bf_learner_select_demonstration(
                    f.l(),
                    sp,
                    3,
                    4,
                    1,
                    f.storage.as_ptr().cast_mut().cast(),
                    bytes,
                    ep,
                    3,
                    out,
                ),
                bf_status::Parameter,
            ),
        ]
    };
    for (i, (got, want)) in cases.iter().enumerate() {
        assert_eq!(got, want, "case {i}");
    }
    assert_eq!(sel, untouched);
    assert!(eigs.iter().all(|e| e.eig == 9.0 && e.std_error == 9.0));
    assert_eq!(f.snapshot(), before);
    let mut n = 0;
    unsafe {
        assert_eq!(
            bf_learner_demo_selection_scratch_size(f.l(), 3, 0, &mut n),
            bf_status::Parameter
        );
        assert_eq!(
            bf_learner_demo_selection_scratch_size(f.l(), usize::MAX, 2, &mut n),
            bf_status::Capacity
        );
        assert_eq!(
            bf_learner_demo_selection_scratch_size(ptr::null(), 3, 2, &mut n),
            bf_status::NullPointer
        );
    }
    assert_eq!(n, 0);
}

/// Generate `k` trajectories through the ABI; `(cells, actions, lens)`.
fn c_generate(
    f: &Fixture,
    k: usize,
    beta: f32,
    start: bf_cell,
    seed: u64,
) -> (bf_status, Vec<u16>, Vec<u8>, Vec<usize>) {
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_generate_scratch_size(f.l(), k, &mut bytes) },
        bf_status::Ok
    );
    let mut scratch = vec![0u64; bytes / 8];
    let mut cells = vec![u16::MAX; k * (HORIZON + 1)];
    let mut actions = vec![u8::MAX; k * HORIZON];
    let mut lens = vec![usize::MAX; k];
    let s = unsafe {
        bf_learner_generate_trajectories(
            f.l(),
            beta,
            start,
            seed,
            scratch.as_mut_ptr().cast(),
            bytes,
            cells.as_mut_ptr(),
            cells.len(),
            actions.as_mut_ptr(),
            actions.len(),
            lens.as_mut_ptr(),
            k,
        )
    };
    (s, cells, actions, lens)
}

#[test]
fn generated_trajectories_match_the_rust_generator_and_the_dynamics() {
    let f = Fixture::new();
    let world = core_world();
    let (thetas, logw) = f.posterior();
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(N)];
    let belief = Belief::rewards(&thetas, &logw, &mut blocks).unwrap();
    for (k, beta, start, seed) in [
        (20, 2.0, 0, 4u64),
        (9, 0.3, BF_START_RANDOM, 8),
        (1, 5.0, 6, 1),
    ] {
        let before = f.snapshot();
        let (s, cells, actions, lens) = c_generate(&f, k, beta, start, seed);
        assert_eq!(s, bf_status::Ok);
        assert_eq!(f.snapshot(), before);
        let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
        let mut samples = vec![DemoSample::EMPTY; k];
        let mut scratch = DemoScratch {
            lanes: &mut lanes,
            samples: &mut samples,
            steps: &mut [],
            results: &mut [],
        };
        let mut want = vec![Trajectory::at(0); k];
        let from = (start != BF_START_RANDOM).then_some(start as usize);
        let mut rng = SplitMix64::new(seed);
        generate_trajectories(
            &world,
            &belief,
            beta,
            from,
            &mut scratch,
            &mut rng,
            &mut want,
        )
        .unwrap();
        for (j, w) in want.iter().enumerate() {
            let l = lens[j];
            let c = &cells[j * (HORIZON + 1)..][..l + 1];
            let a = &actions[j * HORIZON..][..l];
            assert_eq!((c, a), (w.states(), w.actions()), "trajectory {j}");
            // The dynamics can produce it, from the asked-for start.
            assert_eq!(
                unsafe { bf_world_check(&*f._world, &traj(c, a)) },
                bf_status::Ok
            );
            if let Some(s0) = from {
                assert_eq!(c[0] as usize, s0);
            } else {
                assert_ne!(c[0] as usize, CELLS - 1, "a random start is never the goal");
            }
            // What lies beyond the trajectory's length is not written.
            assert!(cells[j * (HORIZON + 1) + l + 1..(j + 1) * (HORIZON + 1)]
                .iter()
                .all(|&x| x == u16::MAX));
        }
    }
}

#[test]
fn generation_refuses_bad_input_and_writes_nothing() {
    let f = Fixture::new();
    let k = 4;
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_generate_scratch_size(f.l(), k, &mut bytes) },
        bf_status::Ok
    );
    let mut scratch = vec![0u64; bytes / 8];
    let mut cells = vec![7u16; k * (HORIZON + 1)];
    let mut actions = vec![7u8; k * HORIZON];
    let mut lens = vec![7usize; k];
    let before = f.snapshot();
    let s = scratch.as_mut_ptr().cast::<core::ffi::c_void>();
    let (cp, ap, lp) = (cells.as_mut_ptr(), actions.as_mut_ptr(), lens.as_mut_ptr());
    let (cl, al) = (cells.len(), actions.len());
    let cases = unsafe {
        [
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    f32::NAN,
                    0,
                    1,
                    s,
                    bytes,
                    cp,
                    cl,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::BadBeta,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    -1.0,
                    0,
                    1,
                    s,
                    bytes,
                    cp,
                    cl,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::BadBeta,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    1.0,
                    CELLS as bf_cell,
                    1,
                    s,
                    bytes,
                    cp,
                    cl,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::StartOutOfRange,
            ),
            (
                bf_learner_generate_trajectories(f.l(), 1.0, 0, 1, s, bytes, cp, cl, ap, al, lp, 0),
                bf_status::Parameter,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    1.0,
                    0,
                    1,
                    s,
                    bytes - 8,
                    cp,
                    cl,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::BufferTooSmall,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    1.0,
                    0,
                    1,
                    s,
                    bytes,
                    cp,
                    cl - 1,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::BufferTooSmall,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    1.0,
                    0,
                    1,
                    s,
                    bytes,
                    cp,
                    cl,
                    ap,
                    al - 1,
                    lp,
                    k,
                ),
                bf_status::BufferTooSmall,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    1.0,
                    0,
                    1,
                    s,
                    bytes,
                    cp,
                    cl,
                    ap,
                    al,
                    ptr::null_mut(),
                    k,
                ),
                bf_status::NullPointer,
            ),
            (
                bf_learner_generate_trajectories(
                    f.l(),
                    1.0,
                    0,
                    1,
                    s,
                    bytes,
                    s.cast(),
                    cl,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::Parameter,
            ),
            (
                bf_learner_generate_trajectories(
                    ptr::null(),
                    1.0,
                    0,
                    1,
                    s,
                    bytes,
                    cp,
                    cl,
                    ap,
                    al,
                    lp,
                    k,
                ),
                bf_status::NullPointer,
            ),
        ]
    };
    for (i, (got, want)) in cases.iter().enumerate() {
        assert_eq!(got, want, "case {i}");
    }
    assert!(cells.iter().all(|&x| x == 7) && actions.iter().all(|&x| x == 7));
    assert!(lens.iter().all(|&x| x == 7));
    assert_eq!(f.snapshot(), before);
    let mut n = 0;
    unsafe {
        assert_eq!(
            bf_learner_generate_scratch_size(f.l(), 0, &mut n),
            bf_status::Parameter
        );
        assert_eq!(
            bf_learner_generate_scratch_size(f.l(), 1 << 16, &mut n),
            bf_status::Capacity
        );
    }
    assert_eq!(n, 0);
}

#[test]
fn demonstration_scratch_is_the_belief_plus_the_rust_estimators_storage() {
    // The paper configuration, all 100 starts, M = 8: every region is a
    // multiple of 8 bytes there, so the C scratch is exactly the sum.
    let mut colours = [0u8; 100];
    betafit::world::random_colours(1, &mut colours);
    let paper = World::paper(&colours);
    let mut world: Box<bf_world> = Box::new(unsafe { std::mem::zeroed() });
    let mut learner: Box<bf_learner> = Box::new(unsafe { std::mem::zeroed() });
    let mut bytes = 0;
    unsafe {
        assert_eq!(
            bf_world_init_paper(&mut *world, colours.as_ptr(), 100),
            bf_status::Ok
        );
        assert_eq!(
            bf_learner_storage_size(&*world, 1000, &mut bytes),
            bf_status::Ok
        );
    }
    let mut storage = vec![0u64; bytes.div_ceil(8)];
    unsafe {
        assert_eq!(
            bf_learner_init(
                &mut *learner,
                &*world,
                1000,
                storage.as_mut_ptr().cast(),
                bytes
            ),
            bf_status::Ok
        );
        assert_eq!(
            bf_learner_demo_selection_scratch_size(&*learner, 100, 8, &mut bytes),
            bf_status::Ok
        );
    }
    let belief = blocks_needed(1000) * std::mem::size_of::<HypBlock>();
    let estimator = betafit::active::demo_scratch_bytes(&paper, 100, 8);
    assert_eq!(bytes, belief + estimator);
    assert_eq!(bytes, 267_200);
}

/// Trajectories the 4 x 3 world's dynamics produce (intended moves).
const ROUTES: [(&[u16], &[u8]); 5] = [
    (&[0, 1, 2, 3, 7, 11], &[3, 3, 3, 1, 1]),
    (&[0, 4, 8, 9, 10, 11], &[1, 1, 3, 3, 3]),
    (&[0, 1, 5, 9, 10, 11], &[3, 1, 1, 3, 3]),
    (&[4, 5, 6, 7, 11], &[3, 3, 3, 1]),
    (&[0, 4, 5, 6, 10, 11], &[1, 3, 3, 1, 3]),
];

/// Option features of two choice sets (three and two options).
fn choice_features() -> Vec<Vec<bf_features>> {
    let f = |a: f32, b: f32, c: f32, d: f32, g: f32| bf_features {
        phi: [a, b, c, d],
        goal: g,
    };
    vec![
        vec![
            f(2.0, 0.0, 1.0, 0.0, 1.0),
            f(0.0, 3.0, 0.0, 0.0, 0.0),
            f(1.0, 1.0, 1.0, 1.0, 1.0),
        ],
        vec![f(0.0, 0.0, 4.0, 0.0, 1.0), f(1.0, 0.0, 0.0, 2.0, 0.0)],
    ]
}

#[test]
fn selection_over_every_type_matches_the_rust_selector_with_costs() {
    use betafit::active::{select, Candidates, Offer};
    use betafit::world::Features;
    let mut f = Fixture::new();
    let l: *mut bf_learner = &mut *f.learner;
    let betas = [1.3f32, 0.8, 2.0, 1.5];
    for (k, &b) in betas.iter().enumerate() {
        assert_eq!(
            unsafe { bf_learner_set_beta(l, k as u32, b) },
            bf_status::Ok
        );
    }
    let world = core_world();
    let (thetas, logw) = f.posterior();
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(N)];
    let belief = Belief::rewards(&thetas, &logw, &mut blocks).unwrap();

    let starts = [0u16, 5, 9];
    let pool: Vec<Trajectory> = ROUTES
        .iter()
        .map(|(c, a)| Trajectory::new(c, a).unwrap())
        .collect();
    let pairs = [[0u16, 1], [2, 3], [1, 4]];
    let designs: Vec<bf_comparison> = pairs
        .iter()
        .map(|p| bf_comparison {
            a: traj(ROUTES[p[0] as usize].0, ROUTES[p[0] as usize].1),
            b: traj(ROUTES[p[1] as usize].0, ROUTES[p[1] as usize].1),
        })
        .collect();
    let estops: Vec<bf_trajectory> = ROUTES[2..].iter().map(|(c, a)| traj(c, a)).collect();
    let feats = choice_features();
    let sets: Vec<bf_choice_set> = feats
        .iter()
        .map(|o| bf_choice_set {
            options: o.as_ptr(),
            n_options: o.len(),
        })
        .collect();
    let core_sets: Vec<Vec<Features>> = feats
        .iter()
        .map(|o| {
            o.iter()
                .map(|x| Features {
                    phi: Vec4::from_array(x.phi),
                    goal: x.goal,
                })
                .collect()
        })
        .collect();
    let set_refs: Vec<&[Features]> = core_sets.iter().map(|s| s.as_slice()).collect();

    // Unit costs, then each type made cheap in turn: every type gets chosen.
    let mut kinds_chosen = std::collections::BTreeSet::new();
    for (costs, seed) in [
        ([1.0f32, 1.0, 1.0, 1.0], 5u64),
        ([1e-3, 1.0, 1.0, 1.0], 6),
        ([1.0, 1e-3, 1.0, 1.0], 7),
        ([1.0, 1.0, 1e-3, 1.0], 8),
        ([1.0, 1.0, 1.0, 1e-3], 9),
    ] {
        let offers = bf_offers {
            starts: starts.as_ptr(),
            n_starts: starts.len(),
            samples: 4,
            demonstration_cost: costs[0],
            comparisons: designs.as_ptr(),
            n_comparisons: designs.len(),
            comparison_cost: costs[1],
            estops: estops.as_ptr(),
            n_estops: estops.len(),
            estop_cost: costs[2],
            choices: sets.as_ptr(),
            n_choices: sets.len(),
            choice_cost: costs[3],
        };
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_learner_select_scratch_size(f.l(), &offers, &mut bytes) },
            bf_status::Ok
        );
        let mut scratch = vec![0u64; bytes / 8];
        let mut sel = bf_selection::default();
        let before = f.snapshot();
        let s = unsafe {
            bf_learner_select(
                f.l(),
                &offers,
                seed,
                scratch.as_mut_ptr().cast(),
                bytes,
                &mut sel,
            )
        };
        assert_eq!(s, bf_status::Ok);
        assert_eq!(f.snapshot(), before, "selection changed the learner");

        let rust_offers = [
            Offer {
                candidates: Candidates::Demonstrations {
                    starts: &starts,
                    samples: 4,
                },
                cost: costs[0],
            },
            Offer {
                candidates: Candidates::Comparisons {
                    pool: &pool,
                    pairs: &pairs,
                },
                cost: costs[1],
            },
            Offer {
                candidates: Candidates::EStops { trajs: &pool[2..] },
                cost: costs[2],
            },
            Offer {
                candidates: Candidates::Choices { sets: &set_refs },
                cost: costs[3],
            },
        ];
        let k = starts.len() * 4;
        let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
        let mut samples = vec![DemoSample::EMPTY; k];
        let mut steps = vec![0u16; k * world.horizon()];
        let mut results = vec![DemoEig::default(); starts.len()];
        let mut ds = DemoScratch {
            lanes: &mut lanes,
            samples: &mut samples,
            steps: &mut steps,
            results: &mut results,
        };
        let mut rng = SplitMix64::new(seed);
        let want = select(
            &world,
            &belief,
            &betas,
            &rust_offers,
            Some(&mut ds),
            &mut rng,
        )
        .unwrap();
        assert_eq!(sel.kind as usize, want.kind.index(), "costs {costs:?}");
        assert_eq!(sel.index as usize, want.index);
        assert_eq!(sel.eig.to_bits(), want.eig.to_bits());
        for (got, w) in sel.best_eig.iter().zip(want.best.iter()) {
            assert_eq!(got.to_bits(), w.unwrap().eig.to_bits());
        }
        kinds_chosen.insert(sel.kind);
    }
    assert_eq!(kinds_chosen.len(), 4, "every type chosen once cheap");
}

#[test]
fn a_tiny_cost_still_chooses_each_types_largest_eig() {
    // Found by tests/ffi_fuzz_objects.rs: a positive subnormal cost made
    // EIG / cost +inf for every design of the type, all tied and the first
    // was chosen. One cost divides all of a type's designs, so the choice
    // among them is the one of largest EIG (`best_eig`) at any cost.
    let f = Fixture::new();
    let designs: Vec<bf_comparison> = [[0usize, 1], [2, 3], [1, 4], [0, 4], [3, 4]]
        .iter()
        .map(|p| bf_comparison {
            a: traj(ROUTES[p[0]].0, ROUTES[p[0]].1),
            b: traj(ROUTES[p[1]].0, ROUTES[p[1]].1),
        })
        .collect();
    let estops: Vec<bf_trajectory> = ROUTES.iter().map(|(c, a)| traj(c, a)).collect();
    let select = |costs: [f32; 2]| {
        let offers = bf_offers {
            starts: ptr::null(),
            n_starts: 0,
            samples: 0,
            demonstration_cost: 0.0,
            comparisons: designs.as_ptr(),
            n_comparisons: designs.len(),
            comparison_cost: costs[0],
            estops: estops.as_ptr(),
            n_estops: estops.len(),
            estop_cost: costs[1],
            choices: ptr::null(),
            n_choices: 0,
            choice_cost: 0.0,
        };
        let mut scratch = vec![0u64; 1 << 12];
        let mut sel = bf_selection::default();
        let s = unsafe {
            bf_learner_select(
                f.l(),
                &offers,
                1,
                scratch.as_mut_ptr().cast(),
                8 << 12,
                &mut sel,
            )
        };
        assert_eq!(s, bf_status::Ok);
        sel
    };
    // At unit cost: each type's best EIG and the index of the first design with it.
    let unit = select([1.0, 1.0]);
    let first_best = |costs: [f32; 2]| {
        let sel = select(costs);
        (sel.kind, sel.index, sel.eig)
    };
    let comparisons_only = first_best([1.0, 1.0e30]);
    let estops_only = first_best([1.0e30, 1.0]);
    assert_eq!(comparisons_only.2, unit.best_eig[1]);
    assert_eq!(estops_only.2, unit.best_eig[2]);
    assert!(
        unit.best_eig[1] > 0.01 && unit.best_eig[2] > 0.01,
        "{unit:?}"
    );
    for costs in [
        [1e-39f32, 1.0],
        [1.0, 1e-40],
        [1e-39, 3e-39],
        [1e-44, 1e-45],
    ] {
        let sel = select(costs);
        let (c, e) = (
            f64::from(unit.best_eig[1]) / f64::from(costs[0]),
            f64::from(unit.best_eig[2]) / f64::from(costs[1]),
        );
        let want = if c >= e {
            comparisons_only
        } else {
            estops_only
        };
        assert_eq!((sel.kind, sel.index, sel.eig), want, "costs {costs:?}");
        assert_eq!(sel.best_eig, unit.best_eig);
    }
}

#[test]
fn selection_over_every_type_refuses_bad_offers_and_changes_nothing() {
    let f = Fixture::new();
    let starts = [0u16, 5];
    let designs = [bf_comparison {
        a: traj(ROUTES[0].0, ROUTES[0].1),
        b: traj(ROUTES[1].0, ROUTES[1].1),
    }];
    let jump = [0u16, 5];
    let bad_estop = [traj(&jump, &[3])];
    let feats = choice_features();
    let mut nan = feats[1].clone();
    nan[0].phi[2] = f32::NAN;
    let good = bf_choice_set {
        options: feats[0].as_ptr(),
        n_options: feats[0].len(),
    };
    let empty_set = [bf_choice_set {
        options: feats[0].as_ptr(),
        n_options: 0,
    }];
    let nan_set = [bf_choice_set {
        options: nan.as_ptr(),
        n_options: nan.len(),
    }];
    let base = bf_offers {
        starts: starts.as_ptr(),
        n_starts: starts.len(),
        samples: 2,
        demonstration_cost: 1.0,
        comparisons: designs.as_ptr(),
        n_comparisons: 1,
        comparison_cost: 2.0,
        estops: ptr::null(),
        n_estops: 0,
        estop_cost: 0.0,
        choices: &good,
        n_choices: 1,
        choice_cost: 1.0,
    };
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_select_scratch_size(f.l(), &base, &mut bytes) },
        bf_status::Ok
    );
    let mut scratch = vec![0u64; bytes / 8];
    let s = scratch.as_mut_ptr().cast::<core::ffi::c_void>();
    let nothing = bf_offers {
        n_starts: 0,
        n_comparisons: 0,
        n_choices: 0,
        ..base
    };
    let cases = [
        (nothing, bf_status::NoCandidates),
        (
            bf_offers {
                comparison_cost: 0.0,
                ..base
            },
            bf_status::Parameter,
        ),
        (
            bf_offers {
                choice_cost: f32::NAN,
                ..base
            },
            bf_status::Parameter,
        ),
        (
            bf_offers {
                demonstration_cost: f32::INFINITY,
                ..base
            },
            bf_status::Parameter,
        ),
        (bf_offers { samples: 0, ..base }, bf_status::Parameter),
        (
            bf_offers {
                estops: bad_estop.as_ptr(),
                n_estops: 1,
                estop_cost: 1.0,
                ..base
            },
            bf_status::ImpossibleTransition,
        ),
        (
            bf_offers {
                choices: empty_set.as_ptr(),
                ..base
            },
            bf_status::OptionCount,
        ),
        (
            bf_offers {
                choices: nan_set.as_ptr(),
                ..base
            },
            bf_status::NotFinite,
        ),
        (
            bf_offers {
                starts: ptr::null(),
                ..base
            },
            bf_status::NullPointer,
        ),
    ];
    let untouched = bf_selection {
        index: 77,
        ..Default::default()
    };
    let before = f.snapshot();
    for (i, (offers, want)) in cases.iter().enumerate() {
        let mut sel = untouched;
        let got = unsafe { bf_learner_select(f.l(), offers, 1, s, bytes, &mut sel) };
        assert_eq!(got, *want, "case {i}");
        assert_eq!(sel, untouched);
    }
    let mut sel = untouched;
    unsafe {
        assert_eq!(
            bf_learner_select(f.l(), &base, 1, s, bytes - 8, &mut sel),
            bf_status::BufferTooSmall
        );
        assert_eq!(
            bf_learner_select(f.l(), ptr::null(), 1, s, bytes, &mut sel),
            bf_status::NullPointer
        );
        assert_eq!(
            bf_learner_select(f.l(), &base, 1, s, bytes, ptr::null_mut()),
            bf_status::NullPointer
        );
        // Without starts only the belief is needed.
        let mut small = 0;
        assert_eq!(
            bf_learner_select_scratch_size(
                f.l(),
                &bf_offers {
                    n_starts: 0,
                    ..base
                },
                &mut small
            ),
            bf_status::Ok
        );
        assert_eq!(small, blocks_needed(N) * std::mem::size_of::<HypBlock>());
        assert_eq!(
            bf_learner_select(
                f.l(),
                &bf_offers {
                    n_starts: 0,
                    ..base
                },
                1,
                s,
                small,
                &mut sel
            ),
            bf_status::Ok
        );
    }
    assert_eq!(f.snapshot(), before);
    assert_ne!(sel, untouched);
}

/// A calibration set on the fixture's world (heap-pinned, never moved).
struct Cal {
    _world: Box<bf_world>,
    cal: Box<bf_calibration>,
    _storage: Vec<u64>,
}

impl Cal {
    fn new(f: &Fixture) -> Self {
        let world: Box<bf_world> = Box::new(*f._world);
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_calibration_storage_size(&*world, 8, &mut bytes) },
            bf_status::Ok
        );
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut cal: Box<bf_calibration> = Box::new(unsafe { std::mem::zeroed() });
        let s = unsafe {
            bf_calibration_init(&mut *cal, &*world, 8, storage.as_mut_ptr().cast(), bytes)
        };
        assert_eq!(s, bf_status::Ok);
        Cal {
            _world: world,
            cal,
            _storage: storage,
        }
    }

    fn c(&mut self) -> *mut bf_calibration {
        &mut *self.cal
    }
}

#[test]
fn calibration_selection_matches_the_rust_selector_on_the_beta_posterior() {
    use betafit::active::{select, Candidates, Offer, UNIT_BETAS};
    use betafit::feedback::Preference;
    use betafit::fit::{fit_bayes, BetaGrid, CalibrationAnswer, CalibrationObservation};
    let f = Fixture::new();
    let mut cal = Cal::new(&f);
    let world = core_world();
    let theta = Vec4::new(0.6, -0.4, 0.2, 0.5).normalize();
    let reward = bf_reward {
        w: theta.to_array(),
    };
    let pool: Vec<Trajectory> = ROUTES
        .iter()
        .map(|(c, a)| Trajectory::new(c, a).unwrap())
        .collect();
    let pairs = [[0u16, 1], [2, 3], [1, 4], [0, 4]];
    let designs: Vec<bf_comparison> = pairs
        .iter()
        .map(|p| bf_comparison {
            a: traj(ROUTES[p[0] as usize].0, ROUTES[p[0] as usize].1),
            b: traj(ROUTES[p[1] as usize].0, ROUTES[p[1] as usize].1),
        })
        .collect();
    let starts = [0u16, 4];
    let comparisons = bf_offers {
        starts: ptr::null(),
        n_starts: 0,
        samples: 0,
        demonstration_cost: 0.0,
        comparisons: designs.as_ptr(),
        n_comparisons: designs.len(),
        comparison_cost: 1.0,
        estops: ptr::null(),
        n_estops: 0,
        estop_cost: 0.0,
        choices: ptr::null(),
        n_choices: 0,
        choice_cost: 0.0,
    };
    let demos = bf_offers {
        starts: starts.as_ptr(),
        n_starts: 2,
        samples: 3,
        demonstration_cost: 1.0,
        n_comparisons: 0,
        ..comparisons
    };
    let grid = BetaGrid::DEFAULT;
    let betas: Vec<f32> = (0..grid.len()).map(|b| grid.beta(b)).collect();
    let mut records: Vec<CalibrationObservation> = Vec::new();
    // Empty set (the prior) for both types, then after each of three answers.
    for round in 0..4 {
        let mut logp: Vec<f32> = (0..grid.len()).map(|b| grid.log_prior(b)).collect();
        if !records.is_empty() {
            let mut ws = Box::new(betafit::plan::workspace());
            fit_bayes(&world, &records, &grid, &mut ws[..], &mut logp).unwrap();
        }
        let cases: &[(&bf_offers, u64)] = if round == 0 {
            &[(&comparisons, 1), (&demos, 2)]
        } else {
            &[(&comparisons, 3)]
        };
        for &(offers, seed) in cases {
            let mut bytes = 0;
            assert_eq!(
                unsafe { bf_calibration_select_scratch_size(cal.c(), offers, &mut bytes) },
                bf_status::Ok
            );
            let mut scratch = vec![0u64; bytes / 8];
            let mut sel = bf_selection::default();
            let s = unsafe {
                bf_calibration_select(
                    cal.c(),
                    reward,
                    offers,
                    seed,
                    scratch.as_mut_ptr().cast(),
                    bytes,
                    &mut sel,
                )
            };
            assert_eq!(s, bf_status::Ok, "round {round}");

            let mut blocks = vec![HypBlock::EMPTY; blocks_needed(grid.len())];
            let belief = Belief::betas(theta, &betas, &logp, &mut blocks).unwrap();
            let offer = if offers.n_starts > 0 {
                Offer::new(Candidates::Demonstrations {
                    starts: &starts,
                    samples: 3,
                })
            } else {
                Offer::new(Candidates::Comparisons {
                    pool: &pool,
                    pairs: &pairs,
                })
            };
            let k = starts.len() * 3;
            let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
            let mut samples = vec![DemoSample::EMPTY; k];
            let mut steps = vec![0u16; k * world.horizon()];
            let mut results = vec![DemoEig::default(); starts.len()];
            let mut ds = DemoScratch {
                lanes: &mut lanes,
                samples: &mut samples,
                steps: &mut steps,
                results: &mut results,
            };
            let mut rng = SplitMix64::new(seed);
            let want = select(
                &world,
                &belief,
                &UNIT_BETAS,
                &[offer],
                Some(&mut ds),
                &mut rng,
            )
            .unwrap();
            assert_eq!(sel.kind as usize, want.kind.index());
            assert_eq!(sel.index as usize, want.index, "round {round}");
            assert_eq!(sel.eig.to_bits(), want.eig.to_bits());
            assert!(sel.eig > 0.0);
        }
        // The person (beta 2 on theta) answers the chosen-or-not pair `round`.
        if round < 3 {
            let p = pairs[round];
            let (a, b) = (&pool[p[0] as usize], &pool[p[1] as usize]);
            let g = world.goal_reward();
            let (ra, rb) = (
                world.features(a, 1.0).ret(theta, g),
                world.features(b, 1.0).ret(theta, g),
            );
            let preferred = if ra >= rb {
                Preference::A
            } else {
                Preference::B
            };
            let code = if preferred == Preference::A {
                BF_PREFER_A
            } else {
                BF_PREFER_B
            };
            let d = &designs[round];
            assert_eq!(
                unsafe { bf_calibration_add_comparison(cal.c(), reward, &d.a, &d.b, code) },
                bf_status::Ok
            );
            records.push(CalibrationObservation {
                reward: theta,
                answer: CalibrationAnswer::Comparison {
                    a: *a,
                    b: *b,
                    preferred,
                },
            });
        }
    }

    // A set of comparisons refuses other types, and mixed offers are refused.
    let mut scratch = vec![0u64; 1 << 16];
    let bytes = 8 << 16;
    let untouched = bf_selection {
        index: 77,
        ..Default::default()
    };
    let mut sel = untouched;
    let both = bf_offers {
        n_comparisons: designs.len(),
        comparison_cost: 1.0,
        ..demos
    };
    let s = scratch.as_mut_ptr().cast();
    let bad_theta = bf_reward {
        w: [f32::NAN, 0.0, 0.0, 0.0],
    };
    unsafe {
        assert_eq!(
            bf_calibration_select(cal.c(), reward, &demos, 1, s, bytes, &mut sel),
            bf_status::MixedFeedback
        );
        assert_eq!(
            bf_calibration_select(cal.c(), reward, &both, 1, s, bytes, &mut sel),
            bf_status::MixedFeedback
        );
        assert_eq!(
            bf_calibration_select(cal.c(), bad_theta, &comparisons, 1, s, bytes, &mut sel),
            bf_status::NotFinite
        );
        assert_eq!(
            bf_calibration_select(cal.c(), reward, &comparisons, 1, s, 64, &mut sel),
            bf_status::BufferTooSmall
        );
    }
    assert_eq!(sel, untouched);
}

#[test]
fn scratch_that_shares_bytes_with_the_learner_or_the_offers_is_refused_and_changes_nothing() {
    let f = Fixture::new();
    let mut bytes = 0;
    let routes: Vec<bf_trajectory> = ROUTES.iter().map(|(c, a)| traj(c, a)).collect();
    let designs = [bf_comparison {
        a: routes[0],
        b: routes[1],
    }];
    let offers = bf_offers {
        starts: ptr::null(),
        n_starts: 0,
        samples: 0,
        demonstration_cost: 0.0,
        comparisons: designs.as_ptr(),
        n_comparisons: 1,
        comparison_cost: 1.0,
        estops: routes.as_ptr(),
        n_estops: 2,
        estop_cost: 1.0,
        choices: ptr::null(),
        n_choices: 0,
        choice_cost: 0.0,
    };
    assert_eq!(
        unsafe { bf_learner_select_scratch_size(f.l(), &offers, &mut bytes) },
        bf_status::Ok
    );
    // Room for a demonstration start too.
    let one = [0u16];
    let with_start = bf_offers {
        starts: one.as_ptr(),
        n_starts: 1,
        samples: 1,
        demonstration_cost: 1.0,
        ..offers
    };
    let mut demo_bytes = 0;
    assert_eq!(
        unsafe { bf_learner_select_scratch_size(f.l(), &with_start, &mut demo_bytes) },
        bf_status::Ok
    );
    // A scratch with room to spare; a plain call first (it writes the scratch).
    let mut buf = vec![0u64; demo_bytes.max(bytes) / 8 + 64];
    let len = buf.len() * 8;
    let base = buf.as_mut_ptr();
    let mut sel = bf_selection::default();
    let s = unsafe { bf_learner_select(f.l(), &offers, 1, base.cast(), len, &mut sel) };
    assert_eq!(s, bf_status::Ok);
    // Then valid copies of a design's cells, of the offers struct and of a
    // start cell placed inside the scratch.
    let cells_inside = base.cast::<u16>();
    let offers_inside = unsafe { base.add(8).cast::<bf_offers>() };
    let start_inside = unsafe { base.add(32).cast::<u16>() };
    unsafe {
        ptr::copy_nonoverlapping(ROUTES[0].0.as_ptr(), cells_inside, ROUTES[0].0.len());
        offers_inside.write(offers);
        start_inside.write(0);
    }
    let mut a_inside = routes[0];
    a_inside.cells = cells_inside;
    let bad_design = [bf_comparison {
        a: a_inside,
        b: routes[1],
    }];
    let design_inside = bf_offers {
        comparisons: bad_design.as_ptr(),
        ..offers
    };
    let starts_inside = bf_offers {
        starts: start_inside,
        n_starts: 1,
        samples: 1,
        demonstration_cost: 1.0,
        ..offers
    };
    let untouched = bf_selection {
        index: 77,
        ..Default::default()
    };
    let before = f.snapshot();
    let cases = [
        (&design_inside as *const bf_offers, "a design's cells"),
        (offers_inside.cast_const(), "the offers struct"),
        (&starts_inside as *const bf_offers, "the starts"),
    ];
    for (o, what) in cases {
        let mut sel = untouched;
        let s = unsafe { bf_learner_select(f.l(), o, 1, base.cast(), len, &mut sel) };
        assert_eq!(s, bf_status::Parameter, "{what} inside the scratch");
        assert_eq!(sel, untouched);
    }
    assert_eq!(f.snapshot(), before);

    // Scratch misaligned, and scratch lying over the learner object itself:
    // the call fails before writing anything, and the learner still works.
    let mut sel = untouched;
    unsafe {
        assert_eq!(
            bf_learner_select(
                f.l(),
                &offers,
                1,
                base.cast::<u8>().add(4).cast(),
                len - 8,
                &mut sel
            ),
            bf_status::Misaligned
        );
    }
    let mut host = vec![0u64; BF_LEARNER_WORDS + bytes / 8 + 8];
    let host_len = host.len() * 8;
    let hp = host.as_mut_ptr();
    let l = hp.cast::<bf_learner>();
    let mut storage_bytes = 0;
    let mut storage;
    unsafe {
        assert_eq!(
            bf_learner_storage_size(&*f._world, N, &mut storage_bytes),
            bf_status::Ok
        );
        storage = vec![0u64; storage_bytes / 8 + 1];
        assert_eq!(
            bf_learner_init(l, &*f._world, N, storage.as_mut_ptr().cast(), storage_bytes),
            bf_status::Ok
        );
        let words_before: Vec<u64> = std::slice::from_raw_parts(hp, BF_LEARNER_WORDS).to_vec();
        assert_eq!(
            bf_learner_select(l, &offers, 1, hp.cast(), host_len, &mut sel),
            bf_status::Parameter
        );
        assert_eq!(
            bf_learner_select_comparison(l, designs.as_ptr(), 1, hp.cast(), host_len, &mut sel),
            bf_status::Parameter
        );
        let words_after = std::slice::from_raw_parts(hp, BF_LEARNER_WORDS);
        assert_eq!(
            words_after,
            &words_before[..],
            "a refused call changed the learner"
        );
        let mut s = bf_summary::default();
        assert_eq!(bf_learner_summary(l, &mut s), bf_status::Ok);
    }
    assert_eq!(sel, untouched);
    let _ = &mut storage;
}

#[test]
fn generation_outputs_inside_the_scratch_or_the_learner_are_refused() {
    let f = Fixture::new();
    let k = 2;
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_generate_scratch_size(f.l(), k, &mut bytes) },
        bf_status::Ok
    );
    let mut scratch = vec![0u64; bytes / 8];
    let s = scratch.as_mut_ptr();
    let mut cells = vec![0u16; k * (HORIZON + 1)];
    let mut actions = vec![0u8; k * HORIZON];
    let mut lens = vec![0usize; k];
    let (cp, ap, lp) = (cells.as_mut_ptr(), actions.as_mut_ptr(), lens.as_mut_ptr());
    let (cl, al) = (cells.len(), actions.len());
    let storage = f.storage.as_ptr().cast_mut();
    let before = f.snapshot();
    let gen = |c: *mut u16, a: *mut u8, n: *mut usize| unsafe {
        bf_learner_generate_trajectories(f.l(), 1.0, 0, 3, s.cast(), bytes, c, cl, a, al, n, k)
    };
    assert_eq!(
        gen(cp, s.cast(), lp),
        bf_status::Parameter,
        "actions in scratch"
    );
    assert_eq!(
        gen(cp, ap, s.cast()),
        bf_status::Parameter,
        "lengths in scratch"
    );
    assert_eq!(
        gen(storage.cast(), ap, lp),
        bf_status::Parameter,
        "cells in storage"
    );
    assert_eq!(
        gen(cp, ap, storage.cast()),
        bf_status::Parameter,
        "lengths in storage"
    );
    assert_eq!(f.snapshot(), before);
    assert_eq!(gen(cp, ap, lp), bf_status::Ok);
}

#[test]
fn calibration_selection_refuses_bad_pointers_and_scratch_and_changes_nothing() {
    let f = Fixture::new();
    let mut cal = Cal::new(&f);
    let reward = bf_reward {
        w: [0.6, -0.4, 0.2, 0.5],
    };
    let d = bf_comparison {
        a: traj(ROUTES[0].0, ROUTES[0].1),
        b: traj(ROUTES[1].0, ROUTES[1].1),
    };
    assert_eq!(
        unsafe { bf_calibration_add_comparison(cal.c(), reward, &d.a, &d.b, BF_PREFER_A) },
        bf_status::Ok
    );
    let offers = bf_offers {
        starts: ptr::null(),
        n_starts: 0,
        samples: 0,
        demonstration_cost: 0.0,
        comparisons: &d,
        n_comparisons: 1,
        comparison_cost: 1.0,
        estops: ptr::null(),
        n_estops: 0,
        estop_cost: 0.0,
        choices: ptr::null(),
        n_choices: 0,
        choice_cost: 0.0,
    };
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_calibration_select_scratch_size(cal.c(), &offers, &mut bytes) },
        bf_status::Ok
    );
    let mut scratch = vec![0u64; bytes / 8 + 1];
    let s = scratch.as_mut_ptr().cast::<core::ffi::c_void>();
    let words = |c: &Cal| -> Vec<u64> {
        let p = (&*c.cal as *const bf_calibration).cast::<u64>();
        unsafe { std::slice::from_raw_parts(p, BF_CALIBRATION_WORDS) }.to_vec()
    };
    let before = (words(&cal), cal._storage.clone());
    let storage = cal._storage.as_ptr().cast_mut().cast::<core::ffi::c_void>();
    let untouched = bf_selection {
        index: 77,
        ..Default::default()
    };
    let mut sel = untouched;
    let c = cal.c();
    unsafe {
        let cases = [
            (
                bf_calibration_select(ptr::null_mut(), reward, &offers, 1, s, bytes, &mut sel),
                bf_status::NullPointer,
            ),
            (
                bf_calibration_select(c, reward, ptr::null(), 1, s, bytes, &mut sel),
                bf_status::NullPointer,
            ),
            (
                bf_calibration_select(c, reward, &offers, 1, s, bytes, ptr::null_mut()),
                bf_status::NullPointer,
            ),
            (
                bf_calibration_select(
                    c,
                    reward,
                    &offers,
                    1,
                    s.cast::<u8>().add(4).cast(),
                    bytes,
                    &mut sel,
                ),
                bf_status::Misaligned,
            ),
            (
                bf_calibration_select(c, reward, &offers, 1, storage, bytes, &mut sel),
                bf_status::Parameter,
            ),
        ];
        for (i, (got, want)) in cases.iter().enumerate() {
            assert_eq!(got, want, "case {i}");
        }
    }
    assert_eq!(sel, untouched);
    assert_eq!((words(&cal), cal._storage.clone()), before);
    // A successful selection leaves the records (the storage's record region) alone.
    let rec = BF_CALIBRATION_STORAGE_SLACK + BF_CALIBRATION_STORAGE_PER_RECORD;
    let s_ok = unsafe { bf_calibration_select(c, reward, &offers, 1, s, bytes, &mut sel) };
    assert_eq!(s_ok, bf_status::Ok);
    assert_eq!(words(&cal), before.0);
    let as_bytes =
        |v: &[u64]| -> Vec<u8> { v.iter().flat_map(|w| w.to_le_bytes()).take(rec).collect() };
    assert_eq!(as_bytes(&cal._storage), as_bytes(&before.1));
}
