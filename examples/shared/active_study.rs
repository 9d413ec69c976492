//! The study of `examples_c/active_study.c`, written with the Rust API and
//! printing the same lines; `tests/c_programs.rs` compares the C program's
//! output with it.

use betafit::active::{
    blocks_needed, demo_lanes_len, generate_trajectories, select, Belief, Candidates, DemoEig,
    DemoSample, DemoScratch, HypBlock, Offer,
};
use betafit::feedback::Observation;
use betafit::plan::{self, Agent};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rng::SplitMix64;
use betafit::world::random_colours;
use betafit::{metrics, sample, Preference, Trajectory, Vec4, World};
/// The active study of `examples_c/active_study.c` for `seed`, as the text
/// it prints: candidates generated from the posterior, the question of
/// largest EIG per unit cost (`active::select`), the simulated answer.
pub fn active_study_through_rust(seed: u64) -> String {
    use std::fmt::Write;
    const K: usize = 8;
    const SAMPLES: usize = 4;
    let mut out = String::new();
    let mut colours = [0u8; 100];
    random_colours(seed, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(&world)];
    let truth = Vec4::new(0.5, -0.5, 0.5, -0.5);
    let betas = [1.0f32, 10.0, 1.0, 1.0];
    let mut person = SplitMix64::new(seed);
    let starts = [0u16, 45, 90];
    let pairs: Vec<[u16; 2]> = (0..K as u16 / 2).map(|j| [2 * j, 2 * j + 1]).collect();
    let mut lanes = vec![[0.0f32; betafit::LANES]; demo_lanes_len(&world)];
    let mut samples = vec![DemoSample::EMPTY; K.max(starts.len() * SAMPLES)];
    let mut steps = vec![0u16; starts.len() * SAMPLES * world.horizon()];
    let mut results = vec![DemoEig::default(); starts.len()];
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(thetas.len())];
    for round in 1..=6u64 {
        let belief = Belief::rewards(&thetas, post.log_weights(), &mut blocks).unwrap();
        let mut pool = vec![Trajectory::at(0); K];
        let mut ds = DemoScratch {
            lanes: &mut lanes,
            samples: &mut samples,
            steps: &mut steps,
            results: &mut results,
        };
        let mut rng = SplitMix64::new(seed + round);
        generate_trajectories(&world, &belief, 1.0, Some(0), &mut ds, &mut rng, &mut pool).unwrap();
        let offers = [
            Offer {
                candidates: Candidates::Demonstrations {
                    starts: &starts,
                    samples: SAMPLES,
                },
                cost: 2.0,
            },
            Offer {
                candidates: Candidates::Comparisons {
                    pool: &pool,
                    pairs: &pairs,
                },
                cost: 1.0,
            },
            Offer {
                candidates: Candidates::EStops { trajs: &pool },
                cost: 1.0,
            },
        ];
        let mut rng = SplitMix64::new(seed + 100 + round);
        let sel = select(&world, &belief, &betas, &offers, Some(&mut ds), &mut rng).unwrap();
        let best: Vec<f32> = sel.best.iter().take(3).map(|b| b.unwrap().eig).collect();
        let kind = ["demonstration", "comparison", "estop", "choice"][sel.kind.index()];
        writeln!(
            out,
            "round {round} ask {kind} {} eig {:.6} best {:.6} {:.6} {:.6}",
            sel.index, sel.eig, best[0], best[1], best[2]
        )
        .unwrap();
        let beta = betas[sel.kind.index()];
        match offers[sel.offer].candidates {
            Candidates::Demonstrations { .. } => {
                let agent = Agent::new(truth, betas[0]);
                let start = starts[sel.index] as usize;
                let d = sample::demonstration(
                    &world,
                    &agent,
                    start,
                    &mut ws[..],
                    &mut table,
                    &mut person,
                )
                .unwrap();
                post.update(
                    &world,
                    beta,
                    &Observation::Demonstrations(&[d]),
                    &mut ws[..],
                )
                .unwrap();
                writeln!(out, "answer: demonstration of {} steps", d.len()).unwrap();
            }
            Candidates::Comparisons { .. } => {
                let [i, j] = pairs[sel.index];
                let (a, b) = (&pool[i as usize], &pool[j as usize]);
                let ra = world.features(a, 1.0).ret(truth, world.goal_reward());
                let rb = world.features(b, 1.0).ret(truth, world.goal_reward());
                let preferred = sample::comparison(betas[1], ra, rb, &mut person).unwrap();
                post.update(
                    &world,
                    beta,
                    &Observation::Comparison { a, b, preferred },
                    &mut ws[..],
                )
                .unwrap();
                let p = if preferred == Preference::A { "A" } else { "B" };
                writeln!(out, "answer: preferred {p}").unwrap();
            }
            _ => {
                let t = &pool[sel.index];
                let stop = sample::estop(&world, t, truth, betas[2], 1.0, &mut person).unwrap();
                post.update(
                    &world,
                    beta,
                    &Observation::EStop { traj: t, stop },
                    &mut ws[..],
                )
                .unwrap();
                writeln!(out, "answer: stop {stop} of {}", t.len()).unwrap();
            }
        }
        let sm = post.summary();
        writeln!(out, "entropy {:.6} map {}", sm.entropy, sm.map).unwrap();
    }
    let sm = post.summary();
    let r = metrics::regret(&world, truth, sm.mean, 0, &mut ws[..]).unwrap();
    let m = sm.mean.to_array();
    writeln!(out, "mean {:.6} {:.6} {:.6} {:.6}", m[0], m[1], m[2], m[3]).unwrap();
    let mse = metrics::reward_mse(truth, sm.mean);
    writeln!(out, "regret {:.6} mse {:.6}", r.normalised, mse).unwrap();
    out
}
