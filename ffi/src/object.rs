//! What the objects that hold lent storage (the learner, the marginal
//! learner and the calibration set) share: the first words of their
//! handles, the checks of their `_init` and of every later call, and the
//! read-only query, written once here so that each entry point says only
//! what it does.

use super::{bf_status, check_ptr, outside, put_outside, span, tag, FfiResult, Span};
use core::ffi::c_void;
use core::mem::size_of;

/// The first words of the handle of an object that remembers its address and
/// holds storage lent to it by its `_init`. Plain data: every call
/// re-validates it ([`Lent::check`], [`Lent::storage`]).
#[repr(C)]
pub(crate) struct Lent {
    magic: u64,
    this: usize,
    pub(crate) storage: *mut u8,
    pub(crate) storage_size: usize,
}

impl Lent {
    /// The words of a new object at `obj` with tag `magic`, holding `storage_size`
    /// bytes at `storage` (checked by [`lend`]).
    pub(crate) fn new<O>(magic: u64, obj: *const O, storage: *mut u8, storage_size: usize) -> Self {
        Lent {
            magic,
            this: obj as usize,
            storage,
            storage_size,
        }
    }

    /// The object's tag is `want` ([`tag::check`]) and it is still at `obj`,
    /// the address it was initialised at (`Moved` otherwise).
    pub(crate) fn check<O>(&self, want: u64, obj: *const O) -> FfiResult<()> {
        tag::check_at(self.magic, want, self.this, obj as usize)
    }

    /// The storage, when it is still as `_init` checked it: non-null,
    /// 8-aligned and at least `need` bytes. `StorageCorrupt` otherwise (the
    /// handle was overwritten).
    pub(crate) fn storage(&self, need: usize) -> FfiResult<*mut u8> {
        if self.storage.is_null() || self.storage.align_offset(8) != 0 || self.storage_size < need {
            Err(bf_status::StorageCorrupt)
        } else {
            Ok(self.storage)
        }
    }

    /// The bytes an object of C type `O` holds: its struct and its storage.
    /// No caller buffer of a call on it may share one ([`outside`]).
    pub(crate) fn held<O>(&self) -> [Span; 2] {
        [
            (self.this, size_of::<O>()),
            (self.storage as usize, self.storage_size),
        ]
    }
}

/// Check the storage an `_init` lends to a new object at `obj`, before
/// anything is written: non-null and 8-aligned, at least `need` of its
/// `storage_size` bytes (`BufferTooSmall`), not overlapping the object
/// (`Parameter`). Returns the bytes of the object and of the storage, which
/// every input of the call must stay out of: inputs are read after the
/// writes begin.
pub(crate) fn lend<O>(
    obj: *const O,
    storage: *mut c_void,
    storage_size: usize,
    need: usize,
) -> FfiResult<[Span; 2]> {
    let storage = storage.cast::<u8>();
    check_ptr(storage.cast::<u64>())?;
    if storage_size < need {
        return Err(bf_status::BufferTooSmall);
    }
    let lent = span(storage, storage_size);
    outside(obj, 1, &[lent])?;
    Ok([span(obj, 1), lent])
}

/// The validated view of an object (learner, marginal learner, calibration
/// set) knows the bytes the object holds, so that [`query`] is written once
/// for all of them.
pub(crate) trait Held {
    /// The bytes the object holds: its struct and its storage. No caller
    /// buffer of a call on it may share one ([`outside`]).
    fn held(&self) -> [Span; 2];
}

/// A read-only query of an object: from its `bound` view (the result of its
/// bind), compute the `answer` and write it to `out`, outside what the
/// object holds. A failing bind, then a failing `answer`, win over a
/// misplaced `out`; nothing is written on error.
///
/// # Safety
/// `out` is NULL or writable for one `T` (as [`super::put`]).
pub(crate) unsafe fn query<B: Held, T>(
    bound: FfiResult<B>,
    out: *mut T,
    answer: impl FnOnce(&B) -> FfiResult<T>,
) -> FfiResult<()> {
    let b = bound?;
    let value = answer(&b)?;
    // SAFETY: forwarded contract of `out`.
    unsafe { put_outside(out, &b.held(), value) }
}
