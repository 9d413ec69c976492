//! A simulated study, end to end, on the paper's configuration (MODEL.md §11).
//!
//! `cargo run --release --example quickstart [-- --seed N] [--seeds M]`
//!
//! Part 1 is the study below; part 2 is the study of `examples_c/quickstart.c`,
//! line for line (examples/shared/c_study.rs); part 3, the paper's point, fits
//! each type's beta from calibration answers of a person whose betas are far
//! from 1 (0.1 / 10 / 1 for demonstrations / comparisons / e-stops), then
//! infers the reward from the same answers with the fitted betas and with the
//! default beta = 1, for seeds N to N + M - 1 (default M = 50, about 8 s), and
//! prints the mean regret and reward MSE of each with standard errors and
//! what the difference means (examples/shared/calibration_study.rs).
//!
//! A hidden reward is drawn; a Boltzmann-rational person (beta = 1 for every
//! feedback type) gives 5 demonstrations, then 5 comparisons, then 5 e-stops.
//! After each type the posterior's entropy, its mean beside the true reward,
//! and the normalised regret of the mean are printed. Everything follows from
//! the seed through one SplitMix64 stream, and numbers are printed with six
//! decimals, so that a port (for example to C, through the C API) can compare
//! its output line by line.

#[path = "shared/c_study.rs"]
mod c_study;
#[path = "shared/calibration_study.rs"]
mod calibration_study;

use betafit::metrics::regret;
use betafit::plan::{self, Agent};
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rand_core::RngCore;
use betafit::rng::{uniform64, SplitMix64};
use betafit::world::random_colours;
use betafit::{sample, Observation, Preference, Trajectory, Vec4, World};

const N: usize = 1000;
const BETA: f32 = 1.0;

/// The value after `flag` on the command line, or `default`.
fn arg(flag: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    match args.iter().position(|a| a == flag) {
        Some(i) => match args.get(i + 1).and_then(|s| s.parse().ok()) {
            Some(v) => v,
            None => {
                eprintln!("usage: quickstart [--seed N] [--seeds M]  (N >= 0, M >= 1 integers)");
                std::process::exit(2);
            }
        },
        None => default,
    }
}

fn v4(v: Vec4) -> String {
    format!("({:9.6}, {:9.6}, {:9.6}, {:9.6})", v.x, v.y, v.z, v.w)
}

