//! Caller buffers that alias an object: every call that writes through a
//! caller pointer (or reads an input after writing its object) refuses, with
//! `BF_STATUS_PARAMETER` and nothing changed, a buffer that shares a byte
//! with the object's struct or the storage lent to it, and accepts one that
//! only touches the storage's end.
//!
//! Each object lives in one caller allocation, `[struct | lent storage |
//! tail]`, so that a buffer can be placed anywhere over it and just past it.
//! For every (call, buffer) pair, `refuses_aliases` places the buffer (a) at
//! the start of the storage, (b) in its middle, (c) straddling its end and
//! (d) over the object struct; each must be refused with the struct and
//! storage byte for byte as they were, and the same call with a buffer of
//! its own must then succeed. The control lends the storage exactly (its
//! end on a multiple of 8) and puts the buffer right at the end: accepted.

use betafit_ffi::*;
use std::mem::{align_of, size_of};
use std::ptr;

mod common;
use common::*;

const HORIZON: usize = 8;
/// Hypotheses: even, so that every storage size is a multiple of 8.
const N: usize = 8;
/// Room after the lent storage for buffers placed past (or straddling) its end.
const TAIL: usize = 64 * 1024;

fn ta() -> bf_trajectory {
    traj(&PATH, &MOVES)
}

fn tb() -> bf_trajectory {
    traj(&PATH_B, &MOVES_B)
}

fn world() -> bf_world {
    let config = bf_world_config {
        width: W,
        height: H,
        colours: COLOURS.as_ptr(),
        n_colours: CELLS,
        goal: (CELLS - 1) as u32,
        eps: 0.1,
        horizon: HORIZON as u32,
        goal_reward: 0.0,
    };
    // SAFETY: all-zero words are a valid (uninitialised) object.
    let mut w: bf_world = unsafe { std::mem::zeroed() };
    assert_eq!(unsafe { bf_world_init(&mut w, &config) }, bf_status::Ok);
    w
}

const OPTIONS: [bf_features; 2] = [
    bf_features {
        phi: [1.0, 0.0, 2.0, 0.0],
        goal: 1.0,
    },
    bf_features {
        phi: [0.0, 3.0, 0.0, 1.0],
        goal: 0.0,
    },
];

const THETA: bf_reward = bf_reward {
    w: [1.0, -0.5, 0.2, 0.3],
};

/// Initialise the object at `obj` with `lent` bytes of storage at `storage`
/// and give it some state.
type Init = fn(*mut u8, *mut u8, usize);

/// An object and its storage in one allocation: `[struct | storage | tail]`.
struct Subject {
    words: Vec<u64>,
    /// Bytes of the object struct (a multiple of 8).
    object: usize,
    /// Storage bytes the object needs; 0 for one that holds none (world, person).
    need: usize,
    lent: usize,
    init: Init,
}

impl Subject {
    fn new(object: usize, need: usize, init: Init) -> Self {
        assert_eq!(object % 8, 0);
        assert_eq!(
            need % 8,
            0,
            "the control needs a storage end on a multiple of 8"
        );
        Subject {
            words: vec![0; (object + need + 8 + TAIL) / 8],
            object,
            need,
            lent: 0,
            init,
        }
    }

    fn base(&mut self) -> *mut u8 {
        self.words.as_mut_ptr().cast()
    }

    /// Initialise afresh with `lent` bytes of storage (ignored without storage).
    fn lend(&mut self, lent: usize) {
        self.words.fill(0);
        let (b, object) = (self.base(), self.object);
        (self.init)(b, b.wrapping_add(object), lent);
        self.lent = if self.need > 0 { lent } else { 0 };
    }

    /// End (offset) of the bytes the object holds: its struct, then its storage.
    fn held_end(&self) -> usize {
        self.object + self.lent
    }

    /// The struct and the storage, byte for byte.
    fn snapshot(&self) -> Vec<u8> {
        let bytes: &[u8] =
            unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast(), self.held_end()) };
        bytes.to_vec()
    }
}

