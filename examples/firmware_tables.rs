//! Generates `examples_c/firmware/study_data.c`: the constant tables of the
//! firmware study (examples_c/firmware/), computed on the host so that they
//! live in the microcontroller's flash instead of its RAM.
//!
//! - the 1000 super-Fibonacci hypotheses (16 KB of flash, MODEL.md §6);
//! - the paper's world (colour map from a seed, §11);
//! - the stored answers of a simulated person for calibration (§7): for 4
//!   calibration rewards, 5 demonstrations and 5 comparisons each, sampled
//!   with the person's true `beta*` per type;
//! - the robot trajectories offered as queries in the active rounds
//!   (comparisons of pairs of them, e-stops on each);
//! - the person's true reward and rationality, which the firmware uses to
//!   answer the rounds' queries.
//!
//! `cargo run --release --example firmware_tables > examples_c/firmware/study_data.c`
//! rewrites the file; `tests/firmware.rs` fails when the committed file differs.

use betafit::plan::{self, Agent};
use betafit::posterior::super_fibonacci;
use betafit::rng::{uniform, SplitMix64};
use betafit::world::random_colours;
use betafit::{sample, Preference, Trajectory, Vec4, World};
use std::fmt::Write;

/// Seed of the colour map (the same as `examples/bench.rs`).
const COLOUR_SEED: u64 = 1;
/// Seed of everything the simulated person and the query pool draw.
const STUDY_SEED: u64 = 2024;
/// Number of hypotheses (the paper's N).
const N: usize = 1000;
/// Calibration rewards and observations per reward and type (§11).
const CAL_REWARDS: usize = 4;
const CAL_PER: usize = 5;
/// Robot trajectories offered in the rounds.
const POOL: usize = 12;
/// The person's true rationality per type (demonstration, comparison).
const BETA_DEMO: f32 = 2.0;
const BETA_COMP: f32 = 1.0;
/// Seed of the simulated person that answers the rounds on the device.
const PERSON_SEED: u64 = 7;

fn f32_c(x: f32) -> String {
    let s = format!("{x:?}");
    format!("{s}f")
}

fn vec4_c(v: Vec4) -> String {
    format!(
        "{{{}, {}, {}, {}}}",
        f32_c(v.x),
        f32_c(v.y),
        f32_c(v.z),
        f32_c(v.w)
    )
}

fn traj_c(t: &Trajectory) -> String {
    let cells: Vec<String> = t.states().iter().map(|c| c.to_string()).collect();
    let actions: Vec<String> = t.actions().iter().map(|a| a.to_string()).collect();
    format!(
        "{{{}, {{{}}}, {{{}}}}}",
        t.len(),
        cells.join(", "),
        if actions.is_empty() {
            "0".to_string()
        } else {
            actions.join(", ")
        }
    )
}

/// A random unit vector (normalised Gaussian-free: uniform cube, rejected).
fn random_unit(rng: &mut SplitMix64) -> Vec4 {
    loop {
        let v = Vec4::new(
            2.0 * uniform(rng) - 1.0,
            2.0 * uniform(rng) - 1.0,
            2.0 * uniform(rng) - 1.0,
            2.0 * uniform(rng) - 1.0,
        );
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    }
}

fn main() {
    print!("{}", render());
}

/// The study's data, before rendering (tests recompute results from it).
pub struct Tables {
    /// The colour map of the paper's world.
    pub colours: [u8; 100],
    /// The hypothesis space.
    pub thetas: Vec<Vec4>,
    /// The person's true reward.
    pub theta_star: Vec4,
    /// One demonstration of the true reward from cell 0.
    pub demo_star: Trajectory,
    /// Robot trajectories offered in the rounds.
    pub pool: Vec<Trajectory>,
    /// Calibration rewards.
    pub cal_theta: Vec<Vec4>,
    /// `CAL_PER` demonstrations per calibration reward, reward-major.
    pub cal_demos: Vec<Trajectory>,
    /// `CAL_PER` comparisons `(pool a, pool b, preferred)` per reward.
    pub cal_cmp: Vec<(usize, usize, Preference)>,
}

/// The true rationality of the simulated person (demonstration, comparison).
pub const BETA_STAR: (f32, f32) = (BETA_DEMO, BETA_COMP);

