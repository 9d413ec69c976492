//! The policy cache (src/policy_cache.rs) against the streaming update it
//! replaces, an f64 transcription of §4, and its refusals.

use betafit::feedback::{add_log_likelihoods, Observation};
use betafit::plan::{self, Agent};
use betafit::policy_cache::{policy_cache_len, PolicyCache};
use betafit::posterior::Posterior;
use betafit::rand_core::RngCore;
use betafit::rng::{uniform, SplitMix64};
use betafit::world::random_colours;
use betafit::{sample, Error, Trajectory, Vec4, World, WorldConfig};

/// Absolute tolerance of a log-probability at `beta` (conformance
/// tolerance_hints.logpi / demo_loglik; relative 1e-4 applies besides).
fn logp_tol(beta: f32) -> f32 {
    if beta <= 10.0 {
        1e-4
    } else if beta <= 100.0 {
        2e-3
    } else {
        1e-2
    }
}

fn close(got: f32, want: f32, beta: f32) -> bool {
    (got - want).abs() <= logp_tol(beta).max(1e-4 * want.abs())
}

/// A random valid world: 2..=9 x 2..=9, random goal, noise and horizon.
fn random_world(rng: &mut SplitMix64) -> World {
    let w = 2 + (uniform(rng) * 8.0) as usize;
    let h = 2 + (uniform(rng) * 8.0) as usize;
    let mut colours = vec![0u8; w * h];
    random_colours(rng.next_u64(), &mut colours);
    World::new(&WorldConfig {
        width: w,
        height: h,
        colours: &colours,
        goal: ((uniform(rng) * (w * h) as f32) as usize).min(w * h - 1),
        eps: 0.3 * uniform(rng),
        horizon: 3 + (uniform(rng) * 20.0) as usize,
        goal_reward: 4.0 * uniform(rng) - 1.0,
    })
    .unwrap()
}

fn random_thetas(rng: &mut SplitMix64, n: usize) -> Vec<Vec4> {
    (0..n)
        .map(|_| {
            let v = Vec4::new(
                uniform(rng) - 0.5,
                uniform(rng) - 0.5,
                uniform(rng) - 0.5,
                uniform(rng) - 0.5,
            );
            v.normalize_or_zero() * (0.2 + 2.0 * uniform(rng))
        })
        .collect()
}

/// Demonstrations of every kind: sampled (some reach the goal before the
/// horizon), a prefix that stops early elsewhere, one starting in the goal.
fn demos(world: &World, rng: &mut SplitMix64, thetas: &[Vec4], beta: f32) -> Vec<Trajectory> {
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(world)];
    let mut out = Vec::new();
    for k in 0..4 {
        let start = ((uniform(rng) * world.cells() as f32) as usize).min(world.cells() - 1);
        let agent = Agent::new(thetas[k % thetas.len()], beta.min(5.0));
        let d = sample::demonstration(world, &agent, start, &mut ws[..], &mut table, rng).unwrap();
        if k == 1 {
            out.push(d.prefix(d.len() / 2));
        }
        out.push(d);
    }
    out.push(Trajectory::at(world.goal() as u16));
    out
}