/// The (a)-(d) placements and the control for one buffer of `len` values of
/// `T` of one call. `call(object, buffer)` makes the call with the buffer at
/// `buffer`; `fill` writes valid contents into a buffer outside the object
/// (inputs: the normal call and the control; a no-op for outputs).
fn refuses_aliases<T>(
    s: &mut Subject,
    what: &str,
    len: usize,
    fill: impl Fn(*mut T),
    mut call: impl FnMut(*mut u8, *mut T) -> bf_status,
) {
    let (bytes, align) = (len * size_of::<T>(), align_of::<T>());
    assert!(len > 0 && align <= 8);
    // Storage lent with 2 bytes to spare ends 2 past a multiple of 8, so that
    // even a scalar output placed at the last aligned address straddles it.
    s.lend(s.need + if s.need > 0 { 2 } else { 0 });
    let start = if s.need > 0 { s.object } else { 0 };
    let end = s.held_end();
    let down = |x: usize| x / align * align;
    let straddle = down(end - 1);
    if s.need > 0 {
        assert!(
            straddle < end && straddle + bytes > end,
            "{what}: placement"
        );
    }
    // Without storage, (a)-(c) are over the struct: its start, middle, end.
    let held = if s.need > 0 { "storage" } else { "struct" };
    let places = [
        ("at the start of the", start),
        ("in the middle of the", down(start + (end - start) / 2)),
        ("straddling the end of the", straddle),
        ("over the object struct:", 0),
    ];
    let mut own = vec![0u64; bytes.div_ceil(8)];
    for (place, at) in places {
        let before = s.snapshot();
        let (obj, p) = (s.base(), s.base().wrapping_add(at).cast::<T>());
        assert_eq!(call(obj, p), bf_status::Parameter, "{what} {place} {held}");
        assert!(
            s.snapshot() == before,
            "{what} {place} {held}: object changed"
        );
        let p = own.as_mut_ptr().cast::<T>();
        fill(p);
        assert_eq!(call(obj, p), bf_status::Ok, "{what}: the next normal call");
    }
    // Control: the storage lent exactly ends on a multiple of 8; a buffer
    // starting there touches it without sharing a byte.
    s.lend(s.need);
    let at = s.held_end();
    assert_eq!(at % align, 0);
    let (obj, p) = (s.base(), s.base().wrapping_add(at).cast::<T>());
    fill(p);
    assert_eq!(call(obj, p), bf_status::Ok, "{what} just past the end");
}

/// [`refuses_aliases`] for an output (nothing to fill).
fn refuses_aliased_output<T>(
    s: &mut Subject,
    what: &str,
    len: usize,
    call: impl FnMut(*mut u8, *mut T) -> bf_status,
) {
    refuses_aliases(s, what, len, |_| {}, call);
}

// ---------------------------------------------------------------------------
// Subjects

fn learner_subject() -> Subject {
    let mut need = 0;
    assert_eq!(
        unsafe { bf_learner_storage_size(&world(), N, &mut need) },
        bf_status::Ok
    );
    Subject::new(size_of::<bf_learner>(), need, |obj, storage, lent| {
        let l = obj.cast::<bf_learner>();
        unsafe {
            assert_eq!(
                bf_learner_init(l, &world(), N, storage.cast(), lent),
                bf_status::Ok
            );
            assert_eq!(
                bf_learner_set_beta(l, BF_FEEDBACK_COMPARISON, 3.0),
                bf_status::Ok
            );
            assert_eq!(bf_learner_observe_demonstration(l, &ta()), bf_status::Ok);
            assert_eq!(
                bf_learner_observe_comparison(l, &ta(), &tb(), BF_PREFER_B),
                bf_status::Ok
            );
        }
    })
}

fn marginal_subject() -> Subject {
    let mut need = 0;
    let s = unsafe { bf_marginal_storage_size(&world(), N, BF_BETA_GRID_POINTS, &mut need) };
    assert_eq!(s, bf_status::Ok);
    Subject::new(size_of::<bf_marginal>(), need, |obj, storage, lent| {
        let m = obj.cast::<bf_marginal>();
        unsafe {
            assert_eq!(
                bf_marginal_init(m, &world(), N, storage.cast(), lent),
                bf_status::Ok
            );
            assert_eq!(
                bf_marginal_observe_comparison(m, &ta(), &tb(), BF_PREFER_A),
                bf_status::Ok
            );
        }
    })
}

const CAPACITY: usize = 4;

fn calibration_subject() -> Subject {
    let mut need = 0;
    let s = unsafe { bf_calibration_storage_size(&world(), CAPACITY, &mut need) };
    assert_eq!(s, bf_status::Ok);
    Subject::new(size_of::<bf_calibration>(), need, |obj, storage, lent| {
        let c = obj.cast::<bf_calibration>();
        unsafe {
            assert_eq!(
                bf_calibration_init(c, &world(), CAPACITY, storage.cast(), lent),
                bf_status::Ok
            );
            for preferred in [BF_PREFER_A, BF_PREFER_B, BF_PREFER_A] {
                let s = bf_calibration_add_comparison(c, THETA, &ta(), &tb(), preferred);
                assert_eq!(s, bf_status::Ok);
            }
        }
    })
}

fn world_subject() -> Subject {
    Subject::new(size_of::<bf_world>(), 0, |obj, _, _| {
        let w = world();
        // SAFETY: `obj` is 8-aligned room for a bf_world.
        unsafe { ptr::write(obj.cast::<bf_world>(), w) };
    })
}

fn person_subject() -> Subject {
    Subject::new(size_of::<bf_person>(), 0, |obj, _, _| {
        let betas = [2.0f32, 1.0, 1.5, 0.5];
        let s = unsafe { bf_person_init(obj.cast(), &world(), THETA, betas.as_ptr(), 4, 7) };
        assert_eq!(s, bf_status::Ok);
    })
}

fn scratch(bytes: usize) -> Vec<u64> {
    vec![0; bytes.div_ceil(8)]
}

// ---------------------------------------------------------------------------
// Tests

