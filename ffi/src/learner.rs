//! The learner: an exact posterior over reward hypotheses with one beta per
//! feedback type, updated by observations.
//!
//! A `bf_learner` (512 bytes) holds the world, the per-type betas, the
//! observation counts and a tag; the hypotheses, their log-weights and the
//! planning workspace live in a caller buffer (`storage`) lent to the learner
//! by `bf_learner_init` for as long as the learner is used.
//!
//! Storage layout (from the first 16-byte boundary in the buffer, which is at
//! most 8 bytes in): `N` hypotheses (16 bytes each), `N` log-weights (4 bytes
//! each), and `3 S` lanes of workspace (`3 * 8 * 4 = 96` bytes per cell).
//!
//! Query selection (`selection.rs`) borrows its own scratch and never changes
//! the learner; fitted betas come in through `bf_learner_set_beta`. The handle
//! has room to spare (`BF_LEARNER_WORDS`), so it can grow without an ABI change.

use super::image::{self, Header};
use super::object::{query, Held, Lent};
use super::reward_learner::{self, Posterior, RewardLearner, Source};
use super::world::{bf_world, WorldRaw};
use super::{
    bf_cell, bf_features, bf_feedback, bf_reward, bf_status, bf_trajectory, check_beta, check_ptr,
    disjoint, feedback_type, out_array, outside, put, reward, slice, slice_mut, span, status, tag,
    write, FfiResult, Span, BF_MAX_HYPOTHESES, BF_MAX_MAGNITUDE,
};
use betafit::feedback::{self, Observation};
use betafit::math::{self, Lanes};
use betafit::posterior;
use betafit::world::World;
use core::ffi::c_void;
use core::mem::size_of;
use glam::Vec4;

/// Words of a `bf_learner`.
pub const BF_LEARNER_WORDS: usize = 64;

/// Bytes of slack in a learner's storage for aligning the hypotheses to 16.
pub const BF_LEARNER_STORAGE_SLACK: usize = 8;
/// Storage bytes per hypothesis (a 4-vector and a log-weight).
pub const BF_LEARNER_STORAGE_PER_HYPOTHESIS: usize = 20;
/// Storage bytes per cell of the world (planning workspace).
pub const BF_LEARNER_STORAGE_PER_CELL: usize = 96;

const _: () = {
    assert!(BF_LEARNER_STORAGE_PER_HYPOTHESIS == size_of::<Vec4>() + size_of::<f32>());
    assert!(BF_LEARNER_STORAGE_PER_CELL == 3 * size_of::<Lanes>());
    assert!(core::mem::align_of::<Vec4>() <= 16);
};

/// A learner, in caller memory. Do not copy it: it remembers its own address
/// and refuses to work (`BF_STATUS_MOVED`) at another; to move a posterior,
/// save an image and load it into another learner. A zeroed learner is
/// "not initialised". Not thread-safe: serialise the calls on one learner.
#[allow(non_camel_case_types)]
#[repr(C)]
pub struct bf_learner {
    _opaque: [u64; BF_LEARNER_WORDS],
}

/// The Rust side of a `bf_learner`. Plain data: every bit pattern is a
/// value, and every call re-validates it.
#[repr(C)]
pub(crate) struct LearnerHandle {
    lent: Lent,
    n: u32,
    _pad: u32,
    pub(crate) betas: [f32; 4],
    pub(crate) counts: [u32; 4],
    pub(crate) world: WorldRaw,
}

const _: () = {
    use core::mem::align_of;
    assert!(size_of::<LearnerHandle>() <= size_of::<bf_learner>());
    assert!(align_of::<LearnerHandle>() <= align_of::<bf_learner>());
};

/// Storage bytes for `n` hypotheses on a world of `cells` cells.
pub(crate) const fn storage_bytes(n: usize, cells: usize) -> usize {
    BF_LEARNER_STORAGE_SLACK
        + BF_LEARNER_STORAGE_PER_HYPOTHESIS * n
        + BF_LEARNER_STORAGE_PER_CELL * cells
}

