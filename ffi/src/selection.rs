//! Choosing the next question (MODEL.md §9) for a learner: the exact EIG of
//! comparisons and e-stops, the Monte Carlo EIG of demonstrations from
//! start states, and candidate trajectories sampled from the posterior.
//!
//! Every call borrows a caller scratch buffer (8-aligned, disjoint from the
//! learner's storage and from the call's other buffers) for the prepared
//! belief and, for demonstrations, the sampler; its `*_scratch_size`
//! function says how many bytes. The learner is never changed.

use super::learner::{bf_learner, bind_ref, Bound};
use super::object::{query, Held};
use super::{
    bf_cell, bf_status, bf_trajectory, check_ptr, counted, disjoint, outside, overlaps, put, slice,
    slice_mut, span, status, trajectory, FfiResult, Span,
};
use betafit::active::{self, Candidates, DemoEig, DemoSample, DemoScratch, HypBlock, Offer};
use betafit::math::Lanes;
use betafit::rng::SplitMix64;
use betafit::world::{Trajectory, World};
use core::ffi::c_void;
use core::mem::{align_of, size_of};

/// Bytes of scratch `bf_learner_select_*` need for this learner
/// (`BF_SELECTION_SCRATCH_PER_BLOCK * ceil(N / 8)`; 8-aligned).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_selection_scratch_size(
    learner: *const bf_learner,
    out_bytes: *mut usize,
) -> bf_status {
    let bytes =
        |b: &Bound<'_>| Ok(BF_SELECTION_SCRATCH_PER_BLOCK * active::blocks_needed(b.thetas.len()));
    // SAFETY: the caller guarantees `learner` and `out_bytes`.
    status(unsafe { query(bind_ref(learner), out_bytes, bytes) })
}

/// Scratch bytes per block of 8 hypotheses for query selection.
pub const BF_SELECTION_SCRATCH_PER_BLOCK: usize = 224;

const _: () = {
    assert!(BF_SELECTION_SCRATCH_PER_BLOCK == size_of::<active::HypBlock>());
    assert!(core::mem::align_of::<active::HypBlock>() <= 8);
};

/// A comparison design: two trajectories to compare.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct bf_comparison {
    /// The first trajectory (answer `BF_PREFER_A`).
    pub a: bf_trajectory,
    /// The second trajectory (answer `BF_PREFER_B`).
    pub b: bf_trajectory,
}

/// The design chosen by a `bf_learner_select_*` call.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_selection {
    /// Feedback type of the chosen design (`BF_FEEDBACK_*`).
    pub kind: u32,
    /// Index of the chosen design among the candidates.
    pub index: u32,
    /// Its expected information gain, nats (MODEL.md §9).
    pub eig: f32,
    /// Each type's best EIG among the candidates offered; -1 for types not offered.
    pub best_eig: [f32; 4],
}

/// Bytes of an 8-aligned region of `n` values of `T`.
fn region_bytes<T>(n: usize) -> FfiResult<usize> {
    n.checked_mul(size_of::<T>())
        .and_then(|b| b.checked_next_multiple_of(8))
        .ok_or(bf_status::Capacity)
}

/// Bytes of the prepared belief of `n` hypotheses.
pub(crate) fn belief_bytes(n: usize) -> FfiResult<usize> {
    region_bytes::<HypBlock>(active::blocks_needed(n))
}

/// A sum of region sizes (`Capacity` on overflow).
fn total(parts: &[FfiResult<usize>]) -> FfiResult<usize> {
    let mut sum = 0usize;
    for p in parts {
        sum = sum.checked_add((*p)?).ok_or(bf_status::Capacity)?;
    }
    Ok(sum)
}

/// A caller's scratch buffer, handed out front to back in 8-aligned regions,
/// each initialised before it is lent as a slice.
pub(crate) struct Scratch {
    at: *mut u8,
    end: usize,
    start: usize,
}

impl Scratch {
    /// Check `scratch` (non-null, 8-aligned, at least `needed` bytes, disjoint
    /// from the learner `object` and its storage: the scratch is written
    /// before the call can fail, and must not reach what it would change).
    ///
    /// # Safety
    /// `scratch` is valid for `len` bytes that nothing else accesses during the call.
    unsafe fn new(
        b: &Bound<'_>,
        scratch: *mut c_void,
        len: usize,
        needed: usize,
    ) -> FfiResult<Self> {
        // SAFETY: forwarded.
        unsafe { Self::beside(&b.held(), scratch, len, needed) }
    }

