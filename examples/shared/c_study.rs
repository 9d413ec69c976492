//! The study of `examples_c/quickstart.c`, written with the Rust API and
//! printing the same lines: `examples/quickstart.rs` prints it, and
//! `tests/c_programs.rs` compares the C program's output with it.

use betafit::feedback::Observation;
use betafit::plan::{self, Agent};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rng::SplitMix64;
use betafit::world::random_colours;
use betafit::{metrics, sample, Preference, Trajectory, Vec4, World};

struct Scratch {
    ws: Box<plan::Workspace>,
    table: Vec<f32>,
}

fn demonstrate(world: &World, agent: &Agent, s: &mut Scratch, rng: &mut SplitMix64) -> Trajectory {
    sample::demonstration(world, agent, 0, &mut s.ws[..], &mut s.table, rng).unwrap()
}

/// The C quickstart's study for `seed`, as the text it prints.
pub fn quickstart_through_rust(seed: u64) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let mut colours = [0u8; 100];
    random_colours(seed, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut s = Scratch {
        ws: Box::new(plan::workspace()),
        table: vec![0.0; plan::value_table_len(&world)],
    };
    let truth = Vec4::new(0.5, -0.5, 0.5, -0.5);
    let (b_demo, b_comp, b_estop) = (0.1, 10.0, 1.0);
    let mut person = SplitMix64::new(seed);
    let mut candidates = Vec::new();
    for r in 0..4 {
        let mut w = [0.0f32; 4];
        w[r] = 1.0;
        let robot = Agent::new(Vec4::from_array(w), 1.0);
        let mut rng = SplitMix64::new(seed + 1 + r as u64);
        candidates.push(demonstrate(&world, &robot, &mut s, &mut rng));
        candidates.push(demonstrate(&world, &robot, &mut s, &mut rng));
    }
    let learner_beta = 1.0;
    let report = |post: &Posterior<'_>, step: usize, what: &str, out: &mut String| {
        let sm = post.summary();
        writeln!(
            out,
            "obs {step} {what} entropy {:.6} map {}",
            sm.entropy, sm.map
        )
        .unwrap();
    };
    let demo = demonstrate(&world, &Agent::new(truth, b_demo), &mut s, &mut person);
    post.update(
        &world,
        learner_beta,
        &Observation::Demonstrations(&[demo]),
        &mut s.ws[..],
    )
    .unwrap();
    writeln!(out, "demonstration length {}", demo.len()).unwrap();
    report(&post, 0, "demonstration", &mut out);
    let mut step = 1;
    for k in 0..4 {
        let (a, b) = (&candidates[2 * k], &candidates[2 * k + 1]);
        let ra = world.features(a, 1.0).ret(truth, world.goal_reward());
        let rb = world.features(b, 1.0).ret(truth, world.goal_reward());
        let preferred = sample::comparison(b_comp, ra, rb, &mut person).unwrap();
        post.update(
            &world,
            learner_beta,
            &Observation::Comparison { a, b, preferred },
            &mut s.ws[..],
        )
        .unwrap();
        let p = if preferred == Preference::A { "A" } else { "B" };
        writeln!(out, "comparison {k} preferred {p}").unwrap();
        report(&post, step, "comparison", &mut out);
        step += 1;
    }
    for (k, t) in candidates.iter().take(4).enumerate() {
        let stop = sample::estop(&world, t, truth, b_estop, 1.0, &mut person).unwrap();
        post.update(
            &world,
            learner_beta,
            &Observation::EStop { traj: t, stop },
            &mut s.ws[..],
        )
        .unwrap();
        writeln!(out, "estop {k} stop {stop} of {}", t.len()).unwrap();
        report(&post, step, "estop", &mut out);
        step += 1;
    }
    let sm = post.summary();
    let r = metrics::regret(&world, truth, sm.mean, 0, &mut s.ws[..]).unwrap();
    let m = sm.mean.to_array();
    let t = thetas[sm.map].to_array();
    writeln!(out, "mean {:.6} {:.6} {:.6} {:.6}", m[0], m[1], m[2], m[3]).unwrap();
    writeln!(
        out,
        "map {} theta {:.6} {:.6} {:.6} {:.6}",
        sm.map, t[0], t[1], t[2], t[3]
    )
    .unwrap();
    writeln!(out, "entropy {:.6}", sm.entropy).unwrap();
    let mse = metrics::reward_mse(truth, sm.mean);
    writeln!(out, "regret {:.6} mse {:.6}", r.normalised, mse).unwrap();
    out
}
