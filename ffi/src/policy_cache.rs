//! A policy cache for a learner (hosts only): the log-policies of every
//! hypothesis at the learner's demonstration beta, in a caller table, so that
//! a demonstration update is a sum of cached numbers (the core's
//! `policy_cache` module).
//!
//! A `bf_policy_cache` records what its table was built for (the world, the
//! hypothesis count, the beta and the CRC-32 of the learner's world and
//! hypotheses) and is checked against the learner on every use
//! (`BF_STATUS_CONFIG_MISMATCH` otherwise). The table, `N T S 4` floats
//! (`bf_policy_cache_len`; 40 MB for 1000 hypotheses on the paper's 10 x 10
//! world with T = 25), is lent to the cache by `bf_policy_cache_build` the way
//! a learner's storage is lent to it. Each cached update re-reads the
//! hypotheses for the CRC (`16 N` bytes) besides the `N L` cached floats.

use super::image;
use super::learner::{bf_learner, bind, bind_ref, Bound};
use super::object::{query, Held};
use super::world::WorldRaw;
use super::{
    bf_status, bf_trajectory, check_ptr, disjoint, read, slice, slice_mut, span, status, tag,
    write, BF_MAX_DEMONSTRATIONS, BF_MAX_HYPOTHESES,
};
use betafit::feedback::FeedbackType;
use betafit::policy_cache::{policy_cache_len, PolicyCache};
use betafit::world::Trajectory;
use core::mem::{size_of, MaybeUninit};

/// Words of a `bf_policy_cache`.
pub const BF_POLICY_CACHE_WORDS: usize = 48;

/// A policy cache, in caller memory: what its table was built for. Do not
/// copy it (it remembers its own address, like a learner); rebuild it after
/// changing the learner's demonstration beta or re-initialising the learner.
#[allow(non_camel_case_types)]
#[repr(C)]
pub struct bf_policy_cache {
    _opaque: [u64; BF_POLICY_CACHE_WORDS],
}

/// The Rust side of a `bf_policy_cache`. Plain data, re-validated on use.
#[repr(C)]
#[derive(Clone, Copy)]
struct CacheHandle {
    magic: u64,
    this: usize,
    table: *const f32,
    table_len: usize,
    n: u32,
    beta: f32,
    /// Negated most negative entry of the table (the core's bound on sums).
    worst: f32,
    config_crc: u32,
    world: WorldRaw,
}

const _: () = {
    use core::mem::align_of;
    assert!(size_of::<CacheHandle>() <= size_of::<bf_policy_cache>());
    assert!(align_of::<CacheHandle>() <= align_of::<bf_policy_cache>());
};

/// A log-weight `w` plus a sum of cached log-policies is `s`, and those are
/// finite in a table the library built (its entries are, and the core's
/// scale check bounds their sum): not NaN, not `+inf`, and `-inf` only
/// where `w` already was (a hypothesis the posterior had ruled out).
fn finite_sum(s: f32, w: f32) -> bool {
    s.is_finite() || (s == f32::NEG_INFINITY && w == f32::NEG_INFINITY)
}

/// `src` copied into the front of `room` (`src.len() <= BF_MAX_HYPOTHESES`,
/// as a bound learner's posterior is; the rest of `room` stays unwritten,
/// so that a small posterior does not pay for clearing 16 KiB).
fn copy_into<'r>(room: &'r mut [MaybeUninit<f32>], src: &[f32]) -> &'r mut [f32] {
    let n = src.len().min(room.len());
    for (d, s) in room.iter_mut().zip(src) {
        d.write(*s);
    }
    // SAFETY: the first `n` values were written just above; `MaybeUninit<f32>`
    // has the layout of `f32`.
    unsafe { core::slice::from_raw_parts_mut(room.as_mut_ptr().cast::<f32>(), n) }
}

/// The learner's beta for demonstrations.
fn demo_beta(b: &Bound<'_>) -> f32 {
    let k = FeedbackType::Demonstration.index();
    b.h.betas.get(k).copied().unwrap_or(1.0)
}

/// Floats of the table a policy cache for `learner` needs: `N T S 4`.
#[no_mangle]
pub unsafe extern "C" fn bf_policy_cache_len(
    learner: *const bf_learner,
    out_floats: *mut usize,
) -> bf_status {
    let len = |b: &Bound<'_>| Ok(policy_cache_len(&b.world, b.thetas.len()));
    // SAFETY: the caller guarantees `learner` and `out_floats`; the call only reads them.
    status(unsafe { query(bind_ref(learner), out_floats, len) })
}