fn bits(xs: &[f32]) -> Vec<u32> {
    xs.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn cached_update_equals_the_streaming_update_on_random_worlds() {
    let mut rng = SplitMix64::new(2024);
    let mut ws = Box::new(plan::workspace());
    for case in 0..12 {
        let world = random_world(&mut rng);
        // 300 hypotheses span two accumulator chunks and a partial lane block.
        let n = if case % 3 == 0 { 300 } else { 37 };
        let thetas = random_thetas(&mut rng, n);
        // Log-uniform over 0.01 ..= 100, plus both ends.
        let beta = match case {
            0 => 0.01,
            1 => 100.0,
            _ => 10f32.powf(4.0 * uniform(&mut rng) - 2.0),
        };
        let demos = demos(&world, &mut rng, &thetas, beta);
        let mut table = vec![0.0f32; policy_cache_len(&world, n)];
        let cache = PolicyCache::build(&world, &thetas, beta, &mut table, &mut ws[..]).unwrap();

        // Each demonstration's log-likelihood, and all of them at once.
        for one in demos.chunks(1).chain([&demos[..]]) {
            let mut want = vec![0.0f32; n];
            let obs = Observation::Demonstrations(one);
            add_log_likelihoods(&world, &thetas, beta, &obs, &mut ws[..], &mut want).unwrap();
            let mut got = vec![0.0f32; n];
            cache
                .add_log_likelihoods(&world, &thetas, beta, one, &mut got)
                .unwrap();
            for (i, (&g, &w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    close(g, w, beta),
                    "case {case} beta {beta} hypothesis {i}: {g} vs {w}"
                );
            }
        }

        // Posterior level: cached versus streaming, from the same prior.
        let mut lw_stream = vec![0.0f32; n];
        let mut lw_cached = vec![0.0f32; n];
        let mut p_stream = Posterior::uniform(&thetas, &mut lw_stream).unwrap();
        let mut p_cached = Posterior::uniform(&thetas, &mut lw_cached).unwrap();
        for d in demos.chunks(2) {
            let obs = Observation::Demonstrations(d);
            p_stream.update(&world, beta, &obs, &mut ws[..]).unwrap();
            p_cached.update_cached(&world, beta, d, &cache).unwrap();
        }
        let steps: usize = demos.iter().map(Trajectory::len).sum();
        // Normalisation subtracts one shared constant; its error grows with
        // the summed log-likelihoods (at most steps * tol, generously).
        let tol = logp_tol(beta) * (steps as f32 + 1.0);
        for (i, (&g, &w)) in p_cached
            .log_weights()
            .iter()
            .zip(p_stream.log_weights())
            .enumerate()
        {
            assert!(
                (g - w).abs() <= tol.max(1e-4 * w.abs()),
                "case {case} beta {beta} posterior {i}: {g} vs {w}"
            );
        }
    }
}

/// `log pi_t(a | s)` by §4 in f64 for one hypothesis: `[t][s][a]`.
fn reference_log_policy(world: &World, theta: Vec4, beta: f64) -> Vec<Vec<[f64; 4]>> {
    let s_n = world.cells();
    let mut v = vec![0.0f64; s_n];
    let mut out = vec![vec![[0.0; 4]; s_n]; world.horizon()];
    for t in (0..world.horizon()).rev() {
        let mut v_new = vec![0.0; s_n];
        for s in 0..s_n {
            let moves = world.moves(s);
            let mut q = [0.0f64; 4];
            for (a, qa) in q.iter_mut().enumerate() {
                for (b, &n) in moves.iter().enumerate() {
                    let p = f64::from(world.move_prob(a, b));
                    *qa += p * (f64::from(world.landing_reward(theta, s, n)) + v[n]);
                }
            }
            let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = q.iter().map(|&x| (beta * (x - m)).exp()).sum::<f64>().ln();
            v_new[s] = m + lse / beta;
            for (a, &qa) in q.iter().enumerate() {
                out[t][s][a] = beta * (qa - m) - lse;
            }
        }
        v = v_new;
    }
    out
}

#[test]
fn cached_log_policies_match_an_f64_transcription_of_section_4() {
    let mut rng = SplitMix64::new(77);
    let mut ws = Box::new(plan::workspace());
    for beta in [0.05f32, 1.0, 20.0] {
        let world = random_world(&mut rng);
        let thetas = random_thetas(&mut rng, 11);
        let mut table = vec![0.0f32; policy_cache_len(&world, thetas.len())];
        let cache = PolicyCache::build(&world, &thetas, beta, &mut table, &mut ws[..]).unwrap();
        for (i, &theta) in thetas.iter().enumerate() {
            let want = reference_log_policy(&world, theta, f64::from(beta));
            for (t, row) in want.iter().enumerate() {
                for (s, lp) in row.iter().enumerate() {
                    for (a, &w) in lp.iter().enumerate() {
                        let g = cache.log_policy(t, s, a).unwrap()[i];
                        assert!(
                            close(g, w as f32, beta),
                            "beta {beta} theta {i} t {t} s {s} a {a}: {g} vs {w}"
                        );
                    }
                }
            }
        }
        let t_end = world.horizon();
        assert!(cache.log_policy(t_end, 0, 0).is_none());
        assert!(cache.log_policy(0, world.cells(), 0).is_none());
        assert!(cache.log_policy(0, 0, 4).is_none());
    }
}

fn paper_setup() -> (World, Vec<Vec4>, Vec<Trajectory>) {
    let mut colours = [0u8; 100];
    random_colours(9, &mut colours);
    let world = World::paper(&colours);
    let mut rng = SplitMix64::new(5);
    let thetas = random_thetas(&mut rng, 20);
    let demos = demos(&world, &mut rng, &thetas, 1.0);
    (world, thetas, demos)
}

#[test]
fn mismatched_uses_are_refused_and_change_nothing() {
    let (world, thetas, demos) = paper_setup();
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; policy_cache_len(&world, thetas.len())];
    let cache = PolicyCache::build(&world, &thetas, 1.0, &mut table, &mut ws[..]).unwrap();
    let mut logw = vec![0.0f32; thetas.len()];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    post.update_cached(&world, 1.0, &demos[..1], &cache)
        .unwrap();
    let before = bits(post.log_weights());

    // Another beta, another world (one colour changed), another horizon.
    assert_eq!(
        post.update_cached(&world, 1.5, &demos, &cache),
        Err(Error::CacheMismatch)
    );
    let mut colours = [0u8; 100];
    colours.copy_from_slice(world.colours());
    colours[37] = (colours[37] + 1) % 4;
    let other = World::paper(&colours);
    assert_eq!(
        post.update_cached(&other, 1.0, &demos, &cache),
        Err(Error::CacheMismatch)
    );
    let shorter = World::new(&WorldConfig {
        width: 10,
        height: 10,
        colours: world.colours(),
        goal: world.goal(),
        eps: world.eps(),
        horizon: world.horizon() - 1,
        goal_reward: world.goal_reward(),
    })
    .unwrap();
    assert_eq!(
        post.update_cached(&shorter, 1.0, &[], &cache),
        Err(Error::CacheMismatch)
    );
    // An invalid demonstration anywhere in the batch (a jump of two cells).
    let bad = Trajectory::new(&[0, 2], &[3]).unwrap();
    let batch = [demos[0], bad];
    assert!(matches!(
        post.update_cached(&world, 1.0, &batch, &cache),
        Err(Error::ImpossibleTransition { .. })
    ));
    assert_eq!(bits(post.log_weights()), before);

    // Another hypothesis set: one more hypothesis, or one changed.
    let mut more = thetas.clone();
    more.push(Vec4::X);
    let mut lw_more = vec![0.0f32; more.len()];
    let mut p_more = Posterior::uniform(&more, &mut lw_more).unwrap();
    let prior = bits(p_more.log_weights());
    assert_eq!(
        p_more.update_cached(&world, 1.0, &demos, &cache),
        Err(Error::CacheMismatch)
    );
    assert_eq!(bits(p_more.log_weights()), prior);
    let mut changed = thetas.clone();
    changed[3].x += 0.25;
    assert_eq!(
        cache.check_use(&world, &changed, 1.0),
        Err(Error::CacheMismatch)
    );
    // Equal contents in another slice is the same hypothesis set.
    let copy = thetas.clone();
    assert_eq!(cache.check_use(&world, &copy, 1.0), Ok(()));

    // The out-slice form: wrong length, then a mismatch, leave `out` alone.
    let mut out = vec![0.5f32; thetas.len() + 1];
    assert!(matches!(
        cache.add_log_likelihoods(&world, &thetas, 1.0, &demos, &mut out),
        Err(Error::LengthMismatch { .. })
    ));
    let mut out = vec![0.5f32; thetas.len()];
    assert_eq!(
        cache.add_log_likelihoods(&world, &thetas, 2.0, &demos, &mut out),
        Err(Error::CacheMismatch)
    );
    assert!(out.iter().all(|&x| x == 0.5));
}

