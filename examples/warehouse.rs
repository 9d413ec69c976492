// examples/warehouse.rs, README's complete example: a custom world, beta
// fitted per feedback type from calibration answers, ten rounds of active
// learning with a simulated person, the posterior.

use betafit::active::{self, ActiveLearner, Candidates, DemoScratch, Offer, RoundScratch};
use betafit::fit::{fit_bayes, BetaGrid, CalibrationObservation};
use betafit::plan::{self, Agent};
use betafit::posterior::super_fibonacci;
use betafit::rng::SplitMix64;
use betafit::sim::{Query, SimulatedHuman, SimulatedRespondent};
use betafit::{metrics, sample, Error, FeedbackType, Posterior, Trajectory, Vec4, World};
use betafit::{WorldConfig, LANES};

fn main() -> Result<(), Error> {
    // A 7 x 5 warehouse floor; the features are the floor's colours:
    // 0 red = wet floor, 1 blue = carpet, 2 green = walkway, 3 yellow = loading zone.
    #[rustfmt::skip]
    let colours: [u8; 35] = [
        2, 2, 2, 1, 1, 3, 3,
        0, 0, 2, 1, 1, 3, 3,
        0, 0, 2, 2, 2, 2, 0,
        1, 1, 1, 0, 0, 2, 0,
        1, 1, 1, 0, 0, 2, 2,
    ];
    let world = World::new(&WorldConfig {
        width: 7,
        height: 5,
        colours: &colours,
        goal: 6, // the dock, top right
        eps: 0.05,
        horizon: 16,
        goal_reward: 0.0,
    })?;

    // 1000 unit reward vectors with a uniform prior; planning storage.
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; thetas.len()];
    let mut posterior = Posterior::uniform(&thetas, &mut logw)?;
    let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(&world)];
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut rng = SplitMix64::new(2023);

    // The person (simulated): a hidden reward, and a beta per feedback type
    // (demonstration, comparison, e-stop, choice) that the learner must fit.
    let truth = Vec4::new(-0.7, 0.1, 0.6, -0.2).normalize();
    let person = SimulatedHuman::rational(truth, [0.3, 5.0, 1.0, 1.0])?;

    // 1. Calibrate: the person answers under a reward they are told (avoid
    // the wet floor); each type's beta is fitted from 12 such answers.
    let known = Vec4::new(-1.0, 0.0, 0.0, 0.0);
    let walker = Agent::new(Vec4::ZERO, 0.0); // random walks as designs
    let mut betas = [1.0f32; 4];
    for kind in [
        FeedbackType::Demonstration,
        FeedbackType::Comparison,
        FeedbackType::EStop,
    ] {
        let mut answers: Vec<CalibrationObservation> = Vec::new();
        for i in 0..12 {
            let start = [0, 14, 28, 32][i % 4];
            let a = sample::demonstration(&world, &walker, start, &mut ws, &mut table, &mut rng)?;
            let b = sample::demonstration(&world, &walker, 34, &mut ws, &mut table, &mut rng)?;
            let design = match kind {
                FeedbackType::Demonstration => Query::Demonstration { start },
                FeedbackType::Comparison => Query::Comparison { a: &a, b: &b },
                _ => Query::EStop { traj: &a },
            };
            answers.push(person.calibrate(&world, known, &design, &mut ws, &mut table, &mut rng)?);
        }
        let mut logp = [0.0f32; 61];
        let fit = fit_bayes(&world, &answers, &BetaGrid::DEFAULT, &mut ws, &mut logp)?.summary();
        println!(
            "{kind:?} beta: {:.2} (90 % in {:.2} .. {:.2}; true {})",
            fit.median,
            fit.q05,
            fit.q95,
            person.beta(kind)
        );
        betas[kind.index()] = fit.median;
    }

    // 2. Ask: ten rounds of select -> ask -> update with the fitted betas,
    // among demonstrations from 4 starts and the comparisons and e-stops of 8
    // trajectories generated from the current posterior.
    let starts = [0u16, 14, 28, 32];
    let (k, m) = (8, active::DEFAULT_SAMPLES);
    let mut pairs = vec![[0u16; 2]; k * (k - 1) / 2];
    active::all_pairs(k, &mut pairs);
    let mut blocks = vec![active::HypBlock::EMPTY; active::blocks_needed(thetas.len())];
    let mut lanes = vec![[0.0f32; LANES]; active::demo_lanes_len(&world)];
    let mut samples = vec![active::DemoSample::EMPTY; starts.len() * m];
    let mut steps = vec![0u16; starts.len() * m * world.horizon()];
    let mut results = vec![active::DemoEig::default(); starts.len()];
    let mut pool = vec![Trajectory::at(0); k];
    let mut learner = ActiveLearner::new(10, betas, betas, 7)?;
    let mut person_rng = SplitMix64::new(11);
    while learner.remaining() > 0 {
        let mut demo = DemoScratch {
            lanes: &mut lanes,
            samples: &mut samples,
            steps: &mut steps,
            results: &mut results,
        };
        let belief = active::Belief::rewards(&thetas, posterior.log_weights(), &mut blocks)?;
        active::generate_trajectories(&world, &belief, 1.0, None, &mut demo, &mut rng, &mut pool)?;
        let offers = [
            Offer::new(Candidates::Demonstrations {
                starts: &starts,
                samples: m,
            }),
            Offer::new(Candidates::Comparisons {
                pool: &pool,
                pairs: &pairs,
            }),
            Offer::new(Candidates::EStops { trajs: &pool }),
        ];
        let mut respondent = SimulatedRespondent {
            human: person,
            ws: &mut ws,
            table: &mut table,
            rng: &mut person_rng,
        };
        let mut scratch = RoundScratch {
            blocks: &mut blocks,
            demo,
        };
        if let Some(r) = learner.round(
            &world,
            &mut posterior,
            &offers,
            &mut scratch,
            &mut respondent,
        )? {
            let s = posterior.summary();
            println!(
                "asked a {:?} (EIG {:.3} nats): entropy {:.3}",
                r.selection.kind, r.selection.eig, s.entropy
            );
        }
    }

    // 3. The posterior.
    let s = posterior.summary();
    let regret = metrics::regret(&world, truth, s.mean, 0, &mut ws)?;
    println!(
        "posterior mean {:.2?}, true {:.2?}",
        s.mean.to_array(),
        truth.to_array()
    );
    println!(
        "entropy {:.3} nats, MAP #{} {:.2?}, regret {:.3}",
        s.entropy,
        s.map,
        thetas[s.map].to_array(),
        regret.normalised
    );
    Ok(())
}
