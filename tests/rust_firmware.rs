//! A Rust firmware can depend on betafit: `rust-firmware/` is a `no_std`
//! staticlib with its own `#[panic_handler]` that depends on the core with
//! default features off. This test builds it for thumbv7em-none-eabihf (the
//! build fails with "duplicate lang item `panic_impl`" or "`#[panic_handler]`
//! function required" if the core defines or needs a panic handler), links
//! it with examples_c/firmware's startup code into an image for the
//! mps2-an386 Cortex-M4F, runs it under QEMU, and compares its printed
//! posterior summary with the same update run here on the host.
//!
//! Without QEMU, arm-none-eabi-gcc or the thumb target the test says loudly
//! that it was skipped, except under CI (`CI` set), where it fails:
//! `.ci/run` installs them (`.ci/install-firmware-tools`).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../rust-firmware/src/update.rs"]
mod update;

const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tool_runs(cmd: &str) -> bool {
    Command::new(cmd)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn thumb_target_installed() -> bool {
    Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("thumbv7em-none-eabihf"))
}

/// QEMU's combined output and exit code, killed after `QEMU_TIMEOUT`.
fn run_qemu(elf: &std::path::Path) -> (i32, String) {
    let dir = tempdir();
    let log = dir.join("qemu.log");
    let file = std::fs::File::create(&log).expect("create the log");
    let mut child = Command::new("qemu-system-arm")
        .args(["-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(file.try_clone().expect("clone the log"))
        .stderr(file)
        .spawn()
        .expect("start qemu-system-arm");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for QEMU") {
            break s;
        }
        if start.elapsed() > QEMU_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("QEMU ran for more than {QEMU_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    (status.code().unwrap_or(-1), text)
}

fn tempdir() -> PathBuf {
    let d = root().join("target/rust-firmware-test");
    std::fs::create_dir_all(&d).expect("create target/rust-firmware-test");
    d
}

/// The six numbers after "rust-firmware:" (entropy, map, mean x y z w).
fn parse(text: &str) -> Option<(f32, usize, [f32; 4])> {
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("rust-firmware: "))?;
    let w: Vec<&str> = line.split_whitespace().collect();
    match w.as_slice() {
        ["entropy", e, "map", m, "mean", x, y, z, v] => Some((
            e.parse().ok()?,
            m.parse().ok()?,
            [
                x.parse().ok()?,
                y.parse().ok()?,
                z.parse().ok()?,
                v.parse().ok()?,
            ],
        )),
        _ => None,
    }
}

#[test]
fn a_rust_firmware_with_its_own_panic_handler_runs_a_posterior_update_under_qemu() {
    let mut missing = Vec::new();
    for tool in ["qemu-system-arm", "arm-none-eabi-gcc"] {
        if !tool_runs(tool) {
            missing.push(tool);
        }
    }
    if !thumb_target_installed() {
        missing.push("the Rust target thumbv7em-none-eabihf");
    }
    if !missing.is_empty() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must run the Rust firmware, but {} missing (.ci/install-firmware-tools)",
            missing.join(", ")
        );
        // To the stderr handle, not eprintln!, which the harness captures.
        let _ = writeln!(
            std::io::stderr(),
            "\n\n*** SKIPPED a_rust_firmware_..._under_qemu: {} not found.\n\
             *** Install with: bash .ci/install-firmware-tools\n",
            missing.join(", ")
        );
        return;
    }
    // A target directory of its own: `cargo test` holds the main one's lock.
    let target_dir = root().join("target/rust-firmware-test");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new("make")
        .arg("-s")
        .arg("-C")
        .arg(root().join("examples_c/firmware"))
        .arg(format!("TARGET_DIR={}", target_dir.display()))
        .arg(format!("CARGO={cargo}"))
        .arg("rust")
        .output()
        .expect("run make");
    assert!(
        out.status.success(),
        "building the Rust firmware failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let (code, text) = run_qemu(&target_dir.join("firmware/rust-firmware.elf"));
    println!("{text}");
    assert_eq!(code, 0, "the firmware exited with status {code}:\n{text}");
    let (entropy, map, mean) = parse(&text).unwrap_or_else(|| panic!("no summary in:\n{text}"));

    let host = update::one_update().expect("the same update on the host");
    // The update moved the posterior: below the uniform prior's ln 64.
    assert!(host.entropy < 64f32.ln() - 0.05, "{host:?}");
    assert_eq!(map, host.map, "MAP index:\n{text}");
    assert!(
        (entropy - host.entropy).abs() < 1e-4,
        "entropy {entropy} vs {host:?}"
    );
    for (a, b) in mean.iter().zip(host.mean.to_array()) {
        assert!((a - b).abs() < 1e-4, "mean {mean:?} vs {host:?}");
    }
}