    /// [`Scratch::new`] for an object whose own bytes and storage are the
    /// `owner` spans (address, bytes).
    ///
    /// # Safety
    /// As [`Scratch::new`].
    pub(crate) unsafe fn beside(
        owner: &[Span],
        scratch: *mut c_void,
        len: usize,
        needed: usize,
    ) -> FfiResult<Self> {
        if len < needed {
            return Err(bf_status::BufferTooSmall);
        }
        let at = scratch.cast::<u8>();
        check_ptr(at.cast::<u64>())?;
        outside(at, len, owner)?;
        Ok(Scratch {
            at,
            start: at as usize,
            end: (at as usize).saturating_add(len),
        })
    }

    /// Refuse offers any of whose arrays (the struct itself, the designs, each
    /// trajectory's cells and actions, each option set) share bytes with the
    /// scratch: the designs are read again after the scratch is written.
    ///
    /// # Safety
    /// As [`offered`], which validated `off` (every pointer read here was read
    /// there).
    pub(crate) unsafe fn disjoint_from_offers(
        &self,
        o: *const bf_offers,
        off: &Offered<'_>,
    ) -> FfiResult<()> {
        self.disjoint_from(o, 1)?;
        self.disjoint_from(off.starts.as_ptr(), off.starts.len())?;
        self.disjoint_from(off.comparisons.as_ptr(), off.comparisons.len())?;
        self.disjoint_from(off.estops.as_ptr(), off.estops.len())?;
        self.disjoint_from(off.choices.as_ptr(), off.choices.len())?;
        let trajectories = off
            .comparisons
            .iter()
            .flat_map(|d| [&d.a, &d.b])
            .chain(off.estops.iter());
        for t in trajectories {
            self.disjoint_from(t.cells, t.n_cells)?;
            self.disjoint_from(t.actions, t.n_actions)?;
        }
        for set in off.choices {
            self.disjoint_from(set.options, set.n_options)?;
        }
        Ok(())
    }

    /// The scratch's bytes.
    pub(crate) fn span(&self) -> Span {
        (self.start, self.end - self.start)
    }

    /// Refuse a caller buffer of the call that shares bytes with the scratch.
    pub(crate) fn disjoint_from<T>(&self, p: *const T, len: usize) -> FfiResult<()> {
        if overlaps(self.span(), span(p, len)) {
            Err(bf_status::Parameter)
        } else {
            Ok(())
        }
    }

    /// The next `n` values of `T`, each set to `fill`.
    pub(crate) fn take<'a, T: Copy>(&mut self, n: usize, fill: T) -> FfiResult<&'a mut [T]> {
        const { assert!(align_of::<T>() <= 8) };
        let bytes = region_bytes::<T>(n)?;
        if bytes > self.end - self.at as usize {
            return Err(bf_status::BufferTooSmall);
        }
        let p = self.at.cast::<T>();
        // SAFETY: `p` is 8-aligned (the buffer was, and every region is a
        // multiple of 8 bytes), `n` values fit before `end` (checked), the
        // caller lends the bytes for the call, and no earlier region overlaps.
        // Every value is written before the slice is formed.
        let s = unsafe {
            for i in 0..n {
                p.add(i).write(fill);
            }
            self.at = self.at.add(bytes);
            core::slice::from_raw_parts_mut(p, n)
        };
        Ok(s)
    }

    /// The learner's belief, prepared in the next region.
    fn belief<'a>(&mut self, b: &Bound<'_>) -> FfiResult<active::Belief<'a>> {
        let blocks = active::blocks_needed(b.thetas.len());
        let storage = self.take(blocks, HypBlock::EMPTY)?;
        Ok(active::Belief::rewards(b.thetas, b.logw, storage)?)
    }

    /// The demonstration estimator's sampler for `samples` trajectories from
    /// each of `n_starts` starts on `world`, in the next regions (those
    /// [`sampler_bytes`] counts after the belief).
    fn sampler<'a>(
        &mut self,
        world: &World,
        n_starts: usize,
        samples: usize,
    ) -> FfiResult<DemoScratch<'a>> {
        let k = demo_samples(n_starts, samples)?;
        Ok(DemoScratch {
            lanes: self.take(active::demo_lanes_len(world), [0.0; betafit::math::LANES])?,
            samples: self.take(k, DemoSample::EMPTY)?,
            steps: self.take(k * world.horizon(), 0u16)?,
            results: self.take(n_starts, DemoEig::default())?,
        })
    }
}

/// Offers of nothing (every pointer NULL, every count 0).
const NO_OFFERS: bf_offers = bf_offers {
    starts: core::ptr::null(),
    n_starts: 0,
    samples: 0,
    demonstration_cost: 0.0,
    comparisons: core::ptr::null(),
    n_comparisons: 0,
    comparison_cost: 0.0,
    estops: core::ptr::null(),
    n_estops: 0,
    estop_cost: 0.0,
    choices: core::ptr::null(),
    n_choices: 0,
    choice_cost: 0.0,
};