/// Build a policy cache for the learner's hypotheses, world and current
/// demonstration beta: fills `table` (`table_len >= bf_policy_cache_len`
/// floats, 4-aligned, disjoint from the learner, its storage and the cache)
/// and lends it to `cache` until the cache is built again or abandoned.
/// Slow (about 0.1 s for 1000 hypotheses on the paper's world): build once
/// per beta. Uses the learner's workspace (scratch); its posterior is unchanged.
#[no_mangle]
pub unsafe extern "C" fn bf_policy_cache_build(
    cache: *mut bf_policy_cache,
    learner: *mut bf_learner,
    table: *mut f32,
    table_len: usize,
) -> bf_status {
    status((|| {
        check_ptr(cache)?;
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind(learner) }?;
        let needed = policy_cache_len(&b.world, b.thetas.len());
        if table_len < needed {
            return Err(bf_status::BufferTooSmall);
        }
        check_ptr(table)?;
        // The table and the cache: not the learner's bytes, nor each other's.
        disjoint(&[span(table, needed), span(cache, 1)], &b.held())?;
        // SAFETY: non-null, aligned, `needed <= table_len` floats the caller
        // lends to the cache, disjoint from everything else the call touches.
        let cells = unsafe { slice_mut(table, needed) }?;
        let beta = demo_beta(&b);
        let built = PolicyCache::build(&b.world, b.thetas, beta, cells, b.ws)?;
        let worst = built.worst();
        let config_crc = image::config_crc(&b.h.world, b.thetas);
        let record = CacheHandle {
            magic: tag::POLICY_CACHE,
            this: cache as usize,
            table: table.cast_const(),
            table_len: needed,
            n: b.thetas.len() as u32,
            beta,
            worst,
            config_crc,
            world: b.h.world,
        };
        // SAFETY: checked non-null and aligned; the caller guarantees writable
        // `bf_policy_cache` memory, disjoint from the learner (checked).
        let h = unsafe { write(cache.cast::<CacheHandle>()) }?;
        *h = record;
        Ok(())
    })())
}

/// Observe up to `BF_MAX_DEMONSTRATIONS` demonstrations through a policy
/// cache built for this learner: the same posterior as
/// `bf_learner_observe_demonstrations` up to f32 rounding of the cached
/// log-policies, without planning. `BF_STATUS_CONFIG_MISMATCH` when the
/// learner's world, hypotheses or demonstration beta are not those the cache
/// was built for; `BF_STATUS_STORAGE_CORRUPT`, with the learner unchanged,
/// when an entry the update reads was changed outside the library to NaN or
/// an infinity. One observation: all or nothing.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_observe_demonstrations_cached(
    learner: *mut bf_learner,
    cache: *const bf_policy_cache,
    demonstrations: *const bf_trajectory,
    n_demonstrations: usize,
) -> bf_status {
    status((|| {
        let mut trajs = [Trajectory::at(0); BF_MAX_DEMONSTRATIONS];
        // SAFETY: the caller guarantees `n_demonstrations` trajectories with their arrays.
        let n = unsafe { super::demonstrations(demonstrations, n_demonstrations, &mut trajs) }?;
        let trajs = trajs.get(..n).unwrap_or(&[]);
        // SAFETY: the caller guarantees `cache` (read only; its tag alone
        // first, then the handle, copied before the learner is bound).
        unsafe { super::check_tag(cache, tag::POLICY_CACHE) }?;
        let h = *unsafe { read(cache.cast::<CacheHandle>()) }?;
        tag::check_at(h.magic, tag::POLICY_CACHE, h.this, cache as usize)?;
        // SAFETY: the caller guarantees `learner`.
        let mut b = unsafe { bind(learner) }?;
        // Read while the posterior is written: not the learner's bytes.
        disjoint(&[span(cache, 1), span(h.table, h.table_len)], &b.held())?;
        let beta = demo_beta(&b);
        if h.n as usize != b.thetas.len()
            || h.world != b.h.world
            || h.beta != beta
            || h.config_crc != image::config_crc(&b.h.world, b.thetas)
        {
            return Err(bf_status::ConfigMismatch);
        }
        if h.table_len != policy_cache_len(&b.world, b.thetas.len())
            || !(h.worst.is_finite() && h.worst >= 0.0)
        {
            return Err(bf_status::StorageCorrupt);
        }
        // SAFETY: the table was checked at build (valid, aligned, lent to the
        // cache, `table_len` floats) and is disjoint from the learner (checked).
        let table = unsafe { slice(h.table, h.table_len) }?;
        let pc = PolicyCache::from_parts(b.world, b.thetas, beta, h.worst, table);
        // The core trusts the table; the caller's memory may not deserve it.
        // Sum into a copy of the posterior and commit only finite sums: an
        // entry changed to NaN or an infinity shows in them (an entry the
        // update does not read cannot harm it), at O(N) per call where
        // scanning the table would be O(N T S).
        let mut room = [MaybeUninit::<f32>::uninit(); BF_MAX_HYPOTHESES];
        let sums = copy_into(&mut room, b.logw);
        pc.add_log_likelihoods(&b.world, b.thetas, beta, trajs, sums)?;
        if !sums
            .iter()
            .zip(b.logw.iter())
            .all(|(s, w)| finite_sum(*s, *w))
        {
            return Err(bf_status::StorageCorrupt);
        }
        // zip, not copy_from_slice: the lengths agree, and no length assert remains.
        for (w, s) in b.logw.iter_mut().zip(sums.iter()) {
            *w = *s;
        }
        b.taken(FeedbackType::Demonstration.index());
        Ok(())
    })())
}
