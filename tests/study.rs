//! The study runner (examples/study.rs): every experiment at a tiny scale
//! (CSV columns, finite values, plots written), determinism across thread
//! counts and shards, the Oracle's biased likelihood against the library's,
//! and three of the paper's findings that hold even at small scale.

#[path = "../examples/study_lib/mod.rs"]
mod study_lib;

use betafit::plan::{Bias, PlanSpec};
use betafit::sim::SimulatedHuman;
use betafit::{FeedbackType, Vec4};
use std::path::{Path, PathBuf};
use study_lib::common::*;
use study_lib::report::{read_rows, Row};
use study_lib::{experiments, merge, run_experiment, Config, Ctx, Job, Scale};

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("betafit-study-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn config(out: &Path, scale: Scale, jobs: usize) -> Config {
    Config {
        out: out.to_path_buf(),
        seed: 7,
        jobs,
        scale,
        shard: None,
        verbose: false,
        bias_betas: vec![1.0],
    }
}

/// The columns each experiment must write: labels, then values.
fn expected_columns(name: &str) -> (&'static [&'static str], &'static [&'static str]) {
    match name {
        "beta-fit" => (
            &["type", "beta_star", "method"],
            &["beta_hat", "abs_err", "rel_err", "log_err", "at_bound"],
        ),
        "single" => (&["type", "beta_star", "method"], &["regret", "mse", "beta"]),
        "bias" => (
            &["beta_star", "bias", "type", "param", "method"],
            &["regret", "mse", "beta"],
        ),
        "no-calibration" => (
            &["betas", "method"],
            &["regret", "mse", "beta_demo", "beta_comp"],
        ),
        "default-beta" => (&["gamma_h", "method"], &["regret", "mse", "beta"]),
        "infogain" => (&["beta", "type"], &["eig", "mc_se"]),
        "active" => (
            &["setting", "select", "infer", "queries"],
            &["regret", "mse", "demo", "comp", "estop"],
        ),
        other => panic!("unknown experiment {other}"),
    }
}

