//! `rodshape calibrate actuation` end to end: the worked example of calib/IDENTIFICATION.md
//! ("Actuator gains") run as the page shows it, a fit from full shapes, and the refusals.
//! The truth is a rod file the recordings were simulated from (`calibrate simulate`: the
//! library's forward map with known gains, seeded noise); the gains found must lie within
//! a few of their reported standard errors of it.

use crate::common;
use common::ScratchFile;

use std::path::Path;
use std::process::{Command, Output};

use rodshape::Rod;
use rodshape::rod::ActuatorKind;

/// The repository: the example's paths are relative to it.
fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn rodshape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

/// `rodshape` with these whitespace-separated words (scratch paths have no spaces).
fn rodshape_words(words: &str) -> Output {
    rodshape(&words.split_whitespace().collect::<Vec<_>>())
}

fn scratch(name: &str) -> ScratchFile {
    ScratchFile::new("calibrate-actuation", name)
}

fn read_rod(path: &Path) -> Rod {
    Rod::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The text of a section of a Markdown page: from its heading to the next of its level.
fn section<'a>(page: &'a str, heading: &str) -> &'a str {
    let start = page.find(heading).unwrap_or_else(|| panic!("no {heading:?}"));
    let rest = &page[start + heading.len()..];
    let end = rest.find("\n## ").unwrap_or(rest.len());
    &rest[..end]
}

/// The fenced blocks of `text` with the given info string, in order.
fn blocks<'a>(text: &'a str, info: &str) -> Vec<&'a str> {
    let open = format!("```{info}\n");
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find(&open) {
        let body = &rest[i + open.len()..];
        let end = body.find("```").expect("a closed block");
        out.push(&body[..end]);
        rest = &body[end + 3..];
    }
    out
}

/// The gains the report prints for an actuator: (value, standard error) or None (not identified).
fn reported(report: &str, name: &str) -> Vec<Option<(f64, f64)>> {
    report
        .lines()
        .filter(|l| l.starts_with(&format!("  {name} ")))
        .map(|l| {
            let words: Vec<&str> = l.split_whitespace().collect();
            let pm = words.iter().position(|w| *w == "±")?;
            Some((words[pm - 1].parse().unwrap(), words[pm + 1].parse().unwrap()))
        })
        .collect()
}

/// An actuator's gains in a rod file: a tendon's offset, a chamber's curvature.
fn gains(rod: &Rod, name: &str) -> Vec<f64> {
    let i = (0..rod.actuators.len())
        .find(|&i| rod.actuator_name(i) == name)
        .unwrap();
    let a = &rod.actuators[i];
    match a.kind {
        ActuatorKind::Tendon => a.offset.unwrap().to_vec(),
        ActuatorKind::Chamber => a.curvature.unwrap().to_vec(),
    }
}

/// Every identified gain of `name` within `k` standard errors of the truth; the fitted
/// rod file holds the reported value.
fn check_against_truth(report: &str, fitted: &Rod, truth: &Rod, name: &str, k: f64) {
    let found = reported(report, name);
    assert!(!found.is_empty(), "no gains of {name} in\n{report}");
    for (c, (e, (t, f))) in found
        .iter()
        .zip(gains(truth, name).iter().zip(gains(fitted, name)))
        .enumerate()
    {
        let (value, se) = e.unwrap_or_else(|| panic!("{name}[{c}] not identified:\n{report}"));
        assert!(se > 0.0 && se.is_finite(), "{name}[{c}]: standard error {se}");
        assert!((value - t).abs() <= k * se, "{name}[{c}]: {value} ± {se}, truth {t}");
        assert!(
            (value - f).abs() <= 1e-4 * f.abs() + 1e-9,
            "{name}[{c}]: report {value}, rod file {f}"
        );
    }
}

/// Two JSON values equal to 1e-12 (relative) in every number: the same recording,
/// whatever the last bit of a libm.
fn same_json(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1e-300)
        }
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same_json(p, q)),
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same_json(v, w)))
        }
        _ => a == b,
    }
}

