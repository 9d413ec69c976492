//! The experiments that need no active learning: beta-fit (Table 2),
//! single (Fig. 2), bias (Fig. 3, App. D), no-calibration (§7c) and
//! default-beta (App. H).

use super::common::*;
use super::plot::{self, BarPanel, LinePanel, Series};
use super::report::{Row, Summary};
use super::{active_exp, execute, Config, Experiment, Job};
use betafit::fit::{BetaGrid, BetaRange, MarginalLearner};
use betafit::plan::{Bias, PlanSpec};
use betafit::sim::SimulatedHuman;
use betafit::{FeedbackType, Observation, Vec4};
use std::io;
use std::path::Path;

/// The experiments of this module, in run order.
pub fn list() -> Vec<Experiment> {
    vec![
        Experiment {
            name: "beta-fit",
            title: "beta estimation error per feedback type (Table 2)",
            run: beta_fit,
            report: beta_fit_report,
        },
        Experiment {
            name: "single",
            title: "regret and MSE after 5 observations of one type (Fig. 2)",
            run: single,
            report: single_report,
        },
        Experiment {
            name: "bias",
            title: "systematically biased people (Fig. 3, App. D)",
            run: bias,
            report: bias_report,
        },
        Experiment {
            name: "no-calibration",
            title: "beta marginalised without calibration (§7c, the paper's future work)",
            run: no_calibration,
            report: no_calibration_report,
        },
        Experiment {
            name: "default-beta",
            title: "the default beta's value on myopic demonstrations (App. H)",
            run: default_beta,
            report: default_beta_report,
        },
    ]
}

fn person(truth: Vec4, betas: [f32; 4], spec: PlanSpec) -> SimulatedHuman {
    SimulatedHuman::new(truth, betas, spec).expect("valid person")
}

fn type_by_name(name: &str) -> FeedbackType {
    TYPES
        .iter()
        .copied()
        .find(|k| type_name(*k) == name)
        .unwrap_or(FeedbackType::Demonstration)
}

/// `x` labels parsed back as numbers, in order.
fn numeric(values: &[String]) -> Vec<f64> {
    values
        .iter()
        .map(|v| v.parse().unwrap_or(f64::NAN))
        .collect()
}

/// One line per method: `metric` against the numeric label `x_key`.
fn method_series(
    s: &Summary,
    sel: &[(&str, &str)],
    x_key: &str,
    methods: &[String],
    metric: &str,
) -> Vec<Series> {
    let xs = s.values(x_key, sel);
    methods
        .iter()
        .map(|m| {
            let points = xs
                .iter()
                .zip(numeric(&xs))
                .filter_map(|(xl, x)| {
                    let mut q = sel.to_vec();
                    q.push((x_key, xl));
                    q.push(("method", m));
                    s.stat(&q, metric).map(|(mu, se)| (x, mu, se))
                })
                .collect();
            Series {
                name: m.clone(),
                points,
            }
        })
        .collect()
}

// ---------------------------------------------------------------------------
// beta-fit (Table 2)
// ---------------------------------------------------------------------------

/// The paper's beta* values for Table 2.
pub const FIT_BETAS: [f32; 5] = [0.1, 0.5, 1.0, 2.0, 5.0];

