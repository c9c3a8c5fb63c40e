//! The dependency rules of ARCHITECTURE.md, held by a test (as rust-analyzer's `tidy`): the 1 kHz side
//! (`rt`, `io`, `sim`) never names the service side, `io` never names `rt`, and no folder's modules import
//! each other in a circle. Only non-test code counts: a file's text before its first `#[cfg(test)]`, and no
//! `tests.rs` / `tests/` file (test modules may build their fixtures from a parsed config).

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every `.rs` file below `dir`, test files left out.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                if p.file_name().is_some_and(|n| n != "tests") {
                    stack.push(p);
                }
            } else if p.extension().is_some_and(|x| x == "rs")
                && p.file_name().is_some_and(|n| n != "tests.rs")
            {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The file's code before its test module, comment lines dropped.
fn code(path: &Path) -> String {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let body = text.split("#[cfg(test)]").next().unwrap_or_default();
    body.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Files below `src/<folder>` whose non-test code names `needle`.
fn naming(folder: &str, needle: &str) -> Vec<String> {
    sources(&src().join(folder))
        .into_iter()
        .filter(|p| code(p).contains(needle))
        .map(|p| p.strip_prefix(src()).unwrap_or(&p).display().to_string())
        .collect()
}

#[test]
fn the_1khz_side_never_names_the_service_side() {
    for folder in ["rt", "io", "sim"] {
        let up = naming(folder, "crate::service");
        assert!(up.is_empty(), "src/{folder} imports crate::service: {up:?}");
    }
}

#[test]
fn io_never_names_rt() {
    let up = naming("io", "crate::rt");
    assert!(up.is_empty(), "src/io imports crate::rt: {up:?}");
}

/// The module path of a folder below src (`service/config` → `crate::service::config`).
fn module_path(folder: &Path) -> String {
    let rel = folder.strip_prefix(src()).unwrap_or(folder);
    std::iter::once("crate".to_string())
        .chain(rel.iter().map(|c| c.to_string_lossy().into_owned()))
        .collect::<Vec<_>>()
        .join("::")
}

/// The sibling modules of `folder` and which of them each one's non-test code names (by its crate path,
/// or by `super::` from a file directly in the folder).
fn sibling_imports(folder: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let prefix = module_path(folder);
    let Ok(entries) = fs::read_dir(folder) else {
        return BTreeMap::new();
    };
    let mut modules: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    for e in entries.flatten() {
        let p = e.path();
        let name = p.file_stem().map(|s| s.to_string_lossy().into_owned());
        match name {
            Some(n) if n == "mod" || n == "tests" || n == "main" || n == "lib" => {}
            Some(n) if p.is_dir() => modules.entry(n).or_default().extend(sources(&p)),
            Some(n) if p.extension().is_some_and(|x| x == "rs") => {
                modules.entry(n).or_default().push(p)
            }
            _ => {}
        }
    }
    let names: Vec<String> = modules.keys().cloned().collect();
    let mut graph = BTreeMap::new();
    for (m, files) in &modules {
        let mut uses = BTreeSet::new();
        for f in files {
            let text = code(f);
            let direct = f.parent() == Some(folder);
            for other in names.iter().filter(|o| *o != m) {
                let by_path = [
                    format!("{prefix}::{other}::"),
                    format!("{prefix}::{other};"),
                ]
                .iter()
                .any(|n| text.contains(n.as_str()));
                let by_super = direct
                    && [format!("super::{other}::"), format!("super::{other};")]
                        .iter()
                        .any(|n| text.contains(n.as_str()));
                let by_group = text.contains(&format!("{prefix}::{{")) && {
                    // `use crate::x::{a, b}`: the names inside the braces.
                    text.split(&format!("{prefix}::{{"))
                        .skip(1)
                        .filter_map(|rest| rest.split('}').next())
                        .any(|inside| inside.split([',', ' ', '\n']).any(|w| w == other))
                };
                if by_path || by_super || by_group {
                    uses.insert(other.clone());
                }
            }
        }
        graph.insert(m.clone(), uses);
    }
    graph
}

/// A circle in `graph`, as the modules on it, if there is one.
fn circle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == n) {
            return Some(path[i..].to_vec());
        }
        if done.contains(n) {
            return None;
        }
        path.push(n.to_string());
        for next in graph.get(n).into_iter().flatten() {
            if let Some(c) = visit(next, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(n.to_string());
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|n| visit(n, graph, &mut Vec::new(), &mut done))
}

fn folders(dir: &Path, out: &mut Vec<PathBuf>) {
    out.push(dir.to_path_buf());
    if let Ok(entries) = fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() && p.file_name().is_some_and(|n| n != "tests" && n != "bin") {
                folders(&p, out);
            }
        }
    }
}

#[test]
fn no_folder_imports_itself_in_a_circle() {
    let mut all = Vec::new();
    folders(&src(), &mut all);
    let circles: Vec<String> = all
        .iter()
        .filter_map(|f| circle(&sibling_imports(f)).map(|c| format!("{}: {c:?}", f.display())))
        .collect();
    assert!(circles.is_empty(), "import circles: {circles:#?}");
}

#[test]
fn the_circle_finder_finds_a_circle() {
    let g: BTreeMap<String, BTreeSet<String>> = [
        ("a", vec!["b"]),
        ("b", vec!["c"]),
        ("c", vec!["a"]),
        ("d", vec![]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.into_iter().map(String::from).collect()))
    .collect();
    assert_eq!(
        circle(&g),
        Some(vec!["a".to_string(), "b".to_string(), "c".to_string()])
    );
    let mut acyclic = g.clone();
    acyclic.insert("c".into(), BTreeSet::new());
    assert_eq!(circle(&acyclic), None);
}
