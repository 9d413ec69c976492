//! Calibration sets and beta fitting (MODEL.md §7a, §7b).
//!
//! A `bf_calibration` (384 bytes) holds a copy of the world, the feedback
//! type of its records, their count and a tag; the records (each an answer
//! and the known reward `theta'` the person was asked to optimise) and the
//! planning workspace of the fit live in a caller buffer (`storage`) lent to
//! it by `bf_calibration_init`.
//!
//! Storage layout (from the first 16-byte boundary, at most 8 bytes in):
//! `capacity` records of `BF_CALIBRATION_STORAGE_PER_RECORD` bytes, then
//! `3 S` lanes of workspace (`BF_CALIBRATION_STORAGE_PER_CELL` bytes per cell).
//! The records are written only by the library and only after they were
//! validated against the world, as plain bytes (`record.rs`) that every call
//! that reads them re-validates, as a learner's bind re-validates its
//! storage: bytes changed outside the library give `BF_STATUS_STORAGE_CORRUPT`.

use super::object::{self, query, Held, Lent};
use super::record::{self, Record, RECORD_BYTES};
use super::world::{bf_world, world_of, WorldRaw};
use super::{
    bf_features, bf_feedback, bf_reward, bf_status, bf_trajectory, check_ptr, features, outside,
    put, put_outside, read, reward, slice, span, status, tag, trajectory, write, FfiResult, Span,
};
use betafit::feedback::FeedbackType;
use betafit::fit::{
    self, BetaGrid, BetaPosterior, BetaRange, Bound, CalibrationAnswer, CalibrationObservation,
};
use betafit::math::Lanes;
use betafit::world::{Features, World};
use core::ffi::c_void;
use core::mem::{align_of, size_of};

/// Words of a `bf_calibration`.
pub const BF_CALIBRATION_WORDS: usize = 48;
/// Bytes of slack in a calibration's storage for aligning the records to 16.
pub const BF_CALIBRATION_STORAGE_SLACK: usize = 8;
/// Storage bytes per record of capacity.
pub const BF_CALIBRATION_STORAGE_PER_RECORD: usize = 416;
/// Storage bytes per cell of the world (planning workspace of the fit).
pub const BF_CALIBRATION_STORAGE_PER_CELL: usize = 96;
/// Largest capacity of a calibration set.
pub const BF_MAX_CALIBRATION: usize = 4096;
/// Largest number of options of a calibration choice.
pub const BF_MAX_CALIBRATION_OPTIONS: usize = 8;
/// Points of the beta grid of `bf_calibration_fit_bayes` (MODEL.md §7b: 61
/// log-spaced points over `[0.001, 1000]`, normal prior on `log beta` with
/// mean 0 and standard deviation 2).
pub const BF_BETA_GRID_POINTS: usize = 61;

/// The estimate is inside the range.
pub const BF_BOUND_NONE: u32 = 0;
/// The estimate is `beta_min` (0.001): the answers look random.
pub const BF_BOUND_LOWER: u32 = 1;
/// The estimate is `beta_max` (1000): every answer was (near) optimal and the
/// maximum-likelihood estimate does not exist; prefer `bf_calibration_fit_bayes`.
pub const BF_BOUND_UPPER: u32 = 2;

/// No record yet: the set takes the type of its first record.
const NO_KIND: u32 = u32::MAX;

const _: () = {
    assert!(size_of::<CalibrationObservation>() <= BF_CALIBRATION_STORAGE_PER_RECORD);
    assert!(BF_CALIBRATION_STORAGE_PER_RECORD.is_multiple_of(16));
    assert!(align_of::<CalibrationObservation>() <= 16);
    assert!(BF_CALIBRATION_STORAGE_PER_CELL == 3 * size_of::<Lanes>());
    assert!(BF_MAX_CALIBRATION_OPTIONS == fit::MAX_CALIBRATION_OPTIONS);
};

/// A calibration set of one feedback type, in caller memory. Do not copy it
/// (calls on a copy return `BF_STATUS_MOVED`); its storage is lent to it as a
/// learner's is. A zeroed calibration is "not initialised".
#[allow(non_camel_case_types)]
#[repr(C)]
pub struct bf_calibration {
    _opaque: [u64; BF_CALIBRATION_WORDS],
}