/// Choose the comparison of largest expected information gain (exact, with
/// the learner's comparison beta) among `n_candidates` designs; ties go to
/// the first. `scratch` (8-aligned, `bf_learner_selection_scratch_size`
/// bytes) holds the prepared belief for the call. The posterior is unchanged.
/// (`bf_learner_select` with only these comparisons, at unit cost.)
#[no_mangle]
pub unsafe extern "C" fn bf_learner_select_comparison(
    learner: *const bf_learner,
    candidates: *const bf_comparison,
    n_candidates: usize,
    scratch: *mut c_void,
    scratch_size: usize,
    out: *mut bf_selection,
) -> bf_status {
    let offers = bf_offers {
        comparisons: candidates,
        n_comparisons: n_candidates,
        comparison_cost: 1.0,
        ..NO_OFFERS
    };
    // SAFETY: the caller's guarantees, forwarded (no starts offered).
    status(unsafe { select_with::<false>(learner, &offers, 0, scratch, scratch_size, out) })
}

/// Choose the e-stop design (a robot trajectory to show) of largest expected
/// information gain (exact, with the learner's e-stop beta) among
/// `n_candidates`; ties go to the first. Scratch as `bf_learner_select_comparison`.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_select_estop(
    learner: *const bf_learner,
    candidates: *const bf_trajectory,
    n_candidates: usize,
    scratch: *mut c_void,
    scratch_size: usize,
    out: *mut bf_selection,
) -> bf_status {
    let offers = bf_offers {
        estops: candidates,
        n_estops: n_candidates,
        estop_cost: 1.0,
        ..NO_OFFERS
    };
    // SAFETY: the caller's guarantees, forwarded (no starts offered).
    status(unsafe { select_with::<false>(learner, &offers, 0, scratch, scratch_size, out) })
}

// ---------------------------------------------------------------------------
// Demonstrations

/// The EIG estimate of a demonstration from one start state.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_demo_eig {
    /// Mean of the Monte Carlo KL terms, nats (MODEL.md §9).
    pub eig: f32,
    /// Its standard error (`sd / sqrt(samples)`; infinite for one sample).
    pub std_error: f32,
}

/// `starts * samples`, the estimator's trajectories (`Parameter` for none).
fn demo_samples(n_starts: usize, samples: usize) -> FfiResult<usize> {
    if samples == 0 || n_starts == 0 {
        return Err(bf_status::Parameter);
    }
    if n_starts > u16::MAX as usize {
        return Err(bf_status::Capacity);
    }
    n_starts.checked_mul(samples).ok_or(bf_status::Capacity)
}

/// Scratch bytes of a demonstration selection: the belief, the sampler's
/// lanes, `k` samples with `T` steps each, one estimate per start.
fn demo_selection_bytes(b: &Bound<'_>, n_starts: usize, samples: usize) -> FfiResult<usize> {
    sampler_bytes(b.thetas.len(), &b.world, n_starts, samples)
}

/// [`demo_selection_bytes`] for a belief of `n` hypotheses on `world`.
fn sampler_bytes(n: usize, world: &World, n_starts: usize, samples: usize) -> FfiResult<usize> {
    let k = demo_samples(n_starts, samples)?;
    let steps = k.checked_mul(world.horizon()).ok_or(bf_status::Capacity)?;
    total(&[
        belief_bytes(n),
        region_bytes::<Lanes>(active::demo_lanes_len(world)),
        region_bytes::<DemoSample>(k),
        region_bytes::<u16>(steps),
        region_bytes::<DemoEig>(n_starts),
    ])
}

/// Bytes of scratch `bf_learner_select_demonstration` needs for `n_starts`
/// start states with `samples` Monte Carlo samples each (8-aligned; about
/// 115 KB of sampler lanes on the paper's world plus `(104 + 2 T)` bytes per
/// sample, so a host's call rather than a small firmware's).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_demo_selection_scratch_size(
    learner: *const bf_learner,
    n_starts: usize,
    samples: usize,
    out_bytes: *mut usize,
) -> bf_status {
    let bytes = |b: &Bound<'_>| demo_selection_bytes(b, n_starts, samples);
    // SAFETY: the caller guarantees `learner` and `out_bytes`.
    status(unsafe { query(bind_ref(learner), out_bytes, bytes) })
}

