//! Conformance with `tests/model-vectors.json`: values computed from MODEL.md
//! by an independent float64 implementation. One test per group (the `eig`
//! group belongs to the active-learning work). Tolerances follow the file's
//! `tolerance_hints`; every test collects all mismatches and reports them
//! together, so that a failure shows its whole pattern at once.
#![allow(clippy::needless_range_loop)] // indices name cells, actions and lanes here

use betafit::feedback::{add_log_likelihoods, Observation};
use betafit::metrics::{regret, reward_mse};
use betafit::plan::{self, Bias, HardValues, LaneParams, PlanSpec};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::world::{Features, Trajectory, World, WorldConfig};
use betafit::{Lanes, Preference, Vec4, LANES};
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::OnceLock;

fn vectors() -> &'static Value {
    static V: OnceLock<Value> = OnceLock::new();
    V.get_or_init(|| serde_json::from_str(include_str!("model-vectors.json")).unwrap())
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(num).collect()
}

fn idx(v: &Value) -> usize {
    v.as_u64().unwrap() as usize
}

fn vec4(v: &Value) -> Vec4 {
    let x = nums(v);
    assert_eq!(x.len(), 4);
    Vec4::new(x[0] as f32, x[1] as f32, x[2] as f32, x[3] as f32)
}

fn vec4s(v: &Value) -> Vec<Vec4> {
    v.as_array().unwrap().iter().map(vec4).collect()
}

