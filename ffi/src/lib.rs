//! # betafit-ffi
//!
//! The C ABI of [`betafit`] (`include/betafit.h`, generated from this
//! crate by cbindgen), built as `libbetafit_ffi.a` and `libbetafit_ffi.so`.
//! The core crate has no raw pointer and no panic handler; this crate adds both,
//! the way rustls-ffi wraps rustls.
//!
//! This is the only crate that sees raw pointers: every entry point turns its
//! pointers into references and slices through the helpers below (one null,
//! alignment and length check each), validates the values with the core's
//! checks, and only then calls the core. Nothing in the core knows it is
//! called from C.
//!
//! Conventions (after rustls-ffi): names are `bf_<object>_<verb>`; every
//! fallible function returns a [`bf_status`] (`BF_STATUS_OK` = 0, one value
//! per distinct failure, never renumbered); outputs are out-parameters written
//! only on success; inputs are `const` pointers; every buffer pointer is
//! followed by its length (`<buffer>_len` or `n_<items>` in elements of the
//! pointed type, `<buffer>_size` in bytes of a `void *` buffer); a buffer of length
//! 0 may be NULL; a length no buffer can have gets the status of its own rule
//! (a count limit, a length that must match) or `BF_STATUS_PARAMETER` ([`slice`]).
//! A failed call changes nothing the caller can observe (the
//! learner's workspace is scratch and not part of its state). No caller buffer
//! may share a byte with an object of the call (its struct or lent storage)
//! or with another output of the call (`disjoint`, checked before anything
//! is written; `BF_STATUS_PARAMETER` otherwise).
//!
//! Objects live in caller memory as arrays of `u64` words whose size and
//! alignment are asserted below against the Rust types, so that C can write
//! `static bf_learner learner;`. The library never allocates.
#![no_std]
#![warn(missing_docs)]
#![allow(unsafe_code)]
// These functions are called from C, which has no notion of a safe function: the
// pointer contract is stated once, in the header's preamble (cbindgen.toml) and
// in this module's docs, rather than in a `# Safety` section per function.
#![allow(clippy::missing_safety_doc)]

// Hosts link std for its panic handler (the staticlib and cdylib need one).
// Bare-metal targets get a halting panic handler unless the firmware brings
// its own (feature `panic-handler`).
#[cfg(not(target_os = "none"))]
extern crate std;

#[cfg(all(target_os = "none", feature = "panic-handler"))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

pub mod calibration;
pub mod crc32;
/// cbindgen:ignore
pub(crate) mod image;
pub mod learner;
pub mod marginal;
/// cbindgen:ignore
pub(crate) mod object;
pub mod person;
pub mod policy_cache;
/// cbindgen:ignore
pub(crate) mod record;
/// cbindgen:ignore
pub(crate) mod reward_learner;
pub mod selection;
pub mod world;

pub use calibration::*;
pub use crc32::bf_crc32;
pub use learner::*;
pub use marginal::*;
pub use person::*;
pub use policy_cache::*;
pub use selection::*;
pub use world::*;

use betafit::error::Error;
use betafit::world::Features;
use core::ffi::c_char;
use core::mem::size_of;
use glam::Vec4;

