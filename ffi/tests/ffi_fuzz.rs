//! A stable, proptest-driven stand-in for the cargo-fuzz targets (`fuzz/`):
//! arbitrary call sequences with arbitrary values through the C API. Every
//! call either succeeds or returns a status and changes nothing; no posterior
//! ever holds a NaN or +inf; loading arbitrary bytes never succeeds unless
//! they are an intact image.

use betafit_ffi::*;
use proptest::prelude::*;

mod common;
use common::*;

const CELLS: usize = 9;

#[derive(Clone, Debug)]
enum Op {
    SetBeta(u32, f32),
    Demo(Vec<u16>, Vec<u8>),
    Compare(Vec<u16>, Vec<u8>, Vec<u16>, Vec<u8>, u32),
    EStop(Vec<u16>, Vec<u8>, usize),
    Choice(Vec<[f32; 5]>, usize),
    Prior(Vec<f32>),
    Save,
    LoadSaved,
    LoadBytes(Vec<u8>),
    Flip(usize, u8),
    Reset,
    /// Start cells, samples per start, seed, scratch bytes short of the need.
    SelectDemo(Vec<u16>, usize, u64, usize),
    /// beta_gen, start, count, seed.
    Generate(f32, bf_cell, usize, u64),
    /// Every type at once: starts, a comparison, an e-stop, a choice set, costs.
    SelectAll(
        Vec<u16>,
        (Vec<u16>, Vec<u8>),
        (Vec<u16>, Vec<u8>),
        Vec<[f32; 5]>,
        [f32; 4],
    ),
}

fn value() -> impl Strategy<Value = f32> {
    prop_oneof![
        -3.0f32..3.0,
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(-f32::INFINITY),
        Just(0.0),
        Just(1.0e-7),
        Just(1.0e6),
        Just(2.0e6),
        Just(-1.0e30),
        any::<f32>(),
    ]
}

/// Mostly valid-looking walks on the 3 x 3 grid, sometimes out of range.
fn walk() -> impl Strategy<Value = (Vec<u16>, Vec<u8>)> {
    (0usize..12).prop_flat_map(|l| {
        (
            prop::collection::vec(prop_oneof![9 => 0u16..9, 1 => any::<u16>()], l + 1),
            prop::collection::vec(prop_oneof![9 => 0u8..4, 1 => any::<u8>()], l),
        )
    })
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (0u32..6, value()).prop_map(|(k, b)| Op::SetBeta(k, b)),
        walk().prop_map(|(c, a)| Op::Demo(c, a)),
        (walk(), walk(), 0u32..3).prop_map(|((c, a), (d, b), p)| Op::Compare(c, a, d, b, p)),
        (walk(), 0usize..14).prop_map(|((c, a), s)| Op::EStop(c, a, s)),
        (
            prop::collection::vec(prop::array::uniform5(value()), 0..70),
            0usize..70
        )
            .prop_map(|(o, c)| Op::Choice(o, c)),
        prop::collection::vec(value(), 10..12).prop_map(Op::Prior),
        Just(Op::Save),
        Just(Op::LoadSaved),
        prop::collection::vec(any::<u8>(), 0..120).prop_map(Op::LoadBytes),
        (0usize..100, 1u8..=255).prop_map(|(i, x)| Op::Flip(i, x)),
        Just(Op::Reset),
        (
            prop::collection::vec(prop_oneof![9 => 0u16..9, 1 => any::<u16>()], 0..5),
            0usize..4,
            any::<u64>(),
            prop_oneof![8 => Just(0usize), 1 => 1usize..64]
        )
            .prop_map(|(st, m, seed, short)| Op::SelectDemo(st, m, seed, short)),
        (
            value(),
            prop_oneof![4 => 0u16..9, 1 => Just(BF_START_RANDOM), 1 => any::<u16>()],
            0usize..5,
            any::<u64>()
        )
            .prop_map(|(b, st, k, seed)| Op::Generate(b, st, k, seed)),
        (
            prop::collection::vec(0u16..10, 0..3),
            prop_oneof![3 => (0u16..10).prop_map(|c| (vec![c], vec![])), 1 => walk()],
            prop_oneof![3 => (0u16..10).prop_map(|c| (vec![c], vec![])), 1 => walk()],
            prop::collection::vec(
                prop::array::uniform5(prop_oneof![6 => -3.0f32..3.0, 1 => value()]),
                0..4
            ),
            prop::array::uniform4(prop_oneof![3 => 0.1f32..5.0, 1 => value()])
        )
            .prop_map(|(st, a, e, c, costs)| Op::SelectAll(st, a, e, c, costs)),
    ]
}

