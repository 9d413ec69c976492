//! Every ```rust block of README.md is an example under examples/, word for
//! word (its first line names the file), and every such example runs: the
//! README cannot drift from code that compiles and works. examples/api.rs,
//! which README links, runs too, and docs/STUDY.md's Slurm script is
//! docs/study-full.sh, which bash can parse.

use betafit::Error;

/// The examples README.md shows, by path, with their text.
const SHOWN: &[(&str, &str)] = &[(
    "examples/warehouse.rs",
    include_str!("../examples/warehouse.rs"),
)];

mod warehouse {
    include!("../examples/warehouse.rs");

    pub fn run() -> Result<(), betafit::Error> {
        main()
    }
}

mod api {
    include!("../examples/api.rs");

    pub fn run() -> Result<(), betafit::Error> {
        main()
    }
}

/// The ```rust blocks of `markdown`, in order.
fn rust_blocks(markdown: &str) -> Vec<String> {
    let mut blocks = Vec::new();
    let mut current: Option<String> = None;
    for line in markdown.lines() {
        match current.as_mut() {
            None if line.trim_start().starts_with("```rust") => current = Some(String::new()),
            None => {}
            Some(_) if line.trim_start().starts_with("```") => blocks.extend(current.take()),
            Some(b) => {
                b.push_str(line);
                b.push('\n');
            }
        }
    }
    assert!(current.is_none(), "an unterminated ```rust block");
    blocks
}

#[test]
fn every_rust_block_of_the_readme_is_an_example_word_for_word() {
    let readme = include_str!("../README.md");
    let blocks = rust_blocks(readme);
    assert!(!blocks.is_empty(), "README has no rust block");
    let mut seen = Vec::new();
    for block in &blocks {
        let first = block.lines().next().unwrap_or("");
        let Some(&(path, text)) = SHOWN.iter().find(|(p, _)| first.contains(p)) else {
            panic!(
                "a README rust block whose first line names none of {:?}: {first:?}",
                SHOWN.iter().map(|s| s.0).collect::<Vec<_>>()
            );
        };
        assert_eq!(block, text, "README's block differs from {path}");
        seen.push(path);
    }
    for (path, _) in SHOWN {
        assert!(seen.contains(path), "README no longer shows {path}");
    }
}

#[test]
fn the_rust_block_finder_sees_every_block() {
    let md = "text\n```rust\nfn a() {}\n```\n\n```sh\nls\n```\n  ```rust\nb\n  ```\n";
    assert_eq!(rust_blocks(md), ["fn a() {}\n", "b\n"]);
}

#[test]
fn readme_warehouse_example_runs() -> Result<(), Error> {
    warehouse::run()
}

#[test]
fn api_example_runs() -> Result<(), Error> {
    api::run()
}

#[test]
fn study_md_shows_the_slurm_script_word_for_word_and_bash_parses_it() {
    let study = include_str!("../docs/STUDY.md");
    let script = include_str!("../docs/study-full.sh");
    let block = study
        .split("```bash\n")
        .nth(1)
        .and_then(|b| b.split("```\n").next())
        .expect("docs/STUDY.md has a bash block");
    assert_eq!(
        block, script,
        "docs/STUDY.md's script differs from docs/study-full.sh"
    );
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/study-full.sh");
    match std::process::Command::new("bash")
        .arg("-n")
        .arg(path)
        .status()
    {
        Ok(status) => assert!(status.success(), "bash -n {path} failed"),
        Err(_) => eprintln!("SKIPPED: no bash to parse {path}"),
    }
}

#[test]
fn c_api_md_lists_every_status_of_the_header() {
    let header = include_str!("../include/betafit.h");
    let doc = include_str!("../docs/C-API.md");
    let mut count = 0;
    for line in header.lines() {
        let line = line.trim();
        let Some((name, value)) = line.strip_suffix(',').and_then(|l| l.split_once(" = ")) else {
            continue;
        };
        if !name.starts_with("BF_STATUS_") {
            continue;
        }
        let row = format!("| {value} | `{name}` |");
        assert!(doc.contains(&row), "docs/C-API.md has no row {row}");
        count += 1;
    }
    assert!(
        count > 40,
        "found only {count} statuses in include/betafit.h"
    );
    let rows = doc.lines().filter(|l| l.contains("| `BF_STATUS_")).count();
    assert_eq!(
        rows, count,
        "docs/C-API.md lists statuses the header does not have"
    );
}
