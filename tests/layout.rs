//! The source layout stays what a newcomer can read (issue 18): no file's
//! non-test part exceeds 1,000 lines, no module imports one above it (the
//! top-level modules, and the files inside each module folder, form no
//! cycle), and the layer list in `src/lib.rs` names every module in an order
//! that every import respects.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

const MAX_NON_TEST_LINES: usize = 1000;

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir)
        .expect("read src")
        .map(|e| e.expect("dir entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The file without its test modules (`#[cfg(test)]` or `#[cfg(all(test, ..))]`
/// on a `mod NAME {` at column 0, up to its closing `}` at column 0) and
/// without `//` comments.
fn non_test_code(text: &str) -> Vec<String> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        if line.starts_with("#[cfg(") && line.contains("test") {
            let mut j = i + 1;
            while j < lines.len() && lines[j].starts_with("#[") {
                j += 1;
            }
            let item = lines.get(j).copied().unwrap_or("");
            let is_mod = item.starts_with("mod ") || item.starts_with("pub(crate) mod ");
            if is_mod && item.trim_end().ends_with('{') {
                i = j + 1;
                while i < lines.len() && lines[i] != "}" {
                    i += 1;
                }
                i += 1;
                continue;
            }
        }
        let code = match line.find("//") {
            Some(k) => &line[..k],
            None => line,
        };
        out.push(code.to_string());
        i += 1;
    }
    out
}

/// Identifiers that follow `prefix::` in `code`, also inside one brace group
/// (`prefix::{a, b::c}` gives `a` and `b`).
fn paths_after(code: &str, prefix: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let pat = format!("{prefix}::");
    let mut rest = code;
    while let Some(k) = rest.find(&pat) {
        let before = rest[..k].chars().last();
        rest = &rest[k + pat.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            // The first identifier of each item at the group's own depth.
            let (mut depth, mut at_item) = (0usize, true);
            let mut id = String::new();
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        if !id.is_empty() {
                            found.insert(std::mem::take(&mut id));
                        }
                        at_item = true;
                    }
                    c if at_item && id.is_empty() && c.is_whitespace() => {}
                    c if at_item && depth == 0 && (c.is_alphanumeric() || c == '_') => id.push(c),
                    c if at_item && !id.is_empty() && !(c.is_alphanumeric() || c == '_') => {
                        found.insert(std::mem::take(&mut id));
                        at_item = false;
                    }
                    _ => {}
                }
            }
            if !id.is_empty() {
                found.insert(id);
            }
        } else {
            let id: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if !id.is_empty() {
                found.insert(id);
            }
        }
    }
    found
}