#[test]
fn world_outputs_over_the_world_they_read_are_refused_and_change_nothing() {
    let mut s = world_subject();
    let w = |o: *mut u8| o.cast::<bf_world>().cast_const();
    refuses_aliased_output(&mut s, "bf_world_get_info", 1, |o, p| unsafe {
        bf_world_get_info(w(o), p)
    });
    refuses_aliased_output(&mut s, "bf_world_features", 1, |o, p| unsafe {
        bf_world_features(w(o), &ta(), 1.0, p)
    });
    refuses_aliased_output(&mut s, "bf_learner_storage_size", 1, |o, p| unsafe {
        bf_learner_storage_size(w(o), N, p)
    });
    refuses_aliased_output(&mut s, "bf_calibration_storage_size", 1, |o, p| unsafe {
        bf_calibration_storage_size(w(o), CAPACITY, p)
    });
    refuses_aliased_output(&mut s, "bf_marginal_storage_size", 1, |o, p| unsafe {
        bf_marginal_storage_size(w(o), N, BF_BETA_GRID_POINTS, p)
    });
    refuses_aliased_output(&mut s, "bf_person_scratch_len", 1, |o, p| unsafe {
        bf_person_scratch_len(w(o), p)
    });
}

#[test]
fn learner_outputs_inside_the_learner_or_its_storage_are_refused_and_change_nothing() {
    let mut s = learner_subject();
    let l = |o: *mut u8| o.cast::<bf_learner>();
    let c = |o: *mut u8| o.cast::<bf_learner>().cast_const();
    refuses_aliased_output(&mut s, "bf_learner_get_beta", 1, |o, p| unsafe {
        bf_learner_get_beta(c(o), BF_FEEDBACK_COMPARISON, p)
    });
    refuses_aliased_output(&mut s, "bf_learner_observation_count", 1, |o, p| unsafe {
        bf_learner_observation_count(c(o), BF_FEEDBACK_DEMONSTRATION, p)
    });
    refuses_aliased_output(&mut s, "bf_learner_hypothesis_count", 1, |o, p| unsafe {
        bf_learner_hypothesis_count(c(o), p)
    });
    refuses_aliased_output(&mut s, "bf_learner_summary", 1, |o, p| unsafe {
        bf_learner_summary(c(o), p)
    });
    refuses_aliased_output(&mut s, "bf_learner_log_weights", N, |o, p| unsafe {
        bf_learner_log_weights(c(o), p, N)
    });
    refuses_aliased_output(&mut s, "bf_learner_hypotheses", 4 * N, |o, p| unsafe {
        bf_learner_hypotheses(c(o), p, 4 * N)
    });
    refuses_aliased_output(&mut s, "bf_learner_regret", 1, |o, p| unsafe {
        bf_learner_regret(l(o), THETA, 0, p)
    });
    refuses_aliased_output(&mut s, "bf_learner_image_size", 1, |o, p| unsafe {
        bf_learner_image_size(c(o), p)
    });
    let image = 60 + 4 * N;
    refuses_aliased_output(&mut s, "bf_learner_save (image)", image, |o, p| {
        let mut written = 0;
        unsafe { bf_learner_save(c(o), p, image, &mut written) }
    });
    refuses_aliased_output(&mut s, "bf_learner_save (written)", 1, |o, p| {
        let mut img = vec![0u8; image];
        unsafe { bf_learner_save(c(o), img.as_mut_ptr(), image, p) }
    });
    refuses_aliased_output(&mut s, "bf_policy_cache_len", 1, |o, p| unsafe {
        bf_policy_cache_len(c(o), p)
    });
}

#[test]
fn learner_inputs_read_after_the_learner_is_written_are_refused_inside_it() {
    let mut s = learner_subject();
    let l = |o: *mut u8| o.cast::<bf_learner>();
    // Inside the storage these are the learner's own bytes (at the start, its
    // hypotheses: valid weights, so a call without the check would succeed).
    refuses_aliases(
        &mut s,
        "bf_learner_set_log_weights",
        N,
        |p: *mut f32| unsafe { ptr::write_bytes(p, 0, N) },
        |o, p| unsafe { bf_learner_set_log_weights(l(o), p, N) },
    );
    // A valid image of this configuration (learners of the same world and
    // hypotheses accept each other's images).
    s.lend(s.need);
    let image = {
        let mut img = vec![0u8; 60 + 4 * N];
        let mut written = 0;
        let o = s.base();
        let st = unsafe { bf_learner_save(l(o), img.as_mut_ptr(), img.len(), &mut written) };
        assert_eq!((st, written), (bf_status::Ok, img.len()));
        img
    };
    // Refused before decoding: in the storage the bytes are no image, and a
    // check after decoding would give BF_STATUS_BAD_IMAGE instead.
    refuses_aliases(
        &mut s,
        "bf_learner_load",
        image.len(),
        |p: *mut u8| unsafe { ptr::copy_nonoverlapping(image.as_ptr(), p, image.len()) },
        |o, p| unsafe { bf_learner_load(l(o), p, image.len()) },
    );
}