/// The result of every fallible call. Values are part of the ABI and are
/// never renumbered; new failures get new numbers at the end.
#[allow(non_camel_case_types)]
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum bf_status {
    /// Success.
    Ok = 0,
    /// A required pointer was NULL.
    NullPointer = 1,
    /// A pointer was not aligned for its type (objects: 8 bytes; storage: 8).
    Misaligned = 2,
    /// A caller buffer is shorter than needed.
    BufferTooSmall = 3,
    /// Two lengths that must agree do not.
    LengthMismatch = 4,
    /// The object was never initialised (its tag is not a betafit tag).
    NotInitialised = 5,
    /// The object is of another kind (a world passed as a learner, ...).
    WrongKind = 6,
    /// The object (a learner, calibration set or marginal learner) was copied
    /// or moved after its `_init`: it remembers its own address.
    Moved = 7,
    /// The grid is empty or larger than 16 x 16.
    GridSize = 8,
    /// The colour map does not have one entry per cell.
    ColourMapLength = 9,
    /// A colour outside 0 to 3.
    Colour = 10,
    /// The goal cell is outside the grid.
    GoalOutOfRange = 11,
    /// Transition noise not a finite value in [0, 1].
    Noise = 12,
    /// Horizon zero or above `BF_MAX_HORIZON`.
    Horizon = 13,
    /// A reward, feature, weight or option that is NaN or infinite.
    NotFinite = 14,
    /// A rationality beta that is NaN, infinite, negative, or outside
    /// `{0} U [BF_BETA_MIN, BF_BETA_MAX]`.
    BadBeta = 15,
    /// A discount or bias parameter out of its range.
    BadDiscount = 16,
    /// A trajectory with no cells, or `n_cells != n_actions + 1`.
    TrajectoryShape = 17,
    /// A trajectory longer than the world's horizon (or `BF_MAX_HORIZON`).
    TrajectoryTooLong = 18,
    /// A cell outside the grid.
    CellOutOfRange = 19,
    /// An action outside 0 to 3.
    ActionOutOfRange = 20,
    /// A step after the goal was entered (the goal is terminal).
    StepAfterGoal = 21,
    /// A transition that the dynamics cannot produce.
    ImpossibleTransition = 22,
    /// A choice, preference or stop index outside its options.
    ChoiceOutOfRange = 23,
    /// A choice set with no options or more than `BF_MAX_OPTIONS` (more than
    /// `BF_MAX_CALIBRATION_OPTIONS` for a calibration choice).
    OptionCount = 24,
    /// No hypotheses, or more than `BF_MAX_HYPOTHESES`.
    HypothesisCount = 25,
    /// A start cell outside the grid.
    StartOutOfRange = 26,
    /// A fixed capacity would be exceeded (see the function's docs).
    Capacity = 27,
    /// A parameter outside its documented range.
    Parameter = 28,
    /// A feedback type outside `BF_FEEDBACK_*`.
    BadFeedbackType = 29,
    /// A finite value beyond `BF_MAX_MAGNITUDE`, where the library cannot
    /// guarantee finite posteriors.
    Magnitude = 30,
    /// An object or the storage lent to it was changed outside the library
    /// (values the library never writes found in it: a NaN weight, an
    /// out-of-range count, a calibration record it did not write).
    StorageCorrupt = 31,
    /// Not a learner image, or an image whose contents are invalid.
    BadImage = 32,
    /// An image of another format version.
    VersionMismatch = 33,
    /// An image of a learner with another world, hypothesis count or hypotheses.
    ConfigMismatch = 34,
    /// An image whose CRC-32 does not match its contents.
    CrcMismatch = 35,
    /// An image whose length is not the length it records (truncated or padded).
    ImageLength = 36,
    /// A calibration set with no observations.
    EmptyCalibration = 37,
    /// A calibration set mixing feedback types.
    MixedFeedback = 38,
    /// Beta bounds not finite with `0 < beta_min < beta_max`.
    BetaBounds = 39,
    /// A beta grid of fewer than two points.
    BetaGridPoints = 40,
    /// Query selection was offered no candidate design.
    NoCandidates = 41,
    /// An answer of another feedback type than its question, or a
    /// demonstration from another start cell.
    AnswerMismatch = 42,
}

impl bf_status {
    /// Every status, in numeric order (for `bf_status_str` and tests).
    ///
    /// cbindgen:ignore
    pub const ALL: [bf_status; 43] = [
        bf_status::Ok,
        bf_status::NullPointer,
        bf_status::Misaligned,
        bf_status::BufferTooSmall,
        bf_status::LengthMismatch,
        bf_status::NotInitialised,
        bf_status::WrongKind,
        bf_status::Moved,
        bf_status::GridSize,
        bf_status::ColourMapLength,
        bf_status::Colour,
        bf_status::GoalOutOfRange,
        bf_status::Noise,
        bf_status::Horizon,
        bf_status::NotFinite,
        bf_status::BadBeta,
        bf_status::BadDiscount,
        bf_status::TrajectoryShape,
        bf_status::TrajectoryTooLong,
        bf_status::CellOutOfRange,
        bf_status::ActionOutOfRange,
        bf_status::StepAfterGoal,
        bf_status::ImpossibleTransition,
        bf_status::ChoiceOutOfRange,
        bf_status::OptionCount,
        bf_status::HypothesisCount,
        bf_status::StartOutOfRange,
        bf_status::Capacity,
        bf_status::Parameter,
        bf_status::BadFeedbackType,
        bf_status::Magnitude,
        bf_status::StorageCorrupt,
        bf_status::BadImage,
        bf_status::VersionMismatch,
        bf_status::ConfigMismatch,
        bf_status::CrcMismatch,
        bf_status::ImageLength,
        bf_status::EmptyCalibration,
        bf_status::MixedFeedback,
        bf_status::BetaBounds,
        bf_status::BetaGridPoints,
        bf_status::NoCandidates,
        bf_status::AnswerMismatch,
    ];

