//! The policy cache through the C ABI: cached observations equal uncached
//! ones, and every mismatched or malformed use gives its status and changes
//! nothing.

use betafit_ffi::*;

mod common;
use common::*;

const OTHER: [u8; CELLS] = [1, 1, 2, 3, 1, 2, 3, 0, 2, 3, 0, 1];
const HORIZON: usize = 8;

/// A learner with its own storage, heap-pinned so that it never moves.
struct Fixture {
    _world: Box<bf_world>,
    learner: Box<bf_learner>,
    _storage: Vec<u64>,
    n: usize,
}

impl Fixture {
    fn new(n: usize, colours: &[u8]) -> Self {
        let config = bf_world_config {
            width: W,
            height: H,
            colours: colours.as_ptr(),
            n_colours: colours.len(),
            goal: (CELLS - 1) as u32,
            eps: 0.1,
            horizon: HORIZON as u32,
            goal_reward: 1.0,
        };
        let mut world: Box<bf_world> = Box::new(zeroed());
        assert_eq!(
            unsafe { bf_world_init(&mut *world, &config) },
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
            _world: world,
            learner,
            _storage: storage,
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

    fn demo_count(&self) -> u32 {
        let mut c = 0;
        assert_eq!(
            unsafe {
                bf_learner_observation_count(&*self.learner, BF_FEEDBACK_DEMONSTRATION, &mut c)
            },
            bf_status::Ok
        );
        c
    }

    /// A cache built for this learner, with its table.
    fn cache(&mut self) -> (Box<bf_policy_cache>, Vec<f32>) {
        let mut len = 0;
        assert_eq!(
            unsafe { bf_policy_cache_len(&*self.learner, &mut len) },
            bf_status::Ok
        );
        assert_eq!(len, self.n * HORIZON * CELLS * 4);
        let mut table = vec![0.0f32; len];
        let mut cache: Box<bf_policy_cache> = Box::new(zeroed());
        let s = unsafe { bf_policy_cache_build(&mut *cache, self.l(), table.as_mut_ptr(), len) };
        assert_eq!(s, bf_status::Ok);
        (cache, table)
    }
}

const PATH_B: [u16; 4] = [0, 4, 8, 9];
const MOVES_B: [u8; 3] = [1, 1, 3];

fn bits(xs: &[f32]) -> Vec<u32> {
    xs.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn cached_observations_equal_uncached_ones_through_the_c_api() {
    for beta in [0.1f32, 1.0, 30.0] {
        let mut plain = Fixture::new(45, &COLOURS);
        let mut cached = Fixture::new(45, &COLOURS);
        for f in [&mut plain, &mut cached] {
            let s = unsafe { bf_learner_set_beta(f.l(), BF_FEEDBACK_DEMONSTRATION, beta) };
            assert_eq!(s, bf_status::Ok);
        }
        let (cache, _table) = cached.cache();
        let demos = [
            traj(&PATH, &MOVES),
            traj(&PATH_B, &MOVES_B),
            traj(&[11], &[]),
        ];
        for batch in [&demos[..1], &demos[1..]] {
            let s = unsafe {
                bf_learner_observe_demonstrations(plain.l(), batch.as_ptr(), batch.len())
            };
            assert_eq!(s, bf_status::Ok);
            let s = unsafe {
                bf_learner_observe_demonstrations_cached(
                    cached.l(),
                    &*cache,
                    batch.as_ptr(),
                    batch.len(),
                )
            };
            assert_eq!(s, bf_status::Ok);
        }
        let tol = if beta <= 10.0 { 1e-4 } else { 2e-3 } * 9.0;
        for (i, (g, w)) in cached
            .log_weights()
            .iter()
            .zip(plain.log_weights())
            .enumerate()
        {
            assert!(
                (g - w).abs() <= tol,
                "beta {beta} hypothesis {i}: {g} vs {w}"
            );
        }
        assert_eq!(cached.demo_count(), 2);
    }
}

#[test]
fn mismatched_or_malformed_uses_give_their_status_and_change_nothing() {
    let mut f = Fixture::new(20, &COLOURS);
    let (mut cache, mut table) = f.cache();
    let demo = [traj(&PATH, &MOVES)];
    let observe = |f: &mut Fixture, c: *const bf_policy_cache| unsafe {
        bf_learner_observe_demonstrations_cached(f.l(), c, demo.as_ptr(), 1)
    };
    assert_eq!(observe(&mut f, &*cache), bf_status::Ok);
    let before = bits(&f.log_weights());

    // Another demonstration beta: refused; back to the built beta: accepted.
    unsafe {
        assert_eq!(
            bf_learner_set_beta(f.l(), BF_FEEDBACK_DEMONSTRATION, 2.0),
            bf_status::Ok
        );
        assert_eq!(observe(&mut f, &*cache), bf_status::ConfigMismatch);
        assert_eq!(
            bf_learner_set_beta(f.l(), BF_FEEDBACK_DEMONSTRATION, 1.0),
            bf_status::Ok
        );
    }
    // Another learner: other colours, or other hypothesis count.
    let mut other = Fixture::new(20, &OTHER);
    let other_before = bits(&other.log_weights());
    assert_eq!(observe(&mut other, &*cache), bf_status::ConfigMismatch);
    assert_eq!(bits(&other.log_weights()), other_before);
    let mut bigger = Fixture::new(21, &COLOURS);
    assert_eq!(observe(&mut bigger, &*cache), bf_status::ConfigMismatch);
    // A zeroed cache, a moved cache, an invalid demonstration, no demonstrations.
    let blank: Box<bf_policy_cache> = Box::new(zeroed());
    assert_eq!(observe(&mut f, &*blank), bf_status::NotInitialised);
    let moved: Box<bf_policy_cache> =
        Box::new(unsafe { std::ptr::read(&*cache as *const bf_policy_cache) });
    assert_eq!(observe(&mut f, &*moved), bf_status::Moved);
    let jump = [traj(&[0, 2], &[3])];
    let s = unsafe { bf_learner_observe_demonstrations_cached(f.l(), &*cache, jump.as_ptr(), 1) };
    assert_eq!(s, bf_status::ImpossibleTransition);
    let s = unsafe { bf_learner_observe_demonstrations_cached(f.l(), &*cache, demo.as_ptr(), 0) };
    assert_eq!(s, bf_status::Parameter);
    assert_eq!(bits(&f.log_weights()), before);
    assert_eq!(f.demo_count(), 1);

    // Building: a short table, a NULL table, and a table inside the learner's
    // storage are refused without touching the cache.
    let words: Vec<u64> = unsafe {
        std::slice::from_raw_parts(
            (&*cache as *const bf_policy_cache).cast::<u64>(),
            BF_POLICY_CACHE_WORDS,
        )
        .to_vec()
    };
    let len = table.len();
    let l = f.l();
    unsafe {
        assert_eq!(
            bf_policy_cache_build(&mut *cache, l, table.as_mut_ptr(), len - 1),
            bf_status::BufferTooSmall
        );
        assert_eq!(
            bf_policy_cache_build(&mut *cache, l, std::ptr::null_mut(), len),
            bf_status::NullPointer
        );
    }
    let mut bytes = 0;
    let mut world: Box<bf_world> = Box::new(zeroed());
    let config = bf_world_config {
        width: W,
        height: H,
        colours: COLOURS.as_ptr(),
        n_colours: CELLS,
        goal: (CELLS - 1) as u32,
        eps: 0.1,
        horizon: HORIZON as u32,
        goal_reward: 1.0,
    };
    assert_eq!(
        unsafe { bf_world_init(&mut *world, &config) },
        bf_status::Ok
    );
    assert_eq!(
        unsafe { bf_learner_storage_size(&*world, 20, &mut bytes) },
        bf_status::Ok
    );
    // One buffer: the learner's storage first, the table right after it,
    // overlapping by one float.
    let mut shared = vec![0u64; (bytes + 4 * len).div_ceil(8) + 1];
    let mut lone: Box<bf_learner> = Box::new(zeroed());
    let base = shared.as_mut_ptr().cast::<u8>();
    assert_eq!(
        unsafe { bf_learner_init(&mut *lone, &*world, 20, base.cast(), bytes) },
        bf_status::Ok
    );
    let inside = unsafe { base.add((bytes - 4) & !3).cast::<f32>() };
    assert_eq!(
        unsafe { bf_policy_cache_build(&mut *cache, &mut *lone, inside, len) },
        bf_status::Parameter
    );
    let after: Vec<u64> = unsafe {
        std::slice::from_raw_parts(
            (&*cache as *const bf_policy_cache).cast::<u64>(),
            BF_POLICY_CACHE_WORDS,
        )
        .to_vec()
    };
    assert_eq!(after, words);
    assert_eq!(observe(&mut f, &*cache), bf_status::Ok);
    drop(table);
}

#[test]
fn a_table_changed_to_nan_or_infinity_is_refused_and_the_learner_is_unchanged() {
    let n = 20;
    let mut f = Fixture::new(n, &COLOURS);
    let (cache, mut table) = f.cache();
    let demo = [traj(&PATH, &MOVES)];
    let observe = |f: &mut Fixture| unsafe {
        bf_learner_observe_demonstrations_cached(f.l(), &*cache, demo.as_ptr(), 1)
    };
    assert_eq!(observe(&mut f), bf_status::Ok);
    let before = (bits(&f.log_weights()), f.demo_count());
    // The table is `[t][s][a][i]` (N floats per step): the entries of the
    // demonstration's step `t` for hypothesis `i`, which the update adds.
    let read =
        |t: usize, i: usize| ((t * CELLS + PATH[t] as usize) * 4 + MOVES[t] as usize) * n + i;
    let kept = table.clone();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        for (t, i) in [(0, 0), (2, 7), (4, n - 1)] {
            table[read(t, i)] = bad;
            assert_eq!(
                observe(&mut f),
                bf_status::StorageCorrupt,
                "{bad} at step {t}, hypothesis {i}"
            );
            assert_eq!((bits(&f.log_weights()), f.demo_count()), before);
            table[read(t, i)] = kept[read(t, i)];
        }
    }
    // Restored, the table serves again.
    assert_eq!(observe(&mut f), bf_status::Ok);
    assert!(f.log_weights().iter().all(|w| w.is_finite()));
}