#[test]
fn selection_and_generation_outputs_inside_the_learner_are_refused_and_change_nothing() {
    let mut s = learner_subject();
    let c = |o: *mut u8| o.cast::<bf_learner>().cast_const();
    let pairs = [bf_comparison { a: ta(), b: tb() }];
    let estops = [ta(), tb()];
    let offers = bf_offers {
        starts: ptr::null(),
        n_starts: 0,
        samples: 0,
        demonstration_cost: 0.0,
        comparisons: pairs.as_ptr(),
        n_comparisons: 1,
        comparison_cost: 1.0,
        estops: estops.as_ptr(),
        n_estops: 2,
        estop_cost: 2.0,
        choices: ptr::null(),
        n_choices: 0,
        choice_cost: 0.0,
    };
    let starts = [0u16, 4];
    let (samples, k) = (2, 2);
    let mut sizes = [0usize; 4];
    s.lend(s.need);
    unsafe {
        let o = c(s.base());
        assert_eq!(
            bf_learner_selection_scratch_size(o, &mut sizes[0]),
            bf_status::Ok
        );
        assert_eq!(
            bf_learner_select_scratch_size(o, &offers, &mut sizes[1]),
            bf_status::Ok
        );
        let st = bf_learner_demo_selection_scratch_size(o, 2, samples, &mut sizes[2]);
        assert_eq!(st, bf_status::Ok);
        let st = bf_learner_generate_scratch_size(o, k, &mut sizes[3]);
        assert_eq!(st, bf_status::Ok);
    }
    let mut sc = scratch(*sizes.iter().max().unwrap());
    let (scp, scl) = (sc.as_mut_ptr().cast::<std::ffi::c_void>(), sc.len() * 8);

    refuses_aliased_output(
        &mut s,
        "bf_learner_selection_scratch_size",
        1,
        |o, p| unsafe { bf_learner_selection_scratch_size(c(o), p) },
    );
    refuses_aliased_output(&mut s, "bf_learner_select_scratch_size", 1, |o, p| unsafe {
        bf_learner_select_scratch_size(c(o), &offers, p)
    });
    refuses_aliased_output(
        &mut s,
        "bf_learner_demo_selection_scratch_size",
        1,
        |o, p| unsafe { bf_learner_demo_selection_scratch_size(c(o), 2, samples, p) },
    );
    refuses_aliased_output(
        &mut s,
        "bf_learner_generate_scratch_size",
        1,
        |o, p| unsafe { bf_learner_generate_scratch_size(c(o), k, p) },
    );
    refuses_aliased_output(&mut s, "bf_learner_select_comparison", 1, |o, p| unsafe {
        bf_learner_select_comparison(c(o), pairs.as_ptr(), 1, scp, scl, p)
    });
    refuses_aliased_output(&mut s, "bf_learner_select_estop", 1, |o, p| unsafe {
        bf_learner_select_estop(c(o), estops.as_ptr(), 2, scp, scl, p)
    });
    refuses_aliased_output(&mut s, "bf_learner_select", 1, |o, p| unsafe {
        bf_learner_select(c(o), &offers, 5, scp, scl, p)
    });
    let (sp, n) = (starts.as_ptr(), starts.len());
    refuses_aliased_output(
        &mut s,
        "bf_learner_select_demonstration (out)",
        1,
        |o, p| {
            let mut eigs = [bf_demo_eig::default(); 2];
            unsafe {
                let e = eigs.as_mut_ptr();
                bf_learner_select_demonstration(c(o), sp, n, samples, 5, scp, scl, e, 2, p)
            }
        },
    );
    refuses_aliased_output(
        &mut s,
        "bf_learner_select_demonstration (eigs)",
        2,
        |o, p| {
            let mut out = bf_selection::default();
            unsafe {
                bf_learner_select_demonstration(c(o), sp, n, samples, 5, scp, scl, p, 2, &mut out)
            }
        },
    );
    let (cl, al) = (k * (HORIZON + 1), k * HORIZON);
    let generate = |o: *mut u8, cells: *mut u16, actions: *mut u8, lens: *mut usize| unsafe {
        bf_learner_generate_trajectories(c(o), 1.0, 0, 9, scp, scl, cells, cl, actions, al, lens, k)
    };
    let (mut cells, mut actions, mut lens) = (vec![0u16; cl], vec![0u8; al], vec![0usize; k]);
    refuses_aliased_output(
        &mut s,
        "bf_learner_generate_trajectories (cells)",
        cl,
        |o, p| generate(o, p, actions.as_mut_ptr(), lens.as_mut_ptr()),
    );
    refuses_aliased_output(
        &mut s,
        "bf_learner_generate_trajectories (actions)",
        al,
        |o, p| generate(o, cells.as_mut_ptr(), p, lens.as_mut_ptr()),
    );
    refuses_aliased_output(
        &mut s,
        "bf_learner_generate_trajectories (lengths)",
        k,
        |o, p| generate(o, cells.as_mut_ptr(), actions.as_mut_ptr(), p),
    );
}

