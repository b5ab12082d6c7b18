//! Tidy: the architecture invariants of `docs/ARCHITECTURE.md` as ordinary tests (rust-analyzer's habit).
//!
//! Each rule is a plain checker over `(path, text)` or `cargo metadata` values; one test runs it on the workspace
//! and a unit test in `mod checkers` below runs it on a planted violation and on a clean input, so no rule is a
//! test that cannot fail. Source checks read tokens: comments, doc comments and string literals are skipped.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;

#[path = "tidy/lexer.rs"]
mod lexer;
use lexer::{lex, non_test_tokens, skip_item, Kind, Token};

/// In a row of [`DEPENDENCY_RULES`]: every workspace crate (but the row's exceptions).
const WORKSPACE: &str = "<any workspace crate>";
/// In a row of [`DEPENDENCY_RULES`]: every dependency at all (but the row's exceptions).
const ANYTHING: &str = "<any dependency>";

/// What each library crate must not depend on (normal dependencies; dev-dependencies are free). A crate also
/// depends on what its workspace dependencies depend on: `metrics -> seeded -> candle-core` would break the
/// metrics row. Every library crate of the workspace has a row.
#[rustfmt::skip]
const DEPENDENCY_RULES: &[(&str, &[&str], &[&str])] = &[
    // crate       must not depend on                                                                   except
    ("dlp-data",   &["candle-core", "candle-nn", "image", "raster", "layers", "training", "intent", "trajectory"], &[]),
    ("dlp-synth",  &["candle-core", "candle-nn", "image", "raster", "layers", "training", "intent", "trajectory",
                     "realtime"], &[]),
    ("raster",     &["candle-nn", "layers", "training", "intent", "trajectory"], &[]),
    ("layers",     &["dlp-data", "dlp-synth", "raster", "physics", "intent", "trajectory", "training", "image"], &[]),
    ("metrics",    &["candle-core", "candle-nn", WORKSPACE], &["seeded"]),
    ("physics",    &["candle-core", "candle-nn", "image", "raster", "layers", "training", "intent", "trajectory"], &[]),
    ("intent",     &["trajectory", "realtime"], &[]),
    ("trajectory", &["intent", "realtime"], &[]),
    ("realtime",   &["dlp-synth"], &[]),
    ("seeded",     &[ANYTHING], &[]),
    ("fsio",       &[ANYTHING], &[]),
    ("fuzzing",    &["realtime", "dlp-synth", "report"], &[]),
    ("training",   &["dlp-data", "dlp-synth", "raster", "intent", "trajectory", "realtime"], &[]),
    ("report",     &["candle-nn", "layers", "training", "intent", "trajectory", "realtime"], &[]),
    ("peer-bench", &["candle-core", "candle-nn", WORKSPACE], &[]),
];

/// Dependencies of the command-line shell: no workspace crate but `xtask` may have them (plotting also belongs
/// to `report`, the crate that draws the pipelines' pictures).
const ONLY_XTASK: &[(&str, &[&str])] = &[("anyhow", &[]), ("clap", &[]), ("plotters", &["report"])];

/// The library sources (`crates/*/src`) that may use `std::fs`; xtask, tests, benches and examples may anyway.
const FS_ALLOWED: &[&str] = &[
    // fsio: the one atomic write.
    "crates/fsio/src/lib.rs",
    // dlp-data reads the DLP format: the five files, folder listings, the scene cache, the lot file, the split
    // manifests and the simulator's sidecars.
    "crates/dlp-data/src/cache.rs",
    "crates/dlp-data/src/io.rs",
    "crates/dlp-data/src/lot/mod.rs",
    "crates/dlp-data/src/paths.rs",
    "crates/dlp-data/src/sidecar.rs",
    "crates/dlp-data/src/split_manifest.rs",
    // fuzzing: the scratch files of the targets that read files.
    "crates/fuzzing/src/targets.rs",
    "crates/fuzzing/src/lib.rs",
    // training: checkpoints, run folders, the per-epoch CSV log.
    "crates/training/src/checkpoint.rs",
    "crates/training/src/csv_log.rs",
    "crates/training/src/run_dir.rs",
    // training: the process's memory high-water mark (`/proc/self/status`) and the CPU model (`/proc/cpuinfo`).
    "crates/training/src/machine.rs",
    "crates/training/src/memory.rs",
];