/// The page's commands, run in order with their `--out` files in a scratch folder (the
/// page's names replaced by the scratch ones in what they print): each prints what the
/// page shows, the recording is the one in calib/, the rod file is the page's, and the
/// gains are the truth's within their standard errors, `t_z` (never pulled) said to be
/// unidentifiable and kept.
#[test]
fn worked_example_reproduces_the_page() {
    let page = std::fs::read_to_string(root().join("calib/IDENTIFICATION.md")).unwrap();
    let text = section(&page, "\n## Actuator gains\n");
    let mut outs: Vec<(String, ScratchFile)> = Vec::new();
    let mut reports = Vec::new();
    for block in blocks(text, "text") {
        let mut lines = block.lines().peekable();
        while let Some(line) = lines.next() {
            let command = line.strip_prefix("$ rodshape ").expect("a command line");
            let mut expected = String::new();
            while let Some(l) = lines.next_if(|l| !l.starts_with("$ ")) {
                expected += l;
                expected.push('\n');
            }
            let mut args: Vec<String> = command.split_whitespace().map(str::to_owned).collect();
            if let Some(i) = args.iter().position(|a| a == "--out") {
                let name = args[i + 1].clone();
                let file = scratch(Path::new(&name).file_name().unwrap().to_str().unwrap());
                outs.push((name, file));
            }
            // Every file an earlier command wrote is read from the scratch folder.
            for a in args.iter_mut() {
                if let Some((_, f)) = outs.iter().find(|(n, _)| n == a) {
                    *a = f.display().to_string();
                }
            }
            for (name, file) in &outs {
                expected = expected.replace(name.as_str(), &file.display().to_string());
            }
            let refs: Vec<&str> = args.iter().map(String::as_str).collect();
            let out = rodshape(&refs);
            let printed = String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "{command}:\n{printed}");
            assert_eq!(printed, expected, "{command}: the page shows another output");
            reports.push(printed);
        }
    }
    let out_of = |name: &str| &outs.iter().find(|(n, _)| n == name).expect(name).1;
    // The recording written is the one in calib/ (to round-off).
    let written = std::fs::read_to_string(out_of("calib/actuated-tip.jsonl")).unwrap();
    let committed = std::fs::read_to_string(root().join("calib/actuated-tip.jsonl")).unwrap();
    assert_eq!(written.lines().count(), committed.lines().count());
    for (i, (a, b)) in written.lines().zip(committed.lines()).enumerate() {
        let (a, b): (serde_json::Value, serde_json::Value) =
            (serde_json::from_str(a).unwrap(), serde_json::from_str(b).unwrap());
        assert!(same_json(&a, &b), "line {}: {a} vs calib's {b}", i + 1);
    }
    // The rod file is the page's.
    let rod_path = out_of("tendon-rod-calibrated.toml");
    let rod_text = std::fs::read_to_string(rod_path).unwrap();
    let shown = blocks(text, "toml");
    assert_eq!(shown.len(), 1);
    let mut shown = shown[0].to_owned();
    for (name, file) in &outs {
        shown = shown.replace(name.as_str(), &file.display().to_string());
    }
    assert_eq!(rod_text, shown, "the rod file written is not the page's");
    // The gains against the truth; t_z never pulled.
    let report = reports.iter().find(|r| r.contains("actuator gains")).unwrap();
    let fitted = read_rod(rod_path);
    let truth = read_rod(&root().join("calib/tendon-rod-truth.toml"));
    for name in ["t_y", "tip_chamber"] {
        check_against_truth(report, &fitted, &truth, name, 4.0);
    }
    let tz: Vec<&str> = report.lines().filter(|l| l.starts_with("  t_z ")).collect();
    assert_eq!(tz.len(), 2, "{report}");
    assert!(
        tz.iter()
            .all(|l| l.contains("not identifiable") && l.contains("never actuated"))
    );
    let nominal = read_rod(&root().join("calib/tendon-rod.toml"));
    assert_eq!(gains(&fitted, "t_z"), gains(&nominal, "t_z"));
}