/// Choose the start state whose demonstration has the largest estimated
/// expected information gain (MODEL.md §9: the Rao-Blackwellised Monte Carlo
/// estimator with `samples` trajectories per start, `BF_DEFAULT_SAMPLES` in
/// the spec; the learner's demonstration beta); ties go to the first.
/// Deterministic for a `seed`: the same as the Rust `active::select` over the
/// same starts with `SplitMix64::new(seed)`. `scratch` (8-aligned,
/// `bf_learner_demo_selection_scratch_size` bytes) holds the belief and the
/// sampler. `eigs` receives every start's estimate when `eigs_len > 0`
/// (then `eigs_len >= n_starts`); NULL with 0 when not wanted.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_select_demonstration(
    learner: *const bf_learner,
    starts: *const bf_cell,
    n_starts: usize,
    samples: usize,
    seed: u64,
    scratch: *mut c_void,
    scratch_size: usize,
    eigs: *mut bf_demo_eig,
    eigs_len: usize,
    out: *mut bf_selection,
) -> bf_status {
    status((|| {
        check_ptr(out)?;
        if n_starts == 0 {
            return Err(bf_status::NoCandidates);
        }
        // The count before the array: an absurd one is `Capacity` (as in
        // `demo_samples`).
        counted::<bf_cell>(n_starts, u16::MAX as usize, bf_status::Capacity)?;
        // SAFETY: the caller guarantees `n_starts` cells.
        let starts_in = unsafe { slice(starts, n_starts) }?;
        if eigs_len != 0 {
            check_ptr(eigs)?;
        }
        if eigs_len != 0 && eigs_len < n_starts {
            return Err(bf_status::BufferTooSmall);
        }
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind_ref(learner) }?;
        // The starts are read after the estimates are written.
        disjoint(
            &[span(eigs, eigs_len), span(out, 1), span(starts, n_starts)],
            &b.held(),
        )?;
        // SAFETY: the caller guarantees `eigs_len` writable estimates, disjoint
        // from the learner (checked).
        let eigs_out = unsafe { slice_mut(eigs, eigs_len) }?;
        if starts_in.iter().any(|&s| s as usize >= b.world.cells()) {
            return Err(bf_status::StartOutOfRange);
        }
        let needed = demo_selection_bytes(&b, n_starts, samples)?;
        // SAFETY: the caller lends `scratch_size` bytes of scratch.
        let mut sc = unsafe { Scratch::new(&b, scratch, scratch_size, needed) }?;
        sc.disjoint_from(starts, n_starts)?;
        sc.disjoint_from(eigs, eigs_len)?;
        sc.disjoint_from(out, 1)?;
        let belief = sc.belief(&b)?;
        let mut ds = sc.sampler(&b.world, n_starts, samples)?;
        let offers = [Offer::new(Candidates::Demonstrations {
            starts: starts_in,
            samples,
        })];
        let mut rng = SplitMix64::new(seed);
        let sel = active::select(
            &b.world,
            &belief,
            &b.h.betas,
            &offers,
            Some(&mut ds),
            &mut rng,
        )?;
        for (o, r) in eigs_out.iter_mut().zip(ds.results.iter()) {
            *o = bf_demo_eig {
                eig: r.eig,
                std_error: r.std_error,
            };
        }
        let mut best_eig = [-1.0; 4];
        for (slot, b) in best_eig.iter_mut().zip(sel.best.iter()) {
            if let Some(b) = b {
                *slot = b.eig;
            }
        }
        let chosen = bf_selection {
            kind: sel.kind.index() as u32,
            index: sel.index as u32,
            eig: sel.eig,
            best_eig,
        };
        // SAFETY: the caller guarantees `out`.
        unsafe { put(out, chosen) }
    })())
}

// ---------------------------------------------------------------------------
// Candidate trajectories

/// A start cell that asks for a uniformly drawn non-goal cell for each
/// trajectory (`start` of `bf_learner_generate_trajectories`). No cell of a
/// world is this value (`BF_MAX_CELLS` < 65535).
pub const BF_START_RANDOM: bf_cell = u16::MAX;

const _: () = assert!(BF_START_RANDOM as usize >= super::BF_MAX_CELLS);

/// Scratch bytes of generating `k` trajectories.
fn generate_bytes(b: &Bound<'_>, k: usize) -> FfiResult<usize> {
    if k == 0 {
        return Err(bf_status::Parameter);
    }
    if k > u16::MAX as usize {
        return Err(bf_status::Capacity);
    }
    total(&[
        belief_bytes(b.thetas.len()),
        region_bytes::<Lanes>(active::demo_lanes_len(&b.world)),
        region_bytes::<DemoSample>(k),
        region_bytes::<Trajectory>(k),
    ])
}