/// The regions of a learner's storage.
struct Regions<'a> {
    thetas: &'a mut [Vec4],
    logw: &'a mut [f32],
    ws: &'a mut [Lanes],
}

/// Split a storage buffer into its regions.
///
/// # Safety
/// `storage` is valid for `len` bytes, 8-aligned, used by nothing else during
/// the call, and `len >= storage_bytes(n, cells)`.
unsafe fn regions<'a>(storage: *mut u8, len: usize, n: usize, cells: usize) -> Regions<'a> {
    debug_assert!(len >= storage_bytes(n, cells));
    let pad = storage.align_offset(16).min(BF_LEARNER_STORAGE_SLACK);
    // SAFETY: `pad <= 8 = SLACK` and `pad + 20 n + 96 S <= len`: every region
    // below is inside the buffer, the regions are disjoint, and each starts
    // aligned for its type (16 for Vec4; 16 n and 20 n are multiples of 4).
    unsafe {
        let base = storage.add(pad);
        let thetas = core::slice::from_raw_parts_mut(base.cast::<Vec4>(), n);
        let logw = core::slice::from_raw_parts_mut(base.add(16 * n).cast::<f32>(), n);
        let ws = core::slice::from_raw_parts_mut(base.add(20 * n).cast::<Lanes>(), 3 * cells);
        Regions { thetas, logw, ws }
    }
}

/// A validated learner: its handle, world and storage regions.
pub(crate) struct Bound<'a> {
    pub(crate) h: &'a mut LearnerHandle,
    pub(crate) world: World,
    pub(crate) thetas: &'a [Vec4],
    /// Largest `|theta_c|`, found while the hypotheses were checked (the
    /// scale check's bound, so an update does not scan them again).
    pub(crate) theta_max: f32,
    pub(crate) logw: &'a mut [f32],
    pub(crate) ws: &'a mut [Lanes],
}

/// Validate a learner pointer and everything the learner holds.
///
/// # Safety
/// `learner` is NULL or points to a live `bf_learner`, initialised or zeroed,
/// that nothing else accesses during the call; if initialised, its storage is
/// still lent to it.
pub(crate) unsafe fn bind<'a>(learner: *mut bf_learner) -> FfiResult<Bound<'a>> {
    // SAFETY: forwarded; the tag is read alone, before the whole handle.
    unsafe { super::check_tag(learner, tag::LEARNER) }?;
    // SAFETY: forwarded; `LearnerHandle` is plain data that fits (asserted).
    let h = unsafe { write(learner.cast::<LearnerHandle>()) }?;
    h.lent.check(tag::LEARNER, learner)?;
    let world = h.world.stored()?;
    let n = h.n as usize;
    if n == 0 || n > BF_MAX_HYPOTHESES || h.betas.iter().any(|&b| check_beta(b).is_err()) {
        return Err(bf_status::StorageCorrupt);
    }
    let storage = h.lent.storage(storage_bytes(n, world.cells()))?;
    // SAFETY: the storage was checked at init (valid, 8-aligned, long enough,
    // not overlapping the learner) and is lent to this learner; non-null,
    // alignment and length re-checked by `Lent::storage`.
    let r = unsafe { regions(storage, h.lent.storage_size, n, world.cells()) };
    let theta_max = super::stored_theta_max(r.thetas)?;
    let logw_ok = r.logw.iter().all(|w| !w.is_nan() && *w != f32::INFINITY);
    if !logw_ok {
        return Err(bf_status::StorageCorrupt);
    }
    Ok(Bound {
        h,
        world,
        thetas: r.thetas,
        theta_max,
        logw: r.logw,
        ws: r.ws,
    })
}

