//! One direction of dependencies: no part of the crate imports, through any chain of imports,
//! a part that imports it back — neither between the top-level modules (geometry, remap,
//! media, pipeline, …) nor between the files of one module's directory (`remap/lut.rs`,
//! `remap/packed.rs`, …; a subdirectory counts as one node of its parent's directory and has
//! its own check).
//!
//! How references are found: every `.rs` file under `src/` is read (not `main.rs`: the binary
//! is another crate, its `crate` is not this one); comments, string and character literals and
//! `#[cfg(test)] mod … { … }` blocks are dropped; every path that starts with `crate::`,
//! `super::`, `self::` or the name of a child module is collected, `use` trees with groups
//! included (`use super::{a::X, b::{Y, Z}}`, `use crate::{a, b::c}`, `{self, …}`, `as`). A
//! path resolves to the file of the longest prefix that names a module (a file, or an inline
//! `mod name { … }` of a file), then through that module's `pub use` re-exports:
//! `crate::remap::Entry` is `remap/entry.rs` when `remap/mod.rs` says `pub use entry::Entry`.
//! A re-export in a `mod.rs` or `lib.rs` is the module's facade, not a dependency of it; a
//! re-export in any other file is both.
//!
//! The same reader checks the code's shape (#26): no file of `src/` over 900 lines, no function
//! over 80, and few `json!` literals left (ledger bodies and documents are types).
//!
//! A cycle that must be lived with for a while can be listed in [`KNOWN_TOP_LEVEL_CYCLES`] or
//! [`KNOWN_FILE_CYCLES`] (both empty now): a cycle not in those lists fails, and so does an
//! entry of those lists that no longer is a cycle. Run with `--nocapture` to see the report.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::Path;

/// Cycles between top-level modules to be lived with for a while: each entry is the set of
/// modules of one cycle (a strongly connected component), sorted. Keep it empty.
const KNOWN_TOP_LEVEL_CYCLES: &[&[&str]] = &[];

/// Cycles between the files of one module's directory to be lived with for a while:
/// (directory under `src/`, the set of files or `subdirectory/` of one cycle, sorted). Keep it
/// empty.
const KNOWN_FILE_CYCLES: &[(&str, &[&str])] = &[];

// ---------------------------------------------------------------------------------------------
// Tokens

#[derive(Debug, Clone)]
struct Tok {
    text: String,
    line: usize,
    ident: bool,
}

impl Tok {
    fn is(&self, s: &str) -> bool {
        self.text == s
    }
}

fn is_ident_start(c: char) -> bool {
    c == '_' || c.is_alphabetic()
}

fn is_ident_char(c: char) -> bool {
    c == '_' || c.is_alphanumeric()
}

/// The tokens of `src` that can matter to a path: identifiers, `::` and single punctuation.
/// Comments, literals, lifetimes and numbers leave nothing (a number leaves `0`).
fn lex(src: &str) -> Vec<Tok> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0usize, 1usize);
    let at = |k: usize| c.get(k).copied().unwrap_or('\0');
    while i < c.len() {
        let ch = c[i];
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    line += (c[i] == '\n') as usize;
                    i += 1;
                }
            }
        } else if ch == '"' {
            i = skip_string(&c, i, &mut line);
        } else if ch == '\'' {
            if at(i + 1) == '\\' {
                // An escaped character literal: to the closing quote.
                i += 2;
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if at(i + 2) == '\'' {
                i += 3;
            } else {
                // A lifetime or a label.
                i += 1;
                while i < c.len() && is_ident_char(c[i]) {
                    i += 1;
                }
            }
        } else if is_ident_start(ch) {
            let start = i;
            while i < c.len() && is_ident_char(c[i]) {
                i += 1;
            }
            let word: String = c[start..i].iter().collect();
            if (word == "r" || word == "br") && (at(i) == '"' || at(i) == '#') {
                let mut hashes = 0;
                while at(i + hashes) == '#' {
                    hashes += 1;
                }
                if at(i + hashes) == '"' {
                    i = skip_raw_string(&c, i + hashes + 1, hashes, &mut line);
                    continue;
                }
                if word == "r" && hashes == 1 && is_ident_start(at(i + 1)) {
                    // A raw identifier, r#name.
                    let s = i + 1;
                    i = s;
                    while i < c.len() && is_ident_char(c[i]) {
                        i += 1;
                    }
                    out.push(Tok { text: c[s..i].iter().collect(), line, ident: true });
                    continue;
                }
            }
            if word == "b" && at(i) == '"' {
                i = skip_string(&c, i, &mut line);
                continue;
            }
            if word == "b" && at(i) == '\'' {
                i += if at(i + 1) == '\\' { 4 } else { 3 };
                while i < c.len() && c[i - 1] != '\'' {
                    i += 1;
                }
                continue;
            }
            out.push(Tok { text: word, line, ident: true });
        } else if ch.is_ascii_digit() {
            while i < c.len() && (is_ident_char(c[i]) || c[i] == '.' && at(i + 1).is_ascii_digit()) {
                i += 1;
            }
            out.push(Tok { text: "0".into(), line, ident: false });
        } else if ch == ':' && at(i + 1) == ':' {
            out.push(Tok { text: "::".into(), line, ident: false });
            i += 2;
        } else {
            out.push(Tok { text: ch.to_string(), line, ident: false });
            i += 1;
        }
    }
    out
}