#[test]
fn short_buffers_and_bad_inputs_are_refused_before_the_table_is_written() {
    let (world, thetas, _) = paper_setup();
    let needed = policy_cache_len(&world, thetas.len());
    assert_eq!(needed, thetas.len() * 25 * 100 * 4);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![7.0f32; needed - 1];
    assert_eq!(
        PolicyCache::build(&world, &thetas, 1.0, &mut table, &mut ws[..]).err(),
        Some(Error::BufferTooSmall {
            buffer: "table",
            needed,
            got: needed - 1
        })
    );
    assert!(table.iter().all(|&x| x == 7.0));
    let mut table = vec![7.0f32; needed];
    let lanes = plan::workspace_len(&world);
    assert_eq!(
        PolicyCache::build(&world, &thetas, 1.0, &mut table, &mut ws[..lanes - 1]).err(),
        Some(Error::BufferTooSmall {
            buffer: "ws",
            needed: lanes,
            got: lanes - 1
        })
    );
    assert_eq!(
        PolicyCache::build(&world, &thetas, f32::NAN, &mut table, &mut ws[..]).err(),
        Some(Error::Beta)
    );
    assert_eq!(
        PolicyCache::build(&world, &[], 1.0, &mut table, &mut ws[..]).err(),
        Some(Error::HypothesisCount { count: 0 })
    );
    let huge = [Vec4::splat(1e30)];
    assert_eq!(
        PolicyCache::build(&world, &huge, 1e3, &mut table, &mut ws[..]).err(),
        Some(Error::NotFinite)
    );
    assert!(table.iter().all(|&x| x == 7.0));
}

#[test]
fn building_twice_gives_identical_bits_and_log_policies_normalise() {
    let (world, thetas, _) = paper_setup();
    let mut ws = Box::new(plan::workspace());
    let len = policy_cache_len(&world, thetas.len());
    let mut a = vec![0.0f32; len];
    let mut b = vec![1.0f32; len + 5]; // a longer buffer: only `len` are used
    let ca = PolicyCache::build(&world, &thetas, 3.0, &mut a, &mut ws[..]).unwrap();
    let cb = PolicyCache::build(&world, &thetas, 3.0, &mut b, &mut ws[..]).unwrap();
    for t in 0..world.horizon() {
        for s in 0..world.cells() {
            let mut total = vec![0.0f64; thetas.len()];
            for act in 0..4 {
                let (x, y) = (
                    ca.log_policy(t, s, act).unwrap(),
                    cb.log_policy(t, s, act).unwrap(),
                );
                assert_eq!(bits(x), bits(y), "t {t} s {s} a {act}");
                for (tot, &lp) in total.iter_mut().zip(x) {
                    *tot += f64::from(lp).exp();
                }
            }
            assert!(total.iter().all(|p| (p - 1.0).abs() < 1e-5), "t {t} s {s}");
        }
    }
    assert!(b[len..].iter().all(|&x| x == 1.0));
    assert_eq!(bits(&a), bits(&b[..len]));
}