#[test]
fn every_experiment_writes_its_csvs_plot_and_table_with_finite_values() {
    let out = out_dir("smoke");
    let cfg = config(&out, Scale::tiny(), 2);
    let names: Vec<&str> = experiments().iter().map(|e| e.name).collect();
    assert_eq!(
        names,
        [
            "beta-fit",
            "single",
            "bias",
            "no-calibration",
            "default-beta",
            "infogain",
            "active"
        ]
    );
    for exp in experiments() {
        let table = run_experiment(&cfg, &exp).unwrap();
        assert!(table.contains('|'), "{}: no table", exp.name);
        let header = std::fs::read_to_string(out.join(format!("{}.csv", exp.name))).unwrap();
        let header: Vec<&str> = header.lines().next().unwrap().split(',').collect();
        let (keys, values) = expected_columns(exp.name);
        let mut want = vec!["cell"];
        want.extend(keys);
        want.push("seed");
        want.extend(values);
        assert_eq!(header, want, "{}", exp.name);
        let rows = read_rows(&out.join(format!("{}.csv", exp.name))).unwrap();
        assert!(!rows.is_empty(), "{}", exp.name);
        for r in &rows {
            assert!(r.seed < 2, "{}: seed {}", exp.name, r.seed);
            for (k, v) in &r.values {
                assert!(v.is_finite(), "{}: {k} = {v} in {r:?}", exp.name);
            }
        }
        let summary =
            std::fs::read_to_string(out.join(format!("{}-summary.csv", exp.name))).unwrap();
        let sh: Vec<&str> = summary.lines().next().unwrap().split(',').collect();
        for v in values {
            for suffix in ["mean", "se", "median"] {
                let col = format!("{v}_{suffix}");
                assert!(sh.contains(&col.as_str()), "{}: no {col}", exp.name);
            }
        }
        for line in summary.lines().skip(1) {
            for x in line.split(',').skip(keys.len()) {
                let v: f64 = x.parse().unwrap();
                assert!(v.is_finite(), "{}: {line}", exp.name);
            }
        }
        let svg = std::fs::read_to_string(out.join(format!("{}.svg", exp.name))).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("</svg>"),
            "{}",
            exp.name
        );
    }
    assert!(out.join("single-mse.svg").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn results_do_not_depend_on_threads_or_shards() {
    let exps = experiments();
    let single = exps.iter().find(|e| e.name == "single").unwrap();
    let a = out_dir("jobs1");
    let b = out_dir("jobs2");
    let c = out_dir("shards");
    run_experiment(&config(&a, Scale::tiny(), 1), single).unwrap();
    run_experiment(&config(&b, Scale::tiny(), 2), single).unwrap();
    for i in 0..3 {
        let mut cfg = config(&c, Scale::tiny(), 2);
        cfg.shard = Some((i, 3));
        run_experiment(&cfg, single).unwrap();
    }
    assert!(c.join("single.shard-2-of-3.csv").exists());
    assert_eq!(merge(&config(&c, Scale::tiny(), 1)).unwrap(), ["single"]);
    let one = std::fs::read(a.join("single.csv")).unwrap();
    assert_eq!(one, std::fs::read(b.join("single.csv")).unwrap());
    assert_eq!(one, std::fs::read(c.join("single.csv")).unwrap());
    assert_eq!(
        std::fs::read(a.join("single-summary.csv")).unwrap(),
        std::fs::read(c.join("single-summary.csv")).unwrap()
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn oracle_likelihood_of_a_neutral_bias_equals_the_librarys() {
    // Optimism(0) plans exactly like the unbiased agent but takes the Oracle's
    // own lane path; gamma_h = 1 - 1e-6 takes its discounted path for
    // comparisons and e-stops. Both must agree with the library's likelihoods.
    let cfg = config(Path::new("."), Scale::tiny(), 1);
    let mut ctx = Ctx::new(&cfg);
    let sc = Scenario::new(&ctx, 3, 0);
    let p = SimulatedHuman::rational(sc.truth, [2.0; 4]).unwrap();
    let mut rng = job_rng(11);
    let mut items = Vec::new();
    for kind in TYPES {
        items.extend(ask_many(&mut ctx, &sc.world, &p, kind, 3, &mut rng));
    }
    let n = ctx.thetas.len();
    let mut lib = vec![0.0f32; n];
    add_log_likelihoods(
        &mut ctx,
        &sc.world,
        2.0,
        &PlanSpec::UNBIASED,
        &items,
        &mut lib,
    );
    for spec in [
        PlanSpec::new(1.0, Bias::Optimism(0.0)).unwrap(),
        PlanSpec::new(1.0 - 1e-6, Bias::None).unwrap(),
    ] {
        assert_ne!(spec, PlanSpec::UNBIASED);
        let mut oracle = vec![0.0f32; n];
        add_log_likelihoods(&mut ctx, &sc.world, 2.0, &spec, &items, &mut oracle);
        for (a, b) in lib.iter().zip(&oracle) {
            assert!(
                (a - b).abs() <= 1e-3 * a.abs().max(1.0),
                "{spec:?}: {a} vs {b}"
            );
        }
    }
}

/// Rows of `single` for demonstrations at `beta` over `seeds` seeds, at the
/// paper's scale (1000 hypotheses).
fn single_demo_rows(beta: f32, seeds: usize) -> Vec<Row> {
    let cfg = config(Path::new("."), Scale::quick(), 1);
    let mut ctx = Ctx::new(&cfg);
    let cell = study_lib::experiments::SINGLE_BETAS
        .iter()
        .position(|&b| b == beta)
        .unwrap();
    (0..seeds)
        .flat_map(|j| {
            let job = Job::new(&cfg, "single", cell, j);
            study_lib::experiments::single_job(
                &cfg,
                &mut ctx,
                FeedbackType::Demonstration,
                beta,
                &job,
            )
        })
        .collect()
}

fn values(rows: &[Row], method: &str, metric: &str) -> Vec<f64> {
    rows.iter()
        .filter(|r| r.key("method") == Some(method))
        .map(|r| r.value(metric).unwrap())
        .collect()
}

#[test]
fn oracle_regret_is_at_most_default_regret_plus_noise_for_demonstrations_at_beta_10() {
    let rows = single_demo_rows(10.0, 8);
    let oracle = values(&rows, "Oracle", "regret");
    let default = values(&rows, "Default", "regret");
    // Paired differences over the same people and answers; "noise" is two
    // standard errors of their mean.
    let d: Vec<f64> = oracle.iter().zip(&default).map(|(o, f)| o - f).collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let sd = (d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)).sqrt();
    println!("Oracle - Default regret at beta* = 10: {mean:.4} (sd {sd:.4}, {n} seeds)");
    assert!(
        mean <= 2.0 * sd / n.sqrt() + 1e-6,
        "{oracle:?} vs {default:?}"
    );
}

#[test]
fn fitted_beta_is_within_a_factor_two_of_the_truth_for_demonstrations_at_beta_1() {
    let rows = single_demo_rows(1.0, 6);
    for b in values(&rows, "Fitted", "beta") {
        assert!((0.5..=2.0).contains(&b), "fitted {b}");
    }
}

#[test]
fn comparisons_beat_demonstrations_in_information_at_beta_0_1_and_lose_at_beta_3() {
    // The paper's Fig. 4a at its scale (1000 hypotheses, all 99 start states,
    // 40 generated trajectories), averaged over two worlds, with 32 Monte
    // Carlo samples per start state so that the demonstration estimate's
    // standard error is small against the gap.
    let mut scale = Scale::quick();
    scale.demo_samples = 32;
    let cfg = config(Path::new("."), scale, 1);
    let mut ctx = Ctx::new(&cfg);
    let worlds = 2;
    for (beta, comparison_wins) in [(0.1f32, true), (3.0, false)] {
        let cell = study_lib::active_exp::INFO_BETAS
            .iter()
            .position(|&b| b == beta)
            .unwrap();
        let (mut d, mut var, mut c) = (0.0, 0.0, 0.0);
        for j in 0..worlds {
            let job = Job::new(&cfg, "infogain", cell, j);
            let rows = study_lib::active_exp::infogain_job(&cfg, &mut ctx, beta, &job);
            let get = |t: &str| rows.iter().find(|r| r.key("type") == Some(t)).unwrap();
            let demo = get("demonstration");
            d += demo.value("eig").unwrap() / worlds as f64;
            var += (demo.value("mc_se").unwrap() / worlds as f64).powi(2);
            c += get("comparison").value("eig").unwrap() / worlds as f64;
        }
        let se = var.sqrt();
        println!("beta {beta}: best comparison {c:.4}, best demonstration {d:.4} ± {se:.4}");
        if comparison_wins {
            assert!(
                c > d + 3.0 * se,
                "beta {beta}: comparison {c} vs demo {d} ± {se}"
            );
        } else {
            assert!(
                c < d - 3.0 * se,
                "beta {beta}: comparison {c} vs demo {d} ± {se}"
            );
        }
    }
}

#[test]
fn seeds_derive_from_their_parts_and_not_from_order() {
    use study_lib::derive;
    assert_eq!(derive(&[1, 2, 3]), derive(&[1, 2, 3]));
    assert_ne!(derive(&[1, 2, 3]), derive(&[1, 3, 2]));
    assert_ne!(derive(&[1, 2]), derive(&[1, 2, 0]));
    // The same person and world for a seed index in every experiment.
    let cfg = config(Path::new("."), Scale::tiny(), 1);
    let ctx = Ctx::new(&cfg);
    let (a, b) = (Scenario::new(&ctx, 5, 3), Scenario::new(&ctx, 5, 3));
    assert_eq!(a.world.colours(), b.world.colours());
    assert_eq!(a.truth, b.truth);
    assert_ne!(Scenario::new(&ctx, 5, 4).truth, Vec4::ZERO);
}

#[test]
fn bias_beta_changes_only_the_biased_peoples_beta() {
    let exps = experiments();
    let bias = exps.iter().find(|e| e.name == "bias").unwrap();
    let mut scale = Scale::tiny();
    scale.heavy_seeds = 1;
    let (a, b) = (out_dir("bias-default"), out_dir("bias-1-3"));
    // The default (beta* = 1) and a run of beta* = 1 and 3 on the same seeds.
    run_experiment(&config(&a, scale.clone(), 2), bias).unwrap();
    let mut cfg = config(&b, scale, 2);
    cfg.bias_betas = vec![1.0, 3.0];
    run_experiment(&cfg, bias).unwrap();
    let default = read_rows(&a.join("bias.csv")).unwrap();
    let both = read_rows(&b.join("bias.csv")).unwrap();
    assert_eq!(both.len(), 2 * default.len());
    let (one, three): (Vec<Row>, Vec<Row>) = both
        .into_iter()
        .partition(|r| r.key("beta_star") == Some("1"));
    // beta* = 1 is the default run, cell numbers, labels and values exactly.
    assert_eq!(one, default);
    assert!(three.iter().all(|r| r.key("beta_star") == Some("3")));
    // beta* = 3: the same cells, seeds and methods; the Default model keeps
    // beta 1, the Oracle takes the person's 3, and the answers (so the fitted
    // beta and the regrets) move.
    let (mut fitted_moved, mut regret_moved) = (false, false);
    for (x, y) in default.iter().zip(&three) {
        let labels = |r: &Row| -> Vec<(String, String)> {
            r.keys
                .iter()
                .filter(|k| k.0 != "beta_star")
                .cloned()
                .collect()
        };
        assert_eq!(labels(x), labels(y));
        assert_eq!(x.seed, y.seed);
        let method = x.key("method").unwrap();
        let (bx, by) = (x.value("beta").unwrap(), y.value("beta").unwrap());
        match method {
            "Default" => assert_eq!((bx, by), (1.0, 1.0)),
            "Oracle" => assert_eq!((bx, by), (1.0, 3.0)),
            _ => fitted_moved |= bx != by,
        }
        regret_moved |= x.value("regret") != y.value("regret");
    }
    assert!(fitted_moved && regret_moved);
    // The person of beta* = 3 is the person of beta* = 1 in the same world,
    // with the same true reward, bias and random numbers: only beta differs.
    let cfg = config(Path::new("."), Scale::tiny(), 1);
    let mut ctx = Ctx::new(&cfg);
    for (i, c) in study_lib::experiments::bias_cells().iter().enumerate() {
        let job = study_lib::experiments::bias_job(&cfg, i, 0);
        let (s1, _, mut r1) = study_lib::experiments::biased_person(&cfg, &ctx, &job, 1.0, c.spec);
        let (s3, _, mut r3) = study_lib::experiments::biased_person(&cfg, &ctx, &job, 3.0, c.spec);
        assert_eq!(s1.world.colours(), s3.world.colours());
        assert_eq!(s1.truth, s3.truth);
        let d1 = OwnedDesign::random(&mut ctx, &s1.world, c.kind, &mut r1);
        let d3 = OwnedDesign::random(&mut ctx, &s3.world, c.kind, &mut r3);
        assert_eq!(format!("{:?}", d1.design()), format!("{:?}", d3.design()));
    }
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
}
