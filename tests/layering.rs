//! The crate's layering (ARCHITECTURE.md, "Layers"), read from the source: every top-level
//! module of `src/` has a layer, a module imports only from its own layer or the ones below, and
//! no two top-level modules import each other, directly or around a circle.
//!
//! An import is any `crate::NAME` path outside comments, string literals and `#[cfg(test)]`
//! items (a unit test may build its fixtures from a higher room, as an integration test does).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Lowest first. A module may use the modules of its own layer (without a cycle) and of the
/// layers before it; ARCHITECTURE.md says what each layer is for.
const LAYERS: &[(&str, &[&str])] = &[
    ("leaves", &["util", "nn", "plot", "camera"]),
    ("the arm", &["robot"]),
    ("the env's vocabulary", &["env"]),
    ("tasks", &["task"]),
    ("operators", &["teleop", "person"]),
    ("recordings", &["recording"]),
    ("episodes", &["rollout"]),
    ("models", &["vision", "classifier", "pact", "rl"]),
    ("configuration", &["config"]),
    ("worlds", &["world"]),
    ("training", &["training"]),
    ("analysis", &["report", "export"]),
    ("commands", &["commands"]),
    ("command line", &["cli"]),
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|(_, modules)| modules.contains(&module))
}

/// The top-level modules: `src/NAME.rs` and `src/NAME/`, less the crate roots.
fn top_level_modules(src: &Path) -> BTreeSet<String> {
    let mut modules = BTreeSet::new();
    for entry in std::fs::read_dir(src).expect("src/ is readable") {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let is_module = path.is_dir() || path.extension().is_some_and(|e| e == "rs");
        if is_module && name != "lib" && name != "main" {
            modules.insert(name);
        }
    }
    modules
}

fn rust_files(dir: &Path, files: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, files);
        } else if path.extension().is_some_and(|e| e == "rs") {
            files.push(path);
        }
    }
}

/// The source with comments, string and char literals blanked out (lengths kept).
fn code_only(text: &str) -> String {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let rest = &bytes[i..];
        if rest.starts_with(b"//") {
            while i < bytes.len() && bytes[i] != b'\n' {
                out.push(b' ');
                i += 1;
            }
        } else if rest.starts_with(b"/*") {
            let mut depth = 0;
            while i < bytes.len() {
                if bytes[i..].starts_with(b"/*") {
                    depth += 1;
                    out.extend_from_slice(b"  ");
                    i += 2;
                } else if bytes[i..].starts_with(b"*/") {
                    depth -= 1;
                    out.extend_from_slice(b"  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(if bytes[i] == b'\n' { b'\n' } else { b' ' });
                    i += 1;
                }
            }
        } else if let Some(len) = raw_string_len(rest) {
            out.extend(rest[..len].iter().map(|&b| if b == b'\n' { b'\n' } else { b' ' }));
            i += len;
        } else if bytes[i] == b'"' {
            out.push(b' ');
            i += 1;
            while i < bytes.len() && bytes[i] != b'"' {
                let skip = if bytes[i] == b'\\' { 2 } else { 1 };
                for _ in 0..skip.min(bytes.len() - i) {
                    out.push(if bytes[i] == b'\n' { b'\n' } else { b' ' });
                    i += 1;
                }
            }
            out.push(b' ');
            i += 1;
        } else if let Some(len) =
            (bytes[i] == b'\'').then(|| char_literal_len(&text[i..])).flatten()
        {
            out.extend(std::iter::repeat_n(b' ', len));
            i += len;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).expect("blanking keeps ASCII structure")
}

/// `r"..."`, `r#"..."#`, `br"..."`: the literal's length in bytes.
fn raw_string_len(rest: &[u8]) -> Option<usize> {
    let start = if rest.starts_with(b"br") {
        2
    } else if rest.starts_with(b"r") {
        1
    } else {
        return None;
    };
    let hashes = rest[start..].iter().take_while(|&&b| b == b'#').count();
    if rest.get(start + hashes) != Some(&b'"') {
        return None;
    }
    let mut close = vec![b'"'];
    close.extend(std::iter::repeat_n(b'#', hashes));
    let body = start + hashes + 1;
    let end = rest[body..].windows(close.len()).position(|w| w == close.as_slice())?;
    Some(body + end + close.len())
}

/// `'x'`, `'\n'`, `'\u{..}'` at the start of `rest` (not a lifetime): the literal's length
/// in bytes.
fn char_literal_len(rest: &str) -> Option<usize> {
    let bytes = rest.as_bytes();
    if bytes.get(1) == Some(&b'\\') {
        let end = bytes.iter().skip(2).take(10).position(|&b| b == b'\'')?;
        return Some(end + 3);
    }
    let len = rest[1..].chars().next()?.len_utf8();
    (bytes.get(1 + len) == Some(&b'\'')).then_some(len + 2)
}

/// Where the next test-only attribute starts: `#[cfg(test)]` or `#[cfg(all(test, ...))]`.
fn next_test_attribute(code: &str) -> Option<(usize, usize)> {
    ["#[cfg(test)]", "#[cfg(all(test,"]
        .iter()
        .filter_map(|a| {
            code.find(a).map(|at| (at, code[at..].find(']').map_or(a.len(), |end| end + 1)))
        })
        .min()
}

/// The code with every test-only item removed (a `#[cfg(test)]` or `#[cfg(all(test, ...))]`
/// attribute, then an item up to its closing brace or semicolon).
fn without_test_items(code: &str) -> String {
    let mut out = String::with_capacity(code.len());
    let mut rest = code;
    while let Some((at, attribute_len)) = next_test_attribute(rest) {
        out.push_str(&rest[..at]);
        let item = &rest[at..];
        let mut depth = 0usize;
        let mut end = item.len();
        for (i, c) in item.char_indices().skip(attribute_len) {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = i + 1;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = i + 1;
                    break;
                }
                _ => {}
            }
        }
        rest = &item[end..];
    }
    out.push_str(rest);
    out
}