fn beta_fit(cfg: &Config) -> Vec<Row> {
    let cells: Vec<(FeedbackType, f32)> = TYPES
        .iter()
        .flat_map(|&k| FIT_BETAS.iter().map(move |&b| (k, b)))
        .collect();
    execute(
        cfg,
        "beta-fit",
        &cells,
        cfg.scale.seeds,
        |ctx, &(kind, beta), job| {
            let sc = Scenario::new(ctx, cfg.seed, job.seed);
            let mut rng = job_rng(job.rng_seed);
            let p = person(sc.truth, [beta; 4], PlanSpec::UNBIASED);
            let cal = calibration_set(ctx, &sc.world, &p, kind, &mut rng);
            let (mle, bayes) = fit(ctx, &sc.world, &cal);
            let grid = BetaGrid::DEFAULT;
            let (lo, hi) = (grid.beta(0), grid.beta(grid.len() - 1));
            let mut estimates = vec![
                ("MLE", mle.beta, mle.bound.is_some()),
                (
                    "Bayes median",
                    bayes.median,
                    bayes.median <= lo || bayes.median >= hi,
                ),
            ];
            if let Some(b) = active_exp::active_calibration(cfg, ctx, &sc.world, &p, kind, &mut rng)
            {
                estimates.push(("Active", b, b <= lo || b >= hi));
            }
            estimates
                .into_iter()
                .map(|(method, est, at_bound)| {
                    let abs = f64::from((est - beta).abs());
                    Row::new(
                        &[
                            ("type", type_name(kind).into()),
                            ("beta_star", label(beta)),
                            ("method", method.into()),
                        ],
                        &[
                            ("beta_hat", f64::from(est)),
                            ("abs_err", abs),
                            ("rel_err", abs / f64::from(beta)),
                            ("log_err", f64::from((est / beta).ln().abs())),
                            ("at_bound", if at_bound { 1.0 } else { 0.0 }),
                        ],
                    )
                })
                .collect()
        },
    )
}

fn beta_fit_report(s: &Summary, out: &Path) -> io::Result<String> {
    let methods = s.values("method", &[]);
    let panels: Vec<LinePanel> = s
        .values("type", &[])
        .iter()
        .map(|t| LinePanel {
            title: t.clone(),
            x_label: "true beta".into(),
            y_label: "fitted beta (mean ± s.e.)".into(),
            x_log: true,
            y_log: true,
            series: method_series(s, &[("type", t)], "beta_star", &methods, "beta_hat"),
            diagonal: true,
            legend_left: true,
        })
        .collect();
    plot::lines(
        &out.join("beta-fit.svg"),
        "Fitted beta against the true beta (4 rewards x 5 answers)",
        &panels,
        3,
    )?;
    let mut t = String::new();
    t += &format!(
        "Mean absolute error |beta_hat - beta*| (± s.e., {} seeds per cell):\n\n",
        s.seeds()
    );
    t += &s.pivot(&[], &["type", "beta_star"], "method", "abs_err", 3);
    t += "\nMedian relative error |beta_hat / beta* - 1| and fraction of estimates at a bound:\n\n";
    t += &format!("| type | beta_star | {} |\n", methods.join(" | "));
    t += &format!(
        "|---|---|{}\n",
        methods.iter().map(|_| "---:|").collect::<String>()
    );
    for ty in s.values("type", &[]) {
        for b in s.values("beta_star", &[("type", &ty)]) {
            let mut line = format!("| {ty} | {b} |");
            for m in &methods {
                let sel = [
                    ("type", ty.as_str()),
                    ("beta_star", b.as_str()),
                    ("method", m),
                ];
                let med = s.median(&sel, "rel_err").unwrap_or(f64::NAN);
                let at = s.stat(&sel, "at_bound").map_or(f64::NAN, |x| x.0);
                line += &format!(" {med:.3} ({:.0} % at bound) |", 100.0 * at);
            }
            t += &line;
            t.push('\n');
        }
    }
    t += "\nMean absolute error over all five beta* (the paper's Table 2: 0.054 / 0.06 / 0.048):\n\n";
    t += &format!(
        "| type | {} |\n|---|{}\n",
        methods.join(" | "),
        methods.iter().map(|_| "---:|").collect::<String>()
    );
    for ty in s.values("type", &[]) {
        let mut line = format!("| {ty} |");
        for m in &methods {
            let v: Vec<f64> = s
                .values("beta_star", &[("type", &ty)])
                .iter()
                .filter_map(|b| {
                    s.stat(&[("type", &ty), ("beta_star", b), ("method", m)], "abs_err")
                })
                .map(|x| x.0)
                .collect();
            line += &format!(" {:.3} |", v.iter().sum::<f64>() / v.len().max(1) as f64);
        }
        t += &line;
        t.push('\n');
    }
    Ok(t)
}

// ---------------------------------------------------------------------------
// single (Fig. 2)
// ---------------------------------------------------------------------------

/// The paper's beta* values for Fig. 2.
pub const SINGLE_BETAS: [f32; 5] = [0.1, 0.3, 1.0, 3.0, 10.0];