/// Bytes of scratch `bf_learner_generate_trajectories` needs for
/// `n_trajectories` trajectories (8-aligned).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_generate_scratch_size(
    learner: *const bf_learner,
    n_trajectories: usize,
    out_bytes: *mut usize,
) -> bf_status {
    let bytes = |b: &Bound<'_>| generate_bytes(b, n_trajectories);
    // SAFETY: the caller guarantees `learner` and `out_bytes`.
    status(unsafe { query(bind_ref(learner), out_bytes, bytes) })
}

/// Candidate designs (MODEL.md §9): `n_trajectories` trajectories sampled
/// from the soft policies, at rationality `beta_gen`, of hypotheses drawn
/// from the learner's posterior, each from `start` or, with
/// `BF_START_RANDOM`, from a uniformly drawn non-goal cell (in a world of
/// one cell, the goal: trajectories of no transitions). Trajectory `j`
/// is written as `cells[j * (T + 1) ..]` (`L + 1` cells), `actions[j * T ..]`
/// (`L` actions) and `n_actions[j] = L`, so `cells_len >= n (T + 1)` and
/// `actions_len >= n T`; `T` is the world's horizon. Pair them into
/// `bf_comparison`s or show them as e-stop designs. Deterministic for a
/// `seed` (the Rust `active::generate_trajectories` with
/// `SplitMix64::new(seed)`); scratch as `bf_learner_generate_scratch_size`.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_generate_trajectories(
    learner: *const bf_learner,
    beta_gen: f32,
    start: bf_cell,
    seed: u64,
    scratch: *mut c_void,
    scratch_size: usize,
    cells: *mut bf_cell,
    cells_len: usize,
    actions: *mut u8,
    actions_len: usize,
    n_actions: *mut usize,
    n_trajectories: usize,
) -> bf_status {
    status((|| {
        super::check_beta(beta_gen)?;
        // SAFETY: the caller guarantees `learner`.
        let b = unsafe { bind_ref(learner) }?;
        let needed = generate_bytes(&b, n_trajectories)?;
        let horizon = b.world.horizon();
        let start = match start {
            BF_START_RANDOM => None,
            s if (s as usize) < b.world.cells() => Some(s as usize),
            _ => return Err(bf_status::StartOutOfRange),
        };
        if cells_len < n_trajectories * (horizon + 1) || actions_len < n_trajectories * horizon {
            return Err(bf_status::BufferTooSmall);
        }
        let outputs = [
            span(cells, cells_len),
            span(actions, actions_len),
            span(n_actions, n_trajectories),
        ];
        disjoint(&outputs, &b.held())?;
        // SAFETY: the caller guarantees `cells_len` writable cells, disjoint
        // from the learner and from the other outputs (checked).
        let cells_out = unsafe { slice_mut(cells, cells_len) }?;
        // SAFETY: the caller guarantees `actions_len` writable actions.
        let actions_out = unsafe { slice_mut(actions, actions_len) }?;
        // SAFETY: the caller guarantees `n_trajectories` writable lengths.
        let lens_out = unsafe { slice_mut(n_actions, n_trajectories) }?;
        // SAFETY: the caller lends `scratch_size` bytes of scratch.
        let mut sc = unsafe { Scratch::new(&b, scratch, scratch_size, needed) }?;
        sc.disjoint_from(cells, cells_len)?;
        sc.disjoint_from(actions, actions_len)?;
        sc.disjoint_from(n_actions, n_trajectories)?;
        let belief = sc.belief(&b)?;
        let mut ds = DemoScratch {
            lanes: sc.take(
                active::demo_lanes_len(&b.world),
                [0.0; betafit::math::LANES],
            )?,
            samples: sc.take(n_trajectories, DemoSample::EMPTY)?,
            steps: &mut [],
            results: &mut [],
        };
        let trajs = sc.take(n_trajectories, Trajectory::at(0))?;
        let mut rng = SplitMix64::new(seed);
        active::generate_trajectories(
            &b.world, &belief, beta_gen, start, &mut ds, &mut rng, trajs,
        )?;
        for (j, (t, n)) in trajs.iter().zip(lens_out).enumerate() {
            // In range: the lengths were checked above (get_mut: no panic path).
            let c = cells_out.get_mut(j * (horizon + 1)..).unwrap_or(&mut []);
            for (d, s) in c.iter_mut().zip(t.states()) {
                *d = *s;
            }
            let a = actions_out.get_mut(j * horizon..).unwrap_or(&mut []);
            for (d, s) in a.iter_mut().zip(t.actions()) {
                *d = *s;
            }
            *n = t.len();
        }
        Ok(())
    })())
}

// ---------------------------------------------------------------------------
// Every feedback type at once

