//! The C ABI from Rust: a status for every failure with nothing changed,
//! durable images (bit-identical round trip; every truncation and byte flip
//! refused), and observations equal to the core's posterior update.

use betafit::feedback::{FeedbackType, Observation, Preference};
use betafit::fit::{
    fit_bayes, fit_mle, BetaGrid, BetaRange, Bound, CalibrationAnswer, CalibrationObservation,
};
use betafit::plan;
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::world::{Features, Trajectory, World, WorldConfig};
use betafit::Vec4;
use betafit_ffi::*;
use std::ptr;

mod common;
use common::*;

fn config(colours: &[u8]) -> bf_world_config {
    bf_world_config {
        width: W,
        height: H,
        colours: colours.as_ptr(),
        n_colours: colours.len(),
        goal: (CELLS - 1) as u32,
        eps: 0.1,
        horizon: 8,
        goal_reward: 0.0,
    }
}

fn core_world() -> World {
    World::new(&WorldConfig {
        width: W as usize,
        height: H as usize,
        colours: &COLOURS,
        goal: CELLS - 1,
        eps: 0.1,
        horizon: 8,
        goal_reward: 0.0,
    })
    .unwrap()
}

/// A learner with its own storage, heap-pinned so that it never moves.
struct Fixture {
    world: Box<bf_world>,
    learner: Box<bf_learner>,
    storage: Vec<u64>,
    n: usize,
}

impl Fixture {
    fn new(n: usize) -> Self {
        Self::with_colours(n, &COLOURS)
    }

    fn with_colours(n: usize, colours: &[u8]) -> Self {
        let mut world: Box<bf_world> = Box::new(zeroed());
        assert_eq!(
            unsafe { bf_world_init(&mut *world, &config(colours)) },
            bf_status::Ok
        );
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_learner_storage_size(&*world, n, &mut bytes) },
            bf_status::Ok
        );
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut learner: Box<bf_learner> = Box::new(zeroed());
        let s = unsafe {
            bf_learner_init(
                &mut *learner,
                &*world,
                n,
                storage.as_mut_ptr().cast(),
                bytes,
            )
        };
        assert_eq!(s, bf_status::Ok);
        Fixture {
            world,
            learner,
            storage,
            n,
        }
    }

    fn l(&mut self) -> *mut bf_learner {
        &mut *self.learner
    }

    fn log_weights(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.n];
        assert_eq!(
            unsafe { bf_learner_log_weights(&*self.learner, out.as_mut_ptr(), out.len()) },
            bf_status::Ok
        );
        out
    }

    /// Everything the caller could observe: the learner's words and its storage.
    fn snapshot(&self) -> (Vec<u64>, Vec<u64>) {
        let words: &[u64] = unsafe {
            std::slice::from_raw_parts(
                (&*self.learner as *const bf_learner).cast(),
                BF_LEARNER_WORDS,
            )
        };
        (words.to_vec(), self.storage.clone())
    }

    fn image(&self) -> Vec<u8> {
        let mut len = 0;
        assert_eq!(
            unsafe { bf_learner_image_size(&*self.learner, &mut len) },
            bf_status::Ok
        );
        let mut img = vec![0u8; len];
        let mut written = 0;
        assert_eq!(
            unsafe { bf_learner_save(&*self.learner, img.as_mut_ptr(), len, &mut written) },
            bf_status::Ok
        );
        assert_eq!(written, len);
        img
    }
}

fn observe_some(f: &mut Fixture) {
    let (a, b) = (traj(&PATH, &MOVES), traj(&PATH_B, &MOVES_B));
    let l = f.l();
    unsafe {
        assert_eq!(
            bf_learner_set_beta(l, BF_FEEDBACK_COMPARISON, 3.0),
            bf_status::Ok
        );
        assert_eq!(bf_learner_observe_demonstration(l, &a), bf_status::Ok);
        assert_eq!(
            bf_learner_observe_comparison(l, &a, &b, BF_PREFER_B),
            bf_status::Ok
        );
        assert_eq!(bf_learner_observe_estop(l, &b, 2), bf_status::Ok);
        let opts = [
            bf_features {
                phi: [1.0, 0.0, 2.0, 0.0],
                goal: 1.0,
            },
            bf_features {
                phi: [0.0, 3.0, 0.0, 1.0],
                goal: 0.0,
            },
        ];
        assert_eq!(
            bf_learner_observe_choice(l, opts.as_ptr(), 2, 1),
            bf_status::Ok
        );
    }
}

#[test]
fn observations_through_the_c_api_equal_the_core_posterior_update_bit_for_bit() {
    let mut f = Fixture::new(40);
    observe_some(&mut f);
    let world = core_world();
    let mut thetas = vec![Vec4::ZERO; 40];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0; 40];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    let a = Trajectory::new(&PATH, &MOVES).unwrap();
    let b = Trajectory::new(&PATH_B, &MOVES_B).unwrap();
    let options = [
        Features {
            phi: Vec4::new(1.0, 0.0, 2.0, 0.0),
            goal: 1.0,
        },
        Features {
            phi: Vec4::new(0.0, 3.0, 0.0, 1.0),
            goal: 0.0,
        },
    ];
    post.update(&world, 1.0, &Observation::Demonstrations(&[a]), &mut ws[..])
        .unwrap();
    post.update(
        &world,
        3.0,
        &Observation::Comparison {
            a: &a,
            b: &b,
            preferred: Preference::B,
        },
        &mut ws[..],
    )
    .unwrap();
    post.update(
        &world,
        1.0,
        &Observation::EStop { traj: &b, stop: 2 },
        &mut ws[..],
    )
    .unwrap();
    post.update(
        &world,
        1.0,
        &Observation::Choice {
            options: &options,
            chosen: 1,
        },
        &mut ws[..],
    )
    .unwrap();
    let got: Vec<u32> = f.log_weights().iter().map(|w| w.to_bits()).collect();
    let want: Vec<u32> = post.log_weights().iter().map(|w| w.to_bits()).collect();
    assert_eq!(got, want);
    let mut count = 0;
    unsafe { bf_learner_observation_count(&*f.learner, BF_FEEDBACK_CHOICE, &mut count) };
    assert_eq!(count, 1);
}

#[test]
fn image_round_trip_restores_the_posterior_bit_for_bit() {
    let mut f = Fixture::new(64);
    observe_some(&mut f);
    let img = f.image();
    assert_eq!(img.len(), 60 + 4 * 64);
    let mut g = Fixture::new(64);
    assert_eq!(
        unsafe { bf_learner_load(g.l(), img.as_ptr(), img.len()) },
        bf_status::Ok
    );
    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    assert_eq!(bits(f.log_weights()), bits(g.log_weights()));
    let (mut bf, mut bg) = (0.0, 0.0);
    unsafe {
        bf_learner_get_beta(&*f.learner, BF_FEEDBACK_COMPARISON, &mut bf);
        bf_learner_get_beta(&*g.learner, BF_FEEDBACK_COMPARISON, &mut bg);
    }
    assert_eq!((bf, bg), (3.0, 3.0));
    // Both continue identically.
    let a = traj(&PATH, &MOVES);
    unsafe {
        assert_eq!(bf_learner_observe_estop(f.l(), &a, 4), bf_status::Ok);
        assert_eq!(bf_learner_observe_estop(g.l(), &a, 4), bf_status::Ok);
    }
    assert_eq!(bits(f.log_weights()), bits(g.log_weights()));
    assert_eq!(f.image(), g.image());
}

