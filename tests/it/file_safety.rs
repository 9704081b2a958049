//! Files the CLI writes and reads, as an adversarial user meets them (issue 28, items 6,
//! 7 and 11): `calibrate tare --calib` twice, backups that exist or are symbolic links,
//! an output that is a hard link of an input, `/dev/zero` as every input.

use std::path::{Path, PathBuf};

use crate::common::{ScratchDir, rodshape};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn run_ok(cmd: &mut std::process::Command) -> String {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{cmd:?} failed: {stderr}");
    stderr
}

/// An unloaded recording (calibration format) whose wrenches carry a bias.
fn unloaded_recording(dir: &Path, name: &str, bias: &str) -> PathBuf {
    let rec = dir.join(name);
    run_ok(
        rodshape()
            .args(["calibrate", "simulate", "--rod", "calib/example-rod.toml", "--unloaded"])
            .args(["--samples", "50", "--noise", "0.001", "--bias", bias, "--out"])
            .arg(&rec),
    );
    rec
}

fn tare(rec: &Path, calib: &Path) -> String {
    run_ok(
        rodshape()
            .args(["calibrate", "tare", "--recording"])
            .arg(rec)
            .arg("--calib")
            .arg(calib),
    )
}

fn tare_of(calib: &Path) -> [f64; 6] {
    let c = rodshape::sensor::mounting::Calibration::from_toml_str(&std::fs::read_to_string(calib).unwrap()).unwrap();
    let mut out = [0.0; 6];
    out[..3].copy_from_slice(&c.tare.force);
    out[3..].copy_from_slice(&c.tare.moment);
    out
}

#[test]
fn tare_twice_gives_the_same_file_and_keeps_the_original() {
    let dir = ScratchDir::new("tare-twice");
    let calib = dir.join("calib.toml");
    let original = std::fs::read(format!("{ROOT}/calib/example-calib.toml")).unwrap();
    std::fs::write(&calib, &original).unwrap();
    // Another name for the file before the edit: a rename leaves it the old file, whole
    // (a write in place would change it under this name too).
    let old_name = dir.join("calib-before.toml");
    std::fs::hard_link(&calib, &old_name).unwrap();
    let rec = unloaded_recording(&dir, "a.jsonl", "0.5,-0.2,0.1,0.01,0.02,-0.03");
    tare(&rec, &calib);
    let first = std::fs::read(&calib).unwrap();
    let first_tare = tare_of(&calib);
    assert_ne!(first, original, "the tare changed nothing");
    assert_eq!(std::fs::read(dir.join("calib.toml.bak")).unwrap(), original);
    assert_eq!(
        std::fs::read(&old_name).unwrap(),
        original,
        "the file was written in place, not replaced"
    );
    // The second run on the same recording: the same file, the original backup kept.
    let said = tare(&rec, &calib);
    assert_eq!(
        std::fs::read(&calib).unwrap(),
        first,
        "a second tare changed the file: {:?} -> {:?}\n{said}",
        first_tare,
        tare_of(&calib)
    );
    assert_eq!(std::fs::read(dir.join("calib.toml.bak")).unwrap(), original);
    assert!(
        !dir.join("calib.toml.bak.1").exists(),
        "an unchanged file was backed up"
    );
    // A recording with another bias changes it: a new backup beside the first.
    let rec_b = unloaded_recording(&dir, "b.jsonl", "-0.3,0.4,0.2,0.0,0.01,0.02");
    tare(&rec_b, &calib);
    assert_eq!(std::fs::read(dir.join("calib.toml.bak")).unwrap(), original);
    assert_eq!(std::fs::read(dir.join("calib.toml.bak.1")).unwrap(), first);
    // No temporary file left behind.
    let names: Vec<String> = std::fs::read_dir(&*dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
}

#[test]
fn a_symlinked_backup_is_not_followed() {
    let dir = ScratchDir::new("tare-symlink");
    let calib = dir.join("calib.toml");
    let original = std::fs::read(format!("{ROOT}/calib/example-calib.toml")).unwrap();
    std::fs::write(&calib, &original).unwrap();
    let victim = dir.join("victim.txt");
    std::fs::write(&victim, "not yours\n").unwrap();
    std::os::unix::fs::symlink(&victim, dir.join("calib.toml.bak")).unwrap();
    let rec = unloaded_recording(&dir, "a.jsonl", "0.5,-0.2,0.1,0.01,0.02,-0.03");
    let said = tare(&rec, &calib);
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "not yours\n");
    assert_eq!(std::fs::read(dir.join("calib.toml.bak.1")).unwrap(), original, "{said}");
    assert!(said.contains("calib.toml.bak.1"), "the backup is not named: {said}");
}

