//! The rules ARCHITECTURE.md writes down ("Rules the tidy test checks"),
//! checked over the source tree as rust-analyzer's tidy test does: layers,
//! I/O and clocks, sizes, comments, and the code map. Each failure names the
//! file and line and the rule.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The layers in order; a file may use `crate::X` only for X at or before
/// its own layer.
const LAYERS: &[&str] = &["core", "learn", "mav", "config", "service", "app"];
/// Layers that must not do I/O or read a clock (and so must not use tokio).
const PURE: &[&str] = &["core", "learn", "mav", "config"];
const MAX_FILE_LINES: usize = 800;
const MAX_FN_LINES: usize = 120;

/// Files allowed past MAX_FILE_LINES (unit tests aside), each with why.
const LONG_FILES: &[(&str, &str)] = &[];

/// Functions allowed past MAX_FN_LINES, each with why.
const LONG_FNS: &[(&str, &str)] = &[(
    "benches/soak.rs::main",
    "one soak scenario printed minute by minute",
)];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if !p.ends_with("target") && !p.ends_with("corpus") && !p.ends_with("artifacts") {
                rust_files(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root())
        .unwrap_or(p)
        .to_string_lossy()
        .replace('\\', "/")
}

/// A Rust file split into code (comments and literal contents blanked,
/// newlines kept so offsets keep their lines) and its comments.
struct Lexed {
    code: String,
    /// (line, comment text)
    comments: Vec<(usize, String)>,
}

fn lex(src: &str) -> Lexed {
    let b = src.as_bytes();
    let mut code = String::with_capacity(src.len());
    let mut comments = vec![];
    let mut i = 0;
    let mut line = 1;
    let blank = |code: &mut String, s: &[u8]| {
        for &c in s {
            code.push(if c == b'\n' { '\n' } else { ' ' });
        }
    };
    while i < b.len() {
        let c = b[i];
        if c == b'/' && b.get(i + 1) == Some(&b'/') {
            let end = src[i..].find('\n').map_or(b.len(), |e| i + e);
            comments.push((line, src[i..end].to_string()));
            blank(&mut code, &b[i..end]);
            i = end;
        } else if c == b'/' && b.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            let start = i;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            comments.push((line, src[start..i].to_string()));
            line += src[start..i].matches('\n').count();
            blank(&mut code, &b[start..i]);
        } else if c == b'r'
            && (b.get(i + 1) == Some(&b'"') || b.get(i + 1) == Some(&b'#'))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        {
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                code.push('r');
                i += 1;
                continue;
            }
            let close = format!("\"{}", "#".repeat(hashes));
            let end = src[j + 1..]
                .find(&close)
                .map_or(b.len(), |e| j + 1 + e + close.len());
            code.push('"');
            blank(&mut code, &b[i + 1..end.saturating_sub(1).max(i + 1)]);
            code.push('"');
            line += src[i..end].matches('\n').count();
            i = end;
        } else if c == b'"' {
            let start = i;
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i = (i + 1).min(b.len());
            code.push('"');
            blank(&mut code, &b[start + 1..i.saturating_sub(1).max(start + 1)]);
            code.push('"');
            line += src[start..i].matches('\n').count();
        } else if c == b'\'' {
            // A char literal ('x', '\n', '\u{1F}') or a lifetime ('a).
            let rest = &src[i + 1..];
            let lit_len = if rest.starts_with("\\'") {
                Some(4)
            } else if rest.starts_with('\\') {
                rest.find('\'').map(|e| e + 2)
            } else {
                let mut ch = rest.chars();
                match (ch.next(), ch.next()) {
                    (Some(x), Some('\'')) => Some(x.len_utf8() + 2),
                    _ => None,
                }
            };
            match lit_len {
                Some(n) => {
                    code.push_str("' '");
                    blank(&mut code, &b[i..i + n][3.min(n)..]);
                    i += n;
                }
                None => {
                    code.push('\'');
                    i += 1;
                }
            }
        } else {
            if c == b'\n' {
                line += 1;
            }
            // Multi-byte characters are copied whole.
            let ch = src[i..].chars().next().unwrap();
            code.push(ch);
            i += ch.len_utf8();
        }
    }
    Lexed { code, comments }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset].matches('\n').count() + 1
}

