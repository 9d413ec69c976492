//! Simulated people (MODEL.md §8): a true reward, a true beta per feedback
//! type and an optional bias, answering any query by sampling from its choice
//! model with the caller's `rand_core::RngCore` (deterministic for a seed).
//!
//! - Demonstrations are sampled step by step from the (biased) soft policy
//!   through the noisy dynamics: myopia plans with discount `gamma_h`,
//!   [`Bias::Extremal`] and [`Bias::Optimism`] change the backup (§8).
//! - Comparisons and e-stops are Boltzmann choices over returns that weight
//!   the landing at step `t` by `gamma_h^t` (myopia); extremal and optimism
//!   do not apply to them.
//! - General choices are given by their options' features, so no bias applies.
//!
//! Myopia and extremal combine: the backup is then
//! `max(r, (1 - alpha) r + alpha * gamma_h * V')` (the plan module discounts
//! `V'` inside the extremal maximum; §8 writes the extremal formula for
//! `gamma = 1` only). Extremal and optimism do not combine (one [`Bias`]).
//!
//! [`Bias`]: crate::plan::Bias
//! [`Bias::Extremal`]: crate::plan::Bias::Extremal
//! [`Bias::Optimism`]: crate::plan::Bias::Optimism

use crate::active::Respondent;
use crate::error::{check_beta, Error};
pub use crate::feedback::{Answer, Query};
use crate::feedback::{FeedbackType, Preference};
use crate::fit::{CalibrationAnswer, CalibrationObservation};
use crate::math::Lanes;
use crate::plan::{Agent, PlanSpec};
use crate::sample;
use crate::world::{Features, Trajectory, World};
use glam::Vec4;
use rand_core::RngCore;

/// A simulated person: true reward, true beta per feedback type, and a planner
/// (discount `gamma_h` and bias) that the learner never sees.
///
/// ```
/// use betafit::rng::SplitMix64;
/// use betafit::sim::{Answer, Query, SimulatedHuman};
/// use betafit::{plan, FeedbackType, Preference, Trajectory, Vec4, World};
///
/// let mut colours = [0u8; 100];
/// colours[1] = 1; // cell 1 blue, the rest red
/// let world = World::paper(&colours);
///
/// // Likes red, dislikes blue; beta per feedback type (demonstration,
/// // comparison, e-stop, choice): sharp in comparisons.
/// let likes_red = Vec4::new(1.0, -1.0, 0.0, 0.0);
/// let person = SimulatedHuman::rational(likes_red, [1.0, 50.0, 1.0, 1.0])?;
/// assert_eq!(person.beta(FeedbackType::Comparison), 50.0);
///
/// // At beta = 50 a return gap of 2 leaves blue a chance of 1 / (1 + e^100).
/// let red = Trajectory::new(&[0, 10], &[1])?;
/// let blue = Trajectory::new(&[0, 1], &[3])?;
/// let ask = Query::Comparison { a: &red, b: &blue };
/// let mut rng = SplitMix64::new(7);
/// for _ in 0..20 {
///     let answer = person.answer(&world, &ask, &mut [], &mut [], &mut rng)?;
///     assert_eq!(answer, Answer::Comparison(Preference::A));
/// }
///
/// // Demonstrations plan: a workspace and a value table, in caller memory.
/// // The same seed gives the same demonstration, one the world can produce.
/// let mut ws = Box::new(plan::workspace());
/// let mut table = vec![0.0f32; plan::value_table_len(&world)];
/// let mut demo = |seed| {
///     let mut rng = SplitMix64::new(seed);
///     person.demonstration(&world, 0, &mut ws[..], &mut table, &mut rng)
/// };
/// let (d1, d2) = (demo(11)?, demo(11)?);
/// assert_eq!(d1, d2);
/// assert_eq!(d1.start(), 0);
/// world.check(&d1)?;
/// # Ok::<(), betafit::Error>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulatedHuman {
    theta: Vec4,
    beta: [f32; FeedbackType::COUNT],
    spec: PlanSpec,
}

impl SimulatedHuman {
    /// A person with reward `theta`, `beta[k]` for feedback type `k` (indexed
    /// by [`FeedbackType::index`]) and planner `spec` (myopia `gamma_h` and a bias).
    pub fn new(
        theta: Vec4,
        beta: [f32; FeedbackType::COUNT],
        spec: PlanSpec,
    ) -> Result<Self, Error> {
        if !theta.is_finite() {
            return Err(Error::NotFinite);
        }
        for &b in &beta {
            check_beta(b)?;
        }
        // Re-validate: a PlanSpec is only built through its checked constructor,
        // but a copy from elsewhere costs nothing to check again.
        let spec = PlanSpec::new(spec.gamma(), spec.bias())?;
        Ok(SimulatedHuman { theta, beta, spec })
    }

    /// An unbiased Boltzmann-rational person.
    pub fn rational(theta: Vec4, beta: [f32; FeedbackType::COUNT]) -> Result<Self, Error> {
        Self::new(theta, beta, PlanSpec::UNBIASED)
    }

    /// The same person asked to optimise another reward (a calibration reward).
    pub fn with_reward(&self, theta: Vec4) -> Result<Self, Error> {
        Self::new(theta, self.beta, self.spec)
    }

    /// The true reward.
    pub fn theta(&self) -> Vec4 {
        self.theta
    }

    /// The true beta of a feedback type.
    pub fn beta(&self, kind: FeedbackType) -> f32 {
        self.beta.get(kind.index()).copied().unwrap_or(1.0)
    }