fn traj(v: &Value) -> Trajectory {
    let states: Vec<u16> = v["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| idx(s) as u16)
        .collect();
    let actions: Vec<u8> = v["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| idx(a) as u8)
        .collect();
    Trajectory::new(&states, &actions).unwrap()
}

fn world(name: &str) -> World {
    let w = &vectors()["worlds"][name];
    let colours: Vec<u8> = w["colours"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| idx(c) as u8)
        .collect();
    World::new(&WorldConfig {
        width: idx(&w["W"]),
        height: idx(&w["H"]),
        colours: &colours,
        goal: idx(&w["goal"]),
        eps: num(&w["eps"]) as f32,
        horizon: idx(&w["T"]),
        goal_reward: num(&w["R_goal"]) as f32,
    })
    .unwrap_or_else(|e| panic!("world {name}: {e}"))
}

/// Mismatches of one test, reported together with the largest error seen.
#[derive(Default)]
struct Report {
    failures: Vec<String>,
    checked: usize,
    worst: f64,
}

impl Report {
    /// `|got - want| <= max(abs, rel * |want|)`.
    fn close(&mut self, what: impl FnOnce() -> String, got: f64, want: f64, rel: f64, abs: f64) {
        self.checked += 1;
        let err = (got - want).abs();
        let tol = abs.max(rel * want.abs());
        let within = err <= tol; // false for NaN
        if !within {
            self.failures.push(format!(
                "{}: got {got}, want {want} (err {err:.3e} > tol {tol:.1e})",
                what()
            ));
        }
        if err.is_finite() && tol > 0.0 {
            self.worst = self.worst.max(err / tol);
        }
    }

    fn equal<T: PartialEq + std::fmt::Debug>(
        &mut self,
        what: impl FnOnce() -> String,
        got: T,
        want: T,
    ) {
        self.checked += 1;
        if got != want {
            self.failures
                .push(format!("{}: got {got:?}, want {want:?}", what()));
        }
    }

    fn finish(self, group: &str) {
        eprintln!(
            "{group}: {} values checked, worst error {:.2} of its tolerance",
            self.checked, self.worst
        );
        assert!(self.checked > 0, "{group}: nothing was checked");
        assert!(
            self.failures.is_empty(),
            "{group}: {} of {} values out of tolerance:\n{}",
            self.failures.len(),
            self.checked,
            self.failures.join("\n")
        );
    }
}

/// Absolute tolerance on a log-probability at `beta` (tolerance_hints.logpi):
/// beta multiplies the f32 rounding of returns and Q-values.
fn logp_tol(beta: f64) -> f64 {
    if beta <= 10.0 {
        1e-4
    } else if beta <= 100.0 {
        2e-3
    } else {
        1e-2
    }
}

#[test]
fn worlds_build_from_their_configuration_and_paper_matches_world_paper() {
    let mut rep = Report::default();
    for (name, w) in vectors()["worlds"].as_object().unwrap() {
        let world = world(name);
        let n = || name.clone();
        rep.equal(n, world.width(), idx(&w["W"]));
        rep.equal(n, world.height(), idx(&w["H"]));
        rep.equal(n, world.cells(), idx(&w["W"]) * idx(&w["H"]));
        rep.equal(n, world.goal(), idx(&w["goal"]));
        rep.equal(n, world.horizon(), idx(&w["T"]));
        rep.close(n, world.eps().into(), num(&w["eps"]), 0.0, 1e-7);
        rep.close(n, world.goal_reward().into(), num(&w["R_goal"]), 0.0, 1e-7);
        let colours: Vec<u8> = w["colours"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| idx(c) as u8)
            .collect();
        rep.equal(n, world.colours().to_vec(), colours.clone());
        if name == "paper" {
            // §11: the paper's world is exactly World::paper of its colour map.
            let map: [u8; 100] = colours.try_into().unwrap();
            rep.equal(n, World::paper(&map), world);
        }
    }
    rep.finish("worlds");
}

#[test]
fn transitions_match_merged_successor_lists() {
    let mut rep = Report::default();
    for case in vectors()["transitions"].as_array().unwrap() {
        let w = world(case["world"].as_str().unwrap());
        let (s, a) = (idx(&case["s"]), idx(&case["a"]));
        let what = || format!("{} s={s} a={a}", case["world"]);
        let succ = w.successors(s, a);
        let want: Vec<(usize, f64)> = case["succ"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (idx(&p[0]), num(&p[1])))
            .collect();
        rep.equal(what, succ.len(), want.len());
        let total: f32 = succ.iter().map(|(_, p)| p).sum();
        rep.close(what, total.into(), 1.0, 0.0, 1e-6);
        for (cell, p) in want {
            rep.close(
                || format!("{} -> {cell}", what()),
                succ.prob(cell).into(),
                p,
                0.0,
                1e-6,
            );
            rep.equal(
                || format!("{} -> {cell} listed", what()),
                succ.iter().filter(|&(c, _)| c == cell).count(),
                1,
            );
        }
    }
    rep.finish("transitions");
}

/// The planner of a soft_vi case: myopia is the planning discount (§8).
fn spec_of(case: &Value) -> PlanSpec {
    let gamma = num(&case["gamma"]) as f32;
    let bias = match case.get("bias") {
        None => Bias::None,
        Some(b) => {
            let p = num(&b[1]) as f32;
            match b[0].as_str().unwrap() {
                "myopia" => {
                    assert_eq!(p, gamma, "myopia is the planning discount");
                    Bias::None
                }
                // The core backs up max(r, (1-alpha) r + alpha gamma V'), MODEL.md
                // writes alpha V': the same at gamma = 1, which the vectors use.
                "extremal" => {
                    assert_eq!(gamma, 1.0);
                    Bias::Extremal(p)
                }
                "optimism" => Bias::Optimism(p),
                other => panic!("unknown bias {other}"),
            }
        }
    };
    PlanSpec::new(gamma, bias).unwrap()
}

/// What one lane of a soft pass produced.
struct SoftOut {
    v0: Vec<f32>,
    v_goal: Vec<f32>,
    logpi: BTreeMap<usize, Vec<[f32; 4]>>,
}

/// One backward pass over up to LANES (theta, beta) pairs.
fn run_soft(
    w: &World,
    spec: &PlanSpec,
    thetas: &[Vec4],
    betas: &[f32],
    times: &[usize],
    pi_cells: &[usize],
) -> Vec<SoftOut> {
    let params = LaneParams::new(thetas, betas).unwrap();
    let mut ws = Box::new(plan::workspace());
    let t_max = w.horizon();
    let lanes = thetas.len();
    let mut v_goal = vec![vec![0.0f32; t_max + 1]; lanes];
    let mut logpi: Vec<BTreeMap<usize, Vec<[f32; 4]>>> = vec![BTreeMap::new(); lanes];
    plan::soft_backward(w, &params, spec, &mut ws[..], |t, view| {
        let vg: Lanes = view.next_value(w.goal());
        for l in 0..lanes {
            v_goal[l][t + 1] = vg[l];
        }
        if times.contains(&t) {
            for &c in pi_cells {
                let lp = view.log_policy(c);
                for l in 0..lanes {
                    logpi[l]
                        .entry(t)
                        .or_default()
                        .push([lp[0][l], lp[1][l], lp[2][l], lp[3][l]]);
                }
            }
        }
    })
    .unwrap();
    (0..lanes)
        .map(|l| {
            v_goal[l][0] = ws[w.goal()][l];
            SoftOut {
                v0: (0..w.cells()).map(|c| ws[c][l]).collect(),
                v_goal: v_goal[l].clone(),
                logpi: logpi[l].clone(),
            }
        })
        .collect()
}

fn check_soft_case(rep: &mut Report, case: &Value, label: &str, out: &SoftOut) {
    let beta = num(&case["beta"]);
    let what = |s: String| {
        format!(
            "{label} {} theta={} beta={beta} gamma={} bias={}: {s}",
            case["world"],
            case["theta"],
            case["gamma"],
            case.get("bias").unwrap_or(&Value::Null)
        )
    };
    // V: relative 1e-5 (tolerance_hints.V), with an absolute floor for values near 0.
    for (c, want) in case["cells"]
        .as_array()
        .unwrap()
        .iter()
        .zip(nums(&case["V0"]))
    {
        let c = idx(c);
        rep.close(
            || what(format!("V0[{c}]")),
            out.v0[c].into(),
            want,
            1e-5,
            1e-5,
        );
    }
    for (t, want) in nums(&case["V_goal"]).into_iter().enumerate() {
        rep.close(
            || what(format!("V_goal[{t}]")),
            out.v_goal[t].into(),
            want,
            1e-5,
            1e-5,
        );
    }
    let tol = logp_tol(beta);
    let cells: Vec<usize> = case["pi_cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(idx)
        .collect();
    for (t, rows) in case["logpi"].as_object().unwrap() {
        let t: usize = t.parse().unwrap();
        let pis = &case["pi"][t.to_string()];
        for (j, &c) in cells.iter().enumerate() {
            let got = out.logpi[&t][j];
            let want_lp = nums(&rows[j]);
            let want_pi = nums(&pis[j]);
            for a in 0..4 {
                let g = f64::from(got[a]);
                let wl = want_lp[a];
                if wl > -20.0 {
                    rep.close(|| what(format!("logpi_{t}({a}|{c})")), g, wl, 0.0, tol);
                } else {
                    // Far tails: an f32 rounding of Q times beta, relative.
                    rep.close(
                        || what(format!("logpi_{t}({a}|{c}) tail")),
                        g,
                        wl,
                        1e-3,
                        tol,
                    );
                }
                rep.close(
                    || what(format!("pi_{t}({a}|{c})")),
                    g.exp(),
                    want_pi[a],
                    0.0,
                    1e-3,
                );
            }
        }
    }
}

#[test]
fn soft_vi_values_and_policies_match_including_bias_cases() {
    let mut rep = Report::default();
    let cases = vectors()["soft_vi"]["cases"].as_array().unwrap();
    let times_of = |c: &Value| -> Vec<usize> {
        c["logpi"]
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.parse().unwrap())
            .collect()
    };
    let cells_of =
        |c: &Value| -> Vec<usize> { c["pi_cells"].as_array().unwrap().iter().map(idx).collect() };
    // Each case alone, in lane 0.
    for case in cases {
        let w = world(case["world"].as_str().unwrap());
        let out = run_soft(
            &w,
            &spec_of(case),
            &[vec4(&case["theta"])],
            &[num(&case["beta"]) as f32],
            &times_of(case),
            &cells_of(case),
        );
        check_soft_case(&mut rep, case, "alone", &out[0]);
    }
    // Cases of one world and planner packed into lane blocks, each lane with
    // its own theta and beta (lanes must not leak into each other, and the
    // choice between the factored and the general update is per block).
    let mut groups: BTreeMap<String, Vec<&Value>> = BTreeMap::new();
    for case in cases {
        let key = format!(
            "{} {} {}",
            case["world"],
            case["gamma"],
            case.get("bias").unwrap_or(&Value::Null)
        );
        groups.entry(key).or_default().push(case);
    }
    for group in groups.values() {
        for block in group.chunks(LANES) {
            let w = world(block[0]["world"].as_str().unwrap());
            let thetas: Vec<Vec4> = block.iter().map(|c| vec4(&c["theta"])).collect();
            let betas: Vec<f32> = block.iter().map(|c| num(&c["beta"]) as f32).collect();
            let out = run_soft(
                &w,
                &spec_of(block[0]),
                &thetas,
                &betas,
                &times_of(block[0]),
                &cells_of(block[0]),
            );
            for (case, o) in block.iter().zip(&out) {
                check_soft_case(&mut rep, case, "packed", o);
            }
        }
    }
    rep.finish("soft_vi");
}

#[test]
fn hard_vi_values_greedy_actions_and_uniform_returns_match() {
    let mut rep = Report::default();
    let mut skipped = 0;
    for case in vectors()["hard_vi"]["cases"].as_array().unwrap() {
        let w = world(case["world"].as_str().unwrap());
        let theta = vec4(&case["theta"]);
        let s = w.cells();
        let mut ws = Box::new(plan::workspace());
        let (mut v, mut g, mut gr, mut ur) =
            (vec![0.0; s], vec![0u8; s], vec![0.0; s], vec![0.0; s]);
        plan::hard_backward(
            &w,
            theta,
            theta,
            &mut ws[..],
            HardValues {
                value: &mut v,
                greedy: &mut g,
                greedy_return: &mut gr,
                uniform_return: &mut ur,
            },
        )
        .unwrap();
        let what = |x: String| format!("{} theta={}: {x}", case["world"], case["theta"]);
        let v0 = nums(&case["V0"]);
        let gap = nums(&case["gap0"]);
        for c in 0..s {
            rep.close(|| what(format!("V0[{c}]")), v[c].into(), v0[c], 1e-5, 1e-5);
            // Following its own greedy policy, the planner earns its value.
            rep.close(
                || what(format!("greedy return[{c}]")),
                gr[c].into(),
                v0[c],
                1e-5,
                1e-5,
            );
            rep.close(
                || what(format!("uniform_return_from[{c}]")),
                ur[c].into(),
                num(&case["uniform_return_from"][c]),
                1e-5,
                1e-5,
            );
            // A gap within a factor 2 of the tie threshold can fall either way in f32.
            let thr = 1e-5 * v0[c].abs().max(1.0);
            if gap[c] > 0.5 * thr && gap[c] < 2.0 * thr {
                skipped += 1;
                continue;
            }
            rep.equal(
                || what(format!("greedy0[{c}] (gap {})", gap[c])),
                g[c] as usize,
                idx(&case["greedy0"][c]),
            );
        }
    }
    eprintln!(
        "hard_vi: {skipped} greedy actions within a factor 2 of the tie threshold not compared"
    );
    rep.finish("hard_vi");
}

#[test]
fn features_and_returns_match_with_and_without_discount() {
    let mut rep = Report::default();
    for case in vectors()["features"]["cases"].as_array().unwrap() {
        let w = world(case["world"].as_str().unwrap());
        let tr = traj(&case["traj"]);
        let what = |x: &str| format!("{} {}: {x}", case["world"], case["traj"]);
        rep.equal(|| what("check"), w.check(&tr), Ok(()));
        for (gamma, phi_key, k_key) in [(1.0f32, "Phi", "k"), (0.9, "Phi_gamma0.9", "k_gamma0.9")] {
            let f = w.features(&tr, gamma);
            let want = nums(&case[phi_key]);
            for c in 0..4 {
                rep.close(
                    || what(&format!("{phi_key}[{c}]")),
                    f.phi[c].into(),
                    want[c],
                    1e-6,
                    1e-6,
                );
            }
            rep.close(|| what(k_key), f.goal.into(), num(&case[k_key]), 1e-6, 1e-6);
            // The last prefix is the whole trajectory.
            let mut prefix = vec![Features::ZERO; tr.len() + 1];
            rep.equal(
                || what("prefix count"),
                w.prefix_features(&tr, gamma, &mut prefix),
                Ok(tr.len() + 1),
            );
            rep.equal(|| what("last prefix"), prefix[tr.len()], f);
        }
        let f = w.features(&tr, 1.0);
        for (th, r) in vec4s(&case["returns"]["thetas"])
            .iter()
            .zip(nums(&case["returns"]["r"]))
        {
            rep.close(
                || what(&format!("return under {th}")),
                f.ret(*th, w.goal_reward()).into(),
                r,
                1e-5,
                1e-5,
            );
        }
    }
    rep.finish("features");
}

fn betas_of(case: &Value) -> Vec<f64> {
    nums(&case["betas"])
}

/// `log P(obs | theta_n, beta)` for every hypothesis of a case, through the
/// public accumulation entry point.
fn log_liks(w: &World, thetas: &[Vec4], beta: f64, obs: &Observation<'_>) -> Vec<f32> {
    let mut ws = Box::new(plan::workspace());
    let mut out = vec![0.0f32; thetas.len()];
    add_log_likelihoods(w, thetas, beta as f32, obs, &mut ws[..], &mut out).unwrap();
    out
}

#[test]
fn likelihoods_of_demonstrations_match() {
    let mut rep = Report::default();
    for case in vectors()["likelihoods"]["demonstration"]
        .as_array()
        .unwrap()
    {
        let w = world(case["world"].as_str().unwrap());
        let tr = [traj(&case["traj"])];
        let thetas = vec4s(&case["thetas"]);
        for (b, beta) in betas_of(case).into_iter().enumerate() {
            let got = log_liks(&w, &thetas, beta, &Observation::Demonstrations(&tr));
            for (n, want) in nums(&case["loglik"][b]).into_iter().enumerate() {
                // tolerance_hints.demo_loglik: relative 1e-4, or absolute 1e-2 at beta = 1000.
                let abs = if beta >= 1000.0 { 1e-2 } else { logp_tol(beta) };
                rep.close(
                    || format!("{} {} theta {n} beta {beta}", case["world"], case["traj"]),
                    got[n].into(),
                    want,
                    1e-4,
                    abs,
                );
            }
        }
    }
    rep.finish("likelihoods.demonstration");
}

#[test]
fn likelihoods_of_comparisons_match() {
    let mut rep = Report::default();
    for case in vectors()["likelihoods"]["comparison"].as_array().unwrap() {
        let w = world(case["world"].as_str().unwrap());
        let (a, b) = (traj(&case["traj_a"]), traj(&case["traj_b"]));
        let thetas = vec4s(&case["thetas"]);
        for (bi, beta) in betas_of(case).into_iter().enumerate() {
            for (pref, key) in [
                (Preference::A, "loglik_choose_a"),
                (Preference::B, "loglik_choose_b"),
            ] {
                let obs = Observation::Comparison {
                    a: &a,
                    b: &b,
                    preferred: pref,
                };
                let got = log_liks(&w, &thetas, beta, &obs);
                for (n, want) in nums(&case[key][bi]).into_iter().enumerate() {
                    rep.close(
                        || format!("{} {key} theta {n} beta {beta}", case["world"]),
                        got[n].into(),
                        want,
                        1e-5,
                        logp_tol(beta),
                    );
                }
            }
        }
    }
    rep.finish("likelihoods.comparison");
}

#[test]
fn likelihoods_of_estops_match_for_every_stop_time() {
    let mut rep = Report::default();
    for case in vectors()["likelihoods"]["estop"].as_array().unwrap() {
        let w = world(case["world"].as_str().unwrap());
        let tr = traj(&case["traj"]);
        let thetas = vec4s(&case["thetas"]);
        for (bi, beta) in betas_of(case).into_iter().enumerate() {
            for stop in 0..=tr.len() {
                let got = log_liks(&w, &thetas, beta, &Observation::EStop { traj: &tr, stop });
                for (n, got_n) in got.iter().enumerate() {
                    let want = num(&case["logp_stop"][bi][n][stop]);
                    rep.close(
                        || {
                            format!(
                                "{} {} stop {stop} theta {n} beta {beta}",
                                case["world"], case["traj"]
                            )
                        },
                        (*got_n).into(),
                        want,
                        1e-5,
                        logp_tol(beta),
                    );
                }
            }
        }
    }
    rep.finish("likelihoods.estop");
}

#[test]
fn likelihoods_of_general_choices_match() {
    let mut rep = Report::default();
    for case in vectors()["likelihoods"]["general_choice"]
        .as_array()
        .unwrap()
    {
        let w = world(case["world"].as_str().unwrap());
        let options: Vec<Features> = case["option_features"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| {
                let x = nums(o);
                Features {
                    phi: Vec4::new(x[0] as f32, x[1] as f32, x[2] as f32, x[3] as f32),
                    goal: x[4] as f32,
                }
            })
            .collect();
        let thetas = vec4s(&case["thetas"]);
        for (bi, beta) in betas_of(case).into_iter().enumerate() {
            for chosen in 0..options.len() {
                let got = log_liks(
                    &w,
                    &thetas,
                    beta,
                    &Observation::Choice {
                        options: &options,
                        chosen,
                    },
                );
                for (n, got_n) in got.iter().enumerate() {
                    let want = num(&case["logp"][bi][n][chosen]);
                    rep.close(
                        || format!("option {chosen} theta {n} beta {beta}"),
                        (*got_n).into(),
                        want,
                        1e-5,
                        logp_tol(beta),
                    );
                }
            }
        }
    }
    rep.finish("likelihoods.general_choice");
}

/// Distance in f32 units in the last place.
fn ulps(a: f32, b: f32) -> u32 {
    let key = |x: f32| {
        let i = x.to_bits() as i32;
        if i < 0 {
            i32::MIN - i
        } else {
            i
        }
    };
    key(a).abs_diff(key(b))
}

#[test]
fn super_fibonacci_points_match_to_one_ulp() {
    let sf = &vectors()["super_fibonacci"];
    let mut rep = Report::default();
    let ulp_check = |rep: &mut Report, what: String, got: Vec4, want: Vec4| {
        for c in 0..4 {
            rep.equal(
                || format!("{what}[{c}] ({} vs {}) within 1 ulp", got[c], want[c]),
                ulps(got[c], want[c]) <= 1,
                true,
            );
        }
    };
    let mut p1000 = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut p1000);
    for (i, want) in vec4s(&sf["N1000_first5"]).into_iter().enumerate() {
        ulp_check(&mut rep, format!("N1000[{i}]"), p1000[i], want);
    }
    for (i, want) in sf["N1000_selected"].as_object().unwrap() {
        let i: usize = i.parse().unwrap();
        ulp_check(&mut rep, format!("N1000[{i}]"), p1000[i], vec4(want));
    }
    let mut mean = [0.0f64; 4];
    for p in &p1000 {
        for c in 0..4 {
            mean[c] += f64::from(p[c]) / 1000.0;
        }
    }
    for (c, want) in nums(&sf["N1000_mean"]).into_iter().enumerate() {
        rep.close(|| format!("N1000 mean[{c}]"), mean[c], want, 0.0, 1e-7);
    }
    let mut p7 = vec![Vec4::ZERO; 7];
    super_fibonacci(&mut p7);
    for (i, want) in vec4s(&sf["N7_all"]).into_iter().enumerate() {
        ulp_check(&mut rep, format!("N7[{i}]"), p7[i], want);
    }
    rep.finish("super_fibonacci");
}

#[test]
fn posterior_matches_after_every_observation_and_at_the_end() {
    let p = &vectors()["posterior"];
    let w = world(p["world"].as_str().unwrap());
    let n = idx(&p["N"]);
    let mut thetas = vec![Vec4::ZERO; n];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; n];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    let mut rep = Report::default();
    for (k, o) in p["observations"].as_array().unwrap().iter().enumerate() {
        let beta = num(&o["beta"]) as f32;
        let kind = o["type"].as_str().unwrap();
        match kind {
            "demonstration" => {
                let d = [traj(&o["traj"])];
                post.update(&w, beta, &Observation::Demonstrations(&d), &mut ws[..])
            }
            "comparison" => {
                let (a, b) = (traj(&o["traj_a"]), traj(&o["traj_b"]));
                let preferred = if idx(&o["choice"]) == 0 {
                    Preference::A
                } else {
                    Preference::B
                };
                post.update(
                    &w,
                    beta,
                    &Observation::Comparison {
                        a: &a,
                        b: &b,
                        preferred,
                    },
                    &mut ws[..],
                )
            }
            "estop" => {
                let t = traj(&o["traj"]);
                post.update(
                    &w,
                    beta,
                    &Observation::EStop {
                        traj: &t,
                        stop: idx(&o["t_stop"]),
                    },
                    &mut ws[..],
                )
            }
            other => panic!("unknown observation type {other}"),
        }
        .unwrap();
        let s = post.summary();
        rep.close(
            || format!("entropy after {k} ({kind})"),
            s.entropy.into(),
            num(&o["entropy_after"]),
            0.0,
            1e-4,
        );
        rep.equal(
            || format!("MAP after {k} ({kind})"),
            s.map,
            idx(&o["map_after"]),
        );
    }
    let s = post.summary();
    rep.close(
        || "final entropy".into(),
        s.entropy.into(),
        num(&p["entropy"]),
        0.0,
        1e-4,
    );
    rep.equal(|| "final MAP".into(), s.map, idx(&p["map_index"]));
    for (c, want) in nums(&p["mean"]).into_iter().enumerate() {
        rep.close(
            || format!("final mean[{c}]"),
            s.mean[c].into(),
            want,
            0.0,
            1e-4,
        );
    }
    let lw = post.log_weights();
    let max_logw = num(&p["max_logw"]);
    rep.close(
        || "max logw".into(),
        lw.iter().copied().fold(f32::NEG_INFINITY, f32::max).into(),
        max_logw,
        0.0,
        1e-2,
    );
    for (i, want) in p["logw"].as_object().unwrap() {
        let i: usize = i.parse().unwrap();
        let want = num(want);
        // tolerance_hints.posterior_logw: absolute 1e-2 within ~30 nats of the MAP;
        // further down, f32 rounding of the summed log-likelihoods grows with them.
        let tol = if max_logw - want <= 30.0 {
            1e-2
        } else {
            1e-3 * (max_logw - want)
        };
        rep.close(|| format!("logw[{i}]"), lw[i].into(), want, 0.0, tol);
    }
    let sum_w: f64 = lw.iter().map(|&x| f64::from(x).exp()).sum();
    rep.close(
        || "sum of weights".into(),
        sum_w,
        num(&p["sum_w"]),
        0.0,
        1e-4,
    );
    rep.finish("posterior");
}