/// A general-choice design: the options' features (1 to `BF_MAX_OPTIONS`).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct bf_choice_set {
    /// The options.
    pub options: *const super::bf_features,
    /// Their number.
    pub n_options: usize,
}

/// The designs offered to `bf_learner_select`, per feedback type, with the
/// cost of asking one (seconds of the person's time or any unit; EIG per
/// unit cost is maximised). A type with no designs is not offered and its
/// other fields are ignored, so a zeroed struct offers nothing.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct bf_offers {
    /// Demonstration start cells.
    pub starts: *const bf_cell,
    /// Their number.
    pub n_starts: usize,
    /// Monte Carlo samples per start (`>= 1` when starts are offered).
    pub samples: usize,
    /// Cost of a demonstration (`> 0` when offered).
    pub demonstration_cost: f32,
    /// Comparison designs.
    pub comparisons: *const bf_comparison,
    /// Their number.
    pub n_comparisons: usize,
    /// Cost of a comparison.
    pub comparison_cost: f32,
    /// E-stop designs (robot trajectories to show).
    pub estops: *const bf_trajectory,
    /// Their number.
    pub n_estops: usize,
    /// Cost of an e-stop question.
    pub estop_cost: f32,
    /// General-choice designs.
    pub choices: *const bf_choice_set,
    /// Their number.
    pub n_choices: usize,
    /// Cost of a choice question.
    pub choice_cost: f32,
}

/// A cost that can divide an EIG: finite and positive.
fn check_cost(cost: f32) -> FfiResult<()> {
    if cost.is_finite() && cost > 0.0 {
        Ok(())
    } else {
        Err(bf_status::Parameter)
    }
}

/// Copy a choice set's options into `out` (validated); their number.
///
/// # Safety
/// `set`'s pointer is valid for its length.
unsafe fn choice_options(
    set: &bf_choice_set,
    out: &mut [betafit::world::Features; super::BF_MAX_OPTIONS],
) -> FfiResult<usize> {
    // SAFETY: forwarded.
    unsafe { super::options(set.options, set.n_options, out) }
}

/// The designs of a `bf_offers`, read and validated.
pub(crate) struct Offered<'o> {
    starts: &'o [u16],
    samples: usize,
    comparisons: &'o [bf_comparison],
    estops: &'o [bf_trajectory],
    choices: &'o [bf_choice_set],
    /// Per type (demonstration, comparison, e-stop, choice): designs and cost.
    costs: [(usize, f32); 4],
}

impl Offered<'_> {
    /// The offered feedback types (those with designs), as `BF_FEEDBACK_*`.
    pub(crate) fn kinds(&self) -> impl Iterator<Item = usize> + '_ {
        self.costs
            .iter()
            .enumerate()
            .filter(|(_, c)| c.0 > 0)
            .map(|(k, _)| k)
    }

    /// Scratch bytes for a belief of `n` hypotheses: the belief, and the
    /// demonstration sampler when starts are offered.
    pub(crate) fn bytes(&self, n: usize, world: &World) -> FfiResult<usize> {
        if self.starts.is_empty() {
            belief_bytes(n)
        } else {
            sampler_bytes(n, world, self.starts.len(), self.samples)
        }
    }
}

/// Read `offers` and validate every design on `world` (costs, starts,
/// trajectories, options), before any work.
///
/// # Safety
/// The offered arrays are valid for their lengths, with their trajectories'
/// and option sets' arrays.
pub(crate) unsafe fn offered<'o>(o: &'o bf_offers, world: &World) -> FfiResult<Offered<'o>> {
    // The counts before the arrays: an absurd count (`SIZE_MAX`) is
    // `Capacity` (an index must fit a `bf_selection`), not the slice's status.
    let (max, over) = (u32::MAX as usize, bf_status::Capacity);
    counted::<bf_cell>(o.n_starts, max, over)?;
    counted::<bf_comparison>(o.n_comparisons, max, over)?;
    counted::<bf_trajectory>(o.n_estops, max, over)?;
    counted::<bf_choice_set>(o.n_choices, max, over)?;
    // SAFETY: the caller guarantees each offered array.
    let off = unsafe {
        Offered {
            starts: slice(o.starts, o.n_starts)?,
            samples: o.samples,
            comparisons: slice(o.comparisons, o.n_comparisons)?,
            estops: slice(o.estops, o.n_estops)?,
            choices: slice(o.choices, o.n_choices)?,
            costs: [
                (o.n_starts, o.demonstration_cost),
                (o.n_comparisons, o.comparison_cost),
                (o.n_estops, o.estop_cost),
                (o.n_choices, o.choice_cost),
            ],
        }
    };
    if off.kinds().next().is_none() {
        return Err(bf_status::NoCandidates);
    }
    for (n, cost) in off.costs {
        if n > 0 {
            check_cost(cost)?;
        }
    }
    if !off.starts.is_empty() {
        demo_samples(off.starts.len(), off.samples)?;
    }
    if off.starts.iter().any(|&s| s as usize >= world.cells()) {
        return Err(bf_status::StartOutOfRange);
    }
    for d in off.comparisons {
        // SAFETY: the caller guarantees each design's arrays.
        let (ta, tb) = unsafe { (trajectory(&d.a)?, trajectory(&d.b)?) };
        world.check(&ta)?;
        world.check(&tb)?;
    }
    for t in off.estops {
        // SAFETY: the caller guarantees each trajectory's arrays.
        world.check(&unsafe { trajectory(t) }?)?;
    }
    let mut opts = [betafit::world::Features::ZERO; super::BF_MAX_OPTIONS];
    for set in off.choices {
        // SAFETY: the caller guarantees each set's options.
        unsafe { choice_options(set, &mut opts) }?;
    }
    Ok(off)
}

