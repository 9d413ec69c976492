//! What a planner is: its discount and bias ([`PlanSpec`], MODEL.md §4 and
//! §8), and an agent that plans with one reward and one rationality.

use crate::error::{check_discount, Error};
use glam::Vec4;

/// How a planner departs from the unbiased soft-optimal agent (§8).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Bias {
    /// The agent of §4.
    #[default]
    None,
    /// Extremal with weight `alpha in [0, 1]`: backs up
    /// `max(r, (1 - alpha) r + alpha * gamma * V')`.
    Extremal(f32),
    /// Optimism (`tau > 0`) or pessimism (`tau < 0`): transition
    /// probabilities tilted by `exp(tau * (r + gamma V'))`.
    Optimism(f32),
}

/// Discount and bias of a planner; the rationality is per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanSpec {
    pub(super) gamma: f32,
    pub(super) bias: Bias,
}

impl Default for PlanSpec {
    fn default() -> Self {
        PlanSpec::UNBIASED
    }
}

impl PlanSpec {
    /// The learner's planner: `gamma = 1`, no bias.
    pub const UNBIASED: PlanSpec = PlanSpec {
        gamma: 1.0,
        bias: Bias::None,
    };

    /// A planner with discount `gamma in [0, 1]` and a bias.
    pub fn new(gamma: f32, bias: Bias) -> Result<Self, Error> {
        check_discount(gamma)?;
        match bias {
            Bias::None => {}
            Bias::Extremal(a) => check_discount(a)?,
            Bias::Optimism(t) => {
                if !t.is_finite() {
                    return Err(Error::Bias);
                }
            }
        }
        Ok(PlanSpec { gamma, bias })
    }

    /// The discount.
    pub fn gamma(&self) -> f32 {
        self.gamma
    }
    /// The bias.
    pub fn bias(&self) -> Bias {
        self.bias
    }
}

/// One planning agent: a reward, a rationality and a planner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agent {
    /// Reward weights, one per colour.
    pub theta: Vec4,
    /// Rationality `beta >= 0`.
    pub beta: f32,
    /// Discount and bias.
    pub spec: PlanSpec,
}

impl Agent {
    /// The unbiased agent of §4 with reward `theta` and rationality `beta`.
    pub fn new(theta: Vec4, beta: f32) -> Self {
        Agent {
            theta,
            beta,
            spec: PlanSpec::UNBIASED,
        }
    }
}
