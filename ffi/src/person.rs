//! A simulated person (MODEL.md §8): a true reward, a true beta per feedback
//! type, an optional bias and a seeded random stream, answering any design
//! through [`SimulatedHuman`] (so the C person and the Rust one are the same
//! model, not two copies of it).
//!
//! The handle stores plain numbers (reward, betas, `gamma_h`, bias kind and
//! parameter); every call rebuilds and re-validates the `SimulatedHuman` from
//! them, so a handle changed outside the library is refused, not trusted.

use super::world::{world_of, WorldRaw};
use super::{
    bf_cell, bf_features, bf_reward, bf_status, bf_trajectory, check_beta, check_magnitude,
    check_ptr, disjoint, outside, put, put_outside, read, reward, slice, slice_mut, span, status,
    tag, trajectory, write, FfiResult, Span, BF_MAX_OPTIONS,
};
use betafit::feedback::Preference;
use betafit::math::LANES;
use betafit::plan::{self, Bias, PlanSpec};
use betafit::rng::SplitMix64;
use betafit::sim::SimulatedHuman;
use betafit::world::{Features, World};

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

/// A person's bias (MODEL.md §8): one of `BF_BIAS_*`.
#[allow(non_camel_case_types)]
pub type bf_bias_kind = u32;
/// No bias: the soft-optimal planner of §4 (with discount `gamma_h`).
pub const BF_BIAS_NONE: bf_bias_kind = 0;
/// Extremal, `param` = `alpha` in [0, 1]: backs up
/// `max(r, (1 - alpha) r + alpha gamma_h V')`.
pub const BF_BIAS_EXTREMAL: bf_bias_kind = 1;
/// Optimism (`param` = `tau` > 0) or pessimism (`tau` < 0): transition
/// probabilities tilted by `exp(tau (r + gamma_h V'))`.
pub const BF_BIAS_OPTIMISM: bf_bias_kind = 2;

#[repr(C)]
struct PersonHandle {
    magic: u64,
    rng: SplitMix64,
    theta: [f32; 4],
    betas: [f32; 4],
    /// Myopia: the person's discount `gamma_h` (1 = none).
    gamma_h: f32,
    /// `BF_BIAS_*`.
    bias_kind: bf_bias_kind,
    /// `alpha` or `tau`; 0 for `BF_BIAS_NONE`.
    bias_param: f32,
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
    human: SimulatedHuman,
}

/// The planner of a bias given as C numbers, checked: `gamma_h` and `alpha` in
/// [0, 1] and `tau` finite (`BF_STATUS_BAD_DISCOUNT`, as the core's
/// `PlanSpec::new`), `|tau| <= BF_MAX_MAGNITUDE` (`BF_STATUS_MAGNITUDE`: the
/// tilt `tau (r + gamma_h V')` then stays finite for any reward the ABI
/// accepts), a known kind (`BF_STATUS_PARAMETER`). `param` is not read for
/// `BF_BIAS_NONE`.
fn plan_spec(gamma_h: f32, kind: bf_bias_kind, param: f32) -> FfiResult<PlanSpec> {
    let bias = match kind {
        BF_BIAS_NONE => Bias::None,
        BF_BIAS_EXTREMAL => Bias::Extremal(param),
        BF_BIAS_OPTIMISM => Bias::Optimism(param),
        _ => return Err(bf_status::Parameter),
    };
    let spec = PlanSpec::new(gamma_h, bias)?;
    if let Bias::Optimism(tau) = bias {
        check_magnitude(tau)?;
    }
    Ok(spec)
}

/// # Safety
/// `p` is NULL or points to a live `bf_person` that nothing else accesses.
unsafe fn bind<'a>(p: *mut bf_person) -> FfiResult<Bound<'a>> {
    // SAFETY: forwarded; the tag is read alone, before the whole handle.
    unsafe { super::check_tag(p, tag::PERSON) }?;
    // SAFETY: forwarded; `PersonHandle` is plain data that fits (asserted).
    let h = unsafe { write(p.cast::<PersonHandle>()) }?;
    // Everything below was checked when it was stored: a value that fails
    // now was overwritten since, which is what StorageCorrupt reports.
    fn corrupt<E>(_: E) -> bf_status {
        bf_status::StorageCorrupt
    }
    let world = h.world.world().map_err(corrupt)?;
    let theta = reward(&bf_reward { w: h.theta }).map_err(corrupt)?;
    for &b in &h.betas {
        check_beta(b).map_err(corrupt)?;
    }
    let spec = plan_spec(h.gamma_h, h.bias_kind, h.bias_param).map_err(corrupt)?;
    let human = SimulatedHuman::new(theta, h.betas, spec).map_err(corrupt)?;
    Ok(Bound { h, world, human })
}

impl Bound<'_> {
    /// The bytes the person holds: its struct. No caller buffer of a call on
    /// it may share one (`super::outside`).
    fn held(&self) -> [Span; 1] {
        [span((&raw const *self.h).cast::<bf_person>(), 1)]
    }
}

