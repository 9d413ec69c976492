//! A simulated Boltzmann-rational person (MODEL.md §8, unbiased): a true
//! reward, a true beta per feedback type and a seeded random stream, answering
//! any design by sampling from the core's choice models.
//!
//! TODO(sim): when `sim.rs` lands, hold its simulated human (biases: myopia,
//! extremal, optimism) instead of the plain agent; the entry points stay.

use super::world::{world_of, WorldRaw};
use super::{
    bf_features, bf_reward, bf_status, bf_trajectory, check_beta, check_ptr, features, put, read,
    reward, slice, slice_mut, status, tag, trajectory, write, FfiResult, BF_MAX_OPTIONS,
};
use crate::feedback::Preference;
use crate::math::LANES;
use crate::plan::{self, Agent};
use crate::rng::SplitMix64;
use crate::sample;
use crate::world::{Features, World};
use glam::Vec4;

/// Words of a `bf_person`.
pub const BF_PERSON_WORDS: usize = 48;

/// A simulated person, in caller memory. Plain data: it may be copied, and a
/// copy continues the same random stream independently.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy)]
pub struct bf_person {
    _opaque: [u64; BF_PERSON_WORDS],
}

#[repr(C)]
struct PersonHandle {
    magic: u64,
    rng: SplitMix64,
    theta: [f32; 4],
    betas: [f32; 4],
    world: WorldRaw,
}

const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<PersonHandle>() <= size_of::<bf_person>());
    assert!(align_of::<PersonHandle>() <= align_of::<bf_person>());
};

/// A validated person.
struct Bound<'a> {
    h: &'a mut PersonHandle,
    world: World,
    theta: Vec4,
}

/// # Safety
/// `p` is NULL or points to a live `bf_person` that nothing else accesses.
unsafe fn bind<'a>(p: *mut bf_person) -> FfiResult<Bound<'a>> {
    // SAFETY: forwarded; `PersonHandle` is plain data that fits (asserted).
    let h = unsafe { write(p.cast::<PersonHandle>()) }?;
    tag::check(h.magic, tag::PERSON)?;
    let world = h.world.world()?;
    let theta = reward(&bf_reward { w: h.theta })?;
    for &b in &h.betas {
        check_beta(b)?;
    }
    Ok(Bound { h, world, theta })
}

impl Bound<'_> {
    fn beta(&self, k: crate::feedback::FeedbackType) -> f32 {
        self.h.betas.get(k.index()).copied().unwrap_or(0.0)
    }

    /// Run a sampler on a copy of the random stream; keep the advanced
    /// stream only if the sampler succeeded.
    fn sample<T>(&mut self, f: impl FnOnce(&mut SplitMix64) -> FfiResult<T>) -> FfiResult<T> {
        let mut rng = self.h.rng;
        let v = f(&mut rng)?;
        self.h.rng = rng;
        Ok(v)
    }
}

/// Initialise a person on a copy of `world` with true reward `theta`, true
/// beta per feedback type (`betas[BF_FEEDBACK_*]`, `n_betas` = 4) and a seed.
#[no_mangle]
pub unsafe extern "C" fn bf_person_init(
    person: *mut bf_person,
    world: *const super::world::bf_world,
    theta: bf_reward,
    betas: *const f32,
    n_betas: usize,
    seed: u64,
) -> bf_status {
    status((|| {
        check_ptr(person)?;
        // SAFETY: the caller guarantees `world`.
        let w = unsafe { world_of(world) }?;
        let _ = reward(&theta)?;
        if n_betas != super::BF_FEEDBACK_TYPES {
            return Err(bf_status::LengthMismatch);
        }
        // SAFETY: the caller guarantees `n_betas` floats.
        let b = unsafe { slice(betas, n_betas) }?;
        let mut bs = [0.0f32; 4];
        for (d, &s) in bs.iter_mut().zip(b) {
            check_beta(s)?;
            *d = s;
        }
        // SAFETY: checked non-null and aligned; the caller guarantees it is writable.
        let h = unsafe { write(person.cast::<PersonHandle>()) }?;
        *h = PersonHandle {
            magic: tag::PERSON,
            rng: SplitMix64::new(seed),
            theta: theta.w,
            betas: bs,
            world: WorldRaw::from_world(&w),
        };
        Ok(())
    })())
}

/// Floats of scratch `bf_person_demonstrate` needs on `world`:
/// `3 * 8 * S` (planning) + `(T + 1) * S` (the value table).
#[no_mangle]
pub unsafe extern "C" fn bf_person_scratch_len(
    world: *const super::world::bf_world,
    out_floats: *mut usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `world`.
        let w = unsafe { world_of(world) }?;
        // SAFETY: the caller guarantees `out_floats`.
        unsafe { put(out_floats, scratch_len(&w)) }
    })())
}

fn scratch_len(w: &World) -> usize {
    plan::workspace_len(w) * LANES + plan::value_table_len(w)
}

