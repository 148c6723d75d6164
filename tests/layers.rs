//! The dependency rules of the source tree, read from `use crate::...` and
//! `crate::...` paths in every file under src/: config imports no pipeline
//! or command; problem does not import toolpath; solve never imports report
//! or the pipeline; the core never imports the pipeline; nothing in the
//! library imports the CLI (which lives in the binary).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Every .rs file under `dir`.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(sources(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    out
}

/// The top-level module a file of src/ belongs to (`solve` for src/solve/gpu/lm.rs).
fn module_of(src: &Path, file: &Path) -> String {
    let relative = file.strip_prefix(src).unwrap();
    let first = relative.components().next().unwrap().as_os_str().to_string_lossy().into_owned();
    first.trim_end_matches(".rs").to_string()
}

/// The top-level modules a file names through `crate::`, in paths and in
/// `use crate::{...}` lists (nested, over several lines too).
fn imports(text: &str) -> BTreeSet<String> {
    let code: String = text.lines().map(|l| l.split("//").next().unwrap_or_default()).collect::<Vec<_>>().join("\n");
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect() };
    let mut out = BTreeSet::new();
    let mut rest = code.as_str();
    while let Some(at) = rest.find("crate::") {
        rest = &rest[at + "crate::".len()..];
        let Some(list) = rest.strip_prefix('{') else {
            out.insert(ident(rest));
            continue;
        };
        // The names at the list's top level: after its `{` and after each `,` at depth 1.
        let (mut depth, mut expect_name) = (1, true);
        for (i, c) in list.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 1 => break,
                '}' => depth -= 1,
                ',' if depth == 1 => expect_name = true,
                c if expect_name && (c.is_alphanumeric() || c == '_') => {
                    out.insert(ident(&list[i..]));
                    expect_name = false;
                }
                _ => {}
            }
        }
    }
    out.remove("");
    out
}

/// Which module may not import which.
const FORBIDDEN: &[(&str, &[&str])] = &[
    ("config", &["pipeline", "cli", "report"]),
    ("problem", &["toolpath", "pipeline", "cli", "report", "solve", "retime"]),
    ("solve", &["report", "pipeline", "cli", "config", "retime"]),
    ("robot", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath", "part"]),
    ("part", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath", "robot"]),
    ("toolpath", &["pipeline", "cli", "config", "problem", "solve", "report", "retime"]),
    ("band", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath"]),
    ("retime", &["pipeline", "cli", "config", "problem", "solve", "report", "toolpath"]),
    ("report", &["pipeline", "cli", "config", "solve"]),
    ("diff", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath"]),
    ("error", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath"]),
    ("memory", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath"]),
    ("progress", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath"]),
    ("testing", &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath"]),
    (
        "cache",
        &["pipeline", "cli", "config", "problem", "solve", "report", "retime", "toolpath", "part", "robot", "band"],
    ),
    ("sample", &["pipeline", "cli", "config", "problem", "solve", "retime", "toolpath"]),
    ("pipeline", &["cli"]),
];

#[test]
fn lower_layers_never_import_higher_ones() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut broken = Vec::new();
    let mut checked = BTreeSet::new();
    for file in sources(&src) {
        let module = module_of(&src, &file);
        if module == "cli" || module == "main" {
            continue;
        }
        if module == "lib" {
            continue;
        }
        let Some((_, forbidden)) = FORBIDDEN.iter().find(|(m, _)| *m == module) else {
            panic!("src/{module} has no rule in FORBIDDEN")
        };
        checked.insert(module.clone());
        let text = std::fs::read_to_string(&file).unwrap();
        for name in imports(&text) {
            if forbidden.contains(&name.as_str()) {
                broken.push(format!("{} ({module}) imports crate::{name}", file.display()));
            }
        }
    }
    assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
    // Every module of the library has a rule, and every rule a module (a new or renamed one
    // would otherwise pass unchecked).
    let rules: BTreeSet<String> = FORBIDDEN.iter().map(|(m, _)| m.to_string()).collect();
    assert_eq!(checked, rules, "rules and src/'s modules differ");
}

#[test]
fn the_binary_alone_speaks_anyhow_and_the_library_never_names_the_cli() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for file in sources(&src) {
        if module_of(&src, &file) == "cli" || file.ends_with("main.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(!text.contains("anyhow"), "{} uses anyhow (only the binary may)", file.display());
        assert!(!text.contains("mod cli") && !text.contains("crate::cli"), "{} names the CLI", file.display());
    }
}

#[test]
fn the_import_reader_sees_plain_braced_and_inline_paths() {
    let text = "use crate::solve::{Direct, Spike};\nuse crate::{band::X, robot};\nlet x = crate::toolpath::FrameMap::default(); // crate::cli\nuse crate::{\n    part::{Pose, Surface},\n    retime,\n};\n";
    let expected: BTreeSet<String> =
        ["solve", "band", "robot", "toolpath", "part", "retime"].iter().map(|s| s.to_string()).collect();
    assert_eq!(imports(text), expected);
}