#[test]
fn a_policy_cache_or_its_table_inside_the_learner_is_refused_and_changes_nothing() {
    let mut s = learner_subject();
    let l = |o: *mut u8| o.cast::<bf_learner>();
    s.lend(s.need);
    let mut len = 0;
    let st = unsafe { bf_policy_cache_len(l(s.base()), &mut len) };
    assert_eq!((st, len), (bf_status::Ok, N * HORIZON * CELLS * 4));
    let mut table = vec![0f32; len];
    // SAFETY: all-zero words are a valid (unbuilt) object.
    let mut cache: Box<bf_policy_cache> = Box::new(unsafe { std::mem::zeroed() });
    let cache_ptr: *mut bf_policy_cache = &mut *cache;
    refuses_aliased_output(
        &mut s,
        "bf_policy_cache_build (table)",
        len,
        |o, p| unsafe { bf_policy_cache_build(cache_ptr, l(o), p, len) },
    );
    let t = table.as_mut_ptr();
    refuses_aliased_output(&mut s, "bf_policy_cache_build (cache)", 1, |o, p| unsafe {
        bf_policy_cache_build(p, l(o), t, len)
    });
}

#[test]
fn marginal_outputs_inside_it_or_its_storage_are_refused_and_change_nothing() {
    let mut s = marginal_subject();
    let m = |o: *mut u8| o.cast::<bf_marginal>().cast_const();
    let points = BF_BETA_GRID_POINTS;
    refuses_aliased_output(&mut s, "bf_marginal_grid", 1, |o, p| unsafe {
        bf_marginal_grid(m(o), p)
    });
    refuses_aliased_output(&mut s, "bf_marginal_grid_betas", points, |o, p| unsafe {
        bf_marginal_grid_betas(m(o), p, points)
    });
    refuses_aliased_output(&mut s, "bf_marginal_hypothesis_count", 1, |o, p| unsafe {
        bf_marginal_hypothesis_count(m(o), p)
    });
    refuses_aliased_output(&mut s, "bf_marginal_observation_count", 1, |o, p| unsafe {
        bf_marginal_observation_count(m(o), BF_FEEDBACK_COMPARISON, p)
    });
    refuses_aliased_output(&mut s, "bf_marginal_summary", 1, |o, p| unsafe {
        bf_marginal_summary(m(o), p)
    });
    refuses_aliased_output(&mut s, "bf_marginal_log_weights", N, |o, p| unsafe {
        bf_marginal_log_weights(m(o), p, N)
    });
    refuses_aliased_output(&mut s, "bf_marginal_beta", 1, |o, p| unsafe {
        bf_marginal_beta(m(o), BF_FEEDBACK_COMPARISON, 0.5, p)
    });
    refuses_aliased_output(
        &mut s,
        "bf_marginal_beta_log_probs",
        points,
        |o, p| unsafe { bf_marginal_beta_log_probs(m(o), BF_FEEDBACK_COMPARISON, p, points) },
    );
}

#[test]
fn calibration_outputs_inside_it_or_its_storage_are_refused_and_change_nothing() {
    let mut s = calibration_subject();
    let c = |o: *mut u8| o.cast::<bf_calibration>();
    let pairs = [bf_comparison { a: ta(), b: tb() }];
    let offers = bf_offers {
        starts: ptr::null(),
        n_starts: 0,
        samples: 0,
        demonstration_cost: 0.0,
        comparisons: pairs.as_ptr(),
        n_comparisons: 1,
        comparison_cost: 1.0,
        estops: ptr::null(),
        n_estops: 0,
        estop_cost: 0.0,
        choices: ptr::null(),
        n_choices: 0,
        choice_cost: 0.0,
    };
    s.lend(s.need);
    let mut bytes = 0;
    let st = unsafe { bf_calibration_select_scratch_size(c(s.base()), &offers, &mut bytes) };
    assert_eq!(st, bf_status::Ok);
    let mut sc = scratch(bytes);
    let (scp, scl) = (sc.as_mut_ptr().cast::<std::ffi::c_void>(), sc.len() * 8);
    refuses_aliased_output(&mut s, "bf_calibration_count", 1, |o, p| unsafe {
        bf_calibration_count(c(o), p)
    });
    refuses_aliased_output(&mut s, "bf_calibration_feedback", 1, |o, p| unsafe {
        bf_calibration_feedback(c(o), p)
    });
    refuses_aliased_output(&mut s, "bf_calibration_fit_mle", 1, |o, p| unsafe {
        bf_calibration_fit_mle(c(o), p)
    });
    refuses_aliased_output(&mut s, "bf_calibration_fit_bayes", 1, |o, p| unsafe {
        bf_calibration_fit_bayes(c(o), 0.5, p)
    });
    refuses_aliased_output(
        &mut s,
        "bf_calibration_select_scratch_size",
        1,
        |o, p| unsafe { bf_calibration_select_scratch_size(c(o), &offers, p) },
    );
    refuses_aliased_output(&mut s, "bf_calibration_select", 1, |o, p| unsafe {
        bf_calibration_select(c(o), THETA, &offers, 3, scp, scl, p)
    });
}