/// Past the string literal whose opening quote is at `i`.
fn skip_string(c: &[char], mut i: usize, line: &mut usize) -> usize {
    i += 1;
    while i < c.len() {
        match c[i] {
            '\\' => i += 2,
            '"' => return i + 1,
            ch => {
                *line += (ch == '\n') as usize;
                i += 1;
            }
        }
    }
    i
}

/// Past the raw string whose body starts at `i`, closed by `"` and `hashes` times `#`.
fn skip_raw_string(c: &[char], mut i: usize, hashes: usize, line: &mut usize) -> usize {
    while i < c.len() {
        if c[i] == '"' && (0..hashes).all(|k| c.get(i + 1 + k) == Some(&'#')) {
            return i + 1 + hashes;
        }
        *line += (c[i] == '\n') as usize;
        i += 1;
    }
    i
}

/// The index past the bracket group that opens at `i` (`(`, `[` or `{`).
fn skip_group(toks: &[Tok], mut i: usize) -> usize {
    let mut depth = 0i32;
    while i < toks.len() {
        match toks[i].text.as_str() {
            "(" | "[" | "{" => depth += 1,
            ")" | "]" | "}" => {
                depth -= 1;
                if depth == 0 {
                    return i + 1;
                }
            }
            _ => {}
        }
        i += 1;
    }
    i
}