/// Bind a learner that the call only reads.
///
/// # Safety
/// As [`bind`]; the learner is not modified.
pub(crate) unsafe fn bind_ref<'a>(learner: *const bf_learner) -> FfiResult<Bound<'a>> {
    // SAFETY: `bind` only writes through the pointer in the mutating entry
    // points; the read-only entry points that call this never write.
    unsafe { bind(learner.cast_mut()) }
}

impl Held for Bound<'_> {
    fn held(&self) -> [Span; 2] {
        self.h.lent.held::<bf_learner>()
    }
}

impl Bound<'_> {
    fn header(&self) -> Header {
        Header {
            n: self.h.n,
            cells: self.world.cells() as u32,
            config_crc: image::config_crc(&self.h.world, self.thetas),
            betas: self.h.betas,
            counts: self.h.counts,
        }
    }

    /// Apply an observation completely or not at all: the core validates the
    /// whole observation before it adds anything, and the ABI's bounds on
    /// beta and magnitudes keep every added term finite.
    fn observe(&mut self, obs: &Observation<'_>) -> FfiResult<()> {
        let k = obs.kind().index();
        let beta = self
            .h
            .betas
            .get(k)
            .copied()
            .ok_or(bf_status::BadFeedbackType)?;
        feedback::add_with_bound(
            &self.world,
            self.thetas,
            self.theta_max,
            beta,
            obs,
            self.ws,
            self.logw,
        )?;
        self.taken(k);
        Ok(())
    }

    /// Finish an observation of type `k` whose log-likelihoods were added to
    /// the posterior: normalise it and count the observation.
    pub(crate) fn taken(&mut self, k: usize) {
        posterior::normalise(self.logw);
        if let Some(c) = self.h.counts.get_mut(k) {
            *c = c.saturating_add(1);
        }
    }
}

impl Posterior for Bound<'_> {
    fn thetas(&self) -> &[Vec4] {
        self.thetas
    }

    fn logw(&self) -> &[f32] {
        self.logw
    }

    fn counts(&self) -> [u32; 4] {
        self.h.counts
    }

    fn observe(&mut self, obs: &Observation<'_>) -> FfiResult<()> {
        Bound::observe(self, obs)
    }

    fn reset(&mut self) -> FfiResult<()> {
        self.logw.fill(-math::ln(self.thetas.len() as f32));
        self.h.counts = [0; 4];
        Ok(())
    }
}

impl RewardLearner for bf_learner {
    type Bound<'a> = Bound<'a>;
    type Shape = ();
    type Config = ();

    unsafe fn bind<'a>(p: *mut Self) -> FfiResult<Bound<'a>> {
        // SAFETY: forwarded.
        unsafe { bind(p) }
    }

    fn check_shape((): ()) -> FfiResult<()> {
        Ok(())
    }

    fn storage_bytes(n: usize, cells: usize, (): ()) -> usize {
        storage_bytes(n, cells)
    }

    fn configure((): &()) -> FfiResult<()> {
        Ok(())
    }

    unsafe fn fill(
        learner: *mut Self,
        world: &World,
        n: usize,
        source: &Source<'_>,
        (): &(),
        storage: *mut u8,
        storage_size: usize,
    ) -> FfiResult<()> {
        // SAFETY: `storage` is non-null, 8-aligned, `storage_bytes(n, S) <=
        // storage_size` bytes (checked by the init), lent to the learner by
        // the caller, disjoint from the learner and from the given hypotheses.
        let r = unsafe { regions(storage, storage_size, n, world.cells()) };
        source.fill(r.thetas);
        r.logw.fill(-math::ln(n as f32));
        // SAFETY: `learner` checked non-null and aligned; the caller guarantees
        // it is writable memory of a `bf_learner`.
        let h = unsafe { write(learner.cast::<LearnerHandle>()) }?;
        *h = LearnerHandle {
            lent: Lent::new(tag::LEARNER, learner, storage, storage_size),
            n: n as u32,
            _pad: 0,
            betas: [1.0; 4],
            counts: [0; 4],
            world: WorldRaw::from_world(world),
        };
        Ok(())
    }
}