    /// A static, NUL-terminated message.
    const fn message(self) -> &'static str {
        match self {
            bf_status::Ok => "ok\0",
            bf_status::NullPointer => "a required pointer is NULL\0",
            bf_status::Misaligned => "a pointer is not aligned for its type\0",
            bf_status::BufferTooSmall => "a buffer is shorter than needed\0",
            bf_status::LengthMismatch => "two lengths that must agree do not\0",
            bf_status::NotInitialised => "the object was not initialised\0",
            bf_status::WrongKind => "the object is of another kind\0",
            bf_status::Moved => "the object was copied or moved after initialisation\0",
            bf_status::GridSize => "the grid is empty or larger than 16 x 16\0",
            bf_status::ColourMapLength => "the colour map does not have one entry per cell\0",
            bf_status::Colour => "a colour is outside 0 to 3\0",
            bf_status::GoalOutOfRange => "the goal cell is outside the grid\0",
            bf_status::Noise => "transition noise must be a finite value in [0, 1]\0",
            bf_status::Horizon => "the horizon must be in 1..=64\0",
            bf_status::NotFinite => "a reward, feature, weight or option is NaN or infinite\0",
            bf_status::BadBeta => "beta must be 0 or within [1e-6, 1e6]\0",
            bf_status::BadDiscount => "a discount or bias parameter is out of range\0",
            bf_status::TrajectoryShape => {
                "a trajectory needs n_cells = n_actions + 1, at least one cell\0"
            }
            bf_status::TrajectoryTooLong => "a trajectory is longer than the horizon\0",
            bf_status::CellOutOfRange => "a cell is outside the grid\0",
            bf_status::ActionOutOfRange => "an action is outside 0 to 3\0",
            bf_status::StepAfterGoal => "a step comes after the goal was entered\0",
            bf_status::ImpossibleTransition => "a transition the dynamics cannot produce\0",
            bf_status::ChoiceOutOfRange => "a choice, preference or stop index is out of range\0",
            bf_status::OptionCount => {
                "a choice set must have 1..=65 options (a calibration choice 1..=8)\0"
            }
            bf_status::HypothesisCount => "the number of hypotheses must be in 1..=4096\0",
            bf_status::StartOutOfRange => "the start cell is outside the grid\0",
            bf_status::Capacity => "a fixed capacity would be exceeded\0",
            bf_status::Parameter => "a parameter is outside its documented range\0",
            bf_status::BadFeedbackType => "unknown feedback type\0",
            bf_status::Magnitude => "a value is beyond BF_MAX_MAGNITUDE\0",
            bf_status::StorageCorrupt => {
                "an object or its storage was modified outside the library\0"
            }
            bf_status::BadImage => "not a valid learner image\0",
            bf_status::VersionMismatch => "the image has another format version\0",
            bf_status::ConfigMismatch => {
                "the image belongs to a learner of another configuration\0"
            }
            bf_status::CrcMismatch => "the image's CRC-32 does not match its contents\0",
            bf_status::ImageLength => "the image's length is not the length it records\0",
            bf_status::EmptyCalibration => "the calibration set is empty\0",
            bf_status::MixedFeedback => "a calibration set must hold one feedback type\0",
            bf_status::BetaBounds => "beta bounds must be finite with 0 < beta_min < beta_max\0",
            bf_status::BetaGridPoints => "a beta grid needs at least 2 points\0",
            bf_status::NoCandidates => "no candidate design was offered\0",
            bf_status::AnswerMismatch => "the answer does not fit its question\0",
        }
    }
}

impl From<Error> for bf_status {
    fn from(e: Error) -> Self {
        match e {
            Error::GridSize { .. } => bf_status::GridSize,
            Error::ColourMapLength { .. } => bf_status::ColourMapLength,
            Error::Colour { .. } => bf_status::Colour,
            Error::GoalOutOfRange { .. } => bf_status::GoalOutOfRange,
            Error::Noise => bf_status::Noise,
            Error::Horizon { .. } => bf_status::Horizon,
            Error::NotFinite => bf_status::NotFinite,
            Error::Beta => bf_status::BadBeta,
            Error::Bias => bf_status::BadDiscount,
            Error::TrajectoryShape { .. } => bf_status::TrajectoryShape,
            Error::TrajectoryTooLong { .. } => bf_status::TrajectoryTooLong,
            Error::CellOutOfRange { .. } => bf_status::CellOutOfRange,
            Error::ActionOutOfRange { .. } => bf_status::ActionOutOfRange,
            Error::StepAfterGoal { .. } => bf_status::StepAfterGoal,
            Error::ImpossibleTransition { .. } => bf_status::ImpossibleTransition,
            Error::ChoiceOutOfRange { .. } | Error::StopOutOfRange { .. } => {
                bf_status::ChoiceOutOfRange
            }
            Error::OptionCount { .. } => bf_status::OptionCount,
            Error::BufferTooSmall { .. } => bf_status::BufferTooSmall,
            Error::LengthMismatch { .. } => bf_status::LengthMismatch,
            Error::HypothesisCount { .. } => bf_status::HypothesisCount,
            Error::StartOutOfRange { .. } => bf_status::StartOutOfRange,
            Error::Capacity { .. } => bf_status::Capacity,
            Error::Parameter { .. } => bf_status::Parameter,
            Error::EmptyCalibration => bf_status::EmptyCalibration,
            Error::MixedFeedback => bf_status::MixedFeedback,
            Error::BetaBounds => bf_status::BetaBounds,
            Error::BetaGridPoints { .. } => bf_status::BetaGridPoints,
            Error::NoCandidates => bf_status::NoCandidates,
            Error::AnswerMismatch => bf_status::AnswerMismatch,
            Error::CacheMismatch => bf_status::ConfigMismatch,
        }
    }
}

/// Result of the inner functions: the status of the first failure.
pub(crate) type FfiResult<T> = Result<T, bf_status>;

/// Run the body of an entry point and turn its result into a status.
#[inline(always)]
pub(crate) fn status(r: FfiResult<()>) -> bf_status {
    match r {
        Ok(()) => bf_status::Ok,
        Err(s) => s,
    }
}