#[test]
fn person_answers_and_scratch_over_the_person_are_refused_and_change_nothing() {
    let mut s = person_subject();
    let pr = |o: *mut u8| o.cast::<bf_person>();
    let mut floats = 0;
    assert_eq!(
        unsafe { bf_person_scratch_len(&world(), &mut floats) },
        bf_status::Ok
    );
    let mut sc = vec![0f32; floats];
    let (mut cells, mut actions, mut n) = ([0u16; HORIZON + 1], [0u8; HORIZON], 0usize);
    let (cl, al) = (cells.len(), actions.len());
    let demonstrate = |o: *mut u8, scratch: *mut f32, c: *mut u16, a: *mut u8, n: *mut usize| unsafe {
        bf_person_demonstrate(pr(o), 0, scratch, floats, c, cl, a, al, n)
    };
    let (scp, cp, ap, np) = (
        sc.as_mut_ptr(),
        cells.as_mut_ptr(),
        actions.as_mut_ptr(),
        &raw mut n,
    );
    refuses_aliased_output(&mut s, "bf_person_demonstrate (scratch)", floats, |o, p| {
        demonstrate(o, p, cp, ap, np)
    });
    refuses_aliased_output(&mut s, "bf_person_demonstrate (cells)", cl, |o, p| {
        demonstrate(o, scp, p, ap, np)
    });
    refuses_aliased_output(&mut s, "bf_person_demonstrate (actions)", al, |o, p| {
        demonstrate(o, scp, cp, p, np)
    });
    refuses_aliased_output(&mut s, "bf_person_demonstrate (length)", 1, |o, p| {
        demonstrate(o, scp, cp, ap, p)
    });
    refuses_aliased_output(&mut s, "bf_person_compare", 1, |o, p| unsafe {
        bf_person_compare(pr(o), &ta(), &tb(), p)
    });
    refuses_aliased_output(&mut s, "bf_person_estop", 1, |o, p| unsafe {
        bf_person_estop(pr(o), &ta(), p)
    });
    refuses_aliased_output(&mut s, "bf_person_choose", 1, |o, p| unsafe {
        bf_person_choose(pr(o), OPTIONS.as_ptr(), 2, p)
    });
}

#[test]
fn outputs_sharing_bytes_with_one_another_or_the_scratch_are_refused_and_left_unwritten() {
    let mut s = learner_subject();
    s.lend(s.need);
    let l = s.base().cast::<bf_learner>();
    let before = s.snapshot();
    const MARK: u8 = 0xA5;
    // The image's length written into the image.
    let marked = |bytes: usize| vec![u64::from_ne_bytes([MARK; 8]); bytes.div_ceil(8)];
    let all_marked = |v: &[u64]| v.iter().all(|&w| w == u64::from_ne_bytes([MARK; 8]));
    let image = 60 + 4 * N;
    let mut img = marked(image + 8);
    let at = img.as_mut_ptr().cast::<u8>();
    let written = img.as_mut_ptr().wrapping_add(1).cast::<usize>();
    let st = unsafe { bf_learner_save(l, at, image, written) };
    assert_eq!(st, bf_status::Parameter, "save: written inside the image");
    assert!(all_marked(&img));

    // Generated actions over the cells' last bytes.
    let k = 2;
    let mut bytes = 0;
    let st = unsafe { bf_learner_generate_scratch_size(l, k, &mut bytes) };
    assert_eq!(st, bf_status::Ok);
    let mut sc = scratch(bytes);
    let (scp, scl) = (sc.as_mut_ptr().cast::<std::ffi::c_void>(), sc.len() * 8);
    let (cl, al) = (k * (HORIZON + 1), k * HORIZON);
    let mut buf = marked(2 * cl + al);
    let cells = buf.as_mut_ptr().cast::<u16>();
    let actions = cells.cast::<u8>().wrapping_add(2 * cl - 1);
    let mut lens = [usize::MAX; 2];
    let st = unsafe {
        bf_learner_generate_trajectories(
            l,
            1.0,
            0,
            9,
            scp,
            scl,
            cells,
            cl,
            actions,
            al,
            lens.as_mut_ptr(),
            k,
        )
    };
    assert_eq!(st, bf_status::Parameter, "generate: actions over the cells");
    assert!(all_marked(&buf) && lens == [usize::MAX; 2]);

    // A selection's result inside its scratch.
    let pairs = [bf_comparison { a: ta(), b: tb() }];
    let mut sc = scratch(64 * 1024);
    let inside = sc.as_mut_ptr().wrapping_add(4).cast::<bf_selection>();
    let scp = sc.as_mut_ptr().cast::<std::ffi::c_void>();
    let st = unsafe { bf_learner_select_comparison(l, pairs.as_ptr(), 1, scp, 64 * 1024, inside) };
    assert_eq!(
        st,
        bf_status::Parameter,
        "select: the result inside the scratch"
    );

    // A demonstration selection's result inside its estimates.
    let starts = [0u16, 4];
    let mut bytes = 0;
    let st = unsafe { bf_learner_demo_selection_scratch_size(l, 2, 2, &mut bytes) };
    assert_eq!(st, bf_status::Ok);
    let mut sc = scratch(bytes);
    let scp = sc.as_mut_ptr().cast::<std::ffi::c_void>();
    let mut eigs = [bf_demo_eig {
        eig: 7.0,
        std_error: 7.0,
    }; 4];
    let e = eigs.as_mut_ptr();
    let out = e.wrapping_add(1).cast::<bf_selection>();
    let st = unsafe {
        bf_learner_select_demonstration(l, starts.as_ptr(), 2, 2, 5, scp, bytes, e, 2, out)
    };
    assert_eq!(
        st,
        bf_status::Parameter,
        "demonstration selection: out inside eigs"
    );
    assert!(eigs.iter().all(|x| x.eig == 7.0 && x.std_error == 7.0));
    assert!(s.snapshot() == before, "the learner changed");

    // The start states read from inside the estimates the call writes.
    let mut eig_words = [bf_demo_eig::default(); 4];
    let e = eig_words.as_mut_ptr();
    // Two valid starts (cells 0 and 4) in the first estimate's bytes.
    unsafe { e.cast::<u16>().write(0) };
    unsafe { e.cast::<u16>().add(1).write(4) };
    let snapshot = bytes_of(&eig_words[0], 4);
    let mut out = bf_selection::default();
    let st = unsafe {
        bf_learner_select_demonstration(l, e.cast::<u16>(), 2, 2, 5, scp, bytes, e, 2, &mut out)
    };
    assert_eq!(
        st,
        bf_status::Parameter,
        "demonstration selection: starts inside eigs"
    );
    assert_eq!(bytes_of(&eig_words[0], 4), snapshot);
    assert!(s.snapshot() == before, "the learner changed");

    // A person's demonstration written into its own scratch.
    let mut p = person_subject();
    p.lend(0);
    let person = p.base().cast::<bf_person>();
    let pbefore = p.snapshot();
    let mut floats = 0;
    assert_eq!(
        unsafe { bf_person_scratch_len(&world(), &mut floats) },
        bf_status::Ok
    );
    // Room for the cells past the lent scratch, which they straddle.
    let mut sc = vec![0f32; floats + HORIZON];
    let cells = sc.as_mut_ptr().wrapping_add(floats - 2).cast::<u16>();
    let (mut actions, mut n) = ([0u8; HORIZON], usize::MAX);
    let st = unsafe {
        bf_person_demonstrate(
            person,
            0,
            sc.as_mut_ptr(),
            floats,
            cells,
            HORIZON + 1,
            actions.as_mut_ptr(),
            HORIZON,
            &mut n,
        )
    };
    assert_eq!(st, bf_status::Parameter, "person: cells inside the scratch");
    assert!(n == usize::MAX && p.snapshot() == pbefore);
}