/// Bytes of storage a learner with `n_hypotheses` hypotheses needs on `world`
/// (also `BF_LEARNER_STORAGE_BYTES(n, cells)`, a constant expression).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_storage_size(
    world: *const bf_world,
    n_hypotheses: usize,
    out_bytes: *mut usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::storage_size::<bf_learner>(world, n_hypotheses, (), out_bytes) }
}

/// Initialise a learner on a copy of `world` with the `n_hypotheses`-point
/// super-Fibonacci hypothesis space, a uniform prior and beta = 1 for every
/// feedback type. `storage` (8-aligned, `storage_size` bytes, at least
/// `bf_learner_storage_size`) is lent to the learner until it is initialised
/// again or abandoned: keep it alive and do not touch it. Re-initialising a
/// learner is allowed.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_init(
    learner: *mut bf_learner,
    world: *const bf_world,
    n_hypotheses: usize,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe {
        reward_learner::init_fibonacci(learner, world, n_hypotheses, &(), storage, storage_size)
    }
}

/// As `bf_learner_init`, with the hypotheses given as `hypotheses_len / 4`
/// rewards of 4 floats each (copied into the storage).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_init_hypotheses(
    learner: *mut bf_learner,
    world: *const bf_world,
    hypotheses: *const f32,
    hypotheses_len: usize,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe {
        reward_learner::init_given(
            learner,
            world,
            hypotheses,
            hypotheses_len,
            &(),
            storage,
            storage_size,
        )
    }
}

/// Set the rationality assumed for one feedback type (`BF_FEEDBACK_*`):
/// 0 or within `[BF_BETA_MIN, BF_BETA_MAX]`. Affects later observations only.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_set_beta(
    learner: *mut bf_learner,
    feedback: bf_feedback,
    beta: f32,
) -> bf_status {
    status((|| {
        let k = feedback_type(feedback)?;
        check_beta(beta)?;
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind(learner) }?;
        if let Some(slot) = b.h.betas.get_mut(k.index()) {
            *slot = beta;
        }
        Ok(())
    })())
}

/// The rationality assumed for one feedback type.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_get_beta(
    learner: *const bf_learner,
    feedback: bf_feedback,
    out: *mut f32,
) -> bf_status {
    status((|| {
        let k = feedback_type(feedback)?.index();
        let beta = |b: &Bound<'_>| Ok(b.h.betas.get(k).copied().unwrap_or(1.0));
        // SAFETY: the caller guarantees `learner` and `out`.
        unsafe { query(bind_ref(learner), out, beta) }
    })())
}

/// How many observations of one type the learner has taken.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observation_count(
    learner: *const bf_learner,
    feedback: bf_feedback,
    out: *mut u32,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observation_count(learner, feedback, out) }
}

/// The number of hypotheses.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_hypothesis_count(
    learner: *const bf_learner,
    out: *mut usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::hypothesis_count(learner, out) }
}

/// Observe one demonstration (the person's own trajectory from its start).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observe_demonstration(
    learner: *mut bf_learner,
    demonstration: *const bf_trajectory,
) -> bf_status {
    // SAFETY: forwarded contract; one trajectory is an array of one.
    unsafe { reward_learner::observe_demonstrations(learner, demonstration, 1) }
}

/// Observe up to `BF_MAX_DEMONSTRATIONS` demonstrations at once (one planning
/// pass serves them all; the result equals observing them one by one up to
/// rounding). One observation: all or nothing.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observe_demonstrations(
    learner: *mut bf_learner,
    demonstrations: *const bf_trajectory,
    n_demonstrations: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_demonstrations(learner, demonstrations, n_demonstrations) }
}

/// Observe a comparison of trajectories `a` and `b`: `preferred` is
/// `BF_PREFER_A` or `BF_PREFER_B`.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observe_comparison(
    learner: *mut bf_learner,
    a: *const bf_trajectory,
    b: *const bf_trajectory,
    preferred: u32,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_comparison(learner, a, b, preferred) }
}