/// The Rust side of a `bf_calibration`.
#[repr(C)]
struct CalibrationHandle {
    lent: Lent,
    capacity: u32,
    count: u32,
    kind: u32,
    _pad: u32,
    world: WorldRaw,
}

const _: () = {
    assert!(size_of::<CalibrationHandle>() <= size_of::<bf_calibration>());
    assert!(align_of::<CalibrationHandle>() <= align_of::<bf_calibration>());
};

/// Storage bytes for `capacity` records on a world of `cells` cells.
const fn storage_bytes(capacity: usize, cells: usize) -> usize {
    BF_CALIBRATION_STORAGE_SLACK
        + BF_CALIBRATION_STORAGE_PER_RECORD * capacity
        + BF_CALIBRATION_STORAGE_PER_CELL * cells
}

/// A validated calibration: handle, world, the records' base and the workspace.
pub(crate) struct Bound_<'a> {
    h: &'a mut CalibrationHandle,
    world: World,
    /// The first record slot (16-aligned, inside the lent storage).
    records: *mut u8,
    ws: &'a mut [Lanes],
}

/// Validate a calibration pointer and what it holds.
///
/// # Safety
/// `cal` is NULL or points to a live `bf_calibration`, initialised or zeroed,
/// that nothing else accesses during the call; if initialised, its storage is
/// still lent to it.
unsafe fn bind<'a>(cal: *mut bf_calibration) -> FfiResult<Bound_<'a>> {
    // SAFETY: forwarded; the tag is read alone, before the whole handle.
    unsafe { super::check_tag(cal, tag::CALIBRATION) }?;
    // SAFETY: forwarded; `CalibrationHandle` is plain data that fits (asserted).
    let h = unsafe { write(cal.cast::<CalibrationHandle>()) }?;
    h.lent.check(tag::CALIBRATION, cal)?;
    let world = h.world.stored()?;
    let capacity = h.capacity as usize;
    let kind_ok = (h.count == 0 && h.kind == NO_KIND) || super::feedback_type(h.kind).is_ok();
    if capacity == 0 || capacity > BF_MAX_CALIBRATION || h.count > h.capacity || !kind_ok {
        return Err(bf_status::StorageCorrupt);
    }
    let storage = h.lent.storage(storage_bytes(capacity, world.cells()))?;
    let pad = storage.align_offset(16).min(BF_CALIBRATION_STORAGE_SLACK);
    // SAFETY: the storage was checked at init (valid, 8-aligned, long enough,
    // disjoint from the handle) and is lent to this calibration; non-null,
    // alignment and length are re-checked by `Lent::storage`, so `pad +
    // capacity records + 3 S lanes` is inside it, the records start 16-aligned
    // and the workspace 4-aligned (416 c is a multiple of 16).
    let (records, ws) = unsafe {
        let base = storage.add(pad);
        let ws = base.add(BF_CALIBRATION_STORAGE_PER_RECORD * capacity);
        (
            base,
            core::slice::from_raw_parts_mut(ws.cast::<Lanes>(), 3 * world.cells()),
        )
    };
    Ok(Bound_ {
        h,
        world,
        records,
        ws,
    })
}

impl Held for Bound_<'_> {
    fn held(&self) -> [Span; 2] {
        self.h.lent.held::<bf_calibration>()
    }
}