/// The tokens without `#[cfg(test)] mod name { … }` (and `#[cfg(test)] mod name;`).
fn strip_test_modules(toks: Vec<Tok>) -> Vec<Tok> {
    let is = |i: usize, s: &str| toks.get(i).is_some_and(|t| t.is(s));
    let mut out = Vec::with_capacity(toks.len());
    let mut i = 0;
    while i < toks.len() {
        let cfg_test = ["#", "[", "cfg", "(", "test", ")", "]"].iter().enumerate().all(|(k, s)| is(i + k, s));
        if cfg_test {
            let mut j = i + 7;
            while is(j, "#") && is(j + 1, "[") {
                j = skip_group(&toks, j + 1);
            }
            if is(j, "pub") {
                j += 1;
                if is(j, "(") {
                    j = skip_group(&toks, j);
                }
            }
            if is(j, "mod") && toks.get(j + 1).is_some_and(|t| t.ident) {
                if is(j + 2, "{") {
                    i = skip_group(&toks, j + 2);
                    continue;
                }
                if is(j + 2, ";") {
                    i = j + 3;
                    continue;
                }
            }
        }
        out.push(toks[i].clone());
        i += 1;
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Paths

/// One path of a `use` tree or an expression: its segments as written, the name it binds
/// (a `use` leaf) and whether it is a glob.
#[derive(Debug, Clone)]
struct Leaf {
    path: Vec<String>,
    binds: Option<String>,
    glob: bool,
}

/// Parses the path or `use` tree at `i` below `prefix`; returns the index past it.
fn tree(toks: &[Tok], mut i: usize, mut prefix: Vec<String>, leaves: &mut Vec<Leaf>) -> usize {
    // True at the first segment of a path or of a group's item.
    let mut first = true;
    loop {
        let Some(t) = toks.get(i) else {
            if !prefix.is_empty() {
                leaves.push(Leaf { binds: prefix.last().cloned(), path: prefix, glob: false });
            }
            return i;
        };
        if t.is("{") {
            i += 1;
            while i < toks.len() && !toks[i].is("}") {
                let before = i;
                i = tree(toks, i, prefix.clone(), leaves);
                if toks.get(i).is_some_and(|t| t.is(",")) {
                    i += 1;
                } else if i == before {
                    // Not part of a tree: step over it.
                    i += 1;
                }
            }
            return i + 1;
        }
        if t.is("*") {
            leaves.push(Leaf { path: prefix, binds: None, glob: true });
            return i + 1;
        }
        if !t.ident {
            if !prefix.is_empty() {
                leaves.push(Leaf { binds: prefix.last().cloned(), path: prefix, glob: false });
            }
            return i;
        }
        // `{self}` or `{self as name}`: the group's prefix itself.
        let self_in_group = first && t.is("self") && !prefix.is_empty();
        if !self_in_group {
            prefix.push(t.text.clone());
        }
        i += 1;
        first = false;
        if !self_in_group && toks.get(i).is_some_and(|t| t.is("::")) {
            i += 1;
            continue;
        }
        let mut binds = prefix.last().cloned();
        if toks.get(i).is_some_and(|t| t.is("as")) {
            binds = toks.get(i + 1).map(|t| t.text.clone());
            i += 2;
        }
        leaves.push(Leaf { path: prefix, binds, glob: false });
        return i;
    }
}

// ---------------------------------------------------------------------------------------------
// The crate

/// A file of the crate: its path under `src/`, its module path, its tokens.
struct File {
    rel: String,
    module: Vec<String>,
    toks: Vec<Tok>,
}

impl File {
    /// `mod.rs` and `lib.rs` files: their re-exports are the module's facade.
    fn is_facade(&self) -> bool {
        self.rel == "lib.rs" || self.rel.ends_with("/mod.rs") || self.rel == "mod.rs"
    }
}

/// A reference of one file to another: where and as what.
#[derive(Debug, Clone)]
struct Evidence {
    line: usize,
    text: String,
}

struct Crate {
    files: Vec<File>,
    /// Every module (file or inline) and the file it is in.
    modules: BTreeMap<Vec<String>, usize>,
    /// (module, name) → the absolute path it re-exports.
    reexports: BTreeMap<(Vec<String>, String), Vec<String>>,
    /// File → file edges, with the first reference that makes each.
    edges: BTreeMap<(usize, usize), Evidence>,
}

fn module_of(rel: &str) -> Vec<String> {
    let mut parts: Vec<String> = rel.trim_end_matches(".rs").split('/').map(String::from).collect();
    if matches!(parts.last().map(String::as_str), Some("mod" | "lib")) {
        parts.pop();
    }
    parts
}

/// The inline modules of a file (`mod name { … }`), as paths below the file's module.
fn inline_modules(toks: &[Tok]) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    walk_modules(toks, |_, stack| {
        if !stack.is_empty() {
            out.push(stack.to_vec());
        }
    });
    out.sort();
    out.dedup();
    out
}

/// Calls `f(i, inline module stack)` for every token, tracking `mod name { … }` nesting.
fn walk_modules(toks: &[Tok], mut f: impl FnMut(usize, &[String])) {
    let mut stack: Vec<(String, i32)> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    let mut depth = 0i32;
    let mut pending: Option<String> = None;
    for i in 0..toks.len() {
        let t = &toks[i];
        if t.is("{") {
            depth += 1;
            if let Some(name) = pending.take() {
                stack.push((name.clone(), depth));
                names.push(name);
            }
        } else if t.is("}") {
            if stack.last().is_some_and(|(_, d)| *d == depth) {
                stack.pop();
                names.pop();
            }
            depth -= 1;
        }
        if t.is("mod") && toks.get(i + 1).is_some_and(|n| n.ident) && toks.get(i + 2).is_some_and(|n| n.is("{")) {
            pending = Some(toks[i + 1].text.clone());
        }
        f(i, &names);
    }
}

impl Crate {
    /// The crate from its files, `(path under src/, text)`.
    fn from_sources(sources: &[(String, String)]) -> Crate {
        let files: Vec<File> = sources
            .iter()
            .filter(|(rel, _)| rel != "main.rs")
            .map(|(rel, text)| File { rel: rel.clone(), module: module_of(rel), toks: strip_test_modules(lex(text)) })
            .collect();
        let mut modules = BTreeMap::new();
        for (k, f) in files.iter().enumerate() {
            modules.insert(f.module.clone(), k);
            for inner in inline_modules(&f.toks) {
                let mut m = f.module.clone();
                m.extend(inner);
                modules.entry(m).or_insert(k);
            }
        }
        let mut krate = Crate { files, modules, reexports: BTreeMap::new(), edges: BTreeMap::new() };
        let refs = krate.references();
        for (_, m, leaf, _, reexport) in &refs {
            if let (true, false, Some(name), Some(abs)) =
                (reexport, leaf.glob, &leaf.binds, krate.absolute(m, &leaf.path))
            {
                krate.reexports.insert((m.clone(), name.clone()), abs);
            }
        }
        for (from, m, leaf, line, reexport) in refs {
            if reexport && krate.files[from].is_facade() {
                continue;
            }
            let Some(abs) = krate.absolute(&m, &leaf.path) else { continue };
            let module = krate.resolve(&abs, 0);
            let Some(&to) = krate.modules.get(&module) else { continue };
            if to != from {
                let text = leaf.path.join("::") + if leaf.glob { "::*" } else { "" };
                krate.edges.entry((from, to)).or_insert(Evidence { line, text });
            }
        }
        krate
    }

    /// The crate under `src/`.
    fn read(src: &Path) -> Crate {
        let mut sources = Vec::new();
        let mut dirs = vec![src.to_path_buf()];
        while let Some(dir) = dirs.pop() {
            let mut entries: Vec<_> = std::fs::read_dir(&dir).expect("src/ is readable").flatten().collect();
            entries.sort_by_key(|e| e.path());
            for e in entries {
                let p = e.path();
                if p.is_dir() {
                    dirs.push(p);
                } else if p.extension().is_some_and(|x| x == "rs") {
                    let rel = p.strip_prefix(src).expect("under src").to_string_lossy().replace('\\', "/");
                    sources.push((rel, std::fs::read_to_string(&p).expect("a source file is text")));
                }
            }
        }
        Crate::from_sources(&sources)
    }

    /// Every path of every file: (file, module it is written in, the path, line, whether it
    /// is a leaf of a `pub use`).
    fn references(&self) -> Vec<(usize, Vec<String>, Leaf, usize, bool)> {
        let mut out = Vec::new();
        for (k, f) in self.files.iter().enumerate() {
            let toks = &f.toks;
            let mut skip_to = 0usize;
            walk_modules(toks, |i, inline| {
                if i < skip_to {
                    return;
                }
                let t = &toks[i];
                if !t.ident {
                    return;
                }
                let mut m = f.module.clone();
                m.extend(inline.iter().cloned());
                let prev = |b: usize| i.checked_sub(b).map(|p| toks[p].text.as_str());
                if t.is("use") {
                    let reexport = match prev(1) {
                        Some("pub") => true,
                        Some(")") => {
                            let mut p = i - 1;
                            while p > 0 && !toks[p].is("(") {
                                p -= 1;
                            }
                            p > 0 && toks[p - 1].is("pub")
                        }
                        _ => false,
                    };
                    let mut leaves = Vec::new();
                    let end = tree(toks, i + 1, Vec::new(), &mut leaves);
                    skip_to = end;
                    for leaf in leaves {
                        if self.starts_path(&m, &leaf.path) {
                            out.push((k, m.clone(), leaf, t.line, reexport));
                        }
                    }
                    return;
                }
                let next_is_path = toks.get(i + 1).is_some_and(|n| n.is("::"));
                let after_path = matches!(prev(1), Some("::" | "$" | "."));
                if next_is_path && !after_path && self.starts_path(&m, std::slice::from_ref(&t.text)) {
                    let mut leaves = Vec::new();
                    skip_to = tree(toks, i, Vec::new(), &mut leaves);
                    for leaf in leaves {
                        out.push((k, m.clone(), leaf, t.line, false));
                    }
                }
            });
        }
        out
    }

    /// True when `path` (as written in module `m`) starts inside this crate.
    fn starts_path(&self, m: &[String], path: &[String]) -> bool {
        let Some(first) = path.first() else { return false };
        matches!(first.as_str(), "crate" | "super" | "self") || {
            let mut child = m.to_vec();
            child.push(first.clone());
            self.modules.contains_key(&child)
        }
    }

    /// `path` as written in module `m`, from the crate root.
    fn absolute(&self, m: &[String], path: &[String]) -> Option<Vec<String>> {
        let first = path.first()?;
        let mut out = match first.as_str() {
            "crate" => return Some(path[1..].to_vec()),
            "self" => m.to_vec(),
            "super" => {
                let mut base = m.to_vec();
                let mut k = 0;
                while path.get(k).is_some_and(|s| s == "super") {
                    base.pop()?;
                    k += 1;
                }
                base.extend_from_slice(&path[k..]);
                return Some(base);
            }
            _ => {
                let mut base = m.to_vec();
                base.push(first.clone());
                if !self.modules.contains_key(&base) {
                    return None;
                }
                base
            }
        };
        out.extend_from_slice(&path[1..]);
        Some(out)
    }

    /// The module that defines what the absolute `path` names: its longest prefix that is a
    /// module, then through that module's re-exports.
    fn resolve(&self, path: &[String], depth: usize) -> Vec<String> {
        let mut k = path.len();
        while k > 0 && !self.modules.contains_key(&path[..k]) {
            k -= 1;
        }
        let m = path[..k].to_vec();
        if k < path.len() && depth < 16 {
            if let Some(target) = self.reexports.get(&(m.clone(), path[k].clone())) {
                let mut t = target.clone();
                t.extend_from_slice(&path[k + 1..]);
                return self.resolve(&t, depth + 1);
            }
        }
        m
    }
}

// ---------------------------------------------------------------------------------------------
// Graphs

/// A directed graph of named nodes, each edge with the reference that makes it.
#[derive(Default)]
struct Graph {
    nodes: BTreeSet<String>,
    edges: BTreeMap<String, BTreeMap<String, String>>,
}

impl Graph {
    fn add(&mut self, a: &str, b: &str, why: String) {
        self.nodes.insert(a.into());
        self.nodes.insert(b.into());
        if a != b {
            self.edges.entry(a.into()).or_default().entry(b.into()).or_insert(why);
        }
    }

    fn reach(&self, from: &str) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.to_string()];
        while let Some(n) = todo.pop() {
            for m in self.edges.get(&n).into_iter().flat_map(|e| e.keys()) {
                if seen.insert(m.clone()) {
                    todo.push(m.clone());
                }
            }
        }
        seen
    }

    /// The sets of nodes that reach each other (strongly connected components of two or more).
    fn cycles(&self) -> Vec<Vec<String>> {
        let reach: BTreeMap<&String, BTreeSet<String>> = self.nodes.iter().map(|n| (n, self.reach(n))).collect();
        let mut done = BTreeSet::new();
        let mut out = Vec::new();
        for n in &self.nodes {
            if done.contains(n) || !reach[n].contains(n) {
                continue;
            }
            let scc: Vec<String> =
                self.nodes.iter().filter(|m| reach[n].contains(*m) && reach[*m].contains(n)).cloned().collect();
            done.extend(scc.iter().cloned());
            out.push(scc);
        }
        out
    }

    /// A shortest cycle through the first node of `scc`, each step with its reference.
    fn cycle_path(&self, scc: &[String]) -> Vec<(String, String, String)> {
        let start = &scc[0];
        let inside: BTreeSet<&String> = scc.iter().collect();
        let mut back: BTreeMap<String, String> = BTreeMap::new();
        let mut queue = VecDeque::from([start.clone()]);
        while let Some(n) = queue.pop_front() {
            for m in self.edges.get(&n).into_iter().flat_map(|e| e.keys()) {
                if !inside.contains(m) || back.contains_key(m) {
                    continue;
                }
                back.insert(m.clone(), n.clone());
                if m == start {
                    queue.clear();
                    break;
                }
                queue.push_back(m.clone());
            }
        }
        let mut path = Vec::new();
        let mut at = start.clone();
        while let Some(prev) = back.get(&at) {
            path.push((prev.clone(), at.clone(), self.edges[prev][&at].clone()));
            at = prev.clone();
            if at == *start {
                break;
            }
        }
        path.reverse();
        path
    }

    /// The cycle through `scc` as text: `a → b → a`, then every import between the
    /// component's nodes, with its reference.
    fn describe(&self, scc: &[String]) -> String {
        let path = self.cycle_path(scc);
        let mut names: Vec<&str> = path.iter().map(|(a, _, _)| a.as_str()).collect();
        names.push(&scc[0]);
        let mut s = format!("{} (all of {} reach each other)", names.join(" → "), scc.join(", "));
        for a in scc {
            for (b, why) in self.edges.get(a).into_iter().flatten().filter(|(b, _)| scc.contains(b)) {
                s += &format!("\n      {a} → {b}: {why}");
            }
        }
        s
    }

    /// The nodes in an order where each comes after everything it imports (cycles aside).
    fn layers(&self) -> Vec<String> {
        let mut order = Vec::new();
        let mut placed = BTreeSet::new();
        while placed.len() < self.nodes.len() {
            let ready: Vec<String> = self
                .nodes
                .iter()
                .filter(|n| !placed.contains(*n))
                .filter(|n| self.edges.get(*n).is_none_or(|e| e.keys().all(|m| placed.contains(m))))
                .cloned()
                .collect();
            let Some(next) = ready.into_iter().next() else {
                let rest: Vec<&String> = self.nodes.iter().filter(|n| !placed.contains(*n)).collect();
                order.push(format!("then, in or above a cycle: {rest:?}"));
                break;
            };
            placed.insert(next.clone());
            order.push(next);
        }
        order
    }
}