/// The one function allowed to hold `unsafe` (and `#[allow(unsafe_code)]`).
const UNSAFE_HOME: (&str, &str) = ("crates/layers/src/gemm.rs", "matmul");

/// The longest a source file may be.
const MAX_LINES: usize = 800;

// ---------------------------------------------------------------------------------------------------------------
// The rules on the workspace.

#[test]
fn library_crates_depend_only_as_the_architecture_allows() {
    assert_clean("DEPENDENCY_RULES", dependency_violations(metadata(), DEPENDENCY_RULES));
}

#[test]
fn dependency_table_names_every_library_crate() {
    assert_clean("DEPENDENCY_RULES rows", table_coverage(metadata(), DEPENDENCY_RULES));
}

#[test]
fn only_xtask_depends_on_anyhow_clap_or_plotters() {
    assert_clean("ONLY_XTASK", only_xtask_violations(metadata(), ONLY_XTASK));
}

#[test]
fn every_crate_inherits_workspace_lints_and_publish() {
    let found = packages(metadata())
        .into_iter()
        .flat_map(|p| manifest_violations(&rel(&p.manifest), &read(&p.manifest)));
    assert_clean("[lints] workspace = true, publish.workspace = true", found.collect());
}

#[test]
fn std_fs_only_in_the_listed_files() {
    let (mut found, mut used) = (Vec::new(), BTreeSet::new());
    for file in rust_files(&workspace_root().join("crates")) {
        let path = rel(&file);
        if path.split('/').nth(2) != Some("src") {
            continue; // tests, benches, examples
        }
        let lines = fs_uses(&read(&file));
        if !lines.is_empty() && !FS_ALLOWED.contains(&path.as_str()) {
            found.extend(lines.iter().map(|l| format!("{path}:{l}: std::fs outside FS_ALLOWED")));
        }
        if !lines.is_empty() {
            used.insert(path);
        }
    }
    for stale in FS_ALLOWED.iter().filter(|f| !used.contains(**f)) {
        found.push(format!("{stale}: in FS_ALLOWED but uses no std::fs"));
    }
    assert_clean("std::fs in library code", found);
}

#[test]
fn no_command_module_imports_another() {
    let dir = workspace_root().join("xtask/src/commands");
    let mut files = Vec::new();
    for f in rust_files(&dir) {
        files.push(components(f.strip_prefix(&dir).expect("below commands/")));
    }
    let commands: BTreeSet<&str> = files.iter().filter_map(|p| module_of(p).first().copied()).collect();
    let mut found = Vec::new();
    for parts in &files {
        let path = format!("xtask/src/commands/{}", parts.join("/"));
        let text = read(&workspace_root().join(&path));
        for (line, other) in command_imports(parts, &text, &commands) {
            found.push(format!("{path}:{line}: imports command module `{other}`"));
        }
    }
    if files.is_empty() {
        eprintln!("tidy: no xtask/src/commands/*.rs yet, nothing to check");
    }
    assert_clean("command modules importing each other", found);
}

#[test]
fn no_source_file_exceeds_800_lines() {
    let files = source_files();
    let found = files.iter().filter_map(|f| too_long(&rel(f), &read(f))).collect();
    assert_clean("files over MAX_LINES lines (split them)", found);
}

#[test]
fn unsafe_only_in_layers_gemm_matmul() {
    let mut found = Vec::new();
    for file in source_files() {
        let path = rel(&file);
        for l in unsafe_uses(&path, &read(&file)) {
            found.push(format!("{path}:{l}: `unsafe`"));
        }
    }
    assert_clean("unsafe outside UNSAFE_HOME", found);
}