#[test]
fn every_truncation_and_every_single_byte_change_of_an_image_is_rejected_and_changes_nothing() {
    let mut src = Fixture::new(16);
    observe_some(&mut src);
    let img = src.image();
    let mut target = Fixture::new(16);
    let before = target.snapshot();
    for len in 0..img.len() {
        let s = unsafe { bf_learner_load(target.l(), img.as_ptr(), len) };
        assert_ne!(s, bf_status::Ok, "truncated to {len}");
        assert_eq!(target.snapshot(), before);
    }
    let mut bad = img.clone();
    for i in 0..img.len() {
        for x in 1..=255u8 {
            bad[i] = img[i] ^ x;
            let s = unsafe { bf_learner_load(target.l(), bad.as_ptr(), bad.len()) };
            assert_ne!(s, bf_status::Ok, "byte {i} ^ {x:#04x}");
        }
        bad[i] = img[i];
        assert_eq!(target.snapshot(), before, "byte {i}");
    }
    // A flip inside the weights is caught by the CRC.
    bad[60] ^= 0x10;
    assert_eq!(
        unsafe { bf_learner_load(target.l(), bad.as_ptr(), bad.len()) },
        bf_status::CrcMismatch
    );
    // An image with a byte appended records another length.
    let mut long = img.clone();
    long.push(0);
    assert_eq!(
        unsafe { bf_learner_load(target.l(), long.as_ptr(), long.len()) },
        bf_status::ImageLength
    );
    assert_eq!(
        unsafe { bf_learner_load(target.l(), img.as_ptr(), img.len()) },
        bf_status::Ok
    );
}

