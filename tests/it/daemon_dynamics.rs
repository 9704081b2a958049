//! `rodshape run --dynamics` through the real binary on the in-process simulator's moving
//! rod (calib/scenes/moving-release.toml): the moving estimate's tip is closer to the
//! truth than the quasi-static one after the release, every record carries the points'
//! velocities and the correction, a recording of it (and of the `dynamic_error` of a run
//! without `--dynamics`) replays bit for bit, and what it cannot run with is refused with a
//! reason.

use std::process::Command;

fn rodshape() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
}

fn scene() -> String {
    format!("sim:{}/calib/scenes/moving-release.toml", env!("CARGO_MANIFEST_DIR"))
}

/// Enough samples of a kind for its fractions and its RMS to mean something: a loaded
/// machine's run gave 485 samples over 1% L (2026-12-24, three builds beside it), a less loaded
/// one 1614.
const MIN_SAMPLES: usize = 200;

/// The tip error RMS (m) after the release (sensor time past 1.05 s), and the records.
fn run(dynamics: bool) -> (f64, Vec<serde_json::Value>) {
    let mut cmd = rodshape();
    cmd.args(["run", "--sensor", &scene(), "--scheme", "rk4", "--segments", "32"])
        .args(["--duration", "2.5", "--format", "jsonl", "--stats-every", "0"]);
    if dynamics {
        cmd.arg("--dynamics");
    }
    let records = crate::common::stdout_json_lines(&cmd.output().unwrap());
    let (mut sum, mut n) = (0.0, 0);
    for r in &records {
        if r["sensor_time"].as_f64().unwrap() < 1.05e6 {
            continue;
        }
        let (tip, truth) = (&r["tip"]["position"], &r["true_tip"]);
        let d: f64 = (0..3)
            .map(|i| (tip[i].as_f64().unwrap() - truth[i].as_f64().unwrap()).powi(2))
            .sum();
        sum += d;
        n += 1;
    }
    // 1.45 s after the release at 1 kHz; a simulator starved of CPU (the moving rod is
    // stepped between samples, in the daemon's process) delivers fewer in the run's 2.5 s.
    assert!(n > MIN_SAMPLES, "{n} records after the release");
    ((sum / n as f64).sqrt(), records)
}

#[test]
fn the_moving_estimate_follows_the_released_rod_closer() {
    let (quasi_static, plain) = run(false);
    let (moving, records) = run(true);
    eprintln!("tip RMS after the release: quasi-static {quasi_static:.3e} m, --dynamics {moving:.3e} m");
    // 5.1 times closer here (2026-12-25: 8.39e-3 against 4.27e-2 m over 1.05 to 2.5 s; 3.7
    // with the correction linearised in the load, 2.8 before the axial force's filter, 1.3
    // with the filter's earlier prior: tests/it/dynamics_estimate.rs).
    assert!(moving * 2.0 < quasi_static, "{moving} against {quasi_static}");
    assert!(
        plain
            .iter()
            .all(|r| r.get("velocities").is_none() && r.get("dynamic_correction").is_none())
    );
    let mut corrected = 0;
    for r in &records {
        assert_eq!(r["velocities"].as_array().unwrap().len(), 33);
        let c = r["dynamic_correction"].as_f64().unwrap();
        assert!(c.is_finite() && c >= 0.0);
        if c > 0.01 {
            corrected += 1;
        }
    }
    assert!(corrected > 100, "{corrected} records corrected by more than 1 cm");
    dynamic_flag_covers_the_quasi_static_error(&plain);
}

/// The `dynamic` flag (issue 27 item 2) on the quasi-static run's records (no `--dynamics`:
/// the published tip is the quasi-static one, the rod file's `[dynamics]` gives every record
/// its `dynamic_error`): at least 90% of the samples whose quasi-static error exceeds 1% L
/// flagged, at most 10% of those within 0.1% L (L = 1 m here).
fn dynamic_flag_covers_the_quasi_static_error(records: &[serde_json::Value]) {
    let (mut large, mut large_flagged, mut small, mut small_flagged) = (0, 0, 0, 0);
    for r in records {
        let truth = (0..3)
            .map(|i| (r["tip"]["position"][i].as_f64().unwrap() - r["true_tip"][i].as_f64().unwrap()).powi(2))
            .sum::<f64>()
            .sqrt();
        let bound = r["dynamic_error"].as_f64().unwrap();
        let flagged = r["flags"].as_array().unwrap().iter().any(|f| f == "dynamic");
        assert_eq!(flagged, bound > 0.01, "{r}");
        if truth > 0.01 {
            large += 1;
            large_flagged += flagged as usize;
        } else if truth < 1e-3 {
            small += 1;
            small_flagged += flagged as usize;
        }
    }
    let (covered, cried) = (large_flagged as f64 / large as f64, small_flagged as f64 / small as f64);
    eprintln!("dynamic flag: {covered:.3} of {large} samples over 1% L flagged, {cried:.3} of {small} within 0.1% L");
    assert!(
        large > MIN_SAMPLES && small > MIN_SAMPLES,
        "{large} large, {small} small"
    );
    assert!(covered >= 0.9 && cried <= 0.1, "{covered} covered, {cried} cried wolf");
}

