//! Every documentation link resolves inside the repository.
//!
//! - In every tracked Markdown file, every relative link or image (`[text](target)`,
//!   `[id]: target`) must name a file or folder of the repository, never one outside
//!   it (a clone has nothing beside itself), and its `#anchor`, if any, must be a
//!   heading of the target Markdown file (GitHub's anchor rule).
//! - A Markdown file named in inline code (`` `docs/MODEL.md` ``) in a Markdown file,
//!   or anywhere in a tracked `.rs` or `.toml` file, must exist too, relative to the
//!   naming file or to the repository root.
//!
//! - The files a reader starts from are among those checked: README.md,
//!   ARCHITECTURE.md, every Markdown file in `docs/` (the guide) and in `calib/`.
//! - README.md is a front page: under 300 lines, with the two commands that work on a
//!   fresh machine (the daemon on its simulated sensor; the tests, exactly what
//!   `.ci/run` runs) and its "Conventions"; the guide's index (`docs/README.md`) links
//!   every page of the guide.
//!
//! Web links (`https:` and the like) are not followed: tests resolve no hostnames.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The repository's files (`git ls-files`: tracked, and new ones not ignored), or, where there is no git
/// checkout (a source archive), every file outside `target/` and dot-directories.
fn tracked_files() -> Vec<PathBuf> {
    let root = root();
    let git = Command::new("git")
        .arg("-C")
        .arg(&root)
        .args(["ls-files", "-z", "--cached", "--others", "--exclude-standard"])
        .output();
    if let Ok(out) = git
        && out.status.success()
        && !out.stdout.is_empty()
    {
        return out
            .stdout
            .split(|b| *b == 0)
            .filter(|p| !p.is_empty())
            .map(|p| PathBuf::from(String::from_utf8_lossy(p).into_owned()))
            .filter(|p| root.join(p).is_file())
            .collect();
    }
    let mut files = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(root.join(&dir)).unwrap() {
            let entry = entry.unwrap();
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') || (dir.as_os_str().is_empty() && name == "target") {
                continue;
            }
            let rel = dir.join(&name);
            if entry.file_type().unwrap().is_dir() {
                stack.push(rel);
            } else {
                files.push(rel);
            }
        }
    }
    files
}

/// `path` made lexically normal relative to the root; `None` when it climbs out.
fn normalise(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::Normal(p) => out.push(p),
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(out)
}

/// GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens.
fn slug(heading: &str) -> String {
    let text = strip_inline_markup(heading);
    text.trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// Heading text as rendered: code ticks and emphasis dropped, links to their text.
fn strip_inline_markup(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find('[') {
        out.push_str(&rest[..i]);
        let after = &rest[i + 1..];
        match after.find("](").and_then(|j| after[j..].find(')').map(|k| (j, j + k))) {
            Some((j, end)) => {
                out.push_str(&after[..j]);
                rest = &after[end + 1..];
            }
            None => {
                out.push('[');
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out.replace(['`', '*'], "")
}

/// The lines of a Markdown file outside fenced and indented code blocks, with
/// their 1-based numbers.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut fence: Option<&str> = None;
    let mut prev_blank = true;
    let mut in_indented = false;
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim_start();
        let blank = trimmed.is_empty();
        if let Some(f) = fence {
            if trimmed.starts_with(f) {
                fence = None;
            }
            prev_blank = false;
            continue;
        }
        if trimmed.starts_with("```") || trimmed.starts_with("~~~") {
            fence = Some(&trimmed[..3]);
            in_indented = false;
            continue;
        }
        let indented = line.starts_with("    ") || line.starts_with('\t');
        if in_indented && !blank && !indented {
            in_indented = false;
        } else if !in_indented && indented && prev_blank && !blank {
            in_indented = true;
        }
        prev_blank = blank;
        if !in_indented {
            out.push((i + 1, line));
        }
    }
    out
}

/// The anchors of a Markdown file's headings (with GitHub's `-1`, `-2` for repeats).
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    for (_, line) in prose_lines(text) {
        let t = line.trim_start();
        if t.starts_with('#') {
            let heading = t.trim_start_matches('#');
            if heading.starts_with(' ') {
                let base = slug(heading);
                let mut s = base.clone();
                let mut n = 0;
                while seen.contains(&s) {
                    n += 1;
                    s = format!("{base}-{n}");
                }
                seen.insert(s);
            }
        }
    }
    seen
}

/// The line with inline code spans removed, and the spans.
fn split_code_spans(line: &str) -> (String, Vec<&str>) {
    let mut prose = String::new();
    let mut spans = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find('`') {
        prose.push_str(&rest[..i]);
        let ticks = rest[i..].bytes().take_while(|b| *b == b'`').count();
        let open = &rest[i..i + ticks];
        let after = &rest[i + ticks..];
        match after.find(open) {
            Some(j) => {
                spans.push(after[..j].trim());
                prose.push(' ');
                rest = &after[j + ticks..];
            }
            None => {
                prose.push_str(open);
                rest = after;
            }
        }
    }
    prose.push_str(rest);
    (prose, spans)
}

/// Link targets on one line of prose: `](target)` and `[id]: target`.
fn link_targets(prose: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = prose;
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        // Balanced parentheses inside the target; an optional "title" after a space.
        let mut depth = 0usize;
        let mut end = None;
        for (k, c) in after.char_indices() {
            match c {
                '(' => depth += 1,
                ')' if depth == 0 => {
                    end = Some(k);
                    break;
                }
                ')' => depth -= 1,
                _ => {}
            }
        }
        let Some(end) = end else { break };
        let target = after[..end].trim();
        let target = target.split_once(" \"").map_or(target, |(t, _)| t);
        out.push(target.trim_matches(['<', '>']).to_owned());
        rest = &after[end..];
    }
    let t = prose.trim_start();
    if t.starts_with('[')
        && let Some(k) = t.find("]:")
    {
        let target = t[k + 2..].split_whitespace().next().unwrap_or("");
        if !target.is_empty() {
            out.push(target.to_owned());
        }
    }
    out
}

fn is_web(target: &str) -> bool {
    target.split_once(':').is_some_and(|(scheme, _)| {
        !scheme.is_empty() && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+.-".contains(c))
    })
}

/// Checks one relative link from `from` (a file of the repository); the problem, if any.
fn check_link(root: &Path, from: &Path, target: &str) -> Option<String> {
    if target.is_empty() {
        return Some("empty link target".into());
    }
    if is_web(target) {
        return None;
    }
    let (path, anchor) = match target.split_once('#') {
        Some((p, a)) => (p, Some(a)),
        None => (target, None),
    };
    if path.starts_with('/') {
        return Some(format!("{target}: an absolute path, outside the repository"));
    }
    let resolved = if path.is_empty() {
        Some(from.to_path_buf())
    } else {
        normalise(&from.parent().unwrap_or(Path::new("")).join(path))
    };
    let Some(resolved) = resolved else {
        return Some(format!("{target}: points outside the repository"));
    };
    let full = root.join(&resolved);
    if !full.exists() {
        return Some(format!("{target}: {} does not exist", resolved.display()));
    }
    if let Some(anchor) = anchor
        && full.extension().is_some_and(|e| e == "md")
    {
        let text = std::fs::read_to_string(&full).unwrap();
        let known = anchors(&text);
        if !known.contains(anchor) {
            return Some(format!(
                "{target}: no heading #{anchor} in {} (it has: {})",
                resolved.display(),
                known.into_iter().collect::<Vec<_>>().join(", ")
            ));
        }
    }
    None
}

/// A Markdown file named in text (inline code or source): it must exist relative to
/// the naming file or to the root, inside the repository.
fn check_named_md(root: &Path, from: &Path, name: &str) -> Option<String> {
    let path = name.split_once('#').map_or(name, |(p, _)| p);
    let here = normalise(&from.parent().unwrap_or(Path::new("")).join(path));
    let top = normalise(Path::new(path));
    let found = [here, top].into_iter().flatten().any(|p| root.join(p).is_file());
    if found {
        None
    } else if path.starts_with("..") || path.starts_with('/') {
        Some(format!("{name}: outside the repository"))
    } else {
        Some(format!("{name}: no such file in the repository"))
    }
}

