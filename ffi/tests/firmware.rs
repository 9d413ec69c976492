//! The firmware study (examples_c/firmware/) on a Cortex-M4F under QEMU
//! (mps2-an386), checked against the same C program built for the host: the
//! same chosen queries and answers, the same posterior mean within 1e-4.
//! Also: the static RAM plus the stack fit the 64 KiB budget, the stack's
//! high-water mark is below its reservation, and the library needs nothing
//! from newlib (no allocator, no divide-by-zero trap).
//!
//! Without `qemu-system-arm`, `arm-none-eabi-gcc` or the Rust thumb target the
//! QEMU test says loudly that it was skipped and passes; `.ci/run` installs
//! them (`.ci/install-firmware-tools`), so CI never skips it.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../../examples/firmware_tables.rs"]
#[allow(dead_code)]
mod firmware_tables;

const INSTALL: &str =
    "apt-get install -y qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi \
     && rustup target add thumbv7em-none-eabihf   (or: bash .ci/install-firmware-tools)";

/// Seconds the firmware may run under QEMU (it takes ~15 s on a loaded machine).
const QEMU_TIMEOUT: Duration = Duration::from_secs(150);

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

fn tool_runs(cmd: &str, arg: &str) -> bool {
    Command::new(cmd)
        .arg(arg)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Whether the thumb target's standard library is installed.
fn thumb_target_installed() -> bool {
    let Ok(out) = Command::new("rustc")
        .args([
            "--print",
            "target-libdir",
            "--target",
            "thumbv7em-none-eabihf",
        ])
        .output()
    else {
        return false;
    };
    let dir = String::from_utf8_lossy(&out.stdout).trim().to_string();
    out.status.success()
        && std::fs::read_dir(&dir).is_ok_and(|mut d| {
            d.any(|e| e.is_ok_and(|e| e.file_name().to_string_lossy().starts_with("libcore-")))
        })
}

fn missing_tools() -> Vec<&'static str> {
    let mut missing = Vec::new();
    if !tool_runs("qemu-system-arm", "--version") {
        missing.push("qemu-system-arm");
    }
    if !tool_runs("arm-none-eabi-gcc", "--version") {
        missing.push("arm-none-eabi-gcc");
    }
    if !thumb_target_installed() {
        missing.push("the Rust target thumbv7em-none-eabihf");
    }
    missing
}

fn run(cmd: &mut Command) -> (bool, i32, String) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let mut text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.push_str(&String::from_utf8_lossy(&out.stderr));
    (out.status.success(), out.status.code().unwrap_or(-1), text)
}

/// Run a command with a time limit; its exit code and its stdout + stderr.
fn run_with_timeout(cmd: &mut Command, limit: Duration) -> (i32, String) {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"));
    let mut stdout = child.stdout.take().expect("piped");
    let mut stderr = child.stderr.take().expect("piped");
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut stdout, &mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{cmd:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut text = out_reader.join().expect("reader");
    text.push_str(&err_reader.join().expect("reader"));
    (status.code().unwrap_or(-1), text)
}

/// What the study prints that the two builds must agree on.
#[derive(Debug)]
struct StudyResult {
    /// Per round: "comparison i j" and the answer.
    queries: Vec<(String, String)>,
    /// Per round: EIG and entropy.
    figures: Vec<(f32, f32)>,
    /// Calibrated betas (demonstration, comparison).
    betas: Vec<f32>,
    mean: [f32; 4],
    regret: f32,
    stack: Option<(usize, usize)>,
}

fn field<'a>(line: &'a str, key: &str) -> &'a str {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key))
        .unwrap_or_else(|| panic!("no {key} in {line:?}"))
}

fn num(s: &str) -> f32 {
    s.parse().unwrap_or_else(|_| panic!("not a number: {s:?}"))
}

fn parse(text: &str) -> StudyResult {
    let mut r = StudyResult {
        queries: Vec::new(),
        figures: Vec::new(),
        betas: Vec::new(),
        mean: [f32::NAN; 4],
        regret: f32::NAN,
        stack: None,
    };
    assert!(
        text.lines().any(|l| l == "status: 0"),
        "the study did not finish:\n{text}"
    );
    for line in text.lines() {
        if line.starts_with("round ") {
            let q = line
                .split("query=")
                .nth(1)
                .and_then(|s| s.split(" eig=").next())
                .unwrap_or_else(|| panic!("no query in {line:?}"));
            r.queries
                .push((q.to_string(), field(line, "answer=").to_string()));
            r.figures
                .push((num(field(line, "eig=")), num(field(line, "entropy="))));
        } else if line.starts_with("calibration ") {
            r.betas.push(num(field(line, "beta=")));
        } else if let Some(rest) = line.strip_prefix("posterior mean:") {
            let v: Vec<f32> = rest.split_whitespace().map(num).collect();
            r.mean = v.try_into().expect("four components");
        } else if line.starts_with("regret:") {
            r.regret = num(field(line, "normalised="));
        } else if let Some(rest) = line.strip_prefix("stack high-water mark: ") {
            let w: Vec<&str> = rest.split_whitespace().collect();
            r.stack = Some((w[0].parse().expect("hwm"), w[2].parse().expect("reserved")));
        }
    }
    r
}