fn single(cfg: &Config) -> Vec<Row> {
    let cells: Vec<(FeedbackType, f32)> = TYPES
        .iter()
        .flat_map(|&k| SINGLE_BETAS.iter().map(move |&b| (k, b)))
        .collect();
    execute(
        cfg,
        "single",
        &cells,
        cfg.scale.seeds,
        |ctx, &(kind, beta), job| single_job(cfg, ctx, kind, beta, job),
    )
}

/// One seed of `single`: a person of rationality `beta` for every type is
/// calibrated (Fitted: the Bayesian median), then answers `INFER_OBS`
/// random queries of `kind`; Fitted, Default and Oracle posteriors from them.
pub fn single_job(
    cfg: &Config,
    ctx: &mut Ctx,
    kind: FeedbackType,
    beta: f32,
    job: &super::Job,
) -> Vec<Row> {
    let sc = Scenario::new(ctx, cfg.seed, job.seed);
    let mut rng = job_rng(job.rng_seed);
    let p = person(sc.truth, [beta; 4], PlanSpec::UNBIASED);
    let fitted = fitted_beta(ctx, &sc.world, &p, kind, &mut rng);
    let items = ask_many(ctx, &sc.world, &p, kind, INFER_OBS, &mut rng);
    [
        ("Fitted", fitted),
        ("Default", DEFAULT_BETA),
        ("Oracle", beta),
    ]
    .into_iter()
    .map(|(method, b)| {
        let (regret, mse) = infer(ctx, &sc.world, sc.truth, &items, &Model::unbiased(b));
        Row::new(
            &[
                ("type", type_name(kind).into()),
                ("beta_star", label(beta)),
                ("method", method.into()),
            ],
            &[("regret", regret), ("mse", mse), ("beta", f64::from(b))],
        )
    })
    .collect()
}

fn single_report(s: &Summary, out: &Path) -> io::Result<String> {
    let methods = s.values("method", &[]);
    for (metric, file, what) in [
        ("regret", "single.svg", "normalised regret"),
        ("mse", "single-mse.svg", "reward MSE"),
    ] {
        let panels: Vec<LinePanel> = s
            .values("type", &[])
            .iter()
            .map(|t| LinePanel {
                title: t.clone(),
                x_label: "true beta".into(),
                y_label: format!("{what} (mean ± s.e.)"),
                x_log: true,
                y_log: false,
                series: method_series(s, &[("type", t)], "beta_star", &methods, metric),
                diagonal: false,
                legend_left: false,
            })
            .collect();
        plot::lines(
            &out.join(file),
            &format!("{what} after {INFER_OBS} observations of one type"),
            &panels,
            3,
        )?;
    }
    let mut t = format!(
        "Normalised regret after {INFER_OBS} observations (mean ± s.e., {} seeds):\n\n",
        s.seeds()
    );
    t += &s.pivot(&[], &["type", "beta_star"], "method", "regret", 3);
    t += "\nReward MSE:\n\n";
    t += &s.pivot(&[], &["type", "beta_star"], "method", "mse", 3);
    Ok(t)
}

// ---------------------------------------------------------------------------
// bias (Fig. 3, App. D)
// ---------------------------------------------------------------------------

/// The true beta of the biased people (every type) of default-beta, and the
/// default of `--bias-beta` (the biased people of bias).
pub const BIAS_BETA: f32 = 1.0;
/// Myopia sweep `gamma_h` (1 = unbiased).
pub const GAMMAS: [f32; 6] = [0.0, 0.25, 0.5, 0.75, 0.9, 1.0];
/// Extremal sweep `alpha` (0 = maximises immediate reward, §8).
pub const ALPHAS: [f32; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];
/// Optimism sweep `tau` (0 = unbiased, < 0 pessimistic).
pub const TAUS: [f32; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];

/// A bias cell: family label, feedback type, parameter label, planner.
#[derive(Clone, Debug)]
pub struct BiasCell {
    /// `myopia`, `extremal`, `optimism`, `myopia+extremal`.
    pub bias: &'static str,
    /// The feedback type.
    pub kind: FeedbackType,
    /// The parameter as a label.
    pub param: String,
    /// The person's planner.
    pub spec: PlanSpec,
}

