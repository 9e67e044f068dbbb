//! The shape of the source tree, as docs/design.md describes it: the
//! library's top-level modules import only modules below them (so there is
//! no import circle), no source file grows past 600 lines, and outside the
//! strategy unit no code names a strategy's variant to decide behaviour.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The library's top-level modules, lowest first: each may import only
/// modules before it. docs/design.md has the same list with what each holds.
const LAYERS: &[&str] = &[
    "names",
    "env",
    "input",
    "delay",
    "model",
    "strategy",
    "acting",
    "replay",
    "agent",
    "scenario",
    "checkpoint",
    "learner",
    "episode",
    "train",
    "eval",
    "report",
    "bench",
    "command",
    "session",
    "repl",
    "tui",
];

/// The binary's own modules (`src/main.rs`), above the library.
const BINARY: &[&str] = &["main", "cli", "commands"];

/// Files over the limit that are still to be split along their seams, each
/// with the length it may not exceed. The list only shrinks.
const STILL_TO_SPLIT: &[(&str, usize)] = &[];

const MAX_LINES: usize = 600;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Files of src/ that are test modules (`#[cfg(test)] mod tests;`).
fn is_test_module(path: &str) -> bool {
    path.ends_with("/tests.rs")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

fn relative(path: &Path) -> String {
    path.strip_prefix(root()).unwrap().to_string_lossy().replace('\\', "/")
}

/// The text without comments, with every string and character literal
/// emptied, and without `#[cfg(test)] mod ... { }` blocks (tests may reach
/// anywhere). Literals go first so that a brace or a `//` inside one
/// neither opens a block nor starts a comment.
fn code_of(text: &str) -> String {
    let mut code = without_literals_and_comments(text);
    while let Some(at) = find_test_module(&code) {
        let (brace, semicolon) = (code[at..].find('{'), code[at..].find(';'));
        if let Some(semicolon) = semicolon.filter(|&s| brace.is_none_or(|b| s < b)) {
            // `mod tests;`: the module is a file of its own.
            code.replace_range(at..=at + semicolon, "");
            continue;
        }
        let open = at + brace.unwrap();
        let mut depth = 0usize;
        let mut end = open;
        for (i, c) in code[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i;
                        break;
                    }
                }
                _ => {}
            }
        }
        code.replace_range(at..=end, "");
    }
    code
}

/// Where the `#`s of a raw string (`r"`, `r#"`, `br##"`, ...) starting at
/// `i` begin, and how many there are.
fn raw_string_at(chars: &[char], i: usize) -> Option<(usize, usize)> {
    let start = match (chars.get(i), chars.get(i + 1)) {
        (Some('r'), _) => i + 1,
        (Some('b'), Some('r')) => i + 2,
        _ => return None,
    };
    let hashes = chars[start..].iter().take_while(|&&h| h == '#').count();
    (chars.get(start + hashes) == Some(&'"')).then_some((start, hashes))
}