fn snapshot(l: &bf_learner, storage: &[u64]) -> (Vec<u64>, Vec<u64>) {
    // SAFETY: a bf_learner is BF_LEARNER_WORDS u64 words.
    let words = unsafe {
        std::slice::from_raw_parts((l as *const bf_learner).cast::<u64>(), BF_LEARNER_WORDS)
    };
    (words.to_vec(), storage.to_vec())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_call_sequences_never_leave_nan_and_failures_change_nothing(ops in prop::collection::vec(op(), 1..25)) {
        let colours = [0u8, 1, 2, 3, 0, 1, 2, 3, 0];
        let cfg = bf_world_config {
            width: 3, height: 3, colours: colours.as_ptr(), n_colours: CELLS,
            goal: 8, eps: 0.2, horizon: 10, goal_reward: 0.5,
        };
        // SAFETY: zeroed objects are valid; all pointers below are live locals.
        let mut world: Box<bf_world> = Box::new(unsafe { std::mem::zeroed() });
        let mut learner: Box<bf_learner> = Box::new(unsafe { std::mem::zeroed() });
        let mut storage = vec![0u64; 256];
        unsafe {
            prop_assert_eq!(bf_world_init(&mut *world, &cfg), bf_status::Ok);
            prop_assert_eq!(bf_learner_init(&mut *learner, &*world, 10, storage.as_mut_ptr().cast(), 2048), bf_status::Ok);
        }
        let mut saved: Vec<u8> = Vec::new();
        let l: *mut bf_learner = &mut *learner;
        for op in &ops {
            let before = snapshot(unsafe { &*l }, &storage);
            let status = unsafe {
                match op {
                    Op::SetBeta(k, b) => bf_learner_set_beta(l, *k, *b),
                    Op::Demo(c, a) => bf_learner_observe_demonstration(l, &traj(c, a)),
                    Op::Compare(c, a, d, b, p) => bf_learner_observe_comparison(l, &traj(c, a), &traj(d, b), *p),
                    Op::EStop(c, a, s) => bf_learner_observe_estop(l, &traj(c, a), *s),
                    Op::Choice(o, c) => {
                        let opts: Vec<bf_features> = o.iter().map(|v| bf_features { phi: [v[0], v[1], v[2], v[3]], goal: v[4] }).collect();
                        bf_learner_observe_choice(l, opts.as_ptr(), opts.len(), *c)
                    }
                    Op::Prior(w) => bf_learner_set_log_weights(l, w.as_ptr(), w.len()),
                    Op::Save => {
                        let mut img = vec![0u8; 100];
                        let mut n = 0;
                        let s = bf_learner_save(l, img.as_mut_ptr(), img.len(), &mut n);
                        if s == bf_status::Ok { img.truncate(n); saved = img; }
                        s
                    }
                    Op::LoadSaved => bf_learner_load(l, saved.as_ptr(), saved.len()),
                    Op::LoadBytes(b) => {
                        let s = bf_learner_load(l, b.as_ptr(), b.len());
                        prop_assert_ne!(s, bf_status::Ok, "random bytes loaded");
                        s
                    }
                    Op::Flip(i, x) => {
                        let mut bad = saved.clone();
                        if let Some(b) = bad.get_mut(*i) { *b ^= x; }
                        let s = bf_learner_load(l, bad.as_ptr(), bad.len());
                        if !saved.is_empty() && *i < saved.len() {
                            prop_assert_ne!(s, bf_status::Ok, "flipped image loaded");
                        }
                        s
                    }
                    Op::Reset => bf_learner_reset(l),
                    Op::SelectDemo(starts, m, seed, short) => {
                        let mut need = 0;
                        let _ = bf_learner_demo_selection_scratch_size(l, starts.len(), *m, &mut need);
                        let mut scratch = vec![0u64; need.div_ceil(8) + 1];
                        let mut eigs = vec![bf_demo_eig::default(); starts.len()];
                        let mut sel = bf_selection::default();
                        let s = bf_learner_select_demonstration(
                            l, starts.as_ptr(), starts.len(), *m, *seed,
                            scratch.as_mut_ptr().cast(), need.saturating_sub(*short),
                            eigs.as_mut_ptr(), eigs.len(), &mut sel,
                        );
                        if s == bf_status::Ok {
                            prop_assert!(eigs.iter().all(|e| e.eig.is_finite() && e.eig > -1e-4));
                            prop_assert!((sel.index as usize) < starts.len());
                        }
                        prop_assert_eq!(&snapshot(&*l, &storage), &before, "selection changed the learner");
                        s
                    }
                    Op::Generate(beta, start, k, seed) => {
                        let mut need = 0;
                        let _ = bf_learner_generate_scratch_size(l, *k, &mut need);
                        let mut scratch = vec![0u64; need.div_ceil(8) + 1];
                        let (mut cells, mut acts, mut lens) = (vec![0u16; 11 * k], vec![0u8; 10 * k], vec![0usize; *k]);
                        let s = bf_learner_generate_trajectories(
                            l, *beta, *start, *seed, scratch.as_mut_ptr().cast(), need,
                            cells.as_mut_ptr(), cells.len(), acts.as_mut_ptr(), acts.len(),
                            lens.as_mut_ptr(), *k,
                        );
                        if s == bf_status::Ok {
                            for (j, &n) in lens.iter().enumerate() {
                                let t = traj(&cells[11 * j..][..n + 1], &acts[10 * j..][..n]);
                                prop_assert_eq!(bf_world_check(&*world, &t), bf_status::Ok);
                            }
                        }
                        prop_assert_eq!(&snapshot(&*l, &storage), &before, "generation changed the learner");
                        s
                    }
                    Op::SelectAll(starts, (c, a), (ec, ea), opts, costs) => {
                        let designs = [bf_comparison { a: traj(c, a), b: traj(ec, ea) }];
                        let estops = [traj(ec, ea)];
                        let feats: Vec<bf_features> = opts.iter().map(|v| bf_features { phi: [v[0], v[1], v[2], v[3]], goal: v[4] }).collect();
                        let sets = [bf_choice_set { options: feats.as_ptr(), n_options: feats.len() }];
                        let offers = bf_offers {
                            starts: starts.as_ptr(), n_starts: starts.len(), samples: 2, demonstration_cost: costs[0],
                            comparisons: designs.as_ptr(), n_comparisons: 1, comparison_cost: costs[1],
                            estops: estops.as_ptr(), n_estops: 1, estop_cost: costs[2],
                            choices: sets.as_ptr(), n_choices: 1, choice_cost: costs[3],
                        };
                        let mut need = 0;
                        let _ = bf_learner_select_scratch_size(l, &offers, &mut need);
                        let mut scratch = vec![0u64; need.div_ceil(8) + 1];
                        let mut sel = bf_selection::default();
                        let s = bf_learner_select(l, &offers, 3, scratch.as_mut_ptr().cast(), need, &mut sel);
                        if s == bf_status::Ok {
                            prop_assert!(sel.kind < 4 && sel.eig.is_finite() && sel.eig > -1e-4);
                        }
                        prop_assert_eq!(&snapshot(&*l, &storage), &before, "selection changed the learner");
                        s
                    }
                }
            };
            if status != bf_status::Ok {
                prop_assert_eq!(&snapshot(unsafe { &*l }, &storage), &before, "{:?} failed with {:?} but changed state", op, status);
            }
            let mut w = [0.0f32; 10];
            prop_assert_eq!(unsafe { bf_learner_log_weights(l, w.as_mut_ptr(), 10) }, bf_status::Ok);
            prop_assert!(w.iter().all(|x| !x.is_nan() && *x != f32::INFINITY), "{:?} after {:?}", w, op);
            let mut s = bf_summary::default();
            prop_assert_eq!(unsafe { bf_learner_summary(l, &mut s) }, bf_status::Ok);
            prop_assert!(s.entropy.is_finite() && s.mean.iter().all(|m| m.is_finite()));
        }
    }
}
