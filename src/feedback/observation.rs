//! What a person's feedback says: its type ([`FeedbackType`]) and the
//! observation of it ([`Observation`]), checked against a world.

use super::MAX_OPTIONS;
use crate::error::Error;
use crate::world::{Features, Trajectory, World};

/// Which of the two trajectories of a comparison was preferred.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Preference {
    /// The first trajectory (`xi_A`).
    A = 0,
    /// The second trajectory (`xi_B`).
    B = 1,
}

/// The feedback types, used to key per-type rationality.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum FeedbackType {
    /// A demonstration from a start state.
    Demonstration = 0,
    /// A choice between two trajectories.
    Comparison = 1,
    /// Stopping a robot's trajectory.
    EStop = 2,
    /// A choice among a set of options.
    Choice = 3,
}

impl FeedbackType {
    /// Number of feedback types.
    pub const COUNT: usize = 4;
    /// All types, in index order.
    pub const ALL: [FeedbackType; 4] = [
        FeedbackType::Demonstration,
        FeedbackType::Comparison,
        FeedbackType::EStop,
        FeedbackType::Choice,
    ];
    /// The type's index `0..COUNT`.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One observation of a person's feedback.
///
/// ```
/// use betafit::feedback::add_log_likelihoods;
/// use betafit::{Error, FeedbackType, Observation, Preference, Trajectory, Vec4, World};
///
/// let mut colours = [0u8; 100];
/// colours[1] = 1; // cell 1 blue, the rest red
/// let world = World::paper(&colours);
/// let blue = Trajectory::new(&[0, 1], &[3])?; // right, onto blue
/// let red = Trajectory::new(&[0, 10], &[1])?; // down, onto red
///
/// // B (red) preferred to A (blue).
/// let obs = Observation::Comparison { a: &blue, b: &red, preferred: Preference::B };
/// assert_eq!(obs.kind(), FeedbackType::Comparison);
/// obs.check(&world)?;
///
/// // MODEL.md §5: log P(B | theta, beta) = log sigma(beta (r_B - r_A)). For
/// // a hypothesis that likes red (+1) and dislikes blue (-1), r_B - r_A = 2;
/// // for its opposite, -2.
/// let thetas = [Vec4::new(1.0, -1.0, 0.0, 0.0), Vec4::new(-1.0, 1.0, 0.0, 0.0)];
/// let beta = 2.0;
/// let mut loglik = [0.0f32; 2];
/// add_log_likelihoods(&world, &thetas, beta, &obs, &mut [], &mut loglik)?;
/// let log_sigmoid = |x: f32| -(-x).exp().ln_1p();
/// assert!((loglik[0] - log_sigmoid(beta * 2.0)).abs() < 1e-5);
/// assert!((loglik[1] - log_sigmoid(-beta * 2.0)).abs() < 1e-5);
///
/// // An e-stop after the end of its trajectory is refused.
/// let late = Observation::EStop { traj: &red, stop: 2 };
/// assert_eq!(
///     late.check(&world),
///     Err(Error::StopOutOfRange { stop: 2, transitions: 1 })
/// );
/// # Ok::<(), Error>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Observation<'a> {
    /// Demonstrations from their start states (they share one backward pass).
    Demonstrations(&'a [Trajectory]),
    /// A comparison of two trajectories and the preferred one.
    Comparison {
        /// First trajectory.
        a: &'a Trajectory,
        /// Second trajectory.
        b: &'a Trajectory,
        /// The preferred one.
        preferred: Preference,
    },
    /// An e-stop: the robot's trajectory and the stop time `t in 0..=L`.
    EStop {
        /// The robot's trajectory.
        traj: &'a Trajectory,
        /// Number of transitions completed before the stop.
        stop: usize,
    },
    /// A general choice among options given by their features.
    Choice {
        /// The options.
        options: &'a [Features],
        /// Index of the chosen option.
        chosen: usize,
    },
}

impl Observation<'_> {
    /// The feedback type of this observation.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Observation::Demonstrations(_) => FeedbackType::Demonstration,
            Observation::Comparison { .. } => FeedbackType::Comparison,
            Observation::EStop { .. } => FeedbackType::EStop,
            Observation::Choice { .. } => FeedbackType::Choice,
        }
    }

    /// Validate against a world: every trajectory possible, every index in
    /// range, every feature finite.
    pub fn check(&self, world: &World) -> Result<(), Error> {
        match *self {
            Observation::Demonstrations(demos) => {
                for d in demos {
                    world.check(d)?;
                }
                Ok(())
            }
            Observation::Comparison { a, b, .. } => {
                world.check(a)?;
                world.check(b)
            }
            Observation::EStop { traj, stop } => {
                world.check(traj)?;
                if stop > traj.len() {
                    return Err(Error::StopOutOfRange {
                        stop,
                        transitions: traj.len(),
                    });
                }
                Ok(())
            }
            Observation::Choice { options, chosen } => {
                if options.is_empty() || options.len() > MAX_OPTIONS {
                    return Err(Error::OptionCount {
                        options: options.len(),
                        max: MAX_OPTIONS,
                    });
                }
                if chosen >= options.len() {
                    return Err(Error::ChoiceOutOfRange {
                        choice: chosen,
                        options: options.len(),
                    });
                }
                if options.iter().any(|o| !o.is_finite()) {
                    return Err(Error::NotFinite);
                }
                Ok(())
            }
        }
    }
}
