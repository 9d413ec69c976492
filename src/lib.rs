//! # betafit
//!
//! Learn what a person wants from several kinds of feedback — demonstrations,
//! comparisons, e-stops, general choices — while modelling how rational the
//! person is for each kind (the rationality coefficient `beta_k`). The
//! mathematics is fixed by `docs/MODEL.md` (Ghosal, Zurek, Brown, Dragan, AAAI 2023).
//!
//! # Getting started
//!
//! A world, a hypothesis space with a prior, and a person's answers: each
//! feedback type's beta is fitted from answers under a reward the person was
//! told (calibration), then the posterior over the unknown reward is updated
//! with that beta. Every buffer is the caller's (here on the stack).
//!
//! ```
//! use betafit::fit::{fit_mle, BetaRange};
//! use betafit::posterior::super_fibonacci;
//! use betafit::rng::SplitMix64;
//! use betafit::sim::{Query, SimulatedHuman};
//! use betafit::{plan, sample, FeedbackType, Observation, Posterior, Vec4, World, LANES};
//!
//! let mut colours = [0u8; 100];
//! betafit::world::random_colours(7, &mut colours);
//! let world = World::paper(&colours); // 10 x 10, goal bottom-right
//! let mut ws = [[0.0f32; LANES]; 300]; // plan::workspace_len(&world)
//! let mut table = [0.0f32; 2600]; // plan::value_table_len(&world)
//! assert_eq!((ws.len(), table.len()), (plan::workspace_len(&world), plan::value_table_len(&world)));
//! let mut rng = SplitMix64::new(1);
//!
//! // A person who compares trajectories with beta = 3 (unknown to us).
//! let truth = Vec4::new(0.5, -0.5, 0.5, -0.5);
//! let person = SimulatedHuman::rational(truth, [1.0, 3.0, 1.0, 1.0])?;
//!
//! // Calibration: 200 comparisons of random walks under a known reward.
//! let known = Vec4::new(1.0, 0.0, 0.0, 0.0);
//! let walker = plan::Agent::new(Vec4::ZERO, 0.0);
//! let mut answers = Vec::new();
//! for i in 0..200 {
//!     let a = sample::demonstration(&world, &walker, i % 100, &mut ws, &mut table, &mut rng)?;
//!     let b = sample::demonstration(&world, &walker, i % 100, &mut ws, &mut table, &mut rng)?;
//!     let q = Query::Comparison { a: &a, b: &b };
//!     answers.push(person.calibrate(&world, known, &q, &mut ws, &mut table, &mut rng)?);
//! }
//! let beta = fit_mle(&world, &answers, BetaRange::DEFAULT, &mut ws)?.beta;
//! assert!((beta - 3.0).abs() < 1.0, "fitted beta {beta}");
//!
//! // Inference: 256 candidate rewards, a uniform prior, one new comparison
//! // answered under the unknown reward, with the fitted beta.
//! let mut thetas = [Vec4::ZERO; 256];
//! super_fibonacci(&mut thetas);
//! let mut logw = [0.0f32; 256];
//! let mut post = Posterior::uniform(&thetas, &mut logw)?;
//! let a = sample::demonstration(&world, &walker, 0, &mut ws, &mut table, &mut rng)?;
//! let b = sample::demonstration(&world, &walker, 0, &mut ws, &mut table, &mut rng)?;
//! let preferred = person.comparison(&world, &a, &b, &mut rng)?;
//! let before = post.summary().entropy;
//! post.update(&world, beta, &Observation::Comparison { a: &a, b: &b, preferred }, &mut ws)?;
//! assert!(post.summary().entropy <= before);
//! assert_eq!(FeedbackType::Comparison.index(), 1);
//! # Ok::<(), betafit::Error>(())
//! ```
//!
//! README.md has a complete study on a custom world (calibration, ten rounds
//! of [`ActiveLearner`](active::ActiveLearner), the posterior); the main types
//! each carry an example: [`World`], [`Trajectory`], [`Observation`],
//! [`Posterior`], [`fit::fit_mle`], [`fit::fit_bayes`], [`MarginalLearner`],
//! [`active::ActiveLearner`], [`SimulatedHuman`].
//!
//! # Layers
//!
//! The crate is `no_std` and never allocates: every buffer is the caller's.
//! Each module uses only those listed before it (`tests/layout.rs` checks
//! it), from the bottom layer up:
//!
//! - [`math`]: the only caller of `libm`, the f32 approximations, lane blocks,
//!   SIMD kernels and normalisation;
//! - `parallel` (feature `std`): the thread count and scoped threads over
//!   blocks of work that the modules above hand it; it knows no domain type;
//! - [`error`]: the one error type;
//! - [`rng`]: a small seeded PRNG and sampling helpers;
//! - [`world`]: grid dynamics, trajectories and their features (§1–3);
//! - [`hypotheses`]: the hypothesis space and its checks (§6);
//! - [`plan`]: soft and hard value iteration, several hypotheses per SIMD
//!   lane block, `O(S)` workspace (§4);
//! - [`metrics`]: regret and reward error (§10);
//! - [`feedback`]: observations, questions and answers, and the
//!   log-likelihood of each feedback type (§5);
//! - [`sample`]: trajectories drawn from a Boltzmann-rational policy (§4);
//! - [`policy_cache`]: for hosts, log-policies of every hypothesis cached
//!   for one beta, so that demonstration updates are sums (§5);
//! - [`posterior`]: the exact posterior over the hypotheses (§6);
//! - [`fit`]: each feedback type's beta from calibration feedback, or
//!   marginalised without it (§7);
//! - [`active`]: expected information gain and the choice of the next
//!   question, across feedback types and for calibration (§9);
//! - [`sim`]: simulated people, optionally biased, answering any query (§8).
//!
//! The C ABI is the crate `betafit-ffi` (`ffi/`, header `include/betafit.h`);
//! this crate has no raw pointer and no panic handler, so a firmware that
//! depends on it (`default-features = false`) brings its own.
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
