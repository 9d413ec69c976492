//! Calibration records as plain bytes: the form in which a `bf_calibration`
//! keeps them in its lent storage between calls.
//!
//! The core's `CalibrationObservation` is an enum whose discriminant (and
//! `Preference`'s) not every bit pattern is: reading one from caller memory
//! that was changed outside the library would be undefined behaviour, not a
//! status. So a record at rest is [`Record`], bytes at fixed offsets of which
//! every pattern is a value, and [`decode`] re-validates it completely (the
//! same checks as when it was added, and that it is the one encoding of what
//! it decodes to) before the core sees it. A call that fits reads the records
//! as the core's type in place for the duration of the call
//! (`calibration::Bound_::with_set`) and writes the same bytes back.
//!
//! Layout (little-endian): `reward` 4 x f32 at 0; the feedback type at 16;
//! the answer's small value at 17 (`preferred` 0 or 1, the e-stop's `stop`,
//! the choice's `chosen`; 0 for a demonstration); the choice's option count
//! at 18; 0 at 19; then from 20 either up to two trajectories of
//! [`TRAJ_BYTES`] each (their length `L`, `L + 1` cells as u16, `L`
//! actions, zeros to the capacity) or up to 8 options of 5 f32 each;
//! zeros to the end.

use super::check_magnitude;
use betafit::feedback::{FeedbackType, Preference};
use betafit::fit::{CalibrationAnswer, CalibrationObservation, MAX_CALIBRATION_OPTIONS};
use betafit::world::{Features, Trajectory, World, MAX_HORIZON};
use betafit::Vec4;

/// Bytes of a record (`BF_CALIBRATION_STORAGE_PER_RECORD`).
pub(crate) const RECORD_BYTES: usize = super::calibration::BF_CALIBRATION_STORAGE_PER_RECORD;
/// Where the answer's body starts.
const BODY: usize = 20;
/// Bytes of a stored trajectory: its length, `MAX_HORIZON + 1` cells, `MAX_HORIZON` actions.
const TRAJ_BYTES: usize = 1 + 2 * (MAX_HORIZON + 1) + MAX_HORIZON;
/// Bytes of a stored option: 4 landings and the goal flag.
const OPTION_BYTES: usize = 20;

const _: () = {
    assert!(BODY + 2 * TRAJ_BYTES <= RECORD_BYTES);
    assert!(BODY + MAX_CALIBRATION_OPTIONS * OPTION_BYTES <= RECORD_BYTES);
    assert!(MAX_HORIZON <= u8::MAX as usize);
};

/// A record at rest: plain bytes, every pattern of which is a value.
#[derive(Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub(crate) struct Record(pub(crate) [u8; RECORD_BYTES]);

/// `n` bytes at `at` of `bytes` (empty when out of range: never a panic).
fn get(bytes: &[u8], at: usize, n: usize) -> &[u8] {
    bytes.get(at..at + n).unwrap_or(&[])
}

/// Put `src` at `at` of `dst` (nothing when out of range).
fn put(dst: &mut [u8], at: usize, src: &[u8]) {
    if let Some(d) = dst.get_mut(at..at + src.len()) {
        d.copy_from_slice(src);
    }
}

fn f32_at(bytes: &[u8], at: usize) -> f32 {
    let b = get(bytes, at, 4);
    f32::from_le_bytes(b.try_into().unwrap_or([0; 4]))
}

/// `N` floats at `at`, each within `BF_MAX_MAGNITUDE` (as the ABI accepts
/// rewards and features), or `None`.
#[inline(never)]
fn floats<const N: usize>(bytes: &[u8], at: usize) -> Option<[f32; N]> {
    let mut x = [0.0f32; N];
    for (k, v) in x.iter_mut().enumerate() {
        *v = f32_at(bytes, at + 4 * k);
        check_magnitude(*v).ok()?;
    }
    Some(x)
}

fn put_f32s(dst: &mut [u8], at: usize, xs: &[f32]) {
    for (k, x) in xs.iter().enumerate() {
        put(dst, at + 4 * k, &x.to_le_bytes());
    }
}

#[inline(never)]
fn put_traj(dst: &mut [u8], at: usize, t: &Trajectory) {
    put(dst, at, &[t.len() as u8]);
    for (k, s) in t.states().iter().enumerate() {
        put(dst, at + 1 + 2 * k, &s.to_le_bytes());
    }
    put(dst, at + 1 + 2 * (MAX_HORIZON + 1), t.actions());
}

