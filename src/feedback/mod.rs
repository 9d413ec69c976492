//! Likelihoods of the feedback types (MODEL.md §5), in log space, for blocks of
//! hypotheses in SIMD lanes.
//!
//! Each function adds `log P(observation | theta_i, beta)` to `out[i]` for every
//! hypothesis `i`; the inputs must have been validated (see
//! [`Observation::check`]). Nothing here allocates or builds a table over
//! time: a demonstration streams over hypotheses, one backward pass per block.
//!
//! The files: what a person says ([`Observation`], [`FeedbackType`],
//! `observation.rs`) and is asked ([`Query`], [`Answer`], `query.rs`), the
//! checked entry points (`likelihood.rs`) and their scale checks
//! (`scale.rs`), and one file per feedback type's likelihood:
//! `demonstration.rs` (with `threaded.rs`, its threads under `std`),
//! `comparison.rs`, `estop.rs`, `choice.rs`.

mod choice;
mod comparison;
mod demonstration;
mod estop;
mod likelihood;
mod observation;
mod query;
mod scale;
#[cfg(feature = "std")]
mod threaded;

pub(crate) use choice::choice;
pub use choice::{choice_lanes, choice_log_prob};
pub(crate) use comparison::comparison;
pub use comparison::{comparison_log_prob, log_sigmoid_lanes};
pub(crate) use demonstration::demonstrations_serial;
pub use demonstration::{
    demonstrations_lanes, demonstrations_lanes_portable, demonstrations_portable,
};
pub(crate) use estop::estop;
pub(crate) use likelihood::add_validated;
pub use likelihood::{add_log_likelihoods, add_with_bound};
pub use observation::{FeedbackType, Observation, Preference};
pub use query::{Answer, Query};
pub use scale::MAX_SCALED_RETURN;
pub(crate) use scale::{check_scale, check_scale_with, theta_max};

use crate::world::MAX_HORIZON;

/// Largest number of options of a general choice (an e-stop has `L + 1`).
pub const MAX_OPTIONS: usize = MAX_HORIZON + 1;