/// Rust source with comments (line, block, nested) removed and the insides
/// of string literals (plain, byte, raw with any number of `#`) and
/// character literals dropped; lifetimes stay. Line breaks are kept.
fn without_literals_and_comments(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let at = |i: usize| chars.get(i).copied();
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let after_ident = i > 0 && ident(chars[i - 1]);
        if c == '/' && at(i + 1) == Some('/') {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && at(i + 1) == Some('*') {
            let mut depth = 0;
            while i < chars.len() {
                if chars[i] == '/' && at(i + 1) == Some('*') {
                    depth += 1;
                    i += 2;
                } else if chars[i] == '*' && at(i + 1) == Some('/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if chars[i] == '\n' {
                        out.push('\n');
                    }
                    i += 1;
                }
            }
        } else if let Some((start, hashes)) = raw_string_at(&chars, i).filter(|_| !after_ident) {
            // A raw string: it ends at a quote followed by as many `#`.
            i = start + hashes + 1;
            while i < chars.len() && !(chars[i] == '"' && (1..=hashes).all(|k| at(i + k) == Some('#'))) {
                i += 1;
            }
            i += 1 + hashes;
            out.push_str("\"\"");
        } else if c == '"' {
            i += 1;
            while i < chars.len() && chars[i] != '"' {
                i += if chars[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == '\'' && (at(i + 1) == Some('\\') || at(i + 2) == Some('\'')) {
            // A character literal ('x', '\n', '\'', '\u{..}'), not a lifetime.
            i += 1;
            while i < chars.len() && chars[i] != '\'' {
                i += if chars[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("' '");
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn find_test_module(code: &str) -> Option<usize> {
    let mut from = 0;
    while let Some(found) = code[from..].find("#[cfg(test)]") {
        let at = from + found;
        let rest = code[at + "#[cfg(test)]".len()..].trim_start();
        if rest.starts_with("mod ") {
            return Some(at);
        }
        from = at + 1;
    }
    None
}

/// The top-level module a file of src/ belongs to.
fn module_of(path: &str) -> String {
    let inside = path.strip_prefix("src/").unwrap();
    let first = inside.split('/').next().unwrap();
    first.trim_end_matches(".rs").to_string()
}

/// The top-level modules that `code` names after `crate::`, in paths and in
/// `use crate::{a::.., b::..}` groups.
fn imports(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    for (at, _) in code.match_indices("crate::") {
        let rest = &code[at + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let group = &group[..group.find('}').unwrap_or(group.len())];
            for item in group.split(',') {
                let item = item.trim();
                if item.contains("::") {
                    out.insert(ident(item));
                }
            }
        } else {
            let name = ident(rest);
            if rest[name.len()..].starts_with("::") {
                out.insert(name);
            }
        }
    }
    out
}

fn library_imports() -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let mut graph: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for file in files {
        let path = relative(&file);
        let module = module_of(&path);
        if module == "lib" || BINARY.contains(&module.as_str()) || is_test_module(&path) {
            continue;
        }
        let code = code_of(&fs::read_to_string(&file).unwrap());
        for target in imports(&code) {
            if target != module {
                graph
                    .entry(module.clone())
                    .or_default()
                    .entry(target)
                    .or_default()
                    .insert(path.clone());
            }
        }
    }
    graph
}

#[test]
fn every_library_module_is_in_a_layer() {
    let lib = fs::read_to_string(root().join("src/lib.rs")).unwrap();
    let declared: BTreeSet<&str> = lib
        .lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';'))
        .collect();
    let layered: BTreeSet<&str> = LAYERS.iter().copied().collect();
    assert_eq!(
        declared, layered,
        "src/lib.rs's modules and LAYERS (and docs/design.md) must agree"
    );
}

#[test]
fn modules_import_only_the_layers_below_them() {
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m);
    let mut wrong = Vec::new();
    for (module, targets) in library_imports() {
        let Some(own) = rank(&module) else {
            wrong.push(format!("{module} is in no layer"));
            continue;
        };
        for (target, files) in targets {
            match rank(&target) {
                Some(r) if r < own => {}
                _ => wrong.push(format!(
                    "{module} imports {target} (in {})",
                    Vec::from_iter(files).join(", ")
                )),
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports that point up or sideways:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn no_source_file_is_over_600_lines() {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    rust_files(&root().join("tests"), &mut files);
    let mut wrong = Vec::new();
    for file in files {
        let path = relative(&file);
        let lines = fs::read_to_string(&file).unwrap().lines().count();
        let limit = STILL_TO_SPLIT
            .iter()
            .find(|(p, _)| *p == path)
            .map_or(MAX_LINES, |&(_, n)| n);
        if lines > limit {
            wrong.push(format!("{path}: {lines} lines (at most {limit})"));
        }
    }
    for (path, _) in STILL_TO_SPLIT {
        let lines = fs::read_to_string(root().join(path)).map_or(0, |t| t.lines().count());
        if lines <= MAX_LINES {
            wrong.push(format!("{path} is {lines} lines now: take it off STILL_TO_SPLIT"));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

/// Places outside src/strategy.rs that may name a variant, and why: none
/// of them decides behaviour.
const NAMES_A_VARIANT: &[(&str, &str)] = &[
    ("src/tui/app/keys.rs", "the keys E, M, L, A name a strategy each"),
    ("src/scenario/file.rs", "a scenario's default strategy"),
];

#[test]
fn only_the_strategy_unit_names_the_strategies() {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let variants = ["Extended", "Memoryless", "Latent", "Agnostic"].map(|v| format!("Strategy::{v}"));
    let mut wrong = Vec::new();
    for file in files {
        let path = relative(&file);
        if path == "src/strategy.rs" || is_test_module(&path) || NAMES_A_VARIANT.iter().any(|(p, _)| *p == path) {
            continue;
        }
        let code = code_of(&fs::read_to_string(&file).unwrap());
        for v in &variants {
            if code.contains(v.as_str()) {
                wrong.push(format!("{path} names {v}"));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "ask the strategy (src/strategy.rs) instead:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_parser_sees_imports_and_skips_tests_and_comments() {
    let code = code_of(
        "use crate::env::Env;\nuse crate::{delay::X, model::{a, b}};\n// crate::tui::x\nfn f() { crate::agent::g() }\n#[cfg(test)]\nmod tests { use crate::session::S; fn h() { {} } }\nfn after() { crate::replay::r() }\n",
    );
    let found: Vec<String> = imports(&code).into_iter().collect();
    assert_eq!(found, ["agent", "delay", "env", "model", "replay"]);
}

/// A brace, a `//` or `crate::` inside a literal, and a block comment, are
/// not code: the test module still ends where its braces say, and what
/// follows it is still read.
#[test]
fn the_parser_skips_what_literals_and_block_comments_hold() {
    let code = code_of(concat!(
        "fn a() { let s = \"http://x { crate::tui::t\"; let c = '{'; let q = '\\''; crate::env::e() }\n",
        "/* crate::session::s { */ fn b<'a>(x: &'a str) { crate::delay::d() }\n",
        "#[cfg(test)]\nmod tests { fn t() { let s = \"{ unbalanced\"; let r = r#\"} \"quoted\" {\"#; } }\n",
        "fn after() { crate::replay::r() }\n",
    ));
    let found: Vec<String> = imports(&code).into_iter().collect();
    assert_eq!(found, ["delay", "env", "replay"], "in {code:?}");
    assert!(code.contains("fn b<'a>(x: &'a str)"), "lifetimes stay: {code:?}");
}

/// `word` stands in `text` as a whole identifier.
fn contains_word(text: &str, word: &str) -> bool {
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    text.match_indices(word).any(|(at, _)| {
        let before = text[..at].chars().next_back().is_none_or(|c| !ident(c));
        let after = text[at + word.len()..].chars().next().is_none_or(|c| !ident(c));
        before && after
    })
}

#[test]
fn the_man_page_names_every_model_and_baseline_field() {
    let man = fs::read_to_string(root().join("man/delaylab-scenario.5")).unwrap();
    let missing: Vec<&str> = delaylab::model::MODEL_FIELDS
        .iter()
        .chain(delaylab::model::baseline::BASELINE_FIELDS)
        .map(|f| f.name)
        .filter(|name| !contains_word(&man, name))
        .collect();
    assert!(missing.is_empty(), "man/delaylab-scenario.5 does not name {missing:?}");
    assert!(contains_word("a lambda, b", "lambda") && !contains_word("return_ema_decay", "decay"));
}

/// The paths the README's layout block names (`src/...`, `tests/`, ...).
fn layout_paths() -> Vec<String> {
    let readme = fs::read_to_string(root().join("README.md")).unwrap();
    let start = readme.find("## Layout").expect("a Layout section");
    let block = &readme[start..];
    let open = block.find("```\n").expect("the layout block") + 4;
    let close = open + block[open..].find("```").expect("its end");
    let roots = [
        "src/",
        "scripts/",
        "tests/",
        "docs/",
        "man/",
        "assets/",
        "scenarios/",
        "checkpoints/",
        "examples/",
        "benches/",
        "crates/",
    ];
    let mut paths = Vec::new();
    for word in block[open..close].split(|c: char| c.is_whitespace() || c == ',' || c == ';' || c == '(' || c == ')') {
        let word = word.trim_end_matches(['.', ':']);
        if roots.iter().any(|r| word.starts_with(r)) {
            paths.push(word.to_string());
        }
    }
    paths
}

#[test]
fn the_readmes_layout_names_only_paths_that_exist_and_every_module() {
    let paths = layout_paths();
    assert!(paths.len() > 20, "{paths:?}");
    let missing: Vec<&String> = paths.iter().filter(|p| !root().join(p).exists()).collect();
    assert!(
        missing.is_empty(),
        "README.md's layout names paths that do not exist: {missing:?}"
    );
    let lib = fs::read_to_string(root().join("src/lib.rs")).unwrap();
    let unnamed: Vec<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
        .filter(|m| {
            let (file, dir) = (format!("src/{m}.rs"), format!("src/{m}/"));
            !paths.iter().any(|p| *p == file || *p == dir)
        })
        .collect();
    assert!(
        unnamed.is_empty(),
        "README.md's layout leaves out the modules {unnamed:?}"
    );
}

/// Each package's features, as `cargo tree` lists them with `edges`.
fn features(edges: &str) -> BTreeMap<String, BTreeSet<String>> {
    let out = std::process::Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "--prefix",
            "none",
            "--format",
            "{p} {f}",
            "-e",
            edges,
        ])
        .current_dir(root())
        .output()
        .expect("cargo runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut by = BTreeMap::<String, BTreeSet<String>>::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.len() < 2 || !words[1].starts_with('v') {
            continue;
        }
        let features = by.entry(format!("{} {}", words[0], words[1])).or_default();
        if let Some(list) = words.get(2).filter(|w| !w.starts_with('(')) {
            features.extend(list.split(',').map(String::from));
        }
    }
    by
}

/// The dev-dependencies turn on no feature of a package the library builds
/// with: otherwise `cargo run --release --example ...` after `cargo build
/// --release` rebuilds burn (10 minutes). Cargo.toml's feature pins keep
/// them equal; this says which one to add.
#[test]
fn examples_and_tests_reuse_the_release_builds_dependencies() {
    let normal = features("normal,build");
    let all = features("normal,build,dev");
    let differ: Vec<String> = normal
        .iter()
        .filter_map(|(package, features)| {
            let extra: Vec<&String> = all.get(package)?.difference(features).collect();
            (!extra.is_empty()).then(|| format!("{package}: {extra:?}"))
        })
        .collect();
    assert!(
        differ.is_empty(),
        "the dev-dependencies turn on features the release build lacks (pin them in Cargo.toml): {differ:?}"
    );
}