/// A uniformly random unit vector: rejection sampling in the cube [-1, 1]^4.
fn random_unit(rng: &mut SplitMix64) -> Vec4 {
    loop {
        let mut v = [0.0f32; 4];
        for x in &mut v {
            *x = (2.0 * uniform64(rng) - 1.0) as f32;
        }
        let v = Vec4::from_array(v);
        let n = v.length();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

/// A uniformly random cell other than the goal.
fn random_start(world: &World, rng: &mut SplitMix64) -> usize {
    let s = (rng.next_u64() % (world.cells() as u64 - 1)) as usize;
    if s >= world.goal() {
        s + 1
    } else {
        s
    }
}

fn report(
    label: &str,
    world: &World,
    post: &Posterior<'_>,
    truth: Vec4,
    ws: &mut [betafit::Lanes],
) {
    let s = post.summary();
    let r = regret(world, truth, s.mean, 0, ws).expect("valid world and rewards");
    println!("{label}");
    println!("  entropy        {:.6}", s.entropy);
    println!("  posterior mean {}", v4(s.mean));
    println!("  true reward    {}", v4(truth));
    println!("  regret         {:.6}", r.normalised);
}

fn describe(t: &Trajectory) -> String {
    format!(
        "start {:2}, {:2} steps, end {:2}",
        t.start(),
        t.len(),
        t.states()[t.len()]
    )
}

fn main() {
    let seed = arg("--seed", 1);
    let seeds = arg("--seeds", 50).max(1);
    let mut rng = SplitMix64::new(seed);
    let mut colours = [0u8; 100];
    random_colours(seed, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; N];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; N];
    let mut post = Posterior::uniform(&thetas, &mut logw).expect("N hypotheses");
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let truth = random_unit(&mut rng);
    let person = Agent::new(truth, BETA);

    println!("betafit quickstart: seed {seed}, paper world 10 x 10, T = 25, N = {N}, beta = {BETA:.6} for every type");
    report("prior", &world, &post, truth, &mut ws[..]);

    // Demonstrations: the person's soft-optimal policy through the noisy dynamics.
    for k in 0..5 {
        let start = random_start(&world, &mut rng);
        let demo = sample::demonstration(&world, &person, start, &mut ws[..], &mut table, &mut rng)
            .expect("valid start");
        post.update(
            &world,
            BETA,
            &Observation::Demonstrations(&[demo]),
            &mut ws[..],
        )
        .expect("a sampled demonstration is valid");
        println!("demonstration {k}: {}", describe(&demo));
    }
    report("after 5 demonstrations", &world, &post, truth, &mut ws[..]);

    // Comparisons of two robot trajectories, each from the soft policy of a
    // random hypothesis; the person prefers by the Boltzmann model of §5.
    for k in 0..5 {
        let mut robot = || {
            let i = (rng.next_u64() % N as u64) as usize;
            let start = random_start(&world, &mut rng);
            sample::demonstration(
                &world,
                &Agent::new(thetas[i], BETA),
                start,
                &mut ws[..],
                &mut table,
                &mut rng,
            )
            .expect("valid start")
        };
        let (a, b) = (robot(), robot());
        let ret = |t: &Trajectory| world.features(t, 1.0).ret(truth, world.goal_reward());
        let preferred =
            sample::comparison(BETA, ret(&a), ret(&b), &mut rng).expect("finite returns");
        post.update(
            &world,
            BETA,
            &Observation::Comparison {
                a: &a,
                b: &b,
                preferred,
            },
            &mut ws[..],
        )
        .expect("sampled trajectories are valid");
        let which = if preferred == Preference::A { "A" } else { "B" };
        println!(
            "comparison {k}: A {} (return {:.6}) vs B {} (return {:.6}): prefers {which}",
            describe(&a),
            ret(&a),
            describe(&b),
            ret(&b)
        );
    }
    report("after 5 comparisons", &world, &post, truth, &mut ws[..]);

    // E-stops of robot trajectories likewise; the person stops at time t with
    // probability proportional to exp(beta * return of the first t steps).
    for k in 0..5 {
        let i = (rng.next_u64() % N as u64) as usize;
        let start = random_start(&world, &mut rng);
        let traj = sample::demonstration(
            &world,
            &Agent::new(thetas[i], BETA),
            start,
            &mut ws[..],
            &mut table,
            &mut rng,
        )
        .expect("valid start");
        let stop =
            sample::estop(&world, &traj, truth, BETA, 1.0, &mut rng).expect("valid trajectory");
        post.update(
            &world,
            BETA,
            &Observation::EStop { traj: &traj, stop },
            &mut ws[..],
        )
        .expect("valid stop time");
        println!("e-stop {k}: {}, stopped after {stop}", describe(&traj));
    }
    report("after 5 e-stops", &world, &post, truth, &mut ws[..]);

    // Part 2: the study of examples_c/quickstart.c through the Rust API; the
    // C program (and examples_c/betafit.py) print these lines for the same seed.
    println!();
    println!("part 2: the study of examples_c/quickstart.c (run it with the same seed to compare)");
    print!("{}", c_study::quickstart_through_rust(seed));

    // Part 3 (MODEL.md §7, the paper's point): fit each type's beta from
    // calibration answers of a person with beta_demo = 0.1, beta_comp = 10,
    // beta_estop = 1, then infer from the same answers with the fitted betas
    // and with the default beta = 1; one seed in detail, then many.
    println!();
    println!(
        "part 3: does fitting beta matter? A person with beta 0.1 / 10 / 1 for demonstrations / \
         comparisons / e-stops"
    );
    println!(
        "answers 4 calibration rewards x 5 queries per type, then 5 queries of each type about \
         their own reward."
    );
    let outcomes: Vec<_> = (seed..seed.saturating_add(seeds))
        .map(|s| calibration_study::calibration_study(s, &thetas, s == seed))
        .collect();
    println!("one seed is noise; the posterior mean's regret and error over many:");
    print!("{}", calibration_study::summary(seed, &outcomes));
}
