//! `rodshape completions bash|zsh|fish` and `rodshape man`: generated from the clap
//! definition, they name every subcommand (as `--help` lists them), and the man pages in
//! `docs/man/` are the ones the binary writes now (regenerate them with
//! `rodshape man --out-dir docs/man` when this fails).

use std::collections::BTreeSet;
use std::path::Path;

use crate::common::{ScratchDir, rodshape};

/// The subcommands `rodshape [PATH...] --help` lists, less `help`.
fn listed(path: &[&str]) -> Vec<String> {
    let o = rodshape().args(path).arg("--help").output().unwrap();
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout).into_owned();
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .filter(|c| c != "help")
        .collect()
}

/// Every subcommand path, `run`, `calibrate tare`, ... (from `--help`, recursively).
fn every_subcommand() -> Vec<Vec<String>> {
    let mut all = Vec::new();
    let mut todo: Vec<Vec<String>> = vec![Vec::new()];
    while let Some(path) = todo.pop() {
        let refs: Vec<&str> = path.iter().map(String::as_str).collect();
        for sub in listed(&refs) {
            let mut p = path.clone();
            p.push(sub);
            all.push(p.clone());
            todo.push(p);
        }
    }
    all
}

#[test]
fn the_completions_name_every_subcommand() {
    let subcommands = every_subcommand();
    for needed in [
        "run",
        "replay",
        "shape",
        "calibrate",
        "sweep",
        "bench",
        "completions",
        "man",
    ] {
        assert!(
            subcommands.iter().any(|p| p == &[needed]),
            "{needed} not in {subcommands:?}"
        );
    }
    assert!(
        subcommands.iter().any(|p| p.len() == 2),
        "no nested subcommand: {subcommands:?}"
    );
    for shell in ["bash", "zsh", "fish"] {
        let o = rodshape().args(["completions", shell]).output().unwrap();
        assert!(o.status.success(), "{shell}: {}", String::from_utf8_lossy(&o.stderr));
        let script = String::from_utf8_lossy(&o.stdout);
        for path in &subcommands {
            let name = path.last().unwrap();
            assert!(
                script.contains(name.as_str()),
                "{shell}: {path:?} not in its completions"
            );
        }
        // And the options of run, the file's among them.
        for option in ["config", "print-config", "budget-us", "stop-on-record-error"] {
            assert!(script.contains(option), "{shell}: --{option}");
        }
    }
    let o = rodshape().args(["completions", "powershell"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
}

#[test]
fn the_man_pages_name_every_subcommand_and_are_current() {
    let dir = ScratchDir::new("man");
    let o = rodshape().args(["man", "--out-dir"]).arg(&*dir).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let written: BTreeSet<String> = std::fs::read_dir(&*dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    // A page per subcommand, and the main page lists the subcommands.
    let main = std::fs::read_to_string(dir.join("rodshape.1")).unwrap();
    for path in every_subcommand() {
        let page = format!("rodshape-{}.1", path.join("-"));
        assert!(written.contains(&page), "{page} not in {written:?}");
        if path.len() == 1 {
            assert!(
                main.contains(&format!("rodshape\\-{}", path[0])),
                "rodshape.1 does not name {}",
                path[0]
            );
        }
    }
    let run = std::fs::read_to_string(dir.join("rodshape-run.1")).unwrap();
    assert!(run.contains("Exit codes") && run.contains("print\\-config"), "{run}");
    // The repository's pages are these, byte for byte.
    let kept_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/man");
    let kept: BTreeSet<String> = std::fs::read_dir(&kept_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".1"))
        .collect();
    let stale = "docs/man is not what `rodshape man` writes now: run `cargo run -- man --out-dir docs/man`";
    assert_eq!(kept, written, "{stale}");
    for page in &written {
        let now = std::fs::read(dir.join(page)).unwrap();
        let then = std::fs::read(kept_dir.join(page)).unwrap();
        assert!(now == then, "{page}: {stale}");
    }
}