#[test]
fn workspace_denies_unsafe_code() {
    let ok = workspace_denies_unsafe(&read(&workspace_root().join("Cargo.toml")));
    assert!(
        ok,
        "tidy: Cargo.toml: [workspace.lints.rust] lacks unsafe_code = \"deny\""
    );
}

// ---------------------------------------------------------------------------------------------------------------
// Checkers over metadata.

/// A workspace member as `cargo metadata` describes it.
struct Package {
    name: String,
    manifest: PathBuf,
    is_lib: bool,
    normal_deps: Vec<String>,
}

/// The elements of a JSON array (none for anything else).
fn elems(v: &Value) -> impl Iterator<Item = &Value> {
    v.as_array().into_iter().flatten()
}

/// The workspace members of a `cargo metadata --format-version 1` document, by name.
fn packages(meta: &Value) -> Vec<Package> {
    let members: BTreeSet<&str> = elems(&meta["workspace_members"]).filter_map(Value::as_str).collect();
    let text = |v: &Value| v.as_str().unwrap_or_default().to_string();
    let mut out: Vec<Package> = elems(&meta["packages"])
        .filter(|p| members.contains(p["id"].as_str().unwrap_or_default()))
        .map(|p| Package {
            name: text(&p["name"]),
            manifest: PathBuf::from(text(&p["manifest_path"])),
            is_lib: elems(&p["targets"]).any(|t| t["kind"].to_string().contains("lib")),
            normal_deps: elems(&p["dependencies"])
                .filter(|d| d["kind"].is_null())
                .map(|d| text(&d["name"]))
                .collect(),
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// Each row's forbidden dependencies, reached directly or through workspace crates (the chain is named).
fn dependency_violations(meta: &Value, rules: &[(&str, &[&str], &[&str])]) -> Vec<String> {
    let pkgs = packages(meta);
    let deps: BTreeMap<&str, &[String]> = pkgs.iter().map(|p| (&*p.name, &p.normal_deps[..])).collect();
    let mut found = Vec::new();
    for &(krate, forbidden, except) in rules {
        if !deps.contains_key(krate) {
            found.push(format!("{krate}: in DEPENDENCY_RULES but not in the workspace"));
            continue;
        }
        let is_forbidden = |d: &str| {
            let wildcard = forbidden.contains(&ANYTHING) || (forbidden.contains(&WORKSPACE) && deps.contains_key(d));
            !except.contains(&d) && (wildcard || forbidden.contains(&d))
        };
        // Breadth first through workspace crates, so that each is reached by a shortest chain.
        let mut chain: BTreeMap<&str, Vec<&str>> = BTreeMap::from([(krate, vec![krate])]);
        let (mut queue, mut reported) = (VecDeque::from([krate]), BTreeSet::new());
        while let Some(c) = queue.pop_front() {
            for d in deps[c].iter().map(String::as_str) {
                if is_forbidden(d) && reported.insert(d) {
                    let path = chain[c].join(" -> ");
                    found.push(format!("{krate} must not depend on {d}, but it does: {path} -> {d}"));
                }
                if deps.contains_key(d) && !chain.contains_key(d) {
                    let next = [chain[c].as_slice(), &[d]].concat();
                    chain.insert(d, next);
                    queue.push_back(d);
                }
            }
        }
    }
    found
}

/// Library crates with no row in the table.
fn table_coverage(meta: &Value, rules: &[(&str, &[&str], &[&str])]) -> Vec<String> {
    let rows: BTreeSet<&str> = rules.iter().map(|r| r.0).collect();
    let missing = packages(meta)
        .into_iter()
        .filter(|p| p.is_lib && !rows.contains(&*p.name));
    missing
        .map(|p| format!("{}: library crate without a DEPENDENCY_RULES row", p.name))
        .collect()
}

/// Workspace crates other than xtask with a normal dependency on one of `only_xtask`.
fn only_xtask_violations(meta: &Value, only_xtask: &[(&str, &[&str])]) -> Vec<String> {
    let mut found = Vec::new();
    for p in packages(meta).iter().filter(|p| p.name != "xtask") {
        for d in &p.normal_deps {
            let Some((_, also)) = only_xtask.iter().find(|(name, _)| *name == d.as_str()) else {
                continue;
            };
            if !also.contains(&p.name.as_str()) {
                found.push(format!("{}: depends on {d}, which only xtask may use", p.name));
            }
        }
    }
    found
}

// ---------------------------------------------------------------------------------------------------------------
// Checkers over manifests.

/// `(section, key, value)` of each `key = value` line of a TOML file (enough for flat manifest keys; a `#` ends
/// a line).
fn toml_entries(text: &str) -> Vec<(String, String, String)> {
    let (mut section, mut out) = (String::new(), Vec::new());
    for line in text.lines().map(|l| l.split('#').next().unwrap_or_default().trim()) {
        if line.starts_with('[') {
            section = line.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        } else if let Some((key, value)) = line.split_once('=') {
            let key = key.split('.').map(str::trim).collect::<Vec<_>>().join(".");
            out.push((section.clone(), key, value.replace(' ', "")));
        }
    }
    out
}

/// A manifest that does not inherit the workspace's lints and `publish` setting.
fn manifest_violations(path: &str, text: &str) -> Vec<String> {
    let entries = toml_entries(text);
    let has = |s: &str, k: &str, v: &str| entries.iter().any(|e| e.0 == s && e.1 == k && e.2 == v);
    let mut found = Vec::new();
    if !has("lints", "workspace", "true") && !has("", "lints.workspace", "true") {
        found.push(format!("{path}: lacks [lints] workspace = true"));
    }
    if !has("package", "publish.workspace", "true") && !has("package", "publish", "{workspace=true}") {
        found.push(format!("{path}: lacks publish.workspace = true in [package]"));
    }
    found
}

/// The root manifest's `[workspace.lints.rust]` denies `unsafe_code`.
fn workspace_denies_unsafe(text: &str) -> bool {
    let deny = |v: &str| v == "\"deny\"" || v.contains("level=\"deny\"");
    toml_entries(text)
        .iter()
        .any(|(s, k, v)| s == "workspace.lints.rust" && k == "unsafe_code" && deny(v))
}

// ---------------------------------------------------------------------------------------------------------------
// Checkers over Rust sources.

/// Lines of `text` that use `std::fs` outside `#[cfg(test)]` items: `std::fs` paths, `fs` in a `use std::{..}`
/// group, and `fs::` / `File::` / `OpenOptions::` paths that start there (names brought in by `use std::fs`).
fn fs_uses(text: &str) -> Vec<usize> {
    let toks = non_test_tokens(&lex(text));
    let at = |i: usize| toks.get(i).map_or("", |t| t.text);
    let mut lines = BTreeSet::new();
    for (i, tok) in toks.iter().enumerate().filter(|(_, t)| t.kind == Kind::Ident) {
        let prev = if i == 0 { "" } else { at(i - 1) };
        let starts_path = prev != "::" && prev != "." && at(i + 1) == "::";
        let hit = match tok.text {
            "fs" => {
                (prev == "::" && at(i.wrapping_sub(2)) == "std")
                    || starts_path
                    || ((prev == "{" || prev == ",") && in_use_of_std(&toks, i))
            }
            "File" | "OpenOptions" => starts_path,
            _ => false,
        };
        if hit {
            lines.insert(tok.line);
        }
    }
    lines.into_iter().collect()
}

/// Token `i` lies in a `use` declaration whose path starts at `std`.
fn in_use_of_std(toks: &[Token<'_>], i: usize) -> bool {
    let start = toks[..i].iter().rposition(|t| t.text == "use" || t.text == ";");
    let first = start
        .filter(|&u| toks[u].text == "use")
        .and_then(|u| toks[u + 1..].iter().find(|t| t.text != "::"));
    first.is_some_and(|t| t.text == "std")
}

/// The module path below `commands` of a file there: `["train.rs"]` and `["train", "mod.rs"]` are `["train"]`,
/// `["mod.rs"]` (which declares the commands) is `[]`.
fn module_of(parts: &[String]) -> Vec<&str> {
    let mut module: Vec<&str> = parts.iter().map(|p| p.strip_suffix(".rs").unwrap_or(p)).collect();
    if module.last() == Some(&"mod") {
        module.pop();
    }
    module
}

/// `(line, other)` for each path in the file at `parts` below `xtask/src/commands/` that names another of the
/// `commands`: `commands::<other>` (as in `crate::commands::<other>`), or `super::<other>` where the `super`s
/// reach `commands` (inline `mod`s counted), each also with a `{..}` group.
fn command_imports<'a>(parts: &[String], text: &'a str, commands: &BTreeSet<&str>) -> Vec<(usize, &'a str)> {
    let module = module_of(parts);
    let Some(&own) = module.first() else { return Vec::new() };
    let toks = lex(text);
    let at = |i: usize| toks.get(i).map_or("", |t| t.text);
    // The tokens a path segment at `i` names: one identifier, or a `{..}` group's top-level ones.
    let names = |i: usize| -> Vec<usize> {
        if at(i) != "{" {
            return vec![i];
        }
        let end = i + skip_item(&toks[i..], 0);
        let mut depth = 0;
        (i..end)
            .filter(|&j| {
                depth += i32::from(at(j) == "{") - i32::from(at(j) == "}");
                depth == 1 && toks[j].kind == Kind::Ident && matches!(at(j - 1), "{" | ",")
            })
            .collect()
    };
    let (mut found, mut depth, mut inline_mods) = (Vec::new(), 0, Vec::new());
    for i in 0..toks.len() {
        match at(i) {
            "{" => depth += 1,
            "}" => depth -= 1,
            _ => {}
        }
        if at(i) == "{" && at(i.wrapping_sub(2)) == "mod" {
            inline_mods.push(depth);
        }
        inline_mods.retain(|&d| d <= depth);
        let target = if at(i) == "commands" && at(i + 1) == "::" {
            Some(i + 2)
        } else if at(i) == "super" && at(i.wrapping_sub(1)) != "::" {
            let ups = (0..).take_while(|k| at(i + 2 * k) == "super").count();
            (ups == module.len() + inline_mods.len()).then_some(i + 2 * ups)
        } else {
            None
        };
        for j in target.map(names).unwrap_or_default() {
            if at(j) != own && commands.contains(at(j)) {
                found.push((toks[j].line, toks[j].text));
            }
        }
    }
    found
}

/// `path: N lines` for a file over [`MAX_LINES`].
fn too_long(path: &str, text: &str) -> Option<String> {
    let n = text.lines().count();
    (n > MAX_LINES).then(|| format!("{path}: {n} lines (> {MAX_LINES})"))
}

/// Lines holding `unsafe` (or an `allow`/`expect`/`warn` of `unsafe_code`) outside [`UNSAFE_HOME`]'s function.
fn unsafe_uses(path: &str, text: &str) -> Vec<usize> {
    let toks = lex(text);
    let home = toks
        .windows(2)
        .position(|w| path == UNSAFE_HOME.0 && w[0].text == "fn" && w[1].text == UNSAFE_HOME.1);
    let home = home.map(|start| (start, start + skip_item(&toks[start..], 0)));
    let mut lines = BTreeSet::new();
    for (i, tok) in toks.iter().enumerate().filter(|(_, t)| t.kind == Kind::Ident) {
        let lint = tok.text == "unsafe_code" && lint_level(&toks, i).is_some_and(|l| l != "deny" && l != "forbid");
        if (tok.text == "unsafe" || lint) && !home.is_some_and(|(a, b)| a < i && i < b) {
            lines.insert(tok.line);
        }
    }
    lines.into_iter().collect()
}

/// The identifier before the innermost parenthesis around token `i` (`allow` in `#[allow(unsafe_code)]`).
fn lint_level<'a>(toks: &[Token<'a>], i: usize) -> Option<&'a str> {
    let mut depth = 0;
    let open = (0..i).rev().find(|&j| {
        depth += i32::from(toks[j].text == ")") - i32::from(toks[j].text == "(");
        depth < 0
    })?;
    Some(toks[open.checked_sub(1)?].text)
}

