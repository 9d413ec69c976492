//! `include/betafit.h` is generated from `ffi/src` by cbindgen and committed;
//! this test regenerates it and fails when the committed file is stale.
//! `UPDATE_HEADER=1 cargo test --release -p betafit-ffi --test header` rewrites it.
//! One step follows cbindgen: `f32` constants become `f` literals
//! ([`float_literals`]).

use std::path::Path;

fn generate() -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    // Parse this crate only: the core's `pub const`s stay out of the header.
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root.join("src/lib.rs"))
        .generate()
        .expect("cbindgen failed on ffi/src");
    let mut out = Vec::new();
    bindings.write(&mut out);
    float_literals(String::from_utf8(out).expect("header is UTF-8"))
}

/// The names of the `pub const NAME: f32` items of `ffi/src`.
fn f32_constants() -> Vec<String> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&src).expect("ffi/src") {
        let text = std::fs::read_to_string(entry.expect("entry").path()).expect("source");
        for line in text.lines() {
            let Some(rest) = line.trim_start().strip_prefix("pub const ") else {
                continue;
            };
            if let Some((name, _)) = rest.split_once(": f32 =") {
                names.push(name.to_owned());
            }
        }
    }
    names.sort();
    names
}

/// cbindgen writes an `f32` constant as a double literal (`1.0e-6`: it
/// drops the suffix), and in C `float b = BF_BETA_MIN; b >= BF_BETA_MIN` is
/// then false while the library accepts `b`. Give each `f32` constant's
/// `#define` the `f` suffix, so that the macro is the float the library
/// compares with.
fn float_literals(header: String) -> String {
    let floats = f32_constants();
    assert!(!floats.is_empty(), "no f32 constant found in ffi/src");
    let mut seen = Vec::new();
    let mut out = String::with_capacity(header.len() + 16 * floats.len());
    for line in header.split_inclusive('\n') {
        let body = line.trim_end_matches('\n');
        let mut words = body.splitn(3, ' ');
        let (define, name, value) = (words.next(), words.next(), words.next());
        match (define, name, value) {
            (Some("#define"), Some(name), Some(value)) if floats.iter().any(|f| f == name) => {
                assert!(
                    value.parse::<f32>().is_ok() && !value.ends_with('f'),
                    "{name}: not a plain float literal: {value}"
                );
                out.push_str(&format!("#define {name} {value}f"));
                out.push_str(&line[body.len()..]);
                seen.push(name.to_owned());
            }
            _ => out.push_str(line),
        }
    }
    seen.sort();
    assert_eq!(seen, floats, "an f32 constant is missing from the header");
    out
}

#[test]
fn committed_header_matches_cbindgen_output() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../include/betafit.h");
    let fresh = generate();
    if std::env::var_os("UPDATE_HEADER").is_some() {
        std::fs::write(&path, &fresh).expect("write include/betafit.h");
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == fresh,
        "include/betafit.h is stale; rewrite it with:\n    UPDATE_HEADER=1 cargo test --release -p betafit-ffi --test header"
    );
}

#[test]
fn header_has_only_bf_names_and_complete_object_types() {
    let h = generate();
    // Every exported name carries the prefix; no core constant leaked.
    for line in h.lines() {
        if let Some(rest) = line.strip_prefix("#define ") {
            let name = rest.split([' ', '(']).next().unwrap_or("");
            assert!(
                name.starts_with("BF_") || name == "BETAFIT_H",
                "leaked: {line}"
            );
        }
    }
    for leaked in [
        "MAX_CELLS ",
        "MAX_HYPOTHESES ",
        "LANES",
        "WORKSPACE_LANES",
        "Vec4",
    ] {
        assert!(
            !h.lines()
                .any(|l| l.starts_with("#define") && l.contains(leaked) && !l.contains("BF_")),
            "core item {leaked} in header"
        );
    }
    // Opaque objects are complete types of literal u64 words (so `static bf_learner l;` works).
    for obj in ["bf_world", "bf_learner", "bf_person"] {
        let words = format!("uint64_t _opaque[{}_WORDS];", obj.to_uppercase());
        assert!(h.contains(&words), "{obj} is not `{words}`");
    }
}

/// `a..b` with `b` excluded, as Rust writes it (`0..4`): to a C reader that
/// reads as 0 to 4. Inclusive ranges (`1..=64`) and sequences (`a_0 .. a_L`,
/// `cells[j ..]`) are not matched.
fn exclusive_range(text: &str) -> Option<&str> {
    let b = text.as_bytes();
    (1..b.len().saturating_sub(2)).find_map(|i| {
        let hit = &b[i..i + 2] == b".."
            && b[i - 1].is_ascii_alphanumeric()
            && b[i + 2].is_ascii_alphanumeric();
        hit.then(|| &text[i - 1..(i + 3).min(text.len())])
    })
}