/// Demonstrate from `start`: a trajectory sampled step by step from the soft
/// policy of the true reward and beta through the noisy dynamics, ending at
/// the goal or the horizon. Writes `L + 1` cells and `L` actions and sets
/// `*n_actions = L`; needs `cells_len >= L + 1`, `actions_len >= L`
/// (`T + 1` and `T` always suffice) and `bf_person_scratch_len` floats of scratch.
#[no_mangle]
pub unsafe extern "C" fn bf_person_demonstrate(
    person: *mut bf_person,
    start: usize,
    scratch: *mut f32,
    scratch_floats: usize,
    cells: *mut u16,
    cells_len: usize,
    actions: *mut u8,
    actions_len: usize,
    n_actions: *mut usize,
) -> bf_status {
    status((|| {
        check_ptr(n_actions)?;
        // SAFETY: the caller guarantees `person`.
        let p = unsafe { bind(person) }?;
        let world = p.world;
        if start >= world.cells() {
            return Err(bf_status::StartOutOfRange);
        }
        let need = scratch_len(&world);
        if scratch_floats < need {
            return Err(bf_status::BufferTooSmall);
        }
        // SAFETY: the caller guarantees `scratch_floats >= need` writable floats.
        let scratch = unsafe { slice_mut(scratch, need) }?;
        let (ws, table) = scratch
            .split_at_mut_checked(plan::workspace_len(&world) * LANES)
            .ok_or(bf_status::BufferTooSmall)?;
        let (ws, _) = ws.as_chunks_mut::<LANES>();
        let agent = Agent::new(
            p.theta,
            p.beta(crate::feedback::FeedbackType::Demonstration),
        );
        let mut rng = p.h.rng;
        let t = sample::demonstration(&world, &agent, start, ws, table, &mut rng)?;
        if cells_len < t.states().len() || actions_len < t.actions().len() {
            return Err(bf_status::BufferTooSmall);
        }
        // SAFETY: the caller guarantees the output arrays for their lengths.
        let out_cells = unsafe { slice_mut(cells, t.states().len()) }?;
        // SAFETY: as above.
        let out_actions = unsafe { slice_mut(actions, t.actions().len()) }?;
        for (d, s) in out_cells.iter_mut().zip(t.states()) {
            *d = *s;
        }
        for (d, s) in out_actions.iter_mut().zip(t.actions()) {
            *d = *s;
        }
        p.h.rng = rng;
        // SAFETY: checked non-null above; the caller guarantees it is writable.
        unsafe { put(n_actions, t.len()) }
    })())
}

/// Compare trajectories `a` and `b`: `*preferred` = `BF_PREFER_A` with
/// probability `sigma(beta (r(a) - r(b)))`, else `BF_PREFER_B`.
#[no_mangle]
pub unsafe extern "C" fn bf_person_compare(
    person: *mut bf_person,
    a: *const bf_trajectory,
    b: *const bf_trajectory,
    preferred: *mut u32,
) -> bf_status {
    status((|| {
        check_ptr(preferred)?;
        // SAFETY: the caller guarantees both trajectories and their arrays.
        let (ta, tb) = unsafe { (trajectory(read(a)?)?, trajectory(read(b)?)?) };
        // SAFETY: the caller guarantees `person`.
        let mut p = unsafe { bind(person) }?;
        p.world.check(&ta)?;
        p.world.check(&tb)?;
        let g = p.world.goal_reward();
        let ra = p.world.features(&ta, 1.0).ret(p.theta, g);
        let rb = p.world.features(&tb, 1.0).ret(p.theta, g);
        let beta = p.beta(crate::feedback::FeedbackType::Comparison);
        let pref = p.sample(|rng| Ok(sample::comparison(beta, ra, rb, rng)?))?;
        let v = match pref {
            Preference::A => super::BF_PREFER_A,
            Preference::B => super::BF_PREFER_B,
        };
        // SAFETY: checked non-null; the caller guarantees it is writable.
        unsafe { put(preferred, v) }
    })())
}

/// Watch the robot's `trajectory` and stop it: `*stop` = `t` in `0..=L`
/// with probability `softmax(beta r(xi_{0:t}))`.
#[no_mangle]
pub unsafe extern "C" fn bf_person_estop(
    person: *mut bf_person,
    trajectory: *const bf_trajectory,
    stop: *mut usize,
) -> bf_status {
    status((|| {
        check_ptr(stop)?;
        // SAFETY: the caller guarantees the trajectory and its arrays.
        let t = unsafe { super::trajectory(read(trajectory)?) }?;
        // SAFETY: the caller guarantees `person`.
        let mut p = unsafe { bind(person) }?;
        let (world, theta) = (p.world, p.theta);
        let beta = p.beta(crate::feedback::FeedbackType::EStop);
        let s = p.sample(|rng| Ok(sample::estop(&world, &t, theta, beta, 1.0, rng)?))?;
        // SAFETY: checked non-null; the caller guarantees it is writable.
        unsafe { put(stop, s) }
    })())
}

/// Choose among `n_options` options: `*chosen` = `j` with probability
/// `softmax(beta r_j)`.
#[no_mangle]
pub unsafe extern "C" fn bf_person_choose(
    person: *mut bf_person,
    options: *const bf_features,
    n_options: usize,
    chosen: *mut usize,
) -> bf_status {
    status((|| {
        check_ptr(chosen)?;
        if n_options == 0 || n_options > BF_MAX_OPTIONS {
            return Err(bf_status::OptionCount);
        }
        // SAFETY: the caller guarantees `n_options` options.
        let given = unsafe { slice(options, n_options) }?;
        let mut opts = [Features::ZERO; BF_MAX_OPTIONS];
        for (o, g) in opts.iter_mut().zip(given) {
            *o = features(g)?;
        }
        let opts = opts.get(..given.len()).unwrap_or(&[]);
        // SAFETY: the caller guarantees `person`.
        let mut p = unsafe { bind(person) }?;
        let (theta, g) = (p.theta, p.world.goal_reward());
        let beta = p.beta(crate::feedback::FeedbackType::Choice);
        let j = p.sample(|rng| Ok(sample::choice(beta, opts, theta, g, rng)?))?;
        // SAFETY: checked non-null; the caller guarantees it is writable.
        unsafe { put(chosen, j) }
    })())
}