/// Rewrite an image's trailing CRC after editing it.
fn reseal(img: &mut [u8]) {
    let n = img.len() - 4;
    let mut crc = 0u32;
    assert_eq!(
        unsafe { bf_crc32(img.as_ptr(), n, &mut crc) },
        bf_status::Ok
    );
    img[n..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn images_of_another_version_configuration_or_with_invalid_contents_are_refused() {
    let mut src = Fixture::new(16);
    observe_some(&mut src);
    let img = src.image();
    // Another world (one colour differs) or another N.
    let mut colours = COLOURS;
    colours[5] = 0;
    let mut other_world = Fixture::with_colours(16, &colours);
    assert_eq!(
        unsafe { bf_learner_load(other_world.l(), img.as_ptr(), img.len()) },
        bf_status::ConfigMismatch
    );
    let mut other_n = Fixture::new(17);
    assert_eq!(
        unsafe { bf_learner_load(other_n.l(), img.as_ptr(), img.len()) },
        bf_status::ConfigMismatch
    );
    let mut target = Fixture::new(16);
    let before = target.snapshot();
    // Another format version, correctly sealed.
    let mut v2 = img.clone();
    v2[4] = 2;
    reseal(&mut v2);
    assert_eq!(
        unsafe { bf_learner_load(target.l(), v2.as_ptr(), v2.len()) },
        bf_status::VersionMismatch
    );
    // A NaN weight, a bad beta, unnormalised weights: sealed, but invalid.
    for (at, bytes) in [
        (56, f32::NAN.to_le_bytes()),
        (28, (-1.0f32).to_le_bytes()),
        (56, 5.0f32.to_le_bytes()),
    ] {
        let mut x = img.clone();
        x[at..at + 4].copy_from_slice(&bytes);
        reseal(&mut x);
        assert_eq!(
            unsafe { bf_learner_load(target.l(), x.as_ptr(), x.len()) },
            bf_status::BadImage
        );
    }
    let mut magic = img.clone();
    magic[0] = b'X';
    assert_eq!(
        unsafe { bf_learner_load(target.l(), magic.as_ptr(), magic.len()) },
        bf_status::BadImage
    );
    assert_eq!(target.snapshot(), before);
    // Saving into a short buffer writes nothing.
    let mut short = vec![0xAAu8; img.len() - 1];
    let mut written = 7;
    let s =
        unsafe { bf_learner_save(&*src.learner, short.as_mut_ptr(), short.len(), &mut written) };
    assert_eq!((s, written), (bf_status::BufferTooSmall, 7));
    assert!(short.iter().all(|&b| b == 0xAA));
}

/// A named call and the status it must return.
type Case<'a> = (&'a str, bf_status, Box<dyn Fn() -> bf_status + 'a>);

#[test]
fn each_invalid_call_returns_its_own_status_and_changes_nothing() {
    let mut f = Fixture::new(24);
    observe_some(&mut f);
    let before = f.snapshot();
    let l = f.l();
    let good = traj(&PATH, &MOVES);
    let nan = bf_features {
        phi: [f32::NAN, 0.0, 0.0, 0.0],
        goal: 0.0,
    };
    let huge = bf_features {
        phi: [1.0e7, 0.0, 0.0, 0.0],
        goal: 0.0,
    };
    let opts = [bf_features::default(); 66];
    let long_cells = [0u16; 66];
    let long_actions = [0u8; 65];
    let cases: Vec<Case> = vec![
        (
            "null learner",
            bf_status::NullPointer,
            Box::new(|| unsafe { bf_learner_observe_demonstration(ptr::null_mut(), &good) }),
        ),
        (
            "null trajectory",
            bf_status::NullPointer,
            Box::new(move || unsafe { bf_learner_observe_demonstration(l, ptr::null()) }),
        ),
        (
            "misaligned learner",
            bf_status::Misaligned,
            Box::new(move || unsafe { bf_learner_reset(l.cast::<u8>().add(4).cast()) }),
        ),
        (
            "NaN beta",
            bf_status::BadBeta,
            Box::new(move || unsafe { bf_learner_set_beta(l, BF_FEEDBACK_ESTOP, f32::NAN) }),
        ),
        (
            "negative beta",
            bf_status::BadBeta,
            Box::new(move || unsafe { bf_learner_set_beta(l, BF_FEEDBACK_ESTOP, -1.0) }),
        ),
        (
            "infinite beta",
            bf_status::BadBeta,
            Box::new(move || unsafe { bf_learner_set_beta(l, BF_FEEDBACK_ESTOP, f32::INFINITY) }),
        ),
        (
            "tiny beta",
            bf_status::BadBeta,
            Box::new(move || unsafe { bf_learner_set_beta(l, BF_FEEDBACK_ESTOP, 1.0e-9) }),
        ),
        (
            "feedback type",
            bf_status::BadFeedbackType,
            Box::new(move || unsafe { bf_learner_set_beta(l, 4, 1.0) }),
        ),
        (
            "cell",
            bf_status::CellOutOfRange,
            Box::new(move || unsafe {
                bf_learner_observe_demonstration(l, &traj(&[0, 1, 99], &[3, 3]))
            }),
        ),
        (
            "action",
            bf_status::ActionOutOfRange,
            Box::new(move || unsafe { bf_learner_observe_demonstration(l, &traj(&[0, 1], &[4])) }),
        ),
        (
            "impossible",
            bf_status::ImpossibleTransition,
            Box::new(move || unsafe { bf_learner_observe_demonstration(l, &traj(&[0, 5], &[3])) }),
        ),
        (
            "after goal",
            bf_status::StepAfterGoal,
            Box::new(move || unsafe {
                bf_learner_observe_demonstration(l, &traj(&[7, 11, 10], &[1, 2]))
            }),
        ),
        (
            "too long",
            bf_status::TrajectoryTooLong,
            Box::new(move || unsafe { bf_learner_observe_estop(l, &traj(&[0; 10], &[0; 9]), 0) }),
        ),
        (
            "beyond capacity",
            bf_status::TrajectoryTooLong,
            Box::new(move || unsafe {
                bf_learner_observe_estop(l, &traj(&long_cells, &long_actions), 0)
            }),
        ),
        (
            "shape",
            bf_status::TrajectoryShape,
            Box::new(move || unsafe { bf_learner_observe_estop(l, &traj(&PATH, &MOVES[..3]), 0) }),
        ),
        (
            "no cells",
            bf_status::TrajectoryShape,
            Box::new(move || unsafe { bf_learner_observe_estop(l, &traj(&[], &[]), 0) }),
        ),
        (
            "stop",
            bf_status::ChoiceOutOfRange,
            Box::new(move || unsafe { bf_learner_observe_estop(l, &good, 6) }),
        ),
        (
            "preference",
            bf_status::ChoiceOutOfRange,
            Box::new(move || unsafe { bf_learner_observe_comparison(l, &good, &good, 2) }),
        ),
        (
            "chosen",
            bf_status::ChoiceOutOfRange,
            Box::new(move || unsafe { bf_learner_observe_choice(l, opts.as_ptr(), 3, 3) }),
        ),
        (
            "no options",
            bf_status::OptionCount,
            Box::new(move || unsafe { bf_learner_observe_choice(l, opts.as_ptr(), 0, 0) }),
        ),
        (
            "66 options",
            bf_status::OptionCount,
            Box::new(move || unsafe { bf_learner_observe_choice(l, opts.as_ptr(), 66, 0) }),
        ),
        (
            "NaN option",
            bf_status::NotFinite,
            Box::new(move || unsafe { bf_learner_observe_choice(l, &nan, 1, 0) }),
        ),
        (
            "huge option",
            bf_status::Magnitude,
            Box::new(move || unsafe { bf_learner_observe_choice(l, &huge, 1, 0) }),
        ),
        (
            "demonstrations",
            bf_status::Capacity,
            Box::new(move || unsafe {
                bf_learner_observe_demonstrations(l, [good; 9].as_ptr(), 9)
            }),
        ),
        (
            "short out",
            bf_status::BufferTooSmall,
            Box::new(move || unsafe { bf_learner_log_weights(l, [0.0f32; 23].as_mut_ptr(), 23) }),
        ),
        (
            "prior length",
            bf_status::LengthMismatch,
            Box::new(move || unsafe { bf_learner_set_log_weights(l, [0.0f32; 23].as_ptr(), 23) }),
        ),
        (
            "prior NaN",
            bf_status::NotFinite,
            Box::new(move || unsafe { bf_learner_set_log_weights(l, [f32::NAN; 24].as_ptr(), 24) }),
        ),
        (
            "regret start",
            bf_status::StartOutOfRange,
            Box::new(move || unsafe {
                bf_learner_regret(l, bf_reward { w: [1.0; 4] }, 12, &mut bf_regret::default())
            }),
        ),
        (
            "regret reward",
            bf_status::NotFinite,
            Box::new(move || unsafe {
                bf_learner_regret(
                    l,
                    bf_reward { w: [f32::NAN; 4] },
                    0,
                    &mut bf_regret::default(),
                )
            }),
        ),
    ];
    for (what, want, call) in &cases {
        assert_eq!(call(), *want, "{what}");
        assert_eq!(f.snapshot(), before, "{what} changed the learner");
    }
    // The core's second demonstration in a batch is invalid: the first is not applied either.
    let bad = traj(&[0, 5], &[3]);
    assert_eq!(
        unsafe { bf_learner_observe_demonstrations(l, [good, bad].as_ptr(), 2) },
        bf_status::ImpossibleTransition
    );
    assert_eq!(f.snapshot(), before);
}

#[test]
fn objects_report_not_initialised_wrong_kind_and_moved() {
    let mut zero: bf_learner = zeroed();
    let mut s = bf_summary::default();
    assert_eq!(
        unsafe { bf_learner_summary(&zero, &mut s) },
        bf_status::NotInitialised
    );
    assert_eq!(
        unsafe { bf_learner_reset(&mut zero) },
        bf_status::NotInitialised
    );
    let mut f = Fixture::new(8);
    // A world passed where a learner is expected (same leading tag word position).
    let world_as_learner = (&*f.world as *const bf_world).cast::<bf_learner>();
    assert_eq!(
        unsafe { bf_learner_summary(world_as_learner, &mut s) },
        bf_status::WrongKind
    );
    let learner_as_world = (&*f.learner as *const bf_learner).cast::<bf_world>();
    let mut info = bf_world_info::default();
    assert_eq!(
        unsafe { bf_world_get_info(learner_as_world, &mut info) },
        bf_status::WrongKind
    );
    // A copy of the learner elsewhere refuses to work; the original still does.
    let copy: Box<bf_learner> = Box::new(unsafe { ptr::read(&*f.learner) });
    assert_eq!(
        unsafe { bf_learner_summary(&*copy, &mut s) },
        bf_status::Moved
    );
    assert_eq!(unsafe { bf_learner_summary(f.l(), &mut s) }, bf_status::Ok);
    assert_eq!(s.map_index, 0, "uniform posterior: MAP is the lowest index");
    assert!((s.entropy - 8f32.ln()).abs() < 1e-6);
    // A NaN in any weight of a stored hypothesis is reported, not used (the
    // storage is u64 words, so 8-aligned: the hypotheses start at byte 0 or 8).
    let base = f.storage.as_ptr() as usize;
    let first = (base.next_multiple_of(16) - base) / 4;
    let floats = f.storage.as_mut_ptr().cast::<f32>();
    for lane in 0..4 {
        let kept = unsafe { *floats.add(first + lane) };
        unsafe { *floats.add(first + lane) = f32::NAN };
        assert_eq!(
            unsafe { bf_learner_summary(f.l(), &mut s) },
            bf_status::StorageCorrupt,
            "NaN in lane {lane}"
        );
        unsafe { *floats.add(first + lane) = kept };
    }
    assert_eq!(unsafe { bf_learner_summary(f.l(), &mut s) }, bf_status::Ok);
    // Worlds are plain data: a copy works.
    let copy_world: bf_world = *f.world;
    assert_eq!(
        unsafe { bf_world_get_info(&copy_world, &mut info) },
        bf_status::Ok
    );
    assert_eq!(
        (info.width, info.height, info.cells, info.goal, info.horizon),
        (W, H, 12, 11, 8)
    );
}

#[test]
fn storage_size_is_the_documented_formula_and_exactly_enough_at_either_alignment() {
    let f = Fixture::new(1);
    for n in [1usize, 7, 1000, 4096] {
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_learner_storage_size(&*f.world, n, &mut bytes) },
            bf_status::Ok
        );
        assert_eq!(
            bytes,
            BF_LEARNER_STORAGE_SLACK
                + BF_LEARNER_STORAGE_PER_HYPOTHESIS * n
                + BF_LEARNER_STORAGE_PER_CELL * CELLS
        );
        // Exactly `bytes` suffice whether the buffer starts on a 16-byte boundary or 8 past one.
        let mut buf = vec![0u64; bytes.div_ceil(8) + 2];
        for shift in [0usize, 1] {
            let p = unsafe {
                buf.as_mut_ptr()
                    .add(shift + !(buf.as_ptr() as usize).is_multiple_of(16) as usize)
            };
            let mut l: Box<bf_learner> = Box::new(zeroed());
            assert_eq!(
                unsafe { bf_learner_init(&mut *l, &*f.world, n, p.cast(), bytes) },
                bf_status::Ok
            );
            assert_eq!(
                unsafe { bf_learner_init(&mut *l, &*f.world, n, p.cast(), bytes - 1) },
                bf_status::BufferTooSmall
            );
            let mut s = bf_summary::default();
            assert_eq!(unsafe { bf_learner_summary(&*l, &mut s) }, bf_status::Ok);
            assert!((s.entropy - (n as f32).ln()).abs() < 1e-4 * (n as f32).ln().max(1.0));
        }
    }
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_storage_size(&*f.world, 4097, &mut bytes) },
        bf_status::HypothesisCount
    );
    let mut buf = vec![0u64; 4096];
    let mut l: Box<bf_learner> = Box::new(zeroed());
    let odd = unsafe { buf.as_mut_ptr().cast::<u8>().add(4) };
    assert_eq!(
        unsafe { bf_learner_init(&mut *l, &*f.world, 8, odd.cast(), 4000) },
        bf_status::Misaligned
    );
    assert_eq!(
        unsafe { bf_learner_init(&mut *l, &*f.world, 0, buf.as_mut_ptr().cast(), 32768) },
        bf_status::HypothesisCount
    );
}

