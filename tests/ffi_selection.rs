//! Demonstration EIG selection and candidate generation through the C ABI:
//! the same estimates, choice and trajectories as the Rust `active` API for
//! the same seed, a status for every bad input, and the learner unchanged.

use betafit::active::{
    blocks_needed, demo_lanes_len, eig_demonstrations, generate_trajectories, Belief, DemoEig,
    DemoSample, DemoScratch, HypBlock,
};
use betafit::ffi::*;
use betafit::rng::SplitMix64;
use betafit::world::{Trajectory, World, WorldConfig};
use betafit::{Vec4, LANES};
use std::ptr;

const W: u32 = 4;
const H: u32 = 3;
const CELLS: usize = (W * H) as usize;
const HORIZON: usize = 6;
const COLOURS: [u8; CELLS] = [0, 1, 2, 3, 1, 2, 3, 0, 2, 3, 0, 1];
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

fn traj(cells: &[u16], actions: &[u8]) -> bf_trajectory {
    bf_trajectory {
        cells: cells.as_ptr(),
        n_cells: cells.len(),
        actions: actions.as_ptr(),
        n_actions: actions.len(),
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
    start: u32,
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
                    CELLS as u32,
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