impl Bound_<'_> {
    /// Record slot `i` (`i < capacity`): `RECORD_BYTES` bytes of the lent storage.
    fn slot(&self, i: usize) -> *mut Record {
        debug_assert!(i < self.h.capacity as usize);
        // SAFETY: `i < capacity` (callers), so the slot is inside the records
        // region of the lent storage (checked by `bind`).
        unsafe { self.records.add(RECORD_BYTES * i).cast::<Record>() }
    }

    /// Run `f` on the world, the records added so far as the core's type,
    /// and the workspace. Each record is decoded and re-validated as it is
    /// turned into a `CalibrationObservation` in place; when one was changed
    /// outside the library, those already turned are written back and the
    /// call is `StorageCorrupt` with the storage as it was. After `f`, every
    /// record is written back as the same bytes, whatever `f` returned.
    fn with_set<R>(
        &mut self,
        f: impl FnOnce(&World, &[CalibrationObservation], &mut [Lanes]) -> FfiResult<R>,
    ) -> FfiResult<R> {
        let n = self.h.count as usize;
        if n == 0 {
            return f(&self.world, &[], self.ws);
        }
        let kind = super::feedback_type(self.h.kind).map_err(|_| bf_status::StorageCorrupt)?;
        // Typed record `i` takes bytes `[i s, (i + 1) s)` with `s <= RECORD_BYTES`
        // (asserted): in increasing `i` it overwrites only slots `<= i`, whose
        // records were read before, and in decreasing `i` the way back
        // overwrites only typed records already read back.
        let typed = self.records.cast::<CalibrationObservation>();
        for i in 0..n {
            // SAFETY: slot `i < count <= capacity` was written by `add` with a
            // whole `Record` (plain bytes: any value is one) and is read before
            // typed record `i` (16-aligned: the records region is, and `s` is a
            // multiple of the type's alignment) is written over it; nothing
            // else accesses the storage during the call.
            let decoded = record::decode(&unsafe { self.slot(i).read() }, &self.world, kind);
            match decoded {
                // SAFETY: as above.
                Some(o) => unsafe { typed.add(i).write(o) },
                None => {
                    self.write_back(i);
                    return Err(bf_status::StorageCorrupt);
                }
            }
        }
        // SAFETY: typed records `0..n` were all written just above, and are
        // not written while `set` lives.
        let set = unsafe { core::slice::from_raw_parts(typed, n) };
        let result = f(&self.world, set, self.ws);
        self.write_back(n);
        result
    }

    /// Write typed records `0..n` back as their records, last first.
    fn write_back(&mut self, n: usize) {
        let typed = self.records.cast::<CalibrationObservation>();
        for i in (0..n).rev() {
            // SAFETY: typed record `i < n` was written by `with_set`; it is
            // read before record `i` is written back over it (and over typed
            // records `> i`, already read back).
            unsafe {
                let o = typed.add(i).read();
                self.slot(i).write(record::encode(&o));
            }
        }
    }

    /// Add one record completely or not at all.
    fn add(&mut self, theta: &bf_reward, answer: CalibrationAnswer) -> FfiResult<()> {
        let reward = reward(theta)?;
        let kind = answer.kind().index() as u32;
        if self.h.count != 0 && self.h.kind != kind {
            return Err(bf_status::MixedFeedback);
        }
        record::check(&answer, &self.world)?;
        if self.h.count >= self.h.capacity {
            return Err(bf_status::Capacity);
        }
        let rec = record::encode(&CalibrationObservation { reward, answer });
        // SAFETY: `count < capacity` (checked): the slot is inside the records
        // region of the lent storage and not borrowed elsewhere.
        unsafe { self.slot(self.h.count as usize).write(rec) };
        self.h.count += 1;
        self.h.kind = kind;
        Ok(())
    }
}

/// Bytes of storage a calibration set of `capacity` records needs on `world`
/// (also `BF_CALIBRATION_STORAGE_BYTES(capacity, cells)`).
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_storage_size(
    world: *const bf_world,
    capacity: usize,
    out_bytes: *mut usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `world`.
        let w = unsafe { world_of(world) }?;
        if capacity == 0 || capacity > BF_MAX_CALIBRATION {
            return Err(bf_status::Capacity);
        }
        let bytes = storage_bytes(capacity, w.cells());
        // SAFETY: the caller guarantees `out_bytes`.
        unsafe { put_outside(out_bytes, &[span(world, 1)], bytes) }
    })())
}

/// Initialise an empty calibration set of up to `capacity` records
/// (1..=`BF_MAX_CALIBRATION`) on a copy of `world`. `storage` (8-aligned,
/// `storage_size` bytes, at least `bf_calibration_storage_size`) is lent to it
/// until it is initialised again or abandoned.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_init(
    cal: *mut bf_calibration,
    world: *const bf_world,
    capacity: usize,
    storage: *mut c_void,
    storage_size: usize,
) -> bf_status {
    status((|| {
        check_ptr(cal)?;
        // SAFETY: the caller guarantees `world`.
        let w = unsafe { world_of(world) }?;
        if capacity == 0 || capacity > BF_MAX_CALIBRATION {
            return Err(bf_status::Capacity);
        }
        let held = object::lend(
            cal,
            storage,
            storage_size,
            storage_bytes(capacity, w.cells()),
        )?;
        // The world must survive the writes below.
        outside(world, 1, &held)?;
        // SAFETY: checked non-null and aligned; the caller guarantees writable
        // `bf_calibration` memory.
        let h = unsafe { write(cal.cast::<CalibrationHandle>()) }?;
        *h = CalibrationHandle {
            lent: Lent::new(tag::CALIBRATION, cal, storage.cast::<u8>(), storage_size),
            capacity: capacity as u32,
            count: 0,
            kind: NO_KIND,
            _pad: 0,
            world: WorldRaw::from_world(&w),
        };
        Ok(())
    })())
}