/// Static RAM (.data + .bss) and the stack reservation of the ELF, from
/// `arm-none-eabi-size -A`.
fn ram_figures(elf: &Path) -> (usize, usize, usize) {
    let (ok, _, text) = run(Command::new("arm-none-eabi-size").arg("-A").arg(elf));
    assert!(ok, "arm-none-eabi-size failed:\n{text}");
    let section = |name: &str| -> usize {
        text.lines()
            .find_map(|l| {
                let mut w = l.split_whitespace();
                (w.next() == Some(name)).then(|| w.next().and_then(|s| s.parse().ok()))
            })
            .flatten()
            .unwrap_or(0)
    };
    (section(".data"), section(".bss"), section(".stack"))
}

/// MODEL.md 7b computed directly: the grid posterior of beta for one
/// feedback type from the study's calibration answers, with each grid point's
/// likelihood evaluated at that beta (not, as the study does, through
/// hypotheses `beta * theta'` at beta 1); its median, in f64.
fn direct_grid_median(t: &firmware_tables::Tables, demonstrations: bool) -> f64 {
    use betafit::feedback::{add_log_likelihoods, Observation};
    let world = betafit::World::paper(&t.colours);
    let mut ws = Box::new(betafit::plan::workspace());
    let (points, lo, hi) = (61usize, 0.001f64.ln(), 1000f64.ln());
    let step = (hi - lo) / (points - 1) as f64;
    let per = t.cal_demos.len() / t.cal_theta.len();
    let mut logp: Vec<f64> = (0..points)
        .map(|b| {
            let lb = lo + step * b as f64;
            let beta = lb.exp() as f32;
            let mut f = 0.0f64;
            for (r, theta) in t.cal_theta.iter().enumerate() {
                let mut out = [0.0f32];
                if demonstrations {
                    let demos = &t.cal_demos[r * per..(r + 1) * per];
                    let obs = Observation::Demonstrations(demos);
                    add_log_likelihoods(&world, &[*theta], beta, &obs, &mut ws[..], &mut out)
                        .expect("valid demonstrations");
                } else {
                    for &(a, b, preferred) in &t.cal_cmp[r * per..(r + 1) * per] {
                        let obs = Observation::Comparison {
                            a: &t.pool[a],
                            b: &t.pool[b],
                            preferred,
                        };
                        add_log_likelihoods(&world, &[*theta], beta, &obs, &mut ws[..], &mut out)
                            .expect("valid comparison");
                    }
                }
                f += f64::from(out[0]);
            }
            -0.5 * (lb / 2.0).powi(2) + f
        })
        .collect();
    let m = logp.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z = m + logp.iter().map(|l| (l - m).exp()).sum::<f64>().ln();
    logp.iter_mut().for_each(|l| *l -= z);
    // Median with each point's mass spread over its own cell in log beta.
    let mut cdf = 0.0;
    for (b, l) in logp.iter().enumerate() {
        let mass = l.exp();
        if cdf + mass >= 0.5 {
            let x = lo + step * b as f64 - 0.5 * step + (0.5 - cdf) / mass * step;
            return x.clamp(lo, hi).exp();
        }
        cdf += mass;
    }
    hi.exp()
}

#[test]
fn firmware_tables_match_their_generator() {
    let path = root().join("examples_c/firmware/study_data.c");
    let committed = std::fs::read_to_string(&path).expect("study_data.c");
    assert!(
        committed == firmware_tables::render(),
        "{} is stale; rewrite it with\n  cargo run --release --example firmware_tables > examples_c/firmware/study_data.c",
        path.display()
    );
}