/// The static message of a status (NUL-terminated, never NULL); an unknown
/// value gives "unknown status".
#[no_mangle]
pub extern "C" fn bf_status_str(status: u32) -> *const c_char {
    let msg = bf_status::ALL
        .iter()
        .find(|s| **s as u32 == status)
        .map_or("unknown status\0", |s| s.message());
    msg.as_ptr().cast()
}

/// The version of the linked library, "MAJOR.MINOR.PATCH" (static,
/// NUL-terminated): the `BF_VERSION` of the header it was built with, so
/// that `strcmp(bf_version(), BF_VERSION) != 0` finds a program compiled
/// against the header of another version.
#[no_mangle]
pub extern "C" fn bf_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// Major version of the library this header belongs to (`BF_VERSION` is
/// the three as a string). The ABI may change between minor versions while
/// the major version is 0.
pub const BF_VERSION_MAJOR: u32 = 0;
/// Minor version of the library this header belongs to.
pub const BF_VERSION_MINOR: u32 = 1;
/// Patch version of the library this header belongs to.
pub const BF_VERSION_PATCH: u32 = 0;

/// A decimal number, at compile time (0 for anything else).
const fn decimal(s: &str) -> u32 {
    let b = s.as_bytes();
    let mut i = 0;
    let mut n = 0u32;
    while i < b.len() {
        n = n * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    n
}

// The header's version is the package's, which `bf_version` returns; a
// pre-release suffix would not be in `BF_VERSION`.
const _: () = {
    assert!(BF_VERSION_MAJOR == decimal(env!("CARGO_PKG_VERSION_MAJOR")));
    assert!(BF_VERSION_MINOR == decimal(env!("CARGO_PKG_VERSION_MINOR")));
    assert!(BF_VERSION_PATCH == decimal(env!("CARGO_PKG_VERSION_PATCH")));
    assert!(env!("CARGO_PKG_VERSION_PRE").is_empty());
};

// ---------------------------------------------------------------------------
// Limits of the ABI. Literal values (cbindgen evaluates no paths), asserted
// equal to the core's.

/// Largest grid width and height.
pub const BF_MAX_SIDE: usize = 16;
/// Largest number of cells.
pub const BF_MAX_CELLS: usize = 256;
/// Largest horizon (transitions per trajectory).
pub const BF_MAX_HORIZON: usize = 64;
/// Largest number of hypotheses of a learner.
pub const BF_MAX_HYPOTHESES: usize = 4096;
/// Largest number of options of a general choice.
pub const BF_MAX_OPTIONS: usize = 65;
/// Largest number of demonstrations in one `bf_learner_observe_demonstrations` call.
pub const BF_MAX_DEMONSTRATIONS: usize = 8;
/// Number of feedback types.
pub const BF_FEEDBACK_TYPES: usize = 4;
/// Smallest positive beta accepted (0 is accepted too: the uniform policy).
pub const BF_BETA_MIN: f32 = 1.0e-6;
/// Largest beta accepted.
pub const BF_BETA_MAX: f32 = 1.0e6;
/// Largest magnitude of a reward weight, feature or goal reward. Within these
/// bounds every likelihood the library computes is finite.
pub const BF_MAX_MAGNITUDE: f32 = 1.0e6;

const _: () = {
    assert!(BF_MAX_SIDE == betafit::world::MAX_WIDTH && BF_MAX_SIDE == betafit::world::MAX_HEIGHT);
    assert!(BF_MAX_CELLS == betafit::world::MAX_CELLS);
    assert!(BF_MAX_HORIZON == betafit::world::MAX_HORIZON);
    assert!(BF_MAX_HYPOTHESES == betafit::posterior::MAX_HYPOTHESES);
    assert!(BF_MAX_OPTIONS == betafit::feedback::MAX_OPTIONS);
    assert!(BF_FEEDBACK_TYPES == betafit::feedback::FeedbackType::COUNT);
};

/// A feedback type: one of `BF_FEEDBACK_*`.
#[allow(non_camel_case_types)]
pub type bf_feedback = u32;
/// Demonstrations from a start state.
pub const BF_FEEDBACK_DEMONSTRATION: bf_feedback = 0;
/// Comparisons of two trajectories.
pub const BF_FEEDBACK_COMPARISON: bf_feedback = 1;
/// E-stops of a robot trajectory.
pub const BF_FEEDBACK_ESTOP: bf_feedback = 2;
/// General choices among options.
pub const BF_FEEDBACK_CHOICE: bf_feedback = 3;

/// The first trajectory of a comparison was preferred.
pub const BF_PREFER_A: u32 = 0;
/// The second trajectory of a comparison was preferred.
pub const BF_PREFER_B: u32 = 1;

/// A reward: one weight per colour (red, blue, green, yellow). Passed by value.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct bf_reward {
    /// The weights.
    pub w: [f32; 4],
}

/// Features of a trajectory or choice option: discounted landings on each
/// colour, and the discounted goal flag.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct bf_features {
    /// Landings on each colour.
    pub phi: [f32; 4],
    /// 1 if the goal was entered (discounted likewise), else 0.
    pub goal: f32,
}

