//! The experiments that need active learning (MODEL.md §9): infogain
//! (Fig. 4a), active (Fig. 4b, App. I), and active calibration (§9b) for
//! beta-fit.

use super::common::*;
use super::plot::{self, LinePanel, Series};
use super::report::{Row, Summary};
use super::{derive, execute, name_hash, Config, Experiment};
use betafit::active::{
    all_pairs, beta_grid, beta_grid_quantile, beta_grid_update, beta_log_prior, blocks_needed,
    demo_lanes_len, eig_comparisons, eig_demonstrations, eig_estop, generate_trajectories, select,
    ActiveLearner, Belief, Candidates, DemoEig, DemoSample, DemoScratch, HypBlock, Offer,
    RoundScratch, BETA_GRID_POINTS, BETA_PRIOR_SD, UNIT_BETAS,
};
use betafit::posterior::Posterior;
use betafit::rand_core::RngCore;
use betafit::sim::{SimulatedHuman, SimulatedRespondent};
use betafit::{FeedbackType, Lanes, Trajectory, World, LANES};
use std::io;
use std::path::Path;

/// The experiments of this module.
pub fn list() -> Vec<Experiment> {
    vec![
        Experiment {
            name: "infogain",
            title: "best expected information gain per type against a common beta (Fig. 4a)",
            run: infogain,
            report: infogain_report,
        },
        Experiment {
            name: "active",
            title: "active learning with correct or default beta (Fig. 4b, App. I)",
            run: active,
            report: active_report,
        },
    ]
}

/// Owned storage for a [`DemoScratch`].
pub struct DemoStore {
    lanes: Vec<Lanes>,
    samples: Vec<DemoSample>,
    steps: Vec<u16>,
    results: Vec<DemoEig>,
}

impl DemoStore {
    /// Room for `starts x m` estimator samples or `k` generated trajectories.
    pub fn new(world: &World, starts: usize, m: usize, k: usize) -> Self {
        let n = (starts * m).max(k).max(1);
        DemoStore {
            lanes: vec![[0.0; LANES]; demo_lanes_len(world)],
            samples: vec![DemoSample::EMPTY; n],
            steps: vec![0; n * world.horizon()],
            results: vec![DemoEig::default(); starts.max(1)],
        }
    }

    /// The scratch view.
    pub fn scratch(&mut self) -> DemoScratch<'_> {
        DemoScratch {
            lanes: &mut self.lanes,
            samples: &mut self.samples,
            steps: &mut self.steps,
            results: &mut self.results,
        }
    }
}

/// The first `n` non-goal cells.
fn starts(world: &World, n: usize) -> Vec<u16> {
    (0..world.cells())
        .filter(|&c| c != world.goal())
        .take(n)
        .map(|c| c as u16)
        .collect()
}

// ---------------------------------------------------------------------------
// infogain (Fig. 4a)
// ---------------------------------------------------------------------------

/// The common betas of Fig. 4a.
pub const INFO_BETAS: [f32; 8] = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0];

fn infogain(cfg: &Config) -> Vec<Row> {
    let cells = INFO_BETAS.to_vec();
    let sc_ = &cfg.scale;
    execute(cfg, "infogain", &cells, sc_.seeds, |ctx, &beta, job| {
        infogain_job(cfg, ctx, beta, job)
    })
}