#[test]
fn a_cache_or_table_lying_in_the_learner_it_updates_is_refused_and_changes_nothing() {
    // Learner `a` builds the caches; `b`, of the same world, hypotheses and
    // demonstration beta (so that the cache fits it), is updated through them.
    let mut a = learner_subject();
    a.lend(a.need);
    let la = a.base().cast::<bf_learner>();
    let mut len = 0;
    assert_eq!(unsafe { bf_policy_cache_len(la, &mut len) }, bf_status::Ok);
    let mut own_table = vec![0f32; len];
    // SAFETY: all-zero words are a valid (unbuilt) object.
    let mut own_cache: Box<bf_policy_cache> = Box::new(unsafe { std::mem::zeroed() });
    let (own_c, own_t): (*mut bf_policy_cache, _) = (&mut *own_cache, own_table.as_mut_ptr());
    let demo = [ta()];
    let mut b = learner_subject();
    b.lend(b.need + 2);
    let (start, end) = (b.object, b.held_end());
    let mid = start + (end - start) / 2;
    // The cache's struct can lie only where `b` does not validate its bytes
    // (its workspace and the slack past its end): over the hypotheses or the
    // handle it would make `b` corrupt before the overlap is seen. The
    // table's entries (log-probabilities) are valid hypotheses and weights.
    let cases = [
        ("table at the start of the storage", None, Some(start)),
        ("table in the middle of the storage", None, Some(mid & !3)),
        (
            "table straddling the end of the storage",
            None,
            Some((end - 1) & !3),
        ),
        ("table over the struct's unused tail", None, Some(352)),
        ("cache in the middle of the storage", Some(mid & !7), None),
        (
            "cache straddling the end of the storage",
            Some((end - 1) & !7),
            None,
        ),
    ];
    let observe =
        |l, c| unsafe { bf_learner_observe_demonstrations_cached(l, c, demo.as_ptr(), 1) };
    for (what, cache_at, table_at) in cases {
        b.lend(b.need + 2);
        let base = b.base();
        let lb = base.cast::<bf_learner>();
        let cache = cache_at.map_or(own_c, |o| base.wrapping_add(o).cast());
        let table = table_at.map_or(own_t, |o| base.wrapping_add(o).cast());
        let st = unsafe { bf_policy_cache_build(cache, la, table, len) };
        assert_eq!(st, bf_status::Ok, "{what}: build");
        let before = b.snapshot();
        assert_eq!(
            observe(lb, cache.cast_const()),
            bf_status::Parameter,
            "{what}"
        );
        assert!(b.snapshot() == before, "{what}: the learner changed");
        b.lend(b.need + 2);
        assert_eq!(
            unsafe { bf_policy_cache_build(own_c, la, own_t, len) },
            bf_status::Ok
        );
        assert_eq!(
            observe(lb, own_c.cast_const()),
            bf_status::Ok,
            "{what}: next call"
        );
    }
    // Control: the cache right past the exactly lent storage, its table after it.
    b.lend(b.need);
    let at = b.held_end();
    let cache = b.base().wrapping_add(at).cast::<bf_policy_cache>();
    let table = b
        .base()
        .wrapping_add(at + size_of::<bf_policy_cache>())
        .cast::<f32>();
    assert_eq!(
        unsafe { bf_policy_cache_build(cache, la, table, len) },
        bf_status::Ok
    );
    assert_eq!(observe(b.base().cast(), cache.cast_const()), bf_status::Ok);
}