/// A cell of a world, `y * width + x`: the type of every cell and start cell
/// the ABI passes (trajectories, offered starts, start parameters).
#[allow(non_camel_case_types)]
pub type bf_cell = u16;

/// A trajectory `(s_0, a_0, ..., s_L)` borrowed from the caller for the call:
/// `n_cells = L + 1` cells and `n_actions = L` actions (`actions` may be NULL
/// when `L = 0`).
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct bf_trajectory {
    /// The cells `s_0 .. s_L`.
    pub cells: *const bf_cell,
    /// `L + 1`.
    pub n_cells: usize,
    /// The actions `a_0 .. a_{L-1}`, each 0 to 3 (up, down, left, right).
    pub actions: *const u8,
    /// `L`.
    pub n_actions: usize,
}

// ---------------------------------------------------------------------------
// The one place where pointers become references.

/// Check a pointer that must be dereferenced: not NULL, aligned for `T`.
#[inline]
pub(crate) fn check_ptr<T>(p: *const T) -> FfiResult<()> {
    if p.is_null() {
        Err(bf_status::NullPointer)
    } else if !p.is_aligned() {
        Err(bf_status::Misaligned)
    } else {
        Ok(())
    }
}

/// A shared reference from a caller pointer.
///
/// # Safety
/// `p` is NULL or points to a live, initialised `T` not mutated during the call.
#[inline]
pub(crate) unsafe fn read<'a, T>(p: *const T) -> FfiResult<&'a T> {
    check_ptr(p)?;
    // SAFETY: `p` is non-null and aligned (checked above); the caller guarantees
    // that it points to a live `T` for the duration of the call.
    Ok(unsafe { &*p })
}

/// The tag of the object at `p`, checked to be `want` by reading its first
/// word alone, before any reference to the whole handle is made: for an
/// object of another, smaller kind (a `bf_world` passed for a `bf_learner`)
/// such a reference would reach past its end. Every `bf_` object begins with
/// its 8-byte tag.
///
/// # Safety
/// `p` is NULL or points to a live `bf_` object (of any kind, initialised or
/// zeroed).
pub(crate) unsafe fn check_tag<T>(p: *const T, want: u64) -> FfiResult<()> {
    // SAFETY: forwarded; every `bf_` object is at least 8 bytes, 8-aligned
    // (`read` checks the alignment), and starts with its tag.
    let found = unsafe { read(p.cast::<u64>()) }?;
    tag::check(*found, want)
}

/// A mutable reference from a caller pointer.
///
/// # Safety
/// `p` is NULL or points to a live `T` that nothing else accesses during the call.
#[inline]
pub(crate) unsafe fn write<'a, T>(p: *mut T) -> FfiResult<&'a mut T> {
    check_ptr(p)?;
    // SAFETY: non-null and aligned (checked); the caller guarantees exclusive
    // access to a live `T` for the duration of the call.
    Ok(unsafe { &mut *p })
}

/// `len` values of `T` fit in one object (at most `isize::MAX` bytes), the
/// bound of every Rust slice.
#[inline]
pub(crate) const fn fits_in_memory<T>(len: usize) -> bool {
    len <= isize::MAX as usize
        / if size_of::<T>() == 0 {
            1
        } else {
            size_of::<T>()
        }
}

/// A count of caller items with a limit of its own: `over` (the count's own
/// status) when `n > max` or when `n` values of `T` could not be in memory
/// at all, so that an absurd count (`SIZE_MAX`) gets the count's status
/// rather than the slice's `Parameter`.
#[inline]
pub(crate) fn counted<T>(n: usize, max: usize, over: bf_status) -> FfiResult<usize> {
    if n > max || !fits_in_memory::<T>(n) {
        Err(over)
    } else {
        Ok(n)
    }
}

