//! The one error type: every fallible operation says precisely what was wrong.

use core::fmt;

/// What was wrong with an input. Every public operation that can fail returns
/// `Result<_, Error>` and, when it fails, has changed nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(missing_docs)] // The fields are named for what they hold; the variant docs say what they mean.
pub enum Error {
    /// The grid is empty or larger than [`MAX_WIDTH`](crate::MAX_WIDTH) x
    /// [`MAX_HEIGHT`](crate::MAX_HEIGHT).
    GridSize { width: usize, height: usize },
    /// The colour map has the wrong number of cells.
    ColourMapLength { expected: usize, got: usize },
    /// A colour outside `0..4`.
    Colour { cell: usize, colour: u8 },
    /// The goal cell is outside the grid.
    GoalOutOfRange { goal: usize, cells: usize },
    /// Transition noise outside `[0, 1]` or not finite.
    Noise,
    /// Horizon zero or above [`MAX_HORIZON`](crate::MAX_HORIZON).
    Horizon { horizon: usize },
    /// A reward, feature or weight that is NaN or infinite, or so large that
    /// beta times a return exceeds [`MAX_SCALED_RETURN`](crate::feedback::MAX_SCALED_RETURN).
    NotFinite,
    /// A rationality coefficient that is negative, NaN or infinite (or, for a
    /// demonstration, so small that `T ln 4 / beta` exceeds
    /// [`MAX_SCALED_RETURN`](crate::feedback::MAX_SCALED_RETURN)).
    Beta,
    /// A discount outside `[0, 1]`, or a bias parameter out of its range.
    Bias,
    /// A trajectory with no states, or with `states.len() != actions.len() + 1`.
    TrajectoryShape { states: usize, actions: usize },
    /// A trajectory with more transitions than the horizon allows.
    TrajectoryTooLong { transitions: usize, horizon: usize },
    /// A cell index outside the grid, at position `index` of the state list.
    CellOutOfRange { index: usize, cell: usize },
    /// An action outside `0..4` at step `step`.
    ActionOutOfRange { step: usize, action: u8 },
    /// Step `step` leaves the goal, which is terminal.
    StepAfterGoal { step: usize },
    /// Step `step` goes from `from` by `action` to `to`, which the dynamics cannot produce.
    ImpossibleTransition {
        step: usize,
        from: usize,
        action: u8,
        to: usize,
    },
    /// A choice index outside the set of options.
    ChoiceOutOfRange { choice: usize, options: usize },
    /// An e-stop time past the end: a trajectory of `transitions` steps stops
    /// at a time in `0..=transitions`.
    StopOutOfRange { stop: usize, transitions: usize },
    /// A choice set with no options, or more than the capacity.
    OptionCount { options: usize, max: usize },
    /// The caller buffer `buffer` (the parameter's name) is shorter than needed.
    BufferTooSmall {
        buffer: &'static str,
        needed: usize,
        got: usize,
    },
    /// Two buffers that must have the same length do not.
    LengthMismatch { expected: usize, got: usize },
    /// No hypotheses, or more than [`MAX_HYPOTHESES`](crate::MAX_HYPOTHESES).
    HypothesisCount { count: usize },
    /// A cell index (start state) outside the grid.
    StartOutOfRange { cell: usize },
    /// A fixed capacity would be exceeded.
    Capacity { max: usize },
    /// A parameter outside its documented range; `what` names it and its rule.
    Parameter { what: &'static str },
    /// A calibration set with no observations (§7: nothing to fit beta from).
    EmptyCalibration,
    /// A calibration set mixing feedback types (beta is fitted per type).
    MixedFeedback,
    /// Beta bounds with `beta_min <= 0`, `beta_min >= beta_max`, or not finite.
    BetaBounds,
    /// A beta grid of fewer than two points.
    BetaGridPoints { points: usize },
    /// The selector was offered no candidate design at all.
    NoCandidates,
    /// An answer of another feedback type than its question, or a
    /// demonstration from another start cell.
    AnswerMismatch,
    /// A policy cache used with another world, beta or hypothesis set than
    /// it was built for.
    CacheMismatch,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::GridSize { width, height } => write!(
                f,
                "grid {width} x {height} is empty or larger than {} x {}",
                crate::MAX_WIDTH,
                crate::MAX_HEIGHT
            ),
            Error::ColourMapLength { expected, got } => {
                write!(f, "colour map has {got} cells, the grid has {expected}")
            }
            Error::Colour { cell, colour } => {
                write!(f, "cell {cell} has colour {colour}, colours are 0 to 3")
            }
            Error::GoalOutOfRange { goal, cells } => {
                write!(f, "goal cell {goal} is outside the grid of {cells} cells")
            }
            Error::Noise => f.write_str("transition noise must be a finite value in [0, 1]"),
            Error::Horizon { horizon } => write!(
                f,
                "horizon {horizon} must be in 1..={}",
                crate::MAX_HORIZON
            ),
            Error::NotFinite => f.write_str("a reward, feature or weight is NaN or infinite"),
            Error::Beta => f.write_str("beta must be finite and >= 0"),
            Error::Bias => f.write_str("discount or bias parameter out of range"),
            Error::TrajectoryShape { states, actions } => write!(
                f,
                "trajectory has {states} states and {actions} actions; it needs actions + 1 states, at least one"
            ),
            Error::TrajectoryTooLong { transitions, horizon } => write!(
                f,
                "trajectory has {transitions} transitions, the horizon is {horizon}"
            ),
            Error::CellOutOfRange { index, cell } => {
                write!(f, "state {index} of the trajectory is cell {cell}, outside the grid")
            }
            Error::ActionOutOfRange { step, action } => {
                write!(f, "step {step} has action {action}, actions are 0 to 3")
            }
            Error::StepAfterGoal { step } => {
                write!(f, "step {step} comes after the goal was entered")
            }
            Error::ImpossibleTransition { step, from, action, to } => write!(
                f,
                "step {step}: cell {to} cannot follow cell {from} under action {action}"
            ),
            Error::ChoiceOutOfRange { choice, options } => {
                write!(f, "choice {choice} is outside the {options} options")
            }
            Error::StopOutOfRange { stop, transitions } => write!(
                f,
                "e-stop at time {stop} is past the end of a trajectory of {transitions} transitions (0..={transitions})"
            ),
            Error::OptionCount { options, max } => {
                write!(f, "{options} options given; 1..={max} allowed")
            }
            Error::BufferTooSmall {
                buffer,
                needed,
                got,
            } => write!(f, "buffer `{buffer}` holds {got} elements, {needed} are needed"),
            Error::LengthMismatch { expected, got } => {
                write!(f, "buffer has length {got}, expected {expected}")
            }
            Error::HypothesisCount { count } => write!(
                f,
                "{count} hypotheses given; 1..={} allowed",
                crate::MAX_HYPOTHESES
            ),
            Error::StartOutOfRange { cell } => write!(f, "start cell {cell} is outside the grid"),
            Error::Capacity { max } => write!(f, "capacity of {max} exceeded"),
            Error::Parameter { what } => f.write_str(what),
            Error::EmptyCalibration => f.write_str("the calibration set is empty"),
            Error::MixedFeedback => {
                f.write_str("a calibration set must hold observations of one feedback type")
            }
            Error::BetaBounds => f.write_str(
                "beta bounds must be finite with 0 < beta_min < beta_max",
            ),
            Error::BetaGridPoints { points } => {
                write!(f, "a beta grid needs at least 2 points, {points} given")
            }
            Error::NoCandidates => f.write_str("no candidate design was offered"),
            Error::AnswerMismatch => {
                f.write_str("the answer does not fit the question (type or start cell)")
            }
            Error::CacheMismatch => f.write_str(
                "the policy cache was built for another world, beta or hypothesis set",
            ),
        }
    }
}

impl core::error::Error for Error {}

/// Check a rationality coefficient: finite and non-negative.
pub fn check_beta(beta: f32) -> Result<(), Error> {
    if beta.is_finite() && beta >= 0.0 {
        Ok(())
    } else {
        Err(Error::Beta)
    }
}

/// Check a discount: in `[0, 1]`.
pub fn check_discount(gamma: f32) -> Result<(), Error> {
    if (0.0..=1.0).contains(&gamma) {
        Ok(())
    } else {
        Err(Error::Bias)
    }
}