/// The running choice of a selection: each type's best EIG and the best EIG
/// per unit cost (ties: the first considered).
struct Chooser {
    costs: [(usize, f32); 4],
    best: [Option<f32>; 4],
    /// Kind, index, EIG and EIG per unit cost, the last in f64 (as
    /// `active::select`): in f32 a tiny positive cost makes every design of
    /// its type +inf, all tied, and the first would win.
    chosen: Option<(usize, usize, f32, f64)>,
}

impl Chooser {
    fn new(off: &Offered<'_>) -> Self {
        Chooser {
            costs: off.costs,
            best: [None; 4],
            chosen: None,
        }
    }

    fn consider(&mut self, kind: usize, index: usize, eig: f32) {
        let cost = self.costs.get(kind).map_or(1.0, |c| c.1);
        if let Some(slot) = self.best.get_mut(kind) {
            if slot.is_none_or(|b| eig > b) {
                *slot = Some(eig);
            }
        }
        let score = f64::from(eig) / f64::from(cost);
        if self.chosen.is_none_or(|c| score > c.3) {
            self.chosen = Some((kind, index, eig, score));
        }
    }

    fn finish(self) -> FfiResult<bf_selection> {
        let (kind, index, eig, _) = self.chosen.ok_or(bf_status::NoCandidates)?;
        Ok(bf_selection {
            kind: kind as u32,
            index: index as u32,
            eig,
            best_eig: self.best.map(|b| b.unwrap_or(-1.0)),
        })
    }
}

/// Score the offered demonstration starts by the Monte Carlo estimator with
/// rationality `betas[0]`, the sampler in the next regions of `sc`.
fn score_demonstrations(
    world: &World,
    belief: &active::Belief<'_>,
    betas: &[f32; 4],
    off: &Offered<'_>,
    seed: u64,
    sc: &mut Scratch,
    ch: &mut Chooser,
) -> FfiResult<()> {
    if off.starts.is_empty() {
        return Ok(());
    }
    let mut ds = sc.sampler(world, off.starts.len(), off.samples)?;
    let mut rng = SplitMix64::new(seed);
    let (starts, m, beta) = (off.starts, off.samples, betas[0]);
    active::eig_demonstrations(world, belief, beta, starts, m, &mut ds, &mut rng)?;
    for (j, r) in ds.results.iter().enumerate() {
        ch.consider(0, j, r.eig);
    }
    Ok(())
}

/// Score the offered comparisons, e-stops and choices exactly with
/// rationality `betas[type]`.
///
/// # Safety
/// As [`offered`], which validated `off`.
unsafe fn score_exact(
    world: &World,
    belief: &active::Belief<'_>,
    betas: &[f32; 4],
    off: &Offered<'_>,
    ch: &mut Chooser,
) -> FfiResult<()> {
    for (j, d) in off.comparisons.iter().enumerate() {
        // SAFETY: forwarded (validated by `offered`).
        let (ta, tb) = unsafe { (trajectory(&d.a)?, trajectory(&d.b)?) };
        ch.consider(
            1,
            j,
            active::eig_comparison(world, belief, betas[1], &ta, &tb)?,
        );
    }
    for (j, t) in off.estops.iter().enumerate() {
        // SAFETY: forwarded (validated by `offered`).
        let t = unsafe { trajectory(t) }?;
        ch.consider(2, j, active::eig_estop(world, belief, betas[2], &t)?);
    }
    let mut opts = [betafit::world::Features::ZERO; super::BF_MAX_OPTIONS];
    for (j, set) in off.choices.iter().enumerate() {
        // SAFETY: forwarded (validated by `offered`).
        let n = unsafe { choice_options(set, &mut opts) }?;
        let options = opts.get(..n).unwrap_or(&[]);
        ch.consider(3, j, active::eig_choice(world, belief, betas[3], options)?);
    }
    Ok(())
}