#[test]
fn a_bad_max_dynamic_error_is_refused_naming_the_flag() {
    for bad in ["-1", "nan", "0"] {
        let out = rodshape()
            .args(["run", "--sensor", &scene(), "--duration", "0.2", "--format", "none"])
            .arg(format!("--max-dynamic-error={bad}"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.code() == Some(1) && err.contains("--max-dynamic-error") && err.contains("positive fraction"),
            "{bad}: {err}"
        );
    }
}

#[test]
fn what_dynamics_cannot_run_with_is_refused() {
    let refused = |args: &[&str], says: &str| {
        let out = rodshape()
            .args(["run", "--duration", "0.2", "--format", "none", "--dynamics"])
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(says), "{args:?}: {err}");
    };
    // The embedded scene's rod has no [dynamics] table.
    refused(&[], "no [dynamics] table");
    refused(&["--sensor", &scene(), "--uncertainty"], "not built yet");
}

/// `run --dynamics --record` (JSON lines and MCAP) on the released rod, and `run --record`
/// without `--dynamics` (the rod's `[dynamics]` gives every estimate its `dynamic_error` and
/// `dynamic` flag): `replay` runs the same filter over the same samples and reproduces every
/// published shape bit for bit, its moved positions, velocities, correction, bound and flag.
#[test]
fn a_recorded_moving_estimate_replays_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("rodshape-dynamics-replay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for (dynamics, ext) in [(true, "jsonl"), (true, "mcap"), (false, "jsonl")] {
        let record = dir.join(format!("moving-{dynamics}.{ext}"));
        let mut cmd = rodshape();
        cmd.args(["run", "--sensor", &scene(), "--scheme", "rk4", "--segments", "16"])
            .args([
                "--duration",
                "1.4",
                "--format",
                "none",
                "--stats-every",
                "0",
                "--record",
            ])
            .arg(&record);
        if dynamics {
            cmd.arg("--dynamics");
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let rec = rodshape::recording::read(&record).unwrap();
        let start = rec.start.expect("the start record");
        assert_eq!((start.dynamics, start.max_dynamic_error), (dynamics, Some(0.01)));
        // After the release at 1 s the filter moves the shapes and flags them.
        let flagged = rec
            .shapes
            .iter()
            .filter(|s| s.flags.iter().any(|f| f == "dynamic"))
            .count();
        let moved = rec
            .shapes
            .iter()
            .filter(|s| s.dynamic_correction.is_some_and(|c| c > 0.01))
            .count();
        assert!(flagged > 50, "{dynamics} {ext}: {flagged} flagged dynamic");
        assert_eq!(moved > 50, dynamics, "{dynamics} {ext}: {moved} moved by over 1 cm");
        assert!(rec.shapes.iter().all(|s| s.dynamic_error.is_some()));
        let replay = rodshape().args(["replay", "--quiet"]).arg(&record).output().unwrap();
        let err = String::from_utf8_lossy(&replay.stderr);
        assert!(replay.status.success(), "{dynamics} {ext}: {err}");
        let n = rec.shapes.len();
        assert!(n > 1000, "{n} shapes");
        assert!(
            err.contains(&format!("{n} of {n} published shapes reproduced")) && err.contains("moving estimate"),
            "{dynamics} {ext}: {err}"
        );
    }
    // The replayed JSON lines carry what the run published (a line after the release).
    let replay = rodshape()
        .arg("replay")
        .arg(dir.join("moving-true.jsonl"))
        .output()
        .unwrap();
    let lines = crate::common::stdout_json_lines(&replay);
    let last = lines.last().unwrap();
    assert_eq!(last["velocities"].as_array().unwrap().len(), 17, "{last}");
    assert!(last["dynamic_correction"].as_f64().is_some() && last["dynamic_error"].as_f64().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}