/// Paths to Markdown files named in a piece of text (`[A-Za-z0-9_./-]+\.md`).
fn named_md_files(text: &str) -> Vec<&str> {
    let bytes = text.as_bytes();
    let path_char = |b: u8| b.is_ascii_alphanumeric() || b"_./-".contains(&b);
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(i) = text[from..].find(".md") {
        let end = from + i + 3;
        from = end;
        if bytes.get(end).is_some_and(|b| b.is_ascii_alphanumeric()) {
            continue; // ".mdx", ".md5"...
        }
        let mut start = end - 3;
        while start > 0 && path_char(bytes[start - 1]) {
            start -= 1;
        }
        let name = &text[start..end];
        // "https://host/x.md": the scheme's colon stops the scan at "//".
        if name.len() > 3 && !name.starts_with(".md") && !name.starts_with("//") {
            out.push(name);
        }
    }
    out
}

/// The Markdown files a reader starts from: README.md, ARCHITECTURE.md, and every
/// Markdown file in `docs/` and `calib/` (on disk, whatever git says).
fn must_be_checked(root: &Path) -> Vec<PathBuf> {
    let mut out = vec![PathBuf::from("README.md"), PathBuf::from("ARCHITECTURE.md")];
    for dir in ["docs", "calib"] {
        let mut found: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .filter(|n| n.to_string_lossy().ends_with(".md"))
            .map(|n| Path::new(dir).join(n))
            .collect();
        found.sort();
        out.extend(found);
    }
    out
}

/// A Markdown text's indented lines (the README's commands), each without a trailing `# comment`.
fn indented_commands(text: &str) -> Vec<&str> {
    text.lines()
        .filter_map(|l| l.strip_prefix("    "))
        .map(|l| l.split(" #").next().unwrap_or(l).trim_end())
        .collect()
}

#[test]
fn the_readme_is_a_front_page() {
    let root = root();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let lines = readme.lines().count();
    assert!(
        lines < 300,
        "README.md has {lines} lines: it is the front page (under 300); move detail into the guide, docs/"
    );
    // The two commands that work on a fresh machine, exactly.
    let commands = indented_commands(&readme);
    for command in ["cargo run --release -- run", "cargo test --workspace"] {
        assert!(
            commands.contains(&command),
            "README.md lost its command `{command}` (an indented line of its own): {commands:?}"
        );
    }
    // CI runs exactly the README's test command.
    let ci = std::fs::read_to_string(root.join(".ci/run")).unwrap();
    assert!(
        ci.lines().any(|l| l.trim() == "cargo test --workspace"),
        ".ci/run does not run the README's test command `cargo test --workspace`"
    );
    // The conventions stay on the front page.
    assert!(
        anchors(&readme).contains("conventions"),
        "README.md lost its \"Conventions\" section"
    );
    // The guide's index links every page of the guide.
    let index_path = Path::new("docs/README.md");
    let index = std::fs::read_to_string(root.join(index_path)).unwrap();
    let linked: BTreeSet<PathBuf> = prose_lines(&index)
        .into_iter()
        .flat_map(|(_, line)| link_targets(&split_code_spans(line).0))
        .filter(|t| !is_web(t))
        .filter_map(|t| normalise(&Path::new("docs").join(t.split('#').next().unwrap_or(""))))
        .collect();
    for page in must_be_checked(&root) {
        if page.starts_with("docs") && page != index_path {
            assert!(
                linked.contains(&page),
                "docs/README.md (the guide's index) does not link {}",
                page.display()
            );
        }
    }
}

