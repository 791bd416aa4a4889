//! The layers hold: core (the math, the detectors, the codec) → runtime (config, daemon) →
//! offline (datasets, metrics, replay, reports, simulator, training) → shell (the command line,
//! `src/cli/`, the binary's own package). A library file may use its own layer and those before
//! it, never one after; the library does not name clap; and no two library files use each
//! other, directly or around a circle.
//!
//! Read from the sources: a file's dependencies are the `crate::…` and `super::…` paths it
//! names outside comments, string literals and its unit tests, resolved to the longest module
//! path that is a file. What this does not read, said plainly:
//! - a parent's relative paths to the children it declares (`mod x;` … `x::f()`): a module and
//!   its own children may use each other (the parent holds what the children share, the
//!   children do its work), so that pair is not counted as a circle, and a circle that goes
//!   through such a parent → child step is not seen;
//! - `/* */` comments and raw strings (none in the library outside tests today);
//! - the command line's files as users: they may use anything of the library, and their
//!   `crate::` is the binary's root, not the library's.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const SRC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/src");

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Layer {
    Core,
    Runtime,
    Offline,
    Shell,
}

/// The layer of a module path (`["detector", "train", "loss"]`).
fn layer(module: &[String]) -> Layer {
    let m: Vec<&str> = module.iter().map(String::as_str).collect();
    match m.as_slice() {
        ["cli", ..] => Layer::Shell,
        ["dataset" | "eval" | "replay" | "report" | "sim", ..] => Layer::Offline,
        ["detector", "score" | "grid" | "train", ..] => Layer::Offline,
        ["covariance", "train", ..] => Layer::Offline,
        ["daemon" | "config", ..] => Layer::Runtime,
        _ => Layer::Core,
    }
}

struct File {
    path: PathBuf,
    module: Vec<String>,
    /// The code without comments, string contents or unit tests.
    code: String,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn module_of(path: &Path) -> Vec<String> {
    let rel = path.strip_prefix(SRC).expect("under src");
    let mut m: Vec<String> = rel
        .with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if matches!(m.last().map(String::as_str), Some("mod" | "lib")) {
        m.pop();
    }
    m
}

/// Comments, the contents of string and char literals and `#[cfg(test)] mod tests { … }`
/// removed.
fn strip(text: &str) -> String {
    let text = match text.find("#[cfg(test)]\nmod tests {") {
        Some(i) => &text[..i],
        None => text,
    };
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < c.len() {
        match c[i] {
            '/' if c.get(i + 1) == Some(&'/') => {
                while i < c.len() && c[i] != '\n' {
                    i += 1;
                }
                continue;
            }
            // A char literal ('"', '\'', '\\'), not a lifetime.
            '\'' if c.get(i + 1) == Some(&'\\') => {
                i += 3;
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
            }
            '\'' if c.get(i + 2) == Some(&'\'') => i += 2,
            '"' => {
                out.push('"');
                i += 1;
                while i < c.len() && c[i] != '"' {
                    i += if c[i] == '\\' { 2 } else { 1 };
                }
                out.push('"');
            }
            ch => out.push(ch),
        }
        i += 1;
    }
    out
}

fn load() -> Vec<File> {
    let mut paths = Vec::new();
    rust_files(Path::new(SRC), &mut paths);
    paths.sort();
    paths
        .into_iter()
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
            // Unit-test files are part of the module they test, not a layer of their own.
            !matches!(name.as_deref(), Some(n) if n == "tests.rs" || n.starts_with("tests_") || n.ends_with("_tests.rs"))
        })
        .map(|path| {
            let text = std::fs::read_to_string(&path).expect("readable source");
            File {
                module: module_of(&path),
                code: strip(&text),
                path,
            }
        })
        .collect()
}

