//! Reward learning without calibration (MODEL.md §7c): a posterior over
//! reward hypotheses with each feedback type's beta marginalised exactly over
//! a grid, and each type's beta marginal.
//!
//! A `bf_marginal` (512 bytes) holds the world, the beta grid, the
//! observation counts and a tag; the hypotheses, the reward posterior's
//! log-weights, the per-type `N x B` tables of summed log-likelihoods
//! (`fit::MarginalLearner`) and the planning workspace live in a caller buffer
//! (`storage`) lent to it by `bf_marginal_init*`.
//!
//! Storage layout (from the first 16-byte boundary in the buffer, which is at
//! most 8 bytes in): `N` hypotheses (16 bytes each), `N` log-weights (4 bytes
//! each), `4 B N` table entries (4 bytes each: type-major, then grid point,
//! then hypothesis), and `3 S` lanes of workspace (96 bytes per cell).
//!
//! The log-weights are the reward posterior, recomputed from the tables after
//! every observation, so that `bf_marginal_summary` and
//! `bf_marginal_log_weights` only read them.

use super::calibration::{beta_bayes, bf_beta_bayes, check_quantile, BF_BETA_GRID_POINTS};
use super::learner::bf_summary;
use super::object::{query, Held, Lent};
use super::reward_learner::{self, Posterior, RewardLearner, Source};
use super::world::{bf_world, WorldRaw};
use super::{
    bf_features, bf_feedback, bf_status, bf_trajectory, check_beta, check_magnitude, check_ptr,
    feedback_type, out_array, outside, put, read, status, tag, write, FfiResult, Span,
    BF_MAX_HYPOTHESES,
};
use betafit::feedback::{FeedbackType, Observation};
use betafit::fit::{BetaGrid, BetaRange, MarginalLearner};
use betafit::math::Lanes;
use betafit::world::World;
use core::ffi::c_void;
use core::mem::size_of;
use glam::Vec4;

/// Words of a `bf_marginal`.
pub const BF_MARGINAL_WORDS: usize = 64;

/// Bytes of slack in a marginal learner's storage for aligning the hypotheses to 16.
pub const BF_MARGINAL_STORAGE_SLACK: usize = 8;
/// Storage bytes per hypothesis (a 4-vector and a log-weight).
pub const BF_MARGINAL_STORAGE_PER_HYPOTHESIS: usize = 20;
/// Storage bytes per hypothesis and grid point (one summed log-likelihood per
/// feedback type).
pub const BF_MARGINAL_STORAGE_PER_HYPOTHESIS_POINT: usize = 16;
/// Storage bytes per cell of the world (planning workspace).
pub const BF_MARGINAL_STORAGE_PER_CELL: usize = 96;
/// Largest number of points of a beta grid (`bf_beta_grid::points`).
pub const BF_MAX_BETA_GRID_POINTS: usize = 256;

/// Smallest beta of the default grid.
pub const BF_BETA_GRID_MIN: f32 = 0.001;
/// Largest beta of the default grid.
pub const BF_BETA_GRID_MAX: f32 = 1000.0;
/// Prior mean of `log beta` of the default grid (`log 1`).
pub const BF_BETA_GRID_PRIOR_MEAN: f32 = 0.0;
/// Prior standard deviation of `log beta` of the default grid.
pub const BF_BETA_GRID_PRIOR_SD: f32 = 2.0;

const _: () = {
    assert!(BF_MARGINAL_STORAGE_PER_HYPOTHESIS == size_of::<Vec4>() + size_of::<f32>());
    assert!(BF_MARGINAL_STORAGE_PER_HYPOTHESIS_POINT == FeedbackType::COUNT * size_of::<f32>());
    assert!(BF_MARGINAL_STORAGE_PER_CELL == 3 * size_of::<Lanes>());
    assert!(core::mem::align_of::<Vec4>() <= 16);
    assert!(core::mem::align_of::<Lanes>() <= 4);
    assert!(BF_BETA_GRID_POINTS <= BF_MAX_BETA_GRID_POINTS);
    // The default grid is defined once, in the core (`fit::BETA_*`); the
    // header needs literals, so these are checked equal bit for bit.
    assert!(BF_BETA_GRID_MIN.to_bits() == betafit::fit::BETA_MIN.to_bits());
    assert!(BF_BETA_GRID_MAX.to_bits() == betafit::fit::BETA_MAX.to_bits());
    assert!(BF_BETA_GRID_PRIOR_MEAN.to_bits() == betafit::fit::BETA_PRIOR_MEAN.to_bits());
    assert!(BF_BETA_GRID_PRIOR_SD.to_bits() == betafit::fit::BETA_PRIOR_SD.to_bits());
    assert!(BF_BETA_GRID_POINTS == betafit::fit::BETA_GRID_POINTS);
};