/// A cycle in `graph`, if there is one (depth-first search).
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for m in graph.get(n).into_iter().flatten() {
            match state.get(m.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = stack.iter().position(|s| s == m).unwrap_or(0);
                    let mut cycle = stack[start..].to_vec();
                    cycle.push(m.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(m, graph, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            let mut stack = Vec::new();
            if let Some(c) = visit(n, graph, &mut state, &mut stack) {
                return Some(c);
            }
        }
    }
    None
}

/// `src/a/b.rs` -> ("a", "b"); `src/a/mod.rs` -> ("a", "mod"); `src/a.rs` -> ("a", "").
fn module_of(path: &Path) -> (String, String) {
    let rel = path.strip_prefix(src()).expect("under src");
    let parts: Vec<String> = rel
        .iter()
        .map(|p| p.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    match parts.as_slice() {
        [top] => (top.clone(), String::new()),
        [top, file, ..] => (top.clone(), file.clone()),
        [] => (String::new(), String::new()),
    }
}

struct Source {
    path: PathBuf,
    code: String,
    non_test_lines: usize,
}

fn sources() -> Vec<Source> {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    files
        .into_iter()
        .map(|path| {
            let text = fs::read_to_string(&path).expect("read a source file");
            let code = non_test_code(&text);
            Source {
                path,
                non_test_lines: code.len(),
                code: code.join("\n"),
            }
        })
        .collect()
}

#[test]
fn no_file_has_more_than_1000_non_test_lines() {
    let all = sources();
    assert!(all.len() > 20, "found only {} files under src", all.len());
    let long: Vec<_> = all
        .iter()
        .filter(|s| s.non_test_lines > MAX_NON_TEST_LINES)
        .map(|s| format!("{} ({} lines)", s.path.display(), s.non_test_lines))
        .collect();
    assert!(long.is_empty(), "too long: {long:?}");
}

#[test]
fn the_test_module_stripper_and_path_finder_do_what_they_say() {
    let text = "use crate::a::X;\n// crate::b in a comment\n#[cfg(test)]\nmod tests {\n    use crate::c;\n}\nfn f() { crate::d::g(); }\n";
    let code = non_test_code(text).join("\n");
    assert_eq!(
        paths_after(&code, "crate"),
        ["a", "d"].iter().map(|s| s.to_string()).collect()
    );
    assert_eq!(
        paths_after("use crate::{e::F, g, h::{I, J}};", "crate"),
        ["e", "g", "h"].iter().map(|s| s.to_string()).collect()
    );
    let mut g = BTreeMap::new();
    g.insert("x".to_string(), BTreeSet::from(["y".to_string()]));
    g.insert("y".to_string(), BTreeSet::from(["x".to_string()]));
    assert!(find_cycle(&g).is_some());
    g.insert("y".to_string(), BTreeSet::new());
    assert!(find_cycle(&g).is_none());
}

/// The top-level module graph, from `crate::m` paths outside tests.
fn top_level_graph(all: &[Source]) -> BTreeMap<String, BTreeSet<String>> {
    let modules: BTreeSet<String> = all
        .iter()
        .map(|s| module_of(&s.path).0)
        .filter(|m| m != "lib")
        .collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> = modules
        .iter()
        .map(|m| (m.clone(), BTreeSet::new()))
        .collect();
    for s in all {
        let (top, _) = module_of(&s.path);
        if top == "lib" {
            continue;
        }
        for dep in paths_after(&s.code, "crate") {
            if dep != top && modules.contains(&dep) {
                graph.entry(top.clone()).or_default().insert(dep);
            }
        }
    }
    graph
}

#[test]
fn no_import_cycle_between_modules_or_between_the_files_of_one() {
    let all = sources();
    let graph = top_level_graph(&all);
    assert!(graph.len() > 10, "{graph:?}");
    assert_eq!(find_cycle(&graph), None, "top-level modules: {graph:?}");
    // Inside each folder: file -> sibling through `super::x`, `crate::top::x`.
    let mut folders: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for s in &all {
        let (top, file) = module_of(&s.path);
        if file.is_empty() || file == "mod" {
            continue;
        }
        let deps = folders.entry(top.clone()).or_default();
        deps.entry(file.clone()).or_default();
        let mut found = paths_after(&s.code, "super");
        found.extend(paths_after(&s.code, &format!("crate::{top}")));
        for dep in found {
            if dep != file {
                deps.entry(file.clone()).or_default().insert(dep);
            }
        }
    }
    for (folder, graph) in &mut folders {
        let files: BTreeSet<String> = graph.keys().cloned().collect();
        for deps in graph.values_mut() {
            deps.retain(|d| files.contains(d));
        }
        assert_eq!(find_cycle(graph), None, "files of src/{folder}/: {graph:?}");
    }
    assert!(folders.len() >= 5, "module folders: {:?}", folders.keys());
}

#[test]
fn the_layer_list_names_every_module_and_each_uses_only_those_before_it() {
    let all = sources();
    let graph = top_level_graph(&all);
    let lib = fs::read_to_string(src().join("lib.rs")).expect("read lib.rs");
    let layers = lib
        .split("# Layers")
        .nth(1)
        .expect("lib.rs has a # Layers section");
    // Its bullets: "//! - [`name`]:" or "//! - `name` (...):".
    let order: Vec<String> = layers
        .lines()
        .filter_map(|l| l.strip_prefix("//! - "))
        .filter_map(|l| {
            let l = l.trim_start_matches('[').trim_start_matches('`');
            let name: String = l
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            (!name.is_empty()).then_some(name)
        })
        .collect();
    let listed: BTreeSet<String> = order.iter().cloned().collect();
    let modules: BTreeSet<String> = graph.keys().cloned().collect();
    assert_eq!(listed, modules, "layer list {order:?}");
    for (i, m) in order.iter().enumerate() {
        for dep in &graph[m] {
            let j = order.iter().position(|x| x == dep).unwrap_or(usize::MAX);
            assert!(j < i, "{m} (layer {i}) uses {dep}, listed after it");
        }
    }
}
