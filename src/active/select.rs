//! The selector: offers of candidate designs per feedback type, each with
//! its cost, and the choice of the design of largest EIG per unit cost.

use super::choice::{check_options, choice_kernel};
use super::comparison::{check_pairs, comparison_eig};
use super::estop::estop_kernel;
use super::{eig_demonstrations, Belief, DemoScratch, OVERFLOW};
use crate::error::{check_beta, Error};
use crate::feedback::{FeedbackType, Query};
use crate::world::{Features, Trajectory, World};
use rand_core::RngCore;

/// The candidate designs of one feedback type.
#[derive(Clone, Copy, Debug)]
pub enum Candidates<'a> {
    /// Demonstrations from these start states, `samples` Monte Carlo draws
    /// each ([`DEFAULT_SAMPLES`](super::DEFAULT_SAMPLES) is the spec's default).
    Demonstrations {
        /// Start cells.
        starts: &'a [u16],
        /// Samples per start state (`M`).
        samples: usize,
    },
    /// Comparisons of pairs of trajectories of a pool.
    Comparisons {
        /// The trajectories.
        pool: &'a [Trajectory],
        /// Index pairs into `pool`.
        pairs: &'a [[u16; 2]],
    },
    /// E-stops of robot trajectories.
    EStops {
        /// The trajectories.
        trajs: &'a [Trajectory],
    },
    /// General choices among option sets.
    Choices {
        /// The option sets.
        sets: &'a [&'a [Features]],
    },
}

impl<'a> Candidates<'a> {
    /// The feedback type of these designs.
    pub fn kind(&self) -> FeedbackType {
        match self {
            Candidates::Demonstrations { .. } => FeedbackType::Demonstration,
            Candidates::Comparisons { .. } => FeedbackType::Comparison,
            Candidates::EStops { .. } => FeedbackType::EStop,
            Candidates::Choices { .. } => FeedbackType::Choice,
        }
    }

    /// Number of designs.
    pub fn len(&self) -> usize {
        match self {
            Candidates::Demonstrations { starts, .. } => starts.len(),
            Candidates::Comparisons { pairs, .. } => pairs.len(),
            Candidates::EStops { trajs } => trajs.len(),
            Candidates::Choices { sets } => sets.len(),
        }
    }

    /// True when there is no design.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Design `index` as a question to ask.
    pub fn query(&self, index: usize) -> Option<Query<'a>> {
        match *self {
            Candidates::Demonstrations { starts, .. } => starts
                .get(index)
                .map(|&s| Query::Demonstration { start: s as usize }),
            Candidates::Comparisons { pool, pairs } => {
                let p = pairs.get(index)?;
                Some(Query::Comparison {
                    a: pool.get(p[0] as usize)?,
                    b: pool.get(p[1] as usize)?,
                })
            }
            Candidates::EStops { trajs } => trajs.get(index).map(|t| Query::EStop { traj: t }),
            Candidates::Choices { sets } => sets.get(index).map(|o| Query::Choice { options: o }),
        }
    }

    fn check(&self, world: &World) -> Result<(), Error> {
        match *self {
            Candidates::Demonstrations { starts, samples } => {
                if samples == 0 {
                    return Err(Error::Parameter {
                        what: "samples must be at least 1",
                    });
                }
                if starts.len() > u16::MAX as usize {
                    return Err(Error::Parameter {
                        what: "starts must hold at most 65535 start cells",
                    });
                }
                for &s in starts {
                    if s as usize >= world.cells() {
                        return Err(Error::StartOutOfRange { cell: s as usize });
                    }
                }
                Ok(())
            }
            Candidates::Comparisons { pool, pairs } => check_pairs(world, pool, pairs),
            Candidates::EStops { trajs } => {
                for t in trajs {
                    world.check(t)?;
                }
                Ok(())
            }
            Candidates::Choices { sets } => {
                for o in sets {
                    check_options(o)?;
                }
                Ok(())
            }
        }
    }
}

/// The designs of one type offered to the selector, and what asking one costs
/// (seconds or effort of the person; EIG per unit cost is maximised).
#[derive(Clone, Copy, Debug)]
pub struct Offer<'a> {
    /// The designs.
    pub candidates: Candidates<'a>,
    /// Cost of one question, `> 0` (default 1).
    pub cost: f32,
}

impl<'a> Offer<'a> {
    /// An offer of unit cost.
    pub fn new(candidates: Candidates<'a>) -> Self {
        Offer {
            candidates,
            cost: 1.0,
        }
    }
}

/// The best design of one feedback type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Best {
    /// Index of the offer.
    pub offer: usize,
    /// Index of the design within the offer.
    pub index: usize,
    /// Its EIG, nats.
    pub eig: f32,
}