/// An allocation `[object struct | lent storage | room]` of `object` and
/// `need` bytes, zeroed; returns it and its base address.
fn arena(object: usize, need: usize) -> (Vec<u64>, *mut u8) {
    let mut v = vec![0u64; (object + need) / 8 + 512];
    let p = v.as_mut_ptr().cast::<u8>();
    (v, p)
}

/// `bytes` copied into the arena at `at`.
fn place(arena: &mut [u64], at: usize, bytes: &[u8]) {
    let all =
        unsafe { std::slice::from_raw_parts_mut(arena.as_mut_ptr().cast::<u8>(), arena.len() * 8) };
    all[at..at + bytes.len()].copy_from_slice(bytes);
}

fn bytes_of<T>(v: &T, n: usize) -> Vec<u8> {
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), n * size_of::<T>()) }.to_vec()
}

/// Where an init call's input is put: inside the struct (at its start and
/// its middle), at the storage's start and in its middle (8-aligned); and
/// just past the storage's end (or the struct's, for an object without
/// storage), where it is accepted.
fn init_places(object: usize, need: usize) -> Vec<(usize, bool)> {
    let mut v = vec![(0, false), (object / 2 / 8 * 8, false)];
    if need > 0 {
        v.extend([(object, false), (object + (need / 2) / 8 * 8, false)]);
    }
    v.push((object + need, true));
    v
}

/// The inputs of an init call (the world, given hypotheses, a grid, a
/// person's betas) lying in the object being initialised or its lent
/// storage would be overwritten by the call: refused with nothing written
/// (the input's bytes survive), and accepted just past the storage.
#[test]
fn init_inputs_inside_the_object_they_create_are_refused_and_survive() {
    let w = world();
    let wb = bytes_of(&w, 1);
    let hyp: Vec<f32> = (0..4 * N).map(|i| 0.1 + 0.01 * i as f32).collect();
    let hb = bytes_of(&hyp[0], hyp.len());
    let betas = [1.0f32, 2.0, 0.5, 3.0];
    let bb = bytes_of(&betas[0], 4);
    let check = |what: &str,
                 object: usize,
                 need: usize,
                 input: &[u8],
                 call: &dyn Fn(*mut u8, *const u8) -> bf_status| {
        for (at, ok) in init_places(object, need) {
            let (mut a, base) = arena(object, need);
            place(&mut a, at, input);
            let before = a.clone();
            let s = call(base, unsafe { base.add(at) });
            if ok {
                assert_eq!(s, bf_status::Ok, "{what} at {at}");
            } else {
                assert_eq!(s, bf_status::Parameter, "{what} at {at}");
                assert_eq!(a, before, "{what} at {at}: bytes changed");
            }
        }
    };
    let lo = size_of::<bf_learner>();
    let mut need = 0usize;
    assert_eq!(
        unsafe { bf_learner_storage_size(&w, N, &mut need) },
        bf_status::Ok
    );
    check("learner world", lo, need, &wb, &|b, i| unsafe {
        bf_learner_init(b.cast(), i.cast(), N, b.add(lo).cast(), need)
    });
    check("learner hypotheses", lo, need, &hb, &|b, i| unsafe {
        bf_learner_init_hypotheses(b.cast(), &w, i.cast(), 4 * N, b.add(lo).cast(), need)
    });
    let mo = size_of::<bf_marginal>();
    assert_eq!(
        unsafe { bf_marginal_storage_size(&w, N, BF_BETA_GRID_POINTS, &mut need) },
        bf_status::Ok
    );
    check("marginal world", mo, need, &wb, &|b, i| unsafe {
        bf_marginal_init(b.cast(), i.cast(), N, b.add(mo).cast(), need)
    });
    check("marginal hypotheses", mo, need, &hb, &|b, i| unsafe {
        bf_marginal_init_hypotheses(b.cast(), &w, i.cast(), 4 * N, b.add(mo).cast(), need)
    });
    let co = size_of::<bf_calibration>();
    assert_eq!(
        unsafe { bf_calibration_storage_size(&w, CAPACITY, &mut need) },
        bf_status::Ok
    );
    check("calibration world", co, need, &wb, &|b, i| unsafe {
        bf_calibration_init(b.cast(), i.cast(), CAPACITY, b.add(co).cast(), need)
    });
    let po = size_of::<bf_person>();
    check("person world", po, 0, &wb, &|b, i| unsafe {
        bf_person_init(b.cast(), i.cast(), THETA, betas.as_ptr(), 4, 7)
    });
    check("person betas", po, 0, &bb, &|b, i| unsafe {
        bf_person_init(b.cast(), &w, THETA, i.cast(), 4, 7)
    });
}
