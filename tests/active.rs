//! Expected information gain and query selection (MODEL.md §9, §9b).

use betafit::active::{
    all_pairs, beta_grid, beta_grid_quantile, beta_grid_update, beta_log_prior, blocks_needed,
    demo_lanes_len, eig_choice, eig_comparison, eig_comparisons, eig_demonstrations, eig_estop,
    generate_trajectories, select, ActiveLearner, Answer, Belief, Candidates, DemoEig, DemoSample,
    DemoScratch, HypBlock, Offer, Query, Respondent, RoundScratch, UNIT_BETAS,
};
use betafit::feedback::Observation;
use betafit::metrics::regret;
use betafit::plan::{self, Agent};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rand_core::RngCore;
use betafit::rng::{uniform64, SplitMix64};
use betafit::{
    sample, Error, Features, FeedbackType, Lanes, Preference, Trajectory, Vec4, World, WorldConfig,
    LANES,
};
use serde_json::Value;

// ---------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------

fn vectors() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/model-vectors.json"
    ))
    .unwrap();
    serde_json::from_str(&text).unwrap()
}

fn world_from(v: &Value) -> World {
    let colours: Vec<u8> = v["colours"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap() as u8)
        .collect();
    World::new(&WorldConfig {
        width: v["W"].as_u64().unwrap() as usize,
        height: v["H"].as_u64().unwrap() as usize,
        colours: &colours,
        goal: v["goal"].as_u64().unwrap() as usize,
        eps: v["eps"].as_f64().unwrap() as f32,
        horizon: v["T"].as_u64().unwrap() as usize,
        goal_reward: v["R_goal"].as_f64().unwrap() as f32,
    })
    .unwrap()
}