impl Crate {
    fn why(&self, from: usize, to: usize) -> String {
        let e = &self.edges[&(from, to)];
        format!("src/{}:{} {} (in {})", self.files[from].rel, e.line, e.text, self.files[to].rel)
    }

    /// The graph of the top-level modules.
    fn top_level(&self) -> Graph {
        let mut g = Graph::default();
        for f in &self.files {
            if let Some(top) = f.module.first() {
                g.nodes.insert(top.clone());
            }
        }
        for &(a, b) in self.edges.keys() {
            if let (Some(x), Some(y)) = (self.files[a].module.first(), self.files[b].module.first()) {
                g.add(x, y, self.why(a, b));
            }
        }
        g
    }

    /// The directories of modules (`remap`, `remap/kernels`, …).
    fn directories(&self) -> Vec<String> {
        self.files
            .iter()
            .filter(|f| f.rel.ends_with("/mod.rs"))
            .map(|f| f.rel.trim_end_matches("/mod.rs").to_string())
            .collect()
    }

    /// The node of file `f` in directory `dir`: `name.rs`, `mod.rs` or `name/` (a
    /// subdirectory, all its files as one).
    fn node_in(&self, dir: &str, f: usize) -> Option<String> {
        let rest = self.files[f].rel.strip_prefix(dir)?.strip_prefix('/')?;
        Some(match rest.split_once('/') {
            Some((sub, _)) => format!("{sub}/"),
            None => rest.to_string(),
        })
    }

