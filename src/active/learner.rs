//! Asking and the loop: whoever answers ([`Respondent`]), and
//! [`ActiveLearner`], select → ask → update one round per call.

use super::{select, Belief, DemoScratch, HypBlock, Offer, Selection};
use crate::error::{check_beta, Error};
use crate::feedback::{Answer, FeedbackType, Query};
use crate::posterior::Posterior;
use crate::rng::SplitMix64;
use crate::world::{Trajectory, World};

// ---------------------------------------------------------------------------
// Asking: queries, answers, respondents
// ---------------------------------------------------------------------------

/// Whoever answers the questions: a person behind a callback, or a simulated human.
pub trait Respondent {
    /// Answer one question.
    fn answer(&mut self, world: &World, query: &Query<'_>) -> Result<Answer, Error>;
}

impl<F> Respondent for F
where
    F: FnMut(&World, &Query<'_>) -> Result<Answer, Error>,
{
    fn answer(&mut self, world: &World, query: &Query<'_>) -> Result<Answer, Error> {
        self(world, query)
    }
}

// ---------------------------------------------------------------------------
// The loop
// ---------------------------------------------------------------------------

/// Caller storage of one round: the belief's blocks and the demonstration
/// scratch (whose lanes also serve as the planning workspace of the update).
#[derive(Debug)]
pub struct RoundScratch<'a> {
    /// At least [`blocks_needed`](super::blocks_needed)`(N)` blocks.
    pub blocks: &'a mut [HypBlock],
    /// Demonstration storage (its lanes: at least [`demo_lanes_len`](super::demo_lanes_len)).
    pub demo: DemoScratch<'a>,
}

/// One completed round.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Round {
    /// What was asked, and each type's best EIG.
    pub selection: Selection,
    /// What the person answered.
    pub answer: Answer,
}

/// Select → ask → update for a fixed number of rounds, one round per call
/// to [`ActiveLearner::round`] (so that a firmware loop can interleave it
/// with other work). Queries are scored with `select_betas` and answers are
/// folded into the posterior with `infer_betas` (usually the same: the
/// fitted betas of each type).
///
/// # Example
///
/// Ten questions, each the comparison of largest information gain among the
/// pairs of four one-step trajectories, answered by a person behind a
/// callback: the posterior over 64 rewards moves from uniform (mean near
/// zero, entropy `ln 64`) to near the person's reward.
///
/// ```
/// use betafit::active::{all_pairs, blocks_needed, demo_lanes_len, ActiveLearner};
/// use betafit::active::{Answer, Candidates, DemoScratch, HypBlock, Offer, Query, RoundScratch};
/// use betafit::posterior::super_fibonacci;
/// use betafit::rng::SplitMix64;
/// use betafit::{sample, Posterior, Trajectory, Vec4, World, WorldConfig, LANES};
///
/// let world = World::new(&WorldConfig {
///     width: 3,
///     height: 2,
///     colours: &[0, 1, 2, 3, 0, 1],
///     goal: 5,
///     eps: 0.1,
///     horizon: 4,
///     goal_reward: 0.0,
/// })?;
/// // One step onto red, blue, green and yellow, and every pair of them.
/// let pool = [
///     Trajectory::new(&[0, 0], &[0])?,
///     Trajectory::new(&[0, 1], &[3])?,
///     Trajectory::new(&[1, 2], &[3])?,
///     Trajectory::new(&[0, 3], &[1])?,
/// ];
/// let mut pairs = [[0u16; 2]; 6];
/// let n = all_pairs(pool.len(), &mut pairs);
/// let offers = [Offer::new(Candidates::Comparisons { pool: &pool, pairs: &pairs[..n] })];
///
/// let mut thetas = vec![Vec4::ZERO; 64];
/// super_fibonacci(&mut thetas);
/// let truth = thetas[17];
/// let mut logw = vec![0.0f32; thetas.len()];
/// let mut posterior = Posterior::uniform(&thetas, &mut logw)?;
/// let before = posterior.summary();
///
/// // The person: Boltzmann-rational with beta = 4 under `truth`.
/// let mut rng = SplitMix64::new(3);
/// let mut person = |world: &World, query: &Query<'_>| match query {
///     Query::Comparison { a, b } => {
///         let ret = |t: &Trajectory| world.features(t, 1.0).ret(truth, world.goal_reward());
///         Ok(Answer::Comparison(sample::comparison(4.0, ret(a), ret(b), &mut rng)?))
///     }
///     _ => unreachable!("only comparisons are offered"),
/// };
///
/// let mut blocks = vec![HypBlock::EMPTY; blocks_needed(thetas.len())];
/// let mut lanes = vec![[0.0f32; LANES]; demo_lanes_len(&world)];
/// // No demonstration is offered: the lanes serve as the update's workspace.
/// let demo = DemoScratch {
///     lanes: &mut lanes,
///     samples: &mut [],
///     steps: &mut [],
///     results: &mut [],
/// };
/// let mut scratch = RoundScratch { blocks: &mut blocks, demo };
/// let mut learner = ActiveLearner::new(10, [4.0; 4], [4.0; 4], 1)?;
/// let (post, ask) = (&mut posterior, &mut person);
/// while let Some(round) = learner.round(&world, post, &offers, &mut scratch, ask)? {
///     assert!(round.selection.eig > 0.0);
/// }
///
/// let after = posterior.summary();
/// assert!(before.mean.dot(truth).abs() < 0.05);
/// assert!(after.mean.normalize().dot(truth) > 0.85);
/// assert!(after.entropy < before.entropy - 2.0);
/// # Ok::<(), betafit::Error>(())
/// ```
#[derive(Clone, Copy, Debug)]
pub struct ActiveLearner {
    select_betas: [f32; FeedbackType::COUNT],
    infer_betas: [f32; FeedbackType::COUNT],
    rounds: usize,
    done: usize,
    rng: SplitMix64,
}