/// The person's answer to a design, written to `out` (outside the person):
/// `f` samples it from the world, the person's model and a copy of the
/// random stream, which is kept only once the answer is written.
///
/// # Safety
/// `person` as [`bind`]; `out` is NULL or writable for one `T`.
unsafe fn answer<T>(
    person: *mut bf_person,
    out: *mut T,
    f: impl FnOnce(&World, &SimulatedHuman, &mut SplitMix64) -> FfiResult<T>,
) -> FfiResult<()> {
    // SAFETY: forwarded.
    let p = unsafe { bind(person) }?;
    outside(out, 1, &p.held())?;
    let mut rng = p.h.rng;
    let v = f(&p.world, &p.human, &mut rng)?;
    // SAFETY: forwarded contract of `out`.
    unsafe { put(out, v) }?;
    p.h.rng = rng;
    Ok(())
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
        // The inputs must survive the write below: not in the person.
        super::disjoint(&[span(world, 1), span(betas, n_betas)], &[span(person, 1)])?;
        // SAFETY: checked non-null and aligned; the caller guarantees it is writable.
        let h = unsafe { write(person.cast::<PersonHandle>()) }?;
        *h = PersonHandle {
            magic: tag::PERSON,
            rng: SplitMix64::new(seed),
            theta: theta.w,
            betas: bs,
            gamma_h: 1.0,
            bias_kind: BF_BIAS_NONE,
            bias_param: 0.0,
            world: WorldRaw::from_world(&w),
        };
        Ok(())
    })())
}

/// Give the person a bias (MODEL.md §8), replacing any earlier one; a new
/// person has none (`gamma_h` = 1, `BF_BIAS_NONE`). `gamma_h` in [0, 1] is
/// myopia: demonstrations are planned with it and comparisons and e-stops
/// weigh the landing at step `t` by `gamma_h^t`. `kind` is a `BF_BIAS_*`
/// with its `param` (`alpha` in [0, 1] for extremal, `tau` with
/// `|tau| <= BF_MAX_MAGNITUDE` for optimism, not read for none); extremal and
/// optimism change demonstrations only. General choices are given by
/// features, so no bias applies to them. The random stream is kept.
/// `gamma_h` or `alpha` outside [0, 1] or a non-finite `tau` give
/// `BF_STATUS_BAD_DISCOUNT`, `|tau| > BF_MAX_MAGNITUDE` `BF_STATUS_MAGNITUDE`
/// and an unknown `kind` `BF_STATUS_PARAMETER`, with the person unchanged.
#[no_mangle]
pub unsafe extern "C" fn bf_person_set_bias(
    person: *mut bf_person,
    gamma_h: f32,
    kind: bf_bias_kind,
    param: f32,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `person`.
        let p = unsafe { bind(person) }?;
        let spec = plan_spec(gamma_h, kind, param)?;
        let human = SimulatedHuman::new(p.human.theta(), p.h.betas, spec)?;
        p.h.gamma_h = human.spec().gamma();
        (p.h.bias_kind, p.h.bias_param) = match human.spec().bias() {
            Bias::None => (BF_BIAS_NONE, 0.0),
            Bias::Extremal(alpha) => (BF_BIAS_EXTREMAL, alpha),
            Bias::Optimism(tau) => (BF_BIAS_OPTIMISM, tau),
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
        unsafe { put_outside(out_floats, &[span(world, 1)], scratch_floats(&w)) }
    })())
}

/// Floats of scratch a demonstration needs on `w`.
fn scratch_floats(w: &World) -> usize {
    plan::workspace_len(w) * LANES + plan::value_table_len(w)
}

/// Demonstrate from `start`: a trajectory sampled step by step from the soft
/// policy of the true reward, beta and bias through the noisy dynamics, ending at
/// the goal or the horizon. Writes `L + 1` cells and `L` actions and sets
/// `*n_actions = L`; needs `cells_len >= L + 1`, `actions_len >= L`
/// (`T + 1` and `T` always suffice) and `bf_person_scratch_len` floats of scratch.
#[no_mangle]
pub unsafe extern "C" fn bf_person_demonstrate(
    person: *mut bf_person,
    start: bf_cell,
    scratch: *mut f32,
    scratch_len: usize,
    cells: *mut bf_cell,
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
        let start = usize::from(start);
        if start >= world.cells() {
            return Err(bf_status::StartOutOfRange);
        }
        let need = scratch_floats(&world);
        if scratch_len < need {
            return Err(bf_status::BufferTooSmall);
        }
        let buffers = [
            span(scratch, scratch_len),
            span(cells, cells_len),
            span(actions, actions_len),
            span(n_actions, 1),
        ];
        disjoint(&buffers, &p.held())?;
        // SAFETY: the caller guarantees `scratch_len >= need` writable floats.
        let scratch = unsafe { slice_mut(scratch, need) }?;
        let (ws, table) = scratch
            .split_at_mut_checked(plan::workspace_len(&world) * LANES)
            .ok_or(bf_status::BufferTooSmall)?;
        let (ws, _) = ws.as_chunks_mut::<LANES>();
        let mut rng = p.h.rng;
        let t = p.human.demonstration(&world, start, ws, table, &mut rng)?;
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
/// probability `sigma(beta (r(a) - r(b)))`, else `BF_PREFER_B`; the returns
/// are discounted by the person's `gamma_h`.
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
        // SAFETY: the caller guarantees `person` and `preferred`.
        unsafe {
            answer(person, preferred, |world, human, rng| {
                Ok(match human.comparison(world, &ta, &tb, rng)? {
                    Preference::A => super::BF_PREFER_A,
                    Preference::B => super::BF_PREFER_B,
                })
            })
        }
    })())
}