/// `run --record` onto another name of an input file is refused, `--overwrite` or not,
/// and the input is left as it was.
#[test]
fn record_onto_a_link_of_an_input_is_refused() {
    let dir = ScratchDir::new("record-link");
    let rod = dir.join("rod.toml");
    std::fs::copy(format!("{ROOT}/calib/example-rod.toml"), &rod).unwrap();
    let calib = dir.join("calib.toml");
    std::fs::copy(format!("{ROOT}/calib/example-calib.toml"), &calib).unwrap();
    // A scene reading its own rod file (the one the run reads through the scene).
    let scene_rod = dir.join("scene-rod.toml");
    std::fs::copy(format!("{ROOT}/calib/example-rod.toml"), &scene_rod).unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        "rod = \"scene-rod.toml\"\n[sensor]\nprotocol = \"bota\"\n[load]\nkind = \"constant\"\n",
    )
    .unwrap();
    let hard = dir.join("hard.jsonl");
    std::fs::hard_link(&rod, &hard).unwrap();
    let soft = dir.join("soft.jsonl");
    std::os::unix::fs::symlink(&calib, &soft).unwrap();
    let scene_hard = dir.join("scene-hard.jsonl");
    std::fs::hard_link(&scene_rod, &scene_hard).unwrap();
    let before: Vec<Vec<u8>> = [&rod, &calib, &scene_rod]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    for (target, input) in [(&hard, "--rod"), (&soft, "--calib"), (&scene_hard, "--sensor sim:")] {
        for overwrite in [false, true] {
            let mut cmd = rodshape();
            cmd.args(["run", "--output", "none", "--stats-every", "0", "--duration", "0.3"])
                .arg(format!("--sensor=sim:{}", scene.display()))
                .arg("--rod")
                .arg(&rod)
                .arg("--calib")
                .arg(&calib)
                .arg("--record")
                .arg(target);
            if overwrite {
                cmd.arg("--overwrite");
            }
            let out = cmd.output().unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(
                !out.status.success(),
                "--record {} (overwrite {overwrite}) ran: {stderr}",
                target.display()
            );
            assert!(
                stderr.contains(input) && stderr.contains("device and inode"),
                "--record {} (overwrite {overwrite}) not refused as the {input} file: {stderr}",
                target.display()
            );
        }
    }
    let after: Vec<Vec<u8>> = [&rod, &calib, &scene_rod]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert!(before == after, "an input file changed");
}

/// The calibrate commands' outputs: never one of their inputs under another name.
#[test]
fn calibrate_outputs_onto_an_input_are_refused() {
    let dir = ScratchDir::new("calibrate-link");
    let rod = dir.join("rod.toml");
    std::fs::copy(format!("{ROOT}/calib/example-rod.toml"), &rod).unwrap();
    let rod_link = dir.join("rod-link.toml");
    std::fs::hard_link(&rod, &rod_link).unwrap();
    let rod_text = std::fs::read(&rod).unwrap();
    let rec = unloaded_recording(&dir, "a.jsonl", "0.5,-0.2,0.1,0.01,0.02,-0.03");
    let rec_link = dir.join("rec-link.jsonl");
    std::fs::hard_link(&rec, &rec_link).unwrap();
    let rec_text = std::fs::read(&rec).unwrap();
    let cases: Vec<(Vec<std::ffi::OsString>, &str)> = vec![
        (
            vec![
                "simulate".into(),
                "--rod".into(),
                rod.clone().into(),
                "--out".into(),
                rod_link.clone().into(),
            ],
            "--rod",
        ),
        (
            vec![
                "tare".into(),
                "--recording".into(),
                rec.clone().into(),
                "--out".into(),
                rec_link.clone().into(),
            ],
            "--recording",
        ),
        (
            vec![
                "tare".into(),
                "--recording".into(),
                rec.clone().into(),
                "--calib".into(),
                rec_link.clone().into(),
            ],
            "--recording",
        ),
    ];
    for (args, input) in cases {
        let out = rodshape().arg("calibrate").args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} ran: {stderr}");
        assert!(
            stderr.contains(input) && stderr.contains("device and inode"),
            "{args:?}: {stderr}"
        );
    }
    assert_eq!(std::fs::read(&rod).unwrap(), rod_text);
    assert_eq!(std::fs::read(&rec).unwrap(), rec_text);
}

/// `/dev/zero` as every file a command reads: refused at its limit plus one byte, with
/// the file and the limit named (before the fix each read until out of memory).
#[test]
fn dev_zero_is_refused_as_every_input() {
    let dir = ScratchDir::new("dev-zero");
    let rec = unloaded_recording(&dir, "a.jsonl", "0,0,0,0,0,0");
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        "rod = \"/dev/zero\"\n[sensor]\nprotocol = \"bota\"\n[load]\nkind = \"constant\"\n",
    )
    .unwrap();
    let run = ["run", "--output", "none", "--stats-every", "0", "--duration", "0.3"];
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            ["shape", "--rod", "/dev/zero", "--wrench", "0,1,0,0,0,0"]
                .map(String::from)
                .to_vec(),
            "16 MiB",
        ),
        (
            [
                "shape",
                "--rod",
                "calib/example-rod.toml",
                "--uncertainty",
                "--calib",
                "/dev/zero",
                "--wrench",
                "0,1,0,0,0,0",
            ]
            .map(String::from)
            .to_vec(),
            "1 MiB",
        ),
        (
            run.iter()
                .map(|s| s.to_string())
                .chain(["--sensor=sim:/dev/zero".into()])
                .collect(),
            "1 MiB",
        ),
        (
            run.iter()
                .map(|s| s.to_string())
                .chain([format!("--sensor=sim:{}", scene.display())])
                .collect(),
            "16 MiB",
        ),
        (
            run.iter()
                .map(|s| s.to_string())
                .chain(["--calib=/dev/zero".into()])
                .collect(),
            "1 MiB",
        ),
        (
            run.iter()
                .map(|s| s.to_string())
                .chain(["--config=/dev/zero".into()])
                .collect(),
            "1 MiB",
        ),
        (
            [
                "calibrate",
                "stiffness",
                "--model",
                "uniform",
                "--tare",
                "/dev/zero",
                "--recording",
            ]
            .map(String::from)
            .into_iter()
            .chain([rec.display().to_string()])
            .collect(),
            "1 MiB",
        ),
        (
            ["calibrate", "tare", "--recording", "/dev/zero"]
                .map(String::from)
                .to_vec(),
            "256 MiB",
        ),
    ];
    for (args, limit) in cases {
        let out = rodshape().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} ran: {stderr}");
        assert!(
            stderr.contains("/dev/zero") && stderr.contains(limit),
            "{args:?}: the file or the limit {limit} is not named: {stderr}"
        );
    }
}
