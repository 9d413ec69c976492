//! Calibration records: what the person answered to a calibration query,
//! owned, with the known reward they were asked to optimise; and the checks
//! of a calibration set every fit makes first.

use crate::error::Error;
use crate::feedback::{FeedbackType, Observation, Preference};
use crate::math::Lanes;
use crate::plan;
use crate::world::{Features, Trajectory, World};
use glam::Vec4;

/// Largest number of options of a calibration choice (kept small so that a
/// [`CalibrationAnswer`] stays a few hundred bytes).
pub const MAX_CALIBRATION_OPTIONS: usize = 8;

/// What the person answered to one calibration query, owned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalibrationAnswer {
    /// A demonstration.
    Demonstration(Trajectory),
    /// A comparison of two trajectories and the preferred one.
    Comparison {
        /// First trajectory.
        a: Trajectory,
        /// Second trajectory.
        b: Trajectory,
        /// The preferred one.
        preferred: Preference,
    },
    /// An e-stop: the robot's trajectory and the stop time `0..=L`.
    EStop {
        /// The robot's trajectory.
        traj: Trajectory,
        /// Transitions completed before the stop.
        stop: usize,
    },
    /// A general choice among up to [`MAX_CALIBRATION_OPTIONS`] options (build
    /// it with [`CalibrationAnswer::choice`]).
    Choice {
        /// The options; the first `len` are used.
        options: [Features; MAX_CALIBRATION_OPTIONS],
        /// Number of options.
        len: usize,
        /// Index of the chosen option.
        chosen: usize,
    },
}

impl CalibrationAnswer {
    /// A general choice; fails on an empty or too large set or an index out of range.
    pub fn choice(options: &[Features], chosen: usize) -> Result<Self, Error> {
        if options.is_empty() || options.len() > MAX_CALIBRATION_OPTIONS {
            return Err(Error::OptionCount {
                options: options.len(),
                max: MAX_CALIBRATION_OPTIONS,
            });
        }
        if chosen >= options.len() {
            return Err(Error::ChoiceOutOfRange {
                choice: chosen,
                options: options.len(),
            });
        }
        let mut o = [Features::ZERO; MAX_CALIBRATION_OPTIONS];
        o[..options.len()].copy_from_slice(options);
        Ok(CalibrationAnswer::Choice {
            options: o,
            len: options.len(),
            chosen,
        })
    }

    /// The feedback type of this answer.
    pub fn kind(&self) -> FeedbackType {
        match self {
            CalibrationAnswer::Demonstration(_) => FeedbackType::Demonstration,
            CalibrationAnswer::Comparison { .. } => FeedbackType::Comparison,
            CalibrationAnswer::EStop { .. } => FeedbackType::EStop,
            CalibrationAnswer::Choice { .. } => FeedbackType::Choice,
        }
    }

    /// The answer as a borrowed [`Observation`] (for the likelihoods of §5).
    pub fn as_observation(&self) -> Observation<'_> {
        match self {
            CalibrationAnswer::Demonstration(t) => {
                Observation::Demonstrations(core::slice::from_ref(t))
            }
            CalibrationAnswer::Comparison { a, b, preferred } => Observation::Comparison {
                a,
                b,
                preferred: *preferred,
            },
            CalibrationAnswer::EStop { traj, stop } => Observation::EStop { traj, stop: *stop },
            CalibrationAnswer::Choice {
                options,
                len,
                chosen,
            } => Observation::Choice {
                options: options.get(..*len).unwrap_or(&[]),
                chosen: *chosen,
            },
        }
    }
}

/// One calibration observation: the answer and the known reward `theta'` the
/// person was asked to optimise (it need not be in the hypothesis space).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationObservation {
    /// The calibration reward.
    pub reward: Vec4,
    /// What the person answered.
    pub answer: CalibrationAnswer,
}

/// Validate a calibration set: non-empty, one feedback type, finite rewards,
/// every answer possible in `world`. Returns the type.
pub fn check_calibration(
    world: &World,
    calibration: &[CalibrationObservation],
) -> Result<FeedbackType, Error> {
    let first = calibration.first().ok_or(Error::EmptyCalibration)?;
    let kind = first.answer.kind();
    for c in calibration {
        if c.answer.kind() != kind {
            return Err(Error::MixedFeedback);
        }
        if !c.reward.is_finite() {
            return Err(Error::NotFinite);
        }
        c.answer.as_observation().check(world)?;
    }
    Ok(kind)
}

/// Reject calibration whose scaled returns could overflow at a beta in
/// `[lo, hi]`: what [`crate::feedback::add_log_likelihoods`] rejects for an
/// observation ([`Error::NotFinite`], or [`Error::Beta`]). The bound grows
/// with beta (and, for demonstrations, as beta goes to 0), so the ends of the
/// range cover it.
pub(super) fn check_calibration_scale(
    world: &World,
    calibration: &[CalibrationObservation],
    lo: f32,
    hi: f32,
) -> Result<(), Error> {
    for c in calibration {
        let obs = c.answer.as_observation();
        crate::feedback::check_scale(world, &[c.reward], hi, &obs)?;
        if matches!(obs, Observation::Demonstrations(_)) {
            crate::feedback::check_scale(world, &[c.reward], lo, &obs)?;
        }
    }
    Ok(())
}

pub(super) fn check_workspace(
    world: &World,
    kind: FeedbackType,
    ws: &[Lanes],
) -> Result<(), Error> {
    let needed = plan::workspace_len(world);
    if kind == FeedbackType::Demonstration && ws.len() < needed {
        return Err(Error::BufferTooSmall {
            buffer: "ws",
            needed,
            got: ws.len(),
        });
    }
    Ok(())
}