/// The offset just past the brace block that opens at or after `from`.
fn block_end(code: &str, from: usize) -> Option<(usize, usize)> {
    let open = from + code[from..].find('{')?;
    let mut depth = 0;
    for (k, ch) in code[open..].char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return Some((open, open + k + 1));
                }
            }
            _ => {}
        }
    }
    None
}

/// The byte range of the file's `#[cfg(test)] mod ... { }` blocks.
fn test_ranges(code: &str) -> Vec<(usize, usize)> {
    let mut out = vec![];
    let mut at = 0;
    while let Some(k) = code[at..].find("#[cfg(test)]") {
        let start = at + k;
        let after = &code[start + 12..];
        let trimmed = after.trim_start();
        if trimmed.starts_with("mod ") || trimmed.starts_with("pub mod ") {
            let semi = after.find(';');
            let brace = after.find('{');
            if let (Some(b), s) = (brace, semi) {
                if s.is_none_or(|s| b < s) {
                    if let Some((_, end)) = block_end(code, start + 12) {
                        out.push((start, end));
                        at = end;
                        continue;
                    }
                }
            }
        }
        at = start + 12;
    }
    out
}

fn in_ranges(r: &[(usize, usize)], off: usize) -> bool {
    r.iter().any(|&(a, b)| off >= a && off < b)
}

fn layer_of(rel: &str) -> Option<&'static str> {
    let rest = rel.strip_prefix("src/")?;
    let first = rest.split('/').next()?;
    LAYERS.iter().copied().find(|l| *l == first)
}

struct Source {
    rel: String,
    text: String,
    lexed: Lexed,
    tests: Vec<(usize, usize)>,
}

fn sources(dirs: &[&str]) -> Vec<Source> {
    let mut files = vec![];
    for d in dirs {
        rust_files(&root().join(d), &mut files);
    }
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let lexed = lex(&text);
            let tests = test_ranges(&lexed.code);
            Source {
                rel: rel(&p),
                text,
                lexed,
                tests,
            }
        })
        .collect()
}

fn fail_if_any(rule: &str, problems: Vec<String>) {
    assert!(
        problems.is_empty(),
        "{rule} (ARCHITECTURE.md, \"Rules the tidy test checks\"):\n  {}",
        problems.join("\n  ")
    );
}

/// The files whose `unsafe` code ARCHITECTURE.md accounts for.
const UNSAFE_FILES: [&str; 4] = [
    "src/learn/kernels.rs",
    "src/learn/sparse.rs",
    "src/learn/optim.rs",
    "src/core/policy/columns.rs",
];

#[test]
fn tidy_unsafe_code_stays_in_its_four_files() {
    let srcs = sources(&["src", "python/src"]);
    fail_if_any(
        "`unsafe` only in the vector-unit files",
        unsafe_problems(&srcs),
    );
    for f in UNSAFE_FILES {
        assert!(
            srcs.iter()
                .any(|s| s.rel == f && s.lexed.code.contains("unsafe")),
            "{f} no longer has unsafe code: take it off UNSAFE_FILES and ARCHITECTURE.md"
        );
    }
}

fn unsafe_problems(sources: &[Source]) -> Vec<String> {
    sources
        .iter()
        .filter(|s| !UNSAFE_FILES.contains(&s.rel.as_str()))
        .filter_map(|s| {
            let at = s.lexed.code.find("unsafe")?;
            Some(format!("{}:{}: `unsafe`", s.rel, line_of(&s.text, at)))
        })
        .collect()
}

#[test]
fn tidy_lower_layers_do_no_io_and_read_no_clock() {
    fail_if_any(
        "core, learn, mav and config never use tokio, std::time, std::fs or std::net",
        io_problems(&sources(&["src"])),
    );
}