/// One world of `infogain`: under the uniform prior, the best EIG of a
/// demonstration (from the first `infogain_starts` cells, with its Monte Carlo
/// standard error), of a comparison (all pairs of `infogain_pool` trajectories
/// generated from the prior with beta 1) and of an e-stop (those trajectories),
/// every type with rationality `beta`.
pub fn infogain_job(cfg: &Config, ctx: &mut Ctx, beta: f32, job: &super::Job) -> Vec<Row> {
    let sc_ = &cfg.scale;
    let sc = Scenario::new(ctx, cfg.seed, job.seed);
    let w = &sc.world;
    let n = ctx.thetas.len();
    let logw = vec![-(n as f32).ln(); n];
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(n)];
    let belief = Belief::rewards(&ctx.thetas, &logw, &mut blocks).expect("belief");
    let st = starts(w, sc_.infogain_starts);
    let k = sc_.infogain_pool;
    let mut store = DemoStore::new(w, st.len(), sc_.demo_samples, k);
    // The candidate pool depends on the seed index only: every beta sees the same designs.
    let mut pool_rng = job_rng(derive(&[
        cfg.seed,
        name_hash("infogain-pool"),
        job.seed as u64,
    ]));
    let mut pool = vec![Trajectory::at(0); k];
    generate_trajectories(
        w,
        &belief,
        1.0,
        None,
        &mut store.scratch(),
        &mut pool_rng,
        &mut pool,
    )
    .expect("pool");
    let mut pairs = vec![[0u16; 2]; k * (k - 1) / 2];
    let np = all_pairs(k, &mut pairs);
    let mut comp = vec![0.0f32; np];
    eig_comparisons(w, &belief, beta, &pool, &pairs[..np], &mut comp).expect("eig");
    let best_comp = comp.iter().copied().fold(0.0f32, f32::max);
    let best_estop = pool
        .iter()
        .map(|t| eig_estop(w, &belief, beta, t).expect("eig"))
        .fold(0.0f32, f32::max);
    let mut rng = job_rng(job.rng_seed);
    let mut s = store.scratch();
    eig_demonstrations(w, &belief, beta, &st, sc_.demo_samples, &mut s, &mut rng).expect("eig");
    let best_demo = s
        .results
        .iter()
        .take(st.len())
        .copied()
        .fold(DemoEig::default(), |a, r| if r.eig > a.eig { r } else { a });
    [
        (
            FeedbackType::Demonstration,
            best_demo.eig,
            best_demo.std_error,
        ),
        (FeedbackType::Comparison, best_comp, 0.0),
        (FeedbackType::EStop, best_estop, 0.0),
    ]
    .into_iter()
    .map(|(kind, eig, se)| {
        Row::new(
            &[("beta", label(beta)), ("type", type_name(kind).into())],
            &[("eig", f64::from(eig)), ("mc_se", f64::from(se))],
        )
    })
    .collect()
}

fn infogain_report(s: &Summary, out: &Path) -> io::Result<String> {
    let types = s.values("type", &[]);
    let betas = s.values("beta", &[]);
    let series = types
        .iter()
        .map(|t| Series {
            name: t.clone(),
            points: betas
                .iter()
                .filter_map(|b| {
                    let x: f64 = b.parse().ok()?;
                    s.stat(&[("beta", b), ("type", t)], "eig")
                        .map(|(m, e)| (x, m, e))
                })
                .collect(),
        })
        .collect();
    plot::lines(
        &out.join("infogain.svg"),
        "Best expected information gain per feedback type, uniform prior",
        &[LinePanel {
            title: "common beta for every type".into(),
            x_label: "beta".into(),
            y_label: "best EIG, nats (mean ± s.e. over worlds)".into(),
            x_log: true,
            y_log: false,
            series,
            diagonal: false,
            legend_left: true,
        }],
        1,
    )?;
    let mut t = format!(
        "Best EIG (nats) under the uniform prior (mean ± s.e. over {} worlds):\n\n",
        s.seeds()
    );
    t += &s.pivot(&[], &["beta"], "type", "eig", 4);
    Ok(t)
}

// ---------------------------------------------------------------------------
// active (Fig. 4b, App. I)
// ---------------------------------------------------------------------------

/// A setting of App. I: the person's betas and the default beta.
#[derive(Clone, Copy, Debug)]
pub struct Setting {
    /// Label.
    pub name: &'static str,
    /// True betas (demonstration, comparison, e-stop, choice).
    pub betas: [f32; 4],
    /// The default beta.
    pub default: f32,
}

/// Fig. 4b (default 1, §11) and App. I (default 10).
pub const SETTINGS: [Setting; 2] = [
    Setting {
        name: "0.1/10/1 default 1",
        betas: [0.1, 10.0, 1.0, 1.0],
        default: 1.0,
    },
    Setting {
        name: "1/0.5/0.1 default 10",
        betas: [1.0, 0.5, 0.1, 1.0],
        default: 10.0,
    },
];