/// A slice from a caller pointer and length; NULL is allowed for length 0.
/// A length no buffer can have (more than `isize::MAX` bytes) is
/// `Parameter`: an entry point whose length has a rule of its own (a count
/// limit, a length that must match another) checks that rule first, so that
/// an absurd length gets the status of that rule ([`counted`]).
///
/// # Safety
/// When `len > 0`, `p` points to `len` initialised `T`s not mutated during the call.
#[inline]
pub(crate) unsafe fn slice<'a, T>(p: *const T, len: usize) -> FfiResult<&'a [T]> {
    if len == 0 {
        return Ok(&[]);
    }
    check_ptr(p)?;
    if !fits_in_memory::<T>(len) {
        return Err(bf_status::Parameter);
    }
    // SAFETY: non-null, aligned, `len * size_of::<T>() <= isize::MAX` (checked);
    // the caller guarantees `len` initialised elements for the duration of the call.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// A mutable slice from a caller pointer and length; NULL is allowed for
/// length 0. An absurd length is `Parameter`, as for [`slice`].
///
/// # Safety
/// When `len > 0`, `p` points to `len` `T`s that nothing else accesses during the call.
#[inline]
pub(crate) unsafe fn slice_mut<'a, T>(p: *mut T, len: usize) -> FfiResult<&'a mut [T]> {
    if len == 0 {
        return Ok(&mut []);
    }
    check_ptr(p)?;
    if !fits_in_memory::<T>(len) {
        return Err(bf_status::Parameter);
    }
    // SAFETY: non-null, aligned, size within isize::MAX (checked); the caller
    // guarantees exclusive access to `len` elements for the duration of the call.
    Ok(unsafe { core::slice::from_raw_parts_mut(p, len) })
}

/// Write an out-parameter (the last step of a successful call).
///
/// # Safety
/// As [`write`].
#[inline]
pub(crate) unsafe fn put<T>(p: *mut T, value: T) -> FfiResult<()> {
    // SAFETY: forwarded contract of `write`.
    *unsafe { write(p) }? = value;
    Ok(())
}

// ---------------------------------------------------------------------------
// Caller buffers that must not alias an object.

/// A byte range `(address, bytes)`: an object's own struct, its storage, or a
/// caller buffer of the call.
pub(crate) type Span = (usize, usize);

/// The bytes of `len` values of `T` at `p`.
#[inline]
pub(crate) fn span<T>(p: *const T, len: usize) -> Span {
    (p as usize, len.saturating_mul(core::mem::size_of::<T>()))
}

/// Two byte ranges share a byte (an empty range shares none).
#[inline]
pub(crate) fn overlaps(a: Span, b: Span) -> bool {
    a.1 > 0 && b.1 > 0 && a.0 < b.0.saturating_add(b.1) && b.0 < a.0.saturating_add(a.1)
}

/// Refuse (`Parameter`) caller buffers of a call that share a byte with what
/// an object `held` (its struct and storage) or with one another: writing
/// one would change the object or another output behind a live reference.
/// Checked before anything is written. NULL buffers are left to their own
/// check (`NullPointer`), so two NULLs do not count as overlapping.
pub(crate) fn disjoint(buffers: &[Span], held: &[Span]) -> FfiResult<()> {
    for (i, &b) in buffers.iter().enumerate().filter(|(_, b)| b.0 != 0) {
        let others = buffers.get(i + 1..).unwrap_or(&[]).iter();
        if held.iter().chain(others).any(|&h| overlaps(b, h)) {
            return Err(bf_status::Parameter);
        }
    }
    Ok(())
}

/// [`disjoint`] for one buffer of `len` values of `T` at `p`.
#[inline]
pub(crate) fn outside<T>(p: *const T, len: usize, held: &[Span]) -> FfiResult<()> {
    disjoint(&[span(p, len)], held)
}

/// Write an out-parameter that must not share a byte with `held` ([`outside`],
/// then [`put`]): the last step of most calls that answer with one value.
///
/// # Safety
/// As [`put`].
#[inline]
pub(crate) unsafe fn put_outside<T>(out: *mut T, held: &[Span], value: T) -> FfiResult<()> {
    outside(out, 1, held)?;
    // SAFETY: forwarded contract of `put`.
    unsafe { put(out, value) }
}

/// A caller output array `out[..out_len]` of which the call fills the first
/// `need` values: long enough (`BufferTooSmall`), non-null and aligned even
/// when `need` is 0, and outside `held` as a whole, checked in that order.
///
/// # Safety
/// `out` is NULL or valid for `out_len` writable values that nothing else
/// accesses during the call.
#[inline]
pub(crate) unsafe fn out_array<'a, T>(
    out: *mut T,
    out_len: usize,
    need: usize,
    held: &[Span],
) -> FfiResult<&'a mut [T]> {
    if out_len < need {
        return Err(bf_status::BufferTooSmall);
    }
    check_ptr(out)?;
    outside(out, out_len, held)?;
    // SAFETY: forwarded; `need <= out_len`.
    unsafe { slice_mut(out, need) }
}

// ---------------------------------------------------------------------------
// Value checks shared by the entry points.

/// The largest `|theta_c|` of hypotheses read back from an object's
/// storage, or `StorageCorrupt` when any weight is NaN, infinite or beyond
/// `BF_MAX_MAGNITUDE` (init accepted none such, so the storage changed).
/// Every lane is tested: `max_element` alone drops a NaN in some lanes.
pub(crate) fn stored_theta_max(thetas: &[glam::Vec4]) -> FfiResult<f32> {
    let mut max = 0.0f32;
    for t in thetas {
        let m = t.abs().max_element();
        if !t.is_finite() || m > BF_MAX_MAGNITUDE {
            return Err(bf_status::StorageCorrupt);
        }
        max = max.max(m);
    }
    Ok(max)
}

/// A beta the library can plan with without overflow: 0, or in
/// `[BF_BETA_MIN, BF_BETA_MAX]`.
pub(crate) fn check_beta(beta: f32) -> FfiResult<()> {
    betafit::error::check_beta(beta)?;
    if beta == 0.0 || (BF_BETA_MIN..=BF_BETA_MAX).contains(&beta) {
        Ok(())
    } else {
        Err(bf_status::BadBeta)
    }
}

/// A number of hypotheses in 1..=`BF_MAX_HYPOTHESES`.
pub(crate) fn hypothesis_count(n: usize) -> FfiResult<()> {
    if n == 0 || n > BF_MAX_HYPOTHESES {
        Err(bf_status::HypothesisCount)
    } else {
        Ok(())
    }
}