fn io_problems(sources: &[Source]) -> Vec<String> {
    let forbidden = [
        "tokio",
        "std::time",
        "std::fs",
        "std::net",
        "Instant::now",
        "SystemTime",
        "std::thread::sleep",
    ];
    let mut problems = vec![];
    for s in sources {
        let Some(layer) = layer_of(&s.rel) else {
            continue;
        };
        if !PURE.contains(&layer) {
            continue;
        }
        let code = &s.lexed.code;
        for f in forbidden {
            let mut at = 0;
            while let Some(k) = code[at..].find(f) {
                let off = at + k;
                at = off + f.len();
                let before = code[..off].chars().last().unwrap_or(' ');
                if before.is_alphanumeric() || before == '_' || in_ranges(&s.tests, off) {
                    continue;
                }
                problems.push(format!(
                    "{}:{}: `{f}` in layer `{layer}`",
                    s.rel,
                    line_of(code, off)
                ));
            }
        }
        // Grouped imports: `use std::{fs, time::Duration}`.
        let mut at = 0;
        while let Some(k) = code[at..].find("std::{") {
            let off = at + k;
            at = off + 6;
            let end = code[off..].find('}').map_or(code.len(), |e| off + e);
            let group = &code[off + 6..end];
            for m in ["fs", "time", "net"] {
                if group
                    .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .any(|w| w == m)
                    && !in_ranges(&s.tests, off)
                {
                    problems.push(format!(
                        "{}:{}: `std::{m}` in layer `{layer}`",
                        s.rel,
                        line_of(code, off)
                    ));
                }
            }
        }
    }
    problems
}

#[test]
fn tidy_layers_import_only_downwards() {
    fail_if_any(
        "a layer imports only itself and the layers before it (core, learn, mav, config, service, app)",
        layer_problems(&sources(&["src"])),
    );
}