/// A beta grid (MODEL.md §7b, §7c): `points` log-spaced betas over
/// `[beta_min, beta_max]` with a normal prior on `log beta`.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct bf_beta_grid {
    /// Smallest beta, in `[BF_BETA_MIN, beta_max)`.
    pub beta_min: f32,
    /// Largest beta, at most `BF_BETA_MAX`.
    pub beta_max: f32,
    /// Number of grid points, 2..=`BF_MAX_BETA_GRID_POINTS`.
    pub points: u32,
    /// Prior mean of `log beta`.
    pub prior_mean: f32,
    /// Prior standard deviation of `log beta` (> 0).
    pub prior_sd: f32,
}

impl bf_beta_grid {
    /// The default grid: `BF_BETA_GRID_POINTS` points over
    /// `[BF_BETA_GRID_MIN, BF_BETA_GRID_MAX]`, prior mean 0, sd 2.
    ///
    /// cbindgen:ignore
    pub const DEFAULT: bf_beta_grid = bf_beta_grid {
        beta_min: BF_BETA_GRID_MIN,
        beta_max: BF_BETA_GRID_MAX,
        points: BF_BETA_GRID_POINTS as u32,
        prior_mean: BF_BETA_GRID_PRIOR_MEAN,
        prior_sd: BF_BETA_GRID_PRIOR_SD,
    };
}

/// The core grid of a C grid, checked against the ABI's bounds.
fn grid_of(g: &bf_beta_grid) -> FfiResult<BetaGrid> {
    let range = BetaRange::new(g.beta_min, g.beta_max)?;
    // Within [BF_BETA_MIN, BF_BETA_MAX] every likelihood stays finite.
    check_beta(g.beta_min)?;
    check_beta(g.beta_max)?;
    let points = g.points as usize;
    if points > BF_MAX_BETA_GRID_POINTS {
        return Err(bf_status::Capacity);
    }
    check_magnitude(g.prior_mean)?;
    check_magnitude(g.prior_sd)?;
    Ok(BetaGrid::new(range, points, g.prior_mean, g.prior_sd)?)
}

/// A marginal learner, in caller memory. Like a `bf_learner`, do not copy it:
/// it remembers its own address and refuses to work (`BF_STATUS_MOVED`) at
/// another. A zeroed one is "not initialised". Not thread-safe.
#[allow(non_camel_case_types)]
#[repr(C)]
pub struct bf_marginal {
    _opaque: [u64; BF_MARGINAL_WORDS],
}

/// The Rust side of a `bf_marginal`. Plain data: every bit pattern is a
/// value, and every call re-validates it.
#[repr(C)]
struct MarginalHandle {
    lent: Lent,
    n: u32,
    _pad: u32,
    grid: bf_beta_grid,
    counts: [u32; 4],
    world: WorldRaw,
}

const _: () = {
    use core::mem::align_of;
    assert!(size_of::<MarginalHandle>() <= size_of::<bf_marginal>());
    assert!(align_of::<MarginalHandle>() <= align_of::<bf_marginal>());
};

/// Storage bytes for `n` hypotheses, `points` grid points and `cells` cells.
const fn storage_bytes(n: usize, points: usize, cells: usize) -> usize {
    BF_MARGINAL_STORAGE_SLACK
        + BF_MARGINAL_STORAGE_PER_HYPOTHESIS * n
        + BF_MARGINAL_STORAGE_PER_HYPOTHESIS_POINT * n * points
        + BF_MARGINAL_STORAGE_PER_CELL * cells
}

/// The regions of a marginal learner's storage.
struct Regions<'a> {
    thetas: &'a mut [Vec4],
    logw: &'a mut [f32],
    tables: &'a mut [f32],
    ws: &'a mut [Lanes],
}