    /// The graph of the files of directory `dir`.
    fn files_of(&self, dir: &str) -> Graph {
        let mut g = Graph::default();
        for k in 0..self.files.len() {
            if let Some(n) = self.node_in(dir, k) {
                g.nodes.insert(n);
            }
        }
        for &(a, b) in self.edges.keys() {
            if let (Some(x), Some(y)) = (self.node_in(dir, a), self.node_in(dir, b)) {
                g.add(&x, &y, self.why(a, b));
            }
        }
        g
    }
}

fn the_crate() -> Crate {
    Crate::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

fn sorted(names: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    v.sort();
    v
}

/// Compares the cycles found with the known ones; the failures, as text.
fn check(label: &str, g: &Graph, known: &[Vec<String>], list: &str) -> Vec<String> {
    let found = g.cycles();
    let mut failures = Vec::new();
    for scc in &found {
        let is_known = known.contains(scc);
        println!("{label}: {} cycle {}", if is_known { "known" } else { "NEW" }, g.describe(scc));
        if !is_known {
            failures.push(format!("{label}: cycle {}", g.describe(scc)));
        }
    }
    for k in known {
        if !found.contains(k) {
            failures.push(format!("{label}: {k:?} is no longer a cycle: remove it from {list}"));
        }
    }
    failures
}

#[test]
fn no_cycle_between_top_level_modules() {
    let krate = the_crate();
    let g = krate.top_level();
    println!("top-level modules, each after what it imports: {}", g.layers().join(", "));
    let known: Vec<Vec<String>> = KNOWN_TOP_LEVEL_CYCLES.iter().map(|c| sorted(c)).collect();
    let failures = check("top level", &g, &known, "KNOWN_TOP_LEVEL_CYCLES");
    assert!(failures.is_empty(), "import cycles between top-level modules:\n  {}", failures.join("\n  "));
}

#[test]
fn no_cycle_between_the_files_of_a_module() {
    let krate = the_crate();
    let mut failures = Vec::new();
    for dir in krate.directories() {
        let g = krate.files_of(&dir);
        println!("{dir}/, each after what it imports: {}", g.layers().join(", "));
        let known: Vec<Vec<String>> =
            KNOWN_FILE_CYCLES.iter().filter(|(d, _)| *d == dir).map(|(_, c)| sorted(c)).collect();
        failures.extend(check(&format!("{dir}/"), &g, &known, "KNOWN_FILE_CYCLES"));
    }
    for (d, c) in KNOWN_FILE_CYCLES {
        if !krate.directories().iter().any(|x| x == d) {
            failures.push(format!("{d}/: {c:?} is listed, but there is no such directory"));
        }
    }
    assert!(failures.is_empty(), "import cycles between the files of a module:\n  {}", failures.join("\n  "));
}

/// `remap/` in particular holds no cycle, whatever the lists above say: table format below
/// its packed form, below the table build, below the kernels, below the sampler.
#[test]
fn remap_has_one_direction_of_dependencies() {
    let krate = the_crate();
    let dirs: Vec<String> =
        krate.directories().into_iter().filter(|d| d == "remap" || d.starts_with("remap/")).collect();
    assert!(!dirs.is_empty(), "no src/remap/");
    for dir in dirs {
        let g = krate.files_of(&dir);
        let cycles: Vec<String> = g.cycles().iter().map(|c| g.describe(c)).collect();
        assert!(cycles.is_empty(), "{dir}/ imports in a circle:\n  {}", cycles.join("\n  "));
    }
}

// ---------------------------------------------------------------------------------------------
// The reader itself, on small made-up crates.

fn made_up(files: &[(&str, &str)]) -> Crate {
    Crate::from_sources(&files.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>())
}

fn edge_names(k: &Crate) -> BTreeSet<(String, String)> {
    k.edges.keys().map(|&(a, b)| (k.files[a].rel.clone(), k.files[b].rel.clone())).collect()
}

#[test]
fn the_reader_follows_groups_reexports_and_relative_paths() {
    let k = made_up(&[
        ("lib.rs", "pub mod a; pub mod b; pub mod c; pub use c::Top;"),
        ("a/mod.rs", "mod x; mod y; mod z; pub use x::X; pub(crate) use y::{Y as Why, self};"),
        ("a/x.rs", "use super::{y::Y, z::{self}}; pub struct X;"),
        ("a/y.rs", "pub struct Y; fn f() { self::g(); Self::new(); }"),
        (
            "a/z.rs",
            "use crate::a::Why; // crate::b::Nothing\n /* use crate::b::B; */ fn s() -> &'static str { \"crate::b\" }",
        ),
        ("b/mod.rs", "use crate::{a::X, Top};\n#[cfg(test)]\nmod tests { use crate::a::x::*; }"),
        ("c.rs", "pub struct Top; fn f() { let _ = super::b::thing; let c = 'x'; let _ = r#\"super::a\"#; }"),
    ]);
    let expect: BTreeSet<(String, String)> = [
        ("a/x.rs", "a/y.rs"),
        ("a/x.rs", "a/z.rs"),
        ("a/z.rs", "a/y.rs"),
        ("b/mod.rs", "a/x.rs"),
        ("b/mod.rs", "c.rs"),
        ("c.rs", "b/mod.rs"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    assert_eq!(edge_names(&k), expect);
    // b → c → b, and nothing else, at the top level; none in a/.
    assert_eq!(k.top_level().cycles(), vec![vec!["b".to_string(), "c".to_string()]]);
    assert!(k.files_of("a").cycles().is_empty());
    let text = k.top_level().describe(&["b".to_string(), "c".to_string()]);
    assert!(text.starts_with("b → c → b"), "{text}");
}

#[test]
fn the_reader_finds_a_cycle_between_files_and_through_a_subdirectory() {
    let k = made_up(&[
        ("lib.rs", "pub mod r;"),
        ("r/mod.rs", "mod lut; mod simd; mod k;"),
        ("r/lut.rs", "pub struct Entry; fn f() { super::simd::go() }"),
        ("r/simd.rs", "use super::lut::Entry; pub fn go() {}"),
        ("r/k/mod.rs", "mod avx; pub use avx::run;"),
        ("r/k/avx.rs", "pub fn run() { super::super::lut::Entry; }"),
        ("r/plane.rs", "fn f() { super::k::run(); }"),
    ]);
    let g = k.files_of("r");
    assert_eq!(g.cycles(), vec![vec!["lut.rs".to_string(), "simd.rs".to_string()]]);
    assert!(g.edges["plane.rs"].contains_key("k/"), "a re-export through k/mod.rs is k/avx.rs");
    assert!(g.edges["k/"].contains_key("lut.rs"));
}

/// The workstation never shells out (SPEC §9, #16): no code of `src/serve/` outside its tests
/// names `std::process` or a `Command`, and the check itself sees one where there is one.
#[test]
fn the_workstation_starts_no_process() {
    let names_a_process = |src: &str| {
        let toks = strip_test_modules(lex(src));
        toks.iter().any(|t| t.is("Command"))
            || toks.windows(3).any(|w| w[0].is("std") && w[1].is("::") && w[2].is("process"))
    };
    assert!(names_a_process("fn f() { let _ = std::process::id(); }"));
    assert!(names_a_process("use std::process::Command as C;"));
    assert!(!names_a_process("#[cfg(test)]\nmod tests { fn t() { std::process::Command::new(\"x\"); } }"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/serve");
    let mut files = vec![root];
    let mut seen = 0;
    while let Some(p) = files.pop() {
        if p.is_dir() {
            files.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
        } else if p.extension().is_some_and(|e| e == "rs") {
            seen += 1;
            let src = std::fs::read_to_string(&p).unwrap();
            assert!(!names_a_process(&src), "{} starts a process", p.display());
        }
    }
    assert!(seen >= 5, "read {seen} files of src/serve/");
}

// ---------------------------------------------------------------------------------------------
// The code's shape (#26): files that hold one idea, functions that fit on a screen, ledger
// bodies and documents as types rather than `json!` literals.

/// The longest a function of `src/` may be, in lines from its `fn` to its closing brace
/// (functions of `#[cfg(test)]` modules are not counted).
const MAX_FUNCTION_LINES: usize = 80;

/// The longest a file of `src/` may be, in lines (tests included).
const MAX_FILE_LINES: usize = 900;

/// The most `json!` invocations `src/` may hold outside its tests.
const MAX_JSON_MACROS: usize = 68;

/// Functions over [`MAX_FUNCTION_LINES`] to be lived with for a while: (file under `src/`,
/// function name). A function over the limit not listed fails, and so does an entry that is no
/// longer over it. Keep it empty.
const KNOWN_LONG_FUNCTIONS: &[(&str, &str)] = &[
    ("calibrate/annotate.rs", "annotate"),
    ("calibrate/circle.rs", "find"),
    ("calibrate/lines.rs", "chains"),
    ("calibrate/lines.rs", "find"),
    ("calibrate/mod.rs", "calibrate"),
    ("calibrate/overlap.rs", "align"),
    ("calibrate/overlap.rs", "misalignment"),
    ("calibrate/plumb.rs", "fit"),
    ("calibrate/plumb.rs", "fit_kannala_brandt"),
    ("cluster/check.rs", "cross_check"),
    ("cmds/calibrate.rs", "camera_toml"),
    ("cmds/calibrate.rs", "json_report"),
    ("cmds/calibrate.rs", "text_report"),
    ("config.rs", "validate"),
    ("daemon/folder.rs", "flatten"),
    ("daemon/folder.rs", "run"),
    ("daemon/folder.rs", "work_on"),
    ("daemon/mod.rs", "run"),
    ("media/video.rs", "open"),
    ("pipeline/video.rs", "run"),
    ("pipeline/video.rs", "sink_thread"),
    ("provenance/proof.rs", "prove_frame"),
    ("remap/lut.rs", "build_within"),
    ("report/case.rs", "gather"),
    ("report/compose.rs", "processing"),
    ("report/compose.rs", "results"),
    ("report/describe.rs", "camera_facts"),
    ("report/describe.rs", "view_facts"),
    ("report/verdict.rs", "words"),
    ("serve/case.rs", "export"),
];

/// Files over [`MAX_FILE_LINES`] to be lived with for a while (under `src/`). Keep it empty.
const KNOWN_LONG_FILES: &[&str] = &["config.rs", "media/video.rs", "remap/lut.rs"];

/// Every `.rs` file under `src/`, as (path relative to `src/`, text).
fn sources() -> Vec<(String, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = Vec::new();
    let mut stack = vec![root.clone()];
    while let Some(p) = stack.pop() {
        if p.is_dir() {
            stack.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
        } else if p.extension().is_some_and(|e| e == "rs") {
            let rel = p.strip_prefix(&root).unwrap().to_string_lossy().replace('\\', "/");
            out.push((rel, std::fs::read_to_string(&p).unwrap()));
        }
    }
    out.sort();
    out
}

/// The functions of `src` with a body, outside test modules: (name, first line, lines).
fn functions(src: &str) -> Vec<(String, usize, usize)> {
    let toks = strip_test_modules(lex(src));
    let mut out = Vec::new();
    for i in 0..toks.len() {
        if !(toks[i].is("fn") && toks.get(i + 1).is_some_and(|t| t.ident)) {
            continue;
        }
        let mut depth = 0i32;
        let mut j = i + 2;
        while j < toks.len() {
            match toks[j].text.as_str() {
                "(" | "[" => depth += 1,
                ")" | "]" => depth -= 1,
                ";" if depth == 0 => break,
                "{" if depth == 0 => {
                    let end = skip_group(&toks, j) - 1;
                    out.push((toks[i + 1].text.clone(), toks[i].line, toks[end].line - toks[i].line + 1));
                    break;
                }
                _ => {}
            }
            j += 1;
        }
    }
    out
}

#[test]
fn the_shape_reader_measures_functions() {
    let src = "fn a() {\n  let s = \"}\";\n}\ntrait T { fn b(&self); }\nfn c<F: Fn(u8) -> u8>(f: F) -> [u8; 2] where F: Copy {\n\n  [f(1), 2]\n}\n#[cfg(test)]\nmod tests {\n fn d() {\n }\n}\n";
    let f = functions(src);
    assert_eq!(f, vec![("a".to_string(), 1, 3), ("c".to_string(), 5, 4)]);
}

#[test]
fn no_function_longer_than_a_screen() {
    let mut failures = Vec::new();
    let mut found = BTreeSet::new();
    let mut longest = Vec::new();
    for (rel, src) in sources() {
        for (name, line, n) in functions(&src) {
            longest.push((n, format!("{rel}:{line} {name}")));
            if n > MAX_FUNCTION_LINES {
                found.insert((rel.clone(), name.clone()));
                if !KNOWN_LONG_FUNCTIONS.contains(&(rel.as_str(), name.as_str())) {
                    failures.push(format!("{rel}:{line} fn {name} is {n} lines (at most {MAX_FUNCTION_LINES})"));
                }
            }
        }
    }
    for (f, name) in KNOWN_LONG_FUNCTIONS {
        if !found.contains(&(f.to_string(), name.to_string())) {
            failures.push(format!("{f} fn {name} is no longer over the limit: remove it from KNOWN_LONG_FUNCTIONS"));
        }
    }
    longest.sort_by(|a, b| b.cmp(a));
    for (n, at) in longest.iter().take(10) {
        println!("{n:4} {at}");
    }
    assert!(failures.is_empty(), "functions too long:\n  {}", failures.join("\n  "));
}

#[test]
fn no_file_longer_than_it_needs() {
    let mut failures = Vec::new();
    let all = sources();
    for (rel, src) in &all {
        let n = src.lines().count();
        let known = KNOWN_LONG_FILES.contains(&rel.as_str());
        if n > MAX_FILE_LINES && !known {
            failures.push(format!("{rel} is {n} lines (at most {MAX_FILE_LINES})"));
        }
        if n <= MAX_FILE_LINES && known {
            failures.push(format!("{rel} is no longer over the limit: remove it from KNOWN_LONG_FILES"));
        }
    }
    for f in KNOWN_LONG_FILES {
        if !all.iter().any(|(r, _)| r == f) {
            failures.push(format!("{f} is listed in KNOWN_LONG_FILES but does not exist"));
        }
    }
    assert!(failures.is_empty(), "files too long:\n  {}", failures.join("\n  "));
}

/// Ledger bodies, API answers and `--json` documents are typed (`serde::Serialize` structs);
/// a `json!` literal is left only where a document is truly free-form.
#[test]
fn few_json_literals_left() {
    let mut sites = Vec::new();
    for (rel, src) in sources() {
        let toks = strip_test_modules(lex(&src));
        for w in toks.windows(2) {
            if w[0].is("json") && w[1].is("!") {
                sites.push(format!("{rel}:{}", w[0].line));
            }
        }
    }
    println!("{} json! sites: {}", sites.len(), sites.join(" "));
    assert!(sites.len() <= MAX_JSON_MACROS, "{} json! sites in src/ (at most {MAX_JSON_MACROS})", sites.len());
}