/// Every cell of the bias experiment.
pub fn bias_cells() -> Vec<BiasCell> {
    let mut v = Vec::new();
    let spec = |g: f32, b: Bias| PlanSpec::new(g, b).expect("valid bias");
    for &g in &GAMMAS {
        v.push(BiasCell {
            bias: "myopia",
            kind: FeedbackType::Demonstration,
            param: label(g),
            spec: spec(g, Bias::None),
        });
    }
    for &a in &ALPHAS {
        v.push(BiasCell {
            bias: "extremal",
            kind: FeedbackType::Demonstration,
            param: label(a),
            spec: spec(1.0, Bias::Extremal(a)),
        });
    }
    for &t in &TAUS {
        v.push(BiasCell {
            bias: "optimism",
            kind: FeedbackType::Demonstration,
            param: label(t),
            spec: spec(1.0, Bias::Optimism(t)),
        });
    }
    for kind in [FeedbackType::Comparison, FeedbackType::EStop] {
        for &g in &GAMMAS {
            v.push(BiasCell {
                bias: "myopia",
                kind,
                param: label(g),
                spec: spec(g, Bias::None),
            });
        }
    }
    v.push(BiasCell {
        bias: "myopia+extremal",
        kind: FeedbackType::Demonstration,
        param: "0.5/0.5".into(),
        spec: spec(0.5, Bias::Extremal(0.5)),
    });
    v
}

/// Fitted / Default / Oracle rows of one biased person.
#[allow(clippy::too_many_arguments)]
fn biased_rows(
    cfg: &Config,
    ctx: &mut Ctx,
    job: &super::Job,
    beta: f32,
    kind: FeedbackType,
    spec: PlanSpec,
    defaults: &[(&str, f32)],
    keys: &[(&str, String)],
) -> Vec<Row> {
    let (sc, p, mut rng) = biased_person(cfg, ctx, job, beta, spec);
    let fitted = fitted_beta(ctx, &sc.world, &p, kind, &mut rng);
    let items = ask_many(ctx, &sc.world, &p, kind, INFER_OBS, &mut rng);
    let mut models = vec![("Fitted".to_string(), fitted, PlanSpec::UNBIASED)];
    for (name, b) in defaults {
        models.push((name.to_string(), *b, PlanSpec::UNBIASED));
    }
    models.push(("Oracle".into(), beta, spec));
    models
        .into_iter()
        .map(|(method, b, spec)| {
            let model = Model {
                betas: [b; 4],
                spec,
            };
            let (regret, mse) = infer(ctx, &sc.world, sc.truth, &items, &model);
            let mut k = keys.to_vec();
            k.push(("method", method));
            Row::new(
                &k,
                &[("regret", regret), ("mse", mse), ("beta", f64::from(b))],
            )
        })
        .collect()
}

/// The world, the person (rationality `beta` for every type, planner `spec`)
/// and the random numbers of a biased person's job: everything but `beta`
/// comes from the job's seed.
pub fn biased_person(
    cfg: &Config,
    ctx: &Ctx,
    job: &Job,
    beta: f32,
    spec: PlanSpec,
) -> (Scenario, SimulatedHuman, betafit::rng::SplitMix64) {
    let sc = Scenario::new(ctx, cfg.seed, job.seed);
    let rng = job_rng(job.rng_seed);
    let p = person(sc.truth, [beta; 4], spec);
    (sc, p, rng)
}

/// The jobs of bias: every beta* of `--bias-beta` (outer) times every bias
/// cell (inner), as `(bias cell index, beta*, cell)`.
pub fn bias_jobs(cfg: &Config) -> Vec<(usize, f32, BiasCell)> {
    let cells = bias_cells();
    cfg.bias_betas
        .iter()
        .flat_map(|&b| {
            cells
                .iter()
                .cloned()
                .enumerate()
                .map(move |(i, c)| (i, b, c))
        })
        .collect()
}