/// A finite value within `BF_MAX_MAGNITUDE`.
pub(crate) fn check_magnitude(x: f32) -> FfiResult<()> {
    if !x.is_finite() {
        Err(bf_status::NotFinite)
    } else if x.abs() > BF_MAX_MAGNITUDE {
        Err(bf_status::Magnitude)
    } else {
        Ok(())
    }
}

/// A reward within bounds, as a `Vec4`.
pub(crate) fn reward(r: &bf_reward) -> FfiResult<Vec4> {
    for &x in &r.w {
        check_magnitude(x)?;
    }
    Ok(Vec4::from_array(r.w))
}

/// Features within bounds.
pub(crate) fn features(f: &bf_features) -> FfiResult<Features> {
    for &x in &f.phi {
        check_magnitude(x)?;
    }
    check_magnitude(f.goal)?;
    Ok(Features {
        phi: Vec4::from_array(f.phi),
        goal: f.goal,
    })
}

/// The feedback type of a C value.
pub(crate) fn feedback_type(kind: bf_feedback) -> FfiResult<betafit::feedback::FeedbackType> {
    betafit::feedback::FeedbackType::ALL
        .get(kind as usize)
        .copied()
        .ok_or(bf_status::BadFeedbackType)
}

/// A trajectory copied from C arrays (shape only; the world checks the rest).
///
/// # Safety
/// `t`'s pointers are valid for their lengths (see [`bf_trajectory`]).
pub(crate) unsafe fn trajectory(t: &bf_trajectory) -> FfiResult<betafit::world::Trajectory> {
    if t.n_cells == 0 || t.n_actions.checked_add(1) != Some(t.n_cells) {
        return Err(bf_status::TrajectoryShape);
    }
    if t.n_actions > BF_MAX_HORIZON {
        return Err(bf_status::TrajectoryTooLong);
    }
    // SAFETY: the caller guarantees the trajectory's pointers; lengths are bounded above.
    let cells = unsafe { slice(t.cells, t.n_cells) }?;
    // SAFETY: as above.
    let actions = unsafe { slice(t.actions, t.n_actions) }?;
    Ok(betafit::world::Trajectory::new(cells, actions)?)
}

/// A preference from its C value (`BF_PREFER_A` or `BF_PREFER_B`).
pub(crate) fn preference(preferred: u32) -> FfiResult<betafit::feedback::Preference> {
    match preferred {
        BF_PREFER_A => Ok(betafit::feedback::Preference::A),
        BF_PREFER_B => Ok(betafit::feedback::Preference::B),
        _ => Err(bf_status::ChoiceOutOfRange),
    }
}

/// Choice options copied from C into `out` (1..=`BF_MAX_OPTIONS`, each within
/// bounds); their number.
///
/// # Safety
/// `options` is valid for `n_options` values (see [`slice`]).
pub(crate) unsafe fn options(
    options: *const bf_features,
    n_options: usize,
    out: &mut [Features; BF_MAX_OPTIONS],
) -> FfiResult<usize> {
    if n_options == 0 || n_options > BF_MAX_OPTIONS {
        return Err(bf_status::OptionCount);
    }
    // SAFETY: forwarded.
    let given = unsafe { slice(options, n_options) }?;
    for (o, g) in out.iter_mut().zip(given) {
        *o = features(g)?;
    }
    Ok(given.len())
}

/// 1..=`BF_MAX_DEMONSTRATIONS` trajectories copied from C into `out` (shape
/// only; the world checks the rest); their number. (`out` is the caller's:
/// returning the array by value would put a second 1.5 KB copy on a
/// firmware's stack.)
///
/// # Safety
/// `demos` is valid for `n` trajectories, each with its arrays.
pub(crate) unsafe fn demonstrations(
    demos: *const bf_trajectory,
    n: usize,
    out: &mut [betafit::world::Trajectory; BF_MAX_DEMONSTRATIONS],
) -> FfiResult<usize> {
    if n > BF_MAX_DEMONSTRATIONS {
        return Err(bf_status::Capacity);
    }
    if n == 0 {
        return Err(bf_status::Parameter);
    }
    // SAFETY: forwarded.
    let given = unsafe { slice(demos, n) }?;
    for (t, d) in out.iter_mut().zip(given) {
        // SAFETY: forwarded (each trajectory's arrays).
        *t = unsafe { trajectory(d) }?;
    }
    Ok(given.len())
}

/// The C form of each observation, converted (shape, codes, then the
/// arrays, in the order the entry points document) and handed to `observe`
/// (an object's bind and update, which the world's checks follow). Shared by
/// every object that observes feedback, so that each entry point is one call.
pub(crate) mod observe {
    use super::{
        bf_features, bf_trajectory, options, preference, read, trajectory, FfiResult,
        BF_MAX_DEMONSTRATIONS, BF_MAX_OPTIONS,
    };
    use betafit::feedback::Observation;
    use betafit::world::{Features, Trajectory};