fn active(cfg: &Config) -> Vec<Row> {
    let mut cells = Vec::new();
    for s in SETTINGS {
        for sel in ["correct", "default"] {
            for inf in ["correct", "default"] {
                cells.push((s, sel, inf));
            }
        }
    }
    let sc_ = &cfg.scale;
    execute(
        cfg,
        "active",
        &cells,
        sc_.active_seeds,
        |ctx, &(setting, sel, inf), job| {
            let sc = Scenario::new(ctx, cfg.seed, job.seed);
            let w = &sc.world;
            let pick = |v: &str| {
                if v == "correct" {
                    setting.betas
                } else {
                    [setting.default; 4]
                }
            };
            let mut rng = job_rng(job.rng_seed);
            let human = SimulatedHuman::rational(sc.truth, setting.betas).expect("person");
            let mut learner =
                ActiveLearner::new(sc_.active_rounds, pick(sel), pick(inf), rng.next_u64())
                    .expect("learner");
            let thetas = ctx.thetas.clone();
            let n = thetas.len();
            let mut logw = vec![0.0f32; n];
            let mut post = Posterior::uniform(&thetas, &mut logw).expect("posterior");
            let mut blocks = vec![HypBlock::EMPTY; blocks_needed(n)];
            let k = sc_.active_pool;
            let mut store = DemoStore::new(w, sc_.active_starts, sc_.demo_samples, k);
            let mut pool = vec![Trajectory::at(0); k];
            let mut pairs = vec![[0u16; 2]; k * (k - 1) / 2];
            let np = all_pairs(k, &mut pairs);
            // The person's own planning storage and randomness.
            let mut person_ws = Box::new(betafit::plan::workspace());
            let mut person_table = ctx.table.clone();
            let mut person_rng = job_rng(rng.next_u64());
            let mut person = SimulatedRespondent {
                human,
                ws: &mut person_ws[..],
                table: &mut person_table,
                rng: &mut person_rng,
            };
            let keys = |q: usize| {
                [
                    ("setting", setting.name.to_string()),
                    ("select", sel.to_string()),
                    ("infer", inf.to_string()),
                    ("queries", q.to_string()),
                ]
            };
            let mut rows = Vec::new();
            let (r0, m0) = score(ctx, w, sc.truth, post.log_weights());
            rows.push(Row::new(
                &keys(0),
                &[
                    ("regret", r0),
                    ("mse", m0),
                    ("demo", 0.0),
                    ("comp", 0.0),
                    ("estop", 0.0),
                ],
            ));
            for q in 1..=sc_.active_rounds {
                // Fresh candidates each round, drawn from the current posterior.
                {
                    let belief =
                        Belief::rewards(post.hypotheses(), post.log_weights(), &mut blocks)
                            .expect("belief");
                    generate_trajectories(
                        w,
                        &belief,
                        1.0,
                        None,
                        &mut store.scratch(),
                        &mut rng,
                        &mut pool,
                    )
                    .expect("pool");
                }
                let st: Vec<u16> = (0..sc_.active_starts)
                    .map(|_| random_start(w, &mut rng) as u16)
                    .collect();
                let offers = [
                    Offer::new(Candidates::Demonstrations {
                        starts: &st,
                        samples: sc_.demo_samples,
                    }),
                    Offer::new(Candidates::Comparisons {
                        pool: &pool,
                        pairs: &pairs[..np],
                    }),
                    Offer::new(Candidates::EStops { trajs: &pool }),
                ];
                let mut scratch = RoundScratch {
                    blocks: &mut blocks,
                    demo: store.scratch(),
                };
                let round = learner
                    .round(w, &mut post, &offers, &mut scratch, &mut person)
                    .expect("round")
                    .expect("a round left");
                let kind = round.selection.kind;
                let (r, m) = score(ctx, w, sc.truth, post.log_weights());
                let is = |k: FeedbackType| if kind == k { 1.0 } else { 0.0 };
                rows.push(Row::new(
                    &keys(q),
                    &[
                        ("regret", r),
                        ("mse", m),
                        ("demo", is(FeedbackType::Demonstration)),
                        ("comp", is(FeedbackType::Comparison)),
                        ("estop", is(FeedbackType::EStop)),
                    ],
                ));
            }
            rows
        },
    )
}

