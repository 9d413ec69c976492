//! What the learner (`bf_learner`) and the marginal learner (`bf_marginal`)
//! share, written once: both hold a posterior over reward hypotheses in
//! storage lent by their `_init`, observe the four feedback types, and
//! answer the same questions about that posterior. The thirteen entry points
//! they have in common (storage size, two inits, hypothesis and observation
//! counts, five observations, summary, log-weights, reset) are the generic
//! functions below, over [`RewardLearner`]; each `bf_learner_*` and
//! `bf_marginal_*` function is a one-line call to one of them, so the two
//! objects cannot drift apart. (The C functions themselves are written out:
//! cbindgen reads source, not macro expansions.)

use super::learner::bf_summary;
use super::object::{self, query, Held};
use super::world::{bf_world, world_of};
use super::{
    bf_features, bf_feedback, bf_status, bf_trajectory, check_ptr, feedback_type, out_array,
    outside, put_outside, slice, span, status, FfiResult, Span, BF_MAX_HYPOTHESES,
};
use betafit::feedback::Observation;
use betafit::posterior;
use betafit::world::World;
use core::ffi::c_void;
use glam::Vec4;

/// A C object that learns a reward posterior in lent storage.
pub(crate) trait RewardLearner: Sized {
    /// The validated view of one ([`RewardLearner::bind`]).
    type Bound<'a>: Posterior;
    /// What the storage depends on besides the hypotheses and the world:
    /// nothing for a learner, the beta grid's points for a marginal learner.
    type Shape: Copy;
    /// What an `_init` is given besides the world and the hypotheses:
    /// nothing for a learner, the beta grid for a marginal learner.
    type Config;

    /// Validate a pointer to one and everything it holds.
    ///
    /// # Safety
    /// `p` is NULL or points to a live object of this type, initialised or
    /// zeroed, that nothing else accesses during the call; if initialised,
    /// its storage is still lent to it.
    unsafe fn bind<'a>(p: *mut Self) -> FfiResult<Self::Bound<'a>>;

    /// Check a shape given to `_storage_size`.
    fn check_shape(shape: Self::Shape) -> FfiResult<()>;

    /// Storage bytes for `n` hypotheses on a world of `cells` cells with a
    /// checked `shape` (`n`, `cells` and the shape are within their limits).
    fn storage_bytes(n: usize, cells: usize, shape: Self::Shape) -> usize;

    /// Check an `_init`'s configuration; the shape of the storage it needs.
    fn configure(config: &Self::Config) -> FfiResult<Self::Shape>;

    /// The last step of an `_init` whose every input was checked: fill the
    /// storage (with the `n` hypotheses of `source`) and then the object.
    ///
    /// # Safety
    /// `p` is non-null, aligned and writable; `storage` is non-null,
    /// 8-aligned, `storage_size >= storage_bytes(n, cells, shape)` bytes lent
    /// by the caller, disjoint from the object and from every input.
    unsafe fn fill(
        p: *mut Self,
        world: &World,
        n: usize,
        source: &Source<'_>,
        config: &Self::Config,
        storage: *mut u8,
        storage_size: usize,
    ) -> FfiResult<()>;
}

/// The validated view of a reward learner.
pub(crate) trait Posterior: Held {
    /// The hypotheses.
    fn thetas(&self) -> &[Vec4];
    /// The normalised log-weights of the reward posterior.
    fn logw(&self) -> &[f32];
    /// Observations taken, per feedback type.
    fn counts(&self) -> [u32; 4];
    /// Apply an observation completely or not at all.
    fn observe(&mut self, obs: &Observation<'_>) -> FfiResult<()>;
    /// Forget every observation: the uniform prior again.
    fn reset(&mut self) -> FfiResult<()>;
}

/// Bind an object that the call only reads.
///
/// # Safety
/// As [`RewardLearner::bind`]; the object and its storage are not modified.
unsafe fn bind_ref<'a, O: RewardLearner>(p: *const O) -> FfiResult<O::Bound<'a>> {
    // SAFETY: forwarded; the read-only entry points that call this never write.
    unsafe { O::bind(p.cast_mut()) }
}

/// Where the hypotheses of a new reward learner come from.
pub(crate) enum Source<'a> {
    /// The super-Fibonacci spiral of this many points.
    Fibonacci(usize),
    /// The caller's, 4 floats each.
    Given(&'a [f32]),
}

impl Source<'_> {
    /// The caller's `len` floats at `p`; `HypothesisCount` before they are
    /// read when there are more than `4 BF_MAX_HYPOTHESES`.
    ///
    /// # Safety
    /// `p` is valid for `len` floats (see [`slice`]).
    unsafe fn given(p: *const f32, len: usize) -> FfiResult<Self> {
        if len > 4 * BF_MAX_HYPOTHESES {
            return Err(bf_status::HypothesisCount);
        }
        // SAFETY: forwarded.
        Ok(Source::Given(unsafe { slice(p, len) }?))
    }