/// The module paths `code` names: `crate::a::b`, `super::c`, and the first segment of each
/// member of a braced group (`crate::a::{b, c::d}`, `super::{e, f}`), relative to `module`.
fn named_paths(code: &str, module: &[String]) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    for (start, prefix) in code
        .match_indices("crate::")
        .chain(code.match_indices("super::"))
    {
        // Not the tail of a longer path (`super::super::x` is read from its first `super`).
        let before = &code[..start];
        if before.ends_with(|c: char| ident(c)) || before.ends_with("::") {
            continue;
        }
        let mut base: Vec<String> = if prefix == "super::" {
            module[..module.len().saturating_sub(1)].to_vec()
        } else {
            Vec::new()
        };
        let mut rest = &code[start + prefix.len()..];
        loop {
            if let Some(group) = rest.strip_prefix('{') {
                // Up to the matching brace; members split at depth 0.
                let (mut depth, mut end) = (0usize, group.len());
                for (k, c) in group.char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' if depth == 0 => {
                            end = k;
                            break;
                        }
                        '}' => depth -= 1,
                        _ => {}
                    }
                }
                let (mut depth, mut from) = (0usize, 0);
                let inner = &group[..end];
                let mut members = Vec::new();
                for (k, c) in inner.char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' => depth = depth.saturating_sub(1),
                        ',' if depth == 0 => {
                            members.push(&inner[from..k]);
                            from = k + 1;
                        }
                        _ => {}
                    }
                }
                members.push(&inner[from..]);
                for m in members {
                    let first: String = m.trim().chars().take_while(|&c| ident(c)).collect();
                    if first.starts_with(|c: char| c.is_ascii_lowercase()) && first != "self" {
                        let mut p = base.clone();
                        p.push(first);
                        out.push(p);
                    }
                }
                break;
            }
            let seg_len = rest.find(|c: char| !ident(c)).unwrap_or(rest.len());
            let seg = &rest[..seg_len];
            if seg.is_empty() || seg == "self" {
                break;
            }
            if seg == "super" {
                base.pop();
            } else {
                base.push(seg.to_string());
            }
            match rest[seg_len..].strip_prefix("::") {
                Some(more) => rest = more,
                None => break,
            }
        }
        out.push(base);
    }
    out
}

/// File index → the indices of the files it uses.
fn graph(files: &[File]) -> BTreeMap<usize, BTreeSet<usize>> {
    let by_module: BTreeMap<&[String], usize> = files
        .iter()
        .enumerate()
        .map(|(i, f)| (f.module.as_slice(), i))
        .collect();
    let mut g = BTreeMap::new();
    for (i, f) in files.iter().enumerate() {
        let mut deps = BTreeSet::new();
        if layer(&f.module) == Layer::Shell {
            g.insert(i, deps);
            continue;
        }
        for p in named_paths(&f.code, &f.module) {
            let target = (1..=p.len())
                .rev()
                .find_map(|k| by_module.get(&p[..k]).copied());
            if let Some(t) = target {
                if t != i {
                    deps.insert(t);
                }
            }
        }
        g.insert(i, deps);
    }
    g
}

fn name(f: &File) -> String {
    f.path
        .strip_prefix(SRC)
        .unwrap_or(&f.path)
        .display()
        .to_string()
}

#[test]
fn no_file_uses_a_later_layer() {
    let files = load();
    assert!(files.len() > 50, "found only {} source files", files.len());
    let g = graph(&files);
    let mut wrong = Vec::new();
    for (i, deps) in &g {
        let from = layer(&files[*i].module);
        for d in deps {
            let to = layer(&files[*d].module);
            // The command line is the binary's: no library file may name it.
            if to > from {
                wrong.push(format!(
                    "{} ({from:?}) uses {} ({to:?})",
                    name(&files[*i]),
                    name(&files[*d])
                ));
            }
        }
    }
    assert!(wrong.is_empty(), "layers crossed:\n{}", wrong.join("\n"));
}

#[test]
fn the_library_does_not_know_the_command_line() {
    let files = load();
    let wrong: Vec<String> = files
        .iter()
        .filter(|f| layer(&f.module) != Layer::Shell)
        .filter(|f| ["clap::", "indicatif::"].iter().any(|w| f.code.contains(w)))
        .map(name)
        .collect();
    assert!(
        wrong.is_empty(),
        "clap or indicatif in the library: {wrong:?}"
    );
}