fn active_report(s: &Summary, out: &Path) -> io::Result<String> {
    let mut panels = Vec::new();
    for setting in s.values("setting", &[]) {
        let mut series = Vec::new();
        for sel in s.values("select", &[]) {
            for inf in s.values("infer", &[]) {
                let q = [
                    ("setting", setting.as_str()),
                    ("select", &sel),
                    ("infer", &inf),
                ];
                let points = s
                    .values("queries", &q)
                    .iter()
                    .filter_map(|n| {
                        let mut q2 = q.to_vec();
                        q2.push(("queries", n));
                        let x: f64 = n.parse().ok()?;
                        s.stat(&q2, "regret").map(|(m, e)| (x, m, e))
                    })
                    .collect();
                series.push(Series {
                    name: format!("A.L. {sel}, R.I. {inf}"),
                    points,
                });
            }
        }
        panels.push(LinePanel {
            title: format!("beta demo/comp/e-stop = {setting}"),
            x_label: "queries".into(),
            y_label: "normalised regret (mean ± s.e.)".into(),
            x_log: false,
            y_log: false,
            series,
            diagonal: false,
            legend_left: false,
        });
    }
    plot::lines(
        &out.join("active.svg"),
        "Active learning: beta for query selection (A.L.) x reward inference (R.I.)",
        &panels,
        2,
    )?;
    let last = s
        .values("queries", &[])
        .iter()
        .filter_map(|q| q.parse::<usize>().ok())
        .max()
        .unwrap_or(0)
        .to_string();
    let mut t = format!(
        "Normalised regret after {last} actively chosen queries (mean ± s.e., {} seeds):\n\n",
        s.seeds()
    );
    t += "| setting | A.L. beta | R.I. beta | regret | MSE | asked: demo / comp / e-stop |\n|---|---|---|---:|---:|---:|\n";
    for setting in s.values("setting", &[]) {
        for sel in s.values("select", &[]) {
            for inf in s.values("infer", &[]) {
                let q = [
                    ("setting", setting.as_str()),
                    ("select", &sel),
                    ("infer", &inf),
                    ("queries", &last),
                ];
                let (r, re) = s.stat(&q, "regret").unwrap_or((f64::NAN, f64::NAN));
                let (m, me) = s.stat(&q, "mse").unwrap_or((f64::NAN, f64::NAN));
                // Fraction of all queries of each type (over every round).
                let frac = |metric: &str| {
                    let v: Vec<f64> = s
                        .values("queries", &q[..3])
                        .iter()
                        .filter(|n| n.as_str() != "0")
                        .filter_map(|n| {
                            let mut q2 = q[..3].to_vec();
                            q2.push(("queries", n));
                            s.stat(&q2, metric).map(|x| x.0)
                        })
                        .collect();
                    v.iter().sum::<f64>() / v.len().max(1) as f64
                };
                t += &format!(
                    "| {setting} | {sel} | {inf} | {r:.3} ± {re:.3} | {m:.3} ± {me:.3} | {:.2} / {:.2} / {:.2} |\n",
                    frac("demo"),
                    frac("comp"),
                    frac("estop")
                );
            }
        }
    }
    Ok(t)
}

// ---------------------------------------------------------------------------
// Active calibration (§9b), used by beta-fit
// ---------------------------------------------------------------------------

/// Active calibration (§9b): for each of the calibration rewards, the
/// `CAL_PER_REWARD` designs of largest information about beta among
/// `calibration_candidates` random ones (the same kind of designs the MLE
/// and the Bayesian median get at random); the estimate is the median of the
/// beta grid posterior.
pub fn active_calibration(
    cfg: &Config,
    ctx: &mut Ctx,
    world: &World,
    person: &SimulatedHuman,
    kind: FeedbackType,
    rng: &mut dyn RngCore,
) -> Option<f32> {
    let k = cfg.scale.calibration_candidates.max(2);
    let mut grid = vec![0.0f32; BETA_GRID_POINTS];
    beta_grid(&mut grid).ok()?;
    let mut logp = vec![0.0f32; BETA_GRID_POINTS];
    beta_log_prior(&grid, BETA_PRIOR_SD, &mut logp).ok()?;
    let mut blocks = vec![HypBlock::EMPTY; blocks_needed(grid.len())];
    let mut store = DemoStore::new(world, k, cfg.scale.demo_samples, k);
    let mut pairs = vec![[0u16; 2]; k * (k - 1) / 2];
    let np = all_pairs(k, &mut pairs);
    for _ in 0..CAL_REWARDS {
        let reward = random_unit(rng);
        let trajs: Vec<Trajectory> = (0..k).map(|_| random_walk(ctx, world, rng)).collect();
        let st: Vec<u16> = (0..k).map(|_| random_start(world, rng) as u16).collect();
        for _ in 0..CAL_PER_REWARD {
            let offer = match kind {
                FeedbackType::Demonstration => Candidates::Demonstrations {
                    starts: &st,
                    samples: cfg.scale.demo_samples,
                },
                FeedbackType::Comparison => Candidates::Comparisons {
                    pool: &trajs,
                    pairs: &pairs[..np],
                },
                _ => Candidates::EStops { trajs: &trajs },
            };
            let offers = [Offer::new(offer)];
            let sel = {
                let belief = Belief::betas(reward, &grid, &logp, &mut blocks).ok()?;
                select(
                    world,
                    &belief,
                    &UNIT_BETAS,
                    &offers,
                    Some(&mut store.scratch()),
                    rng,
                )
                .ok()?
            };
            let design = offers[0].candidates.query(sel.index)?;
            let cal = person
                .calibrate(world, reward, &design, &mut ctx.ws[..], &mut ctx.table, rng)
                .ok()?;
            beta_grid_update(
                world,
                reward,
                &grid,
                &mut logp,
                &cal.answer.as_observation(),
                &mut ctx.ws[..],
            )
            .ok()?;
        }
    }
    beta_grid_quantile(&grid, &logp, 0.5).ok()
}
