//! # betafit
//!
//! Learn what a person wants from several kinds of feedback — demonstrations,
//! comparisons, e-stops, general choices — while modelling how rational the
//! person is for each kind (the rationality coefficient `beta_k`). The
//! mathematics is fixed by `MODEL.md` (Ghosal, Zurek, Brown, Dragan, AAAI 2023).
//!
//! The crate is `no_std` and never allocates: every buffer is the caller's.
//! Data flows through the layers in this order:
//!
//! - [`world`]: grid dynamics, trajectories and their features (§1–3);
//! - [`plan`]: soft and hard value iteration, several hypotheses per SIMD
//!   lane block, `O(S)` workspace (§4);
//! - [`feedback`]: log-likelihoods of each feedback type (§5);
//! - [`posterior`]: hypothesis space and the exact posterior (§6);
//! - [`policy_cache`]: for hosts, log-policies of every hypothesis cached
//!   for one beta, so that demonstration updates are sums (§5);
//! - [`fit`]: each feedback type's beta from calibration feedback, or
//!   marginalised without it (§7);
//! - [`sim`]: simulated people, optionally biased, answering any query (§8);
//! - [`active`]: expected information gain and the choice of the next
//!   question, across feedback types and for calibration (§9);
//! - [`metrics`]: regret and reward error (§10);
//!
//! [`math`] is the only caller of `libm`; [`rng`] holds a small seeded PRNG.
#![no_std]
#![deny(unsafe_code)]
#![warn(missing_docs)]

// The core uses nothing from std and defines no panic handler, so a firmware
// that depends on it brings its own (panic-halt, panic-probe). Hosts get
// std's threads with feature `std`; unit tests link it for their harness.
#[cfg(any(feature = "std", test))]
extern crate std;

pub mod active;
pub mod error;
pub mod feedback;
pub mod fit;
pub mod hypotheses;
pub mod math;
pub mod metrics;
#[cfg(feature = "std")]
pub mod parallel;
pub mod plan;
pub mod policy_cache;
pub mod posterior;
pub mod rng;
pub mod sample;
pub mod sim;
pub mod world;

pub use error::Error;
pub use feedback::{FeedbackType, Observation, Preference, MAX_OPTIONS};
pub use fit::{
    BayesFit, BetaGrid, BetaPosterior, BetaRange, Bound, CalibrationAnswer, CalibrationObservation,
    MarginalLearner, MleFit,
};
pub use glam::Vec4;
pub use math::{Lanes, LANES};
pub use policy_cache::{policy_cache_len, PolicyCache};
pub use posterior::{Posterior, Summary, MAX_HYPOTHESES};
/// The random-number traits the library's generators implement and its
/// simulations take (`rand_core` 0.9): `use betafit::rand_core::RngCore;`
/// works without a second, possibly mismatched, `rand_core` in Cargo.toml.
pub use rand_core;
pub use sim::SimulatedHuman;
pub use world::{
    Features, Trajectory, World, WorldConfig, ACTIONS, COLOURS, MAX_CELLS, MAX_HEIGHT, MAX_HORIZON,
    MAX_WIDTH,
};