/// Draw the study's data from its seeds.
pub fn tables() -> Tables {
    let mut colours = [0u8; 100];
    random_colours(COLOUR_SEED, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; N];
    super_fibonacci(&mut thetas);
    let mut rng = SplitMix64::new(STUDY_SEED);
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&world)];

    let theta_star = random_unit(&mut rng);
    // One demonstration by the person of their own reward, from the start cell.
    let demo_star = {
        let agent = Agent::new(theta_star, BETA_DEMO);
        sample::demonstration(&world, &agent, 0, &mut ws[..], &mut table, &mut rng)
            .expect("valid agent")
    };

    // Robot trajectories: soft-optimal demonstrations of random rewards from
    // the start cell, so that they differ in the colours they visit.
    let mut pool = Vec::new();
    while pool.len() < POOL {
        let agent = Agent::new(random_unit(&mut rng), 2.0);
        let t = sample::demonstration(&world, &agent, 0, &mut ws[..], &mut table, &mut rng)
            .expect("valid agent");
        if t.len() >= 4 && !pool.contains(&t) {
            pool.push(t);
        }
    }

    let mut cal_theta = Vec::new();
    let mut cal_demos = Vec::new();
    let mut cal_cmp = Vec::new();
    for _ in 0..CAL_REWARDS {
        let th = random_unit(&mut rng);
        cal_theta.push(th);
        let agent = Agent::new(th, BETA_DEMO);
        plan::soft_value_table(&world, &agent, &mut ws[..], &mut table).expect("valid agent");
        for _ in 0..CAL_PER {
            let start = (rng.next_u32_helper() % 99) as usize;
            cal_demos.push(sample::demonstration_from_table(
                &world, &agent, &table, start, &mut rng,
            ));
        }
        for _ in 0..CAL_PER {
            let i = (rng.next_u32_helper() as usize) % POOL;
            let mut j = (rng.next_u32_helper() as usize) % (POOL - 1);
            if j >= i {
                j += 1;
            }
            let ra = world.features(&pool[i], 1.0).ret(th, world.goal_reward());
            let rb = world.features(&pool[j], 1.0).ret(th, world.goal_reward());
            let pref = sample::comparison(BETA_COMP, ra, rb, &mut rng).expect("finite");
            cal_cmp.push((i, j, pref));
        }
    }

    Tables {
        colours,
        thetas,
        theta_star,
        demo_star,
        pool,
        cal_theta,
        cal_demos,
        cal_cmp,
    }
}

/// The text of `study_data.c`.
pub fn render() -> String {
    let Tables {
        colours,
        thetas,
        theta_star,
        demo_star,
        pool,
        cal_theta,
        cal_demos,
        cal_cmp,
    } = tables();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "/* Generated by `cargo run --release --example firmware_tables`; do not edit.\n * Tables of the firmware study, kept in flash (see study_data.h). */\n#include \"study_data.h\"\n"
    );
    let cs: Vec<String> = colours.iter().map(|c| c.to_string()).collect();
    let _ = writeln!(
        s,
        "const uint8_t fw_colours[FW_CELLS] = {{{}}};\n",
        cs.join(", ")
    );
    let _ = writeln!(s, "const float fw_theta_star[4] = {};", vec4_c(theta_star));
    let _ = writeln!(s, "const float fw_beta_star_demo = {};", f32_c(BETA_DEMO));
    let _ = writeln!(s, "const float fw_beta_star_comp = {};", f32_c(BETA_COMP));
    let _ = writeln!(s, "const uint64_t fw_person_seed = {PERSON_SEED}u;");
    let _ = writeln!(s, "const fw_traj fw_demo_star = {};\n", traj_c(&demo_star));
    let _ = writeln!(s, "const float fw_thetas[FW_N][4] = {{");
    for t in &thetas {
        let _ = writeln!(s, "    {},", vec4_c(*t));
    }
    let _ = writeln!(s, "}};\n");
    let _ = writeln!(s, "const fw_traj fw_pool[FW_POOL] = {{");
    for t in &pool {
        let _ = writeln!(s, "    {},", traj_c(t));
    }
    let _ = writeln!(s, "}};\n");
    let _ = writeln!(s, "const float fw_cal_theta[FW_CAL_REWARDS][4] = {{");
    for t in &cal_theta {
        let _ = writeln!(s, "    {},", vec4_c(*t));
    }
    let _ = writeln!(s, "}};\n");
    let _ = writeln!(
        s,
        "const fw_traj fw_cal_demos[FW_CAL_REWARDS][FW_CAL_PER] = {{"
    );
    for r in 0..CAL_REWARDS {
        let _ = writeln!(s, "    {{");
        for d in &cal_demos[r * CAL_PER..(r + 1) * CAL_PER] {
            let _ = writeln!(s, "        {},", traj_c(d));
        }
        let _ = writeln!(s, "    }},");
    }
    let _ = writeln!(s, "}};\n");
    let _ = writeln!(
        s,
        "const fw_comparison fw_cal_comparisons[FW_CAL_REWARDS][FW_CAL_PER] = {{"
    );
    for r in 0..CAL_REWARDS {
        let items: Vec<String> = cal_cmp[r * CAL_PER..(r + 1) * CAL_PER]
            .iter()
            .map(|&(i, j, p)| format!("{{{i}, {j}, {}}}", u8::from(p == Preference::B)))
            .collect();
        let _ = writeln!(s, "    {{{}}},", items.join(", "));
    }
    let _ = writeln!(s, "}};");
    s
}

/// `next_u32` through the `RngCore` trait without importing it at the call.
trait NextU32 {
    fn next_u32_helper(&mut self) -> u32;
}

impl NextU32 for SplitMix64 {
    fn next_u32_helper(&mut self) -> u32 {
        betafit::rand_core::RngCore::next_u32(self)
    }
}