/// Split a storage buffer into its regions.
///
/// # Safety
/// `storage` is valid for `len` bytes, 8-aligned, used by nothing else during
/// the call, and `len >= storage_bytes(n, points, cells)` with `n <= 4096`,
/// `points <= 256`, `cells <= 256` (so that no size below overflows).
unsafe fn regions<'a>(
    storage: *mut u8,
    len: usize,
    n: usize,
    points: usize,
    cells: usize,
) -> Regions<'a> {
    debug_assert!(len >= storage_bytes(n, points, cells));
    let pad = storage.align_offset(16).min(BF_MARGINAL_STORAGE_SLACK);
    let entries = FeedbackType::COUNT * points * n;
    // SAFETY: `pad <= 8 = SLACK` and `pad + 20 n + 16 B n + 96 S <= len`:
    // every region below is inside the buffer, the regions are disjoint, and
    // each starts aligned for its type (16 for Vec4; the rest at multiples of 4).
    unsafe {
        let base = storage.add(pad);
        let thetas = core::slice::from_raw_parts_mut(base.cast::<Vec4>(), n);
        let logw = core::slice::from_raw_parts_mut(base.add(16 * n).cast::<f32>(), n);
        let tables = core::slice::from_raw_parts_mut(base.add(20 * n).cast::<f32>(), entries);
        let ws = core::slice::from_raw_parts_mut(
            base.add(20 * n + 4 * entries).cast::<Lanes>(),
            3 * cells,
        );
        Regions {
            thetas,
            logw,
            tables,
            ws,
        }
    }
}

/// A validated marginal learner: its handle, world, grid and storage regions.
pub(crate) struct Bound<'a> {
    h: &'a mut MarginalHandle,
    world: World,
    grid: BetaGrid,
    thetas: &'a [Vec4],
    logw: &'a mut [f32],
    tables: &'a mut [f32],
    ws: &'a mut [Lanes],
}

/// Validate a marginal learner pointer and everything it holds.
///
/// # Safety
/// `m` is NULL or points to a live `bf_marginal`, initialised or zeroed, that
/// nothing else accesses during the call; if initialised, its storage is
/// still lent to it.
unsafe fn bind<'a>(m: *mut bf_marginal) -> FfiResult<Bound<'a>> {
    // SAFETY: forwarded; the tag is read alone, before the whole handle.
    unsafe { super::check_tag(m, tag::MARGINAL) }?;
    // SAFETY: forwarded; `MarginalHandle` is plain data that fits (asserted).
    let h = unsafe { write(m.cast::<MarginalHandle>()) }?;
    h.lent.check(tag::MARGINAL, m)?;
    let world = h.world.stored()?;
    let grid = grid_of(&h.grid).map_err(|_| bf_status::StorageCorrupt)?;
    let n = h.n as usize;
    if n == 0 || n > BF_MAX_HYPOTHESES {
        return Err(bf_status::StorageCorrupt);
    }
    let storage = h
        .lent
        .storage(storage_bytes(n, grid.len(), world.cells()))?;
    // SAFETY: the storage was checked at init (valid, 8-aligned, long enough,
    // not overlapping the object) and is lent to it; non-null, alignment and
    // length are re-checked by `Lent::storage` for the validated `n`, grid
    // and world.
    let r = unsafe { regions(storage, h.lent.storage_size, n, grid.len(), world.cells()) };
    super::stored_theta_max(r.thetas)?;
    let finite = |x: &f32| !x.is_nan() && *x != f32::INFINITY;
    if !r.logw.iter().all(finite) || !r.tables.iter().all(finite) {
        return Err(bf_status::StorageCorrupt);
    }
    Ok(Bound {
        h,
        world,
        grid,
        thetas: r.thetas,
        logw: r.logw,
        tables: r.tables,
        ws: r.ws,
    })
}

/// Bind a marginal learner that the call only reads.
///
/// # Safety
/// As [`bind`]; the object and its storage are not modified.
unsafe fn bind_ref<'a>(m: *const bf_marginal) -> FfiResult<Bound<'a>> {
    // SAFETY: the read-only entry points that call this never write.
    unsafe { bind(m.cast_mut()) }
}

/// Which types have data, from the observation counts.
fn observed(counts: &[u32; 4]) -> [bool; FeedbackType::COUNT] {
    counts.map(|c| c > 0)
}