    /// The planner (myopia and bias).
    pub fn spec(&self) -> PlanSpec {
        self.spec
    }

    /// The demonstrating agent (reward, demonstration beta, planner); with
    /// [`crate::plan::soft_value_table`] and
    /// [`sample::demonstration_from_table`] it draws many demonstrations from
    /// one table.
    pub fn agent(&self) -> Agent {
        Agent {
            theta: self.theta,
            beta: self.beta(FeedbackType::Demonstration),
            spec: self.spec,
        }
    }

    /// Sample a demonstration from `start`. `ws` is a
    /// [`crate::plan::workspace_len`] workspace, `table` holds
    /// [`crate::plan::value_table_len`] values.
    pub fn demonstration(
        &self,
        world: &World,
        start: usize,
        ws: &mut [Lanes],
        table: &mut [f32],
        rng: &mut dyn RngCore,
    ) -> Result<Trajectory, Error> {
        sample::demonstration(world, &self.agent(), start, ws, table, rng)
    }

    /// Sample a comparison: A with probability `sigma(beta (r_A - r_B))`, the
    /// returns discounted by `gamma_h`.
    pub fn comparison(
        &self,
        world: &World,
        a: &Trajectory,
        b: &Trajectory,
        rng: &mut dyn RngCore,
    ) -> Result<Preference, Error> {
        world.check(a)?;
        world.check(b)?;
        let g = self.spec.gamma();
        let gr = world.goal_reward();
        let r_a = world.features(a, g).ret(self.theta, gr);
        let r_b = world.features(b, g).ret(self.theta, gr);
        sample::comparison(self.beta(FeedbackType::Comparison), r_a, r_b, rng)
    }

    /// Sample an e-stop time: `t` with probability `softmax(beta r(xi_{0:t}))`,
    /// the prefix returns discounted by `gamma_h`.
    pub fn estop(
        &self,
        world: &World,
        traj: &Trajectory,
        rng: &mut dyn RngCore,
    ) -> Result<usize, Error> {
        sample::estop(
            world,
            traj,
            self.theta,
            self.beta(FeedbackType::EStop),
            self.spec.gamma(),
            rng,
        )
    }

    /// Sample a general choice: option `j` with probability `softmax(beta r_j)`.
    pub fn choice(
        &self,
        world: &World,
        options: &[Features],
        rng: &mut dyn RngCore,
    ) -> Result<usize, Error> {
        sample::choice(
            self.beta(FeedbackType::Choice),
            options,
            self.theta,
            world.goal_reward(),
            rng,
        )
    }

    /// Answer any design. `ws` and `table` are only used by demonstrations
    /// (see [`SimulatedHuman::demonstration`]); other designs accept empty slices.
    pub fn answer(
        &self,
        world: &World,
        design: &Query<'_>,
        ws: &mut [Lanes],
        table: &mut [f32],
        rng: &mut dyn RngCore,
    ) -> Result<Answer, Error> {
        Ok(match *design {
            Query::Demonstration { start } => {
                Answer::Demonstration(self.demonstration(world, start, ws, table, rng)?)
            }
            Query::Comparison { a, b } => Answer::Comparison(self.comparison(world, a, b, rng)?),
            Query::EStop { traj } => Answer::EStop(self.estop(world, traj, rng)?),
            Query::Choice { options } => Answer::Choice(self.choice(world, options, rng)?),
        })
    }

    /// Answer a calibration query under the known reward `reward` (this
    /// person's betas and bias, another reward), packed for [`crate::fit`].
    pub fn calibrate(
        &self,
        world: &World,
        reward: Vec4,
        design: &Query<'_>,
        ws: &mut [Lanes],
        table: &mut [f32],
        rng: &mut dyn RngCore,
    ) -> Result<CalibrationObservation, Error> {
        let person = self.with_reward(reward)?;
        let answer = match (*design, person.answer(world, design, ws, table, rng)?) {
            (_, Answer::Demonstration(t)) => CalibrationAnswer::Demonstration(t),
            (Query::Comparison { a, b }, Answer::Comparison(preferred)) => {
                CalibrationAnswer::Comparison {
                    a: *a,
                    b: *b,
                    preferred,
                }
            }
            (Query::EStop { traj }, Answer::EStop(stop)) => {
                CalibrationAnswer::EStop { traj: *traj, stop }
            }
            (Query::Choice { options }, Answer::Choice(chosen)) => {
                CalibrationAnswer::choice(options, chosen)?
            }
            _ => return Err(Error::AnswerMismatch),
        };
        Ok(CalibrationObservation { reward, answer })
    }
}

/// A simulated human with the buffers and randomness it needs to answer:
/// the [`Respondent`] of the active-learning loop in simulations.
pub struct SimulatedRespondent<'a> {
    /// The person.
    pub human: SimulatedHuman,
    /// Planning workspace ([`crate::plan::workspace_len`] lanes).
    pub ws: &'a mut [Lanes],
    /// Value table ([`crate::plan::value_table_len`] floats).
    pub table: &'a mut [f32],
    /// Source of randomness.
    pub rng: &'a mut dyn RngCore,
}

impl Respondent for SimulatedRespondent<'_> {
    fn answer(&mut self, world: &World, query: &Query<'_>) -> Result<Answer, Error> {
        self.human
            .answer(world, query, self.ws, self.table, &mut *self.rng)
    }
}