    /// 1..=`BF_MAX_DEMONSTRATIONS` demonstrations as one observation.
    ///
    /// # Safety
    /// `demos` is valid for `n` trajectories, each with its arrays.
    pub(crate) unsafe fn demonstrations(
        demos: *const bf_trajectory,
        n: usize,
        observe: impl FnOnce(&Observation<'_>) -> FfiResult<()>,
    ) -> FfiResult<()> {
        let mut trajs = [Trajectory::at(0); BF_MAX_DEMONSTRATIONS];
        // SAFETY: forwarded.
        let n = unsafe { super::demonstrations(demos, n, &mut trajs) }?;
        observe(&Observation::Demonstrations(trajs.get(..n).unwrap_or(&[])))
    }

    /// A comparison of `a` and `b`, `preferred` a `BF_PREFER_*`.
    ///
    /// # Safety
    /// `a` and `b` are valid trajectories with their arrays.
    pub(crate) unsafe fn comparison(
        a: *const bf_trajectory,
        b: *const bf_trajectory,
        preferred: u32,
        observe: impl FnOnce(&Observation<'_>) -> FfiResult<()>,
    ) -> FfiResult<()> {
        let preferred = preference(preferred)?;
        // SAFETY: forwarded.
        let (ta, tb) = unsafe { (trajectory(read(a)?)?, trajectory(read(b)?)?) };
        observe(&Observation::Comparison {
            a: &ta,
            b: &tb,
            preferred,
        })
    }

    /// An e-stop of `traj` after `stop` transitions.
    ///
    /// # Safety
    /// `traj` is a valid trajectory with its arrays.
    pub(crate) unsafe fn estop(
        traj: *const bf_trajectory,
        stop: usize,
        observe: impl FnOnce(&Observation<'_>) -> FfiResult<()>,
    ) -> FfiResult<()> {
        // SAFETY: forwarded.
        let t = unsafe { trajectory(read(traj)?) }?;
        observe(&Observation::EStop { traj: &t, stop })
    }

    /// A general choice of option `chosen` among `n` options.
    ///
    /// # Safety
    /// `opts` is valid for `n` options.
    pub(crate) unsafe fn choice(
        opts: *const bf_features,
        n: usize,
        chosen: usize,
        observe: impl FnOnce(&Observation<'_>) -> FfiResult<()>,
    ) -> FfiResult<()> {
        let mut copied = [Features::ZERO; BF_MAX_OPTIONS];
        // SAFETY: forwarded.
        let n = unsafe { options(opts, n, &mut copied) }?;
        observe(&Observation::Choice {
            options: copied.get(..n).unwrap_or(&[]),
            chosen,
        })
    }
}

/// Object tags: the first word of every object. A zeroed object has none.
pub(crate) mod tag {
    /// "bfWORLD1".
    pub const WORLD: u64 = u64::from_le_bytes(*b"bfWORLD1");
    /// "bfLEARN1".
    pub const LEARNER: u64 = u64::from_le_bytes(*b"bfLEARN1");
    /// "bfPERSN1".
    pub const PERSON: u64 = u64::from_le_bytes(*b"bfPERSN1");
    /// "bfCALIB1".
    pub const CALIBRATION: u64 = u64::from_le_bytes(*b"bfCALIB1");
    /// "bfPOLCA1".
    pub const POLICY_CACHE: u64 = u64::from_le_bytes(*b"bfPOLCA1");
    /// "bfMARGN1".
    pub const MARGINAL: u64 = u64::from_le_bytes(*b"bfMARGN1");

    /// The status for an object whose tag is `found` where `want` is needed.
    pub fn check(found: u64, want: u64) -> super::FfiResult<()> {
        if found == want {
            Ok(())
        } else if [WORLD, LEARNER, PERSON, CALIBRATION, POLICY_CACHE, MARGINAL].contains(&found) {
            Err(super::bf_status::WrongKind)
        } else {
            Err(super::bf_status::NotInitialised)
        }
    }

    /// [`check`] for an object that remembers its address: `Moved` when the
    /// address `this` it was initialised at is not `addr`, where it is now.
    pub fn check_at(found: u64, want: u64, this: usize, addr: usize) -> super::FfiResult<()> {
        check(found, want)?;
        if this != addr {
            Err(super::bf_status::Moved)
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_values_are_their_index_and_messages_are_nul_terminated() {
        for (i, s) in bf_status::ALL.iter().enumerate() {
            assert_eq!(*s as u32, i as u32);
            let m = s.message();
            assert!(m.ends_with('\0') && m.len() > 1);
            assert_eq!(m.find('\0'), Some(m.len() - 1));
        }
    }

    #[test]
    fn beta_range_accepts_zero_and_the_bounds_and_rejects_what_overflows() {
        for ok in [0.0, BF_BETA_MIN, 1.0, BF_BETA_MAX] {
            assert_eq!(check_beta(ok), Ok(()));
        }
        for bad in [
            -1.0,
            f32::NAN,
            f32::INFINITY,
            1.0e-7,
            2.0e6,
            f32::MIN_POSITIVE,
        ] {
            assert_eq!(check_beta(bad), Err(bf_status::BadBeta), "{bad}");
        }
    }
}