#[test]
fn metrics_regret_and_mse_match() {
    let mut rep = Report::default();
    let w = world("paper");
    let mut ws = Box::new(plan::workspace());
    for (k, case) in vectors()["metrics"]["cases"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let (star, hat) = (vec4(&case["theta_star"]), vec4(&case["theta_hat"]));
        let r = regret(&w, star, hat, idx(&case["s_start"]), &mut ws[..]).unwrap();
        // tolerance_hints.regret: 1e-3 for tie-sensitive cases, else 1e-5.
        let tie = case["tie_sensitive"].as_bool().unwrap();
        let tol = if tie { 1e-3 } else { 1e-5 };
        rep.close(
            || format!("case {k} R_true"),
            r.r_true.into(),
            num(&case["R_true"]),
            1e-5,
            1e-6,
        );
        rep.close(
            || format!("case {k} R_rand"),
            r.r_rand.into(),
            num(&case["R_rand"]),
            1e-5,
            1e-6,
        );
        rep.close(
            || format!("case {k} R_hat"),
            r.r_hat.into(),
            num(&case["R_hat"]),
            tol,
            1e-6,
        );
        rep.close(
            || format!("case {k} regret"),
            r.normalised.into(),
            num(&case["normalized_regret"]),
            0.0,
            tol,
        );
        rep.close(
            || format!("case {k} mse"),
            reward_mse(star, hat).into(),
            num(&case["mse"]),
            1e-6,
            1e-6,
        );
    }
    rep.finish("metrics");
}