    /// The number of hypotheses, checked: whole 4-vectors
    /// (`LengthMismatch`), 1..=`BF_MAX_HYPOTHESES` of them, each weight
    /// within `BF_MAX_MAGNITUDE`.
    fn count(&self) -> FfiResult<usize> {
        let n = match self {
            Source::Fibonacci(n) => *n,
            Source::Given(v) => {
                if !v.len().is_multiple_of(4) {
                    return Err(bf_status::LengthMismatch);
                }
                v.len() / 4
            }
        };
        super::hypothesis_count(n)?;
        if let Source::Given(v) = self {
            for &x in *v {
                super::check_magnitude(x)?;
            }
        }
        Ok(n)
    }

    /// Given hypotheses are read after the init's writes begin: they must
    /// not share a byte with the new object or its storage (`held`).
    fn outside(&self, held: &[Span]) -> FfiResult<()> {
        match self {
            Source::Fibonacci(_) => Ok(()),
            Source::Given(v) => outside(v.as_ptr(), v.len(), held),
        }
    }

    /// Fill `thetas` (of the counted length) with the hypotheses.
    pub(crate) fn fill(&self, thetas: &mut [Vec4]) {
        match self {
            Source::Fibonacci(_) => posterior::super_fibonacci(thetas),
            Source::Given(v) => {
                let (points, _) = v.as_chunks::<4>();
                for (t, p) in thetas.iter_mut().zip(points) {
                    *t = Vec4::from_array(*p);
                }
            }
        }
    }
}

/// `_storage_size`: the bytes of storage for `n` hypotheses of `shape` on `world`.
///
/// # Safety
/// The caller guarantees `world` and `out_bytes`.
pub(crate) unsafe fn storage_size<O: RewardLearner>(
    world: *const bf_world,
    n: usize,
    shape: O::Shape,
    out_bytes: *mut usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `world`.
        let w = unsafe { world_of(world) }?;
        super::hypothesis_count(n)?;
        O::check_shape(shape)?;
        let bytes = O::storage_bytes(n, w.cells(), shape);
        // SAFETY: the caller guarantees `out_bytes`.
        unsafe { put_outside(out_bytes, &[span(world, 1)], bytes) }
    })())
}

/// An `_init`: check the object pointer, the world, the hypotheses, the
/// configuration and the storage, in that order, then fill them.
///
/// # Safety
/// The `_init`'s contract: `p` writable object memory, `world` a live
/// world, the source's floats valid, `storage` valid for `storage_size` bytes.
unsafe fn init<O: RewardLearner>(
    p: *mut O,
    world: *const bf_world,
    source: Source<'_>,
    config: &O::Config,
    storage: *mut c_void,
    storage_size: usize,
) -> FfiResult<()> {
    check_ptr(p)?;
    // SAFETY: the caller guarantees `world`.
    let w = unsafe { world_of(world) }?;
    let n = source.count()?;
    let shape = O::configure(config)?;
    let need = O::storage_bytes(n, w.cells(), shape);
    let held = object::lend(p, storage, storage_size, need)?;
    // The inputs must survive the writes below: not in the object or its storage.
    outside(world, 1, &held)?;
    source.outside(&held)?;
    // SAFETY: every input was checked above: `p` non-null and aligned, the
    // storage non-null, 8-aligned, long enough and disjoint from the object
    // and from the inputs.
    unsafe {
        O::fill(
            p,
            &w,
            n,
            &source,
            config,
            storage.cast::<u8>(),
            storage_size,
        )
    }
}

/// `_init` on the `n`-point super-Fibonacci hypothesis space.
///
/// # Safety
/// As [`init`].
pub(crate) unsafe fn init_fibonacci<O: RewardLearner>(
    p: *mut O,
    world: *const bf_world,
    n: usize,
    config: &O::Config,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe {
        init(
            p,
            world,
            Source::Fibonacci(n),
            config,
            storage,
            storage_size,
        )
    })
}