/// The top-level modules a piece of code names through `crate::` paths, `crate::{a, b::c}`
/// groups included.
fn crate_imports(code: &str, modules: &BTreeSet<String>) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
    };
    for (at, _) in code.match_indices("crate::") {
        let preceded_by_ident = code[..at]
            .chars()
            .next_back()
            .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$');
        if preceded_by_ident {
            continue;
        }
        let after = code[at + "crate::".len()..].trim_start();
        if let Some(group) = after.strip_prefix('{') {
            // Top-level names of the group: those at brace depth 0 within it.
            let mut depth = 0usize;
            let mut expect_name = true;
            let mut i = 0;
            let chars: Vec<char> = group.chars().collect();
            while i < chars.len() {
                let c = chars[i];
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => expect_name = true,
                    c if c.is_whitespace() => {}
                    c if expect_name && depth == 0 && (c.is_alphanumeric() || c == '_') => {
                        let name: String = ident(&chars[i..].iter().collect::<String>());
                        i += name.len();
                        if modules.contains(&name) {
                            found.insert(name);
                        }
                        expect_name = false;
                        continue;
                    }
                    _ => {}
                }
                i += 1;
            }
        } else {
            let name = ident(after);
            if modules.contains(&name) {
                found.insert(name);
            }
        }
    }
    found
}