/// Observe an e-stop: the person stopped the robot's `trajectory` after
/// `stop` transitions (`0..=L`; `L` means it was not stopped).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observe_estop(
    learner: *mut bf_learner,
    trajectory: *const bf_trajectory,
    stop: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_estop(learner, trajectory, stop) }
}

/// Observe a general choice: option `chosen` of `n_options` (1..=`BF_MAX_OPTIONS`),
/// each given by its features.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observe_choice(
    learner: *mut bf_learner,
    options: *const bf_features,
    n_options: usize,
    chosen: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_choice(learner, options, n_options, chosen) }
}

/// Summaries of a posterior (MODEL.md §6).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_summary {
    /// Posterior mean `sum_i w_i theta_i`.
    pub mean: [f32; 4],
    /// The MAP hypothesis.
    pub map_theta: [f32; 4],
    /// Shannon entropy in nats.
    pub entropy: f32,
    /// Index of the MAP hypothesis (lowest on ties).
    pub map_index: u32,
}

/// Posterior mean, MAP and entropy.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_summary(
    learner: *const bf_learner,
    out: *mut bf_summary,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::summary(learner, out) }
}

/// Copy the normalised log-weights into `out[..N]` (`out_len >= N`).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_log_weights(
    learner: *const bf_learner,
    out: *mut f32,
    out_len: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::log_weights(learner, out, out_len) }
}

/// Copy the hypotheses into `out[..4 N]` (`out_len >= 4 N`).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_hypotheses(
    learner: *const bf_learner,
    out: *mut f32,
    out_len: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind_ref(learner) }?;
        // SAFETY: the caller guarantees `out_len` writable floats.
        let out = unsafe { out_array(out, out_len, 4 * b.thetas.len(), &b.held()) }?;
        let (points, _) = out.as_chunks_mut::<4>();
        for (p, t) in points.iter_mut().zip(b.thetas) {
            *p = t.to_array();
        }
        Ok(())
    })())
}

/// Replace the posterior by a prior given as `N` log-weights (normalised
/// here; no NaN or +inf; not all -inf). Observation counts are reset.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_set_log_weights(
    learner: *mut bf_learner,
    log_weights: *const f32,
    log_weights_len: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind(learner) }?;
        if log_weights_len != b.logw.len() {
            return Err(bf_status::LengthMismatch);
        }
        // Read after the posterior is written: must not be part of it.
        outside(log_weights, log_weights_len, &b.held())?;
        // SAFETY: the caller guarantees `log_weights_len` floats.
        let given = unsafe { slice(log_weights, log_weights_len) }?;
        if given.iter().any(|w| w.is_nan() || *w == f32::INFINITY) {
            return Err(bf_status::NotFinite);
        }
        if given.iter().all(|w| *w == f32::NEG_INFINITY) {
            return Err(bf_status::NotFinite);
        }
        let m = given.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if m < -BF_MAX_MAGNITUDE {
            return Err(bf_status::Magnitude);
        }
        b.logw.copy_from_slice(given);
        posterior::normalise(b.logw);
        b.h.counts = [0; 4];
        Ok(())
    })())
}

/// Back to the uniform prior, with no observations (betas are kept).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_reset(learner: *mut bf_learner) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::reset(learner) }
}

/// Regret of the posterior mean against a true reward (MODEL.md §10).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_regret {
    /// Return of the hard-optimal policy for the true reward.
    pub r_true: f32,
    /// Return, under the true reward, of the hard-optimal policy for the estimate.
    pub r_hat: f32,
    /// Return of the uniform random policy.
    pub r_rand: f32,
    /// `1 - (r_hat - r_rand) / (r_true - r_rand)` (0 for a degenerate reward).
    pub normalised: f32,
    /// `|mean - theta_star|^2`.
    pub reward_mse: f32,
}