#[test]
fn world_init_reports_each_configuration_error() {
    let mut w: bf_world = zeroed();
    type Edit = fn(&mut bf_world_config);
    let cases: [(Edit, bf_status); 7] = [
        (|c| c.width = 0, bf_status::GridSize),
        (|c| c.width = 17, bf_status::GridSize),
        (|c| c.n_colours = 11, bf_status::ColourMapLength),
        (|c| c.goal = 12, bf_status::GoalOutOfRange),
        (|c| c.eps = 1.5, bf_status::Noise),
        (|c| c.horizon = 65, bf_status::Horizon),
        (|c| c.goal_reward = f32::INFINITY, bf_status::NotFinite),
    ];
    for (edit, want) in cases {
        let mut c = config(&COLOURS);
        edit(&mut c);
        assert_eq!(unsafe { bf_world_init(&mut w, &c) }, want);
        assert_eq!(
            unsafe { bf_world_get_info(&w, &mut bf_world_info::default()) },
            bf_status::NotInitialised
        );
    }
    let bad = [4u8; CELLS];
    assert_eq!(
        unsafe { bf_world_init(&mut w, &config(&bad)) },
        bf_status::Colour
    );
    assert_eq!(
        unsafe { bf_world_init_paper(&mut w, COLOURS.as_ptr(), CELLS) },
        bf_status::ColourMapLength
    );
}

#[test]
fn status_messages_are_distinct_static_strings_and_unknown_values_are_named() {
    let msg = |s: u32| {
        unsafe { std::ffi::CStr::from_ptr(bf_status_str(s)) }
            .to_str()
            .unwrap()
            .to_owned()
    };
    let all: Vec<String> = (0..43).map(msg).collect();
    let distinct: std::collections::BTreeSet<_> = all.iter().collect();
    assert_eq!(distinct.len(), 43);
    assert_eq!(msg(0), "ok");
    assert_eq!(msg(43), "unknown status");
    assert_eq!(msg(u32::MAX), "unknown status");
    let v = unsafe { std::ffi::CStr::from_ptr(bf_version()) };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}