/// The trajectory stored at `at`, shape-checked (not yet against a world).
#[inline(never)]
fn traj_at(bytes: &[u8], at: usize) -> Option<Trajectory> {
    let len = usize::from(*bytes.get(at)?);
    if len > MAX_HORIZON {
        return None;
    }
    let mut cells = [0u16; MAX_HORIZON + 1];
    for (k, c) in cells.iter_mut().enumerate().take(len + 1) {
        let b = get(bytes, at + 1 + 2 * k, 2);
        *c = u16::from_le_bytes(b.try_into().ok()?);
    }
    let actions = get(bytes, at + 1 + 2 * (MAX_HORIZON + 1), len);
    Trajectory::new(cells.get(..len + 1)?, actions).ok()
}

/// The checks of `bf_calibration_add_*` on an answer (one copy of the
/// world's checks for the add and the decode: the firmware's flash counts).
#[inline(never)]
pub(crate) fn check(answer: &CalibrationAnswer, world: &World) -> Result<(), betafit::Error> {
    answer.as_observation().check(world)
}

/// The one encoding of a validated observation.
#[inline(never)]
pub(crate) fn encode(o: &CalibrationObservation) -> Record {
    let mut r = [0u8; RECORD_BYTES];
    put_f32s(&mut r, 0, &o.reward.to_array());
    let (value, count) = match &o.answer {
        CalibrationAnswer::Demonstration(t) => {
            put_traj(&mut r, BODY, t);
            (0, 0)
        }
        CalibrationAnswer::Comparison { a, b, preferred } => {
            put_traj(&mut r, BODY, a);
            put_traj(&mut r, BODY + TRAJ_BYTES, b);
            (*preferred as u8, 0)
        }
        CalibrationAnswer::EStop { traj, stop } => {
            put_traj(&mut r, BODY, traj);
            ((*stop).min(usize::from(u8::MAX)) as u8, 0)
        }
        CalibrationAnswer::Choice {
            options,
            len,
            chosen,
        } => {
            for (k, f) in options.iter().take(*len).enumerate() {
                let at = BODY + OPTION_BYTES * k;
                put_f32s(&mut r, at, &f.phi.to_array());
                put_f32s(&mut r, at + 16, &[f.goal]);
            }
            let small = |x: usize| x.min(usize::from(u8::MAX)) as u8;
            (small(*chosen), small(*len))
        }
    };
    put(
        &mut r,
        16,
        &[o.answer.kind().index() as u8, value, count, 0],
    );
    Record(r)
}