fn traj_from(v: &Value) -> Trajectory {
    let states: Vec<u16> = v["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u16)
        .collect();
    let actions: Vec<u8> = v["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect();
    Trajectory::new(&states, &actions).unwrap()
}

fn paper_world() -> World {
    world_from(&vectors()["worlds"]["paper"])
}

fn hypotheses(n: usize) -> Vec<Vec4> {
    let mut t = vec![Vec4::ZERO; n];
    super_fibonacci(&mut t);
    t
}

fn uniform_logw(n: usize) -> Vec<f32> {
    vec![-(n as f32).ln(); n]
}

fn blocks(n: usize) -> Vec<HypBlock> {
    vec![HypBlock::EMPTY; blocks_needed(n)]
}

/// Owned storage for a [`DemoScratch`].
struct DemoStore {
    lanes: Vec<Lanes>,
    samples: Vec<DemoSample>,
    steps: Vec<u16>,
    results: Vec<DemoEig>,
}

impl DemoStore {
    fn new(world: &World, starts: usize, m: usize) -> Self {
        let k = starts * m;
        DemoStore {
            lanes: vec![[0.0; LANES]; demo_lanes_len(world)],
            samples: vec![DemoSample::EMPTY; k],
            steps: vec![0; k * world.horizon()],
            results: vec![DemoEig::default(); starts],
        }
    }
    fn scratch(&mut self) -> DemoScratch<'_> {
        DemoScratch {
            lanes: &mut self.lanes,
            samples: &mut self.samples,
            steps: &mut self.steps,
            results: &mut self.results,
        }
    }
}

fn random_unit(rng: &mut SplitMix64) -> Vec4 {
    loop {
        let v = Vec4::from_array(core::array::from_fn(|_| {
            (2.0 * uniform64(rng) - 1.0) as f32
        }));
        let n = v.length();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

fn random_logw(n: usize, rng: &mut SplitMix64) -> Vec<f32> {
    (0..n).map(|_| (3.0 * uniform64(rng)) as f32).collect()
}

fn normalised_weights(logw: &[f32]) -> Vec<f64> {
    let m = logw
        .iter()
        .fold(f64::NEG_INFINITY, |a, &b| a.max(f64::from(b)));
    let w: Vec<f64> = logw.iter().map(|&l| (f64::from(l) - m).exp()).collect();
    let z: f64 = w.iter().sum();
    w.into_iter().map(|x| x / z).collect()
}

/// Mutual information from the definition: sum over outcomes of
/// `P(y) KL(posterior(.|y) || prior)`, in f64, from per-hypothesis outcome
/// probabilities `p[i][y]`.
fn brute_force_eig(w: &[f64], p: &[Vec<f64>]) -> f64 {
    let outcomes = p[0].len();
    let mut eig = 0.0;
    for y in 0..outcomes {
        let py: f64 = w.iter().zip(p).map(|(wi, pi)| wi * pi[y]).sum();
        if py <= 0.0 {
            continue;
        }
        let mut kl = 0.0;
        for (wi, pi) in w.iter().zip(p) {
            let post = wi * pi[y] / py;
            if post > 0.0 {
                kl += post * (post / wi).ln();
            }
        }
        eig += py * kl;
    }
    eig
}

fn softmax64(x: &[f64]) -> Vec<f64> {
    let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = x.iter().map(|v| (v - m).exp()).collect();
    let z: f64 = e.iter().sum();
    e.into_iter().map(|v| v / z).collect()
}

fn ret64(f: &Features, theta: Vec4, goal_reward: f32) -> f64 {
    (0..4)
        .map(|c| f64::from(theta[c]) * f64::from(f.phi[c]))
        .sum::<f64>()
        + f64::from(goal_reward) * f64::from(f.goal)
}

// ---------------------------------------------------------------------------
// Conformance vectors
// ---------------------------------------------------------------------------

#[test]
fn eig_group_of_the_conformance_vectors_matches_within_1e5() {
    let v = vectors();
    let world = world_from(&v["worlds"]["paper"]);
    let thetas = hypotheses(1000);
    let e = &v["eig"];
    let pairs: Vec<(Trajectory, Trajectory)> = e["comparison_pairs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (traj_from(&p["traj_a"]), traj_from(&p["traj_b"])))
        .collect();
    let estops: Vec<Trajectory> = e["estop_trajectories"]
        .as_array()
        .unwrap()
        .iter()
        .map(traj_from)
        .collect();
    let betas: Vec<f32> = e["betas"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_f64().unwrap() as f32)
        .collect();

    // The final posterior of the 'posterior' group: replay its observations.
    let mut logw_post = vec![0.0f32; 1000];
    let mut ws = Box::new(plan::workspace());
    {
        let mut post = Posterior::uniform(&thetas, &mut logw_post).unwrap();
        for o in v["posterior"]["observations"].as_array().unwrap() {
            let beta = o["beta"].as_f64().unwrap() as f32;
            match o["type"].as_str().unwrap() {
                "demonstration" => {
                    let d = [traj_from(&o["traj"])];
                    post.update(&world, beta, &Observation::Demonstrations(&d), &mut ws[..])
                        .unwrap();
                }
                "comparison" => {
                    let (a, b) = (traj_from(&o["traj_a"]), traj_from(&o["traj_b"]));
                    let preferred = if o["choice"].as_u64().unwrap() == 0 {
                        Preference::A
                    } else {
                        Preference::B
                    };
                    post.update(
                        &world,
                        beta,
                        &Observation::Comparison {
                            a: &a,
                            b: &b,
                            preferred,
                        },
                        &mut ws[..],
                    )
                    .unwrap();
                }
                "estop" => {
                    let t = traj_from(&o["traj"]);
                    let stop = o["t_stop"].as_u64().unwrap() as usize;
                    post.update(
                        &world,
                        beta,
                        &Observation::EStop { traj: &t, stop },
                        &mut ws[..],
                    )
                    .unwrap();
                }
                other => panic!("unknown observation type {other}"),
            }
        }
    }
    let mut storage = blocks(1000);
    let mut worst = 0.0f64;
    for (which, logw) in [("prior", uniform_logw(1000)), ("posterior", logw_post)] {
        let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
        for (bi, &beta) in betas.iter().enumerate() {
            for (i, (a, b)) in pairs.iter().enumerate() {
                let want = e[format!("comparison_eig_{which}")][bi][i]
                    .as_f64()
                    .unwrap();
                let got = f64::from(eig_comparison(&world, &belief, beta, a, b).unwrap());
                assert!(
                    (got - want).abs() < 1e-5,
                    "{which} comparison {i} beta {beta}: {got} vs {want}"
                );
                worst = worst.max((got - want).abs());
            }
            for (i, t) in estops.iter().enumerate() {
                let want = e[format!("estop_eig_{which}")][bi][i].as_f64().unwrap();
                let got = f64::from(eig_estop(&world, &belief, beta, t).unwrap());
                assert!(
                    (got - want).abs() < 1e-5,
                    "{which} e-stop {i} beta {beta}: {got} vs {want}"
                );
                worst = worst.max((got - want).abs());
            }
        }
    }
    println!("largest deviation from the eig vectors: {worst:.2e}");
}

// ---------------------------------------------------------------------------
// Exact EIG against brute force, and its limits
// ---------------------------------------------------------------------------

/// Small random worlds' trajectories: sampled from the soft policy of a hypothesis.
fn some_trajectories(world: &World, n: usize, seed: u64) -> Vec<Trajectory> {
    let mut rng = SplitMix64::new(seed);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0; plan::value_table_len(world)];
    (0..n)
        .map(|i| {
            let theta = random_unit(&mut rng);
            let start = (i * 7) % (world.cells() - 1);
            sample::demonstration(
                world,
                &Agent::new(theta, 0.5),
                start,
                &mut ws[..],
                &mut table,
                &mut rng,
            )
            .unwrap()
        })
        .collect()
}

#[test]
fn exact_eig_equals_the_brute_force_expected_kl_of_posterior_to_prior() {
    let world = paper_world();
    let mut rng = SplitMix64::new(11);
    let n = 37; // not a multiple of the lane count
    let thetas: Vec<Vec4> = (0..n).map(|_| random_unit(&mut rng)).collect();
    let logw = random_logw(n, &mut rng);
    let w = normalised_weights(&logw);
    let mut storage = blocks(n);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let trajs = some_trajectories(&world, 6, 5);
    let g = world.goal_reward();
    // beta = 60 takes the e-stop kernel off its running-product path.
    for beta in [0.05f32, 0.7, 4.0, 60.0] {
        for pair in trajs.chunks(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let (fa, fb) = (world.features(a, 1.0), world.features(b, 1.0));
            let p: Vec<Vec<f64>> = thetas
                .iter()
                .map(|&t| {
                    let beta = f64::from(beta);
                    softmax64(&[beta * ret64(&fa, t, g), beta * ret64(&fb, t, g)])
                })
                .collect();
            let want = brute_force_eig(&w, &p);
            let got = f64::from(eig_comparison(&world, &belief, beta, a, b).unwrap());
            assert!(
                (got - want).abs() < 2e-6,
                "comparison beta {beta}: {got} vs {want}"
            );
        }
        for t in &trajs {
            let mut prefix = vec![Features::ZERO; t.len() + 1];
            world.prefix_features(t, 1.0, &mut prefix).unwrap();
            let p: Vec<Vec<f64>> = thetas
                .iter()
                .map(|&th| {
                    let x: Vec<f64> = prefix
                        .iter()
                        .map(|f| f64::from(beta) * ret64(f, th, g))
                        .collect();
                    softmax64(&x)
                })
                .collect();
            let want = brute_force_eig(&w, &p);
            let got = f64::from(eig_estop(&world, &belief, beta, t).unwrap());
            assert!(
                (got - want).abs() < 5e-6,
                "e-stop beta {beta}: {got} vs {want}"
            );
            // A general choice among the same prefixes is the same experiment.
            let gc = f64::from(eig_choice(&world, &belief, beta, &prefix).unwrap());
            assert!(
                (gc - want).abs() < 5e-6,
                "choice beta {beta}: {gc} vs {want}"
            );
        }
    }
}

#[test]
fn estop_eig_at_the_largest_rewards_is_finite_and_near_the_brute_force() {
    // Found by tests/ffi_fuzz_objects.rs (bf_calibration_select): rewards of
    // 1e6 on the default beta grid put prefix logits near 3e9, where the
    // general kernel's logits, summed from -max, rounded up to +256 above the
    // maximum and exp overflowed: an EIG of +inf. f32 resolves such logits
    // only to a few units, hence the loose tolerance.
    let colours = [0u8, 1, 2, 3, 0, 1, 2, 3, 0];
    let world = World::new(&WorldConfig {
        width: 3,
        height: 3,
        colours: &colours,
        goal: 8,
        eps: 0.2,
        horizon: 10,
        goal_reward: 0.5,
    })
    .unwrap();
    let t = Trajectory::new(&[3, 0, 3, 6, 7, 8], &[0; 5]).unwrap();
    let mut prefix = vec![Features::ZERO; t.len() + 1];
    world.prefix_features(&t, 1.0, &mut prefix).unwrap();
    let grid = betafit::fit::BetaGrid::DEFAULT;
    let betas: Vec<f32> = (0..grid.len()).map(|b| grid.beta(b)).collect();
    let logw: Vec<f32> = (0..grid.len()).map(|b| grid.log_prior(b)).collect();
    let w = normalised_weights(&logw);
    for theta in [
        Vec4::new(-0.5381177, 0.0, 1e6, 1e6),
        Vec4::new(0.0, 0.0, 1e6, 1e6),
        Vec4::new(-1e6, 1e6, 1e6, -1e6),
        Vec4::new(0.0, 0.0, 1e6, 0.0),
        Vec4::new(0.0, 0.0, 1e4, 1e4),
    ] {
        let mut storage = blocks(betas.len());
        let belief = Belief::betas(theta, &betas, &logw, &mut storage).unwrap();
        let got = eig_estop(&world, &belief, 1.0, &t).unwrap();
        let p: Vec<Vec<f64>> = betas
            .iter()
            .map(|&b| {
                let x: Vec<f64> = prefix
                    .iter()
                    .map(|f| f64::from(b) * ret64(f, theta, world.goal_reward()))
                    .collect();
                softmax64(&x)
            })
            .collect();
        let want = brute_force_eig(&w, &p);
        assert!(got.is_finite(), "{theta:?}: {got}");
        assert!(
            (f64::from(got) - want).abs() < 1e-2,
            "{theta:?}: {got} vs {want}"
        );
    }
}

#[test]
fn exact_eig_is_between_zero_and_log_outcomes_and_zero_when_nothing_can_be_learnt() {
    let world = paper_world();
    let thetas = hypotheses(200);
    let mut rng = SplitMix64::new(3);
    let logw = random_logw(200, &mut rng);
    let trajs = some_trajectories(&world, 8, 9);
    let mut storage = blocks(200);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    for beta in [0.01f32, 0.3, 1.0, 10.0, 1000.0] {
        for pair in trajs.chunks(2) {
            let e = eig_comparison(&world, &belief, beta, &pair[0], &pair[1]).unwrap();
            assert!((0.0..=2f32.ln() + 1e-6).contains(&e), "{e}");
        }
        for t in &trajs {
            let e = eig_estop(&world, &belief, beta, t).unwrap();
            assert!(e >= 0.0 && e <= ((t.len() + 1) as f32).ln() + 1e-6, "{e}");
        }
    }
    // beta = 0: every answer is a coin flip whatever the reward.
    for t in &trajs {
        assert!(eig_estop(&world, &belief, 0.0, t).unwrap() < 1e-6);
        assert!(eig_comparison(&world, &belief, 0.0, t, &trajs[0]).unwrap() < 1e-6);
    }
    // A comparison of a trajectory with itself, and an e-stop of no steps,
    // have outcome distributions that do not depend on theta.
    assert!(eig_comparison(&world, &belief, 5.0, &trajs[1], &trajs[1]).unwrap() < 1e-6);
    let empty = Trajectory::at(4);
    assert_eq!(eig_estop(&world, &belief, 5.0, &empty).unwrap(), 0.0);
    // A point-mass posterior: nothing left to learn.
    let mut point = vec![f32::NEG_INFINITY; 200];
    point[17] = 0.0;
    let mut storage2 = blocks(200);
    let pm = Belief::rewards(&thetas, &point, &mut storage2).unwrap();
    for t in &trajs {
        assert!(eig_estop(&world, &pm, 2.0, t).unwrap() < 1e-6);
        assert!(eig_comparison(&world, &pm, 2.0, t, &trajs[0]).unwrap() < 1e-6);
    }
}

#[test]
fn batch_comparisons_equal_single_comparisons_and_bad_pairs_are_rejected() {
    let world = paper_world();
    let thetas = hypotheses(100);
    let logw = uniform_logw(100);
    let mut storage = blocks(100);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let pool = some_trajectories(&world, 6, 2);
    let mut pairs = vec![[0u16; 2]; 15];
    assert_eq!(all_pairs(6, &mut pairs), 15);
    let mut out = vec![0.0; 15];
    eig_comparisons(&world, &belief, 1.0, &pool, &pairs, &mut out).unwrap();
    for (p, e) in pairs.iter().zip(&out) {
        let single = eig_comparison(
            &world,
            &belief,
            1.0,
            &pool[p[0] as usize],
            &pool[p[1] as usize],
        )
        .unwrap();
        assert_eq!(*e, single);
    }
    let before = out.clone();
    let bad = [[0u16, 6]];
    assert_eq!(
        eig_comparisons(&world, &belief, 1.0, &pool, &bad, &mut out),
        Err(Error::ChoiceOutOfRange {
            choice: 6,
            options: 6
        })
    );
    assert_eq!(out, before);
    assert_eq!(
        eig_comparisons(&world, &belief, -1.0, &pool, &pairs, &mut out),
        Err(Error::Beta)
    );
}

// ---------------------------------------------------------------------------
// Demonstrations
// ---------------------------------------------------------------------------

/// `log pi_t(a|s)` of the §4 soft policy, in f64, independently of the library.
fn soft_policy64(world: &World, theta: Vec4, beta: f64) -> Vec<Vec<[f64; 4]>> {
    let (s_n, t_n) = (world.cells(), world.horizon());
    let mut v_next = vec![0.0f64; s_n];
    let mut pi = vec![vec![[0.0; 4]; s_n]; t_n];
    for t in (0..t_n).rev() {
        let mut v = vec![0.0; s_n];
        for s in 0..s_n {
            let mut q = [0.0f64; 4];
            for (a, qa) in q.iter_mut().enumerate() {
                for (b, &n) in world.moves(s).iter().enumerate() {
                    let r = f64::from(world.landing_reward(theta, s, n));
                    *qa += f64::from(world.move_prob(a, b)) * (r + v_next[n]);
                }
            }
            let m = q.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lse = q.iter().map(|x| (beta * (x - m)).exp()).sum::<f64>().ln();
            v[s] = m + lse / beta;
            for a in 0..4 {
                pi[t][s][a] = beta * (q[a] - m) - lse;
            }
        }
        v_next = v;
    }
    pi
}

/// Exact mutual information between the hypothesis and a demonstration from
/// `start`, enumerating every (action, move) branch of every trajectory.
fn exact_demo_eig(world: &World, thetas: &[Vec4], w: &[f64], beta: f64, start: usize) -> f64 {
    let pis: Vec<_> = thetas
        .iter()
        .map(|&t| soft_policy64(world, t, beta))
        .collect();
    // (log-likelihood per hypothesis, transition probability) per branch.
    fn walk(
        world: &World,
        pis: &[Vec<Vec<[f64; 4]>>],
        t: usize,
        s: usize,
        ll: Vec<f64>,
        p_trans: f64,
        out: &mut Vec<(Vec<f64>, f64)>,
    ) {
        if t == world.horizon() || s == world.goal() {
            out.push((ll, p_trans));
            return;
        }
        for a in 0..4 {
            for (b, &n) in world.moves(s).iter().enumerate() {
                let pb = f64::from(world.move_prob(a, b));
                if pb == 0.0 {
                    continue;
                }
                let ll2: Vec<f64> = ll.iter().zip(pis).map(|(l, pi)| l + pi[t][s][a]).collect();
                walk(world, pis, t + 1, n, ll2, p_trans * pb, out);
            }
        }
    }
    let mut branches = Vec::new();
    walk(
        world,
        &pis,
        0,
        start,
        vec![0.0; thetas.len()],
        1.0,
        &mut branches,
    );
    let mut eig = 0.0;
    for (ll, pt) in &branches {
        let mix: f64 = w.iter().zip(ll).map(|(wi, l)| wi * l.exp()).sum();
        for (wi, l) in w.iter().zip(ll) {
            let p = l.exp();
            eig += wi * pt * p * (p / mix).ln();
        }
    }
    eig
}

fn two_by_two() -> World {
    World::new(&WorldConfig {
        width: 2,
        height: 2,
        colours: &[0, 1, 2, 3],
        goal: 3,
        eps: 0.2,
        horizon: 2,
        goal_reward: 0.5,
    })
    .unwrap()
}

#[test]
fn demonstration_eig_on_a_2x2_world_matches_enumeration_within_three_standard_errors() {
    let world = two_by_two();
    let n = 13;
    let thetas = hypotheses(n);
    let mut rng = SplitMix64::new(21);
    let logw = random_logw(n, &mut rng);
    let w = normalised_weights(&logw);
    let starts = [0u16, 1, 2];
    let m = 3000;
    let mut store = DemoStore::new(&world, starts.len(), m);
    let mut storage = blocks(n);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    for beta in [0.3f32, 2.0] {
        let mut scratch = store.scratch();
        eig_demonstrations(&world, &belief, beta, &starts, m, &mut scratch, &mut rng).unwrap();
        for (j, &s) in starts.iter().enumerate() {
            let exact = exact_demo_eig(&world, &thetas, &w, f64::from(beta), s as usize);
            let r = scratch.results[j];
            println!(
                "beta {beta} start {s}: estimate {:.5} +- {:.5}, exact {exact:.5}",
                r.eig, r.std_error
            );
            assert!(r.std_error > 0.0 && r.std_error < 0.02);
            assert!(
                (f64::from(r.eig) - exact).abs() < 3.0 * f64::from(r.std_error) + 1e-5,
                "beta {beta} start {s}: {} +- {} vs {exact}",
                r.eig,
                r.std_error
            );
        }
    }
}

#[test]
fn demonstration_eig_is_zero_at_beta_zero_for_a_point_mass_and_from_the_goal() {
    let world = paper_world();
    let thetas = hypotheses(64);
    let mut rng = SplitMix64::new(8);
    let logw = random_logw(64, &mut rng);
    let starts = [0u16, 45, 99];
    let mut store = DemoStore::new(&world, starts.len(), 8);
    let mut storage = blocks(64);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let mut scratch = store.scratch();
    eig_demonstrations(&world, &belief, 0.0, &starts, 8, &mut scratch, &mut rng).unwrap();
    for r in scratch.results.iter() {
        assert!(r.eig < 1e-5, "{r:?}");
    }
    eig_demonstrations(&world, &belief, 1.0, &starts, 8, &mut scratch, &mut rng).unwrap();
    assert!(scratch.results[0].eig > 0.1);
    assert!(scratch.results[0].eig <= 64f32.ln());
    // From the goal, the demonstration has no step.
    assert_eq!(scratch.results[2].eig, 0.0);
    let mut point = vec![f32::NEG_INFINITY; 64];
    point[5] = 0.0;
    let mut storage2 = blocks(64);
    let pm = Belief::rewards(&thetas, &point, &mut storage2).unwrap();
    eig_demonstrations(&world, &pm, 1.0, &starts, 8, &mut scratch, &mut rng).unwrap();
    for r in scratch.results.iter() {
        assert!(r.eig < 1e-5, "{r:?}");
    }
}

#[test]
fn demonstration_eig_is_deterministic_for_a_seed_and_rejects_bad_input() {
    let world = paper_world();
    let thetas = hypotheses(40);
    let logw = uniform_logw(40);
    let starts = [3u16, 30];
    let mut store = DemoStore::new(&world, 2, 4);
    let mut storage = blocks(40);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let run = |store: &mut DemoStore, seed| {
        let mut s = store.scratch();
        eig_demonstrations(
            &world,
            &belief,
            1.0,
            &starts,
            4,
            &mut s,
            &mut SplitMix64::new(seed),
        )
        .unwrap();
        s.results.to_vec()
    };
    let a = run(&mut store, 5);
    let b = run(&mut store, 5);
    let c = run(&mut store, 6);
    assert_eq!(a, b);
    assert_ne!(a, c);
    let mut s = store.scratch();
    let mut rng = SplitMix64::new(1);
    assert_eq!(
        eig_demonstrations(&world, &belief, 1.0, &[100], 4, &mut s, &mut rng),
        Err(Error::StartOutOfRange { cell: 100 })
    );
    assert!(matches!(
        eig_demonstrations(&world, &belief, 1.0, &starts, 5, &mut s, &mut rng),
        Err(Error::BufferTooSmall { .. })
    ));
    assert_eq!(s.results.to_vec(), c, "a failed call changed the results");
}

// ---------------------------------------------------------------------------
// Candidates
// ---------------------------------------------------------------------------

#[test]
fn generated_trajectories_are_valid_and_their_first_actions_follow_the_soft_policy() {
    let world = two_by_two();
    let theta = Vec4::new(1.0, -0.5, 0.2, 0.0).normalize();
    let beta = 1.5;
    let mut storage = blocks(1);
    let belief = Belief::rewards(&[theta], &[0.0], &mut storage).unwrap();
    let k = 20_000;
    let mut store = DemoStore::new(&world, 1, k);
    let mut out = vec![Trajectory::at(0); k];
    let mut rng = SplitMix64::new(4);
    let mut s = store.scratch();
    generate_trajectories(&world, &belief, beta, Some(0), &mut s, &mut rng, &mut out).unwrap();
    let pi = soft_policy64(&world, theta, f64::from(beta));
    let mut counts = [0usize; 4];
    for t in &out {
        world.check(t).unwrap();
        assert_eq!(t.start(), 0);
        counts[t.actions()[0] as usize] += 1;
    }
    for a in 0..4 {
        let p = pi[0][0][a].exp();
        let f = counts[a] as f64 / k as f64;
        let sd = (p * (1.0 - p) / k as f64).sqrt();
        assert!((f - p).abs() < 5.0 * sd, "action {a}: {f} vs {p}");
    }
    // Random starts avoid the goal.
    let mut out = vec![Trajectory::at(0); 200];
    generate_trajectories(&world, &belief, beta, None, &mut s, &mut rng, &mut out).unwrap();
    assert!(out.iter().all(|t| t.start() != world.goal()));
    assert!(out.iter().any(|t| t.start() == 2));
}

// ---------------------------------------------------------------------------
// Selector and loop
// ---------------------------------------------------------------------------

#[test]
fn selector_returns_each_types_best_eig_and_divides_by_cost() {
    let world = paper_world();
    let thetas = hypotheses(300);
    let logw = uniform_logw(300);
    let mut storage = blocks(300);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let pool = some_trajectories(&world, 10, 12);
    let mut pairs = vec![[0u16; 2]; 45];
    all_pairs(10, &mut pairs);
    let starts = [0u16, 11, 55];
    let mut store = DemoStore::new(&world, starts.len(), 8);
    let betas = [1.0, 2.0, 0.5, 1.0];
    let offers = [
        Offer::new(Candidates::Demonstrations {
            starts: &starts,
            samples: 8,
        }),
        Offer::new(Candidates::Comparisons {
            pool: &pool,
            pairs: &pairs,
        }),
        Offer::new(Candidates::EStops { trajs: &pool }),
    ];
    let sel = select(
        &world,
        &belief,
        &betas,
        &offers,
        Some(&mut store.scratch()),
        &mut SplitMix64::new(1),
    )
    .unwrap();
    let comp_best = pairs
        .iter()
        .map(|p| {
            eig_comparison(
                &world,
                &belief,
                2.0,
                &pool[p[0] as usize],
                &pool[p[1] as usize],
            )
            .unwrap()
        })
        .fold(0.0f32, f32::max);
    let estop_best = pool
        .iter()
        .map(|t| eig_estop(&world, &belief, 0.5, t).unwrap())
        .fold(0.0f32, f32::max);
    let demo_best = store.results.iter().map(|r| r.eig).fold(0.0f32, f32::max);
    let b = sel.best;
    assert_eq!(b[FeedbackType::Comparison.index()].unwrap().eig, comp_best);
    assert_eq!(b[FeedbackType::EStop.index()].unwrap().eig, estop_best);
    assert_eq!(
        b[FeedbackType::Demonstration.index()].unwrap().eig,
        demo_best
    );
    assert!(b[FeedbackType::Choice.index()].is_none());
    let top = comp_best.max(estop_best).max(demo_best);
    assert_eq!(sel.eig, top);
    // Make the winner's type ten times as expensive: the choice moves when
    // another type's best beats a tenth of the winner's EIG.
    let mut costly = offers;
    costly[sel.offer].cost = 10.0;
    let sel2 = select(
        &world,
        &belief,
        &betas,
        &costly,
        Some(&mut store.scratch()),
        &mut SplitMix64::new(1),
    )
    .unwrap();
    let others = [demo_best, comp_best, estop_best]
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != sel.offer)
        .map(|(_, e)| *e)
        .fold(0.0f32, f32::max);
    if others > top / 10.0 {
        assert_ne!(sel2.offer, sel.offer);
        assert_eq!(sel2.score, others);
    }
    // Determinism and errors.
    let again = select(
        &world,
        &belief,
        &betas,
        &offers,
        Some(&mut store.scratch()),
        &mut SplitMix64::new(1),
    )
    .unwrap();
    assert_eq!(again, sel);
    assert_eq!(
        select(&world, &belief, &betas, &[], None, &mut SplitMix64::new(1)),
        Err(Error::NoCandidates)
    );
    assert!(matches!(
        select(
            &world,
            &belief,
            &betas,
            &offers,
            None,
            &mut SplitMix64::new(1)
        ),
        Err(Error::BufferTooSmall { .. })
    ));
}

/// A Boltzmann-rational person (§8 without bias) built on the `sample` module.
struct Boltzmann {
    theta: Vec4,
    betas: [f32; 4],
    rng: SplitMix64,
    ws: Box<plan::Workspace>,
    table: Vec<f32>,
}

impl Boltzmann {
    fn new(world: &World, theta: Vec4, betas: [f32; 4], seed: u64) -> Self {
        Boltzmann {
            theta,
            betas,
            rng: SplitMix64::new(seed),
            ws: Box::new(plan::workspace()),
            table: vec![0.0; plan::value_table_len(world)],
        }
    }
}

impl Respondent for Boltzmann {
    fn answer(&mut self, world: &World, query: &Query<'_>) -> Result<Answer, Error> {
        let g = world.goal_reward();
        Ok(match *query {
            Query::Demonstration { start } => Answer::Demonstration(sample::demonstration(
                world,
                &Agent::new(self.theta, self.betas[0]),
                start,
                &mut self.ws[..],
                &mut self.table,
                &mut self.rng,
            )?),
            Query::Comparison { a, b } => {
                let ra = world.features(a, 1.0).ret(self.theta, g);
                let rb = world.features(b, 1.0).ret(self.theta, g);
                Answer::Comparison(sample::comparison(self.betas[1], ra, rb, &mut self.rng)?)
            }
            Query::EStop { traj } => Answer::EStop(sample::estop(
                world,
                traj,
                self.theta,
                self.betas[2],
                1.0,
                &mut self.rng,
            )?),
            Query::Choice { options } => Answer::Choice(sample::choice(
                self.betas[3],
                options,
                self.theta,
                g,
                &mut self.rng,
            )?),
        })
    }
}

#[test]
fn a_tiny_cost_still_chooses_the_largest_eig_per_unit_cost() {
    // Found by tests/ffi_fuzz_objects.rs: with a positive subnormal cost,
    // EIG / cost overflowed f32 to +inf for every design of that type, so
    // all tied and the first was chosen, not the largest. Dividing every
    // design of a type by the same positive cost cannot change which is
    // best, and across types the ranking is the exact ratio (f64 here).
    let world = paper_world();
    let thetas = hypotheses(64);
    let logw = uniform_logw(64);
    let mut storage = blocks(64);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let pool = some_trajectories(&world, 8, 3);
    let mut pairs = vec![[0u16; 2]; 28];
    all_pairs(8, &mut pairs);
    let betas = [1.0; 4];
    let run = |costs: [f32; 2]| {
        let offers = [
            Offer {
                candidates: Candidates::Comparisons {
                    pool: &pool,
                    pairs: &pairs,
                },
                cost: costs[0],
            },
            Offer {
                candidates: Candidates::EStops { trajs: &pool },
                cost: costs[1],
            },
        ];
        select(
            &world,
            &belief,
            &betas,
            &offers,
            None,
            &mut SplitMix64::new(1),
        )
        .unwrap()
    };
    let comp: Vec<f32> = pairs
        .iter()
        .map(|p| {
            eig_comparison(
                &world,
                &belief,
                1.0,
                &pool[p[0] as usize],
                &pool[p[1] as usize],
            )
            .unwrap()
        })
        .collect();
    let estop: Vec<f32> = pool
        .iter()
        .map(|t| eig_estop(&world, &belief, 1.0, t).unwrap())
        .collect();
    // The first index of the largest value.
    let argmax = |v: &[f32]| {
        v.iter().enumerate().fold(
            (0, f32::NEG_INFINITY),
            |b, (i, &x)| if x > b.1 { (i, x) } else { b },
        )
    };
    let (ci, ce) = argmax(&comp);
    let (ei, ee) = argmax(&estop);
    assert!(ce > 0.01 && ee > 0.01, "{ce} {ee}");
    assert!(
        comp.iter().filter(|&&x| x > 1e-38).count() > 1,
        "ties at inf need several designs"
    );
    for costs in [
        [1e-39f32, 1.0],
        [1.0, 1e-40],
        [1e-39, 3e-39],
        [1e-44, 1e-45],
    ] {
        assert!(ce / costs[0] == f32::INFINITY || ee / costs[1] == f32::INFINITY);
        let sel = run(costs);
        let (c, e) = (
            f64::from(ce) / f64::from(costs[0]),
            f64::from(ee) / f64::from(costs[1]),
        );
        let want = if c >= e { (0, ci, ce) } else { (1, ei, ee) };
        assert_eq!((sel.offer, sel.index, sel.eig), want, "costs {costs:?}");
    }
}

#[test]
fn loop_runs_its_rounds_one_per_call_and_updates_like_a_manual_update() {
    let world = paper_world();
    let thetas = hypotheses(200);
    let mut logw = vec![0.0; 200];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let pool = some_trajectories(&world, 6, 3);
    let mut pairs = vec![[0u16; 2]; 15];
    all_pairs(6, &mut pairs);
    let offers = [Offer::new(Candidates::Comparisons {
        pool: &pool,
        pairs: &pairs,
    })];
    let mut learner = ActiveLearner::new(3, [1.0; 4], [2.0; 4], 9).unwrap();
    let mut blocks_store = blocks(200);
    let mut store = DemoStore::new(&world, 1, 1);
    let mut asked = Vec::new();
    let mut callback = |_: &World, q: &Query<'_>| -> Result<Answer, Error> {
        asked.push(
            *q == Query::Comparison {
                a: &pool[0],
                b: &pool[1],
            },
        );
        Ok(Answer::Comparison(Preference::B))
    };
    let mut manual_logw = vec![0.0; 200];
    let mut manual = Posterior::uniform(&thetas, &mut manual_logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    for _ in 0..3 {
        let mut scratch = RoundScratch {
            blocks: &mut blocks_store,
            demo: store.scratch(),
        };
        let round = learner
            .round(&world, &mut post, &offers, &mut scratch, &mut callback)
            .unwrap()
            .unwrap();
        let p = pairs[round.selection.index];
        manual
            .update(
                &world,
                2.0,
                &Observation::Comparison {
                    a: &pool[p[0] as usize],
                    b: &pool[p[1] as usize],
                    preferred: Preference::B,
                },
                &mut ws[..],
            )
            .unwrap();
        assert_eq!(post.log_weights(), manual.log_weights());
    }
    assert_eq!(learner.remaining(), 0);
    let mut scratch = RoundScratch {
        blocks: &mut blocks_store,
        demo: store.scratch(),
    };
    assert_eq!(
        learner.round(&world, &mut post, &offers, &mut scratch, &mut callback),
        Ok(None)
    );
    // An answer of the wrong type is refused and changes nothing.
    let mut learner = ActiveLearner::new(1, [1.0; 4], [1.0; 4], 9).unwrap();
    let before = post.log_weights().to_vec();
    let mut wrong = |_: &World, _: &Query<'_>| -> Result<Answer, Error> { Ok(Answer::EStop(0)) };
    assert_eq!(
        learner.round(&world, &mut post, &offers, &mut scratch, &mut wrong),
        Err(Error::AnswerMismatch)
    );
    assert_eq!(post.log_weights(), &before[..]);
    assert_eq!(learner.remaining(), 1);
}

// ---------------------------------------------------------------------------
// The paper's Fig. 4a
// ---------------------------------------------------------------------------

/// Best comparison and best demonstration EIG on the paper configuration with
/// a uniform prior and a common beta (the setting of examples/infogain.rs).
fn fig4a(betas: &[f32]) -> Vec<(f32, f32, DemoEig)> {
    let world = paper_world();
    let thetas = hypotheses(1000);
    let logw = uniform_logw(1000);
    let mut storage = blocks(1000);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let starts: Vec<u16> = (0..100).collect();
    let mut store = DemoStore::new(&world, 100, 8);
    let mut rng = SplitMix64::new(2023);
    let mut pool = vec![Trajectory::at(0); 40];
    generate_trajectories(
        &world,
        &belief,
        1.0,
        None,
        &mut store.scratch(),
        &mut rng,
        &mut pool,
    )
    .unwrap();
    let mut pairs = vec![[0u16; 2]; 780];
    all_pairs(40, &mut pairs);
    let mut comp = vec![0.0; 780];
    betas
        .iter()
        .map(|&beta| {
            eig_comparisons(&world, &belief, beta, &pool, &pairs, &mut comp).unwrap();
            let c = comp.iter().copied().fold(0.0f32, f32::max);
            let mut s = store.scratch();
            eig_demonstrations(&world, &belief, beta, &starts, 8, &mut s, &mut rng).unwrap();
            let d = s.results.iter().copied().fold(DemoEig::default(), |a, r| {
                if r.eig > a.eig {
                    r
                } else {
                    a
                }
            });
            (beta, c, d)
        })
        .collect()
}

#[test]
fn fig4a_comparisons_beat_demonstrations_at_low_beta_and_lose_at_high_beta() {
    let curve = fig4a(&[0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0]);
    println!("beta  best comparison  best demonstration (s.e.)");
    for (beta, c, d) in &curve {
        println!("{beta:>5} {c:>16.4} {:>12.4} ({:.4})", d.eig, d.std_error);
    }
    let at = |b: f32| curve.iter().find(|x| x.0 == b).unwrap();
    let (_, c, d) = at(0.1);
    assert!(*c > d.eig + 3.0 * d.std_error, "beta 0.1: {c} vs {d:?}");
    let (_, c, d) = at(3.0);
    assert!(*c < d.eig - 3.0 * d.std_error, "beta 3: {c} vs {d:?}");
}

// ---------------------------------------------------------------------------
// Active study (the paper's Fig. 4b setting)
// ---------------------------------------------------------------------------

/// The simulated person's true betas: demonstrations, comparisons, e-stops, choices.
const TRUE_BETAS: [f32; 4] = [0.1, 10.0, 1.0, 1.0];
/// The assumed beta when none is known (§11).
const DEFAULT_BETAS: [f32; 4] = [1.0; 4];

/// The betas the learner uses when it "knows" them: fitted (§7b posterior
/// median) from the paper's calibration budget, 4 rewards x 5 answers per
/// type, of a simulated person with the true betas.
fn known_betas(seed: u64) -> [f32; 4] {
    use betafit::fit::{fit_bayes, BetaGrid, CalibrationObservation};
    use betafit::sim::{Query, SimulatedHuman};
    let world = paper_world();
    let mut rng = SplitMix64::new(0xca11_b8a7 ^ seed);
    let person = SimulatedHuman::rational(random_unit(&mut rng), TRUE_BETAS).unwrap();
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut fitted = DEFAULT_BETAS;
    for kind in [
        FeedbackType::Demonstration,
        FeedbackType::Comparison,
        FeedbackType::EStop,
    ] {
        let mut cal: Vec<CalibrationObservation> = Vec::new();
        for r in 0..4 {
            let reward = random_unit(&mut rng);
            for q in 0..5 {
                let mut walk = || {
                    let start = (rng.next_u32() % 99) as usize;
                    let uniform = Agent::new(Vec4::ZERO, 0.0);
                    betafit::sample::demonstration(
                        &world,
                        &uniform,
                        start,
                        &mut ws[..],
                        &mut table,
                        &mut rng,
                    )
                    .unwrap()
                };
                let (a, b) = (walk(), walk());
                let design = match kind {
                    FeedbackType::Demonstration => Query::Demonstration { start: r * 20 + q },
                    FeedbackType::Comparison => Query::Comparison { a: &a, b: &b },
                    _ => Query::EStop { traj: &a },
                };
                cal.push(
                    person
                        .calibrate(&world, reward, &design, &mut ws[..], &mut table, &mut rng)
                        .unwrap(),
                );
            }
        }
        let mut logp = [0.0f32; 61];
        let post = fit_bayes(&world, &cal, &BetaGrid::DEFAULT, &mut ws[..], &mut logp).unwrap();
        fitted[kind.index()] = post.median();
    }
    fitted
}

/// Normalised regret after `rounds` actively chosen queries.
fn active_study(seed: u64, select_betas: [f32; 4], infer_betas: [f32; 4], rounds: usize) -> f32 {
    let world = paper_world();
    let n = 1000;
    let thetas = hypotheses(n);
    let mut rng = SplitMix64::new(seed);
    let truth = random_unit(&mut rng);
    let mut human = Boltzmann::new(&world, truth, TRUE_BETAS, seed ^ 0x5eed);
    let mut logw = vec![0.0; n];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut learner = ActiveLearner::new(rounds, select_betas, infer_betas, seed).unwrap();
    let mut block_store = blocks(n);
    let n_starts = 10;
    let k = 20;
    let mut store = DemoStore::new(&world, n_starts, 8);
    let mut pool = vec![Trajectory::at(0); k];
    let mut pairs = vec![[0u16; 2]; k * (k - 1) / 2];
    all_pairs(k, &mut pairs);
    for _ in 0..rounds {
        // Fresh candidates each round, from the current posterior.
        {
            let belief =
                Belief::rewards(post.hypotheses(), post.log_weights(), &mut block_store).unwrap();
            generate_trajectories(
                &world,
                &belief,
                1.0,
                None,
                &mut store.scratch(),
                &mut rng,
                &mut pool,
            )
            .unwrap();
        }
        let starts: Vec<u16> = (0..n_starts)
            .map(|_| (rng.next_u32() % (world.cells() as u32 - 1)) as u16)
            .collect();
        let offers = [
            Offer::new(Candidates::Demonstrations {
                starts: &starts,
                samples: 8,
            }),
            Offer::new(Candidates::Comparisons {
                pool: &pool,
                pairs: &pairs,
            }),
            Offer::new(Candidates::EStops { trajs: &pool }),
        ];
        let mut scratch = RoundScratch {
            blocks: &mut block_store,
            demo: store.scratch(),
        };
        learner
            .round(&world, &mut post, &offers, &mut scratch, &mut human)
            .unwrap()
            .unwrap();
    }
    let mut ws = Box::new(plan::workspace());
    regret(&world, truth, post.summary().mean, 0, &mut ws[..])
        .unwrap()
        .normalised
}

#[test]
fn active_learning_with_fitted_betas_has_lower_regret_than_with_the_default_beta() {
    let seeds = 20u64;
    let fitted: Vec<[f32; 4]> = (0..seeds).map(known_betas).collect();
    let mut table = Vec::new();
    for (sel_name, infer_name) in [
        ("fitted", "fitted"),
        ("fitted", "default"),
        ("default", "fitted"),
        ("default", "default"),
    ] {
        let mut total = 0.0f64;
        for seed in 0..seeds {
            let pick = |name: &str| {
                if name == "fitted" {
                    fitted[seed as usize]
                } else {
                    DEFAULT_BETAS
                }
            };
            total += f64::from(active_study(seed, pick(sel_name), pick(infer_name), 10));
        }
        table.push((sel_name, infer_name, total / seeds as f64));
    }
    println!("A.L. beta  R.I. beta  mean normalised regret ({seeds} seeds, 10 queries)");
    for (s, i, r) in &table {
        println!("{s:>9}  {i:>9}  {r:.4}");
    }
    assert!(
        table[0].2 < table[3].2,
        "fitted {} vs default {}",
        table[0].2,
        table[3].2
    );
}

// ---------------------------------------------------------------------------
// Active calibration (§9b)
// ---------------------------------------------------------------------------

/// |ln(beta_hat / beta*)| after 10 calibration comparisons, chosen actively
/// (largest information about beta) or at random among the same pairs.
fn calibration_error(seed: u64, active_choice: bool) -> f64 {
    let world = paper_world();
    let mut rng = SplitMix64::new(seed);
    let theta = random_unit(&mut rng);
    let beta_star = (0.3f64.ln() + uniform64(&mut rng) * (30f64.ln() - 0.3f64.ln())).exp() as f32;
    // Candidate pairs: trajectories of varied quality under the calibration reward.
    let k = 20;
    let mut pool = vec![Trajectory::at(0); k];
    let mut store = DemoStore::new(&world, 1, k);
    {
        let mut b = blocks(1);
        let belief = Belief::rewards(&[theta], &[0.0], &mut b).unwrap();
        generate_trajectories(
            &world,
            &belief,
            0.5,
            None,
            &mut store.scratch(),
            &mut rng,
            &mut pool,
        )
        .unwrap();
    }
    let mut pairs = vec![[0u16; 2]; k * (k - 1) / 2];
    all_pairs(k, &mut pairs);
    let mut grid = vec![0.0; 61];
    beta_grid(&mut grid).unwrap();
    let mut logp = vec![0.0; 61];
    beta_log_prior(&grid, 2.0, &mut logp).unwrap();
    let mut ws = Box::new(plan::workspace());
    let mut gb = blocks(61);
    let g = world.goal_reward();
    for _ in 0..10 {
        let j = if active_choice {
            let belief = Belief::betas(theta, &grid, &logp, &mut gb).unwrap();
            let offers = [Offer::new(Candidates::Comparisons {
                pool: &pool,
                pairs: &pairs,
            })];
            select(&world, &belief, &UNIT_BETAS, &offers, None, &mut rng)
                .unwrap()
                .index
        } else {
            (rng.next_u32() as usize) % pairs.len()
        };
        let (a, b) = (&pool[pairs[j][0] as usize], &pool[pairs[j][1] as usize]);
        let (ra, rb) = (
            world.features(a, 1.0).ret(theta, g),
            world.features(b, 1.0).ret(theta, g),
        );
        let preferred = sample::comparison(beta_star, ra, rb, &mut rng).unwrap();
        beta_grid_update(
            &world,
            theta,
            &grid,
            &mut logp,
            &Observation::Comparison { a, b, preferred },
            &mut ws[..],
        )
        .unwrap();
    }
    let median = beta_grid_quantile(&grid, &logp, 0.5).unwrap();
    (f64::from(median) / f64::from(beta_star)).ln().abs()
}

#[test]
fn active_calibration_gives_a_smaller_median_beta_error_than_random_pairs() {
    let seeds = 60u64;
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let act = median((0..seeds).map(|s| calibration_error(s, true)).collect());
    let rnd = median((0..seeds).map(|s| calibration_error(s, false)).collect());
    println!("median |ln(beta_hat / beta*)| over {seeds} seeds: active {act:.3}, random {rnd:.3}");
    assert!(act < rnd, "active {act} vs random {rnd}");
}

#[test]
fn beta_grid_quantiles_follow_the_cell_rule_of_section_7b() {
    // A posterior with all its mass on one grid point: the median is that
    // point, the 5 % and 95 % quantiles sit 0.45 cells to either side.
    let mut grid = vec![0.0; 61];
    beta_grid(&mut grid).unwrap();
    assert!((grid[0] - 1e-3).abs() < 1e-9 && (grid[60] - 1e3).abs() < 1e-2);
    assert!((grid[30] - 1.0).abs() < 1e-6);
    let mut logp = vec![f32::NEG_INFINITY; 61];
    logp[40] = 0.0;
    let step = (grid[41] / grid[40]).ln();
    let q50 = beta_grid_quantile(&grid, &logp, 0.5).unwrap();
    assert!((q50 / grid[40] - 1.0).abs() < 1e-5);
    let q05 = beta_grid_quantile(&grid, &logp, 0.05).unwrap();
    assert!(((q05 / grid[40]).ln() + 0.45 * step).abs() < 1e-4);
    // The prior is symmetric in ln beta around 0: its median is beta = 1.
    beta_log_prior(&grid, 2.0, &mut logp).unwrap();
    assert!((beta_grid_quantile(&grid, &logp, 0.5).unwrap() - 1.0).abs() < 1e-4);
}

// ---------------------------------------------------------------------------
// Review findings (each test fails on the code before its fix)
// ---------------------------------------------------------------------------

/// At beta near 0 the EIG is as small as the f32 rounding of the weights'
/// sum (a few 1e-7): the estimator must normalise by that sum, or it is
/// biased by it (-1.3e-7 here before it did). 200 000 samples give a standard
/// error of a few 1e-9; what remains is f32 rounding of the exponentials
/// (about 1e-7 relative, so a few 1e-8 on a sum near 1), allowed for.
#[test]
fn demonstration_eig_at_low_beta_is_unbiased_against_enumeration() {
    let world = World::new(&WorldConfig {
        width: 3,
        height: 2,
        colours: &[0, 1, 2, 3, 1, 0],
        goal: 5,
        eps: 0.1,
        horizon: 1,
        goal_reward: 0.0,
    })
    .unwrap();
    let n = 21;
    let thetas = hypotheses(n);
    let mut rng = SplitMix64::new(5);
    let logw = random_logw(n, &mut rng);
    let w = normalised_weights(&logw);
    let m = 200_000;
    let mut store = DemoStore::new(&world, 1, m);
    let mut storage = blocks(n);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    for beta in [0.01f32, 0.03] {
        let mut scratch = store.scratch();
        eig_demonstrations(&world, &belief, beta, &[0], m, &mut scratch, &mut rng).unwrap();
        let r = scratch.results[0];
        let exact = exact_demo_eig(&world, &thetas, &w, f64::from(beta), 0);
        let gap = f64::from(r.eig) - exact;
        println!(
            "beta {beta}: {} +- {} vs exact {exact:.4e}",
            r.eig, r.std_error
        );
        assert!(
            gap.abs() < 4.0 * f64::from(r.std_error) + 5e-8,
            "beta {beta}: {gap:e} off, standard error {}",
            r.std_error
        );
    }
}

/// `starts * m` that overflows is an error, not a panic (debug) or an empty
/// estimate (release).
#[test]
fn demonstration_eig_rejects_an_overflowing_sample_count() {
    let world = paper_world();
    let thetas = hypotheses(8);
    let mut storage = blocks(8);
    let belief = Belief::rewards(&thetas, &uniform_logw(8), &mut storage).unwrap();
    let mut store = DemoStore::new(&world, 2, 1);
    let mut rng = SplitMix64::new(1);
    let got = eig_demonstrations(
        &world,
        &belief,
        1.0,
        &[0, 1],
        1 << (usize::BITS - 1),
        &mut store.scratch(),
        &mut rng,
    );
    assert_eq!(
        got,
        Err(Error::Parameter {
            what: "starts.len() * samples overflows"
        })
    );
}

/// A descending grid is refused (it used to reach `f64::clamp` with its
/// bounds in the wrong order, a panic).
#[test]
fn beta_grid_quantile_refuses_a_descending_grid() {
    let half = 0.5f32.ln();
    assert_eq!(
        beta_grid_quantile(&[10.0, 1.0], &[half, half], 0.5),
        Err(Error::Parameter {
            what: "the grid must be ascending, finite and > 0"
        })
    );
    // The same grid ascending: the median is the cell edge between them.
    let q = beta_grid_quantile(&[1.0, 10.0], &[half, half], 0.5).unwrap();
    assert!((q - 10f32.sqrt()).abs() < 1e-5, "{q}");
}

/// Log-probabilities that are not normalised give the quantiles of the
/// normalised ones (800 nats down, every exp(logp) used to underflow to 0
/// and every quantile came out as the largest beta); NaN or no finite
/// maximum is an error.
#[test]
fn beta_grid_quantile_takes_unnormalised_log_probabilities() {
    let mut grid = vec![0.0; 61];
    beta_grid(&mut grid).unwrap();
    let mut logp = vec![0.0; 61];
    beta_log_prior(&grid, 2.0, &mut logp).unwrap();
    let low: Vec<f32> = logp.iter().map(|l| l - 800.0).collect();
    for q in [0.05f32, 0.5, 0.95] {
        let a = beta_grid_quantile(&grid, &logp, q).unwrap();
        let b = beta_grid_quantile(&grid, &low, q).unwrap();
        assert!((a / b - 1.0).abs() < 1e-4, "q {q}: {a} vs {b}");
    }
    let mut bad = logp.clone();
    bad[3] = f32::NAN;
    assert_eq!(beta_grid_quantile(&grid, &bad, 0.5), Err(Error::NotFinite));
    let none = vec![f32::NEG_INFINITY; 61];
    assert_eq!(beta_grid_quantile(&grid, &none, 0.5), Err(Error::NotFinite));
}

/// An observation whose scaled return overflows at some grid points is
/// refused before any point is changed, for comparisons and demonstrations
/// alike (a comparison used to change the points below the failing one; a
/// demonstration was not checked and left NaN).
#[test]
fn beta_grid_update_refuses_an_overflowing_scale_and_changes_nothing() {
    let world = paper_world();
    let mut grid = vec![0.0; 61];
    beta_grid(&mut grid).unwrap();
    let mut logp = vec![0.0; 61];
    beta_log_prior(&grid, 2.0, &mut logp).unwrap();
    let before = logp.clone();
    let pool = some_trajectories(&world, 2, 4);
    let mut ws = Box::new(plan::workspace());
    let comparison = Observation::Comparison {
        a: &pool[0],
        b: &pool[1],
        preferred: Preference::B,
    };
    let demo = [pool[0]];
    for (theta, obs) in [
        (Vec4::new(1e28, 0.0, 0.0, 0.0), comparison),
        (
            Vec4::new(1e36, -1e36, 0.0, 0.0),
            Observation::Demonstrations(&demo),
        ),
    ] {
        let got = beta_grid_update(&world, theta, &grid, &mut logp, &obs, &mut ws[..]);
        assert_eq!(got, Err(Error::NotFinite));
        assert_eq!(logp, before);
    }
}

/// A round that fails (here the person's answer) leaves the learner's
/// generator as it was: the retry asks what a run without the failure asks.
#[test]
fn a_failed_round_does_not_advance_the_learners_generator() {
    let world = paper_world();
    let thetas = hypotheses(64);
    let starts: Vec<u16> = (0..20).collect();
    let offers = [Offer::new(Candidates::Demonstrations {
        starts: &starts,
        samples: 4,
    })];
    let mut store = DemoStore::new(&world, starts.len(), 4);
    let mut blocks_store = blocks(64);
    let answer = |q: &Query<'_>| -> Answer {
        let Query::Demonstration { start } = *q else {
            panic!("a demonstration was offered")
        };
        Answer::Demonstration(Trajectory::at(start as u16))
    };
    let mut run = |fail_first: bool| {
        let mut logw = vec![0.0; 64];
        let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
        let mut learner = ActiveLearner::new(1, [1.0; 4], [1.0; 4], 42).unwrap();
        let mut scratch = RoundScratch {
            blocks: &mut blocks_store,
            demo: store.scratch(),
        };
        if fail_first {
            let mut refuse =
                |_: &World, _: &Query<'_>| -> Result<Answer, Error> { Err(Error::NoCandidates) };
            let got = learner.round(&world, &mut post, &offers, &mut scratch, &mut refuse);
            assert_eq!(got, Err(Error::NoCandidates));
        }
        let mut ok = |_: &World, q: &Query<'_>| -> Result<Answer, Error> { Ok(answer(q)) };
        let round = learner
            .round(&world, &mut post, &offers, &mut scratch, &mut ok)
            .unwrap()
            .unwrap();
        (round.selection.index, round.selection.eig)
    };
    assert_eq!(run(true), run(false));
}

/// The estimator's storage size saturates for absurd requests instead of
/// wrapping (it returned the lanes' 115 200 bytes for 2^61 starts).
#[test]
fn demonstration_scratch_bytes_saturate() {
    let world = paper_world();
    assert_eq!(
        betafit::active::demo_scratch_bytes(&world, 1 << 61, 8),
        usize::MAX
    );
    // Lanes (3 S + T S + 4 S + 4 S of 32 B), 800 samples, 800 x T steps of
    // u16, 100 results of 8 B.
    let parts = (3 + 25 + 4 + 4) * 100 * 32
        + 800 * std::mem::size_of::<DemoSample>()
        + 800 * 25 * 2
        + 100 * 8;
    assert_eq!(betafit::active::demo_scratch_bytes(&world, 100, 8), parts);
}

/// A zero cost and a zero sample count are refused with an error that names
/// the parameter (both were a bare "parameter out of range").
#[test]
fn a_zero_cost_or_zero_samples_names_the_parameter() {
    let world = paper_world();
    let thetas = hypotheses(8);
    let logw = uniform_logw(8);
    let mut storage = blocks(8);
    let belief = Belief::rewards(&thetas, &logw, &mut storage).unwrap();
    let pool = some_trajectories(&world, 2, 3);
    let zero_cost = [Offer {
        candidates: Candidates::EStops { trajs: &pool },
        cost: 0.0,
    }];
    let got = select(
        &world,
        &belief,
        &[1.0; 4],
        &zero_cost,
        None,
        &mut SplitMix64::new(1),
    );
    assert_eq!(
        got.err(),
        Some(Error::Parameter {
            what: "cost must be finite and > 0"
        })
    );
    let zero_samples = [Offer::new(Candidates::Demonstrations {
        starts: &[0, 1],
        samples: 0,
    })];
    let mut store = DemoStore::new(&world, 2, 1);
    let got = select(
        &world,
        &belief,
        &[1.0; 4],
        &zero_samples,
        Some(&mut store.scratch()),
        &mut SplitMix64::new(1),
    );
    assert_eq!(
        got.err(),
        Some(Error::Parameter {
            what: "samples must be at least 1"
        })
    );
    let mut rng = SplitMix64::new(1);
    let got = eig_demonstrations(
        &world,
        &belief,
        1.0,
        &[0],
        0,
        &mut store.scratch(),
        &mut rng,
    );
    assert_eq!(
        got,
        Err(Error::Parameter {
            what: "samples must be at least 1"
        })
    );
    // The messages say it too.
    let msg = Error::Parameter {
        what: "samples must be at least 1",
    }
    .to_string();
    assert_eq!(msg, "samples must be at least 1");
    let msg = Error::BufferTooSmall {
        buffer: "ws",
        needed: 300,
        got: 299,
    }
    .to_string();
    assert_eq!(msg, "buffer `ws` holds 299 elements, 300 are needed");
}