/// From full shapes: a rod with one tendon and one chamber over part of its length, the
/// fit started from nominal gains well off the truth, recovers both within a few standard
/// errors; the rod file keeps the stiffness as it was. The chamber's ends are nodes of the
/// 30 segments both the simulation and the fit use (a step across an end is first order:
/// a finer forward map than the recording's would see another rod there).
#[test]
fn full_shapes_recover_a_tendon_and_a_chamber() {
    let base = "length = 0.3\n[stiffness]\ntwist = 0.04\nbend_y = 0.08\nbend_z = 0.12\n[section]\nradius = 0.008\n";
    let rod = |offset: &str, curvature: &str| {
        format!(
            "{base}[[actuator]]\nname = \"pull\"\nkind = \"tendon\"\noffset = {offset}\n\
             [[actuator]]\nname = \"bellows\"\nkind = \"chamber\"\ncurvature = {curvature}\nfrom = 0.05\nto = 0.25\n"
        )
    };
    let (truth_file, prior_file) = (scratch("truth.toml"), scratch("prior.toml"));
    std::fs::write(&truth_file, rod("[0.0035, -0.002]", "[0.0, 0.6, -0.9]")).unwrap();
    std::fs::write(&prior_file, rod("[0.005, 0.0]", "[0.0, 0.5, -0.5]")).unwrap();
    let (recording, out) = (scratch("shapes.jsonl"), scratch("fitted.toml"));
    let (t, r, o) = (truth_file.display(), recording.display(), out.display());
    let sim = rodshape_words(&format!(
        "calibrate simulate --rod {t} --samples 30 --segments 30 --noise 0.002 --actuation-noise 0.002 \
         --record shape --seed 5 --out {r}"
    ));
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let p = prior_file.display();
    let fit = rodshape_words(&format!(
        "calibrate actuation --rod {p} --recording {r} --segments 30 --out {o}"
    ));
    let report = String::from_utf8_lossy(&fit.stderr).into_owned();
    assert!(fit.status.success(), "{report}");
    assert!(
        report.contains("full shapes") && report.contains("converged"),
        "{report}"
    );
    let (fitted, truth) = (read_rod(&out), read_rod(&truth_file));
    check_against_truth(&report, &fitted, &truth, "pull", 4.0);
    check_against_truth(&report, &fitted, &truth, "bellows", 4.0);
    assert_eq!(fitted.stiffness, truth.stiffness);
    assert_eq!(fitted.actuators[1].span(0.3), (0.05, 0.25));
}

/// Refusals, each a clear error naming what is wrong, nothing written: a recording
/// without actuation values, one with the wrong count, a rod without actuators, an
/// actuator `--actuators` names that the rod does not have; and `calibrate stiffness`
/// given actuated samples.
#[test]
fn bad_input_is_refused_clearly() {
    let passive_rod = scratch("passive.toml");
    std::fs::write(
        &passive_rod,
        "length = 0.2\n[stiffness]\ntwist = 0.05\nbend_y = 0.1\nbend_z = 0.14\n",
    )
    .unwrap();
    let two = scratch("two.toml");
    let tendon = std::fs::read_to_string(root().join("calib/tendon-rod.toml")).unwrap();
    let cut = tendon.find("[[actuator]]\nname = \"tip_chamber\"").unwrap();
    std::fs::write(&two, &tendon[..cut]).unwrap();
    let passive_rec = scratch("passive.jsonl");
    let (pr, pj, tw) = (passive_rod.display(), passive_rec.display(), two.display());
    let sim = rodshape_words(&format!(
        "calibrate simulate --rod {pr} --samples 3 --record tip --out {pj}"
    ));
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let out = scratch("never.toml");
    let actuated = "calib/actuated-tip.jsonl";
    let cases = [
        (
            format!("--rod calib/tendon-rod.toml --recording {pj}"),
            "line 2: no \"actuation\"",
        ),
        (
            format!("--rod {tw} --recording {actuated}"),
            "line 2: \"actuation\" [30.45228659705354, 0.0, 4.708684874515095]: 3 values for the rod's 2 actuators",
        ),
        (
            format!("--rod {pr} --recording {actuated}"),
            "has no [[actuator]] tables",
        ),
        (
            format!("--rod calib/tendon-rod.toml --recording {actuated} --actuators t_y,t_x"),
            "no actuator \"t_x\" (its actuators: t_y, t_z, tip_chamber)",
        ),
    ];
    for (args, says) in cases {
        let args = format!("calibrate actuation {args} --out {}", out.display());
        let o = rodshape_words(&args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{args}: {err}");
        assert!(err.contains(says), "{args}: expected {says:?} in\n{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out.exists(), "{args} wrote {}", out.display());
    }
    // The stiffness fit, which models a passive rod, refuses actuated samples.
    let o = rodshape_words(&format!(
        "calibrate stiffness --model uniform --rod calib/tendon-rod.toml --recording {actuated}"
    ));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("line 2: the sample is actuated"), "{err}");
}