#[test]
fn messages_and_header_write_ranges_a_c_reader_reads_right() {
    assert_eq!(exclusive_range("colours are 0..4"), Some("0..4"));
    assert_eq!(exclusive_range("in 1..=64, a_0 .. a_L, x[j ..]"), None);
    for (i, line) in generate().lines().enumerate() {
        assert_eq!(exclusive_range(line), None, "header line {}: {line}", i + 1);
    }
    for status in 0..=u32::from(u8::MAX) {
        // SAFETY: bf_status_str returns a static NUL-terminated string for any value.
        let msg = unsafe { std::ffi::CStr::from_ptr(betafit_ffi::bf_status_str(status)) };
        let msg = msg.to_str().expect("UTF-8");
        assert_eq!(exclusive_range(msg), None, "status {status}: {msg}");
    }
    // The core's messages, which Rust callers print.
    use betafit::Error;
    for e in [
        Error::Colour { cell: 3, colour: 7 },
        Error::ActionOutOfRange { step: 2, action: 9 },
    ] {
        let msg = e.to_string();
        assert!(msg.contains("0 to 3"), "{msg}");
        assert_eq!(exclusive_range(&msg), None, "{msg}");
    }
}

/// The C prototypes of the header: each function's name and its parameters
/// as `(type, name)`, e.g. `("const struct bf_world *", "world")`.
fn prototypes(header: &str) -> Vec<(String, Vec<(String, String)>)> {
    let mut out = Vec::new();
    let mut pending = String::new();
    for line in header.lines() {
        let starts = line.starts_with("bf_status bf_") || line.starts_with("const char *bf_");
        if pending.is_empty() && !starts {
            continue;
        }
        pending.push_str(line.trim());
        pending.push(' ');
        if !line.trim_end().ends_with(");") {
            continue;
        }
        let open = pending.find('(').expect("(");
        let name = pending[..open]
            .rsplit([' ', '*'])
            .next()
            .unwrap_or("")
            .to_owned();
        let inner = &pending[open + 1..pending.rfind(')').expect(")")];
        let params = inner
            .split(',')
            .map(str::trim)
            .filter(|p| *p != "void")
            .map(|p| {
                let at = p.rfind([' ', '*']).expect("a named parameter") + 1;
                (p[..at].trim().to_owned(), p[at..].to_owned())
            })
            .collect();
        out.push((name, params));
        pending.clear();
    }
    out
}

#[test]
fn every_length_follows_its_buffer_and_says_its_unit_and_every_start_is_a_bf_cell() {
    let h = generate();
    let protos = prototypes(&h);
    assert!(protos.len() > 80, "{} prototypes found", protos.len());
    let mut wrong = Vec::new();
    for (f, params) in &protos {
        for (i, (ty, name)) in params.iter().enumerate() {
            let before = i.checked_sub(1).and_then(|j| params.get(j));
            let after = params.get(i + 1);
            let is_ptr = |p: Option<&(String, String)>, stem: &str| {
                p.is_some_and(|(t, n)| t.ends_with('*') && n == stem)
            };
            // `<buffer>_len`: elements, right after a typed buffer of that name.
            if let Some(stem) = name.strip_suffix("_len") {
                let void = before.is_some_and(|(t, _)| t == "void *");
                if ty != "size_t" || !is_ptr(before, stem) || void {
                    wrong.push(format!(
                        "{f}: {name} is not the length of `{stem}` before it"
                    ));
                }
            }
            // `<buffer>_size`: bytes, right after the `void *` buffer of that name.
            if let Some(stem) = name.strip_suffix("_size") {
                if ty != "size_t" || before != Some(&("void *".to_owned(), stem.to_owned())) {
                    wrong.push(format!(
                        "{f}: {name} is not the size of `void *{stem}` before it"
                    ));
                }
            }
            // A `void *` buffer is followed by its size in bytes.
            let size = format!("{name}_size");
            if ty == "void *" && after.map(|(_, n)| n) != Some(&size) {
                wrong.push(format!("{f}: void *{name} is not followed by {size}"));
            }
            // An input array of numbers is followed by its length.
            let numbers = ["const float *", "const uint8_t *", "const bf_cell *"];
            let counted = after.is_some_and(|(t, n)| {
                t == "size_t" && (*n == format!("{name}_len") || n.starts_with("n_"))
            });
            if numbers.contains(&ty.as_str()) && !counted {
                wrong.push(format!("{f}: {ty}{name} is not followed by its length"));
            }
            if name.contains("start")
                && !name.starts_with("n_")
                && ty != "bf_cell"
                && ty != "const bf_cell *"
            {
                wrong.push(format!("{f}: {name} is a {ty}, not a bf_cell"));
            }
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
    // Cells are bf_cell everywhere: uint16_t is named once, in its typedef.
    let named: Vec<&str> = h
        .lines()
        .filter(|l| l.contains("uint16_t") && !l.trim_start().starts_with(['*', '/']))
        .collect();
    assert_eq!(named, ["typedef uint16_t bf_cell;"]);
    assert!(h.contains("#define BF_START_RANDOM UINT16_MAX"));
}