/// Job `(cell, seed)` of bias as seeded for every beta*: by the bias cell's
/// index, not by its position among the `(beta*, cell)` jobs, so that every
/// beta* meets the same worlds, designs and random numbers, and a run at
/// beta* = 1 alone is today's run.
pub fn bias_job(cfg: &Config, cell: usize, seed: usize) -> Job {
    Job::new(cfg, "bias", cell, seed)
}

fn bias(cfg: &Config) -> Vec<Row> {
    let cells = bias_jobs(cfg);
    execute(
        cfg,
        "bias",
        &cells,
        cfg.scale.heavy_seeds,
        |ctx, (i, beta, c), job| {
            biased_rows(
                cfg,
                ctx,
                &bias_job(cfg, *i, job.seed),
                *beta,
                c.kind,
                c.spec,
                &[("Default", DEFAULT_BETA)],
                &[
                    ("beta_star", label(*beta)),
                    ("bias", c.bias.into()),
                    ("type", type_name(c.kind).into()),
                    ("param", c.param.clone()),
                ],
            )
        },
    )
}

fn bias_report(s: &Summary, out: &Path) -> io::Result<String> {
    let methods = s.values("method", &[]);
    let betas = s.values("beta_star", &[]);
    // One beta* (the default) draws and prints what it did before --bias-beta.
    let many = betas.len() > 1;
    let mut panels = Vec::new();
    for b in &betas {
        for (bias, ty, x) in [
            ("myopia", "demonstration", "gamma_h"),
            ("extremal", "demonstration", "alpha"),
            ("optimism", "demonstration", "tau"),
            ("myopia", "comparison", "gamma_h"),
            ("myopia", "e-stop", "gamma_h"),
        ] {
            let sel = [("beta_star", b.as_str()), ("bias", bias), ("type", ty)];
            panels.push(LinePanel {
                title: if many {
                    format!("{bias}, {ty}s, beta* = {b}")
                } else {
                    format!("{bias}, {ty}s")
                },
                x_label: x.into(),
                y_label: "normalised regret".into(),
                x_log: false,
                y_log: false,
                series: method_series(s, &sel, "param", &methods, "regret"),
                diagonal: false,
                legend_left: false,
            });
        }
    }
    let combined = BarPanel {
        title: "myopia 0.5 + extremal 0.5".into(),
        y_label: "normalised regret".into(),
        groups: methods.clone(),
        series: betas
            .iter()
            .map(|b| Series {
                name: if many {
                    format!("beta* = {b}")
                } else {
                    "regret".into()
                },
                points: methods
                    .iter()
                    .enumerate()
                    .filter_map(|(i, m)| {
                        s.stat(
                            &[
                                ("beta_star", b.as_str()),
                                ("bias", "myopia+extremal"),
                                ("method", m),
                            ],
                            "regret",
                        )
                        .map(|(mu, se)| (i as f64, mu, se))
                    })
                    .collect(),
            })
            .collect(),
    };
    plot::lines_and_bars(
        &out.join("bias.svg"),
        &format!(
            "Biased people, beta* = {}: regret after {INFER_OBS} observations",
            betas.join(", ")
        ),
        &panels,
        &[combined],
        if many { 5 } else { 3 },
    )?;
    let mut t = String::new();
    for (i, b) in betas.iter().enumerate() {
        if i > 0 {
            t.push('\n');
        }
        t += &format!(
            "Normalised regret after {INFER_OBS} observations, beta* = {b} (mean ± s.e., {} seeds):\n\n",
            s.seeds()
        );
        t += &s.pivot(
            &[("beta_star", b)],
            &["bias", "type", "param"],
            "method",
            "regret",
            3,
        );
    }
    if many {
        t += "\nmyopia + extremal (0.5, 0.5), normalised regret per beta*:\n\n";
        t += &s.pivot(
            &[("bias", "myopia+extremal")],
            &["beta_star"],
            "method",
            "regret",
            3,
        );
    }
    t += "\n(paper, myopia + extremal (0.5, 0.5): Default 0.37 ± 0.12, Fitted 0.11 ± 0.08, Oracle 0.05 ± 0.10)\n";
    for b in &betas {
        t += &if many {
            format!("\nMean fitted beta, beta* = {b}:\n\n")
        } else {
            "\nMean fitted beta:\n\n".to_string()
        };
        t += &s.pivot(
            &[("method", "Fitted"), ("beta_star", b)],
            &["bias", "type", "param"],
            "method",
            "beta",
            3,
        );
    }
    Ok(t)
}

