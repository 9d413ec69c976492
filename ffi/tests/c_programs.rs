//! The C and Python programs of `examples_c/`, built and run against a
//! staticlib and cdylib that this test builds itself (`cargo test` does not
//! refresh `target/*/libbetafit_ffi.a`), with their printed values checked against
//! the same studies run through the Rust API. Also: the linked firmware loop
//! needs no allocator, and no panic path is reachable from the C API.

use betafit::feedback::Observation;
use betafit::plan;
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::world::random_colours;
use betafit::{Preference, Trajectory, Vec4, World};
use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

fn target_dir() -> PathBuf {
    root().join("target").join("c-programs")
}

fn have(tool: &str) -> bool {
    Command::new(tool).arg("--version").output().is_ok()
}

/// Build the library (release, own target dir) and the C programs (plain and
/// with sanitizers), once per test binary. `None` when no C toolchain exists.
fn built() -> Option<&'static Path> {
    static BUILT: OnceLock<Option<PathBuf>> = OnceLock::new();
    BUILT
        .get_or_init(|| {
            if !have("cc") || !have("make") {
                eprintln!("SKIPPED: no `cc` or `make` on this machine (apt-get install gcc make)");
                return None;
            }
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let status = Command::new(&cargo)
                .args([
                    "build",
                    "--release",
                    "-p",
                    "betafit-ffi",
                    "--lib",
                    "--target-dir",
                ])
                .arg(target_dir())
                .current_dir(root())
                .status()
                .expect("run cargo build");
            assert!(
                status.success(),
                "cargo build --release -p betafit-ffi --lib failed"
            );
            let libdir = target_dir().join("release");
            for (build, sanitize) in [("plain", "0"), ("sanitized", "1")] {
                let out = Command::new("make")
                    .arg("-C")
                    .arg(root().join("examples_c"))
                    .arg("programs")
                    .arg(format!("LIBDIR={}", libdir.display()))
                    .arg(format!("BUILD={}", target_dir().join(build).display()))
                    .arg(format!("SANITIZE={sanitize}"))
                    .output()
                    .expect("run make");
                assert!(
                    out.status.success(),
                    "make ({build}) failed:\n{}{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            Some(target_dir())
        })
        .as_deref()
}

fn run(program: &Path, args: &[&str]) -> String {
    let out = Command::new(program)
        .args(args)
        .env("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=1")
        .env("UBSAN_OPTIONS", "halt_on_error=1:print_stacktrace=1")
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", program.display()));
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}{}",
        program.display(),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

/// Two outputs agree line by line: the same words, numbers within `tol`.
fn assert_same_output(got: &str, want: &str, tol: f64) {
    let (g, w): (Vec<_>, Vec<_>) = (got.lines().collect(), want.lines().collect());
    assert_eq!(g.len(), w.len(), "line counts differ:\n{got}\n---\n{want}");
    for (lg, lw) in g.iter().zip(&w) {
        let (tg, tw): (Vec<_>, Vec<_>) = (
            lg.split_whitespace().collect(),
            lw.split_whitespace().collect(),
        );
        assert_eq!(tg.len(), tw.len(), "`{lg}` vs `{lw}`");
        for (a, b) in tg.iter().zip(&tw) {
            match (a.parse::<f64>(), b.parse::<f64>()) {
                (Ok(x), Ok(y)) if a.contains('.') => {
                    assert!((x - y).abs() <= tol, "`{lg}` vs `{lw}`")
                }
                _ => assert_eq!(a, b, "`{lg}` vs `{lw}`"),
            }
        }
    }
}

// ---------------------------------------------------------------------------
#[path = "../../examples/shared/c_study.rs"]
mod c_study;
use c_study::quickstart_through_rust;
#[path = "../../examples/shared/active_study.rs"]
mod active_study;
use active_study::active_study_through_rust;

/// The "ok <check>" lines of `header_check` (plain and sanitized), which
/// exits 1 on the first broken promise of the header.
fn header_checks() -> Option<Vec<String>> {
    let dir = built()?;
    let plain = run(&dir.join("plain/header_check"), &[]);
    let sanitized = run(&dir.join("sanitized/header_check"), &[]);
    assert_eq!(plain, sanitized);
    assert!(
        plain
            .lines()
            .all(|l| l.starts_with("ok ") || l.starts_with("version ")),
        "{plain}"
    );
    Some(plain.lines().map(str::to_owned).collect())
}

#[test]
fn version_macros_are_the_package_version_and_bf_version() {
    let Some(checks) = header_checks() else {
        return;
    };
    let want = format!("version {}", env!("CARGO_PKG_VERSION"));
    assert!(checks.contains(&want), "{want}: {checks:#?}");
    for c in [
        "ok bf_version() is BF_VERSION",
        "ok BF_VERSION is BF_VERSION_MAJOR.MINOR.PATCH",
    ] {
        assert!(checks.iter().any(|l| l == c), "{c}: {checks:#?}");
    }
}

#[test]
fn start_cells_are_one_type_and_bf_start_random_is_a_value_of_it() {
    let Some(checks) = header_checks() else {
        return;
    };
    for c in [
        "ok BF_START_RANDOM is a bf_cell beyond every cell",
        "ok generation takes a bf_cell start: BF_START_RANDOM, the last cell, not one past",
    ] {
        assert!(checks.iter().any(|l| l == c), "{c}: {checks:#?}");
    }
}

#[test]
fn float_limit_macros_are_float_literals_that_their_setters_accept_and_keep() {
    let Some(checks) = header_checks() else {
        return;
    };
    for m in [
        "BF_BETA_MIN",
        "BF_BETA_MAX",
        "BF_MAX_MAGNITUDE",
        "BF_BETA_GRID_MIN",
        "BF_BETA_GRID_MAX",
        "BF_BETA_GRID_PRIOR_MEAN",
        "BF_BETA_GRID_PRIOR_SD",
    ] {
        let want = format!("ok {m} stored in a float equals {m}");
        assert!(checks.contains(&want), "{want}: {checks:#?}");
    }
    assert!(checks.iter().any(|c| c.contains("set_beta(BF_BETA_MIN)")));
    assert!(checks.iter().any(|c| c.contains("set_beta(BF_BETA_MAX)")));
    assert!(checks.iter().any(|c| c.contains("default grid")));
}

#[test]
fn quickstart_c_prints_the_posterior_of_the_same_study_through_the_rust_api() {
    let Some(dir) = built() else { return };
    for seed in ["7", "11"] {
        let c = run(&dir.join("sanitized/quickstart"), &[seed]);
        let rust = quickstart_through_rust(seed.parse().unwrap());
        assert_same_output(&c, &rust, 2e-6);
        // The study is informative: the posterior moved far from uniform (ln 1000 = 6.9).
        let entropy: f64 = c
            .lines()
            .find_map(|l| l.strip_prefix("entropy "))
            .unwrap()
            .parse()
            .unwrap();
        assert!(entropy < 6.0, "entropy {entropy}");
    }
}

#[test]
fn active_study_c_asks_and_learns_as_the_same_study_through_the_rust_api() {
    let Some(dir) = built() else { return };
    let mut asked = BTreeSet::new();
    for seed in ["7", "11"] {
        let c = run(&dir.join("sanitized/active_study"), &[seed]);
        let rounds = c.lines().filter(|l| l.starts_with("round "));
        asked.extend(rounds.filter_map(|l| Some(l.split(' ').nth(3)?.to_string())));
        let rust = active_study_through_rust(seed.parse().unwrap());
        assert_same_output(&c, &rust, 2e-6);
        // Six questions, each answered, and the posterior moved (ln 1000 = 6.9).
        assert_eq!(c.lines().filter(|l| l.starts_with("answer:")).count(), 6);
        let entropy: f64 = c
            .lines()
            .filter_map(|l| l.strip_prefix("entropy "))
            .next_back()
            .and_then(|l| l.split(' ').next())
            .unwrap()
            .parse()
            .unwrap();
        assert!(entropy < 5.0, "entropy {entropy}");
    }
    // Every branch of the program was compared: each type was asked.
    let want: BTreeSet<String> = ["demonstration", "comparison", "estop"]
        .map(String::from)
        .into();
    assert_eq!(asked, want);
}

#[test]
fn python_module_prints_the_same_posterior_as_the_c_quickstart() {
    let Some(dir) = built() else { return };
    if !have("python3") {
        eprintln!("SKIPPED: no python3 on this machine");
        return;
    }
    let out = Command::new("python3")
        .arg(root().join("examples_c/betafit.py"))
        .arg("7")
        .env("BETAFIT_LIB", dir.join("release/libbetafit_ffi.so"))
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py = String::from_utf8(out.stdout).unwrap();
    let c = run(&dir.join("plain/quickstart"), &["7"]);
    assert_eq!(py, c, "Python and C quickstarts differ");
}

/// The Python `Person.set_bias` reaches the C person: a biased person's
/// demonstrations from Python are those of the Rust `SimulatedHuman` with the
/// same reward, betas, bias and seed, and a bad bias raises its status.
#[test]
fn python_person_with_a_bias_demonstrates_as_the_simulated_human() {
    use betafit::plan::{Bias, PlanSpec};
    use betafit::rng::SplitMix64;
    use betafit::sim::SimulatedHuman;
    let Some(dir) = built() else { return };
    if !have("python3") {
        eprintln!("SKIPPED: no python3 on this machine");
        return;
    }
    let script = r#"
import sys
sys.path.insert(0, sys.argv[1])
import betafit as bf
w = bf.World(seed=5)
for kind, g, param in ((bf.BIAS_EXTREMAL, 0.8, 0.4), (bf.BIAS_OPTIMISM, 1.0, 2.0)):
    p = bf.Person(w, (0.7, -0.4, 0.2, -0.9), (1.5, 1.0, 1.0, 1.0), 21)
    p.set_bias(g, kind, param)
    for start in (0, 33, 61):
        d = p.demonstrate(start)
        print(" ".join(map(str, d.cells[: d.traj.n_cells])))
try:
    p.set_bias(1.5, bf.BIAS_NONE, 0.0)
except bf.BetafitError as e:
    print("status", e.status)
"#;
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(root().join("examples_c"))
        .env("BETAFIT_LIB", dir.join("release/libbetafit_ffi.so"))
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py = String::from_utf8(out.stdout).unwrap();

    let mut colours = [0u8; 100];
    random_colours(5, &mut colours);
    let world = World::paper(&colours);
    let mut ws = vec![[0.0f32; betafit::LANES]; plan::workspace_len(&world)];
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut want = String::new();
    for (g, bias) in [(0.8, Bias::Extremal(0.4)), (1.0, Bias::Optimism(2.0))] {
        let spec = PlanSpec::new(g, bias).unwrap();
        let theta = Vec4::new(0.7, -0.4, 0.2, -0.9);
        let human = SimulatedHuman::new(theta, [1.5, 1.0, 1.0, 1.0], spec).unwrap();
        let mut rng = SplitMix64::new(21);
        for start in [0, 33, 61] {
            let d = human
                .demonstration(&world, start, &mut ws, &mut table, &mut rng)
                .unwrap();
            let cells: Vec<String> = d.states().iter().map(|c| c.to_string()).collect();
            want += &(cells.join(" ") + "\n");
        }
    }
    want += &format!("status {}\n", betafit_ffi::bf_status::BadDiscount as u32);
    assert_eq!(py, want);
}

#[test]
fn python_selects_the_demonstration_and_generates_the_trajectories_of_the_rust_api() {
    let Some(dir) = built() else { return };
    if !have("python3") {
        eprintln!("SKIPPED: no python3 on this machine");
        return;
    }
    let script = r#"
import sys; sys.path.insert(0, sys.argv[1])
import betafit as bf
learner = bf.Learner(bf.World(seed=7), 1000)
learner.set_beta(bf.FEEDBACK_DEMONSTRATION, 2.0)
i, eig, eigs = learner.select_demonstration([0, 5, 50, 77], samples=4, seed=3)
print(i, eig.hex(), " ".join(e.hex() for e, _ in eigs))
for p in learner.generate(3, 0.7, start=None, seed=2):
    print(" ".join(map(str, p.cells)), "|", " ".join(str(a) for a in p.actions[: len(p)]))
"#;
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(root().join("examples_c"))
        .env("BETAFIT_LIB", dir.join("release/libbetafit_ffi.so"))
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py = String::from_utf8(out.stdout).unwrap();

    // The same through the Rust API: the paper world of seed 7, the uniform
    // posterior over 1000 super-Fibonacci hypotheses.
    use betafit::active::{
        self, Belief, Candidates, DemoEig, DemoSample, DemoScratch, HypBlock, Offer,
    };
    let mut colours = [0u8; 100];
    betafit::world::random_colours(7, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![betafit::Vec4::ZERO; 1000];
    betafit::posterior::super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut blocks = vec![HypBlock::EMPTY; active::blocks_needed(1000)];
    let belief = Belief::rewards(&thetas, &logw, &mut blocks).unwrap();
    let mut lanes = vec![[0.0f32; betafit::LANES]; active::demo_lanes_len(&world)];
    let mut samples = vec![DemoSample::EMPTY; 16];
    let mut steps = vec![0u16; 16 * world.horizon()];
    let mut results = vec![DemoEig::default(); 4];
    let mut ds = DemoScratch {
        lanes: &mut lanes,
        samples: &mut samples,
        steps: &mut steps,
        results: &mut results,
    };
    let starts = [0u16, 5, 50, 77];
    let offers = [Offer::new(Candidates::Demonstrations {
        starts: &starts,
        samples: 4,
    })];
    let betas = [2.0, 1.0, 1.0, 1.0];
    let mut rng = betafit::rng::SplitMix64::new(3);
    let sel = active::select(&world, &belief, &betas, &offers, Some(&mut ds), &mut rng).unwrap();
    let mut want = format!(
        "{} {} {}\n",
        sel.index,
        f64_hex(f64::from(sel.eig)),
        ds.results
            .iter()
            .map(|r| f64_hex(f64::from(r.eig)))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let mut trajs = vec![Trajectory::at(0); 3];
    let mut ds = DemoScratch {
        lanes: &mut lanes,
        samples: &mut samples,
        steps: &mut [],
        results: &mut [],
    };
    let mut rng = betafit::rng::SplitMix64::new(2);
    active::generate_trajectories(&world, &belief, 0.7, None, &mut ds, &mut rng, &mut trajs)
        .unwrap();
    for t in &trajs {
        let cells: Vec<String> = t.states().iter().map(|c| c.to_string()).collect();
        let acts: Vec<String> = t.actions().iter().map(|a| a.to_string()).collect();
        want += &format!("{} | {}\n", cells.join(" "), acts.join(" "));
    }
    assert_eq!(py, want, "Python and Rust differ");
}

/// `float.hex()` of Python: `0x1.<13 hex digits>p<exp>` for normal values.
fn f64_hex(x: f64) -> String {
    if x == 0.0 {
        return if x.is_sign_negative() {
            "-0x0.0p+0".into()
        } else {
            "0x0.0p+0".into()
        };
    }
    let bits = x.to_bits();
    let sign = if bits >> 63 == 1 { "-" } else { "" };
    let exp = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let m = bits & ((1u64 << 52) - 1);
    format!(
        "{sign}0x1.{m:013x}p{}{exp}",
        if exp >= 0 { "+" } else { "" }
    )
}

#[test]
fn python_marginal_study_equals_the_rust_marginal_learner_bit_for_bit() {
    use betafit::fit::{BetaGrid, MarginalLearner};
    use betafit::FeedbackType;
    let Some(dir) = built() else { return };
    if !have("python3") {
        eprintln!("SKIPPED: no python3 on this machine");
        return;
    }
    let out = Command::new("python3")
        .arg(root().join("examples_c/betafit.py"))
        .args(["marginal", "7"])
        .env("BETAFIT_LIB", dir.join("release/libbetafit_ffi.so"))
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py = String::from_utf8(out.stdout).unwrap();
    let list = |s: &str| -> Vec<usize> {
        if s == "-" {
            vec![]
        } else {
            s.split(',').map(|x| x.parse().unwrap()).collect()
        }
    };
    let path = |cells: &str, actions: &str| {
        let c: Vec<u16> = list(cells).iter().map(|&x| x as u16).collect();
        let a: Vec<u8> = list(actions).iter().map(|&x| x as u8).collect();
        Trajectory::new(&c, &a).unwrap()
    };
    let hex = |s: &str| f32::from_bits(u32::from_str_radix(s, 16).unwrap());
    let mut colours = [0u8; 100];
    random_colours(7, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 64];
    super_fibonacci(&mut thetas);
    let mut tables = vec![0.0f32; MarginalLearner::table_len(64, &BetaGrid::DEFAULT)];
    let mut learner = MarginalLearner::new(&thetas, BetaGrid::DEFAULT, &mut tables).unwrap();
    let mut ws = Box::new(plan::workspace());
    let (mut observations, mut checked) = (0, 0);
    for line in py.lines() {
        let f: Vec<&str> = line.split(' ').collect();
        match f[0] {
            "demonstration" => {
                let t = path(f[1], f[2]);
                learner
                    .update(&world, &Observation::Demonstrations(&[t]), &mut ws[..])
                    .unwrap();
                observations += 1;
            }
            "comparison" => {
                let (a, b) = (path(f[1], f[2]), path(f[3], f[4]));
                let preferred = if f[5] == "0" {
                    Preference::A
                } else {
                    Preference::B
                };
                let obs = Observation::Comparison {
                    a: &a,
                    b: &b,
                    preferred,
                };
                learner.update(&world, &obs, &mut ws[..]).unwrap();
                observations += 1;
            }
            "logw" => {
                let mut want = vec![0.0f32; 64];
                learner.reward_posterior(&mut want).unwrap();
                let got: Vec<u32> = f[1..].iter().map(|x| hex(x).to_bits()).collect();
                let want: Vec<u32> = want.iter().map(|x| x.to_bits()).collect();
                assert_eq!(got, want, "log-weights");
                checked += 1;
            }
            "beta" => {
                let kind = FeedbackType::ALL[f[1].parse::<usize>().unwrap()];
                let mut lp = vec![0.0f32; BetaGrid::DEFAULT.len()];
                let s = learner.beta_posterior(kind, &mut lp).unwrap().summary();
                let got: Vec<u32> = f[2..].iter().map(|x| hex(x).to_bits()).collect();
                assert_eq!(got, [s.median, s.q05, s.q95].map(f32::to_bits), "{kind:?}");
                checked += 1;
            }
            other => panic!("unexpected line {other}: {line}"),
        }
    }
    assert_eq!((observations, checked), (5, 3), "{py}");
}

// ---------------------------------------------------------------------------
// The firmware loop.

/// The robot's routes of firmware_loop.c.
fn route(moves: &str) -> Trajectory {
    let mut t = Trajectory::at(0);
    let mut cell = 0u16;
    for m in moves.chars() {
        let (a, next) = if m == 'R' {
            (3, cell + 1)
        } else {
            (1, cell + 10)
        };
        t.push(a, next).unwrap();
        cell = next;
    }
    t
}

/// Replay firmware_loop.c's queue through the Rust API, skipping the presses
/// lost in its simulated reset (after the save at tick 7, before the reset at 9).
fn firmware_final_line() -> String {
    let routes = [
        "RRRRRRRRRDDDDDDDDD",
        "DDDDDDDDDRRRRRRRRR",
        "RDRDRDRDRDRDRDRDRD",
        "RRRRRDDDDDDDDDRRRR",
    ]
    .map(route);
    // (tick, comparison?, a, b, answer)
    let queue = [
        (0, true, 0, 1, 1),
        (1, false, 0, 0, 3),
        (2, true, 2, 3, 0),
        (4, true, 0, 2, 1),
        (5, false, 3, 0, 12),
        (6, true, 1, 3, 0),
        (8, true, 0, 3, 1),
        (9, false, 1, 0, 18),
        (10, true, 1, 2, 0),
        (12, false, 2, 0, 7),
        (13, true, 2, 0, 0),
        (15, true, 3, 1, 1),
    ];
    let mut colours = [0u8; 100];
    random_colours(3, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let mut ws = Box::new(plan::workspace());
    let (mut n_comp, mut n_estop) = (0, 0);
    for &(tick, comparison, a, b, answer) in &queue {
        if tick == 8 || tick == 9 {
            continue;
        }
        if comparison {
            let preferred = if answer == 0 {
                Preference::A
            } else {
                Preference::B
            };
            let obs = Observation::Comparison {
                a: &routes[a],
                b: &routes[b],
                preferred,
            };
            post.update(&world, 2.0, &obs, &mut ws[..]).unwrap();
            n_comp += 1;
        } else {
            let obs = Observation::EStop {
                traj: &routes[a],
                stop: answer,
            };
            post.update(&world, 0.5, &obs, &mut ws[..]).unwrap();
            n_estop += 1;
        }
    }
    let s = post.summary();
    let m = s.mean.to_array();
    format!(
        "final 16 obs {n_comp}+{n_estop} entropy {:.6} map {} mean {:.6} {:.6} {:.6} {:.6}",
        s.entropy, s.map, m[0], m[1], m[2], m[3]
    )
}

#[test]
fn firmware_loop_restores_the_saved_posterior_after_a_reset_and_matches_a_rust_replay() {
    let Some(dir) = built() else { return };
    let out = run(&dir.join("sanitized/firmware_loop"), &[]);
    let line = |prefix: &str| {
        out.lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` line in:\n{out}"))
            .to_string()
    };
    // The restored posterior is the one saved at tick 7, bit for bit as printed.
    let saved = line("tick 7 ");
    let restored = line("restored 7 ");
    assert_eq!(
        saved.strip_prefix("tick"),
        restored.strip_prefix("restored")
    );
    assert_ne!(
        line("tick 9 "),
        saved,
        "the presses at ticks 8 and 9 changed the posterior"
    );
    assert_eq!(
        line("corrupted image: "),
        "corrupted image: the image's CRC-32 does not match its contents"
    );
    // RAM for N = 1000 on 10 x 10: storage 8 + 20 N + 96 S bytes.
    assert!(line("static RAM: ").starts_with("static RAM: storage 29608 (needed 29608)"));
    assert_same_output(&line("final "), &firmware_final_line(), 2e-6);
}

#[test]
fn firmware_loop_links_no_allocator_from_the_library() {
    let Some(dir) = built() else { return };
    if !have("nm") {
        eprintln!("SKIPPED: no `nm` (apt-get install binutils)");
        return;
    }
    let out = Command::new("nm")
        .arg("-u")
        .arg(dir.join("plain/firmware_loop"))
        .output()
        .unwrap();
    let undefined = String::from_utf8(out.stdout).unwrap();
    let names: BTreeSet<&str> = undefined
        .lines()
        .filter_map(|l| l.split_whitespace().last())
        .map(|s| s.split('@').next().unwrap_or(s))
        .collect();
    for heap in [
        "malloc",
        "free",
        "calloc",
        "realloc",
        "posix_memalign",
        "aligned_alloc",
    ] {
        assert!(
            !names.contains(heap),
            "{heap} is referenced; undefined symbols:\n{undefined}"
        );
    }
    assert!(
        names.contains("printf") || names.contains("puts"),
        "nm output not understood"
    );
}

// ---------------------------------------------------------------------------
// Panic paths reachable from the C API, from the staticlib's relocations.

/// One section of one object: a node of the call graph.
type Node = (usize, String);

fn readelf(args: &[&str], obj: &Path) -> String {
    let out = Command::new("readelf")
        .args(args)
        .arg(obj)
        .output()
        .expect("run readelf");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn is_panic(sym: &str) -> bool {
    [
        "panicking",
        "panic_bounds_check",
        "panic_const",
        "_fail",
        "rust_begin_unwind",
    ]
    .iter()
    .any(|p| sym.contains(p))
}

/// For every function reachable from a `bf_*` symbol, the panic symbols it
/// references, as (object, section, panic symbol).
fn reachable_panics(objs: &[PathBuf]) -> Vec<(String, String, String)> {
    let mut global: HashMap<String, Node> = HashMap::new();
    let mut local: HashMap<(usize, String), Node> = HashMap::new();
    let mut sections: Vec<BTreeSet<String>> = Vec::new();
    let mut edges: HashMap<Node, Vec<String>> = HashMap::new();
    for (i, obj) in objs.iter().enumerate() {
        let mut names = HashMap::new();
        for line in readelf(&["-SW"], obj).lines() {
            let l = line.trim_start();
            if let Some(rest) = l.strip_prefix('[') {
                let mut parts = rest.splitn(2, ']');
                if let (Some(idx), Some(tail)) = (parts.next(), parts.next()) {
                    if let (Ok(idx), Some(name)) =
                        (idx.trim().parse::<usize>(), tail.split_whitespace().next())
                    {
                        names.insert(idx, name.to_string());
                    }
                }
            }
        }
        sections.push(names.values().cloned().collect());
        for line in readelf(&["-sW"], obj).lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 8 {
                continue;
            }
            let section = f[6].parse::<usize>().ok().and_then(|ndx| names.get(&ndx));
            if let Some(sec) = section {
                let node = (i, sec.clone());
                if f[4] == "GLOBAL" || f[4] == "WEAK" {
                    global
                        .entry(f[7].to_string())
                        .or_insert_with(|| node.clone());
                }
                local.insert((i, f[7].to_string()), node);
            }
        }
        let mut cur: Option<Node> = None;
        for line in readelf(&["-rW"], obj).lines() {
            if let Some(rest) = line.strip_prefix("Relocation section '.rela") {
                cur = rest.split('\'').next().map(|s| (i, s.to_string()));
                continue;
            }
            let f: Vec<&str> = line.split_whitespace().collect();
            if let (Some(node), true) = (&cur, f.len() >= 5 && f[0].len() == 16) {
                edges
                    .entry(node.clone())
                    .or_default()
                    .push(f[4].to_string());
            }
        }
    }
    let is_own = |i: usize| {
        objs[i]
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("betafit"))
    };
    let mut queue: VecDeque<Node> = global
        .iter()
        .filter(|(name, node)| name.starts_with("bf_") && is_own(node.0))
        .map(|(_, node)| node.clone())
        .collect();
    assert!(queue.len() > 30, "found only {} bf_ functions", queue.len());
    let mut seen = BTreeSet::new();
    let mut found = Vec::new();
    while let Some(node) = queue.pop_front() {
        if !seen.insert(node.clone()) {
            continue;
        }
        for target in edges.get(&node).into_iter().flatten() {
            if is_panic(target) {
                let obj = objs[node.0]
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                found.push((obj, node.1.clone(), target.clone()));
                continue;
            }
            let next = local
                .get(&(node.0, target.clone()))
                .or_else(|| global.get(target))
                .cloned()
                .or_else(|| {
                    sections[node.0]
                        .contains(target)
                        .then(|| (node.0, target.clone()))
                });
            if let Some(n) = next {
                if !is_panic(&n.1) {
                    queue.push_back(n);
                }
            }
        }
    }
    found.sort();
    found.dedup();
    found
}

#[test]
fn no_panic_path_is_reachable_from_the_c_api_in_the_staticlib() {
    let Some(dir) = built() else { return };
    if !have("readelf") || !have("ar") {
        eprintln!("SKIPPED: no `readelf`/`ar` (apt-get install binutils)");
        return;
    }
    let objdir = dir.join("objects");
    let _ = std::fs::remove_dir_all(&objdir);
    std::fs::create_dir_all(&objdir).unwrap();
    let status = Command::new("ar")
        .arg("x")
        .arg(dir.join("release/libbetafit_ffi.a"))
        .current_dir(&objdir)
        .status()
        .unwrap();
    assert!(status.success());
    let mut objs: Vec<PathBuf> = std::fs::read_dir(&objdir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "o"))
        .collect();
    objs.sort();
    let found = reachable_panics(&objs);
    for (obj, section, sym) in &found {
        eprintln!("panic reference: {obj} {section} -> {sym}");
    }
    let own: Vec<_> = found
        .iter()
        .filter(|(o, _, _)| o.starts_with("betafit"))
        .collect();
    assert!(own.is_empty(), "the library's own code can panic: {own:#?}");
    // Dependencies reached from the API (libm's functions): documented in README.
    let deps: BTreeSet<&str> = found
        .iter()
        .map(|(o, _, _)| o.split('-').next().unwrap_or(o))
        .collect();
    assert!(deps.iter().all(|d| *d == "libm"), "panic paths in {deps:?}");
}