#[test]
fn every_doc_link_resolves_inside_the_repository() {
    let root = root();
    let files = tracked_files();
    let markdown: Vec<&PathBuf> = files
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    assert!(
        markdown.iter().any(|p| p.as_path() == Path::new("README.md")),
        "no README.md among {files:?}"
    );
    for must in must_be_checked(&root) {
        assert!(
            markdown.iter().any(|p| **p == must),
            "{} is not among the checked Markdown files {markdown:?}",
            must.display()
        );
    }
    let mut problems = Vec::new();
    let mut links = 0;
    for file in &markdown {
        let text = std::fs::read_to_string(root.join(file)).unwrap();
        for (n, line) in prose_lines(&text) {
            let (prose, spans) = split_code_spans(line);
            for target in link_targets(&prose) {
                links += 1;
                if let Some(p) = check_link(&root, file, &target) {
                    problems.push(format!("{}:{n}: {p}", file.display()));
                }
            }
            for span in spans {
                for name in named_md_files(span) {
                    if let Some(p) = check_named_md(&root, file, name) {
                        problems.push(format!("{}:{n}: `{span}`: {p}", file.display()));
                    }
                }
            }
        }
    }
    // This file names missing Markdown files on purpose (the checker's own test).
    let sources = files
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "rs" || e == "toml"))
        .filter(|p| p.as_path() != Path::new("tests/it/doc_links.rs"));
    for file in sources {
        let Ok(text) = std::fs::read_to_string(root.join(file)) else {
            continue;
        };
        for (n, line) in text.lines().enumerate() {
            for name in named_md_files(line) {
                if let Some(p) = check_named_md(&root, file, name) {
                    problems.push(format!("{}:{}: {p}", file.display(), n + 1));
                }
            }
        }
    }
    eprintln!("{} Markdown files, {links} links checked", markdown.len());
    assert!(links > 0, "no links found: the scanner is broken");
    assert!(problems.is_empty(), "unresolved doc links:\n{}", problems.join("\n"));
}

#[test]
fn the_checker_catches_what_it_must() {
    let root = root();
    let readme = Path::new("README.md");
    let model = Path::new("docs/MODEL.md");
    // A link climbing out of the clone, a missing file, a wrong anchor, an absolute path.
    assert!(
        check_link(&root, readme, "../shared/THEORY.md")
            .unwrap()
            .contains("outside")
    );
    assert!(
        check_link(&root, readme, "docs/NOPE.md")
            .unwrap()
            .contains("does not exist")
    );
    assert!(
        check_link(&root, readme, "docs/MODEL.md#no-such-heading")
            .unwrap()
            .contains("no heading")
    );
    assert!(check_link(&root, readme, "/etc/passwd").unwrap().contains("absolute"));
    assert!(check_link(&root, readme, "#nope").is_some());
    // And passes what it must.
    assert_eq!(check_link(&root, readme, "docs/MODEL.md#frames-units-and-signs"), None);
    assert_eq!(check_link(&root, model, "limits.md#limits-found-so-far"), None);
    // Inside the guide (docs/) links are relative to docs/: a link moved out of the
    // README unchanged is caught.
    let guide = Path::new("docs/rod-files.md");
    assert_eq!(check_link(&root, guide, "MODEL.md#stretch-and-shear-cosserat"), None);
    assert_eq!(check_link(&root, guide, "../calib/README.md#rod-files"), None);
    assert_eq!(check_link(&root, guide, "#gravity-per-sample-a-base-that-tilts"), None);
    assert!(
        check_link(&root, guide, "docs/MODEL.md")
            .unwrap()
            .contains("does not exist")
    );
    assert!(
        check_link(&root, guide, "calib/README.md")
            .unwrap()
            .contains("does not exist")
    );
    assert!(
        check_link(&root, guide, "limits.md#no-such-limit")
            .unwrap()
            .contains("no heading")
    );
    assert!(
        check_link(&root, guide, "../../shared/THEORY.md")
            .unwrap()
            .contains("outside")
    );
    assert_eq!(check_link(&root, readme, "docs/limits.md#limits-found-so-far"), None);
    assert_eq!(check_link(&root, readme, "#conventions"), None);
    // The front page's commands: indented lines, a trailing comment dropped.
    assert_eq!(
        indented_commands("x\n\n    cargo test --workspace\n    cargo run -- run   # a note\n"),
        ["cargo test --workspace", "cargo run -- run"]
    );
    assert_eq!(check_link(&root, model, "#the-schemes"), None);
    assert_eq!(check_link(&root, readme, "https://example.invalid/x.md"), None);
    assert_eq!(check_link(&root, readme, "calib/"), None);
    // Named Markdown files in code and sources.
    assert!(check_named_md(&root, readme, "../shared/THEORY.md").is_some());
    assert!(check_named_md(&root, readme, "THEORY.md").is_some());
    assert_eq!(
        check_named_md(&root, Path::new("calib/README.md"), "calib/IDENTIFICATION.md"),
        None
    );
    assert_eq!(
        check_named_md(&root, Path::new("calib/README.md"), "IDENTIFICATION.md"),
        None
    );
    assert_eq!(
        named_md_files("see `../shared/THEORY.md` and docs/MODEL.md."),
        ["../shared/THEORY.md", "docs/MODEL.md"]
    );
    // Parsing: links beside code spans, reference definitions, headings with markup.
    let (prose, spans) = split_code_spans("a [`x`](docs/MODEL.md) and `[y](nope.md)`");
    assert_eq!(link_targets(&prose), ["docs/MODEL.md"]);
    assert_eq!(spans, ["x", "[y](nope.md)"]);
    assert_eq!(link_targets("[id]: calib/README.md"), ["calib/README.md"]);
    assert_eq!(
        slug(" `chain`: the paper's serial chain (order 1)"),
        "chain-the-papers-serial-chain-order-1"
    );
    assert_eq!(slug(" Frames, units and signs"), "frames-units-and-signs");
    let lines = prose_lines("a\n\n    [x](code.md)\n```\n[y](fenced.md)\n```\nb [z](ok.md)\n");
    assert_eq!(lines.iter().map(|l| l.1).collect::<Vec<_>>(), ["a", "", "b [z](ok.md)"]);
}