fn layer_problems(sources: &[Source]) -> Vec<String> {
    let mut problems = vec![];
    for s in sources {
        let Some(layer) = layer_of(&s.rel) else {
            continue;
        };
        let mine = LAYERS.iter().position(|l| *l == layer).unwrap();
        let code = &s.lexed.code;
        let mut at = 0;
        while let Some(k) = code[at..].find("crate::") {
            let off = at + k;
            at = off + 7;
            let before = code[..off].chars().last().unwrap_or(' ');
            if before.is_alphanumeric() || before == '_' || before == '$' {
                continue;
            }
            let name: String = code[off + 7..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if let Some(theirs) = LAYERS.iter().position(|l| *l == name) {
                if theirs > mine {
                    problems.push(format!(
                        "{}:{}: layer `{layer}` uses `crate::{name}`",
                        s.rel,
                        line_of(code, off)
                    ));
                }
            }
        }
    }
    problems
}

/// Each `fn` of a file with its name, first line and length in lines.
fn functions(s: &Source) -> Vec<(String, usize, usize)> {
    let code = &s.lexed.code;
    let mut out = vec![];
    let mut at = 0;
    while let Some(k) = code[at..].find("fn ") {
        let off = at + k;
        at = off + 3;
        let before = code[..off].chars().last().unwrap_or(' ');
        if before.is_alphanumeric() || before == '_' {
            continue;
        }
        let name: String = code[off + 3..]
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if name.is_empty() {
            continue;
        }
        // A declaration without a body (trait item) ends at `;` first.
        let brace = code[off..].find('{').map(|b| off + b);
        let semi = code[off..].find(';').map(|b| off + b);
        let Some(b) = brace else { continue };
        if semi.is_some_and(|s| s < b) {
            continue;
        }
        if let Some((_, end)) = block_end(code, off) {
            let first = line_of(code, off);
            let last = line_of(code, end - 1);
            out.push((name, first, last - first + 1));
        }
    }
    out
}

#[test]
fn tidy_files_and_functions_stay_small() {
    let mut problems = vec![];
    let mut used: BTreeSet<&str> = BTreeSet::new();
    for s in sources(&["src", "tests", "benches", "fuzz/fuzz_targets"]) {
        let total = s.text.lines().count();
        let test_lines: usize = s
            .tests
            .iter()
            .map(|&(a, b)| line_of(&s.lexed.code, b) - line_of(&s.lexed.code, a) + 1)
            .sum();
        let lines = total - test_lines.min(total);
        match LONG_FILES.iter().find(|(f, _)| *f == s.rel) {
            Some((f, _)) => {
                used.insert(f);
            }
            None if lines > MAX_FILE_LINES => problems.push(format!(
                "{}: {lines} lines (unit tests aside), over {MAX_FILE_LINES}",
                s.rel
            )),
            None => {}
        }
        for (name, line, len) in functions(&s) {
            let key = format!("{}::{name}", s.rel);
            if len <= MAX_FN_LINES {
                continue;
            }
            match LONG_FNS.iter().find(|(f, _)| *f == key) {
                Some((f, _)) => {
                    used.insert(f);
                }
                None => problems.push(format!(
                    "{}:{line}: fn {name} is {len} lines, over {MAX_FN_LINES}",
                    s.rel
                )),
            }
        }
    }
    for (f, why) in LONG_FILES.iter().chain(LONG_FNS) {
        assert!(
            !why.trim().is_empty(),
            "allow-list entry {f} gives no reason"
        );
        if !used.contains(f) {
            problems.push(format!("allow-list entry {f} no longer needed: remove it"));
        }
    }
    fail_if_any(
        "a source file stays within 800 lines (unit tests aside) and a function within 120, unless allow-listed with a reason",
        problems,
    );
}

/// Comments (Rust `//`, `/* */`; Python and shell `#`) of every source file.
fn all_comments() -> Vec<(String, usize, String)> {
    let mut out = vec![];
    for s in sources(&["src", "tests", "benches", "fuzz/fuzz_targets", "examples"]) {
        for (line, c) in s.lexed.comments {
            out.push((s.rel.clone(), line, c));
        }
    }
    let mut files = vec![root().join("build.rs")];
    for d in [
        "tests/py", "examples", "scripts", "benches", "docker", ".ci", "python",
    ] {
        if let Ok(rd) = std::fs::read_dir(root().join(d)) {
            let mut v: Vec<_> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
            v.sort();
            // Rust files there were read above.
            files.extend(
                v.into_iter()
                    .filter(|p| p.is_file() && p.extension().is_none_or(|x| x != "rs")),
            );
        }
    }
    for p in files {
        let r = rel(&p);
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        if r.ends_with(".rs") {
            for (line, c) in lex(&text).comments {
                out.push((r.clone(), line, c));
            }
        } else if r.ends_with(".py")
            || r.ends_with(".sh")
            || r == ".ci/run"
            || r.contains("Dockerfile")
            || r.ends_with(".yml")
        {
            for (n, l) in text.lines().enumerate() {
                let t = l.trim_start();
                if t.starts_with('#') && !t.starts_with("#!") {
                    out.push((r.clone(), n + 1, t.to_string()));
                }
            }
        }
    }
    out
}

#[test]
fn tidy_comments_cite_no_issue_numbers() {
    let mut problems = vec![];
    for (file, line, c) in all_comments() {
        let lower = c.to_lowercase();
        let cites_issue = lower.match_indices("issue").any(|(k, _)| {
            let rest = lower[k + 5..].trim_start_matches([' ', '#']);
            rest.starts_with(|ch: char| ch.is_ascii_digit())
        }) || c.match_indices('#').any(|(k, _)| {
            c[k + 1..].starts_with(|ch: char| ch.is_ascii_digit())
                && (k == 0 || !c.as_bytes()[k - 1].is_ascii_alphanumeric())
        });
        if cites_issue || c.contains("DESIGN.md") {
            problems.push(format!("{file}:{line}: {}", c.trim()));
        }
    }
    fail_if_any(
        "comments say why, and cite neither issue numbers nor documents outside the repository (DESIGN.md)",
        problems,
    );
}

/// Expands `src/a/{b,c}.rs` into `src/a/b.rs`, `src/a/c.rs`.
fn expand(p: &str) -> Vec<String> {
    match (p.find('{'), p.find('}')) {
        (Some(a), Some(b)) if a < b => p[a + 1..b]
            .split(',')
            .flat_map(|x| expand(&format!("{}{}{}", &p[..a], x.trim(), &p[b + 1..])))
            .collect(),
        _ => vec![p.to_string()],
    }
}

#[test]
fn tidy_code_map_names_every_module_and_only_real_files() {
    let arch = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let start = arch
        .find("## Code map")
        .expect("ARCHITECTURE.md has a code map");
    let end = arch[start + 3..]
        .find("\n## ")
        .map_or(arch.len(), |e| start + 3 + e);
    let map = &arch[start..end];
    let mut named = BTreeSet::new();
    let mut problems = vec![];
    for row in map.lines().filter(|l| l.starts_with('|')) {
        let Some(first) = row.split('|').nth(1) else {
            continue;
        };
        for tick in first.split('`').skip(1).step_by(2) {
            for p in tick.split(", ").flat_map(expand) {
                let p = p.trim().to_string();
                if p.is_empty() {
                    continue;
                }
                if !root().join(&p).exists() {
                    problems.push(format!("code map names `{p}`, which does not exist"));
                }
                named.insert(p);
            }
        }
    }
    let mut files = vec![];
    rust_files(&root().join("src"), &mut files);
    for f in files {
        let r = rel(&f);
        let dir_entry = r
            .strip_suffix("mod.rs")
            .map(|d| named.contains(d))
            .unwrap_or(false);
        if !named.contains(&r) && !dir_entry {
            problems.push(format!("code map misses `{r}`"));
        }
    }
    fail_if_any(
        "the code map in ARCHITECTURE.md names every module file under src/ and nothing that does not exist",
        problems,
    );
}

fn fake(rel: &str, text: &str) -> Source {
    let lexed = lex(text);
    let tests = test_ranges(&lexed.code);
    Source {
        rel: rel.into(),
        text: text.into(),
        lexed,
        tests,
    }
}

#[test]
fn tidy_checks_catch_what_they_forbid() {
    // The rules fail on code that breaks them, and pass code that only
    // mentions the forbidden names in comments, strings or unit tests.
    let bad = [
        fake(
            "src/core/x.rs",
            "use std::fs;
fn f() { let t = std::time::Instant::now(); }
",
        ),
        fake(
            "src/mav/y.rs",
            "use std::{io, net::UdpSocket};
async fn g() { tokio::spawn(h()); }
",
        ),
        fake(
            "src/learn/z.rs",
            "use crate::service::files;
fn k() { crate::app::cli::run(); }
",
        ),
    ];
    let io = io_problems(&bad);
    for want in [
        "x.rs:1: `std::fs`",
        "x.rs:2: `std::time`",
        "x.rs:2: `Instant::now`",
        "y.rs:2: `tokio`",
        "y.rs:1: `std::net`",
    ] {
        assert!(
            io.iter().any(|p| p.contains(want)),
            "{want} not caught: {io:?}"
        );
    }
    let risky = fake("src/mav/u.rs", "// unsafe\nfn f() { unsafe { g() } }\n");
    assert_eq!(unsafe_problems(&[risky]), vec!["src/mav/u.rs:2: `unsafe`"]);
    let layers = layer_problems(&bad);
    assert_eq!(layers.len(), 2, "{layers:?}");
    assert!(layers[0].contains("layer `learn` uses `crate::service`"));
    let fine = [
        fake(
            "src/core/ok.rs",
            "// std::fs and tokio, in a comment
fn f() { let s = \"std::net\"; let c = crate::core::sim::X; }
#[cfg(test)]
mod tests {
    fn t() { std::fs::read(\"x\"); }
}
",
        ),
        fake(
            "src/service/io.rs",
            "use std::fs;
use tokio::net::UdpSocket;
use crate::app::cli;
",
        ),
    ];
    assert_eq!(io_problems(&fine), Vec::<String>::new());
    // The service may do I/O but must not reach up into app.
    assert_eq!(layer_problems(&fine).len(), 1);
    let long = fake(
        "src/core/l.rs",
        &format!("fn big() {{\n{}}}\n", "    x();\n".repeat(130)),
    );
    assert_eq!(functions(&long), vec![("big".to_string(), 1, 132)]);
}

#[test]
fn tidy_lexer_sees_through_strings_and_comments() {
    // The checks above are only as good as the lexer: strings, raw strings,
    // char literals and lifetimes must not hide or invent code.
    let l = lex("let s = \"std::fs { \"; // tokio\nlet r = r#\"crate::app\"#; let c = '{'; fn f<'a>(x: &'a u8) {}\n");
    assert!(!l.code.contains("std::fs"));
    assert!(!l.code.contains("tokio"));
    assert!(!l.code.contains("crate::app"));
    assert_eq!(l.comments, vec![(1, "// tokio".to_string())]);
    assert_eq!(l.code.matches('{').count(), 1);
    assert_eq!(l.code.lines().count(), 2);
    let s = Source {
        rel: "x.rs".into(),
        text: String::new(),
        tests: vec![],
        lexed: lex("fn a() {\n  if x { y }\n}\nfn b();\n"),
    };
    assert_eq!(functions(&s), vec![("a".to_string(), 1, 3)]);
    assert_eq!(
        expand("src/mav/{a,b}.rs"),
        vec!["src/mav/a.rs".to_string(), "src/mav/b.rs".to_string()]
    );
}