/// Remove every record (the set may then take another feedback type).
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_clear(cal: *mut bf_calibration) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `cal`.
        let b = unsafe { bind(cal) }?;
        b.h.count = 0;
        b.h.kind = NO_KIND;
        Ok(())
    })())
}

/// The number of records.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_count(
    cal: *const bf_calibration,
    out: *mut usize,
) -> bf_status {
    // SAFETY: the caller guarantees `cal` (nothing is written through it) and `out`.
    status(unsafe { query(bind(cal.cast_mut()), out, |b| Ok(b.h.count as usize)) })
}

/// Add a demonstration given while optimising the known reward `theta`.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_add_demonstration(
    cal: *mut bf_calibration,
    theta: bf_reward,
    demonstration: *const bf_trajectory,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees the trajectory and its arrays.
        let t = unsafe { trajectory(read(demonstration)?) }?;
        // SAFETY: the caller guarantees `cal`.
        let mut b = unsafe { bind(cal) }?;
        b.add(&theta, CalibrationAnswer::Demonstration(t))
    })())
}

/// Add a comparison of `a` and `b` (`preferred`: `BF_PREFER_A` or
/// `BF_PREFER_B`) made under the known reward `theta`.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_add_comparison(
    cal: *mut bf_calibration,
    theta: bf_reward,
    a: *const bf_trajectory,
    b: *const bf_trajectory,
    preferred: u32,
) -> bf_status {
    status((|| {
        let preferred = super::preference(preferred)?;
        // SAFETY: the caller guarantees both trajectories and their arrays.
        let (ta, tb) = unsafe { (trajectory(read(a)?)?, trajectory(read(b)?)?) };
        // SAFETY: the caller guarantees `cal`.
        let mut c = unsafe { bind(cal) }?;
        c.add(
            &theta,
            CalibrationAnswer::Comparison {
                a: ta,
                b: tb,
                preferred,
            },
        )
    })())
}

/// Add an e-stop after `stop` transitions (`0..=L`; `L`: not stopped) of the
/// robot's `trajectory`, judged under the known reward `theta`.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_add_estop(
    cal: *mut bf_calibration,
    theta: bf_reward,
    trajectory: *const bf_trajectory,
    stop: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees the trajectory and its arrays.
        let traj = unsafe { super::trajectory(read(trajectory)?) }?;
        // SAFETY: the caller guarantees `cal`.
        let mut b = unsafe { bind(cal) }?;
        b.add(&theta, CalibrationAnswer::EStop { traj, stop })
    })())
}

/// Add a general choice of option `chosen` among `n_options`
/// (1..=`BF_MAX_CALIBRATION_OPTIONS`) under the known reward `theta`.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_add_choice(
    cal: *mut bf_calibration,
    theta: bf_reward,
    options: *const bf_features,
    n_options: usize,
    chosen: usize,
) -> bf_status {
    status((|| {
        if n_options == 0 || n_options > BF_MAX_CALIBRATION_OPTIONS {
            return Err(bf_status::OptionCount);
        }
        // SAFETY: the caller guarantees `n_options` options.
        let given = unsafe { slice(options, n_options) }?;
        let mut opts = [Features::ZERO; BF_MAX_CALIBRATION_OPTIONS];
        for (o, g) in opts.iter_mut().zip(given) {
            *o = features(g)?;
        }
        let answer = CalibrationAnswer::choice(opts.get(..given.len()).unwrap_or(&[]), chosen)?;
        // SAFETY: the caller guarantees `cal`.
        let mut b = unsafe { bind(cal) }?;
        b.add(&theta, answer)
    })())
}

/// The maximum-likelihood beta of a calibration set.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_beta_mle {
    /// The estimate.
    pub beta: f32,
    /// The log-likelihood of the set at the estimate.
    pub log_likelihood: f32,
    /// `BF_BOUND_NONE`, or the bound of `[0.001, 1000]` the estimate sits at.
    pub bound: u32,
}