/// Repository paths named in a text (`src/...`, `tests/...`, `benches/...`, `examples/...`,
/// `firmware-sim/...`, `assets/...`, ending in a file extension): the source files the docs
/// and comments point a reader to.
fn named_sources(text: &str) -> Vec<&str> {
    const TOPS: [&str; 6] = ["src/", "tests/", "benches/", "examples/", "firmware-sim/", "assets/"];
    let bytes = text.as_bytes();
    let path_char = |b: u8| b.is_ascii_alphanumeric() || b"_./-".contains(&b);
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let starts = (i == 0 || !path_char(bytes[i - 1])) && TOPS.iter().any(|t| bytes[i..].starts_with(t.as_bytes()));
        if !starts {
            i += 1;
            continue;
        }
        let mut end = i;
        while end < bytes.len() && path_char(bytes[end]) {
            end += 1;
        }
        let name = text[i..end].trim_end_matches('.');
        let file = name.rsplit('/').next().unwrap_or("");
        if file.contains('.') && !matches!(bytes.get(end), Some(b'*' | b'{' | b'<')) {
            out.push(name);
        }
        i = end.max(i + 1);
    }
    out
}

/// Every source file a document or a comment names exists: a test, module or example that
/// moved leaves no stale path behind (`tests/daemon.rs` after the move to `tests/it/`).
#[test]
fn every_source_path_named_exists() {
    let root = root();
    let mut missing = Vec::new();
    for file in tracked_files() {
        let text_file = file.extension().is_some_and(|e| e == "md" || e == "rs" || e == "toml")
            || file.as_path() == Path::new(".ci/run");
        if !text_file || file.as_path() == Path::new("tests/it/doc_links.rs") {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(root.join(&file)) else {
            continue;
        };
        for name in named_sources(&text) {
            // Relative to the root, or (firmware-sim's own files) to the naming file's crate.
            let crate_dir = if file.starts_with("firmware-sim") {
                "firmware-sim"
            } else {
                ""
            };
            if !root.join(name).exists() && !root.join(crate_dir).join(name).exists() {
                missing.push(format!("{}: {name}", file.display()));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "named but not in the repository:\n{}",
        missing.join("\n")
    );
}

#[test]
fn named_sources_finds_paths_and_skips_patterns() {
    assert_eq!(
        named_sources("see `tests/it/daemon.rs`, src/daemon/mod.rs. and tests/*.rs, tests/it/"),
        ["tests/it/daemon.rs", "src/daemon/mod.rs"]
    );
    assert_eq!(named_sources("resrc/x.rs mysrc/y.rs"), Vec::<&str>::new());
}