/// The strongly connected components of more than one node (Tarjan, iteratively), each sorted.
fn circles(g: &BTreeMap<usize, BTreeSet<usize>>, n: usize) -> Vec<Vec<usize>> {
    let (mut index, mut low) = (vec![usize::MAX; n], vec![0; n]);
    let (mut on_stack, mut stack, mut next) = (vec![false; n], Vec::new(), 0);
    let edges = |v: usize| -> Vec<usize> {
        g.get(&v)
            .map_or(Vec::new(), |d| d.iter().copied().collect())
    };
    let mut out = Vec::new();
    for root in 0..n {
        if index[root] != usize::MAX {
            continue;
        }
        let mut work: Vec<(usize, Vec<usize>)> = Vec::new();
        index[root] = next;
        low[root] = next;
        next += 1;
        stack.push(root);
        on_stack[root] = true;
        work.push((root, edges(root)));
        while let Some((v, todo)) = work.last_mut() {
            let v = *v;
            if let Some(w) = todo.pop() {
                if index[w] == usize::MAX {
                    index[w] = next;
                    low[w] = next;
                    next += 1;
                    stack.push(w);
                    on_stack[w] = true;
                    work.push((w, edges(w)));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
                continue;
            }
            work.pop();
            if let Some((parent, _)) = work.last() {
                low[*parent] = low[*parent].min(low[v]);
            }
            if low[v] == index[v] {
                let mut comp = Vec::new();
                while let Some(w) = stack.pop() {
                    on_stack[w] = false;
                    comp.push(w);
                    if w == v {
                        break;
                    }
                }
                if comp.len() > 1 {
                    comp.sort();
                    out.push(comp);
                }
            }
        }
    }
    out
}

#[test]
fn no_two_files_depend_on_each_other() {
    let files = load();
    let found: Vec<String> = circles(&graph(&files), files.len())
        .iter()
        .map(|c| {
            c.iter()
                .map(|&i| name(&files[i]))
                .collect::<Vec<_>>()
                .join(" <-> ")
        })
        .collect();
    assert!(
        found.is_empty(),
        "dependency circles:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_circle_search_finds_two_and_three_file_circles_and_nothing_else() {
    let g = |edges: &[(usize, usize)]| {
        let mut g: BTreeMap<usize, BTreeSet<usize>> = BTreeMap::new();
        for &(a, b) in edges {
            g.entry(a).or_default().insert(b);
        }
        g
    };
    // 0 <-> 1; 2 -> 3 -> 4 -> 2; 5 -> 0 and 4 -> 6 lead into or out of circles without one.
    let found = circles(
        &g(&[(0, 1), (1, 0), (2, 3), (3, 4), (4, 2), (5, 0), (4, 6)]),
        7,
    );
    let mut found = found;
    found.sort();
    assert_eq!(found, vec![vec![0, 1], vec![2, 3, 4]]);
    assert!(
        circles(&g(&[(0, 1), (1, 2), (0, 2)]), 3).is_empty(),
        "a DAG has none"
    );
}

#[test]
fn the_checker_sees_paths_and_circles() {
    let m: Vec<String> = vec!["detector".into(), "train".into(), "loss".into()];
    let paths = named_paths(
        "use super::data::{window, TrainSeq};\nuse crate::nav::{imu::X, still};\nuse super::{augment, TrainConfig};\nuse crate::{eval::{self, slip}, text};\nlet f = super::super::grid::search;",
        &m,
    );
    let want: Vec<Vec<String>> = [
        vec!["nav", "imu"],
        vec!["nav", "still"],
        vec!["nav"],
        vec!["detector", "train", "data", "window"],
        vec!["detector", "train", "data"],
        vec!["detector", "train", "augment"],
        vec!["detector", "train"],
        vec!["eval"],
        vec!["text"],
        vec![],
        vec!["detector", "grid", "search"],
    ]
    .iter()
    .map(|p| p.iter().map(|s| s.to_string()).collect())
    .collect();
    let mut got = paths.clone();
    got.sort();
    let mut want_sorted = want.clone();
    want_sorted.sort();
    // "crate::sim" inside a string is not a path once stripped.
    let stripped = named_paths(
        &strip("let s = \"crate::sim \\\" crate::x\"; let q = '\"'; // crate::eval"),
        &m,
    );
    assert!(stripped.is_empty(), "{stripped:?}");
    assert_eq!(got, want_sorted);
    assert_eq!(layer(&m), Layer::Offline);
    assert_eq!(layer(&["nav".to_string(), "iekf".to_string()]), Layer::Core);
}