impl Held for Bound<'_> {
    fn held(&self) -> [Span; 2] {
        self.h.lent.held::<bf_marginal>()
    }
}

impl Bound<'_> {
    /// The core learner over the stored tables.
    fn learner(&mut self) -> FfiResult<MarginalLearner<'_>> {
        Ok(MarginalLearner::resume(
            self.thetas,
            self.grid,
            self.tables,
            observed(&self.h.counts),
        )?)
    }

    /// Apply an observation completely or not at all: the core validates the
    /// whole observation and the overflow bounds at both grid ends before it
    /// adds anything; then the reward posterior is recomputed.
    fn observe(&mut self, obs: &Observation<'_>) -> FfiResult<()> {
        let k = obs.kind().index();
        let observed = observed(&self.h.counts);
        let mut learner = MarginalLearner::resume(self.thetas, self.grid, self.tables, observed)?;
        learner.update(&self.world, obs, self.ws)?;
        learner.reward_posterior(self.logw)?;
        if let Some(c) = self.h.counts.get_mut(k) {
            *c = c.saturating_add(1);
        }
        Ok(())
    }

    /// One type's normalised beta marginal into `buf[..B]`.
    fn beta_marginal<'b>(
        &mut self,
        kind: FeedbackType,
        buf: &'b mut [f32; BF_MAX_BETA_GRID_POINTS],
    ) -> FfiResult<betafit::fit::BetaPosterior<'b>> {
        let points = self.grid.len();
        let logp = buf.get_mut(..points).ok_or(bf_status::Capacity)?;
        Ok(self.learner()?.beta_posterior(kind, logp)?)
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
        let mut learner = MarginalLearner::resume(self.thetas, self.grid, self.tables, [false; 4])?;
        learner.reset();
        learner.reward_posterior(self.logw)?;
        self.h.counts = [0; 4];
        Ok(())
    }
}

impl RewardLearner for bf_marginal {
    type Bound<'a> = Bound<'a>;
    /// The beta grid's points.
    type Shape = usize;
    type Config = bf_beta_grid;

    unsafe fn bind<'a>(p: *mut Self) -> FfiResult<Bound<'a>> {
        // SAFETY: forwarded.
        unsafe { bind(p) }
    }

    fn check_shape(points: usize) -> FfiResult<()> {
        if points < 2 {
            return Err(bf_status::BetaGridPoints);
        }
        if points > BF_MAX_BETA_GRID_POINTS {
            return Err(bf_status::Capacity);
        }
        Ok(())
    }

    fn storage_bytes(n: usize, cells: usize, points: usize) -> usize {
        storage_bytes(n, points, cells)
    }

    fn configure(grid: &bf_beta_grid) -> FfiResult<usize> {
        Ok(grid_of(grid)?.len())
    }

    unsafe fn fill(
        m: *mut Self,
        world: &World,
        n: usize,
        source: &Source<'_>,
        grid: &bf_beta_grid,
        storage: *mut u8,
        storage_size: usize,
    ) -> FfiResult<()> {
        let g = grid_of(grid)?;
        // SAFETY: `storage` is non-null, 8-aligned, `storage_bytes(n, B, S) <=
        // storage_size` bytes (checked by the init), lent to the object by
        // the caller, disjoint from the object and from the given hypotheses;
        // n, B and S are within bounds.
        let r = unsafe { regions(storage, storage_size, n, g.len(), world.cells()) };
        source.fill(r.thetas);
        // Cannot fail: hypotheses, grid and table length were validated.
        let learner = MarginalLearner::new(r.thetas, g, r.tables)?;
        learner.reward_posterior(r.logw)?;
        // SAFETY: `m` checked non-null and aligned; the caller guarantees it
        // is writable memory of a `bf_marginal`.
        let h = unsafe { write(m.cast::<MarginalHandle>()) }?;
        *h = MarginalHandle {
            lent: Lent::new(tag::MARGINAL, m, storage, storage_size),
            n: n as u32,
            _pad: 0,
            grid: *grid,
            counts: [0; 4],
            world: WorldRaw::from_world(world),
        };
        Ok(())
    }
}