// ---------------------------------------------------------------------------------------------------------------
// The workspace on disk.

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask sits in the workspace root")
        .to_path_buf()
}

/// `cargo metadata --no-deps` of the workspace, run once.
fn metadata() -> &'static Value {
    static META: OnceLock<Value> = OnceLock::new();
    META.get_or_init(|| {
        let out = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string()))
            .args(["metadata", "--format-version", "1", "--no-deps", "--manifest-path"])
            .arg(workspace_root().join("Cargo.toml"))
            .output()
            .expect("run cargo metadata");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON")
    })
}

/// Every `.rs` file under `crates/` and `xtask/` (no `target/`).
fn source_files() -> Vec<PathBuf> {
    let root = workspace_root();
    [rust_files(&root.join("crates")), rust_files(&root.join("xtask"))].concat()
}

/// `.rs` files under `dir` (none if it does not exist), sorted, skipping `target/` and hidden folders.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for path in std::fs::read_dir(dir).into_iter().flatten().flatten().map(|e| e.path()) {
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        if path.is_dir() && name != "target" && !name.starts_with('.') {
            out.extend(rust_files(&path));
        } else if path.is_file() && name.ends_with(".rs") {
            out.push(path.clone());
        }
    }
    out.sort();
    out
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// `path` relative to the workspace root, with `/`.
fn rel(path: &Path) -> String {
    components(path.strip_prefix(workspace_root()).unwrap_or(path)).join("/")
}