/// Maximum-likelihood beta (MODEL.md §7a) over `[0.001, 1000]`: a 61-point
/// scan, golden-section refinement and the bound rule. Uses the set's
/// workspace (scratch); the records are unchanged.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_fit_mle(
    cal: *mut bf_calibration,
    out: *mut bf_beta_mle,
) -> bf_status {
    status((|| {
        check_ptr(out)?;
        // SAFETY: the caller guarantees `cal`.
        let mut b = unsafe { bind(cal) }?;
        outside(out, 1, &b.held())?;
        let f =
            b.with_set(|world, set, ws| Ok(fit::fit_mle(world, set, BetaRange::DEFAULT, ws)?))?;
        let value = bf_beta_mle {
            beta: f.beta,
            log_likelihood: f.log_likelihood,
            bound: match f.bound {
                None => BF_BOUND_NONE,
                Some(Bound::Lower) => BF_BOUND_LOWER,
                Some(Bound::Upper) => BF_BOUND_UPPER,
            },
        };
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, value) }
    })())
}

/// The Bayesian beta of a calibration set.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_beta_bayes {
    /// The posterior median.
    pub median: f32,
    /// The 5 % quantile.
    pub q05: f32,
    /// The 95 % quantile.
    pub q95: f32,
    /// The quantile asked for.
    pub q: f32,
    /// The `q` quantile.
    pub quantile: f32,
}

/// A quantile level `q` in [0, 1] (`Parameter` otherwise).
pub(crate) fn check_quantile(q: f32) -> FfiResult<()> {
    if (0.0..=1.0).contains(&q) {
        Ok(())
    } else {
        Err(bf_status::Parameter)
    }
}

/// The C form of a beta posterior: its summary and its `q` quantile.
pub(crate) fn beta_bayes(p: &BetaPosterior<'_>, q: f32) -> FfiResult<bf_beta_bayes> {
    let s = p.summary();
    Ok(bf_beta_bayes {
        median: s.median,
        q05: s.q05,
        q95: s.q95,
        q,
        quantile: p.quantile(q)?,
    })
}

/// Bayesian beta (MODEL.md §7b) on the default grid (`BF_BETA_GRID_POINTS`
/// points over `[0.001, 1000]`, normal prior on `log beta`, mean 0, sd 2):
/// median, 5 % / 95 % quantiles and the `q` quantile (`q` in [0, 1]). Always
/// defined, also when the maximum-likelihood estimate is not. Uses the set's
/// workspace (scratch).
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_fit_bayes(
    cal: *mut bf_calibration,
    q: f32,
    out: *mut bf_beta_bayes,
) -> bf_status {
    status((|| {
        check_quantile(q)?;
        check_ptr(out)?;
        // SAFETY: the caller guarantees `cal`.
        let mut b = unsafe { bind(cal) }?;
        outside(out, 1, &b.held())?;
        let mut logp = [0.0f32; BF_BETA_GRID_POINTS];
        let value = b.with_set(|world, set, ws| {
            let p = fit::fit_bayes(world, set, &BetaGrid::DEFAULT, ws, &mut logp)?;
            beta_bayes(&p, q)
        })?;
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, value) }
    })())
}

/// The feedback type of a calibration set's records (`BF_FEEDBACK_*`);
/// `BF_STATUS_EMPTY_CALIBRATION` when it has none.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_feedback(
    cal: *const bf_calibration,
    out: *mut bf_feedback,
) -> bf_status {
    // SAFETY: the caller guarantees `cal` (nothing is written through it) and `out`.
    status(unsafe {
        query(bind(cal.cast_mut()), out, |b| {
            if b.h.count == 0 {
                return Err(bf_status::EmptyCalibration);
            }
            let k: FeedbackType = super::feedback_type(b.h.kind)?;
            Ok(k.index() as u32)
        })
    })
}