/// Bytes of storage a marginal learner with `n_hypotheses` hypotheses and a
/// grid of `grid_points` points needs on `world` (also
/// `BF_MARGINAL_STORAGE_BYTES(n, points, cells)`, a constant expression).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_storage_size(
    world: *const bf_world,
    n_hypotheses: usize,
    grid_points: usize,
    out_bytes: *mut usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe {
        reward_learner::storage_size::<bf_marginal>(world, n_hypotheses, grid_points, out_bytes)
    }
}

/// Initialise a marginal learner on a copy of `world` with the
/// `n_hypotheses`-point super-Fibonacci hypothesis space, a uniform prior and
/// the default beta grid (`BF_BETA_GRID_POINTS` points over
/// `[BF_BETA_GRID_MIN, BF_BETA_GRID_MAX]`, normal prior on `log beta` with
/// mean 0 and sd 2), for every feedback type. `storage` (8-aligned,
/// `storage_size` bytes, at least `bf_marginal_storage_size`) is lent to it
/// until it is initialised again or abandoned, as a learner's is.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_init(
    m: *mut bf_marginal,
    world: *const bf_world,
    n_hypotheses: usize,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    let grid = &bf_beta_grid::DEFAULT;
    // SAFETY: forwarded contract.
    unsafe { reward_learner::init_fibonacci(m, world, n_hypotheses, grid, storage, storage_size) }
}

/// As `bf_marginal_init`, with the hypotheses given as `hypotheses_len / 4`
/// rewards of 4 floats each (copied into the storage).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_init_hypotheses(
    m: *mut bf_marginal,
    world: *const bf_world,
    hypotheses: *const f32,
    hypotheses_len: usize,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    let grid = &bf_beta_grid::DEFAULT;
    // SAFETY: forwarded contract.
    unsafe {
        reward_learner::init_given(
            m,
            world,
            hypotheses,
            hypotheses_len,
            grid,
            storage,
            storage_size,
        )
    }
}

/// As `bf_marginal_init_hypotheses`, on the caller's beta grid (bounds within
/// `[BF_BETA_MIN, BF_BETA_MAX]`, 2..=`BF_MAX_BETA_GRID_POINTS` points, prior
/// sd > 0). For super-Fibonacci hypotheses, fill them with
/// `bf_hypotheses_fibonacci`.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_init_custom(
    m: *mut bf_marginal,
    world: *const bf_world,
    hypotheses: *const f32,
    hypotheses_len: usize,
    grid: *const bf_beta_grid,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    // SAFETY: the caller guarantees `grid`; it is copied before any write.
    let g = match unsafe { read(grid) } {
        Ok(g) => *g,
        Err(s) => return s,
    };
    // SAFETY: forwarded contract.
    unsafe {
        reward_learner::init_given(
            m,
            world,
            hypotheses,
            hypotheses_len,
            &g,
            storage,
            storage_size,
        )
    }
}

/// The beta grid of a marginal learner.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_grid(
    m: *const bf_marginal,
    out: *mut bf_beta_grid,
) -> bf_status {
    // SAFETY: the caller guarantees `m` and `out`.
    status(unsafe { query(bind_ref(m), out, |b| Ok(b.h.grid)) })
}

/// The grid's betas `beta_0 < ... < beta_{B-1}` into `out[..B]` (`out_len >= B`).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_grid_betas(
    m: *const bf_marginal,
    out: *mut f32,
    out_len: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `m`.
        let b = unsafe { bind_ref(m) }?;
        // SAFETY: the caller guarantees `out_len` writable floats.
        let out = unsafe { out_array(out, out_len, b.grid.len(), &b.held()) }?;
        for (i, o) in out.iter_mut().enumerate() {
            *o = b.grid.beta(i);
        }
        Ok(())
    })())
}

/// The number of hypotheses.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_hypothesis_count(
    m: *const bf_marginal,
    out: *mut usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::hypothesis_count(m, out) }
}

/// How many observations of one type the marginal learner has taken.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_observation_count(
    m: *const bf_marginal,
    feedback: bf_feedback,
    out: *mut u32,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observation_count(m, feedback, out) }
}

/// Observe one demonstration. Costs `B` planning passes (one per grid beta).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_observe_demonstration(
    m: *mut bf_marginal,
    demonstration: *const bf_trajectory,
) -> bf_status {
    // SAFETY: forwarded contract; one trajectory is an array of one.
    unsafe { reward_learner::observe_demonstrations(m, demonstration, 1) }
}