#[test]
fn firmware_under_qemu_matches_the_host_build_and_fits_64_kib() {
    let missing = missing_tools();
    if !missing.is_empty() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the firmware, but {} missing ({INSTALL})",
            missing.join(", ")
        );
        // Written to the stderr handle, not with eprintln!, so that the test
        // harness does not capture it: a skip must be seen.
        let _ = writeln!(
            std::io::stderr(),
            "\n\n*** SKIPPED firmware_under_qemu_matches_the_host_build_and_fits_64_kib: \
             {} not found.\n*** Install with: {INSTALL}\n",
            missing.join(", ")
        );
        return;
    }
    let root = root();
    // A target directory of its own: `cargo test` holds the lock of the
    // main one while the tests run.
    let target_dir = root.join("target/firmware-test");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let fw = root.join("examples_c/firmware");
    let (ok, _, text) = run(Command::new("make")
        .arg("-s")
        .arg("-C")
        .arg(&fw)
        .arg(format!("TARGET_DIR={}", target_dir.display()))
        .arg(format!("CARGO={cargo}"))
        .args(["all", "host"]));
    assert!(
        ok,
        "building the firmware and its host twin failed:\n{text}"
    );
    let build = target_dir.join("firmware");
    let elf = build.join("firmware.elf");

    let (code, fw_text) = run_with_timeout(
        Command::new("qemu-system-arm")
            .args(["-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic"])
            .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
            .arg(&elf),
        QEMU_TIMEOUT,
    );
    assert_eq!(
        code, 0,
        "the firmware exited with status {code}:\n{fw_text}"
    );
    let (code, host_text) =
        run_with_timeout(&mut Command::new(build.join("study-host")), QEMU_TIMEOUT);
    assert_eq!(
        code, 0,
        "the host build exited with status {code}:\n{host_text}"
    );
    println!("firmware:\n{fw_text}\nhost:\n{host_text}");

    let f = parse(&fw_text);
    let h = parse(&host_text);
    assert_eq!(f.queries.len(), 10, "ten rounds:\n{fw_text}");
    assert_eq!(
        f.queries, h.queries,
        "the two builds chose different queries or got different answers"
    );
    for (k, (a, b)) in f.figures.iter().zip(&h.figures).enumerate() {
        assert!(
            (a.0 - b.0).abs() < 1e-3,
            "round {}: eig {} vs {}",
            k + 1,
            a.0,
            b.0
        );
        assert!(
            (a.1 - b.1).abs() < 1e-3,
            "round {}: entropy {} vs {}",
            k + 1,
            a.1,
            b.1
        );
    }
    assert_eq!(f.betas.len(), 2);
    for (a, b) in f.betas.iter().zip(&h.betas) {
        assert!(
            (a - b).abs() <= 1e-3 * b.abs().max(1.0),
            "calibrated beta {a} vs {b}"
        );
    }
    // The study's beta fit (scaled hypotheses at beta 1) against the grid
    // posterior evaluated at each beta directly.
    let t = firmware_tables::tables();
    for (k, demonstrations) in [true, false].into_iter().enumerate() {
        let direct = direct_grid_median(&t, demonstrations);
        let got = f64::from(h.betas[k]);
        println!("calibrated beta {k}: study {got}, direct 7b grid median {direct}");
        assert!(
            (got - direct).abs() <= 2e-3 * direct,
            "calibrated beta ({}) {got} vs the direct 7b grid median {direct}",
            if demonstrations {
                "demonstration"
            } else {
                "comparison"
            }
        );
    }
    for c in 0..4 {
        assert!(
            (f.mean[c] - h.mean[c]).abs() < 1e-4,
            "posterior mean component {c}: firmware {} host {}",
            f.mean[c],
            h.mean[c]
        );
    }
    assert!(
        (f.regret - h.regret).abs() < 1e-4,
        "regret {} vs {}",
        f.regret,
        h.regret
    );

    // Memory: all RAM (static + the reserved stack) within 64 KiB, and the
    // measured stack below its reservation.
    let (data, bss, stack) = ram_figures(&elf);
    let (hwm, reserved) = f.stack.expect("the firmware reports its stack");
    assert_eq!(
        reserved, stack,
        "the reported reservation is the .stack section"
    );
    assert!(
        hwm < reserved,
        "stack high-water mark {hwm} reaches the reservation {reserved}"
    );
    assert!(
        data + bss + stack <= 64 * 1024,
        "RAM {data} data + {bss} bss + {stack} stack exceeds 64 KiB"
    );
    println!("RAM: {data} data + {bss} bss + {stack} stack (high-water mark {hwm})");

    // What the library takes from outside itself in the firmware link.
    let (ok, _, text) = run(Command::new("sh")
        .arg(fw.join("library-symbols.sh"))
        .arg(build.join("firmware.map")));
    println!("{text}");
    assert!(ok, "the library needs symbols it must not:\n{text}");
}