/// `_init_hypotheses`: on the caller's `hypotheses_len / 4` hypotheses.
///
/// # Safety
/// As [`init`]; `hypotheses` is valid for `hypotheses_len` floats.
pub(crate) unsafe fn init_given<O: RewardLearner>(
    p: *mut O,
    world: *const bf_world,
    hypotheses: *const f32,
    hypotheses_len: usize,
    config: &O::Config,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `hypotheses_len` floats.
        let source = unsafe { Source::given(hypotheses, hypotheses_len) }?;
        // SAFETY: forwarded.
        unsafe { init(p, world, source, config, storage, storage_size) }
    })())
}

/// `_hypothesis_count`.
///
/// # Safety
/// The caller guarantees `p` and `out`.
pub(crate) unsafe fn hypothesis_count<O: RewardLearner>(p: *const O, out: *mut usize) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe { query(bind_ref(p), out, |b| Ok(b.thetas().len())) })
}

/// `_observation_count` of one feedback type.
///
/// # Safety
/// The caller guarantees `p` and `out`.
pub(crate) unsafe fn observation_count<O: RewardLearner>(
    p: *const O,
    feedback: bf_feedback,
    out: *mut u32,
) -> bf_status {
    status((|| {
        let k = feedback_type(feedback)?.index();
        let count = |b: &O::Bound<'_>| Ok(b.counts().get(k).copied().unwrap_or(0));
        // SAFETY: forwarded.
        unsafe { query(bind_ref(p), out, count) }
    })())
}

/// `_observe_demonstrations` (and, with one, `_observe_demonstration`).
///
/// # Safety
/// The caller guarantees `p` and the trajectories with their arrays.
pub(crate) unsafe fn observe_demonstrations<O: RewardLearner>(
    p: *mut O,
    demonstrations: *const bf_trajectory,
    n: usize,
) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe { super::observe::demonstrations(demonstrations, n, |o| O::bind(p)?.observe(o)) })
}

/// `_observe_comparison`.
///
/// # Safety
/// The caller guarantees `p` and both trajectories with their arrays.
pub(crate) unsafe fn observe_comparison<O: RewardLearner>(
    p: *mut O,
    a: *const bf_trajectory,
    b: *const bf_trajectory,
    preferred: u32,
) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe { super::observe::comparison(a, b, preferred, |o| O::bind(p)?.observe(o)) })
}

/// `_observe_estop`.
///
/// # Safety
/// The caller guarantees `p` and the trajectory with its arrays.
pub(crate) unsafe fn observe_estop<O: RewardLearner>(
    p: *mut O,
    trajectory: *const bf_trajectory,
    stop: usize,
) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe { super::observe::estop(trajectory, stop, |o| O::bind(p)?.observe(o)) })
}

/// `_observe_choice`.
///
/// # Safety
/// The caller guarantees `p` and `n_options` options.
pub(crate) unsafe fn observe_choice<O: RewardLearner>(
    p: *mut O,
    options: *const bf_features,
    n_options: usize,
    chosen: usize,
) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe {
        super::observe::choice(options, n_options, chosen, |o| O::bind(p)?.observe(o))
    })
}

/// `_summary`: mean, MAP and entropy of the reward posterior.
///
/// # Safety
/// The caller guarantees `p` and `out`.
pub(crate) unsafe fn summary<O: RewardLearner>(p: *const O, out: *mut bf_summary) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe { query(bind_ref(p), out, |b| Ok(summary_of(b.thetas(), b.logw()))) })
}

/// The summary of a posterior over `thetas` with normalised `logw`.
fn summary_of(thetas: &[Vec4], logw: &[f32]) -> bf_summary {
    let s = posterior::summarise(thetas, logw);
    bf_summary {
        mean: s.mean.to_array(),
        map_theta: thetas.get(s.map).copied().unwrap_or(Vec4::ZERO).to_array(),
        entropy: s.entropy,
        map_index: s.map as u32,
    }
}

/// `_log_weights`: the normalised log-weights into `out[..N]`.
///
/// # Safety
/// The caller guarantees `p` and `out_len` writable floats at `out`.
pub(crate) unsafe fn log_weights<O: RewardLearner>(
    p: *const O,
    out: *mut f32,
    out_len: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `p`.
        let b = unsafe { bind_ref(p) }?;
        let logw = b.logw();
        // SAFETY: the caller guarantees `out_len` writable floats.
        let out = unsafe { out_array(out, out_len, logw.len(), &b.held()) }?;
        out.copy_from_slice(logw);
        Ok(())
    })())
}

/// `_reset`: the uniform prior, no observations.
///
/// # Safety
/// The caller guarantees `p`.
pub(crate) unsafe fn reset<O: RewardLearner>(p: *mut O) -> bf_status {
    // SAFETY: forwarded.
    status(unsafe { O::bind(p) }.and_then(|mut b| b.reset()))
}