/// What the selector chose, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Selection {
    /// Feedback type of the chosen design.
    pub kind: FeedbackType,
    /// Index of the offer it came from.
    pub offer: usize,
    /// Index of the design within the offer.
    pub index: usize,
    /// Its EIG, nats.
    pub eig: f32,
    /// Its EIG divided by the offer's cost (what was maximised, compared in
    /// f64: this f32 may be +inf for a tiny cost).
    pub score: f32,
    /// Each type's best design by EIG (`None` when the type was not offered).
    pub best: [Option<Best>; FeedbackType::COUNT],
}

impl Selection {
    /// The chosen design as a question, from the offers it was chosen among.
    pub fn query<'a>(&self, offers: &[Offer<'a>]) -> Option<Query<'a>> {
        offers.get(self.offer)?.candidates.query(self.index)
    }
}

/// Choose the design of largest EIG per unit cost among all offers (§9),
/// with rationality `betas[type]` for each type (times the belief's
/// per-hypothesis betas). Ties go to the earlier offer and design.
/// Demonstration offers need `scratch`; its `results` then hold the last
/// demonstration offer's estimates. Deterministic for a seeded `rng`.
pub fn select(
    world: &World,
    belief: &Belief<'_>,
    betas: &[f32; FeedbackType::COUNT],
    offers: &[Offer<'_>],
    mut scratch: Option<&mut DemoScratch<'_>>,
    rng: &mut dyn RngCore,
) -> Result<Selection, Error> {
    for &b in betas {
        check_beta(b)?;
    }
    for o in offers {
        if !(o.cost.is_finite() && o.cost > 0.0) {
            return Err(Error::Parameter {
                what: "cost must be finite and > 0",
            });
        }
        o.candidates.check(world)?;
        if let Candidates::Demonstrations { starts, samples } = o.candidates {
            let k = starts.len().checked_mul(samples).ok_or(OVERFLOW)?;
            let s = scratch.as_deref().ok_or(Error::BufferTooSmall {
                buffer: "scratch",
                needed: k,
                got: 0,
            })?;
            s.check(world, k)?;
            if s.steps.len() < k * world.horizon() {
                return Err(Error::BufferTooSmall {
                    buffer: "scratch.steps",
                    needed: k * world.horizon(),
                    got: s.steps.len(),
                });
            }
            if s.results.len() < starts.len() {
                return Err(Error::BufferTooSmall {
                    buffer: "scratch.results",
                    needed: starts.len(),
                    got: s.results.len(),
                });
            }
        }
    }
    let mut best: [Option<Best>; FeedbackType::COUNT] = [None; FeedbackType::COUNT];
    let mut chosen: Option<Selection> = None;
    // EIG per unit cost compared in f64: in f32 a tiny positive cost makes
    // every design of its type +inf, all tied, and the first would win.
    let mut chosen_score = f64::NEG_INFINITY;
    for (oi, o) in offers.iter().enumerate() {
        let kind = o.candidates.kind();
        let beta = betas.get(kind.index()).copied().unwrap_or(1.0);
        let mut consider = |index: usize, eig: f32| {
            let slot = &mut best[kind.index() & 3];
            if slot.is_none_or(|b| eig > b.eig) {
                *slot = Some(Best {
                    offer: oi,
                    index,
                    eig,
                });
            }
            let score = f64::from(eig) / f64::from(o.cost);
            if chosen.is_none() || score > chosen_score {
                chosen_score = score;
                chosen = Some(Selection {
                    kind,
                    offer: oi,
                    index,
                    eig,
                    score: eig / o.cost,
                    best: [None; FeedbackType::COUNT],
                });
            }
        };
        match o.candidates {
            Candidates::Demonstrations { starts, samples } => {
                if starts.is_empty() {
                    continue;
                }
                if let Some(s) = scratch.as_deref_mut() {
                    eig_demonstrations(world, belief, beta, starts, samples, s, rng)?;
                    for (j, r) in s.results.iter().take(starts.len()).enumerate() {
                        consider(j, r.eig);
                    }
                }
            }
            Candidates::Comparisons { pool, pairs } => {
                for (j, p) in pairs.iter().enumerate() {
                    if let (Some(a), Some(b)) = (pool.get(p[0] as usize), pool.get(p[1] as usize)) {
                        consider(j, comparison_eig(world, belief, beta, a, b));
                    }
                }
            }
            Candidates::EStops { trajs } => {
                for (j, t) in trajs.iter().enumerate() {
                    consider(j, estop_kernel(world, belief, beta, t));
                }
            }
            Candidates::Choices { sets } => {
                for (j, opts) in sets.iter().enumerate() {
                    consider(j, choice_kernel(belief, beta, opts, world.goal_reward()));
                }
            }
        }
    }
    let mut sel = chosen.ok_or(Error::NoCandidates)?;
    sel.best = best;
    Ok(sel)
}
