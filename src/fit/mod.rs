//! Fitting each feedback type's rationality `beta` (MODEL.md §7).
//!
//! - [`fit_mle`]: maximum likelihood from calibration feedback (§7a), with the
//!   61-point scan, golden-section refinement and bound rule of the spec;
//! - [`fit_bayes`]: the grid posterior with a normal prior on `log beta`
//!   (§7b), summarised by quantiles of its piecewise-linear CDF;
//! - [`MarginalLearner`]: no calibration at all (§7c): per type an `N x B`
//!   table of summed log-likelihoods, and the reward posterior with each
//!   type's beta marginalised exactly.
//!
//! Calibration observations are owned, `Copy` records
//! ([`CalibrationObservation`]): the caller keeps them in any slice.
//! Demonstrations evaluate up to [`LANES`](crate::math::LANES) beta values in
//! one backward pass (beta is the lane dimension), and demonstrations given
//! under the same calibration reward share that pass.
//!
//! One job per file: `calibration` (the owned calibration records and their
//! checks), `grid` (the beta range and the log-spaced grid with its prior),
//! `likelihood` (`f(beta)` of a calibration set, a block of betas per pass),
//! `pair` (the helper thread that shares those passes, feature `std`), `mle`
//! (the §7a scan and golden-section search), `bayes` (the §7b grid
//! posterior) and `marginal` (§7c). Everything public is re-exported here:
//! the paths are `betafit::fit::X`.

mod bayes;
mod calibration;
mod grid;
mod likelihood;
mod marginal;
mod mle;
#[cfg(feature = "std")]
mod pair;
mod reward_pass;

pub use bayes::{fit_bayes, BayesFit, BetaPosterior};
pub use calibration::{
    check_calibration, CalibrationAnswer, CalibrationObservation, MAX_CALIBRATION_OPTIONS,
};
pub(crate) use grid::grid_quantile;
pub use grid::{
    BetaGrid, BetaRange, BETA_GRID_POINTS, BETA_MAX, BETA_MIN, BETA_PRIOR_MEAN, BETA_PRIOR_SD,
};
pub use likelihood::log_likelihood;
pub use marginal::MarginalLearner;
pub use mle::{fit_mle, Bound, MleFit, SCAN_POINTS};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;
    use crate::feedback::Preference;
    use crate::math::LANES;
    use crate::world::{Trajectory, World};
    use glam::Vec4;

    pub(super) fn line() -> World {
        World::new(&crate::world::WorldConfig {
            width: 3,
            height: 1,
            colours: &[0, 1, 0],
            goal: 2,
            eps: 0.0,
            horizon: 2,
            goal_reward: 0.0,
        })
        .unwrap()
    }

    pub(super) fn traj(states: &[u16], actions: &[u8]) -> Trajectory {
        Trajectory::new(states, actions).unwrap()
    }

    pub(super) fn comparison(reward: Vec4, preferred: Preference) -> CalibrationObservation {
        CalibrationObservation {
            reward,
            answer: CalibrationAnswer::Comparison {
                a: traj(&[0, 0], &[0]),
                b: traj(&[0, 1], &[3]),
                preferred,
            },
        }
    }

    #[test]
    fn bad_calibration_input_is_rejected_and_leaves_outputs_unchanged() {
        let w = line();
        let mut ws = [[0.0; LANES]; 9];
        assert_eq!(
            fit_mle(&w, &[], BetaRange::DEFAULT, &mut ws),
            Err(Error::EmptyCalibration)
        );
        let bad = [comparison(
            Vec4::new(f32::NAN, 0.0, 0.0, 0.0),
            Preference::A,
        )];
        assert_eq!(
            fit_mle(&w, &bad, BetaRange::DEFAULT, &mut ws),
            Err(Error::NotFinite)
        );
        assert_eq!(BetaRange::new(1.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(BetaRange::new(0.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(BetaRange::new(-1.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(BetaRange::new(2.0, 1.0), Err(Error::BetaBounds));
        assert_eq!(
            BetaGrid::new(BetaRange::DEFAULT, 1, 0.0, 2.0),
            Err(Error::BetaGridPoints { points: 1 })
        );
        let good = [comparison(Vec4::X, Preference::A)];
        let mut logp = [7.0f32; 61];
        let grid = BetaGrid::DEFAULT;
        assert!(matches!(
            fit_bayes(&w, &[], &grid, &mut ws, &mut logp),
            Err(Error::EmptyCalibration)
        ));
        assert_eq!(logp, [7.0; 61]);
        let mut short = [7.0f32; 60];
        assert!(matches!(
            fit_bayes(&w, &good, &grid, &mut ws, &mut short),
            Err(Error::LengthMismatch { .. })
        ));
        assert_eq!(short, [7.0; 60]);
        let mixed = [
            good[0],
            CalibrationObservation {
                reward: Vec4::X,
                answer: CalibrationAnswer::EStop {
                    traj: traj(&[0, 1], &[3]),
                    stop: 1,
                },
            },
        ];
        assert_eq!(
            fit_mle(&w, &mixed, BetaRange::DEFAULT, &mut ws),
            Err(Error::MixedFeedback)
        );
    }
}