// ---------------------------------------------------------------------------
// default-beta (App. H)
// ---------------------------------------------------------------------------

/// The default betas compared in App. H.
pub const DEFAULTS_H: [f32; 3] = [0.5, 1.0, 5.0];

fn default_beta(cfg: &Config) -> Vec<Row> {
    let cells: Vec<f32> = GAMMAS.to_vec();
    let names: Vec<String> = DEFAULTS_H.iter().map(|b| format!("Default {b}")).collect();
    execute(
        cfg,
        "default-beta",
        &cells,
        cfg.scale.heavy_seeds,
        |ctx, &g, job| {
            let defaults: Vec<(&str, f32)> =
                names.iter().map(String::as_str).zip(DEFAULTS_H).collect();
            biased_rows(
                cfg,
                ctx,
                job,
                BIAS_BETA,
                FeedbackType::Demonstration,
                PlanSpec::new(g, Bias::None).expect("valid discount"),
                &defaults,
                &[("gamma_h", label(g))],
            )
        },
    )
}

fn default_beta_report(s: &Summary, out: &Path) -> io::Result<String> {
    let methods = s.values("method", &[]);
    let panel = LinePanel {
        title: "myopic demonstrations".into(),
        x_label: "gamma_h".into(),
        y_label: "normalised regret".into(),
        x_log: false,
        y_log: false,
        series: method_series(s, &[], "gamma_h", &methods, "regret"),
        diagonal: false,
        legend_left: false,
    };
    plot::lines(
        &out.join("default-beta.svg"),
        &format!("Default beta on myopic demonstrations, beta* = {BIAS_BETA}"),
        &[panel],
        1,
    )?;
    let mut t = format!(
        "Normalised regret after {INFER_OBS} myopic demonstrations, beta* = {BIAS_BETA} (mean ± s.e., {} seeds):\n\n",
        s.seeds()
    );
    t += &s.pivot(&[], &["gamma_h"], "method", "regret", 3);
    Ok(t)
}

// ---------------------------------------------------------------------------
// no-calibration (§7c)
// ---------------------------------------------------------------------------

/// `(beta_demo, beta_comp)` of the no-calibration experiment.
pub const NOCAL_BETAS: [(f32, f32); 3] = [(0.1, 10.0), (1.0, 1.0), (10.0, 0.5)];

