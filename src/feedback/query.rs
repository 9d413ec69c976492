//! What the person is asked ([`Query`]) and answers ([`Answer`]), and the
//! [`Observation`] an answer makes of its question: what the question
//! selector (`active`) puts and a simulated person (`sim`) answers. Here,
//! beside [`Observation`], since an answer becomes one.

use super::{FeedbackType, Observation, Preference};
use crate::error::Error;
use crate::world::{Features, Trajectory};

/// A question to put to the person.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Query<'a> {
    /// Show how to do the task from this start cell.
    Demonstration {
        /// The start cell.
        start: usize,
    },
    /// Which of the two trajectories is better?
    Comparison {
        /// First trajectory.
        a: &'a Trajectory,
        /// Second trajectory.
        b: &'a Trajectory,
    },
    /// Stop the robot (or not) as it executes this trajectory.
    EStop {
        /// The robot's trajectory.
        traj: &'a Trajectory,
    },
    /// Which of these options?
    Choice {
        /// The options.
        options: &'a [Features],
    },
}

impl Query<'_> {
    /// The feedback type of the question.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Query::Demonstration { .. } => FeedbackType::Demonstration,
            Query::Comparison { .. } => FeedbackType::Comparison,
            Query::EStop { .. } => FeedbackType::EStop,
            Query::Choice { .. } => FeedbackType::Choice,
        }
    }
}

/// The person's answer to a [`Query`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Answer {
    /// A demonstration from the query's start cell.
    Demonstration(Trajectory),
    /// The preferred trajectory.
    Comparison(Preference),
    /// The stop time `t in 0..=L` (`L`: not stopped).
    EStop(usize),
    /// The chosen option.
    Choice(usize),
}

impl Answer {
    /// The observation this answer makes of `query`; an answer of another
    /// type, or a demonstration from another start, is an error.
    pub fn observation<'a>(
        &'a self,
        query: &Query<'a>,
        demo: &'a mut [Trajectory; 1],
    ) -> Result<Observation<'a>, Error> {
        match (*query, self) {
            (Query::Demonstration { start }, Answer::Demonstration(t)) => {
                if t.start() != start {
                    return Err(Error::AnswerMismatch);
                }
                demo[0] = *t;
                Ok(Observation::Demonstrations(&demo[..]))
            }
            (Query::Comparison { a, b }, Answer::Comparison(p)) => Ok(Observation::Comparison {
                a,
                b,
                preferred: *p,
            }),
            (Query::EStop { traj }, Answer::EStop(stop)) => {
                Ok(Observation::EStop { traj, stop: *stop })
            }
            (Query::Choice { options }, Answer::Choice(c)) => Ok(Observation::Choice {
                options,
                chosen: *c,
            }),
            _ => Err(Error::AnswerMismatch),
        }
    }
}