fn components(path: &Path) -> Vec<String> {
    path.iter().map(|c| c.to_string_lossy().into_owned()).collect()
}

fn assert_clean(rule: &str, found: Vec<String>) {
    let list = found.join("\n  ");
    assert!(found.is_empty(), "tidy: {rule}: {} violation(s)\n  {list}", found.len());
}

// ---------------------------------------------------------------------------------------------------------------
// Each checker fires on a planted violation and passes on clean input.

mod checkers {
    use super::*;
    use serde_json::json;

    type Fake<'a> = (&'a str, &'a str, &'a [&'a str], &'a [&'a str]);

    /// A fake `cargo metadata` document: `(name, kind of its target, normal deps, dev deps)` per crate.
    fn fake_meta(crates: &[Fake<'_>]) -> Value {
        let package = |&(name, target, deps, dev): &Fake<'_>| {
            let mut all: Vec<Value> = deps.iter().map(|d| json!({"name": d, "kind": null})).collect();
            all.extend(dev.iter().map(|d| json!({"name": d, "kind": "dev"})));
            let id = format!("path+file:///w/{name}#0.1.0");
            json!({"id": id, "name": name, "manifest_path": format!("/w/{name}/Cargo.toml"),
                   "targets": [{"kind": [target]}], "dependencies": all})
        };
        let packages: Vec<Value> = crates.iter().map(package).collect();
        let members: Vec<Value> = packages.iter().map(|p| p["id"].clone()).collect();
        json!({"packages": packages, "workspace_members": members})
    }

    #[test]
    fn dependency_rules_fire_directly_and_through_workspace_crates() {
        let rules: &[(&str, &[&str], &[&str])] = &[
            ("data", &["candle-core", "model"], &[]),
            ("metrics", &[WORKSPACE], &["seeded"]),
            ("seeded", &[ANYTHING], &[]),
        ];
        let clean = fake_meta(&[
            ("data", "lib", &["serde"], &["model", "candle-core"]),
            ("metrics", "lib", &["seeded", "serde"], &["data"]),
            ("seeded", "lib", &[], &["serde"]),
            ("model", "lib", &["data", "candle-core"], &[]),
        ]);
        assert_eq!(dependency_violations(&clean, rules), Vec::<String>::new());
        let broken = fake_meta(&[
            ("data", "lib", &["seeded"], &[]),
            ("metrics", "lib", &["seeded", "data"], &[]),
            ("seeded", "lib", &["candle-core"], &[]),
            ("model", "lib", &[], &[]),
        ]);
        assert_eq!(
            dependency_violations(&broken, rules),
            [
                "data must not depend on candle-core, but it does: data -> seeded -> candle-core",
                "metrics must not depend on data, but it does: metrics -> data",
                "seeded must not depend on candle-core, but it does: seeded -> candle-core",
            ]
        );
        let gone = dependency_violations(&fake_meta(&[]), &rules[..1]);
        assert_eq!(gone, ["data: in DEPENDENCY_RULES but not in the workspace"]);
    }

    #[test]
    fn table_coverage_names_library_crates_without_a_row() {
        let rules: &[(&str, &[&str], &[&str])] = &[("data", &[], &[])];
        let clean = fake_meta(&[("data", "lib", &[], &[]), ("xtask", "bin", &[], &[])]);
        assert!(table_coverage(&clean, rules).is_empty());
        let fresh = fake_meta(&[("data", "lib", &[], &[]), ("fresh", "lib", &[], &[])]);
        let found = table_coverage(&fresh, rules);
        assert_eq!(found, ["fresh: library crate without a DEPENDENCY_RULES row"]);
    }

    #[test]
    fn only_xtask_rule_fires_on_a_library_and_spares_dev_deps() {
        let clean = fake_meta(&[
            ("xtask", "bin", &["clap"], &[]),
            ("lib", "lib", &["serde"], &["anyhow"]),
        ]);
        assert!(only_xtask_violations(&clean, ONLY_XTASK).is_empty());
        let broken = fake_meta(&[
            ("xtask", "bin", &["anyhow"], &[]),
            ("lib", "lib", &["plotters"], &[]),
            ("report", "lib", &["plotters"], &[]),
        ]);
        let found = only_xtask_violations(&broken, ONLY_XTASK);
        assert_eq!(found, ["lib: depends on plotters, which only xtask may use"]);
    }

    #[test]
    fn manifest_rule_wants_workspace_lints_and_publish() {
        let clean = "[package]\nname = \"a\"\npublish.workspace = true\n[dependencies]\n[lints]\nworkspace = true";
        assert!(manifest_violations("a/Cargo.toml", clean).is_empty());
        let inline = "[package]\npublish = { workspace = true } # inherited\nlints = 1\n[lints]\nworkspace=true\n";
        assert!(manifest_violations("a/Cargo.toml", inline).is_empty());
        let broken = "[package]\nname = \"a\"\npublish = false\n\n[dependencies]\nworkspace = true\n";
        assert_eq!(
            manifest_violations("a/Cargo.toml", broken),
            [
                "a/Cargo.toml: lacks [lints] workspace = true",
                "a/Cargo.toml: lacks publish.workspace = true in [package]",
            ]
        );
        let commented = "[package]\n# publish.workspace = true\n[lints]\n# workspace = true\n";
        assert_eq!(manifest_violations("a/Cargo.toml", commented).len(), 2);
    }

    #[test]
    fn unsafe_lint_rule_wants_deny() {
        let rust = |v: &str| workspace_denies_unsafe(&format!("[workspace.lints.rust]\nunsafe_code = {v}\n"));
        assert!(rust("\"deny\"") && rust("{ level = \"deny\", priority = 1 }"));
        assert!(!rust("\"warn\""));
        assert!(!workspace_denies_unsafe("[lints.rust]\nunsafe_code = \"deny\"\n"));
    }

    #[test]
    fn fs_rule_fires_on_every_spelling_and_skips_comments_strings_and_tests() {
        let clean = r##"
//! Reads files with std::fs::read, says the doc.
use std::io::Read;
/* std::fs::write(p) in a block /* nested */ comment */
fn f(fsio: &str) -> &str { let _ = "std::fs::read"; let _ = r#"fs::write"#; let _ = 'f'; crate::fs::x(); fsio }
fn g<'a>(x: &'a str) -> &'a str { x }
#[cfg(test)]
mod tests {
    use std::fs;
    fn t() { fs::write("a", "b").unwrap(); std::fs::File::open("x"); }
}
"##;
        assert_eq!(fs_uses(clean), Vec::<usize>::new());
        let broken = "use std::fs;\nfn a() { fs::read(\"x\"); }\nuse std::{\n    fs::File,\n    io,\n};\n\
                      fn b() { File::open(\"x\"); }\nfn c() { std::fs::remove_file(\"x\"); }\n\
                      #[cfg(test)]\nmod tests {}\nfn d() { ::std::fs::write(\"a\", \"b\"); }\nuse std::{io, fs};\n";
        assert_eq!(fs_uses(broken), [1, 2, 4, 7, 8, 11, 12]);
        assert_eq!(fs_uses("#![cfg(test)]\nuse std::fs;\n"), Vec::<usize>::new());
    }

    #[test]
    fn command_rule_fires_on_sibling_paths_only() {
        let commands = BTreeSet::from(["train", "eval", "demo"]);
        let file = |p: &[&str]| p.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let clean =
            "use crate::commands::train::Args;\nuse super::train;\nuse crate::shared::load;\nuse super::util;\n\
                     // crate::commands::eval::run\nfn f() { let _ = \"super::eval\"; self::eval(); }\n";
        assert!(command_imports(&file(&["train.rs"]), clean, &commands).is_empty());
        let broken = "use crate::commands::eval::Args;\nuse super::{demo, util};\nfn f() { super::eval::run(); }\n\
                      use crate::commands::{train, demo::Plan};\n";
        let found = command_imports(&file(&["train.rs"]), broken, &commands);
        assert_eq!(found, [(1, "eval"), (2, "demo"), (3, "eval"), (4, "demo")]);
        // In commands/train/step.rs, `super` is train and `super::super` is commands (one more in `mod tests`).
        let nested =
            "use super::eval;\nuse super::super::eval;\n#[cfg(test)]\nmod tests {\n    use super::super::eval;\n\
                      \x20   use super::super::super::demo;\n}\nuse super::super::demo;\n";
        let found = command_imports(&file(&["train", "step.rs"]), nested, &commands);
        assert_eq!(found, [(2, "eval"), (6, "demo"), (8, "demo")]);
        assert!(command_imports(&file(&["mod.rs"]), broken, &commands).is_empty());
    }

    #[test]
    fn length_rule_fires_above_the_limit() {
        assert_eq!(too_long("a.rs", &"x\n".repeat(MAX_LINES)), None);
        let long = too_long("a.rs", &"x\n".repeat(MAX_LINES + 1));
        assert_eq!(long, Some(format!("a.rs: 801 lines (> {MAX_LINES})")));
    }

    #[test]
    fn unsafe_rule_allows_only_the_home_function() {
        let (home, func) = UNSAFE_HOME;
        let text = format!(
            "//! unsafe in a doc\nfn other() {{ let _ = \"unsafe\"; }}\n\
             pub(crate) fn {func}((d, v): (&mut [f32], V), k: usize) {{\n    #[allow(unsafe_code)]\n    unsafe {{ g() }}\n}}\n"
        );
        assert!(unsafe_uses(home, &text).is_empty());
        assert_eq!(unsafe_uses("crates/x/src/lib.rs", &text), [4, 5]);
        let outside = format!("{text}unsafe fn leak() {{}}\n#[allow(unsafe_code)]\nfn r#unsafe() {{}}\n");
        assert_eq!(unsafe_uses(home, &outside), [7, 8]);
        assert!(unsafe_uses("crates/x/src/lib.rs", "#![deny(unsafe_code)]\n").is_empty());
    }

    #[test]
    fn lexer_keeps_lines_across_literals_and_comments() {
        let toks = lex("a /* x\n y */ \"s\n\" r#\"q\n\"# b'c' '\\'' 'l: loop {}\nlast");
        let last = toks.last().expect("tokens");
        assert_eq!((last.text, last.line), ("last", 5));
        assert!(toks.iter().any(|t| t.kind == Kind::Lifetime && t.text == "'l"));
        assert_eq!(toks.iter().filter(|t| t.kind == Kind::Literal).count(), 4);
    }
}
