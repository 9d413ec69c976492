//! `include/betafit.h` is generated from `ffi/src` by cbindgen and committed;
//! this test regenerates it and fails when the committed file is stale.
//! `UPDATE_HEADER=1 cargo test --release -p betafit-ffi --test header` rewrites it.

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
    String::from_utf8(out).expect("header is UTF-8")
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