impl ActiveLearner {
    /// A learner for `rounds` questions, deterministic for `seed`.
    pub fn new(
        rounds: usize,
        select_betas: [f32; FeedbackType::COUNT],
        infer_betas: [f32; FeedbackType::COUNT],
        seed: u64,
    ) -> Result<Self, Error> {
        for &b in select_betas.iter().chain(&infer_betas) {
            check_beta(b)?;
        }
        Ok(ActiveLearner {
            select_betas,
            infer_betas,
            rounds,
            done: 0,
            rng: SplitMix64::new(seed),
        })
    }

    /// Rounds still to run.
    pub fn remaining(&self) -> usize {
        self.rounds - self.done
    }

    /// Run one round: choose among `offers` under the posterior, ask, update
    /// the posterior. `Ok(None)` once every round has run. On error the
    /// posterior and the learner's generator are unchanged and the round is
    /// not counted.
    pub fn round(
        &mut self,
        world: &World,
        posterior: &mut Posterior<'_>,
        offers: &[Offer<'_>],
        scratch: &mut RoundScratch<'_>,
        respondent: &mut dyn Respondent,
    ) -> Result<Option<Round>, Error> {
        if self.done >= self.rounds {
            return Ok(None);
        }
        // So that a retry asks what a run without the failure would have asked.
        let rng = self.rng;
        let result = self.try_round(world, posterior, offers, scratch, respondent);
        if result.is_err() {
            self.rng = rng;
        }
        result
    }

    fn try_round(
        &mut self,
        world: &World,
        posterior: &mut Posterior<'_>,
        offers: &[Offer<'_>],
        scratch: &mut RoundScratch<'_>,
        respondent: &mut dyn Respondent,
    ) -> Result<Option<Round>, Error> {
        let selection = {
            let belief = Belief::rewards(
                posterior.hypotheses(),
                posterior.log_weights(),
                scratch.blocks,
            )?;
            select(
                world,
                &belief,
                &self.select_betas,
                offers,
                Some(&mut scratch.demo),
                &mut self.rng,
            )?
        };
        let query = selection.query(offers).ok_or(Error::NoCandidates)?;
        let answer = respondent.answer(world, &query)?;
        let mut demo = [Trajectory::at(0)];
        let obs = answer.observation(&query, &mut demo)?;
        let beta = self
            .infer_betas
            .get(query.kind().index())
            .copied()
            .unwrap_or(1.0);
        posterior.update(world, beta, &obs, scratch.demo.lanes)?;
        self.done += 1;
        Ok(Some(Round { selection, answer }))
    }
}