fn no_calibration(cfg: &Config) -> Vec<Row> {
    let cells = NOCAL_BETAS.to_vec();
    execute(
        cfg,
        "no-calibration",
        &cells,
        cfg.scale.heavy_seeds,
        |ctx, &(bd, bc), job| {
            let sc = Scenario::new(ctx, cfg.seed, job.seed);
            let w = &sc.world;
            let mut rng = job_rng(job.rng_seed);
            let truth_betas = [bd, bc, 1.0, 1.0];
            let p = person(sc.truth, truth_betas, PlanSpec::UNBIASED);
            let fd = fitted_beta(ctx, w, &p, FeedbackType::Demonstration, &mut rng);
            let fc = fitted_beta(ctx, w, &p, FeedbackType::Comparison, &mut rng);
            let mut items = ask_many(ctx, w, &p, FeedbackType::Demonstration, INFER_OBS, &mut rng);
            items.extend(ask_many(
                ctx,
                w,
                &p,
                FeedbackType::Comparison,
                INFER_OBS,
                &mut rng,
            ));
            let keys = [("betas", format!("{bd}/{bc}"))];
            let mut rows = Vec::new();
            for (method, betas) in [
                ("Fitted", [fd, fc, 1.0, 1.0]),
                ("Default", [DEFAULT_BETA; 4]),
                ("Oracle", truth_betas),
            ] {
                let model = Model {
                    betas,
                    spec: PlanSpec::UNBIASED,
                };
                let (regret, mse) = infer(ctx, w, sc.truth, &items, &model);
                let mut k = keys.to_vec();
                k.push(("method", method.into()));
                rows.push(Row::new(
                    &k,
                    &[
                        ("regret", regret),
                        ("mse", mse),
                        ("beta_demo", f64::from(betas[0])),
                        ("beta_comp", f64::from(betas[1])),
                    ],
                ));
            }
            // §7c: every type's beta marginalised over the grid, no calibration.
            let grid = BetaGrid::new(BetaRange::DEFAULT, cfg.scale.marginal_grid, 0.0, 2.0)
                .expect("valid grid");
            let mut tables = vec![0.0f32; MarginalLearner::table_len(ctx.thetas.len(), &grid)];
            let thetas = ctx.thetas.clone();
            let mut learner = MarginalLearner::new(&thetas, grid, &mut tables).expect("learner");
            let demos: Vec<_> = items
                .iter()
                .filter_map(|i| match i {
                    Item::Demo(t) => Some(*t),
                    _ => None,
                })
                .collect();
            learner
                .update(w, &Observation::Demonstrations(&demos), &mut ctx.ws[..])
                .expect("update");
            for i in &items {
                if let Item::Comp { a, b, preferred } = i {
                    let obs = Observation::Comparison {
                        a,
                        b,
                        preferred: *preferred,
                    };
                    learner.update(w, &obs, &mut ctx.ws[..]).expect("update");
                }
            }
            let mut logw = vec![0.0f32; thetas.len()];
            learner.reward_posterior(&mut logw).expect("posterior");
            let mut logp = vec![0.0f32; grid.len()];
            let md = learner
                .beta_posterior(FeedbackType::Demonstration, &mut logp)
                .expect("marginal")
                .median();
            let mc = learner
                .beta_posterior(FeedbackType::Comparison, &mut logp)
                .expect("marginal")
                .median();
            let (regret, mse) = score(ctx, w, sc.truth, &logw);
            let mut k = keys.to_vec();
            k.push(("method", "Marginal".into()));
            rows.push(Row::new(
                &k,
                &[
                    ("regret", regret),
                    ("mse", mse),
                    ("beta_demo", f64::from(md)),
                    ("beta_comp", f64::from(mc)),
                ],
            ));
            rows
        },
    )
}

fn no_calibration_report(s: &Summary, out: &Path) -> io::Result<String> {
    let methods = s.values("method", &[]);
    let cells = s.values("betas", &[]);
    let mk = |metric: &str, what: &str| BarPanel {
        title: format!("{what}; beta demonstration/comparison"),
        y_label: what.into(),
        groups: cells.clone(),
        series: methods
            .iter()
            .map(|m| Series {
                name: m.clone(),
                points: cells
                    .iter()
                    .enumerate()
                    .filter_map(|(i, c)| {
                        s.stat(&[("betas", c), ("method", m)], metric)
                            .map(|(mu, se)| (i as f64, mu, se))
                    })
                    .collect(),
            })
            .collect(),
    };
    plot::lines_and_bars(
        &out.join("no-calibration.svg"),
        &format!("{INFER_OBS} demonstrations + {INFER_OBS} comparisons: beta fitted, default, true, or marginalised"),
        &[],
        &[mk("regret", "normalised regret"), mk("mse", "reward MSE")],
        2,
    )?;
    let mut t = format!(
        "{INFER_OBS} demonstrations + {INFER_OBS} comparisons; Marginal = §7c without calibration (mean ± s.e., {} seeds):\n\n",
        s.seeds()
    );
    t += "Normalised regret:\n\n";
    t += &s.pivot(&[], &["betas"], "method", "regret", 3);
    t += "\nReward MSE:\n\n";
    t += &s.pivot(&[], &["betas"], "method", "mse", 3);
    t +=
        "\nbeta used for demonstrations / comparisons (Marginal: median of its beta marginal):\n\n";
    t += &s.pivot(&[], &["betas"], "method", "beta_demo", 2);
    t.push('\n');
    t += &s.pivot(&[], &["betas"], "method", "beta_comp", 2);
    Ok(t)
}