/// The observation a record holds, when it is one the library could have
/// written for a set of type `kind` on `world`: a known type equal to
/// `kind`, a reward within `BF_MAX_MAGNITUDE`, an answer that passes the
/// checks of `bf_calibration_add_*`, and bytes that are exactly its encoding
/// (so that writing it back restores them). `None` otherwise: the storage
/// was changed outside the library.
#[inline(never)]
pub(crate) fn decode(
    r: &Record,
    world: &World,
    kind: FeedbackType,
) -> Option<CalibrationObservation> {
    let b = &r.0;
    let w: [f32; 4] = floats(b, 0)?;
    let head = get(b, 16, 4);
    let (stored, value, count) = (*head.first()?, *head.get(1)?, *head.get(2)?);
    if usize::from(stored) != kind.index() {
        return None;
    }
    let answer = match kind {
        FeedbackType::Demonstration => CalibrationAnswer::Demonstration(traj_at(b, BODY)?),
        FeedbackType::Comparison => CalibrationAnswer::Comparison {
            a: traj_at(b, BODY)?,
            b: traj_at(b, BODY + TRAJ_BYTES)?,
            preferred: match value {
                0 => Preference::A,
                1 => Preference::B,
                _ => return None,
            },
        },
        FeedbackType::EStop => CalibrationAnswer::EStop {
            traj: traj_at(b, BODY)?,
            stop: usize::from(value),
        },
        FeedbackType::Choice => {
            let n = usize::from(count);
            if n > MAX_CALIBRATION_OPTIONS {
                return None;
            }
            let mut opts = [Features::ZERO; MAX_CALIBRATION_OPTIONS];
            for (k, o) in opts.iter_mut().take(n).enumerate() {
                let x: [f32; 5] = floats(b, BODY + OPTION_BYTES * k)?;
                *o = Features {
                    phi: Vec4::new(x[0], x[1], x[2], x[3]),
                    goal: x[4],
                };
            }
            CalibrationAnswer::choice(opts.get(..n)?, usize::from(value)).ok()?
        }
    };
    check(&answer, world).ok()?;
    let o = CalibrationObservation {
        reward: Vec4::from_array(w),
        answer,
    };
    (encode(&o) == *r).then_some(o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use betafit::world::WorldConfig;
    use std::{boxed::Box, vec, vec::Vec};

    fn world() -> World {
        World::new(&WorldConfig {
            width: 4,
            height: 3,
            colours: &[0, 1, 2, 3, 1, 2, 3, 0, 2, 3, 0, 1],
            goal: 11,
            eps: 0.1,
            horizon: 8,
            goal_reward: 0.0,
        })
        .unwrap()
    }

    /// One record of each type, and its type.
    fn records() -> [(FeedbackType, CalibrationObservation); 4] {
        let a = Trajectory::new(&[0, 1, 2, 3, 7, 11], &[3, 3, 3, 1, 1]).unwrap();
        let b = Trajectory::new(&[0, 4, 8], &[1, 1]).unwrap();
        let reward = Vec4::new(1.0, -0.5, 0.25, -0.0);
        let f = |x: f32| Features {
            phi: Vec4::new(x, 1.0, 0.0, 2.0),
            goal: 0.5,
        };
        let obs = |answer| CalibrationObservation { reward, answer };
        [
            (
                FeedbackType::Demonstration,
                obs(CalibrationAnswer::Demonstration(a)),
            ),
            (
                FeedbackType::Comparison,
                obs(CalibrationAnswer::Comparison {
                    a,
                    b,
                    preferred: Preference::B,
                }),
            ),
            (
                FeedbackType::EStop,
                obs(CalibrationAnswer::EStop { traj: b, stop: 2 }),
            ),
            (
                FeedbackType::Choice,
                obs(CalibrationAnswer::choice(&[f(0.0), f(3.0), f(-1.0)], 2).unwrap()),
            ),
        ]
    }

    #[test]
    fn every_answer_type_decodes_to_what_was_encoded() {
        let w = world();
        for (kind, o) in records() {
            let r = encode(&o);
            let back = decode(&r, &w, kind).expect("a record the library wrote");
            assert!(encode(&back) == r, "{kind:?}");
            assert_eq!(
                back.reward.to_array().map(f32::to_bits),
                o.reward.to_array().map(f32::to_bits)
            );
            assert_eq!(back.answer.kind(), kind);
        }
    }

    #[test]
    fn a_record_changed_outside_the_library_does_not_decode() {
        let w = world();
        fn set(at: usize, bytes: &[u8]) -> impl Fn(&mut Record) + 'static {
            let bytes = bytes.to_vec();
            move |r: &mut Record| r.0[at..at + bytes.len()].copy_from_slice(&bytes)
        }
        type Edit = Box<dyn Fn(&mut Record)>;
        for (kind, o) in records() {
            let mut edits: Vec<(&str, Edit)> = vec![
                ("NaN reward", Box::new(set(4, &f32::NAN.to_le_bytes()))),
                ("huge reward", Box::new(set(0, &2.0e6f32.to_le_bytes()))),
                ("unknown type", Box::new(set(16, &[9]))),
                ("reserved byte", Box::new(set(19, &[1]))),
                ("byte past the body", Box::new(set(RECORD_BYTES - 1, &[1]))),
            ];
            let other = (kind.index() as u8 + 1) % 4;
            edits.push(("another type", Box::new(set(16, &[other]))));
            if kind == FeedbackType::Choice {
                edits.push(("chosen past the options", Box::new(set(17, &[3]))));
                edits.push(("no options", Box::new(set(18, &[0]))));
                edits.push(("too many options", Box::new(set(18, &[9]))));
                edits.push((
                    "NaN option",
                    Box::new(set(BODY + 4, &f32::NAN.to_le_bytes())),
                ));
                edits.push(("option past the count", Box::new(set(BODY + 60, &[1]))));
            } else {
                edits.push((
                    "a trajectory longer than the capacity",
                    Box::new(set(BODY, &[65])),
                ));
                edits.push((
                    "a trajectory length the cells do not follow",
                    Box::new(set(BODY, &[3])),
                ));
                edits.push(("a cell outside the grid", Box::new(set(BODY + 3, &[200]))));
                edits.push((
                    "an action outside 0 to 3",
                    Box::new(set(BODY + 1 + 130, &[4])),
                ));
                edits.push((
                    "a cell past the length",
                    Box::new(set(BODY + 1 + 2 * 40, &[1])),
                ));
                edits.push((
                    "a nonzero small value",
                    Box::new(set(17, &[if kind == FeedbackType::EStop { 9 } else { 2 }])),
                ));
            }
            for (what, edit) in edits {
                let mut r = encode(&o);
                edit(&mut r);
                assert!(decode(&r, &w, kind).is_none(), "{kind:?}: {what}");
            }
        }
    }
}