/// Score every validated design against `belief` with rationality
/// `betas[type]` and choose the best EIG per unit cost (ties: earlier type,
/// earlier design); the demonstration sampler comes from `sc`. With
/// `DEMOS = false` starts are not scored and the estimator is not linked
/// (the comparison and e-stop selections, which firmware uses).
///
/// # Safety
/// As [`offered`], which validated `off`.
pub(crate) unsafe fn choose_among<const DEMOS: bool>(
    world: &World,
    belief: &active::Belief<'_>,
    betas: &[f32; 4],
    off: &Offered<'_>,
    seed: u64,
    sc: &mut Scratch,
) -> FfiResult<bf_selection> {
    let mut ch = Chooser::new(off);
    if DEMOS {
        score_demonstrations(world, belief, betas, off, seed, sc, &mut ch)?;
    }
    // SAFETY: forwarded.
    unsafe { score_exact(world, belief, betas, off, &mut ch) }?;
    ch.finish()
}

/// Bytes of scratch `bf_learner_select` needs for these offers (8-aligned):
/// the prepared belief, and the demonstration sampler when starts are
/// offered (then as `bf_learner_demo_selection_scratch_size`).
#[no_mangle]
pub unsafe extern "C" fn bf_learner_select_scratch_size(
    learner: *const bf_learner,
    offers: *const bf_offers,
    out_bytes: *mut usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `offers`.
        let o = unsafe { super::read(offers) }?;
        let bytes = |b: &Bound<'_>| {
            // SAFETY: the caller guarantees the offered arrays.
            unsafe { offered(o, &b.world) }?.bytes(b.thetas.len(), &b.world)
        };
        // SAFETY: the caller guarantees `learner` and `out_bytes`.
        unsafe { query(bind_ref(learner), out_bytes, bytes) }
    })())
}

/// Choose the question of largest EIG per unit cost among every offered
/// design of every type (MODEL.md §9), each type scored with the learner's
/// beta for it: demonstrations by the Monte Carlo estimator (seeded by
/// `seed`), the others exactly. Ties go to the earlier type (demonstration,
/// comparison, e-stop, choice) and the earlier design. `out->kind` and
/// `out->index` name the chosen design (an index into that type's array),
/// `out->eig` is its EIG and `out->best_eig` each offered type's best EIG
/// (-1 for types not offered), so a study can log why it asked what it
/// asked. The same choice as the Rust `active::select` over the same offers.
/// Every design is validated before any work; the learner is unchanged.
#[no_mangle]
pub unsafe extern "C" fn bf_learner_select(
    learner: *const bf_learner,
    offers: *const bf_offers,
    seed: u64,
    scratch: *mut c_void,
    scratch_size: usize,
    out: *mut bf_selection,
) -> bf_status {
    // SAFETY: the caller's guarantees, forwarded.
    status(unsafe { select_with::<true>(learner, offers, seed, scratch, scratch_size, out) })
}

/// [`bf_learner_select`]; with `DEMOS = false` for offers without starts.
///
/// # Safety
/// As [`bf_learner_select`].
unsafe fn select_with<const DEMOS: bool>(
    learner: *const bf_learner,
    offers: *const bf_offers,
    seed: u64,
    scratch: *mut c_void,
    scratch_size: usize,
    out: *mut bf_selection,
) -> FfiResult<()> {
    check_ptr(out)?;
    // SAFETY: the caller guarantees `offers`.
    let o = unsafe { super::read(offers) }?;
    // SAFETY: the caller guarantees `learner`.
    let b = unsafe { bind_ref(learner) }?;
    // SAFETY: the caller guarantees the offered arrays.
    let off = unsafe { offered(o, &b.world) }?;
    let needed = off.bytes(b.thetas.len(), &b.world)?;
    outside(out, 1, &b.held())?;
    // SAFETY: the caller lends `scratch_size` bytes of scratch.
    let mut sc = unsafe { Scratch::new(&b, scratch, scratch_size, needed) }?;
    // SAFETY: validated by `offered` above.
    unsafe { sc.disjoint_from_offers(offers, &off) }?;
    sc.disjoint_from(out, 1)?;
    let belief = sc.belief(&b)?;
    let betas = &b.h.betas;
    // SAFETY: validated by `offered` above.
    let sel = unsafe { choose_among::<DEMOS>(&b.world, &belief, betas, &off, seed, &mut sc) }?;
    // SAFETY: the caller guarantees `out`.
    unsafe { put(out, sel) }
}