/// Regret and reward error of the posterior mean against `theta_star`, from
/// cell `start`. Uses the learner's workspace (scratch); the posterior is unchanged.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_regret(
    learner: *mut bf_learner,
    theta_star: bf_reward,
    start: bf_cell,
    out: *mut bf_regret,
) -> bf_status {
    status((|| {
        let star = reward(&theta_star)?;
        check_ptr(out)?;
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind(learner) }?;
        outside(out, 1, &b.held())?;
        let mean = posterior::summarise(b.thetas, b.logw).mean;
        let r = betafit::metrics::regret(&b.world, star, mean, usize::from(start), b.ws)?;
        let out_value = bf_regret {
            r_true: r.r_true,
            r_hat: r.r_hat,
            r_rand: r.r_rand,
            normalised: r.normalised,
            reward_mse: betafit::metrics::reward_mse(star, mean),
        };
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, out_value) }
    })())
}

/// Bytes of the image `bf_learner_save` writes (`60 + 4 N`).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_image_size(
    learner: *const bf_learner,
    out_bytes: *mut usize,
) -> bf_status {
    let len = |b: &Bound<'_>| Ok(image::image_len(b.logw.len()));
    // SAFETY: the caller guarantees `learner` and `out_bytes`.
    status(unsafe { query(bind_ref(learner), out_bytes, len) })
}

/// Write a versioned, CRC-32-checked image of the learner's state (betas,
/// counts, posterior; the configuration by its CRC) into `out[..out_len]`;
/// `*written` receives its length. For flash: load it after a reset into a
/// learner initialised with the same world and hypotheses.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_save(
    learner: *const bf_learner,
    out: *mut u8,
    out_len: usize,
    written: *mut usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind_ref(learner) }?;
        let len = image::image_len(b.logw.len());
        if out_len < len {
            return Err(bf_status::BufferTooSmall);
        }
        check_ptr(written)?;
        disjoint(&[span(out, out_len), span(written, 1)], &b.held())?;
        // SAFETY: the caller guarantees `out_len >= len` writable bytes.
        let out = unsafe { slice_mut(out, len) }?;
        let n = image::encode(&b.header(), b.logw, out)?;
        // SAFETY: checked non-null above; the caller guarantees it is writable.
        unsafe { put(written, n) }
    })())
}

/// Restore a learner's state from an image of `bf_learner_save`. The learner
/// must be initialised with the same world and hypotheses. A truncated,
/// corrupted, other-version or other-configuration image gives its status
/// and leaves the learner untouched; on success the posterior is bit for bit
/// the saved one.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_load(
    learner: *mut bf_learner,
    image: *const u8,
    image_len: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind(learner) }?;
        // Longer than any image (`SIZE_MAX`, say): the image's length status,
        // as for a padded image, before the bytes are looked at.
        if image_len > image::image_len(BF_MAX_HYPOTHESES) {
            return Err(bf_status::ImageLength);
        }
        // Read while the posterior is written: must not be part of it.
        outside(image, image_len, &b.held())?;
        // SAFETY: the caller guarantees `image_len` readable bytes, disjoint from
        // the learner (checked).
        let bytes = unsafe { slice(image, image_len) }?;
        let (h, weights) = image::decode(bytes, &b.header())?;
        for (w, c) in b.logw.iter_mut().zip(weights.chunks_exact(4)) {
            *w = f32::from_bits(<[u8; 4]>::try_from(c).map_or(0, u32::from_le_bytes));
        }
        b.h.betas = h.betas;
        b.h.counts = h.counts;
        Ok(())
    })())
}

/// Reward error `|a - b|^2`.
#[no_mangle]
pub unsafe extern "C" fn bf_reward_mse(a: bf_reward, b: bf_reward, out: *mut f32) -> bf_status {
    status((|| {
        let (a, b) = (reward(&a)?, reward(&b)?);
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, betafit::metrics::reward_mse(a, b)) }
    })())
}