/// Observe up to `BF_MAX_DEMONSTRATIONS` demonstrations at once (one planning
/// pass per grid beta serves them all). One observation: all or nothing.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_observe_demonstrations(
    m: *mut bf_marginal,
    demonstrations: *const bf_trajectory,
    n_demonstrations: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_demonstrations(m, demonstrations, n_demonstrations) }
}

/// Observe a comparison of trajectories `a` and `b`: `preferred` is
/// `BF_PREFER_A` or `BF_PREFER_B`.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_observe_comparison(
    m: *mut bf_marginal,
    a: *const bf_trajectory,
    b: *const bf_trajectory,
    preferred: u32,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_comparison(m, a, b, preferred) }
}

/// Observe an e-stop: the person stopped the robot's `trajectory` after
/// `stop` transitions (`0..=L`; `L` means it was not stopped).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_observe_estop(
    m: *mut bf_marginal,
    trajectory: *const bf_trajectory,
    stop: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_estop(m, trajectory, stop) }
}

/// Observe a general choice: option `chosen` of `n_options` (1..=`BF_MAX_OPTIONS`),
/// each given by its features.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_observe_choice(
    m: *mut bf_marginal,
    options: *const bf_features,
    n_options: usize,
    chosen: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::observe_choice(m, options, n_options, chosen) }
}

/// Mean, MAP and entropy of the reward posterior with every type's beta
/// marginalised.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_summary(
    m: *const bf_marginal,
    out: *mut bf_summary,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::summary(m, out) }
}

/// Copy the reward posterior's normalised log-weights into `out[..N]`
/// (`out_len >= N`).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_log_weights(
    m: *const bf_marginal,
    out: *mut f32,
    out_len: usize,
) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::log_weights(m, out, out_len) }
}

/// The beta marginal of one feedback type (`BF_FEEDBACK_*`): median, 5 % /
/// 95 % quantiles and the `q` quantile (`q` in [0, 1]), with MODEL.md §7b's
/// quantile rule. With no data of that type it is the grid's prior.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_beta(
    m: *const bf_marginal,
    feedback: bf_feedback,
    q: f32,
    out: *mut bf_beta_bayes,
) -> bf_status {
    status((|| {
        let kind = feedback_type(feedback)?;
        check_quantile(q)?;
        check_ptr(out)?;
        // SAFETY: the caller guarantees `m`.
        let mut b = unsafe { bind_ref(m) }?;
        outside(out, 1, &b.held())?;
        let mut buf = [0.0f32; BF_MAX_BETA_GRID_POINTS];
        let value = beta_bayes(&b.beta_marginal(kind, &mut buf)?, q)?;
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, value) }
    })())
}

/// The normalised log-probabilities of one type's beta marginal over the
/// grid points (`bf_marginal_grid_betas`) into `out[..B]` (`out_len >= B`).
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_beta_log_probs(
    m: *const bf_marginal,
    feedback: bf_feedback,
    out: *mut f32,
    out_len: usize,
) -> bf_status {
    status((|| {
        let kind = feedback_type(feedback)?;
        // SAFETY: the caller guarantees `m`.
        let mut b = unsafe { bind_ref(m) }?;
        // SAFETY: the caller guarantees `out_len` writable floats.
        let out = unsafe { out_array(out, out_len, b.grid.len(), &b.held()) }?;
        let mut buf = [0.0f32; BF_MAX_BETA_GRID_POINTS];
        let p = b.beta_marginal(kind, &mut buf)?;
        // zip, not copy_from_slice: the lengths agree, and no length assert remains.
        for (o, l) in out.iter_mut().zip(p.log_probs()) {
            *o = *l;
        }
        Ok(())
    })())
}

/// Forget every observation: the uniform prior over the hypotheses again.
#[no_mangle]
pub unsafe extern "C" fn bf_marginal_reset(m: *mut bf_marginal) -> bf_status {
    // SAFETY: forwarded contract.
    unsafe { reward_learner::reset(m) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_abi_default_grid_is_the_core_default_grid() {
        assert_eq!(grid_of(&bf_beta_grid::DEFAULT), Ok(BetaGrid::DEFAULT));
    }
}