/// The default grid's betas and the set's §7b log-posterior over them
/// (the prior while the set is empty).
fn grid_posterior(
    world: &World,
    set: &[CalibrationObservation],
    ws: &mut [Lanes],
) -> FfiResult<([f32; BF_BETA_GRID_POINTS], [f32; BF_BETA_GRID_POINTS])> {
    let grid = BetaGrid::DEFAULT;
    let betas: [f32; BF_BETA_GRID_POINTS] = core::array::from_fn(|b| grid.beta(b));
    let mut logp: [f32; BF_BETA_GRID_POINTS] = core::array::from_fn(|b| grid.log_prior(b));
    if !set.is_empty() {
        fit::fit_bayes(world, set, &grid, ws, &mut logp)?;
    }
    Ok((betas, logp))
}

/// Bytes of scratch `bf_calibration_select` needs for these offers
/// (8-aligned): the prepared grid belief, and the demonstration sampler when
/// starts are offered.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_select_scratch_size(
    cal: *const bf_calibration,
    offers: *const super::bf_offers,
    out_bytes: *mut usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `offers`.
        let o = unsafe { read(offers) }?;
        let bytes = |b: &Bound_<'_>| {
            // SAFETY: the caller guarantees the offered arrays.
            let off = unsafe { super::selection::offered(o, &b.world) }?;
            off.bytes(BF_BETA_GRID_POINTS, &b.world)
        };
        // SAFETY: the caller guarantees `cal` (nothing is written through it) and
        // `out_bytes`.
        unsafe { query(bind(cal.cast_mut()), out_bytes, bytes) }
    })())
}

/// Active calibration (MODEL.md §9b): choose the calibration question, to be
/// asked under the known reward `theta`, that tells most about this set's
/// beta: the largest EIG per unit cost over the offered designs, scored
/// against the set's beta posterior on the default grid
/// (`bf_calibration_fit_bayes`'s; the prior while the set is empty). Only
/// one feedback type may be offered, the set's own once it has records
/// (`BF_STATUS_MIXED_FEEDBACK` otherwise). Ties, `out` and the seed as
/// `bf_learner_select`; the same choice as the Rust `active::select` over a
/// `Belief::betas` of that posterior. Uses the set's workspace (scratch);
/// the records are unchanged.
#[no_mangle]
pub unsafe extern "C" fn bf_calibration_select(
    cal: *mut bf_calibration,
    theta: bf_reward,
    offers: *const super::bf_offers,
    seed: u64,
    scratch: *mut c_void,
    scratch_size: usize,
    out: *mut super::bf_selection,
) -> bf_status {
    use super::selection::{belief_bytes, choose_among, offered, Scratch};
    status((|| {
        check_ptr(out)?;
        let theta = reward(&theta)?;
        // SAFETY: the caller guarantees `offers`.
        let o = unsafe { read(offers) }?;
        // SAFETY: the caller guarantees `cal`.
        let mut b = unsafe { bind(cal) }?;
        let owner = b.held();
        outside(out, 1, &owner)?;
        let (count, kind, world) = (b.h.count, b.h.kind, b.world);
        // SAFETY: the caller guarantees the offered arrays.
        let off = unsafe { offered(o, &world) }?;
        let mut kinds = off.kinds();
        let first = kinds.next();
        if kinds.next().is_some() || (count > 0 && first != Some(kind as usize)) {
            return Err(bf_status::MixedFeedback);
        }
        let needed = off.bytes(BF_BETA_GRID_POINTS, &world)?;
        // SAFETY: the caller lends `scratch_size` bytes of scratch.
        let mut sc = unsafe { Scratch::beside(&owner, scratch, scratch_size, needed) }?;
        // SAFETY: validated by `offered` above.
        unsafe { sc.disjoint_from_offers(offers, &off) }?;
        sc.disjoint_from(out, 1)?;
        let (betas, logp) = b.with_set(grid_posterior)?;
        let blocks = belief_bytes(BF_BETA_GRID_POINTS)? / size_of::<betafit::active::HypBlock>();
        let storage = sc.take(blocks, betafit::active::HypBlock::EMPTY)?;
        let belief = betafit::active::Belief::betas(theta, &betas, &logp, storage)?;
        let unit = betafit::active::UNIT_BETAS;
        // SAFETY: validated by `offered` above.
        let sel = unsafe { choose_among::<true>(&world, &belief, &unit, &off, seed, &mut sc) }?;
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, sel) }
    })())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_abi_grid_has_the_default_grid_s_points() {
        assert_eq!(super::BF_BETA_GRID_POINTS, super::BetaGrid::DEFAULT.len());
    }
}