#[test]
fn hypotheses_from_the_c_api_are_the_core_spiral() {
    let mut out = vec![0.0f32; 4 * 50];
    assert_eq!(
        unsafe { bf_hypotheses_fibonacci(out.as_mut_ptr(), out.len()) },
        bf_status::Ok
    );
    let mut core = vec![Vec4::ZERO; 50];
    super_fibonacci(&mut core);
    let flat: Vec<f32> = core.iter().flat_map(|v| v.to_array()).collect();
    assert_eq!(out, flat);
    let mut f = Fixture::new(50);
    let mut copy = vec![0.0f32; 200];
    assert_eq!(
        unsafe { bf_learner_hypotheses(&*f.learner, copy.as_mut_ptr(), 200) },
        bf_status::Ok
    );
    assert_eq!(copy, flat);
    // Explicit hypotheses: the MAP after a choice for colour 2 is the hypothesis favouring it.
    let given = [1.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let mut storage = vec![0u64; 256];
    let mut l: Box<bf_learner> = Box::new(zeroed());
    let s = unsafe {
        bf_learner_init_hypotheses(
            &mut *l,
            &*f.world,
            given.as_ptr(),
            8,
            storage.as_mut_ptr().cast(),
            2048,
        )
    };
    assert_eq!(s, bf_status::Ok);
    let opts = [
        bf_features {
            phi: [1.0, 0.0, 0.0, 0.0],
            goal: 0.0,
        },
        bf_features {
            phi: [0.0, 0.0, 1.0, 0.0],
            goal: 0.0,
        },
    ];
    assert_eq!(
        unsafe { bf_learner_observe_choice(&mut *l, opts.as_ptr(), 2, 1) },
        bf_status::Ok
    );
    let mut sm = bf_summary::default();
    assert_eq!(unsafe { bf_learner_summary(&*l, &mut sm) }, bf_status::Ok);
    assert_eq!(sm.map_index, 1);
    // P(option 2 | theta_1) = e / (1 + e) at beta = 1: the weights are exactly that.
    let mut lw = [0.0f32; 2];
    unsafe { bf_learner_log_weights(&*l, lw.as_mut_ptr(), 2) };
    let p = 1f32.exp() / (1.0 + 1f32.exp());
    assert!((lw[1].exp() - p).abs() < 1e-6, "{lw:?}");
    let _ = f.l();
}

// ---------------------------------------------------------------------------
// Calibration sets and beta fitting.

/// Random-walk trajectories from random starts (each step a successor the
/// dynamics can produce), owned as cells and actions.
fn walks(world: &World, k: usize, seed: u64) -> Vec<(Vec<u16>, Vec<u8>)> {
    use betafit::rand_core::RngCore;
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

fn core_traj(t: &(Vec<u16>, Vec<u8>)) -> Trajectory {
    Trajectory::new(&t.0, &t.1).unwrap()
}

fn c_traj(t: &(Vec<u16>, Vec<u8>)) -> bf_trajectory {
    traj(&t.0, &t.1)
}

/// A calibration set with its own storage, heap-pinned.
struct Cal {
    world: Box<bf_world>,
    cal: Box<bf_calibration>,
    storage: Vec<u64>,
}

impl Cal {
    fn new(capacity: usize) -> Self {
        let mut world: Box<bf_world> = Box::new(zeroed());
        assert_eq!(
            unsafe { bf_world_init(&mut *world, &config(&COLOURS)) },
            bf_status::Ok
        );
        let mut bytes = 0;
        assert_eq!(
            unsafe { bf_calibration_storage_size(&*world, capacity, &mut bytes) },
            bf_status::Ok
        );
        assert_eq!(
            bytes,
            BF_CALIBRATION_STORAGE_SLACK
                + BF_CALIBRATION_STORAGE_PER_RECORD * capacity
                + BF_CALIBRATION_STORAGE_PER_CELL * CELLS
        );
        let mut storage = vec![0u64; bytes.div_ceil(8)];
        let mut cal: Box<bf_calibration> = Box::new(zeroed());
        assert_eq!(
            unsafe {
                bf_calibration_init(
                    &mut *cal,
                    &*world,
                    capacity,
                    storage.as_mut_ptr().cast(),
                    bytes,
                )
            },
            bf_status::Ok
        );
        Cal {
            world,
            cal,
            storage,
        }
    }

    fn c(&mut self) -> *mut bf_calibration {
        &mut *self.cal
    }

    fn words(&self) -> Vec<u64> {
        let w: &[u64] = unsafe {
            std::slice::from_raw_parts(
                (&*self.cal as *const bf_calibration).cast(),
                BF_CALIBRATION_WORDS,
            )
        };
        w.to_vec()
    }

    fn count(&self) -> usize {
        let mut n = usize::MAX;
        assert_eq!(
            unsafe { bf_calibration_count(&*self.cal, &mut n) },
            bf_status::Ok
        );
        n
    }
}

const CAL_THETAS: [[f32; 4]; 3] = [
    [1.0, -0.5, 0.2, 0.0],
    [-0.3, 0.8, 0.0, 0.4],
    [0.1, 0.1, -1.0, 0.6],
];

/// Simulated calibration answers of every type with beta 2, in both forms.
fn calibration_sets() -> Vec<(FeedbackType, Vec<CalibrationObservation>, Cal)> {
    use betafit::plan::{Agent, PlanSpec};
    let world = core_world();
    let pool = walks(&world, 12, 7);
    let mut rng = betafit::rng::SplitMix64::new(11);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut out = Vec::new();
    for kind in [
        FeedbackType::Demonstration,
        FeedbackType::Comparison,
        FeedbackType::EStop,
        FeedbackType::Choice,
    ] {
        let mut cal = Cal::new(24);
        let mut set = Vec::new();
        for (r, th) in CAL_THETAS.iter().enumerate() {
            let theta = Vec4::from_array(*th);
            let reward = bf_reward { w: *th };
            for i in 0..4 {
                let (answer, s) = match kind {
                    FeedbackType::Demonstration => {
                        let agent = Agent {
                            theta,
                            beta: 2.0,
                            spec: PlanSpec::UNBIASED,
                        };
                        let t = betafit::sample::demonstration(
                            &world, &agent, i, &mut *ws, &mut table, &mut rng,
                        )
                        .unwrap();
                        let (cells, actions) = (t.states().to_vec(), t.actions().to_vec());
                        let s = unsafe {
                            bf_calibration_add_demonstration(
                                cal.c(),
                                reward,
                                &traj(&cells, &actions),
                            )
                        };
                        (CalibrationAnswer::Demonstration(t), s)
                    }
                    FeedbackType::Comparison => {
                        let (a, b) = (&pool[(3 * r + i) % 12], &pool[(5 * r + 2 * i + 1) % 12]);
                        let (ta, tb) = (core_traj(a), core_traj(b));
                        let ra = theta.dot(world.features(&ta, 1.0).phi);
                        let rb = theta.dot(world.features(&tb, 1.0).phi);
                        let p = betafit::sample::comparison(2.0, ra, rb, &mut rng).unwrap();
                        let pc = if p == Preference::A {
                            BF_PREFER_A
                        } else {
                            BF_PREFER_B
                        };
                        let s = unsafe {
                            bf_calibration_add_comparison(
                                cal.c(),
                                reward,
                                &c_traj(a),
                                &c_traj(b),
                                pc,
                            )
                        };
                        (
                            CalibrationAnswer::Comparison {
                                a: ta,
                                b: tb,
                                preferred: p,
                            },
                            s,
                        )
                    }
                    FeedbackType::EStop => {
                        let t = &pool[(4 * r + i) % 12];
                        let tt = core_traj(t);
                        let stop =
                            betafit::sample::estop(&world, &tt, theta, 2.0, 1.0, &mut rng).unwrap();
                        let s =
                            unsafe { bf_calibration_add_estop(cal.c(), reward, &c_traj(t), stop) };
                        (CalibrationAnswer::EStop { traj: tt, stop }, s)
                    }
                    FeedbackType::Choice => {
                        let opts: Vec<Features> = (0..3)
                            .map(|j| world.features(&core_traj(&pool[(r + i + 4 * j) % 12]), 1.0))
                            .collect();
                        let c_opts: Vec<bf_features> = opts
                            .iter()
                            .map(|f| bf_features {
                                phi: f.phi.to_array(),
                                goal: f.goal,
                            })
                            .collect();
                        let chosen = (r + i) % 3;
                        let s = unsafe {
                            bf_calibration_add_choice(
                                cal.c(),
                                reward,
                                c_opts.as_ptr(),
                                c_opts.len(),
                                chosen,
                            )
                        };
                        (CalibrationAnswer::choice(&opts, chosen).unwrap(), s)
                    }
                };
                assert_eq!(s, bf_status::Ok, "{kind:?}");
                set.push(CalibrationObservation {
                    reward: theta,
                    answer,
                });
            }
        }
        out.push((kind, set, cal));
    }
    out
}

#[test]
fn calibration_fits_through_the_c_api_equal_the_core_fits_bit_for_bit() {
    let world = core_world();
    let mut ws = Box::new(plan::workspace());
    for (kind, set, mut cal) in calibration_sets() {
        assert_eq!(cal.count(), set.len());
        let mut k = u32::MAX;
        assert_eq!(
            unsafe { bf_calibration_feedback(&*cal.cal, &mut k) },
            bf_status::Ok
        );
        assert_eq!(k as usize, kind.index());

        let want = fit_mle(&world, &set, BetaRange::DEFAULT, &mut *ws).unwrap();
        let mut got = bf_beta_mle::default();
        assert_eq!(
            unsafe { bf_calibration_fit_mle(cal.c(), &mut got) },
            bf_status::Ok
        );
        assert_eq!(got.beta.to_bits(), want.beta.to_bits(), "{kind:?}");
        assert_eq!(
            got.log_likelihood.to_bits(),
            want.log_likelihood.to_bits(),
            "{kind:?}"
        );
        let bound = match want.bound {
            None => BF_BOUND_NONE,
            Some(Bound::Lower) => BF_BOUND_LOWER,
            Some(Bound::Upper) => BF_BOUND_UPPER,
        };
        assert_eq!(got.bound, bound);

        let mut logp = vec![0.0f32; BetaGrid::DEFAULT.len()];
        let post = fit_bayes(&world, &set, &BetaGrid::DEFAULT, &mut *ws, &mut logp).unwrap();
        let s = post.summary();
        for q in [0.0, 0.25, 0.5, 0.9, 1.0] {
            let mut got = bf_beta_bayes::default();
            assert_eq!(
                unsafe { bf_calibration_fit_bayes(cal.c(), q, &mut got) },
                bf_status::Ok
            );
            assert_eq!(got.median.to_bits(), s.median.to_bits(), "{kind:?}");
            assert_eq!(got.q05.to_bits(), s.q05.to_bits());
            assert_eq!(got.q95.to_bits(), s.q95.to_bits());
            assert_eq!(got.q, q);
            assert_eq!(got.quantile.to_bits(), post.quantile(q).unwrap().to_bits());
        }
        // The fit found something near the simulated rationality (beta 2).
        assert!(s.q05 < s.median && s.median < s.q95, "{kind:?} {s:?}");
    }
}

#[test]
fn random_bytes_in_calibration_storage_are_storage_corrupt_and_change_nothing() {
    let t = traj(&PATH, &MOVES);
    let starts = [0u16];
    let comparisons = [bf_comparison {
        a: t,
        b: traj(&PATH_B, &MOVES_B),
    }];
    let opts = [bf_features::default(); 2];
    let sets = [bf_choice_set {
        options: opts.as_ptr(),
        n_options: 2,
    }];
    // One design of the set's own type.
    let offers_of = |kind: FeedbackType| {
        let n = |k: FeedbackType| usize::from(k == kind);
        bf_offers {
            starts: starts.as_ptr(),
            n_starts: n(FeedbackType::Demonstration),
            samples: 2,
            demonstration_cost: 1.0,
            comparisons: comparisons.as_ptr(),
            n_comparisons: n(FeedbackType::Comparison),
            comparison_cost: 1.0,
            estops: &t,
            n_estops: n(FeedbackType::EStop),
            estop_cost: 1.0,
            choices: sets.as_ptr(),
            n_choices: n(FeedbackType::Choice),
            choice_cost: 1.0,
        }
    };
    let theta = bf_reward {
        w: [1.0, 0.0, -1.0, 0.5],
    };
    let mut scratch = vec![0u64; 1 << 16];
    let (sp, sn) = (scratch.as_mut_ptr().cast(), scratch.len() * 8);
    for (kind, _, mut cal) in calibration_sets() {
        // The records, up to the workspace (which is scratch).
        let pad = cal.storage.as_ptr() as usize % 16;
        let records = (pad + BF_CALIBRATION_STORAGE_PER_RECORD * 24) / 8;
        let mut want = bf_beta_mle::default();
        assert_eq!(
            unsafe { bf_calibration_fit_mle(cal.c(), &mut want) },
            bf_status::Ok
        );
        let (words, kept) = (cal.words(), cal.storage[..records].to_vec());
        let mut rng = betafit::rng::SplitMix64::new(kind.index() as u64);
        for round in 0..8 {
            for w in &mut cal.storage {
                *w = betafit::rand_core::RngCore::next_u64(&mut rng);
            }
            let noise = cal.storage.clone();
            let (mut mle, mut bayes, mut sel) = (
                bf_beta_mle::default(),
                bf_beta_bayes::default(),
                bf_selection::default(),
            );
            let offers = offers_of(kind);
            let calls = unsafe {
                [
                    bf_calibration_fit_mle(cal.c(), &mut mle),
                    bf_calibration_fit_bayes(cal.c(), 0.5, &mut bayes),
                    bf_calibration_select(cal.c(), theta, &offers, 1, sp, sn, &mut sel),
                ]
            };
            assert_eq!(
                calls,
                [bf_status::StorageCorrupt; 3],
                "{kind:?} round {round}"
            );
            assert_eq!(cal.storage, noise, "{kind:?}: a refused call wrote");
            assert_eq!(cal.words(), words);
            assert_eq!(
                (mle, bayes, sel),
                Default::default(),
                "{kind:?}: an output was written"
            );
        }
        // Only the last record changed (a NaN reward): the records before it,
        // read as the core's type by then, are written back as they were.
        cal.storage[..records].copy_from_slice(&kept);
        let last = pad + BF_CALIBRATION_STORAGE_PER_RECORD * (cal.count() - 1);
        let bytes = cal.storage.as_mut_ptr().cast::<u8>();
        unsafe { bytes.add(last).cast::<f32>().write_unaligned(f32::NAN) };
        let changed = cal.storage.clone();
        let mut mle = bf_beta_mle::default();
        assert_eq!(
            unsafe { bf_calibration_fit_mle(cal.c(), &mut mle) },
            bf_status::StorageCorrupt
        );
        assert_eq!(
            cal.storage, changed,
            "{kind:?}: the records were not restored"
        );
        // The records back: the fit is the same bit for bit, and leaves the
        // records as it found them.
        cal.storage[..records].copy_from_slice(&kept);
        let mut again = bf_beta_mle::default();
        assert_eq!(
            unsafe { bf_calibration_fit_mle(cal.c(), &mut again) },
            bf_status::Ok
        );
        assert_eq!(again, want);
        let offers = offers_of(kind);
        let mut sel = bf_selection::default();
        assert_eq!(
            unsafe { bf_calibration_select(cal.c(), theta, &offers, 1, sp, sn, &mut sel) },
            bf_status::Ok
        );
        assert_eq!(cal.storage[..records], kept[..], "{kind:?}");
    }
}

#[test]
fn invalid_calibration_calls_return_their_status_and_change_nothing() {
    let world = core_world();
    let pool = walks(&world, 2, 3);
    let r = bf_reward {
        w: [1.0, 0.0, 0.0, 0.0],
    };
    let (a, b) = (c_traj(&pool[0]), c_traj(&pool[1]));
    let mut cal = Cal::new(2);
    let mut mle = bf_beta_mle {
        beta: -7.0,
        ..Default::default()
    };
    let mut bayes = bf_beta_bayes {
        median: -7.0,
        ..Default::default()
    };
    unsafe {
        // Empty set: the fits refuse and write nothing.
        assert_eq!(
            bf_calibration_fit_mle(cal.c(), &mut mle),
            bf_status::EmptyCalibration
        );
        assert_eq!(
            bf_calibration_fit_bayes(cal.c(), 0.5, &mut bayes),
            bf_status::EmptyCalibration
        );
        let mut k = 99;
        assert_eq!(
            bf_calibration_feedback(&*cal.cal, &mut k),
            bf_status::EmptyCalibration
        );
        assert_eq!((mle.beta, bayes.median, k), (-7.0, -7.0, 99));
        assert_eq!(
            bf_calibration_add_comparison(cal.c(), r, &a, &b, BF_PREFER_B),
            bf_status::Ok
        );
        let words = cal.words();
        let storage = cal.storage.clone();
        let bad_cell = [0u16, 200];
        let bad_traj = traj(&bad_cell, &[3]);
        let jump = traj(&[0, 5], &[3]);
        let nan = bf_reward {
            w: [f32::NAN, 0.0, 0.0, 0.0],
        };
        let huge = bf_reward {
            w: [2.0e6, 0.0, 0.0, 0.0],
        };
        let cases: Vec<(bf_status, bf_status)> = vec![
            (
                bf_calibration_add_comparison(cal.c(), r, &a, &b, 2),
                bf_status::ChoiceOutOfRange,
            ),
            (
                bf_calibration_add_comparison(cal.c(), r, ptr::null(), &b, 0),
                bf_status::NullPointer,
            ),
            (
                bf_calibration_add_comparison(cal.c(), nan, &a, &b, 0),
                bf_status::NotFinite,
            ),
            (
                bf_calibration_add_comparison(cal.c(), huge, &a, &b, 0),
                bf_status::Magnitude,
            ),
            (
                bf_calibration_add_comparison(cal.c(), r, &a, &bad_traj, 0),
                bf_status::CellOutOfRange,
            ),
            (
                bf_calibration_add_comparison(cal.c(), r, &a, &jump, 0),
                bf_status::ImpossibleTransition,
            ),
            (
                bf_calibration_add_estop(cal.c(), r, &a, 0),
                bf_status::MixedFeedback,
            ),
            (
                bf_calibration_add_demonstration(cal.c(), r, &a),
                bf_status::MixedFeedback,
            ),
            (
                bf_calibration_add_choice(cal.c(), r, ptr::null(), 9, 0),
                bf_status::OptionCount,
            ),
            (
                bf_calibration_fit_bayes(cal.c(), f32::NAN, &mut bayes),
                bf_status::Parameter,
            ),
            (
                bf_calibration_fit_bayes(cal.c(), 1.5, &mut bayes),
                bf_status::Parameter,
            ),
            (
                bf_calibration_fit_mle(cal.c(), ptr::null_mut()),
                bf_status::NullPointer,
            ),
            (
                bf_calibration_fit_mle(ptr::null_mut(), &mut mle),
                bf_status::NullPointer,
            ),
        ];
        for (i, (got, want)) in cases.iter().enumerate() {
            assert_eq!(got, want, "case {i}");
            assert_eq!(cal.words(), words, "case {i} changed the handle");
            assert_eq!(cal.storage, storage, "case {i} changed the storage");
        }
        assert_eq!((mle.beta, bayes.median), (-7.0, -7.0));
        // Capacity: the third record does not fit.
        assert_eq!(
            bf_calibration_add_comparison(cal.c(), r, &b, &a, BF_PREFER_A),
            bf_status::Ok
        );
        let (words, storage) = (cal.words(), cal.storage.clone());
        assert_eq!(
            bf_calibration_add_comparison(cal.c(), r, &b, &a, BF_PREFER_A),
            bf_status::Capacity
        );
        assert_eq!((cal.words(), &cal.storage), (words, &storage));
        // Clearing lets the set take another type.
        assert_eq!(bf_calibration_clear(cal.c()), bf_status::Ok);
        assert_eq!(cal.count(), 0);
        assert_eq!(bf_calibration_add_estop(cal.c(), r, &a, 0), bf_status::Ok);
        // Objects of another kind, zeroed, moved.
        let mut zero: bf_calibration = zeroed();
        assert_eq!(
            bf_calibration_fit_mle(&mut zero, &mut mle),
            bf_status::NotInitialised
        );
        let mut f = Fixture::new(4);
        assert_eq!(
            bf_calibration_fit_mle(f.l().cast(), &mut mle),
            bf_status::WrongKind
        );
        let mut copy: Box<bf_calibration> = Box::new(std::ptr::read(&*cal.cal));
        assert_eq!(
            bf_calibration_fit_mle(&mut *copy, &mut mle),
            bf_status::Moved
        );
        // Init: capacity, storage size and alignment.
        let mut fresh: Box<bf_calibration> = Box::new(zeroed());
        let mut st = vec![0u64; 4096];
        assert_eq!(
            bf_calibration_init(&mut *fresh, &*cal.world, 0, st.as_mut_ptr().cast(), 32768),
            bf_status::Capacity
        );
        assert_eq!(
            bf_calibration_init(
                &mut *fresh,
                &*cal.world,
                BF_MAX_CALIBRATION + 1,
                st.as_mut_ptr().cast(),
                32768
            ),
            bf_status::Capacity
        );
        assert_eq!(
            bf_calibration_init(&mut *fresh, &*cal.world, 100, st.as_mut_ptr().cast(), 32768),
            bf_status::BufferTooSmall
        );
        assert_eq!(
            bf_calibration_init(
                &mut *fresh,
                &*cal.world,
                2,
                st.as_mut_ptr().cast::<u8>().add(4).cast(),
                4096
            ),
            bf_status::Misaligned
        );
        assert_eq!(
            bf_calibration_init(&mut *fresh, &*cal.world, 2, ptr::null_mut(), 4096),
            bf_status::NullPointer
        );
        assert_eq!(
            zeroed::<[u64; BF_CALIBRATION_WORDS]>(),
            std::mem::transmute::<bf_calibration, [u64; BF_CALIBRATION_WORDS]>(std::ptr::read(
                &*fresh
            ))
        );
    }
}

// ---------------------------------------------------------------------------
// Query selection.

#[test]
fn selection_through_the_c_api_equals_the_core_eig_bit_for_bit() {
    use betafit::active::{blocks_needed, eig_comparison, eig_estop, Belief, HypBlock};
    let world = core_world();
    let mut f = Fixture::new(37);
    observe_some(&mut f);
    assert_eq!(
        unsafe { bf_learner_set_beta(f.l(), BF_FEEDBACK_COMPARISON, 1.7) },
        bf_status::Ok
    );
    assert_eq!(
        unsafe { bf_learner_set_beta(f.l(), BF_FEEDBACK_ESTOP, 0.6) },
        bf_status::Ok
    );
    let mut thetas = vec![Vec4::ZERO; 37];
    super_fibonacci(&mut thetas);
    let logw = f.log_weights();
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(37)];
    let belief = Belief::rewards(&thetas, &logw, &mut blocks).unwrap();

    let pool = walks(&world, 9, 21);
    let mut bytes = 0;
    assert_eq!(
        unsafe { bf_learner_selection_scratch_size(&*f.learner, &mut bytes) },
        bf_status::Ok
    );
    assert_eq!(bytes, BF_SELECTION_SCRATCH_PER_BLOCK * 37usize.div_ceil(8));
    let mut scratch = vec![0u64; bytes / 8];

    let pairs: Vec<(usize, usize)> = (0..9)
        .flat_map(|i| (i + 1..9).map(move |j| (i, j)))
        .collect();
    let designs: Vec<bf_comparison> = pairs
        .iter()
        .map(|&(i, j)| bf_comparison {
            a: c_traj(&pool[i]),
            b: c_traj(&pool[j]),
        })
        .collect();
    let eigs: Vec<f32> = pairs
        .iter()
        .map(|&(i, j)| {
            eig_comparison(
                &world,
                &belief,
                1.7,
                &core_traj(&pool[i]),
                &core_traj(&pool[j]),
            )
            .unwrap()
        })
        .collect();
    // The first of the largest, found by a plain scan.
    let best = (0..eigs.len()).fold(0, |b, j| if eigs[j] > eigs[b] { j } else { b });
    let before = f.snapshot();
    let mut sel = bf_selection::default();
    assert_eq!(
        unsafe {
            bf_learner_select_comparison(
                &*f.learner,
                designs.as_ptr(),
                designs.len(),
                scratch.as_mut_ptr().cast(),
                bytes,
                &mut sel,
            )
        },
        bf_status::Ok
    );
    assert_eq!(f.snapshot(), before, "selection changed the learner");
    assert_eq!(sel.kind, BF_FEEDBACK_COMPARISON);
    assert_eq!(sel.index as usize, best);
    assert_eq!(sel.eig.to_bits(), eigs[best].to_bits());
    assert_eq!(sel.best_eig, [-1.0, eigs[best], -1.0, -1.0]);
    assert!(sel.eig > 0.0);

    let trajs: Vec<bf_trajectory> = pool.iter().map(c_traj).collect();
    let eigs: Vec<f32> = pool
        .iter()
        .map(|t| eig_estop(&world, &belief, 0.6, &core_traj(t)).unwrap())
        .collect();
    let best = (0..eigs.len()).fold(0, |b, j| if eigs[j] > eigs[b] { j } else { b });
    let mut sel = bf_selection::default();
    assert_eq!(
        unsafe {
            bf_learner_select_estop(
                &*f.learner,
                trajs.as_ptr(),
                trajs.len(),
                scratch.as_mut_ptr().cast(),
                bytes,
                &mut sel,
            )
        },
        bf_status::Ok
    );
    assert_eq!((sel.kind, sel.index as usize), (BF_FEEDBACK_ESTOP, best));
    assert_eq!(sel.eig.to_bits(), eigs[best].to_bits());

    // Bad inputs: their status, `out` untouched.
    let untouched = bf_selection {
        index: 77,
        ..Default::default()
    };
    let jump = [0u16, 5];
    let mut bad = designs.clone();
    bad[3].b = traj(&jump, &[3]);
    let s = scratch.as_mut_ptr().cast();
    let cases = unsafe {
        [
            (
                bf_learner_select_comparison(&*f.learner, designs.as_ptr(), 0, s, bytes, &mut sel),
                bf_status::NoCandidates,
            ),
            (
                bf_learner_select_comparison(
                    &*f.learner,
                    bad.as_ptr(),
                    bad.len(),
                    s,
                    bytes,
                    &mut sel,
                ),
                bf_status::ImpossibleTransition,
            ),
            (
                bf_learner_select_comparison(
                    &*f.learner,
                    designs.as_ptr(),
                    3,
                    s,
                    bytes - 1,
                    &mut sel,
                ),
                bf_status::BufferTooSmall,
            ),
            (
                bf_learner_select_comparison(
                    &*f.learner,
                    designs.as_ptr(),
                    3,
                    ptr::null_mut(),
                    bytes,
                    &mut sel,
                ),
                bf_status::NullPointer,
            ),
            (
                bf_learner_select_estop(&*f.learner, trajs.as_ptr(), 3, s, bytes, ptr::null_mut()),
                bf_status::NullPointer,
            ),
            (
                bf_learner_select_estop(ptr::null(), trajs.as_ptr(), 3, s, bytes, &mut sel),
                bf_status::NullPointer,
            ),
        ]
    };
    for (i, (got, want)) in cases.iter().enumerate() {
        assert_eq!(got, want, "case {i}");
    }
    sel = untouched;
    assert_eq!(
        unsafe { bf_learner_select_estop(&*f.learner, trajs.as_ptr(), 0, s, bytes, &mut sel) },
        bf_status::NoCandidates
    );
    assert_eq!(sel, untouched);
}

// ---------------------------------------------------------------------------
// Lengths no buffer can have.

#[test]
fn an_absurd_length_gets_the_status_of_its_own_rule_and_changes_nothing() {
    const HUGE: usize = usize::MAX;
    let mut f = Fixture::new(4);
    observe_some(&mut f);
    let before = f.snapshot();
    // Real (small) buffers behind every pointer: an entry point that reads
    // `HUGE` elements is a bug the status check would not catch, but none
    // gets that far (each refuses the length before forming a slice).
    let bytes = [0u8; 64];
    let mut out_bytes = [0u8; 64];
    let cells = [0u16; 8];
    let floats = [0.0f32; 8];
    let t = traj(&PATH, &MOVES);
    let comparisons = [bf_comparison { a: t, b: t }];
    let sets = [bf_choice_set {
        options: ptr::null(),
        n_options: 0,
    }];
    let opts = [bf_features::default(); 2];
    let mut scratch = vec![0u64; 1 << 14];
    let (sp, sn) = (scratch.as_mut_ptr().cast(), scratch.len() * 8);
    let mut sel = bf_selection::default();
    let mut crc = 7u32;
    let mut world: bf_world = zeroed();
    let mut cfg = config(&COLOURS);
    cfg.n_colours = HUGE;
    let mut no_grid = cfg;
    no_grid.width = 0;
    let offers = |set: fn(&mut bf_offers)| {
        let mut o = bf_offers {
            starts: cells.as_ptr(),
            n_starts: 0,
            samples: 2,
            demonstration_cost: 1.0,
            comparisons: comparisons.as_ptr(),
            n_comparisons: 0,
            comparison_cost: 1.0,
            estops: &t,
            n_estops: 0,
            estop_cost: 1.0,
            choices: sets.as_ptr(),
            n_choices: 0,
            choice_cost: 1.0,
        };
        set(&mut o);
        o
    };
    let o_starts = offers(|o| o.n_starts = HUGE);
    let o_comparisons = offers(|o| o.n_comparisons = HUGE);
    let o_estops = offers(|o| o.n_estops = HUGE);
    let o_choices = offers(|o| o.n_choices = HUGE);
    let too_long = bf_trajectory {
        cells: PATH.as_ptr(),
        n_cells: HUGE,
        actions: MOVES.as_ptr(),
        n_actions: HUGE - 1,
    };
    let mut cal = Cal::new(2);
    let cal_words = cal.words();
    let r = bf_reward::default();
    let mut person: bf_person = zeroed();
    let l = f.l();
    let cases: Vec<(&str, bf_status, bf_status)> = unsafe {
        vec![
            // No rule of their own: the length cannot describe memory.
            (
                "crc32",
                bf_crc32(bytes.as_ptr(), HUGE, &mut crc),
                bf_status::Parameter,
            ),
            (
                "colours_random",
                bf_colours_random(1, out_bytes.as_mut_ptr(), HUGE),
                bf_status::Parameter,
            ),
            // A colour map of the wrong length, after the grid size.
            (
                "world_init_paper",
                bf_world_init_paper(&mut world, bytes.as_ptr(), HUGE),
                bf_status::ColourMapLength,
            ),
            (
                "world_init",
                bf_world_init(&mut world, &cfg),
                bf_status::ColourMapLength,
            ),
            (
                "world_init (no grid)",
                bf_world_init(&mut world, &no_grid),
                bf_status::GridSize,
            ),
            // Counts with a limit: their capacity.
            (
                "select_comparison",
                bf_learner_select_comparison(l, comparisons.as_ptr(), HUGE, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "select_estop",
                bf_learner_select_estop(l, &t, HUGE, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "select_demonstration",
                bf_learner_select_demonstration(
                    l,
                    cells.as_ptr(),
                    HUGE,
                    2,
                    1,
                    sp,
                    sn,
                    ptr::null_mut(),
                    0,
                    &mut sel,
                ),
                bf_status::Capacity,
            ),
            (
                "select (starts)",
                bf_learner_select(l, &o_starts, 1, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "select (comparisons)",
                bf_learner_select(l, &o_comparisons, 1, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "select (estops)",
                bf_learner_select(l, &o_estops, 1, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "select (choices)",
                bf_learner_select(l, &o_choices, 1, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "select_scratch_size",
                bf_learner_select_scratch_size(l, &o_comparisons, &mut 0),
                bf_status::Capacity,
            ),
            (
                "calibration_select",
                bf_calibration_select(cal.c(), r, &o_estops, 1, sp, sn, &mut sel),
                bf_status::Capacity,
            ),
            (
                "demo_selection_scratch_size",
                bf_learner_demo_selection_scratch_size(l, HUGE, 2, &mut 0),
                bf_status::Capacity,
            ),
            (
                "generate_scratch_size",
                bf_learner_generate_scratch_size(l, HUGE, &mut 0),
                bf_status::Capacity,
            ),
            (
                "observe_demonstrations",
                bf_learner_observe_demonstrations(l, &t, HUGE),
                bf_status::Capacity,
            ),
            (
                "observe_choice",
                bf_learner_observe_choice(l, opts.as_ptr(), HUGE, 0),
                bf_status::OptionCount,
            ),
            (
                "calibration_add_choice",
                bf_calibration_add_choice(cal.c(), r, opts.as_ptr(), HUGE, 0),
                bf_status::OptionCount,
            ),
            (
                "init_hypotheses",
                bf_learner_init_hypotheses(l, &*f.world, floats.as_ptr(), HUGE, sp, sn),
                bf_status::HypothesisCount,
            ),
            (
                "hypotheses_fibonacci",
                bf_hypotheses_fibonacci(floats.as_ptr().cast_mut(), HUGE & !3),
                bf_status::HypothesisCount,
            ),
            // Lengths that must match another.
            (
                "set_log_weights",
                bf_learner_set_log_weights(l, floats.as_ptr(), HUGE),
                bf_status::LengthMismatch,
            ),
            (
                "person_init",
                bf_person_init(&mut person, &*f.world, r, floats.as_ptr(), HUGE, 1),
                bf_status::LengthMismatch,
            ),
            (
                "load",
                bf_learner_load(l, bytes.as_ptr(), HUGE),
                bf_status::ImageLength,
            ),
            (
                "world_check",
                bf_world_check(&*f.world, &too_long),
                bf_status::TrajectoryTooLong,
            ),
        ]
    };
    let wrong: Vec<String> = cases
        .iter()
        .filter(|(_, got, want)| got != want)
        .map(|(name, got, want)| format!("{name}: {got:?}, want {want:?}"))
        .collect();
    assert!(wrong.is_empty(), "{wrong:#?}");
    assert_eq!(crc, 7);
    assert!(out_bytes.iter().all(|&b| b == 0));
    assert_eq!(sel, bf_selection::default());
    assert_eq!(f.snapshot(), before);
    assert_eq!(cal.words(), cal_words);
}