/// Module -> the other top-level modules it imports, each with one file that does.
fn import_graph(src: &Path) -> BTreeMap<String, BTreeMap<String, PathBuf>> {
    let modules = top_level_modules(src);
    let mut graph: BTreeMap<String, BTreeMap<String, PathBuf>> =
        modules.iter().map(|m| (m.clone(), BTreeMap::new())).collect();
    let mut files = Vec::new();
    rust_files(src, &mut files);
    for file in files {
        let relative = file.strip_prefix(src).unwrap();
        let first = relative.components().next().unwrap().as_os_str().to_string_lossy();
        let module = first.strip_suffix(".rs").unwrap_or(&first).to_string();
        if !modules.contains(&module) {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        for imported in crate_imports(&without_test_items(&code_only(&text)), &modules) {
            if imported != module {
                graph
                    .get_mut(&module)
                    .unwrap()
                    .entry(imported)
                    .or_insert_with(|| relative.to_path_buf());
            }
        }
    }
    graph
}

/// The strongly connected components of more than one module (Tarjan).
fn cycles(graph: &BTreeMap<String, BTreeMap<String, PathBuf>>) -> Vec<Vec<String>> {
    struct State<'a> {
        graph: &'a BTreeMap<String, BTreeMap<String, PathBuf>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        found: Vec<Vec<String>>,
    }
    fn visit<'a>(v: &'a str, s: &mut State<'a>) {
        let next = s.index.len();
        s.index.insert(v, next);
        s.low.insert(v, next);
        s.stack.push(v);
        for w in s.graph[v].keys() {
            let w = w.as_str();
            if !s.index.contains_key(w) {
                visit(w, s);
                let low = s.low[v].min(s.low[w]);
                s.low.insert(v, low);
            } else if s.stack.contains(&w) {
                let low = s.low[v].min(s.index[w]);
                s.low.insert(v, low);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                component.push(w.to_string());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.found.push(component);
            }
        }
    }
    let mut state = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        found: Vec::new(),
    };
    for v in graph.keys() {
        if !state.index.contains_key(v.as_str()) {
            visit(v, &mut state);
        }
    }
    state.found
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn every_top_level_module_has_a_layer() {
    let missing: Vec<_> =
        top_level_modules(&src()).into_iter().filter(|m| layer_of(m).is_none()).collect();
    assert!(
        missing.is_empty(),
        "modules without a layer in tests/layering.rs (and ARCHITECTURE.md): {missing:?}"
    );
    for (_, modules) in LAYERS {
        for module in *modules {
            assert!(
                top_level_modules(&src()).contains(*module),
                "the layer table names `{module}`, which src/ does not have"
            );
        }
    }
}

#[test]
fn no_module_imports_from_a_higher_layer() {
    let graph = import_graph(&src());
    let mut violations = Vec::new();
    for (module, imports) in &graph {
        let Some(own) = layer_of(module) else { continue };
        for (imported, file) in imports {
            let Some(theirs) = layer_of(imported) else { continue };
            if theirs > own {
                violations.push(format!(
                    "src/{} imports crate::{imported} ({}) from {module} ({})",
                    file.display(),
                    LAYERS[theirs].0,
                    LAYERS[own].0
                ));
            }
        }
    }
    assert!(violations.is_empty(), "imports against the layering:\n{}", violations.join("\n"));
}

#[test]
fn no_import_cycle_between_top_level_modules() {
    let graph = import_graph(&src());
    let found = cycles(&graph);
    let described: Vec<String> = found
        .iter()
        .map(|component| {
            let edges: Vec<String> = component
                .iter()
                .flat_map(|m| {
                    graph[m]
                        .iter()
                        .filter(|(to, _)| component.contains(to))
                        .map(move |(to, file)| format!("{m} -> {to} (src/{})", file.display()))
                })
                .collect();
            format!("{component:?}:\n  {}", edges.join("\n  "))
        })
        .collect();
    assert!(found.is_empty(), "import cycles between top-level modules:\n{}", described.join("\n"));
}

#[test]
fn the_reader_finds_imports_and_ignores_comments_strings_and_tests() {
    let modules: BTreeSet<String> =
        ["env", "task", "rl", "plot"].iter().map(|s| s.to_string()).collect();
    let code = r##"
        use crate::env::Action;
        use crate::{rl::sac::Sac, task::{self, Task}};
        // use crate::plot::canvas;
        let s = "crate::plot";
        let r = r#"crate::plot"#;
        let c = '"'; let d = 'x';
        fn f<'a>(x: &'a str) {}
        #[cfg(test)]
        mod tests { use crate::plot::canvas; fn g() { if true { } } }
        #[cfg(all(test, feature = "render"))]
        mod render_tests { use crate::plot::canvas; }
        supercrate::plot::x();
    "##;
    let found = crate_imports(&without_test_items(&code_only(code)), &modules);
    assert_eq!(found, ["env", "rl", "task"].iter().map(|s| s.to_string()).collect());

    let mut graph: BTreeMap<String, BTreeMap<String, PathBuf>> = BTreeMap::new();
    for (from, to) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d"), ("d", "d2"), ("d2", "d")] {
        graph.entry(from.into()).or_default().insert(to.into(), PathBuf::new());
        graph.entry(to.into()).or_default();
    }
    graph.entry("e".into()).or_default().insert("a".into(), PathBuf::new());
    let mut found = cycles(&graph);
    found.sort();
    assert_eq!(found, vec![vec!["a", "b", "c"], vec!["d", "d2"]]);
}
