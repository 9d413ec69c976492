//! The experiments that need active learning (MODEL.md §9): infogain
//! (Fig. 4a), active (Fig. 4b, App. I), and active calibration (§9b) for
//! beta-fit. Waiting for `betafit::active`.

use super::common::Ctx;
use super::{Config, Experiment};
use betafit::sim::SimulatedHuman;
use betafit::{FeedbackType, World};
use rand_core::RngCore;

/// The experiments of this module.
pub fn list() -> Vec<Experiment> {
    Vec::new()
}

/// Active calibration (§9b): the beta estimate from actively chosen queries.
pub fn active_calibration(
    _cfg: &Config,
    _ctx: &mut Ctx,
    _world: &World,
    _person: &SimulatedHuman,
    _kind: FeedbackType,
    _rng: &mut dyn RngCore,
) -> Option<f32> {
    None
}