/// Watch the robot's `trajectory` and stop it: `*stop` = `t` in `0..=L`
/// with probability `softmax(beta r(xi_{0:t}))`, the prefix returns
/// discounted by the person's `gamma_h`.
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
        // SAFETY: the caller guarantees `person` and `stop`.
        unsafe {
            answer(person, stop, |world, human, rng| {
                Ok(human.estop(world, &t, rng)?)
            })
        }
    })())
}

/// Choose among `n_options` options: `*chosen` = `j` with probability
/// `softmax(beta r_j)` (no bias applies: the options are given by features).
#[no_mangle]
pub unsafe extern "C" fn bf_person_choose(
    person: *mut bf_person,
    options: *const bf_features,
    n_options: usize,
    chosen: *mut usize,
) -> bf_status {
    status((|| {
        check_ptr(chosen)?;
        let mut opts = [Features::ZERO; BF_MAX_OPTIONS];
        // SAFETY: the caller guarantees `n_options` options.
        let n = unsafe { super::options(options, n_options, &mut opts) }?;
        let opts = opts.get(..n).unwrap_or(&[]);
        // SAFETY: the caller guarantees `person` and `chosen`.
        unsafe {
            answer(person, chosen, |world, human, rng| {
                Ok(human.choice(world, opts, rng)?)
            })
        }
    })())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{bf_world, bf_world_init_paper, BF_PREFER_A};

    /// A person on the paper world whose handle the test can edit.
    fn person() -> (bf_world, bf_person) {
        let mut colours = [0u8; 100];
        betafit::world::random_colours(3, &mut colours);
        // SAFETY: all-zero words are a valid (uninitialised) object.
        let (mut w, mut p): (bf_world, bf_person) = unsafe { core::mem::zeroed() };
        // SAFETY: valid pointers and lengths.
        let s = unsafe { bf_world_init_paper(&mut w, colours.as_ptr(), colours.len()) };
        assert_eq!(s, bf_status::Ok);
        let theta = bf_reward {
            w: [1.0, -1.0, 0.5, 0.0],
        };
        // SAFETY: as above.
        let s = unsafe { bf_person_init(&mut p, &w, theta, [1.0f32; 4].as_ptr(), 4, 1) };
        assert_eq!(s, bf_status::Ok);
        (w, p)
    }

    #[test]
    fn a_handle_whose_stored_values_were_changed_outside_the_library_is_storage_corrupt() {
        // Every value was checked when it was stored, so one that fails now
        // was overwritten since: StorageCorrupt, as for a learner.
        type Edit = fn(&mut PersonHandle);
        let corrupt = bf_status::StorageCorrupt;
        let edits: [(Edit, bf_status); 7] = [
            (|h| h.gamma_h = 1.5, corrupt),
            (|h| h.gamma_h = f32::NAN, corrupt),
            (
                |h| (h.bias_kind, h.bias_param) = (BF_BIAS_EXTREMAL, -1.0),
                corrupt,
            ),
            (
                |h| (h.bias_kind, h.bias_param) = (BF_BIAS_OPTIMISM, 1.0e7),
                corrupt,
            ),
            (|h| h.bias_kind = 7, corrupt),
            (|h| h.betas[1] = -1.0, corrupt),
            (|h| h.theta[2] = f32::NAN, corrupt),
        ];
        for (edit, want) in edits {
            let (_w, mut p) = person();
            // SAFETY: a bf_person holds a PersonHandle (asserted to fit).
            edit(unsafe { &mut *(&mut p as *mut bf_person).cast::<PersonHandle>() });
            let before = p._opaque;
            let (cells, actions) = ([0u16, 1], [3u8]);
            let t = bf_trajectory {
                cells: cells.as_ptr(),
                n_cells: 2,
                actions: actions.as_ptr(),
                n_actions: 1,
            };
            let mut pref = BF_PREFER_A + 7;
            // SAFETY: valid pointers.
            assert_eq!(
                unsafe { bf_person_compare(&mut p, &t, &t, &mut pref) },
                want
            );
            assert_eq!(pref, BF_PREFER_A + 7);
            // SAFETY: valid pointers.
            let s = unsafe { bf_person_set_bias(&mut p, 1.0, BF_BIAS_NONE, 0.0) };
            assert_eq!(s, want);
            assert_eq!(p._opaque, before);
        }
    }
}
